"""Backend names are checked; Taichi is initialised once."""

from __future__ import annotations

import os

import pytest

from dexpour_ti import backend


def test_unknown_backend_is_refused_with_the_valid_names():
    with pytest.raises(ValueError, match="unknown backend 'taichi-gpu'; choose one of taichi-cpu, taichi-cuda"):
        backend.init_backend("taichi-gpu")


def test_backend_is_initialised_once():
    from tests.conftest import TEST_BACKEND

    other = "taichi-cuda" if TEST_BACKEND == "taichi-cpu" else "taichi-cpu"
    assert backend.current_backend() == TEST_BACKEND
    assert backend.init_backend(TEST_BACKEND) == TEST_BACKEND  # idempotent
    with pytest.raises(RuntimeError, match="already initialised"):
        backend.init_backend(other)


@pytest.mark.parametrize("name,expect", [("taichi-cpu", "taichi-cpu"), ("taichi-gpu", "unknown backend 'taichi-gpu'")])
def test_an_env_built_first_initialises_the_backend_from_the_environment(name, expect):
    """`ensure_backend` (what DexPourVecEnv calls) starts the backend DEXPOUR_BACKEND names when nothing was
    initialised yet (a fresh process), and refuses a bad name."""
    import os
    import subprocess
    import sys

    code = "from dexpour_ti import backend\ntry:\n    print(backend.ensure_backend())\nexcept ValueError as e:\n    print(e)"
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, "DEXPOUR_BACKEND": name},
                         capture_output=True, text=True, timeout=120, check=False)
    assert out.stdout.strip().splitlines()[-1].startswith(expect), out.stderr[-500:]  # (after the import banner)


def test_a_loop_over_a_few_hundred_envs_runs_on_more_than_one_thread():
    """With Taichi's default CPU loop pass a loop over <= 512 iterations runs as one block on one thread;
    the project's init turns the pass off. Iteration 0 waits (bounded, through an atomic read) for a flag
    that iteration 255, at the loop's other end, sets: only two threads running blocks at once let it see
    the flag before the bound. On a one-core machine the option itself is checked."""
    import taichi as ti
    from taichi.lang import impl

    if impl.current_cfg().arch != ti.cpu:
        return  # (a CPU pass: a GPU runs each iteration on its own thread)
    assert impl.current_cfg().make_cpu_multithreading_loop is False
    if os.cpu_count() < 2:
        return
    flag = ti.field(ti.i32, shape=())
    waited = ti.field(ti.i64, shape=())

    bound = 300_000_000  # seconds of spinning (an atomic read each): time enough for the other thread to start

    @ti.kernel
    def handshake():
        for e in range(256):
            if e == 0:
                n = ti.i64(0)
                while ti.atomic_add(flag[None], 0) == 0 and n < bound:
                    n += 1
                waited[None] = n
            if e == 255:
                ti.atomic_add(flag[None], 1)

    handshake()
    assert flag[None] == 1
    assert waited[None] < bound, "iteration 0 never saw iteration 255's flag: the loop ran on one thread"
