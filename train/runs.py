"""A training run's folder: its checkpoints (SB3 model, observation normalisation, schedule and state,
written atomically; resumed from the latest), the policy files it exports (policy.pt, policy_best.pt),
and how a checkpoint's episodes rank for policy_best.pt."""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict
from pathlib import Path

import numpy as np

from train.presets import TrainPreset


class CheckpointError(RuntimeError):
    """A checkpoint that is damaged, missing or made for a different env."""


def task_config_dict(cfg) -> dict:
    """A TaskConfig as plain JSON values (the liquid by name)."""
    d = asdict(cfg)
    d["liquid"] = cfg.liquid.name.lower()
    return d


def episode_means(episodes: list[dict], keys: list[str]) -> dict[str, float | None]:
    """The mean of each key over the episodes that have a finite value of it (None: none has)."""
    out = {}
    for k in keys:
        v = np.array([float(e[k]) for e in episodes if k in e], float)
        v = v[np.isfinite(v)]
        out[k] = float(v.mean()) if len(v) else None
    return out


def policy_task(task: dict) -> dict:
    """What a policy file records of its task (from `task_config_dict`): the fields that shape its spaces,
    the episode length, the liquid and fill it was trained on."""
    from train.policy_io import SPACE_KEYS

    return {"episode_seconds": task["episode_seconds"], "trained_liquid": task["liquid"], "fill": task["fill"],
            "fill_range": task.get("fill_range"),
            **{k: task[k] for k in SPACE_KEYS}}


def export_to(path: Path, model, vec, task: dict, meta: dict | None = None) -> Path:
    """The policy file of an SB3 model and its VecNormalize."""
    from train.policy_io import export_policy

    return export_policy(path, model.policy, vec.obs_rms.mean, vec.obs_rms.var, clip_obs=vec.clip_obs,
                         epsilon=vec.epsilon, task=policy_task(task), meta=meta)


def export(run: Path, model, vec, cfg, name: str = "policy.pt", meta: dict | None = None) -> Path:
    """The policy file RUN/name of the model trained on TaskConfig `cfg`."""
    return export_to(run / name, model, vec, task_config_dict(cfg), meta)


def best_score(episodes: list[dict]) -> tuple[float, float] | None:
    """How a checkpoint's episodes rank for policy_best.pt: mean transfer efficiency (the paper's headline
    metric, the same scale in every curriculum stage), ties broken by mean return; None without episodes."""
    m = episode_means(episodes, ["transfer_efficiency", "episode_return"])
    if m["episode_return"] is None:
        return None
    return round(m["transfer_efficiency"] or 0.0, 3), round(m["episode_return"], 3)


def save_checkpoint(run: Path, model, vec, sched, cfg, iteration: int, wall: float, stage: int,
                    best: dict | None = None) -> Path:
    ck = run / "checkpoints" / f"iter_{iteration:06d}"
    tmp = ck.with_name(ck.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    model.save(tmp / "model.zip")
    vec.save(str(tmp / "vecnormalize.pkl"))
    (tmp / "state.json").write_text(json.dumps({"iteration": iteration, "timesteps": int(model.num_timesteps),
                                                "lr": sched.lr, "wall_s": wall, "stage": stage, "best": best}))
    shutil.rmtree(ck, ignore_errors=True)
    tmp.rename(ck)
    export(run, model, vec, cfg, meta={"iteration": iteration, "timesteps": int(model.num_timesteps),
                                       "wall_s": round(wall, 1)})
    return ck


def latest_checkpoint(run: Path) -> Path:
    cks = sorted(p for p in (run / "checkpoints").glob("iter_*") if p.is_dir() and not p.name.endswith(".tmp"))
    if not cks:
        raise CheckpointError(f"{run} has no checkpoint to resume from (checkpoints/iter_*)")
    return cks[-1]


def load_checkpoint(ck: Path, env, p: TrainPreset, device: str = "cpu"):
    """The model, VecNormalize, schedule and state of checkpoint folder `ck`, checked against `env`."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from dexpour_ti.task.sb3 import SB3VecEnv
    from train.adaptive_lr import AdaptiveLR

    for f in ("model.zip", "vecnormalize.pkl", "state.json"):
        if not (ck / f).is_file():
            raise CheckpointError(f"checkpoint {ck} is incomplete: {f} is missing")
    try:
        state = json.loads((ck / "state.json").read_text())
        iteration, lr = int(state["iteration"]), float(state["lr"])
    except Exception as e:  # noqa: BLE001
        raise CheckpointError(f"checkpoint {ck}: state.json is damaged ({type(e).__name__}: {e})") from None
    venv = SB3VecEnv(env)
    try:
        vec = VecNormalize.load(str(ck / "vecnormalize.pkl"), venv)
    except Exception as e:  # noqa: BLE001
        raise CheckpointError(f"checkpoint {ck}: vecnormalize.pkl is damaged or made for another env "
                              f"({type(e).__name__}: {str(e)[:200]})") from None
    sched = AdaptiveLR(lr=lr, target=p.ppo.kl_target)
    try:
        model = PPO.load(ck / "model.zip", env=vec, device=device, custom_objects={"learning_rate": sched,
                                                                                 "lr_schedule": sched})
    except Exception as e:  # noqa: BLE001
        raise CheckpointError(f"checkpoint {ck}: model.zip is damaged or does not fit this env "
                              f"({type(e).__name__}: {str(e)[:300]})") from None
    expected = iteration * p.ppo.n_steps * env.num_envs
    if model.num_timesteps != expected:
        raise CheckpointError(f"checkpoint {ck}: {model.num_timesteps} timesteps, but iteration {iteration} at "
                              f"{env.num_envs} envs means {expected}")
    return model, vec, sched, state
