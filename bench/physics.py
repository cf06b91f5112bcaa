"""Benchmark of the physics core: the prescribed-tilt pour of a filled mug into the bowl, batched.

    python bench/physics.py --liquid {proxy,fluid} --num-envs N --particles K --seconds S
        [--scene {pour,robot}] [--mass-matrix-substeps M] [--loops {auto,envs,stages}] --backend taichi-cpu --json OUT

Prints (and writes with --json) one JSON object: liquid, num_envs, particles, dt, substeps, sim_seconds,
wall_seconds, env_steps_per_s, particle_substeps_per_s, cores_busy (CPU seconds per wall second of the
timed loop), peak_rss_mb, poured_fraction,
spilled_fraction, compile_seconds (the first step, reported apart from the timed loop),
taichi_frontend_cache (DEXPOUR_TAICHI_FRONTEND_CACHE=0 compiles without dexpour_ti.taichi_frontend); with
--scene robot (the robot + mug + contents + bowl under random joint targets) also dof, kernel
launches per control step, the coupling's counted limits (joints a contact pushed onto a stop,
overlaps deeper than one iteration may resolve, robot-mug friction-cone clamps; summed over envs at
every 10th step), the substeps between evaluations of the robot's mass matrix and its factors
(--mass-matrix-substeps, 16: once per control step; 1: every substep), the stages' layout (loops: envs or
stages, CouplerConfig.loops; the profile of "stages" gives each stage its own line), the 23 x 23 factors per env
and control step (mean over the same steps), and the deepest robot sphere in the mug's solid and in the floor (each env's worst
over the run, checked every 10 steps: p99 and max over envs, mm).
With --scene pour on the CPU (the step in one launch by a crew of workers, dexpour_ti.physics.pool.Crew)
also crew_workers, crew_spins_per_step (the workers' polls at the stages' barriers, mean over every 10th
step: busy time that does no work) and crew_workers_left_sampled (workers that left their step's crew,
summed over those steps: more threads wanted the cores than there were).
--profile prints Taichi's kernel profile to stderr and adds the ten costliest kernels to the JSON (each
kernel's offloaded tasks summed); the pour then runs its stages as loops (`World.step_loops`: a launch
per group of stages, the same numbers), since the crew's step is one kernel.
In fluid mode K sets the particle spacing so that a 70 % fill holds >= K particles; in proxy mode
K is the number of proxy spheres (1-32) of the paper's APA, with the liquid's mass.
"""

from __future__ import annotations

import contextlib
import math
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _emit import emit

from dexpour_ti import backend, cli, taichi_frontend
from dexpour_ti.physics.config import LOOPS, CouplerConfig

FILL = 0.7
POUR_ORIGIN = np.array([0.36, 0.0, 0.52])  # mug frame origin during the pour [m]; bowl at (0.5, 0)


def _min_jerk(s: float) -> float:
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def tilt_quat(t: float, duration: float = 2.0, angle_deg: float = 135.0) -> np.ndarray:
    """The prescribed tilt about the world y axis at time t [s] (minimum jerk to angle_deg)."""
    from dexpour_ti.physics.scene import axis_angle_quat

    return axis_angle_quat((0, 1, 0), math.radians(angle_deg) * _min_jerk(min(t / duration, 1.0)))


def build(mode: str, num_envs: int, particles: int):
    """World and initial particle positions for the pour scene (no robot; the mug kinematic)."""
    from dexpour_ti.physics import scene
    from dexpour_ti.physics.config import MugGeometry
    from dexpour_ti.robot.pour_scene import build_scene

    mug = MugGeometry()
    try:
        if mode == "fluid":
            sc = build_scene(num_envs, mode, fill=FILL, spacing=scene.spacing_for_count(mug, FILL, particles),
                             bowl_xy=(0.5, 0.0), robot=False, mug=mug)
        else:
            sc = build_scene(num_envs, mode, fill=FILL, num_proxies=particles, capacity=particles, bowl_xy=(0.5, 0.0),
                             robot=False, mug=mug)
    except ValueError as e:
        raise SystemExit(str(e)) from None
    q0 = tilt_quat(0.0)
    sc.world.set_mug_pose(None, POUR_ORIGIN, q0, kinematic=True)
    sc.place_liquid(None, np.broadcast_to(POUR_ORIGIN, (num_envs, 3)), q0)
    return sc.world, sc.particles


def build_robot(mode: str, num_envs: int, particles: int, seed: int = 0,
                mass_matrix_substeps: int = CouplerConfig.mass_matrix_substeps, loops: str = CouplerConfig.loops):
    """The full scene: robot + mug (filled) + bowl, the robot under random joint targets (new every 0.5 s)."""
    from dexpour_ti.robot.stress import random_target_scene

    coupler = CouplerConfig(mass_matrix_substeps=mass_matrix_substeps, loops=loops)
    sc = random_target_scene(num_envs, mode, particles, seed=seed, coupler=coupler)
    return sc.world, sc.particles, sc.advance, sc


def main(argv: list[str] | None = None) -> None:
    parser = cli.parser(__doc__, liquid="fluid", seed=0, json=True)
    parser.add_argument("--num-envs", type=cli.positive_int, default=8)
    parser.add_argument("--particles", type=cli.positive_int, default=1500,
                        help="fluid: at least this many particles at 70 %% fill; proxy: the sphere count (1-32)")
    parser.add_argument("--seconds", type=cli.positive_float, default=3.0, help="simulated seconds")
    parser.add_argument("--scene", choices=("pour", "robot"), default="pour",
                        help="pour: the prescribed tilt; robot: the full scene under random joint targets (seed)")
    parser.add_argument("--mass-matrix-substeps", type=cli.positive_int, default=CouplerConfig.mass_matrix_substeps,
                        help="robot scene: substeps between evaluations of the robot's mass matrix and its factors")
    parser.add_argument("--loops", choices=LOOPS, default=CouplerConfig.loops,
                        help="robot scene: the stages' layout (CouplerConfig.loops; 'stages' profiles each stage apart)")
    parser.add_argument("--profile", action="store_true", help="Taichi's kernel profiler (slows the run a little)")
    args = cli.parse(parser, argv)
    backend.init_backend(args.backend, kernel_profiler=args.profile)
    import taichi as ti

    sc = None
    if args.scene == "robot":
        world, n, advance, sc = build_robot(args.liquid, args.num_envs, args.particles, args.seed,
                                            args.mass_matrix_substeps, args.loops)
    else:
        world, n = build(args.liquid, args.num_envs, args.particles)

        # profiled, the stages run as loops (World.step_loops, the same numbers), so that each is a kernel of
        # its own in the profile; the crew's one launch per step would show as one
        step = world.step_loops if args.profile else world.step

        def advance(k: int) -> None:
            world.set_mug_target(None, POUR_ORIGIN, tilt_quat((k + 1) * world.cfg.ctrl_dt))
            step()

    cfg = world.cfg
    steps = max(2, round(args.seconds / cfg.ctrl_dt))
    t0 = time.perf_counter()
    launches = count_launches(lambda: advance(0))
    ti.sync()
    compile_s = time.perf_counter() - t0
    if args.profile:
        ti.profiler.clear_kernel_profiler_info()
    clamps: dict[str, int] = {}
    depth_mug = np.full(args.num_envs, -np.inf)
    depth_floor = np.full(args.num_envs, -np.inf)
    factors, locks, samples = 0, 0, 0
    crew = getattr(world, "crew", None) if sc is None else None  # (the pour scene's step, on the CPU)
    spins, left, crew_samples = 0, 0, 0
    t0, cpu0 = time.perf_counter(), time.process_time()
    for k in range(1, steps):
        advance(k)
        if k % 10 == 0 or k == steps - 1:  # the checks' own time is not excluded
            step_clamps = world.clamp_counts() if sc is None else sc.robot.clamp_counts()
            for name, count in step_clamps.items():
                clamps[name] = clamps.get(name, 0) + int(count.sum())
            if crew is not None:
                spins, left = spins + int(crew.spins.to_numpy().sum()), left + crew.retired()
                crew_samples += 1
        if sc is not None and (k % 10 == 0 or k == steps - 1):
            from dexpour_ti.robot.stress import sphere_depths

            floor, mug = sphere_depths(sc.robot)
            depth_floor, depth_mug = np.maximum(depth_floor, floor.max(axis=1)), np.maximum(depth_mug, mug.max(axis=1))
            factors, samples = factors + int(sc.robot.factorisation_count().sum()), samples + 1
            locks += int(sc.robot.stop_lock_count().sum())
    ti.sync()
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    from dexpour_ti.physics.accounting import LiquidAccounting

    counts = LiquidAccounting(world).counts()
    total = counts["total"].astype(float)
    out = {
        "liquid": args.liquid,
        "scene": args.scene,
        "backend": args.backend,
        "num_envs": args.num_envs,
        "particles": n,
        "dt": cfg.dt,
        "substeps": cfg.substeps,
        "sim_seconds": steps * cfg.ctrl_dt,
        "wall_seconds": round(wall, 3),
        "env_steps_per_s": round(args.num_envs * (steps - 1) / wall, 1),
        "particle_substeps_per_s": round(args.num_envs * n * (steps - 1) * cfg.substeps / wall),
        "cores_busy": round(cpu / wall, 2),  # the process's CPU time over the timed loop's wall time
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
        "poured_fraction": round(float(np.mean(counts["in_bowl"] / total)), 4),
        "spilled_fraction": round(float(np.mean(counts["spilled"] / total)), 4),
        "compile_seconds": round(compile_s, 2),
        "taichi_frontend_cache": taichi_frontend.installed(),
        "blown_up_envs": int(world.blown_up_envs().sum()),
        **{f"{name}_sampled": count for name, count in clamps.items()},  # summed at every 10th step
    }
    if args.scene == "robot":
        out["dof"] = 23
        out["kernel_launches_per_step"] = launches
        out["mass_matrix_substeps"] = args.mass_matrix_substeps
        out["loops"] = "envs" if sc.robot.contacts.per_env else "stages"
        out["factorisations_per_env_step"] = round(factors / (samples * args.num_envs), 2)
        out["stop_locks_sampled"] = locks  # joints locked on meeting a stop within the iterations
        for name, d in (("mug", depth_mug), ("floor", depth_floor)):
            out[f"depth_{name}_mm_p99"] = round(float(np.percentile(d, 99)) * 1e3, 3)
            out[f"depth_{name}_mm_max"] = round(float(d.max()) * 1e3, 3)
    else:
        out["kernel_launches_per_step"] = launches
        if crew is not None:
            out["crew_workers"] = crew.workers
            out["crew_spins_per_step"] = round(spins / crew_samples)  # polls at barriers (busy, not working)
            out["crew_workers_left_sampled"] = left  # workers that left their step's crew (cores oversubscribed)
    if args.profile:
        out["profile"] = top_kernels(10)
        with contextlib.redirect_stdout(sys.stderr):
            ti.profiler.print_kernel_profiler_info()
    emit(out, args.json)


def count_launches(fn) -> int:
    """Taichi kernel launches made by fn() (each call of a @ti.kernel; its offloaded tasks not counted apart)."""
    from taichi.lang import kernel_impl

    count = 0
    original = kernel_impl.Kernel.__call__

    def counted(self, *a, **kw):
        nonlocal count
        count += 1
        return original(self, *a, **kw)

    kernel_impl.Kernel.__call__ = counted
    try:
        fn()
    finally:
        kernel_impl.Kernel.__call__ = original
    return count


def top_kernels(n: int) -> list[dict]:
    """The n kernels with the most total time in Taichi's kernel profiler, each kernel's offloaded
    tasks (Taichi's rows, `<kernel>_c<id>_<k>_kernel_<task>_<type>`) summed: share of the profiled
    time, launches (its busiest task's count), tasks, mean time per launch, and each task's share in the
    kernel's order (a fused kernel's stages: its top-level loops, 0 first)."""
    import re

    from taichi.profiler.kernel_profiler import get_default_kernel_profiler

    p = get_default_kernel_profiler()
    p._update_records()  # Taichi's own reader (what print_kernel_profiler_info uses)
    p._count_statistics()
    stats = p._statistical_results  # task name -> StatisticalResult (counter, total_time [ms])
    total = sum(r.total_time for r in stats.values()) or 1.0
    kernels: dict[str, dict] = {}
    for r in stats.values():
        name = re.sub(r"_c\d+_\d+_kernel_\d+_\w+$", "", r.name)
        task = re.search(r"_kernel_(\d+)_\w+$", r.name)
        k = kernels.setdefault(name, {"kernel": name, "ms": 0.0, "calls": 0, "tasks": 0, "task_ms": {}})
        k["ms"] += r.total_time
        k["calls"] = max(k["calls"], r.counter)
        k["tasks"] += 1
        k["task_ms"][int(task.group(1)) if task else k["tasks"] - 1] = r.total_time
    rows = sorted(kernels.values(), key=lambda k: -k["ms"])[:n]
    return [{"kernel": k["kernel"], "percent": round(100 * k["ms"] / total, 1), "calls": k["calls"],
             "tasks": k["tasks"], "mean_ms": round(k["ms"] / max(k["calls"], 1), 4),
             "task_percent": [round(100 * k["task_ms"][t] / total, 1) for t in sorted(k["task_ms"])]} for k in rows]

if __name__ == "__main__":
    main()
