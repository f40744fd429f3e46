"""An independent reader of wbmpc recordings: the Python `mcap` package, not the Rust crate that wrote them.

`python test_mcap_reader.py FILE.mcap` prints a JSON summary (per topic: schema name and encoding, message
encoding, message count; the summary section's own counts; every message parsed as JSON), which the Rust
integration test tests/integration/record.rs checks. As a pytest module it records a short kinematic run with
the wbmpc binary (when one is built) and checks it the same way.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[2]
PER_TICK = ["/robot/joint_states", "/robot/tracking", "/tf", "/mpc/solution", "/mpc/weights",
            "/mpc/task_costs", "/behaviour/stage"]


def summarize(path: str | os.PathLike) -> dict:
    topics: dict[str, dict] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        stats = summary.statistics if summary is not None else None
        first_tf = None
        last_log_time = -1
        monotonic = True
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            t = topics.setdefault(channel.topic, {
                "schema": schema.name if schema else "",
                "schema_encoding": schema.encoding if schema else "",
                "message_encoding": channel.message_encoding,
                "count": 0,
                "schema_json_title": json.loads(schema.data).get("title") if schema else None,
            })
            t["count"] += 1
            payload = json.loads(message.data)  # every message must be JSON
            if channel.topic == "/tf" and first_tf is None:
                first_tf = payload
            if channel.topic == "/robot/joint_states":
                monotonic &= message.log_time >= last_log_time
                last_log_time = message.log_time
    return {
        "library": header.library,
        "topics": topics,
        "summary_channel_counts": {
            summary.channels[cid].topic: n for cid, n in (stats.channel_message_counts.items() if stats else [])
        },
        "message_count": stats.message_count if stats else None,
        "first_tf": first_tf,
        "joint_states_monotonic": monotonic,
    }


def _wbmpc_binary() -> Path | None:
    env = os.environ.get("WBMPC_BIN")
    if env:
        return Path(env)
    built = [p for p in (ROOT / "target" / "debug" / "wbmpc", ROOT / "target" / "release" / "wbmpc") if p.exists()]
    # the most recent build (a stale one from an older checkout would not record)
    return max(built, key=lambda p: p.stat().st_mtime, default=None)


def test_a_short_kinematic_run_reads_back_with_every_channel():
    exe = _wbmpc_binary()
    if exe is None:
        pytest.skip("no wbmpc binary built (cargo build first)")
    with tempfile.TemporaryDirectory() as d:
        out = subprocess.run([str(exe), "run", "reach", "--reach-s", "0.5", "--out", d],
                             cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert out.returncode in (0, 1), out.stderr
        metrics = json.loads((Path(d) / "metrics.json").read_text())
        s = summarize(Path(d) / "run.mcap")
    ticks = metrics["ticks"]
    assert ticks == 51  # t = 0 .. 0.5 s: the tick that ends the run is recorded too
    for topic in PER_TICK:
        assert s["topics"][topic]["count"] == ticks, topic
        assert s["topics"][topic]["schema_encoding"] == "jsonschema"
        assert s["topics"][topic]["message_encoding"] == "json"
    assert s["topics"]["/tf"]["schema"] == "foxglove.FrameTransforms"
    assert s["topics"]["/tf"]["schema_json_title"] == "foxglove.FrameTransforms"
    assert s["topics"]["/run/summary"]["count"] == 1
    assert s["summary_channel_counts"]["/tf"] == ticks
    tf = s["first_tf"]["transforms"]
    assert tf[0]["parent_frame_id"] == "world"
    assert {"parent_frame_id", "child_frame_id", "translation", "rotation", "timestamp"} <= set(tf[0])
    assert s["joint_states_monotonic"]


if __name__ == "__main__":
    print(json.dumps(summarize(sys.argv[1])))
