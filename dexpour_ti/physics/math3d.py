"""Small Taichi functions for rigid-body math: quaternions (w, x, y, z) and rotations."""

import taichi as ti


@ti.func
def quat_mul(a, b):
    """Hamilton product a * b of quaternions stored as (w, x, y, z)."""
    return ti.Vector(
        [
            a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
            a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
            a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
            a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
        ]
    )


@ti.func
def quat_conj(q):
    return ti.Vector([q[0], -q[1], -q[2], -q[3]])


@ti.func
def quat_to_mat(q):
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ti.Matrix(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@ti.func
def quat_from_rotation_vector(theta):
    """Unit quaternion of the rotation by the rotation vector theta [rad] (the exponential map)."""
    angle = theta.norm()
    out = ti.Vector([1.0, 0.5 * theta[0], 0.5 * theta[1], 0.5 * theta[2]])  # (first order below 1e-8 rad)
    if angle > 1e-8:
        s = ti.sin(0.5 * angle) / angle
        out = ti.Vector([ti.cos(0.5 * angle), s * theta[0], s * theta[1], s * theta[2]])
    return out


@ti.func
def quat_integrate(q, omega, h):
    """q advanced by the world angular velocity omega [rad/s] over h [s]: exp(h omega) q, normalised.
    Exact for a constant omega, and the inverse of `quat_angular_velocity`: a first-order step
    (q + h/2 [omega, 0] q, normalised) turns by 2 atan(h |omega| / 2) instead of h |omega|, which with
    its inverse would take 99 % of a free mug's 200 rad/s spin in a second."""
    return quat_mul(quat_from_rotation_vector(h * omega), q).normalized()


@ti.func
def quat_apply_rotation(q, dtheta):
    """q rotated by the world rotation vector dtheta [rad] (a position correction, Müller et al. 2020,
    Eq. 9, with the exact exponential map), normalised."""
    return quat_mul(quat_from_rotation_vector(dtheta), q).normalized()


@ti.func
def quat_angular_velocity(q, q_prev, h):
    """World angular velocity [rad/s] that takes q_prev to q in h [s] (Müller et al. 2020, Alg. 2, with
    the exact logarithm: the rotation angle 2 atan2(|v|, w) of dq = q q_prev^*, not 2 |v|)."""
    dq = quat_mul(q, quat_conj(q_prev))
    if dq[0] < 0:
        dq = -dq
    v = ti.Vector([dq[1], dq[2], dq[3]])
    s = v.norm()
    omega = 2.0 / h * v
    if s > 1e-8:
        omega = (2.0 * ti.atan2(s, dq[0]) / (h * s)) * v
    return omega


@ti.func
def quat_slerp(a, b, t):
    """Spherical interpolation between unit quaternions a and b, t in [0, 1]."""
    d = a.dot(b)
    bb = b
    if d < 0:
        bb = -b
        d = -d
    out = a
    if d > 0.9995:
        out = (a + t * (bb - a)).normalized()
    else:
        th = ti.acos(d)
        out = (ti.sin((1 - t) * th) * a + ti.sin(t * th) * bb) / ti.sin(th)
    return out
