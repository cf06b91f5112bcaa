"""Batched Taichi FK and point Jacobians against Pinocchio (the reference)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dexpour_ti.robot import constants

FK_POS_TOL = 1e-5  # [m]
FK_ROT_TOL = 1e-5  # [rad]
JAC_TOL = 1e-5


def _pin_reference(pin_robot, q):
    model = pin_robot.model
    data = model.createData()
    qp = pin_robot.to_pin(q)
    pin.forwardKinematics(model, data, qp)
    pin.updateFramePlacements(model, data)
    pin.computeJointJacobians(model, data, qp)
    return model, data


def test_link_poses_match_pinocchio(kin200, robot_model, pin_robot, random_q):
    kin200.forward(random_q)
    pos, rot = kin200.link_positions(), kin200.link_rotations()
    worst_pos = worst_rot = 0.0
    for b, q in enumerate(random_q):
        model, data = _pin_reference(pin_robot, q)
        for i_l, name in enumerate(robot_model.link_names):
            ref = data.oMf[pin_robot.frame_id(name)]
            worst_pos = max(worst_pos, np.abs(ref.translation - pos[b, i_l]).max())
            worst_rot = max(worst_rot, np.linalg.norm(pin.log3(ref.rotation.T @ rot[b, i_l].astype(float))))
    print(f"worst FK error: position {worst_pos:.2e} m, orientation {worst_rot:.2e} rad")
    assert worst_pos < FK_POS_TOL
    assert worst_rot < FK_ROT_TOL


def test_point_jacobians_match_pinocchio(kin200, pin_robot, random_q):
    kin200.forward(random_q, jacobian=True)
    jac, pts = kin200.jacobians(), kin200.point_positions()
    assert jac.shape == (200, 5, 6, constants.DOF)
    worst = worst_pt = 0.0
    for b, q in enumerate(random_q):
        model, data = _pin_reference(pin_robot, q)
        for i_p, name in enumerate(kin200.point_names):
            fid = pin_robot.frame_id(name)
            ref = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:, pin_robot.q_index]
            worst = max(worst, np.abs(ref - jac[b, i_p]).max())
            worst_pt = max(worst_pt, np.abs(data.oMf[fid].translation - pts[b, i_p]).max())
    print(f"worst Jacobian error {worst:.2e}, point position error {worst_pt:.2e} m")
    assert worst < JAC_TOL
    assert worst_pt < FK_POS_TOL


def test_jacobian_is_the_derivative_of_fk(kin200, random_q):
    """Independent of Pinocchio: central differences of the Taichi point positions."""
    from dexpour_ti.robot.kinematics import BatchedKinematics
    from dexpour_ti.robot.model import load_model
    import taichi as ti

    kin = BatchedKinematics(load_model(), 2, dtype=ti.f64)
    q = random_q[:2].copy()
    q = np.clip(q, constants.POSITION_LOWER + 1e-3, constants.POSITION_UPPER - 1e-3)
    kin.forward(q, jacobian=True)
    jac = kin.jacobians()
    h = 1e-6
    for j in (0, 3, 6, 9, 21):
        dq = np.zeros_like(q)
        dq[:, j] = h
        kin.forward(q + dq)
        plus = kin.point_positions()
        kin.forward(q - dq)
        minus = kin.point_positions()
        np.testing.assert_allclose((plus - minus) / (2 * h), jac[:, :, :3, j], atol=1e-6)


def test_sphere_centres_match_pinocchio_collision_model(kin200, pin_robot, random_q):
    from dexpour_ti.robot import assets

    geom = pin.buildGeomFromUrdf(
        pin_robot.model, str(assets.URDF_PATH), pin.COLLISION, package_dirs=[str(assets.erd_share_dir())]
    )
    assert geom.ngeoms == kin200.num_spheres
    kin200.forward(random_q)
    centres = kin200.sphere_positions()
    # Pinocchio names geometry objects <link>_<k>, k counting a link's collision elements in file order
    names, count = [], {}
    for i_l in kin200.model.sphere_link:
        link = kin200.model.link_names[i_l]
        names.append(f"{link}_{count.get(link, 0)}")
        count[link] = count.get(link, 0) + 1
    order = [geom.getGeometryId(n) for n in names]
    for b in range(0, 200, 20):
        model, data = _pin_reference(pin_robot, random_q[b])
        gdata = pin.GeometryData(geom)
        pin.updateGeometryPlacements(model, data, geom, gdata)
        ref = np.array([gdata.oMg[i].translation for i in order])
        np.testing.assert_allclose(centres[b], ref, atol=FK_POS_TOL)


@pytest.mark.parametrize(
    "q, message",
    [
        (np.zeros((3, constants.DOF)), "shape"),
        (np.zeros((200, 22)), "shape"),
        (np.full((200, constants.DOF), np.nan), "non-finite"),
    ],
)
def test_bad_configuration_arrays_are_refused(kin200, q, message):
    with pytest.raises(ValueError, match=message):
        kin200.forward(q)


def test_values_outside_joint_limits_are_refused(kin200, random_q):
    q = random_q.copy()
    q[7, 3] = 0.5  # panda_joint4 must stay below -0.0698
    with pytest.raises(ValueError, match="panda_joint4.*outside its limits"):
        kin200.forward(q)
    kin200.forward(q, check_limits=False)  # allowed when explicitly asked for
