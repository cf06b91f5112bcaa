"""The composed URDF: loads in Pinocchio and yourdfpy, 23 DoF, resolvable meshes, matches its generator."""

from __future__ import annotations

import json
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin

from dexpour_ti.robot import assets, constants
from dexpour_ti.robot.model import load_urdf


def test_pinocchio_loads_23_revolute_dofs(pin_robot):
    model = pin_robot.model
    assert model.nq == model.nv == constants.DOF == 23
    names = [model.names[i] for i in range(1, model.njoints)]
    assert sorted(names) == sorted(constants.JOINT_NAMES)
    assert "panda_finger_joint1" not in names and "panda_finger_joint2" not in names


def test_yourdfpy_loads_with_meshes_and_same_joint_order():
    urdf = load_urdf(load_meshes=True)
    assert tuple(urdf.actuated_joint_names) == constants.JOINT_NAMES
    # every visual mesh was found and loaded (29 links carry a visual mesh)
    assert len(urdf.scene.geometry) >= 29
    for link in urdf.robot.links:
        for vis in link.visuals:
            if vis.geometry.mesh is not None:
                assert Path(assets.resolve_uri(vis.geometry.mesh.filename)).is_file()


def test_mesh_uris_are_package_relative():
    root = ET.parse(assets.URDF_PATH).getroot()
    uris = [m.get("filename") for m in root.iter("mesh")]
    assert uris and all(u.startswith("package://example-robot-data/robots/") for u in uris)


def test_allegro_is_mounted_on_the_panda_flange(pin_robot):
    model = pin_robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    flange = data.oMf[pin_robot.frame_id(constants.FLANGE_LINK)]
    palm = data.oMf[pin_robot.frame_id("palm_link")]
    rel = flange.inverse() * palm
    np.testing.assert_allclose(rel.translation, [0.0, 0.0, 0.095], atol=1e-9)
    np.testing.assert_allclose(rel.rotation, np.eye(3), atol=1e-9)


def test_collision_spheres_in_urdf_match_json(robot_model):
    root = ET.parse(assets.URDF_PATH).getroot()
    spheres = [(link.get("name"), c) for link in root.iter("link") for c in link.findall("collision")]
    assert len(spheres) == robot_model.num_spheres
    assert all(c.find("geometry/sphere") is not None for _, c in spheres)


def test_committed_urdf_is_what_the_generator_writes():
    """Guard against hand edits: recomposing from the committed sphere JSON gives the same URDF."""
    sys.path.insert(0, str(assets.ROBOTS_DIR))
    import generate

    data = json.loads(assets.SPHERES_PATH.read_text())
    spheres: dict[str, list] = {}
    for s in data["spheres"]:
        spheres.setdefault(s["link"], []).append((s["center_m"], s["radius_m"]))
    assert generate.urdf_text(spheres) == assets.URDF_PATH.read_text()
