"""The robot in the world: the coupler whose spheres the articulation drives (see physics/coupler.py
for the step's stages; here the three that are the robot's).

`drive`, per substep after the world's prediction:
  1. contact torques tau_c = sum_s J_s^T f_s from the impulses the world applied to the robot's
     spheres in the previous substep (f_s = P_s / h^2);
  2. the articulation steps (PD drives + gravity feed-forward + tau_c, implicit, effort-limited);
  3. spheres that went into the floor or the bowl's stand are projected out in joint space through
     the articulation's own (implicit) mass matrix: the arm rests on the floor, never passes through;
  4. the spheres' new centres to the solve;
`inverse_masses`, after the coupler's broad phase:
  5. the effective inverse masses W = J A^-1 J^T of the spheres it listed (A^-1 block-diagonal: the
     arm's 7 x 7 block with the hand locked, each finger's 4 x 4 with its joints on a stop locked):
     the solve shares each contact impulse between the mug and the sphere, so a pinned mug stops the
     arm by an impulse;
`after_solve`:
  6. fallback, counted (`yield_count`): after the solve, a sphere still overlapping the mug by more
     than 1 mm met a mug that could not move away; the robot yields that overlap in joint space, as
     for the floor (step 3). Off with `mug_yield=False`.
So a finger pushes the mug only as hard as its drive (0.5 N m per joint) allows, and the mug pushes
back on the fingers and the arm; nothing attaches the mug to the hand.
"""

import numpy as np
import taichi as ti

from dexpour_ti.physics.config import CouplerConfig
from dexpour_ti.physics.coupler import Coupler
from dexpour_ti.physics.world import World
from dexpour_ti.robot import constants
from dexpour_ti.robot.dynamics import ArticulationDynamics, cholesky_factor, cholesky_solve
from dexpour_ti.robot.model import RobotModel

MUG_OVERLAP_TOLERANCE = 1.0e-3
"""[m] A robot sphere's overlap with the mug the world's solve left behind beyond this is yielded by
the robot in joint space (the fallback: the mug was pinned and the iterations did not separate them)."""


STOP_TOLERANCE = 1.0e-6
"""[rad] A finger joint this close to a limit counts as resting on its stop."""
STOP_LOCK = 1.0e6
"""[kg m^2] Added to a finger joint's diagonal of the 4 x 4 block behind W when it rests on its stop."""


@ti.data_oriented
class RobotInWorld(Coupler):
    """A `World` with the Franka + Allegro articulation coupled to it (one robot per env)."""

    def __init__(self, world: World, model: RobotModel, *, gravity_compensation: bool = True,
                 mug_yield: bool = True, cfg: CouplerConfig | None = None) -> None:
        super().__init__(world, model.num_spheres, cfg)
        self.model = model
        self.num_envs = B = world.num_envs
        self.dyn = ArticulationDynamics(model, B, gravity=world.cfg.gravity)
        self.kin = self.dyn.kin
        self.h = world.cfg.dt
        self.gravity_compensation = gravity_compensation
        self.mug_yield = mug_yield
        self.yields = ti.field(ti.i32, shape=B)  # post-solve yield rounds this control step, per env
        self.floor_rounds = ti.field(ti.i32, shape=B)  # floor / stand projection rounds this control step
        self.floor_first = ti.field(ti.i32, shape=B)  # 2 sphere + shape of the first in the floor / stand
        self.tau_contact = ti.field(ti.f64, shape=(B, model.dof))  # sums over the step's substeps [N m]:
        self.tau_drive = ti.field(ti.f64, shape=(B, model.dof))  # of the contacts' and the drives' torques
        S, D = model.num_spheres, model.dof
        self.num_spheres = S
        # which finger (0-3) each sphere belongs to, -1 for the arm and the palm
        finger = np.full(S, -1, np.int32)
        anc = model.ancestor_dofs()
        for s in range(S):
            link = model.sphere_link[s]
            for f in range(4):
                if anc[link, constants.NUM_ARM_DOF + 4 * f : constants.NUM_ARM_DOF + 4 * f + 4].any():
                    finger[s] = f
        self.sphere_finger = ti.field(ti.i32, shape=S)
        self.sphere_finger.from_numpy(finger)
        self.sphere_is_base = ti.field(ti.i32, shape=S)  # panda_link0 is bolted to the floor
        self.sphere_is_base.from_numpy((model.sphere_link == model.link_index("panda_link0")).astype(np.int32))
        self.finger_minv = ti.Matrix.field(4, 4, ti.f64, shape=(B, 4))
        A = constants.NUM_ARM_DOF
        self.arm_a = ti.field(ti.f64, shape=(B, A, A))  # the arm's block of the implicit system, factored
        self.arm_minv = ti.field(ti.f64, shape=(B, A, A))  # its inverse (the hand locked to the palm)
        self.arm_e = ti.field(ti.f64, shape=(B, A))
        self.arm_x = ti.field(ti.f64, shape=(B, A))
        self.contact_list = ti.field(ti.i32, shape=(B, S))
        self.contact_count = ti.field(ti.i32, shape=B)
        self.tau_gravity = ti.field(ti.f64, shape=(B, D))
        self.work = ti.field(ti.f64, shape=(B, D))
        self.jn = ti.field(ti.f64, shape=(B, D))
        tips = [int(np.flatnonzero(model.sphere_link == model.link_index(t))[0]) for t in constants.FINGERTIP_LINKS]
        self.tip_spheres = np.array(tips)
        self.rs_radius.from_numpy(np.broadcast_to(model.sphere_radius.astype(np.float32), (B, S)).copy())

    # ------------------------------------------------------------------ kernels
    @ti.kernel
    def _kernel_contact_torques(self, inv_h2: ti.f64):
        """tau_ff = gravity feed-forward + sum_s J_s^T f_s, f_s from last substep's sphere impulses.

        First, per env, the list of spheres that were pushed at all (usually a handful), then the
        torques from those only.
        """
        for i_env in range(self.num_envs):
            n = 0
            for i_s in range(self.num_spheres):
                if self.rs_imp_sub[i_env, i_s].norm_sqr() > 0:
                    self.contact_list[i_env, n] = i_s
                    n += 1
            self.contact_count[i_env] = n
        for i_env, i_d in ti.ndrange(self.num_envs, self.dyn.dof):
            i_l = self.kin.dof_link[i_d]
            axis = self.kin.link_rot[i_env, i_l] @ self.kin.link_axis[i_l]
            o = self.kin.link_pos[i_env, i_l]
            m = ti.Vector.zero(ti.f64, 3)
            for k in range(self.contact_count[i_env]):
                i_s = self.contact_list[i_env, k]
                if self.kin.ancestor[self.kin.sphere_link[i_s], i_d] == 1:
                    f = ti.cast(self.rs_imp_sub[i_env, i_s], ti.f64) * inv_h2
                    m += (self.kin.sphere_pos[i_env, i_s] - o).cross(f)
            self.dyn.tau_ff[i_env, i_d] = self.tau_gravity[i_env, i_d] + axis.dot(m)
            self.tau_contact[i_env, i_d] += axis.dot(m)
            self.tau_drive[i_env, i_d] += self.dyn.applied[i_env, i_d]  # the previous substep's, as the contacts

    @ti.func
    def _shape_distance(self, i_env, p, which):
        """(d, n) of world point p to shape `which`: 0 floor, 1 the bowl's stand, 2 the mug. A runtime
        switch, not a template: each caller inlines the projection once (Taichi's compile time)."""
        d, n = self.world.static_sdf(i_env, p, 0)
        if which == 1:
            d, n = self.world.static_sdf(i_env, p, 1)
        elif which == 2:
            d, n = self.world.mug_distance(i_env, p)
        return d, n

    @ti.func
    def _project_out(self, i_env, i_s, which, gap, h):
        """Move sphere i_s out of shape `which` (see _shape_distance) to within `gap` [m] of touching, in
        joint space through the implicit mass matrix (dyn.A's Cholesky factor): dq = A^-1 J_n^T dl,
        J_n = n^T J_s. A joint the correction would push past its limit is taken out and the correction
        solved again without it, so the arm, not a finger bent past its stop, moves the sphere; the
        linearisation and the joints still clamped at a limit leave a rest, so the sphere is measured
        again after each of (up to) three rounds. qd takes dq / h (position-based). Returns the rounds."""
        D = ti.static(self.dyn.dof)
        i_l = self.kin.sphere_link[i_s]
        r = self.kin.sphere_radius[i_s]
        rounds = 0
        for _ in range(3):
            p = self.kin.sphere_pos[i_env, i_s]
            d, n = self._shape_distance(i_env, ti.cast(p, ti.f32), which)
            depth = r - gap - ti.cast(d, ti.f64)
            if depth <= 0:
                break
            nn = ti.cast(n, ti.f64)
            for j in range(D):
                self.jn[i_env, j] = 0.0
                if self.kin.ancestor[i_l, j] == 1:
                    jl = self.kin.dof_link[j]
                    ax = self.kin.link_rot[i_env, jl] @ self.kin.link_axis[jl]
                    self.jn[i_env, j] = nn.dot(ax.cross(p - self.kin.link_pos[i_env, jl]))
            for attempt in range(3):
                cholesky_solve(self.dyn.A, i_env, self.jn, self.work, D)
                w = ti.cast(0.0, ti.f64)
                for j in range(D):
                    w += self.jn[i_env, j] * self.work[i_env, j]
                dl = ti.cast(0.0, ti.f64)
                if w > 1e-12:
                    dl = depth / w
                blocked = 0
                if attempt < 2:
                    for j in range(D):
                        qn = self.dyn.q[i_env, j] + self.work[i_env, j] * dl
                        if (qn < self.dyn.lower[j] or qn > self.dyn.upper[j]) and self.jn[i_env, j] != 0:
                            self.jn[i_env, j] = 0.0
                            blocked += 1
                if blocked == 0:
                    for j in range(D):
                        q_new = ti.min(ti.max(self.dyn.q[i_env, j] + self.work[i_env, j] * dl, self.dyn.lower[j]),
                                       self.dyn.upper[j])
                        self.dyn.qd[i_env, j] += (q_new - self.dyn.q[i_env, j]) / h
                        self.dyn.q[i_env, j] = q_new
                    break
            self.kin.forward_env(i_env)
            rounds += 1
        return rounds

    @ti.kernel
    def _kernel_floor(self, h: ti.f64):
        """Robot spheres out of the floor and the stand, in joint space. First, in parallel, which
        spheres are in either; then, serial per env, every sphere in order from the first of them on
        (a projection moves the others; the ones before it were clear and stay so)."""
        for i_env in range(self.num_envs):
            self.floor_first[i_env] = 2 * self.num_spheres
        for i_env, i_s, which in ti.ndrange(self.num_envs, self.num_spheres, 2):
            if self.sphere_is_base[i_s] == 0:
                d, _ = self._shape_distance(i_env, ti.cast(self.kin.sphere_pos[i_env, i_s], ti.f32), which)
                if self.kin.sphere_radius[i_s] - ti.cast(d, ti.f64) > 0:
                    ti.atomic_min(self.floor_first[i_env], 2 * i_s + which)
        for i_env in range(self.num_envs):
            rounds = 0
            for k in range(self.floor_first[i_env], 2 * self.num_spheres):
                i_s, which = k // 2, k % 2
                if self.sphere_is_base[i_s] == 0:
                    rounds += self._project_out(i_env, i_s, which, 0.0, h)
            self.floor_rounds[i_env] += rounds

    @ti.kernel
    def _kernel_guard(self, h: ti.f64, tol: ti.f64):
        """After the world's solve: what is left of a sphere's overlap with the mug beyond `tol` [m] is
        what the mug could not take (pinned against the floor, the stand or another sphere), so the robot
        yields it in joint space, as it does for the floor; then the floor and the stand again (the yield
        may point down). Serial per env; an env that moved gets its new sphere centres in the world."""
        for i_env in range(self.num_envs):
            if ti.static(self.world.has_mug) and self.world.blown_up[i_env] == 0:
                hit = 0
                # the mug (shape 2), only the spheres the world's broad phase found near it
                for k in range(self.rs_mug_near_count[i_env]):
                    i_s = self.rs_mug_near[i_env, k]
                    if self.sphere_is_base[i_s] == 0:
                        hit += self._project_out(i_env, i_s, 2, tol, h)
                # then, only if the robot moved: floor (0) and stand (1)
                for k, i_s in ti.ndrange(2, self.num_spheres):
                    if self.sphere_is_base[i_s] == 0 and hit > 0:
                        hit += self._project_out(i_env, i_s, k, 0.0, h)
                if hit > 0:
                    self.yields[i_env] += hit
                    for i_s in range(self.num_spheres):
                        self.rs_pos[i_env, i_s] = ti.cast(self.kin.sphere_pos[i_env, i_s], ti.f32)

    @ti.func
    def _func_jacobian_column(self, i_env, j, p):
        """d p / d q_j [m/rad] of a point p moving with a link below joint j (revolute)."""
        jl = self.kin.dof_link[j]
        return (self.kin.link_rot[i_env, jl] @ self.kin.link_axis[jl]).cross(p - self.kin.link_pos[i_env, jl])

    @ti.func
    def _func_implicit_diag(self, i, h):
        """What the implicit drive adds to the diagonal of joint i's row of the system [kg m^2]."""
        return self.dyn.armature[i] + h * (self.dyn.kd[i] + self.dyn.damping[i]) + h * h * self.dyn.kp[i]

    @ti.kernel
    def _kernel_sphere_positions(self):
        """The spheres' centres for the solve, from the current kinematics."""
        for i_env, i_s in ti.ndrange(self.num_envs, self.num_spheres):
            self.rs_pos[i_env, i_s] = ti.cast(self.kin.sphere_pos[i_env, i_s], ti.f32)

    @ti.kernel
    def _kernel_inverse_masses(self, h: ti.f64):
        """The effective inverse masses of the spheres the broad phase listed (of envs that listed any).

        W_s = J_s A^-1 J_s^T with A^-1 taken block-diagonal: the arm's 7 x 7 block (M_aa with the hand
        locked to the palm, plus the drives' implicit terms) and each finger's 4 x 4 block (its base
        held, its joints resting on a stop locked). An arm or palm sphere gets the arm's part, a finger
        sphere both parts; the base link (bolted to the floor) none. The articulation itself responds to
        the contact impulses through the full system (J^T P / h^2 in the next substep)."""
        NA = ti.static(constants.NUM_ARM_DOF)
        for i_env in range(self.num_envs):
            if self.rs_listed_count[i_env] == 0:
                continue
            for i, j in ti.ndrange(NA, NA):
                self.arm_a[i_env, i, j] = self.dyn.M[i_env, i, j]
                if i == j:
                    self.arm_a[i_env, i, j] += self._func_implicit_diag(i, h)
            cholesky_factor(self.arm_a, i_env, NA)
            for c in range(NA):
                for i in range(NA):
                    self.arm_e[i_env, i] = 1.0 if i == c else 0.0
                cholesky_solve(self.arm_a, i_env, self.arm_e, self.arm_x, NA)
                for i in range(NA):
                    self.arm_minv[i_env, i, c] = self.arm_x[i_env, i]
        for i_env, f in ti.ndrange(self.num_envs, 4):
            if self.rs_listed_count[i_env] == 0:
                continue
            m = ti.Matrix.zero(ti.f64, 4, 4)
            for a in ti.static(range(4)):
                for b in ti.static(range(4)):
                    i = constants.NUM_ARM_DOF + 4 * f + a
                    j = constants.NUM_ARM_DOF + 4 * f + b
                    m[a, b] = self.dyn.M[i_env, i, j]
                    if ti.static(a == b):
                        m[a, b] += self._func_implicit_diag(i, h)
                        # a joint resting on its stop does not give way to a push (the stop holds it, as
                        # the thumb's post does): locked in W by a stiffness that dwarfs the link's inertia
                        q = self.dyn.q[i_env, i]
                        if q <= self.dyn.lower[i] + STOP_TOLERANCE or q >= self.dyn.upper[i] - STOP_TOLERANCE:
                            m[a, b] += STOP_LOCK
            self.finger_minv[i_env, f] = m.inverse()
        for i_env, k_listed in ti.ndrange(self.num_envs, self.num_spheres):
            if k_listed >= self.rs_listed_count[i_env]:
                continue
            i_s = self.rs_listed[i_env, k_listed]
            p = self.kin.sphere_pos[i_env, i_s]
            w = ti.Matrix.zero(ti.f64, 3, 3)
            i_l = self.kin.sphere_link[i_s]
            jac_a = ti.Matrix.zero(ti.f64, 3, NA)
            for a in ti.static(range(NA)):
                if self.kin.ancestor[i_l, a] == 1:
                    col = self._func_jacobian_column(i_env, a, p)
                    for k in ti.static(range(3)):
                        jac_a[k, a] = col[k]
            minv = ti.Matrix.zero(ti.f64, NA, NA)
            for a, b in ti.static(ti.ndrange(NA, NA)):
                minv[a, b] = self.arm_minv[i_env, a, b]
            w = jac_a @ minv @ jac_a.transpose()
            f = self.sphere_finger[i_s]
            if f >= 0:
                jac = ti.Matrix.zero(ti.f64, 3, 4)
                for a in ti.static(range(4)):
                    j = constants.NUM_ARM_DOF + 4 * f + a
                    if self.kin.ancestor[i_l, j] == 1:
                        col = self._func_jacobian_column(i_env, j, p)
                        for k in ti.static(range(3)):
                            jac[k, a] = col[k]
                w += jac @ self.finger_minv[i_env, f] @ jac.transpose()
            self.rs_w[i_env, i_s] = ti.cast(w, ti.f32)

    @ti.kernel
    def _kernel_sync_prev(self):
        for i_env, i_s in ti.ndrange(self.num_envs, self.num_spheres):
            self.rs_pos_prev[i_env, i_s] = self.rs_pos[i_env, i_s]

    # ------------------------------------------------------------------ python API
    def reset(self, q: np.ndarray, qd: np.ndarray | None = None, targets: np.ndarray | None = None) -> None:
        """Set every env's joint state [rad, rad/s] (num_envs, 23) and targets (default q). An env given
        its current state back is left exactly as it was (the recomputed kinematics are the same)."""
        self.dyn.set_state(q, qd)
        self.dyn.set_targets(q if targets is None else targets)
        self.kin._kernel_forward()
        self.dyn._kernel_crba()
        self._kernel_sphere_positions()
        self._kernel_sync_prev()

    def set_targets(self, target: np.ndarray) -> None:
        """Joint position targets [rad], (num_envs, 23), clipped to the limits."""
        self.dyn.set_targets(target)

    def drive(self, k: int) -> None:
        # the kinematics are current here (the previous substep's, or step()'s, forward pass)
        self._kernel_contact_torques(1.0 / (self.h * self.h))
        self.dyn.step(self.h, forward=False)
        self.kin._kernel_forward()
        self._kernel_floor(self.h)  # keeps the kinematics current for the envs it moves
        self._kernel_sphere_positions()

    def inverse_masses(self) -> None:
        self._kernel_inverse_masses(self.h)

    def after_solve(self, k: int) -> None:
        if self.mug_yield:
            self._kernel_guard(self.h, MUG_OVERLAP_TOLERANCE)

    def step(self) -> None:
        """One control period: gravity feed-forward at the current pose, then the world's substeps."""
        self.yields.fill(0)
        self.floor_rounds.fill(0)
        self.tau_contact.fill(0)
        self.tau_drive.fill(0)
        if self.gravity_compensation:  # on the device: no host round-trip per step
            self.dyn.compute_gravity()  # (its forward pass makes the kinematics current)
            self.tau_gravity.copy_from(self.dyn.tau)
        else:
            self.kin._kernel_forward()
        super().step()

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.dyn.state()

    def contact_torque(self) -> np.ndarray:
        """Mean joint torque of the contacts over the last control step, sum_s J_s^T f_s [N m],
        (num_envs, 23): what the world's contact impulses did to the articulation."""
        return self.tau_contact.to_numpy() / self.world.cfg.substeps

    def floor_projection_count(self) -> np.ndarray:
        """Per env: rounds of the joint-space projection that kept spheres out of the floor and the
        stand over the last control step, (num_envs,) int (a position correction, not an impulse)."""
        return self.floor_rounds.to_numpy()

    def drive_torque(self) -> np.ndarray:
        """Mean torque of the joint drives (PD, effort-limited) over the last control step [N m], (num_envs, 23)."""
        return self.tau_drive.to_numpy() / self.world.cfg.substeps

    def yield_count(self) -> np.ndarray:
        """Per env: rounds of the post-solve yield (the robot moved in joint space out of a mug that
        could not take its push) over the last control step, (num_envs,) int; 0 when the contact
        impulses alone kept every sphere within MUG_OVERLAP_TOLERANCE of the mug."""
        return self.yields.to_numpy()

    def touch(self) -> dict[str, np.ndarray]:
        """Mean contact with the mug over the last step: fingertip normal force [N] (num_envs, 4), its
        flag, and per sphere-carrying link whether any of its spheres touched the mug."""
        scale = 1.0 / (self.h * self.h * self.world.cfg.substeps)
        normal = self.mug_normal_impulses() * scale
        tip = normal[:, self.tip_spheres]
        links = np.unique(self.model.sphere_link)
        per_link = np.stack([(normal[:, self.model.sphere_link == link] > 0).any(axis=1) for link in links], axis=1)
        return {"fingertip_force": tip, "fingertip_contact": tip > 0, "link_contact": per_link,
                "link_names": [self.model.link_names[i] for i in links]}
