"""Robustness of the full scene under uniformly random joint targets, or of the task under the scripted
expert's pour with heavy action noise (the soak: nothing a policy could do should blow an env up).

    python bench/robustness.py --num-envs 64 --steps 2000 --seed 5 [--liquid proxy] [--json OUT]
    python bench/robustness.py --drive expert --action-noise 0.5 --num-envs 64 --steps 3000

With `--drive expert` the task env (autoreset, 14 s episodes) steps the expert's joint-mode actions
plus Gaussian noise of std `--action-noise` (action units, clipped to [-1, 1]); blown_up_envs then
counts the steps that flagged an env (each is truncated and reset). Both report the mug's peak speed
[m/s] and spin [rad/s] over every env and step (peak_mug_speed, peak_mug_spin).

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


def _peaks(peak: tuple[float, float], v: np.ndarray, w: np.ndarray, ok: np.ndarray) -> tuple[float, float]:
    """(speed, spin) peaks updated with the envs `ok` (not flagged: a flagged env's velocities are frozen)."""
    if not ok.any():
        return peak
    return (max(peak[0], float(np.linalg.norm(v[ok], axis=1).max())),
            max(peak[1], float(np.linalg.norm(w[ok], axis=1).max())))


def main(argv: list[str] | None = None) -> None:
    parser = cli.parser(__doc__, liquid="proxy", seed=5, json=True)
    parser.add_argument("--num-envs", type=cli.positive_int, default=64)
    parser.add_argument("--steps", type=cli.positive_int, default=2000, help="control steps (1/60 s each)")
    parser.add_argument("--particles", type=cli.positive_int, default=32)
    parser.add_argument("--check-every", type=cli.positive_int, default=1)
    parser.add_argument("--drive", choices=("random", "expert"), default="random",
                        help="random joint targets (the full scene), or the scripted expert through the task env")
    parser.add_argument("--action-noise", type=cli.nonnegative_float, default=0.5,
                        help="--drive expert: std of the Gaussian noise on the expert's actions")
    args = cli.parse(parser, argv)
    backend.init_backend(args.backend)
    if args.drive == "expert":
        expert_soak(args)
        return
    from dexpour_ti.robot.stress import random_target_scene, sphere_depths

    sc = random_target_scene(args.num_envs, args.liquid, args.particles, seed=args.seed)
    clamps: dict[str, int] = {}
    worst_floor = worst_mug = -np.inf
    over = np.zeros(args.num_envs, bool)
    nan = False
    stop_locks = 0
    peak = (0.0, 0.0)  # the mug's speed [m/s], spin [rad/s]
    t0 = time.perf_counter()
    for k in tqdm(range(args.steps), desc="random targets", unit="step", mininterval=5.0):
        sc.advance(k)
        peak = _peaks(peak, *sc.world.mug_velocity(), ~sc.world.blown_up_envs().astype(bool))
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
        "peak_mug_speed": round(peak[0], 3), "peak_mug_spin": round(peak[1], 2),
        "stop_locks": stop_locks, **clamps,
    }, args.json)


def expert_soak(args) -> None:
    """The scripted expert's pour with Gaussian action noise through the task env, `args.steps` steps of
    `args.num_envs` envs (autoreset): flagged steps, NaN, the mug's peak speed and spin, every clamp."""
    from dexpour_ti.physics.config import Liquid
    from dexpour_ti.task.clamps import CLAMP_COUNTS
    from dexpour_ti.task.config import TaskConfig
    from dexpour_ti.task.env import DexPourVecEnv
    from dexpour_ti.task.expert import ScriptedExpert

    env = DexPourVecEnv(TaskConfig(num_envs=args.num_envs, liquid=Liquid[args.liquid.upper()], fill_range=(0.3, 0.7),
                                   num_spheres=min(args.particles, 32), curriculum=None, seed=args.seed))
    expert = ScriptedExpert(env)
    rng = np.random.default_rng(args.seed)
    env.reset(seed=args.seed)
    clamps = {k: 0 for k in CLAMP_COUNTS}
    blown = episodes = 0
    nan = False
    peak = (0.0, 0.0)  # the mug's speed [m/s], spin [rad/s]
    t0 = time.perf_counter()
    for _ in tqdm(range(args.steps), desc="expert + noise", unit="step", mininterval=5.0):
        a = np.clip(expert.act() + args.action_noise * rng.standard_normal((env.num_envs, env.action_dim)), -1, 1)
        obs, _, term, trunc, info = env.step(a)
        nan |= not np.isfinite(obs).all()
        blown += int(info["blown_up"].sum())
        episodes += int((term | trunc).sum())
        for k in CLAMP_COUNTS:
            clamps[k] += int(info[k].sum())
        st = env.last_state()
        peak = _peaks(peak, st.mug_vel, st.mug_omega, ~info["blown_up"])
    wall = time.perf_counter() - t0
    emit({"drive": "expert", "action_noise": args.action_noise, "num_envs": args.num_envs, "steps": args.steps,
          "seed": args.seed, "liquid": args.liquid, "episodes_ended": episodes, "nan": bool(nan),
          "blown_up_envs": blown, "wall_seconds": round(wall, 1),
          "env_steps_per_s": round(args.num_envs * args.steps / wall, 1), "peak_mug_speed": round(peak[0], 3),
          "peak_mug_spin": round(peak[1], 2), **clamps}, args.json)


if __name__ == "__main__":
    main()
