#!/usr/bin/env python3
"""Run a wbmpc sweep's jobs.txt on Ray: one task a line (one `wbmpc run ... --seed S --out D/runs/<id>`).

    wbmpc sweep behaviours/door.rhai --sim pybullet --world door --seeds 100 --out D --plan-only
    python scripts/ray_sweep.py D/jobs.txt                 # ray.init(): a local Ray, or RAY_ADDRESS's cluster
    python scripts/ray_sweep.py D/jobs.txt --address auto  # the cluster this node belongs to
    wbmpc sweep behaviours/door.rhai --sim pybullet --world door --seeds 100 --out D --summarize-only

Each task runs its line with a shell and reports its exit code and wall time; a line whose run folder
already has metrics.json is skipped (the sweep's own resume rule), so the driver can be started again.
Each task asks Ray for --cpus CPUs (default 2: the engine and its pybullet child). Needs `pip install ray`;
the lines name absolute paths, so the nodes need the same filesystem (or the same paths).
"""
import argparse
import json
import os
import shlex
import subprocess
import sys
import time


def out_dir(line: str) -> str | None:
    """The --out folder of a jobs.txt line."""
    words = shlex.split(line)
    for i, w in enumerate(words[:-1]):
        if w == "--out":
            return words[i + 1]
    return None


def run_line(line: str) -> dict:
    """Run one jobs.txt line; its exit code, wall time and run folder."""
    start = time.monotonic()
    proc = subprocess.run(line, shell=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    tail = proc.stderr.strip().splitlines()[-1:] if proc.returncode not in (0, 1) else []
    return {"out": out_dir(line), "code": proc.returncode, "wall_s": time.monotonic() - start, "error": tail}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("jobs", help="a sweep's jobs.txt")
    ap.add_argument("--address", default=None, help="Ray cluster address (default: RAY_ADDRESS, else a local Ray)")
    ap.add_argument("--cpus", type=float, default=2.0, help="CPUs Ray reserves per run (default 2)")
    ap.add_argument("--num-cpus", type=int, default=None, help="CPUs of a local Ray (default: all)")
    args = ap.parse_args()

    import ray  # imported here so that --help works without Ray

    lines = [l.strip() for l in open(args.jobs) if l.strip()]
    todo = [l for l in lines if not os.path.isfile(os.path.join(out_dir(l) or "", "metrics.json"))]
    print(f"[ray_sweep] {len(lines)} jobs, {len(lines) - len(todo)} done before, {len(todo)} to run", flush=True)
    started = time.monotonic()
    ray.init(address=args.address, num_cpus=args.num_cpus, include_dashboard=False, log_to_driver=False)
    task = ray.remote(num_cpus=args.cpus)(run_line)
    pending = [task.remote(l) for l in todo]
    results = []
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        r = ray.get(done[0])
        results.append(r)
        ok = sum(1 for x in results if x["code"] == 0)
        print(f"[ray_sweep] {len(results)}/{len(todo)} exit {r['code']} in {r['wall_s']:.1f} s: {r['out']}"
              f" (success {ok}/{len(results)}){' ' + r['error'][0] if r['error'] else ''}", flush=True)
    ray.shutdown()
    wall = time.monotonic() - started
    summary = {"jobs": len(lines), "ran": len(results), "exit_codes": {}, "wall_s": wall}
    for r in results:
        summary["exit_codes"][str(r["code"])] = summary["exit_codes"].get(str(r["code"]), 0) + 1
    print(json.dumps(summary), flush=True)
    # 0 / 1 are verdicts (success / failed run); anything else is an error worth a non-zero exit
    return 0 if all(r["code"] in (0, 1) for r in results) else 3


if __name__ == "__main__":
    sys.exit(main())
