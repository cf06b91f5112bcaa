"""Collision spheres placed by an outside body (the robot's links, a test's jaws), in contact two-way
with the world's mug and particles and pushed out of its static shapes (floor, the bowl's stand, the
bowl). `SphereContacts` owns the spheres' state and every contact they make, as stages that the
body's coupler calls in its step (robot/coupling.py lists them); it knows the world, not the body.
Design: docs/physics.md.

The body writes the spheres' centres (rs_pos) and their effective inverse masses (rs_w, for the
spheres `broad_phase` listed) and reads back the impulses each substep gave them (rs_imp_sub) and
where those will move them (rs_pending). Per substep, each sphere near the mug is one contact of the
solve: its normal impulse is shared between the mug's and the sphere's inverse masses (the mug's
scaled by the give it showed, see rs_give), its friction anchored on the mug and Coulomb-clamped over
the substep; a sphere in a static shape takes the whole correction; each particle is pushed out of
the spheres with its reaction kept per sphere. All sums run in a fixed order (deterministic on the CPU).
"""

import numpy as np
import taichi as ti

from dexpour_ti.fluid.proxy_spheres import bounded_depth
from dexpour_ti.physics import sdf
from dexpour_ti.physics.config import CouplerConfig, per_env_loops
from dexpour_ti.physics.world import World

PARTICLE_SPHERE_SLOTS = 4
"""Robot spheres a particle records a reaction for per iteration: a particle in the gap between
overlapping finger spheres touches two or three."""


@ti.data_oriented
class SphereContacts:
    """`num_spheres` spheres per env in `world`, placed by an outside body (see the module doc)."""

    STATE = ("rs_pos", "rs_pos_prev", "rs_imp", "rs_imp_sub", "rs_mug_normal_imp", "rs_anchor", "rs_anchored",
             "rs_anchor_next", "rs_give", "friction_capped", "depen_capped", "p_rs_overflow", "p_rs_depen_capped")
    """Carried from one control step to the next (physics/state.py)."""
    PARAMS = ("rs_radius", "rs_w", "rs_mu")
    """Set by the body or per env: radii, effective inverse masses, friction."""

    def __init__(self, world: World, num_spheres: int, cfg: CouplerConfig | None = None) -> None:
        if num_spheres < 1:
            raise ValueError(f"sphere contacts need at least one sphere, got {num_spheres}")
        self.world = world
        self.cfg = CouplerConfig() if cfg is None else cfg
        self.per_env = per_env_loops(self.cfg.loops)  # the iteration's layout (CouplerConfig.loops)
        B, N = world.num_envs, world.capacity
        S = self.num_spheres = num_spheres
        self.num_envs = B
        self.rs_pos = ti.Vector.field(3, float, shape=(B, S))
        self.rs_pos_prev = ti.Vector.field(3, float, shape=(B, S))
        self.rs_radius = ti.field(float, shape=(B, S))
        self.rs_w = ti.Matrix.field(3, 3, float, shape=(B, S))  # effective inverse mass tensor [1/kg]
        self.rs_imp = ti.Vector.field(3, float, shape=(B, S))  # impulse on the sphere, this step
        self.rs_imp_sub = ti.Vector.field(3, float, shape=(B, S))  # the same, this substep
        self.rs_mug_normal_imp = ti.field(float, shape=(B, S))
        self.rs_mug_lin = ti.Vector.field(3, float, shape=(B, S))
        self.rs_mug_ang = ti.Vector.field(3, float, shape=(B, S))
        self.rs_static_share = ti.Vector.field(3, float, shape=(B, S))  # passed through to the supports
        # static-friction anchor of each sphere on the mug: the mug material point (mug frame) the sphere
        # stuck to; valid while the contact persists and sticks, moved with the slider when it slides
        self.rs_anchor = ti.Vector.field(3, float, shape=(B, S))
        self.rs_anchored = ti.field(ti.i32, shape=(B, S))
        self.rs_anchor_next = ti.Vector.field(3, float, shape=(B, S))  # where it moves at the substep's end
        self.rs_normal_sub = ti.field(float, shape=(B, S))  # normal impulse from the mug, this substep
        self.rs_tang_sub = ti.Vector.field(3, float, shape=(B, S))  # tangential impulse from the mug, this substep
        # the mug's measured give at each contact: how far its material point under the sphere moved
        # away along the normal between two iterations, over how far the last impulse alone would have
        # moved it (w_m dlam); in [0, 1], 1 for a new contact. For a push into the mug's support it scales
        # w_m in the next iteration, so a mug the support holds is found stiff and the sphere gives way
        self.rs_give = ti.field(float, shape=(B, S))
        self.rs_give_pred = ti.field(float, shape=(B, S))  # w_m dlam of the last iteration [m], 0: none
        self.rs_give_local = ti.Vector.field(3, float, shape=(B, S))  # that point, mug frame
        self.rs_give_world = ti.Vector.field(3, float, shape=(B, S))  # and where it was then, world
        self.friction_capped = ti.field(ti.i32, shape=B)  # sphere-mug friction clamps to the cone, this step
        self.depen_capped = ti.field(ti.i32, shape=B)  # contact-iterations resolved at the speed cap, this step
        self.rs_mu = ti.Vector.field(2, float, shape=B)  # sphere-mug Coulomb coefficients (static, dynamic)
        # where this substep's mug impulses will move the sphere (W P): the body realises it in the next
        # substep; the iterations see it now, so the sphere's share is not corrected twice
        self.rs_pending = ti.Vector.field(3, float, shape=(B, S))
        # broad phases, once per substep: the spheres that can reach the particles, and the mug
        self.rs_near = ti.field(ti.i32, shape=(B, S))
        self.rs_near_count = ti.field(ti.i32, shape=B)
        self.rs_mug_near = ti.field(ti.i32, shape=(B, S))
        self.rs_mug_near_count = ti.field(ti.i32, shape=B)
        self.rs_body = ti.field(ti.i32, shape=S)  # the rigid body (link) each sphere belongs to, < S
        self.body_in_mug = ti.field(ti.i32, shape=(B, S))  # per body: its listed spheres in the mug, this iteration
        self.rs_body.from_numpy(np.arange(S, dtype=np.int32))  # (free spheres: each its own; the robot sets links)
        self.rs_static_near = ti.field(ti.i32, shape=(B, S))  # and those within reach of the static shapes
        self.rs_static_near_count = ti.field(ti.i32, shape=B)
        self.rs_listed = ti.field(ti.i32, shape=(B, S))  # in any list: the spheres whose W the solve reads
        self.rs_listed_count = ti.field(ti.i32, shape=B)
        K = PARTICLE_SPHERE_SLOTS
        self.p_rs_index = ti.field(ti.i32, shape=(B, N, K))  # the spheres that pushed particle i, or -1
        self.p_rs_imp = ti.Vector.field(3, float, shape=(B, N, K))  # and its impulse on each
        self.p_rs_overflow = ti.field(ti.i32, shape=B)  # particle-iterations that met more spheres than slots
        self.p_rs_depen_capped = ti.field(ti.i32, shape=B)  # particle-sphere push-outs at the speed cap, this step
        self.rs_give.fill(1.0)
        self.set_friction(None, world.cfg.static_friction, world.cfg.dynamic_friction)

    # ------------------------------------------------------------------ stages (called by the coupler's step)
    def begin_step(self) -> None:
        """Clear the step's records; an env whose mug was placed (World.set_mug_pose) drops its contacts."""
        self._kernel_begin_step()

    def broad_phase(self) -> None:
        """After the body placed the spheres for this substep: clear the substep's records and list the
        spheres within reach of the particles, the mug and the static shapes (rs_listed: those whose W
        the solve reads)."""
        self._kernel_begin_substep()

    def iterate(self, dx) -> None:
        """One iteration of the contacts, after the liquid's own constraint gave its correction dx (one
        launch: `func_iterate`)."""
        self._kernel_iterate(dx)

    def end_substep(self) -> None:
        """The spheres' start of the next substep; a sliding contact's anchor moves with the slider."""
        self._kernel_end_substep()

    # ------------------------------------------------------------------ kernels
    @ti.func
    def func_iterate(self, dx: ti.template()):
        """One iteration of the contacts, its stages in order, each a parallel loop of its own: per
        particle (dx, statics, spheres, mug), spheres vs the mug and vs the statics, then the impulses
        on the mug summed and applied and the mug vs the statics. A caller's kernel may add its own
        stages after these (one launch instead of one per stage)."""
        self._func_particle_pass(dx)
        if ti.static(self.world.has_mug):
            self._func_mug_contacts()
        self._func_static_contacts()
        self._func_mug_pass()

    @ti.func
    def func_iterate_env(self, i_env, dx: ti.template()):
        """`func_iterate`'s stages for env i_env alone, in the same order (each stage reads and writes
        only its env's state): the per-env layout's body, one task per block of envs."""
        for i_p in range(self.world.capacity):
            self._func_particle(i_env, i_p, dx)
        if ti.static(self.world.has_mug):
            self._func_count_mug_touches(i_env)
            for k in range(self.rs_mug_near_count[i_env]):
                self._func_mug_contact(i_env, self.rs_mug_near[i_env, k])
        for k in range(self.rs_static_near_count[i_env]):
            self._func_static_contact(i_env, self.rs_static_near[i_env, k])
        self._func_mug_pass_env(i_env)

    @ti.kernel
    def _kernel_iterate(self, dx: ti.template()):
        if ti.static(self.per_env):
            for i_env in range(self.num_envs):
                self.func_iterate_env(i_env, dx)
        else:
            self.func_iterate(dx)

    @ti.kernel
    def _kernel_begin_step(self):
        """Clear the step's records; an env whose mug was placed (World.set_mug_pose) drops its contacts."""
        for i_env in range(self.num_envs):
            self.friction_capped[i_env] = 0
            self.depen_capped[i_env] = 0
            self.p_rs_overflow[i_env] = 0
            self.p_rs_depen_capped[i_env] = 0
        for i_env, i_s in ti.ndrange(self.num_envs, self.num_spheres):
            self.rs_imp[i_env, i_s] = ti.Vector.zero(float, 3)
            self.rs_mug_normal_imp[i_env, i_s] = 0.0
        for i_env in range(self.num_envs):
            self._func_forget_placed(i_env)

    @ti.func
    def _func_forget_placed(self, i_env):
        if self.world.mug_placed[i_env] == 1:
            self.world.mug_placed[i_env] = 0
            for i_s in range(self.num_spheres):
                self.rs_give[i_env, i_s] = 1.0
                self.rs_anchored[i_env, i_s] = 0  # the mug was moved: no contact persists,
                self.rs_mug_normal_imp[i_env, i_s] = 0.0  # nor its record (the touch observation),
                self.rs_imp_sub[i_env, i_s] = ti.Vector.zero(float, 3)  # nor the impulse the body feels next
                self.rs_pending[i_env, i_s] = ti.Vector.zero(float, 3)

    @ti.kernel
    def _kernel_forget_placed(self):
        for i_env in range(self.num_envs):
            self._func_forget_placed(i_env)

    @ti.kernel
    def _kernel_begin_substep(self):
        """After the body has read last substep's impulses and placed its spheres: clear the substep's
        records and list, per env, the spheres that can reach the particles' bounding box or the mug's
        bounding sphere within this substep (the iterations test only those)."""
        for i_env, i_s in ti.ndrange(self.num_envs, self.num_spheres):
            self._func_clear_substep(i_env, i_s)
        for i_env in range(self.num_envs):
            self._func_lists(i_env)

    @ti.func
    def func_broad_phase_env(self, i_env):
        """`broad_phase` for env i_env alone (the per-env layout, CouplerConfig.loops)."""
        for i_s in range(self.num_spheres):
            self._func_clear_substep(i_env, i_s)
        self._func_lists(i_env)

    @ti.func
    def _func_clear_substep(self, i_env, i_s):
        self.rs_imp_sub[i_env, i_s] = ti.Vector.zero(float, 3)
        self.rs_normal_sub[i_env, i_s] = 0.0
        self.rs_tang_sub[i_env, i_s] = ti.Vector.zero(float, 3)
        self.rs_pending[i_env, i_s] = ti.Vector.zero(float, 3)
        self.rs_give_pred[i_env, i_s] = 0.0
        self.rs_mug_lin[i_env, i_s] = ti.Vector.zero(float, 3)
        self.rs_mug_ang[i_env, i_s] = ti.Vector.zero(float, 3)
        self.rs_static_share[i_env, i_s] = ti.Vector.zero(float, 3)

    @ti.func
    def _func_lists(self, i_env):
        """Env i_env's spheres within reach of its particles' bounding box, its mug, its statics."""
        world = self.world
        r = world.radius
        margin = world.broad_margin
        lo = ti.Vector([1e9, 1e9, 1e9])
        hi = ti.Vector([-1e9, -1e9, -1e9])
        for i_p in range(world.num_active[i_env]):
            lo = ti.min(lo, world.x[i_env, i_p])
            hi = ti.max(hi, world.x[i_env, i_p])
        lo -= r + margin
        hi += r + margin
        n = 0
        n_mug = 0
        n_static = 0
        n_any = 0
        for i_s in range(self.num_spheres):
            rs = self.rs_radius[i_env, i_s]
            p = self.rs_pos[i_env, i_s]
            listed = False
            if rs > 0 and self._func_static_distance(i_env, p) < rs + margin:
                self.rs_static_near[i_env, n_static] = i_s
                n_static += 1
                listed = True
            if rs > 0 and (p > lo - rs).all() and (p < hi + rs).all():
                self.rs_near[i_env, n] = i_s
                n += 1
                listed = True
            if ti.static(world.has_mug):
                if rs > 0 and (p - world.mug_com[i_env]).norm() < world.mug_bound + rs + margin:
                    self.rs_mug_near[i_env, n_mug] = i_s
                    n_mug += 1
                    listed = True
                else:
                    self.rs_anchored[i_env, i_s] = 0  # out of reach: no contact persists
            if listed:
                self.rs_listed[i_env, n_any] = i_s
                n_any += 1
        self.rs_near_count[i_env] = n
        self.rs_mug_near_count[i_env] = n_mug
        self.rs_static_near_count[i_env] = n_static
        self.rs_listed_count[i_env] = n_any

    @ti.func
    def _func_mug_contacts(self):
        """Spheres vs the mug, every env's listed spheres in parallel (`_func_mug_contact`), after each
        env's count of the spheres in the mug (`_func_count_mug_touches`)."""
        for i_env in range(self.num_envs):
            self._func_count_mug_touches(i_env)
        for i_env, k_near in ti.ndrange(self.num_envs, self.num_spheres):
            if k_near < self.rs_mug_near_count[i_env]:
                self._func_mug_contact(i_env, self.rs_mug_near[i_env, k_near])

    @ti.func
    def _func_count_mug_touches(self, i_env):
        """Per body, how many of env i_env's listed spheres overlap the mug where the impulses so far put
        them (body_in_mug): this iteration's contacts, among which each body's split the mug's mobility
        (`_func_mug_contact`)."""
        r_in, r_out, height, bottom = self.world.mug_dims
        rot = self.world.mug_rot(i_env)
        for k in range(self.rs_mug_near_count[i_env]):
            self.body_in_mug[i_env, self.rs_body[self.rs_mug_near[i_env, k]]] = 0
        for k in range(self.rs_mug_near_count[i_env]):
            i_s = self.rs_mug_near[i_env, k]
            rs = self.rs_radius[i_env, i_s]
            ps = self.rs_pos[i_env, i_s] + self.rs_pending[i_env, i_s]
            d, _n = sdf.cup_sdf(self.world.to_mug(i_env, ps, rot), r_in, r_out, height, bottom)
            if rs > 0 and d < rs:
                self.body_in_mug[i_env, self.rs_body[i_s]] += 1

    @ti.func
    def _func_mug_contact(self, i_env, i_s):
        """Sphere i_s vs the mug (two-way through the spheres' effective inverse mass).

        Friction is anchored: while a contact sticks, the tangential displacement is measured from the
        mug material point the sphere first touched, not only over this substep, so a residual slip the
        split (mug / finger) correction leaves behind is taken up later instead of accumulating as creep.
        Coulomb holds for the substep as a whole: the tangential impulse accumulated over the iterations
        is clamped to mu x the accumulated normal impulse (as Box2D / PhysX accumulate impulses; Müller
        et al. 2020, Sec. 3.5): stick while |P_t| <= mu_s P_n, else |P_t| = mu_k P_n and the anchor
        moves with the slider. Each clamp is counted in `friction_capped[env]`.
        The contacts of one iteration are solved together (Jacobi) and the mug moves by the sum of
        their impulses, so each sees the mug's mobility times the number of its body's spheres in
        the mug (mass splitting, Tonge et al. 2012, per rigid body: `rs_body`): n spheres of one heavy
        link striking the mug push it by the overlap once, not n times (at n times the link's speed).
        """
        r_in, r_out, height, bottom = self.world.mug_dims
        mu_s, mu_k = self.rs_mu[i_env][0], self.rs_mu[i_env][1]
        share = ti.Vector.zero(float, 3)
        lin = ti.Vector.zero(float, 3)
        ang = ti.Vector.zero(float, 3)
        rs = self.rs_radius[i_env, i_s]
        touching = False
        if ti.static(self.world.has_mug) and rs > 0:
            rot = self.world.mug_rot(i_env)
            ps = self.rs_pos[i_env, i_s] + self.rs_pending[i_env, i_s]
            d, n = sdf.cup_sdf(self.world.to_mug(i_env, ps, rot), r_in, r_out, height, bottom)
            # an anchor outlives a contact the last correction just resolved (d a hair above rs)
            touching = d < rs + self.cfg.friction_anchor_margin
            if d < rs:
                nw = rot @ n
                pc = ps - d * nw
                arm = pc - self.world.mug_com[i_env]
                inv_i = self.world.mug_inv_inertia_world(rot)
                w_m = self.world.mug_w(i_env, arm, nw, inv_i)
                # shock propagation: a mug held by the floor (or the stand, the bowl) cannot give way
                # into it. Pushed along -n against a support of normal n_f, within the support's
                # friction cone (tan < mu) it is pinned (w = 0); beyond, it slides as a body on a
                # plane, w (1 - (n . n_f)^2). The sphere takes what the mug cannot
                c_f = nw.dot(self.world.mug_support[i_env])
                if ti.static(self.cfg.shock_propagation) and c_f > 0:
                    s_f = ti.sqrt(ti.max(1.0 - c_f * c_f, 0.0))
                    if s_f <= self.world.cfg.static_friction * c_f:
                        w_m = 0.0
                    else:
                        w_m *= s_f * s_f
                # the give measured since the last iteration (see rs_give)
                if self.rs_give_pred[i_env, i_s] > 0:
                    now = self.world.mug_com[i_env] + rot @ self.rs_give_local[i_env, i_s]
                    moved = -(now - self.rs_give_world[i_env, i_s]).dot(nw)
                    self.rs_give[i_env, i_s] = ti.min(ti.max(moved / self.rs_give_pred[i_env, i_s], 0.0), 1.0)
                w_model = w_m
                split = ti.max(self.body_in_mug[i_env, self.rs_body[i_s]], 1)  # (this sphere among them)
                w_m *= split  # (mass splitting among this body's contacts)
                w_s = nw.dot(self.rs_w[i_env, i_s] @ nw)
                # only for a push into the mug's support: elsewhere (a squeeze by the hand) the mug
                # is balanced by other spheres, not held, and must keep its own mobility; and not
                # for a sphere that cannot move (the robot's base), which leaves it all to the mug
                if w_s > 0 and c_f > 0:
                    w_m *= self.rs_give[i_env, i_s]
                if w_m + w_s > 0:
                    dp = (ps - self.rs_pos_prev[i_env, i_s]) - (pc - self.world.mug_point_prev(i_env, pc, rot))
                    # the overlap the approach made this substep undone, and the pair separates at most
                    # at max_depenetration_speed over the substep (whatever the iterations): a deep
                    # overlap (a finger at its stop) resolves over substeps without launching the mug,
                    # a fast link pushes the mug, never through it
                    dlam = self._func_capped_depth(i_env, rs - d, dp.dot(nw)) / (w_m + w_s)
                    self.rs_give_pred[i_env, i_s] = w_model * dlam
                    self.rs_give_local[i_env, i_s] = rot.transpose() @ (pc - self.world.mug_com[i_env])
                    self.rs_give_world[i_env, i_s] = pc
                    # where the sphere stuck on the mug: the anchor, or (a new contact) where the
                    # contact point was on the mug at the start of this substep
                    pa = pc - (dp - dp.dot(nw) * nw)
                    if self.rs_anchored[i_env, i_s] == 1:
                        pa = self.world.mug_com[i_env] + rot @ self.rs_anchor[i_env, i_s]
                    dpt = (pc - pa) - (pc - pa).dot(nw) * nw
                    t = dpt.norm()
                    self.rs_normal_sub[i_env, i_s] += dlam
                    acc_n = self.rs_normal_sub[i_env, i_s]
                    imp_t = ti.Vector.zero(float, 3)  # tangential impulse on the sphere, this iteration
                    rest = ti.Vector.zero(float, 3)  # the slip the contact keeps (sliding)
                    tdir = dpt / ti.max(t, 1e-12)
                    w_t = self.world.mug_w(i_env, arm, tdir, inv_i) * split \
                        + tdir.dot(self.rs_w[i_env, i_s] @ tdir)
                    if t > 1e-12 and w_t > 0:
                        # the substep's tangential impulse if this iteration cancelled the slip
                        # (through the tangential effective mass), clamped to the Coulomb cone of the
                        # substep's accumulated normal impulse
                        acc_t = self.rs_tang_sub[i_env, i_s]
                        acc_t -= acc_t.dot(nw) * nw
                        total = acc_t - dpt / w_t
                        c = total.norm()
                        if c > mu_s * acc_n:
                            total *= mu_k * acc_n / c
                            self.friction_capped[i_env] += 1
                        imp_t = total - acc_t
                        self.rs_tang_sub[i_env, i_s] = total
                        rest = dpt + w_t * imp_t
                        rest -= rest.dot(nw) * nw
                    # the anchor holds through the substep's iterations (each adds to the substep's
                    # friction as its normal impulse grows); a sliding contact's anchor then moves
                    # with the slider, at the end of the substep
                    if self.rs_anchored[i_env, i_s] == 0:
                        self.rs_anchor[i_env, i_s] = rot.transpose() @ (pa - self.world.mug_com[i_env])
                        self.rs_anchored[i_env, i_s] = 1
                    self.rs_anchor_next[i_env, i_s] = rot.transpose() @ (pa + rest - self.world.mug_com[i_env])
                    imp = dlam * nw + imp_t  # on the sphere
                    lin = -imp
                    if ti.static(self.cfg.shock_propagation) and c_f > 0:
                        # the supports take the part of the reaction that pushes the mug into them
                        # and, up to mu_s times that, its part along them (their friction): the
                        # mobility above passed it through the mug; booked as the supports' impulse
                        n_f = self.world.mug_support[i_env]
                        into = ti.max(-lin.dot(n_f), 0.0)
                        along = lin - lin.dot(n_f) * n_f
                        a = along.norm()
                        held = ti.min(a, self.world.cfg.static_friction * into)
                        share = into * n_f - along * (held / ti.max(a, 1e-12))
                        lin += share
                    ang = arm.cross(lin)
                    self.rs_imp[i_env, i_s] += imp
                    self.rs_imp_sub[i_env, i_s] += imp
                    self.rs_mug_normal_imp[i_env, i_s] += dlam
                    self.rs_pending[i_env, i_s] += self.rs_w[i_env, i_s] @ imp
        if not touching:
            self.rs_anchored[i_env, i_s] = 0
            self.rs_give[i_env, i_s] = 1.0
            self.rs_give_pred[i_env, i_s] = 0.0
        self.rs_mug_lin[i_env, i_s] = lin
        self.rs_mug_ang[i_env, i_s] = ang
        self.rs_static_share[i_env, i_s] = share

    @ti.func
    def _func_capped_depth(self, i_env, depth, separated):
        """The part of an overlap an iteration resolves (`bounded_depth`, `separated` the pair's move apart
        so far this substep); a cap that bites is counted in depen_capped[env]."""
        out, capped = bounded_depth(depth, separated, self.cfg.max_depenetration_speed * self.world.h)
        self.depen_capped[i_env] += capped
        return out

    @ti.func
    def _func_static_distance(self, i_env, p):
        """Distance [m] of point p to the nearest static shape (floor, the bowl's stand, the bowl)."""
        d = 1e9
        for which in ti.static(range(3)):
            dw, _ = self.world.static_sdf(i_env, p, which)
            d = ti.min(d, dw)
        return d

    @ti.func
    def _func_static_contacts(self):
        """Spheres vs the static shapes (floor, stand, bowl): a sphere that overlaps one is pushed out by
        an impulse along the shape's normal through its own effective inverse mass (the shape does not
        move), dlam = min(depth, allowed) / (n^T W n); the body feels it as every other contact impulse.
        Frictionless. Only the spheres the broad phase listed as within reach of a static shape."""
        for i_env, k_near in ti.ndrange(self.num_envs, self.num_spheres):
            if k_near < self.rs_static_near_count[i_env]:
                self._func_static_contact(i_env, self.rs_static_near[i_env, k_near])

    @ti.func
    def _func_static_contact(self, i_env, i_s):
        """Sphere i_s pushed out of the static shapes it overlaps (see `_func_static_contacts`)."""
        rs = self.rs_radius[i_env, i_s]
        for which in ti.static(range(3)):
            ps = self.rs_pos[i_env, i_s] + self.rs_pending[i_env, i_s]
            d, n = self.world.static_sdf(i_env, ps, which)
            if d < rs:
                w_s = n.dot(self.rs_w[i_env, i_s] @ n)
                if w_s > 0:
                    dp = ps - self.rs_pos_prev[i_env, i_s]
                    imp = self._func_capped_depth(i_env, rs - d, dp.dot(n)) / w_s * n
                    self.rs_imp[i_env, i_s] += imp
                    self.rs_imp_sub[i_env, i_s] += imp
                    self.rs_pending[i_env, i_s] += self.rs_w[i_env, i_s] @ imp

    @ti.func
    def _func_sphere_particle(self, i_env, i_p):
        """Particle i_p pushed out of the robot spheres it overlaps, each where the substep's impulses so
        far put it (its pending move); the reaction on each sphere is kept (summed per env in order
        later), up to PARTICLE_SPHERE_SLOTS spheres per particle and iteration: the particle is pushed
        out of no sphere whose reaction it cannot record (counted, the rest left to the next iteration),
        so momentum is kept. Over a substep the pair separates at most at max_depenetration_speed beyond
        undoing its approach, as a sphere from a static shape: a deep overlap resolves over substeps
        (counted in p_rs_depen_capped) instead of throwing the particle.

        Only the spheres the substep's broad phase listed as reaching the particles are tested.
        """
        r = self.world.radius
        K = ti.static(PARTICLE_SPHERE_SLOTS)
        for k in ti.static(range(K)):
            self.p_rs_index[i_env, i_p, k] = -1
            self.p_rs_imp[i_env, i_p, k] = ti.Vector.zero(float, 3)
        used = 0
        xi = self.world.x[i_env, i_p]
        w_p = 1.0 / self.world.particle_mass[i_env]
        for k in range(self.rs_near_count[i_env]):
            i_s = self.rs_near[i_env, k]
            rs = self.rs_radius[i_env, i_s]
            if rs > 0:
                dvec = xi - (self.rs_pos[i_env, i_s] + self.rs_pending[i_env, i_s])
                dist = dvec.norm()
                if 1e-9 < dist < r + rs:
                    if used < K:
                        n = dvec / dist
                        w_s = n.dot(self.rs_w[i_env, i_s] @ n)
                        # the pair's relative move along n over the substep so far (out: > 0)
                        moved = ((xi - self.world.x_prev[i_env, i_p])
                                 - (self.rs_pos[i_env, i_s] + self.rs_pending[i_env, i_s]
                                    - self.rs_pos_prev[i_env, i_s])).dot(n)
                        depth, capped = bounded_depth(r + rs - dist, moved,
                                                      self.cfg.max_depenetration_speed * self.world.h)
                        self.p_rs_depen_capped[i_env] += capped
                        dlam = depth / (w_p + w_s)
                        xi += w_p * dlam * n
                        self.p_rs_index[i_env, i_p, used] = i_s
                        self.p_rs_imp[i_env, i_p, used] = -dlam * n
                        used += 1
                    else:
                        self.p_rs_overflow[i_env] += 1
        self.world.x[i_env, i_p] = xi

    @ti.func
    def _func_particle_pass(self, dx: ti.template()):
        """Per particle, Gauss-Seidel in this order: the liquid's Jacobi correction dx, the static shapes,
        the spheres, the mug (two-way). Each stage reads only this particle and bodies that none of
        them moves, so one launch does what four did."""
        ti.loop_config(block_dim=self.world.particle_block)
        for i_env, i_p in ti.ndrange(self.num_envs, self.world.capacity):
            self._func_particle(i_env, i_p, dx)

    @ti.func
    def _func_particle(self, i_env, i_p, dx: ti.template()):
        """Particle i_p's stages of the particle pass (an inactive one's records cleared)."""
        world = self.world
        if i_p < world.num_active[i_env]:
            world.x[i_env, i_p] += dx[i_env, i_p]
            world.func_particle_statics(i_env, i_p)
            self._func_sphere_particle(i_env, i_p)
            if ti.static(world.has_mug):
                world.func_particle_mug(i_env, i_p)
        else:
            for k in ti.static(range(PARTICLE_SPHERE_SLOTS)):
                self.p_rs_index[i_env, i_p, k] = -1
                self.p_rs_imp[i_env, i_p, k] = ti.Vector.zero(float, 3)
            if ti.static(world.has_mug):
                world.p_imp_lin[i_env, i_p] = ti.Vector.zero(float, 3)
                world.p_imp_ang[i_env, i_p] = ti.Vector.zero(float, 3)

    @ti.func
    def _func_mug_pass(self):
        """The mug's pass of every env (`_func_mug_pass_env`), parallel over the envs."""
        for i_env in range(self.num_envs):
            self._func_mug_pass_env(i_env)

    @ti.func
    def _func_mug_pass_env(self, i_env):
        """Serial in a fixed order: the particles' impulses on the spheres summed; then (with a mug) the
        particles' and the spheres' impulses on the mug summed and applied (the supports' share booked
        as theirs), and the mug vs the static shapes."""
        world = self.world
        for i_p in range(world.num_active[i_env]):
            for k in ti.static(range(PARTICLE_SPHERE_SLOTS)):
                i_s = self.p_rs_index[i_env, i_p, k]
                if i_s >= 0:
                    self.rs_imp[i_env, i_s] += self.p_rs_imp[i_env, i_p, k]
                    self.rs_imp_sub[i_env, i_s] += self.p_rs_imp[i_env, i_p, k]
        if ti.static(world.has_mug):
            if world.mug_kinematic[i_env] == 0:
                lin, ang = world.func_particle_impulses_on_mug(i_env)
                for k in range(self.rs_mug_near_count[i_env]):
                    i_s = self.rs_mug_near[i_env, k]
                    lin += self.rs_mug_lin[i_env, i_s]
                    ang += self.rs_mug_ang[i_env, i_s]
                    world.mug_static_imp[i_env] += self.rs_static_share[i_env, i_s]
                world.func_apply_mug_impulse(i_env, lin, ang)
            world.func_mug_statics(i_env)

    @ti.kernel
    def _kernel_end_substep(self):
        """The spheres' start of the next substep; a sliding contact's anchor moves with the slider."""
        for i_env, i_s in ti.ndrange(self.num_envs, self.num_spheres):
            self._func_end_substep_sphere(i_env, i_s)

    @ti.func
    def func_end_substep_env(self, i_env):
        """`end_substep` for env i_env alone (the per-env layout)."""
        for i_s in range(self.num_spheres):
            self._func_end_substep_sphere(i_env, i_s)

    @ti.func
    def _func_end_substep_sphere(self, i_env, i_s):
        self.rs_pos_prev[i_env, i_s] = self.rs_pos[i_env, i_s]
        if self.rs_anchored[i_env, i_s] == 1:
            self.rs_anchor[i_env, i_s] = self.rs_anchor_next[i_env, i_s]

    # ------------------------------------------------------------------ python API
    def _ids(self, env_ids) -> np.ndarray:
        return self.world._ids(env_ids)

    def set_friction(self, env_ids, static: float | np.ndarray, dynamic: float | np.ndarray) -> None:
        """Coulomb coefficients of the spheres' contacts with the mug, per env (default: the world
        config's static_friction / dynamic_friction); e.g. for friction randomisation."""
        ids = self._ids(env_ids)
        mu_s = np.broadcast_to(np.asarray(static, float), (len(ids),))
        mu_k = np.broadcast_to(np.asarray(dynamic, float), (len(ids),))
        if np.any(mu_k < 0) or np.any(mu_k > mu_s) or not np.all(np.isfinite(mu_s)):
            raise ValueError(f"need 0 <= dynamic <= static friction, got static {mu_s}, dynamic {mu_k}")
        mu = self.rs_mu.to_numpy()
        mu[ids] = np.stack([mu_s, mu_k], axis=1)
        self.rs_mu.from_numpy(mu.astype(np.float32))

    def friction_cap_count(self) -> np.ndarray:
        """Per env: how often, over the last step, a sphere-mug contact's friction met the Coulomb cone
        (contact-iterations; the contact slid there), (num_envs,) int."""
        return self.friction_capped.to_numpy()

    def particle_sphere_overflow_count(self) -> np.ndarray:
        """Per env: particle-iterations, over the last step, that overlapped more robot spheres than
        PARTICLE_SPHERE_SLOTS (the rest resolved in a later iteration), (num_envs,) int."""
        return self.p_rs_overflow.to_numpy()

    def particle_sphere_depenetration_cap_count(self) -> np.ndarray:
        """Per env: particle-sphere push-outs, over the last step, deeper than what max_depenetration_speed
        left of the substep's separation (particle-iterations; the rest left to later substeps)."""
        return self.p_rs_depen_capped.to_numpy()

    def depenetration_cap_count(self) -> np.ndarray:
        """Per env: how often, over the last step, a sphere's overlap (with the mug or a static shape) was
        deeper than what max_depenetration_speed left of the substep's separation (contact-iterations;
        the rest was left to later substeps), (num_envs,) int."""
        return self.depen_capped.to_numpy()

    def sphere_impulses(self) -> np.ndarray:
        """Impulse the world gave each sphere over the last step [N s], (num_envs, spheres, 3)."""
        return self.rs_imp.to_numpy()

    def mug_normal_impulses(self) -> np.ndarray:
        """Normal impulse of the mug on each sphere over the last step [N s], (num_envs, spheres);
        zero for an env whose mug was placed since."""
        self._kernel_forget_placed()
        return self.rs_mug_normal_imp.to_numpy()
