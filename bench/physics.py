"""Benchmark of the physics core: the prescribed-tilt pour of a filled mug into the bowl, batched.

    python bench/physics.py --mode {proxy,fluid} --num-envs N --particles K --seconds S \
        [--scene {pour,robot}] --backend taichi-cpu --json OUT

Prints (and writes with --json) one JSON object: mode, num_envs, particles, dt, substeps, sim_seconds,
wall_seconds, env_steps_per_s, particle_substeps_per_s, peak_rss_mb, poured_fraction,
spilled_fraction, compile_seconds (the first step, reported apart from the timed loop); with
--scene robot (the robot + mug + contents + bowl under random joint targets) also dof.
In fluid mode K sets the particle spacing so that a 70 % fill holds >= K particles; in proxy mode
K is the number of proxy spheres (1-32) of the paper's APA, with the liquid's mass.
"""

from __future__ import annotations

import argparse
import math
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _emit import emit  # noqa: E402

from dexpour_ti import backend  # noqa: E402

FILL = 0.7
POUR_ORIGIN = np.array([0.36, 0.0, 0.52])  # mug frame origin during the pour [m]; bowl at (0.5, 0)


def _min_jerk(s: float) -> float:
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def tilt_quat(t: float, duration: float = 2.0, angle_deg: float = 135.0) -> np.ndarray:
    """The prescribed tilt about the world y axis at time t [s] (minimum jerk to angle_deg)."""
    from dexpour_ti.physics.scene import axis_angle_quat

    return axis_angle_quat((0, 1, 0), math.radians(angle_deg) * _min_jerk(min(t / duration, 1.0)))


def build(mode: str, num_envs: int, particles: int):
    """World and initial particle positions for the pour scene."""
    from dexpour_ti.physics import scene
    from dexpour_ti.physics.config import BowlGeometry, Liquid, MugGeometry, WorldConfig
    from dexpour_ti.physics.world import World

    mug = MugGeometry()
    if mode == "fluid":
        spacing = scene.spacing_for_count(mug, FILL, particles)
        pts = scene.fill_cup(mug, FILL, spacing)
        cfg = WorldConfig(num_envs=num_envs, max_particles=len(pts), liquid=Liquid.FLUID, particle_spacing=spacing,
                          mug=mug, bowl=BowlGeometry())
        mass = None
    elif mode == "proxy":
        if not 1 <= particles <= 32:
            raise SystemExit(f"proxy mode takes 1 to 32 spheres, got {particles}")
        radius = 0.01
        pts = scene.place_spheres(mug, particles, radius)
        cfg = WorldConfig(num_envs=num_envs, max_particles=particles, liquid=Liquid.PROXY, proxy_radius=radius,
                          mug=mug, bowl=BowlGeometry())
        mass = FILL * mug.capacity * 1000.0 / particles  # the liquid's mass shared by the spheres
    else:
        raise SystemExit(f"unknown mode {mode!r}; choose proxy or fluid")
    world = World(cfg)
    world.set_bowl_position(None, (0.5, 0.0))
    q0 = tilt_quat(0.0)
    world.set_mug_pose(None, POUR_ORIGIN, q0, kinematic=True)
    world.set_particles(None, np.broadcast_to(scene.mug_to_world(pts, POUR_ORIGIN, q0), (num_envs, *pts.shape)),
                        mass=mass)
    return world, len(pts)


def build_robot(mode: str, num_envs: int, particles: int):
    """The full scene: robot + mug (filled) + bowl, the robot under random joint targets (new every 0.5 s)."""
    from dexpour_ti.robot.stress import random_target_scene

    sc = random_target_scene(num_envs, mode, particles, seed=0)
    return sc.world, sc.particles, sc.advance


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mode", choices=("proxy", "fluid"), default="fluid")
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--particles", type=int, default=1500)
    parser.add_argument("--seconds", type=float, default=3.0, help="simulated seconds")
    parser.add_argument("--backend", default="taichi-cpu", choices=backend.BACKENDS)
    parser.add_argument("--scene", choices=("pour", "robot"), default="pour",
                        help="pour: the prescribed tilt; robot: the full scene under random joint targets")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    backend.init_backend(args.backend)
    import taichi as ti

    if args.scene == "robot":
        world, n, advance = build_robot(args.mode, args.num_envs, args.particles)
    else:
        world, n = build(args.mode, args.num_envs, args.particles)

        def advance(k: int) -> None:
            world.set_mug_target(None, POUR_ORIGIN, tilt_quat((k + 1) * world.cfg.ctrl_dt))
            world.step()

    cfg = world.cfg
    steps = max(2, round(args.seconds / cfg.ctrl_dt))
    t0 = time.perf_counter()
    advance(0)
    ti.sync()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for k in range(1, steps):
        advance(k)
    ti.sync()
    wall = time.perf_counter() - t0
    counts = world.liquid_counts()
    total = counts["total"].astype(float)
    out = {
        "mode": args.mode,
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
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
        "poured_fraction": round(float(np.mean(counts["in_bowl"] / total)), 4),
        "spilled_fraction": round(float(np.mean(counts["spilled"] / total)), 4),
        "compile_seconds": round(compile_s, 2),
        "blown_up_envs": int(world.blown_up_envs().sum()),
    }
    if args.scene == "robot":
        out["dof"] = 23
    emit(out, args.json)


if __name__ == "__main__":
    main()
