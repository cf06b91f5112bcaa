"""Batched forward kinematics and point Jacobians of the robot in Taichi.

For `num_envs` joint configurations at once: the world pose of every link, the world centre of every
collision sphere, and the world position and 6 x 23 Jacobian (linear rows 0-2, angular rows 3-5, in
world-aligned axes, Pinocchio's LOCAL_WORLD_ALIGNED) of a few tracked points (by default the four
fingertip sphere centres and the palm centre). All fields are shaped `[num_envs, ...]`. The robot
base (`panda_link0`) is at the env origin.
"""

from __future__ import annotations

import numpy as np
import taichi as ti

from dexpour_ti.robot import constants
from dexpour_ti.robot.model import RobotModel

#: Tolerance when checking joint limits [rad] (float32 round-off of values set exactly at a limit).
LIMIT_TOLERANCE = 1e-5


def check_joint_array(q: np.ndarray, num_envs: int, *, name: str = "q", check_limits: bool = True) -> np.ndarray:
    """Validate a batch of joint vectors: shape (num_envs, 23), finite, optionally within limits.

    Returns the array as float64; raises ValueError naming the problem (shape, NaN, joint and value).
    """
    q = np.asarray(q, dtype=np.float64)
    expected = (num_envs, constants.DOF)
    if q.shape != expected:
        raise ValueError(f"{name} must have shape {expected} (num_envs, dof), got {q.shape}")
    if not np.all(np.isfinite(q)):
        env, j = np.argwhere(~np.isfinite(q))[0]
        raise ValueError(f"{name} contains a non-finite value at env {env}, joint {constants.JOINT_NAMES[j]}")
    if check_limits:
        low = q < constants.POSITION_LOWER - LIMIT_TOLERANCE
        high = q > constants.POSITION_UPPER + LIMIT_TOLERANCE
        bad = np.argwhere(low | high)
        if len(bad):
            env, j = bad[0]
            raise ValueError(
                f"{name}[{env}] joint {constants.JOINT_NAMES[j]} = {q[env, j]:.4f} rad is outside its limits "
                f"[{constants.POSITION_LOWER[j]:.4f}, {constants.POSITION_UPPER[j]:.4f}]"
            )
    return q


@ti.func
def _func_axis_angle(axis, angle):
    """Rotation matrix of `angle` [rad] about the unit vector `axis` (Rodrigues)."""
    k = ti.Matrix([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return ti.Matrix.identity(float, 3) + ti.sin(angle) * k + (1.0 - ti.cos(angle)) * (k @ k)


@ti.data_oriented
class BatchedKinematics:
    """Forward kinematics of `num_envs` robots in one kernel launch.

    Args:
        model: the robot's kinematic tree and collision spheres.
        num_envs: batch size.
        points: tracked (link name, offset in the link frame [m]) pairs for positions and Jacobians;
            default: the four fingertips then the palm centre.
        dtype: Taichi float type of the fields (float32 unless f64 is asked for).
    """

    def __init__(
        self,
        model: RobotModel,
        num_envs: int,
        *,
        points: list[tuple[str, tuple[float, float, float]]] | None = None,
        dtype=ti.f32,
    ) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if points is None:
            points = [(name, (0.0, 0.0, 0.0)) for name in (*constants.FINGERTIP_LINKS, constants.PALM_LINK)]
        self.model = model
        self.num_envs = num_envs
        self.num_links = L = model.num_links
        self.num_spheres = S = model.num_spheres
        self.num_points = P = len(points)
        self.dof = D = model.dof
        self.point_names = tuple(p[0] for p in points)
        # static model
        self.link_parent = ti.field(ti.i32, shape=L)
        self.link_dof = ti.field(ti.i32, shape=L)
        self.link_origin_rot = ti.Matrix.field(3, 3, dtype, shape=L)
        self.link_origin_pos = ti.Vector.field(3, dtype, shape=L)
        self.link_axis = ti.Vector.field(3, dtype, shape=L)
        self.ancestor = ti.field(ti.i32, shape=(L, D))
        self.dof_link = ti.field(ti.i32, shape=D)
        self.sphere_link = ti.field(ti.i32, shape=S)
        self.sphere_local = ti.Vector.field(3, dtype, shape=S)
        self.sphere_radius = ti.field(dtype, shape=S)
        self.point_link = ti.field(ti.i32, shape=P)
        self.point_local = ti.Vector.field(3, dtype, shape=P)
        # state
        self.q = ti.field(dtype, shape=(num_envs, D))
        self.link_pos = ti.Vector.field(3, dtype, shape=(num_envs, L))
        self.link_rot = ti.Matrix.field(3, 3, dtype, shape=(num_envs, L))
        self.sphere_pos = ti.Vector.field(3, dtype, shape=(num_envs, S))
        self.point_pos = ti.Vector.field(3, dtype, shape=(num_envs, P))
        self.jac = ti.field(dtype, shape=(num_envs, P, 6, D))

        self._np_dtype = np_f = np.float64 if dtype == ti.f64 else np.float32
        self.link_parent.from_numpy(model.link_parent)
        self.link_dof.from_numpy(model.link_dof)
        self.link_origin_rot.from_numpy(model.link_origin[:, :3, :3].astype(np_f))
        self.link_origin_pos.from_numpy(model.link_origin[:, :3, 3].astype(np_f))
        self.link_axis.from_numpy(model.link_axis.astype(np_f))
        self.ancestor.from_numpy(model.ancestor_dofs())
        self.dof_link.from_numpy(model.dof_link())
        self.sphere_link.from_numpy(model.sphere_link)
        self.sphere_local.from_numpy(model.sphere_center.astype(np_f))
        self.sphere_radius.from_numpy(model.sphere_radius.astype(np_f))
        self.point_link.from_numpy(np.array([model.link_index(n) for n, _ in points], np.int32))
        self.point_local.from_numpy(np.array([off for _, off in points], np_f))

    # ------------------------------------------------------------------ kernels
    @ti.func
    def forward_env(self, i_env):
        """Link poses, sphere centres and tracked points of one env from its q (serial: parents first)."""
        for i_l in range(self.num_links):
            rot = self.link_origin_rot[i_l]
            pos = self.link_origin_pos[i_l]
            i_parent = self.link_parent[i_l]
            if i_parent >= 0:
                pos = self.link_rot[i_env, i_parent] @ pos + self.link_pos[i_env, i_parent]
                rot = self.link_rot[i_env, i_parent] @ rot
            i_dof = self.link_dof[i_l]
            if i_dof >= 0:
                rot = rot @ _func_axis_angle(self.link_axis[i_l], self.q[i_env, i_dof])
            self.link_rot[i_env, i_l] = rot
            self.link_pos[i_env, i_l] = pos
        for i_s in range(self.num_spheres):
            i_l = self.sphere_link[i_s]
            self.sphere_pos[i_env, i_s] = self.link_rot[i_env, i_l] @ self.sphere_local[i_s] + self.link_pos[i_env, i_l]
        for i_p in range(self.num_points):
            i_l = self.point_link[i_p]
            self.point_pos[i_env, i_p] = self.link_rot[i_env, i_l] @ self.point_local[i_p] + self.link_pos[i_env, i_l]

    @ti.kernel
    def _kernel_forward(self):
        for i_env in range(self.num_envs):
            self.forward_env(i_env)

    @ti.kernel
    def _kernel_jacobian(self):
        for i_env, i_p, i_dof in ti.ndrange(self.num_envs, self.num_points, self.dof):
            lin = ti.Vector.zero(self.link_pos.dtype, 3)
            ang = ti.Vector.zero(self.link_pos.dtype, 3)
            if self.ancestor[self.point_link[i_p], i_dof] == 1:
                i_l = self.dof_link[i_dof]
                ang = self.link_rot[i_env, i_l] @ self.link_axis[i_l]
                lin = ang.cross(self.point_pos[i_env, i_p] - self.link_pos[i_env, i_l])
            for k in ti.static(range(3)):
                self.jac[i_env, i_p, k, i_dof] = lin[k]
                self.jac[i_env, i_p, 3 + k, i_dof] = ang[k]

    # ------------------------------------------------------------------ python API
    def forward(self, q: np.ndarray, *, check_limits: bool = True, jacobian: bool = False) -> None:
        """Set q [rad], shape (num_envs, 23), and compute link poses, sphere and point positions.

        Raises ValueError on a wrong shape, non-finite values or (if check_limits) values outside the
        joint limits. With `jacobian`, also the point Jacobians.
        """
        q = check_joint_array(q, self.num_envs, check_limits=check_limits)
        self.q.from_numpy(q.astype(self._np_dtype))
        self._kernel_forward()
        if jacobian:
            self._kernel_jacobian()

    def link_positions(self) -> np.ndarray:
        """World link origins [m], shape (num_envs, num_links, 3)."""
        return self.link_pos.to_numpy()

    def link_rotations(self) -> np.ndarray:
        """World link orientations, shape (num_envs, num_links, 3, 3)."""
        return self.link_rot.to_numpy()

    def sphere_positions(self) -> np.ndarray:
        """World collision sphere centres [m], shape (num_envs, num_spheres, 3)."""
        return self.sphere_pos.to_numpy()

    def point_positions(self) -> np.ndarray:
        """World positions of the tracked points [m], shape (num_envs, num_points, 3)."""
        return self.point_pos.to_numpy()

    def jacobians(self) -> np.ndarray:
        """Point Jacobians, shape (num_envs, num_points, 6, 23): rows 0-2 linear [m/rad], 3-5 angular."""
        return self.jac.to_numpy()
