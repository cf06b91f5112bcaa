"""The hierarchical reward of Section III-A (Fig. 3): named terms, binary gates, the gated total.

Every term is a pure function of a `RewardState` returning one raw value per env; the weights live in
`TaskConfig.weights` under the same names; a term's contribution is weight x gate x raw:

    r_t = (1 - lambda) * p_approaching + mu * r_grasping + mu * r_lift + v * (r_cup_dist + p_tilt)
          + rho * r_pouring + motion penalties (curriculum) + r_goal (the liquid in the bowl)

Rewards are per control step (not scaled by dt).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexpour_ti.task.config import REWARD_TERMS, TERM_NAMES, TaskConfig


@dataclass(frozen=True)
class RewardState:
    """What the reward reads, per env (B envs). Positions [m] in the world frame, velocities SI."""

    palm: np.ndarray  # (B, 3) palm centre
    tips: np.ndarray  # (B, 4, 3) fingertips: index, middle, ring, thumb
    mug_pos: np.ndarray  # (B, 3) outer bottom centre of the mug
    mug_axis: np.ndarray  # (B, 3) unit vector from the bottom to the opening
    mug_vel: np.ndarray  # (B, 3)
    mug_omega: np.ndarray  # (B, 3)
    mug_acc: np.ndarray  # (B, 3) finite difference over the control step
    pour_point: np.ndarray  # (B, 3) where rho looks: above the bowl's rim centre by Gates.pour_above_rim
    container: np.ndarray  # (B, 3) the target container: the bowl's rim centre (r_align)
    finger_touch: np.ndarray  # (B, 4) bool: some link of finger f touches the mug
    link_contacts: np.ndarray  # (B,) number of finger links touching the mug
    in_bowl_fraction: np.ndarray  # (B,)
    mug_radius: float  # outer [m]
    mug_height: float  # [m]

    @property
    def grasp_point(self) -> np.ndarray:
        """The mug's centre at mid height."""
        return self.mug_pos + 0.5 * self.mug_height * self.mug_axis

    @property
    def opening(self) -> np.ndarray:
        """Centre of the mug's rim."""
        return self.mug_pos + self.mug_height * self.mug_axis


def _norm(v: np.ndarray) -> np.ndarray:
    return np.linalg.norm(v, axis=-1)


def dist_hand_cup(s: RewardState) -> np.ndarray:
    return _norm(s.palm - s.grasp_point)


def dist_cup_target(s: RewardState) -> np.ndarray:
    """Eq. (1)'s dist_cup_target: the mug's opening to the target container (the bowl's rim centre)."""
    return _norm(s.opening - s.container)


def dist_cup_pour_point(s: RewardState) -> np.ndarray:
    """The rho gate's distance: the mug's opening to the pour point above the container."""
    return _norm(s.opening - s.pour_point)


LAMBDA_SHAPING_TERMS = ("r_finger_cup_dist", "r_contact")
"""The grasp terms Gates.grasp_shaping = "lambda" moves under lambda (r_hand_cup_dist stays under mu: it
pulls the palm to the mug's axis, into the mug, and before the grasp that pushes the mug over)."""
UPRIGHT_TILT_DEG = 60.0
"""[deg] A mug tilted further from vertical is not upright (metrics: grasp success, fallen; the lambda
grasp shaping)."""
FALLEN_HEIGHT = 0.05
"""[m] A mug not upright whose lowest point is within this of the floor has fallen: it lies there."""


def tilt_rad(s: RewardState) -> np.ndarray:
    """Angle of the mug's axis from vertical = angle of its rim plane from horizontal."""
    return np.arccos(np.clip(s.mug_axis[:, 2], -1.0, 1.0))


def cup_height(s: RewardState) -> np.ndarray:
    """How far the mug has been raised [m]: the height of its lowest point above the floor (the lower of
    its two rims' lowest points), 0 for a mug resting on the floor upright, lying or upside down."""
    return lowest_point_height(s.mug_pos, s.mug_axis, s.mug_radius, s.mug_height)


def lift_height(s: RewardState) -> np.ndarray:
    """How far the mug's centre has been raised above its height standing on the floor [m] (r_lift): a
    turn of the mug about its centre, the pour's turn in the hand, leaves it unchanged. 0 or less for a
    mug on the floor, upright, lying or upside down."""
    return s.grasp_point[:, 2] - 0.5 * s.mug_height


def lowest_point_height(mug_pos: np.ndarray, mug_axis: np.ndarray, radius: float, height: float) -> np.ndarray:
    """z of a cylinder's lowest point [m], (B,): bottom centre `mug_pos` (B, 3), unit axis (B, 3). A rim's
    lowest point lies radius x |horizontal part of the rim plane's steepest direction| below its centre."""
    az = np.clip(mug_axis[:, 2], -1.0, 1.0)
    drop = radius * np.sqrt(1.0 - az * az)
    return mug_pos[:, 2] + np.minimum(0.0, height * az) - drop


def fallen(s: RewardState) -> np.ndarray:
    """(B,) bool: the mug lies on the floor (on its side or upside down), not held."""
    return (cup_height(s) < FALLEN_HEIGHT) & (s.mug_axis[:, 2] < np.cos(np.radians(UPRIGHT_TILT_DEG)))


def fingertip_wall_gap(s: RewardState) -> np.ndarray:
    """(B, 4) distance of each fingertip from the mug's outer wall (0 on or inside it) [m]."""
    rel = s.tips - s.mug_pos[:, None, :]
    axial = np.einsum("bfk,bk->bf", rel, s.mug_axis)
    radial = _norm(rel - axial[..., None] * s.mug_axis[:, None, :])
    out_r = np.maximum(radial - s.mug_radius, 0.0)
    out_a = np.maximum(-axial, 0.0) + np.maximum(axial - s.mug_height, 0.0)
    return np.hypot(out_r, out_a)


# ---------------------------------------------------------------- stage 1: approaching (penalties)
def p_hand_cup_dist(s: RewardState, c: TaskConfig) -> np.ndarray:
    return -dist_hand_cup(s)


def p_height_dist(s: RewardState, c: TaskConfig) -> np.ndarray:
    """Height of the hand (palm and fingertips, mean) vs the mug's centre."""
    hand_z = (s.palm[:, 2] + s.tips[:, :, 2].sum(axis=1)) / 5.0
    return -np.abs(hand_z - s.grasp_point[:, 2])


def p_inter_finger(s: RewardState, c: TaskConfig) -> np.ndarray:
    """An open hand (thumb far from the fingertips) is free; a closed one before the grasp costs."""
    d = _norm(s.tips[:, 3:4, :] - s.tips[:, :3, :]).mean(axis=1)
    return -np.maximum(c.shape.open_hand_distance - d, 0.0)


# ---------------------------------------------------------------- stage 2: grasping
def r_hand_cup_dist(s: RewardState, c: TaskConfig) -> np.ndarray:
    return np.exp(-c.shape.hand_cup_scale * dist_hand_cup(s))


def r_finger_cup_dist(s: RewardState, c: TaskConfig) -> np.ndarray:
    return np.exp(-c.shape.finger_cup_scale * fingertip_wall_gap(s).mean(axis=1))


def r_contact(s: RewardState, c: TaskConfig) -> np.ndarray:
    return s.link_contacts.astype(np.float64)


def r_grasp(s: RewardState, c: TaskConfig) -> np.ndarray:
    return (s.finger_touch.sum(axis=1) >= c.gates.c_finger).astype(np.float64)


# ---------------------------------------------------------------- stage 3: transporting
def r_lift(s: RewardState, c: TaskConfig) -> np.ndarray:
    """Linear in the lift of the mug's centre up to RewardShape.lift_cap, where it "ceases to accumulate"."""
    return np.clip(lift_height(s), 0.0, c.shape.lift_cap)


def r_cup_dist(s: RewardState, c: TaskConfig) -> np.ndarray:
    """Eq. (1)'s exp(-2 d), d from the opening to RewardShape.cup_dist_target."""
    d = dist_cup_pour_point(s) if c.shape.cup_dist_target == "pour_point" else dist_cup_target(s)
    return np.exp(-2.0 * d)


def p_tilt(s: RewardState, c: TaskConfig) -> np.ndarray:
    return -(1.0 - np.clip(s.mug_axis[:, 2], -1.0, 1.0))


# ---------------------------------------------------------------- stage 4: pouring
def r_tilt(s: RewardState, c: TaskConfig) -> np.ndarray:
    x = (np.degrees(tilt_rad(s)) - c.shape.tilt_peak_deg) / c.shape.tilt_width_deg
    return np.exp(-x * x)


def r_align(s: RewardState, c: TaskConfig) -> np.ndarray:
    """(1 + cos theta) / 2, theta between the mug's axis and the direction mug centre -> container (Eq. 2)."""
    d = s.container - s.grasp_point
    d = d / np.maximum(_norm(d), 1e-9)[:, None]
    return 0.5 * (1.0 + np.einsum("bk,bk->b", s.mug_axis, d))


# ---------------------------------------------------------------- curriculum penalties, goal
def p_cup_lin_acc(s: RewardState, c: TaskConfig) -> np.ndarray:
    return -np.einsum("bk,bk->b", s.mug_acc, s.mug_acc)


def p_cup_lin_vel(s: RewardState, c: TaskConfig) -> np.ndarray:
    return -np.einsum("bk,bk->b", s.mug_vel, s.mug_vel)


def p_cup_ang_vel(s: RewardState, c: TaskConfig) -> np.ndarray:
    return -np.einsum("bk,bk->b", s.mug_omega, s.mug_omega)


def r_goal(s: RewardState, c: TaskConfig) -> np.ndarray:
    """The task completion reward: the fraction of the liquid in the bowl, paid every step it is there."""
    return s.in_bowl_fraction.astype(np.float64)


TERMS = {name: globals()[name] for name in TERM_NAMES}


def gates(s: RewardState, c: TaskConfig) -> dict[str, np.ndarray]:
    """The binary triggers of Eq. (3)-(6), each (B,) bool; each implies the ones before it. A mug lying on
    the floor (`fallen`) is not grasped, however many fingers touch it: else four fingers on a mug
    knocked over earn the grasp's rewards."""
    lam = dist_hand_cup(s) < c.gates.d_approach
    mu = lam & (s.finger_touch.sum(axis=1) >= c.gates.c_finger) & ~fallen(s)
    v = mu & (cup_height(s) >= c.gates.h_lift)
    rho = v & (dist_cup_pour_point(s) < c.gates.d_pour)
    return {"lambda": lam, "mu": mu, "v": v, "rho": rho}


def term_gate(g: dict[str, np.ndarray], c: TaskConfig, upright: np.ndarray) -> dict[str, np.ndarray]:
    """The gate (0/1, float) that multiplies each term (REWARD_TERMS' gate; the grasp's shaping terms:
    see Gates.grasp_shaping; `upright`: the mug within UPRIGHT_TILT_DEG of vertical)."""
    value = {"not_lambda": 1.0 - g["lambda"], "mu": g["mu"].astype(np.float64), "v": g["v"].astype(np.float64),
             "rho": g["rho"].astype(np.float64), "always": np.ones_like(g["lambda"], dtype=np.float64)}
    out = {t.name: value[t.gate] for t in REWARD_TERMS}
    if c.gates.grasp_shaping == "lambda":
        for t in LAMBDA_SHAPING_TERMS:
            out[t] = (g["lambda"] & upright).astype(np.float64)
    return out


@dataclass(frozen=True)
class Reward:
    total: np.ndarray  # (B,)
    raw: dict[str, np.ndarray]  # term -> (B,) ungated, unweighted
    weighted: dict[str, np.ndarray]  # term -> (B,) weight x gate x raw (sums to total)
    gates: dict[str, np.ndarray]


def compute(s: RewardState, c: TaskConfig, weights: dict[str, float] | None = None) -> Reward:
    """The total reward per env and its parts. `weights` overrides c.weights (the curriculum's)."""
    w = c.weights if weights is None else weights
    g = gates(s, c)
    tg = term_gate(g, c, tilt_rad(s) < np.radians(UPRIGHT_TILT_DEG))
    raw, weighted = {}, {}
    total = np.zeros(len(s.palm))
    for name, fn in TERMS.items():
        wt = float(w.get(name, 0.0))
        raw[name] = fn(s, c)
        weighted[name] = wt * tg[name] * raw[name] if wt != 0.0 else np.zeros_like(total)
        total = total + weighted[name]
    return Reward(total, raw, weighted, g)
