"""PBF validation against conservation laws and analytic references, in one world of 5 envs:

  env 0: hydrostatic column in a box           env 1: the mug filled to 70 %, standing still
  env 2: the filled mug carried by a prescribed motion (0.4 m up, 0.3 m sideways in 1.5 s, upright)
  env 3: the filled mug tilted by a prescribed motion above the bowl
  env 4: the same tilt with no bowl under it
"""

from __future__ import annotations

import numpy as np
import pytest

from dexpour_ti.physics import scene
from dexpour_ti.physics.accounting import LiquidAccounting, still_column
from dexpour_ti.physics.config import BowlGeometry, BoxContainer, Liquid, MugGeometry, WorldConfig
from dexpour_ti.physics.world import World

pytestmark = pytest.mark.slow  # (make test-fast leaves these out)

D = 0.01  # particle spacing [m]
NX, NZ = 8, 16  # column: NX x NX x NZ particles
BOX = BoxContainer(center_xy=(-0.6, 0.0), inner_size=(NX * D, NX * D), height=0.4)
MUG = MugGeometry()
FILL = 0.7
STEPS = 180  # 3 s
POUR_ORIGIN = np.array([0.36, 0.0, 0.52])  # mug frame origin while pouring [m]
FAR = (1.5, -1.5)  # where the bowl stands when it is not wanted


def _min_jerk(s):
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def mug_path(env: int, t: float):
    """Prescribed pose of the kinematic mug in env 2, 3, 4 at time t [s]."""
    if env == 2:
        s = _min_jerk(min(t / 1.5, 1.0))
        return np.array([0.5, 0.0, 0.0]) + s * np.array([0.0, 0.3, 0.4]), np.array([1.0, 0, 0, 0])
    angle = np.radians(135.0) * _min_jerk(min(t / 2.0, 1.0))
    return POUR_ORIGIN, scene.axis_angle_quat((0, 1, 0), angle)


@pytest.fixture(scope="module")
def run():
    cfg = WorldConfig(num_envs=5, max_particles=NX * NX * NZ, liquid=Liquid.FLUID, particle_spacing=D, mug=MUG,
                      bowl=BowlGeometry(), box=BOX)
    world = World(cfg)
    accounting = LiquidAccounting(world)
    column = scene.lattice_block((-0.6 - NX * D / 2, -NX * D / 2, 0.0), (-0.6 + NX * D / 2, NX * D / 2, NZ * D), D)
    cup = scene.fill_cup(MUG, FILL, D)
    pos = np.zeros((5, len(column), 3))
    counts = np.array([len(column)] + [len(cup)] * 4)
    pos[0] = column
    world.set_mug_pose([0], (0.5, 0.6, 0.0))
    world.set_bowl_position([0, 1, 2, 4], FAR)
    world.set_bowl_position([3], (0.5, 0.0))
    world.set_mug_pose([1], (0.5, 0.0, 0.0))
    pos[1, : len(cup)] = scene.mug_to_world(cup, (0.5, 0.0, 0.0))
    for env in (2, 3, 4):
        p, q = mug_path(env, 0.0)
        world.set_mug_pose([env], p, q, kinematic=True)
        pos[env, : len(cup)] = scene.mug_to_world(cup, p, q)
    world.set_particles(None, pos, counts=counts)
    dt = cfg.ctrl_dt
    out = {"force": [], "counts": [], "ke": [], "overflow": 0, "snapshots": []}
    for k in range(STEPS):
        for env in (2, 3, 4):
            world.set_mug_target([env], *mug_path(env, (k + 1) * dt))
        world.step()
        v = world.particle_velocities()
        out["force"].append(world.mug_static_contact_force()[1].copy())
        c = accounting.counts()
        out["counts"].append(np.stack([c["in_mug"], c["in_bowl"], c["spilled"], c["total"]], 1))
        out["ke"].append(0.5 * world.pbf.mass * (v[0] ** 2).sum())
        out["overflow"] = max(out["overflow"], int(world.neighbour_overflow().max()))
        if k % 45 == 44:  # the particles and bodies, for the independent count
            out["snapshots"].append((world.particle_positions(), world.num_active.to_numpy(), *world.mug_pose(),
                                     world.bowl_pos.to_numpy(), out["counts"][-1], c["centroid"]))
    out.update(world=world, cup_count=len(cup), column_count=len(column), force=np.array(out["force"]),
               counts=np.array(out["counts"]), ke=np.array(out["ke"]))
    return out


def test_no_env_blew_up_and_no_neighbour_overflowed(run):
    assert not run["world"].blown_up_envs().any()
    assert run["overflow"] == 0


def test_hydrostatic_column_density_height_and_settling(run):
    world = run["world"]
    n = run["column_count"]
    x = world.particle_positions()[0, :n]
    rho = world.densities()[0, :n] / world.pbf.rho0
    lo, hi = np.array(BOX.center_xy) - NX * D / 2, np.array(BOX.center_xy) + NX * D / 2
    col = still_column(x, rho, lo, hi, D, world.pbf.h)
    top, expected, interior, err = col["top"], col["expected"], col["interior"], np.abs(col["error"])
    print(f"hydrostatic: mean |rho/rho0-1| {err.mean():.4f}, max {err.max():.4f} over {interior.sum()} "
          f"interior particles; surface {top:.4f} m vs V/A {expected:.4f} m; KE {run['ke'][-1]:.2e} J")
    assert interior.sum() > 50
    assert err.mean() < 0.005 and err.max() < 0.015
    assert abs(top - expected) < 0.005 * expected  # rest_density_scale 1.02; at 1.0 it stands 1.6 % taller
    ke = run["ke"]
    assert ke[-30:].mean() < 0.2 * ke[:30].mean()  # decays towards zero


def test_weighing_the_filled_mug(run):
    world = run["world"]
    weight = (world.mug_mass + run["cup_count"] * world.pbf.mass) * 9.81
    fz = run["force"][-60:, 2].mean()  # the last second
    print(f"floor force {fz:.4f} N, weight {weight:.4f} N")
    assert abs(fz - weight) < 0.02 * weight


def test_still_mug_loses_no_particle(run):
    c = run["counts"][:, 1]
    assert np.all(c[:, 0] == run["cup_count"])


def test_carried_mug_loses_under_one_percent(run):
    c = run["counts"][-1, 2]
    print(f"carried mug: {c[0]} of {run['cup_count']} particles inside")
    assert c[0] >= 0.99 * run["cup_count"]


def test_pouring_into_the_bowl(run):
    c = run["counts"][-1, 3]
    print(f"pour: in mug {c[0]}, in bowl {c[1]}, spilled {c[2]} of {c[3]}")
    # water slips on the mug's walls (no Coulomb friction): at this tilt rate about a tenth of the first
    # gush jets past the bowl's far rim
    assert c[1] >= 0.85 * run["cup_count"]
    assert c[0] <= 0.05 * run["cup_count"]


def test_pouring_without_bowl_ends_on_the_floor(run):
    c = run["counts"][-1, 4]
    x = run["world"].particle_positions()[4, : run["cup_count"]]
    assert c[1] == 0 and c[0] <= 0.05 * run["cup_count"]
    assert np.mean(x[:, 2] < 0.05) > 0.9  # on the floor


def test_every_particle_is_kept_and_counted_where_it_is(run):
    """No particle appears or vanishes (the active counts stay the initial ones), every one is finite and
    inside the world, and the accounting's mug and bowl counts (and the liquid's centroid) agree with
    the particles' positions classified (averaged) here, in numpy, from the cavities' geometry."""
    world, bowl = run["world"], BowlGeometry()
    half = world.cfg.world_half_extent
    for x, active, mug_pos, mug_quat, bowl_pos, counts, centroid in run["snapshots"]:
        assert active.tolist() == [run["column_count"]] + [run["cup_count"]] * 4
        for env in range(5):
            p = x[env, : active[env]].astype(np.float64)
            assert np.allclose(centroid[env], p.mean(axis=0), rtol=0, atol=1e-6)  # the device's reading
            assert np.isfinite(p).all() and (np.abs(p[:, :2]) < half).all() and (p[:, 2] > -0.01).all()
            local = (p - mug_pos[env]) @ scene.quat_to_matrix(mug_quat[env])  # mug frame: R^T (p - origin)
            in_mug = (np.hypot(local[:, 0], local[:, 1]) < MUG.inner_radius) & (local[:, 2] >= MUG.bottom_thickness) \
                & (local[:, 2] <= MUG.height)
            q = p - bowl_pos[env] - [0.0, 0.0, bowl.bottom_z]
            in_bowl = ~in_mug & (np.hypot(q[:, 0], q[:, 1]) < bowl.inner_radius) & (q[:, 2] >= bowl.wall_thickness) \
                & (q[:, 2] <= bowl.height)
            # (float32 positions against float64 here: a particle exactly on a cavity's boundary could differ)
            assert abs(int(in_mug.sum()) - counts[env, 0]) <= 1 and abs(int(in_bowl.sum()) - counts[env, 1]) <= 1, env
    # and the pour moved the liquid from one place to the other: the count checks more than zeros
    assert run["snapshots"][-1][-2][3, 1] > 0.5 * run["cup_count"] and run["snapshots"][0][-2][1, 0] > 0
