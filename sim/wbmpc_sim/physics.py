"""The pybullet side of the control stack: robot + world bodies, the 1 kHz joint controllers, the door closer,
grasp constraint, contacts, external forces and camera frames.

Import this only after protecting stdout (see server.py): Bullet's C++ layer prints there.
"""
from __future__ import annotations

import base64
import math
import os
import re
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from importlib.metadata import version as _pkg_version

import numpy as np
import pybullet as pb
from pybullet_utils.bullet_client import BulletClient

from .config import DOOR_HINGE, RobotFile, World

DT_PHYSICS = 0.001
SUBSTEPS_PER_COMMAND = 10
# Arm joint controller at 1 kHz: torque = gravity/Coriolis compensation + Kp (q_ref - q) + Kd (qd_ref - qd), clipped
# to the URDF effort. Explicit torques keep the arm compliant: pybullet's POSITION_CONTROL motors are velocity-level
# constraints that push with full effort against any reference the grasp constraint does not allow.
# Gains come from the robot file ([sim] arm_kp, arm_kd) or, by default, from the arm's inertia: with I_i the diagonal
# of the joint-space mass matrix at the ready pose, Kp = I w^2 and Kd = 2 I w (critically damped) at w dt = ARM_OMEGA_DT.
# The damping step Kd dt / I = 2 w dt = 0.1 stays far below the explicit-step limit 2, which a light wrist under
# fixed gains (Kd dt / I > 2) violates: it oscillates at the step rate.
ARM_OMEGA_DT = 0.05
ARM_INERTIA_MIN = 1e-4  # kg m^2: a joint that moves (almost) nothing still gets a usable gain
CASTER_FLOOR_M = 0.01  # a link rigidly fixed to the base whose collision shape reaches this close to the floor
# Wheels: a servo on the integrated commanded wheel angle with the commanded speed as feedforward, like a real wheel
# drive's position loop. A pure velocity motor lets the base creep under the arm's reaction torques (measured 1.6 cm
# and 2 degrees during a 4 s reach). The reference stays within WHEEL_WINDUP_RAD of the wheel (anti-windup when
# blocked or slipping).
WHEEL_POSITION_GAIN = 0.1
WHEEL_VELOCITY_GAIN = 1.0
WHEEL_WINDUP_RAD = 0.3
OMNI_TWIST_MAX = 5.0  # m/s and rad/s: far beyond any mobile base; refuses garbage
CONTACT_DISTANCE_M = 5e-4  # contact points farther apart than this (and carrying no force) are not reported
GRASP_WINDOW_S = 0.6  # after a close command, grasp as soon as the EE is within tolerance for this long
GRASP_MAX_FORCE_N = 2000.0
# The fingers are at rest once every one moves slower than this (m/s or rad/s) for FINGER_REST_S after a command:
# at their target, or stopped on what they close on. The engine's `gripper_open()` / `gripper_closed()` wait for it.
FINGER_REST_SPEED = 0.005
FINGER_REST_S = 0.02
# slack on command validation: references may sit this far outside a limit (the engine's plan starts at
# a measured state, which the engine accepts up to JOINT_LIMIT_TOLERANCE_RAD past a soft limit; the
# engine passes that value at start, this is the default for Python callers)
POSITION_SLACK_RAD = 0.05
VELOCITY_SLACK = 0.01


def pybullet_version() -> str:
    return _pkg_version("pybullet")


def default_arm_gains(inertia: list[float]) -> tuple[list[float], list[float]]:
    """Kp = I w^2, Kd = 2 I w at w = ARM_OMEGA_DT / DT_PHYSICS, per joint (see ARM_OMEGA_DT)."""
    w = ARM_OMEGA_DT / DT_PHYSICS
    return [i * w * w for i in inertia], [2.0 * i * w for i in inertia]


def resolve_meshes(urdf_text: str, urdf_dir: Path) -> str:
    """Mesh references as absolute paths: `package://P/rest` as P/rest under the URDF's folder, else under
    pybullet_data (pybullet itself only looks next to the URDF); a relative path from the URDF's folder. A mesh found
    nowhere is an error naming it."""
    import pybullet_data

    roots = [Path(urdf_dir), Path(pybullet_data.getDataPath())]

    def one(m: re.Match) -> str:
        ref = m.group(2)
        if ref.startswith("package://"):
            rel = ref[len("package://"):]
            candidates = [root / rel for root in roots]
        else:
            candidates = [Path(urdf_dir) / ref]
        for p in candidates:
            if p.is_file():
                return f'{m.group(1)}"{p.resolve()}"'
        raise ValueError(f"mesh '{ref}' is not at {' or '.join(str(p) for p in candidates)}")

    return re.sub(r'(<mesh\b[^>]*?\bfilename\s*=\s*)"([^"]+)"', one, urdf_text)


def load_robot_urdf(client, urdf: Path, **kw) -> int:
    """loadURDF of a robot file's URDF with its package:// meshes resolved (resolve_meshes)."""
    text = resolve_meshes(Path(urdf).read_text(), Path(urdf).parent)
    fd, path = tempfile.mkstemp(prefix="wbmpc_robot_", suffix=".urdf")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        return client.loadURDF(path, **kw)
    finally:
        os.unlink(path)


class CommandError(Exception):
    """A command the sim refuses (state unchanged)."""


# ---------------------------------------------------------------- small rigid-transform helpers (exact doubles)


def quat_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def quat_conj(q):
    return (-q[0], -q[1], -q[2], q[3])


def quat_rotate(q, v):
    qv = (v[0], v[1], v[2], 0.0)
    r = quat_mul(quat_mul(q, qv), quat_conj(q))
    return (r[0], r[1], r[2])


def yaw_quat(yaw):
    return (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))


def quat_from_matrix(m):
    """xyzw from a proper rotation matrix given as rows."""
    tr = m[0][0] + m[1][1] + m[2][2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        return ((m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s, 0.25 * s)
    if m[0][0] > m[1][1] and m[0][0] > m[2][2]:
        s = math.sqrt(1.0 + m[0][0] - m[1][1] - m[2][2]) * 2
        return (0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s, (m[2][1] - m[1][2]) / s)
    if m[1][1] > m[2][2]:
        s = math.sqrt(1.0 + m[1][1] - m[0][0] - m[2][2]) * 2
        return ((m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s, (m[0][2] - m[2][0]) / s)
    s = math.sqrt(1.0 + m[2][2] - m[0][0] - m[1][1]) * 2
    return ((m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s, (m[1][0] - m[0][1]) / s)


def compose(pa, qa, pb_, qb):
    """(pa, qa) * (pb, qb)"""
    r = quat_rotate(qa, pb_)
    return (pa[0] + r[0], pa[1] + r[1], pa[2] + r[2]), quat_mul(qa, qb)


def invert(p, q):
    qi = quat_conj(q)
    r = quat_rotate(qi, p)
    return (-r[0], -r[1], -r[2]), qi


def yaw_of(q):
    x = quat_rotate(q, (1.0, 0.0, 0.0))
    return math.atan2(x[1], x[0])


# ---------------------------------------------------------------- door URDF (generated from the world file)


def rpy_from_rows(m):
    """URDF rpy (R = Rz(yaw) Ry(pitch) Rx(roll)) of a rotation matrix, gimbal lock included."""
    if abs(m[2][0]) < 1.0 - 1e-12:
        return math.atan2(m[2][1], m[2][2]), math.asin(-m[2][0]), math.atan2(m[1][0], m[0][0])
    # cos(pitch) = 0: only roll - yaw (or roll + yaw) is defined; take yaw = 0
    pitch = -math.copysign(math.pi / 2, m[2][0])
    return math.atan2(-m[1][2], m[1][1]), pitch, 0.0


def _box_inertia(m, sx, sy, sz):
    return m * (sy * sy + sz * sz) / 12, m * (sx * sx + sz * sz) / 12, m * (sx * sx + sy * sy) / 12


def door_urdf(world: World) -> str:
    d = world.door
    s = d.sign
    lx, ly, lz = d.leaf_center_in_hinge()
    ixx, iyy, izz = _box_inertia(d.leaf_mass_kg, d.width_m, d.thickness_m, d.height_m)
    hx, hy, hz = d.hinge_from_handle_position()
    # handle link frame = grasp frame: rpy of hinge_from_handle rotation
    m = d.hinge_from_handle_rotation()
    roll, pitch, yaw = rpy_from_rows(m)
    r, L, so = d.handle_radius_m, d.handle_length_m, d.handle_standoff_m
    lo, hi = d.angle_limits_rad
    cr, cg, cb, ca = d.color_rgba
    standoffs = ""
    for sign_x in (-1.0, 1.0):
        standoffs += f"""
      <visual><origin xyz="{sign_x * (0.5 * L - r)} 0 {0.5 * so}"/><geometry><box size="{2 * r} {2 * r} {so}"/></geometry>
        <material name="metal"/></visual>
      <collision><origin xyz="{sign_x * (0.5 * L - r)} 0 {0.5 * so}"/><geometry><box size="{2 * r} {2 * r} {so}"/></geometry></collision>"""
    return f"""<?xml version="1.0"?>
<robot name="door">
  <material name="leaf"><color rgba="{cr} {cg} {cb} {ca}"/></material>
  <material name="metal"><color rgba="0.75 0.75 0.78 1"/></material>
  <link name="frame">
    <inertial><origin xyz="0 0 0"/><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
  <link name="leaf">
    <inertial><origin xyz="{lx} {ly} {lz}"/><mass value="{d.leaf_mass_kg}"/>
      <inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/></inertial>
    <visual><origin xyz="{lx} {ly} {lz}"/><geometry><box size="{d.width_m} {d.thickness_m} {d.height_m}"/></geometry>
      <material name="leaf"/></visual>
    <collision><origin xyz="{lx} {ly} {lz}"/><geometry><box size="{d.width_m} {d.thickness_m} {d.height_m}"/></geometry></collision>
  </link>
  <joint name="hinge" type="revolute">
    <parent link="frame"/><child link="leaf"/><origin xyz="0 0 0"/><axis xyz="0 0 {s}"/>
    <limit lower="{lo}" upper="{hi}" effort="1000" velocity="10"/>
  </joint>
  <link name="handle">
    <inertial><origin xyz="0 0 0"/><mass value="0.3"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="{r}" length="{L}"/></geometry>
      <material name="metal"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="{r}" length="{L}"/></geometry></collision>{standoffs}
  </link>
  <joint name="handle_mount" type="fixed">
    <parent link="leaf"/><child link="handle"/><origin xyz="{hx} {hy} {hz}" rpy="{roll} {pitch} {yaw}"/>
  </joint>
</robot>
"""


# ---------------------------------------------------------------- the simulator


@dataclass
class JointRow:
    name: str
    index: int
    lower: float
    upper: float
    velocity: float
    effort: float

    def describe(self) -> dict:
        return {"name": self.name, "lower": self.lower, "upper": self.upper, "velocity": self.velocity,
                "effort": self.effort}


class Sim:
    """One pybullet world with the robot in it. All methods are deterministic given the same call sequence."""

    def __init__(self, robot: RobotFile, world: World, gui: bool = False, realtime: bool = False,
                 limit_tolerance_rad: float | None = None):
        if limit_tolerance_rad is not None and not (math.isfinite(limit_tolerance_rad) and limit_tolerance_rad >= 0):
            raise ValueError(f"--limit-tolerance-rad {limit_tolerance_rad} must be finite and >= 0")
        self.limit_tolerance_rad = POSITION_SLACK_RAD if limit_tolerance_rad is None else limit_tolerance_rad
        self.robot_file = robot
        self.world = world
        self.realtime = realtime
        self.c = BulletClient(connection_mode=pb.GUI if gui else pb.DIRECT)
        c = self.c
        c.setPhysicsEngineParameter(fixedTimeStep=DT_PHYSICS, numSubSteps=0, deterministicOverlappingPairs=1)
        c.setGravity(0, 0, -9.81)
        self.t = 0.0
        self._steps = 0
        self.names: dict[int, str] = {}  # body id -> object name for contacts
        self.link_names: dict[tuple[int, int], str] = {}
        self._build_world()
        self._build_robot()
        self._pending_forces: list[list] = []  # [link_index, force, steps_left]
        self._grasp_constraint = None
        self._grasp_window_steps = 0
        self._gripper_target = robot.gripper_open
        self._finger_rest_steps = 0  # physics steps the fingers have been at rest since the last command
        self._wall_clock = None

    # ---- construction

    def _static_box(self, name, center, half, yaw, rgba):
        c = self.c
        col = c.createCollisionShape(pb.GEOM_BOX, halfExtents=half)
        vis = c.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=rgba)
        body = c.createMultiBody(0, col, vis, basePosition=center, baseOrientation=yaw_quat(yaw))
        self.names[body] = name
        return body

    def _build_world(self):
        c, w = self.c, self.world
        plane = c.createCollisionShape(pb.GEOM_PLANE)
        self.floor = c.createMultiBody(0, plane)
        c.changeDynamics(self.floor, -1, lateralFriction=w.floor_friction)
        self.names[self.floor] = "floor"
        for b in w.boxes:
            sx, sy, sz = b["size_m"]
            x, y = b["center_xy_m"]
            self._static_box(b["name"], (x, y, 0.5 * sz), (0.5 * sx, 0.5 * sy, 0.5 * sz), b["yaw_rad"],
                             b["color_rgba"])
        for cy in w.cylinders:
            x, y = cy["center_xy_m"]
            col = c.createCollisionShape(pb.GEOM_CYLINDER, radius=cy["radius_m"], height=cy["height_m"])
            vis = c.createVisualShape(pb.GEOM_CYLINDER, radius=cy["radius_m"], length=cy["height_m"],
                                      rgbaColor=cy["color_rgba"])
            body = c.createMultiBody(0, col, vis, basePosition=(x, y, 0.5 * cy["height_m"]))
            self.names[body] = cy["name"]
        self.door = None
        d = w.door
        if d is None:
            return
        s = d.sign
        e0, e1 = d.wall_extent_m
        wt, wh = d.wall_thickness_m, d.wall_height_m
        fx, fy = d.hinge_xy_m
        cyaw, syaw = math.cos(d.closed_yaw_rad), math.sin(d.closed_yaw_rad)

        def frame_point(px, py, pz):
            return (fx + cyaw * px - syaw * py, fy + syaw * px + cyaw * py, pz)

        for px, ext in ((-0.5 * e0, e0), (d.doorway_width_m + 0.5 * e1, e1)):
            self._static_box("door/wall", frame_point(px, -s * 0.5 * wt, 0.5 * wh), (0.5 * ext, 0.5 * wt, 0.5 * wh),
                             d.closed_yaw_rad, d.wall_color_rgba)
        # the door body from a generated URDF (clear semantics for inertial vs collision origins)
        fd, path = tempfile.mkstemp(prefix="wbmpc_door_", suffix=".urdf")
        try:
            with os.fdopen(fd, "w") as f:
                f.write(door_urdf(w))
            self.door = c.loadURDF(path, basePosition=(fx, fy, 0.0), baseOrientation=yaw_quat(d.closed_yaw_rad),
                                   useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE)
        finally:
            os.unlink(path)
        self.names[self.door] = "door"
        self.door_hinge = 0
        self.door_handle = 1
        self.link_names[(self.door, -1)] = "door/frame"
        self.link_names[(self.door, 0)] = "door/leaf"
        self.link_names[(self.door, 1)] = "door/handle"
        for link in (-1, 0, 1):
            c.changeDynamics(self.door, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0)
        # the default velocity motor becomes the hinge's Coulomb friction; the closer is an explicit torque
        c.setJointMotorControl2(self.door, self.door_hinge, pb.VELOCITY_CONTROL, targetVelocity=0.0,
                                force=d.hinge_friction_nm)
        c.resetJointState(self.door, self.door_hinge, d.initial_angle_rad, 0.0)

    def _load_urdf(self, client, **kw):
        return load_robot_urdf(client, self.robot_file.urdf, **kw)

    def _build_robot(self):
        c, r = self.c, self.robot_file
        self.robot = self._load_urdf(c, flags=pb.URDF_USE_INERTIA_FROM_FILE | pb.URDF_USE_IMPLICIT_CYLINDER)
        self.names[self.robot] = "robot"
        by_name = {}
        self.robot_links = {-1: r.base_link}
        for j in range(c.getNumJoints(self.robot)):
            info = c.getJointInfo(self.robot, j)
            jname = info[1].decode()
            by_name[jname] = JointRow(jname, j, info[8], info[9], info[11], info[10])
            self.robot_links[j] = info[12].decode()
        self.link_index = {v: k for k, v in self.robot_links.items()}
        self._self_pairs = self._self_contact_pairs()

        def rows(names, what):
            out = []
            for n in names:
                if n not in by_name:
                    raise ValueError(f"robot '{r.name}': {what} joint '{n}' is not in '{r.urdf}'")
                out.append(by_name[n])
            return out

        self.arm = rows(r.arm_joints, "arm")
        self.wheels = rows(r.wheel_joints, "wheel") if r.base_kind == "diff-drive" else []
        self.fingers = rows(r.gripper_joints, "gripper")
        if r.ee_link not in self.link_index:
            raise ValueError(f"robot '{r.name}': end-effector link '{r.ee_link}' is not in '{r.urdf}'")
        self.ee = self.link_index[r.ee_link]
        self._link_from_ee = (tuple(r.ee_offset_xyz), self.c.getQuaternionFromEuler(r.ee_offset_rpy))
        dyn = c.getDynamicsInfo(self.robot, -1)
        self.base_from_com = (tuple(dyn[3]), tuple(dyn[4]))  # base_link frame -> its inertial frame
        for link in self.robot_links:
            c.changeDynamics(self.robot, link, linearDamping=0.0, angularDamping=0.0)
        self.casters = self._caster_links()
        for link in self.casters:
            # casters are frictionless so the diff drive turns
            c.changeDynamics(self.robot, link, lateralFriction=0.0, rollingFriction=0.0, spinningFriction=0.0)
        for w in self.wheels:
            c.changeDynamics(self.robot, w.index, lateralFriction=1.0, rollingFriction=0.0, spinningFriction=0.0)
        self._floor_links = set(self.casters) | {w.index for w in self.wheels}
        self.free_wheels = []
        if r.base_kind == "omni":
            # pybullet has no omni wheels: every other revolute joint of the base rolls freely and touches the floor
            # without friction; the base follows the commanded body twist (set each substep), gravity and contacts
            # still act
            driven = {a.index for a in self.arm} | {f.index for f in self.fingers}
            for j in range(c.getNumJoints(self.robot)):
                if c.getJointInfo(self.robot, j)[2] == pb.JOINT_REVOLUTE and j not in driven:
                    c.setJointMotorControl2(self.robot, j, pb.VELOCITY_CONTROL, force=0.0)
                    c.changeDynamics(self.robot, j, lateralFriction=0.0, rollingFriction=0.0, spinningFriction=0.0)
                    self.free_wheels.append(j)
            self._floor_links |= set(self.free_wheels)
        self.nq = len(self.arm)
        self.nu = (2 if r.base_kind == "diff-drive" else 3) + self.nq
        self._arm_idx = [j.index for j in self.arm]
        self._finger_idx = [j.index for j in self.fingers]
        self._wheel_idx = [j.index for j in self.wheels]
        self._arm_forces = [j.effort for j in self.arm]
        self._wheel_forces = [j.effort for j in self.wheels]
        self._wheel_ref = [0.0] * len(self.wheels)
        self._wheel_speed = [0.0] * len(self.wheels)
        # the default velocity motors would fight the torques: switch them off
        c.setJointMotorControlArray(self.robot, self._arm_idx, pb.VELOCITY_CONTROL, forces=[0.0] * self.nq)
        # inverse dynamics needs a fixed base: a kinematic copy of the robot on its own client
        self._id = BulletClient(connection_mode=pb.DIRECT)
        self._id.setGravity(0, 0, -9.81)
        self._id_robot = self._load_urdf(self._id, useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE)
        self._movable = [j for j in range(c.getNumJoints(self.robot))
                         if c.getJointInfo(self.robot, j)[2] != pb.JOINT_FIXED]
        self._arm_in_movable = [self._movable.index(i) for i in self._arm_idx]
        self._zeros_movable = [0.0] * len(self._movable)
        self.arm_inertia = self._arm_inertia()
        derived_kp, derived_kd = default_arm_gains(self.arm_inertia)
        self._kp = list(r.arm_kp) if r.arm_kp is not None else derived_kp
        self._kd = list(r.arm_kd) if r.arm_kd is not None else derived_kd
        self.gains_source = "robot file" if r.arm_kp is not None or r.arm_kd is not None else "derived"
        if r.gripper_force is not None:
            self._finger_forces = [r.gripper_force] * len(self.fingers)
        else:
            self._finger_forces = [f.effort for f in self.fingers]
        self._q_target = [0.0] * self.nq
        self._qd_target = [0.0] * self.nq

    def _arm_inertia(self) -> list[float]:
        """Diagonal of the fixed-base joint-space mass matrix at the ready pose (other joints at zero), kg m^2."""
        q = [0.0] * len(self._movable)
        for k, v in zip(self._arm_in_movable, self.robot_file.ready_pose or [0.0] * self.nq):
            q[k] = v
        m = self._id.calculateMassMatrix(self._id_robot, q)
        return [max(float(m[k][k]), ARM_INERTIA_MIN) for k in self._arm_in_movable]

    def _caster_links(self) -> list[int]:
        """The robot file's [sim] caster_links, or the links rigidly fixed to the base (no movable joint between),
        other than the base itself, whose collision shape reaches the floor with the base link on it."""
        c, r = self.c, self.robot_file
        if r.caster_links is not None:
            out = []
            for name in r.caster_links:
                if name not in self.link_index or self.link_index[name] == -1:
                    raise ValueError(f"robot file '{r.path}': field 'sim.caster_links' names '{name}', which is not "
                                     f"a link of '{r.urdf}' below the base")
                out.append(self.link_index[name])
            return out
        self._set_base_link_pose(0.0, 0.0, 0.0)
        rigid = {-1}
        for j in range(c.getNumJoints(self.robot)):  # parents come before children in pybullet's order
            info = c.getJointInfo(self.robot, j)
            if info[2] == pb.JOINT_FIXED and info[16] in rigid:
                rigid.add(j)
        out = []
        for j in sorted(rigid - {-1}):
            if c.getCollisionShapeData(self.robot, j) and c.getAABB(self.robot, j)[0][2] < CASTER_FLOOR_M:
                out.append(j)
        return out

    # ---- description

    def handshake(self) -> dict:
        r = self.robot_file
        return {
            "type": "hello",
            "protocol": 1,
            "pybullet_version": pybullet_version(),
            "robot": r.name,
            "urdf": str(r.urdf),
            "base_link": r.base_link,
            "ee_link": r.ee_link,
            "base": {"kind": r.base_kind, "wheel_radius_m": r.wheel_radius, "track_width_m": r.track_width,
                     "wheel_speed_max_radps": r.wheel_speed_max,
                     "caster_links": [self.robot_links[k] for k in self.casters],
                     "free_wheels": [self.robot_links[k] for k in self.free_wheels]},
            "arm_gains": {"source": self.gains_source, "kp": self._kp, "kd": self._kd, "inertia": self.arm_inertia},
            "joints": {"arm": [j.describe() for j in self.arm], "wheels": [j.describe() for j in self.wheels],
                       "gripper": [j.describe() for j in self.fingers]},
            "links": [self.robot_links[k] for k in sorted(self.robot_links)],
            "nx": 3 + self.nq,
            "nu": self.nu,
            "dt_physics_s": DT_PHYSICS,
            "substeps_per_command": SUBSTEPS_PER_COMMAND,
            "world": self.world.describe(),
        }

    # ---- base pose conversions (pybullet's base pose is the inertial frame)

    def base_link_pose(self):
        com_p, com_q = self.c.getBasePositionAndOrientation(self.robot)
        ip, iq = invert(*self.base_from_com)
        return compose(com_p, com_q, ip, iq)

    def _set_base_link_pose(self, x, y, theta):
        p, q = compose((x, y, 0.0), yaw_quat(theta), *self.base_from_com)
        self.c.resetBasePositionAndOrientation(self.robot, p, q)
        self.c.resetBaseVelocity(self.robot, (0, 0, 0), (0, 0, 0))

    # ---- state

    def door_angle(self) -> float:
        return self.c.getJointState(self.door, self.door_hinge)[0] if self.door is not None else 0.0

    def door_rate(self) -> float:
        return self.c.getJointState(self.door, self.door_hinge)[1] if self.door is not None else 0.0

    def reset(self, x: list[float], world_joints: dict | None = None) -> dict:
        self._check_state_vector(x)
        c = self.c
        world_joints = dict(world_joints or {})
        for name in world_joints:
            if name != DOOR_HINGE or self.door is None:
                raise CommandError(f"unknown world joint '{name}' (this world has {[j['name'] for j in self.world.joints()]})")
        self.release()
        self._set_base_link_pose(x[0], x[1], x[2])
        for j, q in zip(self.arm, x[3:]):
            c.resetJointState(self.robot, j.index, q, 0.0)
        for w in self.wheels:
            c.resetJointState(self.robot, w.index, 0.0, 0.0)
        self._gripper_target = self.robot_file.gripper_open
        self._finger_rest_steps = round(FINGER_REST_S / DT_PHYSICS)
        for f in self.fingers:
            c.resetJointState(self.robot, f.index, self._gripper_target, 0.0)
        if self.door is not None:
            # not given: where the world file starts the door (door.initial_angle_rad, 0 = closed)
            angle = float(world_joints.get(DOOR_HINGE, self.world.door.initial_angle_rad))
            lo, hi = self.world.door.angle_limits_rad
            if not (math.isfinite(angle) and lo <= angle <= hi):
                raise CommandError(f"door angle {angle} rad is outside the hinge limits [{lo}, {hi}]")
            c.resetJointState(self.door, self.door_hinge, angle, 0.0)
        self._pending_forces.clear()
        self._hold_refs = list(x[3:])
        self.t = 0.0
        self._steps = 0
        self._wall_clock = None
        # hold the arm where it is until the first command (motors engaged, zero velocity)
        self._apply_arm(self._hold_refs, [0.0] * self.nq)
        self._wheel_ref = [0.0] * len(self._wheel_idx)
        self._wheel_speed = [0.0] * len(self._wheel_idx)
        self._apply_fingers()
        return self.state()

    def state(self) -> dict:
        c = self.c
        (bx, by, _), bq = self.base_link_pose()
        js = c.getJointStates(self.robot, self._arm_idx)
        x = [bx, by, yaw_of(bq)] + [s[0] for s in js]
        v_lin, v_ang = c.getBaseVelocity(self.robot)
        out = {
            "type": "state",
            "t": self.t,
            "x": x,
            "qd": [s[1] for s in js],
            "base_velocity": list(v_lin) + list(v_ang),
            "world_joints": {DOOR_HINGE: self.door_angle()} if self.door is not None else {},
            "world_joint_rates": {DOOR_HINGE: self.door_rate()} if self.door is not None else {},
            "grasped": self.holds_object(),
            "gripper": self.gripper_state(),
            "gripper_m": [s[0] for s in c.getJointStates(self.robot, self._finger_idx)] if self.fingers else [],
            "contacts": self.contacts(),
        }
        return out

    def gripper_state(self) -> str:
        """"open" / "closed" once the fingers are at rest after a command, "opening" / "closing" while they move."""
        closing = self.fingers and self._gripper_target == self.robot_file.gripper_closed
        at_rest = self._finger_rest_steps >= round(FINGER_REST_S / DT_PHYSICS)
        if closing:
            return "closed" if at_rest else "closing"
        return "open" if at_rest else "opening"

    def holds_object(self) -> bool:
        """An object is held: the grasp constraint on the door handle, or the closed fingers each touching the same
        body other than the robot and the floor."""
        if self._grasp_constraint is not None:
            return True
        if not self.fingers or self._gripper_target != self.robot_file.gripper_closed:
            return False
        touched = []
        for f in self._finger_idx:
            bodies = set()
            for cp in self.c.getContactPoints(bodyA=self.robot, linkIndexA=f):
                if cp[2] not in (self.robot, self.floor) and (cp[8] <= CONTACT_DISTANCE_M or cp[9] > 0.0):
                    bodies.add(cp[2])
            touched.append(bodies)
        return bool(set.intersection(*touched))

    def _track_fingers(self):
        if not self._finger_idx:
            self._finger_rest_steps += 1
            return
        speeds = [abs(st[1]) for st in self.c.getJointStates(self.robot, self._finger_idx)]
        self._finger_rest_steps = self._finger_rest_steps + 1 if max(speeds) < FINGER_REST_SPEED else 0

    def _self_contact_pairs(self) -> list[tuple[int, int]]:
        """Robot link pairs whose self-contacts are reported: both with collision geometry, not parent and child
        (pybullet's own self-collision is off, so these overlaps exert no force: they are only measured)."""
        c = self.c
        links = [k for k in sorted(self.robot_links) if c.getCollisionShapeData(self.robot, k)]
        parent = {j: c.getJointInfo(self.robot, j)[16] for j in range(c.getNumJoints(self.robot))}
        return [(a, b) for i, a in enumerate(links) for b in links[i + 1:] if parent.get(b) != a and parent.get(a) != b]

    def _self_contacts(self) -> list[tuple[int, int]]:
        """Pairs of `_self_pairs` whose collision shapes overlap now (bounding boxes first: ~0.2 ms per call)."""
        c = self.c
        boxes = {}
        out = []
        for a, b in self._self_pairs:
            for k in (a, b):
                if k not in boxes:
                    boxes[k] = c.getAABB(self.robot, k)
            (la, ha), (lb, hb) = boxes[a], boxes[b]
            if not all(la[i] <= hb[i] and lb[i] <= ha[i] for i in range(3)):
                continue
            if any(p[8] < 0.0 for p in c.getClosestPoints(self.robot, self.robot, 0.0, linkIndexA=a, linkIndexB=b)):
                out.append((a, b))
        return out

    def contacts(self) -> list[dict]:
        """Robot links touching anything, summed normal force per (link, other), and robot links overlapping
        each other (other = "robot/<link>", force 0: see `_self_contact_pairs`). Wheels and casters on the floor
        are expected and left out."""
        c = self.c
        sums: dict[tuple[str, str], float] = {}
        for cp in c.getContactPoints(bodyA=self.robot):
            body_b, link_a, link_b, distance, force = cp[2], cp[3], cp[4], cp[8], cp[9]
            if distance > CONTACT_DISTANCE_M and force <= 0.0:
                continue  # a speculative point inside Bullet's contact margin: not touching
            robot_link = self.robot_links.get(link_a, str(link_a))
            if body_b == self.robot:
                other = "robot/" + self.robot_links.get(link_b, str(link_b))
            else:
                other = self.link_names.get((body_b, link_b), self.names.get(body_b, f"body{body_b}"))
            if other == "floor" and link_a in self._floor_links:
                continue
            key = (robot_link, other)
            sums[key] = sums.get(key, 0.0) + force
        for a, b in self._self_contacts():
            key = (self.robot_links[a], "robot/" + self.robot_links[b])
            sums[key] = sums.get(key, 0.0)
        return [{"robot_link": k[0], "other": k[1], "normal_force_n": v} for k, v in sorted(sums.items())]

    # ---- commands

    def _check_state_vector(self, x):
        n = 3 + self.nq
        if not isinstance(x, list) or len(x) != n:
            raise CommandError(f"state must have {n} entries (x, y, theta, q1..q{self.nq}), got {_len(x)}")
        for i, v in enumerate(x):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise CommandError(f"state entry {i} is not a finite number: {v!r}")
        for j, q in zip(self.arm, x[3:]):
            tol = self.limit_tolerance_rad
            if not (j.lower - tol <= q <= j.upper + tol):
                raise CommandError(f"joint '{j.name}' position {q} rad is outside its limits [{j.lower}, {j.upper}]")

    def check_command(self, u, x_ref, gripper):
        if not isinstance(u, list) or len(u) != self.nu:
            raise CommandError(f"u must have {self.nu} entries, got {_len(u)}")
        for i, v in enumerate(u):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise CommandError(f"u[{i}] is not a finite number: {v!r}")
        nb = self.nu - self.nq
        if self.robot_file.base_kind == "diff-drive":
            limit = self.robot_file.wheel_speed_max * (1 + VELOCITY_SLACK)
            for i in range(nb):
                if abs(u[i]) > limit:
                    raise CommandError(f"wheel speed u[{i}] = {u[i]} rad/s exceeds {self.robot_file.wheel_speed_max} rad/s")
        else:
            for i, v in enumerate(u[:nb]):
                if abs(v) > OMNI_TWIST_MAX:
                    raise CommandError(f"base velocity u[{i}] = {v} exceeds {OMNI_TWIST_MAX} (m/s or rad/s)")
        for j, v in zip(self.arm, u[nb:]):
            if abs(v) > j.velocity * (1 + VELOCITY_SLACK):
                raise CommandError(f"joint '{j.name}' velocity {v} rad/s exceeds its limit {j.velocity} rad/s")
        try:
            self._check_state_vector(x_ref)
        except CommandError as e:
            raise CommandError(f"x_ref: {e}") from None
        if gripper not in ("hold", "close", "open"):
            raise CommandError(f"gripper must be 'hold', 'close' or 'open', got {gripper!r}")

    def step(self, u, x_ref, gripper="hold", dt=DT_PHYSICS * SUBSTEPS_PER_COMMAND) -> dict:
        self.check_command(u, x_ref, gripper)
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt):
            raise CommandError(f"dt must be a number, got {dt!r}")
        n = round(dt / DT_PHYSICS)
        if n < 1 or n > 1000 or abs(n * DT_PHYSICS - dt) > 1e-9:
            raise CommandError(f"dt = {dt} s must be a multiple of {DT_PHYSICS} s between 1 and 1000 steps")
        c = self.c
        if gripper == "close":
            if self._gripper_target != self.robot_file.gripper_closed:
                self._finger_rest_steps = 0
            self._gripper_target = self.robot_file.gripper_closed
            self._grasp_window_steps = round(GRASP_WINDOW_S / DT_PHYSICS)
        elif gripper == "open":
            self.release()
            if self._gripper_target != self.robot_file.gripper_open:
                self._finger_rest_steps = 0
            self._gripper_target = self.robot_file.gripper_open
        self._apply_fingers()
        nb = self.nu - self.nq
        if self.wheels:
            self._wheel_speed = [float(v) for v in u[:nb]]
        qd_ref = u[nb:]
        q_end = x_ref[3:]
        for k in range(n):
            # the joint reference follows the tick's straight line so that it reaches x_ref at the end of the tick
            remaining = (n - k - 1) * DT_PHYSICS
            self._apply_arm([q - v * remaining for q, v in zip(q_end, qd_ref)], qd_ref)
            if self.robot_file.base_kind == "omni":
                self._apply_omni(u[:3])
            self._substep()
        return self.state()

    def _apply_arm(self, q_target, qd_target):
        """Set the joint reference the 1 kHz PD tracks (applied in each substep)."""
        self._q_target = list(q_target)
        self._qd_target = list(qd_target)

    def _arm_torques(self):
        c = self.c
        states = c.getJointStates(self.robot, self._movable)
        q_all = [st[0] for st in states]
        qd_all = [st[1] for st in states]
        # gravity and Coriolis with the base at its measured attitude (its own motion is not compensated)
        _, base_q = c.getBasePositionAndOrientation(self.robot)
        self._id.resetBasePositionAndOrientation(self._id_robot, (0.0, 0.0, 0.0), base_q)
        bias = self._id.calculateInverseDynamics(self._id_robot, q_all, qd_all, self._zeros_movable)
        tau = []
        for i, k in enumerate(self._arm_in_movable):
            t = bias[k] + self._kp[i] * (self._q_target[i] - q_all[k]) + self._kd[i] * (self._qd_target[i] - qd_all[k])
            lim = self._arm_forces[i]
            tau.append(lim if t > lim else -lim if t < -lim else t)
        c.setJointMotorControlArray(self.robot, self._arm_idx, pb.TORQUE_CONTROL, forces=tau)

    def _apply_fingers(self):
        if self._finger_idx:
            n = len(self._finger_idx)
            self.c.setJointMotorControlArray(self.robot, self._finger_idx, pb.POSITION_CONTROL,
                                             targetPositions=[self._gripper_target] * n, forces=self._finger_forces,
                                             positionGains=[0.05] * n)

    def _wheel_servo(self):
        c = self.c
        angles = [st[0] for st in c.getJointStates(self.robot, self._wheel_idx)]
        for i, (a, v) in enumerate(zip(angles, self._wheel_speed)):
            ref = self._wheel_ref[i] + v * DT_PHYSICS
            self._wheel_ref[i] = min(max(ref, a - WHEEL_WINDUP_RAD), a + WHEEL_WINDUP_RAD)
        n = len(self._wheel_idx)
        c.setJointMotorControlArray(self.robot, self._wheel_idx, pb.POSITION_CONTROL, targetPositions=self._wheel_ref,
                                    targetVelocities=self._wheel_speed, positionGains=[WHEEL_POSITION_GAIN] * n,
                                    velocityGains=[WHEEL_VELOCITY_GAIN] * n, forces=self._wheel_forces)

    def _apply_omni(self, v):
        # no omni wheels in pybullet: the base follows the commanded planar twist (base frame) directly
        (_, _, _), q = self.base_link_pose()
        yaw = yaw_of(q)
        cy, sy = math.cos(yaw), math.sin(yaw)
        lin, _ = self.c.getBaseVelocity(self.robot)
        self.c.resetBaseVelocity(self.robot, (cy * v[0] - sy * v[1], sy * v[0] + cy * v[1], lin[2]), (0, 0, v[2]))

    def _substep(self):
        c = self.c
        self._arm_torques()
        if self._wheel_idx:
            self._wheel_servo()
        if self.door is not None:
            d = self.world.door
            angle, rate = c.getJointState(self.door, self.door_hinge)[:2]
            tau = -d.closer_stiffness_nm_per_rad * angle - d.closer_damping_nms_per_rad * rate
            c.setJointMotorControl2(self.door, self.door_hinge, pb.TORQUE_CONTROL, force=tau)
        if self._grasp_window_steps > 0:
            self._grasp_window_steps -= 1
            if self._grasp_constraint is None:
                self._try_grasp()
        if self._pending_forces:
            for item in self._pending_forces:
                link, force, _ = item
                pos = c.getBasePositionAndOrientation(self.robot)[0] if link == -1 else \
                    c.getLinkState(self.robot, link)[0]
                c.applyExternalForce(self.robot, link, force, pos, pb.WORLD_FRAME)
                item[2] -= 1
            self._pending_forces = [f for f in self._pending_forces if f[2] > 0]
        c.stepSimulation()
        self._track_fingers()
        self._steps += 1
        self.t = self._steps * DT_PHYSICS
        if self.realtime:
            now = time.perf_counter()
            if self._wall_clock is None:
                self._wall_clock = now - self.t
            ahead = self._wall_clock + self.t - now
            if ahead > 0:
                time.sleep(ahead)

    # ---- grasp

    def ee_pose(self):
        """World pose of the EE frame: the EE link's frame and the robot file's offset."""
        st = self.c.getLinkState(self.robot, self.ee, computeForwardKinematics=True)
        return compose(st[4], st[5], *self._link_from_ee)

    def handle_distance(self) -> float:
        """Distance from the EE point to the handle bar's axis segment, m (inf without a door)."""
        if self.door is None:
            return math.inf
        d = self.world.door
        hp, hq = self.link_frame(self.door, self.door_handle)
        ep, _ = self.ee_pose()
        local = quat_rotate(quat_conj(hq), (ep[0] - hp[0], ep[1] - hp[1], ep[2] - hp[2]))
        half = 0.5 * d.handle_length_m - 2 * d.handle_radius_m  # between the standoffs
        along = max(-half, min(half, local[0]))
        return math.sqrt((local[0] - along) ** 2 + local[1] ** 2 + local[2] ** 2)

    def link_frame(self, body, link):
        if link == -1:
            return self.c.getBasePositionAndOrientation(body)
        st = self.c.getLinkState(body, link, computeForwardKinematics=True)
        return st[4], st[5]

    def _try_grasp(self):
        if self.door is None or self.handle_distance() > self.world.door.grasp_tolerance_m:
            return
        c = self.c
        # a fixed constraint that keeps the current relative pose (frames relative to each link's COM frame)
        ee_com = c.getLinkState(self.robot, self.ee)[:2]
        h_com = c.getLinkState(self.door, self.door_handle)[:2]
        rel_p, rel_q = compose(*invert(*h_com), *ee_com)
        self._grasp_constraint = c.createConstraint(
            self.robot, self.ee, self.door, self.door_handle, pb.JOINT_FIXED, (0, 0, 0),
            parentFramePosition=(0, 0, 0), childFramePosition=rel_p,
            parentFrameOrientation=(0, 0, 0, 1), childFrameOrientation=rel_q)
        c.changeConstraint(self._grasp_constraint, maxForce=GRASP_MAX_FORCE_N)

    def release(self):
        if self._grasp_constraint is not None:
            self.c.removeConstraint(self._grasp_constraint)
            self._grasp_constraint = None
        self._grasp_window_steps = 0

    # ---- disturbances, frames, camera

    def apply_force(self, link: str, force, duration_s) -> None:
        if link not in self.link_index:
            raise CommandError(f"unknown robot link '{link}'")
        if not isinstance(force, list) or len(force) != 3 or not all(
                isinstance(f, (int, float)) and not isinstance(f, bool) and math.isfinite(f) for f in force):
            raise CommandError("force_n must be 3 finite numbers (world frame, N)")
        if isinstance(duration_s, bool) or not isinstance(duration_s, (int, float)) or not (
                math.isfinite(duration_s) and 0 < duration_s <= 60):
            raise CommandError(f"duration_s must be in (0, 60] s, got {duration_s!r}")
        steps = max(1, round(duration_s / DT_PHYSICS))
        self._pending_forces.append([self.link_index[link], [float(f) for f in force], steps])

    def frames(self) -> dict:
        """World poses from the physics: base_link, EE, and the door's frames (door/hinge, door/handle)."""
        out = {}
        p, q = self.base_link_pose()
        out[self.robot_file.base_link] = {"position": list(p), "quaternion_xyzw": list(q)}
        p, q = self.ee_pose()
        out[self.robot_file.ee_link] = {"position": list(p), "quaternion_xyzw": list(q)}
        if self.door is not None:
            for name, link in (("door/hinge", self.door_hinge), ("door/handle", self.door_handle)):
                p, q = self.link_frame(self.door, link)
                out[name] = {"position": list(p), "quaternion_xyzw": list(q)}
        return out

    def aabbs(self) -> list[dict]:
        """Axis-aligned boxes of every obstacle as pybullet sees them (Bullet pads them by its collision margin)."""
        out = []
        for body, name in sorted(self.names.items()):
            if name in ("floor", "robot"):
                continue
            links = [-1] if body != self.door else [0, 1]
            for link in links:
                lo, hi = self.c.getAABB(body, link)
                out.append({"name": self.link_names.get((body, link), name), "lo": list(lo), "hi": list(hi)})
        return out

    def camera(self, width=320, height=240, eye=None, target=None, fov_deg=60.0) -> dict:
        if not (isinstance(width, int) and isinstance(height, int) and 16 <= width <= 1920 and 16 <= height <= 1080):
            raise CommandError(f"camera size {width}x{height} must be integers within 16x16..1920x1080")
        (bx, by, _), bq = self.base_link_pose()
        yaw = yaw_of(bq)
        if target is None:
            target = [bx + 0.5 * math.cos(yaw), by + 0.5 * math.sin(yaw), 0.7]
        if eye is None:
            eye = [bx - 2.2 * math.cos(yaw) + 1.2 * math.sin(yaw), by - 2.2 * math.sin(yaw) - 1.2 * math.cos(yaw), 1.8]
        for v, what in ((eye, "eye"), (target, "target")):
            if not (isinstance(v, list) and len(v) == 3 and all(isinstance(a, (int, float)) and math.isfinite(a)
                                                                 for a in v)):
                raise CommandError(f"camera {what} must be 3 finite numbers")
        view = self.c.computeViewMatrix(eye, target, [0, 0, 1])
        proj = self.c.computeProjectionMatrixFOV(fov_deg, width / height, 0.05, 30.0)
        t0 = time.perf_counter()
        _, _, rgba, _, _ = self.c.getCameraImage(width, height, view, proj, renderer=pb.ER_TINY_RENDERER)
        ms = (time.perf_counter() - t0) * 1e3
        # pybullet returns a flat sequence of RGBA bytes; keep RGB
        arr = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3]
        return {"type": "camera", "width": width, "height": height, "encoding": "rgb8", "t": self.t,
                "render_ms": ms, "data_base64": base64.b64encode(arr.tobytes()).decode("ascii")}

    def close(self):
        try:
            self._id.disconnect()
            self.c.disconnect()
        except Exception:  # noqa: BLE001 - already gone
            pass


def _len(v):
    return len(v) if isinstance(v, list) else type(v).__name__
