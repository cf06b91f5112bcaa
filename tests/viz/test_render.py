"""Offscreen GGUI rendering on the CPU backend (Vulkan's software driver in CI): a frame of the full
scene is a real picture, the robot and the liquid show up where they are, and a short episode's MP4
reads back with its frame count. One tiny fluid scene (2 envs, 320 x 240 px) is shared by all tests."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dexpour_ti.render.scene import shared_renderer
from viz import render

pytestmark = pytest.mark.render  # (make test-fast leaves these out)

RES = (320, 240)


@pytest.fixture(scope="module")
def setup():
    env = render.make_task_env("fluid", 0.7, seed=3, num_envs=2)
    env.reset(seed=3)
    try:
        renderer = shared_renderer(env.mug, env.bowl, RES, env.world.capacity)
    except Exception as e:  # noqa: BLE001 - say what is missing instead of a Vulkan stack trace
        pytest.fail(f"GGUI could not open an offscreen window ({type(e).__name__}: {e}); without a GPU, install "
                    f"Vulkan's software driver (Debian/Ubuntu: mesa-vulkan-drivers libvulkan1)")
    return env, renderer


def _diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a.astype(np.int32) - b.astype(np.int32)).max(axis=-1) > 30


def test_frame_is_a_real_picture(setup):
    env, r = setup
    img = r.render_env(env, 0, "side")
    assert img.shape == (RES[1], RES[0], 3) and img.dtype == np.uint8
    background = (np.abs(img.astype(int) - np.array(render.BACKGROUND) * 255).max(axis=-1) < 6).mean()
    assert 0.05 < background < 0.8, f"background covers {background:.0%} of the frame"
    assert img.std() > 20 and len(np.unique(img.reshape(-1, 3), axis=0)) > 200, "the frame is nearly uniform"
    # the floor fills the bottom of the side view, the sky (background) its top rows
    assert (np.abs(img[0].astype(int) - np.array(render.BACKGROUND) * 255).max(axis=-1) < 6).mean() > 0.9
    assert render.colour_mask(img, render.MUG_COLOUR).sum() > 50, "the mug is not in the side view"
    assert render.colour_mask(img, render.BOWL_COLOUR).sum() > 50, "the bowl is not in the side view"


def test_robot_pixels_are_where_the_robot_is(setup):
    env, r = setup
    st = render.frame_state(env, 0)
    with_robot = r.render(st, "side")
    without = r.render(dataclasses.replace(st, link_pos=None, link_rot=None), "side")
    changed = _diff(with_robot, without)
    assert changed.mean() > 0.02, f"the robot changes only {changed.mean():.2%} of the frame"
    px = with_robot[changed].astype(int)
    achromatic = (px.max(axis=1) - px.min(axis=1) < 40).mean()  # white arm, black hand
    assert achromatic > 0.8, f"only {achromatic:.0%} of the changed pixels have the robot's colours"
    # the hand (palm_link and below) is rendered: moving it changes the frame near the grasp
    palm = env.model.link_index("palm_link")
    moved = st.link_pos.copy()
    moved[palm:] += [0.0, 0.0, 0.15]
    lifted = r.render(dataclasses.replace(st, link_pos=moved), "grasp")
    assert _diff(lifted, r.render(st, "grasp")).mean() > 0.02


def test_cameras_and_env_selection(setup):
    env, r = setup
    imgs = {c: r.render_env(env, 0, c) for c in render.CAMERAS}
    for a in render.CAMERAS:
        for b in render.CAMERAS:
            if a < b:
                assert _diff(imgs[a], imgs[b]).mean() > 0.1, f"cameras {a} and {b} show the same picture"
    # env 1 has its own randomised mug and bowl positions
    assert _diff(r.render_env(env, 1, "grasp"), imgs["grasp"]).mean() > 0.005
    with pytest.raises(ValueError, match="env_index"):
        render.frame_state(env, 2)
    with pytest.raises(ValueError, match="unknown camera"):
        r.render_env(env, 0, "front")


def test_liquid_colours(setup):
    env, r = setup
    st = render.frame_state(env, 0)
    fluid = r.render(st, "top")  # at reset: the fluid's surface seen into the mug
    assert render.liquid_mask(fluid, fluid=True).sum() > 20, "no fluid-coloured pixels in fluid mode"
    assert render.liquid_mask(fluid, fluid=False).sum() == 0
    proxy = r.render(dataclasses.replace(st, fluid=False, particles=st.particles[:32], particle_radius=0.01), "top")
    assert render.liquid_mask(proxy, fluid=False).sum() > 20, "no proxy-coloured pixels"
    assert render.liquid_mask(proxy, fluid=True).sum() == 0, "proxies drawn in the fluid's colour"


def test_poured_fluid_shows_inside_the_bowl(setup):
    env, r = setup
    try:
        st0 = render.frame_state(env, 0)
        empty = r.render(dataclasses.replace(st0, link_pos=None, link_rot=None, particles=st0.particles[:0]), "top")
        bowl = render.colour_mask(empty, render.BOWL_COLOUR)
        assert bowl.sum() > 500, "the bowl is not in the top view"
        assert render.colour_mask(empty, render.FLOOR_COLOURS[0]).sum() > 500
        assert not (bowl & render.colour_mask(empty, render.FLOOR_COLOURS[0])).any()
        region = render.filled_rows(bowl)
        before = render.liquid_mask(r.render(st0, "top")) & region
        # "after a pour": the mug's particles as a layer on the bowl's bottom (no 12 s simulation)
        b = env.bowl
        rng = np.random.default_rng(0)
        n = len(st0.particles)
        rad = b.inner_radius * 0.85 * np.sqrt(rng.uniform(0, 1, n))
        ang = rng.uniform(0, 2 * np.pi, n)
        z = b.bottom_z + b.wall_thickness + 0.006 + rng.uniform(0, 0.03, n)
        pts = np.stack([env.bowl_xy[0, 0] + rad * np.cos(ang), env.bowl_xy[0, 1] + rad * np.sin(ang), z], axis=1)
        env.world.set_particles([0], pts[None])
        st = render.frame_state(env, 0)
        assert np.allclose(st.particles, pts, atol=1e-5)
        after = render.liquid_mask(r.render(st, "top"))
        inside = (after & region).sum()
        assert inside > 300, f"only {inside} fluid pixels inside the bowl's image region"
        assert inside > 0.9 * after.sum(), "fluid pixels outside the bowl although all of it is in the bowl"
        assert before.sum() < 0.05 * inside
    finally:
        env.reset(seed=3)


def test_episode_video_reads_back(setup, tmp_path):
    import imageio.v2 as imageio

    env, r = setup
    res = render.render_episode(env, render.make_policy(env, "random", seed=0), tmp_path, renderer=r, every=1,
                                max_steps=2, seed=3, gif=True, progress=False, name="tiny")
    assert res.num_frames == len(res.frames) == 3 and all(p.is_file() for p in res.frames)
    reader = imageio.get_reader(res.mp4)
    assert reader.count_frames() == 3
    frame = reader.get_data(0)
    assert frame.shape == (RES[1], RES[0], 3)
    assert np.abs(frame.astype(int) - imageio.imread(res.frames[0]).astype(int)).mean() < 8  # lossy, same picture
    reader.close()
    assert len(imageio.mimread(res.gif)) == 3
    assert res.steps == 2 and res.render_s_per_frame > 0


def test_render_episode_refuses_autoreset(setup, tmp_path):
    env, r = setup
    env.autoreset = True
    try:
        with pytest.raises(ValueError, match="autoreset=False"):
            render.render_episode(env, lambda obs: obs, tmp_path, renderer=r)
    finally:
        env.autoreset = False


def test_gymnasium_render_mode_rgb_array(setup):
    """gym.make(..., render_mode="rgb_array"): render() gives the frame the renderer draws of that env;
    a vector env gives one per env; an unknown mode is refused."""
    import gymnasium as gym

    import dexpour_ti.task  # noqa: F401  (registers DexPour-v0)

    env, r = setup
    single = gym.make("DexPour-v0", render_mode="rgb_array", render_resolution=RES, liquid=env.cfg.liquid, seed=4)
    single.reset(seed=4)
    frame = single.render()
    assert frame.shape == (RES[1], RES[0], 3) and frame.dtype == np.uint8
    # the same scene drawn again: Vulkan's software rasteriser is not bitwise repeatable (one pixel
    # in 76800 off by one grey level was seen), so the frames agree to the rasteriser's noise
    again = r.render_env(single.unwrapped.vec, 0, "side")
    off = np.abs(frame.astype(int) - again.astype(int)).max(axis=-1)
    assert (off > 0).mean() < 1e-3 and off.max() <= 8, f"{(off > 0).sum()} pixels differ, by up to {off.max()}"
    assert render.colour_mask(frame, render.MUG_COLOUR).sum() > 50
    vec = gym.make_vec("DexPour-v0", num_envs=2, render_mode="rgb_array", render_resolution=RES, liquid=env.cfg.liquid)
    vec.reset(seed=5)
    frames = vec.render()
    assert len(frames) == 2 and not np.array_equal(frames[0], frames[1])  # each env's own randomised scene
    from dexpour_ti.task.env import DexPourVecEnv

    with pytest.raises(ValueError, match="render_mode"):
        DexPourVecEnv(render_mode="depth")
    with pytest.raises(ValueError, match="unknown camera"):
        DexPourVecEnv(render_mode="rgb_array", render_camera="front")


def test_sb3s_video_recorder_wraps_the_adapter_unchanged(setup, tmp_path):
    """SB3's VecVideoRecorder on the SB3 adapter: get_images gives each env's frame, SB3 tiles them,
    and the clip it writes reads back with its frames, each the two envs' frames in SB3's tiling."""
    import imageio.v2 as iio
    from stable_baselines3.common.vec_env import VecVideoRecorder
    from stable_baselines3.common.vec_env.base_vec_env import tile_images

    from dexpour_ti.physics.config import Liquid
    from dexpour_ti.task.config import TaskConfig
    from dexpour_ti.task.env import DexPourVecEnv
    from dexpour_ti.task.sb3 import SB3VecEnv

    env = DexPourVecEnv(TaskConfig(num_envs=2, liquid=Liquid.PROXY, episode_seconds=0.2, seed=7),
                        render_mode="rgb_array", render_resolution=RES)
    adapter = SB3VecEnv(env)
    frames = adapter.get_images()
    assert len(frames) == 2 and frames[0].shape == (RES[1], RES[0], 3)
    venv = VecVideoRecorder(adapter, str(tmp_path), record_video_trigger=lambda step: step == 0, video_length=5,
                            name_prefix="clip")
    venv.reset()
    for _ in range(6):
        venv.step(np.zeros((2, 23), np.float32))
    venv.close()
    clips = sorted(tmp_path.glob("clip*.mp4"))
    assert len(clips) == 1
    read = iio.mimread(clips[0])
    assert len(read) >= 5 and read[0].shape == tile_images(frames).shape
