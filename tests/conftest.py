"""Shared fixtures: Taichi is initialised once per test session, on the CPU backend unless
DEXPOUR_TEST_BACKEND names another (bench/gpu_check.sh runs the physics, robot and task tests on CUDA)."""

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


@pytest.fixture(scope="session")
def kin200(robot_model):
    """BatchedKinematics for 200 envs, shared so its kernels compile once."""
    from dexpour_ti.robot.kinematics import BatchedKinematics

    return BatchedKinematics(robot_model, 200)
