"""The state / model split is complete: a scene restored from a snapshot continues bitwise as it did
the first time (a field a step carries over but the snapshot misses makes the two runs part), for the
robot closing its hand on the filled mug (contacts with the mug, the liquid and the floor carry
memory: friction anchors, the mug's give, the stops' push directions), with proxies and with fluid;
the same scene with its stages laid out the other way (CouplerConfig.loops: per env or per stage)
continues from that snapshot bitwise too; and a snapshot of another scene's size is refused."""

from __future__ import annotations

import numpy as np
import pytest

from dexpour_ti.physics import scene
from dexpour_ti.physics.config import CouplerConfig, MugGeometry, WorldConfig, per_env_loops
from dexpour_ti.physics.world import World
from dexpour_ti.robot import constants
from dexpour_ti.robot.pour_scene import build_scene
from dexpour_ti.robot.scripted_grasp import ScriptedGrasp

SNAPSHOT_STEP, WINDOW = 165, 20
"""The snapshot at 2.75 s, the hand closed on the mug (scripted_grasp's phases), before the lift."""


def _run(sc, targets, steps) -> np.ndarray:
    """Control steps `steps` under targets[k]; the contacts' joint torques of each step."""
    tau = []
    for k in steps:
        sc.robot.set_targets(targets[k][None])
        sc.robot.step()
        tau.append(sc.robot.contact_torque())
    return np.array(tau)


def _observed(sc) -> dict[str, np.ndarray]:
    q, qd = sc.robot.state()
    pos, quat = sc.world.mug_pose()
    return {"q": q, "qd": qd, "mug": pos, "quat": quat, "x": sc.world.particle_positions(),
            "touch": sc.robot.contacts.mug_normal_impulses()}


def _scene(liquid: str, num_envs: int = 1, coupler: CouplerConfig | None = None):
    mug = MugGeometry()
    return build_scene(num_envs, liquid, spacing=scene.spacing_for_count(mug, 0.7, 300), mug=mug, coupler=coupler)


@pytest.mark.slow
@pytest.mark.parametrize("liquid", ["proxy", "fluid"])
def test_restored_scene_continues_bitwise(liquid):
    sc = _scene(liquid)
    grasp = ScriptedGrasp(constants.MUG_NOMINAL_POSITION)
    targets = [grasp.targets(k * sc.world.cfg.ctrl_dt) for k in range(SNAPSHOT_STEP + WINDOW)]
    _run(sc, targets, range(SNAPSHOT_STEP))
    snap = sc.robot.snapshot()
    assert (sc.robot.contacts.mug_normal_impulses() > 0).sum() >= 3, "the hand does not touch the mug"
    window = range(SNAPSHOT_STEP, SNAPSHOT_STEP + WINDOW)
    tau_first = _run(sc, targets, window)
    first = _observed(sc)
    # the same scene driven elsewhere first (the grasp again from its last state, every 4th target), so
    # its fields are neither the snapshot's nor fresh: all that follows comes from the snapshot
    _run(sc, targets, range(0, SNAPSHOT_STEP, 4))
    sc.robot.restore(snap)
    tau_second = _run(sc, targets, window)
    second = _observed(sc)
    assert np.array_equal(tau_first, tau_second)
    for key in first:
        assert np.array_equal(first[key], second[key]), key
    # the other layout of the same stages (the default's per-env loop on a CPU, per-stage loops on a GPU)
    other = _scene(liquid, coupler=CouplerConfig(loops="stages" if per_env_loops("auto") else "envs"))
    assert other.robot.contacts.per_env != sc.robot.contacts.per_env
    other.robot.restore(snap)
    tau_other = _run(other, targets, window)
    assert np.array_equal(tau_first, tau_other)
    for key, value in _observed(other).items():
        assert np.array_equal(first[key], value), key


def test_snapshot_of_another_size_is_refused():
    a = World(WorldConfig(num_envs=1, max_particles=4))
    b = World(WorldConfig(num_envs=2, max_particles=4))
    with pytest.raises(ValueError, match="does not fit"):
        b.restore(a.snapshot())
