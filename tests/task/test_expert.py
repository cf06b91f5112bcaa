"""The scripted expert proves the task is physically possible in our solver: with 32 proxy spheres at
70 % fill it grasps the mug by friction, lifts it above 0.5 m, carries it and pours it into the bowl;
every gate fires in order and every stage's reward terms contribute, the pour's tilt among them. In
PBF fluid (1 cm) the same script pours the liquid into the bowl. Neither episode hits a depenetration
cap or drops a neighbour, no particle's speed reaches the no-tunnelling cap and no PBF correction
is capped."""

from __future__ import annotations

import numpy as np
import pytest

from dexpour_ti.physics.config import Liquid
from dexpour_ti.task.config import STAGE_TERMS, TaskConfig
from dexpour_ti.task.env import DexPourVecEnv
from dexpour_ti.task.expert import ScriptedExpert
from dexpour_ti.task.infos import episode_of

pytestmark = pytest.mark.slow  # (make test-fast leaves these out)


@pytest.fixture(scope="module")
def expert_env():
    return DexPourVecEnv(TaskConfig(num_envs=1, liquid=Liquid.PROXY, fill=0.7, curriculum=None, seed=5),
                         autoreset=False)


def _expert_episodes(env, seed: int) -> list[tuple[dict, dict]]:
    """One scripted episode per env (seeds seed, seed + 1, ...): each one's final_info and the step at
    which each gate first fired."""
    expert = ScriptedExpert(env)
    env.reset(seed=[seed + i for i in range(env.num_envs)])
    first: list[dict] = [{} for _ in range(env.num_envs)]
    final: dict[int, dict] = {}
    for k in range(env.max_steps):
        _, _, term, trunc, info = env.step(expert.act())
        for i in range(env.num_envs):
            for g, v in info["gates"].items():
                if not g.startswith("_") and v[i] and g not in first[i] and i not in final:
                    first[i][g] = k
        for i in np.flatnonzero(term | trunc):
            final.setdefault(int(i), episode_of(info["final_info"], i))
        if (term | trunc).any():  # (an ended env idles in a fresh episode until the others end)
            env.reset(options={"env_ids": np.flatnonzero(term | trunc)})
        if len(final) == env.num_envs:
            return [(final[i], first[i]) for i in range(env.num_envs)]
    raise AssertionError("an episode did not end")


def _expert_episode(env, seed: int) -> tuple[dict, dict]:
    return _expert_episodes(env, seed)[0]


@pytest.fixture(scope="module")
def episode(expert_env):
    return _expert_episode(expert_env, 5)


def test_expert_pours_proxies_into_the_bowl(episode):
    fi, first = episode
    print({k: round(v, 3) for k, v in fi.items() if not k.startswith("sum_")})
    assert fi["success"] and not fi["fallen"] and not fi["blown"]
    assert fi["transfer_efficiency"] >= 0.9
    assert fi["align_success"] and fi["grasp_success"]
    assert fi["max_cup_height"] > 0.5  # the paper's "lift to at least 0.5 m"
    assert first["lambda"] < first["mu"] < first["v"] < first["rho"]  # the stages in order
    # no overlap was ever deeper than one iteration's depenetration (there is no projection to hide one),
    # no neighbour dropped, no particle at the speed cap
    assert fi["depenetration_caps"] == 0 and fi["neighbour_overflow"] == 0 and fi["speed_capped_particles"] == 0


def test_expert_pours_fluid_into_the_bowl():
    """Two envs (seeds 5 and 6): the size viz's fluid test builds, so the kernels compile once."""
    env = DexPourVecEnv(TaskConfig(num_envs=2, liquid=Liquid.FLUID, fill=0.7, curriculum=None, seed=5),
                        autoreset=False)
    for fi, first in _expert_episodes(env, 5):
        print({k: round(v, 3) for k, v in fi.items() if not k.startswith("sum_")})
        assert fi["success"] and not fi["fallen"] and not fi["blown"]
        assert fi["transfer_efficiency"] >= 0.9 and fi["grasp_success"]
        assert first["lambda"] < first["mu"] < first["v"] < first["rho"]
        assert fi["depenetration_caps"] == 0 and fi["neighbour_overflow"] == 0 and fi["speed_capped_particles"] == 0
        assert fi["pbf_capped_corrections"] == 0


def test_every_stage_contributes(episode):
    fi, _ = episode
    sums = {k[4:]: v for k, v in fi.items() if k.startswith("sum_")}
    print({k: round(v, 2) for k, v in sums.items()})
    for stage, terms in STAGE_TERMS.items():
        assert any(abs(sums[t]) > 0 for t in terms), stage
    assert sums["r_lift"] > 0 and sums["r_grasp"] > 0 and sums["r_align"] > 0
    # stage 4 is reachable: rho fires at the pour pose, before the tilt, so the tilt's reward is earned
    assert sums["r_tilt"] > 0.05 * sums["r_align"]
    assert fi["episode_return"] == pytest.approx(sum(sums.values()), rel=1e-9)


def test_reset_after_contact_replays_bitwise(episode, expert_env):
    """After an episode full of contacts, a reset with the same seed replays the same episode: no contact
    record (touch flags, substep impulses felt by the robot) survives the reset."""
    env = expert_env
    runs = []
    for _ in range(2):
        expert = ScriptedExpert(env)
        obs, _ = env.reset(seed=9)
        traj = [obs]
        for _ in range(180):  # through the closing of the hand (2.0-2.7 s)
            traj.append(env.step(expert.act())[0])
        runs.append(np.stack(traj))
    assert runs[0][:, :, env.layout["fingertip_touch"]].any()  # the fingers do touch in this stretch
    np.testing.assert_array_equal(runs[0], runs[1])
