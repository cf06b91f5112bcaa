"""The renderer's read-back guard, with a scripted sequence of reads instead of GGUI: two reads in a row
that agree end a frame, an earlier frame's pixels for a new scene do not, and the frames that needed
more draws are counted."""

from __future__ import annotations

import numpy as np

from dexpour_ti.render.scene import FrameState, SceneRenderer


def _script(r: SceneRenderer, reads: list) -> SceneRenderer:
    """`r` whose draws return `reads` in turn (and fail past their end)."""
    seq = iter(reads)
    r._draw = lambda state, camera: next(seq)
    return r


def _renderer(reads: list) -> SceneRenderer:
    r = object.__new__(SceneRenderer)  # no window
    r._last_key, r._last_image, r.unsettled_reads = None, None, 0
    return _script(r, reads)


def _state(x: float) -> FrameState:
    return FrameState(link_pos=None, link_rot=None, mug_pos=np.array([x, 0.0, 0.0]), mug_quat=np.array([1.0, 0, 0, 0]),
                      bowl_xy=None, particles=np.zeros((0, 3)), fluid=True, particle_radius=0.005)


def test_stale_and_unfinished_reads_are_drawn_again():
    a, b, half = (np.full((2, 2, 3), v, np.uint8) for v in (10, 200, 90))
    r = _renderer([a, a])
    assert np.array_equal(r.render(_state(0.0)), a) and r.unsettled_reads == 0  # two agreeing reads
    # a new scene whose first two reads are the last frame (stale by two), then its own
    _script(r, [a, a, b, b])
    assert np.array_equal(r.render(_state(1.0)), b) and r.unsettled_reads == 1
    # an unfinished read between two good ones
    _script(r, [half, b, b, b])  # (b again: like the last frame, so three)
    assert np.array_equal(r.render(_state(2.0)), b) and r.unsettled_reads == 2
    # the same scene again: its reads equal the last frame, and that is right
    _script(r, [b, b])
    assert np.array_equal(r.render(_state(2.0)), b) and r.unsettled_reads == 2
    # a new scene that looks the same: three agreeing reads, nothing counted
    _script(r, [b, b, b])
    assert np.array_equal(r.render(_state(3.0)), b) and r.unsettled_reads == 2
