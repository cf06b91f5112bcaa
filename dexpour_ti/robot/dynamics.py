"""Batched joint-space dynamics of the robot in Taichi (float64): RNEA, CRBA, PD drives, integration.

Recursive Newton-Euler (world-frame vectors, moments about link origins) gives the bias forces
b(q, qd) = C(q, qd) qd + g(q) and inverse dynamics; the Composite Rigid Body Algorithm gives the
mass matrix M(q). Forward dynamics solves (M + diag(armature) + h Kd + h^2 Kp) qdd = rhs by Cholesky
per env: joint-position PD drives are integrated implicitly (stable for any gain at the substep), a
drive whose torque would exceed its effort limit is clamped and made explicit. Semi-implicit Euler,
joint velocities clamped to their limits, joint limits as inelastic stops. Pinocchio's crba / rnea / aba are the reference in the tests.
"""

import numpy as np
import taichi as ti

from dexpour_ti.robot import constants
from dexpour_ti.robot.kinematics import BatchedKinematics, check_joint_array
from dexpour_ti.robot.model import RobotModel

GRAVITY = (0.0, 0.0, -9.81)
TORQUE_MODE_BIT = 30
"""The bit of `factor_explicit` that marks a factor of torque mode (no drive terms at all)."""


@ti.func
def cholesky_factor(A: ti.template(), i_env, n: ti.template()):
    """A[i_env] = L L^T in place (the lower triangle becomes L), A symmetric positive definite (n x n)."""
    for j in range(n):
        s = A[i_env, j, j]
        for k in range(j):
            s -= A[i_env, j, k] * A[i_env, j, k]
        ljj = ti.sqrt(ti.max(s, 1e-12))
        A[i_env, j, j] = ljj
        for i in range(j + 1, n):
            t = A[i_env, i, j]
            for k in range(j):
                t -= A[i_env, i, k] * A[i_env, j, k]
            A[i_env, i, j] = t / ljj


@ti.func
def cholesky_solve(A: ti.template(), i_env, b: ti.template(), x: ti.template(), n: ti.template()):
    """Solve L L^T x = b for env i_env, L the lower triangle of A[i_env] (as left by the factorisation)."""
    for i in range(n):  # forward substitution
        t = b[i_env, i]
        for k in range(i):
            t -= A[i_env, i, k] * x[i_env, k]
        x[i_env, i] = t / A[i_env, i, i]
    for k in range(n):  # back substitution
        i = n - 1 - k
        t = x[i_env, i]
        for j in range(i + 1, n):
            t -= A[i_env, j, i] * x[i_env, j]
        x[i_env, i] = t / A[i_env, i, i]


@ti.data_oriented
class ArticulationDynamics:
    """M(q), b(q, qd) and PD-driven forward dynamics of `num_envs` robots (fields [num_envs, ...], f64)."""

    STATE = ("q", "qd", "target", "tau_ff", "applied", "velocity_clamped", "stop_clamped", "effort_saturated")
    """Carried from one control step to the next (physics/state.py); the fields without an env axis
    are the model, the rest is recomputed within a step."""
    PARAMS = ()

    def __init__(self, model: RobotModel, num_envs: int, *, gravity=GRAVITY) -> None:
        self.model = model
        self.num_envs = B = num_envs
        self.num_links = L = model.num_links
        self.dof = D = model.dof
        self.kin = BatchedKinematics(model, num_envs, dtype=ti.f64)
        self.gravity = tuple(float(g) for g in gravity)
        f64 = ti.f64
        self.g = ti.Vector.field(3, f64, shape=())  # a field, not a literal: literals are float32
        self.g.from_numpy(np.array(self.gravity, np.float64))
        self.mass = ti.field(f64, shape=L)
        self.com = ti.Vector.field(3, f64, shape=L)
        self.inertia = ti.Matrix.field(3, 3, f64, shape=L)
        self.armature = ti.field(f64, shape=D)
        self.damping = ti.field(f64, shape=D)
        self.kp = ti.field(f64, shape=D)
        self.kd = ti.field(f64, shape=D)
        self.effort = ti.field(f64, shape=D)
        self.vel_limit = ti.field(f64, shape=D)
        self.lower = ti.field(f64, shape=D)
        self.upper = ti.field(f64, shape=D)
        self.mass.from_numpy(model.link_mass)
        self.com.from_numpy(model.link_com)
        self.inertia.from_numpy(model.link_inertia)
        self.armature.from_numpy(constants.ARMATURE.astype(np.float64))
        self.damping.from_numpy(constants.JOINT_DAMPING.astype(np.float64))
        self.kp.from_numpy(constants.STIFFNESS.astype(np.float64))
        self.kd.from_numpy(constants.DAMPING.astype(np.float64))
        self.effort.from_numpy(constants.EFFORT_LIMIT.astype(np.float64))
        self.vel_limit.from_numpy(constants.VELOCITY_LIMIT.astype(np.float64))
        self.lower.from_numpy(constants.POSITION_LOWER.astype(np.float64))
        self.upper.from_numpy(constants.POSITION_UPPER.astype(np.float64))
        # state and work arrays
        self.q = self.kin.q  # shared with the FK: [B, D]
        self.qd = ti.field(f64, shape=(B, D))
        self.qdd = ti.field(f64, shape=(B, D))
        self.tau = ti.field(f64, shape=(B, D))  # output of RNEA
        self.bias = ti.field(f64, shape=(B, D))
        self.M = ti.field(f64, shape=(B, D, D))
        self.A = ti.field(f64, shape=(B, D, D))
        self.rhs = ti.field(f64, shape=(B, D))
        self.target = ti.field(f64, shape=(B, D))
        self.tau_ff = ti.field(f64, shape=(B, D))  # feed-forward / external joint torques [N m]
        self.applied = ti.field(f64, shape=(B, D))  # drive torque actually applied at the last step
        self.velocity_clamped = ti.field(ti.i32, shape=B)  # joint-steps held at a velocity limit, until cleared
        self.stop_clamped = ti.field(ti.i32, shape=B)  # joint-steps the step put past a stop, held at it
        self.effort_saturated = ti.field(ti.i32, shape=B)  # joint-steps whose drive met its effort limit
        self.factor_explicit = ti.field(ti.i32, shape=B)  # the explicit drives (bits) of A's current factor
        self.factorisations = ti.field(ti.i32, shape=B)  # factors of A computed, until cleared
        self.drive_work = ti.field(f64, shape=B)  # drives' work (PD + feed-forward) since set_state [J], a running sum
        self.omega = ti.Vector.field(3, f64, shape=(B, L))
        self.alpha = ti.Vector.field(3, f64, shape=(B, L))
        self.acc = ti.Vector.field(3, f64, shape=(B, L))
        self.force = ti.Vector.field(3, f64, shape=(B, L))
        self.moment = ti.Vector.field(3, f64, shape=(B, L))
        self.comp_m = ti.field(f64, shape=(B, L))
        self.comp_h = ti.Vector.field(3, f64, shape=(B, L))
        self.comp_j = ti.Matrix.field(3, 3, f64, shape=(B, L))

    # ------------------------------------------------------------------ kernels
    @ti.kernel
    def _kernel_rnea(self, qdd: ti.template(), with_velocity: ti.i32, with_gravity: ti.i32):
        """tau = M qdd + [C qd] + [g] for the current q, qd (RNEA, serial per env over the links)."""
        self._func_rnea(qdd, with_velocity, with_gravity)

    @ti.func
    def _func_rnea(self, qdd: ti.template(), with_velocity, with_gravity):
        for i_env in range(self.num_envs):
            self._func_rnea_env(qdd, i_env, with_velocity, with_gravity)

    @ti.func
    def _func_rnea_env(self, qdd: ti.template(), i_env, with_velocity, with_gravity):
        """RNEA of env i_env: the links outward (velocities, accelerations, forces), then inward (torques)."""
        g = self.g[None]
        for i_l in range(self.num_links):
            rot = self.kin.link_rot[i_env, i_l]
            o = self.kin.link_pos[i_env, i_l]
            w = ti.Vector.zero(ti.f64, 3)
            al = ti.Vector.zero(ti.f64, 3)
            a = -g * with_gravity  # gravity as an upward acceleration of the base
            i_p = self.kin.link_parent[i_l]
            if i_p >= 0:
                r = o - self.kin.link_pos[i_env, i_p]
                wp, alp = self.omega[i_env, i_p], self.alpha[i_env, i_p]
                w, al = wp, alp
                a = self.acc[i_env, i_p] + alp.cross(r) + wp.cross(wp.cross(r))
            i_d = self.kin.link_dof[i_l]
            if i_d >= 0:
                s = rot @ self.kin.link_axis[i_l]
                v = self.qd[i_env, i_d] * with_velocity
                al += s * qdd[i_env, i_d] + w.cross(s * v)
                w += s * v
            self.omega[i_env, i_l] = w
            self.alpha[i_env, i_l] = al
            self.acc[i_env, i_l] = a
            c = rot @ self.com[i_l]
            ac = a + al.cross(c) + w.cross(w.cross(c))
            iw = rot @ self.inertia[i_l] @ rot.transpose()
            f = self.mass[i_l] * ac
            self.force[i_env, i_l] = f
            self.moment[i_env, i_l] = iw @ al + w.cross(iw @ w) + c.cross(f)
        for k in range(self.num_links):
            i_l = self.num_links - 1 - k
            i_d = self.kin.link_dof[i_l]
            if i_d >= 0:
                s = self.kin.link_rot[i_env, i_l] @ self.kin.link_axis[i_l]
                self.tau[i_env, i_d] = s.dot(self.moment[i_env, i_l])
            i_p = self.kin.link_parent[i_l]
            if i_p >= 0:
                r = self.kin.link_pos[i_env, i_l] - self.kin.link_pos[i_env, i_p]
                self.force[i_env, i_p] += self.force[i_env, i_l]
                self.moment[i_env, i_p] += self.moment[i_env, i_l] + r.cross(self.force[i_env, i_l])

    @ti.kernel
    def _kernel_crba(self):
        """M(q) by composite rigid bodies: subtree mass, first and second moments, bottom-up."""
        eye = ti.Matrix.identity(ti.f64, 3)
        for i_env in range(self.num_envs):
            for i_l in range(self.num_links):
                rot = self.kin.link_rot[i_env, i_l]
                c = self.kin.link_pos[i_env, i_l] + rot @ self.com[i_l]
                m = self.mass[i_l]
                self.comp_m[i_env, i_l] = m
                self.comp_h[i_env, i_l] = m * c
                self.comp_j[i_env, i_l] = rot @ self.inertia[i_l] @ rot.transpose() + m * (c.dot(c) * eye - c.outer_product(c))
            for k in range(self.num_links):
                i_l = self.num_links - 1 - k
                i_p = self.kin.link_parent[i_l]
                if i_p >= 0:
                    self.comp_m[i_env, i_p] += self.comp_m[i_env, i_l]
                    self.comp_h[i_env, i_p] += self.comp_h[i_env, i_l]
                    self.comp_j[i_env, i_p] += self.comp_j[i_env, i_l]
            for i_l in range(self.num_links):
                i = self.kin.link_dof[i_l]
                if i >= 0:
                    m = self.comp_m[i_env, i_l]
                    o = self.kin.link_pos[i_env, i_l]
                    s = self.kin.link_rot[i_env, i_l] @ self.kin.link_axis[i_l]
                    c = self.comp_h[i_env, i_l] / m
                    r = c - o
                    i_com = self.comp_j[i_env, i_l] - m * (c.dot(c) * eye - c.outer_product(c))
                    i_o = i_com + m * (r.dot(r) * eye - r.outer_product(r))
                    f = m * s.cross(r)  # subtree force for a unit acceleration of joint i
                    n = i_o @ s  # its moment about the joint
                    a = i_l
                    while a >= 0:
                        j = self.kin.link_dof[a]
                        if j >= 0:
                            sa = self.kin.link_rot[i_env, a] @ self.kin.link_axis[a]
                            val = sa.dot(n + (o - self.kin.link_pos[i_env, a]).cross(f))
                            self.M[i_env, j, i] = val
                            self.M[i_env, i, j] = val
                        a = self.kin.link_parent[a]

    @ti.kernel
    def _kernel_zero(self, field: ti.template()):
        for I in ti.grouped(field):
            field[I] = 0.0

    @ti.func
    def func_step_env(self, i_env, h, drive, enforce_limits, reuse):
        """The implicit step of env i_env after M (`step`'s; called in a loop over the envs, a caller's
        kernel may add its own per-env stages to that loop): the bias forces b = C qd + g (RNEA with
        qdd = 0), then the system solved and integrated."""
        for i in range(self.dof):
            self.qdd[i_env, i] = 0.0
        self._func_rnea_env(self.qdd, i_env, 1, 1)
        for i in range(self.dof):
            self.bias[i_env, i] = self.tau[i_env, i]
        self._func_solve_step_env(i_env, h, drive, enforce_limits, reuse)

    @ti.kernel
    def _kernel_step(self, h: ti.f64, drive: ti.i32, enforce_limits: ti.i32, reuse: ti.i32):
        for i_env in range(self.num_envs):
            self.func_step_env(i_env, h, drive, enforce_limits, reuse)

    @ti.func
    def _func_solve_step_env(self, i_env, h, drive, enforce_limits, reuse):
        """Env i_env: build the implicit system, Cholesky-solve for qdd, integrate (semi-implicit Euler).
        With reuse, an env whose drives are at their effort limits in the same pattern as when A was last
        factored keeps that factor (M unchanged since): the system is the same matrix."""
        D = ti.static(self.dof)
        explicit = 0  # bit i: joint i's drive adds no implicit stiffness or damping (at its effort limit)
        if drive == 0:  # bit TORQUE_MODE_BIT: torque mode (the joint damping explicit too)
            explicit = 1 << TORQUE_MODE_BIT
        for i in range(D):
            tau = self.tau_ff[i_env, i] - self.damping[i] * self.qd[i_env, i]
            if drive == 1:
                q, v = self.q[i_env, i], self.qd[i_env, i]
                pd = self.kp[i] * (self.target[i_env, i] - q - h * v) - self.kd[i] * v
                lim = self.effort[i]
                if ti.abs(pd) > lim:
                    pd = ti.min(ti.max(pd, -lim), lim)
                    explicit |= 1 << i
                    self.effort_saturated[i_env] += 1
                self.applied[i_env, i] = pd
                tau += pd
            else:
                lim = self.effort[i]
                tau = ti.min(ti.max(self.tau_ff[i_env, i], -lim), lim) - self.damping[i] * self.qd[i_env, i]
                self.applied[i_env, i] = tau
                explicit |= 1 << i
            self.rhs[i_env, i] = tau - self.bias[i_env, i]
        if reuse == 0 or explicit != self.factor_explicit[i_env]:
            for i in range(D):
                for j in range(D):
                    self.A[i_env, i, j] = self.M[i_env, i, j]
                kd = ti.cast(0.0, ti.f64)  # implicit damping and stiffness of the drive (drive mode)
                kp = ti.cast(0.0, ti.f64)
                if drive == 1:
                    kd = self.damping[i]
                    if (explicit >> i) & 1 == 0:
                        kd += self.kd[i]
                        kp = self.kp[i]
                self.A[i_env, i, i] += self.armature[i] + h * kd + h * h * kp
            cholesky_factor(self.A, i_env, D)
            self.factor_explicit[i_env] = explicit
            self.factorisations[i_env] += 1
        cholesky_solve(self.A, i_env, self.rhs, self.qdd, D)
        work = ti.cast(0.0, ti.f64)
        for i in range(D):
            v = self.qd[i_env, i] + h * self.qdd[i_env, i]
            # the drive's torque in the implicit step: its PD at the new velocity (kp (target - q - h v)
            # - kd v), or at its effort limit (explicit), plus the feed-forward
            drive_tau = self.applied[i_env, i] + self.damping[i] * self.qd[i_env, i]  # (torque mode: the command)
            if drive == 1:
                drive_tau = self.applied[i_env, i] + self.tau_ff[i_env, i]  # (at its effort limit: explicit)
                if (explicit >> i) & 1 == 0:
                    drive_tau = self.tau_ff[i_env, i] + self.kp[i] * (self.target[i_env, i] - self.q[i_env, i] - h * v) \
                        - self.kd[i] * v
            if enforce_limits == 1:  # the joint velocity limits, as the robots' controllers enforce them
                if ti.abs(v) > self.vel_limit[i]:
                    self.velocity_clamped[i_env] += 1
                v = ti.min(ti.max(v, -self.vel_limit[i]), self.vel_limit[i])
            q = self.q[i_env, i] + h * v
            if enforce_limits == 1:
                if q < self.lower[i]:
                    q = self.lower[i]
                    v = ti.max(v, 0.0)
                    self.stop_clamped[i_env] += 1
                elif q > self.upper[i]:
                    q = self.upper[i]
                    v = ti.min(v, 0.0)
                    self.stop_clamped[i_env] += 1
            self.qd[i_env, i] = v
            self.q[i_env, i] = q
            work += drive_tau * v * h  # (the velocity the joint moves with, after its limits)
        self.drive_work[i_env] += work

    # ------------------------------------------------------------------ python API
    def set_state(self, q: np.ndarray, qd: np.ndarray | None = None, *, check_limits: bool = True) -> None:
        """Joint positions [rad] and velocities [rad/s], each (num_envs, 23)."""
        q = check_joint_array(q, self.num_envs, check_limits=check_limits)
        qd = np.zeros_like(q) if qd is None else check_joint_array(qd, self.num_envs, name="qd", check_limits=False)
        self.q.from_numpy(q)
        self.qd.from_numpy(qd)
        self.drive_work.fill(0.0)

    def set_targets(self, target: np.ndarray) -> None:
        """Joint position targets [rad], (num_envs, 23), clipped to the joint limits."""
        t = check_joint_array(target, self.num_envs, name="target", check_limits=False)
        self.target.from_numpy(np.clip(t, constants.POSITION_LOWER, constants.POSITION_UPPER))

    def set_feedforward(self, tau: np.ndarray) -> None:
        """Feed-forward joint torques [N m], (num_envs, 23) (added to the drives; torque mode: the command)."""
        self.tau_ff.from_numpy(check_joint_array(tau, self.num_envs, name="tau", check_limits=False))

    def drive_work_done(self) -> np.ndarray:
        """Per env: the work the drives (PD and feed-forward, gravity compensation included) did on the
        joints since set_state [J], sum over substeps of tau_drive . qd h, (num_envs,)."""
        return self.drive_work.to_numpy()

    def velocity_clamp_count(self) -> np.ndarray:
        """Per env: joint-steps whose velocity the limits held (VELOCITY_LIMIT) since the count was last
        cleared (the coupler clears it every control step), (num_envs,) int."""
        return self.velocity_clamped.to_numpy()

    def stop_clamp_count(self) -> np.ndarray:
        """Per env: joint-steps the drive step would have carried past a joint's stop, held there (its
        velocity into the stop removed), since the count was last cleared, (num_envs,) int."""
        return self.stop_clamped.to_numpy()

    def effort_saturation_count(self) -> np.ndarray:
        """Per env: joint-steps whose PD drive asked for more than its effort limit and got the limit,
        since the count was last cleared, (num_envs,) int."""
        return self.effort_saturated.to_numpy()

    def mass_matrix(self) -> np.ndarray:
        """M(q) at the current state, without armature, (num_envs, 23, 23)."""
        self.kin._kernel_forward()
        self._kernel_crba()
        return self.M.to_numpy()

    def bias_forces(self) -> np.ndarray:
        """b(q, qd) = C qd + g at the current state (= pinocchio.rnea(q, qd, 0)), (num_envs, 23)."""
        self.kin._kernel_forward()
        self._kernel_zero(self.qdd)
        self._kernel_rnea(self.qdd, 1, 1)
        return self.tau.to_numpy()

    def inverse_dynamics(self, qdd: np.ndarray) -> np.ndarray:
        """tau = M qdd + C qd + g at the current state (= pinocchio.rnea(q, qd, qdd)), (num_envs, 23)."""
        self.qdd.from_numpy(check_joint_array(qdd, self.num_envs, name="qdd", check_limits=False))
        self.kin._kernel_forward()
        self._kernel_rnea(self.qdd, 1, 1)
        return self.tau.to_numpy()

    def compute_gravity(self) -> None:
        """g(q) into the `tau` field, on the device (no copy to the host)."""
        self.kin._kernel_forward()
        self._kernel_zero(self.qdd)
        self._kernel_rnea(self.qdd, 0, 1)

    def gravity_torques(self) -> np.ndarray:
        """g(q) [N m], (num_envs, 23): the feed-forward that holds the robot still."""
        self.compute_gravity()
        return self.tau.to_numpy()

    def step(self, h: float, *, drive: bool = True, enforce_limits: bool = True, forward: bool = True,
             mass_matrix: bool = True) -> None:
        """Advance by h [s]: PD drives towards the targets (plus feed-forward), or torque mode. A caller
        whose kinematics are already those of the current q passes forward=False; mass_matrix=False
        keeps the last step's M (and A's factor where the drives' effort limits bind as they did then)."""
        if forward:
            self.kin._kernel_forward()
        if mass_matrix:
            self.evaluate_mass_matrix()
        self._kernel_step(h, int(drive), int(enforce_limits), 0 if mass_matrix else 1)

    def evaluate_mass_matrix(self) -> None:
        """M(q) (CRBA) from the current kinematics, for the steps that keep it (`step(mass_matrix=False)`)."""
        self._kernel_crba()

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(q [rad], qd [rad/s]), each (num_envs, 23)."""
        return self.q.to_numpy(), self.qd.to_numpy()
