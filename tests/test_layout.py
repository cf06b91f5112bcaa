"""One-way imports: physics and fluid code never import the robot; physics, fluid and robot code never
import the task, trainer or RL libraries; the task never imports torch or the trainer, and
stable-baselines3 only in its adapter (task/sb3.py). The coupler (robot/coupling.py) is the one module
that knows the articulation and the sphere contacts together. Across the top-level folders: the
package imports no script folder, viz and train import each other only lazily, and no module imports
another's private names."""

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


REPO = ROOT.parent
FOLDERS = ("dexpour_ti", "train", "viz", "bench", "robots")


def _module_level_imports(path: Path) -> set[str]:
    """Imports at module level only (function-level imports are lazy: they run when used; imports under
    `if TYPE_CHECKING:` or any other block are not looked at)."""
    names = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def _top(name: str) -> str:
    return name.split(".")[0]


@pytest.mark.parametrize("folder", FOLDERS)
def test_top_level_folders_import_one_way(folder):
    """The package imports none of the scripts' folders; viz does not import the trainer at module level,
    nor the trainer viz (rendering is a side job, imported when used); bench may use the trainer."""
    files = list((REPO / folder).rglob("*.py"))
    assert files, f"{folder} has no modules"
    for f in files:
        everywhere, module_level = _imports(f), _module_level_imports(f)
        if folder == "dexpour_ti":
            bad = {n for n in everywhere if _top(n) in ("train", "viz", "bench", "tests", "robots")}
        elif folder == "viz":
            bad = {n for n in module_level if _top(n) in ("train", "bench", "tests")}
        elif folder == "train":
            bad = {n for n in module_level if _top(n) in ("viz", "bench", "tests")}
        else:
            bad = {n for n in everywhere if _top(n) == "tests"}
        assert not bad, f"{f.relative_to(REPO)} imports {sorted(bad)}"


def test_no_private_names_across_modules():
    """No module imports another module's private (underscore) names: what crosses a module boundary is
    its public API."""
    for folder in FOLDERS:
        for f in (REPO / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(f.read_text())):
                if isinstance(node, ast.ImportFrom) and node.module and _top(node.module) in FOLDERS:
                    private = [a.name for a in node.names if a.name.startswith("_") and a.name != "__version__"]
                    assert not private, f"{f.relative_to(REPO)} imports {private} from {node.module}"


def test_every_folder_with_python_is_checked():
    """Every top-level folder that holds Python (outside the virtualenv, build and run outputs) is one of
    FOLDERS or the tests, so a new folder cannot escape the import rules above."""
    skip = {"runs", "build", "dist"}
    found = {d.name for d in REPO.iterdir()
             if d.is_dir() and not d.name.startswith(".") and d.name not in skip and not d.name.endswith(".egg-info")
             and any(d.rglob("*.py"))}
    assert found <= set(FOLDERS) | {"tests"}, sorted(found - set(FOLDERS) - {"tests"})
