"""The batched palm IK on the device against Pinocchio's (robot/ik.solve_pose, per configuration): the
same damped-least-squares iterations from the same start reach the same joints and error, to rounding,
for targets within the arm's reach and for targets out of it; its log3 and the batched exp3 against
Pinocchio's, near 0 and near pi too."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dexpour_ti.robot import constants, ik
from dexpour_ti.robot.palm_ik import BatchedPalmIK, rotation_matrices

B = 24


@pytest.fixture(scope="module")
def cases(robot_model):
    rng = np.random.default_rng(3)
    q0 = np.clip(constants.HOME_QPOS + rng.uniform(-0.3, 0.3, (B, constants.DOF)), constants.POSITION_LOWER,
                 constants.POSITION_UPPER)
    pos, rot = [], []
    for i in range(B):
        T = ik.frame_pose(q0[i])
        far = 1.5 if i % 4 == 0 else 0.01  # every fourth target about 1.5 m away: out of the arm's reach
        pos.append(T.translation + rng.uniform(-far, far, 3))
        rot.append(pin.exp3(rng.uniform(-0.05, 0.05, 3)) @ T.rotation)
    return q0, np.array(pos), np.array(rot)


@pytest.mark.parametrize("iters, tol", [(10, 1e-4), (200, 1e-5)])
def test_the_batched_palm_ik_is_pinocchios(robot_model, cases, iters, tol):
    q0, pos, rot = cases
    q, err = BatchedPalmIK(robot_model, B).solve(q0, pos, rot, iters=iters, tol=tol)
    ref = [ik.solve_pose(q0[i], pin.SE3(rot[i], pos[i]), iters=iters, tol=tol) for i in range(B)]
    q_ref, err_ref = np.array([r[0] for r in ref]), np.array([r[1] for r in ref])
    # within reach the same to rounding; out of it the iterations press the arm on its limits, where
    # rounding differences grow: within 1e-6 rad over the env's 10 iterations (over 200, a chaotic path
    # either solver takes anew)
    far = np.arange(B) % 4 == 0
    np.testing.assert_allclose(q[~far], q_ref[~far], rtol=0, atol=1e-10)
    np.testing.assert_allclose(err[~far], err_ref[~far], rtol=0, atol=1e-10)
    if iters == 10:
        np.testing.assert_allclose(q[far], q_ref[far], rtol=0, atol=1e-6)
        np.testing.assert_allclose(err[far], err_ref[far], rtol=0, atol=1e-6)
    assert (err[far] > 0.1).all() and (err[~far] < 0.01).all()  # both kinds were met


def test_palm_pose_is_pinocchios_frame(robot_model, cases):
    q0, _, _ = cases
    pos, rot = BatchedPalmIK(robot_model, B).palm_pose(q0)
    for i in range(B):
        T = ik.frame_pose(q0[i])
        np.testing.assert_allclose(pos[i], T.translation, atol=1e-12)
        np.testing.assert_allclose(rot[i], T.rotation, atol=1e-12)


def test_exp3_and_log3_are_pinocchios_near_zero_and_pi():
    rng = np.random.default_rng(4)
    axes = rng.normal(size=(6, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    theta = np.concatenate([axes[:2] * 1e-9, axes[2:4] * 1.0, axes[4:] * (np.pi - 1e-4)])
    rots = rotation_matrices(theta)
    for t, r in zip(theta, rots):
        np.testing.assert_allclose(r, pin.exp3(t), atol=1e-12)
    import taichi as ti

    from dexpour_ti.robot.palm_ik import log3

    out = ti.Vector.field(3, ti.f64, shape=len(rots))
    mats = ti.Matrix.field(3, 3, ti.f64, shape=len(rots))
    mats.from_numpy(rots)

    @ti.kernel
    def logs():
        for i in range(len(rots)):
            out[i] = log3(mats[i])

    logs()
    for got, r in zip(out.to_numpy(), rots):
        np.testing.assert_allclose(got, pin.log3(r), atol=1e-6)
