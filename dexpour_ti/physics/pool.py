"""How a parallel loop over particles is cut into hand-outs for Taichi's CPU thread pool.

Taichi runs a CPU range-for in blocks of `default_cpu_block_dim` (32) iterations: each block is a
hand-out (an atomic on the pool's shared counter, a copy of the runtime context, a call), so a loop
over one env's 8000 particles makes 250 of them, and a substep runs about thirty such loops. A loop
over particles gets blocks sized for about TASKS_PER_THREAD hand-outs per thread instead, still enough
to balance the threads; loops over envs keep Taichi's default, so that a few dozen envs still spread
over every core. How a loop is cut changes no result: each iteration writes only its own numbers (or
integer counts). On a GPU the loops keep the backend's own block size.
"""

from __future__ import annotations

import math

TASKS_PER_THREAD = 16
"""Hand-outs per CPU thread that a particle loop is cut into: at the loop's end a thread waits at most one
hand-out, 1/16 of its share, for the other."""
MIN_BLOCK, MAX_BLOCK = 32, 512
"""Bounds on a block [iterations]: Taichi's default, and a block that still balances small batches.
A block is a power of two (as Taichi requires)."""


def block_dim(items: int) -> int | None:
    """Iterations per hand-out for a CPU loop over `items` particles: the power of two nearest to an even
    cut into TASKS_PER_THREAD hand-outs per thread, within the bounds (None on a GPU: the backend's)."""
    import taichi as ti

    cfg = ti.lang.impl.current_cfg()
    if cfg.arch not in (ti.x64, ti.arm64):
        return None
    threads = max(int(cfg.cpu_max_num_threads), 1)
    even = max(items / (threads * TASKS_PER_THREAD), 1.0)
    return int(min(MAX_BLOCK, max(MIN_BLOCK, 2 ** round(math.log2(even)))))


def serial(num_envs: int) -> bool:
    """Whether a loop over `num_envs` envs runs on the launching thread: with one env nothing can run
    in parallel, and a loop through the pool costs a round trip (waking the workers, waiting for the
    last; tens of microseconds, `bench/thread_pool.py`)."""
    return num_envs == 1
