"""Rigid validation in proxy mode, against analytic references: free flight, resting contact, friction.

One world of 8 envs, each its own experiment (which also exercises batching):
  env 0: one sphere in free flight          env 1: a stack of 5 spheres on the floor
  env 2: the mug on the level floor         env 3: the mug on a 10 deg incline (mu_s 0.3: sticks)
  env 4: the mug on a 25 deg incline (slides with g (sin - mu_k cos))
  envs 5, 6, 7: repeat experiments 1, 2, 0
"""

from __future__ import annotations

import numpy as np
import pytest

from dexpour_ti.physics.config import Liquid, MugGeometry, WorldConfig
from dexpour_ti.physics.energy import world_energy
from dexpour_ti.physics.scene import axis_angle_quat
from dexpour_ti.physics.world import World

G = 9.81
MU_S, MU_K = 0.3, 0.25
R = 0.01  # proxy sphere radius [m]
TILTS = np.radians([0.0, 0.0, 0.0, 10.0, 25.0])
V0 = np.array([0.5, -0.2, 3.0])
X0 = np.array([0.0, 0.0, 1.0])
PARK = np.array([1.0, 0.6, 0.0])  # where the mug waits in envs that do not use it
SCENARIOS = [0, 1, 2, 3, 4, 1, 2, 0]


def _config(num_envs: int) -> WorldConfig:
    return WorldConfig(num_envs=num_envs, max_particles=5, liquid=Liquid.PROXY, proxy_radius=R,
                       static_friction=MU_S, dynamic_friction=MU_K, mug=MugGeometry())


def _reset(world: World, envs: list[int], scenario: list[int]) -> None:
    """Put env envs[k] into experiment scenario[k] (see module docstring)."""
    for env, sc in zip(envs, scenario):
        pos = np.zeros((1, 5, 3))
        vel = np.zeros((1, 5, 3))
        count = 0
        if sc == 0:
            pos[0, 0], vel[0, 0], count = X0, V0, 1
        elif sc == 1:
            pos[0, :, 2] = R + 2 * R * np.arange(5)
            count = 5
        world.set_particles([env], pos, vel, counts=[count], mass=0.02)
        world.set_floor_tilt([env], TILTS[sc])
        if sc in (0, 1):
            world.set_mug_pose([env], PARK)
        else:
            world.set_mug_pose([env], (0.0, 0.0, 0.0), axis_angle_quat((0, 1, 0), TILTS[sc]))


def _energy(world: World) -> np.ndarray:
    """Total mechanical energy per env [J] (particles + mug), potential measured along world z."""
    return sum(world_energy(world).values())


@pytest.fixture(scope="module")
def run():
    world = World(_config(8))
    _reset(world, list(range(8)), SCENARIOS)
    e0 = _energy(world)
    p0, q0 = world.mug_pose()
    traj, spheres, energies = [], [], []
    slid = np.zeros(8, np.int64)  # the mugs' static friction at the cone over the first second
    for k in range(300):  # 5 s
        world.step()
        if k < 60:
            slid += world.clamp_counts()["mug_friction_cone_clamps"]
        traj.append(world.mug_pose()[0])
        spheres.append(world.particle_positions()[:, :5].copy())
        energies.append(_energy(world))
    return {"world": world, "traj": np.array(traj), "spheres": np.array(spheres), "e0": e0, "slid": slid,
            "energy": np.array(energies), "p0": p0, "q0": q0}


def test_free_flight_matches_the_exact_discrete_solution(run):
    world = run["world"]
    h, n_sub = world.cfg.dt, world.cfg.substeps
    for step in (5, 30):  # after 1/12 s and 0.5 s
        n = step * n_sub
        g = np.array(world.cfg.gravity)
        # symplectic Euler: v_k = v0 + k h g, x_n = x0 + h sum_{k=1..n} v_k
        exact = X0 + n * h * V0 + h * h * g * n * (n + 1) / 2
        got = run["spheres"][step - 1, 0, 0]
        # float32 positions: one rounding (half an ulp of |x|) per substep at most
        tol = n * 0.5 * np.spacing(np.float32(np.abs(exact).max())) * 2
        np.testing.assert_allclose(got, exact, rtol=0, atol=tol)


def test_stack_of_five_spheres_stays_put(run):
    start = R + 2 * R * np.arange(5)
    final = run["spheres"][-1, 1, :, :]
    assert np.abs(final[:, 2] - start).max() < 1e-3
    assert np.abs(final[:, :2]).max() < 1e-3
    assert run["energy"][-1, 1] <= run["e0"][1] + 1e-6  # no energy gain


def test_mug_resting_on_the_floor_stays_put(run):
    drift = np.linalg.norm(run["traj"][:, 2] - run["p0"][2], axis=1).max()
    print(f"mug at rest: max drift over 5 s {drift * 1e3:.3f} mm")
    assert drift < 1e-3
    assert run["energy"][:, 2].max() <= run["e0"][2] + 1e-5


def test_mug_sticks_below_the_friction_angle(run):
    assert np.tan(TILTS[3]) < MU_S
    drift = np.linalg.norm(run["traj"][:120, 3] - run["p0"][3], axis=1).max()  # 2 s
    print(f"mug on 10 deg incline: drift over 2 s {drift * 1e3:.3f} mm")
    assert drift < 1e-3
    assert run["slid"][3] == 0  # its friction never met the cone


def test_mug_slides_above_the_friction_angle_with_coulomb_acceleration(run):
    th = TILTS[4]
    down = np.array([np.cos(th), 0.0, -np.sin(th)])
    s = (run["traj"][:60, 4] - run["p0"][4]) @ down  # the first second
    t = np.arange(1, 61) / 60.0
    a = 2 * np.polyfit(t[12:], s[12:], 2)[0]
    expected = G * (np.sin(th) - MU_K * np.cos(th))
    print(f"sliding acceleration {a:.3f} m/s^2, analytic {expected:.3f}")
    assert abs(a - expected) < 0.1 * expected
    assert run["slid"][4] > 0  # at the cone: counted


def test_env_leaving_the_world_is_flagged_and_frozen(run):
    """The sliding mug runs off the end of the world (z < -0.5 m) within 5 s: env 4 only."""
    flags = run["world"].blown_up_envs()
    assert flags.tolist() == [False, False, False, False, True, False, False, False]
    assert np.all(np.isfinite(run["traj"]))


@pytest.mark.slow
def test_batch_invariance_and_determinism(run):
    """Env 1 of the batch of 8 evolves exactly as the same experiment alone and as its twin env 5;
    reruns are identical."""
    np.testing.assert_array_equal(run["spheres"][:, 1], run["spheres"][:, 5])
    np.testing.assert_array_equal(run["traj"][:, 2], run["traj"][:, 6])
    alone = World(_config(1))
    _reset(alone, [0], [1])
    for _ in range(300):
        alone.step()
    np.testing.assert_array_equal(alone.particle_positions()[0, :5], run["spheres"][-1, 1])
    _reset(alone, [0], [1])
    for _ in range(300):
        alone.step()
    np.testing.assert_array_equal(alone.particle_positions()[0, :5], run["spheres"][-1, 1])


def test_a_nan_in_one_env_is_flagged_there_only_and_cleared_by_reset(run):
    world = run["world"]
    v = world.v.to_numpy()
    v[0, 0] = np.nan
    world.v.from_numpy(v)
    before = world.particle_positions()[1:4].copy()
    world.step()
    flags = world.blown_up_envs()
    assert flags[0] and not flags[1:4].any() and not flags[5:].any()
    assert np.all(np.isfinite(world.particle_positions()[1:4]))
    assert np.abs(world.particle_positions()[1:4] - before).max() < 1e-3  # the others went on normally
    _reset(world, [0], [0])
    world.step()
    assert not world.blown_up_envs()[0]
    assert np.all(np.isfinite(world.particle_positions()[0]))
