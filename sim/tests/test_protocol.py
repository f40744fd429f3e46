"""The server over its protocol: handshake, round trip, refusals, determinism across processes, watchdog hooks."""
import json
import math
import os
import subprocess
import sys
import time

import pytest

from wbmpc_sim.client import SIM_DIR, Client, SimError
from wbmpc_sim.config import load_robot

READY = load_robot(SIM_DIR / "robots" / "panda-diffdrive.toml").ready_pose
X0 = [0.0, 0.0, 0.0] + READY


def test_handshake_describes_robot_and_world(robot_path, world_path):
    with Client(robot_path, world_path("door")) as c:
        h = c.hello
        assert h["protocol"] == 1
        assert h["pybullet_version"] == "3.2.7"
        assert h["robot"] == "panda-diffdrive"
        arm = h["joints"]["arm"]
        assert [j["name"] for j in arm] == [f"panda_joint{i}" for i in range(1, 8)]
        assert arm[3]["lower"] == -3.1416 and arm[3]["upper"] == 0.0
        assert arm[0]["velocity"] == 2.175 and arm[0]["effort"] == 87.0
        assert [j["name"] for j in h["joints"]["wheels"]] == ["left_wheel_joint", "right_wheel_joint"]
        assert h["nx"] == 10 and h["nu"] == 9
        assert h["world"]["name"] == "door"
        assert h["world"]["joints"] == [{"name": "door/hinge", "lower": -0.1, "upper": 1.9}]


def test_round_trip_is_well_under_a_millisecond(robot_path, world_path):
    with Client(robot_path, world_path("empty")) as c:
        c.reset(X0)
        samples = []
        for _ in range(300):
            t0 = time.perf_counter()
            assert c.call({"op": "ping"})["type"] == "pong"
            samples.append(time.perf_counter() - t0)
        samples.sort()
        median = samples[len(samples) // 2]
        print(f"protocol round trip: median {median * 1e6:.0f} us, p95 {samples[int(0.95 * len(samples))] * 1e6:.0f} us")
        assert median < 0.5e-3
        st = c.step([0.0] * 9, X0)
        assert st["type"] == "state" and len(st["x"]) == 10
        assert st["t"] == pytest.approx(0.01, abs=1e-12)


def test_bad_commands_are_refused_and_leave_the_state_alone(robot_path, world_path):
    with Client(robot_path, world_path("door")) as c:
        c.reset(X0)
        before = c.step([0.0] * 9, X0)
        bad = [
            ({"u": [math.nan] + [0.0] * 8, "x_ref": X0}, "u[0]"),
            ({"u": [None] + [0.0] * 8, "x_ref": X0}, "u[0]"),  # what serde_json makes of a NaN
            ({"u": [0.0] * 8, "x_ref": X0}, "9 entries"),
            ({"u": [0.0] * 9, "x_ref": X0[:3] + [3.5] + X0[4:]}, "panda_joint1"),
            ({"u": [0.0] * 9, "x_ref": X0[:6] + [0.5] + X0[7:]}, "panda_joint4"),
            ({"u": [20.0, 0.0] + [0.0] * 7, "x_ref": X0}, "wheel speed"),
            ({"u": [0.0] * 2 + [5.0] + [0.0] * 6, "x_ref": X0}, "panda_joint1"),
            ({"u": [0.0] * 9, "x_ref": X0[:9] + [math.inf]}, "x_ref"),
            ({"u": [0.0] * 9, "x_ref": X0, "gripper": "squeeze"}, "gripper"),
            ({"u": [0.0] * 9, "x_ref": X0, "dt": 0.0105}, "dt"),
        ]
        for fields, needle in bad:
            reply = c.request({"op": "step", **fields}, allow_nan=True)
            assert reply["type"] == "error", fields
            assert needle in reply["message"], reply["message"]
        assert c.request({"op": "fly"})["type"] == "error"
        assert c.request({"op": "force", "link": "nope", "force_n": [1, 0, 0], "duration_s": 1})["type"] == "error"
        assert c.request({"op": "reset", "x": X0, "world_joints": {"door/hinge": 3.0}})["type"] == "error"
        after = c.step([0.0] * 9, X0)
        # nothing advanced or got poisoned: one more tick since `before`
        assert after["t"] == pytest.approx(before["t"] + 0.01, abs=1e-12)
        assert all(math.isfinite(v) for v in after["x"])


def _script(c):
    """Wheels, arm motion, a door released from 40 degrees: enough dynamics to expose any nondeterminism."""
    states = [c.reset(X0, {"door/hinge": 0.7})]
    q = list(X0)
    for k in range(150):
        qd = [0.3 * math.sin(0.05 * k + i) for i in range(7)]
        q = q[:3] + [v + 0.01 * d for v, d in zip(q[3:], qd)]
        states.append(c.step([3.0, 2.0] + qd, q, "close" if k == 20 else "hold"))
    states.append(c.call({"op": "force", "link": "panda_hand", "force_n": [0, 30, 0], "duration_s": 0.2}))
    for _ in range(30):
        states.append(c.step([0.0] * 9, q))
    return states


def test_two_runs_are_bit_identical(robot_path, world_path):
    with Client(robot_path, world_path("door")) as a:
        run_a = _script(a)
    with Client(robot_path, world_path("door")) as b:
        run_b = _script(b)
    assert json.dumps(run_a) == json.dumps(run_b)
    assert run_a[-1]["world_joints"]["door/hinge"] < 0.7  # the door moved
    assert run_a[-1]["x"][0] > 0.2  # so did the robot


def test_bad_world_file_gets_an_error_frame(robot_path, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('format = 1\nname = "x"\ncolour = 2\n')
    with pytest.raises(SimError, match="colour"):
        Client(robot_path, bad)


def test_bullet_output_never_reaches_the_protocol(robot_path, world_path):
    # pybullet prints "pybullet build time ..." and "argv[0]=" to stdout on import; the hello must still parse
    with Client(robot_path, world_path("empty")) as c:
        assert c.hello["type"] == "hello"
        c.reset(X0)
    assert "pybullet build time" in c.stderr_text


@pytest.mark.parametrize("fault", ["hang-on-step", "die-on-step"])
def test_fault_injection_hooks(robot_path, world_path, fault):
    env = dict(os.environ, WBMPC_SIM_FAULT=fault, PYTHONPATH=str(SIM_DIR))
    p = subprocess.Popen([sys.executable, "-m", "wbmpc_sim.server", "--robot", str(robot_path), "--world",
                          str(world_path("empty"))], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, env=env)
    from wbmpc_sim.protocol import Channel

    ch = Channel(p.stdout.fileno(), p.stdin.fileno())
    assert ch.recv()["type"] == "hello"
    ch.send({"op": "step", "u": [0.0] * 9, "x_ref": X0})
    if fault == "die-on-step":
        assert ch.recv() is None
        assert p.wait(timeout=10) == 3
        assert b"injected fault" in p.stderr.read()
    else:
        time.sleep(0.5)
        assert p.poll() is None  # still hanging
        p.kill()
        p.wait()
    for f in (p.stdin, p.stdout, p.stderr):
        f.close()


def test_realtime_pacing(robot_path, world_path):
    with Client(robot_path, world_path("empty"), extra_args=["--realtime"]) as c:
        c.reset(X0)
        t0 = time.perf_counter()
        for _ in range(50):
            c.step([0.0] * 9, X0)
        wall = time.perf_counter() - t0
    assert 0.45 < wall < 1.0, wall  # 0.5 s of simulated time
