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


def test_restart_keeps_the_options_and_lets_the_cache_serve_a_second_scene():
    """After backend.restart the init's options hold again, and a scene built the same way as before the
    restart gets the same SNode ids, so its kernels' offline-cache keys (which hold those ids) match: a
    second scene built without a restart gets new ids."""
    import taichi as ti
    from taichi.lang import impl

    from dexpour_ti.physics.config import Liquid, WorldConfig
    from dexpour_ti.physics.world import World

    def build_ids():
        w = World(WorldConfig(num_envs=2, max_particles=4, liquid=Liquid.PROXY))
        w.step()
        return [w.x.snode.ptr.id, w.mug_com.snode.ptr.id, w.x.snode.ptr.get_snode_tree_id()]

    backend.restart()
    first = build_ids()
    assert build_ids() != first  # the same scene again, in the same program: new ids, a compile from nothing
    backend.restart()
    assert build_ids() == first
    cfg = impl.current_cfg()
    assert cfg.arch == (ti.cpu if backend.current_backend() == "taichi-cpu" else ti.cuda)
    if cfg.arch == ti.cpu:
        assert cfg.make_cpu_multithreading_loop is False and cfg.fast_math is False and cfg.cfg_optimization is False
    backend.restart()
    assert not impl.get_runtime().global_vars and impl.get_runtime().prog.get_snode_tree_size() == 0
    backend.restart()  # (nothing declared since: left as it is)
