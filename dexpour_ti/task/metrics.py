"""Per-episode bookkeeping: return, every reward term's sum, which gates fired, and the paper's metrics
(Section V-B): fluid transfer efficiency, align success, grasp success, RMSE of the mug's acceleration.
Separate from the reward: metrics are what proxy and fluid runs are compared on."""

from __future__ import annotations

import numpy as np

from dexpour_ti.task import rewards

#: The mug counts as lifted (off the floor) when its lowest point is above this height [m].
LIFTED_HEIGHT = 0.02
#: A mug tilted more than this from vertical [deg] is not held upright (grasp success needs upright) and,
#: with its lowest point within FALLEN_HEIGHT of the floor, has fallen (rewards.UPRIGHT_TILT_DEG).
UPRIGHT_TILT_DEG = rewards.UPRIGHT_TILT_DEG
FALLEN_HEIGHT = rewards.FALLEN_HEIGHT


class EpisodeTracker:
    """Running sums for B envs; `episode_info(ids)` reads the finished episodes of `ids`."""

    def __init__(self, num_envs: int, terms: list[str]) -> None:
        self.num_envs = num_envs
        self.terms = terms
        self.ret = np.zeros(num_envs)
        self.term_sums = {t: np.zeros(num_envs) for t in terms}
        self.gate_ever = {g: np.zeros(num_envs, bool) for g in ("lambda", "mu", "v", "rho")}
        self.align = np.zeros(num_envs, bool)
        self.grasp = np.zeros(num_envs, bool)
        self.acc_sq = np.zeros(num_envs)
        self.acc_n = np.zeros(num_envs, np.int64)
        self.length = np.zeros(num_envs, np.int64)
        self.transfer = np.zeros(num_envs)
        self.spilled = np.zeros(num_envs)
        self.max_height = np.zeros(num_envs)

    def reset(self, ids: np.ndarray) -> None:
        self.ret[ids] = 0.0
        for v in self.term_sums.values():
            v[ids] = 0.0
        for v in self.gate_ever.values():
            v[ids] = False
        for a in (self.align, self.grasp, self.acc_sq, self.acc_n, self.length, self.transfer, self.spilled,
                  self.max_height):
            a[ids] = 0

    def update(self, rew, st, in_bowl: np.ndarray, spilled: np.ndarray, blown: np.ndarray) -> None:
        ok = ~blown
        self.ret += np.where(ok, rew.total, 0.0)
        for t in self.terms:
            self.term_sums[t] += np.where(ok, rew.weighted[t], 0.0)
        for g, v in rew.gates.items():
            self.gate_ever[g] |= v & ok
        height = rewards.cup_height(st)
        on_floor = height < LIFTED_HEIGHT
        upright = st.mug_axis[:, 2] > np.cos(np.radians(UPRIGHT_TILT_DEG))
        self.align |= rew.gates["lambda"] & on_floor & ok
        self.grasp |= (st.finger_touch.sum(axis=1) >= 4) & ~on_floor & upright & ok
        lifted = ~on_floor & ok  # transport: while the mug is off the floor
        self.acc_sq += np.where(lifted, (st.mug_acc ** 2).sum(axis=1), 0.0)
        self.acc_n += lifted
        self.length += 1
        self.transfer = np.where(ok, in_bowl, self.transfer)
        self.spilled = np.where(ok, spilled, self.spilled)
        self.max_height = np.maximum(self.max_height, np.where(ok, height, 0.0))

    def episode_info(self, ids: np.ndarray, **flags: np.ndarray) -> dict[str, np.ndarray]:
        """Arrays of length num_envs (meaningful at `ids`): the episode's metrics and sums."""
        rmse = np.full(self.num_envs, np.nan)
        has = self.acc_n > 0
        rmse[has] = np.sqrt(self.acc_sq[has] / self.acc_n[has])
        out = {
            "episode_return": self.ret.copy(),
            "episode_length": self.length.copy(),
            "transfer_efficiency": self.transfer.copy(),
            "spilled_fraction": self.spilled.copy(),
            "align_success": self.align.copy(),
            "grasp_success": self.grasp.copy(),
            "rmse_cup_acc": rmse,
            "max_cup_height": self.max_height.copy(),
        }
        for g, v in self.gate_ever.items():
            out[f"gate_{g}"] = v.copy()
        for t, v in self.term_sums.items():
            out[f"sum_{t}"] = v.copy()
        for k, v in flags.items():
            out[k] = np.asarray(v).copy()
        return out
