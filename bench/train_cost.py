"""The paper's Table III on this machine: what one PPO iteration costs when the mug holds proxy spheres
(APA, 32) versus PBF fluid (32 particles as the paper compares - here the coarsest lattice that fits in
the mug - and the evaluation resolution, 1 cm), at the same number of envs, in one run.

    python bench/train_cost.py --num-envs 1024 --iterations 2 --json runs/train_cost.json --md runs/train_cost.md

Each configuration runs in its own process (its own peak memory): the task env and SB3 PPO with the
paper's settings (train/presets.py), one warm-up iteration (Taichi compiles its kernels), then
`--iterations` timed iterations of 16 env steps per env plus the update. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench._emit import emit  # noqa: E402
from dexpour_ti import cli  # noqa: E402
from train.device import DEVICES, device_or_usage_error  # noqa: E402

CONFIGS = {
    "proxy_32": {"liquid": "proxy", "particles": 32},
    "fluid_32": {"liquid": "fluid", "particles": 32},
    "fluid_eval": {"liquid": "fluid", "spacing": 0.01},
}


def worker(name: str, num_envs: int, iterations: int, backend: str, device: str = "cpu", *,
           action_mode: str = "joint", barrier: Path | None = None, barrier_count: int = 1) -> dict:
    """Time PPO iterations of one configuration in this process. With `barrier`, the timed iterations
    start once `barrier_count` workers have warmed up (each leaves a file in that folder), so that
    workers run at once are timed over the same span."""
    from dexpour_ti.backend import init_backend
    from dexpour_ti.physics import scene
    from dexpour_ti.physics.config import Liquid
    from dexpour_ti.task.config import TaskConfig, ablation
    from dexpour_ti.task.env import DexPourVecEnv
    from train.ppo import make_model
    from train.presets import preset

    init_backend(backend, quiet=True)
    c = CONFIGS[name]
    kw = {}
    if c["liquid"] == "fluid":
        mug = scene.MugGeometry()
        kw["particle_spacing"] = c.get("spacing") or scene.spacing_for_count(mug, 0.7, c["particles"])
    base = TaskConfig(num_envs=num_envs, liquid=Liquid[c["liquid"].upper()], fill=0.7, num_spheres=32, seed=0,
                      action_mode=action_mode, **kw)
    cfg = ablation("full", base)  # no curriculum: 32 spheres throughout
    env = DexPourVecEnv(cfg)
    p = preset("cpu")
    model, _, _ = make_model(env, p, seed=0, device=device)
    steps = p.ppo.n_steps * num_envs
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    warm = time.perf_counter() - t0
    spent = _time_parts(env, model)
    if barrier is not None:
        (barrier / f"ready_{os.getpid()}").touch()
        while len(list(barrier.glob("ready_*"))) < barrier_count:
            time.sleep(0.05)
    times = []
    cpu0 = time.process_time()
    for _ in range(iterations):
        t0 = time.perf_counter()
        model.learn(steps, reset_num_timesteps=False)
        times.append(time.perf_counter() - t0)
    cores = (time.process_time() - cpu0) / sum(times)
    total = sum(times)
    parts = {k: v / total for k, v in spent.items()}
    parts["other"] = 1.0 - sum(parts.values())  # SB3's rollout bookkeeping, the adapter, VecNormalize
    particles = int(env.world.num_active_particles().max())
    return {"config": name, "action_mode": action_mode, "liquid": c["liquid"], "particles_per_env": particles,
            "particle_spacing_m": kw.get("particle_spacing"), "num_envs": num_envs,
            "torch_device": device, "samples_per_iteration": steps, "warmup_s": warm, "iteration_s": times,
            "mean_iteration_s": sum(times) / len(times), "samples_per_s": steps * len(times) / sum(times),
            "cores_busy": round(cores, 2), "time_fractions": {k: round(v, 4) for k, v in parts.items()},
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


def _time_parts(env, model) -> dict[str, float]:
    """Wrap the parts of a training step to add their wall time [s] to the returned dict (cleared now):
    physics (the robot scene's step), action (mapping actions to joint targets: the palm IK), readout
    (state read back from the device, the observation), reward, policy (inference in the rollout) and
    update (the PPO epochs)."""
    from dexpour_ti.task import rewards

    spent = {k: 0.0 for k in ("physics", "action", "readout", "reward", "policy", "update")}

    def timed(obj, name: str, part: str) -> None:
        fn = getattr(obj, name)

        def wrapper(*a, **kw):
            t = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                spent[part] += time.perf_counter() - t
        setattr(obj, name, wrapper)

    timed(env.robot, "step", "physics")
    timed(env, "_apply_action", "action")
    timed(env, "_reward_state", "readout")
    timed(env, "_observe", "readout")
    timed(model.policy, "forward", "policy")
    timed(model, "train", "update")
    timed(rewards, "compute", "reward")  # (the env calls it through the module)
    return spent


def worker_result(returncode: int, stdout: str, stderr: str) -> dict:
    """A worker process's result (its last `RESULT {json}` line); RuntimeError with its last error line."""
    lines = [ln for ln in stdout.splitlines() if ln.startswith("RESULT ")]
    if returncode != 0 or not lines:
        raise RuntimeError((stderr.strip().splitlines() or ["?"])[-1][:200])
    return json.loads(lines[-1][7:])


def markdown(rows: list[dict]) -> str:
    base = next((r for r in rows if r["config"] == "proxy_32" and "error" not in r), None)
    out = ["| configuration | particles / env | envs | s / iteration | samples / s | peak RSS [MB] | time vs proxy |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            out.append(f"| {r['config']} | | | failed: {r['error']} | | | |")
            continue
        ratio = r["mean_iteration_s"] / base["mean_iteration_s"] if base else float("nan")
        out.append(f"| {r['config']} | {r['particles_per_env']} | {r['num_envs']} | {r['mean_iteration_s']:.2f} | "
                   f"{r['samples_per_s']:.0f} | {r['peak_rss_mb']:.0f} | {ratio:.2f}x |")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = cli.parser(__doc__, json=True)
    ap.add_argument("--num-envs", type=cli.positive_int, default=1024, help="the paper compares at 1024")
    ap.add_argument("--iterations", type=cli.positive_int, default=2, help="timed iterations after the warm-up")
    ap.add_argument("--configs", default=",".join(CONFIGS), help="comma-separated, of " + ", ".join(CONFIGS))
    ap.add_argument("--device", default="auto", choices=DEVICES, help="where torch runs")
    ap.add_argument("--md", type=Path, default=None, help="also write the markdown table here")
    ap.add_argument("--action-mode", default="joint", choices=("joint", "palm", "synergy"),
                    help="the task's action mode (synergy: 6 palm deltas + a grip, solved by the palm IK)")
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    a = cli.parse(ap, argv)
    names = a.configs.split(",")
    unknown = [n for n in names if n not in CONFIGS]
    if unknown:
        ap.error(f"unknown configuration(s) {unknown}; choose from {sorted(CONFIGS)}")
    device = device_or_usage_error(ap, a.device)
    if a.worker:
        print("RESULT " + json.dumps(worker(a.worker, a.num_envs, a.iterations, a.backend, device,
                                            action_mode=a.action_mode)), flush=True)
        return 0
    rows = []
    for name in names:
        print(f"[train_cost] {name} at {a.num_envs} envs ...", file=sys.stderr, flush=True)
        proc = subprocess.run([sys.executable, __file__, "--worker", name, "--num-envs", str(a.num_envs),
                               "--iterations", str(a.iterations), "--backend", a.backend, "--device", device,
                               "--action-mode", a.action_mode],
                              capture_output=True, text=True, check=False)
        try:
            rows.append(worker_result(proc.returncode, proc.stdout, proc.stderr))
        except RuntimeError as e:
            rows.append({"config": name, "error": str(e)})
        print(f"[train_cost] {name}: {rows[-1].get('mean_iteration_s', 'failed')} s / iteration", file=sys.stderr)
    table = markdown(rows)
    if a.md:
        a.md.parent.mkdir(parents=True, exist_ok=True)
        a.md.write_text(table)
    print(table, file=sys.stderr)
    emit({"benchmark": "train_cost", "num_envs": a.num_envs, "iterations": a.iterations, "results": rows}, a.json,
         backend=a.backend, device=device)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
