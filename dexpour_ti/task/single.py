"""DexPour for Gymnasium's registry: "DexPour-v0" is one env as a plain `gymnasium.Env` (`gym.make`), and
its vector entry point builds one batched `DexPourVecEnv` (`gym.make_vec("DexPour-v0", num_envs=N)`:
N envs in one solver, not N separate worlds).

    env = gym.make_vec("DexPour-v0", num_envs=64, liquid=Liquid.FLUID, fill=0.5)
"""

from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import numpy as np

from dexpour_ti.physics.config import WorldConfig
from dexpour_ti.task.config import TaskConfig
from dexpour_ti.task.infos import one_env

CONTROL_DT = WorldConfig().ctrl_dt
"""[s] One control step (the world's default, 1/60 s)."""


class DexPourEnv(gym.Env):
    """A `DexPourVecEnv` of one env without autoreset (the backend: as `DexPourVecEnv` starts it).

    One time limit: made by `gym.make("DexPour-v0", max_episode_steps=N)` (default 840 steps, 14 s) the
    registry's TimeLimit ends the episode and the env keeps none of its own (`own_time_limit=False`);
    built directly, it ends at the config's `episode_seconds`. Either way the time observation
    (TaskConfig.observe_time) is the elapsed time, whatever the limit. `step`'s info is the vector
    env's for this one env (numbers instead of arrays, no masks); an ended episode's figures are in
    info["final_info"]."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 60}

    RESET_OPTIONS = ("fill",)
    """`reset(options=...)` keys: "fill", this episode's fill (a fraction of the mug's capacity, up to
    the config's highest fill)."""

    def __init__(self, cfg: TaskConfig | None = None, render_mode: str | None = None,
                 render_resolution: tuple[int, int] = (640, 480), render_camera: str = "side",
                 own_time_limit: bool = True, **overrides) -> None:
        """`render_mode="rgb_array"`: `render()` returns the frame (H, W, 3) uint8 (DexPourVecEnv.render);
        the other keywords are `TaskConfig` fields."""
        from dexpour_ti.task.env import DexPourVecEnv

        cfg = replace(cfg or TaskConfig(), num_envs=1, **overrides)
        self.vec = DexPourVecEnv(cfg, autoreset=False, render_mode=render_mode, render_resolution=render_resolution,
                                 render_camera=render_camera)
        if not own_time_limit:
            self.vec.max_steps = np.iinfo(np.int64).max  # the TimeLimit wrapper's instead
        self.render_mode = render_mode
        self.observation_space = self.vec.single_observation_space
        self.action_space = self.vec.single_action_space
        self._needs_reset = True

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        unknown = set(options or {}) - set(self.RESET_OPTIONS)
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; this env takes {list(self.RESET_OPTIONS)}")
        vec_options = None if not options or options.get("fill") is None else {"fill": [float(options["fill"])]}
        obs, _ = self.vec.reset(seed=seed, options=vec_options)
        self._needs_reset = False
        return obs[0], {"fill": float(self.vec.fill[0])}

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (and after an episode ended)")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        obs, rew, term, trunc, info = self.vec.step(a[None])
        done = bool(term[0] or trunc[0])
        self._needs_reset = done
        return obs[0], float(rew[0]), bool(term[0]), bool(trunc[0]), one_env(info, 0)

    def render(self) -> np.ndarray | None:
        frames = self.vec.render()
        return None if frames is None else frames[0]


def make_env(**kwargs) -> DexPourEnv:
    """`gym.make`'s entry point: the registry's TimeLimit is the episode's one limit."""
    return DexPourEnv(own_time_limit=False, **kwargs)


def make_vec_env(num_envs: int = 1, max_episode_steps: int | None = None, cfg: TaskConfig | None = None,
                 render_mode: str | None = None, render_resolution: tuple[int, int] = (640, 480),
                 render_camera: str = "side", **overrides):
    """`gym.make_vec`'s entry point: a `DexPourVecEnv` of `num_envs` envs (autoreset in the same step);
    `max_episode_steps` (control steps, 60 Hz) sets the episode length, the other keywords are
    `TaskConfig` fields."""
    from dexpour_ti.task.env import DexPourVecEnv

    cfg = replace(cfg or TaskConfig(), num_envs=num_envs, **overrides)
    if max_episode_steps is not None:
        cfg = replace(cfg, episode_seconds=max_episode_steps * CONTROL_DT)
    return DexPourVecEnv(cfg, render_mode=render_mode, render_resolution=render_resolution, render_camera=render_camera)


def register() -> None:
    """Register "DexPour-v0" with gymnasium (idempotent)."""
    if "DexPour-v0" not in gym.registry:
        gym.register("DexPour-v0", entry_point="dexpour_ti.task.single:make_env",
                     vector_entry_point="dexpour_ti.task.single:make_vec_env",
                     max_episode_steps=round(TaskConfig().episode_seconds / CONTROL_DT))
