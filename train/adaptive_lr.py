"""The paper's "adaptive" learning-rate schedule (Table I: 5e-4, target KL 0.016), as rl_games does it,
for stable-baselines3, which has no such schedule.

Rule (rl_games `AdaptiveScheduler`): after an update whose KL divergence between the old and the new
policy exceeded twice the target, divide the rate by 1.5 (not below min_lr); below half the target,
multiply it by 1.5 (not above max_lr); otherwise keep it. rl_games applies it per minibatch; here it
runs once per PPO iteration on SB3's `train/approx_kl` (the mean over the last epoch's minibatches):
train/ppo.py installs `AdaptiveLR` as the model's schedule and calls `update` after every update.
"""

from __future__ import annotations

import math
from dataclasses import dataclass



def adapt_lr(lr: float, kl: float, *, target: float = 0.016, factor: float = 1.5, min_lr: float = 1e-6,
             max_lr: float = 1e-2) -> float:
    """The next learning rate after an update with KL divergence `kl`."""
    if math.isnan(kl):  # no information: keep the rate
        return lr
    if kl > 2.0 * target:
        return max(lr / factor, min_lr)
    if kl < 0.5 * target:
        return min(lr * factor, max_lr)
    return lr


@dataclass
class AdaptiveLR:
    """A schedule SB3 calls with its progress; its value is moved by `update(kl)`."""

    lr: float = 5e-4
    target: float = 0.016
    min_lr: float = 1e-6
    max_lr: float = 1e-2

    def __call__(self, progress_remaining: float) -> float:
        return self.lr

    def update(self, kl: float) -> float:
        self.lr = adapt_lr(self.lr, kl, target=self.target, min_lr=self.min_lr, max_lr=self.max_lr)
        return self.lr
