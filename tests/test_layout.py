"""One-way imports: physics and fluid code never import the robot; physics, fluid and robot code never
import the task, trainer or RL libraries; the task never imports torch or the trainer, and
stable-baselines3 only in its adapter (task/sb3.py). The coupler (robot/coupling.py) is the one module
that knows the articulation and the sphere contacts together."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "dexpour_ti"
FORBIDDEN = {
    "physics": {"gymnasium", "torch", "stable_baselines3", "dexpour_ti.robot", "dexpour_ti.task", "train", "viz"},
    "fluid": {"gymnasium", "torch", "stable_baselines3", "dexpour_ti.robot", "dexpour_ti.task", "train", "viz"},
    "robot": {"gymnasium", "torch", "stable_baselines3", "dexpour_ti.task", "train", "viz"},
    "render": {"gymnasium", "torch", "stable_baselines3", "dexpour_ti.task", "train", "viz"},
    "task": {"torch", "stable_baselines3", "train", "viz"},
}
ALLOWED = {("task", "sb3.py"): {"stable_baselines3"}}


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_upward_imports(package):
    files = list((ROOT / package).rglob("*.py"))
    assert files, f"dexpour_ti/{package} has no modules"
    for f in files:
        for name in _imports(f):
            for bad in FORBIDDEN[package] - ALLOWED.get((package, f.name), set()):
                assert not (name == bad or name.startswith(bad + ".")), f"{f.relative_to(ROOT)} imports {name}"


def test_one_coupler():
    """Only the coupler imports both the articulation's dynamics and the sphere contacts."""
    both = [f.relative_to(ROOT).as_posix() for f in ROOT.rglob("*.py")
            if {"dexpour_ti.robot.dynamics", "dexpour_ti.physics.sphere_contacts"} <= _imports(f)]
    assert both == ["robot/coupling.py"], both
