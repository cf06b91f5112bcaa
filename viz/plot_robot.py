"""Draw the robot's collision spheres at a pose (default: home) with the mug, to a PNG.

    python viz/plot_robot.py --out runs/robot/home_pose.png

A quick matplotlib look at what the simulator sees (the GGUI renderer is viz/render.py's job).
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from dexpour_ti import backend, cli  # noqa: E402


def draw(ax, centres: np.ndarray, radii: np.ndarray, hand: np.ndarray, mug_xy: tuple[float, float]) -> None:
    """Spheres (arm grey, hand orange) and the mug cylinder on a 3D axis."""
    from dexpour_ti.robot import constants

    u, v = np.linspace(0, 2 * np.pi, 12), np.linspace(0, np.pi, 8)
    for c, r, h in zip(centres, radii, hand):
        x = c[0] + r * np.outer(np.cos(u), np.sin(v))
        y = c[1] + r * np.outer(np.sin(u), np.sin(v))
        z = c[2] + r * np.outer(np.ones_like(u), np.cos(v))
        ax.plot_surface(x, y, z, color="tab:orange" if h else "0.55", alpha=0.7, linewidth=0)
    th, zz = np.meshgrid(np.linspace(0, 2 * np.pi, 30), np.linspace(0, constants.MUG_HEIGHT, 5))
    rad = constants.MUG_OUTER_DIAMETER / 2
    ax.plot_surface(mug_xy[0] + rad * np.cos(th), mug_xy[1] + rad * np.sin(th), zz, color="tab:blue", alpha=0.4)
    ax.set_xlim(-0.2, 0.8)
    ax.set_ylim(-0.5, 0.5)
    ax.set_zlim(0.0, 1.0)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")


def main(argv: list[str] | None = None) -> None:
    parser = cli.parser(__doc__)
    parser.add_argument("--out", type=Path, default=Path("runs/robot/home_pose.png"))
    args = cli.parse(parser, argv)
    backend.init_backend(args.backend)
    from dexpour_ti.robot import constants
    from dexpour_ti.robot.kinematics import BatchedKinematics
    from dexpour_ti.robot.model import load_model

    model = load_model()
    kin = BatchedKinematics(model, 1)
    kin.forward(constants.HOME_QPOS[None])
    hand = model.sphere_link >= model.link_index("palm_link")
    fig = plt.figure(figsize=(13, 6.5))
    for i, (elev, azim, title) in enumerate([(0, -90, "side (from -y)"), (25, -60, "perspective")]):
        ax = fig.add_subplot(1, 2, i + 1, projection="3d")
        draw(ax, kin.sphere_positions()[0], model.sphere_radius, hand, constants.MUG_NOMINAL_POSITION[:2])
        ax.view_init(elev, azim)
        ax.set_title(f"home pose, {model.num_spheres} collision spheres: {title}")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=80)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
