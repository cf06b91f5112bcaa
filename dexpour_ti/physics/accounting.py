"""Where the liquid is, per env: particles inside the mug's cavity, inside the bowl's, and elsewhere
(spilled), and the liquid's centroid. A reading of the world's particles and bodies, taken on the
device when asked (after a step) and read back as a few numbers per env, whatever the particle count;
the world itself keeps no tally, and the containers' cavities are this module's business, not the
solver's."""

import numpy as np
import taichi as ti

from dexpour_ti.physics.world import World


@ti.data_oriented
class LiquidAccounting:
    """Counts of `world`'s active particles by container. A particle inside both (impossible for a mug
    that stands clear of the bowl) counts for the mug."""

    def __init__(self, world: World) -> None:
        self.world = world
        B = world.num_envs
        self.in_mug = ti.field(ti.i32, shape=B)
        self.in_bowl = ti.field(ti.i32, shape=B)
        self.centroid = ti.Vector.field(3, ti.f32, shape=B)  # of the active particles [m]
        cfg = world.cfg
        self.has_mug, self.has_bowl = cfg.mug is not None, cfg.bowl is not None
        if self.has_mug:
            self.mug_cavity = (cfg.mug.inner_radius, cfg.mug.bottom_thickness, cfg.mug.height)
        else:
            self.mug_cavity = (0.0, 0.0, 0.0)
        if self.has_bowl:
            b = cfg.bowl
            self.bowl_cavity = (b.inner_radius, b.bottom_z, b.wall_thickness, b.height)
        else:
            self.bowl_cavity = (0.0, 0.0, 0.0, 0.0)

    @ti.kernel
    def _kernel_count(self):
        """A particle is in the mug inside its inner radius between its inner bottom and its rim (mug
        frame); in the bowl likewise, in the bowl's frame above its stand's foot."""
        r_in, bottom, height = self.mug_cavity
        b_in, b_z, b_t, b_h = self.bowl_cavity
        for i_env in range(self.world.num_envs):  # the centroid: summed in particle order (deterministic)
            self.in_mug[i_env] = 0
            self.in_bowl[i_env] = 0
            n = self.world.num_active[i_env]
            acc = ti.Vector.zero(ti.f64, 3)
            for i_p in range(n):
                acc += ti.cast(self.world.x[i_env, i_p], ti.f64)
            self.centroid[i_env] = ti.cast(acc / ti.max(n, 1), ti.f32)
        ti.loop_config(block_dim=self.world.particle_block)
        for i_env, i_p in ti.ndrange(self.world.num_envs, self.world.capacity):
            if i_p < self.world.num_active[i_env]:
                xi = self.world.x[i_env, i_p]
                in_mug = False
                if ti.static(self.has_mug):
                    q = self.world.to_mug_frame(i_env, xi)
                    if q[0] * q[0] + q[1] * q[1] < r_in * r_in and bottom <= q[2] <= height:
                        ti.atomic_add(self.in_mug[i_env], 1)
                        in_mug = True
                if ti.static(self.has_bowl) and not in_mug:  # a particle is counted once
                    q = xi - self.world.bowl_pos[i_env] - ti.Vector([0.0, 0.0, b_z])
                    if q[0] * q[0] + q[1] * q[1] < b_in**2 and b_t <= q[2] <= b_h:
                        ti.atomic_add(self.in_bowl[i_env], 1)

    def counts(self) -> dict[str, np.ndarray]:
        """Per env (num_envs,) ints: particles inside the mug, inside the bowl, elsewhere (spilled), all;
        and "centroid", (num_envs, 3): the active particles' mean position [m] (0 where none)."""
        self._kernel_count()
        n = self.world.num_active.to_numpy()
        in_mug, in_bowl = self.in_mug.to_numpy(), self.in_bowl.to_numpy()
        return {"in_mug": in_mug, "in_bowl": in_bowl, "spilled": n - in_mug - in_bowl, "total": n,
                "centroid": self.centroid.to_numpy()}


def still_column(x: np.ndarray, rho: np.ndarray, lo, hi, spacing: float, kernel_radius: float) -> dict:
    """A still column of particles `x` [n, 3] standing on z = 0 in a box whose inner walls span `lo`..`hi`
    (xy) [m], with densities `rho` [n] in units of rho0. Its height against V / A (rest volume d^3 a
    particle): the top layer's mean centre + d / 2 (`top`) and twice the mean height (`com_height`, blind
    to the surface's roughness); and rho - 1 of the interior, the particles farther than the kernel
    radius from the walls, the floor and the surface (`interior`, a mask)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    per_layer = int(round(np.prod(hi - lo) / spacing**2))
    z = np.sort(x[:, 2])
    top = float(z[-per_layer:].mean() + spacing / 2)
    expected = len(x) * spacing**3 / float(np.prod(hi - lo))
    h = kernel_radius
    interior = np.all((x[:, :2] > lo + h) & (x[:, :2] < hi - h), axis=1) & (x[:, 2] > h) & (x[:, 2] < top - h)
    return {"top": top, "com_height": float(2 * x[:, 2].mean()), "expected": expected, "interior": interior,
            "error": rho[interior] - 1.0, "bottom": float(z[:per_layer].mean())}
