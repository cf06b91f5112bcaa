"""A scripted side grasp of the standing mug: joint targets over time from Pinocchio IK.

Phases (s): approach the pre-grasp pose [0, 1] -> swing the thumb to the mug's side [1, 1.5] ->
palm to the mug wall [1.5, 2] -> close the fingers [2, 2.7] -> close the thumb [2.5, 3.2] ->
lift [3.2, 4.7] -> hold. The hand is only ever commanded through joint targets; whatever holds
the mug is contact friction. With `close=False` the fingers stay open (the control experiment).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from dexpour_ti.robot import constants, ik

#: Hand posture for the approach: fingers nearly straight, thumb up and out of the way [rad].
HAND_OPEN = np.array([0.0, 0.1, 0.1, 0.1] * 3 + [0.263, 0.0, 0.0, 0.0])
#: Thumb rotated to the mug's side, still straight.
THUMB_SIDE = np.array([1.396, 0.0, 0.0, 0.0])
#: Closing targets: beyond contact, so that the drives saturate at their effort limit and squeeze.
HAND_CLOSED = np.array([0.0, 1.0, 1.0, 1.0] * 3 + [1.396, 0.3, 1.0, 0.5])


@dataclass(frozen=True, kw_only=True)
class GraspTimes:
    """Phase boundaries [s]."""

    reach: float = 1.0
    thumb: float = 1.5
    contact: float = 2.0
    fingers: float = 2.7
    thumb_close: tuple[float, float] = (2.5, 3.2)
    lift: tuple[float, float] = (3.2, 4.7)


class ScriptedGrasp:
    """Joint targets that grasp the mug standing at `mug_position` and lift it by `lift_height`."""

    def __init__(self, mug_position, *, lift_height: float = 0.3, close: bool = True,
                 palm_to_wall: float = 0.015, times: GraspTimes = GraspTimes()) -> None:
        self.mug = np.asarray(mug_position, float)
        self.close = close
        self.times = times
        self.rotation = constants.SIDE_GRASP_PALM_ROTATION
        self.pre = self.mug + np.asarray(constants.PREGRASP_PALM_OFFSET)
        self.contact = self.pre + np.array([0.03 - palm_to_wall, 0.0, 0.0])
        self.lifted = self.contact + np.array([0.0, 0.0, lift_height])
        self.q0 = constants.HOME_QPOS.copy()
        self.q0[constants.NUM_ARM_DOF :] = HAND_OPEN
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
        return self.contact + (self.lifted - self.contact) * float(np.clip((t - a) / (b - a), 0.0, 1.0))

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
