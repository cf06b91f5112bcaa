"""Evaluate a policy on the DexPour task and write the paper's metrics as JSON.

    python train/eval.py --policy expert --liquid fluid --fill 0.7 --episodes 20 --num-envs 10 --json out.json
    python train/eval.py --policy expert --fills 0.3,0.5,0.7 --episodes 20 --json volume_table.json
    python train/eval.py --checkpoint runs/ppo/RUN/policy.pt --liquid fluid --fill 0.7 --episodes 20

`--policy expert` is the scripted expert (dexpour_ti/task/expert.py), `--policy random` uniform
random actions, `--checkpoint` a trained policy file (train/policy_io.py; a run folder means its
policy.pt), run deterministically (the mean action). Each episode runs to its end (success, failure or the time limit); the JSON holds
the means over episodes and the per-episode lists.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # `python train/eval.py` from anywhere
    sys.path.insert(0, str(ROOT))

from dexpour_ti import cli  # noqa: E402
from dexpour_ti.task.clamps import CLAMP_COUNTS  # noqa: E402
from dexpour_ti.task.infos import episode_of  # noqa: E402
from train.device import DEVICES, device_or_usage_error  # noqa: E402

METRICS = ("transfer_efficiency", "spilled_fraction", "align_success", "grasp_success", "rmse_cup_acc",
           "episode_length", "max_cup_height", "gate_lambda", "gate_mu", "gate_v", "gate_rho", "fallen", "left",
           "blown", *CLAMP_COUNTS)
"""Per episode in the JSON's `per_episode`, and their means (a flag's mean: its rate). The gates: whether
each fired at some step of the episode; `blown`: the episode was cut off by the world's health check
(its metrics are those at the cut). Every reward term's episode sum is in `per_episode` too."""


def evaluate(policy: str, liquid: str, fill: float, episodes: int, num_envs: int, seed: int,
             num_spheres: int = 32, progress: bool = True, episode_seconds: float | None = None,
             checkpoint: str | None = None, device: str = "cpu") -> dict:
    """Run `episodes` episodes (num_envs at a time, each env one episode per round) and gather metrics.
    `policy` is expert or random, or ignored when `checkpoint` (a policy file) is given."""
    from dexpour_ti.physics.config import Liquid
    from dexpour_ti.task.config import TERM_NAMES, TaskConfig
    from dexpour_ti.task.env import DexPourVecEnv
    from dexpour_ti.task.expert import ScriptedExpert

    loaded = None
    task: dict = {}
    if checkpoint is not None:
        from train.policy_io import load_policy

        loaded = load_policy(checkpoint).to(device)
        task = loaded.task_overrides()
        trained_seconds = task.pop("episode_seconds", None)
        episode_seconds = episode_seconds or trained_seconds
        policy = f"checkpoint:{checkpoint}"
    elif policy not in ("expert", "random"):
        raise ValueError(f"unknown policy {policy!r}: use expert or random, or give --checkpoint PATH")
    try:
        liq = Liquid[liquid.upper()]
    except KeyError:
        raise ValueError(f"unknown liquid {liquid!r}: use proxy or fluid") from None
    num_envs = max(1, min(num_envs, episodes))
    cfg = TaskConfig(num_envs=num_envs, liquid=liq, fill=fill, num_spheres=num_spheres, curriculum=None, seed=seed, **task,
                     **({} if episode_seconds is None else {"episode_seconds": episode_seconds}))
    env = DexPourVecEnv(cfg, autoreset=False)
    if loaded is not None:
        loaded.check_env(env)
    expert = ScriptedExpert(env) if policy == "expert" else None
    rng = np.random.default_rng(seed)
    per_episode: dict[str, list] = {k: [] for k in METRICS}
    per_episode["seed"] = []
    sums = [f"sum_{t}" for t in TERM_NAMES]
    per_episode.update({k: [] for k in sums})
    t0 = time.time()
    rounds = (episodes + num_envs - 1) // num_envs
    for r in range(rounds):
        seeds = [seed + r * num_envs + i for i in range(num_envs)]
        obs, _ = env.reset(seed=seeds)
        done = np.zeros(num_envs, bool)
        final = {}
        while not done.all():
            if loaded is not None:
                a = loaded(obs)
            elif expert is not None:
                a = expert.act()
            else:
                a = rng.uniform(-1, 1, (num_envs, env.action_dim))
            obs, _, term, trunc, info = env.step(a)
            ended = (term | trunc) & ~done
            for i in np.flatnonzero(ended):
                final[i] = episode_of(info["final_info"], i)
            done |= term | trunc
            if (term | trunc).any() and not done.all():  # an ended env idles in a fresh episode till the round ends
                obs, _ = env.reset(options={"env_ids": np.flatnonzero(term | trunc)})
        for i in range(num_envs):
            if len(per_episode["seed"]) < episodes:
                for k in (*METRICS, *sums):
                    per_episode[k].append(final[i][k])
                per_episode["seed"].append(seeds[i])
        if progress:
            te = np.mean(per_episode["transfer_efficiency"])
            print(f"[eval] {policy} {liquid} fill {fill}: {len(per_episode['seed'])}/{episodes} episodes, "
                  f"mean transfer {te:.3f}, {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
    out = {"policy": policy, "liquid": liquid, "fill": fill, "episodes": episodes}
    for k in METRICS:
        v = np.asarray(per_episode[k], float)
        key = "mean_episode_steps" if k == "episode_length" else k
        out[key] = float(np.nanmean(v)) if np.isfinite(v).any() else None
    out["per_episode"] = per_episode
    out["wall_s"] = time.time() - t0
    return out


def main(argv: list[str] | None = None) -> int:
    p = cli.parser(__doc__, liquid="fluid", seed=1000, json=True)
    p.add_argument("--policy", default="expert", choices=("expert", "random"))
    p.add_argument("--checkpoint", default=None, help="a policy file (policy.pt) or a run folder; overrides --policy")
    p.add_argument("--fill", type=cli.fill_fraction, default=0.7, help="fill level of the mug")
    p.add_argument("--fills", default=None, help="comma-separated fills: the paper's volume table")
    p.add_argument("--episodes", type=cli.positive_int, default=20)
    p.add_argument("--num-envs", type=cli.positive_int, default=10)
    p.add_argument("--num-spheres", type=cli.positive_int, default=32)
    p.add_argument("--episode-seconds", type=cli.positive_float, default=None,
                   help="episode time limit [s] (default: the task's)")
    p.add_argument("--device", default="auto", choices=DEVICES, help="where the policy's network runs")
    p.add_argument("--video", default=None, help="also render the first evaluation episode (its seed) to this folder "
                                                 "(viz/render.py: PNG frames and an MP4)")
    args = cli.parse(p, argv)
    try:
        fills = [cli.fill_fraction(f) for f in args.fills.split(",")] if args.fills else [args.fill]
    except argparse.ArgumentTypeError as e:
        p.error(f"argument --fills: {e}")
    from dexpour_ti.backend import init_backend

    device = device_or_usage_error(p, args.device)
    init_backend(args.backend, quiet=True)
    results = [evaluate(args.policy, args.liquid, f, args.episodes, args.num_envs, args.seed, args.num_spheres,
                        checkpoint=args.checkpoint, episode_seconds=args.episode_seconds, device=device) for f in fills]
    result = results[0] if len(results) == 1 else {"table": results}
    from dexpour_ti.provenance import provenance

    result = {**result, "command": ["train/eval.py", *(sys.argv[1:] if argv is None else argv)],
              "provenance": provenance(args.backend, str(device))}
    text = json.dumps(result, indent=1)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text)
        print(f"wrote {args.json}", file=sys.stderr)
    for r in results:
        print(json.dumps({k: v for k, v in r.items() if k != "per_episode"}))
    if args.video:
        from viz import render

        who = ["--checkpoint", args.checkpoint] if args.checkpoint else ["--policy", args.policy]
        extra = ["--episode-seconds", str(args.episode_seconds)] if args.episode_seconds else []
        render.main(who + ["--liquid", args.liquid, "--fill", str(fills[0]), "--seed", str(args.seed), "--out",
                           args.video, "--backend", args.backend] + extra)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
