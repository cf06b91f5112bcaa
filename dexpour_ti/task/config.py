"""Configuration of the DexPour task: scene, randomisation, reward weights and gates, curriculum.

Every value the paper (Section III, IV-A) gives is used as given; where it is silent, the choice and
its reason are written next to the field and gathered in docs/task.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from dexpour_ti.physics.config import Liquid
from dexpour_ti.robot import constants
from dexpour_ti.robot.pour_scene import BOWL_NOMINAL_XY

@dataclass(frozen=True)
class RewardTerm:
    """One term of the reward: its name (the paper's; the function of that name in task/rewards.py), the
    stage it belongs to (Fig. 3; 0: the curriculum's motion penalties, 5: the goal-only ablation's
    reward), the gate that multiplies it, and its default weight."""

    name: str
    stage: int
    gate: str
    """"not_lambda" (1 - lambda), "mu", "v", "rho" or "always"."""
    weight: float


#: Every reward term, in the order they are summed and logged (docs/task.md gives each formula and the
#: weights' reasoning: r_lift is "a high multiple", penalties small). r_lift is stage 3's but, as in
#: the paper's reward (Eq. 7: mu x r_lift), gated by mu. r_goal, the task completion reward (the liquid
#: in the bowl, per step), pays 50 for a full transfer, 6 x the capped lift: the scripted pour then
#: earns more than a mug held still at the pour pose could with every shaping term of stages 3 and 4
#: at its maximum (tests/task/test_reward_pour.py).
REWARD_TERMS: tuple[RewardTerm, ...] = (
    RewardTerm("p_hand_cup_dist", 1, "not_lambda", 1.0),
    RewardTerm("p_height_dist", 1, "not_lambda", 1.0),
    RewardTerm("p_inter_finger", 1, "not_lambda", 1.0),
    RewardTerm("r_hand_cup_dist", 2, "mu", 1.0),
    RewardTerm("r_finger_cup_dist", 2, "mu", 1.0),
    RewardTerm("r_contact", 2, "mu", 0.1),
    RewardTerm("r_grasp", 2, "mu", 2.0),
    RewardTerm("r_lift", 3, "mu", 20.0),
    RewardTerm("r_cup_dist", 3, "v", 2.0),
    RewardTerm("p_tilt", 3, "v", 1.0),
    RewardTerm("r_tilt", 4, "rho", 2.0),
    RewardTerm("r_align", 4, "rho", 2.0),
    RewardTerm("p_cup_lin_acc", 0, "always", 0.0),
    RewardTerm("p_cup_lin_vel", 0, "always", 0.0),
    RewardTerm("p_cup_ang_vel", 0, "always", 0.0),
    RewardTerm("r_goal", 5, "always", 50.0),
)
#: Derived from REWARD_TERMS: the paper's four stages' terms, the curriculum's motion penalties, the goal
#: reward, every name in order.
STAGE_TERMS: dict[int, tuple[str, ...]] = {s: tuple(t.name for t in REWARD_TERMS if t.stage == s) for s in (1, 2, 3, 4)}
MOTION_TERMS: tuple[str, ...] = tuple(t.name for t in REWARD_TERMS if t.stage == 0)
GOAL_TERMS: tuple[str, ...] = tuple(t.name for t in REWARD_TERMS if t.stage == 5)
TERM_NAMES: tuple[str, ...] = tuple(t.name for t in REWARD_TERMS)


@dataclass(frozen=True, kw_only=True)
class Gates:
    """Thresholds of the binary stage triggers lambda, mu, v, rho (Eq. 3-6)."""

    d_approach: float = 0.1
    """lambda: palm centre to the mug's grasp point [m]."""
    c_finger: int = 4
    """mu: number of fingers (of 4) that must touch the mug."""
    h_lift: float = 0.15
    """v: how far the mug has been raised: its lowest point above the floor [m]."""
    d_pour: float = 0.17
    """rho: distance from the mug's opening to the pour target [m]."""
    pour_above_rim: float = 0.18
    """rho's pour point lies this far above the bowl's rim centre [m]: where the opening of an upright mug
    stands when its bottom is level with the rim (the mug's height), so rho fires as the mug reaches the
    pour pose over the bowl, before it tilts (measured to the rim centre itself, rho fires only with the
    mug tipped far past the 45 deg where r_tilt peaks, and r_tilt is never earned). Where r_cup_dist
    aims: RewardShape.cup_dist_target; r_align aims at the container itself, the rim centre (Eq. 2)."""
    grasp_shaping: str = "mu"
    """Which gate switches on the grasp's shaping terms (r_finger_cup_dist, r_contact):
    "mu", the paper's Eq. 7 (with r_grasp, once four fingers touch: nothing rewards the fingers'
    way to the mug wall); "lambda", once the hand is within d_approach and the mug stands upright (a
    dense path from the approach to the grasp; not in the paper; a mug knocked over earns nothing).
    r_grasp stays under mu."""

    def __post_init__(self) -> None:
        if self.grasp_shaping not in ("mu", "lambda"):
            raise ValueError(f"grasp_shaping must be 'mu' (the paper) or 'lambda', got {self.grasp_shaping!r}")


@dataclass(frozen=True, kw_only=True)
class RewardShape:
    """Shapes of the terms the paper names without a formula (documented in docs/task.md)."""

    hand_cup_scale: float = 10.0
    """r_hand_cup_dist = exp(-scale * d) [1/m]."""
    finger_cup_scale: float = 20.0
    """r_finger_cup_dist = exp(-scale * mean fingertip gap to the mug wall) [1/m]."""
    open_hand_distance: float = 0.08
    """p_inter_finger = -max(0, this - mean thumb-to-fingertip distance) [m]: an open hand costs nothing."""
    lift_cap: float = 0.40
    """r_lift = min(lift of the mug's centre, cap) [m], where the lift reward "ceases to accumulate": the
    lift at which an upright mug's bottom is level with the bowl's rim (0.4 m), the least a pour over
    the rim needs. Over the bowl at the pour pose the mug is at or above it, however it is tilted."""
    cup_dist_target: str = "pour_point"
    """Where r_cup_dist = exp(-2 d) pulls the mug's opening: "pour_point", the point rho tests (its
    optimum lies inside rho's ball, so the carry leads into stage 4, where r_align and r_goal pull the
    opening down into the bowl), or "container", the bowl's rim centre (Eq. 1 as written: an upright
    mug's opening cannot reach it, and the term's optimum over a held mug lies outside rho's ball)."""
    tilt_peak_deg: float = 45.0
    """r_tilt peaks when the rim is this far from horizontal [deg] (the paper: about 45)."""
    tilt_width_deg: float = 20.0
    """r_tilt = exp(-((tilt - peak) / width)^2)."""

    def __post_init__(self) -> None:
        if self.cup_dist_target not in ("pour_point", "container"):
            raise ValueError(f"cup_dist_target must be 'pour_point' or 'container', got {self.cup_dist_target!r}")


#: Default weights (REWARD_TERMS).
DEFAULT_WEIGHTS: dict[str, float] = {t.name: t.weight for t in REWARD_TERMS}


@dataclass(frozen=True, kw_only=True)
class CurriculumStage:
    """One stage of Section III-C: how many proxy spheres fill the mug and how hard motion is penalised."""

    until_iteration: int
    """The stage lasts until this training iteration (the paper's 16k, 32k, 64k "steps", read as PPO
    iterations, as the x axis of its Fig. 5, and as the stages' end points)."""
    num_spheres: int
    p_cup_lin_acc: float
    """Weight of -|a_cup|^2 [per (m/s^2)^2]."""
    p_cup_lin_vel: float
    """Weight of -|v_cup|^2 [per (m/s)^2]."""
    p_cup_ang_vel: float
    """Weight of -|omega_cup|^2 [per (rad/s)^2]."""


#: The paper's three stages: 1 sphere and low penalties -> higher penalties -> 32 spheres, high penalties.
PAPER_CURRICULUM: tuple[CurriculumStage, ...] = (
    CurriculumStage(until_iteration=16_000, num_spheres=1, p_cup_lin_acc=1e-4, p_cup_lin_vel=1e-3, p_cup_ang_vel=1e-3),
    CurriculumStage(until_iteration=32_000, num_spheres=1, p_cup_lin_acc=1e-3, p_cup_lin_vel=1e-2, p_cup_ang_vel=1e-2),
    CurriculumStage(until_iteration=64_000, num_spheres=32, p_cup_lin_acc=1e-2, p_cup_lin_vel=1e-1, p_cup_ang_vel=1e-1),
)


@dataclass(frozen=True, kw_only=True)
class Randomisation:
    """Per-reset ranges (uniform, +- half widths) around the nominal scene."""

    mug_xy: tuple[float, float] = (0.03, 0.03)
    """Mug position offset [m] (x, y). The mug is rotationally symmetric: no yaw."""
    bowl_xy: tuple[float, float] = (0.03, 0.03)
    """Bowl position offset [m] (x, y)."""
    joint_noise: float = 0.02
    """Uniform noise on the home pose's joints [rad]."""


ACTION_MODES = ("joint", "palm", "synergy")
"""TaskConfig.action_mode's choices."""


@dataclass(frozen=True, kw_only=True)
class TaskConfig:
    """The DexPour scene and MDP."""

    num_envs: int = 4
    liquid: Liquid = Liquid.PROXY
    num_spheres: int = 32
    """Proxy spheres in the mug (1-32); the curriculum overrides it while it runs."""
    fill: float = 0.7
    """Fill level of the mug (fraction of its capacity), in (0, 0.9]."""
    fill_range: tuple[float, float] | None = None
    """(low, high): each reset draws every env's fill uniformly from this range instead (one policy for
    every fill; the trainer's default is the paper's evaluated 0.3-0.7); None: `fill` throughout."""
    particle_spacing: float = 0.01
    """PBF particle spacing [m] (fluid mode)."""
    proxy_radius: float = 0.01
    """Proxy sphere radius [m]."""
    episode_seconds: float = 14.0
    """Time limit [s] (the paper does not give one; the scripted expert needs about 12 s)."""
    observe_time: bool = False
    """Append the episode's elapsed time [s] / 14 s (env.TIME_OBS_SCALE_S) to the observation. Not in the
    paper; the scripted expert is a function of time, so its clone needs it (train/bc.py)."""
    observe_targets: bool = False
    """Append the 23 joint position targets [rad] (the drives' set points, which the relative actions
    move). Not in the paper; with them the expert's action is a function of the observation."""
    observe_prev_action: bool = True
    """The paper's previous action. A clone that sees its own last action learns to repeat it (causal
    confusion, de Haan et al. 2019): behaviour-cloning runs leave it out."""
    action_mode: str = "joint"
    """"joint": relative targets for the 23 joints (the paper); "palm": 6 palm pose deltas + 16 fingers;
    "synergy": 6 palm pose deltas + one grip coordinate that sets the whole hand's targets along a grasp
    synergy (scripted_grasp.hand_synergy: open -> thumb to the side -> closed). Not in the paper."""
    arm_action_scale: float = 0.05
    """Largest change of an arm joint target per control step [rad] (action 1.0)."""
    hand_action_scale: float = 0.1
    """Largest change of a hand joint target per control step [rad]."""
    palm_action_scale: tuple[float, float] = (0.01, 0.05)
    """Palm and synergy modes: largest translation [m] and rotation [rad] per control step."""
    mug_nominal_xy: tuple[float, float] = constants.MUG_NOMINAL_POSITION[:2]
    """Mug standing on the floor in front of the robot [m]."""
    bowl_nominal_xy: tuple[float, float] = BOWL_NOMINAL_XY
    """Bowl stand's foot centre [m]: beside the mug on the fingertips' side, clear of the approach. The
    pour turns the hand about its palm normal, so the fingers end up under the mug and carry it (a
    pour towards +x puts the palm above the mug, and the mug falls out of the hand)."""
    randomisation: Randomisation = field(default_factory=Randomisation)
    gates: Gates = field(default_factory=Gates)
    shape: RewardShape = field(default_factory=RewardShape)
    weights: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_WEIGHTS))
    curriculum: tuple[CurriculumStage, ...] | None = PAPER_CURRICULUM
    """None: no curriculum: `num_spheres` spheres and the motion penalties of `weights` throughout."""
    success_in_mug_fraction: float = 0.05
    """The episode ends as a success when at most this fraction of the liquid has been in the mug for
    `settle_seconds` (what was in the air has landed) and more of it is in the bowl than spilled."""
    settle_seconds: float = 1.0
    """How long the mug must stay empty before the episode ends [s]."""
    workspace_radius: float = 1.2
    """The mug has failed when it leaves this horizontal radius around the robot base [m]."""
    end_on_failure: bool = False
    """End (terminate) the episode when the mug lies on the floor or leaves the workspace. Off by default:
    until the hand reaches the pre-grasp distance the paper's rewards are all penalties, so an early end is
    a way out of them, and pure PPO learns just that (knocking the mug over within 20 steps). Off, a failed episode runs to its time limit paying
    the penalties; `final_info` still says whether the mug fell or left."""
    seed: int = 0

    def __post_init__(self) -> None:
        for f in (self.fill,) + tuple(self.fill_range or ()):
            if not (0.0 < f <= 0.9) or not math.isfinite(f):
                raise ValueError(f"fill level must be in (0, 0.9] (a fraction of the mug's capacity), got {f}")
        if self.fill_range is not None and (len(self.fill_range) != 2 or self.fill_range[0] > self.fill_range[1]):
            raise ValueError(f"fill_range must be (low, high) with low <= high, got {self.fill_range}")
        if self.num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {self.num_envs}")
        if not isinstance(self.liquid, Liquid):
            raise ValueError(f"liquid must be a Liquid, got {self.liquid!r}")
        if not 1 <= self.num_spheres <= 32:
            raise ValueError(f"num_spheres must be in 1..32, got {self.num_spheres}")
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {self.action_mode!r}")
        unknown = set(self.weights) - set(TERM_NAMES)
        if unknown:
            raise ValueError(f"unknown reward terms {sorted(unknown)}; known: {TERM_NAMES}")
        if self.episode_seconds <= 0:
            raise ValueError("episode_seconds must be > 0")
        if self.curriculum is not None and not self.curriculum:
            raise ValueError("curriculum must be None or a non-empty tuple of stages")

    @property
    def fills(self) -> tuple[float, float]:
        """The lowest and highest fill an env of this task can be reset to."""
        return (self.fill, self.fill) if self.fill_range is None else tuple(self.fill_range)

    def weight(self, term: str) -> float:
        return float(self.weights.get(term, 0.0))


def _only(weights: dict[str, float], stages: tuple[int, ...]) -> dict[str, float]:
    """`weights` with the terms of the stages not listed zeroed; the motion penalties and the task
    completion reward, in no stage, stay."""
    keep = {t for s in stages for t in STAGE_TERMS[s]} | set(MOTION_TERMS) | set(GOAL_TERMS)
    return {k: (v if k in keep else 0.0) for k, v in weights.items()}


#: The paper's seven configurations (Section V-B), as (weights, curriculum on?).
ABLATIONS: dict[str, tuple[dict[str, float], bool]] = {
    "full_curriculum": (dict(DEFAULT_WEIGHTS), True),
    # without the curriculum the policy meets the last stage's penalties from the start
    "full": ({**DEFAULT_WEIGHTS, **{t: getattr(PAPER_CURRICULUM[-1], t) for t in MOTION_TERMS}}, False),
    "stages_123": (_only(DEFAULT_WEIGHTS, (1, 2, 3)), True),
    "stages_124": (_only(DEFAULT_WEIGHTS, (1, 2, 4)), True),
    "stages_134": (_only(DEFAULT_WEIGHTS, (1, 3, 4)), True),
    "stages_234": (_only(DEFAULT_WEIGHTS, (2, 3, 4)), True),
    "goal_only": ({**{k: 0.0 for k in DEFAULT_WEIGHTS}, "r_goal": 100.0}, False),
}


def ablation(name: str, base: TaskConfig | None = None) -> TaskConfig:
    """`base` with the reward preset `name` (one of ABLATIONS) applied."""
    if name not in ABLATIONS:
        raise ValueError(f"unknown ablation {name!r}; choose from {sorted(ABLATIONS)}")
    weights, curriculum = ABLATIONS[name]
    base = base or TaskConfig()
    return replace(base, weights=dict(weights), curriculum=base.curriculum if curriculum else None)
