"""Building validation and task scenes from primitives (numpy side of the world's API).

    cfg = WorldConfig(num_envs=4, max_particles=2000, liquid=Liquid.FLUID, bowl=BowlGeometry())
    world = World(cfg)
    pts = fill_cup(cfg.mug, fill=0.7, spacing=cfg.particle_spacing)
    world.set_mug_pose(None, position=(0.5, 0, 0))
    world.set_particles(None, np.broadcast_to(mug_to_world(pts, (0.5, 0, 0)), (4, *pts.shape)))
    world.step()
"""

from __future__ import annotations

import math

import numpy as np

from dexpour_ti.physics.config import MugGeometry


def lattice_block(lo, hi, spacing: float) -> np.ndarray:
    """Cubic lattice points filling the box [lo, hi] [m], a half spacing from its faces, (n, 3)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    counts = np.floor((hi - lo) / spacing + 1e-9).astype(int)
    if np.any(counts < 1):
        raise ValueError(f"box {lo}..{hi} is smaller than one spacing {spacing}")
    axes = [lo[i] + spacing * (0.5 + np.arange(counts[i])) for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def fill_cup(mug: MugGeometry, fill: float, spacing: float) -> np.ndarray:
    """Particle centres filling `fill` of the mug's cavity, in the mug frame, (n, 3).

    A cubic lattice centred on the axis, clipped to the cavity (a particle radius from the wall),
    layered from the inner bottom up to fill * inner_height. Raises ValueError for fill outside (0, 0.9].
    """
    if not (0.0 < fill <= 0.9) or not math.isfinite(fill):
        raise ValueError(f"fill level must be in (0, 0.9] of the mug's capacity, got {fill}")
    r_max = mug.inner_radius - 0.5 * spacing
    top = mug.bottom_thickness + fill * mug.inner_height
    k = np.arange(-int(r_max / spacing), int(r_max / spacing) + 1) * spacing
    z = mug.bottom_thickness + spacing * (0.5 + np.arange(int(np.floor((top - mug.bottom_thickness) / spacing))))
    pts = np.stack(np.meshgrid(k, k, z, indexing="ij"), axis=-1).reshape(-1, 3)
    return pts[np.hypot(pts[:, 0], pts[:, 1]) <= r_max]


def fill_count(mug: MugGeometry, fill: float, spacing: float) -> int:
    """Number of particles fill_cup() places."""
    return len(fill_cup(mug, fill, spacing))


def spacing_for_count(mug: MugGeometry, fill: float, count: int) -> float:
    """The largest particle spacing [m] (within 1 %) at which `fill` of the mug holds >= `count` particles."""
    spacing = (fill * mug.capacity / count) ** (1.0 / 3.0)
    while fill_count(mug, fill, spacing) < count:
        spacing *= 0.99
    return spacing


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def axis_angle_quat(axis, angle: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by `angle` [rad] about `axis`."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * a])


def mug_to_world(points: np.ndarray, position, quat=(1.0, 0.0, 0.0, 0.0)) -> np.ndarray:
    """Points in the mug frame -> env coordinates for a mug frame at `position` with `quat`."""
    return points @ quat_to_matrix(quat).T + np.asarray(position, float)
