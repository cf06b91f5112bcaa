"""Draw the paper's Fig. 5 from training logs: episode return and each reward stage vs PPO iterations,
the curriculum's stage boundaries as vertical lines, plus gate rates and success metrics (PNG and SVG).

    python viz/plot_training.py runs/ppo/RUN --out runs/ppo/RUN/reward.png
    python viz/plot_training.py runs/ppo/A runs/ppo/B --out runs/compare.png     # runs overlaid, legend

Reads `RUN/progress.csv` (one row per iteration, written by train/ppo.py; episode columns are empty
in iterations where no episode ended) and `RUN/config.json` ("preset", "curriculum"). A stage's
reward is the sum of its terms' `sum_<term>` columns (dexpour_ti.task.config.STAGE_TERMS): the
weighted reward an episode collected from that stage, on average over the episodes that ended in the
iteration. Curves are smoothed (a moving average over iterations that had episodes, weighted by their episode
counts), raw values faint.
"""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from dexpour_ti import cli  # noqa: E402
from dexpour_ti.task.config import GOAL_TERMS, MOTION_TERMS, STAGE_TERMS  # noqa: E402

STAGE_TITLES = {1: "stage 1: reach", 2: "stage 2: grasp", 3: "stage 3: lift and carry", 4: "stage 4: pour"}
GATES = (("gate_lambda", "λ reached"), ("gate_mu", "μ grasped"), ("gate_v", "ν lifted"), ("gate_rho", "ρ at bowl"))
SUCCESS = (("transfer_efficiency", "transfer efficiency"), ("success", "success"), ("grasp_success", "grasp success"),
           ("align_success", "align success"), ("spilled_fraction", "spilled"))


def read_run(run_dir: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    """progress.csv as float columns (empty cells -> NaN) and config.json (empty dict if missing)."""
    run = Path(run_dir)
    path = run / "progress.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{run} has no progress.csv (is it a train/ppo.py run folder?)")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{path} has no rows yet")

    def num(v: str | None) -> float:
        try:
            return float(v) if v not in (None, "", "None") else math.nan
        except ValueError:
            return math.nan

    cols = {k: np.array([num(r.get(k)) for r in rows]) for k in rows[0]}
    cfg_path = run / "config.json"
    config = json.loads(cfg_path.read_text()) if cfg_path.is_file() else {}
    return cols, config


def stage_reward(cols: dict[str, np.ndarray], stage: int) -> np.ndarray | None:
    """Sum of the stage's `sum_<term>` columns per row (NaN where no episode ended); None if none logged."""
    return _sum_terms(cols, STAGE_TERMS[stage])


def _sum_terms(cols: dict[str, np.ndarray], terms) -> np.ndarray | None:
    present = [cols[f"sum_{t}"] for t in terms if f"sum_{t}" in cols]
    return np.sum(present, axis=0) if present else None


def stage_boundaries(cols: dict[str, np.ndarray], config: dict) -> list[float]:
    """Iterations where the curriculum moved on: where the `stage` column changes, else the config's
    `until_iteration` values inside the logged range."""
    it = cols.get("iteration")
    st = cols.get("stage")
    if it is not None and st is not None and np.isfinite(st).any():
        ok = np.isfinite(st)
        i, s = it[ok], st[ok]
        return [float(i[k]) for k in np.flatnonzero(np.diff(s) != 0) + 1]
    cur = config.get("curriculum") or []
    hi = np.nanmax(it) if it is not None else math.inf
    return [float(c["until_iteration"]) for c in cur[:-1] if c.get("until_iteration", math.inf) <= hi]


def smooth(x: np.ndarray, y: np.ndarray, window: int, weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Moving average of the finite points of y over `window` of them (centred, shrinking at the ends),
    weighted by `weights` (the episodes each row averages: a row of one episode counts one, not 64)."""
    ok = np.isfinite(y) & np.isfinite(x)
    wt = np.ones_like(y) if weights is None else np.where(np.isfinite(weights), weights, 0.0)
    ok &= wt > 0
    x, y, wt = x[ok], y[ok], wt[ok]
    if len(y) == 0 or window <= 1:
        return x, y
    w = min(window, len(y))
    c = np.cumsum(np.concatenate([[0.0], wt * y]))
    n = np.cumsum(np.concatenate([[0.0], wt]))
    lo = np.clip(np.arange(len(y)) - w // 2, 0, len(y))
    hi = np.clip(np.arange(len(y)) + (w - w // 2), 0, len(y))
    return x, (c[hi] - c[lo]) / (n[hi] - n[lo])


def default_window(cols: dict[str, np.ndarray]) -> int:
    """The moving average's default width: a twenty-fifth of the iterations where episodes ended."""
    return max(1, int(np.isfinite(cols.get("episode_return", np.array([np.nan]))).sum()) // 25)


def run_label(run_dir: Path, config: dict) -> str:
    preset = config.get("preset")
    return f"{run_dir.name} ({preset})" if preset and preset not in run_dir.name else run_dir.name


def plot(runs: list[Path], out: Path, *, window: int | None = None, x_key: str = "iteration") -> list[Path]:
    """Draw the figure for the run folders `runs`, write `out` (PNG) and its SVG twin; returns both paths."""
    data = [(r, *read_run(r)) for r in runs]
    panels = ["episode_return", 1, 2, 3, 4, "motion", "gates", "success"]
    fig, axs = plt.subplots(2, 4, figsize=(18, 8.5))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (run, cols, config) in enumerate(data):
        colour = colours[k % len(colours)]
        x = cols.get(x_key, cols.get("iteration"))
        w = window if window is not None else default_window(cols)
        label = run_label(run, config)
        for ax, panel in zip(axs.flat, panels):
            if panel == "gates" or panel == "success":
                items = GATES if panel == "gates" else SUCCESS
                styles = ("-", "--", ":", "-.", (0, (5, 1, 1, 1)))
                for (key, name), ls in zip(items, styles):
                    if key in cols and np.isfinite(cols[key]).any():
                        xs, ys = smooth(x, cols[key], w, cols.get("episodes"))
                        ax.plot(xs, ys, color=colour, ls=ls, lw=1.5,
                                label=name if k == 0 else None)
                continue
            if panel == "episode_return":
                y = cols.get("episode_return")
            elif panel == "motion":
                y = _sum_terms(cols, MOTION_TERMS + GOAL_TERMS)
            else:
                y = stage_reward(cols, panel)
            if y is None or not np.isfinite(y).any():
                continue
            ok = np.isfinite(y)
            ax.plot(x[ok], y[ok], color=colour, alpha=0.2, lw=0.8)
            xs, ys = smooth(x, y, w, cols.get("episodes"))
            ax.plot(xs, ys, color=colour, lw=1.8, label=label)
        for b in stage_boundaries(cols, config):
            for ax in axs.flat:
                ax.axvline(b, color=colour, ls="--", lw=0.9, alpha=0.7)
    titles = {"episode_return": "episode return", "motion": "motion penalties (+ goal)",
              "gates": "gate rates (fraction of episodes)", "success": "success metrics"}
    for ax, panel in zip(axs.flat, panels):
        ax.set_title(STAGE_TITLES.get(panel, titles.get(panel, str(panel))) if isinstance(panel, int)
                     else titles[panel], fontsize=11)
        ax.set_xlabel("PPO iteration" if x_key == "iteration" else x_key)
        ax.grid(alpha=0.3)
        if panel in ("gates", "success"):
            ax.set_ylim(-0.03, 1.03)
            ax.legend(fontsize=8, loc="best")
        elif isinstance(panel, int):
            ax.set_ylabel("weighted reward per episode")
    axs.flat[0].set_ylabel("return")
    if len(data) > 1:
        axs.flat[0].legend(fontsize=8, loc="best")
    fig.suptitle("DexPour training (dashed verticals: curriculum stage boundaries)" if len(data) == 1 else
                 f"DexPour training, {len(data)} runs (dashed verticals: curriculum stage boundaries)", fontsize=13)
    return save_figure(fig, out)


def save_figure(fig, out: Path) -> list[Path]:
    """Write `fig` as PNG and SVG next to each other (out's suffix replaced) and close it."""
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    png, svg = out.with_suffix(".png"), out.with_suffix(".svg")
    fig.savefig(png, dpi=90)
    fig.savefig(svg)
    plt.close(fig)
    return [png, svg]


def main(argv: list[str] | None = None) -> int:
    p = cli.parser(__doc__, backend=False)
    p.add_argument("runs", nargs="+", type=Path, help="run folders holding progress.csv and config.json")
    p.add_argument("--out", type=Path, required=True, help="PNG path; the SVG goes next to it")
    p.add_argument("--smooth", type=cli.positive_int, default=None, help="moving-average window [logged episodes' iterations] "
                                                            "(default: 1/25 of them)")
    p.add_argument("--x", default="iteration", choices=("iteration", "timesteps"), help="x axis")
    args = cli.parse(p, argv)
    paths = plot(args.runs, args.out, window=args.smooth, x_key=args.x)
    print(f"wrote {paths[0]} and {paths[1]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
