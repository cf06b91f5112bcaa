"""Draw an ablation sweep's training curves: per configuration, the rates of the four gates (lambda
reached, mu grasped, v lifted, rho at the bowl) and of fallen mugs over the PPO iterations, one line
style per seed (PNG and SVG). Where the table gives each configuration's end point, this shows how
(and whether) each got there.

    python viz/plot_ablation_curves.py runs/ablation_table2 --out runs/ablation_table2/curves.png

Reads SWEEP/CONFIG/seed_S/progress.csv (train/ablate.py's run folders, finished or not); the curves are
smoothed over about a twenty-fifth of a run's iterations (viz/plot_training.py's moving average,
weighted by the episodes each iteration ended).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from dexpour_ti import cli  # noqa: E402
from dexpour_ti.task.config import ABLATIONS  # noqa: E402
from viz.plot_training import GATES, default_window, read_run, save_figure, smooth, stage_boundaries  # noqa: E402

CURVES = (*GATES, ("fallen", "mug fallen"))
SEED_STYLES = (("-", "solid"), ("--", "dashed"), (":", "dotted"), ("-.", "dash-dot"))


def sweep_runs(sweep: Path) -> dict[str, list[Path]]:
    """The sweep's run folders with a progress.csv, by configuration (in ABLATIONS' order)."""
    found = {c: sorted(p.parent for p in (sweep / c).glob("seed_*/progress.csv")) for c in ABLATIONS}
    found = {c: runs for c, runs in found.items() if runs}
    if not found:
        raise FileNotFoundError(f"{sweep} holds no run folder CONFIG/seed_S/progress.csv")
    return found


def plot(sweep: Path, out: Path) -> list[Path]:
    """Draw the figure for sweep folder `sweep`, write `out` (PNG) and its SVG twin; returns both paths."""
    return plot_runs(sweep_runs(sweep), f"{sweep.name}: the gates' rates while training", out)


def plot_runs(runs: dict[str, list[Path]], title: str, out: Path) -> list[Path]:
    """One panel per name of `runs` (its run folders, one line style per seed), under `title`."""
    ncols = min(4, len(runs))
    nrows = math.ceil(len(runs) / ncols)
    fig, axs = plt.subplots(nrows, ncols, figsize=(4.4 * ncols, 3.4 * nrows), squeeze=False, sharey=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (name, folders) in zip(axs.flat, runs.items()):
        for k, run in enumerate(folders):
            cols, config = read_run(run)
            x = cols["iteration"]
            w = default_window(cols)
            ls = SEED_STYLES[k % len(SEED_STYLES)][0]
            for (key, label), colour in zip(CURVES, colours):
                if key in cols and np.isfinite(cols[key]).any():
                    xs, ys = smooth(x, cols[key], w, cols.get("episodes"))
                    ax.plot(xs, ys, color=colour, ls=ls, lw=1.4, label=label if k == 0 else None)
            for b in stage_boundaries(cols, config):
                ax.axvline(b, color="0.5", ls=ls, lw=0.8, alpha=0.6)
        seeds = ", ".join(f"{r.name.removeprefix('seed_')} {SEED_STYLES[k % len(SEED_STYLES)][1]}"
                          for k, r in enumerate(folders))
        ax.set_title(f"{name} (seeds: {seeds})", fontsize=10)
        ax.set_xlabel("PPO iteration")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
    for ax in axs.flat[len(runs):]:
        ax.axis("off")
    axs.flat[0].set_ylabel("fraction of episodes")
    axs.flat[0].legend(fontsize=8, loc="best")
    title += " (grey verticals: curriculum stages)"
    fig.suptitle(title if ncols > 1 else title.replace(" (", "\n("), fontsize=12 if ncols > 1 else 10)
    return save_figure(fig, out)


def main(argv: list[str] | None = None) -> int:
    p = cli.parser(__doc__, backend=False)
    p.add_argument("sweep", type=Path, help="a train/ablate.py output folder")
    p.add_argument("--out", type=Path, required=True, help="PNG path; the SVG goes next to it")
    args = cli.parse(p, argv)
    try:
        paths = plot(args.sweep, args.out)
    except FileNotFoundError as e:
        p.error(str(e))
    print(f"wrote {paths[0]} and {paths[1]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
