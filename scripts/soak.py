"""Soak test (a person runs it, not CI): a pybullet behaviour for a long time with a hot reload every few seconds.

    PY=$(bash sim/setup_venv.sh); cargo build --release
    $PY scripts/soak.py --minutes 60 --reload-s 10 --out runs/soak

Runs `wbmpc run SOAK.rhai --sim pybullet --realtime --watch --swap-now` for --minutes of wall (= sim) time. Every
--reload-s seconds it rewrites the behaviour with the target on the other side (a real edit: recompiled, swapped
in at once, the robot moves), and samples the resident memory of the engine and of the simulator. At the end it
reads metrics.json and the MCAP (the Python `mcap` package) and prints, and writes to OUT/soak.json: memory at the
first sample after the warm-up and at the end (growth in MB and MB/hour), the solve time median and p95 over the
first and last tenth of the run (the drift), failed solves, and how many reloads took over.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

BEHAVIOUR = """// soak: the EE reaches a target and holds it; scripts/soak.py rewrites the target every few seconds
// (generation {gen}). World: empty.
import "arm" as arm;
let start = ee();
let target = pose(vec3(1.2, {y}, 0.7), start.rotation);
let b = behaviour("soak");
b.stage("reach", #{{ duration: {duration}, tasks: [arm::reach(target, 3.0, 1.0)] }});
b
"""


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        rest = stat[stat.rfind(")") + 1:].split()
        if len(rest) > 1 and rest[1] == str(pid):
            out.append(int(d.name))
    return out


def percentile(v: list[float], p: float) -> float:
    if not v:
        return float("nan")
    s = sorted(v)
    return s[min(len(s) - 1, int(round(p * (len(s) - 1))))]


def solve_times(mcap_path: Path) -> tuple[list[float], list[float], int]:
    """(t, solve_ms) of every /mpc/solution message, and the ticks whose mode was not tracking."""
    from mcap.reader import make_reader
    ts, ms, not_tracking = [], [], 0
    with open(mcap_path, "rb") as f:
        for _, ch, m in make_reader(f).iter_messages(topics=["/mpc/solution"]):
            d = json.loads(m.data)
            ts.append(m.log_time / 1e9)
            ms.append(float(d.get("solve_ms", 0.0)))
            not_tracking += d.get("mode") != "tracking"
    return ts, ms, not_tracking


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--reload-s", type=float, default=10.0)
    ap.add_argument("--warmup-s", type=float, default=30.0, help="memory growth is measured from here")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "soak")
    ap.add_argument("--wbmpc", type=Path, default=ROOT / "target" / "release" / "wbmpc")
    a = ap.parse_args()
    if not (a.minutes > 0 and a.reload_s > 0):
        sys.exit("--minutes and --reload-s must be > 0")
    if not a.wbmpc.exists():
        sys.exit(f"{a.wbmpc} not found: cargo build --release first")
    a.out.mkdir(parents=True, exist_ok=True)
    script = a.out / "soak.rhai"
    duration_s = a.minutes * 60.0
    gen = 0

    def write(gen: int) -> None:
        y = 0.3 if gen % 2 == 0 else -0.3
        tmp = script.with_suffix(".tmp")
        tmp.write_text(BEHAVIOUR.format(gen=gen, y=y, duration=duration_s + 60.0))
        os.replace(tmp, script)  # one event, never a half-written file

    write(gen)
    run_dir = a.out / "run"
    cmd = [str(a.wbmpc), "run", str(script), "--sim", "pybullet", "--realtime", "--watch", "--swap-now",
           "--max-duration-s", str(duration_s), "--out", str(run_dir)]
    log = open(a.out / "wbmpc.log", "w")
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
    t0 = time.monotonic()
    samples = []
    next_reload = a.reload_s
    try:
        while proc.poll() is None:
            time.sleep(1.0)
            now = time.monotonic() - t0
            if now >= next_reload:
                next_reload += a.reload_s
                gen += 1
                write(gen)
                kids = children(proc.pid)
                samples.append({
                    "t_s": round(now, 1),
                    "engine_mb": rss_mb(proc.pid),
                    "sim_mb": sum(filter(None, (rss_mb(k) for k in kids))) or None,
                })
    except KeyboardInterrupt:
        proc.send_signal(signal.SIGINT)
        proc.wait()
    wall_s = time.monotonic() - t0
    metrics = json.loads((run_dir / "metrics.json").read_text())
    ts, ms, not_tracking = solve_times(run_dir / "run.mcap")
    n = len(ms)
    tenth = max(1, n // 10)
    warm = [s for s in samples if s["t_s"] >= a.warmup_s and s["engine_mb"] is not None]
    first, last = (warm[0], warm[-1]) if warm else ({}, {})
    hours = (last.get("t_s", 0) - first.get("t_s", 0)) / 3600.0

    def growth(key: str) -> dict:
        if not warm or first.get(key) is None or last.get(key) is None:
            return {}
        d = last[key] - first[key]
        return {"start_mb": round(first[key], 1), "end_mb": round(last[key], 1), "growth_mb": round(d, 1),
                "mb_per_hour": round(d / hours, 1) if hours > 0 else None}

    report = {
        "command": " ".join(cmd),
        "exit_code": proc.returncode,
        "wall_s": round(wall_s, 1),
        "sim_s": metrics.get("duration_s"),
        "ticks": metrics.get("ticks"),
        "end_reason": metrics.get("end_reason"),
        "reloads_written": gen,
        "plans_taken_over": len(metrics.get("plan_versions", [])),
        "solver_failures": metrics.get("solver_failures"),
        "ticks_not_tracking_in_mcap": not_tracking,
        "solve_ms_first_tenth": {"median": round(percentile(ms[:tenth], 0.5), 3),
                                 "p95": round(percentile(ms[:tenth], 0.95), 3)},
        "solve_ms_last_tenth": {"median": round(percentile(ms[-tenth:], 0.5), 3),
                                "p95": round(percentile(ms[-tenth:], 0.95), 3)},
        "realtime_factor": metrics.get("realtime_factor"),
        "engine_memory": growth("engine_mb"),
        "sim_memory": growth("sim_mb"),
        "samples": samples,
    }
    (a.out / "soak.json").write_text(json.dumps(report, indent=2))
    brief = {k: v for k, v in report.items() if k != "samples"}
    print(json.dumps(brief, indent=2))
    return 0 if proc.returncode in (0, 1) else proc.returncode


if __name__ == "__main__":
    sys.exit(main())
