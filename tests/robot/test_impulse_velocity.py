"""The contacts' move of the joints keeps every joint within its velocity limit: a fingertip started
6 mm inside the wall of a pinned mug is pushed out by impulses whose step, dq / h on a light finger,
would carry joints past their limits; they are held at the limit and counted."""

from __future__ import annotations

import numpy as np

from dexpour_ti.robot import constants
from dexpour_ti.robot.pour_scene import build_scene


def test_a_finger_pushed_out_of_a_pinned_mug_stays_within_its_velocity_limits():
    sc = build_scene(1, "proxy", fill=0.7)
    robot = sc.robot
    tip = robot.kin.sphere_positions()[0, robot.tip_spheres[0]]
    mug = sc.world.cfg.mug
    centre = tip - np.array([mug.outer_radius - 0.006, 0.0, mug.height / 2])
    sc.world.set_mug_pose(None, centre[None], kinematic=True)
    clamps = 0
    for _ in range(3):
        robot.set_targets(np.asarray(constants.HOME_QPOS)[None])
        robot.step()
        _, qd = robot.state()
        assert (np.abs(qd[0]) <= constants.VELOCITY_LIMIT * (1 + 1e-9)).all(), np.abs(qd[0]) / constants.VELOCITY_LIMIT
        clamps += int(robot.clamp_counts()["impulse_velocity_clamps"][0])
    assert clamps > 0  # the bound did bite, and was counted


def test_the_drive_steps_stop_clamp_and_effort_saturation_are_counted():
    """A finger joint started at 5 rad/s 1 mrad below its upper stop is carried past it by the drive step
    and held there (counted, its velocity into the stop removed); a target a radian away asks the
    finger's drive for more than its effort limit (counted); a robot at rest on its targets counts
    neither."""
    sc = build_scene(1, "proxy", fill=0.7)
    robot = sc.robot
    j = constants.NUM_ARM_DOF + 1  # the index finger's second joint
    q = np.asarray(constants.HOME_QPOS, float)[None].copy()
    robot.reset(q, targets=q)
    robot.step()
    quiet = robot.clamp_counts()
    assert quiet["drive_stop_clamps"][0] == 0 and quiet["effort_saturations"][0] == 0
    q[0, j] = constants.POSITION_UPPER[j] - 1e-3
    qd = np.zeros_like(q)
    qd[0, j] = 5.0
    robot.reset(q, qd, targets=q)
    robot.step()
    counts = robot.clamp_counts()
    assert counts["drive_stop_clamps"][0] > 0
    assert robot.state()[0][0, j] <= constants.POSITION_UPPER[j] + 1e-12
    target = q.copy()
    target[0, j] = constants.POSITION_UPPER[j] - 1.0
    robot.reset(q, targets=target)
    robot.step()
    assert robot.clamp_counts()["effort_saturations"][0] > 0
