"""pybullet's forward kinematics of a robot file, for the engine's kinematics test.

stdin:  {"robot": "<robot.toml>", "states": [[x, y, theta, q1..qn], ...]}
stdout: {"pybullet_version": "3.2.7", "links": [...], "poses": [{"<link>": {"position": [..], "quaternion_xyzw": [..]}}],
         "ee_jacobians": [{"linear": 3 x n rows, "angular": 3 x n rows}]}
The EE Jacobian (world frame, columns = arm joints) is pybullet's calculateJacobian at the robot file's EE point (the
EE link's frame moved by its offset) on a fixed-base copy placed at the state's base pose, rotated from pybullet's base
frame to the world.
Poses are world poses of every link FRAME (getLinkState(..., computeForwardKinematics=True)[4:6]); base_link comes
from the base pose corrected for its inertial offset. Note: pybullet 3.2.7 (PyPI) returns link states in single
precision (e.g. 1.221 -> 1.2209999561309814), so agreement with a double-precision FK is ~1e-7 m, not 1e-9.
Joints outside the state (gripper fingers) sit at their URDF zero, or at "gripper_m" if the request gives it.
"""
from __future__ import annotations

import json
import os
import sys


def main() -> int:
    out_fd = os.dup(1)
    os.dup2(2, 1)  # Bullet prints to stdout
    sys.stdout = sys.stderr
    from .config import ConfigError, load_robot

    try:
        req = json.load(sys.stdin)
        robot = load_robot(req["robot"])
        states = req["states"]
        gripper_m = float(req.get("gripper_m", 0.0))
    except (ValueError, KeyError, TypeError) as e:
        print(f"fk_reference: bad request: {e}", file=sys.stderr)
        return 2
    except ConfigError as e:
        print(f"fk_reference: {e}", file=sys.stderr)
        return 2
    import pybullet as pb
    from pybullet_utils.bullet_client import BulletClient

    from .physics import compose, invert, load_robot_urdf, pybullet_version, quat_rotate, yaw_quat

    c = BulletClient(connection_mode=pb.DIRECT)
    body = load_robot_urdf(c, robot.urdf, flags=pb.URDF_USE_INERTIA_FROM_FILE)
    joints = {}
    links = {}
    for j in range(c.getNumJoints(body)):
        info = c.getJointInfo(body, j)
        joints[info[1].decode()] = j
        links[j] = info[12].decode()
    try:
        arm = [joints[n] for n in robot.arm_joints]
    except KeyError as e:
        print(f"fk_reference: arm joint {e} is not in '{robot.urdf}'", file=sys.stderr)
        return 2
    dyn = c.getDynamicsInfo(body, -1)
    base_from_com = (tuple(dyn[3]), tuple(dyn[4]))
    fixed = BulletClient(connection_mode=pb.DIRECT)
    fixed_body = load_robot_urdf(fixed, robot.urdf, useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE)
    movable = [j for j in range(fixed.getNumJoints(fixed_body)) if fixed.getJointInfo(fixed_body, j)[2] != pb.JOINT_FIXED]
    ee = next((j for j, n in links.items() if n == robot.ee_link), None)
    if ee is None:
        print(f"fk_reference: EE link '{robot.ee_link}' is not in '{robot.urdf}'", file=sys.stderr)
        return 2
    link_from_ee = (tuple(robot.ee_offset_xyz), tuple(c.getQuaternionFromEuler(robot.ee_offset_rpy)))
    jacobians = []
    for n in robot.gripper_joints:
        if n in joints:
            c.resetJointState(body, joints[n], gripper_m)
    poses = []
    n_x = 3 + len(arm)
    for i, x in enumerate(states):
        if not isinstance(x, list) or len(x) != n_x:
            print(f"fk_reference: state {i} must have {n_x} entries", file=sys.stderr)
            return 2
        p, q = compose((x[0], x[1], 0.0), yaw_quat(x[2]), *base_from_com)
        c.resetBasePositionAndOrientation(body, p, q)
        for j, v in zip(arm, x[3:]):
            c.resetJointState(body, j, v)
        pose = {}
        bp, bq = c.getBasePositionAndOrientation(body)
        lp, lq = compose(bp, bq, *invert(*base_from_com))
        pose[robot.base_link] = {"position": list(lp), "quaternion_xyzw": list(lq)}
        for j, name in links.items():
            st = c.getLinkState(body, j, computeForwardKinematics=True)
            pose[name] = {"position": list(st[4]), "quaternion_xyzw": list(st[5])}
        poses.append(pose)
        # the Jacobian: joint values on the fixed copy (others at zero), the EE point in the EE link's frame
        fixed.resetBasePositionAndOrientation(fixed_body, p, q)
        q_all = [0.0] * len(movable)
        for j, v in zip(arm, x[3:]):
            fixed.resetJointState(fixed_body, j, v)
            q_all[movable.index(j)] = v
        for n in robot.gripper_joints:
            if n in joints:
                fixed.resetJointState(fixed_body, joints[n], gripper_m)
                q_all[movable.index(joints[n])] = gripper_m
        # pybullet's Jacobian at the EE link's frame origin (localPosition 0; a non-zero localPosition came out
        # rotated wrongly for the xArm's gripper link), moved to the EE point by v_ee = v_link + w x r with r from
        # pybullet's own forward kinematics
        zeros = [0.0] * len(movable)
        lin, ang = fixed.calculateJacobian(fixed_body, ee, [0.0, 0.0, 0.0], q_all, zeros, zeros)
        cols = [movable.index(j) for j in arm]
        # pybullet gives a fixed base's Jacobian in the base's (inertial) frame: rotate its columns to the world
        def world(rows):
            return [list(quat_rotate(q, [rows[r][k] for r in range(3)])) for k in cols]

        lin_w, ang_w = world(lin), world(ang)
        st = fixed.getLinkState(fixed_body, ee, computeForwardKinematics=True)
        ee_p, _ = compose(st[4], st[5], *link_from_ee)
        r = [ee_p[i] - st[4][i] for i in range(3)]
        for v, w in zip(lin_w, ang_w):
            v[0] += w[1] * r[2] - w[2] * r[1]
            v[1] += w[2] * r[0] - w[0] * r[2]
            v[2] += w[0] * r[1] - w[1] * r[0]
        jacobians.append({"linear": [list(row) for row in zip(*lin_w)], "angular": [list(row) for row in zip(*ang_w)]})
    result = {"pybullet_version": pybullet_version(), "links": [robot.base_link] + list(links.values()),
              "poses": poses, "ee_jacobians": jacobians}
    os.write(out_fd, json.dumps(result).encode() + b"\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
