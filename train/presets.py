"""Training presets: the paper's settings (Table I) and the scales this package runs them at.

The PPO hyper-parameters are the paper's in every preset; what changes is the scale: how many envs,
how many iterations, and how long each curriculum stage lasts. The paper's stage lengths (16k, 32k,
64k "steps") are read as PPO iterations (see docs/task.md); the smaller presets shrink them in the
same 1 : 2 : 4 proportion.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

from dexpour_ti.task.config import PAPER_CURRICULUM, CurriculumStage


@dataclass(frozen=True, kw_only=True)
class PPOSettings:
    """Table I of the paper."""

    learning_rate: float = 5e-4
    """Initial rate; moved by the adaptive KL schedule (train/adaptive_lr.py)."""
    kl_target: float = 0.016
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    clip_range_vf: float | None = 0.2
    """Clipped value loss (rl_games' clip_value), in the normalised reward scale."""
    ent_coef: float = 0.005
    vf_coef: float = 1.0
    max_grad_norm: float = 1.0
    n_epochs: int = 5
    n_minibatches: int = 4
    n_steps: int = 16
    """Env steps per env per iteration (the paper's horizon length)."""
    net_arch: tuple[int, ...] = (512, 512, 256, 128)
    """Hidden layers of the actor and of the critic (separate networks), ELU."""
    log_std_init: float = 0.0


@dataclass(frozen=True, kw_only=True)
class TrainPreset:
    """How big a run is."""

    name: str
    num_envs: int
    iterations: int
    """PPO iterations (each: n_steps x num_envs samples, then the update)."""
    stage_until: tuple[int, int, int]
    """Last iteration (exclusive) of each curriculum stage."""
    checkpoint_every: int
    ppo: PPOSettings = field(default_factory=PPOSettings)

    def curriculum(self) -> tuple[CurriculumStage, ...]:
        """The paper's three stages with this preset's lengths."""
        return tuple(replace(s, until_iteration=u) for s, u in zip(PAPER_CURRICULUM, self.stage_until))

    def to_dict(self) -> dict:
        return asdict(self)


PRESETS: dict[str, TrainPreset] = {
    # the paper's scale: 2048 envs, stages ending at 16k / 32k / 64k iterations (a GPU and days)
    "paper": TrainPreset(name="paper", num_envs=2048, iterations=64_000, stage_until=(16_000, 32_000, 64_000),
                         checkpoint_every=500),
    # what 2 CPU cores train in about 2 hours (measured ~2.2-2.4 s per iteration at 64 envs)
    "cpu": TrainPreset(name="cpu", num_envs=64, iterations=3000, stage_until=(750, 1500, 3000), checkpoint_every=100),
    # `make train` / `make train-pure`: minutes on 2 cores, to see the whole pipeline work
    "quick": TrainPreset(name="quick", num_envs=16, iterations=250, stage_until=(60, 120, 250), checkpoint_every=50),
    # the test suite's smoke runs
    "smoke": TrainPreset(name="smoke", num_envs=2, iterations=2, stage_until=(1, 2, 2), checkpoint_every=1),
}


def preset(name: str) -> TrainPreset:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {sorted(PRESETS)}")
    return PRESETS[name]
