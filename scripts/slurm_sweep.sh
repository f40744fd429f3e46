#!/bin/bash
# One line of a wbmpc sweep's jobs.txt per Slurm array task (docs/sweeps.md):
#   sbatch --array=1-$(wc -l < D/jobs.txt) scripts/slurm_sweep.sh D/jobs.txt
# then `wbmpc sweep ... --out D --summarize-only`. A run whose metrics.json exists is skipped (resubmitting the
# array resumes the sweep); a failed run (exit 1) is a result, so the task succeeds.
#SBATCH --job-name=wbmpc-sweep
#SBATCH --cpus-per-task=2
#SBATCH --time=00:10:00
#SBATCH --output=slurm-%A_%a.out
set -u
jobs="${1:?usage: slurm_sweep.sh D/jobs.txt}"
line=$(sed -n "${SLURM_ARRAY_TASK_ID:?not in a Slurm array task}p" "$jobs")
[ -n "$line" ] || { echo "no line ${SLURM_ARRAY_TASK_ID} in $jobs" >&2; exit 2; }
out=$(printf '%s\n' "$line" | sed -n 's/.* --out \([^ ]*\).*/\1/p')
if [ -n "$out" ] && [ -f "$out/metrics.json" ]; then
    echo "done before: $out"
    exit 0
fi
eval "$line"
code=$?
[ "$code" -le 1 ] && exit 0 || exit "$code"
