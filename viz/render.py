"""Episodes of the DexPour scene drawn offscreen (dexpour_ti/render): PNG frames, an MP4 (and a GIF).

    python viz/render.py --policy expert --liquid fluid --fill 0.7 --out runs/frames
    python viz/render.py --policy expert --side-by-side --fill 0.7 --out runs/frames_both   # proxy | fluid
    python viz/render.py --checkpoint runs/ppo/RUN/policy.pt --liquid fluid --camera top --out runs/frames_ppo

`render_episode` is the API for evaluation scripts (train/eval.py --video); the drawing itself
(`SceneRenderer`, `FrameState`, meshes, cameras) lives in dexpour_ti/render/scene.py.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from dexpour_ti import cli  # noqa: E402
from dexpour_ti.task.infos import episode_of  # noqa: E402

if TYPE_CHECKING:
    from dexpour_ti.task.env import DexPourVecEnv

from dexpour_ti.render.scene import (  # noqa: E402,F401  (the drawing API, re-exported for the scripts)
    BACKGROUND, BOWL_COLOUR, CAMERAS, FLOOR_COLOURS, FLUID_COLOUR, LIQUID_LABELS, MUG_COLOUR, PROXY_COLOUR, CameraPose,
    FrameState, SceneRenderer, caption, colour_mask, filled_rows, liquid_mask, tile)
from dexpour_ti.render.scene import frame_state as _frame_state  # noqa: E402


def frame_state(env: DexPourVecEnv, env_index: int = 0, *, robot: bool = True) -> FrameState:
    """Read env `env_index` of a DexPourVecEnv (its world and the robot's FK) into a FrameState."""
    return _frame_state(env.world, env.robot if robot else None, env_index)


# ====================================================================== episodes and videos
Policy = Callable[[np.ndarray], np.ndarray]
"""obs (num_envs, obs_dim) -> actions (num_envs, action_dim) in [-1, 1]."""


@dataclasses.dataclass
class EpisodeVideo:
    """What `render_episode` wrote and how long it took."""

    out_dir: Path
    num_frames: int
    frames: list[Path]
    """The PNG files (none with png=False)."""
    mp4: Path | None
    gif: Path | None
    steps: int
    """Control steps simulated (the longest of the episodes shown)."""
    render_s_per_frame: float
    """Mean wall time of drawing one frame and writing its PNG [s]."""
    sim_s_per_step: float
    """Mean wall time of one env step with the policy [s]."""
    final_info: list[dict[str, float]]
    """Per rendered panel, the episode's metrics from the env's `final_info` (empty if it did not end)."""


def make_task_env(liquid: str, fill: float, seed: int, *, num_envs: int = 1, episode_seconds: float | None = None,
                  overrides: dict[str, Any] | None = None) -> DexPourVecEnv:
    """A DexPourVecEnv for rendering (autoreset off, no curriculum), as train/eval.py builds it.

    `overrides`: further TaskConfig fields (a trained policy's action mode, ...)."""
    from dexpour_ti.physics.config import Liquid
    from dexpour_ti.task.config import TaskConfig
    from dexpour_ti.task.env import DexPourVecEnv

    try:
        liq = Liquid[liquid.upper()]
    except KeyError:
        raise ValueError(f"unknown liquid {liquid!r}: use proxy or fluid") from None
    kw: dict[str, Any] = dict(overrides or {})
    kw.update(num_envs=num_envs, liquid=liq, fill=fill, curriculum=None, seed=seed)
    if episode_seconds is not None:
        kw["episode_seconds"] = episode_seconds
    return DexPourVecEnv(TaskConfig(**kw), autoreset=False)


def make_policy(env: DexPourVecEnv, policy: str = "expert", *, seed: int = 0) -> Policy:
    """The policy callable of a baseline: "expert" (ScriptedExpert) or "random" (uniform actions)."""
    if policy == "expert":
        from dexpour_ti.task.expert import ScriptedExpert

        expert = ScriptedExpert(env)
        return lambda obs: expert.act()
    if policy == "random":
        rng = np.random.default_rng(seed)
        return lambda obs: rng.uniform(-1.0, 1.0, (env.num_envs, env.action_dim))
    raise ValueError(f"unknown policy {policy!r}: use expert or random, or --checkpoint PATH")


def load_checkpoint(path: str | Path) -> tuple[Policy, dict[str, Any]]:
    """A trained policy via the trainer's `train.policy_io.load_policy` (imported only here), and the
    TaskConfig fields it was trained with that shape its spaces (plus its episode length)."""
    try:
        from train.policy_io import load_policy
    except ModuleNotFoundError as err:
        raise ImportError(f"a checkpoint needs the trainer's train/policy_io.py (load_policy(path) -> policy), "
                          f"which cannot be imported ({err}); render --policy expert or random meanwhile") from None
    loaded = load_policy(path)
    return loaded, loaded.task_overrides()


def render_episode(envs: DexPourVecEnv | Sequence[DexPourVecEnv], policies: Policy | Sequence[Policy],
                   out_dir: str | Path, *, renderer: SceneRenderer | None = None, camera: str = "side",
                   every: int = 4, env_index: int | None = 0, seed: int | None = None, fps: float = 30.0,
                   png: bool = True, mp4: bool = True, gif: bool = False, max_steps: int | None = None,
                   progress: bool = True, name: str = "episode",
                   labels: Sequence[str] | None = None) -> EpisodeVideo:
    """Run one episode per env (all envs side by side, left to right) and write its video.

    Each env (made with autoreset=False) is reset (with `seed`, if given) and stepped with its policy
    until the episode of the rendered env ends (`env_index`; None: all its envs, tiled in a grid);
    an env that ended first keeps showing its last state (drawn in the step it ended; it then idles
    in a fresh episode). Every `every`-th step (and the first and
    last state) becomes a frame: `out_dir/frame_00000.png`..., `out_dir/{name}.mp4` at `fps`, and
    with `gif` a half-size `out_dir/{name}.gif`. Several envs: the same policy and seed in proxy and
    fluid give the side-by-side comparison. Each panel is captioned with its label (`labels`, one
    per env, default none) and the episode time. Earlier `frame_*.png` in `out_dir` are removed.
    """
    import imageio.v2 as imageio

    envs = [envs] if not isinstance(envs, Sequence) else list(envs)
    policies = [policies] * len(envs) if callable(policies) else list(policies)
    if len(policies) != len(envs):
        raise ValueError(f"{len(envs)} envs but {len(policies)} policies")
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    for e in envs:
        if e.autoreset:
            raise ValueError("render_episode needs envs made with autoreset=False (the last frame must show "
                             "the end of the episode, not the next one's start)")
    if renderer is None:
        cap = max(e.world.capacity for e in envs)
        renderer = SceneRenderer(mug=envs[0].mug, bowl=envs[0].bowl, max_particles=cap)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("frame_*.png"):
        old.unlink()
    ids = [list(range(e.num_envs)) if env_index is None else [env_index] for e in envs]
    obs = [e.reset(seed=seed)[0] for e in envs]
    done = [np.zeros(e.num_envs, bool) for e in envs]
    finals: list[dict[int, dict[str, float]]] = [{} for _ in envs]
    last_img: list[list[np.ndarray | None]] = [[None] * len(i) for i in ids]
    frozen = [[False] * len(i) for i in ids]  # the panel showed its episode's last state
    limit = max_steps if max_steps is not None else max(e.max_steps for e in envs)
    writer = imageio.get_writer(out / f"{name}.mp4", fps=fps, codec="libx264", quality=7,
                                macro_block_size=16, ffmpeg_log_level="error") if mp4 else None
    gif_frames: list[np.ndarray] = []
    frames: list[Path] = []
    t_render = t_sim = 0.0
    step = n_frames = 0

    def draw(k: int, j: int) -> None:
        """Panel j of env group k: its env as it stands, captioned."""
        e, i = envs[k], ids[k][j]
        text = f"{labels[k]}  " if labels else ""
        text += f"t = {e.steps[i] * e.ctrl_dt:.1f} s" + (f"  (env {i})" if len(ids[k]) > 1 else "")
        last_img[k][j] = caption(renderer.render_env(e, i, camera), text)

    def shoot() -> None:
        nonlocal t_render, n_frames
        t0 = time.perf_counter()
        panels = []
        for k, e in enumerate(envs):
            for j, i in enumerate(ids[k]):
                if not frozen[k][j]:  # an ended panel keeps showing its final frame (drawn as it ended)
                    draw(k, j)
            panels.append(last_img[k][0] if len(ids[k]) == 1 else tile(last_img[k]))
        img = np.concatenate(panels, axis=1) if len(panels) > 1 else panels[0]
        if png:
            path = out / f"frame_{n_frames:05d}.png"
            imageio.imwrite(path, img)
            frames.append(path)
        n_frames += 1
        if writer is not None:
            writer.append_data(img)
        if gif:
            gif_frames.append(img[::2, ::2])
        t_render += time.perf_counter() - t0

    shoot()
    while step < limit and not all(d[i].all() for d, i in zip(done, ids)):
        t0 = time.perf_counter()
        for k, e in enumerate(envs):
            if all(done[k][i] for i in ids[k]):
                continue
            obs[k], _, term, trunc, info = e.step(policies[k](obs[k]))
            ended = (term | trunc) & ~done[k]
            for i in np.flatnonzero(ended):
                finals[k][int(i)] = episode_of(info["final_info"], i)
            done[k] |= term | trunc
            for j, i in enumerate(ids[k]):  # a rendered env's last state, drawn before it idles in a fresh episode
                if ended[i]:
                    draw(k, j)
                    frozen[k][j] = True
            if (term | trunc).any() and not all(done[k][i] for i in ids[k]):
                obs[k], _ = e.reset(options={"env_ids": np.flatnonzero(term | trunc)})
        step += 1
        t_sim += time.perf_counter() - t0
        if step % every == 0 or all(d[i].all() for d, i in zip(done, ids)) or step == limit:
            shoot()
        if progress and step % 60 == 0:
            print(f"[render] t = {step * envs[0].ctrl_dt:.0f} s, {n_frames} frames", file=sys.stderr, flush=True)
    if writer is not None:
        writer.close()
    gif_path = None
    if gif:
        gif_path = out / f"{name}.gif"
        imageio.mimsave(gif_path, gif_frames, duration=1000.0 / fps, loop=0)
    return EpisodeVideo(out_dir=out, num_frames=n_frames, frames=frames, mp4=out / f"{name}.mp4" if mp4 else None,
                        gif=gif_path, steps=step, render_s_per_frame=t_render / max(n_frames, 1),
                        sim_s_per_step=t_sim / max(step, 1),
                        final_info=[finals[k].get(i, {}) for k in range(len(envs)) for i in ids[k]])


# ====================================================================== command line
def _resolution(text: str) -> tuple[int, int]:
    w, h = (int(x) for x in text.lower().split("x"))
    return w, h


def main(argv: list[str] | None = None) -> int:
    p = cli.parser(__doc__, liquid="fluid", seed=3)
    p.add_argument("--policy", default="expert", choices=("expert", "random"))
    p.add_argument("--checkpoint", default=None, help="a trained policy file (policy.pt) or run folder, read by "
                                                      "train.policy_io.load_policy; overrides --policy")
    p.add_argument("--fill", type=cli.fill_fraction, default=0.7, help="fill level of the mug (fraction of its capacity)")
    p.add_argument("--out", type=Path, default=Path("runs/frames"))
    p.add_argument("--every", type=cli.positive_int, default=4, help="one frame every K control steps (60 steps per second)")
    p.add_argument("--fps", type=cli.positive_float, default=30.0, help="playback frame rate of the MP4 / GIF")
    p.add_argument("--gif", action="store_true", help="also write a half-size GIF")
    p.add_argument("--no-png", action="store_true", help="write the video only")
    p.add_argument("--camera", default="side", choices=CAMERAS)
    p.add_argument("--episode-seconds", type=cli.positive_float, default=None, help="episode time limit [s] (default: the task's)")
    p.add_argument("--side-by-side", action="store_true", help="proxy (left) and fluid (right), same policy and seed")
    p.add_argument("--num-envs", type=cli.positive_int, default=1)
    p.add_argument("--env", type=int, default=0, help="which env of the batch to render")
    p.add_argument("--grid", action="store_true", help="render every env of the batch, tiled")
    p.add_argument("--resolution", type=_resolution, default=(960, 544), help="WxH of one panel [px]")
    args = cli.parse(p, argv)
    from dexpour_ti.backend import init_backend

    init_backend(args.backend, quiet=True)
    overrides: dict[str, Any] = {}
    loaded = None
    if args.checkpoint is not None:
        try:
            loaded, overrides = load_checkpoint(args.checkpoint)
        except (ImportError, ValueError, OSError) as e:  # the loader's PolicyFileError is a ValueError
            p.error(f"--checkpoint {args.checkpoint}: {e}")
    liquids = ("proxy", "fluid") if args.side_by_side else (args.liquid,)
    envs = [make_task_env(liq, args.fill, args.seed, num_envs=args.num_envs, episode_seconds=args.episode_seconds,
                          overrides=overrides) for liq in liquids]
    if loaded is not None:
        for e in envs:
            if hasattr(loaded, "check_env"):
                loaded.check_env(e)
        policies = [loaded] * len(envs)
    else:
        policies = [make_policy(e, args.policy, seed=args.seed) for e in envs]
    renderer = SceneRenderer(mug=envs[0].mug, bowl=envs[0].bowl, resolution=args.resolution,
                             max_particles=max(e.world.capacity for e in envs))
    who = args.checkpoint or args.policy
    name = f"{Path(who).stem}_{'proxy_vs_fluid' if args.side_by_side else args.liquid}_{args.camera}"
    t0 = time.perf_counter()
    try:
        res = render_episode(envs, policies, args.out, renderer=renderer, camera=args.camera, every=args.every,
                             env_index=None if args.grid else args.env, seed=args.seed, fps=args.fps,
                             png=not args.no_png, gif=args.gif, name=name,
                             labels=[LIQUID_LABELS[liq] for liq in liquids])
    finally:
        renderer.close()
    wall = time.perf_counter() - t0
    n = res.num_frames
    n_particles = [int(e.world.num_active_particles().max()) for e in envs]
    where = f"{args.out}/frame_*.png, " if not args.no_png else ""
    print(f"wrote {n} frames ({res.steps} steps, one frame every {args.every}) to {where}{res.mp4}"
          + (f", {res.gif}" if res.gif else ""))
    print(f"time per frame: {wall / max(n, 1) * 1e3:.0f} ms in all ({wall:.0f} s): drawing + PNG "
          f"{res.render_s_per_frame * 1e3:.0f} ms, simulation {res.sim_s_per_step * 1e3:.0f} ms/step x {args.every}; "
          f"{args.num_envs} env(s) x {len(envs)} ({'/'.join(liquids)}), {n_particles} particles per env, "
          f"{renderer.resolution[0]}x{renderer.resolution[1]} px per panel, robot {renderer.robot_num_faces} triangles")
    panels = [(liq, i) for liq in liquids for i in (range(args.num_envs) if args.grid else [args.env])]
    for (liq, i), info in zip(panels, res.final_info):
        if info:
            print(f"{liq} env {i}: transfer efficiency {info.get('transfer_efficiency', float('nan')):.3f}, "
                  f"spilled {info.get('spilled_fraction', float('nan')):.3f}, episode {res.steps} steps")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
