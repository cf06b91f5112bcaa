"""Run the scripted friction grasp of the filled mug and draw it: PNG snapshots and a JSON summary.

    python viz/grasp_demo.py --liquid proxy --out runs/grasp

The scripted grasp without the task: the robot's dynamics coupled to the particle world, the mug
lifted by contact friction only.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from dexpour_ti import backend, cli  # noqa: E402


def draw_scene(ax, model, centres, mug_pos, mug_quat, particles, mug_geometry) -> None:
    """Hand spheres (orange), arm spheres (grey), mug rings (blue), liquid particles (cyan)."""
    from dexpour_ti.physics.scene import quat_to_matrix

    hand = model.sphere_link >= model.link_index("palm_link")
    for sel, colour, alpha in ((hand, "tab:orange", 0.6), (~hand, "0.5", 0.25)):
        ax.scatter(*centres[sel].T, s=model.sphere_radius[sel] * 3000, c=colour, alpha=alpha)
    rot = quat_to_matrix(mug_quat)
    th = np.linspace(0, 2 * np.pi, 32)
    r = mug_geometry.outer_radius
    for z in (0.0, mug_geometry.height / 2, mug_geometry.height):
        ring = np.array([mug_pos + rot @ [r * np.cos(a), r * np.sin(a), z] for a in th])
        ax.plot(*ring.T, c="tab:blue")
    ax.scatter(*particles.T, s=6, c="tab:cyan")
    ax.set_xlim(0.3, 0.7)
    ax.set_ylim(-0.2, 0.2)
    ax.set_zlim(0.0, 0.5)
    ax.set_box_aspect((1, 1, 1.25))
    ax.view_init(20, -125)


def main(argv: list[str] | None = None) -> None:
    parser = cli.parser(__doc__, liquid="proxy")
    parser.add_argument("--out", type=Path, default=Path("runs/grasp"))
    args = cli.parse(parser, argv)
    backend.init_backend(args.backend)
    from tqdm import tqdm

    from dexpour_ti.physics.config import Liquid
    from dexpour_ti.robot.scripted_grasp import hold_metrics, run_grasp

    args.out.mkdir(parents=True, exist_ok=True)
    snap_times = (1.0, 2.0, 3.2, 4.7, 7.7)
    snaps = {}
    bar = tqdm(total=462, desc=f"scripted grasp ({args.liquid})", unit="step")

    def grab(k, world, robot):
        bar.update(1)
        t = round((k + 1) / 60.0, 3)
        if any(abs(t - s) < 1e-6 for s in snap_times):
            pos, quat = world.mug_pose()
            n = world.num_active_particles()[0]
            snaps[t] = (robot.kin.sphere_positions()[0].copy(), pos[0].copy(), quat[0].copy(),
                        world.particle_positions()[0, :n].copy())

    t0 = time.perf_counter()
    log = run_grasp(Liquid.PROXY if args.liquid == "proxy" else Liquid.FLUID, [True], callback=grab)
    bar.close()
    wall = time.perf_counter() - t0
    metrics = hold_metrics(log, 0)
    metrics.update(liquid=args.liquid, wall_seconds=round(wall, 1), sim_seconds=log.times[-1])
    fig = plt.figure(figsize=(4 * len(snaps), 4.5))
    model, mug = log.robot.model, log.world.cfg.mug
    for i, (t, (c, p, q, x)) in enumerate(sorted(snaps.items())):
        ax = fig.add_subplot(1, len(snaps), i + 1, projection="3d")
        draw_scene(ax, model, c, p, q, x, mug)
        ax.set_title(f"t = {t:.1f} s")
    fig.suptitle(f"scripted friction grasp, {args.liquid}: lift {metrics['lift_m']:.2f} m, "
                 f"slip {metrics['slip_m'] * 1e3:.1f} mm in the 3 s hold")
    fig.tight_layout()
    fig.savefig(args.out / f"grasp_{args.liquid}.png", dpi=70)
    (args.out / f"grasp_{args.liquid}.json").write_text(json.dumps(metrics, indent=1) + "\n")
    print(json.dumps(metrics))
    print(f"wrote {args.out / f'grasp_{args.liquid}.png'} and .json")


if __name__ == "__main__":
    main()
