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
