"""Run the scripted expert on the DexPour task for one episode and draw it: side views (in the vertical
plane through the mug and the bowl) at several times, the liquid's fate over time, a JSON summary.

    python viz/pour_demo.py --liquid fluid --fill 0.7 --out runs/pour

Reads simulation state only; the robot is drawn as its collision spheres.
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
from dexpour_ti.task.infos import episode_of  # noqa: E402

SNAPSHOTS = (2.0, 4.5, 7.0, 8.5, 9.6, 10.6)


def side_view(ax, u, s, title, mug_pos, mug_axis, spheres, radii, hand, particles, bowl_u, mug, bowl) -> None:
    """Everything projected onto (u, z), u the horizontal distance along the mug -> bowl direction."""
    ax.scatter(u(spheres[~hand]), spheres[~hand, 2], s=radii[~hand] * 2500, c="0.6", alpha=0.25, lw=0)
    ax.scatter(u(spheres[hand]), spheres[hand, 2], s=radii[hand] * 2500, c="tab:orange", alpha=0.5, lw=0)
    ax.scatter(u(particles), particles[:, 2], s=3, c="tab:blue", lw=0)
    a = np.array([s(mug_axis), mug_axis[2]])
    a = a / max(np.linalg.norm(a), 1e-9)
    n = np.array([a[1], -a[0]])
    b = np.array([u(mug_pos[None])[0], mug_pos[2]])
    r, h = mug.outer_radius, mug.height
    outline = np.array([b + n * r, b + n * r + a * h, b - n * r + a * h, b - n * r, b + n * r])
    ax.plot(outline[:, 0], outline[:, 1], "k-", lw=1.5)
    ro, top, bot = bowl.inner_radius + bowl.wall_thickness, bowl.rim_height, bowl.rim_height - bowl.height
    ax.plot([bowl_u - ro, bowl_u - ro, bowl_u + ro, bowl_u + ro], [top, bot, bot, top], "g-", lw=2)
    ax.plot([bowl_u - bowl.stand_radius] * 2, [0, bot], "g-", lw=1)
    ax.plot([bowl_u + bowl.stand_radius] * 2, [0, bot], "g-", lw=1)
    ax.axhline(0.0, c="0.3", lw=1)
    ax.set_xlim(-0.35, 0.65)
    ax.set_ylim(-0.02, 0.95)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("towards the bowl [m]")


def main(argv=None) -> int:
    p = cli.parser(__doc__, liquid="fluid", seed=3)
    p.add_argument("--fill", type=cli.fill_fraction, default=0.7)
    p.add_argument("--out", default="runs/pour")
    args = cli.parse(p, argv)
    backend.init_backend(args.backend, quiet=True)
    from dexpour_ti.physics.config import Liquid
    from dexpour_ti.task.config import TaskConfig
    from dexpour_ti.task.env import DexPourVecEnv
    from dexpour_ti.task.expert import ScriptedExpert

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = DexPourVecEnv(TaskConfig(num_envs=1, liquid=Liquid[args.liquid.upper()], fill=args.fill, curriculum=None,
                                   seed=args.seed), autoreset=False)
    expert = ScriptedExpert(env)
    env.reset(seed=args.seed)
    m0 = env.last_state().mug_pos[0, :2].copy()
    d = env.bowl_xy[0] - m0
    d = d / np.linalg.norm(d)

    def u(p):
        return (p[..., 0] - m0[0]) * d[0] + (p[..., 1] - m0[1]) * d[1]

    def s(v):
        return v[0] * d[0] + v[1] * d[1]

    hand = env.model.sphere_link >= env.model.link_index("palm_link")
    snaps, fate, t0 = [], [], time.time()
    final = None
    for k in range(env.max_steps):
        _, _, term, trunc, info = env.step(expert.act())
        t = (k + 1) * env.ctrl_dt
        fate.append((t, info["in_mug_fraction"][0], info["transfer_efficiency"][0], info["spilled_fraction"][0]))
        if len(snaps) < len(SNAPSHOTS) and t >= SNAPSHOTS[len(snaps)] - 1e-9:
            st = env.last_state()
            n = env.world.num_active_particles()[0]
            snaps.append((t, st.mug_pos[0].copy(), st.mug_axis[0].copy(), env.robot.kin.sphere_positions()[0].copy(),
                          env.world.particle_positions()[0, :n].copy(), info["transfer_efficiency"][0]))
        if term[0] or trunc[0]:
            final = episode_of(info["final_info"], 0)
            break
        if k % 60 == 59:
            print(f"[pour] t = {t:.0f} s, in the bowl {info['transfer_efficiency'][0]:.2f}", file=sys.stderr, flush=True)
    wall = time.time() - t0
    fig, axs = plt.subplots(2, 4, figsize=(17, 8.5))
    for ax, (t, mp, ma, sp, x, tb) in zip(axs.flat, snaps):
        side_view(ax, u, s, f"t = {t:.1f} s, in the bowl {tb:.0%}", mp, ma, sp, env.model.sphere_radius, hand, x,
                  u(env.bowl_xy[0][None])[0], env.mug, env.bowl)
    for ax in axs.flat[len(snaps):-1]:
        ax.axis("off")
    f = np.array(fate)
    ax = axs.flat[-1]
    ax.plot(f[:, 0], f[:, 1], label="in the mug")
    ax.plot(f[:, 0], f[:, 2], label="in the bowl")
    ax.plot(f[:, 0], f[:, 3], label="elsewhere (in flight or spilled)")
    ax.set_xlabel("t [s]")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=8)
    ax.set_title("the liquid", fontsize=10)
    fig.suptitle(f"scripted expert, {args.liquid} at {args.fill:.0%} fill: {final['transfer_efficiency']:.0%} "
                 f"in the bowl, grasped by friction only", fontsize=12)
    fig.tight_layout()
    png = out / f"pour_{args.liquid}.png"
    fig.savefig(png, dpi=70)
    summary = {"liquid": args.liquid, "fill": args.fill, "seed": args.seed, "wall_s": wall, **final}
    (out / f"pour_{args.liquid}.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary))
    print(f"wrote {png}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
