"""The policy file that evaluation and rendering load: actor weights and observation statistics as
plain tensors, loaded with `torch.load(..., weights_only=True)`, so a downloaded file cannot run code.

SB3's full zip (with pickled optimiser and callbacks) is kept only for `--resume` of one's own runs.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

#: TaskConfig fields that shape a policy's observation and action spaces; stored with it, applied by
#: whoever runs it (eval, rendering), with the episode length it was trained for.
SPACE_KEYS = ("action_mode", "observe_time", "observe_targets", "observe_prev_action", "arm_action_scale",
              "hand_action_scale", "palm_action_scale")
FORMAT = "dexpour-ti-policy"
VERSION = 1


class PolicyFileError(ValueError):
    """A policy file that is not one, is damaged, or does not fit the env it is meant for."""


def actor_module(policy) -> nn.Sequential:
    """SB3 ActorCriticPolicy -> one Sequential: the actor MLP then the action head (the mean)."""
    return nn.Sequential(*list(policy.mlp_extractor.policy_net), policy.action_net)


def export_policy(path: str | Path, policy, obs_mean: np.ndarray, obs_var: np.ndarray, *, clip_obs: float,
                  epsilon: float, task: dict[str, Any], meta: dict[str, Any] | None = None) -> Path:
    """Write the deterministic actor of an SB3 policy and its observation normalisation to `path`."""
    actor = actor_module(policy)
    sizes = [m.in_features for m in actor if isinstance(m, nn.Linear)] + [actor[-1].out_features]
    payload = {
        "format": FORMAT, "version": VERSION,
        "layer_sizes": sizes, "activation": "elu",
        "state_dict": {k: v.detach().cpu().clone() for k, v in actor.state_dict().items()},
        "obs_mean": torch.as_tensor(np.asarray(obs_mean), dtype=torch.float64),
        "obs_var": torch.as_tensor(np.asarray(obs_var), dtype=torch.float64),
        "clip_obs": float(clip_obs), "epsilon": float(epsilon),
        "task_json": json.dumps(task), "meta_json": json.dumps(meta or {}),
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


class LoadedPolicy:
    """A deterministic policy: raw observations (N, obs_dim) -> actions (N, action_dim) in [-1, 1]."""

    def __init__(self, net: nn.Sequential, mean: np.ndarray, var: np.ndarray, clip_obs: float, epsilon: float,
                 task: dict[str, Any], meta: dict[str, Any]) -> None:
        self.net = net.eval()
        self.mean, self.std = mean, np.sqrt(var + epsilon)
        self.clip_obs = clip_obs
        self.task = task
        self.meta = meta
        self.obs_dim = int(mean.shape[0])
        self.action_dim = int(net[-1].out_features)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, np.float64)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"the policy takes observations of shape (N, {self.obs_dim}), got {obs.shape}")
        x = np.clip((obs - self.mean) / self.std, -self.clip_obs, self.clip_obs)
        with torch.no_grad():
            a = self.net(torch.as_tensor(x, dtype=torch.float32, device=self.device)).cpu().numpy()
        return np.clip(a, -1.0, 1.0).astype(np.float64)

    @property
    def device(self) -> torch.device:
        return next(self.net.parameters()).device

    def to(self, device: str) -> LoadedPolicy:
        """Run the network on `device` ("cpu", "cuda"); observations and actions stay numpy."""
        self.net.to(device)
        return self

    def task_overrides(self) -> dict[str, Any]:
        """TaskConfig keyword arguments that give an env this policy's spaces (and episode length)."""
        return {k: (tuple(v) if isinstance(v, list) else v) for k, v in self.task.items()
                if k in (*SPACE_KEYS, "episode_seconds")}

    def check_env(self, env) -> None:
        """Refuse an env whose observation or action size differs from the policy's."""
        n_obs, n_act = env.single_observation_space.shape[0], env.single_action_space.shape[0]
        if (n_obs, n_act) != (self.obs_dim, self.action_dim):
            raise PolicyFileError(f"the policy was trained for observations of {self.obs_dim} and actions of "
                                  f"{self.action_dim} values, the env has {n_obs} and {n_act} (task settings: "
                                  f"{self.task})")


def load_policy(path: str | Path) -> LoadedPolicy:
    """Read a policy file written by `export_policy`; a damaged or foreign file raises PolicyFileError."""
    path = Path(path)
    if path.is_dir():  # a run folder: its final policy
        path = path / "policy.pt"
    if not path.is_file():
        raise PolicyFileError(f"no policy file at {path}")
    try:
        d = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any failure to read is the file's fault
        raise PolicyFileError(f"{path} is not a readable dexpour-ti policy file (damaged, or not a weights-only "
                              f"torch file: {type(e).__name__}: {str(e)[:200]})") from None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise PolicyFileError(f"{path} is not a dexpour-ti policy file (SB3's checkpoint zips are for --resume; "
                              f"evaluate the run folder's policy.pt)")
    if d.get("version") != VERSION:
        raise PolicyFileError(f"{path} has policy format version {d.get('version')}, this code reads {VERSION}")
    try:
        sizes = [int(s) for s in d["layer_sizes"]]
        layers: list[nn.Module] = []
        for i in range(len(sizes) - 1):
            layers.append(nn.Linear(sizes[i], sizes[i + 1]))
            if i < len(sizes) - 2:
                layers.append(nn.ELU())
        net = nn.Sequential(*layers)
        net.load_state_dict(d["state_dict"])
        mean, var = d["obs_mean"].numpy(), d["obs_var"].numpy()
        if mean.shape != (sizes[0],) or var.shape != (sizes[0],) or not (np.isfinite(mean).all() and
                                                                          np.isfinite(var).all()):
            raise ValueError("observation statistics do not match the network's input")
        task, meta = json.loads(d["task_json"]), json.loads(d["meta_json"])
    except Exception as e:  # noqa: BLE001
        raise PolicyFileError(f"{path} is an incomplete or inconsistent policy file: {type(e).__name__}: {e}") from None
    for k, v in net.state_dict().items():
        if not torch.isfinite(v).all():
            raise PolicyFileError(f"{path}: weights {k} contain NaN or inf")
    return LoadedPolicy(net, mean, var, float(d["clip_obs"]), float(d["epsilon"]), task, meta)
