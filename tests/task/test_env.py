"""The vectorised env: spaces and layout, bad input, subset resets, seeding, time limit and autoreset,
the curriculum switch, the gymnasium and SB3 checkers, and the SB3 adapter's truncation labels."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from dexpour_ti.physics.config import Liquid
from dexpour_ti.task.clamps import CLAMP_COUNTS
from dexpour_ti.task.config import TaskConfig
from dexpour_ti.task import rewards
from dexpour_ti.task.env import DexPourVecEnv

pytestmark = pytest.mark.slow  # (make test-fast leaves these out)

STEPS = 12  # time limit of the test env (0.2 s)


@pytest.fixture(scope="module")
def env():
    return DexPourVecEnv(TaskConfig(num_envs=2, liquid=Liquid.PROXY, episode_seconds=STEPS / 60.0, seed=7))


def _snapshot(env, i):
    q, qd = env.robot.state()
    pos, quat = env.world.mug_pose()
    return q[i].copy(), qd[i].copy(), pos[i].copy(), quat[i].copy(), env.world.particle_positions()[i].copy()


def test_spaces_and_layout(env):
    obs, info = env.reset(seed=1)
    assert obs.shape == (2, 104) and obs.dtype == np.float32
    assert env.single_action_space.shape == (23,)
    covered = sorted((s.start, s.stop) for s in env.layout.values())
    assert covered[0][0] == 0 and covered[-1][1] == 104
    assert all(a[1] == b[0] for a, b in zip(covered, covered[1:]))  # no gap, no overlap
    pos, quat = env.world.mug_pose()
    np.testing.assert_allclose(obs[:, env.layout["mug_pos"]], pos, atol=1e-6)
    np.testing.assert_allclose(obs[:, env.layout["q"]], env.robot_q(), atol=1e-6)
    assert env.observation_space.contains(obs)


def test_bad_actions_are_refused(env):
    env.reset(seed=1)
    with pytest.raises(ValueError, match=r"shape \(2, 23\)"):
        env.step(np.zeros((2, 22)))
    a = np.zeros((2, 23))
    a[1, 4] = np.nan
    with pytest.raises(ValueError, match=r"envs \[1\] contain NaN"):
        env.step(a)


@pytest.mark.parametrize("subset", [{"env_ids": [0]}, {"reset_mask": np.array([True, False])}])
def test_subset_reset_leaves_the_others_untouched(env, subset):
    """By env ids or by Gymnasium's reset mask: env 0 restarts, env 1 is left bitwise as it was."""
    rng = np.random.default_rng(0)
    env.reset(seed=3)
    start0 = _snapshot(env, 0)
    for _ in range(5):
        env.step(rng.uniform(-1, 1, (2, 23)))
    before = _snapshot(env, 1)
    env.reset(seed=3, options=subset)
    for a, b in zip(before, _snapshot(env, 1)):
        np.testing.assert_array_equal(a, b)  # bitwise
    for a, b in zip(start0, _snapshot(env, 0)):
        np.testing.assert_allclose(a, b, atol=1e-6)  # env 0 is back at its seeded start
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(options={"reset_mask": np.array([1, 0])})


def test_make_vec_builds_one_batched_env():
    """`gym.make_vec("DexPour-v0", num_envs=N)` is one DexPourVecEnv of N envs (one solver), with the
    spec's episode length or the one asked for, and TaskConfig fields passed through."""
    import dexpour_ti.task  # noqa: F401  (registers DexPour-v0)

    assert gym.spec("DexPour-v0").max_episode_steps == round(TaskConfig().episode_seconds * 60)
    venv = gym.make_vec("DexPour-v0", num_envs=2, max_episode_steps=5, fill=0.5, seed=1)  # the fixture's size: compiled once
    assert isinstance(venv, DexPourVecEnv) and venv.num_envs == 2 and venv.world.num_envs == 2
    assert venv.max_steps == 5 and venv.cfg.fill == 0.5
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (2, 104)
    for _ in range(5):
        obs, rew, term, trunc, info = venv.step(np.zeros((2, 23)))
    assert trunc.all() and np.isfinite(obs).all()


def test_same_seed_same_episode(env):
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (6, 2, 23))
    runs = []
    for _ in range(2):
        obs, _ = env.reset(seed=11)
        traj = [obs]
        for a in actions:
            traj.append(env.step(a)[0])
        runs.append(np.stack(traj))
    np.testing.assert_array_equal(runs[0], runs[1])
    other, _ = env.reset(seed=12)
    assert not np.array_equal(other, runs[0][0])  # another seed, another scene


def test_time_limit_autoreset_and_final_info(env):
    env.reset(seed=2)
    for k in range(STEPS):
        obs, rew, term, trunc, info = env.step(np.zeros((2, 23)))
        if k < STEPS - 1:
            assert not trunc.any() and "final_obs" not in info
    assert trunc.all() and not term.any()
    assert info["_final_obs"].all()
    fi = info["final_info"]
    for key in ("episode_return", "transfer_efficiency", "spilled_fraction", "align_success", "grasp_success",
                "rmse_cup_acc", "episode_length", "gate_lambda", "sum_r_lift"):
        assert key in fi, key
    assert (fi["episode_length"] == STEPS).all()
    assert fi["episode_return"] == pytest.approx(sum(fi[f"sum_{t}"] for t in env.tracker.terms))
    assert (env.steps == 0).all()  # restarted in the same step
    assert not np.array_equal(np.stack(info["final_obs"]), obs)
    assert set(info["reward_terms"]) == set(info["reward_raw"]) and "r_grasp" in info["reward_terms"]
    # every counted clamp, per step in info and summed over the episode in final_info, under the trainer's names
    assert set(env.robot.clamp_counts()) == set(CLAMP_COUNTS)
    for key in CLAMP_COUNTS:
        assert info[key].shape == (2,) and fi[key].shape == (2,) and (fi[key] >= info[key]).all(), key


def test_random_elapsed_steps_spread_the_first_time_limits(env):
    """`options["elapsed_steps"]` (rsl_rl's init_at_random_ep_len): env i's first episode is cut off
    `elapsed_i` steps early, from the same state as a plain reset; the SB3 adapter passes the options
    given with `set_options` once. Out-of-range counts are refused."""
    from dexpour_ti.task.sb3 import SB3VecEnv

    plain, _ = env.reset(seed=3)
    obs, _ = env.reset(seed=3, options={"elapsed_steps": np.array([0, 7])})
    np.testing.assert_array_equal(obs, plain)  # (the paper's observation has no time in it)
    ends = {}
    for k in range(STEPS):
        _, _, _, trunc, _ = env.step(np.zeros((2, 23)))
        for i in np.flatnonzero(trunc):
            ends.setdefault(int(i), k + 1)
    assert ends == {0: STEPS, 1: STEPS - 7}
    venv = SB3VecEnv(env)
    venv.set_options({"elapsed_steps": np.array([5, 2])})
    venv.reset()
    assert env.steps.tolist() == [5, 2]
    venv.reset()
    assert env.steps.tolist() == [0, 0]  # once
    for bad in (np.array([0, STEPS]), np.array([-1, 0]), np.array([0.5, 1.0]), np.array([1, 2, 3])):
        with pytest.raises(ValueError, match="elapsed_steps"):
            env.reset(options={"elapsed_steps": bad})


def test_curriculum_stage(env):
    env.set_stage(2)
    assert env.stage == 2 and env.num_spheres == 32 and env.weights["p_cup_lin_vel"] > 0
    env.set_stage(0)
    env.reset(seed=0)
    assert (env.world.num_active_particles() == 1).all()  # stage 1: one proxy sphere
    with pytest.raises(ValueError, match="stage must be"):
        env.set_stage(3)
    env.set_stage(2)
    env.reset(seed=0)
    assert (env.world.num_active_particles() == 32).all()


def test_sb3_adapter_labels_truncation(env):
    from dexpour_ti.task.sb3 import SB3VecEnv

    venv = SB3VecEnv(env)
    venv.seed(4)
    obs = venv.reset()
    for _ in range(STEPS):
        obs, rew, dones, infos = venv.step(np.zeros((2, 23), np.float32))
    assert dones.all()
    for i in range(2):
        assert infos[i]["TimeLimit.truncated"] is True
        assert infos[i]["terminal_observation"].shape == (104,)
        assert not np.array_equal(infos[i]["terminal_observation"], obs[i])  # obs is the new episode's
        assert infos[i]["episode"]["l"] == STEPS


def test_single_env_passes_the_checkers():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    import dexpour_ti.task  # noqa: F401  (registers DexPour-v0)

    e = gym.make("DexPour-v0", cfg=TaskConfig(num_spheres=1, curriculum=None, episode_seconds=0.2)).unwrapped
    check_env(e, skip_render_check=True)
    sb3_check_env(e, warn=True, skip_render_check=True)
    with pytest.raises(ValueError, match="shape"):
        e.reset(seed=0)
        e.step(np.zeros(5))


def test_blown_up_env_is_cut_off_and_reset(env):
    """A blown-up env is truncated, not terminated (a terminal reward of 0 would be a way out of the
    approach penalties): its final observation is its last finite one, for the value to bootstrap from."""
    obs0, _ = env.reset(seed=6)
    env.world.set_mug_pose([1], [50.0, 0.0, 0.0])  # outside the world: the solver flags the env
    obs, rew, term, trunc, info = env.step(np.zeros((2, 23)))
    assert info["blown_up"][1] and trunc[1] and not term[1] and rew[1] == 0.0
    assert info["final_info"]["blown"][1]
    np.testing.assert_array_equal(info["final_obs"][1], obs0[1])
    assert not info["blown_up"][0] and not term[0]
    assert np.isfinite(obs).all() and env.steps[1] == 0  # restarted
    assert not env.world.blown_up_envs()[1]


def test_a_fallen_mug_ends_the_episode_only_when_asked(env):
    """By default a mug knocked over does not end the episode (an early end would be a way out of the
    approach penalties); final_info still records the fall. With end_on_failure it terminates at once."""
    import dataclasses

    def knock_over():
        env.reset(seed=8)
        pos, _ = env.world.mug_pose()
        r = env.mug.outer_radius
        env.world.set_mug_pose([1], [pos[1, 0], pos[1, 1], r], quat=[np.cos(np.pi / 4), np.sin(np.pi / 4), 0, 0])

    knock_over()
    for k in range(STEPS):
        obs, rew, term, trunc, info = env.step(np.zeros((2, 23)))
        assert not term.any()
    assert trunc.all() and not info["blown_up"].any()
    assert info["final_info"]["fallen"].tolist() == [False, True]
    default = env.cfg
    env.cfg = dataclasses.replace(default, end_on_failure=True)
    try:
        knock_over()
        obs, rew, term, trunc, info = env.step(np.zeros((2, 23)))
        assert term.tolist() == [False, True] and info["final_info"]["fallen"][1]
    finally:
        env.cfg = default


@pytest.fixture(scope="module")
def palm_env():
    """One env in the task-space action mode with the behaviour-cloning observation (no previous
    action, the joint targets, the clock), for the two tests below."""
    return DexPourVecEnv(TaskConfig(num_envs=1, num_spheres=1, curriculum=None, action_mode="palm", seed=1,
                                    episode_seconds=1.0, observe_time=True, observe_targets=True,
                                    observe_prev_action=False))


def test_palm_action_mode_moves_the_palm(palm_env):
    from dexpour_ti.robot import ik

    e = palm_env
    assert e.single_action_space.shape == (22,)
    e.reset(seed=1)
    p0 = ik.frame_pose(e.robot_q()[0]).translation.copy()
    a = np.zeros((1, 22))
    a[0, 2] = 1.0  # up, 1 cm per step
    for _ in range(20):
        e.step(a)
    for _ in range(20):
        e.step(np.zeros((1, 22)))
    p1 = ik.frame_pose(e.robot_q()[0]).translation
    assert p1[2] - p0[2] == pytest.approx(0.20, abs=0.02)
    assert np.linalg.norm((p1 - p0)[:2]) < 0.02


def test_optional_observation_parts(palm_env):
    """The behaviour-cloning observation: no previous action, the joint targets, the clock (elapsed time
    over 14 s, whatever the episode's own limit)."""
    from dexpour_ti.task.env import TIME_OBS_SCALE_S

    e = palm_env
    assert "prev_action" not in e.layout and e.observation_space.shape == (1, 81 + 23 + 1)
    obs, _ = e.reset(seed=2)
    assert obs[0, e.layout["time"]][0] == 0.0
    a = np.full((1, 22), 0.5)
    for k in range(3):
        obs = e.step(a)[0]
    assert obs[0, e.layout["time"]][0] == pytest.approx(3 * e.ctrl_dt / TIME_OBS_SCALE_S)
    np.testing.assert_allclose(obs[0, e.layout["joint_targets"]], e.targets[0], atol=1e-6)



def test_hand_synergy_passes_through_the_grasp_postures():
    from dexpour_ti.robot.scripted_grasp import HAND_CLOSED, HAND_OPEN, THUMB_SIDE, hand_synergy

    h = hand_synergy(np.array([0.0, 0.5, 1.0, 0.75, 2.0]))
    np.testing.assert_allclose(h[0], HAND_OPEN)
    np.testing.assert_allclose(h[1], np.concatenate([HAND_OPEN[:12], THUMB_SIDE]))
    np.testing.assert_allclose(h[2], HAND_CLOSED)
    np.testing.assert_allclose(h[3], 0.5 * (h[1] + h[2]))
    np.testing.assert_allclose(h[4], HAND_CLOSED)  # clipped to the closed posture


def test_synergy_mode_can_grasp_and_lift_the_mug():
    """The 7 synergy actions can express the task's grasp: the scripted grasp's palm path and a grip
    ramp, given as actions, fire mu (all four fingers on the mug) and lift the mug by friction alone;
    a palm target pushed out of the arm's reach is brought back to the reached pose and counted."""
    from dexpour_ti.robot import ik
    from dexpour_ti.robot.scripted_grasp import ScriptedGrasp

    e = DexPourVecEnv(TaskConfig(num_envs=1, num_spheres=1, curriculum=None, action_mode="synergy", seed=3,
                                 episode_seconds=10.0))
    assert e.single_action_space.shape == (7,)
    e.reset(seed=3)
    plan = ScriptedGrasp(e.last_state().mug_pos[0].copy(), lift_height=0.3)
    dp = e.cfg.palm_action_scale[0]
    mu, lifted = 0, 0.0
    for k in range(270):  # 4.5 s: grasp, lift over [3.2, 4.5]
        t = (k + 1) * e.ctrl_dt
        a = np.zeros((1, 7))
        if e._palm_set[0]:
            a[0, :3] = np.clip((plan.palm_target(t) - e._palm_pos[0]) / dp, -1.0, 1.0)
        grip = 0.5 * np.clip((t - 1.0) / 0.5, 0.0, 1.0) + 0.5 * np.clip((t - 2.0) / 0.7, 0.0, 1.0)
        a[0, 6] = 2.0 * grip - 1.0
        info = e.step(a)[4]
        mu += int(info["gates"]["mu"][0])
        lifted = max(lifted, float(rewards.cup_height(e.last_state())[0]))
    assert mu > 60 and lifted > 0.2
    assert e.palm_reanchors[0] == 0
    up = np.zeros((1, 7))
    up[0, 2], up[0, 6] = 1.0, 1.0
    for _ in range(150):  # 1.5 m up: beyond the arm's reach
        e.step(up)
    reached = ik.frame_pose(e.targets[0]).translation
    assert e.palm_reanchors[0] > 0
    assert np.linalg.norm(e._palm_pos[0] - reached) < 0.02


def _host_reads_of_a_step(env, action) -> list[tuple[int, ...]]:
    """The shapes of what the env's step copies from Taichi fields to the host (to_numpy), one step
    after a reset."""
    import taichi as ti

    classes = (ti.ScalarField, ti.MatrixField)
    originals = {c: c.to_numpy for c in classes}
    shapes = []

    def counting(original):
        def to_numpy(self, *args, **kwargs):
            out = original(self, *args, **kwargs)
            shapes.append(out.shape)
            return out
        return to_numpy

    env.reset(seed=3)
    try:
        for c in classes:
            c.to_numpy = counting(originals[c])
        env.step(action)
    finally:
        for c in classes:
            c.to_numpy = originals[c]
    return shapes


def test_host_reads_per_step_do_not_grow_with_the_particles(env):
    """What a step reads back is a few numbers per env (the liquid's counts and centroid, the robot, the
    mug), never an array over the particles: the host's share of a step is the same for 32 proxies as
    for 4000 fluid particles."""
    shapes = _host_reads_of_a_step(env, np.zeros((2, 23)))
    capacity = env.world.capacity
    total = sum(int(np.prod(s)) for s in shapes)
    print(f"{len(shapes)} reads, {total} numbers per step for {env.num_envs} envs; shapes {sorted(set(shapes))}")
    assert shapes and all(s[0] == env.num_envs for s in shapes)
    assert not any(capacity in s[1:] for s in shapes)
