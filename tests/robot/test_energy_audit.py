"""The energy audit: energy comes only from the drives and gravity. Over any span the mechanical energy of
robot, mug and liquid (kinetic + potential; the robot's from Pinocchio) rises by no more than the drives'
work (PD and feed-forward, gravity compensation included: `robot/energy.py`); contacts, push-outs,
friction and clamps may only take energy away. The grasp's 3 s hold is audited in test_grasp.py."""

from __future__ import annotations

import numpy as np
import pytest

from dexpour_ti.robot import constants
from dexpour_ti.robot.energy import drive_work, mechanical_energy
from dexpour_ti.robot.pour_scene import build_scene
from dexpour_ti.robot.stress import random_target_scene

pytestmark = pytest.mark.slow

DROP_X = (-0.02, 0.0, 0.02, 0.04)
"""[m] from x = 0.39: the filled mug's drop onto the index finger of the hand at home (its top at z =
0.195 m, 5.5 cm below the mug's bottom) lands on the finger's side, its middle, its far edge, or
misses it (the control: a fall onto the floor)."""


def _audit(robot, step, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Per env over `steps` control steps: the largest E(t) - E(0) - W(0, t) [J], and the potential
    energy the mug and its liquid released (their start minus their lowest) [J]."""
    e0, w0 = mechanical_energy(robot), drive_work(robot)
    pe0 = e0["mug_potential"] + e0["liquid_potential"]
    pe_low, worst = pe0.copy(), np.full(robot.num_envs, -np.inf)
    for k in range(steps):
        step(k)
        e = mechanical_energy(robot)
        worst = np.maximum(worst, e["total"] - e0["total"] - (drive_work(robot) - w0))
        pe_low = np.minimum(pe_low, e["mug_potential"] + e["liquid_potential"])
    return worst, pe0 - pe_low


def test_a_filled_mug_dropped_onto_the_still_hand_gains_no_energy():
    """The drives hold the home pose; the mug (proxies, 70 %) falls onto the fingers, tumbles off and
    comes to rest on the floor: the total never rises above its start plus the drives' work by more
    than 1 % of the potential energy the fall releases (measured: -0.03 %, the hand's drives absorb
    the blow)."""
    n = len(DROP_X)
    sc = build_scene(n, "proxy", fill=0.7, num_proxies=32, capacity=32, bowl_xy=None)
    pos = np.array([[0.39 + dx, -0.05, 0.25] for dx in DROP_X])
    sc.world.set_mug_pose(None, pos)
    sc.place_liquid(None, pos)
    sc.robot.set_targets(np.broadcast_to(constants.HOME_QPOS, (n, constants.DOF)).copy())
    worst, released = _audit(sc.robot, lambda k: sc.robot.step(), 120)
    print(f"drop onto the hand: released {np.round(released, 3)} J, largest gain over the drives' work "
          f"{np.round(worst, 5)} J")
    assert released.min() > 1.5  # every mug fell to the floor (0.25 m and more)
    hit = drive_work(sc.robot) != 0.0
    assert hit[:3].all() and not hit[3]  # the first three struck the hand, the last missed it
    assert np.all(worst <= 0.01 * released)
    assert not sc.world.blown_up_envs().any()


def test_random_joint_targets_never_gain_more_than_the_drives_work():
    """The drives working: random joint targets (new every 0.5 s) swing the arm and hand, which knock
    the filled mug about; in no env does the mechanical energy rise above the drives' work (beyond
    float rounding: 1 mJ; measured: at least 0.77 J below it)."""
    sc = random_target_scene(16, "proxy", 32, seed=0)
    worst, _ = _audit(sc.robot, sc.advance, 90)
    print(f"random targets: largest gain over the drives' work per env {np.round(np.sort(worst)[-4:], 4)} J")
    assert np.all(worst <= 1e-3), worst
    assert not sc.world.blown_up_envs().any()
