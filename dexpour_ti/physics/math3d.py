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
def quat_integrate(q, omega, h):
    """q advanced by the world angular velocity omega [rad/s] over h [s]: q + h/2 [omega, 0] q, normalised."""
    dq = quat_mul(ti.Vector([0.0, omega[0], omega[1], omega[2]]), q)
    out = q + 0.5 * h * dq
    return out.normalized()


@ti.func
def quat_apply_rotation(q, dtheta):
    """q rotated by a small world rotation vector dtheta [rad] (Müller et al. 2020, Eq. 9), normalised."""
    dq = quat_mul(ti.Vector([0.0, dtheta[0], dtheta[1], dtheta[2]]), q)
    out = q + 0.5 * dq
    return out.normalized()


@ti.func
def quat_angular_velocity(q, q_prev, h):
    """World angular velocity [rad/s] that takes q_prev to q in h [s] (Müller et al. 2020, Alg. 2)."""
    dq = quat_mul(q, quat_conj(q_prev))
    omega = 2.0 / h * ti.Vector([dq[1], dq[2], dq[3]])
    if dq[0] < 0:
        omega = -omega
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
