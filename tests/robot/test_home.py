"""The home pose: within limits, clear of the floor, palm where documented, pre-grasp reachable."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from dexpour_ti.robot import constants, ik


def _pregrasp_position():
    return np.add(constants.MUG_NOMINAL_POSITION, constants.PREGRASP_PALM_OFFSET)


def test_home_within_limits():
    assert np.all(constants.HOME_QPOS >= constants.POSITION_LOWER)
    assert np.all(constants.HOME_QPOS <= constants.POSITION_UPPER)


def test_home_palm_pose_is_the_documented_one():
    pose = ik.frame_pose(constants.HOME_QPOS)
    np.testing.assert_allclose(pose.translation, _pregrasp_position() + constants.HOME_PALM_OFFSET, atol=2e-4)
    err = np.linalg.norm(pin.log3(pose.rotation.T @ constants.SIDE_GRASP_PALM_ROTATION))
    assert err < 1e-3


def test_home_spheres_clear_the_floor_and_the_mug(robot_model):
    from dexpour_ti.robot.kinematics import BatchedKinematics

    kin = BatchedKinematics(robot_model, 1)
    kin.forward(constants.HOME_QPOS[None])
    centres, radii = kin.sphere_positions()[0], robot_model.sphere_radius
    base = robot_model.sphere_link == robot_model.link_index("panda_link0")  # bolted to the floor
    assert np.all(centres[~base, 2] - radii[~base] > 0.01)
    mug_axis = np.asarray(constants.MUG_NOMINAL_POSITION[:2])
    dist = np.linalg.norm(centres[:, :2] - mug_axis, axis=1) - radii
    assert np.all(dist > constants.MUG_OUTER_DIAMETER / 2)


def test_pregrasp_beside_the_mug_is_reachable_from_home(robot_model):
    """Damped-least-squares IK from home along a straight palm path reaches the pre-grasp pose."""
    from dexpour_ti.robot.kinematics import BatchedKinematics

    start = constants.HOME_QPOS.copy()
    goal = _pregrasp_position()
    home = np.asarray(ik.frame_pose(start).translation)
    q = start
    for s in np.linspace(0.0, 1.0, 11)[1:]:
        target = pin.SE3(constants.SIDE_GRASP_PALM_ROTATION, home + s * (goal - home))
        q_next, err = ik.solve_pose(q, target)
        assert err < 1e-4
        assert np.abs(q_next - q).max() < 0.3  # a continuous path, no flip of the arm
        q = q_next
    kin = BatchedKinematics(robot_model, 1)
    kin.forward(q[None])
    centres, radii = kin.sphere_positions()[0], robot_model.sphere_radius
    hand = robot_model.sphere_link >= robot_model.link_index("palm_link")
    assert np.all(centres[hand, 2] - radii[hand] > 0.0)  # the hand does not touch the floor
