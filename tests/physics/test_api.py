"""The world's configuration and state API refuse bad input with clear messages; the mug's mass
properties match a numerical integration of its solid."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dexpour_ti.physics import scene
from dexpour_ti.physics.config import CouplerConfig, FluidParams, Liquid, MugGeometry, WorldConfig
from dexpour_ti.physics.world import World


def test_mug_mass_properties_match_voxel_integration():
    mug = MugGeometry()
    m, (ixx, iyy, izz), zc = mug.mass_properties()
    h = 0.0005
    ax = np.arange(-mug.outer_radius, mug.outer_radius, h) + h / 2
    az = np.arange(0.0, mug.height, h) + h / 2
    x, y, z = np.meshgrid(ax, ax, az, indexing="ij")
    rho = np.hypot(x, y)
    solid = (rho <= mug.outer_radius) & ((rho >= mug.inner_radius) | (z <= mug.bottom_thickness))
    dm = mug.material_density * h**3
    m_ref = solid.sum() * dm
    zc_ref = (z[solid]).mean()
    izz_ref = (rho[solid] ** 2).sum() * dm
    ixx_ref = ((y[solid] ** 2) + (z[solid] - zc_ref) ** 2).sum() * dm
    assert abs(m - m_ref) < 0.01 * m_ref
    assert abs(zc - zc_ref) < 1e-3
    assert abs(izz - izz_ref) < 0.02 * izz_ref and abs(ixx - ixx_ref) < 0.02 * ixx_ref
    assert ixx == iyy


@pytest.mark.parametrize("fill", [0.0, -0.1, 0.95, 1.0, math.nan])
def test_impossible_fill_levels_are_refused(fill):
    with pytest.raises(ValueError, match="fill level must be in \\(0, 0.9\\]"):
        scene.fill_cup(MugGeometry(), fill, 0.01)


def test_fill_cup_matches_the_requested_volume():
    mug = MugGeometry()
    for fill in (0.3, 0.5, 0.7):
        d = scene.spacing_for_count(mug, fill, 1500)
        n = scene.fill_count(mug, fill, d)
        assert n >= 1500
        # each particle stands for d^3 of liquid: the requested volume to within one particle
        assert abs(n * d**3 - fill * mug.capacity) <= d**3


def test_bad_configs_are_refused():
    with pytest.raises(ValueError, match="num_envs"):
        WorldConfig(num_envs=0)
    with pytest.raises(ValueError, match="dynamic_friction"):
        WorldConfig(static_friction=0.2, dynamic_friction=0.5)
    with pytest.raises(ValueError, match="impossible mug geometry"):
        MugGeometry(wall_thickness=0.05)
    with pytest.raises(ValueError, match="loops must be one of auto, envs, stages"):
        CouplerConfig(loops="env")
    with pytest.raises(ValueError, match="rest_density_scale"):
        FluidParams(rest_density_scale=0.0)


def test_rest_density_scale_scales_rho0_and_the_constraint_gradients():
    """rho0 is the lattice's kernel sum times the scale; S0 = sum |grad C|^2 follows C = rho / rho0 - 1."""
    from dexpour_ti.fluid.pbf import lattice_constants

    m1, rho1, s1 = lattice_constants(0.01, FluidParams(rest_density_scale=1.0))
    m2, rho2, s2 = lattice_constants(0.01, FluidParams(rest_density_scale=1.02))
    assert m2 == m1 and rho2 == pytest.approx(1.02 * rho1, rel=1e-12) and s2 == pytest.approx(s1 / 1.02**2, rel=1e-12)


@pytest.fixture(scope="module")
def small_world():
    return World(WorldConfig(num_envs=2, max_particles=4, liquid=Liquid.PROXY))


def test_bad_state_arrays_are_refused(small_world):
    with pytest.raises(ValueError, match="shape"):
        small_world.set_particles([0], np.zeros((2, 3, 3)))
    with pytest.raises(ValueError, match="exceed the world's capacity 4"):
        small_world.set_particles([0], np.zeros((1, 5, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        small_world.set_particles([0], np.full((1, 2, 3), np.nan))
    with pytest.raises(ValueError, match="env ids must be in \\[0, 2\\)"):
        small_world.set_particles([3], np.zeros((1, 2, 3)))
    with pytest.raises(ValueError, match="mass must be > 0"):
        small_world.set_particles([0], np.zeros((1, 2, 3)) + 0.5, mass=0.0)


@pytest.mark.slow
def test_reset_of_a_subset_leaves_the_other_envs_untouched(small_world):
    small_world.set_particles(None, np.array([[[0, 0, 0.5]], [[0.1, 0, 0.6]]]))
    small_world.step()
    other = small_world.particle_positions()[1].copy()
    small_world.set_particles([0], np.array([[[0.2, 0.2, 0.3]]]))
    np.testing.assert_array_equal(small_world.particle_positions()[1], other)
    np.testing.assert_allclose(small_world.particle_positions()[0, 0], [0.2, 0.2, 0.3], atol=1e-7)


def test_clamps_are_counted_per_env_and_step():
    """A particle thrown faster than the speed cap is counted in its env every substep; a resting one
    is not; fluid particles packed at half the spacing have their PBF corrections capped;
    every count is per control step (cleared by the next)."""
    world = World(WorldConfig(num_envs=2, max_particles=1, liquid=Liquid.PROXY))
    fast = 2.0 * world.cfg.speed_cap
    world.set_particles(None, np.array([[[0.0, 0.0, 0.5]], [[0.0, 0.0, 0.5]]]),
                        velocities=np.array([[[fast, 0.0, 0.0]], [[0.0, 0.0, 0.0]]]))
    world.step()
    counts = world.clamp_counts()
    assert counts["speed_capped_particles"].tolist() == [world.cfg.substeps, 0]
    assert counts["pbf_capped_corrections"].tolist() == [0, 0] and counts["neighbour_overflow"].tolist() == [0, 0]
    world.set_particles([0], np.array([[[0.0, 0.0, 0.5]]]))  # at rest again: the next step counts nothing
    world.step()
    assert world.clamp_counts()["speed_capped_particles"].tolist() == [0, 0]

    spacing = 0.02
    fluid = World(WorldConfig(num_envs=2, max_particles=27, liquid=Liquid.FLUID, particle_spacing=spacing))
    block = scene.lattice_block((-0.03, -0.03, 0.2), (0.03, 0.03, 0.26), spacing / 2)[:27]
    fluid.set_particles([0], block[None])
    fluid.set_particles([1], (block[:1] + [0.3, 0.0, 0.0])[None])
    fluid.step()
    capped = fluid.clamp_counts()["pbf_capped_corrections"]
    assert capped[0] > 0 and capped[1] == 0
