"""The scripted expert: approach, side grasp, lift to 0.5 m, carry to the bowl, pour, for any reset.

It commands the env only through its actions (joint mode: the change of each joint target, clipped
to the action scale), from Pinocchio IK of a palm path; whatever holds the mug is contact friction.
It reads privileged state (mug and bowl positions), as a demonstrator may.

Phases, in seconds from the episode start: grasp as `ScriptedGrasp` (approach, close, lift the palm
by `lift` over [3.2, 4.7]) -> carry [5.0, 7.0]: the mug's lip on the bowl's side to above the bowl
-> pour [7.0, 11.0]: turn the palm about the lip (horizontal axis, perpendicular to the direction to
the bowl) to `pour_angle`, lowering it -> hold until the episode ends (the env ends it 1 s after the
mug is empty).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from dexpour_ti.robot import constants, ik
from dexpour_ti.robot.scripted_grasp import ScriptedGrasp, smoothstep


@dataclass(frozen=True, kw_only=True)
class ExpertParams:
    lift: float = 0.52
    """Palm rise of the lift [m]: the mug's bottom ends above 0.5 m."""
    carry: tuple[float, float] = (5.0, 7.0)
    pour: tuple[float, float] = (7.0, 11.0)
    pour_angle_deg: float = 130.0
    """Final tilt of the palm about the lip [deg]."""
    lip_height: tuple[float, float] = (0.66, 0.52)
    """Height of the pivot lip above the floor [m]: carried at the first (the mug's bottom clears the
    bowl's rim), lowered to the second while pouring (a shorter fall into the bowl)."""
    lip_inset: float = 0.08
    """Horizontal distance of the lip from the bowl's centre, towards the mug [m]; negative: past the
    centre, so that liquid running down the mug's outside still falls into the bowl."""
    aim_offset_xy: tuple[float, float] = (0.0, 0.0)
    """Where the pour aims, from the bowl's centre [m]: (0, 0) pours into the bowl; an offset past the
    bowl's radius pours the same way beside it (the reward's tests)."""


class _EnvExpert:
    """The path of one env."""

    def __init__(self, mug_pos: np.ndarray, bowl_xy: np.ndarray, mug_height: float, mug_radius: float,
                 rim_height: float, p: ExpertParams) -> None:
        self.p = p
        self.grasp = ScriptedGrasp(mug_pos, lift_height=p.lift)
        self.mug_height, self.mug_radius = mug_height, mug_radius
        self.bowl = np.array([bowl_xy[0], bowl_xy[1], rim_height])
        d = self.bowl[:2] - mug_pos[:2]
        self.dir = np.array([d[0], d[1], 0.0]) / max(np.linalg.norm(d), 1e-9)  # towards the bowl
        self.axis = np.cross([0.0, 0.0, 1.0], self.dir)  # tilting about it moves the top towards the bowl
        self.lip_target = self.bowl - p.lip_inset * self.dir
        self.lip_target[2] = p.lip_height[0]
        self.offset = None  # palm - lip, measured when the carry starts
        self.carry_from = None
        self._q = None

    def palm_pose(self, t: float, palm_now: pin.SE3, mug_pos: np.ndarray, mug_axis: np.ndarray) -> pin.SE3 | None:
        """The palm target at time t, or None while the grasp script is in charge."""
        p = self.p
        if t < p.carry[0]:
            return None
        if self.offset is None:  # the lip as the mug actually sits in the hand now
            lip = mug_pos + self.mug_height * mug_axis + self.mug_radius * self.dir
            self.offset = palm_now.translation - lip
            self.carry_from = lip
            self.rot0 = constants.SIDE_GRASP_PALM_ROTATION  # the grasp script's palm orientation
        s = smoothstep((t - p.carry[0]) / (p.carry[1] - p.carry[0]))
        lip = self.carry_from + (self.lip_target - self.carry_from) * s
        sp = smoothstep((t - p.pour[0]) / (p.pour[1] - p.pour[0]))
        lip = lip + np.array([0.0, 0.0, (p.lip_height[1] - p.lip_height[0]) * sp])
        a = np.radians(p.pour_angle_deg) * sp
        R = pin.exp3(self.axis * a)
        return pin.SE3(R @ self.rot0, lip + R @ self.offset)

    def targets(self, t: float, q_targets: np.ndarray, palm_now: pin.SE3, mug_pos, mug_axis) -> np.ndarray:
        q = self.grasp.targets(min(t, self.p.carry[0]))
        T = self.palm_pose(t, palm_now, mug_pos, mug_axis)
        if T is not None:
            warm = q_targets if self._q is None else self._q
            sol, _ = ik.solve_pose(warm, T, iters=30)
            q[: constants.NUM_ARM_DOF] = sol[: constants.NUM_ARM_DOF]
        self._q = q.copy()
        return q


class ScriptedExpert:
    """Actions for a `DexPourVecEnv` in joint mode; call `act(env)` once per step, it follows resets."""

    def __init__(self, env, params: ExpertParams = ExpertParams()) -> None:
        if env.cfg.action_mode != "joint":
            raise ValueError("the scripted expert drives the env in 'joint' action mode")
        self.env = env
        self.params = params
        self._plans: list[_EnvExpert | None] = [None] * env.num_envs

    def _plan(self, i: int, mug_pos: np.ndarray) -> _EnvExpert:
        e = self.env
        aim = e.bowl_xy[i] + np.asarray(self.params.aim_offset_xy, float)
        return _EnvExpert(mug_pos, aim, e.mug.height, e.mug.outer_radius, e.bowl.rim_height, self.params)

    def act(self, env=None) -> np.ndarray:
        e = self.env if env is None else env
        st = e.last_state()
        out = np.zeros((e.num_envs, e.action_dim))
        q_now = e.robot_q()
        for i in range(e.num_envs):
            if e.steps[i] == 0 or self._plans[i] is None:
                self._plans[i] = self._plan(i, st.mug_pos[i].copy())
            t = (e.steps[i] + 1) * e.ctrl_dt
            palm_now = ik.frame_pose(q_now[i])
            q_star = self._plans[i].targets(t, e.targets[i], palm_now, st.mug_pos[i], st.mug_axis[i])
            out[i] = np.clip((q_star - e.targets[i]) / e.joint_scale, -1.0, 1.0)
        return out
