"""A client of wbmpc's live view (`wbmpc run --live`), written against the Foxglove WebSocket protocol
(subprotocol foxglove.sdk.v1, the protocol formerly named
foxglove.websocket.v1) with the `websockets` package, and decoding with Foxglove's own protobuf classes.

`python foxglove_live_client.py ws://127.0.0.1:PORT [TOPIC:N,...]` connects, subscribes to each TOPIC (default
/tf:20) and prints a JSON summary once N messages of each arrived (or after 20 s): the advertised channels, the server's
capabilities, the messages received per topic, the first one decoded, and the server time seen. The Rust
test tests/integration/record.rs runs it against a live run; as a pytest module it starts one itself.
"""
from __future__ import annotations

import asyncio
import base64
import json

import re
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import websockets
from google.protobuf.json_format import MessageToDict

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_mcap_reader import ROOT, _wbmpc_binary, cdr_string, foxglove_class  # noqa: E402

SUBPROTOCOL = "foxglove.sdk.v1"  # the foxglove crate 0.30 speaks this name of the protocol (foxglove.websocket.v1 before)
MESSAGE_DATA, TIME = 0x01, 0x02


async def _receive(url: str, wanted: dict[str, int], timeout_s: float) -> dict:
    topics = list(wanted)
    out = {"server_info": None, "channels": {}, "received": {}, "first": {}, "time_ns": None, "error": None}
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=timeout_s) as ws:
        assert ws.subprotocol == SUBPROTOCOL, ws.subprotocol
        by_sub: dict[int, dict] = {}
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=deadline - time.monotonic())
            except asyncio.TimeoutError:
                break
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "serverInfo":
                    out["server_info"] = {"name": msg.get("name"), "capabilities": msg.get("capabilities")}
                elif msg["op"] == "advertise":
                    subs = []
                    for ch in msg["channels"]:
                        out["channels"][ch["topic"]] = {"schemaName": ch["schemaName"], "encoding": ch["encoding"],
                                                        "schemaEncoding": ch.get("schemaEncoding")}
                        if ch["topic"] in topics:
                            sid = len(by_sub) + 1
                            by_sub[sid] = ch
                            subs.append({"id": sid, "channelId": ch["id"]})
                    if subs:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                continue
            op = frame[0]
            if op == TIME:
                out["time_ns"] = struct.unpack_from("<Q", frame, 1)[0]
            elif op == MESSAGE_DATA:
                sid, _log_time = struct.unpack_from("<IQ", frame, 1)
                ch = by_sub[sid]
                payload = frame[13:]
                if ch["encoding"] == "protobuf":
                    # the advertised schema is a FileDescriptorSet; decode with Foxglove's class of that name
                    assert base64.b64decode(ch["schema"]), ch["topic"]
                    m = foxglove_class(ch["schemaName"])()
                    m.ParseFromString(payload)
                    decoded = MessageToDict(m, preserving_proto_field_name=True)
                elif ch["encoding"] == "cdr":
                    decoded = {"data": cdr_string(payload)}
                else:
                    decoded = json.loads(payload)
                topic = ch["topic"]
                out["received"][topic] = out["received"].get(topic, 0) + 1
                out["first"].setdefault(topic, decoded)
                if all(out["received"].get(t, 0) >= n for t, n in wanted.items()):
                    break
    return out


def receive(url: str, wanted: dict[str, int], timeout_s: float = 20.0) -> dict:
    """Subscribe to the topics of `wanted` and read until each has its count of messages."""
    return asyncio.run(_receive(url, wanted, timeout_s))


def test_a_live_run_serves_tf_to_a_foxglove_websocket_client(tmp_path):
    exe = _wbmpc_binary()
    if exe is None:
        pytest.skip("no wbmpc binary built (cargo build first)")
    run = subprocess.Popen([str(exe), "run", "reach", "--reach-s", "4", "--realtime", "--live", "0", "--no-record",
                            "--out", str(tmp_path)], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        url = None
        for line in run.stderr:
            found = re.search(r"live view: (ws://127\.0\.0\.1:\d+)", line)
            if found:
                url = found.group(1)
                break
        assert url, "no live view line on stderr"
        # keep reading stderr so that the run never blocks on a full pipe
        threading.Thread(target=run.stderr.read, daemon=True).start()
        s = receive(url, {"/tf": 20, "/robot_description": 1})
    finally:
        run.wait(timeout=60)
    assert "time" in [c.lower() for c in s["server_info"]["capabilities"]]
    assert s["channels"]["/tf"] == {"schemaName": "foxglove.FrameTransforms", "encoding": "protobuf",
                                    "schemaEncoding": "protobuf"}
    tf = s["first"]["/tf"]["transforms"]
    assert (tf[0]["parent_frame_id"], tf[0]["child_frame_id"]) == ("world", "base_link")
    assert "<robot" in s["first"]["/robot_description"]["data"]
    assert s["received"]["/tf"] >= 20


if __name__ == "__main__":
    spec = sys.argv[2] if len(sys.argv) > 2 else "/tf:20"
    print(json.dumps(receive(sys.argv[1], {t: int(n) for t, n in (w.rsplit(":", 1) for w in spec.split(","))})))
