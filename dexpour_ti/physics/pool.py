"""How the CPU runs a step's stages: parallel loops through Taichi's thread pool, cut into hand-outs, or
one launch whose crew of workers runs every stage with a barrier between.

Taichi runs a CPU range-for in blocks of `default_cpu_block_dim` (32) iterations: each block is a
hand-out (an atomic on the pool's shared counter, a copy of the runtime context, a call), so a loop
over one env's 8000 particles makes 250 of them. A loop over particles gets blocks sized for about
TASKS_PER_THREAD hand-outs per thread instead, still enough to balance the threads; loops over envs keep
Taichi's default, so that a few dozen envs still spread over every core. How a loop is cut changes no
result: each iteration writes only its own numbers (or integer counts). On a GPU the loops keep the
backend's own block size.

A stage is written once, as a body over (env, item) handed to a runner: `Loops` makes it a parallel
loop (the GPU, the robot's coupler), `Crew` a stage of the persistent workers of one launch, which on
the CPU replaces the round trip through the pool (the pool's workers sleep between loops) by a spin at
a barrier.
"""

import math

import taichi as ti

TASKS_PER_THREAD = 16
"""Hand-outs per CPU thread that a particle loop is cut into: at the loop's end a thread waits at most one
hand-out, 1/16 of its share, for the other."""
MIN_BLOCK, MAX_BLOCK = 32, 512
"""Bounds on a block [iterations]: Taichi's default, and a block that still balances small batches.
A block is a power of two (as Taichi requires)."""


def on_cpu() -> bool:
    """Whether Taichi runs on the CPU (its thread pool), not on a GPU."""
    return ti.lang.impl.current_cfg().arch in (ti.x64, ti.arm64)


def cpu_threads() -> int:
    """The threads of Taichi's CPU pool (`cpu_max_num_threads`)."""
    return max(int(ti.lang.impl.current_cfg().cpu_max_num_threads), 1)


def block_dim(items: int) -> int | None:
    """Iterations per hand-out for a CPU loop over `items` particles: the power of two nearest to an even
    cut into TASKS_PER_THREAD hand-outs per thread, within the bounds (None on a GPU: the backend's)."""
    if not on_cpu():
        return None
    even = max(items / (cpu_threads() * TASKS_PER_THREAD), 1.0)
    return int(min(MAX_BLOCK, max(MIN_BLOCK, 2 ** round(math.log2(even)))))


def env_block_dim() -> int | None:
    """Envs per hand-out of a CPU loop whose per-env work is long and uneven, as a robot scene's
    substep (tens of microseconds, more where the hand touches the mug): one, so that at the loop's end
    a thread waits at most one env for the other (in blocks of 32, r32 kept 1.46 of 2 cores busy, with
    one env 1.75; the result is the same). None on a GPU: the backend's."""
    return 1 if on_cpu() else None


def serial(num_envs: int) -> bool:
    """Whether a loop over `num_envs` envs runs on the launching thread: with one env nothing can run
    in parallel, and a loop through the pool costs a round trip (waking the workers, waiting for the
    last; tens of microseconds, `bench/thread_pool.py`)."""
    return num_envs == 1


def _block_or_default(block: int | None) -> int:
    return MIN_BLOCK if block is None else block


@ti.data_oriented
class Loops:
    """Stages as Taichi's own parallel loops: a stage called at a kernel's top level is one loop (one round
    trip through the CPU pool, or one GPU launch). The layout of the GPU and of the robot's coupler; the
    worker index `w` is unused."""

    @ti.func
    def func_stage(self, w, outer: ti.template(), inner: ti.template(), block: ti.template(), body: ti.template(),
                   arg: ti.template()):
        """body(i, j, arg) for every (i, j) in outer x inner, in hand-outs of `block` (None: the backend's)."""
        ti.loop_config(block_dim=block)
        for i, j in ti.ndrange(outer, inner):
            body(i, j, arg)

    @ti.func
    def func_env_stage(self, w, num_envs: ti.template(), body: ti.template(), arg: ti.template()):
        """body(i, 0, arg) for every env i (on the launching thread for a single env, `serial`)."""
        ti.loop_config(serialize=ti.static(serial(num_envs)))
        for i in range(num_envs):
            body(i, 0, arg)


SPIN_BUDGET = 1 << 20
"""Polls (atomic reads, 23-35 ns each on the reference machine: `bench/thread_pool.py`) a crew's worker may
spend at barriers within one launch before it leaves the crew for the rest of it: 24-37 ms, 4.5 times the
most that a control step of the pour spends on two cores to itself (0.8-2.3e5 polls per step, the
barriers waiting out each stage's last block: `crew_spins_per_step`, docs/measured/bench_pour*_ad4eec4_*),
while a step with other threads on the cores spins millions away."""


@ti.data_oriented
class Crew:
    """Stages run inside one parallel loop by a crew of persistent workers, one per CPU thread, with a
    barrier between stages instead of a round trip through Taichi's pool (whose workers sleep on a
    condition variable between loops: 48-94 us per loop on the reference machine, `bench/thread_pool.py`).

    A kernel opens with `func_begin` (serial), then runs `for w in range(crew.workers)` with block_dim 1
    and inside it the same sequence of stages in every worker. A stage's blocks are claimed with an
    atomic counter, so a worker that is late to wake finds the work done and nothing waits for it; a
    worker that runs out of blocks spins until the stage's last block is finished. Results do not depend
    on which worker runs a block: each item writes only its own numbers (or integer counts), as in the
    loops of `Loops`. CPU only: a GPU's blocks are not all resident, and a spin there can hang. Taichi's
    control-flow-graph optimisation must be off (as `dexpour_ti.backend` starts it): it takes a parallel
    loop's iterations, here the workers, to share no data.

    A spin cannot sleep, so when the cores are oversubscribed (other processes, more threads than cores)
    a worker may spin away the time slice that the worker it waits for needs. After SPIN_BUDGET polls in
    a launch a worker leaves the crew for the rest of it, unless it is the last one: the others hold or
    claim every block it would have run (the stages still end, with fewer workers), and its thread goes
    back to the pool, which sleeps. `retired` counts the workers that left in the last
    launch, `spins` each worker's polls of unfinished stages (spinning counts as busy CPU time).
    """

    def __init__(self, max_stages: int) -> None:
        if not on_cpu():
            raise ValueError(f"a Crew runs on the CPU only (arch {ti.lang.impl.current_cfg().arch})")
        self.workers = cpu_threads()
        self.max_stages = max_stages
        self.claimed = ti.field(ti.i32, shape=max_stages)  # blocks handed out, per stage
        self.finished = ti.field(ti.i32, shape=max_stages)  # blocks done, per stage
        self.next_stage = ti.field(ti.i32, shape=self.workers)  # each worker's place in the sequence
        self.spins = ti.field(ti.i32, shape=self.workers)
        self.left = ti.field(ti.i32, shape=self.workers)  # 1: worker w left the crew in this launch
        self.active = ti.field(ti.i32, shape=())  # workers that have not left

    @ti.func
    def func_begin(self):
        """Counters cleared, serially on the launching thread, before the crew's loop."""
        ti.loop_config(serialize=True)
        for s in range(self.max_stages):
            self.claimed[s] = 0
            self.finished[s] = 0
            if s < self.workers:
                self.next_stage[s] = 0
                self.spins[s] = 0
                self.left[s] = 0
        self.active[None] = self.workers

    @ti.func
    def func_stage(self, w, outer: ti.template(), inner: ti.template(), block: ti.template(), body: ti.template(),
                   arg: ti.template()):
        """Worker w's share of body(i, j, arg) over outer x inner in blocks of `block` items (None: Taichi's
        CPU default), then the barrier: back when every block of the stage is finished (or, for a worker
        that left the crew, at once)."""
        s = self.next_stage[w]
        self.next_stage[w] = s + 1
        size = ti.static(_block_or_default(block))
        items = ti.static(outer * inner)
        num_blocks = ti.static(-(-items // size))
        # (past max_stages: skipped, and counted in next_stage for the caller to raise)
        if s < self.max_stages and self.left[w] == 0:
            b = ti.atomic_add(self.claimed[s], 1)
            while b < num_blocks:
                for k in range(b * size, ti.min(b * size + size, items)):
                    body(k // inner, k % inner, arg)
                ti.atomic_add(self.finished[s], 1)
                b = ti.atomic_add(self.claimed[s], 1)
            polls = 0
            budget = SPIN_BUDGET - self.spins[w]  # (<= 0: the last worker, which stays)
            while ti.atomic_add(self.finished[s], 0) < num_blocks:  # an atomic: read anew every time
                polls += 1
                if polls == budget:
                    if ti.atomic_sub(self.active[None], 1) > 1:  # another worker stays: leave
                        self.left[w] = 1
                        break
                    ti.atomic_add(self.active[None], 1)  # the last one stays
            self.spins[w] += polls

    @ti.func
    def func_env_stage(self, w, num_envs: ti.template(), body: ti.template(), arg: ti.template()):
        """body(i, 0, arg) for every env i, one env per block."""
        self.func_stage(w, num_envs, 1, 1, body, arg)

    def stages_run(self) -> int:
        """Stages of the last launch (each worker runs them all; for a check against max_stages)."""
        return int(self.next_stage[0])

    def retired(self) -> int:
        """Workers that left the crew in the last launch (oversubscribed cores)."""
        return int(self.left.to_numpy().sum())


LOOPS = Loops()
"""The one `Loops` runner: kernels pass it to the stage functions they run as parallel loops."""
