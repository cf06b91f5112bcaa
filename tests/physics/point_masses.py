"""A minimal driven body for the sphere-contact tests: each sphere a free point mass, integrated as an
XPBD particle in numpy (the impulse the solve gave it moves it, then its velocity and an external force
carry it on). A mass of inf along an axis holds the sphere on that axis."""

from __future__ import annotations

import numpy as np

from dexpour_ti.physics.sphere_contacts import SphereContacts
from dexpour_ti.physics.world import World


class PointMasses:
    """`positions` [m] (num_envs, spheres, 3), `mass` [kg] per axis (same shape, inf: held), `radius`
    [m], `velocity` [m/s] and `force` [N] (same shape, default 0); its spheres' contacts: `contacts`."""

    def __init__(self, world: World, positions: np.ndarray, mass: np.ndarray, radius: float,
                 velocity: np.ndarray | None = None, force: np.ndarray | None = None) -> None:
        positions = np.asarray(positions, float)
        self.world = world
        self.contacts = SphereContacts(world, positions.shape[1])
        self.mass = np.broadcast_to(np.asarray(mass, float), positions.shape)
        self.force = np.zeros_like(positions) if force is None else np.broadcast_to(np.asarray(force, float),
                                                                                    positions.shape)
        v = np.zeros_like(positions) if velocity is None else np.asarray(velocity, float)
        self.x_start = positions.copy()
        self.x_pred = positions + world.h * v
        self.contacts.rs_radius.from_numpy(np.full(positions.shape[:2], radius, np.float32))
        w = np.zeros((*positions.shape[:2], 3, 3), np.float32)
        for a in range(3):
            w[..., a, a] = 1.0 / self.mass[..., a]
        self.contacts.rs_w.from_numpy(w)
        self._place()

    def _place(self) -> None:
        self.contacts.rs_pos.from_numpy(self.x_pred.astype(np.float32))
        self.contacts.rs_pos_prev.from_numpy(self.x_start.astype(np.float32))

    def velocity(self) -> np.ndarray:
        """[m/s] over the last substep, (num_envs, spheres, 3)."""
        return (self.x_pred - self.x_start) / self.world.h

    def _move(self) -> None:
        """Substep k: the last substep's solve moved each mass by its impulse / m, then velocity and force."""
        h = self.world.h
        x_solved = self.x_pred + self.contacts.rs_imp_sub.to_numpy() / self.mass
        v = (x_solved - self.x_start) / h + h * self.force / self.mass
        self.x_start, self.x_pred = x_solved, x_solved + h * v
        self._place()

    def step(self) -> None:
        """One control period: the world's and the contacts' stages, the masses moved between them (W constant)."""
        world, contacts = self.world, self.contacts
        # the fastest these masses can push the mug at (the world's health bound on it): their speed now
        world.push_speed.fill(float(np.linalg.norm(self.velocity(), axis=-1).max()))
        world.begin_step()
        contacts.begin_step()
        for k in range(world.cfg.substeps):
            world.predict(k)
            self._move()
            contacts.broad_phase()
            world.build_neighbours()
            for i in range(world.iterations):
                contacts.iterate(world.solve_liquid(i))
            world.velocities()
            contacts.end_substep()
        world.end_step()
