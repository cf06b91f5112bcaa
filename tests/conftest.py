"""Shared fixtures: Taichi is initialised once per test process, on the CPU backend unless
DEXPOUR_TEST_BACKEND names another (bench/gpu_check.sh runs the physics, robot and task tests on CUDA),
and restarted between tests so that the kernel cache serves scenes other tests compiled."""

from __future__ import annotations

import os

import numpy as np
import pytest

from dexpour_ti import backend

# One Taichi init for the whole session. DEXPOUR_TI_DEBUG=1 turns on Taichi's bounds checks.
# Taichi's own IR optimiser is off in the tests (TI_ADVANCED_OPTIMIZATION=0, inherited by the scripts
# the tests start; LLVM still optimises): the robot scene compiles in 7 s instead of 36 s, and without
# fast math on the CPU (dexpour_ti.backend.cpu_options) the numbers are the default build's, bitwise.
os.environ.setdefault("TI_ADVANCED_OPTIMIZATION", "0")
TEST_BACKEND = os.environ.get("DEXPOUR_TEST_BACKEND", "taichi-cpu")
backend.init_backend(TEST_BACKEND, debug=os.environ.get("DEXPOUR_TI_DEBUG") == "1")

# Taichi is restarted (backend.restart) between tests, so that a scene a test builds gets the SNode ids
# it gets in any other run and the offline cache serves it when another test compiled the same scene;
# not while a fixture wider than a test holds fields. Those wider fixtures that hold no field:
NO_TAICHI_FIXTURES = {"_fresh_taichi_per_module", "robot_model", "pin_robot", "random_q", "states", "report", "run1",
                      "runs"}
_shared_program: set[str] = set()  # modules whose wider fixtures hold fields
_last_module: list[str] = [""]


def _holds_taichi(item) -> bool:
    """Whether `item` uses a fixture of this suite wider than a test that holds Taichi fields."""
    return any(d.scope in ("class", "module", "package", "session") and d.argname not in NO_TAICHI_FIXTURES
               and getattr(d.func, "__module__", "").startswith("tests")
               for defs in item._fixtureinfo.name2fixturedefs.values() for d in defs[-1:])


def pytest_collection_modifyitems(items):
    """Within each module, the tests that share no program with others run first (in file order)."""
    key = {id(it): (it.module.__name__, _holds_taichi(it)) for it in items}
    first = {}
    for it in items:
        first.setdefault(key[id(it)][0], len(first))
    items.sort(key=lambda it: (first[key[id(it)][0]], key[id(it)][1]))


def pytest_runtest_setup(item):
    """(Before the item's fixtures.) Within a module, a fresh program for each test until a wider
    fixture holding fields is set up; at a module's start the autouse fixture below restarts, after
    the last module's fixtures were torn down."""
    module = item.module.__name__
    if module == _last_module[0] and module not in _shared_program:
        backend.restart()
    _last_module[0] = module
    if _holds_taichi(item):
        _shared_program.add(module)


@pytest.fixture(autouse=True, scope="module")
def _fresh_taichi_per_module():
    backend.restart()


@pytest.fixture(scope="session")
def robot_model():
    from dexpour_ti.robot.model import load_model

    return load_model()


@pytest.fixture(scope="session")
def pin_robot():
    from dexpour_ti.robot.ik import pinocchio_robot

    return pinocchio_robot()


@pytest.fixture(scope="session")
def random_q() -> np.ndarray:
    """200 configurations drawn uniformly within the joint limits (fixed seed)."""
    from dexpour_ti.robot import constants

    rng = np.random.default_rng(1234)
    return rng.uniform(constants.POSITION_LOWER, constants.POSITION_UPPER, size=(200, constants.DOF))


@pytest.fixture(scope="module")
def kin200(robot_model):
    """BatchedKinematics for 200 envs, shared so its kernels compile once."""
    from dexpour_ti.robot.kinematics import BatchedKinematics

    return BatchedKinematics(robot_model, 200)
