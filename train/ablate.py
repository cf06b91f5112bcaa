"""The paper's ablation study (Table II) as a sweep on Ray: every (reward configuration, seed) trains with
the same budget and is evaluated in PBF fluid; the table (markdown, CSV, chart) gives mean and spread over
seeds with the paper's numbers beside ours.

    python train/ablate.py --preset quick --seeds 0,1 --eval-episodes 20 --out runs/ablation
    python train/ablate.py --preset cpu --configs full_curriculum,full --seeds 0,1,2 --out runs/ablation_cpu
    python train/ablate.py --address auto ...        # join a running Ray cluster (see docs/training.md)
    # Table III, the policy half: the same method trained on proxies and on the coarsest PBF fluid
    python train/ablate.py --preset cpu --method synergy --configs full_curriculum --train-liquid fluid \
        --fluid-particles 32 --out runs/table3_fluid

Each (configuration, seed) is one Ray task holding `--cpus-per-run` CPUs (and `--gpus-per-run` GPUs); it
runs `train/ppo.py` and then `train/eval.py` on the run's `policy_best.pt` in their own processes, so one
failing does not stop the others. Its folder is OUT/CONFIG/seed_S; a run that finished leaves
OUT/CONFIG/seed_S/result.json. Started again on the same OUT, the sweep keeps every finished run,
continues an interrupted training from its latest checkpoint (`train/ppo.py --resume`) and evaluates a
trained one that was not evaluated. Without `--address` a Ray of its own starts on this machine (even where one runs).
"""

from __future__ import annotations

import csv
import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from dexpour_ti import cli  # noqa: E402
from dexpour_ti.task.config import ABLATIONS  # noqa: E402

#: The paper's Table II numbering (Section V-B) and its results (200 trials, fluid, 70 %): transfer
#: efficiency, align and grasp success, RMSE_cup,a (None: "Failed").
PAPER_NUMBER = {"full_curriculum": 1, "full": 2, "stages_123": 3, "stages_124": 4, "stages_134": 5,
                "stages_234": 6, "goal_only": 7}
PAPER_TABLE_II = {"full_curriculum": (0.92, 1.00, 1.00, 24.1), "full": (0.0, 0.0, 0.0, None),
                  "stages_123": (0.91, 1.00, 1.00, 29.1), "stages_124": (0.0, 0.96, 0.0, None),
                  "stages_134": (0.0, 0.0, 0.0, None), "stages_234": (0.0, 0.0, 0.0, None),
                  "goal_only": (0.0, 0.0, 0.0, None)}
#: The training method every configuration of a sweep shares, as `train/ppo.py` flags: `paper`, the
#: paper's (23 joint actions, the grasp terms gated by mu, stages by iteration); `synergy`, the pure PPO
#: that learns to grasp and lift on 2 cores (palm deltas + one grip value, the grasp terms gated by
#: lambda, stages by the gates' rates; README, "Pure PPO"). The reward configuration is the ablation's.
METHODS: dict[str, tuple[str, ...]] = {
    "paper": (),
    "synergy": ("--action-mode", "synergy", "--grasp-shaping", "lambda", "--curriculum-by", "competence",
                "--grip-log-std-init", "-1.0"),
}
METRICS = ("transfer_efficiency", "spilled_fraction", "align_success", "grasp_success", "rmse_cup_acc", "gate_mu",
           "gate_v", "gate_rho", "max_cup_height")
"""From train/eval.py; the gates' rates and the highest lift tell configurations apart before any pours."""
COST = ("mean_episode_steps", "mean_iteration_s", "median_iteration_s", "peak_rss_mb", "particles_per_env")
"""The episode length in the evaluation and what training cost (train/ppo.py's summary.json): Table III.
The median time per iteration is what a run on a machine of its own would take: the mean also holds a
resumed run's compiling again and whatever else the shared machine did meanwhile."""
COLUMNS = ("config", "paper_config", "seeds", *METRICS, *(f"{m}_std" for m in METRICS), "train_wall_s",
           "iterations", *COST, "paper_transfer_efficiency", "paper_align_success", "paper_grasp_success",
           "paper_rmse_cup_acc")
RUN_COLUMNS = ("config", "seed", *METRICS, "train_wall_s", "iterations", *COST, "policy", "error")


# ---------------------------------------------------------------- one run (a Ray task)
def run_one(spec: dict) -> dict:
    """Train (or resume) and evaluate one (configuration, seed) as `spec` says; its row. The row is also
    written to RUN/result.json, which marks the run finished."""
    run = Path(spec["run_dir"])
    result = run / "result.json"
    if result.is_file():
        row = json.loads(result.read_text())
        if row.get("mean_iteration_s") is None and (run / "progress.csv").is_file():  # (a run older than summary.json)
            row.update({k: v for k, v in run_cost(run).items() if row.get(k) is None})
        return row
    row = {"config": spec["config"], "seed": spec["seed"]}
    py, log = spec["python"], run.parent / f"seed_{spec['seed']}.log"
    run.parent.mkdir(parents=True, exist_ok=True)
    # Taichi's thread pool sized to the task's CPUs, as Ray sizes torch's (OMP_NUM_THREADS); the physics
    # is the same for any number of threads
    env = {**os.environ}
    env.setdefault("TI_CPU_MAX_NUM_THREADS", str(spec["threads"]))
    t0 = time.time()
    with open(log, "a") as out:
        if not (run / "trained.json").is_file():
            if any((run / "checkpoints").glob("iter_*")):  # interrupted: go on from its latest checkpoint
                cmd = [py, str(ROOT / "train" / "ppo.py"), "--resume", str(run), "--no-progress"]
            else:
                cmd = [py, str(ROOT / "train" / "ppo.py"), "--ablation", spec["config"], "--seed", str(spec["seed"]),
                       "--run-dir", str(run), "--overwrite", "--no-progress", "--no-plot", *spec["train_args"]]
            rc = subprocess.call(cmd, stdout=out, stderr=subprocess.STDOUT, env=env)
            if rc != 0:
                return {**row, "error": f"training failed (exit {rc}); see {log}"}
            (run / "trained.json").write_text(json.dumps({"wall_s": round(time.time() - t0, 1)}))
        policy = run / "policy_best.pt" if (run / "policy_best.pt").is_file() else run / "policy.pt"
        ev_json = run / "eval.json"
        ev = [py, str(ROOT / "train" / "eval.py"), "--checkpoint", str(policy), "--json", str(ev_json),
              *spec["eval_args"]]
        rc = subprocess.call(ev, stdout=out, stderr=subprocess.STDOUT, env=env)
        if rc != 0:
            return {**row, "error": f"evaluation failed (exit {rc}); see {log}"}
    res = json.loads(ev_json.read_text())
    with open(run / "progress.csv") as f:
        iterations = sum(1 for _ in csv.DictReader(f))
    row.update({k: res.get(k) for k in METRICS}, iterations=iterations,
               mean_episode_steps=res.get("mean_episode_steps"), policy=policy.name)
    with_cost(row, run)
    tmp = result.with_suffix(".tmp")
    tmp.write_text(json.dumps(row, indent=1))
    tmp.rename(result)
    return row


def with_cost(row: dict, run: Path) -> dict:
    """`row` (a run's result) with what run folder `run` says it cost (run_cost; `train_wall_s` its
    wall), where the folder knows it: a result written before a cost figure existed gets it."""
    cost = run_cost(run)
    cost["train_wall_s"] = cost.pop("wall_s")
    row.update({k: v for k, v in cost.items() if v is not None})
    return row


def run_cost(run: Path) -> dict:
    """What training run `run` cost (COST but the steps, and its training wall time over every leg of a
    resumed run [s]): its summary.json (train/ppo.py), the median time per iteration from progress.csv;
    for a run without summary.json the mean from progress.csv too, the first iteration (which compiles)
    left out, as summary.json has it, the wall time from trained.json, and peak memory and particles None."""
    iter_s = []
    if (run / "progress.csv").is_file():
        with open(run / "progress.csv") as f:
            iter_s = [float(r["iter_s"]) for r in csv.DictReader(f)][1:]
    cost = {"mean_iteration_s": round(sum(iter_s) / len(iter_s), 3) if iter_s else None,
            "median_iteration_s": round(statistics.median(iter_s), 3) if iter_s else None,
            "peak_rss_mb": None, "particles_per_env": None, "wall_s": None}
    if (run / "trained.json").is_file():
        cost["wall_s"] = json.loads((run / "trained.json").read_text())["wall_s"]
    if (run / "summary.json").is_file():
        summary = json.loads((run / "summary.json").read_text())
        cost.update({k: summary[k] for k in cost if summary.get(k) is not None})
    return cost


# ---------------------------------------------------------------- the table
def mean_std(values: list) -> tuple[float | None, float | None]:
    """Mean and sample standard deviation of the finite values (None, None if there are none; 0 for one)."""
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    if not v:
        return None, None
    m = sum(v) / len(v)
    return m, (math.sqrt(sum((x - m) ** 2 for x in v) / (len(v) - 1)) if len(v) > 1 else 0.0)


def aggregate(rows: list[dict], configs: list[str]) -> list[dict]:
    """One row per configuration: mean and sample standard deviation over its finished seeds."""
    out = []
    for name in configs:
        done = [r for r in rows if r["config"] == name and not r.get("error")]
        agg = {"config": name, "paper_config": PAPER_NUMBER[name], "seeds": len(done)}
        for m in METRICS:
            agg[m], agg[f"{m}_std"] = mean_std([r.get(m) for r in done])
        agg["train_wall_s"], _ = mean_std([r.get("train_wall_s") for r in done])
        for k in ("iterations", *COST):
            agg[k], _ = mean_std([r.get(k) for r in done])
        for k, v in zip(("transfer_efficiency", "align_success", "grasp_success", "rmse_cup_acc"), PAPER_TABLE_II[name]):
            agg[f"paper_{k}"] = v
        out.append(agg)
    return out


def pct(m: float | None, s: float | None = None) -> str:
    """A fraction in percent, with its spread if any ('n/a' for None)."""
    return "n/a" if m is None else f"{100 * m:.1f} %" + (f" ± {100 * s:.1f}" if s else "")


def num(m: float | None, s: float | None = None) -> str:
    """A number to two decimals, with its spread if any ('n/a' for None)."""
    return "n/a" if m is None else f"{m:.2f}" + (f" ± {s:.2f}" if s else "")


def markdown(rows: list[dict], title: str) -> str:
    lines = [f"### {title}", "", "| # | configuration | seeds | transfer efficiency (paper) | align success (paper) | "
             "grasp success (paper) | RMSE cup acc [m/s^2] (paper) | mu | v | rho | highest lift [m] | "
             "training wall [s] | s / iteration (median) |",
             "|---|---|---:|---|---|---|---|---|---|---|---|---:|---:|"]
    for r in rows:
        paper_rmse = "Failed" if r["paper_rmse_cup_acc"] is None else f"{r['paper_rmse_cup_acc']}"
        lines.append(
            f"| {r['paper_config']} | {r['config']} | {r['seeds']} | "
            f"{pct(r['transfer_efficiency'], r['transfer_efficiency_std'])} ({pct(r['paper_transfer_efficiency'])}) | "
            f"{pct(r['align_success'], r['align_success_std'])} ({pct(r['paper_align_success'])}) | "
            f"{pct(r['grasp_success'], r['grasp_success_std'])} ({pct(r['paper_grasp_success'])}) | "
            f"{num(r['rmse_cup_acc'], r['rmse_cup_acc_std'])} ({paper_rmse}) | "
            f"{pct(r['gate_mu'], r['gate_mu_std'])} | {pct(r['gate_v'], r['gate_v_std'])} | "
            f"{pct(r['gate_rho'], r['gate_rho_std'])} | {num(r['max_cup_height'], r['max_cup_height_std'])} | "
            f"{num(r['train_wall_s'])} | {num(r['median_iteration_s'])} |")
    lines += ["", "mean ± sample standard deviation over the seeds; the paper's Table II in brackets (200 trials)."]
    return "\n".join(lines) + "\n"


def write_tables(out: Path, runs: list[dict], configs: list[str], title: str) -> list[dict]:
    rows = aggregate(runs, configs)
    for path, cols, data in ((out / "table.csv", COLUMNS, rows), (out / "runs.csv", RUN_COLUMNS, runs)):
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
            w.writeheader()
            w.writerows(data)
    (out / "table.md").write_text(markdown(rows, title))
    return rows


# ---------------------------------------------------------------- the sweep
def parse_args(argv: list[str] | None = None):
    p = cli.parser(__doc__, seed=None)
    p.add_argument("--preset", default="quick", help="training preset for every run (equal budgets)")
    p.add_argument("--method", default="paper", choices=sorted(METHODS), help="the training method (METHODS)")
    p.add_argument("--train-liquid", default="proxy", choices=cli.LIQUIDS,
                   help="what the mug holds in training (Table III: proxy vs fluid)")
    p.add_argument("--fluid-particles", type=cli.positive_int, default=None,
                   help="--train-liquid fluid: the coarsest PBF lattice holding this many (train/ppo.py)")
    p.add_argument("--iterations", type=cli.positive_int, default=None)
    p.add_argument("--num-envs", type=cli.positive_int, default=None)
    p.add_argument("--max-minutes", type=cli.positive_float, default=None, help="per run")
    p.add_argument("--configs", default=",".join(ABLATIONS), help="comma-separated subset of the seven")
    p.add_argument("--seeds", default="0,1", help="comma-separated training seeds")
    p.add_argument("--eval-episodes", type=cli.positive_int, default=20)
    p.add_argument("--eval-num-envs", type=cli.positive_int, default=10)
    p.add_argument("--eval-seed", type=cli.nonnegative_int, default=1000, help="first evaluation seed (not trained on)")
    p.add_argument("--fill", type=cli.fill_fraction, default=0.7)
    p.add_argument("--eval-liquid", default="fluid", choices=cli.LIQUIDS, help="the liquid the policies are evaluated in")
    p.add_argument("--episode-seconds", type=cli.positive_float, default=None, help="(tests) shorter episodes")
    p.add_argument("--address", default=None, help="a Ray cluster to join (e.g. auto, or ray://HEAD:10001); "
                                                   "default: start Ray on this machine")
    p.add_argument("--cpus-per-run", type=cli.positive_float, default=1.0,
                   help="CPUs of each run (its torch and Taichi threads); on 2 cores two runs of one CPU train "
                        "1.4x the samples per second of one of two (bench/sweep_packing.py)")
    p.add_argument("--gpus-per-run", type=float, default=0.0)
    p.add_argument("--out", default=str(ROOT / "runs" / "ablation"))
    args = cli.parse(p, argv)
    args.config_list = [c.strip() for c in args.configs.split(",") if c.strip()]
    unknown = [c for c in args.config_list if c not in ABLATIONS]
    if unknown or not args.config_list:
        p.error(f"unknown configuration(s) {unknown}; choose from {sorted(ABLATIONS)}")
    try:
        args.seed_list = sorted({int(s) for s in args.seeds.split(",") if s.strip()})
    except ValueError:
        p.error(f"--seeds must be comma-separated integers, got {args.seeds!r}")
    if not args.seed_list or min(args.seed_list) < 0:
        p.error(f"--seeds must name at least one seed >= 0, got {args.seeds!r}")
    if args.fluid_particles is not None and args.train_liquid != "fluid":
        p.error("--fluid-particles needs --train-liquid fluid")
    if args.gpus_per_run < 0:
        p.error("--gpus-per-run must be >= 0")
    return args


def specs(args) -> list[dict]:
    train = ["--preset", args.preset, "--fill", str(args.fill), "--backend", args.backend, *METHODS[args.method],
             "--liquid", args.train_liquid]
    train += ["--fluid-particles", str(args.fluid_particles)] if args.fluid_particles else []
    train += ["--iterations", str(args.iterations)] if args.iterations else []
    train += ["--num-envs", str(args.num_envs)] if args.num_envs else []
    train += ["--max-minutes", str(args.max_minutes)] if args.max_minutes else []
    train += ["--episode-seconds", str(args.episode_seconds)] if args.episode_seconds else []
    ev = ["--liquid", args.eval_liquid, "--fill", str(args.fill), "--episodes", str(args.eval_episodes),
          "--num-envs", str(args.eval_num_envs), "--seed", str(args.eval_seed), "--backend", args.backend]
    ev += ["--episode-seconds", str(args.episode_seconds)] if args.episode_seconds else []
    out = Path(args.out)
    threads = max(1, int(args.cpus_per_run))
    return [{"config": c, "seed": s, "run_dir": str(out / c / f"seed_{s}"), "python": sys.executable,
             "threads": threads, "train_args": train, "eval_args": ev}
            for c in args.config_list for s in args.seed_list]


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)  # (a bad configuration is refused here, before Ray or any folder)
    import ray
    from tqdm import tqdm

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    todo = specs(args)
    finished = [with_cost(json.loads((Path(s["run_dir"]) / "result.json").read_text()), Path(s["run_dir"]))
                for s in todo if (Path(s["run_dir"]) / "result.json").is_file()]
    pending = [s for s in todo if not (Path(s["run_dir"]) / "result.json").is_file()]
    print(f"[ablate] {len(todo)} runs ({len(args.config_list)} configurations x {len(args.seed_list)} seeds), "
          f"{len(finished)} already finished in {out}", file=sys.stderr, flush=True)
    rows = list(finished)
    if pending:
        # "local": a Ray of its own even where `ray start` runs one (ray.init() without an address joins it)
        ray.init(address=args.address or "local", include_dashboard=False, log_to_driver=False,
                 runtime_env={"env_vars": {"PYTHONPATH": str(ROOT)}})
        task = ray.remote(run_one).options(num_cpus=args.cpus_per_run, num_gpus=args.gpus_per_run)
        refs = {task.remote(s): s for s in pending}
        with tqdm(total=len(refs), desc="ablation runs", unit="run") as bar:
            while refs:
                done, _ = ray.wait(list(refs), num_returns=1)
                s = refs.pop(done[0])
                try:
                    row = ray.get(done[0])
                except Exception as e:  # noqa: BLE001 - a run that crashed is a row with its error
                    row = {"config": s["config"], "seed": s["seed"], "error": f"{type(e).__name__}: {e}"}
                if row.get("error"):
                    print(f"[ablate] {row['config']} seed {row['seed']}: {row['error']}", file=sys.stderr)
                rows.append(row)
                bar.update(1)
        ray.shutdown()
    rows.sort(key=lambda r: (args.config_list.index(r["config"]), r["seed"]))
    title = (f"Ablations: preset {args.preset}, method {args.method}, trained on {args.train_liquid}, evaluated in "
             f"{args.eval_liquid} at {args.fill:.0%} fill, {args.eval_episodes} episodes per run")
    table = write_tables(out, rows, args.config_list, title)
    print(markdown(table, title))
    try:
        from viz import plot_ablation

        plot_ablation.main([str(out / "table.csv"), "--out", str(out / "table.png")])
        from viz import plot_ablation_curves

        plot_ablation_curves.main([str(out), "--out", str(out / "curves.png")])
    except Exception as e:  # noqa: BLE001 - the table matters more than its picture
        print(f"[ablate] no chart: {e}", file=sys.stderr)
    failed = [r for r in rows if r.get("error")]
    print(f"[ablate] wrote {out / 'table.md'}, table.csv, runs.csv; {len(failed)} run(s) failed "
          f"(started again, the sweep retries them)", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
