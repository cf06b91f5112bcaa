"""The PBF liquid behaves as water in free-surface flow: the collapse of a water column against Martin &
Moyce's experiment at 1 cm and 0.5 cm spacing, results that converge as the constraint iterations grow,
energy that never rises in a sloshing box, and walls without Coulomb friction.

Reference: J. C. Martin and W. J. Moyce (1952), "An experimental study of the collapse of liquid columns
on a rigid horizontal plane", Phil. Trans. R. Soc. Lond. A 244, 312-324, Fig. 3: a column of width a and
height 2a (n^2 = 2, a = 2.25 in); the surge front's distance from the back wall Z = x / a at
T = t sqrt(2 g / a). The shallow-water (Ritter) front Z = 1 + 2 T bounds it from above (inviscid, no
vertical structure).
"""

from __future__ import annotations

import numpy as np
import pytest

from dexpour_ti.physics import scene
from dexpour_ti.physics.config import BoxContainer, FluidParams, Liquid, WorldConfig
from dexpour_ti.physics.world import World

pytestmark = pytest.mark.slow  # (make test-fast leaves these out)

G = 9.81
A = 0.1  # column width a [m] (height 2a)
LENGTH = 0.5  # the tank [m]: the front meets the far wall at Z = 5
CTRL_HZ = 240  # 4 substeps per control step: the default 1/960 s substep, sampled finely in time
MM_T = np.array([0.832, 1.219, 1.997, 2.547, 3.345])  # Martin & Moyce 1952, Fig. 3, n^2 = 2, a = 2.25 in
MM_Z = np.array([1.217, 1.474, 2.292, 2.995, 4.134])


def collapse(spacing: float, seconds: float, iterations: int = 4) -> dict:
    """A column a x 2a in a slab tank (4 particles or 4 cm wide, frictionless side walls): the front Z(T)
    and the liquid's total energy E(t) = sum (m v^2 / 2 + m g z) at every control step."""
    width = max(4 * spacing, 0.04)
    box = BoxContainer(center_xy=(LENGTH / 2, 0.0), inner_size=(LENGTH, width), height=0.5)
    column = scene.lattice_block((0.0, -width / 2, 0.0), (A, width / 2, 2 * A), spacing)
    cfg = WorldConfig(num_envs=1, max_particles=len(column), liquid=Liquid.FLUID, particle_spacing=spacing,
                      mug=None, box=box, ctrl_dt=1.0 / CTRL_HZ, substeps=4, fluid=FluidParams(iterations=iterations))
    world = World(cfg)
    world.set_particles(None, column[None])
    m = world.pbf.mass

    def energy() -> float:
        x, v = world.particle_positions()[0].astype(np.float64), world.particle_velocities()[0].astype(np.float64)
        return float(0.5 * m * (v**2).sum() + m * G * x[:, 2].sum())

    def front() -> float:  # the liquid's edge: the foremost particle's centre + half a spacing
        return (float(world.particle_positions()[0, :, 0].max()) + spacing / 2) / A

    t, z, e = [0.0], [front()], [energy()]
    for k in range(round(seconds * CTRL_HZ)):
        world.step()
        t.append((k + 1) / CTRL_HZ * np.sqrt(2 * G / A))
        z.append(front())
        e.append(energy())
    assert not world.blown_up_envs().any()
    return {"T": np.array(t), "Z": np.array(z), "E": np.array(e)}


@pytest.fixture(scope="module")
def runs() -> dict:
    return {"1cm": collapse(0.01, 0.45), "1cm_12it": collapse(0.01, 0.25, iterations=12),
            "05cm": collapse(0.005, 0.25)}


@pytest.mark.parametrize("name", ["1cm", "05cm"])
def test_column_collapse_follows_martin_and_moyce(runs, name):
    """The front neither lags the experiment by more than 5 % nor leads it by more than 15 % (the
    experiment's gate took time to open, and its a was smaller than ours: Martin & Moyce's fronts
    ran faster as a grew) at every tabulated time up to Z = 4, and stays behind the inviscid bound."""
    r = runs[name]
    z = np.interp(MM_T, r["T"], r["Z"])
    rel = z / MM_Z - 1
    print(f"{name}: Z {np.round(z, 3)} vs Martin & Moyce {MM_Z} ({np.round(100 * rel, 1)} %)")
    assert rel.min() > -0.05 and rel.max() < 0.15
    early = (r["T"] > 0) & (r["T"] < 3.5)
    assert np.all(r["Z"][early] < 1 + 2 * r["T"][early])


def test_more_iterations_converge(runs):
    """12 constraint iterations instead of 4 move the front by under 2 % (an artificial pressure applied
    in every iteration slowed it by 5-9 % there)."""
    a, b = runs["1cm"], runs["1cm_12it"]
    t = np.linspace(1.0, 3.3, 12)
    za, zb = np.interp(t, a["T"], a["Z"]), np.interp(t, b["T"], b["Z"])
    print(f"front, 4 vs 12 iterations: max |dZ| / Z {np.max(np.abs(zb / za - 1)):.4f}")
    assert np.max(np.abs(zb / za - 1)) < 0.02


@pytest.mark.parametrize("name", ["1cm", "1cm_12it"])
def test_energy_never_rises_in_the_sloshing_tank(runs, name):
    """From the end of the first control step (where the lattice settles against the tank's edges, by
    under 0.05 % of E), through the collapse and the wave's impact on the far wall, the liquid's total
    energy never exceeds its value then."""
    e = runs[name]["E"]
    e0, e1 = e[0], e[1]
    print(f"{name}: E(1 step) - E0 = {(e1 - e0) / e0:+.2e} E0, max later {(e[2:].max() - e1) / e0:+.2e} E0, "
          f"at the end {(e[-1] - e0) / e0:+.3f} E0")
    assert e1 - e0 < 5e-4 * e0
    assert e[2:].max() <= e1
    assert e[-1] < 0.9 * e0  # and the flow does lose energy (it could otherwise pass by standing still)


def test_water_slips_on_the_floor():
    """A particle sliding on the floor keeps its speed but for the walls' XSPH viscosity: no Coulomb
    friction, which would stop it (mu g = 0.98 m/s^2 at particle_friction 0.1) within the second."""
    cfg = WorldConfig(num_envs=2, max_particles=1, liquid=Liquid.FLUID, particle_spacing=0.01, mug=None)
    assert cfg.particle_friction == 0.0
    world = World(cfg)
    world.set_particles(None, np.array([[[0.0, 0.0, 0.005]], [[0.0, 0.0, 0.005]]]),
                        velocities=np.array([[[1.0, 0.0, 0.0]], [[0.0, 0.0, 0.0]]]))
    for _ in range(30):  # 0.5 s
        world.step()
    v = world.particle_velocities()[:, 0]
    # the walls' viscosity: v' = -c (rho_b / rho0) v per substep, rho_b of a particle touching the floor
    table = world.pbf.rho_table.to_numpy()
    rho_b = float(np.interp(0.005, np.arange(world.pbf.table_size) * world.pbf.table_step, table))
    expected = (1.0 - cfg.fluid.wall_viscosity * rho_b / world.pbf.rho0) ** (30 * cfg.substeps)
    print(f"sliding particle: {v[0, 0]:.4f} m/s after 0.5 s (viscous decay alone: {expected:.4f})")
    assert abs(v[0, 0] - expected) < 0.01 and abs(v[0, 2]) < 1e-3
    assert np.abs(v[1]).max() < 1e-3  # one at rest stays at rest


def test_spilled_water_stops_at_the_room_walls():
    """Water sliding on the frictionless floor reaches the room's walls (world_half_extent, here 0.2 m)
    and stops there: the env is not flagged as blown up, the particles stay inside, and each one against a
    wall is counted; the particle at rest is not."""
    half = 0.2
    cfg = WorldConfig(num_envs=2, max_particles=3, liquid=Liquid.FLUID, particle_spacing=0.01, mug=None,
                      world_half_extent=half)
    world = World(cfg)
    start = np.array([[0.0, -0.06, 0.005], [0.0, 0.0, 0.005], [0.0, 0.06, 0.005]])
    vel = np.array([[[2.0, 0.0, 0.0], [-1.5, 1.5, 0.0], [0.0, 2.0, 0.0]], [[0.0, 0.0, 0.0]] * 3])
    world.set_particles(None, np.stack([start, start]), velocities=vel)
    for _ in range(30):  # 0.5 s: at 2 m/s, less the walls' viscosity, 0.7 m of travel
        world.step()
        assert not world.blown_up_envs().any()
    x, v = world.particle_positions(), world.particle_velocities()
    inner = half - cfg.particle_radius
    assert np.abs(x[0, :, :2]).max() <= inner + 1e-6
    assert abs(x[0, 0, 0] - inner) < 1e-5 and abs(x[0, 1, 0] + inner) < 1e-5 and abs(x[0, 2, 1] - inner) < 1e-5
    assert abs(x[0, 1, 1] - inner) < 1e-5  # the diagonal one in the corner
    assert abs(v[0, 0, 0]) < 1e-3 and abs(v[0, 2, 1]) < 1e-3  # no speed into a wall
    assert world.clamp_counts()["room_wall_particles"].tolist() == [3, 0]
