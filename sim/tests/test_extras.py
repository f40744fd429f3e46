"""External forces, camera frames, the FK reference tool."""
import base64
import json
import math
import subprocess
import sys

import numpy as np

from wbmpc_sim.client import SIM_DIR, Client

SEED = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]


def test_external_force_lasts_its_duration(make_sim):
    sim = make_sim("empty")
    x = [0.0, 0.0, 0.0] + SEED
    sim.reset(x)
    # 800 N up at the base (weight ~506 N) for 0.2 s: the robot hops and lands again
    sim.apply_force("base_link", [0.0, 0.0, 800.0], 0.2)
    z = []
    for _ in range(150):
        sim.step([0.0] * 9, x)
        z.append(sim.base_link_pose()[0][2])
    assert z[19] > 0.05, z[19]  # lifted while the force lasted (one step of it would not)
    assert abs(z[-1]) < 0.01, z[-1]  # and back on the floor after it ended
    # a push on the hand shows as a joint deflection while it lasts
    sim.reset(x)
    sim.apply_force("panda_hand", [0.0, 0.0, -60.0], 0.3)
    q_pushed = sim.step([0.0] * 9, x)["x"][3:]
    for _ in range(20):
        q_pushed = sim.step([0.0] * 9, x)["x"][3:]
    for _ in range(100):
        q_after = sim.step([0.0] * 9, x)["x"][3:]
    assert np.max(np.abs(np.array(q_pushed) - SEED)) > 0.01
    assert np.max(np.abs(np.array(q_after) - SEED)) < 0.01


def test_camera_frame(robot_path, world_path):
    with Client(robot_path, world_path("door")) as c:
        c.reset([0.0, 0.0, 0.0] + SEED)
        cam = c.call({"op": "camera", "width": 160, "height": 120})
        data = base64.b64decode(cam["data_base64"])
        assert (cam["width"], cam["height"], cam["encoding"]) == (160, 120, "rgb8")
        assert len(data) == 160 * 120 * 3
        img = np.frombuffer(data, dtype=np.uint8).reshape(120, 160, 3)
        assert img.std() > 5  # not a blank frame
        print(f"TinyRenderer 160x120: {cam['render_ms']:.1f} ms")
        assert c.request({"op": "camera", "width": 5, "height": 5})["type"] == "error"


def test_fk_reference_tool(robot_path):
    states = [[0.5, -0.2, 0.3] + SEED, [1.0, 2.0, -2.5, 0.1, 0.2, 0.3, -1.0, 0.5, 1.0, -0.3]]
    out = subprocess.run([sys.executable, "-m", "wbmpc_sim.fk_reference"],
                         input=json.dumps({"robot": str(robot_path), "states": states}).encode(),
                         capture_output=True, cwd=SIM_DIR, check=True)
    res = json.loads(out.stdout)
    assert res["pybullet_version"] == "3.2.7"
    assert len(res["poses"]) == 2
    for x, pose in zip(states, res["poses"]):
        base = pose["base_link"]
        assert np.allclose(base["position"], [x[0], x[1], 0.0], atol=1e-6)
        q = base["quaternion_xyzw"]
        assert abs(2 * math.atan2(q[2], q[3]) - x[2]) < 1e-6 or abs(abs(2 * math.atan2(q[2], q[3]) - x[2]) - 2 * math.pi) < 1e-6
        # panda_link0 sits 0.4 m above the base frame
        assert np.allclose(pose["panda_link0"]["position"], [x[0], x[1], 0.4], atol=1e-6)
        assert "panda_grasptarget" in pose and len(pose) == 18
    bad = subprocess.run([sys.executable, "-m", "wbmpc_sim.fk_reference"], input=b'{"robot": "/nope.toml", "states": []}',
                         capture_output=True, cwd=SIM_DIR)
    assert bad.returncode == 2 and b"/nope.toml" in bad.stderr


def test_omni_base_follows_its_body_twist(tmp_path, robot_path):
    from wbmpc_sim.config import load_robot, load_world
    from wbmpc_sim.physics import Sim

    text = robot_path.read_text()
    start = text.index("[base]")
    end = text.index("[end_effector]")
    omni = text[:start] + '[base]\nkind = "omni"\n\n' + text[end:]
    omni = omni.replace('urdf = "panda_diffdrive.urdf"', f'urdf = "{robot_path.parent / "panda_diffdrive.urdf"}"')
    f = tmp_path / "omni.toml"
    f.write_text(omni)
    sim = Sim(load_robot(f), load_world(SIM_DIR / "worlds" / "empty.toml"))
    assert sim.nu == 10
    x = [0.0, 0.0, 0.0] + SEED
    sim.reset(x)
    # body twist (vx, vy, omega) = (0.3, 0.2, 0.25) for 2 s: an arc; integrate the same twist exactly
    st = None
    for _ in range(200):
        st = sim.step([0.3, 0.2, 0.25] + [0.0] * 7, x)
    th = 0.25 * 2.0
    # closed form of a constant body twist
    vx, vy, w = 0.3, 0.2, 0.25
    ex = (vx * math.sin(th) + vy * (math.cos(th) - 1)) / w
    ey = (vx * (1 - math.cos(th)) + vy * math.sin(th)) / w
    assert abs(st["x"][2] - th) < 0.01, st["x"][:3]
    assert abs(st["x"][0] - ex) < 0.01 and abs(st["x"][1] - ey) < 0.01, (st["x"][:3], ex, ey)
    assert np.max(np.abs(np.array(st["x"][3:]) - SEED)) < 0.01
    sim.close()
