"""The sphere collision model: coverage per link and fit quality, re-measured independently."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from dexpour_ti.robot import assets, constants


@pytest.fixture(scope="module")
def report():
    return {r["link"]: r for r in json.loads(assets.SPHERES_PATH.read_text())["fit_report"]}


def _count(model, link):
    return int(np.sum(model.sphere_link == model.link_index(link)))


def test_every_link_with_geometry_has_spheres(robot_model):
    for i in range(8):
        assert 3 <= _count(robot_model, f"panda_link{i}") <= 6  # coarse arm
    assert _count(robot_model, "palm_link") >= 8  # a patch on the palm
    for f in range(4):
        base = 4 * f
        for phalanx in (base + 1, base + 2, base + 3):
            assert _count(robot_model, f"link_{phalanx}.0") >= 2, phalanx
        assert _count(robot_model, f"link_{base + 3}.0_tip") == 1  # one fingertip sphere per finger
    for tip in constants.FINGERTIP_LINKS:
        i = robot_model.link_index(tip)
        r = robot_model.sphere_radius[robot_model.sphere_link == i][0]
        c = robot_model.sphere_center[robot_model.sphere_link == i][0]
        assert 0.009 < r < 0.015 and np.linalg.norm(c) < 0.004  # the 12 mm tip sphere of the Allegro


def test_fit_quality_bounds(report):
    for link, r in report.items():
        if link.endswith("_tip"):
            limit = 0.005
        elif link.startswith("link_"):
            limit = 0.015
        else:
            limit = 0.035  # arm links and palm: coarse
        assert r["hausdorff_m"] < limit, (link, r)
        assert r["gap_m"] <= r["hausdorff_m"] + 1e-12


@pytest.mark.parametrize("link", ["link_1.0", "link_3.0_tip", "panda_link4"])
def test_reported_gap_is_reproduced(robot_model, report, link):
    """Recompute the uncovered gap from fresh surface samples; it agrees with the report (±1 mm)."""
    mesh = trimesh.load(assets.resolve_uri(report[link]["mesh"]), force="mesh")
    pts, _ = trimesh.sample.sample_surface(mesh, 20000, seed=7)
    sel = robot_model.sphere_link == robot_model.link_index(link)
    c, r = robot_model.sphere_center[sel], robot_model.sphere_radius[sel]
    gap = max(0.0, (np.linalg.norm(pts[:, None] - c[None], axis=2) - r).min(axis=1).max())
    assert abs(gap - report[link]["gap_m"]) < 1e-3
