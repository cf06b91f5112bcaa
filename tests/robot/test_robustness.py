"""The full scene under uniformly random joint targets: no NaN, no env blown up, no sphere deeper
than 2 mm in the floor or in the mug's solid. (The issue's figure is 64 envs x 2000 steps, which
`bench/robustness.py` runs; CI runs 16 envs x 300 steps.)"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dexpour_ti.robot import constants, ik
from dexpour_ti.robot.coupling import STOP_LOCK
from dexpour_ti.robot.stress import random_target_scene, sphere_depths

from .implicit import factor_error, implicit_system

pytestmark = pytest.mark.slow  # (make test-fast leaves these out)

NUM_ENVS, STEPS = 16, 300


def test_random_joint_targets_stay_healthy():
    sc = random_target_scene(NUM_ENVS, "proxy", 32, seed=5)
    worst_floor = worst_mug = 0.0
    limit_clamps = stop_locks = 0
    for k in range(STEPS):
        sc.advance(k)
        limit_clamps += int(sc.robot.limit_clamp_count().sum())
        stop_locks += int(sc.robot.stop_lock_count().sum())
        if k % 5 == 0:
            q, qd = sc.robot.state()
            assert np.all(np.isfinite(q)) and np.all(np.isfinite(qd))
            assert not sc.world.blown_up_envs().any(), f"step {k}: envs {np.flatnonzero(sc.world.blown_up_envs())}"
            floor, mug = sphere_depths(sc.robot)
            worst_floor, worst_mug = max(worst_floor, float(floor.max())), max(worst_mug, float(mug.max()))
        if k % 25 == 0:
            _assert_kept_factors_are_current(sc.robot)
    print(f"random targets: deepest sphere in the floor {worst_floor * 1e3:.2f} mm, in the mug {worst_mug * 1e3:.2f} mm, "
          f"stops met in the iterations {stop_locks}, joints clamped at a stop after the solve {limit_clamps}")
    # the stops the iterations meet are locked there, so none is left to clamp after the solve
    assert stop_locks > 0 and limit_clamps == 0
    assert np.all(np.isfinite(sc.world.particle_positions()))
    assert worst_floor < 0.002
    assert worst_mug < 0.002


def _assert_kept_factors_are_current(robot):
    """M is kept over the control step and each system's factor while its drives' effort limits and
    the stops' locks bind as they did: the factors left after a step are those of the kept M with the
    last substep's explicit drives and locks (the contacts' only where a sphere was listed)."""
    dyn, h = robot.dyn, robot.h
    M = dyn.M.to_numpy()
    assert factor_error(dyn.A.to_numpy(), implicit_system(M, dyn.factor_explicit.to_numpy(), h)) < 1e-12
    valid = robot.a_valid.to_numpy() == 1
    ref = implicit_system(M, robot.a_explicit.to_numpy(), h, robot.a_locked.to_numpy(), STOP_LOCK)
    assert valid.any()
    assert factor_error(robot.a_full.to_numpy()[valid], ref[valid]) < 1e-12
    # each system is factored at most once a substep (kept unless an effort limit starts or stops
    # binding; a stop met within the iterations factors the contacts' system once more)
    fresh = robot.factorisation_count() - robot.stop_lock_count()
    assert np.all(fresh <= 2 * robot.world.cfg.substeps), fresh


def test_sphere_depths_measure_overlap_exactly():
    """The depth measure itself: with the mug moved so that its outer wall cuts 1.5 mm into a sphere
    from the side, that sphere reads 1.5 mm (the reference the test above relies on)."""
    sc = random_target_scene(1, "proxy", 1, seed=0)
    mug, r = sc.world.cfg.mug, sc.model.sphere_radius
    centres = sc.robot.kin.sphere_positions()[0]
    for s in (30, 70):  # a palm sphere and a finger sphere
        c = centres[s]
        sc.world.set_mug_pose(None, [c[0] - (mug.outer_radius + r[s] - 0.0015), c[1], max(c[2] - mug.height / 2, 0.0)])
        _, depth = sphere_depths(sc.robot)
        assert abs(depth[0, s] - 0.0015) < 1e-5, (s, depth[0, s])


def test_a_mug_that_cannot_move_stops_the_hand():
    """The palm driven 4 cm down into a mug that cannot move (kinematic: as pinned as a mug pressed
    into the floor) stops on its rim through contact impulses alone (the coupling has no position
    projection): the palm's spheres carry the arm's effective inverse mass into the solve, and the
    articulation feels the reaction as joint torque. With the palm at rest on the rim, the mean
    contact torque on the arm balances the drives' (static equilibrium; measured 0.4 %: the response
    goes through the whole implicit system, the arm-hand inertia coupling included). The mug is held
    3 cm above the floor, so that the fingers hanging past its rim stay clear of the floor and only the
    mug pushes back. Without the arm's mass in the solve (W = 0) the palm went 25 mm into the wall."""
    sc = random_target_scene(1, "proxy", 1, seed=0)
    x0, lift = 0.55, 0.03
    sc.world.set_mug_pose(None, (x0, 0.0, lift), kinematic=True)
    sc.world.set_particles(None, np.array([[[x0, 0.0, lift + 0.03]]]))
    down = pin.utils.rpyToMatrix(np.pi, 0.0, 0.0)  # palm facing the floor
    q = constants.HOME_QPOS.copy()
    worst = 0.0
    contact, drive = np.zeros(constants.NUM_ARM_DOF), np.zeros(constants.NUM_ARM_DOF)
    capped = 0
    for k in range(150):
        z = lift + 0.35 + (0.14 - 0.35) * min(k / 90, 1.0)  # palm centre to 4 cm below the rim
        q, _ = ik.solve_pose(q, pin.SE3(down, np.array([x0, 0.0, z])), iters=30)
        sc.robot.set_targets(q[None])
        sc.robot.step()
        worst = max(worst, float(sphere_depths(sc.robot)[1].max()))
        if k >= 120:  # at rest on the rim: the contact torque J^T f against the drives
            arm = slice(0, constants.NUM_ARM_DOF)
            contact += sc.robot.contact_torque()[0, arm] / 30
            drive += sc.robot.drive_torque()[0, arm] / 30
        capped += int(sc.robot.contacts.depenetration_cap_count().sum())
    final = float(sphere_depths(sc.robot)[1].max())
    balance = np.linalg.norm(contact + drive) / np.linalg.norm(drive)
    print(f"hand on a pinned mug: deepest sphere {worst * 1e3:.2f} mm, at the end {final * 1e3:.2f} mm, "
          f"overlaps past one iteration's depenetration {capped}; mean arm "
          f"drive torque {np.round(drive, 1)} N m, contact torque {np.round(contact, 1)} N m (off by {balance:.1%})")
    assert final > -0.0005  # still on the rim (within half a millimetre)
    assert worst < 0.002
    assert capped == 0  # every overlap resolved within the iteration it appeared in
    assert np.abs(drive[1]) > 20.0  # the shoulder drive is pushing down hard
    assert balance < 0.01
