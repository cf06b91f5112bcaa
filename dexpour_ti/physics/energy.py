"""The mechanical energy of a world's mug and liquid [J] (the energy audit's bodies besides the robot):
kinetic (the mug as a rigid body, its inertia in its own frame; the particles as point masses) and
potential along world z from z = 0."""

from __future__ import annotations

import numpy as np

from dexpour_ti.physics.scene import quat_to_matrix
from dexpour_ti.physics.world import World


def world_energy(world: World) -> dict[str, np.ndarray]:
    """Per env [J], (B,) each: liquid_kinetic, liquid_potential, mug_kinetic, mug_potential (0 without a mug)."""
    g = float(np.linalg.norm(world.cfg.gravity))
    x, v = world.particle_positions().astype(np.float64), world.particle_velocities().astype(np.float64)
    active = np.arange(world.capacity)[None] < world.num_active_particles()[:, None]
    m_p = world.particle_mass.to_numpy().astype(np.float64)[:, None] * active
    out = {"liquid_kinetic": (m_p * 0.5 * (v**2).sum(-1)).sum(1), "liquid_potential": (m_p * g * x[..., 2]).sum(1),
           "mug_kinetic": np.zeros(world.num_envs), "mug_potential": np.zeros(world.num_envs)}
    if world.cfg.mug is not None:
        vel, omega = (a.astype(np.float64) for a in world.mug_velocity())
        _, quat = world.mug_pose()
        inertia = 1.0 / np.array(world.mug_inv_inertia)  # principal, in the mug's frame
        omega_body = np.einsum("bji,bj->bi", np.stack([quat_to_matrix(q) for q in quat]), omega)
        com = world.mug_com.to_numpy().astype(np.float64)
        out["mug_kinetic"] = 0.5 * world.mug_mass * (vel**2).sum(-1) + 0.5 * (inertia * omega_body**2).sum(-1)
        out["mug_potential"] = world.mug_mass * g * com[:, 2]
    return out
