"""Exact signed distances (positive outside the solid) of the world's primitive shapes, in Taichi.

Each function returns (d, n): the signed distance [m] and the unit outward normal of the solid.
Cups (the mug, the bowl) are solids of revolution: the union of the side wall (a ring) and the
bottom disc, computed in the (radial, axial) half-plane. Walls are thinner than particles are wide,
so particles inside a cup use the cavity's own distance (`cup_cavity_sdf`), which cannot flip sign
when a particle is pushed past the middle of the wall (no tunnelling through the wall).
"""

import taichi as ti


@ti.func
def _box2(px, pz, cx, cz, ex, ez):
    """2D box SDF at (px, pz), centre (cx, cz), half extents (ex, ez): (d, gx, gz)."""
    sx = 1.0 if px >= cx else -1.0
    sz = 1.0 if pz >= cz else -1.0
    qx = ti.abs(px - cx) - ex
    qz = ti.abs(pz - cz) - ez
    d, gx, gz = 0.0, 0.0, 0.0
    if qx > 0 or qz > 0:
        ox = ti.max(qx, 0.0)
        oz = ti.max(qz, 0.0)
        d = ti.sqrt(ox * ox + oz * oz)
        gx = sx * ox / d
        gz = sz * oz / d
    elif qx > qz:
        d, gx = qx, sx
    else:
        d, gz = qz, sz
    return d, gx, gz


@ti.func
def radial(p):
    rho = ti.sqrt(p[0] * p[0] + p[1] * p[1])
    e = ti.Vector([1.0, 0.0, 0.0])
    if rho > 1e-9:
        e = ti.Vector([p[0] / rho, p[1] / rho, 0.0])
    return rho, e


@ti.func
def cup_sdf(p, inner_radius, outer_radius, height, bottom):
    """Solid cup (open top) with its outer bottom centre at the origin, axis +z. p in the cup frame."""
    rho, e = radial(p)
    da, ga_r, ga_z = _box2(rho, p[2], 0.5 * (inner_radius + outer_radius), 0.5 * height,
                           0.5 * (outer_radius - inner_radius), 0.5 * height)
    db, gb_r, gb_z = _box2(rho, p[2], 0.0, 0.5 * bottom, outer_radius, 0.5 * bottom)
    d, gr, gz = da, ga_r, ga_z
    if db < da:
        d, gr, gz = db, gb_r, gb_z
    return d, gr * e + ti.Vector([0.0, 0.0, gz])


@ti.func
def cup_is_inside(p, inner_radius, outer_radius, height, bottom):
    """Is p (cup frame) on the cavity side of the wall and bottom, below the rim? (side memory)."""
    rho, e = radial(p)
    return rho < 0.5 * (inner_radius + outer_radius) and p[2] > 0.5 * bottom and p[2] < height


@ti.func
def cup_cavity_sdf(p, inner_radius, outer_radius, height, bottom):
    """Distance for a point known to be in the cavity: to the inner wall or the inner bottom.

    Positive while inside the cavity; the normal points into the cavity. Above the rim the solid's
    SDF applies (the rim's top face), so liquid can leave over the rim.
    """
    d, n = 0.0, ti.Vector([0.0, 0.0, 1.0])
    if p[2] < height:
        rho, e = radial(p)
        d_wall = inner_radius - rho
        d_bot = p[2] - bottom
        if d_wall < d_bot:
            d, n = d_wall, -e
        else:
            d = d_bot
    else:
        d, n = cup_sdf(p, inner_radius, outer_radius, height, bottom)
    return d, n


@ti.func
def cylinder_sdf(p, radius, height):
    """Solid cylinder from z = 0 to z = height, axis +z through the origin."""
    rho, e = radial(p)
    d, gr, gz = _box2(rho, p[2], 0.0, 0.5 * height, radius, 0.5 * height)
    return d, gr * e + ti.Vector([0.0, 0.0, gz])


@ti.func
def plane_sdf(p, normal):
    """Half-space below the plane through the origin with unit normal `normal`."""
    return p.dot(normal), normal


@ti.func
def box_interior_sdf(p, lo, hi):
    """Distance from inside an open-top box's side walls (x, y in [lo, hi]) to the nearest wall.

    Positive inside; the normal points into the box. The walls are treated as infinitely thick.
    """
    d = p[0] - lo[0]
    n = ti.Vector([1.0, 0.0, 0.0])
    if hi[0] - p[0] < d:
        d, n = hi[0] - p[0], ti.Vector([-1.0, 0.0, 0.0])
    if p[1] - lo[1] < d:
        d, n = p[1] - lo[1], ti.Vector([0.0, 1.0, 0.0])
    if hi[1] - p[1] < d:
        d, n = hi[1] - p[1], ti.Vector([0.0, -1.0, 0.0])
    return d, n
