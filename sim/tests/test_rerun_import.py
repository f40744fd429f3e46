"""Optional: Rerun's own MCAP importer (the `rerun-sdk` package, ~800 MB installed, so not in requirements.txt)
reads a wbmpc recording: the robot from /robot_description (its URDF's geometries as entities), the transforms
of /tf and /tf_static (Transform3D), the log (TextLog). Skipped when rerun-sdk is not installed.

`python test_rerun_import.py FILE.mcap` prints the entities of the store Rerun builds from the file, one line per
chunk (`rerun.chunk.ChunkStore.summary`).
"""
from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_mcap_reader import ROOT, _wbmpc_binary  # noqa: E402


def rerun_store_summary(mcap: Path) -> str:
    """The store Rerun's importer (the path the Viewer's file open takes) builds from `mcap`."""
    import rerun as rr
    import rerun.chunk as rc

    with tempfile.TemporaryDirectory() as d:
        rrd = Path(d) / "run.rrd"
        rr.init("wbmpc_import_check", spawn=False)
        rr.save(str(rrd))
        rr.log_file_from_path(str(mcap))
        rr.disconnect()
        return rc.RrdReader(str(rrd)).store().summary()


def entities(summary: str) -> dict[str, str]:
    """entity path -> the rest of its chunk lines (columns)."""
    out: dict[str, str] = {}
    for line in summary.splitlines():
        path, _, rest = line.partition(" ")
        out[path] = out.get(path, "") + rest
    return out


def test_rerun_imports_the_robot_and_its_transforms():
    pytest.importorskip("rerun")
    exe = _wbmpc_binary()
    if exe is None:
        pytest.skip("no wbmpc binary built (cargo build first)")
    with tempfile.TemporaryDirectory() as d:
        out = subprocess.run([str(exe), "run", "reach", "--reach-s", "0.5", "--world", "door", "--out", d], cwd=ROOT,
                             capture_output=True, text=True, timeout=300)
        assert out.returncode in (0, 1), out.stderr
        e = entities(rerun_store_summary(Path(d) / "run.mcap"))
    assert "Transform3D:translation" in e["/tf"] and "Transform3D:parent_frame" in e["/tf"]
    assert "Transform3D:child_frame" in e["/tf_static"]
    assert "TextLog:text" in e["/diagnostics"]
    # the URDF became the robot: one entity per visual geometry, placed in its link's frame
    visuals = [p for p in e if p.startswith("/panda_diffdrive/visual_geometries/")]
    assert len(visuals) >= 16, visuals
    assert "Boxes3D" in e["/panda_diffdrive/visual_geometries/base_link/visual_0"]
    # decoded as protobuf, kept as messages (Rerun draws no foxglove.SceneUpdate)
    assert "foxglove.SceneUpdate:message" in e["/world/scene"]


if __name__ == "__main__":
    print(rerun_store_summary(Path(sys.argv[1])))
