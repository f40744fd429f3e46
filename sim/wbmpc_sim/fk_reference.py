"""pybullet's forward kinematics of a robot file, for the engine's kinematics test.

stdin:  {"robot": "<robot.toml>", "states": [[x, y, theta, q1..qn], ...]}
stdout: {"pybullet_version": "3.2.7", "links": [...], "poses": [{"<link>": {"position": [..], "quaternion_xyzw": [..]}}]}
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

    from .physics import compose, invert, load_robot_urdf, pybullet_version, yaw_quat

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
    result = {"pybullet_version": pybullet_version(), "links": [robot.base_link] + list(links.values()),
              "poses": poses}
    os.write(out_fd, json.dumps(result).encode() + b"\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
