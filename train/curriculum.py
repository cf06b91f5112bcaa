"""When the trainer moves to the next curriculum stage (Section III-C), by one of three rules.

* `iterations`: the paper's: stage k ends at its `until_iteration` (16k / 32k / 64k at 2048 envs x 16
  steps; the presets scale them).
* `samples`: stage k ends when the run has seen as many env steps as the preset's stage end means at
  the preset's env count (until_iteration x preset envs x steps per iteration), whatever `--num-envs` is.
* `competence`: stage k ends when its gate (`ADVANCE_GATES`: the grasp gate mu ends the first stage, the
  lift gate v the second) fired in at least `rate` of the last `window` episodes; the stage's iteration
  end is a ceiling, not a floor, only with `ceiling=True`. A stage whose penalties would arrive before
  the skill they refine does not start: the cpu run gave up its grasps when stage 2's penalties came.

Every switch is returned with its reason, for the log and for curriculum.csv.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

ADVANCE_RULES = ("iterations", "samples", "competence")
#: The gate whose rate ends each stage under `competence` (the last stage does not end).
ADVANCE_GATES = ("gate_mu", "gate_v")


@dataclass(frozen=True, kw_only=True)
class AdvanceRule:
    rule: str = "iterations"
    rate: float = 0.3
    """competence: fraction of the recent episodes in which the stage's gate fired."""
    window: int = 64
    """competence: how many of the last episodes count."""
    ceiling: bool = False
    """competence: also end a stage at its iteration end if the gate rate was not reached."""
    samples_per_iteration: int = 0
    """samples: the preset's env count x steps per iteration (what its stage ends were sized for)."""

    def __post_init__(self) -> None:
        if self.rule not in ADVANCE_RULES:
            raise ValueError(f"unknown curriculum rule {self.rule!r}; choose from {ADVANCE_RULES}")
        if not 0.0 < self.rate <= 1.0:
            raise ValueError(f"curriculum rate must be in (0, 1], got {self.rate}")
        if self.window < 1:
            raise ValueError(f"curriculum window must be >= 1 episode, got {self.window}")
        if self.rule == "samples" and self.samples_per_iteration < 1:
            raise ValueError("the samples rule needs the preset's samples per iteration")


class CurriculumSchedule:
    """The current stage (0-based) of `until_iterations` (each stage's last iteration, exclusive)."""

    def __init__(self, until_iterations: tuple[int, ...], rule: AdvanceRule, stage: int = 0) -> None:
        self.until = tuple(int(u) for u in until_iterations)
        self.rule = rule
        self.stage = stage
        self.recent: deque[dict] = deque(maxlen=rule.window)

    @property
    def last(self) -> int:
        return len(self.until) - 1

    def update(self, iteration: int, timesteps: int, episodes: list[dict]) -> tuple[int, str] | None:
        """After `iteration` iterations and `timesteps` env steps, with the episodes that ended since the
        last call: (new stage, reason) if the stage changes now, else None."""
        self.recent.extend(episodes)
        reasons = []
        while self.stage < self.last:
            reason = self._reason(iteration, timesteps)
            if reason is None:
                break
            self.stage += 1
            self.recent.clear()  # the next stage's gate is judged on its own episodes
            reasons.append(reason)
        return (self.stage, "; ".join(reasons)) if reasons else None

    def _reason(self, iteration: int, timesteps: int) -> str | None:
        """Why the current stage ends now, or None."""
        r, end = self.rule, self.until[self.stage]
        if r.rule == "iterations":
            return f"iteration {iteration} reached the stage's end {end}" if iteration >= end else None
        if r.rule == "samples":
            n = end * r.samples_per_iteration
            return f"{timesteps} samples reached the stage's end {end} x {r.samples_per_iteration}" if timesteps >= n else None
        gate = ADVANCE_GATES[self.stage]
        seen = [e[gate] for e in self.recent if gate in e]
        rate = sum(bool(v) for v in seen) / len(seen) if seen else 0.0
        if len(seen) >= r.window and rate >= r.rate:
            return f"{gate} fired in {rate:.0%} of the last {len(seen)} episodes (>= {r.rate:.0%})"
        if r.ceiling and iteration >= end:
            return f"iteration {iteration} reached the stage's end {end} ({gate} in {rate:.0%} of the episodes)"
        return None
