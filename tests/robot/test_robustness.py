"""The full scene under uniformly random joint targets: no NaN, no env blown up, no sphere deeper
than 2 mm in the floor or in the mug's wall. (The issue's figure is 64 envs x 2000 steps; CI runs
16 envs x 300 steps, `bench/physics.py --scene robot` runs the large case.)"""

from __future__ import annotations

import numpy as np

from dexpour_ti.physics import scene
from dexpour_ti.physics.config import BowlGeometry, Liquid, MugGeometry, WorldConfig
from dexpour_ti.physics.world import World
from dexpour_ti.robot import constants
from dexpour_ti.robot.coupling import RobotInWorld
from dexpour_ti.robot.model import load_model

NUM_ENVS, STEPS = 16, 300


def _box2(px, pz, cx, cz, ex, ez):
    qx, qz = np.abs(px - cx) - ex, np.abs(pz - cz) - ez
    return np.hypot(np.maximum(qx, 0), np.maximum(qz, 0)) + np.minimum(np.maximum(qx, qz), 0)


def _mug_penetration(world: World, centres: np.ndarray, radii: np.ndarray) -> float:
    """Deepest robot sphere inside the mug's solid (wall or bottom) [m], from the exact SDF in numpy."""
    pos, quat = world.mug_pose()
    mug = world.cfg.mug
    worst = 0.0
    for e in range(world.num_envs):
        local = (centres[e] - pos[e]) @ scene.quat_to_matrix(quat[e])
        rho, z = np.hypot(local[:, 0], local[:, 1]), local[:, 2]
        wall = _box2(rho, z, (mug.inner_radius + mug.outer_radius) / 2, mug.height / 2, mug.wall_thickness / 2,
                     mug.height / 2)
        bottom = _box2(rho, z, 0.0, mug.bottom_thickness / 2, mug.outer_radius, mug.bottom_thickness / 2)
        worst = max(worst, float(np.max(radii - np.minimum(wall, bottom))))
    return worst


def test_random_joint_targets_stay_healthy():
    model = load_model()
    mug = MugGeometry()
    cfg = WorldConfig(num_envs=NUM_ENVS, max_particles=32, liquid=Liquid.PROXY, proxy_radius=0.01, mug=mug,
                      bowl=BowlGeometry(), max_robot_spheres=model.num_spheres)
    world = World(cfg)
    mug_pos = np.array(constants.MUG_NOMINAL_POSITION)
    world.set_bowl_position(None, (0.3, -0.4))
    world.set_mug_pose(None, mug_pos)
    pts = scene.place_spheres(mug, 32, 0.01)
    world.set_particles(None, np.broadcast_to(scene.mug_to_world(pts, mug_pos), (NUM_ENVS, 32, 3)),
                        mass=0.7 * mug.capacity * 1000 / 32)
    robot = RobotInWorld(world, model)
    robot.reset(np.broadcast_to(constants.HOME_QPOS, (NUM_ENVS, constants.DOF)).copy())
    rng = np.random.default_rng(5)
    base = model.sphere_link == model.link_index("panda_link0")
    worst_floor = worst_mug = 0.0
    for k in range(STEPS):
        if k % 30 == 0:
            robot.set_targets(rng.uniform(constants.POSITION_LOWER, constants.POSITION_UPPER,
                                          size=(NUM_ENVS, constants.DOF)))
        robot.step()
        if k % 5 == 0:
            q, qd = robot.state()
            assert np.all(np.isfinite(q)) and np.all(np.isfinite(qd))
            assert not world.blown_up_envs().any(), f"step {k}: envs {np.flatnonzero(world.blown_up_envs())}"
            c = robot.kin.sphere_positions()
            pen = model.sphere_radius[None] - c[:, :, 2]
            pen[:, base] = 0.0
            worst_floor = max(worst_floor, float(pen.max()))
            worst_mug = max(worst_mug, _mug_penetration(world, c, model.sphere_radius))
    print(f"random targets: deepest sphere in the floor {worst_floor * 1e3:.2f} mm, in the mug {worst_mug * 1e3:.2f} mm")
    assert np.all(np.isfinite(world.particle_positions()))
    assert worst_floor < 0.002
    assert worst_mug < 0.002
