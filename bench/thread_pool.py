"""How many cores Taichi's CPU thread pool keeps busy, by loop shape and kernel length; prints one JSON object.

    python bench/thread_pool.py --backend taichi-cpu [--taichi-default-loops] --json OUT

Two parallel loops of the robot scene's shapes, each at several body costs (`work` inner steps per item),
launched `--launches` times: `items`, one loop over 256 x 32 items (envs x particles), and `envs`, one loop
over 256 envs whose body walks 32 items in turn (as the kinematics, the dynamics and the mug's pass do).
Keys: backend, threads, taichi_default_loops, rows: loop, work, ms_per_launch, cores_busy (the process's
CPU seconds per wall second over the launches). With --taichi-default-loops Taichi's own CPU loop pass
stays on (`make_cpu_multithreading_loop`: each loop cut into one block per thread of at least 512
iterations), and the `envs` loop runs on one core whatever its length; the project turns the pass off
(`dexpour_ti.backend.cpu_options`).
round_trip: a kernel of ROUND_TRIP_LOOPS top-level loops in a row, each adding 1 to `items` numbers (1 or
one env's 8000-odd particles), `us_per_loop` its wall time per loop: what every stage of a step pays to
go through the pool (hand the loop to the workers, wake them, wait for the last), whatever its work.
crew (the CPU): the same adds as ROUND_TRIP_LOOPS stages of one launch by a `dexpour_ti.physics.pool.Crew`,
`us_per_stage`, its workers spinning at a barrier between stages instead; `ns_per_poll`, five tries: a
stage of one slow item (timed alone first) over the polls of the workers that wait for it (a worker that
wakes late polls less and reads high).
"""

import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _emit import emit

from dexpour_ti import backend, cli

WORK = (10, 30, 100, 300, 1000)
"""Inner steps per item: from a fraction of a millisecond per launch to about fifty."""
ENVS, ITEMS = 256, 32
ROUND_TRIP_LOOPS = 16
ROUND_TRIP_ITEMS = (1, 8192)
SLOW_STEPS = 2_000_000
"""Steps of the one slow item against which a crew's other workers poll (a few milliseconds)."""


def main(argv: list[str] | None = None) -> None:
    parser = cli.parser(__doc__, json=True)
    parser.add_argument("--launches", type=cli.positive_int, default=20)
    parser.add_argument("--taichi-default-loops", action="store_true",
                        help="keep Taichi's make_cpu_multithreading_loop pass (its own cache directory)")
    args = cli.parse(parser, argv)
    if args.taichi_default_loops and args.backend != "taichi-cpu":
        parser.error("--taichi-default-loops is a CPU option")
    backend.init_backend(args.backend)
    import taichi as ti

    from taichi.lang import impl

    from dexpour_ti.physics import pool

    if args.taichi_default_loops:  # the project's init turned the pass off; compile these kernels with it
        impl.current_cfg().make_cpu_multithreading_loop = True
        impl.current_cfg().offline_cache = False  # the cache key does not tell the two builds apart

    x = ti.Vector.field(3, ti.f32, shape=(ENVS, ITEMS))

    @ti.kernel
    def items(steps: ti.i32):
        for i, j in ti.ndrange(ENVS, ITEMS):
            s = x[i, j]
            for _ in range(steps):
                s = s * 0.999 + ti.sin(s)
            x[i, j] = s

    @ti.kernel
    def envs(steps: ti.i32):
        for i in range(ENVS):
            for j in range(ITEMS):
                s = x[i, j]
                for _ in range(steps):
                    s = s * 0.999 + ti.sin(s)
                x[i, j] = s

    rows = []
    for loop, kernel in (("items", items), ("envs", envs)):
        for steps in WORK:
            kernel(steps)  # compile, warm up
            ti.sync()
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(args.launches):
                kernel(steps)
            ti.sync()
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            rows.append({"loop": loop, "work": steps, "ms_per_launch": round(1e3 * wall / args.launches, 3),
                         "cores_busy": round(cpu / wall, 2)})
    y = ti.field(ti.f32, shape=max(ROUND_TRIP_ITEMS))

    @ti.kernel
    def loops(n: ti.i32):
        for _ in ti.static(range(ROUND_TRIP_LOOPS)):
            for i in range(n):
                y[i] += 1.0

    round_trip = []
    for n in ROUND_TRIP_ITEMS:
        loops(n)
        ti.sync()
        t0 = time.perf_counter()
        for _ in range(10 * args.launches):
            loops(n)
        ti.sync()
        wall = time.perf_counter() - t0
        round_trip.append({"items": n, "us_per_loop": round(1e6 * wall / (10 * args.launches * ROUND_TRIP_LOOPS), 1)})
    crew = crew_rows(args.launches) if pool.on_cpu() else None
    emit({"round_trip": round_trip, "crew": crew, "backend": args.backend, "threads": os.cpu_count(),
          "launches": args.launches,
          "taichi_default_loops": args.taichi_default_loops,
          "make_cpu_multithreading_loop": bool(impl.current_cfg().make_cpu_multithreading_loop), "rows": rows},
         args.json)


def crew_rows(launches: int) -> dict:
    """The same adds as `round_trip`'s, ROUND_TRIP_LOOPS stages of one launch by a pool.Crew (us per
    stage), and what a poll at its barrier costs: a stage of one item of SLOW_STEPS steps (timed alone
    first) while the other workers spin, its time over their polls."""
    import taichi as ti

    from dexpour_ti.physics import pool

    y = ti.field(ti.f32, shape=max(ROUND_TRIP_ITEMS))
    acc = ti.field(ti.f32, shape=1)

    @ti.data_oriented
    class Stages:
        def __init__(self) -> None:
            self.crew = pool.Crew(ROUND_TRIP_LOOPS)

        @ti.func
        def add(self, i, j, arg: ti.template()):
            y[j] += 1.0

        @ti.func
        def slow(self, i, j, arg: ti.template()):
            a = 0.0
            for _ in range(SLOW_STEPS):
                a = a * 0.999999 + 1.0
            acc[0] = a

        @ti.kernel
        def adds(self, n: ti.template()):
            self.crew.func_begin()
            ti.loop_config(block_dim=1)
            for w in range(self.crew.workers):
                for _ in range(ROUND_TRIP_LOOPS):
                    self.crew.func_stage(w, 1, n, pool.block_dim(n), self.add, 0)

        @ti.kernel
        def slow_alone(self):
            ti.loop_config(serialize=True)
            for i in range(1):
                self.slow(i, 0, 0)

        @ti.kernel
        def slow_crewed(self):
            self.crew.func_begin()
            ti.loop_config(block_dim=1)
            for w in range(self.crew.workers):
                self.crew.func_stage(w, 1, 1, 1, self.slow, 0)

    st = Stages()
    out = {"workers": st.crew.workers, "round_trip": []}
    for n in ROUND_TRIP_ITEMS:
        st.adds(n)
        ti.sync()
        t0 = time.perf_counter()
        for _ in range(10 * launches):
            st.adds(n)
        ti.sync()
        wall = time.perf_counter() - t0
        per_stage = 1e6 * wall / (10 * launches * ROUND_TRIP_LOOPS)
        out["round_trip"].append({"items": n, "us_per_stage": round(per_stage, 1)})
    st.slow_alone()
    st.slow_crewed()
    ti.sync()
    per_poll = []
    for _ in range(5):
        t0 = time.perf_counter()
        st.slow_alone()
        ti.sync()
        alone = time.perf_counter() - t0
        st.slow_crewed()
        polls = int(st.crew.spins.to_numpy().sum())
        if polls > 0 and st.crew.retired() == 0:
            per_poll.append(1e9 * alone * (st.crew.workers - 1) / polls)
    out["ns_per_poll"] = [round(v, 1) for v in per_poll]
    return out


if __name__ == "__main__":
    main()
