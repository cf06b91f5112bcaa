"""No energy from nowhere: every push-out is bounded by a speed, a contact's impulse has its reaction,
and a free body keeps its energy. Each test checks a law: the speed a push-out may give, momentum
conservation, the kinetic energy of a free spinning body (Euler's equations conserve it)."""

from __future__ import annotations

import numpy as np
import pytest

from dexpour_ti.physics.config import CouplerConfig, Liquid, MugGeometry, WorldConfig
from dexpour_ti.physics.world import World

from .point_masses import PointMasses

G = 9.81


def test_a_mug_sunk_into_the_floor_rises_no_faster_than_the_depenetration_speed():
    """A mug placed 17 mm into the floor is pushed out at most at WorldConfig.max_depenetration_speed
    (and gravity), over substeps, not thrown out in one (17 mm in 1.04 ms is 16 m/s); counted."""
    cfg = WorldConfig(num_envs=1, max_particles=0, liquid=Liquid.PROXY, mug=MugGeometry())
    world = World(cfg)
    world.set_mug_pose(None, (0.3, 0.0, -0.017))
    caps = 0
    for _ in range(3):
        world.step()
        v, _ = world.mug_velocity()
        assert np.linalg.norm(v[0]) <= cfg.max_depenetration_speed + G * cfg.ctrl_dt + 1e-6, v
        caps += int(world.clamp_counts()["mug_depenetration_caps"][0])
    assert caps > 0
    assert world.mug_pose()[0][0, 2] > -1e-3  # out within 3 control steps (17 mm at 1 m/s: 17 ms)


def test_a_sphere_sunk_into_the_floor_leaves_at_the_depenetration_speed_over_all_iterations():
    """The cap bounds the substep's separation, not each iteration's: a ball 10 mm into the floor leaves
    at most at CouplerConfig.max_depenetration_speed, whatever the number of iterations."""
    cfg = WorldConfig(num_envs=1, max_particles=0, liquid=Liquid.PROXY, mug=None, gravity=(0.0, 0.0, 0.0))
    world = World(cfg)
    radius = 0.02
    ball = PointMasses(world, np.array([[[0.3, 0.0, radius - 0.010]]]), 0.1, radius)
    assert world.iterations > 1
    for _ in range(2):
        ball.step()
        up = ball.velocity()[0, 0, 2]
        assert 0 < up <= CouplerConfig().max_depenetration_speed * (1 + 1e-4), up


def test_a_particle_pushed_by_two_spheres_gives_each_its_reaction():
    """A particle overlapping two free spheres (3 mm and 1 mm) is pushed out of both; each sphere gets the
    reaction of its own push, so the three bodies' momentum stays zero (no gravity)."""
    cfg = WorldConfig(num_envs=1, max_particles=1, liquid=Liquid.PROXY, mug=None, gravity=(0.0, 0.0, 0.0))
    world = World(cfg)
    m_p, m_s, r_s = 0.01, 0.1, 0.02
    r_p = world.radius
    x0 = np.array([0.3, 0.0, 0.5])
    world.set_particles(None, x0[None, None], mass=m_p)
    a = x0 - np.array([r_p + r_s - 0.003, 0.0, 0.0])
    b = x0 + np.array([0.0, r_p + r_s - 0.001, 0.0])
    spheres = PointMasses(world, np.stack([a, b])[None], m_s, r_s)
    spheres.step()
    p_particle = m_p * world.particle_velocities()[0, 0].astype(float)
    p_spheres = m_s * spheres.velocity()[0]
    assert np.linalg.norm(p_spheres, axis=1).min() > 1e-4  # both were pushed
    total = p_particle + p_spheres.sum(axis=0)
    np.testing.assert_allclose(total, 0.0, atol=1e-6 * np.abs(p_particle).max() / 1e-3)


def test_a_particle_sunk_into_a_sphere_leaves_at_the_depenetration_speed():
    """A particle placed 6 mm into a sphere held still (6 mm in one substep would be metres per second) is
    pushed out over substeps, at most at CouplerConfig.max_depenetration_speed; counted."""
    cfg = WorldConfig(num_envs=1, max_particles=1, liquid=Liquid.PROXY, mug=None, gravity=(0.0, 0.0, 0.0))
    world = World(cfg)
    r_s, r_p = 0.02, world.radius
    x0 = np.array([0.3, 0.0, 0.5])
    world.set_particles(None, x0[None, None], mass=0.01)
    centre = x0 - np.array([r_p + r_s - 0.006, 0.0, 0.0])
    sphere = PointMasses(world, centre[None, None], np.inf, r_s)
    v_cap = CouplerConfig().max_depenetration_speed
    caps = 0
    for _ in range(2):
        sphere.step()
        apart = world.particle_velocities()[0, 0, 0]
        assert 0 < apart <= v_cap * (1 + 1e-3), apart
        caps += int(sphere.contacts.particle_sphere_depenetration_cap_count()[0])
    assert caps > 0


def test_two_proxies_squeezed_together_part_at_the_depenetration_speed():
    """Two proxy spheres whose centres start 6 mm apart (14 mm of overlap: 13 m/s over one substep) part
    over substeps at most at WorldConfig.max_depenetration_speed, with equal and opposite velocities
    (momentum kept); counted."""
    cfg = WorldConfig(num_envs=1, max_particles=2, liquid=Liquid.PROXY, mug=None, gravity=(0.0, 0.0, 0.0))
    world = World(cfg)
    x = np.array([[[0.3, 0.0, 0.5], [0.306, 0.0, 0.5]]])
    world.set_particles(None, x, mass=0.01)
    caps = 0
    for _ in range(2):
        world.step()
        v = world.particle_velocities()[0]
        apart = v[1, 0] - v[0, 0]
        assert 0 < apart <= cfg.max_depenetration_speed * (1 + 1e-3), v
        np.testing.assert_allclose(v[0] + v[1], 0.0, atol=1e-6)
        caps += int(world.clamp_counts()["particle_pair_depenetration_caps"][0])
    assert caps > 0


def test_a_proxy_sunk_into_the_floor_rises_at_the_depenetration_speed():
    """A proxy sphere 6 mm into the floor (6 m/s over one substep) rises over substeps at most at
    WorldConfig.max_depenetration_speed, against gravity; counted."""
    cfg = WorldConfig(num_envs=1, max_particles=1, liquid=Liquid.PROXY, mug=None)
    world = World(cfg)
    world.set_particles(None, np.array([[[0.3, 0.0, world.radius - 0.006]]]), mass=0.01)
    world.step()
    v = world.particle_velocities()[0, 0]
    assert 0 < v[2] <= cfg.max_depenetration_speed * (1 + 1e-3), v
    assert int(world.clamp_counts()["particle_static_depenetration_caps"][0]) > 0


@pytest.mark.parametrize("spheres", [1, 5])
def test_a_body_striking_the_mug_with_several_spheres_pushes_it_no_faster_than_itself(spheres):
    """A heavy body (spheres of infinite mass, a column of `spheres` along the mug's side) moving at
    3 m/s strikes a free mug: the mug is pushed at most at the body's speed plus
    max_depenetration_speed, however many of its spheres touch (each contact resolving the whole
    overlap through the mug alone would move it once per contact: five times the body's speed)."""
    cfg = WorldConfig(num_envs=1, max_particles=0, liquid=Liquid.PROXY, mug=MugGeometry(), gravity=(0.0, 0.0, 0.0))
    world = World(cfg)
    world.set_mug_pose(None, (0.3, 0.0, 0.5))
    r, speed = 0.015, 3.0
    zs = 0.5 + np.linspace(0.03, 0.15, spheres)
    centres = np.array([[[0.3 - cfg.mug.outer_radius - r - 0.002, 0.0, z] for z in zs]])
    body = PointMasses(world, centres, np.inf, r, velocity=np.broadcast_to([speed, 0.0, 0.0], centres.shape).copy())
    body.contacts.rs_body.from_numpy(np.zeros(spheres, np.int32))  # one rigid body
    fastest = 0.0
    for _ in range(6):
        body.step()
        fastest = max(fastest, float(np.linalg.norm(world.mug_velocity()[0][0])))
    assert 0.5 * speed < fastest <= speed + cfg.max_depenetration_speed, fastest


@pytest.mark.parametrize("spin, energy_tol, momentum_tol", [(200.0, 1e-3, 0.1), (20.0, 1e-3, 0.02)])
def test_a_free_spinning_mug_keeps_its_energy_and_angular_momentum(spin, energy_tol, momentum_tol):
    """A mug spinning about an axis 41 deg from its own in free fall (Euler's equations, torque-free)
    keeps its rotational kinetic energy and its world angular momentum over 1 s: at 200 rad/s (the spin
    of a mug flung from the hand; the first-order quaternion step lost 99 % of it in that second, an
    explicit gyroscopic term gains energy) and at 20 rad/s. The precession's first-order phase error
    moves the momentum's direction at high spin (13 precession turns in the second)."""
    from dexpour_ti.physics.scene import quat_to_matrix

    mug = MugGeometry()
    cfg = WorldConfig(num_envs=1, max_particles=0, liquid=Liquid.PROXY, mug=mug, gravity=(0.0, 0.0, 0.0))
    world = World(cfg)
    world.set_mug_pose(None, (0.3, 0.0, 0.5), omega=np.array([[0.75, 0.0, 0.65]]) * spin)
    inertia = np.diag(mug.mass_properties()[1])

    def energy_and_momentum() -> tuple[float, np.ndarray]:
        rot = quat_to_matrix(world.mug_pose()[1])[0]
        omega = world.mug_velocity()[1][0].astype(float)
        i_world = rot @ inertia @ rot.T
        return 0.5 * float(omega @ i_world @ omega), i_world @ omega

    e0, l0 = energy_and_momentum()
    de, dl = 0.0, 0.0
    for _ in range(60):
        world.step()
        e, angular = energy_and_momentum()
        de, dl = max(de, abs(e / e0 - 1.0)), max(dl, np.linalg.norm(angular - l0) / np.linalg.norm(l0))
    print(f"{spin} rad/s: energy within {de:.2e}, angular momentum within {dl:.2e}")
    assert de < energy_tol and dl < momentum_tol


def test_the_health_check_flags_a_mug_faster_than_a_push_and_a_fall_allow():
    """Checked every substep against energy: a free mug with nothing to push it (push_speed 0) may move
    at most 1.5 sqrt(max_depenetration_speed^2 + 2 g (reach_height - z)); one thrown faster is flagged
    at the end of that step, one just slower is not; a pusher's speed raises the bound."""
    cfg = WorldConfig(num_envs=3, max_particles=0, liquid=Liquid.PROXY, mug=MugGeometry())
    world = World(cfg)
    z = 1.0
    world.set_mug_pose(None, np.array([[0.0, 0.0, z]] * 3))
    com = z + world.mug_com_height
    bound = cfg.health_margin * np.sqrt(cfg.max_depenetration_speed ** 2 + 2 * G * (cfg.reach_height - com))
    world.set_mug_pose(None, np.array([[0.0, 0.0, z]] * 3),
                       velocity=np.array([[0.9 * bound, 0, 0], [1.1 * bound, 0, 0], [1.1 * bound, 0, 0]]))
    world.push_speed.from_numpy(np.array([0.0, 0.0, 2.0 * bound], np.float32))
    world.step()
    assert world.blown_up_envs().tolist() == [False, True, False]
