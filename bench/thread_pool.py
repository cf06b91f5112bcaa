"""How many cores Taichi's CPU thread pool keeps busy for a kernel of a given length; prints one JSON object.

    python bench/thread_pool.py --backend taichi-cpu --json OUT

One parallel loop over 256 x 32 items (the shape of the robot scene's particle stages) whose body
costs `work` inner steps, launched `--launches` times for each work size. Keys: backend,
threads (Taichi's CPU threads), rows: work, ms_per_launch, cores_busy (the process's CPU seconds per
wall second over the launches). A kernel of about a millisecond, as most of the robot scene's are,
can keep fewer cores busy than a long one: the pool wakes its workers through a condition variable,
and a worker that wakes late finds the tasks taken.
"""

import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _emit import emit

from dexpour_ti import backend, cli

WORK = (10, 30, 100, 300, 1000, 3000)
"""Inner steps per item: from a fraction of a millisecond per launch to about a hundred."""


def main(argv: list[str] | None = None) -> None:
    parser = cli.parser(__doc__, json=True)
    parser.add_argument("--launches", type=cli.positive_int, default=20)
    args = cli.parse(parser, argv)
    backend.init_backend(args.backend)
    import taichi as ti

    x = ti.Vector.field(3, ti.f32, shape=(256, 32))

    @ti.kernel
    def work(steps: ti.i32):
        for i, j in ti.ndrange(256, 32):
            s = x[i, j]
            for _ in range(steps):
                s = s * 0.999 + ti.sin(s)
            x[i, j] = s

    rows = []
    for steps in WORK:
        work(steps)  # compile, warm up
        ti.sync()
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(args.launches):
            work(steps)
        ti.sync()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        rows.append(
            {"work": steps, "ms_per_launch": round(1e3 * wall / args.launches, 3), "cores_busy": round(cpu / wall, 2)}
        )
    emit({"backend": args.backend, "threads": os.cpu_count(), "launches": args.launches, "rows": rows}, args.json)


if __name__ == "__main__":
    main()
