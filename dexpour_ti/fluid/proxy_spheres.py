"""Proxy spheres (the paper's Approximated Proxy Abstraction): rigid spheres with contact and friction.

Sphere-sphere contact is a unilateral distance constraint |x_ij| >= 2r with positional Coulomb
friction (Macklin et al. 2014, "Unified Particle Physics", Eqs. 23-24): the relative tangential
displacement since the start of the substep is cancelled when it is below mu_s times the normal
correction (static) and reduced by mu_k times it otherwise (dynamic). Jacobi over contacts, with
each particle's summed correction scaled by min(1, omega / contact count) (UPP Sec. 4.2.1's
averaging with over-relaxation omega), so stacks converge without overshoot. Spheres do not rotate.
A pair's push-out undoes its approach over the substep and separates it at most `max_push` beyond
(the world's max_depenetration_speed x h): a sphere squeezed deep into another (by a finger, against
the mug's wall) resolves over substeps instead of leaving at the overlap over one substep (counted).
"""

import taichi as ti


@ti.func
def positional_friction(dp, n, dlam, mu_s, mu_k):
    """Friction correction (to add to the first body, w-weighted by the caller) for relative
    displacement dp over the substep, contact normal n and normal correction magnitude dlam >= 0."""
    dpt = dp - dp.dot(n) * n
    t = dpt.norm()
    corr = ti.Vector.zero(float, 3)
    if t > 1e-12:
        if t < mu_s * dlam:
            corr = -dpt
        else:
            corr = -dpt * ti.min(mu_k * dlam / t, 1.0)
    return corr


@ti.func
def bounded_depth(depth, separated, max_push):
    """(the part of an overlap `depth` [m] a push-out may resolve, 1 where the bound bit else 0): the
    push-out undoes the pair's approach over the substep and separates it at most `max_push` beyond
    (max_depenetration_speed x h; `separated`: the pair's move apart along the normal so far this
    substep), so a deep overlap resolves over substeps instead of throwing a body out of it."""
    allowed = ti.max(max_push - separated, 0.0)
    capped = 0
    if depth > allowed:
        capped = 1
    return ti.min(depth, allowed), capped


@ti.data_oriented
class ProxySphereSolver:
    """Contacts among proxy spheres of equal radius and mass in each env."""

    def __init__(self, num_envs: int, capacity: int, radius: float, mu_s: float, mu_k: float,
                 omega: float = 1.5) -> None:
        self.num_envs = num_envs
        self.capacity = max(capacity, 1)
        self.radius = radius
        self.mu_s = mu_s
        self.mu_k = mu_k
        self.omega = omega
        self.dx = ti.Vector.field(3, float, shape=(num_envs, self.capacity))
        self.capped = ti.field(ti.i32, shape=num_envs)  # pair-iterations whose push-out met max_push

    @ti.func
    def func_contacts_particle(self, x: ti.template(), x_prev: ti.template(), num_active: ti.template(),
                               grid: ti.template(), i_env, i_p, max_push):
        """Particle i_p's correction of one Jacobi iteration of sphere-sphere contact and friction, into
        dx (`World.solve_liquid` runs it over every particle; the per-env layout each env's in turn)."""
        d0 = 2.0 * self.radius
        if i_p < num_active[i_env]:
            acc = ti.Vector.zero(float, 3)
            count = 0
            xi = x[i_env, i_p]
            for k in range(grid.num_neighbours[i_env, i_p]):
                j = grid.neighbours[i_env, i_p, k]
                rij = xi - x[i_env, j]
                r = rij.norm()
                if 1e-9 < r < d0:
                    n = rij / r
                    dp = (xi - x_prev[i_env, i_p]) - (x[i_env, j] - x_prev[i_env, j])
                    depth, capped = bounded_depth(d0 - r, dp.dot(n), max_push)  # (the same for i and j)
                    if capped == 1 and i_p < j:
                        self.capped[i_env] += 1
                    dlam = 0.5 * depth  # equal masses: each sphere takes half
                    acc += dlam * n + 0.5 * positional_friction(dp, n, depth, self.mu_s, self.mu_k)
                    count += 1
            if count > 0:
                acc *= ti.min(1.0, self.omega / count)
            self.dx[i_env, i_p] = acc
