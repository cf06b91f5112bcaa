"""The robot's kinematic tree and sphere collision model as flat numpy arrays (for Taichi kernels).

Built from the composed URDF with yourdfpy (independent of Pinocchio, which is the reference in
tests). Links are stored in topological order: a link's parent always comes before it.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass

import numpy as np
import yourdfpy

from dexpour_ti.robot import assets, constants


@dataclass(frozen=True, kw_only=True, eq=False)
class RobotModel:
    """Kinematic tree (links in topological order) and collision spheres of the robot.

    Each link l has a parent link `link_parent[l]` (-1 for the root), a fixed transform from the
    parent link frame to its joint frame (`link_origin[l]`, 4x4), and, if its joint is revolute, the
    joint axis in the joint frame (`link_axis[l]`) and the q index `link_dof[l]` (-1 if fixed).
    """

    link_names: tuple[str, ...]
    link_parent: np.ndarray  # int32 [L]
    link_dof: np.ndarray  # int32 [L], index into constants.JOINT_NAMES, -1 for fixed joints
    link_origin: np.ndarray  # float64 [L, 4, 4]
    link_axis: np.ndarray  # float64 [L, 3] unit vectors
    link_mass: np.ndarray  # float64 [L] [kg]
    link_com: np.ndarray  # float64 [L, 3] [m], centre of mass in the link frame
    link_inertia: np.ndarray  # float64 [L, 3, 3] [kg m^2], about the COM, in link-frame axes
    sphere_link: np.ndarray  # int32 [S]
    sphere_center: np.ndarray  # float64 [S, 3] [m], in the link frame
    sphere_radius: np.ndarray  # float64 [S] [m]

    @property
    def num_links(self) -> int:
        return len(self.link_names)

    @property
    def num_spheres(self) -> int:
        return len(self.sphere_radius)

    @property
    def dof(self) -> int:
        return constants.DOF

    @property
    def total_mass(self) -> float:
        return float(self.link_mass.sum())

    def link_index(self, name: str) -> int:
        """Index of a link by name; raises KeyError naming the unknown link."""
        try:
            return self.link_names.index(name)
        except ValueError:
            raise KeyError(f"unknown link {name!r}; links are {self.link_names}") from None

    def ancestor_dofs(self) -> np.ndarray:
        """int32 [L, DOF]: 1 where joint j moves link l (j lies on the path from the root to l)."""
        mask = np.zeros((self.num_links, self.dof), np.int32)
        for link in range(self.num_links):
            a = link
            while a >= 0:
                if self.link_dof[a] >= 0:
                    mask[link, self.link_dof[a]] = 1
                a = self.link_parent[a]
        return mask

    def dof_link(self) -> np.ndarray:
        """int32 [DOF]: the child link of each actuated joint."""
        out = np.full(self.dof, -1, np.int32)
        for link, d in enumerate(self.link_dof):
            if d >= 0:
                out[d] = link
        return out


def load_urdf(load_meshes: bool = False) -> yourdfpy.URDF:
    """The composed robot URDF loaded by yourdfpy, meshes resolved in example-robot-data."""
    return yourdfpy.URDF.load(
        str(assets.URDF_PATH),
        load_meshes=load_meshes,
        build_scene_graph=load_meshes,
        filename_handler=assets.yourdfpy_filename_handler,
    )


@functools.cache
def load_model() -> RobotModel:
    """Parse the composed URDF and the sphere JSON into a RobotModel (cached)."""
    urdf = load_urdf()
    joint_of_child = {j.child: j for j in urdf.robot.joints}
    roots = [lk.name for lk in urdf.robot.links if lk.name not in joint_of_child]
    if len(roots) != 1:
        raise ValueError(f"robot URDF must have one root link, found {roots}")
    order: list[str] = []
    stack = [roots[0]]
    children: dict[str, list[str]] = {}
    for j in urdf.robot.joints:
        children.setdefault(j.parent, []).append(j.child)
    while stack:
        name = stack.pop(0)
        order.append(name)
        stack = children.get(name, []) + stack  # depth first, URDF order
    index = {n: i for i, n in enumerate(order)}
    dof_index = {n: i for i, n in enumerate(constants.JOINT_NAMES)}
    L = len(order)
    parent = np.full(L, -1, np.int32)
    dof = np.full(L, -1, np.int32)
    origin = np.tile(np.eye(4), (L, 1, 1))
    axis = np.tile(np.array([0.0, 0.0, 1.0]), (L, 1))
    mass = np.zeros(L)
    com = np.zeros((L, 3))
    inertia = np.zeros((L, 3, 3))
    links = {lk.name: lk for lk in urdf.robot.links}
    for name, i in index.items():
        inertial = links[name].inertial
        if inertial is not None:
            mass[i] = inertial.mass
            T = np.eye(4) if inertial.origin is None else inertial.origin
            com[i] = T[:3, 3]
            inertia[i] = T[:3, :3] @ np.asarray(inertial.inertia, float) @ T[:3, :3].T
        j = joint_of_child.get(name)
        if j is None:
            continue
        parent[i] = index[j.parent]
        if j.origin is not None:
            origin[i] = j.origin
        if j.type == "revolute":
            dof[i] = dof_index[j.name]
            axis[i] = np.asarray(j.axis, float) / np.linalg.norm(j.axis)
        elif j.type != "fixed":
            raise ValueError(f"joint {j.name} has unsupported type {j.type!r}")
    if sorted(d for d in dof if d >= 0) != list(range(constants.DOF)):
        raise ValueError("URDF revolute joints do not match constants.JOINT_NAMES")
    data = json.loads(assets.SPHERES_PATH.read_text())
    spheres = data["spheres"]
    return RobotModel(
        link_names=tuple(order),
        link_parent=parent,
        link_dof=dof,
        link_origin=origin,
        link_axis=axis,
        link_mass=mass,
        link_com=com,
        link_inertia=inertia,
        sphere_link=np.array([index[s["link"]] for s in spheres], np.int32),
        sphere_center=np.array([s["center_m"] for s in spheres], float),
        sphere_radius=np.array([s["radius_m"] for s in spheres], float),
    )
