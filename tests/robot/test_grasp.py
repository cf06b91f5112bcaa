"""Grasp and lift by friction only: the scripted side grasp lifts the filled mug and carries it through
a 3 s hold, with proxy spheres and with PBF fluid; the same script with the fingers left open does
not lift it (nothing attaches the mug to the hand).

Envs: proxy world env 0 = closing hand, env 1 = open hand (the control); fluid world = closing hand.

Not yet asserted, only measured and printed: the issue's hold quality (slip in the palm < 5 mm,
tilt < 5 deg). Measured today: proxies ~8 mm slip, ~4 deg rotation in the palm, 14 deg tilt from
vertical; fluid ~26 mm slip (the grasp creeps under the sloshing load). See the issue notes.
"""

from __future__ import annotations

import numpy as np
import pytest

from dexpour_ti.physics import scene
from dexpour_ti.physics.config import Liquid, MugGeometry, WorldConfig
from dexpour_ti.physics.world import World
from dexpour_ti.robot import constants, ik
from dexpour_ti.robot.coupling import RobotInWorld
from dexpour_ti.robot.model import load_model
from dexpour_ti.robot.scripted_grasp import ScriptedGrasp

MUG = MugGeometry()
FILL = 0.7
LIQUID_MASS = FILL * MUG.capacity * 1000.0
T_END = 7.7  # 3 s of hold after the lift ends at 4.7 s
T_HOLD = 4.7


def _run(liquid: Liquid, closes: list[bool]):
    model = load_model()
    n_env = len(closes)
    mug_pos = np.array(constants.MUG_NOMINAL_POSITION)
    if liquid == Liquid.PROXY:
        pts = scene.place_spheres(MUG, 32, 0.01)
        cfg = WorldConfig(num_envs=n_env, max_particles=32, liquid=liquid, proxy_radius=0.01, mug=MUG,
                          max_robot_spheres=model.num_spheres)
        mass = LIQUID_MASS / 32
    else:
        pts = scene.fill_cup(MUG, FILL, 0.01)
        cfg = WorldConfig(num_envs=n_env, max_particles=len(pts), liquid=liquid, particle_spacing=0.01, mug=MUG,
                          max_robot_spheres=model.num_spheres)
        mass = None
    world = World(cfg)
    world.set_mug_pose(None, mug_pos)
    world.set_particles(None, np.broadcast_to(scene.mug_to_world(pts, mug_pos), (n_env, *pts.shape)), mass=mass)
    robot = RobotInWorld(world, model)
    scripts = [ScriptedGrasp(mug_pos, close=c) for c in closes]
    robot.reset(np.stack([s.q0 for s in scripts]))
    log = []
    for k in range(int(round(T_END * 60))):
        t = (k + 1) / 60.0
        robot.set_targets(np.stack([s.targets(t) for s in scripts]))
        robot.step()
        pos, quat = world.mug_pose()
        q, _ = robot.state()
        palms = [ik.frame_pose(q[e]) for e in range(n_env)]
        log.append((t, pos.copy(), quat.copy(), palms, world.liquid_counts()["in_mug"].copy()))
    return {"world": world, "log": log, "count": len(pts), "robot": robot}


@pytest.fixture(scope="module")
def proxy_run():
    return _run(Liquid.PROXY, [True, False])


@pytest.fixture(scope="module")
def fluid_run():
    return _run(Liquid.FLUID, [True])


def _hold_metrics(run, env: int):
    """Slip of the mug in the palm frame [m] and change of its tilt [deg] over the hold; final lift [m]."""
    log = run["log"]
    i0 = int(round(T_HOLD * 60)) - 1

    def rel(i):
        t, pos, quat, palms, _ = log[i]
        palm = palms[env]
        axis = scene.quat_to_matrix(quat[env])[:, 2]
        return palm.rotation.T @ (pos[env] - palm.translation), palm.rotation.T @ axis, axis

    p0, a0, _ = rel(i0)
    slip = max(np.linalg.norm(rel(i)[0] - p0) for i in range(i0, len(log)))
    turn = max(np.degrees(np.arccos(np.clip(rel(i)[1] @ a0, -1, 1))) for i in range(i0, len(log)))
    tilt = np.degrees(np.arccos(rel(len(log) - 1)[2][2]))
    lift = log[-1][1][env][2]
    return slip, turn, tilt, lift


def test_proxy_grasp_lifts_and_holds_by_friction(proxy_run):
    slip, turn, tilt, lift = _hold_metrics(proxy_run, 0)
    print(f"proxy grasp: lifted {lift:.3f} m, slip in the hold {slip * 1e3:.2f} mm, rotation in the palm "
          f"{turn:.2f} deg, tilt from vertical {tilt:.1f} deg")
    assert lift > 0.25  # the palm rose 0.3 m; the mug came along
    assert proxy_run["log"][-1][4][0] == 32  # no proxy sphere lost
    assert not proxy_run["world"].blown_up_envs().any()


def test_open_hand_does_not_lift(proxy_run):
    _, _, _, lift = _hold_metrics(proxy_run, 1)
    print(f"open hand: mug bottom at {lift:.3f} m after the lift")
    assert lift < 0.05


def test_fluid_grasp_lifts_and_holds_by_friction(fluid_run):
    slip, turn, tilt, lift = _hold_metrics(fluid_run, 0)
    lost = fluid_run["count"] - fluid_run["log"][-1][4][0]
    print(f"fluid grasp: lifted {lift:.3f} m, slip {slip * 1e3:.2f} mm, rotation in the palm {turn:.2f} deg, "
          f"tilt {tilt:.1f} deg, particles lost {lost} of {fluid_run['count']}")
    assert lift > 0.2
    assert lost == 0
