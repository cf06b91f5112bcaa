"""The neighbour search (hashed, and all-pairs for small capacities): lists equal a numpy reference,
overflow is counted, never silent."""

from __future__ import annotations

import numpy as np
import pytest
import taichi as ti

from dexpour_ti.physics.grid import BRUTE_FORCE_MAX, MAX_CANDIDATES, MAX_CHUNKS, SCAN_CHUNK, NeighbourGrid


def _run(points: np.ndarray, cell: float, max_nb: int, shared_scan: bool | None = None):
    B, N, _ = points.shape
    grid = NeighbourGrid(B, N, cell, max_nb, shared_scan=shared_scan)
    x = ti.Vector.field(3, ti.f32, shape=(B, N))
    n = ti.field(ti.i32, shape=B)
    x.from_numpy(points.astype(np.float32))
    n.from_numpy(np.full(B, N, np.int32))
    grid.build(x, n)
    return grid


@pytest.mark.parametrize("num", [300, 60])
def test_neighbour_lists_equal_brute_force(num):
    rng = np.random.default_rng(3)
    half = 0.05 * (num / 300) ** (1 / 3)  # the same density at both sizes
    pts = rng.uniform(-half, half, size=(2, num, 3)) + np.array([0.5, -0.2, 0.3])
    cell = 0.012
    grid = _run(pts, cell, 64)
    assert grid.brute_force == (num <= BRUTE_FORCE_MAX)
    counts, lists = grid.num_neighbours.to_numpy(), grid.neighbours.to_numpy()
    assert grid.overflow.to_numpy().tolist() == [0, 0]
    assert counts.mean() > 1  # the scene has neighbours to find
    for b in range(2):
        d = np.linalg.norm(pts[b, :, None] - pts[b, None], axis=2)
        for i in range(num):
            ref = set(np.flatnonzero((d[i] < cell) & (np.arange(num) != i)))
            assert set(lists[b, i, : counts[b, i]]) == ref


def test_crowded_cells_are_scanned_particle_by_particle():
    """Cells whose 27-cell neighbourhood holds more than MAX_CANDIDATES particles (here every cell: 400
    particles within two cells) take the per-particle scan: the lists still equal the reference."""
    rng = np.random.default_rng(5)
    cell, num = 0.012, 400
    pts = rng.uniform(0.0, 1.5 * cell, size=(1, num, 3)) + np.array([0.2, 0.1, 0.3])
    assert num > MAX_CANDIDATES
    grid = _run(pts, cell, num)
    counts, lists = grid.num_neighbours.to_numpy(), grid.neighbours.to_numpy()
    assert grid.overflow.to_numpy().tolist() == [0]
    d = np.linalg.norm(pts[0, :, None] - pts[0, None], axis=2)
    for i in range(num):
        assert set(lists[0, i, : counts[0, i]]) == set(np.flatnonzero((d[i] < cell) & (np.arange(num) != i)))


def test_shared_scan_gives_the_per_particle_lists_in_their_order():
    """The CPU's scan (blocks, a cell's candidates shared) and the GPU's (a thread per particle) give the
    same lists, entry by entry: every sum over them runs in the same order on either backend."""
    rng = np.random.default_rng(7)
    pts = rng.uniform(-0.04, 0.04, size=(2, 900, 3)) + np.array([0.3, 0.0, 0.2])
    shared, single = _run(pts, 0.01, 64, True), _run(pts, 0.01, 64, False)
    counts = shared.num_neighbours.to_numpy()
    assert counts.mean() > 4 and np.array_equal(counts, single.num_neighbours.to_numpy())
    a, b = shared.neighbours.to_numpy(), single.neighbours.to_numpy()
    for e in range(2):
        for i in range(900):
            assert np.array_equal(a[e, i, : counts[e, i]], b[e, i, : counts[e, i]])


def test_overflow_is_counted_per_env():
    pts = np.zeros((2, 20, 3))
    pts[0] = np.random.default_rng(0).uniform(0, 0.001, size=(20, 3))  # a dense clump: 19 neighbours each
    pts[1] = np.arange(20)[:, None] * np.array([0.1, 0, 0])  # spread out: none
    grid = _run(pts, 0.01, 8)
    assert grid.overflow.to_numpy().tolist() == [20 * (19 - 8), 0]
    assert np.all(grid.num_neighbours.to_numpy()[0] == 8)


def test_a_rebuild_after_the_particles_moved_finds_the_new_lists():
    """The build's slot counts are cleared by the last loop that reads them, not before counting: a
    second build of the same grid, over moved particles and fewer of them, still equals the reference."""
    rng = np.random.default_rng(11)
    B, N, cell = 2, 400, 0.012
    grid = NeighbourGrid(B, N, cell, 64)
    x = ti.Vector.field(3, ti.f32, shape=(B, N))
    n = ti.field(ti.i32, shape=B)
    for active in (N, N // 2):
        pts = rng.uniform(-0.05, 0.05, size=(B, N, 3)) + np.array([0.5, -0.2, 0.3])
        x.from_numpy(pts.astype(np.float32))
        n.from_numpy(np.full(B, active, np.int32))
        grid.build(x, n)
        counts, lists = grid.num_neighbours.to_numpy(), grid.neighbours.to_numpy()
        assert counts[:, :active].mean() > 1
        for b in range(B):
            p = pts[b, :active]
            d = np.linalg.norm(p[:, None] - p[None], axis=2)
            for i in range(active):
                ref = set(np.flatnonzero((d[i] < cell) & (np.arange(active) != i)))
                assert set(lists[b, i, : counts[b, i]]) == ref


def test_a_large_table_sums_its_prefix_in_at_most_max_chunks():
    """Past 8192 particles the table's prefix sum keeps MAX_CHUNKS blocks, each wider than SCAN_CHUNK (a
    block sums the totals of those before it): the lists still equal the reference."""
    rng = np.random.default_rng(13)
    num, cell = 9000, 0.01
    pts = rng.uniform(0.0, 0.2, size=(1, num, 3)) + np.array([0.3, -0.1, 0.2])
    grid = _run(pts, cell, 64)
    assert grid.num_chunks == MAX_CHUNKS and grid.chunk > SCAN_CHUNK
    counts, lists = grid.num_neighbours.to_numpy()[0], grid.neighbours.to_numpy()[0]
    assert counts.mean() > 1
    p = pts[0]
    for lo in range(0, num, 1000):
        d = np.linalg.norm(p[lo:lo + 1000, None] - p[None], axis=2)
        for i in range(lo, min(lo + 1000, num)):
            ref = set(np.flatnonzero((d[i - lo] < cell) & (np.arange(num) != i)))
            assert set(lists[i, : counts[i]]) == ref
