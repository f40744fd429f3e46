"""Hand-scripted arm motions for the tests: damped least-squares IK on a second pybullet client (kinematics only)."""
from __future__ import annotations

import numpy as np
import pybullet as pb
from pybullet_utils.bullet_client import BulletClient

from wbmpc_sim.physics import compose, yaw_quat


def _rot(q):
    return np.array(pb.getMatrixFromQuaternion(q)).reshape(3, 3)


def _rotvec(r):
    """Rotation vector of a rotation matrix."""
    cos = np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)
    angle = np.arccos(cos)
    if angle < 1e-9:
        return np.zeros(3)
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if np.pi - angle < 1e-6:
        # near pi: axis from the diagonal
        axis = np.sqrt(np.maximum((np.diag(r) + 1) / 2, 0))
        return axis * angle
    return w * angle / (2 * np.sin(angle))


class ArmIk:
    """IK of the arm for a given base pose, on a separate DIRECT client."""

    def __init__(self, sim, rest=None):
        self.sim = sim
        self.c = BulletClient(connection_mode=pb.DIRECT)
        self.robot = self.c.loadURDF(str(sim.robot_file.urdf), useFixedBase=True)
        self.arm = [j.index for j in sim.arm]
        self.movable = [j for j in range(self.c.getNumJoints(self.robot))
                        if self.c.getJointInfo(self.robot, j)[2] != pb.JOINT_FIXED]
        self.cols = [self.movable.index(j) for j in self.arm]
        self.lower = np.array([j.lower for j in sim.arm]) + 0.05
        self.upper = np.array([j.upper for j in sim.arm]) - 0.05
        self.rest = np.array(rest if rest is not None else sim.robot_file.ready_pose)

    def _fk(self, q):
        for j, v in zip(self.arm, q):
            self.c.resetJointState(self.robot, j, float(v))
        st = self.c.getLinkState(self.robot, self.sim.ee, computeForwardKinematics=True)
        return np.array(st[4]), _rot(st[5])

    def solve(self, base_xyt, q_now, pos, orn, iters=30, damping=0.05):
        x, y, th = base_xyt
        p, q = compose((x, y, 0.0), yaw_quat(th), *self.sim.base_from_com)
        self.c.resetBasePositionAndOrientation(self.robot, p, q)
        q = np.array(q_now, dtype=float)
        target_p, target_r = np.array(pos), _rot(orn)
        for _ in range(iters):
            ep, er = self._fk(q)
            err = np.concatenate([target_p - ep, _rotvec(target_r @ er.T)])
            if np.linalg.norm(err) < 1e-6:
                break
            joints = [self.c.getJointState(self.robot, j)[0] for j in self.movable]
            lin, ang = self.c.calculateJacobian(self.robot, self.sim.ee, [0, 0, 0], joints, [0.0] * len(joints),
                                                [0.0] * len(joints))
            jac = np.vstack([np.array(lin)[:, self.cols], np.array(ang)[:, self.cols]])
            jj = jac @ jac.T + damping ** 2 * np.eye(6)
            dq = jac.T @ np.linalg.solve(jj, err)
            # a little pull toward the rest posture in the null space
            pinv = jac.T @ np.linalg.inv(jj)
            dq += (np.eye(len(q)) - pinv @ jac) @ (0.1 * (self.rest - q))
            q = np.clip(q + dq, self.lower, self.upper)
        return q

    def error(self, base_xyt, q, pos, orn):
        x, y, th = base_xyt
        p, qq = compose((x, y, 0.0), yaw_quat(th), *self.sim.base_from_com)
        self.c.resetBasePositionAndOrientation(self.robot, p, qq)
        ep, er = self._fk(q)
        return float(np.linalg.norm(np.array(pos) - ep)), float(np.linalg.norm(_rotvec(_rot(orn) @ er.T)))

    def close(self):
        self.c.disconnect()


def track(sim, ik, state, pos, orn, gripper="hold", qd_max=1.0, dt=0.01, wheels=(0.0, 0.0)):
    """One tick toward an EE pose: arm reference one rate-limited IK step ahead, wheels as given."""
    base, q_now = state["x"][:3], np.array(state["x"][3:])
    q_goal = ik.solve(base, q_now, pos, orn, iters=10)
    step = np.clip(q_goal - q_now, -qd_max * dt, qd_max * dt)
    q_ref = q_now + step
    u = list(wheels) + list(step / dt)
    return sim.step(u, list(base) + [float(v) for v in q_ref], gripper, dt)


def offset_along_z(pos, orn, d):
    z = _rot(orn)[:, 2]
    return [pos[0] + d * z[0], pos[1] + d * z[1], pos[2] + d * z[2]]
