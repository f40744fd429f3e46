"""A sweep's jobs.txt run by the cluster tools of docs/sweeps.md: GNU parallel and Ray (scripts/ray_sweep.py,
with a local ray.init()). Optional: each test is skipped when its tool is absent (Ray is ~300 MB, so it is not in
requirements.txt; `pip install ray` and `apt-get install parallel` to run them). Kinematic runs, a few seconds."""
import csv
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
WBMPC = Path(os.environ.get("WBMPC_BIN", ROOT / "target" / "release" / "wbmpc"))

WORLD = """format = 1
name = "floor"
[perturb]
robot_start.xy_m = [[-0.05, 0.05], [-0.05, 0.05]]
robot_start.yaw_rad = [-0.1, 0.1]
"""
BEHAVIOUR = """// reach: the EE to REACH_X ahead, then hold. World: any.
import "arm" as arm;
const REACH_X = 1.3;
let start = ee();
let target = pose(vec3(REACH_X, 0.2, 0.7), start.rotation);
let b = behaviour("reach_x");
b.stage("reach", #{ duration: 2.0, tasks: [arm::reach(target, 1.5, 1.0)] });
b
"""


def sweep(tmp_path: Path, *extra: str) -> subprocess.CompletedProcess:
    (tmp_path / "floor.toml").write_text(WORLD)
    (tmp_path / "reach_x.rhai").write_text(BEHAVIOUR)
    cmd = [str(WBMPC), "sweep", str(tmp_path / "reach_x.rhai"), "--world", str(tmp_path / "floor.toml"),
           "--seeds", "4", "--out", str(tmp_path / "sweep"), *extra]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)


def rows(tmp_path: Path) -> list[dict]:
    with open(tmp_path / "sweep" / "summary.csv") as f:
        return list(csv.DictReader(f))


def plan(tmp_path: Path) -> Path:
    if not WBMPC.is_file():
        pytest.skip(f"no wbmpc binary at {WBMPC} (cargo build --release, or WBMPC_BIN)")
    p = sweep(tmp_path, "--plan-only")
    assert p.returncode == 0, p.stderr
    jobs = tmp_path / "sweep" / "jobs.txt"
    assert len(jobs.read_text().splitlines()) == 4
    return jobs


def check_summary(tmp_path: Path):
    s = sweep(tmp_path, "--summarize-only")
    assert s.returncode == 0, s.stderr
    r = rows(tmp_path)
    assert [x["seed"] for x in r] == ["0", "1", "2", "3"]
    assert all(x["success"] == "true" for x in r), r


def test_gnu_parallel_runs_jobs_txt(tmp_path):
    if shutil.which("parallel") is None:
        pytest.skip("GNU parallel is not installed (apt-get install parallel)")
    jobs = plan(tmp_path)
    p = subprocess.run(["parallel", "--jobs", "2", "--joblog", str(tmp_path / "parallel.log")],
                       stdin=open(jobs), capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    check_summary(tmp_path)


def test_ray_driver_runs_jobs_txt(tmp_path):
    pytest.importorskip("ray")
    jobs = plan(tmp_path)
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "ray_sweep.py"), str(jobs), "--num-cpus", "2"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    assert '"ran": 4' in p.stdout, p.stdout
    check_summary(tmp_path)
    # started again, the driver skips the runs that have metrics.json
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "ray_sweep.py"), str(jobs), "--num-cpus", "2"],
                       capture_output=True, text=True, timeout=600)
    assert "4 done before, 0 to run" in p.stdout, p.stdout
