"""The pouring scene, built in one place: the robot, the mug with its liquid (proxy spheres or PBF
fluid) and the bowl, for the task env, the scripted grasp, the stress scene and the benchmarks.

    sc = build_scene(num_envs=64, liquid="fluid", fill=0.7, spacing=0.01)
    sc.robot.set_targets(q); sc.robot.step()

The scene's constants have one source: the mug's nominal place (`constants.MUG_NOMINAL_POSITION`),
the bowl's (`BOWL_NOMINAL_XY`) and the proxies' capacity (`MAX_PROXIES`); a proxy sphere carries its
share of the liquid's mass at the liquid's rest density.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexpour_ti.physics import scene
from dexpour_ti.physics.accounting import LiquidAccounting
from dexpour_ti.physics.config import BowlGeometry, CouplerConfig, FluidParams, Liquid, MugGeometry, WorldConfig
from dexpour_ti.physics.world import World
from dexpour_ti.robot import constants
from dexpour_ti.robot.coupling import RobotInWorld
from dexpour_ti.robot.model import RobotModel, load_model

BOWL_NOMINAL_XY = (0.50, -0.35)
"""Centre of the bowl's stand on the floor [m] (the paper: beside the robot, its rim at 0.4 m)."""
MAX_PROXIES = 32
"""Proxy spheres an env can hold (the paper's APA curriculum goes from 1 to 32)."""


def as_liquid(liquid: Liquid | str) -> Liquid:
    """Liquid.PROXY / Liquid.FLUID from the enum or its name ("proxy", "fluid")."""
    if isinstance(liquid, Liquid):
        return liquid
    names = {"proxy": Liquid.PROXY, "fluid": Liquid.FLUID}
    if liquid not in names:
        raise ValueError(f"unknown liquid {liquid!r}; choose proxy or fluid")
    return names[liquid]


def proxy_mass(mug: MugGeometry, fill: float, count: int, rest_density: float = FluidParams().rest_density) -> float:
    """Mass [kg] of each of `count` proxy spheres standing for `fill` of the mug's capacity of liquid."""
    if count < 1:
        raise ValueError(f"need at least one proxy sphere, got {count}")
    return fill * mug.capacity * rest_density / count


def liquid_points(mug: MugGeometry, liquid: Liquid | str, fill: float, *, num_proxies: int = MAX_PROXIES,
                  proxy_radius: float = 0.01, spacing: float = 0.01) -> tuple[np.ndarray, float | None]:
    """(particle centres in the mug frame (n, 3) [m], mass per particle [kg], None for fluid: fixed by the
    spacing) of the mug filled to `fill` with `num_proxies` proxy spheres or PBF fluid at `spacing`."""
    if as_liquid(liquid) == Liquid.PROXY:
        if not 1 <= num_proxies <= MAX_PROXIES:
            raise ValueError(f"proxy mode takes 1 to {MAX_PROXIES} spheres, got {num_proxies}")
        return scene.place_spheres(mug, num_proxies, proxy_radius), proxy_mass(mug, fill, num_proxies)
    return scene.fill_cup(mug, fill, spacing), None


@dataclass
class PourScene:
    """The world, the robot in it (None for a world-only scene), and the liquid the mugs were filled with."""

    world: World
    robot: RobotInWorld | None
    model: RobotModel | None
    points: np.ndarray
    """The liquid's particle centres in the mug frame (n, 3) [m]."""
    particle_mass: float | None
    accounting: LiquidAccounting
    """Where the liquid is (in the mug, in the bowl, spilled)."""

    @property
    def particles(self) -> int:
        return len(self.points)

    def place_liquid(self, env_ids, mug_positions: np.ndarray, quat=(1.0, 0.0, 0.0, 0.0),
                     points: np.ndarray | None = None, mass: float | None = None) -> None:
        """Fill the mugs of `env_ids`, whose frames are at `mug_positions` (len(env_ids), 3) with orientation
        `quat`, with `points` (default: the scene's) of `mass` each (default: the scene's)."""
        pts = self.points if points is None else points
        m = self.particle_mass if mass is None else mass
        world_pts = np.stack([scene.mug_to_world(pts, p, quat) for p in np.asarray(mug_positions, float)])
        self.world.set_particles(env_ids, world_pts, mass=m)


def build_scene(num_envs: int, liquid: Liquid | str, *, fill: float = 0.7, num_proxies: int = MAX_PROXIES,
                proxy_radius: float = 0.01, spacing: float = 0.01, capacity: int | None = None,
                mug_position=constants.MUG_NOMINAL_POSITION, bowl_xy: tuple[float, float] | None = BOWL_NOMINAL_XY,
                robot: bool = True, mug: MugGeometry | None = None, coupler: CouplerConfig | None = None) -> PourScene:
    """Robot at home (if `robot`; its contacts configured by `coupler`), mug standing at `mug_position`
    filled to `fill`, bowl at `bowl_xy` (None: no bowl). `capacity`: particles per env to allocate
    (default: what the fill needs; proxies: MAX_PROXIES, so that an env can be refilled with any count
    up to it)."""
    liquid = as_liquid(liquid)
    mug = MugGeometry() if mug is None else mug
    points, mass = liquid_points(mug, liquid, fill, num_proxies=num_proxies, proxy_radius=proxy_radius,
                                 spacing=spacing)
    if capacity is None:
        capacity = MAX_PROXIES if liquid == Liquid.PROXY else len(points)
    if capacity < len(points):
        raise ValueError(f"capacity {capacity} is below the {len(points)} particles of the fill")
    model = load_model() if robot else None
    cfg = WorldConfig(num_envs=num_envs, max_particles=capacity, liquid=liquid, particle_spacing=spacing,
                      proxy_radius=proxy_radius, mug=mug, bowl=BowlGeometry() if bowl_xy is not None else None)
    world = World(cfg)
    if bowl_xy is not None:
        world.set_bowl_position(None, bowl_xy)
    pos = np.broadcast_to(np.asarray(mug_position, float), (num_envs, 3))
    world.set_mug_pose(None, pos)
    sc = PourScene(world, None, model, points, mass, LiquidAccounting(world))
    sc.place_liquid(None, pos)
    if robot:
        sc.robot = RobotInWorld(world, model, cfg=coupler)
        sc.robot.reset(np.broadcast_to(constants.HOME_QPOS, (num_envs, constants.DOF)).copy())
    return sc
