"""The vector env speaks Gymnasium 1.x: its info has the layout Gymnasium's own vector envs build
(checked against `VectorEnv._add_info`, the function they build it with), seeding sets the vector
env's generator, the metadata names the autoreset mode it runs, an ended episode without autoreset is
refused; and Gymnasium's own vector wrappers run on it unmodified."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, VectorEnv

from dexpour_ti.physics.config import Liquid
from dexpour_ti.task.config import TaskConfig
from dexpour_ti.task.env import DexPourVecEnv
from dexpour_ti.task.infos import episode_of, one_env

pytestmark = pytest.mark.slow

STEPS = 12  # time limit (0.2 s); the fixture's size as tests/task/test_env.py's: compiled once
CFG = TaskConfig(num_envs=2, liquid=Liquid.PROXY, episode_seconds=STEPS / 60.0, seed=7)


@pytest.fixture(scope="module")
def env():
    return DexPourVecEnv(CFG)


def _assert_same(ours, theirs, path="info"):
    assert isinstance(ours, dict) and isinstance(theirs, dict), path
    assert set(ours) == set(theirs), (path, set(ours) ^ set(theirs))
    for key in ours:
        a, b = ours[key], theirs[key]
        if isinstance(b, dict):
            _assert_same(a, b, f"{path}[{key!r}]")
        elif b.dtype == object:  # final_obs
            assert a.dtype == object and len(a) == len(b), key
            for x, y in zip(a, b):
                assert (x is None and y is None) or np.array_equal(x, y), key
        else:
            assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True), f"{path}[{key!r}]"


def test_info_has_gymnasiums_vector_layout(env):
    """Env 0 starts 3 steps before its time limit: after 3 steps it ended and env 1 did not. The
    info rebuilt from each env's part (as the single env gives it) with Gymnasium's `_add_info` equals
    ours, masks and zeros included."""
    env.reset(seed=1, options={"elapsed_steps": np.array([STEPS - 3, 0])})
    for _ in range(3):
        obs, _, term, trunc, info = env.step(np.zeros((2, 23)))
    assert (term | trunc).tolist() == [True, False]
    assert info["final_obs"].dtype == object and info["final_obs"][1] is None
    assert info["final_obs"][0].shape == obs[0].shape
    assert info["reward_terms"]["_r_grasp"].all() and info["final_info"]["_episode_return"].tolist() == [True, False]
    expected: dict = {}
    for i in range(2):
        expected = VectorEnv._add_info(env, expected, one_env(info, i), i)
    _assert_same(info, expected)
    episode = episode_of(info["final_info"], 0)
    assert episode["episode_length"] == 3 and not any(k.startswith("_") for k in episode)


def test_reset_seeds_the_vector_envs_generator(env):
    env.reset(seed=3)
    assert env.np_random_seed == 3
    first = env.np_random.random()
    env.reset(seed=3)
    assert env.np_random.random() == first
    env.reset(seed=[5, 9])
    assert env.np_random_seed == 5


def test_without_autoreset_an_ended_episode_is_refused():
    env = DexPourVecEnv(CFG, autoreset=False)
    assert env.metadata["autoreset_mode"] == AutoresetMode.DISABLED
    assert DexPourVecEnv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    env.reset(seed=0, options={"elapsed_steps": np.array([STEPS - 1, 0])})
    _, _, term, trunc, _ = env.step(np.zeros((2, 23)))
    assert (term | trunc).tolist() == [True, False]
    with pytest.raises(RuntimeError, match=r"envs \[0\] have ended"):
        env.step(np.zeros((2, 23)))
    env.reset(options={"env_ids": [0]})
    env.step(np.zeros((2, 23)))  # both running again


def test_gymnasiums_vector_wrappers_run_on_it(env):
    """RecordEpisodeStatistics counts the returns and lengths of the env's own final_info; ClipAction
    wraps it unchanged (an action of 5 is clipped to the space: the same episode as an action of 1)."""
    from gymnasium.wrappers.vector import ClipAction, RecordEpisodeStatistics

    wrapped = RecordEpisodeStatistics(ClipAction(env))
    returns = []
    for action in (5.0, 1.0):
        wrapped.reset(seed=4)
        for _ in range(STEPS):
            _, _, term, trunc, info = wrapped.step(np.full((2, 23), action))
        assert (term | trunc).all() and info["_episode"].all()
        np.testing.assert_allclose(info["episode"]["r"], info["final_info"]["episode_return"], rtol=1e-6)
        assert (info["episode"]["l"] == STEPS).all()
        returns.append(info["episode"]["r"])
    np.testing.assert_array_equal(returns[0], returns[1])


def test_next_step_autoreset_takes_gymnasiums_observation_wrappers():
    """In AutoresetMode.NEXT_STEP the step after an end restarts the env (reward 0, not done, the time
    observation back at 0), which Gymnasium's observation wrappers (NormalizeObservation) require."""
    from gymnasium.wrappers.vector import NormalizeObservation, RecordEpisodeStatistics

    cfg = TaskConfig(num_envs=2, liquid=Liquid.PROXY, episode_seconds=STEPS / 60.0, seed=7, observe_time=True)
    env = DexPourVecEnv(cfg, autoreset=AutoresetMode.NEXT_STEP)
    wrapped = RecordEpisodeStatistics(NormalizeObservation(env))
    wrapped.reset(seed=0, options={"elapsed_steps": np.array([STEPS - 2, 0])})
    for _ in range(2):
        _, _, term, trunc, info = wrapped.step(np.zeros((2, 23)))
    assert (term | trunc).tolist() == [True, False] and "final_obs" not in info
    assert info["_episode"].tolist() == [True, False] and info["episode"]["l"][0] == 2
    obs, rew, term, trunc, info = wrapped.step(np.zeros((2, 23)))
    assert rew[0] == 0.0 and not (term | trunc).any() and env.steps[0] == 0 and env.steps[1] == 3
    assert not info["_reward_terms"][0] and info["_reward_terms"][1]
    raw = env._observe()[:, env.layout["time"]]
    assert raw[0, 0] == 0.0 and raw[1, 0] > 0
    assert np.isfinite(obs).all()


def test_the_single_env_has_one_time_limit_its_options_and_the_vector_info():
    """gym.make's max_episode_steps is the episode's one limit (the config's 0.2 s no longer cuts it);
    reset(options={"fill": f}) fills the mug to f (the proxies' mass follows); step's info is the vector
    env's for the one env, and an ended episode's figures come in info["final_info"]."""
    import dexpour_ti.task  # noqa: F401  (registers DexPour-v0)

    short = TaskConfig(num_spheres=4, curriculum=None, episode_seconds=0.2, fill_range=(0.3, 0.7))
    env = gym.make("DexPour-v0", max_episode_steps=STEPS + 3, cfg=short)
    _, info = env.reset(seed=0, options={"fill": 0.3})
    vec = env.unwrapped.vec
    mass_low = float(vec.world.particle_mass.to_numpy()[0])
    assert info["fill"] == 0.3
    _, info = env.reset(seed=0, options={"fill": 0.6})
    assert info["fill"] == 0.6
    assert float(vec.world.particle_mass.to_numpy()[0]) == pytest.approx(2 * mass_low, rel=1e-6)
    for k in range(STEPS + 3):
        _, _, term, trunc, info = env.step(np.zeros(23))
        assert not term and trunc == (k == STEPS + 2), k
    assert set(info) >= {"reward_terms", "gates", "transfer_efficiency", "blown_up", "stage"}
    assert isinstance(info["gates"]["lambda"], bool) and not any(k.startswith("_") for k in info)
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"elapsed": 3})
    with pytest.raises(ValueError, match="fill"):
        env.reset(options={"fill": 0.9})
    direct = dexpour_ti.task.single.DexPourEnv(cfg=short)  # built directly: the config's limit
    direct.reset(seed=1)
    for _ in range(STEPS):
        _, _, term, trunc, info = direct.step(np.zeros(23))
    assert trunc and info["final_info"]["episode_length"] == STEPS


def test_sb3s_wrappers_run_on_the_adapter(env):
    """VecMonitor reports the episode the env's final_info does, VecNormalize normalises over it;
    get_attr, set_attr and env_method answer per env and honour indices."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from dexpour_ti.task.sb3 import SB3VecEnv

    adapter = SB3VecEnv(env)
    venv = VecNormalize(VecMonitor(adapter), norm_reward=False)
    venv.seed(4)
    obs = venv.reset()
    for _ in range(STEPS):
        obs, _, dones, infos = venv.step(np.zeros((2, 23), np.float32))
    assert dones.all() and np.isfinite(obs).all()
    for i in range(2):
        assert infos[i]["episode"]["l"] == STEPS
        assert infos[i]["episode"]["r"] == pytest.approx(infos[i]["metrics"]["episode_return"], rel=1e-5)
    assert np.abs(venv.obs_rms.mean).sum() > 0
    # per env, with indices
    assert venv.get_attr("fill") == list(env.fill) and venv.get_attr("num_envs", indices=1) == [2]
    venv.set_attr("fill", 0.4, indices=[1])
    assert env.fill.tolist() == [pytest.approx(CFG.fill), 0.4]
    venv.set_attr("fill", CFG.fill)
    with pytest.raises(ValueError, match="shared by all"):
        venv.set_attr("stage", 1, indices=[0])
    assert venv.env_method("robot_q", indices=[0, 1])[1].shape == (23,)
    assert len(venv.env_method("last_state")) == 2  # one value shared: once per env
