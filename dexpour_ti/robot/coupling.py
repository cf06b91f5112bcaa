"""The coupler: the robot, the mug, the particles and the static shapes together. `RobotInWorld.step`
lists the control step's stages in order, the world's (particles, mug), the sphere contacts' and the
articulation's; it is the only place that knows all three. Design: docs/physics.md.

The robot's stages, per substep:
  1. after the world's prediction, the articulation steps (PD drives + gravity feed-forward, implicit,
     effort- and velocity-limited) and the spheres' centres go to the solve (where the drives alone
     would take them);
  2. after the contacts' broad phase, the implicit system A (M + the drives' implicit terms; a joint
     resting on a stop, or pushed towards one within STOP_BAND by the last contacts, locked) is
     factored, and the effective inverse masses W = J A_b^-1 J^T of the spheres it listed come from its
     blocks (A_b: the arm's 7 x 7 with the hand locked, each finger's 4 x 4): the solve shares each
     contact impulse (with the mug, the particles, the floor, the stand, the bowl) between the sphere
     and the other side by W;
  3. after each iteration, where the impulses so far move every listed sphere, through A's factor; a
     joint they would push past a stop is locked and A factored again (W follows) before the next
     iteration, so the stop, not a clamp after the solve, holds it;
  4. after the iterations, the substep's impulses on the spheres move the articulation through A's
     factor (XPBD: dq and dq / h): every sphere ends where the last iteration put it, the joint
     velocities carry the impulse on, and the drives feel the contacts as the state they start the
     next substep from.
There is no position projection: a pinned mug, the floor and a stop stop the arm by impulses alone.
So a finger pushes the mug only as hard as its drive (0.5 N m per joint) allows, and the mug pushes
back on the fingers and the arm; nothing attaches the mug to the hand.
"""

import numpy as np
import taichi as ti

from dexpour_ti.physics import pool, state
from dexpour_ti.physics.config import CouplerConfig
from dexpour_ti.physics.sphere_contacts import SphereContacts
from dexpour_ti.physics.world import World
from dexpour_ti.robot import constants
from dexpour_ti.robot.dynamics import ArticulationDynamics, cholesky_factor, cholesky_solve
from dexpour_ti.robot.model import RobotModel

STOP_TOLERANCE = 1.0e-6
"""[rad] A joint this close to a limit counts as resting on its stop."""
STOP_BAND = 1.0e-2
"""[rad] A joint the last substep's contacts pushed towards a stop this close to it is held by the stop."""
STOP_LOCK = 1.0e6
"""[kg m^2] Added to a joint's diagonal of the implicit system (and of its blocks behind W) when a stop holds it."""


@ti.data_oriented
class RobotInWorld:
    """A `World` with the Franka + Allegro articulation coupled to it (one robot per env) through the
    collision spheres' contacts (`contacts`)."""

    STATE = ("push_dir", "limit_clamps", "impulse_velocity_clamps", "stop_locks", "tau_contact", "tau_drive")
    """Carried from one control step to the next (physics/state.py), besides the world's, the
    contacts' and the articulation's."""
    PARAMS = ()

    def __init__(self, world: World, model: RobotModel, *, gravity_compensation: bool = True,
                 cfg: CouplerConfig | None = None) -> None:
        self.world = world
        self.contacts = SphereContacts(world, model.num_spheres, cfg)
        self.model = model
        self.num_envs = B = world.num_envs
        self.dyn = ArticulationDynamics(model, B, gravity=world.cfg.gravity)
        self.kin = self.dyn.kin
        self.h = world.cfg.dt
        self.env_block = pool.env_block_dim()  # hand-outs of the per-env substep loops
        self.gravity_compensation = gravity_compensation
        self.jac = ti.Vector.field(3, ti.f64, shape=(B, model.num_spheres, model.dof))  # d centre / d q_j, listed
        self.pushed = ti.field(ti.i32, shape=B)  # _func_pending_env found impulses: jn, work hold their response
        self.push_dir = ti.field(ti.i32, shape=(B, model.dof))  # sign of the last contact step dq per joint
        self.limit_clamps = ti.field(ti.i32, shape=B)  # joints a contact impulse pushed onto a stop, this step
        self.stop_locks = ti.field(ti.i32, shape=B)  # stops met within a substep's iterations, this step
        # joint-substeps the contacts' move left faster than the joint's velocity limit, held there
        self.impulse_velocity_clamps = ti.field(ti.i32, shape=B)
        self.a_extra = ti.field(ti.i32, shape=B)  # joints (bits) the substep's iterations found pushed onto a stop
        self.a_relock = ti.field(ti.i32, shape=B)  # the system is to be factored (again) before the next pass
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
        self.finger_minv = ti.Matrix.field(4, 4, ti.f64, shape=(B, 4))
        A = constants.NUM_ARM_DOF
        self.arm_minv = ti.field(ti.f64, shape=(B, A, A))  # the arm's block's inverse (the hand locked to the palm)
        self.arm_e = ti.field(ti.f64, shape=(B, A))
        self.a_full = ti.field(ti.f64, shape=(B, D, D))  # the implicit system with the stops' locks, factored
        self.a_locked = ti.field(ti.i32, shape=B)  # a_full's key: its locked joints (bits),
        self.a_explicit = ti.field(ti.i32, shape=B)  # its explicit drives (bits),
        self.a_valid = ti.field(ti.i32, shape=B)  # and whether it is of the current M
        self.a_fresh = ti.field(ti.i32, shape=B)  # a_full factored in this substep (its blocks' inverses follow)
        self.arm_x = ti.field(ti.f64, shape=(B, A))
        self.work = ti.field(ti.f64, shape=(B, D))
        self.jn = ti.field(ti.f64, shape=(B, D))
        tips = [int(np.flatnonzero(model.sphere_link == model.link_index(t))[0]) for t in constants.FINGERTIP_LINKS]
        self.tip_spheres = np.array(tips)
        self.contacts.rs_radius.from_numpy(np.broadcast_to(model.sphere_radius.astype(np.float32), (B, S)).copy())
        self.contacts.rs_body.from_numpy(model.sphere_link.astype(np.int32))  # (the mug's mass splitting)
        # the world's health bound on the mug: how fast a link can turn (its joints' limits summed; the
        # speed, per pose, `_kernel_push_speed`)
        world.push_spin.fill(float((anc[model.sphere_link] * constants.VELOCITY_LIMIT).sum(axis=1).max()))

    # ------------------------------------------------------------------ kernels
    @ti.kernel
    def _kernel_apply_impulses(self, h: ti.f64, inv_h2: ti.f64):
        """The substep's contact impulses on the spheres move the articulation now (XPBD: the position
        change and the velocity change dq / h of one impulse): dq = A^-1 sum_s J_s^T P_s through the
        implicit system's factor (the whole chain: a finger's push moves the arm, and back), so a sphere
        ends where the last iteration's `_func_pending_env` put it. A joint the step would push past its
        stop stops there (counted: `limit_clamps`). Then the env's kinematics and sphere centres are current again.
        Serial per env."""
        for i_env, i_d in ti.ndrange(self.num_envs, self.dyn.dof):
            self.tau_drive[i_env, i_d] += self.dyn.applied[i_env, i_d]
        for i_env in range(self.num_envs):
            self._func_move_by_impulses(i_env, h, inv_h2)

    @ti.func
    def _func_apply_impulses_env(self, i_env, h, inv_h2):
        """`_kernel_apply_impulses` for env i_env alone (the per-env layout)."""
        for i_d in range(self.dyn.dof):
            self.tau_drive[i_env, i_d] += self.dyn.applied[i_env, i_d]
        self._func_move_by_impulses(i_env, h, inv_h2)

    @ti.func
    def _func_move_by_impulses(self, i_env, h, inv_h2):
        D = ti.static(self.dyn.dof)
        if self.pushed[i_env] == 0:  # (jn and work: the last iteration's _func_pending_env, the same impulses)
            for j in range(D):
                self.push_dir[i_env, j] = 0
        else:
            for j in range(D):
                self.tau_contact[i_env, j] += self.jn[i_env, j] * inv_h2
            for i in range(D):
                q = self.dyn.q[i_env, i]
                self.push_dir[i_env, i] = 0
                if self.work[i_env, i] > 1e-12:
                    self.push_dir[i_env, i] = 1
                elif self.work[i_env, i] < -1e-12:
                    self.push_dir[i_env, i] = -1
                q_new = q + self.work[i_env, i]
                if q_new < self.dyn.lower[i] or q_new > self.dyn.upper[i]:
                    if q_new < self.dyn.lower[i] - STOP_TOLERANCE or q_new > self.dyn.upper[i] + STOP_TOLERANCE:
                        self.limit_clamps[i_env] += 1  # (a locked joint's rounding-level overshoot is not)
                    q_new = ti.min(ti.max(q_new, self.dyn.lower[i]), self.dyn.upper[i])
                # the joint moves by the impulses' step, and no faster than its velocity limit after it
                # (the drive step's bound, which the impulses would otherwise pass until the next one)
                v = self.dyn.qd[i_env, i] + (q_new - q) / h
                lim = self.dyn.vel_limit[i]
                if ti.abs(v) > lim:
                    v = ti.min(ti.max(v, -lim), lim)
                    self.impulse_velocity_clamps[i_env] += 1
                self.dyn.qd[i_env, i] = v
                self.dyn.q[i_env, i] = q_new
            self.kin.forward_env(i_env)
            self._func_sphere_positions_env(i_env)

    @ti.func
    def _func_jacobian_column(self, i_env, j, p):
        """d p / d q_j [m/rad] of a point p moving with a link below joint j (revolute)."""
        jl = self.kin.dof_link[j]
        return (self.kin.link_rot[i_env, jl] @ self.kin.link_axis[jl]).cross(p - self.kin.link_pos[i_env, jl])

    @ti.func
    def _func_block_response(self, i_env):
        """jn = sum_s J_s^T P_s over the listed spheres (the substep's impulses so far, rs_imp_sub) and
        work = A^-1 jn, the joint step they make through the implicit system's factor. Returns whether
        any sphere was pushed."""
        D = ti.static(self.dyn.dof)
        for j in range(D):
            self.jn[i_env, j] = 0.0
        pushed = 0
        for k in range(self.contacts.rs_listed_count[i_env]):
            i_s = self.contacts.rs_listed[i_env, k]
            imp = ti.cast(self.contacts.rs_imp_sub[i_env, i_s], ti.f64)
            if imp.norm_sqr() > 0:
                pushed = 1
                for j in range(D):
                    self.jn[i_env, j] += self.jac[i_env, i_s, j].dot(imp)
        if pushed == 1:
            cholesky_solve(self.a_full, i_env, self.jn, self.work, D)
        return pushed

    @ti.kernel
    def _kernel_iteration(self, dx: ti.template(), h: ti.f64, reuse: ti.i32, last: ti.template(), scorr_scale: float):
        """One pass of the iterations, one launch: unless `last` (the pass after the last iteration), the
        liquid's own constraint into dx (`World.solve_liquid`'s loops); the system factored where it
        is due (`_func_system_env`: in the per-env layout the substep's first, and after stops met);
        then, unless `last`, one iteration of the contacts after the liquid's correction dx and where
        its impulses move the spheres."""
        if ti.static(not last):
            self.world.func_solve_liquid(pool.LOOPS, 0, scorr_scale)
        if ti.static(self.contacts.per_env):
            for i_env in range(self.num_envs):
                self._func_system_env(i_env, h, reuse)
                if ti.static(not last):
                    self.contacts.func_iterate_env(i_env, dx)
                    self._func_pending_env(i_env)
        else:
            for i_env in range(self.num_envs):
                self._func_system_env(i_env, h, reuse)
            if ti.static(not last):  # (static: loops under a run-time `if` would run serially)
                self.contacts.func_iterate(dx)
                for i_env in range(self.num_envs):
                    self._func_pending_env(i_env)

    @ti.func
    def _func_pending_env(self, i_env):
        """After each iteration: where the impulses so far will move each listed sphere, J_s A^-1
        sum_t J_t^T P_t, so the next iteration sees every sphere of the chain moved by every push on it
        (two fingertip spheres pushed at once do not each resolve the same overlap). Joints that step
        would push past a stop are to be held by it from the next pass on (`_func_stops_met`)."""
        self.pushed[i_env] = 0
        if self.contacts.rs_listed_count[i_env] > 0 and self._func_block_response(i_env) == 1:
            self._func_stops_met(i_env)
            self._func_pending_positions(i_env)

    @ti.func
    def _func_pending_positions(self, i_env):
        """rs_pending = J_s work of every listed sphere (work: the joint step of the impulses so far)."""
        D = ti.static(self.dyn.dof)
        self.pushed[i_env] = 1
        for k in range(self.contacts.rs_listed_count[i_env]):
            i_s = self.contacts.rs_listed[i_env, k]
            d = ti.Vector.zero(ti.f64, 3)
            for j in range(D):
                d += self.jac[i_env, i_s, j] * self.work[i_env, j]
            self.contacts.rs_pending[i_env, i_s] = ti.cast(d, ti.f32)

    @ti.func
    def _func_stops_met(self, i_env):
        """The joints the impulses so far would push past a stop (by more than STOP_TOLERANCE) that A
        does not lock yet are to be locked (`a_extra`): before the next pass A is factored again with
        them held and W of the listed spheres follows (`_func_system_env`), so the next iterations see
        the stop hold the joint and the sphere's share of each correction goes to the other side (the
        joint limits as one-sided constraints, their active set grown within the substep). Counted in
        `stop_locks`."""
        D = ti.static(self.dyn.dof)
        met = 0
        for i in range(D):
            q_new = self.dyn.q[i_env, i] + self.work[i_env, i]
            if ((self.a_locked[i_env] >> i) & 1 == 0
                    and (q_new < self.dyn.lower[i] - STOP_TOLERANCE or q_new > self.dyn.upper[i] + STOP_TOLERANCE)):
                met |= 1 << i
        if met != 0:
            self.stop_locks[i_env] += 1
            self.a_extra[i_env] |= met
            self.a_relock[i_env] = 1

    @ti.func
    def _func_system_env(self, i_env, h, reuse):
        """Where due (`a_relock`), env i_env's system factored and W of its listed spheres
        (`_func_inverse_masses_env`), then, if the iterations have pushed, where their impulses move
        the spheres through the new factor. The one place a per-env kernel builds the system."""
        if self.a_relock[i_env] == 1:
            self.a_relock[i_env] = 0
            self._func_inverse_masses_env(i_env, h, reuse)
            if self.pushed[i_env] == 1 and self._func_block_response(i_env) == 1:
                self._func_pending_positions(i_env)

    @ti.func
    def _func_held_by_stop(self, i_env, i):
        """Joint i rests on a stop, or the last substep's contacts pushed it towards one within STOP_BAND:
        the stop, not the joint, takes a push (locked in W)."""
        q = self.dyn.q[i_env, i]
        lo, hi = self.dyn.lower[i], self.dyn.upper[i]
        d = self.push_dir[i_env, i]
        return (q <= lo + STOP_TOLERANCE or q >= hi - STOP_TOLERANCE or (d < 0 and q < lo + STOP_BAND)
                or (d > 0 and q > hi - STOP_BAND))

    @ti.func
    def _func_implicit_diag(self, i_env, i, h):
        """What the implicit drive adds to the diagonal of joint i's row of the system [kg m^2], as the
        articulation's step built it: a drive at its effort limit pushes with a constant torque and adds
        no stiffness or damping (only the joint's own damping and armature stay)."""
        d = self.dyn.armature[i] + h * self.dyn.damping[i]
        if (self.dyn.factor_explicit[i_env] >> i) & 1 == 0:
            d += h * self.dyn.kd[i] + h * h * self.dyn.kp[i]
        return d

    @ti.kernel
    def _kernel_sphere_positions(self):
        for i_env in range(self.num_envs):
            self._func_sphere_positions_env(i_env)

    @ti.func
    def _func_sphere_positions_env(self, i_env):
        """Env i_env's sphere centres for the solve, from the current kinematics."""
        for i_s in range(self.num_spheres):
            self.contacts.rs_pos[i_env, i_s] = ti.cast(self.kin.sphere_pos[i_env, i_s], ti.f32)

    @ti.kernel
    def _kernel_inverse_masses(self, h: ti.f64, reuse: ti.i32):
        """The implicit system's factor and the effective inverse masses of the spheres the broad phase
        listed (of envs that listed any).

        A = M + the drives' implicit terms + a lock on each joint a stop holds, factored A = L L^T: the
        response to the contacts (`_func_joint_response`). W_s = J_s A_b^-1 J_s^T from A's blocks: the
        arm's 7 x 7 (M_aa with the hand locked to the palm: L's leading block is its factor) and each
        finger's 4 x 4 (its base held). An arm or palm sphere gets the arm's part, a finger sphere both
        parts; the base link (bolted to the floor) none. W only shares each correction between a sphere
        and the other side within an iteration; where the sphere then stands comes from A's factor.
        With reuse, an env whose locks and explicit drives are those of its last factor (of the same M)
        keeps it and its blocks' inverses; the Jacobians and W are always of the current pose."""
        for i_env in range(self.num_envs):
            self.a_extra[i_env] = 0
            self.a_relock[i_env] = 0
            self.pushed[i_env] = 0
            self._func_factor_env(i_env, h, reuse)
        for i_env, f in ti.ndrange(self.num_envs, 4):
            self._func_finger_block(i_env, f, h)
        for i_env, k_listed in ti.ndrange(self.num_envs, self.num_spheres):
            if k_listed < self.contacts.rs_listed_count[i_env]:
                self._func_sphere_w(i_env, self.contacts.rs_listed[i_env, k_listed])

    @ti.func
    def _func_inverse_masses_env(self, i_env, h, reuse):
        """`_kernel_inverse_masses` for env i_env alone (the per-env layout, CouplerConfig.loops)."""
        self._func_factor_env(i_env, h, reuse)
        for f in range(4):
            self._func_finger_block(i_env, f, h)
        for k in range(self.contacts.rs_listed_count[i_env]):
            self._func_sphere_w(i_env, self.contacts.rs_listed[i_env, k])

    @ti.func
    def _func_factor_env(self, i_env, h, reuse):
        """Env i_env's factor A = L L^T and the arm block's inverse, unless it listed no sphere or its
        last factor still holds (a_fresh: factored now)."""
        D = ti.static(self.dyn.dof)
        self.a_fresh[i_env] = 0
        if reuse == 0:
            self.a_valid[i_env] = 0
        if self.contacts.rs_listed_count[i_env] > 0:
            locked = self.a_extra[i_env]  # (the stops the substep's iterations met)
            for i in range(D):
                if self._func_held_by_stop(i_env, i):
                    locked |= 1 << i
            if not (self.a_valid[i_env] == 1 and locked == self.a_locked[i_env]
                    and self.dyn.factor_explicit[i_env] == self.a_explicit[i_env]):
                self._func_factor(i_env, locked, h)

    @ti.func
    def _func_factor(self, i_env, locked, h):
        """Env i_env's A (the joints of bit mask `locked` held by their stops) factored, A = L L^T, and
        the arm block's inverse."""
        NA = ti.static(constants.NUM_ARM_DOF)
        D = ti.static(self.dyn.dof)
        self.a_valid[i_env] = 1
        self.a_locked[i_env] = locked
        self.a_explicit[i_env] = self.dyn.factor_explicit[i_env]
        self.a_fresh[i_env] = 1
        self.dyn.factorisations[i_env] += 1
        for i, j in ti.ndrange(D, D):
            self.a_full[i_env, i, j] = self.dyn.M[i_env, i, j]
            if i == j:
                self.a_full[i_env, i, j] += self._func_implicit_diag(i_env, i, h)
                if (locked >> i) & 1 == 1:
                    self.a_full[i_env, i, j] += STOP_LOCK
        cholesky_factor(self.a_full, i_env, D)
        for c in range(NA):
            for i in range(NA):
                self.arm_e[i_env, i] = 1.0 if i == c else 0.0
            cholesky_solve(self.a_full, i_env, self.arm_e, self.arm_x, NA)
            for i in range(NA):
                self.arm_minv[i_env, i, c] = self.arm_x[i_env, i]

    @ti.func
    def _func_finger_block(self, i_env, f, h):
        """Finger f's 4 x 4 block of A inverted (its base held), where env i_env was factored now."""
        if self.a_fresh[i_env] == 1:
            m = ti.Matrix.zero(ti.f64, 4, 4)
            for a in ti.static(range(4)):
                for b in ti.static(range(4)):
                    i = constants.NUM_ARM_DOF + 4 * f + a
                    j = constants.NUM_ARM_DOF + 4 * f + b
                    m[a, b] = self.dyn.M[i_env, i, j]
                    if ti.static(a == b):
                        m[a, b] += self._func_implicit_diag(i_env, i, h)
                        # a joint resting on its stop does not give way to a push (the stop holds it, as
                        # the thumb's post does): locked in W by a stiffness that dwarfs the link's inertia
                        if (self.a_locked[i_env] >> i) & 1 == 1:
                            m[a, b] += STOP_LOCK
            self.finger_minv[i_env, f] = m.inverse()

    @ti.func
    def _func_sphere_w(self, i_env, i_s):
        """Sphere i_s's Jacobian (stored) and its effective inverse mass W_s = J A_b^-1 J^T."""
        NA = ti.static(constants.NUM_ARM_DOF)
        p = self.kin.sphere_pos[i_env, i_s]
        i_l = self.kin.sphere_link[i_s]
        for j in range(self.dyn.dof):
            col = ti.Vector.zero(ti.f64, 3)
            if self.kin.ancestor[i_l, j] == 1:
                col = self._func_jacobian_column(i_env, j, p)
            self.jac[i_env, i_s, j] = col
        jac_a = ti.Matrix.zero(ti.f64, 3, NA)  # the columns just stored (zero off the chain)
        for a in ti.static(range(NA)):
            col = self.jac[i_env, i_s, a]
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
                col = self.jac[i_env, i_s, constants.NUM_ARM_DOF + 4 * f + a]
                for k in ti.static(range(3)):
                    jac[k, a] = col[k]
            w += jac @ self.finger_minv[i_env, f] @ jac.transpose()
        self.contacts.rs_w[i_env, i_s] = ti.cast(w, ti.f32)

    @ti.kernel
    def _kernel_sync_prev(self):
        for i_env, i_s in ti.ndrange(self.num_envs, self.num_spheres):
            self.contacts.rs_pos_prev[i_env, i_s] = self.contacts.rs_pos[i_env, i_s]

    # ------------------------------------------------------------------ python API
    def reset(self, q: np.ndarray, qd: np.ndarray | None = None, targets: np.ndarray | None = None) -> None:
        """Set every env's joint state [rad, rad/s] (num_envs, 23) and targets (default q). An env given
        its current state back is left exactly as it was (the recomputed kinematics are the same)."""
        q_old, qd_old = self.dyn.state()
        self.dyn.set_state(q, qd)
        q_new, qd_new = self.dyn.state()
        moved = np.any(q_new != q_old, axis=1) | np.any(qd_new != qd_old, axis=1)
        if moved.any():  # a restarted env forgets which stops its last contacts pressed
            push = self.push_dir.to_numpy()
            push[moved] = 0
            self.push_dir.from_numpy(push)
        self.dyn.set_targets(q if targets is None else targets)
        self.kin._kernel_forward()
        self.dyn._kernel_crba()
        self._kernel_sphere_positions()
        self._kernel_sync_prev()

    def set_targets(self, target: np.ndarray) -> None:
        """Joint position targets [rad], (num_envs, 23), clipped to the limits."""
        self.dyn.set_targets(target)

    def step(self) -> None:
        """Advance every env by one control period (ctrl_dt). The stages, in order:

        the drives' gravity feed-forward at the current pose; the step's records cleared
        per substep k:
          world      predict: particles and a free mug under gravity (symplectic Euler)
          robot      the articulation's implicit step; the spheres where the drives take them
          contacts   broad phase: the spheres within reach of the particles, the mug, the statics
          robot      the implicit system factored; W of the listed spheres
          world      the liquid's neighbour lists
          iterations x
            world      the liquid's own constraint (PBF density or proxy contacts), Jacobi
            contacts   per particle (that correction, statics, spheres, mug); spheres vs mug and
                       statics; the mug's impulses applied; mug vs statics
            robot      where the impulses so far move every listed sphere; a joint they push past
                       a stop is locked, the system factored again before the next iteration
          robot      the substep's impulses move the articulation (the joints feel the contacts)
          world      velocities from positions (and XSPH)
          contacts   the spheres' start of the next substep
        world: the mug's mean static force, the health check, the clock.
        In the per-env layout (CouplerConfig.loops; the CPU's default) each substep's stages run in the
        same order within one loop over the envs (`_substep_per_env`), the system factored at the first
        pass of the iterations (`_func_system_env`).
        """
        world, contacts, h = self.world, self.contacts, self.h
        self._begin_step()
        world.begin_step()
        contacts.begin_step()
        for k in range(world.cfg.substeps):
            refresh = k % contacts.cfg.mass_matrix_substeps == 0
            if contacts.per_env:
                self._substep_per_env(k, refresh)
                continue
            world.predict(k)
            self._articulation_step(refresh)
            contacts.broad_phase()
            self._kernel_inverse_masses(h, 0 if refresh else 1)
            world.build_neighbours()
            self._iterations(h, 1)
            self._kernel_apply_impulses(h, 1.0 / (h * h))
            world.velocities()
            contacts.end_substep()
        world.end_step()

    def _substep_per_env(self, k: int, refresh: bool) -> None:
        """Substep k in the per-env layout (CouplerConfig.loops): `step`'s stages in the same order, each
        env's in turn within one loop over the envs; with PBF (or more proxies than an all-pairs list
        takes), the liquid's own stages (neighbour grid, its constraint, viscosity) stay loops over envs x
        particles between three such loops."""
        world, h = self.world, self.h
        if refresh:
            self.dyn.evaluate_mass_matrix()  # (independent of the world's prediction, which comes first)
        alpha, reuse = (k + 1) / world.cfg.substeps, 0 if refresh else 1
        if not world.fluid_mode and world.grid.brute_force:  # (proxies: their all-pairs lists per env)
            self._kernel_substep(alpha, h, 1.0 / (h * h), reuse)
            return
        self._kernel_substep_begin(alpha, h, reuse)  # (with the neighbour lists)
        self._iterations(h, reuse)
        self._kernel_substep_end(h, 1.0 / (h * h))  # (with the viscosity)

    def _iterations(self, h: float, reuse: int) -> None:
        """The iterations with the liquid's own stages between them, then the pass that factors the
        system again where the last iteration met a stop."""
        world = self.world
        dx = world.liquid_dx()
        for i in range(world.iterations):  # (the liquid's own stage in the same launch)
            self._kernel_iteration(dx, h, reuse, False, world.scorr_scale(i))
        self._kernel_iteration(dx, h, reuse, True, 0.0)

    @ti.func
    def _func_substep_begin_env(self, i_env, alpha, h, reuse):
        """Env i_env's stages before the liquid's lists: prediction, the articulation's step, broad
        phase; the system (W) is due at the first pass of the iterations (`_func_system_env`)."""
        self.world.func_predict_env(i_env, alpha)
        self._func_articulation_step_env(i_env, h, 1, 1, reuse)
        self.contacts.func_broad_phase_env(i_env)
        self.a_extra[i_env] = 0
        self.a_relock[i_env] = 1
        self.pushed[i_env] = 0

    @ti.func
    def _func_substep_end_env(self, i_env, h, inv_h2):
        """Env i_env's stages after the iterations: the impulses move the articulation, velocities (XSPH
        apart), the spheres' next start."""
        self._func_apply_impulses_env(i_env, h, inv_h2)
        self.world.func_velocities_env(i_env)
        self.contacts.func_end_substep_env(i_env)

    @ti.kernel
    def _kernel_substep(self, alpha: float, h: ti.f64, inv_h2: ti.f64, reuse: ti.i32):
        """A whole substep with proxies, one loop over the envs: prediction, the articulation's step,
        broad phase, W, the proxies' lists, the iterations, the impulses applied, velocities."""
        ti.loop_config(block_dim=self.env_block)
        for i_env in range(self.num_envs):
            self._func_substep_begin_env(i_env, alpha, h, reuse)
            self.world.func_neighbours_env(i_env)
            for it in range(self.world.iterations + 1):  # (the last pass only factors again where due)
                self._func_system_env(i_env, h, reuse)
                if it < self.world.iterations:
                    self.world.func_liquid_env(i_env)
                    self.contacts.func_iterate_env(i_env, self.world.proxy.dx)
                    self._func_pending_env(i_env)
            self._func_substep_end_env(i_env, h, inv_h2)

    @ti.kernel
    def _kernel_substep_begin(self, alpha: float, h: ti.f64, reuse: ti.i32):
        """With PBF, the substep's stages before the iterations, one loop over the envs, then the liquid's
        neighbour lists."""
        ti.loop_config(block_dim=self.env_block)
        for i_env in range(self.num_envs):
            self._func_substep_begin_env(i_env, alpha, h, reuse)
        self.world.grid.func_build(pool.LOOPS, 0, self.world.x, self.world.num_active)

    @ti.kernel
    def _kernel_substep_end(self, h: ti.f64, inv_h2: ti.f64):
        """With PBF, the substep's stages after the iterations, one loop over the envs, then the liquid's
        viscosity."""
        ti.loop_config(block_dim=self.env_block)
        for i_env in range(self.num_envs):
            self._func_substep_end_env(i_env, h, inv_h2)
        self.world.func_viscosity(pool.LOOPS, 0)

    def _begin_step(self) -> None:
        """The step's records cleared; the drives' gravity feed-forward at the current pose (on the
        device: no host round-trip per step)."""
        self.limit_clamps.fill(0)
        self.impulse_velocity_clamps.fill(0)
        self.stop_locks.fill(0)
        self.dyn.velocity_clamped.fill(0)
        self.dyn.stop_clamped.fill(0)
        self.dyn.effort_saturated.fill(0)
        self.dyn.factorisations.fill(0)
        self.tau_contact.fill(0)
        self.tau_drive.fill(0)
        if self.gravity_compensation:
            self.dyn.compute_gravity()  # (its forward pass makes the kinematics current)
            self.dyn.tau_ff.copy_from(self.dyn.tau)
        else:
            self.dyn.tau_ff.fill(0)
            self.kin._kernel_forward()
        self._kernel_push_speed()

    @ti.kernel
    def _kernel_push_speed(self):
        """The world's push_speed per env: the fastest any point of a sphere could move with every joint
        at its velocity limit, in the current pose, max_s sum_j vmax_j (|a_j x (c_s - o_j)| + r_s) (the
        triangle inequality over the joints' contributions): the most the robot can push the mug at."""
        for i_env in range(self.num_envs):
            best = ti.cast(0.0, ti.f64)
            for i_s in range(self.num_spheres):
                c = self.contacts.rs_pos[i_env, i_s]
                r = self.contacts.rs_radius[i_env, i_s]
                v = ti.cast(0.0, ti.f64)
                for j in range(self.dyn.dof):
                    if self.kin.ancestor[self.kin.sphere_link[i_s], j] == 1:  # joint j moves sphere i_s
                        v += self.dyn.vel_limit[j] * (self._func_jacobian_column(i_env, j, c).norm() + r)
                best = ti.max(best, v)
            self.world.push_speed[i_env] = best

    def _articulation_step(self, mass_matrix: bool) -> None:
        """The articulation's implicit step from the current kinematics (the previous substep's, or the
        step's first forward pass), M(q) evaluated anew or kept, then the spheres' centres from the new pose."""
        if mass_matrix:
            self.dyn.evaluate_mass_matrix()
        self._kernel_articulation_step(self.h, 1, 1, 0 if mass_matrix else 1)

    @ti.kernel
    def _kernel_articulation_step(self, h: ti.f64, drive: ti.i32, enforce_limits: ti.i32, reuse: ti.i32):
        """`dyn.step(h, forward=False)`, then the kinematics and the spheres' centres at the new pose: one
        launch, one loop over the envs (each env's stages in turn)."""
        for i_env in range(self.num_envs):
            self._func_articulation_step_env(i_env, h, drive, enforce_limits, reuse)

    @ti.func
    def _func_articulation_step_env(self, i_env, h, drive, enforce_limits, reuse):
        """Env i_env's implicit step, then its kinematics and spheres' centres at the new pose."""
        self.dyn.func_step_env(i_env, h, drive, enforce_limits, reuse)
        self.kin.forward_env(i_env)
        self._func_sphere_positions_env(i_env)

    def snapshot(self) -> dict[str, dict]:
        """The whole scene's state (world, contacts, articulation, coupler), copied out."""
        return {"world": self.world.snapshot(), "contacts": state.snapshot(self.contacts),
                "articulation": state.snapshot(self.dyn), "coupler": state.snapshot(self)}

    def restore(self, snap: dict[str, dict]) -> None:
        """Write back a `snapshot()` of this scene: it continues exactly as it did from there."""
        self.world.restore(snap["world"])
        state.restore(self.contacts, snap["contacts"])
        state.restore(self.dyn, snap["articulation"])
        state.restore(self, snap["coupler"])
        self.kin._kernel_forward()
        self.dyn._kernel_crba()

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.dyn.state()

    def contact_torque(self) -> np.ndarray:
        """Mean joint torque of the contacts over the last control step, sum_s J_s^T f_s [N m],
        (num_envs, 23): what the world's contact impulses did to the articulation."""
        return self.tau_contact.to_numpy() / self.world.cfg.substeps

    def drive_torque(self) -> np.ndarray:
        """Mean torque of the joint drives (PD, effort-limited) over the last control step [N m], (num_envs, 23)."""
        return self.tau_drive.to_numpy() / self.world.cfg.substeps

    def limit_clamp_count(self) -> np.ndarray:
        """Per env: joints a contact impulse would have pushed past a stop (held there instead) over the
        last control step, (num_envs,) int."""
        return self.limit_clamps.to_numpy()

    def stop_lock_count(self) -> np.ndarray:
        """Per env: times a substep's iterations found joints pushed onto a stop and locked them (A
        factored again) over the last control step, (num_envs,) int: a cost, not a clamp."""
        return self.stop_locks.to_numpy()

    def factorisation_count(self) -> np.ndarray:
        """Per env: 23 x 23 factors computed over the last control step (the articulation's implicit
        step and the contacts' system with the stops' locks), (num_envs,) int: a cost, not a clamp."""
        return self.dyn.factorisations.to_numpy()

    def clamp_counts(self) -> dict[str, np.ndarray]:
        """Every counted clamp of the last control step, per env, (num_envs,) int each: the coupler's
        (joints pushed onto a stop, joints the contacts' move left past a velocity limit), the drives'
        (joint-substeps at a velocity limit, carried past a stop and held there, at the effort limit),
        the contacts' (depenetration caps, particles meeting more spheres than their slots or pushed
        out of one at the depenetration cap,
        friction-cone clamps) and the world's (World.clamp_counts)."""
        return {"joint_limit_clamps": self.limit_clamp_count(),
                "joint_velocity_clamps": self.dyn.velocity_clamp_count(),
                "drive_stop_clamps": self.dyn.stop_clamp_count(),
                "effort_saturations": self.dyn.effort_saturation_count(),
                "impulse_velocity_clamps": self.impulse_velocity_clamps.to_numpy(),
                "depenetration_caps": self.contacts.depenetration_cap_count(),
                "particle_sphere_overflow": self.contacts.particle_sphere_overflow_count(),
                "particle_sphere_depenetration_caps": self.contacts.particle_sphere_depenetration_cap_count(),
                "friction_cone_clamps": self.contacts.friction_cap_count(), **self.world.clamp_counts()}

    def touch(self) -> dict[str, np.ndarray]:
        """Mean contact with the mug over the last step: fingertip normal force [N] (num_envs, 4), its
        flag, and per sphere-carrying link whether any of its spheres touched the mug."""
        scale = 1.0 / (self.h * self.h * self.world.cfg.substeps)
        normal = self.contacts.mug_normal_impulses() * scale
        tip = normal[:, self.tip_spheres]
        links = np.unique(self.model.sphere_link)
        per_link = np.stack([(normal[:, self.model.sphere_link == link] > 0).any(axis=1) for link in links], axis=1)
        return {"fingertip_force": tip, "fingertip_contact": tip > 0, "link_contact": per_link,
                "link_names": [self.model.link_names[i] for i in links]}
