"""The full scene under uniformly random joint targets: the stress case of the articulation and its
contacts (robot + mug filled to 70 % + bowl), shared by the robustness test and the benchmarks.

`sphere_depths` measures, outside the solver and from exact distances in numpy, how deep each robot
collision sphere is in the floor and in the mug's solid (wall or bottom): the figure the solver's
own contact handling must keep small.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexpour_ti.physics import scene
from dexpour_ti.physics.config import CouplerConfig, Liquid, MugGeometry
from dexpour_ti.physics.world import World
from dexpour_ti.robot import constants
from dexpour_ti.robot.coupling import RobotInWorld
from dexpour_ti.robot.model import RobotModel
from dexpour_ti.robot.pour_scene import as_liquid, build_scene

FILL = 0.7
TARGET_PERIOD_STEPS = 30
"""A new random target every 30 control steps (0.5 s at 60 Hz)."""
BOWL_XY = (0.3, -0.4)
"""The bowl stands closer to the mug here than in the task, within the random arm's reach."""


@dataclass
class RandomTargetScene:
    """The world, the robot in it, and the generator of its random joint targets."""

    world: World
    robot: RobotInWorld
    model: RobotModel
    particles: int
    rng: np.random.Generator

    def advance(self, k: int) -> None:
        """Control step k: a fresh uniformly random target in the joint limits every TARGET_PERIOD_STEPS."""
        if k % TARGET_PERIOD_STEPS == 0:
            self.robot.set_targets(self.rng.uniform(constants.POSITION_LOWER, constants.POSITION_UPPER,
                                                    size=(self.world.num_envs, constants.DOF)))
        self.robot.step()


def random_target_scene(num_envs: int, liquid: str = "proxy", particles: int = 32,
                        seed: int = 0, coupler: CouplerConfig | None = None) -> RandomTargetScene:
    """Robot at home, mug (filled to 70 % with `particles` proxy spheres or ~`particles` fluid particles)
    standing at its nominal place, bowl aside; `coupler` configures the robot's contacts."""
    liquid = as_liquid(liquid)
    mug = MugGeometry()
    if liquid == Liquid.FLUID:
        sc = build_scene(num_envs, liquid, fill=FILL, spacing=scene.spacing_for_count(mug, FILL, particles),
                         bowl_xy=BOWL_XY, mug=mug, coupler=coupler)
    else:
        sc = build_scene(num_envs, liquid, fill=FILL, num_proxies=particles, capacity=particles, bowl_xy=BOWL_XY,
                         mug=mug, coupler=coupler)
    return RandomTargetScene(sc.world, sc.robot, sc.model, sc.particles, np.random.default_rng(seed))


def _box2(px, pz, cx, cz, ex, ez):
    """2D box SDF in the (radial, axial) half-plane."""
    qx, qz = np.abs(px - cx) - ex, np.abs(pz - cz) - ez
    return np.hypot(np.maximum(qx, 0), np.maximum(qz, 0)) + np.minimum(np.maximum(qx, qz), 0)


def sphere_depths(robot: RobotInWorld) -> tuple[np.ndarray, np.ndarray]:
    """How deep [m] each robot sphere is in the floor and in the mug's solid, (num_envs, spheres) each;
    negative: clear. The base (bolted to the floor) is left out of the floor figure."""
    world, model = robot.world, robot.model
    centres = robot.kin.sphere_positions()
    floor = model.sphere_radius[None] - centres[:, :, 2]
    floor[:, model.sphere_link == model.link_index("panda_link0")] = -np.inf
    mug = world.cfg.mug
    pos, quat = world.mug_pose()
    rot = np.stack([scene.quat_to_matrix(q) for q in quat])
    local = np.einsum("bsi,bij->bsj", centres - pos[:, None], rot)
    rho, z = np.hypot(local[..., 0], local[..., 1]), local[..., 2]
    wall = _box2(rho, z, (mug.inner_radius + mug.outer_radius) / 2, mug.height / 2, mug.wall_thickness / 2,
                 mug.height / 2)
    bottom = _box2(rho, z, 0.0, mug.bottom_thickness / 2, mug.outer_radius, mug.bottom_thickness / 2)
    return floor, model.sphere_radius[None] - np.minimum(wall, bottom)
