"""`python -m dexpour_ti.robot --info` prints one JSON object with the documented keys."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from dexpour_ti.robot import constants, ik


def test_info_json():
    out = subprocess.run(
        [sys.executable, "-m", "dexpour_ti.robot", "--info"], capture_output=True, text=True, check=True, timeout=300
    )
    info = json.loads(out.stdout)  # stdout is exactly one JSON object (Taichi's banner goes to stderr)
    assert set(info) == {
        "dof",
        "joint_names",
        "num_links",
        "num_collision_spheres",
        "total_mass_kg",
        "home_fingertip_positions",
    }
    assert info["dof"] == 23 and info["joint_names"] == list(constants.JOINT_NAMES)
    assert info["num_links"] == 31
    assert info["num_collision_spheres"] >= 80
    tips = np.array(info["home_fingertip_positions"])
    assert tips.shape == (4, 3)
    ref = np.array([ik.frame_pose(constants.HOME_QPOS, link).translation for link in constants.FINGERTIP_LINKS])
    np.testing.assert_allclose(tips, ref, atol=1e-5)


def test_info_refuses_unknown_backend():
    out = subprocess.run(
        [sys.executable, "-m", "dexpour_ti.robot", "--info", "--backend", "taichi-metal"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode != 0 and "invalid choice: 'taichi-metal'" in out.stderr
