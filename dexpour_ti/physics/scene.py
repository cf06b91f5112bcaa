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

    The liquid's volume is fill * capacity and each particle stands for spacing^3 of it, so there are
    round(fill * capacity / spacing^3) particles, on a cubic lattice centred on the axis, clipped a
    particle radius inside the wall, layered from the inner bottom up (the lattice is a little taller
    than the settled liquid: it is sparser than the liquid at the wall). Raises ValueError for fill
    outside (0, 0.9].
    """
    if not (0.0 < fill <= 0.9) or not math.isfinite(fill):
        raise ValueError(f"fill level must be in (0, 0.9] of the mug's capacity, got {fill}")
    r_max = mug.inner_radius - 0.5 * spacing
    count = int(round(fill * mug.capacity / spacing**3))
    k = np.arange(-int(r_max / spacing), int(r_max / spacing) + 1) * spacing
    layer = np.stack(np.meshgrid(k, k, indexing="ij"), axis=-1).reshape(-1, 2)
    layer = layer[np.hypot(layer[:, 0], layer[:, 1]) <= r_max]
    layer = layer[np.argsort(np.hypot(layer[:, 0], layer[:, 1]), kind="stable")]  # a partial top layer: centre first
    num_layers = int(np.ceil(count / len(layer)))
    z = mug.bottom_thickness + spacing * (0.5 + np.arange(num_layers))
    if z[-1] + 0.5 * spacing > mug.height:
        raise ValueError(f"{count} particles at spacing {spacing} m do not fit in the mug")
    pts = np.concatenate([np.column_stack([layer, np.full(len(layer), zi)]) for zi in z])
    return pts[:count]


def place_spheres(mug: MugGeometry, count: int, radius: float) -> np.ndarray:
    """Centres of `count` proxy spheres of `radius` [m] stacked in the mug's cavity, mug frame, (count, 3).

    Square layers at 2r (+0.1 %) spacing, clipped a radius inside the wall, centre first, bottom up.
    """
    if count < 1:
        raise ValueError(f"need at least one proxy sphere, got {count}")
    spacing = 2.0 * radius * 1.001
    r_max = mug.inner_radius - radius
    if r_max < 0:
        raise ValueError(f"proxy spheres of radius {radius} m do not fit in the mug")
    k = np.arange(-int(r_max / spacing), int(r_max / spacing) + 1) * spacing
    k = k - (k.mean() if len(k) % 2 == 0 else 0.0)
    layer = np.stack(np.meshgrid(k, k, indexing="ij"), axis=-1).reshape(-1, 2)
    layer = layer[np.hypot(layer[:, 0], layer[:, 1]) <= r_max]
    layer = layer[np.argsort(np.hypot(layer[:, 0], layer[:, 1]), kind="stable")]
    num_layers = int(np.ceil(count / len(layer)))
    z = mug.bottom_thickness + radius + spacing * np.arange(num_layers)
    if z[-1] + radius > mug.height:
        raise ValueError(f"{count} proxy spheres of radius {radius} m do not fit in the mug")
    pts = np.concatenate([np.column_stack([layer, np.full(len(layer), zi)]) for zi in z])
    return pts[:count]


def fill_count(mug: MugGeometry, fill: float, spacing: float) -> int:
    """Number of particles fill_cup() places."""
    return len(fill_cup(mug, fill, spacing))


def spacing_for_count(mug: MugGeometry, fill: float, count: int) -> float:
    """The largest particle spacing [m] (within 1 %) at which `fill` of the mug holds >= `count` particles
    that fit below the rim (very coarse fluids need more particles than `count` to fit)."""
    spacing = (fill * mug.capacity / count) ** (1.0 / 3.0)
    while True:
        try:
            if fill_count(mug, fill, spacing) >= count:
                return spacing
        except ValueError:  # too coarse for the cavity: the lattice does not fit below the rim
            pass
        spacing *= 0.99


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z): shape (..., 4) -> (..., 3, 3)."""
    q = np.asarray(q, float)
    w, x, y, z = np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def axis_angle_quat(axis, angle: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by `angle` [rad] about `axis`."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * a])


def mug_to_world(points: np.ndarray, position, quat=(1.0, 0.0, 0.0, 0.0)) -> np.ndarray:
    """Points in the mug frame -> env coordinates for a mug frame at `position` with `quat`."""
    return points @ quat_to_matrix(quat).T + np.asarray(position, float)
