"""Damped-least-squares inverse kinematics of the palm for every env at once, on the device: the batched
form of `robot.ik.solve_pose` (Pinocchio, per configuration), which stays the reference.

The palm and synergy action modes turn each env's palm target pose into the 7 arm joints' targets every
control step. Per env and iteration: forward kinematics of the joint vector, the palm's 6D error
e = (p* - p, log3(R* R^T)) in world-aligned axes at the palm's origin, its 6 x 7 Jacobian J over the
arm joints (column j: (a_j x (p - o_j), a_j)), then dq = J^T (J J^T + damping I)^-1 e, the arm joints
clamped to their limits; stop when |e| < tol.
"""


import math

import numpy as np
import taichi as ti

from dexpour_ti.robot import constants
from dexpour_ti.robot.dynamics import cholesky_factor, cholesky_solve
from dexpour_ti.robot.kinematics import BatchedKinematics
from dexpour_ti.robot.model import RobotModel

f64 = ti.f64
NUM_ARM = constants.NUM_ARM_DOF


@ti.func
def log3(r):
    """The rotation vector [rad] of rotation matrix r (the inverse of the exponential map, as
    pinocchio.log3): angle acos((tr r - 1) / 2) about the axis of r's skew part; about the diagonal's
    axis near pi, where the skew part vanishes."""
    c = ti.min(ti.max(0.5 * (r[0, 0] + r[1, 1] + r[2, 2] - 1.0), -1.0), 1.0)
    theta = ti.acos(c)
    v = 0.5 * ti.Vector([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])  # sin(theta) axis
    out = v * (1.0 + theta * theta / 6.0)  # theta / sin(theta) to second order, for small angles
    if theta > 1e-4 and theta < math.pi - 1e-3:
        out = v * (theta / ti.sin(theta))
    elif theta >= math.pi - 1e-3:
        inv = 1.0 / (1.0 - c)
        axis = ti.Vector([ti.sqrt(ti.max((r[0, 0] - c) * inv, 0.0)), ti.sqrt(ti.max((r[1, 1] - c) * inv, 0.0)),
                          ti.sqrt(ti.max((r[2, 2] - c) * inv, 0.0))])
        # signs: the largest component positive, the others from the symmetric part's off-diagonals
        k = 0
        if axis[1] > axis[k]:
            k = 1
        if axis[2] > axis[k]:
            k = 2
        for j in ti.static(range(3)):
            if j != k and (r[j, k] + r[k, j]) < 0:
                axis[j] = -axis[j]
        if v.dot(axis) < 0:
            axis = -axis
        out = theta * axis
    return out


@ti.data_oriented
class BatchedPalmIK:
    """Palm IK over `num_envs` joint vectors: `solve(q0, target_pos, target_rot)` moves the arm joints of
    each q0 so that the palm link reaches its target pose (world frame)."""

    def __init__(self, model: RobotModel, num_envs: int, *, link: str = constants.PALM_LINK) -> None:
        self.num_envs = B = num_envs
        self.kin = BatchedKinematics(model, B, points=[(link, (0.0, 0.0, 0.0))], dtype=f64)
        self.link = model.link_index(link)
        D = model.dof
        self.lower = ti.field(f64, shape=D)
        self.upper = ti.field(f64, shape=D)
        self.lower.from_numpy(constants.POSITION_LOWER.astype(np.float64))
        self.upper.from_numpy(constants.POSITION_UPPER.astype(np.float64))
        self.target_pos = ti.Vector.field(3, f64, shape=B)
        self.target_rot = ti.Matrix.field(3, 3, f64, shape=B)
        self.err = ti.field(f64, shape=B)
        self.jac = ti.field(f64, shape=(B, 6, NUM_ARM))
        self.sys = ti.field(f64, shape=(B, 6, 6))  # J J^T + damping I, factored in place
        self.rhs = ti.field(f64, shape=(B, 6))
        self.sol = ti.field(f64, shape=(B, 6))

    @ti.func
    def _func_error(self, i_env):
        """The palm's 6D error at the kinematics' current pose, and the arm's Jacobian of the palm."""
        p = self.kin.link_pos[i_env, self.link]
        r = self.kin.link_rot[i_env, self.link]
        e_lin = self.target_pos[i_env] - p
        e_ang = log3(self.target_rot[i_env] @ r.transpose())
        for k in ti.static(range(3)):
            self.rhs[i_env, k] = e_lin[k]
            self.rhs[i_env, 3 + k] = e_ang[k]
        for j in range(NUM_ARM):
            i_l = self.kin.dof_link[j]
            a = self.kin.link_rot[i_env, i_l] @ self.kin.link_axis[i_l]
            lin = a.cross(p - self.kin.link_pos[i_env, i_l])
            for k in ti.static(range(3)):
                self.jac[i_env, k, j] = lin[k]
                self.jac[i_env, 3 + k, j] = a[k]
        return ti.sqrt(e_lin.norm_sqr() + e_ang.norm_sqr())

    @ti.kernel
    def _kernel_solve(self, iters: ti.i32, tol: f64, damping: f64):
        for i_env in range(self.num_envs):
            err = ti.cast(1e30, f64)
            done = False
            for _ in range(iters):
                if not done:
                    self.kin.forward_env(i_env)
                    err = self._func_error(i_env)
                    if err < tol:
                        done = True
                    else:
                        for a in range(6):
                            for b in range(6):
                                s = ti.cast(0.0, f64)
                                for j in range(NUM_ARM):
                                    s += self.jac[i_env, a, j] * self.jac[i_env, b, j]
                                self.sys[i_env, a, b] = s + ti.select(a == b, damping, 0.0)
                        cholesky_factor(self.sys, i_env, 6)
                        cholesky_solve(self.sys, i_env, self.rhs, self.sol, 6)
                        for j in range(NUM_ARM):
                            dq = ti.cast(0.0, f64)
                            for a in range(6):
                                dq += self.jac[i_env, a, j] * self.sol[i_env, a]
                            q = self.kin.q[i_env, j] + dq
                            self.kin.q[i_env, j] = ti.min(ti.max(q, self.lower[j]), self.upper[j])
            self.err[i_env] = err

    def solve(self, q0: np.ndarray, target_pos: np.ndarray, target_rot: np.ndarray, *, iters: int = 200,
              damping: float = 1e-3, tol: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
        """(q (num_envs, 23) [rad]: q0 clipped to the limits, its arm joints moved; the 6D error norm [m,
        rad] at the last pose the iterations evaluated, (num_envs,)). target_pos (num_envs, 3) [m],
        target_rot (num_envs, 3, 3), world frame; the same iterations as `ik.solve_pose`."""
        B = self.num_envs
        q0 = np.asarray(q0, np.float64)
        target_pos, target_rot = np.asarray(target_pos, np.float64), np.asarray(target_rot, np.float64)
        if q0.shape != (B, constants.DOF) or target_pos.shape != (B, 3) or target_rot.shape != (B, 3, 3):
            raise ValueError(f"need q0 ({B}, {constants.DOF}), target_pos ({B}, 3) and target_rot ({B}, 3, 3); got "
                             f"{q0.shape}, {target_pos.shape}, {target_rot.shape}")
        if not (np.isfinite(q0).all() and np.isfinite(target_pos).all() and np.isfinite(target_rot).all()):
            raise ValueError("the IK's start and targets must be finite")
        self.kin.q.from_numpy(np.clip(q0, constants.POSITION_LOWER, constants.POSITION_UPPER))
        self.target_pos.from_numpy(target_pos)
        self.target_rot.from_numpy(target_rot)
        self._kernel_solve(iters, tol, damping)
        return self.kin.q.to_numpy(), self.err.to_numpy()

    def palm_pose(self, q: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The palm's world (position (num_envs, 3) [m], rotation (num_envs, 3, 3)) at joint vectors q
        (num_envs, 23) [rad], or (None) at the q the last `solve` returned."""
        if q is not None:
            self.kin.q.from_numpy(np.asarray(q, np.float64))
        self.kin._kernel_forward()
        return self.kin.link_pos.to_numpy()[:, self.link], self.kin.link_rot.to_numpy()[:, self.link]


def rotation_matrices(theta: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotation matrices of the rotation vectors theta (n, 3) [rad] (Rodrigues, as pinocchio.exp3)."""
    theta = np.asarray(theta, np.float64)
    angle = np.linalg.norm(theta, axis=1)
    k = np.zeros((len(theta), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -theta[:, 2], theta[:, 1], -theta[:, 0]
    k -= np.transpose(k, (0, 2, 1))
    small = angle < 1e-8
    a = np.where(small, 1.0 - angle ** 2 / 6.0, np.sin(angle) / np.where(small, 1.0, angle))
    b = np.where(small, 0.5 - angle ** 2 / 24.0, (1.0 - np.cos(angle)) / np.where(small, 1.0, angle) ** 2)
    return np.eye(3) + a[:, None, None] * k + b[:, None, None] * (k @ k)
