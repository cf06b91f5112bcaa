"""The paper's Table III, policy half: one configuration trained on proxy spheres beside the same trained
on PBF fluid, both evaluated in fluid, from two finished `train/ablate.py` sweeps.

    python train/table3.py --proxy runs/ablation_table2 --fluid runs/table3_fluid --out runs/table3

Each sweep folder holds OUT/CONFIG/seed_S/result.json per finished run (the proxy one is typically Table
II's sweep, whose `full_curriculum` runs are the proxy half). Writes OUT/table3.md and OUT/table3.csv: mean
± sample standard deviation over each side's seeds, with the paper's numbers beside them. Sample
efficiency is the paper's: the transfer efficiency in percent divided by the samples trained on.
OUT/curves.png draws both sides' gate rates while training (viz/plot_ablation_curves.py).
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from dexpour_ti import cli  # noqa: E402
from dexpour_ti.task.config import ABLATIONS  # noqa: E402
from train.ablate import mean_std, num, pct, with_cost  # noqa: E402

#: Table III of the paper (APA, fluid): 1024 envs, 32 particles, evaluated at 70 %.
PAPER_TABLE_III = {"transfer_efficiency": (0.92, 0.92), "mean_episode_steps": (56.1, 56.5),
                   "peak_rss_mb": (5429, 4763), "median_iteration_s": (9.6, 52.2),
                   "sample_efficiency": (4e-7, 4.0e-7)}
#: (row key, label, format): "pct" a fraction shown in percent, "num" a number, "sci" scientific.
ROWS = (("transfer_efficiency", "transfer efficiency", "pct"), ("grasp_success", "grasp success", "pct"),
        ("gate_mu", "mu (grasp gate)", "pct"), ("gate_v", "v (lift gate)", "pct"),
        ("gate_rho", "rho (bowl gate)", "pct"),
        ("max_cup_height", "highest lift [m]", "num"), ("mean_episode_steps", "steps per episode", "num"),
        ("peak_rss_mb", "peak memory [MB]", "num"),
        ("median_iteration_s", "training time per iteration [s], median", "num"),
        ("mean_iteration_s", "training time per iteration [s], mean (with pauses)", "num"),
        ("samples", "samples trained on", "sci"), ("sample_efficiency", "sample efficiency [% / sample]", "sci"),
        ("particles_per_env", "particles per env in training", "num"))


def runs_of(sweep: Path, config: str) -> list[dict]:
    """The finished runs of `config` in a sweep folder, each with its samples and sample efficiency."""
    out = []
    for result in sorted((sweep / config).glob("seed_*/result.json")):
        row = json.loads(result.read_text())
        if row.get("error"):
            continue
        with_cost(row, result.parent)  # the run folder's own figures (a result older than its median)
        cfg = json.loads((result.parent / "config.json").read_text())
        row["samples"] = row["iterations"] * cfg["steps_per_iteration"]
        row["sample_efficiency"] = 100.0 * row["transfer_efficiency"] / row["samples"]
        row["run"] = result.parent
        out.append(row)
    if not out:
        raise FileNotFoundError(f"no finished run of {config!r} in {sweep} (OUT/{config}/seed_S/result.json)")
    return out


def side(rows: list[dict]) -> dict:
    """Mean and standard deviation of every ROWS key over one side's runs."""
    agg = {"seeds": ",".join(str(r["seed"]) for r in rows)}
    for key, _, _ in ROWS:
        agg[key], agg[f"{key}_std"] = mean_std([r.get(key) for r in rows])
    return agg


def fmt(m: float | None, s: float | None, kind: str) -> str:
    """ROWS' formats: ablate's percent and number, or scientific for the tiny sample efficiencies."""
    if kind == "sci":
        return "n/a" if m is None else f"{m:.2g}" + (f" ± {s:.1g}" if s else "")
    return pct(m, s) if kind == "pct" else num(m, s)


def markdown(proxy: dict, fluid: dict, config: str) -> str:
    lines = [f"| {config} | trained on proxies (seeds {proxy['seeds']}) | paper, APA | trained on PBF fluid "
             f"(seeds {fluid['seeds']}) | paper, fluid |", "|---|---|---|---|---|"]
    for key, label, kind in ROWS:
        paper = PAPER_TABLE_III.get(key, (None, None))
        paper_fmt = ["" if v is None else fmt(v, None, kind) for v in paper]
        lines.append(f"| {label} | {fmt(proxy[key], proxy[f'{key}_std'], kind)} | {paper_fmt[0]} | "
                     f"{fmt(fluid[key], fluid[f'{key}_std'], kind)} | {paper_fmt[1]} |")
    lines += ["", "both evaluated in PBF fluid at 70 %; mean ± sample standard deviation over the seeds; peak "
              "memory is the training process's resident set (the paper does not say which memory it reports); the "
              "median time per iteration is a run's on a machine of its own, the mean also holds resumed runs' "
              "compiling and the shared machine's other work."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = cli.parser(__doc__, seed=None, backend=False)
    p.add_argument("--proxy", type=Path, required=True, help="the sweep trained on proxies")
    p.add_argument("--fluid", type=Path, required=True, help="the sweep trained on fluid")
    p.add_argument("--config", default="full_curriculum", choices=ABLATIONS, help="the configuration compared")
    p.add_argument("--out", type=Path, required=True, help="folder for table3.md and table3.csv")
    a = cli.parse(p, argv)
    try:
        proxy_rows, fluid_rows = runs_of(a.proxy, a.config), runs_of(a.fluid, a.config)
    except FileNotFoundError as e:
        p.error(str(e))
    proxy, fluid = side(proxy_rows), side(fluid_rows)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "table3.md").write_text(markdown(proxy, fluid, a.config))
    with open(a.out / "table3.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["metric", "proxy", "proxy_std", "paper_apa", "fluid", "fluid_std", "paper_fluid"])
        for key, _, _ in ROWS:
            paper = PAPER_TABLE_III.get(key, (None, None))
            w.writerow([key, proxy[key], proxy[f"{key}_std"], paper[0], fluid[key], fluid[f"{key}_std"], paper[1]])
    from viz.plot_ablation_curves import plot_runs

    sides = {"trained on proxies": [r["run"] for r in proxy_rows],
             "trained on PBF fluid": [r["run"] for r in fluid_rows]}
    plot_runs(sides, f"{a.config}: the gates' rates while training", a.out / "curves.png")
    print((a.out / "table3.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
