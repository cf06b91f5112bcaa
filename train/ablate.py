"""The paper's ablation study (Table II): train each reward preset with the same budget, evaluate each
policy in PBF fluid, write the table as markdown and CSV and draw it.

    python train/ablate.py --preset quick --eval-episodes 10 --out runs/ablation
    python train/ablate.py --preset cpu --configs full_curriculum,full --out runs/ablation_cpu

Each configuration trains in its own process (python train/ppo.py --ablation NAME), so one failing
does not stop the others; its run folder is OUT/NAME.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from dexpour_ti import cli  # noqa: E402
from dexpour_ti.task.config import ABLATIONS  # noqa: E402

#: The paper's Table II numbering (Section V-B), for the markdown table.
PAPER_NUMBER = {"full_curriculum": 1, "full": 2, "stages_123": 3, "stages_124": 4, "stages_134": 5,
                "stages_234": 6, "goal_only": 7}
COLUMNS = ("config", "paper_config", "transfer_efficiency", "spilled_fraction", "align_success", "grasp_success",
           "rmse_cup_acc", "train_wall_s", "iterations")


def markdown(rows: list[dict], title: str) -> str:
    def f(v, pct=False):
        if v is None or v == "":
            return "n/a"
        return f"{100 * float(v):.1f} %" if pct else f"{float(v):.2f}"

    lines = [f"### {title}", "", "| # | configuration | transfer efficiency | align success | grasp success | "
             "RMSE cup acc [m/s^2] | training wall [s] |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['paper_config']} | {r['config']} | {f(r['transfer_efficiency'], True)} | "
                     f"{f(r['align_success'], True)} | {f(r['grasp_success'], True)} | {f(r['rmse_cup_acc'])} | "
                     f"{f(r['train_wall_s'])} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = cli.parser(__doc__, seed=0)
    p.add_argument("--preset", default="quick", help="training preset for every configuration (equal budgets)")
    p.add_argument("--iterations", type=cli.positive_int, default=None)
    p.add_argument("--num-envs", type=cli.positive_int, default=None)
    p.add_argument("--configs", default=",".join(ABLATIONS), help="comma-separated subset of the seven")
    p.add_argument("--eval-episodes", type=cli.positive_int, default=10)
    p.add_argument("--eval-num-envs", type=cli.positive_int, default=10)
    p.add_argument("--fill", type=cli.fill_fraction, default=0.7)
    p.add_argument("--eval-liquid", default="fluid", choices=cli.LIQUIDS, help="the liquid the policies are evaluated in")
    p.add_argument("--episode-seconds", type=cli.positive_float, default=None, help="(tests) shorter episodes")
    p.add_argument("--out", default=str(ROOT / "runs" / "ablation"))
    args = cli.parse(p, argv)
    configs = [c.strip() for c in args.configs.split(",") if c.strip()]
    unknown = [c for c in configs if c not in ABLATIONS]
    if unknown:
        p.error(f"unknown ablation(s) {unknown}; choose from {sorted(ABLATIONS)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for i, name in enumerate(configs):
        run = out / name
        cmd = [sys.executable, str(ROOT / "train" / "ppo.py"), "--preset", args.preset, "--ablation", name,
               "--run-dir", str(run), "--seed", str(args.seed), "--fill", str(args.fill), "--backend", args.backend,
               "--no-plot"]
        cmd += ["--iterations", str(args.iterations)] if args.iterations else []
        cmd += ["--num-envs", str(args.num_envs)] if args.num_envs else []
        cmd += ["--episode-seconds", str(args.episode_seconds)] if args.episode_seconds else []
        print(f"[ablate] {i + 1}/{len(configs)} {name}: training ({args.preset})", file=sys.stderr, flush=True)
        t0 = time.time()
        rc = subprocess.call(cmd)
        wall = time.time() - t0
        row = {"config": name, "paper_config": PAPER_NUMBER[name], "train_wall_s": round(wall, 1)}
        if rc != 0:
            print(f"[ablate] {name}: training failed (exit {rc}); its row is empty", file=sys.stderr)
            rows.append(row)
            continue
        print(f"[ablate] {name}: evaluating in {args.eval_liquid}, {args.eval_episodes} episodes", file=sys.stderr,
              flush=True)
        ev_json = run / f"eval_{args.eval_liquid}.json"
        ev = [sys.executable, str(ROOT / "train" / "eval.py"), "--checkpoint", str(run / "policy.pt"),
              "--liquid", args.eval_liquid, "--fill", str(args.fill), "--episodes", str(args.eval_episodes),
              "--num-envs", str(args.eval_num_envs), "--seed", "1000", "--backend", args.backend, "--json", str(ev_json)]
        ev += ["--episode-seconds", str(args.episode_seconds)] if args.episode_seconds else []
        if subprocess.call(ev) != 0:
            print(f"[ablate] {name}: evaluation failed", file=sys.stderr)
            rows.append(row)
            continue
        res = json.loads(ev_json.read_text())
        cfg = json.loads((run / "config.json").read_text())
        with open(run / "progress.csv") as f:
            row["iterations"] = sum(1 for _ in csv.DictReader(f))
        row.update({k: res.get(k) for k in COLUMNS if k in res})
        row["train_preset"] = cfg["preset"]
        rows.append(row)
    with open(out / "table.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    title = (f"Ablations: preset {args.preset}, evaluated in {args.eval_liquid} at {args.fill:.0%} fill over "
             f"{args.eval_episodes} episodes")
    (out / "table.md").write_text(markdown(rows, title))
    print(markdown(rows, title))
    try:
        from viz import plot_ablation

        plot_ablation.main([str(out / "table.csv"), "--out", str(out / "table.png")])
    except Exception as e:  # noqa: BLE001 - the table matters more than its picture
        print(f"[ablate] no chart: {e}", file=sys.stderr)
    print(f"[ablate] wrote {out / 'table.csv'} and {out / 'table.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
