"""Every robot file in sim/robots/ in the simulator: the arm holds still under its gains, casters and wheels are
found, the omni base runs through the real server, and the robot file rules the simulator shares with the engine."""
import math
import sys

import pytest

from wbmpc_sim.client import SIM_DIR, Client
from wbmpc_sim.config import ConfigError, load_robot, load_world

ROBOTS = sorted((SIM_DIR / "robots").glob("*.toml"))
EMPTY = SIM_DIR / "worlds" / "empty.toml"
# the Panda's hand-tuned gains (panda-diffdrive.toml), which used to be the simulator's constants for every arm
PANDA_KP = [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0]
PANDA_KD = [50.0, 50.0, 50.0, 50.0, 15.0, 10.0, 4.0]


def test_the_shipped_robots():
    assert [p.stem for p in ROBOTS] == ["panda-diffdrive", "panda-omni", "xarm6-diffdrive"]


def hold_drift(robot, seconds=3.0):
    """EE drift (m) and the fastest joint (rad/s) while the arm is commanded to hold its ready pose."""
    from wbmpc_sim.physics import Sim

    sim = Sim(robot, load_world(EMPTY))
    try:
        x = [0.0, 0.0, 0.0] + robot.ready_pose
        sim.reset(x)
        p0, _ = sim.ee_pose()
        qd_max = 0.0
        for _ in range(round(seconds / 0.01)):
            st = sim.step([0.0] * sim.nu, x)
            qd_max = max(qd_max, max(abs(v) for v in st["qd"]))
        p1, _ = sim.ee_pose()
        return math.dist(p0, p1), qd_max
    finally:
        sim.close()


@pytest.mark.parametrize("path", ROBOTS, ids=lambda p: p.stem)
def test_every_robot_holds_still_within_a_millimetre_for_3_s(path):
    drift, qd = hold_drift(load_robot(path))
    assert drift <= 1e-3 and qd < 0.01, (drift, qd)


@pytest.mark.parametrize("path", ROBOTS, ids=lambda p: p.stem)
def test_derived_gains_hold_every_arm(path):
    robot = load_robot(path)
    robot.arm_kp = robot.arm_kd = None
    drift, qd = hold_drift(robot)
    assert drift <= 1e-3 and qd < 0.01, (drift, qd)


def test_panda_gains_on_the_xarm_wrist_oscillate():
    """What broke: fixed Panda gains on a lighter wrist (Kd dt / I > 2 on joint 6) shake it at the step rate."""
    robot = load_robot(SIM_DIR / "robots" / "xarm6-diffdrive.toml")
    robot.arm_kp, robot.arm_kd = PANDA_KP[:6], PANDA_KD[:6]
    drift, qd = hold_drift(robot, 1.0)
    assert drift > 5e-3 and qd > 5.0, (drift, qd)


def test_derived_gains_are_critically_damped_at_the_step():
    from wbmpc_sim.physics import ARM_OMEGA_DT, DT_PHYSICS, Sim

    sim = Sim(load_robot(SIM_DIR / "robots" / "xarm6-diffdrive.toml"), load_world(EMPTY))
    try:
        assert sim.gains_source == "derived"
        for inertia, kp, kd in zip(sim.arm_inertia, sim._kp, sim._kd):
            assert kd * DT_PHYSICS / inertia == pytest.approx(2 * ARM_OMEGA_DT)
            assert kd * kd / (4 * kp * inertia) == pytest.approx(1.0)
        # the wrist joint carries only the gripper: far lighter than the shoulder
        assert sim.arm_inertia[5] < 0.01 * sim.arm_inertia[1]
    finally:
        sim.close()


@pytest.mark.parametrize("path", ROBOTS, ids=lambda p: p.stem)
def test_casters_come_from_the_geometry(path):
    from wbmpc_sim.physics import Sim

    sim = Sim(load_robot(path), load_world(EMPTY))
    try:
        assert [sim.robot_links[k] for k in sim.casters] == ["front_caster_link", "rear_caster_link"]
    finally:
        sim.close()


@pytest.mark.parametrize("path", ROBOTS, ids=lambda p: p.stem)
def test_the_gripper_closes_and_opens_to_the_robot_files_values(path):
    from wbmpc_sim.physics import Sim

    robot = load_robot(path)
    sim = Sim(robot, load_world(EMPTY))
    try:
        x = [0.0, 0.0, 0.0] + robot.ready_pose
        sim.reset(x)
        for command, want in (("close", robot.gripper_closed), ("open", robot.gripper_open)):
            st = sim.step([0.0] * sim.nu, x, command)
            for _ in range(100):
                st = sim.step([0.0] * sim.nu, x)
            assert len(st["gripper_m"]) == len(robot.gripper_joints)
            assert all(abs(v - want) < 0.005 for v in st["gripper_m"]), (command, st["gripper_m"])
    finally:
        sim.close()


def test_omni_base_through_the_real_server():
    """The omni robot file as the robot file's comment says (no wheel keys) starts the server (its hello used to
    carry an infinite wheel speed, which JSON cannot say) and strafes sideways."""
    robot = SIM_DIR / "robots" / "panda-omni.toml"
    ready = load_robot(robot).ready_pose
    with Client(robot, EMPTY) as c:
        h = c.hello
        assert h["base"]["kind"] == "omni" and h["base"]["wheel_speed_max_radps"] is None
        assert h["nu"] == 10 and h["base"]["free_wheels"] == ["left_wheel_link", "right_wheel_link"]
        x = [0.0, 0.0, 0.0] + ready
        c.call({"op": "reset", "x": x})
        st = None
        for _ in range(100):  # vy = 0.4 m/s for 1 s
            st = c.call({"op": "step", "u": [0.0, 0.4, 0.0] + [0.0] * 7, "x_ref": x})
        bx, by, th = st["x"][:3]
        assert abs(by - 0.4) < 0.01 and abs(bx) < 0.005 and abs(th) < 0.005, st["x"][:3]
        assert max(abs(a - b) for a, b in zip(st["x"][3:], ready)) < 0.01


def test_shipped_xarm_urdf_is_what_compose_writes(tmp_path):
    import pybullet_data

    from wbmpc_sim.compose import main

    robots = SIM_DIR / "robots"
    out = robots / "composed_check.urdf"  # beside the shipped file: mesh paths are relative to the output
    try:
        assert main(["--base", str(robots / "panda_diffdrive.urdf"), "--base-links",
                     "base_link,left_wheel_link,right_wheel_link,front_caster_link,rear_caster_link",
                     "--arm", f"{pybullet_data.getDataPath()}/xarm/xarm6_with_gripper.urdf",
                     "--arm-root", "link_base", "--mount-xyz", "0", "0", "0.4", "--name", "xarm6_diffdrive",
                     "-o", str(out)]) == 0
        assert out.read_text() == (robots / "xarm6_diffdrive.urdf").read_text()
    finally:
        out.unlink(missing_ok=True)


def test_meshes_resolve_against_pybullet_data_or_fail_by_name(tmp_path):
    from wbmpc_sim.physics import resolve_meshes

    text = '<robot><link name="a"><visual><geometry><mesh filename="package://xarm/xarm_gripper/meshes/base_link.STL"/>' \
           '</geometry></visual></link></robot>'
    resolved = resolve_meshes(text, tmp_path)
    assert "package://" not in resolved and "pybullet_data/xarm/xarm_gripper/meshes/base_link.STL" in resolved
    with pytest.raises(ValueError, match="mesh 'package://nowhere/x.stl' is not at"):
        resolve_meshes(text.replace("xarm/xarm_gripper/meshes/base_link.STL", "nowhere/x.stl"), tmp_path)


def test_a_link_without_inertial_is_refused_with_the_engines_message(tmp_path):
    robots = SIM_DIR / "robots"
    urdf = (robots / "panda_diffdrive.urdf").read_text()
    start = urdf.index('<link name="panda_link8">')
    end = urdf.index("</link>", start) + len("</link>")
    (tmp_path / "r.urdf").write_text(urdf[:start] + '<link name="panda_link8"/>' + urdf[end:])
    toml = (robots / "panda-diffdrive.toml").read_text().replace('urdf = "panda_diffdrive.urdf"', 'urdf = "r.urdf"')
    (tmp_path / "r.toml").write_text(toml)
    with pytest.raises(ConfigError) as e:
        load_robot(tmp_path / "r.toml")
    # the same words as engine/core/src/model/urdf.rs (inertial_message)
    assert str(e.value) == (f"failed to load robot '{tmp_path / 'r.urdf'}': link 'panda_link8' has no <inertial> "
                            "(pybullet would give it 1 kg, the engine 0 kg); fix: add one, with <mass value=\"0\"/> "
                            "for a frame without mass")


def test_sim_gains_need_one_value_per_arm_joint(tmp_path):
    robots = SIM_DIR / "robots"
    toml = (robots / "panda-diffdrive.toml").read_text().replace(
        'urdf = "panda_diffdrive.urdf"', f'urdf = "{robots / "panda_diffdrive.urdf"}"')
    (tmp_path / "r.toml").write_text(toml.replace("arm_kp = [600.0, ", "arm_kp = ["))
    with pytest.raises(ConfigError, match=r"field 'sim.arm_kp' has 6 values, expected 7"):
        load_robot(tmp_path / "r.toml")


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
