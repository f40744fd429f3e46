"""The door world physically: the closer, the grasp, a hand-scripted opening; frames and footprints vs geometry."""
import math

import numpy as np
import pytest

from scripted import ArmIk, offset_along_z, track
from wbmpc_sim.config import ConfigError, load_world
from wbmpc_sim.physics import compose, invert

# a base pose beside the doorway on the latch side, out of the leaf's swing (leaf radius 0.975 m about the hinge)
BASE = [0.72, 0.68, -0.35]
SEED = [-0.5, -0.785, 0.0, -2.356, 0.0, 1.571, -0.8]


def _hold(sim, x, ticks, gripper="hold"):
    states = []
    for k in range(ticks):
        states.append(sim.step([0.0] * 9, x, gripper if k == 0 else "hold"))
    return states


def test_door_closes_by_itself_from_60_degrees_without_overshoot(make_sim):
    sim = make_sim("door")
    x = [-1.0, 0.0, 0.0] + SEED  # robot well away from the door
    sim.reset(x, {"door/hinge": math.radians(60)})
    angles = [s["world_joints"]["door/hinge"] for s in _hold(sim, x, 800)]
    assert angles[0] < math.radians(60)  # it starts closing at once
    assert min(angles) > -0.002, f"overshot past closed to {min(angles):.4f} rad"
    assert all(b <= a + 1e-6 for a, b in zip(angles, angles[1:])), "not monotonic: the closer oscillates"
    t_closed = next(i for i, a in enumerate(angles) if a < math.radians(1.0)) * 0.01
    print(f"door: 60 deg -> 1 deg in {t_closed:.2f} s; after 8 s at {math.degrees(angles[-1]):.3f} deg")
    assert t_closed < 6.0
    assert abs(angles[-1]) < math.radians(0.2)


def test_spring_alone_would_oscillate(make_sim, tmp_path, world_path):
    """The damper matters: without it the same door swings past closed (guards the closer implementation)."""
    text = world_path("door").read_text().replace("closer_damping_nms_per_rad = 13.0", "closer_damping_nms_per_rad = 0.5")
    f = tmp_path / "springy.toml"
    f.write_text(text)
    sim = make_sim(world_file=f)
    x = [-1.0, 0.0, 0.0] + SEED
    sim.reset(x, {"door/hinge": math.radians(60)})
    angles = [s["world_joints"]["door/hinge"] for s in _hold(sim, x, 300)]
    assert min(angles) < -0.05


def _grasp_at(sim, ik, angle):
    """Reset with the arm 10 cm before the handle at a door angle, move in, close: returns the last state."""
    d = sim.world.door
    hp, hq = d.world_from_handle(angle)
    pre = offset_along_z(hp, hq, -0.10)
    q = ik.solve(BASE, SEED, pre, hq, iters=300)
    assert ik.error(BASE, q, pre, hq)[0] < 0.01
    st = sim.reset(BASE + [float(v) for v in q], {"door/hinge": angle})
    for k in range(100):
        st = track(sim, ik, st, offset_along_z(hp, hq, -0.10 + 0.10 * min(1.0, k / 70)), hq)
    assert sim.handle_distance() < sim.world.door.grasp_tolerance_m
    assert not st["grasped"]
    for k in range(60):
        st = track(sim, ik, st, hp, hq, gripper="close" if k == 0 else "hold")
    return st


def _open_to(sim, ik, st, angle, ticks):
    """Pull the grasped handle along its arc to `angle` over `ticks`, the base parked; checks contacts each tick."""
    d = sim.world.door
    frames = sim.frames()
    grasp = compose(*invert(frames["door/handle"]["position"], frames["door/handle"]["quaternion_xyzw"]),
                    *sim.ee_pose())
    start = st["world_joints"]["door/hinge"]
    for k in range(ticks + 100):
        target = start + (angle - start) * min(1.0, k / ticks)
        st = track(sim, ik, st, *compose(*d.world_from_handle(target), *grasp))
        assert st["grasped"], f"lost the handle at tick {k}"
        unintended = [c for c in st["contacts"] if c["robot_link"] not in ("panda_leftfinger", "panda_rightfinger")]
        assert not unintended, unintended
    return st


def test_grasp_holds_the_door_against_the_closer(make_sim):
    sim = make_sim("door")
    ik = ArmIk(sim, rest=SEED)
    st = _grasp_at(sim, ik, 0.0)
    assert st["grasped"]
    fingers = {c["robot_link"] for c in st["contacts"] if c["other"] == "door/handle"}
    assert fingers == {"panda_leftfinger", "panda_rightfinger"}, st["contacts"]
    assert 0.003 < max(st["gripper_m"]) < 0.03  # the fingers closed visibly, on the bar
    st = _open_to(sim, ik, st, 0.5, 300)
    held = st["world_joints"]["door/hinge"]
    assert held > 0.45
    # hold the arm still for 3 s: the closer pulls (about 4 N m) but the door stays where the hand holds it
    angles = [s["world_joints"]["door/hinge"] for s in _hold(sim, st["x"], 300)]
    assert all(abs(a - held) < 0.01 for a in angles), (held, min(angles), max(angles))
    ik.close()


def test_grasp_far_from_the_handle_does_not_grasp(make_sim):
    sim = make_sim("door")
    x = [0.0, 0.0, 0.0] + SEED
    sim.reset(x)
    states = _hold(sim, x, 80, gripper="close")
    assert not any(s["grasped"] for s in states)
    assert max(states[-1]["gripper_m"]) < 0.002  # the fingers closed on nothing


def test_the_fingers_report_moving_then_at_rest_and_a_held_handle(make_sim):
    """The state's "gripper" is "closing" while the fingers move and "closed" once they stop on the bar; the handle
    is held; opening lets go at once and reports "opening" until the fingers are open again."""
    sim = make_sim("door")
    ik = ArmIk(sim, rest=SEED)
    d = sim.world.door
    hp, hq = d.world_from_handle(0.0)
    st = _grasp_at(sim, ik, 0.0)  # closes at its first tick, then 0.59 s
    assert st["gripper"] == "closed" and st["grasped"]
    states = [track(sim, ik, st, hp, hq, gripper="open")]
    for _ in range(100):
        states.append(track(sim, ik, states[-1], hp, hq))
    assert not states[0]["grasped"], "opening releases the handle at once"
    kinds = [s["gripper"] for s in states]
    assert kinds[0] == "opening" and kinds[-1] == "open", kinds
    opened_at = kinds.index("open")
    assert 3 <= opened_at < 80, kinds
    assert min(states[opened_at]["gripper_m"]) > 0.035  # at rest because open, not stuck
    ik.close()


def test_closing_on_nothing_holds_nothing_but_the_fingers_come_to_rest(make_sim):
    sim = make_sim("door")
    x = [0.0, 0.0, 0.0] + SEED
    sim.reset(x)
    states = _hold(sim, x, 80, gripper="close")
    kinds = [s["gripper"] for s in states]
    assert kinds[0] == "closing" and kinds[-1] == "closed", kinds
    assert not any(s["grasped"] for s in states)


def test_hand_scripted_opening_then_self_closing(make_sim):
    sim = make_sim("door")
    ik = ArmIk(sim, rest=SEED)
    st = _grasp_at(sim, ik, 0.0)
    assert st["grasped"]
    st = _open_to(sim, ik, st, 0.6, 500)
    opened = st["world_joints"]["door/hinge"]
    assert opened > 0.55, opened
    assert np.allclose(st["x"][:3], BASE, atol=0.02), st["x"][:3]  # the base was not dragged along
    st = sim.step([0.0] * 9, st["x"], "open")
    assert not st["grasped"]
    angles = [s["world_joints"]["door/hinge"] for s in _hold(sim, st["x"], 800)]
    assert min(angles) > -0.002
    assert angles[-1] < math.radians(0.5), angles[-1]
    ik.close()


@pytest.mark.parametrize("opens", ["ccw", "cw"])
def test_physics_frames_match_the_geometry(make_sim, tmp_path, world_path, opens):
    f = tmp_path / "door.toml"
    f.write_text(world_path("door").read_text().replace('opens = "ccw"', f'opens = "{opens}"')
                 .replace("hinge_xy_m = [1.5, -0.49]", "hinge_xy_m = [2.5, 0.3]"))
    sim = make_sim(world_file=f)
    d = sim.world.door
    for angle in (0.0, 0.4, 1.2):
        sim.reset([-1.0, 0.0, 0.0] + SEED, {"door/hinge": angle})
        fr = sim.frames()
        p, q = d.world_from_handle(angle)
        assert np.allclose(fr["door/handle"]["position"], p, atol=1e-6)
        # same rotation: |<q1, q2>| = 1
        assert abs(np.dot(fr["door/handle"]["quaternion_xyzw"], q)) > 1 - 1e-6
        hinge_p, hinge_yaw = d.world_from_hinge(angle)
        assert np.allclose(fr["door/hinge"]["position"], hinge_p, atol=1e-6)
        # the leaf's bounding box from pybullet matches the footprint box of world/door.rs / config
        lo, hi = sim.c.getAABB(sim.door, 0)
        centre = d.world_point(angle, d.leaf_center_in_hinge())
        c, s = abs(math.cos(hinge_yaw)), abs(math.sin(hinge_yaw))
        half = (0.5 * d.width_m * c + 0.5 * d.thickness_m * s, 0.5 * d.width_m * s + 0.5 * d.thickness_m * c)
        margin = 0.03  # Bullet pads AABBs by its collision margin
        for i in range(2):
            assert lo[i] <= centre[i] - half[i] + 1e-6 and lo[i] >= centre[i] - half[i] - margin
            assert hi[i] >= centre[i] + half[i] - 1e-6 and hi[i] <= centre[i] + half[i] + margin


def test_world_files_are_validated(tmp_path, world_path):
    for name in ("empty", "obstacles", "door"):
        assert load_world(world_path(name)).name == name
    cases = [
        ("gap_m = 0.005", "gap_m = 0.005\ncolour = 1", "door.colour"),
        ("width_m = 0.97", "width_m = -1.0", "door.width_m"),
        ('opens = "ccw"', 'opens = "left"', "door.opens"),
        ("handle_offset_m = 0.09", "handle_offset_m = 2.0", "door.handle_offset_m"),
        ("format = 1", "format = 7", "format"),
    ]
    for old, new, needle in cases:
        f = tmp_path / "w.toml"
        f.write_text(world_path("door").read_text().replace(old, new))
        with pytest.raises(ConfigError, match=needle.replace(".", r"\.")) as e:
            load_world(f)
        assert str(f) in str(e.value)


def test_obstacles_are_solid(make_sim):
    sim = make_sim("obstacles")
    x = [1.0, -0.1, 0.0] + SEED  # drive straight at the pillar at (2.6, -0.1)
    sim.reset(x)
    hit = False
    for _ in range(300):
        st = sim.step([5.0, 5.0] + [0.0] * 7, x[:3] + SEED)
        hit = hit or any(c["other"] == "pillar" for c in st["contacts"])
    assert hit
    assert st["x"][0] < 2.6 - 0.15 - 0.29 + 0.02  # stopped at the pillar (radius 0.15, chassis front 0.3)


def test_the_base_fits_through_the_open_doorway(make_sim, tmp_path, world_path):
    """Door held wide open (no closer): drive straight through the doorway centre without touching anything."""
    f = tmp_path / "open.toml"
    f.write_text(world_path("door").read_text().replace("closer_stiffness_nm_per_rad = 8.0",
                                                        "closer_stiffness_nm_per_rad = 0.0"))
    sim = make_sim(world_file=f)
    doorway_y = -0.49 + 0.98 / 2
    x = [0.2, doorway_y, 0.0, 0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
    st = sim.reset(x, {"door/hinge": math.pi / 2})
    for k in range(500):
        v = 5.0 * min(1.0, k / 50)  # ramp up (a 0 -> 5 rad/s step makes the unevenly loaded wheels slip)
        st = sim.step([v, v] + [0.0] * 7, st["x"][:3] + x[3:])
        assert not st["contacts"], st["contacts"]
    assert st["x"][0] > 1.5 + 0.12 + 0.4, st["x"]  # the whole chassis is past the wall
    assert abs(st["x"][1] - doorway_y) < 0.01


def test_door_can_start_ajar_and_the_closer_shuts_it(make_sim, tmp_path, world_path):
    """`door.initial_angle_rad`: the door starts there (at construction and on a reset without world joints),
    an explicit reset angle still wins, and the self-closing door shuts from it without overshoot."""
    ajar = math.radians(4.0)
    text = world_path("door").read_text()
    assert "initial_angle_rad = 0.0" in text
    f = tmp_path / "ajar.toml"
    f.write_text(text.replace("initial_angle_rad = 0.0", f"initial_angle_rad = {ajar!r}"))
    assert load_world(f).door.initial_angle_rad == ajar
    sim = make_sim(world_file=f)
    assert abs(sim.door_angle() - ajar) < 1e-9
    x = [-1.0, 0.0, 0.0] + SEED  # robot well away from the door
    st = sim.reset(x)
    assert abs(st["world_joints"]["door/hinge"] - ajar) < 1e-9
    assert abs(sim.reset(x, {"door/hinge": 0.3})["world_joints"]["door/hinge"] - 0.3) < 1e-9
    sim.reset(x)
    angles = [s["world_joints"]["door/hinge"] for s in _hold(sim, x, 600)]
    assert all(b <= a + 1e-6 for a, b in zip(angles, angles[1:])), "not monotonic: the closer oscillates"
    assert min(angles) > -0.002, f"overshot past closed to {min(angles):.4f} rad"
    t_shut = next(i for i, a in enumerate(angles) if a < math.radians(0.2)) * 0.01
    print(f"door: {math.degrees(ajar):.1f} deg -> 0.2 deg in {t_shut:.2f} s")
    assert t_shut < 5.0  # shut well before the behaviour's EE reaches the handle (grasp stage: 8 s)
    # the default world starts closed
    assert load_world(world_path("door")).door.initial_angle_rad == 0.0
    no_key = tmp_path / "no_key.toml"
    no_key.write_text(text.replace("initial_angle_rad = 0.0", ""))
    assert load_world(no_key).door.initial_angle_rad == 0.0


@pytest.mark.parametrize("value, needle", [("nan", "finite"), ("inf", "finite"), ("1.95", r"\[-0\.1, 1\.9\]"),
                                           ("-0.2", "within angle_limits_rad"), ('"ajar"', "wrong type")])
def test_bad_initial_door_angle_is_one_clear_error(tmp_path, world_path, value, needle):
    f = tmp_path / "w.toml"
    f.write_text(world_path("door").read_text().replace("initial_angle_rad = 0.0", f"initial_angle_rad = {value}"))
    with pytest.raises(ConfigError, match=needle) as e:
        load_world(f)
    assert "door.initial_angle_rad" in str(e.value) and str(f) in str(e.value)
