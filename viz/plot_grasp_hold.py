"""The scripted grasp's hold over the mug placements the grasp test uses: slip and rotation in the palm
through the 3 s hold, one line per placement, proxies and fluid side by side (PNG + JSON).

    python viz/plot_grasp_hold.py --out docs/img/grasp_hold.png

Every placement runs in one world per liquid (8 proxy envs, 4 fluid envs), as in
tests/robot/test_grasp.py; pass --fluid-placements 8 for all eight in fluid too.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from dexpour_ti import backend, cli  # noqa: E402
from dexpour_ti.provenance import provenance  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    parser = cli.parser(__doc__)
    parser.add_argument("--out", type=Path, default=Path("runs/grasp/grasp_hold.png"), help="PNG; the JSON goes beside it")
    parser.add_argument("--fluid-placements", type=int, default=4, choices=range(1, 9), metavar="{1..8}",
                        help="how many of the eight placements to run in fluid")
    args = cli.parse(parser, argv)
    backend.init_backend(args.backend)
    from dexpour_ti.physics.config import Liquid
    from dexpour_ti.robot.scripted_grasp import PLACEMENT_OFFSETS, hold_metrics, hold_series, run_grasp

    args.out.parent.mkdir(parents=True, exist_ok=True)
    runs = {"proxy": (Liquid.PROXY, list(PLACEMENT_OFFSETS)),
            "fluid": (Liquid.FLUID, list(PLACEMENT_OFFSETS[:args.fluid_placements]))}
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True, sharey="row")
    summary = {"provenance": provenance(args.backend), "placements_m": PLACEMENT_OFFSETS}
    for col, (name, (liquid, offsets)) in enumerate(runs.items()):
        print(f"[grasp] {name}: {len(offsets)} placements, 7.7 s simulated", flush=True)
        log = run_grasp(liquid, [True] * len(offsets), mug_offsets=offsets)
        summary[name] = []
        for e, (dx, dy) in enumerate(offsets):
            s = hold_series(log, e)
            label = f"({dx * 1e3:+.1f}, {dy * 1e3:+.1f}) mm"
            axes[0, col].plot(s["t"], s["slip_m"] * 1e3, label=label)
            axes[1, col].plot(s["t"], s["rotation_in_palm_deg"], label=label)
            summary[name].append({"offset_m": [dx, dy], **hold_metrics(log, e)})
        axes[0, col].set_title(f"{name}: {len(offsets)} placements")
        axes[1, col].set_xlabel("time [s] (hold from 4.7 s)")
    axes[0, 0].set_ylabel("slip of the mug in the palm [mm]")
    axes[1, 0].set_ylabel("rotation in the palm [deg]")
    axes[0, 0].legend(fontsize=7, title="mug moved by (x, y)", title_fontsize=7)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    args.out.with_suffix(".json").write_text(json.dumps(summary, indent=1))
    print(f"wrote {args.out} and {args.out.with_suffix('.json')}")


if __name__ == "__main__":
    main()
