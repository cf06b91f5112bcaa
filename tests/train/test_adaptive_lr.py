"""The adaptive (KL-driven) learning-rate rule against hand-computed cases, and the SB3 callback."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("adaptive_lr", ROOT / "train" / "adaptive_lr.py")
alr = importlib.util.module_from_spec(spec)
sys.modules["adaptive_lr"] = alr
spec.loader.exec_module(alr)


@pytest.mark.parametrize("kl, expected", [
    (0.05, 5e-4 / 1.5),    # > 2 x 0.016: lower
    (0.0321, 5e-4 / 1.5),  # just above 2 x target
    (0.032, 5e-4),         # exactly 2 x target: keep
    (0.016, 5e-4),         # on target: keep
    (0.008, 5e-4),         # exactly half: keep
    (0.0079, 5e-4 * 1.5),  # below half: raise
    (0.0, 5e-4 * 1.5),
    (math.nan, 5e-4),      # no information
])
def test_rule(kl, expected):
    assert alr.adapt_lr(5e-4, kl) == pytest.approx(expected)


def test_bounds():
    assert alr.adapt_lr(1.2e-6, 1.0) == pytest.approx(1e-6)  # not below min_lr
    assert alr.adapt_lr(9e-3, 0.0) == pytest.approx(1e-2)  # not above max_lr
    s = alr.AdaptiveLR()
    for _ in range(40):
        s.update(1.0)
    assert s(0.5) == pytest.approx(1e-6)


def test_callback_feeds_the_previous_kl_to_the_schedule():
    sched = alr.AdaptiveLR(lr=5e-4)
    cb = alr.AdaptiveKLCallback(sched)
    model = SimpleNamespace(lr_schedule=lambda p: 1.0, logger=SimpleNamespace(name_to_value={}))
    cb.model = model
    cb._on_training_start()
    assert model.lr_schedule is sched
    cb._on_rollout_end()  # first rollout: no update yet, no KL
    assert sched(1.0) == 5e-4
    model.logger.name_to_value["train/approx_kl"] = 0.1
    cb._on_rollout_end()
    assert model.lr_schedule(0.3) == pytest.approx(5e-4 / 1.5)
    model.logger.name_to_value["train/approx_kl"] = 0.001
    cb._on_rollout_end()
    assert model.lr_schedule(0.2) == pytest.approx(5e-4)


@pytest.mark.slow
def test_ppo_runs_on_the_task_adapter_with_the_schedule():
    """SB3 PPO collects and updates on the SB3 adapter; the adaptive rate is what the optimiser uses."""
    from stable_baselines3 import PPO

    from dexpour_ti.task.config import TaskConfig
    from dexpour_ti.task.env import DexPourVecEnv
    from dexpour_ti.task.sb3 import SB3VecEnv

    env = SB3VecEnv(DexPourVecEnv(TaskConfig(num_envs=2, num_spheres=1, curriculum=None, episode_seconds=0.1)))
    sched = alr.AdaptiveLR(lr=5e-4)
    model = PPO("MlpPolicy", env, n_steps=4, batch_size=4, n_epochs=2, seed=0, device="cpu",
                policy_kwargs={"net_arch": [16]})
    model.learn(total_timesteps=24, callback=alr.AdaptiveKLCallback(sched))
    kl = model.logger.name_to_value.get("train/approx_kl")
    assert kl is not None and math.isfinite(kl)
    assert model.policy.optimizer.param_groups[0]["lr"] == pytest.approx(sched.lr)
    assert sched.lr != 5e-4 or 0.008 <= kl <= 0.032  # it moved, unless every KL was on target
