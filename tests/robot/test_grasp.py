"""Grasp and lift by friction only: the scripted side grasp lifts the filled mug and carries it through
a 3 s hold, with proxy spheres and with PBF fluid; the same script with the fingers left open does
not lift it (nothing attaches the mug to the hand).

Envs: proxy world env 0 = closing hand, env 1 = open hand (the control); fluid world = closing hand.

Hold quality (bounds: slip of the mug in the palm < 5 mm over the 3 s hold, rotation in the palm
< 5 deg, tilt from vertical < 5 deg at the end). Measured: proxies slip 2.30 mm, rotation 1.14 deg,
tilt 3.4 deg, lifted 0.292 m; fluid 0.22 mm, 0.10 deg, 0.6 deg, 0.291 m (README). See docs/physics.md.
No depenetration cap, particle speed cap, PBF correction cap or dropped neighbour in either.
"""

from __future__ import annotations

import pytest

from dexpour_ti.physics.config import Liquid
from dexpour_ti.robot.scripted_grasp import hold_metrics, run_grasp

pytestmark = pytest.mark.slow  # (make test-fast leaves these out)


@pytest.fixture(scope="module")
def proxy_run():
    return run_grasp(Liquid.PROXY, [True, False])


@pytest.fixture(scope="module")
def fluid_run():
    return run_grasp(Liquid.FLUID, [True])


def _report(name, m):
    print(f"{name}: lifted {m['lift_m']:.3f} m, slip in the hold {m['slip_m'] * 1e3:.2f} mm, rotation in the palm "
          f"{m['rotation_in_palm_deg']:.2f} deg, tilt from vertical {m['tilt_deg']:.1f} deg, "
          f"particles lost {m['particles_lost']}")


def _report_contacts(name, run):
    print(f"{name}: deepest robot sphere in the mug {run.deepest[0] * 1e3:.2f} mm, clamps "
          f"{ {k: int(v[0]) for k, v in run.clamps.items()} }")


def _assert_unclamped(run):
    """No overlap deeper than one iteration resolves, no particle at the speed cap, no PBF correction
    capped, no neighbour dropped, over the whole grasp, lift and hold (the closing hand's env)."""
    for name in ("depenetration_caps", "speed_capped_particles", "pbf_capped_corrections", "neighbour_overflow"):
        assert run.clamps[name][0] == 0, name


def test_proxy_grasp_lifts_by_friction(proxy_run):
    m = hold_metrics(proxy_run, 0)
    _report("proxy grasp", m)
    _report_contacts("proxy grasp", proxy_run)
    assert m["lift_m"] > 0.25  # the palm rose 0.3 m; the mug came along
    assert m["particles_lost"] == 0
    assert m["slip_m"] < 5e-3
    assert m["rotation_in_palm_deg"] < 5.0
    assert m["tilt_deg"] < 5.0
    assert not proxy_run.world.blown_up_envs().any()
    assert proxy_run.deepest[0] < 1e-3  # no sphere sank a millimetre into the mug (no projection exists)
    _assert_unclamped(proxy_run)


def test_open_hand_does_not_lift(proxy_run):
    m = hold_metrics(proxy_run, 1)
    print(f"open hand: mug bottom at {m['lift_m']:.3f} m after the lift")
    assert m["lift_m"] < 0.05


def test_fluid_grasp_lifts_by_friction(fluid_run):
    m = hold_metrics(fluid_run, 0)
    _report("fluid grasp", m)
    _report_contacts("fluid grasp", fluid_run)
    assert m["lift_m"] > 0.25
    assert m["particles_lost"] == 0
    assert m["slip_m"] < 5e-3
    assert m["rotation_in_palm_deg"] < 5.0
    assert m["tilt_deg"] < 5.0
    assert fluid_run.deepest[0] < 1e-3
    _assert_unclamped(fluid_run)


def test_fingertips_report_touch_while_holding(proxy_run):
    touch = proxy_run.robot.touch()
    assert touch["fingertip_contact"][0, :3].all()  # index, middle, ring press on the mug
    assert (touch["fingertip_force"][0, :3] < 50.0).all()  # bounded by 0.5 N m drives, not by stiffness
    assert not touch["link_contact"][1].any()  # the open hand touches nothing at the end
