"""Named robot constants agree with the URDF; the mass is Pinocchio's."""

from __future__ import annotations

import numpy as np

from dexpour_ti.robot import constants
from dexpour_ti.robot.model import load_urdf


def test_joint_names_and_groups():
    assert len(constants.JOINT_NAMES) == constants.DOF == 23
    assert constants.JOINT_NAMES[:7] == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert len(set(constants.JOINT_NAMES)) == 23


def test_limits_match_urdf():
    urdf = load_urdf()
    for i, name in enumerate(constants.JOINT_NAMES):
        lim = urdf.joint_map[name].limit
        assert constants.POSITION_LOWER[i] == lim.lower, name
        assert constants.POSITION_UPPER[i] == lim.upper, name
        assert constants.VELOCITY_LIMIT[i] == lim.velocity, name
        assert constants.URDF_EFFORT_LIMIT[i] == lim.effort, name
    assert np.all(constants.POSITION_LOWER < constants.POSITION_UPPER)


def test_simulated_effort_limits_are_actuator_realistic():
    hand = constants.EFFORT_LIMIT[constants.NUM_ARM_DOF :]
    assert np.all(hand == constants.ALLEGRO_EFFORT_LIMIT) and constants.ALLEGRO_EFFORT_LIMIT < 1.0
    np.testing.assert_array_equal(constants.EFFORT_LIMIT[:7], constants.URDF_EFFORT_LIMIT[:7])


def test_pd_gains_cover_every_joint():
    assert constants.STIFFNESS.shape == constants.DAMPING.shape == (23,)
    assert np.all(constants.STIFFNESS > 0) and np.all(constants.DAMPING > 0)


def test_total_mass_matches_pinocchio(robot_model, pin_robot):
    ref = sum(inertia.mass for inertia in pin_robot.model.inertias)
    assert abs(robot_model.total_mass - ref) < 1e-9
    # Panda arm (~17 kg with the link0 base) + Allegro (~1.1 kg): a sanity range, not a tuned value
    assert 15.0 < robot_model.total_mass < 20.0
