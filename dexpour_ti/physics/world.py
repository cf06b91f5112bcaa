"""The batched world: particles (PBF fluid or proxy spheres), the mug rigid body and static shapes,
advanced by one XPBD-style solver. Design: docs/physics.md.

Every field has the env axis first; one `step()` advances all envs by `ctrl_dt` in `substeps`
substeps. Per substep: predict (gravity, symplectic Euler) -> neighbour lists -> `iterations` x
[liquid constraint (PBF density or sphere contacts, Jacobi) -> particle pass (the liquid's correction,
static shapes, the mug two-way) -> mug pass (impulses on the mug applied, mug vs static shapes)] ->
velocities from positions -> XSPH. Collision spheres placed from outside (the robot) come in through
`dexpour_ti.physics.sphere_contacts.SphereContacts`; the robot's coupler (robot/coupling.py) runs these
stages with the contacts' and the articulation's between them. All sums that feed back into the state
run in a fixed order (deterministic on the CPU). Each stage is written once, a body per (env, item) that
a runner of physics/pool.py lays out: on the CPU `step()` is one launch whose crew of workers runs all of
a control step's stages with a barrier between them; elsewhere (`step_loops`) each stage is a parallel
loop, a few per launch. The numbers are the same, bitwise.
"""

import math

import numpy as np
import taichi as ti

from dexpour_ti.fluid.pbf import PBFSolver
from dexpour_ti.fluid.proxy_spheres import ProxySphereSolver, bounded_depth, positional_friction
from dexpour_ti.physics import math3d, pool, sdf, state
from dexpour_ti.physics.config import Liquid, WorldConfig
from dexpour_ti.physics.grid import NeighbourGrid

vec3 = ti.types.vector(3, float)
vec4 = ti.types.vector(4, float)


@ti.data_oriented
class World:
    """`num_envs` independent worlds in one set of fields. Build with dexpour_ti.physics.scene."""

    STATE = ("x", "x_prev", "v", "num_active", "side_mug", "side_bowl", "mug_com", "mug_com_prev", "mug_quat",
             "mug_quat_prev", "mug_vel", "mug_omega", "mug_kinematic", "mug_placed", "kin_com", "kin_quat",
             "mug_support", "mug_static_force", "blown_up", "time")
    """Carried from one control step to the next (physics/state.py)."""
    PARAMS = ("particle_mass", "floor_normal", "bowl_pos")
    """Per-env parameters a reset may set."""

    def __init__(self, cfg: WorldConfig) -> None:
        self.cfg = cfg
        B = self.num_envs = cfg.num_envs
        N = self.capacity = max(cfg.max_particles, 1)
        self.fluid_mode = cfg.liquid == Liquid.FLUID
        self.h = cfg.dt
        self.iterations = max(cfg.fluid.iterations if self.fluid_mode else cfg.proxy_iterations, 1)
        self.radius = cfg.particle_radius
        # particles
        self.x = ti.Vector.field(3, float, shape=(B, N))
        self.x_prev = ti.Vector.field(3, float, shape=(B, N))
        self.v = ti.Vector.field(3, float, shape=(B, N))
        self.num_active = ti.field(ti.i32, shape=B)
        self.particle_mass = ti.field(float, shape=B)
        self.side_mug = ti.field(ti.i8, shape=(B, N))
        self.side_bowl = ti.field(ti.i8, shape=(B, N))
        self.p_imp_lin = ti.Vector.field(3, float, shape=(B, N))  # impulse of particle i on the mug
        self.p_imp_ang = ti.Vector.field(3, float, shape=(B, N))
        # mug rigid body (pose of its centre of mass; the mug frame sits com_offset below it)
        self.has_mug = cfg.mug is not None
        mug = cfg.mug
        if mug is not None:
            self.mug_mass, inertia, self.mug_com_height = mug.mass_properties()
            self.mug_inv_inertia = tuple(1.0 / i for i in inertia)
            self.mug_dims = (mug.inner_radius, mug.outer_radius, mug.height, mug.bottom_thickness)
        else:
            self.mug_mass, self.mug_inv_inertia, self.mug_com_height = 1.0, (1.0, 1.0, 1.0), 0.0
            self.mug_dims = (0.01, 0.02, 0.02, 0.005)
        r_out_, h_ = self.mug_dims[1], self.mug_dims[2]
        # radius of the sphere about the mug's COM that holds the whole mug: the broad phases' bound
        self.mug_bound = math.hypot(r_out_, max(self.mug_com_height, h_ - self.mug_com_height))
        # how far a body may move within a substep (broad_phase_speed h) plus a contact's reach: what
        # the once-per-substep broad phases add to their bounds
        self.broad_margin = cfg.broad_phase_speed * cfg.dt + 0.005
        self.mug_com = ti.Vector.field(3, float, shape=B)
        self.mug_com_prev = ti.Vector.field(3, float, shape=B)
        self.mug_quat = ti.Vector.field(4, float, shape=B)
        self.mug_quat_prev = ti.Vector.field(4, float, shape=B)
        self.mug_vel = ti.Vector.field(3, float, shape=B)
        self.mug_omega = ti.Vector.field(3, float, shape=B)
        self.mug_kinematic = ti.field(ti.i32, shape=B)
        self.mug_placed = ti.field(ti.i32, shape=B)  # set_mug_pose() moved it since a coupler last looked
        self.kin_com = ti.Vector.field(3, float, shape=(B, 2))  # start and target of a kinematic step
        self.kin_quat = ti.Vector.field(4, float, shape=(B, 2))
        self.mug_static_imp = ti.Vector.field(3, float, shape=B)  # sum of static contact impulses P
        self.mug_static_force = ti.Vector.field(3, float, shape=B)  # mean over the last step [N]
        self.mug_support = ti.Vector.field(3, float, shape=B)  # unit normal along which the statics hold the mug
        self.mug_support_acc = ti.Vector.field(3, float, shape=B)  # their impulse-weighted normals, this substep
        K = cfg.mug_contact_points
        self.num_mug_points = 3 * K
        self.mug_points = ti.Vector.field(3, float, shape=self.num_mug_points)  # in the body (COM) frame
        r_in, r_out, height, _ = self.mug_dims
        ang = 2 * math.pi * np.arange(K) / K
        ring = lambda r, z: np.stack([r * np.cos(ang), r * np.sin(ang), np.full(K, z - self.mug_com_height)], 1)
        self.mug_points.from_numpy(
            np.concatenate([ring(r_out, 0.0), ring(r_out, height), ring(r_in, height)]).astype(np.float32)
        )
        # statics
        self.floor_normal = ti.Vector.field(3, float, shape=B)  # per env: tilted floors for validation
        self.has_bowl = cfg.bowl is not None
        bw = cfg.bowl
        self.bowl_dims = (bw.inner_radius, bw.inner_radius + bw.wall_thickness, bw.height, bw.wall_thickness,
                          bw.bottom_z, bw.stand_radius) if bw is not None else (0.1, 0.11, 0.1, 0.01, 0.3, 0.05)
        self.bowl_pos = ti.Vector.field(3, float, shape=B)  # centre of the stand's foot on the floor
        self.bowl_reach = max(self.bowl_dims[1], self.bowl_dims[5])  # radius of bowl and stand about their axis
        self.has_box = cfg.box is not None
        if cfg.box is not None:
            cx, cy = cfg.box.center_xy
            sx, sy = cfg.box.inner_size
            self.box_lo, self.box_hi = (cx - sx / 2, cy - sy / 2), (cx + sx / 2, cy + sy / 2)
            self.box_height = cfg.box.height
        else:
            self.box_lo, self.box_hi, self.box_height = (0.0, 0.0), (0.0, 0.0), 0.0
        # health, and the clamps that could hide a failure, counted per env over the control step
        self.blown_up = ti.field(ti.i32, shape=B)
        self.speed_capped = ti.field(ti.i32, shape=B)  # particle-substeps whose speed met speed_cap
        self.overflowed = ti.field(ti.i32, shape=B)  # neighbours the full lists dropped, summed over substeps
        self.at_room_wall = ti.field(ti.i32, shape=B)  # particles against the room's walls at the step's end
        self.mug_depen_capped = ti.field(ti.i32, shape=B)  # mug-static point-iterations at the push-out cap
        self.particle_mug_depen_capped = ti.field(ti.i32, shape=B)  # particle-mug push-outs at the cap
        self.particle_static_depen_capped = ti.field(ti.i32, shape=B)  # particle-static push-outs at the cap
        self.mug_friction_capped = ti.field(ti.i32, shape=B)  # mug-static patch-iterations at the Coulomb cone
        # a substep's health check failed (a particle past max_speed, the mug past its bounds): blown_up
        # at the step's end (within the step, particles read blown_up while others would write it)
        self.unhealthy = ti.field(ti.i32, shape=B)
        # the fastest anything in the env can push the mug at [m/s] and turn it at [rad/s] (set by the
        # body that pushes it, each step: the robot's hand at its joints' velocity limits; 0 without)
        self.push_speed = ti.field(float, shape=B)
        self.push_spin = ti.field(float, shape=B)
        # the liquid
        if self.fluid_mode:
            self.pbf = PBFSolver(B, N, cfg.particle_spacing, cfg.fluid, cfg.fluid.max_neighbours)
            cell, max_nb = self.pbf.h, cfg.fluid.max_neighbours
        else:
            self.proxy = ProxySphereSolver(B, N, cfg.proxy_radius, cfg.proxy_friction, cfg.proxy_friction)
            cell, max_nb = 2.0 * cfg.proxy_radius * 1.01, 32
        self.grid = NeighbourGrid(B, N, cell, max_nb)
        self.mu_p_s = cfg.particle_friction if self.fluid_mode else cfg.proxy_friction  # vs the mug
        self.mu_p_k = cfg.particle_friction if self.fluid_mode else cfg.proxy_friction
        # vs the floor, stand, bowl and box: a proxy that landed there stays, as spilled liquid would
        self.mu_ps_s = cfg.particle_friction if self.fluid_mode else cfg.static_friction
        self.mu_ps_k = cfg.particle_friction if self.fluid_mode else cfg.dynamic_friction
        self.time = 0.0
        self.particle_block = pool.block_dim(self.num_envs * self.capacity)  # CPU hand-outs of a particle loop
        self.has_viscosity = self.fluid_mode and (cfg.fluid.xsph_c > 0 or cfg.fluid.wall_viscosity > 0)
        self.force_scale = 1.0 / (self.h * self.h * cfg.substeps)  # mean force over a step from summed impulses
        # the substeps' fractions of the step (a kinematic mug's path) and the iterations' s_corr scales
        self.alphas = ti.field(float, shape=cfg.substeps)
        self.scorr_scales = ti.field(float, shape=self.iterations)
        # on the CPU a step runs in one launch by a crew of workers (physics/pool.py), unless Taichi was
        # started with its control-flow-graph optimisation (not by dexpour_ti.backend), which takes a
        # parallel loop's iterations to share no data and so may forward a worker's own stores to its
        # later loads across the barriers, where another worker may have written since
        crewed = pool.on_cpu() and not ti.lang.impl.current_cfg().cfg_optimization
        self.crew = pool.Crew(self.stages_per_step()) if crewed else None
        self._crew_checked = False
        self._init_state()
        self.alphas.from_numpy((np.arange(1, cfg.substeps + 1) / cfg.substeps).astype(np.float32))
        self.scorr_scales.from_numpy(np.array([self.scorr_scale(i) for i in range(self.iterations)], np.float32))

    # ================================================================== helpers (ti.func)
    @ti.func
    def mug_rot(self, i_env):
        return math3d.quat_to_mat(self.mug_quat[i_env])

    @ti.func
    def mug_inv_inertia_world(self, rot):
        d = ti.Matrix([[self.mug_inv_inertia[0], 0.0, 0.0], [0.0, self.mug_inv_inertia[1], 0.0],
                       [0.0, 0.0, self.mug_inv_inertia[2]]])
        return rot @ d @ rot.transpose()

    @ti.func
    def mug_w(self, i_env, r, n, inv_i):
        """Generalised inverse mass of the mug at arm r along n (Müller et al. 2020, Eq. 2); 0 if kinematic."""
        w = 0.0
        if self.mug_kinematic[i_env] == 0:
            rn = r.cross(n)
            w = 1.0 / self.mug_mass + rn.dot(inv_i @ rn)
        return w

    @ti.func
    def to_mug(self, i_env, p, rot):
        """World point -> mug frame (origin at the outer bottom centre)."""
        return rot.transpose() @ (p - self.mug_com[i_env]) + ti.Vector([0.0, 0.0, self.mug_com_height])

    @ti.func
    def to_mug_frame(self, i_env, p):
        """World point -> the mug's frame at its current pose."""
        return self.to_mug(i_env, p, self.mug_rot(i_env))

    @ti.func
    def mug_point_prev(self, i_env, p, rot):
        """Where the material point of the mug now at world p was at the start of the substep."""
        rot_prev = math3d.quat_to_mat(self.mug_quat_prev[i_env])
        return self.mug_com_prev[i_env] + rot_prev @ (rot.transpose() @ (p - self.mug_com[i_env]))

    @ti.func
    def _apply_mug_impulse(self, i_env, lin, ang, inv_i):
        """Apply a position-level impulse (linear P, angular r x P) to the mug (Müller et al. 2020, Eqs. 6-9)."""
        self.mug_com[i_env] += lin / self.mug_mass
        self.mug_quat[i_env] = math3d.quat_apply_rotation(self.mug_quat[i_env], inv_i @ ang)

    @ti.func
    def mug_distance(self, i_env, p):
        """Signed distance [m] of world point p to env i_env's mug solid and the outward normal (world frame)."""
        r_in, r_out, height, bottom = self.mug_dims
        rot = self.mug_rot(i_env)
        d, n = sdf.cup_sdf(self.to_mug(i_env, p, rot), r_in, r_out, height, bottom)
        return d, rot @ n

    @ti.func
    def in_box_footprint(self, p):
        """The box walls act on particles that were inside its footprint (they have no outside)."""
        return self.box_lo[0] < p[0] < self.box_hi[0] and self.box_lo[1] < p[1] < self.box_hi[1]

    @ti.func
    def static_sdf(self, i_env, p, which: ti.template()):
        """Static shape number `which` (0 floor, 1 stand, 2 bowl solid): (d, n)."""
        d, n = 1e9, ti.Vector([0.0, 0.0, 1.0])
        if ti.static(which == 0):
            d, n = sdf.plane_sdf(p, self.floor_normal[i_env])
        if ti.static(which == 1 and self.has_bowl):
            b_in, b_out, b_h, b_t, b_z, b_sr = self.bowl_dims
            d, n = sdf.cylinder_sdf(p - self.bowl_pos[i_env], b_sr, b_z)
        if ti.static(which == 2 and self.has_bowl):
            b_in, b_out, b_h, b_t, b_z, b_sr = self.bowl_dims
            q = p - self.bowl_pos[i_env] - ti.Vector([0.0, 0.0, b_z])
            d, n = sdf.cup_sdf(q, b_in, b_out, b_h, b_t)
        return d, n

    # ================================================================== kernels
    @ti.kernel
    def _kernel_begin_step(self):
        self.func_begin_step(pool.LOOPS, 0)

    @ti.func
    def func_begin_step(self, run: ti.template(), w):
        """`begin_step`'s stage, run as a loop (run = pool.LOOPS) or by worker w of the world's crew."""
        run.func_env_stage(w, self.num_envs, self._stage_begin_env, 0)

    @ti.func
    def _stage_begin_env(self, i_env, _j, _arg: ti.template()):
        self.speed_capped[i_env] = 0
        self.overflowed[i_env] = 0
        self.at_room_wall[i_env] = 0
        self.mug_depen_capped[i_env] = 0
        self.particle_mug_depen_capped[i_env] = 0
        self.particle_static_depen_capped[i_env] = 0
        if ti.static(not self.fluid_mode):
            self.proxy.capped[i_env] = 0
        self.mug_friction_capped[i_env] = 0
        if ti.static(self.fluid_mode):
            self.pbf.capped[i_env] = 0
        self.mug_static_imp[i_env] = ti.Vector.zero(float, 3)
        self.kin_com[i_env, 0] = self.mug_com[i_env]
        self.kin_quat[i_env, 0] = self.mug_quat[i_env]

    @ti.kernel
    def _kernel_predict(self, alpha: float):
        self.func_predict(pool.LOOPS, 0, alpha)

    @ti.func
    def func_predict(self, run: ti.template(), w, alpha):
        """The particles first (they read the mug's pose at the start of the substep and nothing the
        per-env part writes), then per env the start pose kept and the mug predicted: two stages."""
        run.func_stage(w, self.num_envs, self.capacity, self.particle_block, self._stage_predict_particle, 0)
        run.func_env_stage(w, self.num_envs, self._stage_predict_env, alpha)

    @ti.func
    def _stage_predict_particle(self, i_env, i_p, _arg: ti.template()):
        self._func_predict_particle(i_env, i_p)

    @ti.func
    def _stage_predict_env(self, i_env, _j, alpha: ti.template()):
        self._func_predict_begin(i_env)
        self._func_predict_mug(i_env, alpha)

    @ti.func
    def func_predict_env(self, i_env, alpha):
        """`_kernel_predict` for env i_env alone (the per-env layout, CouplerConfig.loops)."""
        self._func_predict_begin(i_env)
        for i_p in range(self.capacity):
            self._func_predict_particle(i_env, i_p)
        self._func_predict_mug(i_env, alpha)

    @ti.func
    def _func_predict_begin(self, i_env):
        self.mug_com_prev[i_env] = self.mug_com[i_env]
        self.mug_quat_prev[i_env] = self.mug_quat[i_env]
        self.mug_support_acc[i_env] = ti.Vector.zero(float, 3)

    @ti.func
    def _func_predict_particle(self, i_env, i_p):
        """Particle i_p under gravity (symplectic Euler, speed-capped and counted); which side of the
        mug's and the bowl's walls it starts the substep on."""
        h = self.h
        g = ti.Vector(self.cfg.gravity)
        cap = self.cfg.speed_cap
        r_in, r_out, height, bottom = self.mug_dims
        if i_p < self.num_active[i_env] and self.blown_up[i_env] == 0:
            xi = self.x[i_env, i_p]
            if ti.static(self.has_mug):
                rot = self.mug_rot(i_env)
                self.side_mug[i_env, i_p] = ti.cast(
                    sdf.cup_is_inside(self.to_mug(i_env, xi, rot), r_in, r_out, height, bottom), ti.i8)
            if ti.static(self.has_bowl):
                b_in, b_out, b_h, b_t, b_z, b_sr = self.bowl_dims
                q = xi - self.bowl_pos[i_env] - ti.Vector([0.0, 0.0, b_z])
                self.side_bowl[i_env, i_p] = ti.cast(
                    sdf.cup_is_inside(q, b_in, b_out, b_h,
                                      b_t), ti.i8)
            vi = self.v[i_env, i_p] + h * g
            s = vi.norm()
            if s > cap:
                vi *= cap / s
                self.speed_capped[i_env] += 1
            self.v[i_env, i_p] = vi
            self.x_prev[i_env, i_p] = xi
            self.x[i_env, i_p] = xi + h * vi

    @ti.func
    def _func_predict_mug(self, i_env, alpha):
        """The mug under gravity with its gyroscopic term (its kinetic energy kept), or (kinematic) at
        fraction alpha of its path."""
        h = self.h
        g = ti.Vector(self.cfg.gravity)
        if ti.static(self.has_mug):
            if self.blown_up[i_env] == 0:
                if self.mug_kinematic[i_env] == 1:
                    c0, c1 = self.kin_com[i_env, 0], self.kin_com[i_env, 1]
                    self.mug_com[i_env] = c0 + alpha * (c1 - c0)
                    self.mug_quat[i_env] = math3d.quat_slerp(self.kin_quat[i_env, 0], self.kin_quat[i_env, 1], alpha)
                else:
                    self.mug_vel[i_env] += h * g
                    rot = self.mug_rot(i_env)
                    inv_i = self.mug_inv_inertia_world(rot)
                    inertia = inv_i.inverse()
                    w = self.mug_omega[i_env]
                    e0 = w.dot(inertia @ w)
                    w += h * (inv_i @ (-w.cross(inertia @ w)))  # gyroscopic term (explicit Euler)
                    # which does no work (w . (w x I w) = 0): the explicit step's O(h^2) gain undone
                    e1 = w.dot(inertia @ w)
                    if e1 > 0:
                        w *= ti.sqrt(e0 / e1)
                    self.mug_omega[i_env] = w
                    self.mug_com[i_env] += h * self.mug_vel[i_env]
                    self.mug_quat[i_env] = math3d.quat_integrate(self.mug_quat[i_env], w, h)

    @ti.func
    def func_particle_statics(self, i_env, i_p):
        """Particle i_p vs floor, box walls, bowl stand and bowl (static, full correction to the particle)."""
        r = self.radius
        for which in ti.static(range(3)):
            xi = self.x[i_env, i_p]
            d, n = 1e9, ti.Vector([0.0, 0.0, 1.0])
            if ti.static(which == 0):
                d, n = self.static_sdf(i_env, xi, which)
            else:  # the stand and the bowl only within reach of their axis (exact: farther, d > r for both)
                a = xi - self.bowl_pos[i_env]
                near = a[0] * a[0] + a[1] * a[1] < (self.bowl_reach + r) ** 2
                if ti.static(which == 2 and self.has_bowl):
                    if self.side_bowl[i_env, i_p] == 1:  # in the bowl's cavity: its walls seen from inside
                        b_in, b_out, b_h, b_t, b_z, b_sr = self.bowl_dims
                        q = xi - self.bowl_pos[i_env] - ti.Vector([0.0, 0.0, b_z])
                        d, n = sdf.cup_cavity_sdf(q, b_in, b_out, b_h, b_t)
                    elif near:
                        d, n = self.static_sdf(i_env, xi, which)
                elif near:
                    d, n = self.static_sdf(i_env, xi, which)
            if d < r:
                self._func_push_out(i_env, i_p, xi, d, n)
        if ti.static(self.has_box):
            xi = self.x[i_env, i_p]
            if xi[2] < self.box_height and self.in_box_footprint(self.x_prev[i_env, i_p]):
                d, n = sdf.box_interior_sdf(xi, ti.Vector(self.box_lo), ti.Vector(self.box_hi))
                if d < r:
                    self._func_push_out(i_env, i_p, xi, d, n)
        # the room's walls at |x|, |y| = world_half_extent (an open box's): spilled liquid that slides
        # (water on the frictionless floor can slide for metres) stops there
        half = self.cfg.world_half_extent
        xi = self.x[i_env, i_p]
        d, n = sdf.box_interior_sdf(xi, ti.Vector([-half, -half]), ti.Vector([half, half]))
        if d < r:
            self._func_push_out(i_env, i_p, xi, d, n)

    @ti.func
    def _func_push_out(self, i_env, i_p, xi, d, n):
        """Particle i_p at xi, d < radius from a static shape along its normal n, pushed out towards touching
        it, with the statics' friction (positional, on the step's displacement). The push-out undoes the
        particle's approach over the substep and moves it out at most at max_depenetration_speed beyond:
        a particle squeezed into the floor (by a finger) rises over substeps (counted)."""
        depth, capped = bounded_depth(self.radius - d, (xi - self.x_prev[i_env, i_p]).dot(n),
                                      self.cfg.max_depenetration_speed * self.h)
        self.particle_static_depen_capped[i_env] += capped
        xi += depth * n
        dp = xi - self.x_prev[i_env, i_p]
        xi += positional_friction(dp, n, depth, self.mu_ps_s, self.mu_ps_k)
        self.x[i_env, i_p] = xi

    @ti.func
    def func_particle_mug(self, i_env, i_p):
        """Particle i_p vs the mug, two-way: the particle moves now, its impulse on the mug is stored."""
        r = self.radius
        r_in, r_out, height, bottom = self.mug_dims
        lin = ti.Vector.zero(float, 3)
        ang = ti.Vector.zero(float, 3)
        rot = self.mug_rot(i_env)
        xi = self.x[i_env, i_p]
        if ti.static(self.fluid_mode):  # reaction of the mug walls' share of the PBF pressure
            lin = -self.particle_mass[i_env] * self.pbf.dx_mug[i_env, i_p]
            ang = (xi - self.mug_com[i_env]).cross(lin)
        local = self.to_mug(i_env, xi, rot)
        d, n = 1e9, ti.Vector([0.0, 0.0, 1.0])
        if self.side_mug[i_env, i_p] == 1:
            d, n = sdf.cup_cavity_sdf(local, r_in, r_out, height, bottom)
        else:
            d, n = sdf.cup_sdf(local, r_in, r_out, height, bottom)
        if d < r:
            nw = rot @ n
            pc = xi - d * nw
            arm = pc - self.mug_com[i_env]
            inv_i = self.mug_inv_inertia_world(rot)
            w_p = 1.0 / self.particle_mass[i_env]
            w_m = self.mug_w(i_env, arm, nw, inv_i)
            dp = (xi - self.x_prev[i_env, i_p]) - (pc - self.mug_point_prev(i_env, pc, rot))
            # the approach of the substep undone, and the pair separates at most at
            # max_depenetration_speed beyond it: a particle driven deep into the wall (by a finger)
            # resolves over substeps instead of throwing the mug (counted)
            depth, capped = bounded_depth(r - d, dp.dot(nw), self.cfg.max_depenetration_speed * self.h)
            self.particle_mug_depen_capped[i_env] += capped
            dlam = depth / (w_p + w_m)
            corr = positional_friction(dp, nw, depth, self.mu_p_s, self.mu_p_k)
            imp = dlam * nw + corr / (w_p + w_m)
            self.x[i_env, i_p] = xi + w_p * imp
            lin += -imp
            ang += arm.cross(-imp)
        self.p_imp_lin[i_env, i_p] = lin
        self.p_imp_ang[i_env, i_p] = ang

    @ti.func
    def _stage_mug_pass(self, i_env, _j, _arg: ti.template()):
        """Serial per env, in a fixed order: the particles' impulses on the mug summed and applied, then
        the mug vs the static shapes."""
        if self.mug_kinematic[i_env] == 0:
            lin, ang = self.func_particle_impulses_on_mug(i_env)
            self.func_apply_mug_impulse(i_env, lin, ang)
        self.func_mug_statics(i_env)

    @ti.func
    def func_particle_impulses_on_mug(self, i_env):
        """(linear, angular) sums of this iteration's particle impulses on the mug, in particle order."""
        lin = ti.Vector.zero(float, 3)
        ang = ti.Vector.zero(float, 3)
        for i_p in range(self.num_active[i_env]):
            lin += self.p_imp_lin[i_env, i_p]
            ang += self.p_imp_ang[i_env, i_p]
        return lin, ang

    @ti.func
    def func_apply_mug_impulse(self, i_env, lin, ang):
        """Apply a summed impulse (P, sum r x P) to the mug at its current orientation."""
        inv_i = self.mug_inv_inertia_world(self.mug_rot(i_env))
        self._apply_mug_impulse(i_env, lin, ang, inv_i)

    @ti.func
    def func_mug_statics(self, i_env):
        """Mug rim points vs floor, stand and bowl (one env, serial).

        Normal: Jacobi over the penetrating points, averaged. Friction: one patch per static shape, at the
        impulse-weighted centroid of its contacts, against the patch's total normal impulse, so that
        the Coulomb cone holds for the body as a whole however many points touch.
        """
        mu_s, mu_k = self.cfg.static_friction, self.cfg.dynamic_friction
        support = ti.Vector.zero(float, 3)
        if self.mug_kinematic[i_env] == 0 and self.blown_up[i_env] == 0:
            for which in ti.static(range(3)):
                lam = 0.0
                centroid = ti.Vector.zero(float, 3)
                n_sum = ti.Vector.zero(float, 3)
                lin = ti.Vector.zero(float, 3)
                ang = ti.Vector.zero(float, 3)
                count = 0
                rot = self.mug_rot(i_env)
                inv_i = self.mug_inv_inertia_world(rot)
                # broad phase: the shape's distance from the COM bounds every rim point's (exact SDFs)
                d_com, _ = self.static_sdf(i_env, self.mug_com[i_env], which)
                num_points = self.num_mug_points if d_com < self.mug_bound else 0
                for k in range(num_points):
                    arm = rot @ self.mug_points[k]
                    p = self.mug_com[i_env] + arm
                    d, n = self.static_sdf(i_env, p, which)
                    if d < 0:
                        # the point's approach this substep undone, and it leaves at most at
                        # max_depenetration_speed: a deep overlap resolves over substeps (counted)
                        moved_out = (p - self.mug_point_prev(i_env, p, rot)).dot(n)
                        depth, capped = bounded_depth(-d, moved_out, self.cfg.max_depenetration_speed * self.h)
                        self.mug_depen_capped[i_env] += capped
                        dl = depth / self.mug_w(i_env, arm, n, inv_i)
                        lin += dl * n
                        ang += arm.cross(dl * n)
                        lam += dl
                        centroid += dl * p
                        n_sum += dl * n
                        count += 1
                lam_sum = lam
                support += n_sum
                if count > 0:  # Jacobi, averaged: symmetric in the points (no drift from sweep order)
                    lam /= count
                    self._apply_mug_impulse(i_env, lin / count, ang / count, inv_i)
                    self.mug_static_imp[i_env] += lin / count
                if lam > 0:
                    rot = self.mug_rot(i_env)
                    inv_i = self.mug_inv_inertia_world(rot)
                    c = centroid / lam_sum
                    n = n_sum.normalized()
                    dp = c - self.mug_point_prev(i_env, c, rot)
                    dpt = dp - dp.dot(n) * n
                    t = dpt.norm()
                    if t > 1e-12:
                        tdir = dpt / t
                        arm = c - self.mug_com[i_env]
                        need = t / self.mug_w(i_env, arm, tdir, inv_i)  # impulse that cancels the slip
                        mag = need
                        if need > mu_s * lam:  # it slides: kinetic friction at most (counted)
                            mag = ti.min(mu_k * lam, need)
                            self.mug_friction_capped[i_env] += 1
                        imp = -mag * tdir
                        self._apply_mug_impulse(i_env, imp, arm.cross(imp), inv_i)
                        self.mug_static_imp[i_env] += imp
        # the direction the static shapes held the mug along, over this substep's iterations so far (kept
        # from the last substep until they push; cleared after a substep without support)
        self.mug_support_acc[i_env] += support
        acc = self.mug_support_acc[i_env]
        if acc.norm() > 0:
            self.mug_support[i_env] = acc.normalized()

    @ti.func
    def _stage_particle_pass(self, i_env, i_p, _arg: ti.template()):
        """Per particle, Gauss-Seidel in this order: the liquid's Jacobi correction, the static shapes,
        the mug (two-way). Each reads only this particle and bodies that none of them moves, so one
        stage does what three did."""
        dx = ti.static(self.liquid_dx())
        if i_p < self.num_active[i_env]:
            self.x[i_env, i_p] += dx[i_env, i_p]
            self.func_particle_statics(i_env, i_p)
            if ti.static(self.has_mug):
                self.func_particle_mug(i_env, i_p)
        elif ti.static(self.has_mug):
            self.p_imp_lin[i_env, i_p] = ti.Vector.zero(float, 3)
            self.p_imp_ang[i_env, i_p] = ti.Vector.zero(float, 3)

    @ti.func
    def func_substep_begin(self, run: ti.template(), w, alpha):
        """`step`'s stages before the iterations: prediction, neighbour lists."""
        self.func_predict(run, w, alpha)
        self.grid.func_build(run, w, self.x, self.num_active)

    @ti.func
    def func_iteration(self, run: ti.template(), w, scorr_scale):
        """`step`'s iteration: the liquid's own constraint, the particle pass, the mug's pass."""
        self.func_solve_liquid(run, w, scorr_scale)
        run.func_stage(w, self.num_envs, self.capacity, self.particle_block, self._stage_particle_pass, 0)
        if ti.static(self.has_mug):
            run.func_env_stage(w, self.num_envs, self._stage_mug_pass, 0)

    @ti.func
    def func_substep_end(self, run: ti.template(), w):
        """`step`'s velocities and viscosity."""
        self.func_velocities(run, w)
        self.func_viscosity(run, w)

    @ti.kernel
    def _kernel_substep_begin(self, alpha: float):
        self.func_substep_begin(pool.LOOPS, 0, alpha)

    @ti.kernel
    def _kernel_iteration(self, scorr_scale: float):
        self.func_iteration(pool.LOOPS, 0, scorr_scale)

    @ti.kernel
    def _kernel_substep_end(self):
        self.func_substep_end(pool.LOOPS, 0)

    @ti.kernel
    def _kernel_step_crew(self, inv_force_scale: float):
        """A whole control step in one launch, by the world's crew (the CPU): `step`'s stages in the same
        order, with a barrier after each instead of a round trip through the thread pool."""
        self.crew.func_begin()
        ti.loop_config(block_dim=1)
        for w in range(self.crew.workers):
            self.func_begin_step(self.crew, w)
            for k in range(self.cfg.substeps):
                self.func_substep_begin(self.crew, w, self.alphas[k])
                for i in range(self.iterations):
                    self.func_iteration(self.crew, w, self.scorr_scales[i])
                self.func_substep_end(self.crew, w)
            self.func_end_step(self.crew, w, inv_force_scale)

    @ti.kernel
    def _kernel_velocities(self):
        self.func_velocities(pool.LOOPS, 0)

    @ti.func
    def func_velocities(self, run: ti.template(), w):
        """The particles' and the mug's (independent: one stage)."""
        run.func_stage(w, self.num_envs, self.capacity, self.particle_block, self._stage_velocities, 0)

    @ti.func
    def _stage_velocities(self, i_env, i_p, _arg: ti.template()):
        self._func_velocity_particle(i_env, i_p)
        if i_p == 0:
            self._func_velocities_mug(i_env)

    @ti.func
    def func_velocities_env(self, i_env):
        """`_kernel_velocities` for env i_env alone (the per-env layout)."""
        for i_p in range(self.capacity):
            self._func_velocity_particle(i_env, i_p)
        self._func_velocities_mug(i_env)

    @ti.func
    def _func_velocity_particle(self, i_env, i_p):
        if i_p < self.num_active[i_env] and self.blown_up[i_env] == 0:
            # v = (x - x_prev) / h, written as v_pred + (constraint correction) / h: the same value,
            # but exact (no float32 cancellation) for a particle that no constraint touched
            x_pred = self.x_prev[i_env, i_p] + self.h * self.v[i_env, i_p]
            self.v[i_env, i_p] += (self.x[i_env, i_p] - x_pred) * (1.0 / self.h)
            if not self.v[i_env, i_p].norm() < self.cfg.max_speed:  # every substep (NaN fails too)
                self.unhealthy[i_env] = 1  # (blown_up follows at the step's end: particles read it now)

    @ti.func
    def _func_velocities_mug(self, i_env):
        """The substep's neighbour overflow counted; the mug's velocities from its poses, and the env
        marked unhealthy where they pass the mug's bounds (`func_mug_bounds`)."""
        inv_h = 1.0 / self.h
        self.overflowed[i_env] += self.grid.overflow[i_env]
        if ti.static(self.has_mug):
            if self.mug_support_acc[i_env].norm() == 0:
                self.mug_support[i_env] = ti.Vector.zero(float, 3)
            if self.blown_up[i_env] == 0:
                self.mug_vel[i_env] = (self.mug_com[i_env] - self.mug_com_prev[i_env]) * inv_h
                self.mug_omega[i_env] = math3d.quat_angular_velocity(
                    self.mug_quat[i_env], self.mug_quat_prev[i_env], self.h)
                if self.mug_kinematic[i_env] == 0:
                    speed, spin = self.func_mug_bounds(i_env)
                    if not (self.mug_vel[i_env].norm() < speed and self.mug_omega[i_env].norm() < spin):
                        self.unhealthy[i_env] = 1  # (NaN fails the test too)

    @ti.func
    def func_mug_bounds(self, i_env):
        """(speed [m/s], spin [rad/s]) a healthy env's free mug stays below, from energy: a push gives it
        at most the pusher's speed (push_speed) and a static shape's push-out max_depenetration_speed,
        a fall from reach_height at most 2 g of height, so |v| <= sqrt((push + push-out)^2 + 2 g (reach
        - z)); a push at its rim turns it at most that over its outer radius, plus the pusher's own
        turn. Both times health_margin."""
        g = ti.Vector(self.cfg.gravity).norm()
        fall = 2.0 * g * ti.max(self.cfg.reach_height - self.mug_com[i_env][2], 0.0)
        push = self.push_speed[i_env] + self.cfg.max_depenetration_speed
        v = ti.sqrt(push * push + fall)
        margin = self.cfg.health_margin
        return margin * v, margin * (v / self.mug_dims[1] + self.push_spin[i_env])

    @ti.kernel
    def _kernel_end_step(self, inv_force_scale: float):
        self.func_end_step(pool.LOOPS, 0, inv_force_scale)

    @ti.func
    def func_end_step(self, run: ti.template(), w, inv_force_scale):
        """Mean static force on the mug and the per-env health check, then the particles'."""
        run.func_env_stage(w, self.num_envs, self._stage_end_env, inv_force_scale)
        run.func_stage(w, self.num_envs, self.capacity, self.particle_block, self._stage_end_particle, 0)

    @ti.func
    def _stage_end_env(self, i_env, _j, inv_force_scale: ti.template()):
        lim = self.cfg.world_half_extent
        self.mug_static_force[i_env] = self.mug_static_imp[i_env] * inv_force_scale
        c = self.mug_com[i_env]
        ok = True
        if ti.static(self.has_mug):  # (its speed and spin: every substep, _func_velocities_mug)
            ok = ti.abs(c[0]) < lim and ti.abs(c[1]) < lim and -0.5 < c[2] < lim
        if self.unhealthy[i_env] == 1:
            ok = False
            self.unhealthy[i_env] = 0
        if not ok:
            self.blown_up[i_env] = 1

    @ti.func
    def _stage_end_particle(self, i_env, i_p, _arg: ti.template()):
        lim = self.cfg.world_half_extent
        at_wall = lim - self.radius - 1e-4
        if i_p < self.num_active[i_env]:
            xi = self.x[i_env, i_p]
            ok = ti.abs(xi[0]) < lim and ti.abs(xi[1]) < lim and -0.5 < xi[2] < lim
            if not ok:  # (the speed: every substep, _func_velocity_particle)
                self.blown_up[i_env] = 1
            elif ti.max(ti.abs(xi[0]), ti.abs(xi[1])) > at_wall:
                self.at_room_wall[i_env] += 1

    # ================================================================== stepping
    def begin_step(self) -> None:
        """Stage: clear the step's records (static impulses on the mug; a kinematic mug's start pose)."""
        self._kernel_begin_step()

    def predict(self, k: int) -> None:
        """Stage: substep k's prediction (gravity, symplectic Euler; a kinematic mug interpolated)."""
        self._kernel_predict((k + 1) / self.cfg.substeps)

    def build_neighbours(self) -> None:
        """Stage: the liquid's neighbour lists for this substep."""
        self.grid.build(self.x, self.num_active)

    def solve_liquid(self, iteration: int):
        """Stage: the liquid's own constraint (PBF density with the walls' share, or proxy contacts),
        Jacobi, in the substep's iteration `iteration`; returns the correction field dx, applied by the
        particle pass."""
        self._kernel_solve_liquid(self.scorr_scale(iteration))
        return self.liquid_dx()

    def liquid_dx(self):
        """The field the liquid's stage leaves its correction in."""
        return self.pbf.dx if self.fluid_mode else self.proxy.dx

    def scorr_scale(self, iteration: int) -> float:
        """The PBF artificial pressure's scale in iteration `iteration` (`PBFSolver.scorr_scale`; 0 for
        proxies)."""
        return self.pbf.scorr_scale(self.h, iteration) if self.fluid_mode else 0.0

    @ti.kernel
    def _kernel_solve_liquid(self, scorr_scale: float):
        self.func_solve_liquid(pool.LOOPS, 0, scorr_scale)

    @ti.func
    def func_solve_liquid(self, run: ti.template(), w, scorr_scale):
        """`solve_liquid`'s stages, for a caller's kernel to run among its own: with PBF the walls' share,
        densities and lambdas, then the correction; with proxies their contacts."""
        if ti.static(self.fluid_mode):
            self.pbf.func_density(run, w, self)
            self.pbf.func_delta(run, w, self, scorr_scale)
        else:
            run.func_stage(w, self.num_envs, self.capacity, self.particle_block, self._stage_proxy_contacts, 0)

    @ti.func
    def _stage_proxy_contacts(self, i_env, i_p, _arg: ti.template()):
        self.proxy.func_contacts_particle(self.x, self.x_prev, self.num_active, self.grid, i_env, i_p,
                                             self.cfg.max_depenetration_speed * self.h)

    @ti.func
    def func_neighbours_env(self, i_env):
        """`build_neighbours` for env i_env alone (the per-env layout; proxies: the all-pairs lists)."""
        ti.static_assert(self.grid.brute_force, "the per-env layout builds all-pairs lists only")
        self.grid.func_build_all_pairs_env(self.x, self.num_active, i_env)

    @ti.func
    def func_liquid_env(self, i_env):
        """`solve_liquid` for env i_env alone (the per-env layout; proxies only): the correction into
        the proxy solver's dx."""
        ti.static_assert(not self.fluid_mode, "the per-env layout solves the proxy contacts only")
        for i_p in range(self.capacity):
            self.proxy.func_contacts_particle(self.x, self.x_prev, self.num_active, self.grid, i_env, i_p,
                                             self.cfg.max_depenetration_speed * self.h)

    def velocities(self) -> None:
        """Stage: velocities from the substep's positions, then XSPH viscosity (fluid)."""
        self._kernel_velocities()
        self.viscosity()

    def viscosity(self) -> None:
        """Stage: XSPH viscosity on the substep's velocities (fluid; `velocities` includes it)."""
        if self.has_viscosity:
            self._kernel_viscosity()

    @ti.kernel
    def _kernel_viscosity(self):
        self.func_viscosity(pool.LOOPS, 0)

    @ti.func
    def func_viscosity(self, run: ti.template(), w):
        """`viscosity`'s stages, for a caller's kernel to run among its own."""
        if ti.static(self.has_viscosity):
            self.pbf.func_xsph(run, w, self)

    def end_step(self) -> None:
        """Stage: mean static force on the mug, health check; the clock."""
        self._kernel_end_step(self.force_scale)
        self.time += self.cfg.ctrl_dt

    def step(self) -> None:
        """Advance every env by ctrl_dt: the world alone (with the robot: RobotInWorld.step). On the CPU
        in one launch by the world's crew (`_kernel_step_crew`); elsewhere `step_loops`."""
        if self.crew is not None:
            self._kernel_step_crew(self.force_scale)
            if not self._crew_checked:  # the sequence is the same in every step: checked once
                self._crew_checked = True
                if self.crew.stages_run() > self.crew.max_stages:
                    raise RuntimeError(f"a step ran {self.crew.stages_run()} stages, more than the crew's "
                                       f"{self.crew.max_stages} (World.stages_per_step undercounts)")
            self.time += self.cfg.ctrl_dt
        else:
            self.step_loops()

    def step_loops(self) -> None:
        """`step` as a launch per group of stages, each stage a parallel loop: the layout off the CPU. The
        same numbers as the crew's, bitwise."""
        self.begin_step()
        for k in range(self.cfg.substeps):
            self._kernel_substep_begin((k + 1) / self.cfg.substeps)
            for i in range(self.iterations):
                self._kernel_iteration(self.scorr_scale(i))
            self._kernel_substep_end()
        self.end_step()

    def stages_per_step(self) -> int:
        """An upper bound on the stages of one step: begin, per substep prediction (2), neighbour lists
        (at most 6), per iteration the liquid (at most 2), particle and mug pass, velocities (1) and
        viscosity (2), end (2)."""
        return 1 + self.cfg.substeps * (2 + 6 + self.iterations * 4 + 3) + 2

    # ================================================================== state in / out
    def snapshot(self) -> dict:
        """The world's state and per-env parameters, copied out (physics/state.py)."""
        return state.snapshot(self)

    def restore(self, snap: dict) -> None:
        """Write back a `snapshot()` of this world: it continues exactly as it did from there."""
        state.restore(self, snap)

    def _init_state(self) -> None:
        B = self.num_envs
        self.mug_quat.from_numpy(np.tile(np.array([1.0, 0, 0, 0], np.float32), (B, 1)))
        com = np.zeros((B, 3), np.float32)
        com[:, 2] = self.mug_com_height
        self.mug_com.from_numpy(com)
        self.kin_quat.from_numpy(np.tile(np.array([1.0, 0, 0, 0], np.float32), (B, 2, 1)))
        mass = self.pbf.mass if self.fluid_mode else 0.01  # proxies: set_particles(mass=...)
        self.particle_mass.from_numpy(np.full(B, mass, np.float32))
        self.set_floor_tilt(None, self.cfg.floor_tilt)

    @ti.kernel
    def _kernel_set_particles(self, ids: ti.types.ndarray(), pos: ti.types.ndarray(), vel: ti.types.ndarray(),
                              counts: ti.types.ndarray(), mass: ti.types.ndarray()):
        for k, i_p in ti.ndrange(ids.shape[0], self.capacity):
            i_env = ids[k]
            p = ti.Vector.zero(float, 3)
            u = ti.Vector.zero(float, 3)
            if i_p < counts[k]:
                p = ti.Vector([pos[k, i_p, 0], pos[k, i_p, 1], pos[k, i_p, 2]])
                u = ti.Vector([vel[k, i_p, 0], vel[k, i_p, 1], vel[k, i_p, 2]])
            self.x[i_env, i_p] = p
            self.x_prev[i_env, i_p] = p
            self.v[i_env, i_p] = u
        for k in range(ids.shape[0]):
            self.num_active[ids[k]] = counts[k]
            self.particle_mass[ids[k]] = mass[k]
            self.blown_up[ids[k]] = 0

    @ti.kernel
    def _kernel_set_mug(self, ids: ti.types.ndarray(), pos: ti.types.ndarray(), quat: ti.types.ndarray(),
                        vel: ti.types.ndarray(), omega: ti.types.ndarray(), kinematic: ti.types.ndarray()):
        for k in range(ids.shape[0]):
            i_env = ids[k]
            q = ti.Vector([quat[k, 0], quat[k, 1], quat[k, 2], quat[k, 3]]).normalized()
            com = ti.Vector([pos[k, 0], pos[k, 1], pos[k, 2]]) + math3d.quat_to_mat(q) @ ti.Vector(
                [0.0, 0.0, self.mug_com_height])
            self.mug_com[i_env] = com
            self.mug_com_prev[i_env] = com
            self.mug_quat[i_env] = q
            self.mug_quat_prev[i_env] = q
            self.mug_vel[i_env] = ti.Vector([vel[k, 0], vel[k, 1], vel[k, 2]])
            self.mug_omega[i_env] = ti.Vector([omega[k, 0], omega[k, 1], omega[k, 2]])
            self.mug_kinematic[i_env] = kinematic[k]
            self.mug_support[i_env] = ti.Vector.zero(float, 3)
            self.kin_com[i_env, 1] = com
            self.kin_quat[i_env, 1] = q
            self.blown_up[i_env] = 0
            self.mug_placed[i_env] = 1  # a coupler drops the contacts it had with the mug

    @ti.kernel
    def _kernel_set_kinematic_target(self, ids: ti.types.ndarray(), pos: ti.types.ndarray(), quat: ti.types.ndarray()):
        for k in range(ids.shape[0]):
            i_env = ids[k]
            q = ti.Vector([quat[k, 0], quat[k, 1], quat[k, 2], quat[k, 3]]).normalized()
            self.kin_com[i_env, 1] = ti.Vector([pos[k, 0], pos[k, 1], pos[k, 2]]) + math3d.quat_to_mat(q) @ ti.Vector(
                [0.0, 0.0, self.mug_com_height])
            self.kin_quat[i_env, 1] = q

    def _ids(self, env_ids) -> np.ndarray:
        ids = np.arange(self.num_envs) if env_ids is None else np.asarray(env_ids, dtype=np.int32).reshape(-1)
        if ids.size and (ids.min() < 0 or ids.max() >= self.num_envs):
            raise ValueError(f"env ids must be in [0, {self.num_envs}), got {ids}")
        return ids.astype(np.int32)

    def set_particles(self, env_ids, positions: np.ndarray, velocities: np.ndarray | None = None,
                      counts: np.ndarray | None = None, mass: float | np.ndarray | None = None) -> None:
        """Set the particles of some envs (others untouched); clears their blow-up flag.

        positions [m]: (len(env_ids), n, 3) env-local; counts (len(env_ids),) active particles per env
        (default n); mass [kg] per particle (fluid: fixed by the spacing; proxies: any, default 0.01).
        """
        ids = self._ids(env_ids)
        pos = np.asarray(positions, np.float32)
        if pos.ndim != 3 or pos.shape[0] != len(ids) or pos.shape[2] != 3:
            raise ValueError(f"positions must have shape ({len(ids)}, n, 3), got {pos.shape}")
        if pos.shape[1] > self.capacity:
            raise ValueError(f"{pos.shape[1]} particles per env exceed the world's capacity {self.capacity}")
        if not np.all(np.isfinite(pos)):
            raise ValueError("particle positions contain non-finite values")
        padded = np.zeros((len(ids), self.capacity, 3), np.float32)
        padded[:, : pos.shape[1]] = pos
        vel = np.zeros_like(padded)
        if velocities is not None:
            vel[:, : pos.shape[1]] = np.asarray(velocities, np.float32)
        cnt = np.full(len(ids), pos.shape[1], np.int32) if counts is None else np.asarray(counts, np.int32)
        if self.fluid_mode:
            if mass is not None and not np.allclose(mass, self.pbf.mass):
                raise ValueError(f"fluid particle mass is fixed by the spacing: {self.pbf.mass:.3e} kg")
            m = np.full(len(ids), self.pbf.mass, np.float32)
        else:
            m = np.broadcast_to(np.asarray(0.01 if mass is None else mass, np.float32), (len(ids),)).copy()
            if np.any(m <= 0):
                raise ValueError("proxy sphere mass must be > 0")
        self._kernel_set_particles(ids, padded, vel, cnt, m)

    def set_mug_pose(self, env_ids, position, quat=None, velocity=None, omega=None, kinematic=False) -> None:
        """Place the mug frame (outer bottom centre) at `position` [m] with orientation `quat` (w, x, y, z).

        `kinematic` mugs follow set_mug_target() and are not moved by contacts (infinite mass).
        """
        ids = self._ids(env_ids)
        n = len(ids)
        pos = np.broadcast_to(np.asarray(position, np.float32), (n, 3)).copy()
        q = np.broadcast_to(np.asarray([1, 0, 0, 0] if quat is None else quat, np.float32), (n, 4)).copy()
        v = np.broadcast_to(np.asarray(0.0 if velocity is None else velocity, np.float32), (n, 3)).copy()
        w = np.broadcast_to(np.asarray(0.0 if omega is None else omega, np.float32), (n, 3)).copy()
        kin = np.broadcast_to(np.asarray(kinematic, np.int32), (n,)).copy()
        self._kernel_set_mug(ids, pos, q, v, w, kin)

    def set_mug_target(self, env_ids, position, quat) -> None:
        """Pose a kinematic mug reaches at the end of the next step (interpolated over the substeps)."""
        ids = self._ids(env_ids)
        n = len(ids)
        pos = np.broadcast_to(np.asarray(position, np.float32), (n, 3)).copy()
        q = np.broadcast_to(np.asarray(quat, np.float32), (n, 4)).copy()
        self._kernel_set_kinematic_target(ids, pos, q)

    def set_floor_tilt(self, env_ids, tilt: float | np.ndarray) -> None:
        """Tilt the floor plane of some envs about the world y axis [rad] (0: level, the task's floor)."""
        ids = self._ids(env_ids)
        t = np.broadcast_to(np.asarray(tilt, float), (len(ids),))
        n = self.floor_normal.to_numpy()
        n[ids] = np.stack([np.sin(t), np.zeros_like(t), np.cos(t)], axis=1)
        self.floor_normal.from_numpy(n.astype(np.float32))

    def set_bowl_position(self, env_ids, xy) -> None:
        """Centre of the bowl's stand on the floor [m] (x, y)."""
        ids = self._ids(env_ids)
        pos = self.bowl_pos.to_numpy()
        pos[ids, :2] = np.asarray(xy, np.float32)
        pos[ids, 2] = 0.0
        self.bowl_pos.from_numpy(pos)

    # readers -------------------------------------------------------------------------------
    def particle_positions(self) -> np.ndarray:
        """(num_envs, capacity, 3) [m]; entries beyond num_active() are zero."""
        return self.x.to_numpy()

    def particle_velocities(self) -> np.ndarray:
        return self.v.to_numpy()

    def num_active_particles(self) -> np.ndarray:
        return self.num_active.to_numpy()

    def densities(self) -> np.ndarray:
        """SPH densities [kg/m^3] from the last PBF iteration, (num_envs, capacity)."""
        if not self.fluid_mode:
            raise RuntimeError("densities exist only in fluid mode")
        return self.pbf.density.to_numpy()

    def mug_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(position of the mug frame [m] (num_envs, 3), quaternion (w, x, y, z) (num_envs, 4))."""
        q = self.mug_quat.to_numpy().astype(np.float64)
        w, x, y, z = q.T
        axis = np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=1)
        return self.mug_com.to_numpy() - self.mug_com_height * axis, q

    def mug_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """(COM linear velocity [m/s], angular velocity [rad/s]), each (num_envs, 3)."""
        return self.mug_vel.to_numpy(), self.mug_omega.to_numpy()

    def mug_static_contact_force(self) -> np.ndarray:
        """Mean force of floor, stand and bowl on the mug over the last step [N], (num_envs, 3)."""
        return self.mug_static_force.to_numpy()

    def blown_up_envs(self) -> np.ndarray:
        """Bool (num_envs,): envs whose state went non-finite, out of bounds (the mug out of the room, anything
        below z = -0.5 m) or too fast (frozen)."""
        return self.blown_up.to_numpy().astype(bool)

    def neighbour_overflow(self) -> np.ndarray:
        """Neighbours dropped per env because a list was full, summed over the last control step's
        substeps (0 when healthy), (num_envs,) int."""
        return self.overflowed.to_numpy()

    def clamp_counts(self) -> dict[str, np.ndarray]:
        """Per env, over the last control step, (num_envs,) int each: particle-substeps whose speed was
        capped at `speed_cap` (the no-tunnelling bound), PBF corrections capped at a quarter spacing
        (0 with proxies), mug-static contact point-iterations, particle-mug and particle-static push-outs
        and proxy pairs' push-outs (0 with PBF) that met max_depenetration_speed, mug-static friction patches that met the Coulomb cone (the mug slid),
        neighbours dropped by full lists, and particles against the room's walls at the step's end
        (spilled liquid that slid to the edge of the world)."""
        pbf = self.pbf.capped.to_numpy() if self.fluid_mode else np.zeros(self.num_envs, np.int32)
        proxy = np.zeros(self.num_envs, np.int32) if self.fluid_mode else self.proxy.capped.to_numpy()
        return {"speed_capped_particles": self.speed_capped.to_numpy(), "pbf_capped_corrections": pbf,
                "mug_depenetration_caps": self.mug_depen_capped.to_numpy(),
                "particle_mug_depenetration_caps": self.particle_mug_depen_capped.to_numpy(),
                "particle_static_depenetration_caps": self.particle_static_depen_capped.to_numpy(),
                "particle_pair_depenetration_caps": proxy,
                "mug_friction_cone_clamps": self.mug_friction_capped.to_numpy(),
                "neighbour_overflow": self.overflowed.to_numpy(), "room_wall_particles": self.at_room_wall.to_numpy()}
