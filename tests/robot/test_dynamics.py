"""Joint-space dynamics in Taichi against Pinocchio: CRBA, RNEA, free motion vs ABA; PD drives."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from dexpour_ti.robot import assets, constants
from dexpour_ti.robot.dynamics import ArticulationDynamics

from .implicit import factor_error, implicit_system

REL_TOL = 1e-6


B = 8  # envs of the stepping tests' shared dynamics (one compile for all of them)


@pytest.fixture(scope="module")
def dyn100(robot_model):
    return ArticulationDynamics(robot_model, 100)


@pytest.fixture(scope="module")
def dyn(robot_model):
    """One ArticulationDynamics for the stepping tests: each sets every input it uses (state, targets,
    feed-forward, counters) and reads the envs it set up."""
    return ArticulationDynamics(robot_model, B)


def _home(n: int = B) -> np.ndarray:
    return np.broadcast_to(constants.HOME_QPOS, (n, constants.DOF)).copy()


@pytest.fixture(scope="module")
def states():
    rng = np.random.default_rng(7)
    q = rng.uniform(constants.POSITION_LOWER, constants.POSITION_UPPER, size=(100, constants.DOF))
    return q, rng.uniform(-2.0, 2.0, size=q.shape), rng.uniform(-5.0, 5.0, size=q.shape)


def _pin_v(pin_robot, v):
    out = np.zeros(pin_robot.model.nv)
    out[pin_robot.q_index] = v
    return out


def test_mass_matrix_matches_crba(dyn100, pin_robot, states):
    q, qd, _ = states
    dyn100.set_state(q, qd)
    M = dyn100.mass_matrix()
    data = pin_robot.model.createData()
    worst = 0.0
    for i in range(100):
        ref = pin.crba(pin_robot.model, data, pin_robot.to_pin(q[i]))
        ref = np.triu(ref) + np.triu(ref, 1).T
        ref = ref[np.ix_(pin_robot.q_index, pin_robot.q_index)]
        worst = max(worst, np.abs(M[i] - ref).max() / np.abs(ref).max())
    print(f"mass matrix: worst relative error {worst:.1e}")
    assert worst < REL_TOL
    assert np.allclose(M, np.transpose(M, (0, 2, 1)))


def test_bias_and_inverse_dynamics_match_rnea(dyn100, pin_robot, states):
    q, qd, qdd = states
    dyn100.set_state(q, qd)
    b = dyn100.bias_forces()
    tau = dyn100.inverse_dynamics(qdd)
    data = pin_robot.model.createData()
    worst_b = worst_tau = 0.0
    for i in range(100):
        qp, vp = pin_robot.to_pin(q[i]), _pin_v(pin_robot, qd[i])
        ref_b = pin.rnea(pin_robot.model, data, qp, vp, np.zeros_like(vp))[pin_robot.q_index]
        ref_t = pin.rnea(pin_robot.model, data, qp, vp, _pin_v(pin_robot, qdd[i]))[pin_robot.q_index]
        worst_b = max(worst_b, np.abs(b[i] - ref_b).max() / np.abs(ref_b).max())
        worst_tau = max(worst_tau, np.abs(tau[i] - ref_t).max() / np.abs(ref_t).max())
    print(f"bias forces: worst relative error {worst_b:.1e}; inverse dynamics {worst_tau:.1e}")
    assert worst_b < REL_TOL and worst_tau < REL_TOL


def test_free_motion_matches_integrated_aba(dyn, pin_robot):
    """0.5 s under gravity, zero torque, from random states: same semi-implicit Euler on both sides."""
    rng = np.random.default_rng(11)
    mid = (constants.POSITION_LOWER + constants.POSITION_UPPER) / 2
    half = (constants.POSITION_UPPER - constants.POSITION_LOWER) / 2
    q0 = mid + 0.5 * half * rng.uniform(-1, 1, size=(B, constants.DOF))
    v0 = rng.uniform(-0.5, 0.5, size=q0.shape)
    dyn.set_state(q0, v0)
    dyn.set_feedforward(np.zeros_like(q0))
    h, steps = 1.0 / 960.0, 480
    for _ in range(steps):
        dyn.step(h, drive=False, enforce_limits=False)
    q_t, _ = dyn.state()
    model = pin_robot.model.copy()
    model.armature = _pin_v(pin_robot, constants.ARMATURE)
    damping = _pin_v(pin_robot, constants.JOINT_DAMPING)
    data = model.createData()
    worst = 0.0
    for i in range(B):
        qp, vp = pin_robot.to_pin(q0[i]), _pin_v(pin_robot, v0[i])
        for _ in range(steps):
            vp = vp + h * pin.aba(model, data, qp, vp, -damping * vp)
            qp = qp + h * vp
        worst = max(worst, np.abs(qp[pin_robot.q_index] - q_t[i]).max())
    print(f"free motion over 0.5 s: worst joint error {worst:.1e} rad (max excursion {np.abs(q_t - q0).max():.2f} rad)")
    assert np.abs(q_t - q0).max() > 0.5  # it really moved
    assert worst < 1e-4


def test_every_link_inertia_is_physical_and_repairs_are_minimal(robot_model):
    original = {}
    for rel in ("panda_description/urdf/panda.urdf", "allegro_hand_description/urdf/allegro_right_hand.urdf"):
        for link in ET.parse(assets.erd_robot_file(rel)).getroot().iter("link"):
            el = link.find("inertial/inertia")
            if el is not None:
                v = {k: float(el.get(k, "0")) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
                original[link.get("name")] = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]],
                                                       [v["ixz"], v["iyz"], v["izz"]]])
    repaired = []
    for i, name in enumerate(robot_model.link_names):
        if robot_model.link_mass[i] == 0:
            continue
        w = np.linalg.eigvalsh(robot_model.link_inertia[i])
        assert w[0] > 0 and w[0] + w[1] >= w[2] * (1 - 1e-6), name
        w0 = np.linalg.eigvalsh(original[name])
        if w0[0] + w0[1] < w0[2]:
            repaired.append(name)
            excess = w0[2] - w0[0] - w0[1]
            np.testing.assert_allclose(w, w0 + np.array([1, 1, -1]) * excess / 3, rtol=1e-6)
        else:
            np.testing.assert_allclose(robot_model.link_inertia[i], original[name], atol=1e-12)
    assert repaired == ["link_3.0", "link_7.0", "link_11.0", "link_15.0"]


def test_gravity_compensation_holds_the_arm(dyn, pin_robot):
    """PD target = current pose, feed-forward = Pinocchio's gravity torque: the hand stays within 1 mm."""
    q0 = _home()
    dyn.set_state(q0)
    dyn.set_targets(q0)
    g = pin.computeGeneralizedGravity(pin_robot.model, pin_robot.model.createData(), pin_robot.to_pin(q0[0]))
    dyn.set_feedforward(np.broadcast_to(g[pin_robot.q_index], q0.shape).copy())
    dyn.kin._kernel_forward()
    start = dyn.kin.point_positions()[0].copy()
    worst = 0.0
    for _ in range(2 * 960):
        dyn.step(1.0 / 960.0)
        dyn.kin._kernel_forward()
        worst = max(worst, np.linalg.norm(dyn.kin.point_positions()[0] - start, axis=1).max())
    print(f"gravity compensation: fingertips and palm move at most {worst * 1e3:.4f} mm in 2 s")
    assert worst < 1e-3


def test_pd_step_response_matches_the_second_order_prediction(dyn):
    """A 0.2 rad step of panda_joint7 follows the damped 2nd-order response of its own inertia."""
    q0 = _home()
    dyn.set_state(q0)
    inertia = dyn.mass_matrix()[0, 6, 6] + constants.ARMATURE[6]
    g = dyn.gravity_torques()
    dyn.set_feedforward(g)
    target = q0.copy()
    target[:, 6] += 0.2
    dyn.set_targets(target)
    kp, kd = constants.STIFFNESS[6], constants.DAMPING[6] + constants.JOINT_DAMPING[6]
    h, n = 1.0 / 960.0, 480
    x = np.zeros(n)
    for k in range(n):
        dyn.step(h)
        x[k] = dyn.state()[0][0, 6] - q0[0, 6]
    # the same implicit Euler on the scalar model I x'' = kp (0.2 - x) - kd x'
    ref = np.zeros(n)
    xs = vs = 0.0
    for k in range(n):
        a = (kp * (0.2 - xs - h * vs) - kd * vs) / (inertia + h * kd + h * h * kp)
        vs += h * a
        xs += h * vs
        ref[k] = xs
    zeta = kd / (2 * np.sqrt(kp * inertia))
    print(f"joint 7 step: damping ratio {zeta:.2f}, worst deviation from the scalar model {np.abs(x - ref).max():.4f} rad")
    assert np.abs(x - ref).max() < 0.05 * 0.2
    assert x.max() <= 0.2 * (1 + 0.01)  # overdamped drive: no overshoot
    assert abs(x[-1] - 0.2) < 0.01


def test_effort_limits_bound_the_drive_torque(dyn):
    q0 = _home()
    dyn.set_state(q0)
    target = q0.copy()
    target[:, 7:] = constants.POSITION_UPPER[7:]  # close every finger fully: far beyond 0.5 N m of drive
    dyn.set_targets(target)
    dyn.set_feedforward(dyn.gravity_torques())
    for _ in range(50):
        dyn.step(1.0 / 960.0)
        applied = dyn.applied.to_numpy()[0]
        assert np.all(np.abs(applied[7:]) <= constants.ALLEGRO_EFFORT_LIMIT + 1e-9)
    assert np.abs(dyn.applied.to_numpy()[0, 7:]).max() == pytest.approx(constants.ALLEGRO_EFFORT_LIMIT)


def test_joint_limits_hold(dyn):
    q0 = _home()
    dyn.set_state(q0)
    dyn.set_targets(q0 + 10.0)  # clipped to the upper limits
    dyn.set_feedforward(np.zeros_like(q0))
    for _ in range(960):
        dyn.step(1.0 / 960.0)
    q, _ = dyn.state()
    assert np.all(q >= constants.POSITION_LOWER - 1e-9) and np.all(q <= constants.POSITION_UPPER + 1e-9)
    assert np.any(np.isclose(q[0], constants.POSITION_UPPER))


def test_velocity_limits_hold_and_are_counted(dyn):
    """A far target at full drive: every arm joint's speed stays within its limit, and the substeps the
    limit held are counted; a target at the current pose counts nothing."""
    q0 = _home()
    dyn.set_state(q0)
    target = q0.copy()
    target[0, :7] += 1.5  # env 0 swings its arm; the others hold still
    dyn.set_targets(target)
    dyn.set_feedforward(dyn.gravity_torques())
    dyn.velocity_clamped.fill(0)
    for _ in range(240):
        dyn.step(1.0 / 960.0)
        _, qd = dyn.state()
        assert np.all(np.abs(qd) <= constants.VELOCITY_LIMIT + 1e-12)
    counts = dyn.velocity_clamp_count()
    assert counts[0] > 0 and not counts[1:].any()


def test_a_kept_mass_matrix_is_factored_again_only_where_an_effort_limit_changes(dyn):
    """mass_matrix=False keeps M and A's factor; an env whose drives reach or leave an effort limit
    gets A factored again (of the kept M), once per change; in every env L L^T is the system the
    step solved."""
    q0 = _home()
    dyn.set_state(q0)
    dyn.set_feedforward(dyn.gravity_torques())
    target = q0.copy()
    target[:, 7:] = constants.POSITION_UPPER[7:]  # every finger closing at its effort limit
    dyn.set_targets(target)
    h = 1.0 / 960.0
    dyn.step(h)
    M0 = dyn.M.to_numpy()
    dyn.factorisations.fill(0)
    changes, pattern = np.zeros(B, int), dyn.factor_explicit.to_numpy()
    for k in range(8):
        if k == 4:  # env 1's fingers reach their targets: their drives leave the effort limit (only there)
            t = target.copy()
            t[1, 7:] = dyn.state()[0][1, 7:]
            dyn.set_targets(t)
        dyn.step(h, mass_matrix=False)
        now = dyn.factor_explicit.to_numpy()
        changes += now != pattern
        pattern = now
        err = factor_error(dyn.A.to_numpy(), implicit_system(M0, now, h))
        assert err < 1e-12, (k, err)
    assert np.array_equal(dyn.M.to_numpy(), M0)  # M kept while the joints moved
    assert not np.allclose(dyn.mass_matrix(), M0)
    assert changes[0] == 0 and changes[1] >= 1 and not changes[2:].any()
    assert dyn.factorisations.to_numpy().tolist() == changes.tolist()


def _pd_run(dyn, q0, targets, substeps: int, every: int, steps: int = 30) -> np.ndarray:
    """Joint positions after each of `steps` control steps of PD motion from rest at q0 with gravity
    feed-forward, M(q) and A's factor evaluated every `every` substeps; targets (2, B, 23), switched
    half way."""
    h = 1.0 / 60.0 / substeps
    dyn.set_state(q0)
    traj = []
    for step in range(steps):
        dyn.set_targets(targets[2 * step // steps])
        dyn.set_feedforward(dyn.gravity_torques())
        for k in range(substeps):
            dyn.step(h, mass_matrix=k % every == 0)
        traj.append(dyn.state()[0])
    return np.array(traj)


def test_mass_matrix_once_per_control_step_against_a_fine_step(dyn):
    """The coupled step evaluates M(q) and A's factor once per control step (16 substeps). PD motion
    towards random targets, 0.5 s, against the same drives at 64 substeps with M at every one (the
    dynamics the Pinocchio tests above check): within 20 % of the joint ranges (the task's motions)
    the kept M adds less than the 16-substep integration's own error on the arm and nothing
    measurable on the hand; the errors over the full ranges are printed. Envs 0-3: full ranges,
    4-7: 20 %."""
    rng = np.random.default_rng(3)
    q0 = np.broadcast_to(constants.HOME_QPOS, (8, constants.DOF)).copy()
    far = rng.uniform(constants.POSITION_LOWER, constants.POSITION_UPPER, size=(2, 4, constants.DOF))
    scale = np.repeat([1.0, 0.2], 4)[None, :, None]
    targets = q0 + scale * (np.concatenate([far, far], axis=1) - q0)
    assert dyn.num_envs == 8
    ref = _pd_run(dyn, q0, targets, 64, 1)
    every = np.abs(_pd_run(dyn, q0, targets, 16, 1) - ref)
    once = np.abs(_pd_run(dyn, q0, targets, 16, 16) - ref)
    arm = slice(0, constants.NUM_ARM_DOF)
    hand = slice(constants.NUM_ARM_DOF, constants.DOF)
    for name, envs in (("100 %", slice(0, 4)), ("20 %", slice(4, 8))):
        print(f"targets within {name} of the ranges: worst joint error against 64 substeps, "
              f"M every substep arm {every[:, envs, arm].max():.4f} / hand {every[:, envs, hand].max():.4f} rad, "
              f"M once per control step arm {once[:, envs, arm].max():.4f} / hand {once[:, envs, hand].max():.4f} rad")
    small = slice(4, 8)
    assert np.abs(ref[:, small] - q0[small]).max() > 0.3  # it really moved
    assert once[:, small, arm].max() < 2.0 * every[:, small, arm].max()
    assert once[:, small, hand].max() < 1.2 * every[:, small, hand].max()
