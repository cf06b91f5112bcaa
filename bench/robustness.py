"""Robustness of the full scene under uniformly random joint targets.

    python bench/robustness.py --num-envs 64 --steps 2000 --seed 5 [--liquid proxy] [--json OUT]

Every `--check-every` control steps: NaN in the joint state, envs flagged as blown up, and the
deepest robot sphere in the floor and in the mug's solid (exact distances, dexpour_ti.robot.stress).
Prints one JSON object: num_envs, steps, seed, liquid, particles, worst_floor_mm, worst_mug_mm,
envs_over_2mm (envs that had a sphere deeper than 2 mm in the floor or the mug at a check), nan,
blown_up_envs (flagged by the world's health check), left_world_envs (of those, the envs whose
mug or liquid left the world's extent with a finite state: knocked away, not blown up), wall_seconds,
env_steps_per_s, and every counted clamp (RobotInWorld.clamp_counts), summed over envs and steps:
joint_limit_clamps (joints a contact pushed onto a stop), depenetration_caps (contact-iterations
whose overlap was deeper than one iteration may resolve), friction_cone_clamps (robot-mug
contact-iterations that met the Coulomb cone), speed_capped_particles, pbf_capped_corrections and
neighbour_overflow (the world's); and stop_locks (times the iterations found a joint pushed onto a
stop and locked it: a cost, not a clamp). Nothing projects a sphere out of the mug or the floor:
the depths are what the contact impulses left.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _emit import emit  # noqa: E402

from dexpour_ti import backend, cli  # noqa: E402

LIMIT_M = 0.002


def main(argv: list[str] | None = None) -> None:
    parser = cli.parser(__doc__, liquid="proxy", seed=5, json=True)
    parser.add_argument("--num-envs", type=cli.positive_int, default=64)
    parser.add_argument("--steps", type=cli.positive_int, default=2000, help="control steps (1/60 s each)")
    parser.add_argument("--particles", type=cli.positive_int, default=32)
    parser.add_argument("--check-every", type=cli.positive_int, default=1)
    args = cli.parse(parser, argv)
    backend.init_backend(args.backend)
    from dexpour_ti.robot.stress import random_target_scene, sphere_depths

    sc = random_target_scene(args.num_envs, args.liquid, args.particles, seed=args.seed)
    clamps: dict[str, int] = {}
    worst_floor = worst_mug = -np.inf
    over = np.zeros(args.num_envs, bool)
    nan = False
    stop_locks = 0
    t0 = time.perf_counter()
    for k in tqdm(range(args.steps), desc="random targets", unit="step", mininterval=5.0):
        sc.advance(k)
        for name, count in sc.robot.clamp_counts().items():
            clamps[name] = clamps.get(name, 0) + int(count.sum())
        stop_locks += int(sc.robot.stop_lock_count().sum())
        if k % args.check_every == 0 or k == args.steps - 1:
            q, qd = sc.robot.state()
            nan |= not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd)))
            floor, mug = sphere_depths(sc.robot)
            worst_floor, worst_mug = max(worst_floor, float(floor.max())), max(worst_mug, float(mug.max()))
            over |= (floor.max(axis=1) > LIMIT_M) | (mug.max(axis=1) > LIMIT_M)
    wall = time.perf_counter() - t0
    # a flagged env whose state is finite and far out left the world (a mug knocked away rolls on),
    # as opposed to one that blew up
    pos, _ = sc.world.mug_pose()
    x = sc.world.particle_positions()
    edge = 0.9 * sc.world.cfg.world_half_extent
    far = (np.abs(pos[:, :2]).max(axis=1) > edge) | (np.abs(x[..., :2]).max(axis=(1, 2)) > edge)
    finite = np.isfinite(pos).all(axis=1) & np.isfinite(x).all(axis=(1, 2))
    left = sc.world.blown_up_envs().astype(bool) & far & finite
    emit({
        "num_envs": args.num_envs, "steps": args.steps, "seed": args.seed, "liquid": args.liquid,
        "particles": sc.particles, "worst_floor_mm": round(worst_floor * 1e3, 3),
        "worst_mug_mm": round(worst_mug * 1e3, 3), "envs_over_2mm": int(over.sum()), "nan": bool(nan),
        "blown_up_envs": int(sc.world.blown_up_envs().sum()), "left_world_envs": int(left.sum()), "wall_seconds": round(wall, 1),
        "env_steps_per_s": round(args.num_envs * args.steps / wall, 1),
        "stop_locks": stop_locks, **clamps,
    }, args.json)


if __name__ == "__main__":
    main()
