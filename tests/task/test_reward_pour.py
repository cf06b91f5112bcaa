"""Stage 4 pays: over the pour (7-11 s of the scripted expert's episode, proxies, 70 %), the expert's
pour into the bowl earns more than the same episode held still at the pour pose from 7 s, and more
than the same pour aimed beside the bowl, by more than stages 3 and 4's shaping terms could make up.

The margin: r_cup_dist, r_tilt and r_align pay at most their weights (2 + 2 + 2) per step, so a mug
held still could at best earn 6 per step more than its own shaping terms paid it. The pour must
beat even that best hold, so that no way of holding the mug, tilting it in place or aiming it
elsewhere earns what pouring into the bowl does; only the liquid in the bowl (r_goal) can pay that.
The lift term must cost the tilt nothing: over the window the mug's centre stays at or above the
lift cap, in every variant, so r_lift pays each the same."""

from __future__ import annotations

import numpy as np
import pytest

from dexpour_ti.physics.config import Liquid
from dexpour_ti.task import rewards
from dexpour_ti.task.config import TaskConfig
from dexpour_ti.task.env import DexPourVecEnv
from dexpour_ti.task.expert import ExpertParams, ScriptedExpert

pytestmark = pytest.mark.slow

WINDOW_S = (7.0, 11.0)
SHAPING = ("r_cup_dist", "r_tilt", "r_align")
BESIDE = (0.0, 0.3)
"""The missed pour aims 0.3 m from the bowl's centre, past its rim (0.1 m) and the mug's radius."""


@pytest.fixture(scope="module")
def window():
    """Per variant (pour, hold, beside): the window's total reward, its stage-3/4 shaping terms' sum, the
    number of steps, the lowest lift of the mug's centre and the liquid in the bowl at the end."""
    cfg = TaskConfig(num_envs=3, liquid=Liquid.PROXY, fill=0.7, curriculum=None, seed=5)
    env = DexPourVecEnv(cfg, autoreset=False)
    env.reset(seed=[5, 5, 5])
    pour, beside = ScriptedExpert(env), ScriptedExpert(env, ExpertParams(aim_offset_xy=BESIDE))
    total, shaping, lift = np.zeros(3), np.zeros(3), np.full(3, np.inf)
    n = 0
    for k in range(int(WINDOW_S[1] / env.ctrl_dt)):
        a = pour.act()
        a[2] = beside.act()[2]
        t = (k + 1) * env.ctrl_dt
        if t > WINDOW_S[0]:
            a[1] = 0.0  # the hold: its joint targets stay where the expert had them at 7 s
        _, r, term, trunc, info = env.step(a)
        assert not (term | trunc).any()
        if t > WINDOW_S[0]:
            total += r
            shaping += sum(info["reward_terms"][name] for name in SHAPING)
            lift = np.minimum(lift, rewards.lift_height(env.last_state()))
            n += 1
    return {"total": total, "shaping": shaping, "steps": n, "lift": lift, "in_bowl": info["transfer_efficiency"],
            "max_shaping": sum(cfg.weights[name] for name in SHAPING), "cap": cfg.shape.lift_cap}


def test_the_pour_pays_more_than_the_best_hold_and_a_miss(window):
    w = window
    print({k: np.round(v, 3) if isinstance(v, np.ndarray) else v for k, v in w.items()})
    assert w["in_bowl"][0] > 0.9 and w["in_bowl"][1] == 0.0 and w["in_bowl"][2] == 0.0
    best_other = w["total"][1:] - w["shaping"][1:] + w["max_shaping"] * w["steps"]
    assert (w["total"][0] > best_other).all(), f"pour {w['total'][0]:.0f} vs best hold / miss {best_other.round()}"


def test_the_tilt_costs_no_lift_reward(window):
    assert (window["lift"] >= window["cap"]).all(), window["lift"]
