"""The adaptive (KL-driven) learning-rate rule against hand-computed cases (the trainer's use of it:
tests/train/test_ppo.py)."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("adaptive_lr", ROOT / "train" / "adaptive_lr.py")
alr = importlib.util.module_from_spec(spec)
sys.modules["adaptive_lr"] = alr
spec.loader.exec_module(alr)


@pytest.mark.parametrize("kl, expected", [
    (0.05, 5e-4 / 1.5),    # > 2 x 0.016: lower
    (0.0321, 5e-4 / 1.5),  # just above 2 x target
    (0.032, 5e-4),         # exactly 2 x target: keep
    (0.016, 5e-4),         # on target: keep
    (0.008, 5e-4),         # exactly half: keep
    (0.0079, 5e-4 * 1.5),  # below half: raise
    (0.0, 5e-4 * 1.5),
    (math.nan, 5e-4),      # no information
])
def test_rule(kl, expected):
    assert alr.adapt_lr(5e-4, kl) == pytest.approx(expected)


def test_bounds():
    assert alr.adapt_lr(1.2e-6, 1.0) == pytest.approx(1e-6)  # not below min_lr
    assert alr.adapt_lr(9e-3, 0.0) == pytest.approx(1e-2)  # not above max_lr
    s = alr.AdaptiveLR()
    for _ in range(40):
        s.update(1.0)
    assert s(0.5) == pytest.approx(1e-6)
