"""The energy audit's two sides: the mechanical energy of the robot, the mug and the liquid, and the
work of the drives. Energy comes only from the drives and gravity, so over any span
E(t) - E(0) <= W_drives(0, t) (with gravity's work in E as potential energy); contacts, push-outs,
friction and clamps may only take energy away.

The robot's kinetic and potential energy are Pinocchio's (the reference model, not the solver's own
mass matrix), its rotors' kinetic energy 1/2 armature qd^2 added; the mug's is that of a rigid body
(its inertia in its own frame); the liquid's that of its particles. Potentials are measured along
world z from z = 0.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from dexpour_ti.physics.energy import world_energy
from dexpour_ti.robot import constants, ik
from dexpour_ti.robot.coupling import RobotInWorld


def robot_energy(q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(kinetic, potential) [J] of the robot at joint positions q and velocities qd (B, 23), each (B,)."""
    robot = ik.pinocchio_robot()
    model, data = robot.model, robot.data
    kin, pot = np.zeros(len(q)), np.zeros(len(q))
    for e in range(len(q)):
        qp, vp = robot.to_pin(q[e]), robot.to_pin(qd[e])
        kin[e] = pin.computeKineticEnergy(model, data, qp, vp) + 0.5 * float(constants.ARMATURE @ (qd[e] ** 2))
        pot[e] = pin.computePotentialEnergy(model, data, qp)
    return kin, pot


def mechanical_energy(robot: RobotInWorld) -> dict[str, np.ndarray]:
    """Per env [J], (B,) each: the robot's kinetic and potential energy, the mug's and the liquid's
    (physics.energy.world_energy), the total."""
    q, qd = robot.state()
    out = dict(zip(("robot_kinetic", "robot_potential"), robot_energy(q, qd)))
    out.update(world_energy(robot.world))
    out["total"] = sum(out.values())
    return out


def drive_work(robot: RobotInWorld) -> np.ndarray:
    """The drives' work since the robot's last reset [J], (B,) (ArticulationDynamics.drive_work_done)."""
    return robot.dyn.drive_work_done()
