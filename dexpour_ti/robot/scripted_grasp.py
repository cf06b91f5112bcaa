"""A scripted side grasp of the standing mug: joint targets over time from Pinocchio IK.

Phases (s): approach the pre-grasp pose [0, 1] -> swing the thumb to the mug's side [1, 1.5] ->
palm to the mug wall [1.5, 2] -> close the thumb [2, 2.3] and the fingers [2, 2.7] (closing the
fingers first pushed the mug 4 cm sideways and tipped it) -> lift [3.2, 4.7], smoothstep -> hold.
The hand is only ever commanded through joint targets; whatever holds the mug is contact friction.
With `close=False` the fingers stay open (the control experiment).

The thumb is a post on two joint stops, the fingers squeeze the mug against it. Its base joint
(joint_12.0, axis along the fingers' squeeze) carries the mug's weight on the thumb side, and at its
upper limit (1.396) the weight presses it into the stop; joint_13.0 is where the squeeze presses it,
so it is commanded to its upper limit (1.163) as well. The thumb used to close beyond contact
(joint_13.0 to 0.86, joint_14.0 to 1.0) while touching the wall: the drive-limited flexion walked it up
the wall, off the joint_12.0 stop (to 1.25), and at lift-off the weight pushed it back down to the
stop: the thumb side of the mug dropped about 12 mm and the mug tilted 10 deg (proxies) / 6 deg (fluid).

The palm stops 25 mm short of the wall (`palm_to_wall`): with the thumb's stops holding in the contact
solve, a palm 15 mm off let the mug pivot about the post at lift-off (6.8 deg, proxies).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from dexpour_ti.robot import constants, ik

#: Hand posture for the approach: the home pose's (fingers nearly straight, thumb up and out of the way).
HAND_OPEN = constants.HOME_QPOS[constants.NUM_ARM_DOF :].copy()
#: Thumb rotated to the mug's side: joints 12 and 13 at their upper limits (the stops the load will press
#: them against, see the module docstring), joint 14 part flexed, 15 mm or more clear of the wall at the
#: pre-grasp and contact palm poses.
THUMB_SIDE = np.array([1.396, 1.163, 0.6, 0.0])
#: Closing targets. Fingers: beyond contact, so that the drives saturate at their effort limit and
#: squeeze. Thumb: joints 12 and 13 stay on their stops; joint 14 flexes a little beyond where the
#: distal link (link_15.0) meets the wall, 7 cm up, opposite the fingertips (it settles at 0.87: the
#: post takes the fingers' squeeze, 15 N, and nearly all the weight, on the joint_12.0 stop).
HAND_CLOSED = np.array([0.0, 1.0, 1.0, 1.0] * 3 + [1.396, 1.163, 0.95, 0.0])


def hand_synergy(grip: np.ndarray) -> np.ndarray:
    """The 16 Allegro targets [rad] along a one-dimensional grasp synergy (an eigengrasp, Ciocarlie et al.
    2007) through this module's three postures, (B,) -> (B, 16): grip 0 HAND_OPEN, 0.5 the thumb at the
    mug's side (THUMB_SIDE), 1 HAND_CLOSED; linear in between."""
    g = np.clip(np.asarray(grip, float), 0.0, 1.0)[:, None]
    swing = np.clip(2.0 * g, 0.0, 1.0)
    close = np.clip(2.0 * g - 1.0, 0.0, 1.0)
    h = np.tile(HAND_OPEN, (g.shape[0], 1))
    h[:, 12:] += (THUMB_SIDE - HAND_OPEN[12:]) * swing + (HAND_CLOSED[12:] - THUMB_SIDE) * close
    h[:, :12] += (HAND_CLOSED[:12] - HAND_OPEN[:12]) * close
    return h


def smoothstep(s: float) -> float:
    """0 -> 1 with zero slope at both ends (no velocity jump that would jerk the held mug)."""
    s = float(np.clip(s, 0.0, 1.0))
    return s * s * (3.0 - 2.0 * s)


@dataclass(frozen=True, kw_only=True)
class GraspTimes:
    """Phase boundaries [s]."""

    reach: float = 1.0
    thumb: float = 1.5
    contact: float = 2.0
    fingers: float = 2.7
    thumb_close: tuple[float, float] = (2.0, 2.3)
    lift: tuple[float, float] = (3.2, 4.7)


class ScriptedGrasp:
    """Joint targets that grasp the mug standing at `mug_position` and lift it by `lift_height`."""

    def __init__(self, mug_position, *, lift_height: float = 0.3, close: bool = True,
                 palm_to_wall: float = 0.025, times: GraspTimes = GraspTimes()) -> None:
        self.mug = np.asarray(mug_position, float)
        self.close = close
        self.times = times
        self.rotation = constants.SIDE_GRASP_PALM_ROTATION
        self.pre = self.mug + np.asarray(constants.PREGRASP_PALM_OFFSET)
        self.contact = self.pre + np.array([0.03 - palm_to_wall, 0.0, 0.0])
        self.lifted = self.contact + np.array([0.0, 0.0, lift_height])
        self.q0 = constants.HOME_QPOS.copy()
        self.home = ik.frame_pose(self.q0).translation.copy()
        self._q = self.q0.copy()

    def palm_target(self, t: float) -> np.ndarray:
        """Palm-centre position [m] at time t [s]."""
        T = self.times
        if t < T.reach:
            return self.home + (self.pre - self.home) * t / T.reach
        if t < T.thumb:
            return self.pre
        if t < T.contact:
            return self.pre + (self.contact - self.pre) * (t - T.thumb) / (T.contact - T.thumb)
        a, b = T.lift
        return self.contact + (self.lifted - self.contact) * smoothstep((t - a) / (b - a))

    def hand_target(self, t: float) -> np.ndarray:
        """The 16 Allegro targets [rad] at time t [s]."""
        T = self.times
        h = HAND_OPEN.copy()
        h[12:] += (THUMB_SIDE - HAND_OPEN[12:]) * np.clip((t - T.reach) / (T.thumb - T.reach), 0.0, 1.0)
        if self.close:
            h[:12] += (HAND_CLOSED[:12] - HAND_OPEN[:12]) * np.clip((t - T.contact) / (T.fingers - T.contact), 0.0, 1.0)
            a, b = T.thumb_close
            h[12:] += (HAND_CLOSED[12:] - THUMB_SIDE) * np.clip((t - a) / (b - a), 0.0, 1.0)
        return h

    def targets(self, t: float) -> np.ndarray:
        """All 23 joint targets at time t [s] (arm from IK of the palm target, warm-started)."""
        q, _ = ik.solve_pose(self._q, pin.SE3(self.rotation, self.palm_target(t)), iters=30)
        q[constants.NUM_ARM_DOF :] = self.hand_target(t)
        self._q = q
        return q.copy()


@dataclass(frozen=True)
class GraspLog:
    """Per control step: time [s], mug frame pose (num_envs, 3) / (num_envs, 4), palm SE3 per env,
    particles inside the mug per env; over the run, per env: the deepest any robot sphere went into the
    mug's solid [m] and every counted clamp summed (RobotInWorld.clamp_counts)."""

    times: list
    mug_pos: list
    mug_quat: list
    palms: list
    in_mug: list
    world: object
    robot: object
    particles: int
    deepest: np.ndarray
    clamps: dict


def run_grasp(liquid, closes: list[bool], *, duration: float = 7.7, fill: float = 0.7, spacing: float = 0.01,
              num_proxies: int = 32, proxy_radius: float = 0.01, mug_offsets=None, callback=None) -> GraspLog:
    """Simulate the scripted grasp in one world, env e closing its hand iff closes[e]; the mug is
    filled to `fill` with PBF fluid at `spacing` or with `num_proxies` spheres of the liquid's mass.
    `mug_offsets` (len(closes), 2) [m]: env e's mug moved in x, y from its nominal place, the script
    following it (default: none). `callback(k, world, robot)` runs after every control step."""
    from dexpour_ti.physics.config import Liquid
    from dexpour_ti.robot.pour_scene import as_liquid, build_scene
    from dexpour_ti.robot.stress import sphere_depths

    n_env = len(closes)
    nominal = np.array(constants.MUG_NOMINAL_POSITION)
    offsets = np.zeros((n_env, 2)) if mug_offsets is None else np.asarray(mug_offsets, float)
    if offsets.shape != (n_env, 2) or not np.all(np.isfinite(offsets)):
        raise ValueError(f"mug_offsets must be finite, shape ({n_env}, 2); got {offsets.shape}")
    mug_pos = nominal + np.pad(offsets, ((0, 0), (0, 1)))
    proxies = as_liquid(liquid) == Liquid.PROXY
    sc = build_scene(n_env, liquid, fill=fill, num_proxies=num_proxies, proxy_radius=proxy_radius, spacing=spacing,
                     capacity=num_proxies if proxies else None, mug_position=nominal, bowl_xy=None)
    world, robot, cfg = sc.world, sc.robot, sc.world.cfg
    if mug_offsets is not None:
        world.set_mug_pose(None, mug_pos)
        sc.place_liquid(None, mug_pos)
    scripts = [ScriptedGrasp(p, close=c) for p, c in zip(mug_pos, closes)]
    robot.reset(np.stack([s.q0 for s in scripts]))
    log = GraspLog([], [], [], [], [], world, robot, sc.particles, np.zeros(n_env), {})
    for k in range(int(round(duration / cfg.ctrl_dt))):
        t = (k + 1) * cfg.ctrl_dt
        robot.set_targets(np.stack([s.targets(t) for s in scripts]))
        robot.step()
        pos, quat = world.mug_pose()
        q, _ = robot.state()
        log.times.append(t)
        log.mug_pos.append(pos.copy())
        log.mug_quat.append(quat.copy())
        log.palms.append([ik.frame_pose(q[e]) for e in range(n_env)])
        log.in_mug.append(sc.accounting.counts()["in_mug"].copy())
        log.deepest[:] = np.maximum(log.deepest, sphere_depths(robot)[1].max(axis=1))
        for name, count in robot.clamp_counts().items():
            log.clamps[name] = log.clamps.get(name, 0) + count
        if callback is not None:
            callback(k, world, robot)
    return log


#: Mug placements (x, y) [m] about the nominal place over which the hold is measured: where within a
#: millimetre the mug stands decides whether the proxies' rattle turns it in the palm.
PLACEMENT_OFFSETS = ((0.0, 0.0), (2e-4, 0.0), (-2e-4, 0.0), (0.0, 2e-4), (0.0, -2e-4), (5e-4, 5e-4), (-5e-4, 5e-4),
                     (1e-3, 0.0))


def hold_series(log: GraspLog, env: int, t_hold: float = 4.7) -> dict[str, np.ndarray]:
    """From t_hold to the end, per control step: time [s], the mug's slip in the palm frame since
    t_hold [m], its axis' rotation in the palm since t_hold [deg] and its tilt from vertical [deg]."""
    from dexpour_ti.physics.scene import quat_to_matrix

    i0 = int(np.searchsorted(log.times, t_hold - 1e-9))

    def rel(i):
        palm = log.palms[i][env]
        axis = quat_to_matrix(log.mug_quat[i][env])[:, 2]
        return palm.rotation.T @ (log.mug_pos[i][env] - palm.translation), palm.rotation.T @ axis, axis

    p0, a0, _ = rel(i0)
    rows = [rel(i) for i in range(i0, len(log.times))]
    return {"t": np.array(log.times[i0:]),
            "slip_m": np.array([np.linalg.norm(p - p0) for p, _, _ in rows]),
            "rotation_in_palm_deg": np.degrees(np.arccos(np.clip([a @ a0 for _, a, _ in rows], -1, 1))),
            "tilt_deg": np.degrees(np.arccos(np.clip([w[2] for _, _, w in rows], -1, 1)))}


def hold_metrics(log: GraspLog, env: int, t_hold: float = 4.7) -> dict[str, float]:
    """Over the hold (from t_hold to the end): the largest slip of the mug in the palm frame [m] and
    rotation in the palm [deg]; at the end: the tilt from vertical [deg] and the mug's height [m]."""
    s = hold_series(log, env, t_hold)
    return {"slip_m": float(s["slip_m"].max()), "rotation_in_palm_deg": float(s["rotation_in_palm_deg"].max()),
            "tilt_deg": float(s["tilt_deg"][-1]),
            "lift_m": float(log.mug_pos[-1][env][2]), "particles_lost": int(log.particles - log.in_mug[-1][env])}
