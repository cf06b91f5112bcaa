"""Offscreen Taichi GGUI drawing of the DexPour scene: the robot with its visual link meshes from the
URDF (decimated once, posed every frame by the link poses of the batched FK), the mug and the bowl as
meshes of revolution built from their geometry configs, the floor as a checkerboard, the liquid as
spheres: blue PBF particles or gold proxy spheres. Works without a GPU through Vulkan's software
driver (lavapipe) on the taichi CPU backend and unchanged on CUDA machines. `SceneRenderer` only
reads simulation state (`FrameState`), it never writes to the world. The task env draws through it
(`render_mode="rgb_array"`), viz/render.py makes episodes' frames and videos with it.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from dexpour_ti.physics.config import BowlGeometry, MugGeometry
    from dexpour_ti.physics.world import World
    from dexpour_ti.robot.coupling import RobotInWorld

#: Colours (linear RGB in [0, 1]); the liquid colours are far from every other colour in the scene so
#: that tests (and people) can tell liquid pixels apart.
BACKGROUND = (0.94, 0.95, 0.97)
FLOOR_COLOURS = ((0.80, 0.79, 0.76), (0.71, 0.70, 0.67))
ARM_COLOUR = (0.93, 0.93, 0.93)
ARM_DARK_COLOUR = (0.25, 0.25, 0.27)
HAND_COLOUR = (0.16, 0.16, 0.18)
TIP_COLOUR = (0.95, 0.95, 0.93)
MUG_COLOUR = (0.80, 0.36, 0.22)
BOWL_COLOUR = (0.56, 0.78, 0.62)
STAND_COLOUR = (0.45, 0.45, 0.47)
FLUID_COLOUR = (0.10, 0.38, 0.95)
PROXY_COLOUR = (0.98, 0.74, 0.08)
CAMERAS = ("side", "top", "grasp")
LIQUID_LABELS = {"proxy": "proxy spheres", "fluid": "PBF fluid"}
FLUID_DRAW_SCALE = 1.4
"""Fluid particles are drawn this much larger than their contact radius (spacing / 2), so that the
lattice reads as one body of liquid instead of separate beads."""


# ====================================================================== what is drawn
@dataclasses.dataclass(frozen=True, kw_only=True)
class FrameState:
    """Everything one frame shows of one env, read from the simulation (numpy copies, SI units)."""

    link_pos: np.ndarray | None
    """World link origins [m], (num_links, 3); None draws no robot."""
    link_rot: np.ndarray | None
    """World link orientations, (num_links, 3, 3)."""
    mug_pos: np.ndarray
    """Mug frame origin (outer bottom centre) [m], (3,)."""
    mug_quat: np.ndarray
    """Mug orientation (w, x, y, z), (4,)."""
    bowl_xy: np.ndarray | None
    """Centre of the bowl stand's foot [m], (2,); None: no bowl in the scene."""
    particles: np.ndarray
    """Active liquid particle centres [m], (n, 3)."""
    fluid: bool
    """True for PBF fluid particles, False for proxy spheres."""
    particle_radius: float
    """Contact radius of a particle [m]."""


READBACK_DRAWS = 6
"""Most draws of one frame until its read-back settles (SceneRenderer.render)."""


def _frame_key(state: FrameState, camera) -> int:
    """A hash of what a frame shows (to tell a stale read-back from a scene that did not change)."""
    parts = [repr(camera), state.fluid, state.particle_radius]
    for a in (state.link_pos, state.link_rot, state.mug_pos, state.mug_quat, state.bowl_xy, state.particles):
        parts.append(None if a is None else np.ascontiguousarray(a).tobytes())
    return hash(tuple(parts))


def frame_states(world: World, robot: RobotInWorld | None, env_ids) -> list[FrameState]:
    """Read envs `env_ids` of `world` (and the robot's FK; None: no robot drawn) into FrameStates, each
    simulation array copied to the host once for all of them."""
    ids = list(env_ids)
    bad = [i for i in ids if not 0 <= i < world.num_envs]
    if bad:
        raise ValueError(f"env_index must be in [0, {world.num_envs}), got {bad}")
    pos, quat = world.mug_pose()
    counts = world.num_active_particles()
    x = world.particle_positions()
    bowl = world.bowl_pos.to_numpy() if world.has_bowl else None
    links = (robot.kin.link_positions(), robot.kin.link_rotations()) if robot is not None else (None, None)
    return [FrameState(
        link_pos=None if links[0] is None else links[0][i], link_rot=None if links[1] is None else links[1][i],
        mug_pos=pos[i], mug_quat=quat[i], bowl_xy=None if bowl is None else bowl[i, :2],
        particles=x[i, : int(counts[i])], fluid=bool(world.fluid_mode), particle_radius=float(world.cfg.particle_radius))
        for i in ids]


def frame_state(world: World, robot: RobotInWorld | None, env_index: int = 0) -> FrameState:
    """Read env `env_index` of `world` (and the robot's FK; None: no robot drawn) into a FrameState."""
    return frame_states(world, robot, [env_index])[0]


# ====================================================================== meshes
@dataclasses.dataclass(frozen=True)
class Mesh:
    """A triangle mesh with per-vertex colours: vertices [m] (V, 3) float32, faces (F, 3) int32,
    colours (V, 3) float32 and, for the robot, the link each vertex is attached to (V,) int32."""

    vertices: np.ndarray
    faces: np.ndarray
    colours: np.ndarray
    link: np.ndarray | None = None

    @staticmethod
    def concat(meshes: Sequence[Mesh]) -> Mesh:
        offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
        link = None if any(m.link is None for m in meshes) else np.concatenate([m.link for m in meshes])
        return Mesh(np.concatenate([m.vertices for m in meshes]).astype(np.float32),
                    np.concatenate([m.faces + o for m, o in zip(meshes, offsets)]).astype(np.int32),
                    np.concatenate([m.colours for m in meshes]).astype(np.float32), link)


def _mesh_of(tm, colour: tuple[float, float, float], link: int | None = None) -> Mesh:
    v = np.asarray(tm.vertices, np.float32)
    return Mesh(v, np.asarray(tm.faces, np.int32), np.tile(np.asarray(colour, np.float32), (len(v), 1)),
                None if link is None else np.full(len(v), link, np.int32))


def decimate(vertices: np.ndarray, faces: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertex-clustering decimation: snap vertices to a grid of `cell` [m], merge each cell's vertices
    into their mean, drop the faces that collapse. Coarse but robust, and keeps the silhouette to
    within a cell; the Panda's visual meshes (12-22k faces per link) drop three- to fivefold at 6 mm
    (the whole robot: 154k -> 59k triangles), for a software rasteriser."""
    key = np.floor(vertices / cell).astype(np.int64)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    merged = np.zeros((len(counts), 3))
    np.add.at(merged, inverse, vertices)
    merged /= counts[:, None]
    f = inverse[faces]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)[1]  # one face per merged triple
    used, f = np.unique(f[np.sort(first)], return_inverse=True)
    return merged[used].astype(np.float32), f.reshape(-1, 3).astype(np.int32)


def _link_colour(link_name: str, material: str | None) -> tuple[float, float, float]:
    if link_name.endswith("_tip") or material == "white":
        return TIP_COLOUR
    if link_name.startswith("panda"):
        return ARM_COLOUR
    return HAND_COLOUR


@functools.cache
def robot_mesh(cell: float = 0.006) -> Mesh:
    """The robot's visual meshes in their link frames, one Mesh with a link index per vertex (cached).

    Link indices are those of `dexpour_ti.robot.model.load_model()` (the FK's order). Links with more
    than 4000 faces (the Panda's) are decimated with `cell` [m]; 0 keeps every face.
    """
    import trimesh

    from dexpour_ti.robot import assets
    from dexpour_ti.robot.model import load_model, load_urdf

    model = load_model()
    parts = []
    for lk in load_urdf().robot.links:
        for vis in lk.visuals:
            if vis.geometry.mesh is None:
                continue
            tm = trimesh.load(assets.resolve_uri(vis.geometry.mesh.filename), force="mesh")
            tm.merge_vertices()
            scale = vis.geometry.mesh.scale
            if scale is not None:
                tm.apply_scale(scale)
            if vis.origin is not None:
                tm.apply_transform(vis.origin)
            v, f = np.asarray(tm.vertices), np.asarray(tm.faces)
            if cell > 0 and len(f) > 4000:
                v, f = decimate(v, f, cell)
            colour = _link_colour(lk.name, vis.material.name if vis.material is not None else None)
            parts.append(_mesh_of(trimesh.Trimesh(v, f, process=False), colour, model.link_index(lk.name)))
    return Mesh.concat(parts)


def _revolve(profile: Sequence[tuple[float, float]], colour: tuple[float, float, float], sections: int = 48) -> Mesh:
    """Solid of revolution about z of a closed (radius [m], z [m]) profile."""
    import trimesh

    pts = np.asarray(list(profile) + [profile[0]], float)
    return _mesh_of(trimesh.creation.revolve(pts, sections=sections), colour)


def mug_mesh(mug: MugGeometry) -> Mesh:
    """The mug in its frame (outer bottom centre at the origin, axis +z): wall, bottom and rim."""
    R, r, H, t = mug.outer_radius, mug.inner_radius, mug.height, mug.bottom_thickness
    return _revolve([(0.0, 0.0), (R, 0.0), (R, H), (r, H), (r, t), (0.0, t)], MUG_COLOUR)


def bowl_mesh(bowl: BowlGeometry) -> Mesh:
    """The bowl on its stand, the stand's foot centre at the origin (as `World.bowl_pos`)."""
    ri, ro, z0, z1 = bowl.inner_radius, bowl.inner_radius + bowl.wall_thickness, bowl.bottom_z, bowl.rim_height
    t = bowl.wall_thickness  # the world's bowl bottom is as thick as its wall
    cup = _revolve([(0.0, z0), (ro, z0), (ro, z1), (ri, z1), (ri, z0 + t), (0.0, z0 + t)], BOWL_COLOUR, 64)
    stand = _revolve([(0.0, 0.0), (bowl.stand_radius, 0.0), (bowl.stand_radius, z0), (0.0, z0)], STAND_COLOUR, 32)
    return Mesh.concat([cup, stand])


def floor_mesh(lo=(-1.5, -2.0), hi=(2.5, 2.0), tile: float = 0.25) -> Mesh:
    """A checkerboard of `tile` [m] squares at z = 0 (slightly below, against z-fighting with the mug)."""
    nx, ny = round((hi[0] - lo[0]) / tile), round((hi[1] - lo[1]) / tile)
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    i, j = i.reshape(-1), j.reshape(-1)
    x0, y0 = lo[0] + i * tile, lo[1] + j * tile
    z = np.full_like(x0, -5e-4)
    corners = [(x0, y0), (x0 + tile, y0), (x0 + tile, y0 + tile), (x0, y0 + tile)]
    v = np.stack([np.stack([cx, cy, z], axis=1) for cx, cy in corners], axis=1).reshape(-1, 3)
    base = 4 * np.arange(len(x0))[:, None]
    f = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]]).astype(np.int32)
    colour = np.where(((i + j) % 2 == 0)[:, None], FLOOR_COLOURS[0], FLOOR_COLOURS[1])
    return Mesh(v.astype(np.float32), f, np.repeat(colour, 4, axis=0).astype(np.float32))


# ====================================================================== cameras
@dataclasses.dataclass(frozen=True)
class CameraPose:
    """A pinhole camera: position and look-at point [m], up vector, vertical field of view [deg]."""

    position: tuple[float, float, float]
    lookat: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fov: float = 45.0


def camera_pose(name: str, state: FrameState, rim_height: float = 0.4) -> CameraPose:
    """The preset `name` framed on one env: "side" (the paper's figures: robot, mug and bowl from the
    front, slightly above), "top" (down into the bowl), "grasp" (close-up of the hand on the mug)."""
    bowl = np.asarray(state.bowl_xy if state.bowl_xy is not None else state.mug_pos[:2], float)
    if name == "side":
        c = np.array([0.36, bowl[1] * 0.45, 0.42])
        return CameraPose(tuple(c + [1.35, 0.32, 0.30]), tuple(c), fov=42.0)
    if name == "top":
        c = np.array([bowl[0], bowl[1], rim_height - 0.05])
        return CameraPose(tuple(c + [0.18, 0.08, 0.62]), tuple(c), fov=40.0)
    if name == "grasp":
        m = np.asarray(state.mug_pos, float) + [0.0, 0.0, 0.09]
        return CameraPose(tuple(m + [0.42, -0.30, 0.20]), tuple(m), fov=40.0)
    raise ValueError(f"unknown camera {name!r}; choose one of {', '.join(CAMERAS)}")


# ====================================================================== the renderer
class SceneRenderer:
    """Offscreen GGUI renderer of one env's scene; `render(state, camera)` returns an (H, W, 3) uint8 image.

    One window (its Vulkan swap chain) is made per renderer; the robot, mug, bowl and floor meshes
    are uploaded once and only their vertices move per frame. Needs Taichi initialised
    (`dexpour_ti.backend.init_backend`) and a Vulkan driver (lavapipe on machines without a GPU).

    Args:
        mug, bowl: the scene's geometry (defaults: the task's).
        resolution: (width, height) [px]; multiples of 16 keep the MP4 encoder from rescaling.
        max_particles: initial capacity of the particle buffer (grows when a frame has more).
        robot_cell: decimation cell of the Panda's meshes [m] (0: full meshes).
    """

    def __init__(self, *, mug: MugGeometry | None = None, bowl: BowlGeometry | None = None,
                 resolution: tuple[int, int] = (960, 544), max_particles: int = 2048,
                 robot_cell: float = 0.006) -> None:
        import taichi as ti

        from dexpour_ti.physics.config import BowlGeometry, MugGeometry

        self.ti = ti
        self.mug = MugGeometry() if mug is None else mug
        self.bowl = BowlGeometry() if bowl is None else bowl
        self.resolution = (int(resolution[0]), int(resolution[1]))
        self.window = ti.ui.Window("dexpour", self.resolution, show_window=False, vsync=False)
        self.canvas = self.window.get_canvas()
        self.scene = self.window.get_scene()
        self.camera = ti.ui.Camera()
        self._robot = robot_mesh(robot_cell)
        self._robot_f = self._upload(self._robot)
        self._mug = mug_mesh(self.mug)
        self._mug_f = self._upload(self._mug)
        self._bowl = bowl_mesh(self.bowl)
        self._bowl_f = self._upload(self._bowl)
        self._floor_f = self._upload(floor_mesh())
        # Every mesh is drawn as one instance with an identity model matrix: GGUI's mesh shader blends the
        # model matrix of a plain mesh in from an instance buffer it never fills, and garbage there (NaN)
        # makes a mesh vanish from the frame.
        self._identity = ti.Matrix.field(4, 4, ti.f32, 1)
        self._identity.from_numpy(np.eye(4, dtype=np.float32)[None])
        self._particles = None
        self._last_key, self._last_image = None, None
        self.unsettled_reads = 0  # renders whose read-back needed more than two draws
        self._ensure_particles(max_particles)

    # ---------------------------------------------------------------- buffers
    def _upload(self, mesh: Mesh) -> dict[str, Any]:
        ti = self.ti
        f = {"v": ti.Vector.field(3, ti.f32, len(mesh.vertices)), "i": ti.field(ti.i32, mesh.faces.size),
             "c": ti.Vector.field(3, ti.f32, len(mesh.vertices))}
        f["v"].from_numpy(mesh.vertices)
        f["i"].from_numpy(mesh.faces.reshape(-1))
        f["c"].from_numpy(mesh.colours)
        return f

    def _ensure_particles(self, n: int) -> None:
        if self._particles is None or self._particles.shape[0] < n:
            self._particles = self.ti.Vector.field(3, self.ti.f32, max(int(n), 1))
            self._particle_buf = np.zeros((self._particles.shape[0], 3), np.float32)

    @property
    def robot_num_faces(self) -> int:
        return len(self._robot.faces)

    # ---------------------------------------------------------------- drawing
    def render(self, state: FrameState, camera: str | CameraPose = "side") -> np.ndarray:
        """Draw `state` seen by `camera` (a preset name or a CameraPose): (H, W, 3) uint8, row 0 at the top.

        A guard against a read-back that is not the frame asked for (an earlier one, or one not
        finished): a frame is drawn until two reads in a row agree; if they equal the last frame
        returned for another scene or camera (an earlier frame, or a change too small to see), three
        must (max READBACK_DRAWS draws). Renders in which a read disagreed with the frame returned
        are counted in `unsettled_reads`."""
        key = _frame_key(state, camera)
        reads = [self._draw(state, camera)]
        while len(reads) < READBACK_DRAWS:
            reads.append(self._draw(state, camera))
            if np.array_equal(reads[-1], reads[-2]):
                like_last = (key != self._last_key and self._last_image is not None
                             and np.array_equal(reads[-1], self._last_image))
                if not like_last or (len(reads) >= 3 and np.array_equal(reads[-3], reads[-1])):
                    break
        img = reads[-1]
        if any(not np.array_equal(r, img) for r in reads):
            self.unsettled_reads += 1
        self._last_key, self._last_image = key, img
        return img

    def _mesh(self, f: dict[str, Any], two_sided: bool = True) -> None:
        self.scene.mesh_instance(f["v"], f["i"], per_vertex_color=f["c"], two_sided=two_sided,
                                 transforms=self._identity)

    def _draw(self, state: FrameState, camera: str | CameraPose) -> np.ndarray:
        from dexpour_ti.physics.scene import quat_to_matrix

        cam = camera_pose(camera, state, self.bowl.rim_height) if isinstance(camera, str) else camera
        self.camera.position(*cam.position)
        self.camera.lookat(*cam.lookat)
        self.camera.up(*cam.up)
        self.camera.fov(cam.fov)
        sc = self.scene
        sc.set_camera(self.camera)
        sc.ambient_light((0.42, 0.42, 0.42))
        sc.point_light(pos=(2.5, 1.5, 3.0), color=(0.55, 0.55, 0.55))
        sc.point_light(pos=(-1.0, -2.0, 2.0), color=(0.22, 0.22, 0.22))
        self._mesh(self._floor_f, two_sided=False)
        if state.link_pos is not None:
            lk = self._robot.link
            v = np.einsum("vij,vj->vi", state.link_rot[lk], self._robot.vertices) + state.link_pos[lk]
            self._robot_f["v"].from_numpy(v.astype(np.float32))
            self._mesh(self._robot_f)
        R = quat_to_matrix(state.mug_quat)
        self._mug_f["v"].from_numpy((self._mug.vertices @ R.T + state.mug_pos).astype(np.float32))
        self._mesh(self._mug_f)
        if state.bowl_xy is not None:
            off = np.array([state.bowl_xy[0], state.bowl_xy[1], 0.0], np.float32)
            self._bowl_f["v"].from_numpy(self._bowl.vertices + off)
            self._mesh(self._bowl_f)
        n = len(state.particles)
        if n:
            self._ensure_particles(n)
            self._particle_buf[:n] = state.particles
            self._particles.from_numpy(self._particle_buf)
            radius = state.particle_radius * (FLUID_DRAW_SCALE if state.fluid else 1.0)
            # GGUI 1.7's particle shader sizes the sprite by the window's width where the projection
            # uses its height: spheres come out W/H too large and poke through walls. Undo it.
            radius *= self.resolution[1] / self.resolution[0]
            sc.particles(self._particles, radius=radius, color=FLUID_COLOUR if state.fluid else PROXY_COLOUR,
                         index_count=n)
        self.canvas.set_background_color(BACKGROUND)
        self.canvas.scene(sc)
        buf = self.window.get_image_buffer_as_numpy()  # (W, H, 4) float, column-major, origin bottom left
        return (np.clip(buf[:, ::-1, :3].transpose(1, 0, 2), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)

    def close(self) -> None:
        """Destroy the offscreen window. Keep one renderer alive per process: with several GGUI windows
        open, a window's read-back returned another frame's pixels (seen in the test suite)."""
        if self.window is not None:
            self.window.destroy()
            self.window = None

    def render_env(self, env, env_index: int = 0, camera: str | CameraPose = "side") -> np.ndarray:
        """Read env `env_index` of `env` (anything with `world` and `robot`, e.g. the task env) and draw it."""
        return self.render(frame_state(env.world, env.robot, env_index), camera)

    def render_grid(self, env, env_ids: Sequence[int], camera: str = "side",
                    columns: int | None = None) -> np.ndarray:
        """Several envs of a batch tiled row by row into one image (empty tiles are background)."""
        return tile([self.render_env(env, i, camera) for i in env_ids], columns)


def tile(images: Sequence[np.ndarray], columns: int | None = None) -> np.ndarray:
    """Tile equal-sized (H, W, 3) images into a grid, `columns` wide (default: about square)."""
    n = len(images)
    cols = columns or int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    h, w, _ = images[0].shape
    out = np.empty((rows * h, cols * w, 3), np.uint8)
    out[:] = (np.asarray(BACKGROUND) * 255).astype(np.uint8)
    for k, img in enumerate(images):
        r, c = divmod(k, cols)
        out[r * h : (r + 1) * h, c * w : (c + 1) * w] = img
    return out


def caption(image: np.ndarray, text: str) -> np.ndarray:
    """`text` written in the top left corner of a copy of `image` (dark grey, about 1/25 of its height)."""
    from PIL import Image, ImageDraw, ImageFont

    im = Image.fromarray(image)
    size = max(10, image.shape[0] // 25)
    try:
        font = ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: one fixed size
        font = ImageFont.load_default()
    ImageDraw.Draw(im).text((size // 2, size // 3), text, fill=(40, 40, 40), font=font)
    return np.asarray(im)


# ====================================================================== colour masks (for tests and checks)
def liquid_mask(image: np.ndarray, fluid: bool = True) -> np.ndarray:
    """Bool (H, W): pixels of the fluid's blue (or the proxies' gold), under any of the scene's lighting."""
    rgb = image[..., :3].astype(np.int32)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    if fluid:
        return (b > 90) & (b - r > 60) & (b - g > 30)
    return (r > 90) & (r - b > 80) & (g - b > 40)


def colour_mask(image: np.ndarray, colour: tuple[float, float, float], tol: float = 0.05) -> np.ndarray:
    """Bool (H, W): pixels whose chromaticity (rgb / sum) is within `tol` (L1) of `colour`'s and not dark.
    Shading scales a surface's rgb, so comparing chromaticity finds a surface under any light."""
    rgb = image[..., :3].astype(np.float64) + 1.0
    c = np.asarray(colour, float) + 1.0 / 255.0
    chroma = rgb / rgb.sum(axis=-1, keepdims=True)
    return (np.abs(chroma - c / c.sum()).sum(axis=-1) < tol) & (rgb.sum(axis=-1) > 120)


def filled_rows(mask: np.ndarray) -> np.ndarray:
    """Bool (H, W): each row of `mask` filled between its first and last True pixel (the image region of a
    convex object whose inside is hidden, e.g. a bowl seen from above with liquid in it)."""
    out = np.zeros_like(mask)
    for y in np.flatnonzero(mask.any(axis=1)):
        xs = np.flatnonzero(mask[y])
        out[y, xs[0] : xs[-1] + 1] = True
    return out


_SHARED: dict[str, SceneRenderer] = {}


def shared_renderer(mug: MugGeometry, bowl: BowlGeometry, resolution: tuple[int, int],
                    max_particles: int) -> SceneRenderer:
    """The process's one renderer (several GGUI windows in one process read back each other's frames),
    made anew when the scene's geometry or the resolution changes."""
    key = repr((mug, bowl, tuple(resolution)))
    r = _SHARED.get("renderer")
    if r is None or _SHARED.get("key") != key:
        if r is not None:
            r.close()
        r = SceneRenderer(mug=mug, bowl=bowl, resolution=resolution, max_particles=max_particles)
        _SHARED.update(renderer=r, key=key)
    r._ensure_particles(max_particles)
    return r
