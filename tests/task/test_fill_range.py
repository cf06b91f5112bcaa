"""One policy for every fill: with `TaskConfig.fill_range` each reset draws every env's fill from the
range, and the liquid placed is that fill's: PBF particles as many as the fill's lattice holds, proxy
spheres each of the fill's share of the liquid's mass (at the liquid's rest density). The draws follow
the env's seed; an episode's fill is in its final_info."""

from __future__ import annotations

import numpy as np
import pytest

from dexpour_ti.physics import scene
from dexpour_ti.physics.config import FluidParams, Liquid, MugGeometry
from dexpour_ti.task.config import TaskConfig
from dexpour_ti.task.env import DexPourVecEnv

pytestmark = pytest.mark.slow

RANGE = (0.3, 0.7)


def test_each_reset_fills_each_fluid_mug_to_its_own_draw():
    env = DexPourVecEnv(TaskConfig(num_envs=2, liquid=Liquid.FLUID, fill_range=RANGE, curriculum=None,
                                   episode_seconds=2 / 60, seed=5), autoreset=False)
    assert env.world.capacity == scene.fill_count(MugGeometry(), RANGE[1], 0.01)  # the highest fill fits
    seen = []
    for seed in (11, 21, 31):
        env.reset(seed=seed)
        fills = env.fill.copy()
        assert ((fills >= RANGE[0]) & (fills <= RANGE[1])).all() and fills[0] != fills[1]
        counts = env.world.num_active_particles()
        assert counts.tolist() == [scene.fill_count(MugGeometry(), f, 0.01) for f in fills]
        seen += fills.tolist()
        for _ in range(2):
            _, _, term, trunc, info = env.step(np.zeros((2, env.action_dim)))
        assert (term | trunc).all() and np.array_equal(info["final_info"]["fill"], fills)
        assert info["in_mug_fraction"].min() > 0.95  # the fraction is of each env's own particle count
    assert max(seen) - min(seen) > 0.2  # six draws spread over the range
    env.reset(seed=11)
    first = env.fill.copy()
    env.reset(seed=11)
    assert np.array_equal(env.fill, first)  # the seed fixes the draw


def test_proxy_spheres_carry_the_drawn_fills_mass():
    env = DexPourVecEnv(TaskConfig(num_envs=2, liquid=Liquid.PROXY, fill_range=RANGE, seed=7))
    env.reset(seed=3)
    mug = MugGeometry()
    liquid = mug.capacity * env.fill * FluidParams().rest_density  # [kg] per env
    mass = env.world.particle_mass.to_numpy() * env.world.num_active_particles()
    np.testing.assert_allclose(mass, liquid, rtol=1e-6)


@pytest.mark.parametrize("bad", [(0.7, 0.3), (0.0, 0.5), (0.3, 0.95), (0.3,)])
def test_an_impossible_fill_range_is_refused(bad):
    with pytest.raises(ValueError, match="fill"):
        TaskConfig(fill_range=bad)
