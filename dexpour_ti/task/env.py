"""DexPour as a native `gymnasium.vector.VectorEnv`: num_envs worlds in one solver, autoreset in the
same step (`final_obs` / `final_info` for the envs that ended), per-env seeding and subset resets.

The info follows Gymnasium 1.x's vector layout: every entry (nested dicts' too) has its `_key` mask of
the envs it holds; `final_obs` is an object array of the ended envs' last observations (None for the
others), `final_info` holds the ended episodes' figures (zero for the others). `episode_of` reads one
env's episode out of it (task/infos.py).

Observation layout: `OBS_LAYOUT` (docs/task.md lists every index). Actions: "joint" mode, 23 values
in [-1, 1], each the change of that joint's position target this step in units of its scale (arm
0.05 rad, hand 0.1 rad by default; targets accumulate from the previous target, clipped to the
limits); "palm" mode, 6 palm pose deltas (translation, rotation vector, world frame) solved to arm
targets by damped-least-squares IK on the device (robot/palm_ik.py, Pinocchio's checked), plus the 16
finger deltas.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv

from dexpour_ti.backend import ensure_backend
from dexpour_ti.physics import scene
from dexpour_ti.physics.config import Liquid, MugGeometry
from dexpour_ti.robot import constants
from dexpour_ti.robot.palm_ik import BatchedPalmIK, rotation_matrices
from dexpour_ti.robot.pour_scene import build_scene, liquid_points
from dexpour_ti.robot.scripted_grasp import hand_synergy
from dexpour_ti.task import metrics, rewards
from dexpour_ti.task.clamps import CLAMP_COUNTS
from dexpour_ti.task.config import MOTION_TERMS, TERM_NAMES, TaskConfig
from dexpour_ti.task.infos import with_masks

D = constants.DOF
NUM_HAND_DOF = D - constants.NUM_ARM_DOF
PALM_IK_ITERS = 10
"""Damped-least-squares iterations per control step that turn a palm target into arm targets."""
PALM_REACH_TOL = 0.01
"""A palm target whose IK error stays above this [m, rad] is out of the arm's reach."""


#: The optional time observation is the elapsed time over this [s] (the default episode length), the
#: same whatever an env's own time limit: a policy that reads the clock keeps its timing in a shorter
#: or longer episode.
TIME_OBS_SCALE_S = 14.0


def obs_layout(action_dim: int, observe_time: bool = False, observe_targets: bool = False,
               observe_prev_action: bool = True) -> dict[str, slice]:
    """Name -> slice of the observation vector (identical for proxies and fluid). The defaults are the
    paper's observation; the optional parts come after it."""
    sizes = [("q", D), ("qd", D), ("fingertips", 12), ("mug_pos", 3), ("mug_quat", 4), ("mug_vel", 3),
             ("mug_omega", 3), ("target", 3), ("liquid_centroid", 3), ("fingertip_touch", 4)]
    sizes += [("prev_action", action_dim)] if observe_prev_action else []
    sizes += [("joint_targets", D)] if observe_targets else []
    sizes += [("time", 1)] if observe_time else []
    out, i = {}, 0
    for name, n in sizes:
        out[name] = slice(i, i + n)
        i += n
    return out


class DexPourVecEnv(VectorEnv):
    """The pouring task over `cfg.num_envs` envs on the current Taichi backend (if none was initialised,
    the one `DEXPOUR_BACKEND` names, default taichi-cpu)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"], "render_fps": 60}
    """The class's default; an env made with autoreset=False says AutoresetMode.DISABLED in its own."""

    def __init__(self, cfg: TaskConfig | None = None, *, autoreset: bool | AutoresetMode = True,
                 render_mode: str | None = None, render_resolution: tuple[int, int] = (640, 480),
                 render_camera: str = "side") -> None:
        """`autoreset`: True (AutoresetMode.SAME_STEP: an ended env restarts in the step that ended it, its
        last observation in info["final_obs"]; the trainers' mode), AutoresetMode.NEXT_STEP (Gymnasium's
        default: the step after the end restarts it, reward 0, the action ignored; what Gymnasium's
        observation wrappers need), or False / AutoresetMode.DISABLED (ended envs wait for a `reset`).
        `render_mode="rgb_array"`: `render()` draws every env offscreen (GGUI; Vulkan's software driver
        without a GPU) at `render_resolution` (width, height) from `render_camera` (side, top, grasp)."""
        cfg = TaskConfig() if cfg is None else cfg
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        from dexpour_ti.render.scene import CAMERAS

        if render_camera not in CAMERAS:
            raise ValueError(f"unknown camera {render_camera!r}; choose from {CAMERAS}")
        self.render_mode, self.render_resolution, self.render_camera = render_mode, render_resolution, render_camera
        ensure_backend()
        self.cfg = cfg
        if isinstance(autoreset, AutoresetMode):
            mode = autoreset
        elif isinstance(autoreset, bool):
            mode = AutoresetMode.SAME_STEP if autoreset else AutoresetMode.DISABLED
        else:
            raise ValueError(f"autoreset must be a bool or an AutoresetMode, got {autoreset!r}")
        self.autoreset_mode = mode
        self.autoreset = mode == AutoresetMode.SAME_STEP
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.num_envs = B = cfg.num_envs
        lowest, highest = cfg.fills
        if cfg.liquid == Liquid.FLUID and scene.fill_count(MugGeometry(), lowest, cfg.particle_spacing) < 1:
            raise ValueError(f"fill {lowest} at spacing {cfg.particle_spacing} m gives no particle")
        # the highest fill sets the particle capacity
        self.scene = build_scene(B, cfg.liquid, fill=highest, proxy_radius=cfg.proxy_radius,
                                 spacing=cfg.particle_spacing, bowl_xy=cfg.bowl_nominal_xy)
        self.world, self.robot, self.model = self.scene.world, self.scene.robot, self.scene.model
        self.mug, self.bowl = self.world.cfg.mug, self.world.cfg.bowl
        self.ctrl_dt = self.world.cfg.ctrl_dt
        self.max_steps = int(round(cfg.episode_seconds / self.ctrl_dt))
        # action space
        self.action_dim = {"joint": D, "palm": 6 + NUM_HAND_DOF, "synergy": 6 + 1}[cfg.action_mode]
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (self.action_dim,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (B, self.action_dim), np.float32)
        self.layout = obs_layout(self.action_dim, cfg.observe_time, cfg.observe_targets, cfg.observe_prev_action)
        n_obs = max(s.stop for s in self.layout.values())
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (n_obs,), np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (B, n_obs), np.float32)
        self._obs_last = np.zeros((B, n_obs), np.float32)  # each env's last finite observation
        self.joint_scale = np.array([cfg.arm_action_scale] * constants.NUM_ARM_DOF
                                    + [cfg.hand_action_scale] * NUM_HAND_DOF)
        # robot bookkeeping
        self.palm_link = self.model.link_index(constants.PALM_LINK)
        self.tip_links = [self.model.link_index(t) for t in constants.FINGERTIP_LINKS]
        links = self.robot.touch()["link_names"]
        finger_of_link = []
        for name in links:
            li = self.model.link_index(name)
            spheres = np.flatnonzero(self.model.sphere_link == li)
            finger_of_link.append(int(self.robot.sphere_finger.to_numpy()[spheres[0]]))
        self.finger_of_link = np.array(finger_of_link)
        # state
        self.stage = 0
        self.num_spheres = cfg.num_spheres
        self.weights = dict(cfg.weights)
        if cfg.curriculum is not None:
            self.set_stage(0)
        self._rngs = [np.random.default_rng(cfg.seed + i) for i in range(B)]
        self.targets = np.tile(constants.HOME_QPOS, (B, 1))
        self.prev_action = np.zeros((B, self.action_dim))
        self.steps = np.zeros(B, np.int64)
        self.ended = np.zeros(B, bool)  # the envs whose episode ended, until reset (not in SAME_STEP mode)
        self.empty_steps = np.zeros(B, np.int64)
        self.fell_ever = np.zeros(B, bool)  # the mug lay on the floor / left the workspace during the episode
        self.left_ever = np.zeros(B, bool)
        # the counted clamps over the episode (CLAMP_COUNTS)
        self.ep_counts = {k: np.zeros(B, np.int64) for k in CLAMP_COUNTS}
        self.settle_steps = max(int(round(cfg.settle_seconds / self.ctrl_dt)), 1)
        self.mug_vel_prev = np.zeros((B, 3))
        self.bowl_xy = np.tile(np.asarray(cfg.bowl_nominal_xy, float), (B, 1))
        self.particle_count = np.zeros(B, np.int64)
        self.fill = np.full(B, cfg.fill)  # each env's fill in its current episode
        self.tracker = metrics.EpisodeTracker(B, list(TERM_NAMES))
        # palm and synergy modes: each env's palm target pose (world), unset until its first action
        self.palm_ik = BatchedPalmIK(self.model, B) if cfg.action_mode != "joint" else None
        self._palm_pos, self._palm_rot = np.zeros((B, 3)), np.tile(np.eye(3), (B, 1, 1))
        self._palm_set = np.zeros(B, bool)
        self.grip = np.zeros(B)  # synergy mode: the grip coordinate, 0 open .. 1 closed
        self.palm_reanchors = np.zeros(B, np.int64)  # over the episode: palm targets out of reach (see below)
        self._last = None

    # ------------------------------------------------------------------ curriculum
    def set_stage(self, stage: int) -> None:
        """Move to curriculum stage `stage` (0-based): its sphere count (from the next reset of each env)
        and its motion penalty weights (at once)."""
        if self.cfg.curriculum is None:
            raise ValueError("this env has no curriculum (TaskConfig.curriculum is None)")
        if not 0 <= stage < len(self.cfg.curriculum):
            raise ValueError(f"stage must be in 0..{len(self.cfg.curriculum) - 1}, got {stage}")
        st = self.cfg.curriculum[stage]
        self.stage = stage
        self.num_spheres = st.num_spheres
        for t in MOTION_TERMS:
            self.weights[t] = float(getattr(st, t))

    # ------------------------------------------------------------------ resets
    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        """Reset all envs, or those `options["env_ids"]` lists or `options["reset_mask"]` (num_envs bools,
        Gymnasium's subset reset) marks; seed: one int (env i gets seed + i) or one per env. The vector
        env's own generator (`np_random`, `np_random_seed`) takes the int, or a list's first entry.

        `options["elapsed_steps"]` (num_envs ints in [0, max_steps)): each reset env's new episode starts
        with that many control steps already counted, so it reaches its time limit that much earlier
        (rsl_rl's `init_at_random_ep_len`: a trainer's first episodes end at different times instead of
        all together). The state is the same fresh reset; only the step count (and the time observation)
        differ.

        `options["fill"]` (one fraction, or num_envs): the fill of the reset envs' new episodes instead of
        the config's (its fill, or a draw from its fill_range), in (0, the config's highest fill]."""
        env_ids = np.arange(self.num_envs)
        if options and options.get("env_ids") is not None:
            env_ids = np.asarray(options["env_ids"], np.int64)
        elif options and options.get("reset_mask") is not None:
            mask = np.asarray(options["reset_mask"])
            if mask.shape != (self.num_envs,) or mask.dtype != bool:
                raise ValueError(f"options['reset_mask'] must be {self.num_envs} bools, got {mask!r}")
            env_ids = np.flatnonzero(mask)
        elapsed = None if not options or options.get("elapsed_steps") is None else np.asarray(options["elapsed_steps"])
        if elapsed is not None and (elapsed.shape != (self.num_envs,) or elapsed.dtype.kind not in "iu"
                                    or (elapsed < 0).any() or (elapsed >= self.max_steps).any()):
            raise ValueError(f"options['elapsed_steps'] must be {self.num_envs} integers in [0, {self.max_steps}), "
                             f"got {elapsed!r}")
        fills = None
        if options and options.get("fill") is not None:
            raw, highest = np.asarray(options["fill"], float).reshape(-1), self.cfg.fills[1]
            if raw.size not in (1, self.num_envs) or not ((raw > 0) & (raw <= highest + 1e-12)).all():
                raise ValueError(f"options['fill'] must be one or {self.num_envs} fractions in (0, {highest}] "
                                 f"(the config's highest fill sets the capacity), got {options['fill']!r}")
            fills = np.broadcast_to(raw, (self.num_envs,)).copy()
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if np.isscalar(seed) else list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed must be an int or {self.num_envs} ints, got {len(seeds)}")
            super().reset(seed=int(seeds[0]))
            for i in env_ids:
                self._rngs[i] = np.random.default_rng(seeds[i])
        self.reset_envs(env_ids, fills=None if fills is None else fills[env_ids])
        if elapsed is not None:
            self.steps[env_ids] = elapsed[env_ids]
        self._reward_state()
        obs = self._observe()
        self._obs_last = obs.copy()
        return obs, {}

    def reset_envs(self, env_ids: np.ndarray, fills: np.ndarray | None = None) -> None:
        """Re-randomise and restart the listed envs (at `fills`, one per listed env, instead of the
        config's fill); the others are not touched."""
        env_ids = np.asarray(env_ids, np.int64)
        if len(env_ids) == 0:
            return
        cfg = self.cfg
        r = cfg.randomisation
        mug_xy, bowl_xy, q0 = [], [], []
        for i in env_ids:
            g = self._rngs[i]
            mug_xy.append(np.asarray(cfg.mug_nominal_xy) + g.uniform(-1, 1, 2) * np.asarray(r.mug_xy))
            bowl_xy.append(np.asarray(cfg.bowl_nominal_xy) + g.uniform(-1, 1, 2) * np.asarray(r.bowl_xy))
            q0.append(np.clip(constants.HOME_QPOS + g.uniform(-1, 1, D) * r.joint_noise,
                              constants.POSITION_LOWER, constants.POSITION_UPPER))
            if cfg.fill_range is not None:  # drawn last: a fixed-fill env's draws are those without a range
                self.fill[i] = g.uniform(*cfg.fill_range)
        if fills is not None:
            self.fill[env_ids] = fills
        mug_xy, bowl_xy, q0 = np.array(mug_xy), np.array(bowl_xy), np.array(q0)
        mug_pos = np.concatenate([mug_xy, np.zeros((len(env_ids), 1))], axis=1)
        self.world.set_mug_pose(env_ids, mug_pos)
        self.world.set_bowl_position(env_ids, bowl_xy)
        self.bowl_xy[env_ids] = bowl_xy
        self._fill_mugs(env_ids, mug_pos)
        q_all, qd_all = self.robot.state()
        q_all[env_ids] = q0
        qd_all[env_ids] = 0.0
        self.targets[env_ids] = q0
        self.robot.reset(q_all, qd_all, targets=self.targets)
        self.prev_action[env_ids] = 0.0
        self.steps[env_ids] = 0
        self.ended[env_ids] = False
        self.empty_steps[env_ids] = 0
        self.fell_ever[env_ids] = False
        self.left_ever[env_ids] = False
        for v in self.ep_counts.values():
            v[env_ids] = 0
        self.mug_vel_prev[env_ids] = 0.0
        self.tracker.reset(env_ids)
        self._palm_set[env_ids] = False
        self.grip[env_ids] = 0.0
        self.palm_reanchors[env_ids] = 0

    def _fill_mugs(self, env_ids: np.ndarray, mug_pos: np.ndarray) -> None:
        """Fill the listed envs' mugs (frames at mug_pos) to their `self.fill`; envs of one fill share a call."""
        cfg = self.cfg
        fills = self.fill[env_ids]
        for f in np.unique(fills):
            sel = fills == f
            local, mass = liquid_points(self.mug, cfg.liquid, float(f), num_proxies=self.num_spheres,
                                        proxy_radius=cfg.proxy_radius, spacing=cfg.particle_spacing)
            self.scene.place_liquid(env_ids[sel], mug_pos[sel], points=local, mass=mass)
            self.particle_count[env_ids[sel]] = len(local)

    # ------------------------------------------------------------------ stepping
    def _check_action(self, actions) -> np.ndarray:
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, self.action_dim):
            raise ValueError(f"actions must have shape ({self.num_envs}, {self.action_dim}) "
                             f"[{self.cfg.action_mode} mode], got {a.shape}")
        bad = ~np.isfinite(a).all(axis=1)
        if bad.any():
            raise ValueError(f"actions of envs {np.flatnonzero(bad).tolist()} contain NaN or inf")
        return np.clip(a, -1.0, 1.0)

    def _apply_action(self, a: np.ndarray) -> None:
        if self.cfg.action_mode == "joint":
            self.targets = self.targets + a * self.joint_scale
        else:
            self._move_palm_targets(a[:, :6])
            if self.cfg.action_mode == "palm":
                self.targets[:, constants.NUM_ARM_DOF :] += a[:, 6:] * self.cfg.hand_action_scale
            else:
                self.grip = 0.5 * (a[:, 6] + 1.0)  # absolute: the mean action is the posture explored about
                self.targets[:, constants.NUM_ARM_DOF :] = hand_synergy(self.grip)
        self.targets = np.clip(self.targets, constants.POSITION_LOWER, constants.POSITION_UPPER)
        self.robot.set_targets(self.targets)

    def _move_palm_targets(self, a: np.ndarray) -> None:
        """Palm and synergy modes: move each env's palm target pose by a (B, 6) (translation, rotation
        vector, in units of palm_action_scale) and solve the arm's targets by IK, every env at once on the
        device (`robot.palm_ik`, Pinocchio's `ik.solve_pose` batched). A target the arm cannot reach (IK
        error above PALM_REACH_TOL) is replaced by the pose it reached, so that it does not run away
        outside the workspace; counted in `palm_reanchors`."""
        dp_max, dr_max = self.cfg.palm_action_scale
        unset = ~self._palm_set
        if unset.any():  # a fresh episode: the target starts at the palm pose of the joint targets
            pos, rot = self.palm_ik.palm_pose(self.targets)
            self._palm_pos[unset], self._palm_rot[unset] = pos[unset], rot[unset]
            self._palm_set[:] = True
        rot = rotation_matrices(a[:, 3:6] * dr_max) @ self._palm_rot
        pos = self._palm_pos + a[:, :3] * dp_max
        sol, err = self.palm_ik.solve(self.targets, pos, rot, iters=PALM_IK_ITERS, tol=1e-4)
        self.targets[:, : constants.NUM_ARM_DOF] = sol[:, : constants.NUM_ARM_DOF]
        far = err > PALM_REACH_TOL
        if far.any():
            reached_pos, reached_rot = self.palm_ik.palm_pose()
            pos[far], rot[far] = reached_pos[far], reached_rot[far]
            self.palm_reanchors[far] += 1
        self._palm_pos, self._palm_rot = pos, rot

    def step(self, actions):
        a = self._check_action(actions)
        restart = self.ended.copy()  # NEXT_STEP mode: the envs this step restarts
        if restart.any() and self.autoreset_mode == AutoresetMode.DISABLED:
            raise RuntimeError(f"the episodes of envs {np.flatnonzero(self.ended).tolist()} have ended and this env "
                               "does not reset them (autoreset=False): reset them first, e.g. "
                               "reset(options={'env_ids': ids})")
        self._apply_action(a)
        self.robot.step()
        self.steps += 1
        self.prev_action = a
        st = self._reward_state()
        rew = rewards.compute(st, self.cfg, self.weights)
        counts = self._last["counts"]
        total = np.maximum(self.particle_count, 1)
        in_mug = counts["in_mug"] / total
        in_bowl = counts["in_bowl"] / total
        spilled = counts["spilled"] / total
        blown = self.world.blown_up_envs().astype(bool)
        obs = self._observe()
        bad_obs = ~np.isfinite(obs).all(axis=1)
        blown |= bad_obs
        obs[blown] = self._obs_last[blown]  # its last finite observation: the value bootstraps from there
        mug_xy = np.linalg.norm(st.mug_pos[:, :2], axis=1)
        fallen = rewards.fallen(st)
        left = mug_xy > self.cfg.workspace_radius
        self.fell_ever |= fallen
        self.left_ever |= left
        empty = in_mug <= self.cfg.success_in_mug_fraction
        self.empty_steps = np.where(empty, self.empty_steps + 1, 0)
        success = (self.empty_steps >= self.settle_steps) & (in_bowl > spilled)
        terminated = success
        if self.cfg.end_on_failure:
            terminated = terminated | fallen | left
        # a blown-up env is cut off, not ended: a terminal reward of 0 would be a way out of the penalties
        terminated &= ~blown
        truncated = ((self.steps >= self.max_steps) | blown) & ~terminated
        reward = np.where(blown, 0.0, rew.total)
        self.tracker.update(rew, st, in_bowl, spilled, blown)
        step_counts = self.robot.clamp_counts()
        for k, v in step_counts.items():
            self.ep_counts[k] += v
        info: dict[str, Any] = with_masks({
            "reward_terms": {k: v.copy() for k, v in rew.weighted.items()},
            "reward_raw": {k: v.copy() for k, v in rew.raw.items()},
            "gates": {k: v.copy() for k, v in rew.gates.items()},
            "transfer_efficiency": in_bowl, "spilled_fraction": spilled, "in_mug_fraction": in_mug,
            "success": success, "blown_up": blown, "stage": np.full(self.num_envs, self.stage), **step_counts,
        }, ~restart)
        if restart.any():  # NEXT_STEP: the ended envs start afresh; the step they took from the end is dropped
            ids = np.flatnonzero(restart)
            self.reset_envs(ids)
            self._reward_state()
            obs[ids] = self._observe()[ids]
            reward[ids], terminated[ids], truncated[ids] = 0.0, False, False
        done = terminated | truncated
        if done.any():
            ids = np.flatnonzero(done)
            final_info = self.tracker.episode_info(ids, success=success, fallen=self.fell_ever.copy(),
                                                   left=self.left_ever.copy(), blown=blown)
            final_info.update({k: v.copy() for k, v in self.ep_counts.items()})  # the episode's sums
            final_info["palm_reanchors"] = self.palm_reanchors.copy()
            final_info["fill"] = self.fill.copy()
            if self.autoreset:  # (otherwise the observation itself is the final one)
                final_obs = np.full(self.num_envs, None, dtype=object)
                for i in ids:
                    final_obs[i] = obs[i].copy()
                info["final_obs"] = final_obs
                info["_final_obs"] = done.copy()
            info["final_info"] = with_masks(final_info, done)
            info["_final_info"] = done.copy()
            if self.autoreset:
                self.reset_envs(ids)
                self._reward_state()  # the restarted envs' state, for last_state()
                obs[ids] = self._observe()[ids]
            else:
                self.ended[ids] = True
        self._obs_last = obs.copy()
        return obs, reward.astype(np.float64), terminated, truncated, info

    # ------------------------------------------------------------------ reading the state
    def _reward_state(self) -> rewards.RewardState:
        """Read everything the reward and the observation need from the device, once, into self._last."""
        links = self.robot.kin.link_positions()
        q, qd = self.robot.state()
        pos, quat = self.world.mug_pose()
        vel, omega = self.world.mug_velocity()
        axis = scene.quat_to_matrix(quat)[:, :, 2]
        touch = self.robot.touch()
        lc = touch["link_contact"]
        finger_touch = np.stack([lc[:, self.finger_of_link == f].any(axis=1) for f in range(4)], axis=1)
        counts = self.scene.accounting.counts()  # and the liquid's centroid, on the device
        centroid = counts["centroid"].astype(np.float64)
        acc = (vel - self.mug_vel_prev) / self.ctrl_dt
        self.mug_vel_prev = vel.astype(np.float64)
        rim = np.concatenate([self.bowl_xy, np.full((self.num_envs, 1), self.bowl.rim_height)], axis=1)
        pour_point = rim + np.array([0.0, 0.0, self.cfg.gates.pour_above_rim])  # where rho looks
        st = rewards.RewardState(
            palm=links[:, self.palm_link].astype(np.float64), tips=links[:, self.tip_links].astype(np.float64),
            mug_pos=pos.astype(np.float64), mug_axis=axis, mug_vel=vel.astype(np.float64),
            mug_omega=omega.astype(np.float64), mug_acc=acc, pour_point=pour_point, container=rim,
            finger_touch=finger_touch, link_contacts=lc[:, self.finger_of_link >= 0].sum(axis=1),
            in_bowl_fraction=counts["in_bowl"] / np.maximum(self.particle_count, 1), mug_radius=self.mug.outer_radius,
            mug_height=self.mug.height)
        self._last = {"state": st, "q": q, "qd": qd, "quat": quat, "counts": counts, "centroid": centroid,
                      "bowl_rim": rim, "tip_contact": touch["fingertip_contact"]}
        return st

    def _observe(self) -> np.ndarray:
        """The observation of the state last read by `_reward_state`."""
        L = self._last
        st = L["state"]
        parts = {"q": L["q"], "qd": L["qd"], "fingertips": st.tips.reshape(self.num_envs, 12),
                 "mug_pos": st.mug_pos, "mug_quat": L["quat"], "mug_vel": st.mug_vel, "mug_omega": st.mug_omega,
                 "target": L["bowl_rim"], "liquid_centroid": L["centroid"] - st.grasp_point,
                 "fingertip_touch": L["tip_contact"], "prev_action": self.prev_action,
                 "joint_targets": self.targets, "time": (self.steps * self.ctrl_dt / TIME_OBS_SCALE_S)[:, None]}
        obs = np.zeros(self.observation_space.shape, np.float32)
        for k, sl in self.layout.items():
            obs[:, sl] = parts[k]
        return obs

    def last_state(self) -> rewards.RewardState:
        """The reward state after the last step or reset (restarted envs: their new episode's)."""
        return self._last["state"]

    def robot_q(self) -> np.ndarray:
        """Joint positions [rad], (num_envs, 23), as last read."""
        return self._last["q"]

    def render(self) -> tuple[np.ndarray, ...] | None:
        """With render_mode "rgb_array": one (H, W, 3) uint8 frame per env, the scene as it stands now
        (Gymnasium's convention for vector envs); None without a render mode."""
        if self.render_mode is None:
            return None
        from dexpour_ti.render.scene import frame_states, shared_renderer

        r = shared_renderer(self.mug, self.bowl, self.render_resolution, self.world.capacity)
        return tuple(r.render(st, self.render_camera) for st in frame_states(self.world, self.robot, range(self.num_envs)))

    def close_extras(self, **kwargs) -> None:
        pass
