"""Sphere contacts: a sphere's contact with the mug exchanges momentum and nothing else (a ball hitting a
free mug in zero gravity conserves the pair's linear momentum), spheres that touch nothing leave the
world's own step exactly as it is, and a sphere rests on the floor by impulses that carry its weight."""

from __future__ import annotations

import numpy as np
import pytest

from dexpour_ti.physics import scene
from dexpour_ti.physics.config import Liquid, MugGeometry, WorldConfig
from dexpour_ti.physics.world import World

from .point_masses import PointMasses

BALL_MASS = 0.1  # [kg]
BALL_RADIUS = 0.02  # [m]


@pytest.mark.slow
def test_a_ball_hitting_a_free_mug_conserves_momentum():
    mug = MugGeometry()
    cfg = WorldConfig(num_envs=2, max_particles=0, liquid=Liquid.PROXY, mug=mug, gravity=(0.0, 0.0, 0.0))
    world = World(cfg)
    world.set_mug_pose(None, (0.0, 0.0, 0.5))  # in the air, at rest
    m_mug = mug.mass_properties()[0]
    z = 0.5 + world.mug_com_height
    start = np.zeros((2, 1, 3))
    start[:, 0] = (-0.1, 0.0, z)  # 1.8 cm from the wall, level with the mug's COM
    speed = np.array([1.0, 2.0])  # [m/s] along +x, one per env
    velocity = np.zeros_like(start)
    velocity[:, 0, 0] = speed
    ball = PointMasses(world, start, BALL_MASS, BALL_RADIUS, velocity=velocity)
    ball.contacts.set_friction(None, 0.0, 0.0)
    for _ in range(6):  # 0.1 s: contact and separation
        ball.step()
    v_mug, w_mug = world.mug_velocity()
    v_ball = ball.velocity()[:, 0]
    p0 = BALL_MASS * speed
    p = BALL_MASS * v_ball[:, 0] + m_mug * v_mug[:, 0]
    print(f"ball {v_ball[:, 0]} m/s, mug {v_mug[:, 0]} m/s; momentum {p} of {p0} kg m/s")
    assert np.all(v_mug[:, 0] > 0.1 * speed)  # they did collide
    np.testing.assert_allclose(p, p0, rtol=1e-3)
    # a central hit along x: nothing sideways, no spin
    assert np.abs(v_mug[:, 1:]).max() < 1e-4 * speed.max() and np.abs(w_mug).max() < 1e-2


@pytest.mark.slow
def test_spheres_that_touch_nothing_change_nothing():
    mug = MugGeometry()
    cfg = WorldConfig(num_envs=2, max_particles=8, liquid=Liquid.PROXY, mug=mug)
    pts = scene.mug_to_world(scene.place_spheres(mug, 8, cfg.proxy_radius), (0.3, 0.0, 0.0))
    worlds = []
    for _ in range(2):
        w = World(cfg)
        w.set_mug_pose(None, (0.3, 0.0, 0.0))
        w.set_particles(None, np.broadcast_to(pts, (2, *pts.shape)), mass=0.02)
        worlds.append(w)
    alone, coupled = worlds
    far = np.zeros((2, 3, 3))
    far[..., 0], far[..., 2] = -1.0, np.array([0.3, 0.5, 0.7])  # a metre away, in the air
    spheres = PointMasses(coupled, far, 1.0, 0.05)
    for _ in range(20):
        alone.step()
        spheres.step()
    np.testing.assert_array_equal(alone.particle_positions(), coupled.particle_positions())
    for a, b in zip(alone.mug_pose(), coupled.mug_pose()):
        np.testing.assert_array_equal(a, b)
    assert np.abs(spheres.contacts.sphere_impulses()).max() == 0.0


def test_a_ball_rests_on_the_floor_by_impulses_alone():
    """A ball under its weight, dropped from 5 cm, comes to rest on the floor through the coupler's
    static contacts (nothing projects it out): after 0.5 s it overlaps the floor by under 0.05 mm, is
    at rest, and the floor's mean force on it over the last step is its weight (Newton's third law
    through the impulses, within 0.5 %)."""
    cfg = WorldConfig(num_envs=1, max_particles=0, liquid=Liquid.PROXY, mug=None, gravity=(0.0, 0.0, 0.0))
    world = World(cfg)
    weight = np.array([0.0, 0.0, -BALL_MASS * 9.81])
    start = np.array([[[0.3, 0.0, BALL_RADIUS + 0.05]]])
    ball = PointMasses(world, start, BALL_MASS, BALL_RADIUS, force=weight)
    for _ in range(30):
        ball.step()
    x_end = ball.x_pred + ball.contacts.rs_imp_sub.to_numpy() / BALL_MASS  # where the last substep's solve put it
    z = x_end[0, 0, 2]
    force = ball.contacts.sphere_impulses()[0, 0] / (cfg.dt ** 2 * cfg.substeps)
    v = (x_end - ball.x_start)[0, 0] / cfg.dt
    print(f"ball on the floor: overlap {(BALL_RADIUS - z) * 1e3:.4f} mm, speed {np.linalg.norm(v):.2e} m/s, "
          f"floor force {force} N against a weight of {-weight[2]:.4f} N")
    assert abs(BALL_RADIUS - z) < 5e-5
    assert np.linalg.norm(v) < 1e-3
    np.testing.assert_allclose(force, -weight, rtol=5e-3, atol=1e-4)
