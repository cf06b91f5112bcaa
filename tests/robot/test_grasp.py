"""Grasp and lift by friction only: the scripted side grasp lifts the filled mug and carries it through
a 3 s hold, with proxy spheres and with PBF fluid; the same script with the fingers left open does
not lift it (nothing attaches the mug to the hand).

The hold is a distribution, not one number: a sub-millimetre change in where the mug stands (or in
the rounding of another CPU or compiler setting) decides whether the proxies' rattling turns the mug
a few degrees in the palm. So every closing hand is run at the mugs of PLACEMENT_OFFSETS (the script
follows its mug) and the bounds hold for the median and for the worst of them.

Envs: proxy world envs 0-7 = closing hand at OFFSETS, env 8 = open hand (the control); fluid world =
closing hand at the first four OFFSETS. Figures: README ("Grasp"); the bounds are below.
No depenetration cap, particle speed cap, PBF correction cap or dropped neighbour in any env.
"""

from __future__ import annotations

import numpy as np
import pytest

from dexpour_ti.physics.config import Liquid
from dexpour_ti.robot.energy import drive_work, mechanical_energy
from dexpour_ti.robot.scripted_grasp import GraspTimes, PLACEMENT_OFFSETS, hold_metrics, run_grasp

pytestmark = pytest.mark.slow  # (make test-fast leaves these out)

OFFSETS = list(PLACEMENT_OFFSETS)  # where each closing hand's mug stands relative to its nominal place
FLUID_OFFSETS = OFFSETS[:4]


@pytest.fixture(scope="module")
def proxy_audited():
    """The proxy run and its energy audit: per step, the total energy, the drives' work and the potential
    energy of the mug and its liquid, (steps, envs) each."""
    energy: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # per step: total, drives' work, mug + liquid PE

    def audit(k, world, robot):
        e = mechanical_energy(robot)
        energy.append((e["total"], drive_work(robot), e["mug_potential"] + e["liquid_potential"]))

    log = run_grasp(Liquid.PROXY, [True] * len(OFFSETS) + [False], mug_offsets=OFFSETS + [(0.0, 0.0)], callback=audit)
    return log, tuple(np.array(a) for a in zip(*energy))


@pytest.fixture(scope="module")
def proxy_run(proxy_audited):
    return proxy_audited[0]


@pytest.fixture(scope="module")
def fluid_run():
    return run_grasp(Liquid.FLUID, [True] * len(FLUID_OFFSETS), mug_offsets=FLUID_OFFSETS)


def _hold(name, run, envs) -> dict[str, np.ndarray]:
    """Hold metrics of `envs`, printed one line per env and as median / worst."""
    rows = [hold_metrics(run, e) for e in envs]
    for e, m in zip(envs, rows):
        print(f"{name} env {e}: lifted {m['lift_m']:.3f} m, slip in the hold {m['slip_m'] * 1e3:.2f} mm, rotation "
              f"in the palm {m['rotation_in_palm_deg']:.2f} deg, tilt {m['tilt_deg']:.1f} deg, "
              f"lost {m['particles_lost']}, deepest in the mug {run.deepest[e] * 1e3:.2f} mm")
    out = {k: np.array([m[k] for m in rows]) for k in rows[0]}
    print(f"{name}: median / worst slip {np.median(out['slip_m']) * 1e3:.2f} / {out['slip_m'].max() * 1e3:.2f} mm, "
          f"rotation {np.median(out['rotation_in_palm_deg']):.2f} / {out['rotation_in_palm_deg'].max():.2f} deg, "
          f"tilt {np.median(out['tilt_deg']):.1f} / {out['tilt_deg'].max():.1f} deg, "
          f"lift {np.median(out['lift_m']):.3f} / {out['lift_m'].min():.3f} m")
    return out


def _report_contacts(name, run, envs):
    print(f"{name}: clamps summed over envs {list(envs)}: "
          f"{ {k: int(np.asarray(v)[list(envs)].sum()) for k, v in run.clamps.items()} }")


def _assert_unclamped(run, envs):
    """No overlap deeper than one iteration resolves, no particle at the speed cap, no PBF correction
    capped, no neighbour dropped, over the whole grasp, lift and hold (the closing hands' envs)."""
    for name in ("depenetration_caps", "speed_capped_particles", "pbf_capped_corrections", "neighbour_overflow"):
        assert np.asarray(run.clamps[name])[list(envs)].max() == 0, name


def test_proxy_grasp_lifts_by_friction(proxy_run):
    envs = range(len(OFFSETS))
    m = _hold("proxy grasp", proxy_run, envs)
    _report_contacts("proxy grasp", proxy_run, envs)
    assert m["lift_m"].min() > 0.25  # the palm rose 0.3 m; every mug came along
    assert m["particles_lost"].max() == 0
    # median: the hold as it usually is; worst: the placement that slips most (measured 2.08 / 3.84 mm,
    # 0.67 / 1.86 deg, 1.2 / 2.2 deg: README, "The grasp"); the stops holding the thumb's post within
    # the iterations (not clamped after them) keep each placement's slip steady and small
    assert np.median(m["slip_m"]) < 3e-3 and m["slip_m"].max() < 6e-3
    assert np.median(m["rotation_in_palm_deg"]) < 1.5 and m["rotation_in_palm_deg"].max() < 3.0
    assert np.median(m["tilt_deg"]) < 2.5 and m["tilt_deg"].max() < 4.0
    assert not proxy_run.world.blown_up_envs().any()
    assert proxy_run.deepest[list(envs)].max() < 1e-3  # no sphere sank a millimetre into a mug (nothing projects)
    _assert_unclamped(proxy_run, envs)


def test_the_hold_gains_no_energy_beyond_the_drives_work(proxy_audited):
    """The energy audit of a grasp: over the 3 s hold (the targets still, the fingers squeezing at their
    effort limits) the mechanical energy of robot, mug and liquid never rises above its value at the
    hold's start plus the drives' work by more than 1 % of the potential energy the lift gave the mug
    and its liquid; nor over the whole episode (measured: never above it)."""
    log, (total, work, pe) = proxy_audited
    k0 = int(np.searchsorted(log.times, GraspTimes().lift[1] - 1e-9))
    envs = list(range(len(OFFSETS)))
    lifted = (pe[k0] - pe[0])[envs]
    hold = ((total[k0:] - total[k0]) - (work[k0:] - work[k0])).max(axis=0)[envs]
    whole = ((total - total[0]) - (work - work[0])).max(axis=0)[envs]
    print(f"hold: the lift gave {np.round(lifted, 3)} J; largest gain over the drives' work in the hold "
          f"{np.round(hold, 5)} J, over the episode {np.round(whole, 5)} J")
    assert lifted.min() > 1.0
    assert np.all(hold <= 0.01 * lifted) and np.all(whole <= 0.01 * lifted)


def test_open_hand_does_not_lift(proxy_run):
    m = hold_metrics(proxy_run, len(OFFSETS))
    print(f"open hand: mug bottom at {m['lift_m']:.3f} m after the lift")
    assert m["lift_m"] < 0.05


def test_fluid_grasp_lifts_by_friction(fluid_run):
    envs = range(len(FLUID_OFFSETS))
    m = _hold("fluid grasp", fluid_run, envs)
    _report_contacts("fluid grasp", fluid_run, envs)
    assert m["lift_m"].min() > 0.25
    assert m["particles_lost"].max() == 0
    # the fluid carries no rattle: every offset holds alike (measured 0.25-0.38 mm, <= 0.08 deg, <= 0.9 deg)
    assert m["slip_m"].max() < 1e-3
    assert m["rotation_in_palm_deg"].max() < 1.0
    assert m["tilt_deg"].max() < 3.0
    assert fluid_run.deepest[list(envs)].max() < 1e-3
    _assert_unclamped(fluid_run, envs)


def test_fingertips_report_touch_while_holding(proxy_run):
    touch = proxy_run.robot.touch()
    assert touch["fingertip_contact"][0, :3].all()  # index, middle, ring press on the mug
    assert (touch["fingertip_force"][0, :3] < 50.0).all()  # bounded by 0.5 N m drives, not by stiffness
    assert not touch["link_contact"][len(OFFSETS)].any()  # the open hand touches nothing at the end
