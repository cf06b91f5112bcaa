"""How particle loops are cut for the CPU thread pool: blocks that Taichi accepts (powers of two) and
that give every thread about TASKS_PER_THREAD hand-outs, bounded; a one-env loop skips the pool."""

from __future__ import annotations

import taichi as ti

from dexpour_ti.physics import pool


def test_particle_loops_get_power_of_two_blocks_of_about_the_wanted_hand_outs():
    threads = max(int(ti.lang.impl.current_cfg().cpu_max_num_threads), 1)
    for items in (1, 64, 1170, 2048, 8000, 12000, 16384, 10**6):
        b = pool.block_dim(items)
        assert b & (b - 1) == 0 and pool.MIN_BLOCK <= b <= pool.MAX_BLOCK, (items, b)
        per_thread = items / b / threads
        if pool.MIN_BLOCK < b < pool.MAX_BLOCK:  # not clamped: within a factor sqrt(2) of the target
            assert pool.TASKS_PER_THREAD / 2**0.5 <= per_thread <= pool.TASKS_PER_THREAD * 2**0.5, (items, b)
    assert pool.block_dim(8000 * threads // 2) == 256  # one env of 8000 particles on two threads


def test_only_a_single_env_loop_is_serial():
    assert pool.serial(1) and not pool.serial(2) and not pool.serial(64)
