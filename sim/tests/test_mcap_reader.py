"""An independent reader of wbmpc recordings: the Python `mcap` package and Foxglove's own protobuf classes
(`foxglove-schemas-protobuf`), not the Rust crates that wrote them.

`python test_mcap_reader.py FILE.mcap` prints a JSON summary (per topic: schema name and encoding, message
encoding, message count; the summary section's own counts; every JSON message parsed, the CDR URDF read, every foxglove.*
message decoded by the class of its schema and checked to re-encode to the same bytes; the first /tf,
/tf_static, /world/scene and /mpc/plan messages and the URDF's size), which the Rust integration test
tests/integration/record.rs checks. As a pytest module it records short kinematic runs with the wbmpc binary
(when one is built) and checks them the same way.
"""
from __future__ import annotations

import importlib
import json
import os
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from google.protobuf.json_format import MessageToDict
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[2]
PER_TICK = ["/robot/joint_states", "/robot/tracking", "/tf", "/joint_states", "/mpc/plan", "/mpc/solution",
            "/mpc/weights", "/mpc/task_costs", "/behaviour/stage"]
FOXGLOVE_PROTOBUF = {"/tf": "foxglove.FrameTransforms", "/tf_static": "foxglove.FrameTransforms",
                     "/joint_states": "foxglove.JointStates", "/world/scene": "foxglove.SceneUpdate",
                     "/mpc/plan": "foxglove.SceneUpdate", "/diagnostics": "foxglove.Log"}


def foxglove_class(schema_name: str):
    """The foxglove-schemas-protobuf class of a schema name such as foxglove.FrameTransforms."""
    name = schema_name.removeprefix("foxglove.")
    return getattr(importlib.import_module(f"foxglove_schemas_protobuf.{name}_pb2"), name)


def cdr_string(data: bytes) -> str:
    """The text of a ROS 2 std_msgs/msg/String in little-endian CDR (encapsulation header, length with NUL)."""
    assert data[:4] == b"\x00\x01\x00\x00", data[:4]
    (n,) = struct.unpack_from("<I", data, 4)
    assert len(data) == 8 + n and data[-1] == 0
    return data[8:8 + n - 1].decode()


def summarize(path: str | os.PathLike) -> dict:
    topics: dict[str, dict] = {}
    first: dict[str, dict] = {}
    urdf_chars = None
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        stats = summary.statistics if summary is not None else None
        last_log_time = -1
        monotonic = True
        decoded = 0
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            t = topics.setdefault(channel.topic, {
                "schema": schema.name if schema else "",
                "schema_encoding": schema.encoding if schema else "",
                "message_encoding": channel.message_encoding,
                "count": 0,
            })
            t["count"] += 1
            if channel.message_encoding == "json":
                json.loads(message.data)  # every JSON message must parse
            elif channel.message_encoding == "cdr":
                assert (channel.topic, schema.name, schema.encoding) == ("/robot_description", "std_msgs/msg/String",
                                                                          "ros2msg")
                urdf = cdr_string(message.data)
                urdf_chars = len(urdf)
                assert urdf.lstrip().startswith("<?xml") and "<robot" in urdf
            else:
                assert channel.message_encoding == "protobuf", channel.message_encoding
                assert schema.name.startswith("foxglove."), schema.name
                msg = foxglove_class(schema.name)()
                msg.ParseFromString(message.data)
                # nothing the class does not know: re-encoding gives the same bytes
                assert msg.SerializeToString() == message.data, f"{channel.topic} message {message.sequence}"
                decoded += 1
                if channel.topic not in first:
                    first[channel.topic] = MessageToDict(msg, preserving_proto_field_name=True)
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
        "protobuf_decoded": decoded,
        "first": first,
        "urdf_chars": urdf_chars,
        "joint_states_monotonic": monotonic,
    }


def _wbmpc_binary() -> Path | None:
    env = os.environ.get("WBMPC_BIN")
    if env:
        return Path(env)
    built = [p for p in (ROOT / "target" / "debug" / "wbmpc", ROOT / "target" / "release" / "wbmpc") if p.exists()]
    # the most recent build (a stale one from an older checkout would not record)
    return max(built, key=lambda p: p.stat().st_mtime, default=None)


def _record(args: list[str]) -> tuple[dict, dict]:
    exe = _wbmpc_binary()
    if exe is None:
        pytest.skip("no wbmpc binary built (cargo build first)")
    with tempfile.TemporaryDirectory() as d:
        out = subprocess.run([str(exe), "run", *args, "--out", d], cwd=ROOT, capture_output=True, text=True,
                             timeout=300)
        assert out.returncode in (0, 1), out.stderr
        metrics = json.loads((Path(d) / "metrics.json").read_text())
        return metrics, summarize(Path(d) / "run.mcap")


def test_a_short_kinematic_run_reads_back_with_every_channel():
    metrics, s = _record(["reach", "--reach-s", "0.5"])
    ticks = metrics["ticks"]
    assert ticks == 51  # t = 0 .. 0.5 s: the tick that ends the run is recorded too
    for topic in PER_TICK:
        assert s["topics"][topic]["count"] == ticks, topic
    for topic, schema in FOXGLOVE_PROTOBUF.items():
        assert s["topics"][topic]["schema"] == schema, topic
        assert s["topics"][topic]["schema_encoding"] == "protobuf", topic
        assert s["topics"][topic]["message_encoding"] == "protobuf", topic
    for topic in ["/robot/joint_states", "/mpc/solution", "/run/info"]:
        assert s["topics"][topic]["message_encoding"] == "json"
    assert s["topics"]["/robot_description"]["schema"] == "std_msgs/msg/String"
    assert s["topics"]["/robot_description"]["message_encoding"] == "cdr"
    assert s["urdf_chars"] > 1000
    assert s["topics"]["/run/summary"]["count"] == 1
    assert s["summary_channel_counts"]["/tf"] == ticks
    tf = s["first"]["/tf"]["transforms"]
    assert (tf[0]["parent_frame_id"], tf[0]["child_frame_id"]) == ("world", "base_link")
    assert {"parent_frame_id", "child_frame_id", "translation", "rotation", "timestamp"} <= set(tf[0])
    static = {(t["parent_frame_id"], t["child_frame_id"]) for t in s["first"]["/tf_static"]["transforms"]}
    assert ("panda_link8", "panda_hand") in static and any(c == "ee" for _, c in static), static
    plan = {e["id"]: e for e in s["first"]["/mpc/plan"]["entities"]}
    assert len(plan["plan/ee/predicted"]["lines"][0]["points"]) == 21  # knots 0..N
    assert s["joint_states_monotonic"]


def test_a_door_world_run_has_the_door_in_the_scene_and_its_hinge_in_tf():
    metrics, s = _record(["reach", "--reach-s", "0.2", "--world", "door"])
    scene = {e["id"]: e for e in s["first"]["/world/scene"]["entities"]}
    assert {"door/wall", "door/leaf", "door/handle"} <= set(scene)
    assert scene["door/leaf"]["frame_id"] == "door/hinge" and scene["door/leaf"]["frame_locked"]
    assert len(scene["door/wall"]["cubes"]) == 2
    tf = {(t["parent_frame_id"], t["child_frame_id"]) for t in s["first"]["/tf"]["transforms"]}
    assert ("door/frame", "door/hinge") in tf
    static = {(t["parent_frame_id"], t["child_frame_id"]) for t in s["first"]["/tf_static"]["transforms"]}
    assert ("world", "door/frame") in static


if __name__ == "__main__":
    print(json.dumps(summarize(sys.argv[1])))
