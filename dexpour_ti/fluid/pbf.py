"""Position Based Fluids (Macklin & Müller 2013, "Position Based Fluids", SIGGRAPH).

The density constraint C_i = rho_i / rho0 - 1 (Eq. 1), clamped at >= 0 so surface and wall particles
are not pulled together, solved by Jacobi iterations: lambda_i (Eq. 11) with relaxation eps, then
the position correction (Eqs. 12, 14) with the artificial pressure s_corr (Eq. 13) in a substep's
first iteration only, scaled as a force (FluidParams.scorr_k), then XSPH viscosity (Eq. 17).
Kernels: poly6 for density, spiky gradient for corrections (Müller et al. 2003).

Solid walls enter the density as a continuous half-space of virtual particles (boundary_tables;
cf. Akinci et al. 2012's boundary particles), so that particles at a wall are not under-dense and
the pressure reaches the wall: the liquid stands at its true height and pushes on its container.

Normalisation (docs/physics.md): a particle's mass is m = rest_density * d^3; rho0 is the SPH sum at
an interior lattice particle times FluidParams.rest_density_scale (1.02: the density of a settled
liquid, no lattice; the initial lattice, under it, is at rest); eps and s_corr are scaled by
S0 = sum_k |grad_k C_i|^2 of an interior lattice particle, which makes them independent of units.
"""

import math
import typing

import numpy as np
import taichi as ti

from dexpour_ti.physics import pool, sdf
from dexpour_ti.physics.config import FluidParams


def poly6(r: np.ndarray, h: float) -> np.ndarray:
    """Poly6 kernel W(r, h) [1/m^3]."""
    return np.where(r < h, 315.0 / (64.0 * math.pi * h**9) * (h * h - r * r) ** 3, 0.0)


def spiky_grad_mag(r: np.ndarray, h: float) -> np.ndarray:
    """|grad W_spiky(r, h)| [1/m^4]."""
    return np.where(r < h, 45.0 / (math.pi * h**6) * (h - r) ** 2, 0.0)


def lattice_constants(spacing: float, params: FluidParams) -> tuple[float, float, float]:
    """(particle mass [kg], rest density rho0 [kg/m^3], S0 [1/m^2]) of a cubic lattice at `spacing`
    (rho0 times FluidParams.rest_density_scale)."""
    h = params.kernel_ratio * spacing
    n = int(math.ceil(params.kernel_ratio)) + 1
    g = np.arange(-n, n + 1) * spacing
    offsets = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    r = np.linalg.norm(offsets, axis=1)
    mass = params.rest_density * spacing**3
    rho0 = mass * poly6(r, h).sum() * params.rest_density_scale
    nb = r > 0
    grads = (mass / rho0) * (spiky_grad_mag(r[nb], h)[:, None] * (-offsets[nb] / r[nb, None]))
    s0 = float((grads.sum(axis=0) ** 2).sum() + (grads**2).sum())
    return mass, float(rho0), s0


def boundary_tables(spacing: float, params: FluidParams, num: int = 64) -> tuple[np.ndarray, np.ndarray, float]:
    """Density and normal-gradient of a solid wall seen by a particle at distance d from it.

    The wall is a half-space of virtual particles continuing the fluid's lattice (first layer a
    half spacing behind the wall plane), summed layer by layer and integrated in the wall's plane,
    then scaled so that a lattice particle touching a flat wall (d = spacing / 2) gets exactly the
    density its missing lattice neighbours would give. Returns (rho_b(d) [kg/m^3], g_b(d) [1/m]:
    the normal component of sum_b (m / rho0) grad W_ib, negative = towards the wall, table step [m]),
    tabulated for d in [0, h].
    """
    mass, rho0, _ = lattice_constants(spacing, params)
    h = params.kernel_ratio * spacing
    step = h / (num - 1)
    rr = np.linspace(0.0, h, 400)
    dr = rr[1] - rr[0]

    def layers(dw: float) -> tuple[float, float]:
        rho, grad = 0.0, 0.0
        z = dw + 0.5 * spacing
        while z < h:
            r = np.sqrt(rr**2 + z**2)
            w = poly6(r, h)
            gz = -spiky_grad_mag(r, h) * z / np.maximum(r, 1e-12)
            rho += mass / spacing**2 * float(np.sum(w * 2 * np.pi * rr) * dr)
            grad += (mass / rho0) / spacing**2 * float(np.sum(gz * 2 * np.pi * rr) * dr)
            z += spacing
        return rho, grad

    n = int(math.ceil(params.kernel_ratio)) + 1
    g = np.arange(-n, n + 1) * spacing
    off = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    missing = off[off[:, 2] <= -spacing + 1e-12]
    exact = mass * float(poly6(np.linalg.norm(missing, axis=1), h).sum())
    scale = exact / max(layers(0.5 * spacing)[0], 1e-12)
    d = np.arange(num) * step
    tab = np.array([layers(x) for x in d]) * scale
    return tab[:, 0], tab[:, 1], step


@ti.func
def _poly6(r2, h):
    w = 0.0
    if r2 < h * h:
        w = 315.0 / (64.0 * math.pi * h**9) * (h * h - r2) ** 3
    return w


@ti.func
def _spiky_coef(rij, h):
    """The spiky kernel's gradient at rij over rij: grad W_spiky = _spiky_coef(rij, h) * rij [1/m^5]."""
    r = rij.norm()
    c = 0.0
    if 1e-9 < r < h:
        c = -45.0 / (math.pi * h**6) * (h - r) ** 2 / r
    return c


class _Delta(typing.NamedTuple):
    """The correction stage's inputs: the world (positions, lists) and this iteration's s_corr scale."""

    world: typing.Any
    scorr_scale: typing.Any


@ti.data_oriented
class PBFSolver:
    """The density constraint and XSPH of Position Based Fluids over a world's particles.

    Args:
        num_envs, capacity: particle array shape.
        spacing: particle spacing d [m].
        params: FluidParams.
        max_neighbours: the neighbour lists' capacity (one kernel-gradient factor kept per list entry).
    """

    def __init__(self, num_envs: int, capacity: int, spacing: float, params: FluidParams, max_neighbours: int) -> None:
        self.num_envs = num_envs
        self.capacity = max(capacity, 1)
        self.particle_block = pool.block_dim(num_envs * self.capacity)  # CPU hand-outs of a particle loop
        self.params = params
        self.h = params.kernel_ratio * spacing
        self.mass, self.rho0, self.s0 = lattice_constants(spacing, params)
        self.eps = params.relaxation * self.s0
        self.scorr_k = params.scorr_k / self.s0
        self.w_dq = float(poly6(np.array(params.scorr_dq * self.h), self.h))
        self.max_step = 0.5 * 0.5 * spacing  # cap of one correction: half a particle radius [m]
        rho_b, grad_b, self.table_step = boundary_tables(spacing, params)
        self.table_size = len(rho_b)
        self.rho_table = ti.field(float, shape=self.table_size)
        self.grad_table = ti.field(float, shape=self.table_size)
        self.rho_table.from_numpy(rho_b.astype(np.float32))
        self.grad_table.from_numpy(grad_b.astype(np.float32))
        # filled by the world before each iteration: the solid walls' density and gradient at a particle
        self.boundary_rho = ti.field(float, shape=(num_envs, self.capacity))
        self.boundary_grad = ti.Vector.field(3, float, shape=(num_envs, self.capacity))
        self.boundary_grad_mug = ti.Vector.field(3, float, shape=(num_envs, self.capacity))  # the mug's part
        self.boundary_rho_static = ti.field(float, shape=(num_envs, self.capacity))  # the static walls' part
        self.dx_mug = ti.Vector.field(3, float, shape=(num_envs, self.capacity))  # displacement by the mug
        # each neighbour's _spiky_coef, from the density pass for the correction pass (same positions)
        self.pair_coef = ti.field(float, shape=(num_envs, self.capacity, max_neighbours))
        self.lam = ti.field(float, shape=(num_envs, self.capacity))
        self.density = ti.field(float, shape=(num_envs, self.capacity))
        self.dx = ti.Vector.field(3, float, shape=(num_envs, self.capacity))
        self.dv = ti.Vector.field(3, float, shape=(num_envs, self.capacity))
        self.capped = ti.field(ti.i32, shape=num_envs)  # corrections capped at max_step (cleared by the world)

    @ti.func
    def func_lambda_particle(self, x: ti.template(), grid: ti.template(), i_env, i_p):
        """Particle i_p's density and lambda (Eq. 11)."""
        h, m, rho0 = self.h, self.mass, self.rho0
        xi = x[i_env, i_p]
        rho = m * _poly6(0.0, h) + self.boundary_rho[i_env, i_p]
        grad_i = self.boundary_grad[i_env, i_p]
        sum_sq = 0.0
        for k in range(grid.num_neighbours[i_env, i_p]):
            j = grid.neighbours[i_env, i_p, k]
            rij = xi - x[i_env, j]
            rho += m * _poly6(rij.norm_sqr(), h)
            coef = _spiky_coef(rij, h)
            self.pair_coef[i_env, i_p, k] = coef
            g = (m / rho0) * (coef * rij)
            grad_i += g
            sum_sq += g.norm_sqr()
        self.density[i_env, i_p] = rho
        c = ti.max(rho / rho0 - 1.0, 0.0)
        self.lam[i_env, i_p] = -c / (sum_sq + grad_i.norm_sqr() + self.eps)

    @ti.func
    def func_delta_particle(self, x: ti.template(), grid: ti.template(), i_env, i_p, scorr_scale):
        """Particle i_p's Jacobi correction (Eqs. 12-14), capped at max_step, from the lambdas; the mug
        walls' share kept in dx_mug. Returns it."""
        h, m, rho0 = self.h, self.mass, self.rho0
        k_corr = self.scorr_k * scorr_scale
        xi = x[i_env, i_p]
        li = self.lam[i_env, i_p]
        d = ti.Vector.zero(float, 3)
        for k in range(grid.num_neighbours[i_env, i_p]):
            j = grid.neighbours[i_env, i_p, k]
            rij = xi - x[i_env, j]
            s = li + self.lam[i_env, j]
            if k_corr > 0:
                s -= k_corr * (_poly6(rij.norm_sqr(), h) / self.w_dq) ** self.params.scorr_n
            d += s * (self.pair_coef[i_env, i_p, k] * rij)
        d *= m / rho0
        d += li * self.boundary_grad[i_env, i_p]  # the walls push back
        n = d.norm()
        scale = 1.0
        if n > self.max_step:
            scale = self.max_step / n
            self.capped[i_env] += 1
        # the mug's share: the world hands the reaction of this push to the mug (two-way)
        self.dx_mug[i_env, i_p] = scale * li * self.boundary_grad_mug[i_env, i_p]
        return scale * d

    @ti.func
    def func_density(self, run: ti.template(), w, world: ti.template()):
        """Per particle of `world`: the walls' share of its density, then its density and lambda (a stage
        of `run`, pool.LOOPS or a crew's)."""
        run.func_stage(w, self.num_envs, self.capacity, self.particle_block, self._stage_density, world)

    @ti.func
    def _stage_density(self, i_env, i_p, world: ti.template()):
        if i_p < world.num_active[i_env]:
            self.func_boundary_particle(world, i_env, i_p)
            self.func_lambda_particle(world.x, world.grid, i_env, i_p)

    @ti.func
    def func_delta(self, run: ti.template(), w, world: ti.template(), scorr_scale):
        """Every particle's correction into dx (Jacobi: from the positions as they are, moved by the caller
        afterwards)."""
        run.func_stage(w, self.num_envs, self.capacity, self.particle_block, self._stage_delta,
                       ti.static(_Delta(world, scorr_scale)))

    @ti.func
    def _stage_delta(self, i_env, i_p, arg: ti.template()):
        if i_p < arg.world.num_active[i_env]:
            self.dx[i_env, i_p] = self.func_delta_particle(arg.world.x, arg.world.grid, i_env, i_p, arg.scorr_scale)

    @ti.func
    def wall(self, d, n):
        """(density [kg/m^3], gradient [1/m]) of a flat wall at distance d with outward normal n."""
        rho = 0.0
        g = ti.Vector.zero(float, 3)
        if 0.0 <= d < self.h:
            u = d / self.table_step
            k = ti.min(ti.cast(ti.floor(u), ti.i32), self.table_size - 2)
            f = u - k
            rho = (1 - f) * self.rho_table[k] + f * self.rho_table[k + 1]
            g = ((1 - f) * self.grad_table[k] + f * self.grad_table[k + 1]) * n
        return rho, g

    @ti.func
    def func_boundary_particle(self, world: ti.template(), i_env, i_p):
        """The density and gradient that every wall of `world` within h adds at fluid particle i_p (the
        mug's part kept apart: its reaction goes to the mug). Flat walls: the floor, the stand, a box's
        sides, the mug's cavity (inner wall and bottom, for a particle inside it) or its solid, the
        bowl's likewise."""
        r_in, r_out, height, bottom = world.mug_dims
        xi = world.x[i_env, i_p]
        rho = 0.0
        grad = ti.Vector.zero(float, 3)
        grad_mug = ti.Vector.zero(float, 3)
        rho_mug = 0.0
        # the stand and the bowl only within reach of their axis (farther, both walls add 0)
        a = xi - world.bowl_pos[i_env]
        near_bowl = a[0] * a[0] + a[1] * a[1] < (world.bowl_reach + self.h) ** 2
        d, n = world.static_sdf(i_env, xi, 0)  # floor
        r_, g_ = self.wall(d, n)
        rho += r_
        grad += g_
        if near_bowl:  # stand
            d, n = world.static_sdf(i_env, xi, 1)
            r_, g_ = self.wall(d, n)
            rho += r_
            grad += g_
        if ti.static(world.has_box):
            if xi[2] < world.box_height and world.in_box_footprint(world.x_prev[i_env, i_p]):
                for ax in ti.static(range(2)):
                    e = ti.Vector([1.0 if ax == 0 else 0.0, 1.0 if ax == 1 else 0.0, 0.0])
                    r1, g1 = self.wall(xi[ax] - world.box_lo[ax], e)
                    r2, g2 = self.wall(world.box_hi[ax] - xi[ax], -e)
                    rho += r1 + r2
                    grad += g1 + g2
        if ti.static(world.has_mug):
            rot = world.mug_rot(i_env)
            local = world.to_mug(i_env, xi, rot)
            if world.side_mug[i_env, i_p] == 1 and local[2] < height:
                rho_l, e = sdf.radial(local)
                r1, g1 = self.wall(r_in - rho_l, rot @ (-e))
                r2, g2 = self.wall(local[2] - bottom, rot @ ti.Vector([0.0, 0.0, 1.0]))
                rho_mug += r1 + r2
                grad_mug += g1 + g2
            else:
                d, n = sdf.cup_sdf(local, r_in, r_out, height, bottom)
                r1, g1 = self.wall(d, rot @ n)
                rho_mug += r1
                grad_mug += g1
            rho += rho_mug
            grad += grad_mug
            self.boundary_grad_mug[i_env, i_p] = grad_mug
        if ti.static(world.has_bowl):
            if near_bowl:
                b_in, b_out, b_h, b_t, b_z, b_sr = world.bowl_dims
                q = xi - world.bowl_pos[i_env] - ti.Vector([0.0, 0.0, b_z])
                if world.side_bowl[i_env, i_p] == 1 and q[2] < b_h:
                    rho_l, e = sdf.radial(q)
                    r1, g1 = self.wall(b_in - rho_l, -e)
                    r2, g2 = self.wall(q[2] - b_t, ti.Vector([0.0, 0.0, 1.0]))
                    rho += r1 + r2
                    grad += g1 + g2
                else:
                    d, n = world.static_sdf(i_env, xi, 2)
                    r1, g1 = self.wall(d, n)
                    rho += r1
                    grad += g1
        self.boundary_rho[i_env, i_p] = rho
        self.boundary_rho_static[i_env, i_p] = rho - rho_mug
        self.boundary_grad[i_env, i_p] = grad

    def scorr_scale(self, dt: float, iteration: int) -> float:
        """The artificial pressure's scale in iteration `iteration` of a substep dt [s]: (dt / scorr_dt)^2
        in the first iteration, 0 in the others (k_corr = scorr_k / S0 times it)."""
        return (dt / self.params.scorr_dt) ** 2 if iteration == 0 else 0.0

    @ti.func
    def func_xsph(self, run: ti.template(), w, world: ti.template()):
        """XSPH viscosity (Eq. 17) on `world`'s particles: v_i += c sum_j (v_j - v_i) W_ij (m / rho_j), the
        sum running on over the static walls' virtual particles (at rest, density rho0: their share is
        -v_i rho_b / rho0, with the walls' own coefficient FluidParams.wall_viscosity; cf. Akinci et al.
        2012). Two stages: every change from the velocities as they are, then applied."""
        run.func_stage(w, self.num_envs, self.capacity, self.particle_block, self._stage_xsph, world)
        run.func_stage(w, self.num_envs, self.capacity, self.particle_block, self._stage_xsph_apply, world)

    @ti.func
    def _stage_xsph(self, i_env, i_p, world: ti.template()):
        h, m = self.h, self.mass
        x, v = ti.static(world.x, world.v)
        if i_p < world.num_active[i_env]:
            acc = ti.Vector.zero(float, 3)
            for k in range(world.grid.num_neighbours[i_env, i_p]):
                j = world.grid.neighbours[i_env, i_p, k]
                w = _poly6((x[i_env, i_p] - x[i_env, j]).norm_sqr(), h)
                acc += (v[i_env, j] - v[i_env, i_p]) * w * m / ti.max(self.density[i_env, j], 1e-6)
            self.dv[i_env, i_p] = self.params.xsph_c * acc - self.params.wall_viscosity * v[i_env, i_p] * (
                self.boundary_rho_static[i_env, i_p] / self.rho0)

    @ti.func
    def _stage_xsph_apply(self, i_env, i_p, world: ti.template()):
        if i_p < world.num_active[i_env]:
            world.v[i_env, i_p] += self.dv[i_env, i_p]
