"""Named constants of the 23-DoF Franka Panda + Allegro right hand (SI units: m, rad, N·m, s).

Limits are copied from the shipped URDFs (`example-robot-data` 6.0.0); `tests/robot/test_constants.py`
checks them against the composed URDF so they cannot drift. PD gains and the Allegro effort limit
are our choices, documented next to each value.
"""

from __future__ import annotations

import numpy as np

from dexpour_ti.physics.config import MugGeometry

ARM_JOINT_NAMES: tuple[str, ...] = tuple(f"panda_joint{i}" for i in range(1, 8))
#: Allegro joints per finger, base (abduction) to tip. Finger order: index, middle, ring, thumb.
FINGER_NAMES: tuple[str, ...] = ("index", "middle", "ring", "thumb")
HAND_JOINT_NAMES: tuple[str, ...] = tuple(f"joint_{i}.0" for i in range(16))
#: The 23 actuated joints, in the order of every q / qd / action vector in this project.
JOINT_NAMES: tuple[str, ...] = ARM_JOINT_NAMES + HAND_JOINT_NAMES
DOF = len(JOINT_NAMES)
NUM_ARM_DOF = len(ARM_JOINT_NAMES)

#: Fingertip links (their origin is the centre of the 12 mm fingertip sphere), in FINGER_NAMES order.
FINGERTIP_LINKS: tuple[str, ...] = ("link_3.0_tip", "link_7.0_tip", "link_11.0_tip", "link_15.0_tip")
#: Link whose origin is the centre of the palm's inner face; the palm normal is the palm_link +x axis.
PALM_LINK = "palm_center"
#: Flange of the Panda on which the Allegro palm is mounted (see robots/generate.py MOUNT_XYZ).
FLANGE_LINK = "panda_link8"

# --- Limits from the URDFs -------------------------------------------------------------------
_PANDA_LOWER = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
_PANDA_UPPER = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
_FINGER_LOWER = [-0.47, -0.196, -0.174, -0.227]
_FINGER_UPPER = [0.47, 1.61, 1.709, 1.618]
_THUMB_LOWER = [0.263, -0.105, -0.189, -0.162]
_THUMB_UPPER = [1.396, 1.163, 1.644, 1.719]

#: Joint position limits [rad], shape (23,).
POSITION_LOWER = np.array(_PANDA_LOWER + _FINGER_LOWER * 3 + _THUMB_LOWER)
POSITION_UPPER = np.array(_PANDA_UPPER + _FINGER_UPPER * 3 + _THUMB_UPPER)
#: Joint velocity limits [rad/s], shape (23,).
VELOCITY_LIMIT = np.array([2.175] * 4 + [2.61] * 3 + [7.0] * 16)
#: Effort limits as written in the URDFs [N·m], shape (23,). The Allegro URDF's 15 N·m is not what
#: the hand's motors deliver; use EFFORT_LIMIT.
URDF_EFFORT_LIMIT = np.array([87.0] * 4 + [12.0] * 3 + [15.0] * 16)
#: Allegro joint torque we simulate [N·m]: Isaac Lab's Allegro actuator config uses effort_limit=0.5
#: (isaaclab_assets/robots/allegro.py); the real hand's motors stall at well under 1 N·m.
ALLEGRO_EFFORT_LIMIT = 0.5
#: Effort limits used by the simulator [N·m], shape (23,).
EFFORT_LIMIT = np.array([87.0] * 4 + [12.0] * 3 + [ALLEGRO_EFFORT_LIMIT] * 16)

# --- Default PD gains per joint group (joint-position drives) --------------------------------
#: Stiffness [N·m/rad] and damping [N·m·s/rad]. Arm values follow Franka's joint impedance
#: defaults scaled for a gravity-compensated position drive; the Allegro values are Isaac Lab's
#: (stiffness 3.0, damping 0.1).
PD_GAINS: dict[str, tuple[float, float]] = {
    "arm_shoulder": (400.0, 40.0),  # panda_joint1..4
    "arm_wrist": (150.0, 15.0),  # panda_joint5..7
    "hand": (3.0, 0.1),  # all 16 Allegro joints
}
STIFFNESS = np.array([PD_GAINS["arm_shoulder"][0]] * 4 + [PD_GAINS["arm_wrist"][0]] * 3 + [PD_GAINS["hand"][0]] * 16)
DAMPING = np.array([PD_GAINS["arm_shoulder"][1]] * 4 + [PD_GAINS["arm_wrist"][1]] * 3 + [PD_GAINS["hand"][1]] * 16)

# --- Passive joint dynamics used by the simulator -------------------------------------------
#: Rotor inertia reflected to each joint [kg m^2]. The Allegro's phalanges are so light (the distal
#: link + tip: about 2.4e-5 kg m^2 about its joint) that a 3 N·m/rad drive would oscillate at
#: ~350 rad/s; 1e-4 kg m^2 (a small geared motor's reflected inertia) brings that below 160 rad/s,
#: well resolved at the solver's 1 ms substep. The Panda's links are heavy enough; 0.01 kg m^2 keeps
#: the wrist as well conditioned as the shoulder.
ARMATURE = np.array([0.01] * 7 + [1e-4] * 16)
#: Viscous joint damping [N·m·s/rad] besides the PD drive's. The Allegro URDF's 3-10 N·m·s/rad (and
#: its 5-12 N·m "friction") would freeze a finger driven with 0.5 N·m; we keep only the Panda's 0.003.
JOINT_DAMPING = np.array([0.003] * 7 + [0.0] * 16)

# --- Scene the home pose is made for (the paper, Sec. IV-A) ----------------------------------
#: The robot base (panda_link0) stands on the floor at the world origin, x pointing forward.
#: The mug's outer size [m], from its one definition (physics.config.MugGeometry; the bowl's is
#: BowlGeometry there).
MUG_OUTER_DIAMETER = 2.0 * MugGeometry().outer_radius
MUG_HEIGHT = MugGeometry().height
#: Nominal mug position: standing on the floor in front of the robot [m] (bottom centre).
MUG_NOMINAL_POSITION = (0.55, 0.0, 0.0)

#: Palm orientation for a side grasp of the standing mug (columns = palm_link x, y, z in world):
#: inner face (+x) towards the mug (+x), index finger side (+y) up, fingers (+z) pointing to -y.
#: With the right hand this puts the thumb on top, as a person reaching for a glass.
SIDE_GRASP_PALM_ROTATION = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
#: Pre-grasp palm-centre position relative to the mug's bottom centre [m]: palm 3 cm off the mug wall,
#: at its mid height, offset along +y so the mug sits in front of the proximal phalanges.
PREGRASP_PALM_OFFSET = (-(MUG_OUTER_DIAMETER / 2 + 0.03), 0.06, MUG_HEIGHT / 2)
#: Home palm-centre position relative to the pre-grasp position [m]: 10 cm back, 5 cm up.
HOME_PALM_OFFSET = (-0.10, 0.0, 0.05)

#: Home pose [rad]: palm in SIDE_GRASP_PALM_ROTATION at pre-grasp + HOME_PALM_OFFSET for the nominal
#: mug, fingers straight and open, thumb up out of the way (rotated to oppose the fingers it would
#: sweep over the mug's rim at the pre-grasp pose and knock it over). Arm values solved with Pinocchio IK
#: (dexpour_ti.robot.ik, elbow-up solution with the largest joint-limit margin, 0.73 rad);
#: tests/robot/test_home.py checks the pose, floor clearance and reachability of the pre-grasp.
HOME_QPOS = np.array(
    [-0.1514, 0.6448, 0.6935, -2.3386, -1.2169, 1.1030, 1.4655]  # arm, elbow up
    + [0.0, 0.1, 0.1, 0.1] * 3  # index, middle, ring: straight, slightly flexed
    + [0.263, 0.0, 0.0, 0.0]  # thumb: up, along the palm, clear of the mug's rim on the approach
)
