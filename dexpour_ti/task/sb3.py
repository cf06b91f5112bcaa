"""A thin stable-baselines3 `VecEnv` over `DexPourVecEnv` (the last wrapper, as Isaac Lab's sb3.py).

SB3 wants, for an env that ended this step, the next episode's first observation in `obs` and the
ended episode's last one in `infos[i]["terminal_observation"]`, and `infos[i]["TimeLimit.truncated"]`
True when only the time limit ended it, so that PPO bootstraps the value there instead of treating
the state as terminal. The native env resets in the same step, so this is a re-labelling.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from dexpour_ti.task.env import DexPourVecEnv
from dexpour_ti.task.infos import episode_of


class SB3VecEnv(VecEnv):
    def __init__(self, env: DexPourVecEnv) -> None:
        if not env.autoreset:
            raise ValueError("the SB3 adapter needs a DexPourVecEnv with autoreset=True")
        self.env = env
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._actions: np.ndarray | None = None
        self._seed: int | None = None

    def reset(self) -> np.ndarray:
        """Reset every env; options given with `set_options` go to the batched env as one dict (the first
        env's: they are batched already, e.g. `elapsed_steps`), once."""
        options = self._options[0] or None
        obs, _ = self.env.reset(seed=self._seed, options=options)
        self._seed = None
        self._reset_options()
        return obs

    def seed(self, seed: int | None = None):
        self._seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        obs, rew, term, trunc, info = self.env.step(self._actions)
        dones = term | trunc
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            infos[i]["terminal_observation"] = info["final_obs"][i]
            infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
            fi = info["final_info"]
            infos[i]["episode"] = {"r": float(fi["episode_return"][i]), "l": int(fi["episode_length"][i])}
            infos[i]["metrics"] = episode_of(fi, i)
        self.last_info = info
        return obs, rew.astype(np.float32), dones, infos

    def close(self) -> None:
        self.env.close()

    def get_images(self) -> list[np.ndarray | None]:
        """One frame per env (DexPourVecEnv.render; None without render_mode="rgb_array"): what SB3's
        `render` tiles and VecVideoRecorder records."""
        frames = self.env.render()
        return [None] * self.num_envs if frames is None else list(frames)

    def _per_env(self, value: Any, indices) -> list[Any]:
        """A batched value split per env (a sequence of num_envs entries: entry i is env i's), else the
        shared value once per index."""
        ids = self._indices(indices)
        if isinstance(value, (list, tuple, np.ndarray)) and len(value) == self.num_envs:
            return [value[i] for i in ids]
        return [value] * len(ids)

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """The batched env's attribute per env: env i's entry of one that holds one per env, else the
        shared value."""
        return self._per_env(getattr(self.env, attr_name), indices)

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        """Set env i's entry of an attribute that holds one per env (numpy arrays of num_envs), only at
        `indices`; a shared attribute only for all envs at once."""
        current = getattr(self.env, attr_name, None)
        ids = self._indices(indices)
        if isinstance(current, np.ndarray) and current.shape[:1] == (self.num_envs,):
            current[ids] = value
        elif len(ids) == self.num_envs:
            setattr(self.env, attr_name, value)
        else:
            raise ValueError(f"{attr_name!r} is shared by all {self.num_envs} envs of the batched env: set it for "
                             f"all of them (indices=None), not for {ids}")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        """The batched env's method, called once; its result split per env as `get_attr` does."""
        return self._per_env(getattr(self.env, method_name)(*method_args, **method_kwargs), indices)

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._indices(indices))

    def _indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, (int, np.integer)) else list(indices)
