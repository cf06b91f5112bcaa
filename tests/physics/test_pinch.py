"""Coulomb friction of a pinch: two force-driven jaws squeeze a filled mug in the air with a known
force N each; the mug slips if and only if 2 mu N < (mug + liquid) g.

The jaws are point masses placed through the sphere contacts, with mass only along the squeeze axis
(effective inverse mass diag(1/m, 0, 0): held in y and z, free to press in x), integrated here as
XPBD particles: each substep the impulse the world gave them moves them, then the squeeze force
drives them on. Coulomb must hold for the substep as a whole, not per constraint iteration:
clamped per iteration, four iterations let the grip carry up to about four times mu N; a contact
that gives up its friction anchor as soon as it slides carries too little (about 0.6 mu N here).
Threshold mu* = (m_mug + m_liquid) g / (2 N); swept at 0.7 to 2 mu*.
"""

from __future__ import annotations

import numpy as np
import pytest

from dexpour_ti.physics import scene
from dexpour_ti.physics.config import Liquid, MugGeometry, WorldConfig
from dexpour_ti.physics.world import World

from .point_masses import PointMasses

pytestmark = pytest.mark.slow  # (make test-fast leaves these out)

SQUEEZE = 5.0  # [N] per jaw
JAW_MASS = 0.05  # [kg] along the squeeze axis
JAW_RADIUS = 0.01  # [m]
PROXY_MASS = 0.05  # [kg] each of 4 proxy spheres: the liquid
RATIOS = np.array([0.7, 0.8, 0.9, 1.1, 1.25, 2.0])  # mu / mu at the slip threshold
SECONDS = 0.25


def test_pinch_slips_iff_two_mu_n_is_below_the_weight():
    mug = MugGeometry()
    total_mass = mug.mass_properties()[0] + 4 * PROXY_MASS
    g = 9.81
    mu_threshold = total_mass * g / (2.0 * SQUEEZE)
    mu = RATIOS * mu_threshold
    B = len(RATIOS)
    cfg = WorldConfig(num_envs=B, max_particles=4, liquid=Liquid.PROXY, proxy_radius=0.01, mug=mug,
                      gravity=(0.0, 0.0, -g))
    world = World(cfg)
    base = np.array([0.0, 0.0, 0.3])
    world.set_mug_pose(None, base)
    pts = scene.mug_to_world(scene.place_spheres(mug, 4, 0.01), base)
    world.set_particles(None, np.broadcast_to(pts, (B, *pts.shape)), mass=PROXY_MASS)
    # jaw 0 on the -x side pushes +x, jaw 1 the reverse; touching the mug at its COM's height, held in y, z
    side = np.array([-1.0, 1.0])
    start = np.zeros((B, 2, 3))
    start[..., 0], start[..., 2] = side * (mug.outer_radius + JAW_RADIUS), base[2] + world.mug_com_height
    mass = np.array([JAW_MASS, np.inf, np.inf])
    force = np.zeros((B, 2, 3))
    force[..., 0] = -side * SQUEEZE
    jaws = PointMasses(world, start, mass, JAW_RADIUS, force=force)
    jaws.contacts.set_friction(None, mu, mu)
    h = cfg.dt
    z0 = world.mug_pose()[0][:, 2].copy()
    steps = round(SECONDS / cfg.ctrl_dt)
    squeeze = np.zeros(B)
    for _ in range(steps):
        jaws.step()
        squeeze += jaws.contacts.sphere_impulses()[:, 0, 0] / (h * h * cfg.substeps * steps)  # mean push on jaw 0 [N]
    drop = z0 - world.mug_pose()[0][:, 2]
    t = steps * cfg.ctrl_dt
    # sliding under kinetic friction mu N from each jaw: the analytic fall
    expected = np.maximum(g - 2 * mu * SQUEEZE / total_mass, 0.0) * t * t / 2
    for r, d, e, n in zip(RATIOS, drop, expected, squeeze):
        print(f"mu / threshold {r:.2f}: mug dropped {d * 1e3:7.2f} mm (sliding analytically {e * 1e3:7.2f} mm), "
              f"mean normal force on a jaw {-n:.2f} N")
    assert not world.blown_up_envs().any()
    np.testing.assert_allclose(-squeeze, SQUEEZE, rtol=0.05)  # the squeeze the mug feels is the one applied
    holds = RATIOS > 1.0
    assert np.all(drop[holds] < 0.002), drop[holds]  # sticks (a settle of the grip, no slip)
    assert np.all(drop[~holds] > 0.01), drop[~holds]  # slips
    # and the slipping mugs fall as kinetic friction says (measured: within 0.5 %)
    np.testing.assert_allclose(drop[~holds], expected[~holds], rtol=0.03)
