"""Train a DexPour policy with stable-baselines3 PPO and the paper's settings (Table I).

    python train/ppo.py --backend taichi-cpu                    # the `cpu` preset, pure PPO
    python train/ppo.py --preset quick                          # pure PPO, 250 iterations: `make train-pure`
    python train/ppo.py --preset quick --demos 16 --dagger-rounds 1 --iterations 50   # `make train`
    python train/ppo.py --preset cpu --demos 64 --max-minutes 60   # behaviour cloning + DAgger, then PPO
    python train/ppo.py --resume runs/ppo/cpu-full_curriculum-...  # continue a run where it stopped

A run folder holds config.json (everything resolved), progress.csv (one row per iteration),
tb/ (TensorBoard), checkpoints/iter_N/ (SB3 zip + normalisation + state, for --resume), policy.pt
(actor + observation statistics, weights only: what eval and rendering load), policy_best.pt (the
checkpoint whose episodes transferred most, see `best_score`), summary.json (what the run cost: wall,
time per iteration, peak memory, particles per env) and reward.png.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # `python train/ppo.py` from anywhere
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402

from train.curriculum import ADVANCE_RULES, AdvanceRule, CurriculumSchedule  # noqa: E402
from dexpour_ti import cli  # noqa: E402
from dexpour_ti.task.clamps import CLAMP_COUNTS  # noqa: E402
from train.device import DEVICES, resolve_device  # noqa: E402
from dexpour_ti.provenance import provenance  # noqa: E402
from train.presets import PRESETS, PPOSettings, TrainPreset, preset as get_preset  # noqa: E402
from train.runs import (  # noqa: E402
    CheckpointError, best_score, episode_means, export, latest_checkpoint, load_checkpoint, save_checkpoint,
    task_config_dict)

EPISODE_KEYS = ("episode_return", "episode_length", "transfer_efficiency", "spilled_fraction", "align_success",
                "grasp_success", "rmse_cup_acc", "max_cup_height", "success", "gate_lambda", "gate_mu", "gate_v",
                "gate_rho", "blown", "fallen", "left", *CLAMP_COUNTS, "palm_reanchors")
"""Per iteration, the mean over the episodes that ended (for flags: the rate; for the clamp counts: the
episode's sum), in progress.csv and TensorBoard."""
TRAIN_KEYS = {"kl": "train/approx_kl", "clip_fraction": "train/clip_fraction", "value_loss": "train/value_loss",
              "policy_loss": "train/policy_gradient_loss", "entropy_loss": "train/entropy_loss", "std": "train/std",
              "explained_variance": "train/explained_variance"}


#: Observation sets (TaskConfig flags): the paper's, and the one behaviour cloning needs (docs/task.md).
OBSERVATIONS = {
    "paper": dict(observe_time=False, observe_targets=False, observe_prev_action=True),
    "bc": dict(observe_time=True, observe_targets=True, observe_prev_action=False),
}


def csv_columns() -> list[str]:
    from dexpour_ti.task.config import TERM_NAMES

    return (["iteration", "timesteps", "stage", "wall_s", "iter_s", "fps", "episodes", "lr"] + list(TRAIN_KEYS)
            + list(EPISODE_KEYS) + [f"sum_{t}" for t in TERM_NAMES])


def write_summary(run: Path, env, model, iteration: int, wall_s: float) -> dict:
    """RUN/summary.json: what the run cost (the paper's Table III columns): training wall, mean and median
    time per iteration (the first, which compiles, left out), peak memory of this process, particles per env."""
    import resource

    with open(run / "progress.csv") as f:
        iter_s = [float(r["iter_s"]) for r in csv.DictReader(f)][1:]
    summary = {"iterations": iteration, "timesteps": int(model.num_timesteps), "wall_s": round(wall_s, 1),
               "mean_iteration_s": round(float(np.mean(iter_s)), 3) if iter_s else None,
               "median_iteration_s": round(float(np.median(iter_s)), 3) if iter_s else None,
               "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
               "liquid": env.cfg.liquid.name.lower(), "particle_spacing_m": env.cfg.particle_spacing,
               "particles_per_env": int(env.world.num_active_particles().max())}
    (run / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def train_fills(args) -> tuple[float, float]:
    """The lowest and highest fill trained on: `--fill` alone, else `--fill-range` (one policy for all)."""
    fill = getattr(args, "fill", None)  # None in a run config written before --fill-range: 0.7 then
    if fill is not None:
        return (fill, fill)
    return tuple(getattr(args, "fill_range", None) or (0.7, 0.7))


def build_task_config(args, p: TrainPreset):
    from dexpour_ti.physics.config import Liquid
    from dexpour_ti.task.config import Gates, RewardShape, TaskConfig, ablation

    liquid = {"proxy": Liquid.PROXY, "fluid": Liquid.FLUID}.get(args.liquid)
    if liquid is None:
        raise ValueError(f"unknown liquid {args.liquid!r}: use proxy or fluid")
    spacing = {}
    if getattr(args, "fluid_particles", None):  # the coarsest lattice whose fill holds that many particles
        from dexpour_ti.physics import scene

        spacing["particle_spacing"] = scene.spacing_for_count(scene.MugGeometry(), train_fills(args)[0],
                                                              args.fluid_particles)
    base = TaskConfig(num_envs=args.num_envs or p.num_envs, liquid=liquid, fill=train_fills(args)[1], seed=args.seed,
                      fill_range=None if args.fill is not None else train_fills(args),
                      **OBSERVATIONS[args.obs], curriculum=p.curriculum(), **spacing,
                      episode_seconds=args.episode_seconds, action_mode=getattr(args, "action_mode", "joint"),
                      gates=Gates(grasp_shaping=getattr(args, "grasp_shaping", "mu")),
                      shape=RewardShape(cup_dist_target=getattr(args, "cup_dist_target", "container")))
    return ablation(args.ablation, base)


def resolve_preset(args: argparse.Namespace) -> TrainPreset:
    """The preset `--preset` names, with the command line's overrides of its size and exploration."""
    p = get_preset(args.preset)
    if args.iterations:
        p = replace(p, iterations=args.iterations)
    if args.checkpoint_every:
        p = replace(p, checkpoint_every=args.checkpoint_every)
    if args.log_std_init is not None:
        p = replace(p, ppo=replace(p.ppo, log_std_init=args.log_std_init))
    return p


def make_model(env, p: TrainPreset, seed: int, device: str = "cpu"):
    """SB3 PPO on the task's adapter with Table I's settings (torch on `device`), and its VecNormalize."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize
    from torch import nn

    from dexpour_ti.task.sb3 import SB3VecEnv
    from train.adaptive_lr import AdaptiveLR

    s: PPOSettings = p.ppo
    vec = VecNormalize(SB3VecEnv(env), norm_obs=True, norm_reward=True, clip_obs=10.0, gamma=s.gamma)
    sched = AdaptiveLR(lr=s.learning_rate, target=s.kl_target)
    n = env.num_envs * s.n_steps
    model = PPO("MlpPolicy", vec, learning_rate=sched, n_steps=s.n_steps, batch_size=max(n // s.n_minibatches, 1),
                n_epochs=s.n_epochs, gamma=s.gamma, gae_lambda=s.gae_lambda, clip_range=s.clip_range,
                clip_range_vf=s.clip_range_vf, ent_coef=s.ent_coef, vf_coef=s.vf_coef, max_grad_norm=s.max_grad_norm,
                policy_kwargs=dict(net_arch=dict(pi=list(s.net_arch), vf=list(s.net_arch)), activation_fn=nn.ELU,
                                   log_std_init=s.log_std_init),
                seed=seed, device=device, verbose=0)
    return model, vec, sched


class EpisodeCollector(BaseCallback):
    """Gathers the metrics of the episodes that end during a rollout (SB3 callback)."""

    def __init__(self) -> None:
        super().__init__(0)
        self.episodes: list[dict] = []

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            if "metrics" in info:
                self.episodes.append(info["metrics"])
        return True

    def take(self) -> list[dict]:
        out, self.episodes = self.episodes, []
        return out


def stage_for(iteration: int, curriculum) -> int:
    """The curriculum stage (0-based) that iteration `iteration` (0-based) belongs to."""
    if curriculum is None:
        return 0
    for i, s in enumerate(curriculum):
        if iteration < s.until_iteration:
            return i
    return len(curriculum) - 1


def log_stage_switch(run: Path, iteration: int, timesteps: int, old: int, new: int, reason: str) -> None:
    """Append a curriculum switch (stages 1-based) to RUN/curriculum.csv."""
    path = run / "curriculum.csv"
    first = not path.is_file()
    with open(path, "a", newline="") as f:
        w = csv.writer(f)
        if first:
            w.writerow(["iteration", "timesteps", "from_stage", "to_stage", "reason"])
        w.writerow([iteration, timesteps, old + 1, new + 1, reason])


def render_video(run: Path, model, vec, cfg, iteration: int, args, say) -> None:
    """An episode of the current (deterministic) policy in the training liquid, as RUN/videos/iter_N/*.mp4."""
    from viz import render

    path = export(run, model, vec, cfg, name=f"videos/policy_iter_{iteration:06d}.pt")
    out = run / "videos" / f"iter_{iteration:06d}"
    try:  # a side job: a machine without a Vulkan driver, say, fails here and the training goes on
        render.main(["--checkpoint", str(path), "--liquid", args.liquid, "--fill", str(train_fills(args)[1]), "--out", str(out),
                     "--no-png", "--every", "8", "--resolution", "480x272", "--backend", args.backend,
                     "--seed", str(args.seed)])
    except (Exception, SystemExit) as e:  # noqa: BLE001 - whatever the renderer raises, it is logged
        say(f"[ppo] iteration {iteration}: no video ({type(e).__name__}: {str(e)[:300]}); training goes on")
        with open(run / "videos" / "failures.log", "a") as f:
            f.write(f"iteration {iteration}: {type(e).__name__}: {e}\n")
        return
    finally:
        path.unlink(missing_ok=True)
    say(f"[ppo] iteration {iteration}: video in {out}")


def parse_args(argv=None) -> argparse.Namespace:
    from dexpour_ti.task.config import ABLATIONS, ACTION_MODES

    p = cli.parser(__doc__, liquid="proxy", seed=0)
    p.add_argument("--device", default="auto", choices=DEVICES,
                   help="where torch runs (auto: CUDA when torch sees a device)")
    p.add_argument("--preset", default="cpu", choices=sorted(PRESETS), help="run size (train/presets.py)")
    p.add_argument("--num-envs", type=cli.positive_int, default=None, help="override the preset's env count (paper: 2048)")
    p.add_argument("--iterations", type=cli.positive_int, default=None, help="override the preset's PPO iterations")
    p.add_argument("--fill", type=cli.fill_fraction, default=None,
                   help="train at this one fill level of the mug (default: every reset draws one from --fill-range)")
    p.add_argument("--fill-range", type=cli.fill_range, default=(0.3, 0.7),
                   help="LOW,HIGH: each env's fill is drawn uniformly from it at every reset, so that one policy "
                        "serves every fill the evaluation reports (the paper's 30 / 50 / 70 %%)")
    p.add_argument("--episode-seconds", type=cli.positive_float, default=14.0, help="episode time limit [s]")
    p.add_argument("--fluid-particles", type=cli.positive_int, default=None,
                   help="--liquid fluid: train on the coarsest PBF lattice whose fill holds at least this many "
                        "particles (the paper's Table III: 32); default the 1 cm evaluation spacing")
    p.add_argument("--ablation", default="full_curriculum", choices=sorted(ABLATIONS),
                   help="reward preset (dexpour_ti.task.config.ABLATIONS)")
    p.add_argument("--demos", type=cli.nonnegative_int, default=0,
                   help="expert episodes for a behaviour-cloning warm start (0: pure PPO)")
    p.add_argument("--dagger-rounds", type=cli.nonnegative_int, default=2)
    p.add_argument("--demo-noise", type=float, default=0.3, help="noise on the expert's executed actions (DART)")
    p.add_argument("--obs", default=None, choices=sorted(OBSERVATIONS),
                   help="paper: the paper's 104 values; bc: without the previous action, with the joint "
                        "targets and the elapsed time (default: bc with --demos, else paper)")
    p.add_argument("--action-mode", default="joint", choices=ACTION_MODES,
                   help="joint: relative targets for the 23 joints (the paper); palm: 6 palm pose deltas solved "
                        "to the arm by IK + 16 finger targets (task space; not in the paper); synergy: the 6 "
                        "palm deltas + one grip coordinate along a grasp synergy (7 actions; not in the paper)")
    p.add_argument("--grasp-shaping", default="mu", choices=("mu", "lambda"),
                   help="the gate of the grasp's shaping terms (fingertip distances, link contacts): "
                        "mu, the paper's (all four fingers on the mug), or lambda (the hand near the mug: a "
                        "dense path from the approach to the grasp; not in the paper)")
    p.add_argument("--cup-dist-target", default="pour_point", choices=("pour_point", "container"),
                   help="where r_cup_dist pulls the mug's opening: the pour point rho tests (0.18 m above the "
                        "bowl's rim centre) or the rim centre itself (Eq. 1 as written)")
    p.add_argument("--curriculum-by", default="iterations", choices=ADVANCE_RULES,
                   help="when a curriculum stage ends: at its iteration (the paper's schedule, scaled by the "
                        "preset), at the samples that iteration means at the preset's env count, or when its "
                        "gate (mu, then v) fires in --curriculum-rate of the last --curriculum-window episodes")
    p.add_argument("--curriculum-rate", type=cli.positive_float, default=0.3)
    p.add_argument("--curriculum-window", type=cli.positive_int, default=64, help="episodes")
    p.add_argument("--curriculum-ceiling", action="store_true",
                   help="competence: end a stage at its iteration end even if the gate rate was not reached")
    p.add_argument("--random-start", default=None, action=argparse.BooleanOptionalAction,
                   help="start each env's first episode at a random elapsed time, so that episodes do not "
                        "all end together (default: on for pure PPO, off with --demos: the clone reads the time)")
    p.add_argument("--max-minutes", type=cli.positive_float, default=None, help="stop (and save) after this much wall time")
    p.add_argument("--checkpoint-every", type=cli.positive_int, default=None)
    p.add_argument("--log-std-init", type=float, default=None,
                   help="initial log std of the exploration noise, in action units (default: the preset's, 0: "
                        "std 1, SB3's default)")
    p.add_argument("--grip-log-std-init", type=float, default=None,
                   help="synergy mode: the grip action's own initial log std (its value sets the hand's posture, "
                        "so a smaller noise than the palm's keeps the hand from flailing)")
    p.add_argument("--video-every", type=cli.nonnegative_int, default=0,
                   help="every N iterations, render an episode of the current policy to RUN/videos/ (0: never)")
    p.add_argument("--run-dir", default=None, help="default runs/ppo/<preset>-<ablation>-<time>")
    p.add_argument("--resume", default=None, help="a run folder: continue it from its latest checkpoint")
    p.add_argument("--overwrite", action="store_true", help="start afresh in a --run-dir that already holds a run")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--no-plot", action="store_true", help="skip reward.png at the end")
    a = cli.parse(p, argv)
    if a.curriculum_rate > 1.0:
        p.error(f"--curriculum-rate is a fraction in (0, 1], got {a.curriculum_rate}")
    if a.fluid_particles is not None and a.liquid != "fluid":
        p.error("--fluid-particles sets the PBF lattice: it needs --liquid fluid")
    if a.grip_log_std_init is not None and a.action_mode != "synergy":
        p.error("--grip-log-std-init is for --action-mode synergy (its last action is the grip)")
    if a.demos > 0 and a.action_mode != "joint":
        p.error("--demos clones the scripted expert, whose actions are joint targets: use --action-mode joint")
    if a.obs is None:
        a.obs = "bc" if a.demos > 0 else "paper"
    if a.random_start is None:
        a.random_start = a.demos == 0
    return a


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.resume:  # everything but the budget comes from the run's own config
        run = Path(args.resume)
        if not (run / "config.json").is_file():
            raise CheckpointError(f"{run} is not a run folder (no config.json)")
        saved = json.loads((run / "config.json").read_text())["args"]
        for k in ("max_minutes", "no_progress", "no_plot", "iterations", "backend", "device"):
            if getattr(args, k) not in (None, False):
                saved[k] = getattr(args, k)
        args = argparse.Namespace(**{**saved, "resume": str(run), "run_dir": str(run), "demos": 0})
    return train(args)


def train(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from dexpour_ti.backend import init_backend
    from dexpour_ti.task.env import DexPourVecEnv

    t_start = time.time()
    p = resolve_preset(args)
    if args.demos < 0:
        raise ValueError("--demos must be >= 0")
    cfg = build_task_config(args, p)
    device = resolve_device(getattr(args, "device", "auto"))
    stamp = time.strftime("%Y%m%d-%H%M%S")
    run = Path(args.run_dir or args.resume or ROOT / "runs" / "ppo" / f"{p.name}-{args.ablation}-{stamp}")
    if not args.resume and (run / "checkpoints").exists():
        if not getattr(args, "overwrite", False):
            raise CheckpointError(f"{run} already holds a run: continue it with --resume {run}, or pass --overwrite "
                                  f"to start afresh there, or choose another --run-dir")
        for old in ("checkpoints", "tb", "progress.csv", "policy.pt", "policy_best.pt", "policy_bc.pt", "bc.json",
                    "curriculum.csv", "summary.json"):
            if (run / old).is_dir():
                shutil.rmtree(run / old)
            else:
                (run / old).unlink(missing_ok=True)
    run.mkdir(parents=True, exist_ok=True)
    init_backend(args.backend, quiet=True)
    env = DexPourVecEnv(cfg)
    steps_per_iter = p.ppo.n_steps * env.num_envs
    say = (lambda m: tqdm.write(m, file=sys.stderr)) if not args.no_progress else (lambda m: print(m, file=sys.stderr))
    columns = csv_columns()
    if args.resume:
        ck = latest_checkpoint(run)
        model, vec, sched, state = load_checkpoint(ck, env, p, device)
        iteration, wall0 = state["iteration"], float(state["wall_s"])
        rows = []
        if (run / "progress.csv").is_file():
            with open(run / "progress.csv") as f:
                rows = [r for r in csv.DictReader(f) if int(r["iteration"]) <= iteration]
        say(f"[ppo] resuming {run} at iteration {iteration} ({model.num_timesteps} timesteps) from {ck.name}")
    else:
        model, vec, sched = make_model(env, p, args.seed, device)
        if args.grip_log_std_init is not None:
            import torch

            with torch.no_grad():
                model.policy.log_std[-1] = args.grip_log_std_init  # the grip is synergy mode's last action
        iteration, wall0, rows = 0, 0.0, []
        config = {"preset": p.name, "args": vars(args), "train_preset": p.to_dict(), "task": task_config_dict(cfg),
                  "curriculum": [asdict(s) for s in cfg.curriculum] if cfg.curriculum else None,
                  "num_envs": env.num_envs, "obs_dim": env.single_observation_space.shape[0],
                  "action_dim": env.action_dim, "steps_per_iteration": steps_per_iter,
                  "provenance": provenance(args.backend, device),
                  "started": time.strftime("%Y-%m-%d %H:%M:%S")}
        (run / "config.json").write_text(json.dumps(config, indent=1, default=str))
    with open(run / "progress.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        w.writerows(rows)
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(str(run / "tb"), ["tensorboard"]))
    say(f"[ppo] run folder {run}; {env.num_envs} envs x {p.ppo.n_steps} steps per iteration, {p.iterations} "
        f"iterations, liquid {args.liquid}, ablation {args.ablation}, obs {env.single_observation_space.shape[0]}")
    budget = None if args.max_minutes is None else args.max_minutes * 60.0
    if args.demos and not args.resume:
        from train.bc import BCSettings, warm_start

        s = BCSettings(demos=args.demos, dagger_rounds=args.dagger_rounds, noise=args.demo_noise)
        summary = warm_start(model, vec, env, s, seed=args.seed, log=say)
        summary["wall_s"] = time.time() - t_start
        (run / "bc.json").write_text(json.dumps(summary, indent=1))
        export(run, model, vec, cfg, name="policy_bc.pt", meta={"bc": summary})
        sched.lr = s.ppo_lr
        model._last_obs = None  # PPO starts from fresh episodes
        save_checkpoint(run, model, vec, sched, cfg, 0, time.time() - t_start, 0)  # --resume skips the cloning
        say(f"[bc] warm start done in {summary['wall_s']:.0f} s; the clone is in {run / 'policy_bc.pt'}; PPO starts "
            f"at learning rate {sched.lr:g}, exploration std {np.exp(s.log_std_after):.2f}")
    collector = EpisodeCollector()
    curriculum = None
    stage = 0
    if cfg.curriculum is not None:
        stage = int(state.get("stage", stage_for(iteration, cfg.curriculum))) if args.resume else 0
        rule = AdvanceRule(rule=getattr(args, "curriculum_by", "iterations"),
                           rate=getattr(args, "curriculum_rate", 0.3), window=getattr(args, "curriculum_window", 64),
                           ceiling=getattr(args, "curriculum_ceiling", False),
                           samples_per_iteration=get_preset(args.preset).num_envs * p.ppo.n_steps)
        curriculum = CurriculumSchedule(tuple(s.until_iteration for s in cfg.curriculum), rule, stage=stage)
        env.set_stage(stage)
    if getattr(args, "random_start", False) and not args.resume:  # decorrelated first episodes
        rng = np.random.default_rng(args.seed)
        vec.set_options({"elapsed_steps": rng.integers(0, env.max_steps, env.num_envs)})
        model._last_obs = None  # (the first learn() resets with them)
    fresh: list[dict] = []  # the episodes of the last iteration, for the competence rule
    # the bar counts what bounds the run: its iterations, or with a wall-time budget the budget's seconds
    # (the run stops at whichever comes first), so that its ETA holds from the first iteration
    if budget is None:
        bar = tqdm(total=p.iterations, initial=iteration, desc=f"PPO {p.name}", unit="it", file=sys.stderr,
                   disable=args.no_progress, dynamic_ncols=True)
    else:
        bar = tqdm(total=round(budget), desc=f"PPO {p.name}, {args.max_minutes:g} min", unit="s", file=sys.stderr,
                   disable=args.no_progress, dynamic_ncols=True)

    def wall() -> float:  # training wall time, across resumes
        return wall0 + time.time() - t_start

    last_ck = iteration
    best = state.get("best") if args.resume else None  # policy_best.pt's rank and iteration
    window: list[dict] = []  # the episodes that ended since the last checkpoint

    def checkpoint() -> None:
        nonlocal best, last_ck
        score = best_score(window)
        if score is not None and (best is None or tuple(score) > tuple(best["score"])):
            best = {"score": list(score), "iteration": iteration, "episodes": len(window)}
            export(run, model, vec, cfg, name="policy_best.pt",
                   meta={"iteration": iteration, "timesteps": int(model.num_timesteps), "best": best,
                         "wall_s": round(wall(), 1)})
            say(f"[ppo] iteration {iteration}: best so far (transfer {score[0]:.3f}, return {score[1]:.0f} over "
                f"{len(window)} episodes) -> {run / 'policy_best.pt'}")
        save_checkpoint(run, model, vec, sched, cfg, iteration, wall(), stage, best)
        window.clear()
        last_ck = iteration

    while iteration < p.iterations:
        if budget is not None and time.time() - t_start >= budget:
            say(f"[ppo] wall-time budget of {args.max_minutes} min reached at iteration {iteration}")
            break
        change = curriculum.update(iteration, int(model.num_timesteps), fresh) if curriculum is not None else None
        if change is not None:
            new_stage, reason = change
            st = cfg.curriculum[new_stage]
            log_stage_switch(run, iteration, int(model.num_timesteps), stage, new_stage, reason)
            say(f"[ppo] iteration {iteration}: curriculum stage {stage + 1} -> {new_stage + 1}: {reason} ({st.num_spheres} "
                f"spheres, p_cup_lin_acc {st.p_cup_lin_acc}, p_cup_lin_vel {st.p_cup_lin_vel}, "
                f"p_cup_ang_vel {st.p_cup_ang_vel})")
            stage = new_stage
            env.set_stage(stage)
        t0 = time.time()
        model.learn(steps_per_iter, reset_num_timesteps=False, callback=collector, progress_bar=False)
        iteration += 1
        dt = time.time() - t0
        logs = model.logger.name_to_value
        kl = logs.get("train/approx_kl")
        row = {"iteration": iteration, "timesteps": model.num_timesteps, "stage": stage + 1,
               "wall_s": round(wall(), 2), "iter_s": round(dt, 3),
               "fps": round(steps_per_iter / dt, 1), "lr": sched.lr}
        for k, key in TRAIN_KEYS.items():
            row[k] = logs.get(key)
        if kl is not None:
            sched.update(float(kl))
        eps = collector.take()
        fresh = eps
        window.extend(eps)
        row["episodes"] = len(eps)
        row.update(episode_means(eps, [c for c in columns if c in EPISODE_KEYS or c.startswith("sum_")]))
        for k, v in row.items():
            if v is not None and k not in ("iteration", "timesteps"):
                model.logger.record(f"dexpour/{k}", v)
        model.logger.dump(model.num_timesteps)
        with open(run / "progress.csv", "a", newline="") as f:
            csv.DictWriter(f, fieldnames=columns).writerow(row)
        bar.update(1 if budget is None else min(round(time.time() - t_start), bar.total) - bar.n)
        post = {"it": iteration, "stage": stage + 1, "sps": f"{row['fps']:.0f}", "lr": f"{sched.lr:.1e}"}
        if row["episode_return"] is not None:
            post.update(ret=f"{row['episode_return']:.0f}", transfer=f"{row['transfer_efficiency']:.2f}")
        bar.set_postfix(post)
        if iteration % p.checkpoint_every == 0:
            checkpoint()
        if getattr(args, "video_every", 0) and iteration % args.video_every == 0:
            render_video(run, model, vec, cfg, iteration, args, say)
    bar.close()
    if last_ck != iteration or not (run / "checkpoints").exists():
        checkpoint()
    say(f"[ppo] {iteration} iterations, {model.num_timesteps} timesteps, {time.time() - t_start:.0f} s; "
        f"policy {run / 'policy.pt'}, log {run / 'progress.csv'}")
    write_summary(run, env, model, iteration, wall())
    if not args.no_plot:
        try:
            from viz import plot_training

            plot_training.main([str(run), "--out", str(run / "reward.png")])
            say(f"[ppo] reward plot {run / 'reward.png'}")
        except ImportError as e:
            say(f"[ppo] no reward plot ({e})")
    best_pt = run / "policy_best.pt"
    pick = best_pt if best_pt.is_file() else run / "policy.pt"
    low, high = train_fills(args)
    fills = f"--fill {low}" if low == high else "--fills 0.3,0.5,0.7"
    say(f"[ppo] evaluate and watch it:\n  python train/eval.py --checkpoint {pick} --liquid fluid {fills} "
        f"--episodes 10\n  python viz/render.py --checkpoint {pick} --liquid fluid --fill {high} "
        f"--out {run / 'render'}")
    env.close()
    return 0


if __name__ == "__main__":
    try:
        raise SystemExit(main())
    except (CheckpointError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2)
