"""Reward terms and gates of Section III-A against hand-computed values on constructed states."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dexpour_ti.task import metrics, rewards
from dexpour_ti.task.config import (ABLATIONS, DEFAULT_WEIGHTS, MOTION_TERMS, STAGE_TERMS, TERM_NAMES, RewardShape,
                                    TaskConfig, ablation)

CFG = TaskConfig()
H, R = 0.18, 0.042


def state(**kw) -> rewards.RewardState:
    """One env: mug upright at (0.55, 0, 0), palm 5 cm from its centre, open hand, bowl rim at (0.82, 0, 0.4),
    rho's pour point 0.18 m above it."""
    base = dict(
        palm=np.array([[0.50, 0.0, 0.09]]),
        tips=np.array([[[0.55, -0.10, 0.14], [0.55, -0.10, 0.09], [0.55, -0.10, 0.04], [0.55, 0.10, 0.09]]]),
        mug_pos=np.array([[0.55, 0.0, 0.0]]), mug_axis=np.array([[0.0, 0.0, 1.0]]),
        mug_vel=np.array([[0.1, 0.0, 0.2]]), mug_omega=np.array([[0.0, 3.0, 0.0]]), mug_acc=np.array([[1.0, 2.0, 2.0]]),
        container=np.array([[0.82, 0.0, 0.40]]), pour_point=np.array([[0.82, 0.0, 0.58]]), finger_touch=np.array([[False] * 4]), link_contacts=np.array([0]),
        in_bowl_fraction=np.array([0.25]), mug_radius=R, mug_height=H)
    base.update(kw)
    return rewards.RewardState(**base)


def test_approach_terms():
    s = state()
    assert rewards.p_hand_cup_dist(s, CFG)[0] == pytest.approx(-0.05)
    hand_z = (0.09 + 0.14 + 0.09 + 0.04 + 0.09) / 5
    assert rewards.p_height_dist(s, CFG)[0] == pytest.approx(-abs(hand_z - 0.09))
    assert rewards.p_inter_finger(s, CFG)[0] == 0.0  # thumb 0.2 m from the fingers: open, free
    closed = state(tips=np.array([[[0.5, 0.0, 0.10], [0.5, 0.0, 0.09], [0.5, 0.0, 0.08], [0.5, 0.02, 0.09]]]))
    d = np.mean([math.hypot(0.02, 0.01), 0.02, math.hypot(0.02, 0.01)])
    assert rewards.p_inter_finger(closed, CFG)[0] == pytest.approx(-(0.08 - d))


def test_grasp_terms():
    s = state(finger_touch=np.array([[True, True, True, False]]), link_contacts=np.array([5]))
    assert rewards.r_hand_cup_dist(s, CFG)[0] == pytest.approx(math.exp(-10 * 0.05))
    gap = 0.10 - R  # every fingertip 10 cm from the axis, within the mug's height
    assert rewards.r_finger_cup_dist(s, CFG)[0] == pytest.approx(math.exp(-20 * gap))
    assert rewards.r_contact(s, CFG)[0] == 5.0
    assert rewards.r_grasp(s, CFG)[0] == 0.0
    assert rewards.r_grasp(state(finger_touch=np.array([[True] * 4])), CFG)[0] == 1.0


def test_transport_and_pour_terms():
    s = state(mug_pos=np.array([[0.55, 0.0, 0.7]]))
    assert rewards.r_lift(s, CFG)[0] == pytest.approx(0.4)  # capped at the lift that clears the bowl's rim
    assert rewards.r_lift(state(mug_pos=np.array([[0.55, 0.0, 0.2]])), CFG)[0] == pytest.approx(0.2)
    d = math.dist((0.55, 0.0, 0.18), (0.82, 0.0, 0.58))  # opening to the pour point (the default target)
    assert rewards.r_cup_dist(state(), CFG)[0] == pytest.approx(math.exp(-2 * d))
    d_rim = math.dist((0.55, 0.0, 0.18), (0.82, 0.0, 0.40))  # to the bowl's rim centre (Eq. 1 as written)
    rim_cfg = TaskConfig(shape=RewardShape(cup_dist_target="container"))
    assert rewards.r_cup_dist(state(), rim_cfg)[0] == pytest.approx(math.exp(-2 * d_rim))
    with pytest.raises(ValueError, match="cup_dist_target"):
        RewardShape(cup_dist_target="bowl")
    # rho looks at the pour point: an opening 0.1 m from it is in, the same 0.1 m from the rim is not
    near_point = state(mug_pos=np.array([[0.72, 0.0, 0.40]]), palm=np.array([[0.67, 0.0, 0.49]]),
                       finger_touch=np.array([[True] * 4]))
    assert rewards.dist_cup_pour_point(near_point)[0] == pytest.approx(0.1)
    assert rewards.gates(near_point, CFG)["rho"][0]
    c = math.cos(math.radians(45))
    tilted = state(mug_axis=np.array([[c, 0.0, c]]))
    assert rewards.p_tilt(tilted, CFG)[0] == pytest.approx(-(1 - c))
    assert rewards.r_tilt(tilted, CFG)[0] == pytest.approx(1.0)  # the peak
    assert rewards.r_tilt(state(), CFG)[0] == pytest.approx(math.exp(-(45 / 20) ** 2))
    side = state(mug_axis=np.array([[1.0, 0.0, 0.0]]), container=np.array([[1.0, 0.0, 0.0]]), mug_pos=np.array([[0.5, 0, 0]]))
    assert rewards.r_align(side, CFG)[0] == pytest.approx(1.0)  # points at the container
    away = state(mug_axis=np.array([[-1.0, 0.0, 0.0]]), container=np.array([[1.0, 0.0, 0.0]]), mug_pos=np.array([[0.5, 0, 0]]))
    assert rewards.r_align(away, CFG)[0] == pytest.approx(0.0)
    assert rewards.p_cup_lin_acc(s, CFG)[0] == pytest.approx(-9.0)
    assert rewards.p_cup_lin_vel(s, CFG)[0] == pytest.approx(-0.05)
    assert rewards.p_cup_ang_vel(s, CFG)[0] == pytest.approx(-9.0)
    assert rewards.r_goal(s, CFG)[0] == 0.25


def test_r_lift_measures_the_centre_so_a_turn_about_it_costs_nothing():
    """r_lift reads how far the mug's centre rose: the same centre 0.3 m up pays the same upright, tilted
    45 deg or 130 deg (the pour) about it, while the lowest point drops by up to 6 cm; a mug on the
    floor upright, lying or upside down earns nothing."""
    centre = np.array([0.55, 0.0, 0.3 + H / 2])
    paid = []
    for deg in (0.0, 45.0, 130.0):
        a = math.radians(deg)
        axis = np.array([math.sin(a), 0.0, math.cos(a)])
        s = state(mug_pos=(centre - H / 2 * axis)[None], mug_axis=axis[None])
        paid.append(rewards.r_lift(s, CFG)[0])
        assert rewards.lift_height(s)[0] == pytest.approx(0.3)
    assert paid == pytest.approx([0.3] * 3)
    for pos, axis in (((0.55, 0.0, 0.0), (0.0, 0.0, 1.0)), ((0.55, 0.0, R), (1.0, 0.0, 0.0)),
                      ((0.55, 0.0, H), (0.0, 0.0, -1.0))):
        assert rewards.r_lift(state(mug_pos=np.array([pos]), mug_axis=np.array([axis])), CFG)[0] == 0.0


def test_lift_height_is_how_far_the_mug_was_raised():
    """The lift gate's height is the mug's lowest point above the floor: a mug resting on the floor upside
    down (its bottom 0.18 m up) or lying on its side has been raised by nothing, so neither passes the
    lift gate, touched by four fingers or not; a tilted mug in the air is as high as its lowest rim point."""
    hold = dict(finger_touch=np.array([[True] * 4]))
    upside_down = state(mug_pos=np.array([[0.55, 0.0, H]]), mug_axis=np.array([[0.0, 0.0, -1.0]]),
                        palm=np.array([[0.50, 0.0, 0.09]]), **hold)
    lying = state(mug_pos=np.array([[0.55, 0.0, R]]), mug_axis=np.array([[1.0, 0.0, 0.0]]),
                  palm=np.array([[0.64, -0.05, R]]), **hold)
    for s in (upside_down, lying):
        assert rewards.cup_height(s)[0] == pytest.approx(0.0, abs=1e-12)
        g = rewards.gates(s, CFG)
        assert g["lambda"][0] and not g["mu"][0] and not g["v"][0]  # touched, but lying there: not grasped
    a = math.radians(30.0)
    tilted = state(mug_pos=np.array([[0.55, 0.0, 0.3]]), mug_axis=np.array([[math.sin(a), 0.0, math.cos(a)]]))
    assert rewards.cup_height(tilted)[0] == pytest.approx(0.3 - R * math.sin(a))
    tipped = state(mug_pos=np.array([[0.55, 0.0, 0.3]]), mug_axis=np.array([[math.sin(3 * a), 0.0, math.cos(3 * a)]]))
    assert rewards.cup_height(tipped)[0] == pytest.approx(0.3 + H * math.cos(3 * a) - R * math.sin(3 * a))


def test_grasp_success_needs_the_mug_upright_off_the_floor():
    """Grasp success (Section V-B): four fingers on a mug that is off the floor and upright. A mug lying
    on the floor under four fingers is not grasped (its bottom centre is a radius above the floor), nor is
    one held on its side in the air; the same hand on an upright mug 5 cm up is."""
    side = np.array([[1.0, 0.0, 0.0]])
    four = np.array([[True] * 4])
    cases = {"lying on the floor": state(mug_pos=np.array([[0.55, 0.0, R]]), mug_axis=side, finger_touch=four),
             "on its side in the air": state(mug_pos=np.array([[0.55, 0.0, 0.2]]), mug_axis=side, finger_touch=four),
             "upright, 5 cm up": state(mug_pos=np.array([[0.55, 0.0, 0.05]]), finger_touch=four)}
    got = {}
    for name, s in cases.items():
        tracker = metrics.EpisodeTracker(1, list(TERM_NAMES))
        tracker.update(rewards.compute(s, CFG), s, np.zeros(1), np.zeros(1), np.zeros(1, bool))
        got[name] = bool(tracker.episode_info(np.array([0]))["grasp_success"][0])
    assert got == {"lying on the floor": False, "on its side in the air": False, "upright, 5 cm up": True}


def test_gates_fire_in_order():
    far = state(palm=np.array([[0.3, 0.0, 0.09]]), finger_touch=np.array([[True] * 4]), mug_pos=np.array([[0.55, 0, 0.3]]))
    g = rewards.gates(far, CFG)  # lifted and held, but the palm is 0.25 m away: nothing fires
    assert not any(v[0] for v in g.values())
    near = state()
    g = rewards.gates(near, CFG)
    assert g["lambda"][0] and not g["mu"][0]
    # lifted high near the bowl but only 3 fingers: v and rho stay off (each needs the ones before)
    up = state(palm=np.array([[0.76, 0.0, 0.49]]), mug_pos=np.array([[0.81, 0.0, 0.40]]),
               finger_touch=np.array([[True, True, True, False]]))
    g = rewards.gates(up, CFG)
    assert g["lambda"][0] and not g["mu"][0] and not g["v"][0] and not g["rho"][0]
    held = state(palm=np.array([[0.76, 0.0, 0.49]]), mug_pos=np.array([[0.81, 0.0, 0.40]]),
                 finger_touch=np.array([[True] * 4]))
    g = rewards.gates(held, CFG)
    assert g["lambda"][0] and g["mu"][0] and g["v"][0] and g["rho"][0]


def test_a_mug_lying_on_the_floor_is_not_grasped():
    """Four fingers on a mug knocked over (on its side, or upside down) do not fire mu; the same touch on
    the upright mug, or on a mug tilted 90 deg in the air (a pour), does."""
    four = np.array([[True] * 4])
    side = np.array([[1.0, 0.0, 0.0]])
    lying = state(mug_pos=np.array([[0.55, 0.0, R]]), mug_axis=side, finger_touch=four, palm=np.array([[0.63, 0.0, 0.11]]))
    upside_down = state(mug_pos=np.array([[0.55, 0.0, 0.18]]), mug_axis=np.array([[0.0, 0.0, -1.0]]),
                        finger_touch=four, palm=np.array([[0.50, 0.0, 0.09]]))
    assert rewards.fallen(lying)[0] and rewards.fallen(upside_down)[0]
    assert not rewards.gates(lying, CFG)["mu"][0] and not rewards.gates(upside_down, CFG)["mu"][0]
    assert rewards.gates(lying, CFG)["lambda"][0]
    assert rewards.gates(state(finger_touch=four), CFG)["mu"][0]
    tipped = state(palm=np.array([[0.88, 0.0, 0.25]]), mug_pos=np.array([[0.81, 0.0, 0.20]]), mug_axis=side,
                   finger_touch=four)
    assert not rewards.fallen(tipped)[0] and rewards.gates(tipped, CFG)["mu"][0]


def test_total_is_the_gated_weighted_sum():
    s = state(finger_touch=np.array([[True] * 4]), link_contacts=np.array([6]), mug_pos=np.array([[0.55, 0, 0.01]]),
              palm=np.array([[0.50, 0.0, 0.10]]))
    rew = rewards.compute(s, CFG)
    assert rew.gates["mu"][0] and not rew.gates["v"][0]
    assert rew.total[0] == pytest.approx(sum(v[0] for v in rew.weighted.values()))
    for t in STAGE_TERMS[1] + ("r_cup_dist", "p_tilt", "r_tilt", "r_align"):
        assert rew.weighted[t][0] == 0.0  # lambda on (penalties off); v, rho off
    for t in STAGE_TERMS[2] + ("r_lift",):
        assert rew.weighted[t][0] == pytest.approx(DEFAULT_WEIGHTS[t] * rew.raw[t][0])


def test_grasp_shaping_gate():
    """Hand near the mug, three fingers on it: the paper's gate (mu) pays no grasp term; with the
    lambda gate the shaping terms pay, r_grasp and r_lift still wait for mu."""
    from dataclasses import replace

    from dexpour_ti.task.config import Gates

    s = state(finger_touch=np.array([[True, True, True, False]]), link_contacts=np.array([5]))
    paper = rewards.compute(s, CFG)
    dense = rewards.compute(s, replace(CFG, gates=Gates(grasp_shaping="lambda")))
    assert paper.gates["lambda"][0] and not paper.gates["mu"][0]
    for t in STAGE_TERMS[2] + ("r_lift",):
        assert paper.weighted[t][0] == 0.0
    for t in ("r_finger_cup_dist", "r_contact"):
        assert dense.weighted[t][0] == pytest.approx(DEFAULT_WEIGHTS[t] * dense.raw[t][0]) and dense.raw[t][0] > 0
    for t in ("r_hand_cup_dist", "r_grasp", "r_lift"):  # the palm's pull to the axis waits for the grasp
        assert dense.weighted[t][0] == 0.0
    lying = rewards.compute(state(finger_touch=np.array([[True, True, True, False]]), link_contacts=np.array([5]),
                                  mug_axis=np.array([[1.0, 0.0, 0.0]]), palm=np.array([[0.64, 0.0, 0.05]])),
                            replace(CFG, gates=Gates(grasp_shaping="lambda")))
    assert lying.gates["lambda"][0] and lying.weighted["r_contact"][0] == 0.0  # a mug knocked over earns nothing
    with pytest.raises(ValueError, match="grasp_shaping"):
        Gates(grasp_shaping="nu")


def test_ablation_presets_zero_exactly_their_stages():
    for name, stages in {"stages_123": (1, 2, 3), "stages_124": (1, 2, 4), "stages_134": (1, 3, 4),
                         "stages_234": (2, 3, 4)}.items():
        w, curriculum = ABLATIONS[name]
        assert curriculum
        for s, terms in STAGE_TERMS.items():
            for t in terms:
                assert (w[t] == DEFAULT_WEIGHTS[t]) if s in stages else (w[t] == 0.0), (name, t)
        assert w["r_goal"] == DEFAULT_WEIGHTS["r_goal"] > 0, name  # the task completion reward is in no stage
    w, curriculum = ABLATIONS["goal_only"]
    assert not curriculum and [t for t in TERM_NAMES if w[t] != 0] == ["r_goal"]
    full = ablation("full")
    assert full.curriculum is None and all(full.weights[t] > 0 for t in MOTION_TERMS)
    assert ablation("full_curriculum").curriculum is not None
    with pytest.raises(ValueError, match="unknown ablation"):
        ablation("stages_12")


@pytest.mark.parametrize("fill", [0.0, -0.1, 0.95, float("nan")])
def test_impossible_fill_is_refused(fill):
    with pytest.raises(ValueError, match="fill level"):
        TaskConfig(fill=fill)


def test_unknown_weight_and_mode_refused():
    with pytest.raises(ValueError, match="unknown reward terms"):
        TaskConfig(weights={"r_lfit": 1.0})
    with pytest.raises(ValueError, match="action_mode"):
        TaskConfig(action_mode="torque")
    with pytest.raises(ValueError, match="num_spheres"):
        TaskConfig(num_spheres=33)


def test_the_term_table_names_a_function_and_a_gate_for_every_term():
    from dexpour_ti.task.config import REWARD_TERMS

    assert [t.name for t in REWARD_TERMS] == list(TERM_NAMES) and len(set(TERM_NAMES)) == len(TERM_NAMES)
    for t in REWARD_TERMS:
        assert callable(getattr(rewards, t.name, None)), t.name
        assert t.gate in ("not_lambda", "mu", "v", "rho", "always") and t.stage in range(6), t
