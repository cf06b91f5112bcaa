"""Learning from the scripted expert before PPO (beyond the paper): record expert episodes, clone the
actor, aggregate the expert's labels on the states the clone visits (DAgger), pre-fit the critic on the
demonstrations' returns.

The expert (dexpour_ti/task/expert.py) is a function of the episode's time and the privileged scene
state; it labels any state, including those the clone drives the robot into, so DAgger applies: the
clone learns to recover from its own drift, which plain cloning does not (Ross et al., 2011).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
import torch
from stable_baselines3.common.running_mean_std import RunningMeanStd
from torch import nn
from tqdm import tqdm


@dataclass(frozen=True, kw_only=True)
class BCSettings:
    demos: int
    """Expert episodes recorded before the first fit."""
    dagger_rounds: int = 2
    """Rounds of: run the clone (with probability beta the expert drives an episode), label with the
    expert, refit on everything so far."""
    dagger_episodes: int = 0
    """Episodes per DAgger round (0: as many as `demos`)."""
    epochs: int = 30
    batch_size: int = 512
    lr: float = 1e-3
    noise: float = 0.3
    """Std of Gaussian noise added to the actions the expert executes, in action units (DART, Laskey et
    al. 2017): the demos then visit states off the expert's path, labelled with its correction back.
    Without it every demo has joint targets exactly on the expert's path and the clone, never having
    seen the correction, drifts off within 20 steps."""
    critic_epochs: int = 15
    log_std_after: float = -1.6
    """The PPO policy's exploration std after cloning (log, per action in [-1, 1] units): the clone's
    mean is good, so PPO starts from a narrow search around it."""
    ppo_lr: float = 1e-5
    """PPO's learning rate after cloning, from which the adaptive schedule moves it. With a std of 0.2
    the KL of a mean shift grows 25-fold against std 1: at the paper's 5e-4 the first updates (KL 0.5+)
    wrecked the clone before the schedule could lower the rate (measured: every episode fell over)."""
    ppo_target_kl: float | None = 0.016
    """SB3's early stop of an update whose KL exceeds 1.5 x this (not in the paper; a fine-tune guard)."""


@dataclass
class Demos:
    """Steps of complete episodes: observations, expert actions (the labels), rewards, episode ends."""

    obs: np.ndarray
    act: np.ndarray
    rew: np.ndarray
    done: np.ndarray
    episode_returns: np.ndarray
    episode_transfer: np.ndarray

    @staticmethod
    def concat(parts: list["Demos"]) -> "Demos":
        return Demos(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                       ("obs", "act", "rew", "done", "episode_returns", "episode_transfer")))


def record(env, expert, episodes: int, *, actor=None, beta: float = 1.0, noise: float = 0.0, seed: int = 0,
           desc: str = "demos") -> Demos:
    """Run `episodes` complete episodes on `env` (a DexPourVecEnv with autoreset) and label every step
    with the expert's action. Each episode is driven by the expert (its action plus Gaussian `noise`)
    with probability `beta`, else by `actor` (raw observations -> actions)."""
    rng = np.random.default_rng(seed)
    B = env.num_envs
    obs, _ = env.reset(seed=seed)
    drive_expert = rng.random(B) < beta if actor is not None else np.ones(B, bool)
    traj = [{"obs": [], "act": [], "rew": []} for _ in range(B)]
    parts: list[tuple] = []
    returns, transfer = [], []
    # the bar counts the batch's control steps, what advances at a steady rate (the first one compiles):
    # at most one time limit per round of B episodes
    bar = tqdm(total=-(-episodes // B) * env.max_steps, desc=f"{desc} ({episodes} episodes)", unit="step",
               file=sys.stderr, leave=False)
    while len(returns) < episodes:
        label = expert.act()
        a = np.clip(label + noise * rng.standard_normal(label.shape), -1.0, 1.0) if noise > 0 else label.copy()
        if actor is not None and not drive_expert.all():
            own = actor(obs)
            a[~drive_expert] = own[~drive_expert]
        next_obs, rew, term, trunc, info = env.step(a)
        for i in range(B):
            traj[i]["obs"].append(obs[i])
            traj[i]["act"].append(label[i])
            traj[i]["rew"].append(rew[i])
        for i in np.flatnonzero(term | trunc):
            if len(returns) < episodes:
                t = traj[i]
                n = len(t["rew"])
                done = np.zeros(n, bool)
                done[-1] = True
                parts.append((np.array(t["obs"]), np.array(t["act"]), np.array(t["rew"]), done))
                returns.append(float(info["final_info"]["episode_return"][i]))
                transfer.append(float(info["final_info"]["transfer_efficiency"][i]))
                bar.set_postfix(episodes=f"{len(returns)}/{episodes}", transfer=f"{np.mean(transfer):.2f}")
            traj[i] = {"obs": [], "act": [], "rew": []}
            if actor is not None:
                drive_expert[i] = rng.random() < beta
        obs = next_obs
        bar.update(1)
    bar.close()
    cat = [np.concatenate([p[k] for p in parts]) for k in range(4)]
    return Demos(cat[0].astype(np.float32), cat[1].astype(np.float32), cat[2], cat[3], np.array(returns),
                 np.array(transfer))


def demo_statistics(obs: np.ndarray, const_std: float = 1e-6, min_std: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Mean and variance of the demonstrations' observations. A feature constant in the demos (std below
    `const_std`, e.g. a touch flag that never fired) is centred but not scaled (variance 1); the others'
    std is at least `min_std`. Scaled by a ~0 std, any deviation the clone meets later would hit the
    clip and look like a huge input."""
    obs = np.asarray(obs, np.float64)  # a float32 reduction over thousands of rows reads a constant as std ~1e-6
    mean = obs.mean(axis=0)
    var = np.maximum(obs.var(axis=0), min_std ** 2)
    var[obs.std(axis=0) < const_std] = 1.0
    return mean, var


class FrozenRunningMeanStd(RunningMeanStd):
    """Observation statistics that PPO does not move: those the clone was fitted with."""

    def __init__(self, mean: np.ndarray, var: np.ndarray, count: float) -> None:
        super().__init__(shape=mean.shape)
        self.mean, self.var, self.count = mean.copy(), var.copy(), count

    def update(self, arr: np.ndarray) -> None:  # noqa: ARG002 - frozen on purpose
        return None


def normalised_returns(rew: np.ndarray, done: np.ndarray, gamma: float, clip: float = 10.0,
                       eps: float = 1e-8) -> tuple[np.ndarray, float]:
    """Per-step discounted returns of the rewards scaled as SB3's VecNormalize scales them (by the std
    of the running discounted return), and that variance; `done` marks each episode's last step."""
    run = np.zeros_like(rew)
    acc = 0.0
    for k in range(len(rew)):  # forward: the running return VecNormalize tracks
        acc = acc * gamma + rew[k]
        run[k] = acc
        if done[k]:
            acc = 0.0
    var = float(run.var())
    r = np.clip(rew / np.sqrt(var + eps), -clip, clip)
    ret = np.zeros_like(r)
    acc = 0.0
    for k in range(len(r) - 1, -1, -1):
        if done[k]:
            acc = 0.0
        acc = r[k] + gamma * acc
        ret[k] = acc
    return ret, var


def _fit(params, predict, x: np.ndarray, y: np.ndarray, epochs: int, batch: int, lr: float, seed: int) -> float:
    """Minimise the mean squared error of predict(x) against y with Adam; the last epoch's loss."""
    opt = torch.optim.Adam(params, lr=lr)
    g = torch.Generator().manual_seed(seed)
    device = params[0].device  # the data goes where the network is (the permutation stays on the CPU)
    xt = torch.as_tensor(x, dtype=torch.float32, device=device)
    yt = torch.as_tensor(y, dtype=torch.float32, device=device)
    n = len(xt)
    loss_sum = 0.0
    for _ in range(epochs):
        perm = torch.randperm(n, generator=g)
        loss_sum, count = 0.0, 0
        for s in range(0, n, batch):
            idx = perm[s : s + batch].to(device)
            loss = nn.functional.mse_loss(predict(xt[idx]), yt[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            loss_sum += float(loss.detach()) * len(idx)
            count += len(idx)
        loss_sum /= max(count, 1)
    return loss_sum


def fit_actor(policy, obs_norm: np.ndarray, act: np.ndarray, s: BCSettings, seed: int = 0) -> float:
    """Fit the SB3 policy's action mean to the expert's actions (observations already normalised)."""
    def mean(x):
        return policy.action_net(policy.mlp_extractor.forward_actor(policy.extract_features(x)))
    params = list(policy.mlp_extractor.policy_net.parameters()) + list(policy.action_net.parameters())
    policy.set_training_mode(True)
    out = _fit(params, mean, obs_norm, act, s.epochs, s.batch_size, s.lr, seed)
    policy.set_training_mode(False)
    return out


def fit_critic(policy, obs_norm: np.ndarray, ret: np.ndarray, s: BCSettings, seed: int = 0) -> float:
    """Fit the SB3 critic to the demonstrations' (normalised) discounted returns."""
    def value(x):
        return policy.value_net(policy.mlp_extractor.forward_critic(policy.extract_features(x)))[:, 0]
    params = list(policy.mlp_extractor.value_net.parameters()) + list(policy.value_net.parameters())
    policy.set_training_mode(True)
    out = _fit(params, value, obs_norm, ret, s.critic_epochs, s.batch_size, s.lr, seed)
    policy.set_training_mode(False)
    return out


def warm_start(model, vecnorm, env, s: BCSettings, *, seed: int = 0, log=print) -> dict:
    """Behaviour cloning with DAgger, then the critic and the normalisation statistics, into `model`
    (SB3 PPO) and `vecnorm` (its VecNormalize). Returns a summary of what happened."""
    from dexpour_ti.task.expert import ScriptedExpert

    expert = ScriptedExpert(env)
    clip = vecnorm.clip_obs
    data = record(env, expert, s.demos, noise=s.noise, seed=seed, desc="expert demos")
    log(f"[bc] {s.demos} expert episodes, {len(data.obs)} steps, mean transfer {data.episode_transfer.mean():.3f}, "
        f"mean return {data.episode_returns.mean():.1f}")
    summary = {"expert_transfer": float(data.episode_transfer.mean()), "expert_return": float(data.episode_returns.mean()),
               "rounds": []}
    mean, var = demo_statistics(data.obs)

    def norm(o):
        return np.clip((o - mean) / np.sqrt(var + vecnorm.epsilon), -clip, clip).astype(np.float32)

    def actor(o):
        with torch.no_grad():
            x = torch.as_tensor(norm(o), device=model.device)
            a = model.policy.action_net(model.policy.mlp_extractor.forward_actor(model.policy.extract_features(x)))
        return np.clip(a.cpu().numpy(), -1.0, 1.0)

    parts = [data]
    loss = fit_actor(model.policy, norm(data.obs), data.act, s, seed)
    log(f"[bc] clone fitted: action MSE {loss:.4f}")
    for r in range(s.dagger_rounds):
        beta = 0.5 ** (r + 1)
        n = s.dagger_episodes or s.demos
        d = record(env, expert, n, actor=actor, beta=beta, noise=s.noise, seed=seed + 1000 * (r + 1), desc=f"DAgger {r + 1}")
        parts.append(d)
        allx = Demos.concat(parts)
        loss = fit_actor(model.policy, norm(allx.obs), allx.act, s, seed + r + 1)
        log(f"[bc] DAgger round {r + 1} (beta {beta:.2f}): {n} episodes, transfer while collecting "
            f"{d.episode_transfer.mean():.3f}; refit on {len(allx.obs)} steps, action MSE {loss:.4f}")
        summary["rounds"].append({"beta": beta, "episodes": n, "transfer": float(d.episode_transfer.mean()),
                                  "steps": int(len(allx.obs)), "mse": loss})
    allx = Demos.concat(parts)
    # observation statistics: the clone was fitted with these, and PPO keeps them
    vecnorm.obs_rms = FrozenRunningMeanStd(mean, var, float(len(data.obs)))
    ret, rvar = normalised_returns(data.rew, data.done, model.gamma, vecnorm.clip_reward, vecnorm.epsilon)
    vecnorm.ret_rms.var, vecnorm.ret_rms.mean, vecnorm.ret_rms.count = np.float64(rvar), np.float64(0.0), float(len(data.rew))
    vloss = fit_critic(model.policy, norm(data.obs), ret, s, seed)
    log(f"[bc] critic fitted on the expert's returns: MSE {vloss:.4f} (returns' variance {ret.var():.3f})")
    with torch.no_grad():
        model.policy.log_std.fill_(s.log_std_after)
    model.target_kl = s.ppo_target_kl
    summary.update(steps=int(len(allx.obs)), actor_mse=loss, critic_mse=vloss)
    return summary
