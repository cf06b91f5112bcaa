"""Differential inverse kinematics of the palm on the Pinocchio model (per configuration).

Damped least squares on the 6D error of a frame (default: the palm centre), moving only the arm
joints, clamped to the joint limits. Used to compute the home pose, by tests, and by the scripted
expert to turn palm targets into arm joint targets.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from dexpour_ti.robot import assets, constants


@dataclass(frozen=True)
class PinocchioRobot:
    """The composed URDF in Pinocchio, with the map from our joint order to Pinocchio's q indices."""

    model: pin.Model
    q_index: np.ndarray  # int [23]: pinocchio q index of constants.JOINT_NAMES[i]
    data: pin.Data
    """Work space of this module's functions, created once (createData costs 80 us, a solve's step 5 us);
    each call overwrites what it reads."""

    def to_pin(self, q: np.ndarray) -> np.ndarray:
        """Our q (23,) [rad] -> Pinocchio's q vector."""
        out = np.zeros(self.model.nq)
        out[self.q_index] = q
        return out

    def from_pin(self, q_pin: np.ndarray) -> np.ndarray:
        """Pinocchio's q or v vector -> our joint order (23,)."""
        return np.asarray(q_pin)[self.q_index]

    def frame_id(self, link: str) -> int:
        fid = self.model.getFrameId(link, pin.BODY)
        if fid >= self.model.nframes:
            raise KeyError(f"no link {link!r} in the Pinocchio model")
        return fid


@functools.cache
def pinocchio_robot() -> PinocchioRobot:
    """Load the composed URDF with Pinocchio (cached)."""
    model = pin.buildModelFromUrdf(str(assets.URDF_PATH))
    q_index = np.array([model.idx_qs[model.getJointId(n)] for n in constants.JOINT_NAMES])
    return PinocchioRobot(model=model, q_index=q_index, data=model.createData())


def frame_pose(q: np.ndarray, link: str = constants.PALM_LINK) -> pin.SE3:
    """World pose of a link at configuration q (23,) [rad]."""
    robot = pinocchio_robot()
    data = robot.data
    pin.framesForwardKinematics(robot.model, data, robot.to_pin(q))
    return data.oMf[robot.frame_id(link)].copy()


def solve_pose(
    q0: np.ndarray,
    target: pin.SE3,
    *,
    link: str = constants.PALM_LINK,
    dofs: np.ndarray | None = None,
    iters: int = 200,
    damping: float = 1e-3,
    tol: float = 1e-5,
) -> tuple[np.ndarray, float]:
    """Move `dofs` (default: the 7 arm joints) so that `link` reaches `target` (world SE3).

    Returns (q, final 6D error norm [m, rad]); q stays within the joint limits.
    """
    robot = pinocchio_robot()
    model, data = robot.model, robot.data
    dofs = np.arange(constants.NUM_ARM_DOF) if dofs is None else np.asarray(dofs)
    fid = robot.frame_id(link)
    q = np.clip(np.asarray(q0, float).copy(), constants.POSITION_LOWER, constants.POSITION_UPPER)
    err = np.inf
    for _ in range(iters):
        qp = robot.to_pin(q)
        pin.framesForwardKinematics(model, data, qp)
        current = data.oMf[fid]
        # error in the world-aligned frame at the link origin
        e = np.concatenate([target.translation - current.translation, pin.log3(target.rotation @ current.rotation.T)])
        err = float(np.linalg.norm(e))
        if err < tol:
            break
        J = pin.computeFrameJacobian(model, data, qp, fid, pin.LOCAL_WORLD_ALIGNED)
        J = J[:, robot.q_index[dofs]]
        dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), e)
        q[dofs] = np.clip(q[dofs] + dq, constants.POSITION_LOWER[dofs], constants.POSITION_UPPER[dofs])
    return q, err
