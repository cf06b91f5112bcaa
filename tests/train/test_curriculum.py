"""The curriculum's three advance rules: the paper's iteration schedule, samples seen (whatever the
env count), and competence (a stage's gate rate over the last episodes), each switch with its reason."""

from __future__ import annotations

import pytest

from train import ppo
from train.curriculum import AdvanceRule, CurriculumSchedule
from train.presets import preset

UNTIL = (4, 8, 12)


def run(schedule: CurriculumSchedule, iterations: int, samples_per_iteration: int, episodes=lambda i: []):
    """Stage per iteration (the stage the trainer uses for iteration i), and the switches' reasons."""
    stages, reasons = [], []
    for i in range(iterations):
        change = schedule.update(i, i * samples_per_iteration, episodes(i))
        if change is not None:
            reasons.append(change[1])
        stages.append(schedule.stage)
    return stages, reasons


def test_iterations_rule_is_the_paper_schedule():
    cur = preset("cpu").curriculum()
    until = tuple(s.until_iteration for s in cur)
    stages, reasons = run(CurriculumSchedule(until, AdvanceRule()), until[-1] + 5, 1)
    assert stages == [ppo.stage_for(i, cur) for i in range(until[-1] + 5)]
    assert reasons == [f"iteration {until[0]} reached the stage's end {until[0]}",
                       f"iteration {until[1]} reached the stage's end {until[1]}"]


def test_samples_rule_follows_the_samples_not_the_env_count():
    """Sized for 64 envs x 16 steps: a run with 16 envs reaches each stage end 4x as many iterations later."""
    rule = AdvanceRule(rule="samples", samples_per_iteration=64 * 16)
    stages, _ = run(CurriculumSchedule(UNTIL, rule), 60, 16 * 16)
    assert stages.index(1) == 4 * UNTIL[0] and stages.index(2) == 4 * UNTIL[1]


def test_competence_rule_waits_for_the_gate():
    """Stage 1 ends when mu fired in >= 30 % of the last 10 episodes, stage 2 when v did; the iteration
    ends do not move it (without a ceiling), and too few episodes do not count."""
    rule = AdvanceRule(rule="competence", rate=0.3, window=10)

    def episodes(i):  # 5 episodes per iteration; mu in 2 of 5 from iteration 20, v in 2 of 5 from 30
        return [{"gate_mu": i >= 20 and k < 2, "gate_v": i >= 30 and k < 2} for k in range(5)]

    stages, reasons = run(CurriculumSchedule(UNTIL, rule), 40, 1, episodes)
    assert stages.index(1) == 21 and stages.index(2) == 31  # two iterations of gated episodes fill the window
    assert reasons == ["gate_mu fired in 40% of the last 10 episodes (>= 30%)",
                       "gate_v fired in 40% of the last 10 episodes (>= 30%)"]
    never, _ = run(CurriculumSchedule(UNTIL, rule), 40, 1, lambda i: [{"gate_mu": False}] * 5)
    assert set(never) == {0}
    capped = AdvanceRule(rule="competence", rate=0.3, window=10, ceiling=True)
    stages, reasons = run(CurriculumSchedule(UNTIL, capped), 40, 1, lambda i: [{"gate_mu": False}] * 5)
    assert stages.index(1) == UNTIL[0] and "gate_mu in 0% of the episodes" in reasons[0]


@pytest.mark.parametrize("kw", [{"rule": "sometimes"}, {"rate": 0.0}, {"window": 0}, {"rule": "samples"}])
def test_bad_rules_are_refused(kw):
    with pytest.raises(ValueError):
        AdvanceRule(**kw)
