"""How a sweep should share this machine's cores: PPO training runs side by side, each with its share of
torch threads, against one run with them all (the choice behind `train/ablate.py --cpus-per-run`).

    python bench/sweep_packing.py --layouts 1x2,2x1 --iterations 12 --json runs/sweep_packing.json

A layout RxT runs R trainings at once, each with T torch threads (OMP_NUM_THREADS, what Ray gives a task
of T CPUs) and T Taichi threads (TI_CPU_MAX_NUM_THREADS, as `train/ablate.py` sets; `--taichi-threads all`
leaves Taichi one thread per core);
every run is `bench/train_cost.py`'s worker (one warm-up iteration, then `--iterations` timed ones of
16 env steps per env plus the update), and the timed iterations of a layout's runs start together. The
figure to compare is a layout's samples per second, summed over its runs. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench._emit import emit  # noqa: E402
from bench.train_cost import CONFIGS, worker, worker_result  # noqa: E402
from dexpour_ti import cli  # noqa: E402
from dexpour_ti.task.config import ACTION_MODES  # noqa: E402


def parse_layouts(text: str) -> list[tuple[int, int]]:
    """'1x2,2x1' -> [(1, 2), (2, 1)]: (runs at once, torch threads per run)."""
    out = []
    for item in text.split(","):
        runs, _, threads = item.strip().partition("x")
        if not (runs.isdigit() and threads.isdigit() and int(runs) > 0 and int(threads) > 0):
            raise ValueError(f"layout {item!r} is not RUNSxTHREADS with both positive, e.g. 2x1")
        out.append((int(runs), int(threads)))
    return out


def run_layout(runs: int, threads: int, a: argparse.Namespace) -> dict:
    """R workers at once, each with `threads` torch (and Taichi) threads; their results and the summed rate."""
    with tempfile.TemporaryDirectory() as barrier:
        cmd = [sys.executable, __file__, "--worker", a.config, "--num-envs", str(a.num_envs), "--iterations",
               str(a.iterations), "--backend", a.backend, "--action-mode", a.action_mode, "--barrier", barrier,
               "--barrier-count", str(runs)]
        env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
        env.pop("TI_CPU_MAX_NUM_THREADS", None)
        if a.taichi_threads == "layout":
            env["TI_CPU_MAX_NUM_THREADS"] = str(threads)
        procs = [subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                 for _ in range(runs)]
        results = []
        for proc in procs:
            out, err = proc.communicate()
            try:
                results.append(worker_result(proc.returncode, out, err))
            except RuntimeError as e:
                raise RuntimeError(f"a worker of layout {runs}x{threads} failed: {e}") from None
    return {"layout": f"{runs}x{threads}", "runs": runs, "threads_per_run": threads,
            "taichi_threads_per_run": threads if a.taichi_threads == "layout" else os.cpu_count(),
            "mean_iteration_s": [r["mean_iteration_s"] for r in results],
            "samples_per_s": sum(r["samples_per_s"] for r in results),
            "peak_rss_mb": [r["peak_rss_mb"] for r in results]}


def main(argv: list[str] | None = None) -> int:
    ap = cli.parser(__doc__, json=True)
    ap.add_argument("--layouts", default="1x2,2x1", help="comma-separated RUNSxTHREADS, e.g. 1x2,2x1")
    ap.add_argument("--config", default="proxy_32", choices=sorted(CONFIGS), help="bench/train_cost.py's configuration")
    ap.add_argument("--action-mode", default="synergy", choices=ACTION_MODES, help="the sweep's method uses synergy")
    ap.add_argument("--taichi-threads", default="layout", choices=("layout", "all"),
                    help="Taichi's threads per run: the layout's T, or one per core")
    ap.add_argument("--num-envs", type=cli.positive_int, default=64, help="the cpu preset's")
    ap.add_argument("--iterations", type=cli.positive_int, default=12, help="timed iterations after the warm-up")
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--barrier", type=Path, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--barrier-count", type=int, default=1, help=argparse.SUPPRESS)
    a = cli.parse(ap, argv)
    if a.worker:
        r = worker(a.worker, a.num_envs, a.iterations, a.backend, action_mode=a.action_mode, barrier=a.barrier,
                   barrier_count=a.barrier_count)
        print("RESULT " + json.dumps(r), flush=True)
        return 0
    try:
        layouts = parse_layouts(a.layouts)
    except ValueError as e:
        ap.error(str(e))
    rows = []
    for runs, threads in layouts:
        print(f"[sweep_packing] {runs} run(s) x {threads} torch thread(s) ...", file=sys.stderr, flush=True)
        rows.append(run_layout(runs, threads, a))
        print(f"[sweep_packing] {rows[-1]['layout']}: {rows[-1]['samples_per_s']:.0f} samples/s", file=sys.stderr)
    emit({"benchmark": "sweep_packing", "config": a.config, "taichi_threads": a.taichi_threads,
          "action_mode": a.action_mode, "num_envs": a.num_envs, "iterations": a.iterations,
          "cpu_count": os.cpu_count(), "results": rows}, a.json, backend=a.backend)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
