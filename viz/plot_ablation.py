"""Draw the ablation table (the paper's Table II) as a bar chart: one group per configuration (PNG and SVG).

    python viz/plot_ablation.py runs/ablation.csv --out runs/ablation.png

TABLE.csv has one row per configuration and the columns config, transfer_efficiency, align_success,
grasp_success (fractions in [0, 1]) and rmse_cup_acc [m/s^2]; empty cells are drawn as missing. Columns
NAME_std (the spread over seeds, train/ablate.py) are drawn as error bars.
The three rates share the left panel, the cup's RMSE acceleration (other units) is on the right.
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from dexpour_ti import cli  # noqa: E402
from viz.plot_training import save_figure  # noqa: E402

RATES = (("transfer_efficiency", "transfer efficiency"), ("align_success", "align success"),
         ("grasp_success", "grasp success"))
COLUMNS = ("config",) + tuple(k for k, _ in RATES) + ("rmse_cup_acc",)


def read_table(path: str | Path) -> tuple[list[str], dict[str, np.ndarray]]:
    """Configuration names and the metric columns (NaN for empty cells) of an ablation CSV."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{path} has no rows")
    missing = [c for c in COLUMNS if c not in rows[0]]
    if missing:
        raise ValueError(f"{path} lacks the columns {missing}; it needs {', '.join(COLUMNS)}")

    def num(v: str | None) -> float:
        try:
            return float(v) if v not in (None, "") else math.nan
        except ValueError:
            return math.nan

    cols = {c: np.array([num(r[c]) for r in rows]) for c in COLUMNS[1:]}
    for c in COLUMNS[1:]:  # the spread over seeds and the paper's values, when the table has them (train/ablate.py)
        for extra in (f"{c}_std", f"paper_{c}"):
            if extra in rows[0]:
                cols[extra] = np.array([num(r[extra]) for r in rows])
    return [r["config"] for r in rows], cols


def plot(table: str | Path, out: Path) -> list[Path]:
    """Draw the chart of `table`, write `out` (PNG) and its SVG twin; returns both paths."""
    names, cols = read_table(table)
    n = len(names)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(max(9.0, 1.3 * n + 5.0), 4.8),
                                  gridspec_kw={"width_ratios": [3, 1.4]})
    x = np.arange(n)
    width = 0.8 / len(RATES)
    for k, (key, label) in enumerate(RATES):
        y = cols[key] * 100.0
        err = cols.get(f"{key}_std")
        if err is not None:  # the spread, drawn within 0-100 %
            e, yy = np.nan_to_num(err * 100.0), np.nan_to_num(y)
            err = np.stack([np.minimum(e, yy), np.minimum(e, 100.0 - yy)])
        xk = x + (k - (len(RATES) - 1) / 2) * width
        bars = ax.bar(xk, np.nan_to_num(y), width, label=label, yerr=err, capsize=2)
        paper = cols.get(f"paper_{key}")
        if paper is not None:
            ax.hlines(paper * 100.0, xk - width / 2, xk + width / 2, colors="k", linewidths=2,
                      label="the paper" if k == 0 else None)
        for b, v in zip(bars, y):
            ax.text(b.get_x() + b.get_width() / 2, (v if np.isfinite(v) else 0.0) + 1,
                    f"{v:.0f}" if np.isfinite(v) else "n/a", ha="center", va="bottom", fontsize=7)
    ax.set_xticks(x, names, rotation=25, ha="right")
    ax.set_ylim(0, 112)
    ax.set_ylabel("%")
    ax.set_title("success rates")
    ax.legend(fontsize=8, loc="upper right", ncol=4)
    ax.grid(axis="y", alpha=0.3)
    r = cols["rmse_cup_acc"]
    bars = ax2.bar(x, np.nan_to_num(r), 0.6, color="0.45")
    for b, v in zip(bars, r):
        ax2.text(b.get_x() + b.get_width() / 2, v if np.isfinite(v) else 0.0, f"{v:.2f}" if np.isfinite(v) else "n/a",
                 ha="center", va="bottom", fontsize=7)
    ax2.set_xticks(x, names, rotation=25, ha="right")
    ax2.set_ylabel("m/s²")
    paper = cols.get("paper_rmse_cup_acc")
    if paper is not None:
        ax2.hlines(paper, x - 0.3, x + 0.3, colors="k", linewidths=2)
    ax2.set_title("RMSE cup acc. (lower: smoother)", fontsize=9)
    ax2.grid(axis="y", alpha=0.3)
    fig.suptitle(f"DexPour ablations ({Path(table).name})")
    return save_figure(fig, out)


def main(argv: list[str] | None = None) -> int:
    p = cli.parser(__doc__, backend=False)
    p.add_argument("table", type=Path, help="ablation CSV: config, transfer_efficiency, align_success, "
                                            "grasp_success, rmse_cup_acc")
    p.add_argument("--out", type=Path, required=True, help="PNG path; the SVG goes next to it")
    args = cli.parse(p, argv)
    paths = plot(args.table, args.out)
    print(f"wrote {paths[0]} and {paths[1]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
