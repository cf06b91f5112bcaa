"""The shipped policy files (policies/*.pt) load as weights only and fit the spaces of the env their
task settings describe: what `train/eval.py --checkpoint` and `viz/render.py --checkpoint` rely on."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from train.policy_io import load_policy

POLICIES = sorted((Path(__file__).resolve().parents[2] / "policies").glob("*.pt"))
ACTION_DIMS = {"joint": 23, "palm": 22, "synergy": 7}


def test_policies_are_shipped():
    assert {p.name for p in POLICIES} >= {"bc_ppo_cpu.pt", "ppo_cpu.pt"}


@pytest.mark.parametrize("path", POLICIES, ids=lambda p: p.name)
def test_policy_file_fits_its_env(path):
    from dexpour_ti.task.config import TaskConfig
    from dexpour_ti.task.env import obs_layout

    pol = load_policy(path)
    cfg = TaskConfig(**pol.task_overrides())
    layout = obs_layout(ACTION_DIMS[cfg.action_mode], cfg.observe_time, cfg.observe_targets, cfg.observe_prev_action)
    assert (pol.obs_dim, pol.action_dim) == (max(s.stop for s in layout.values()), ACTION_DIMS[cfg.action_mode])
    a = pol(np.zeros((3, pol.obs_dim)))
    assert a.shape == (3, pol.action_dim) and np.isfinite(a).all() and np.abs(a).max() <= 1.0
