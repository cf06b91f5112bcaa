"""Per-env hashed neighbour search with fixed-capacity neighbour lists that count overflow.

Each env has its own hash table (env-local coordinates: no float precision lost to env offsets).
Cells of size `cell_size` hash into `table_size` slots; a counting sort (parallel within an env and
over envs: atomic counts, a blocked prefix sum, a scatter, then each slot put in particle order)
orders the particles by slot, so that the neighbour lists, and every sum over them, come out in the
same order on every run: the simulation is deterministic.
A hash collision brings foreign cells' particles into a slot; they are rejected by comparing cells.
On the CPU the scan then walks the particles in slot order, in blocks: one cell's particles follow one
another and share the candidates gathered once from its 27 cells (only those within reach of the box
bounding the cell's particles), each candidate tested without a branch. On a GPU each particle's
thread scans its 27 cells itself. The lists, in the same order, are those of a scan particle by
particle.
When a particle has more than `max_neighbours` neighbours, the extra ones are counted in
`overflow[env]` (and reported by the world) rather than silently dropped.

Up to BRUTE_FORCE_MAX particles per env (the proxy spheres, the coarsest fluids) the lists come from
testing every pair instead: parallel over envs x particles with no serial sort, and cheaper than
hashing at that size; the lists are then in particle order.
"""

import typing

import taichi as ti

from dexpour_ti.physics import pool

BRUTE_FORCE_MAX = 96
"""Capacities up to this use the all-pairs search."""
SCAN_CHUNK = 128
"""Slots per block of the prefix sum (a power of two, as the table size is); more in a larger table."""
MAX_CHUNKS = 128
"""Blocks of the prefix sum per env at most: each block sums the totals of the blocks before it."""
SCAN_BLOCK = 64
"""Particles per block of the neighbour scan (slot order: one cell's particles follow one another)."""
SCAN_POOL_BLOCKS = 2
"""Scan blocks per hand-out of the CPU thread pool (its default, 32, would give one env of 8000 particles
four hand-outs for two threads)."""
REACH_MARGIN = 1e-3
"""Relative margin on the squared cell size within which a candidate counts as in reach of a cell's
particles (rounding in the distance tests is a few parts in 1e7)."""
MAX_CANDIDATES = 256
"""Candidates of one cell (the particles of its 27 cells) kept for the next particles of that cell; a
cell with more is scanned particle by particle."""


class _Input(typing.NamedTuple):
    """A build's inputs, handed to its stages."""

    x: typing.Any
    num_active: typing.Any


def _next_pow2(n: int) -> int:
    p = 1
    while p < n:
        p *= 2
    return p


@ti.func
def _hash(c, mask):
    h = (ti.cast(c[0], ti.u32) * ti.u32(73856093)) ^ (ti.cast(c[1], ti.u32) * ti.u32(19349663)) ^ (
        ti.cast(c[2], ti.u32) * ti.u32(83492791)
    )
    return ti.cast(h & ti.u32(mask), ti.i32)


@ti.func
def _pack(c):
    """A cell's coordinates packed into one int32 (10 bits each, |c| < 512 cells of the env origin)."""
    return ((c[0] + 512) & 1023) | (((c[1] + 512) & 1023) << 10) | (((c[2] + 512) & 1023) << 20)


@ti.data_oriented
class NeighbourGrid:
    """Neighbour lists of up to `capacity` particles in each of `num_envs` envs.

    Args:
        num_envs: batch size.
        capacity: particles per env.
        cell_size: grid cell edge [m]; neighbours are pairs closer than this.
        max_neighbours: neighbour list capacity per particle.
        shared_scan: the hashed scan in blocks, a cell's candidates shared by its particles, each offered
            without a branch (default: on the CPU); otherwise one thread per particle scans its 27 cells
            and stores only its neighbours (a GPU's many threads). The lists are the same.
    """

    def __init__(self, num_envs: int, capacity: int, cell_size: float, max_neighbours: int,
                 shared_scan: bool | None = None) -> None:
        if shared_scan is None:
            shared_scan = pool.on_cpu()
        self.shared_scan = shared_scan
        self.num_envs = num_envs
        self.capacity = max(capacity, 1)
        self.cell_size = cell_size
        self.max_neighbours = max_neighbours
        self.brute_force = self.capacity <= BRUTE_FORCE_MAX
        self.table_size = _next_pow2(max(2 * self.capacity, 64))
        self.particle_block = pool.block_dim(num_envs * self.capacity)  # CPU hand-outs of a particle loop
        self.slot_block = pool.block_dim(num_envs * self.table_size)
        self.slot_count = ti.field(ti.i32, shape=(num_envs, self.table_size))
        self.slot_start = ti.field(ti.i32, shape=(num_envs, self.table_size))
        self.slot_end = ti.field(ti.i32, shape=(num_envs, self.table_size))
        self.slot_fill = ti.field(ti.i32, shape=(num_envs, self.table_size))
        self.chunk = min(max(SCAN_CHUNK, self.table_size // MAX_CHUNKS), self.table_size)  # prefix-sum blocks
        self.num_chunks = self.table_size // self.chunk
        self.chunk_total = ti.field(ti.i32, shape=(num_envs, self.num_chunks))
        self.sorted_index = ti.field(ti.i32, shape=(num_envs, self.capacity))
        self.cell = ti.Vector.field(3, ti.i32, shape=(num_envs, self.capacity))
        # slot-sorted copies (contiguous reads in the neighbour scan): packed cell key and position
        self.sorted_key = ti.field(ti.i32, shape=(num_envs, self.capacity))
        self.sorted_pos = ti.Vector.field(3, ti.f32, shape=(num_envs, self.capacity))
        self.slot = ti.field(ti.i32, shape=(num_envs, self.capacity))
        self.num_blocks = -(-self.capacity // SCAN_BLOCK) if shared_scan else 1
        # a cell's candidates (their particle indices and positions, copied in scan order) for the scan block
        num_cand = MAX_CANDIDATES if shared_scan else 1
        self.cand_index = ti.field(ti.i32, shape=(num_envs, self.num_blocks, num_cand))
        self.cand_pos = ti.Vector.field(3, ti.f32, shape=(num_envs, self.num_blocks, num_cand))
        self.num_neighbours = ti.field(ti.i32, shape=(num_envs, self.capacity))
        self.neighbours = ti.field(ti.i32, shape=(num_envs, self.capacity, max_neighbours))
        self.overflow = ti.field(ti.i32, shape=num_envs)

    def build(self, x, num_active) -> None:
        """Neighbour lists of the positions x[env, i], i < num_active[env]."""
        self._kernel_build(x, num_active)

    @ti.kernel
    def _kernel_build(self, x: ti.template(), num_active: ti.template()):
        self.func_build(pool.LOOPS, 0, x, num_active)

    @ti.func
    def func_build(self, run: ti.template(), w, x: ti.template(), num_active: ti.template()):
        """`build`'s stages, for a caller's kernel to run among its own: as parallel loops (run =
        pool.LOOPS) or by worker w of a pool.Crew."""
        inp = ti.static(_Input(x, num_active))
        if ti.static(self.brute_force):  # every pair closer than the cell size, in particle order
            run.func_stage(w, self.num_envs, self.capacity, self.particle_block, self._stage_clear_overflow, inp)
            run.func_stage(w, self.num_envs, self.capacity, self.particle_block, self._stage_all_pairs, inp)
        else:
            # a counting sort by slot, every stage parallel within an env as well as over envs (a blocked
            # prefix sum over the slots), then the neighbour scan of the 27 cells around each particle.
            # Within a slot the particles stay in index order, as a serial sort leaves them. Six stages:
            # the counts are cleared by the last stage that reads them (they start at zero) rather than
            # by a stage of their own.
            run.func_stage(w, self.num_envs, self.capacity, self.particle_block, self._stage_count, inp)
            run.func_stage(w, self.num_envs, self.num_chunks, None, self._stage_chunk_total, inp)
            run.func_stage(w, self.num_envs, self.num_chunks, None, self._stage_slot_starts, inp)
            run.func_stage(w, self.num_envs, self.capacity, self.particle_block, self._stage_scatter, inp)
            run.func_stage(w, self.num_envs, self.table_size, self.slot_block, self._stage_slot_sort, inp)
            if ti.static(self.shared_scan):
                run.func_stage(w, self.num_envs, self.num_blocks, SCAN_POOL_BLOCKS, self._stage_scan_block, inp)
            else:
                run.func_stage(w, self.num_envs, self.capacity, self.particle_block, self._stage_scan_particle, inp)

    @ti.func
    def _stage_clear_overflow(self, i_env, i_p, inp: ti.template()):
        if i_p == 0:
            self.overflow[i_env] = 0

    @ti.func
    def _stage_all_pairs(self, i_env, i_p, inp: ti.template()):
        self._func_all_pairs_particle(inp.x, inp.num_active, i_env, i_p)

    @ti.func
    def func_build_all_pairs_env(self, x: ti.template(), num_active: ti.template(), i_env):
        """The all-pairs lists for env i_env alone (the per-env layout)."""
        self.overflow[i_env] = 0
        for i_p in range(self.capacity):
            self._func_all_pairs_particle(x, num_active, i_env, i_p)

    @ti.func
    def _func_all_pairs_particle(self, x: ti.template(), num_active: ti.template(), i_env, i_p):
        r2 = self.cell_size * self.cell_size
        if i_p < num_active[i_env]:
            found = 0
            xi = x[i_env, i_p]
            for j in range(num_active[i_env]):
                found = self._func_offer(i_env, i_p, j, j != i_p and (x[i_env, j] - xi).norm_sqr() < r2, found)
            self._func_close(i_env, i_p, found)

    @ti.func
    def _func_offer(self, i_env, i_p, j, near, found):
        """Candidate j for particle i_p's list, `found` neighbours so far: kept (found + 1) if `near`, while
        the list has room. On the CPU branch-free on `near` (written at the list's end either way): a test
        that fails most of the time at random costs a mispredicted branch each. Returns the new count."""
        if ti.static(self.shared_scan):
            if found < self.max_neighbours:
                self.neighbours[i_env, i_p, found] = j
        elif near and found < self.max_neighbours:  # (a GPU: no stores for the candidates dropped)
            self.neighbours[i_env, i_p, found] = j
        return found + ti.select(near, 1, 0)

    @ti.func
    def _func_close(self, i_env, i_p, found):
        """The list holds min(found, K); the rest are counted as the env's overflow."""
        self.num_neighbours[i_env, i_p] = ti.min(found, self.max_neighbours)
        if found > self.max_neighbours:
            ti.atomic_add(self.overflow[i_env], found - self.max_neighbours)

    @ti.func
    def _stage_count(self, i_env, i_p, inp: ti.template()):
        """Each particle's cell and slot, counted into the slot: order-free integer sums."""
        if i_p == 0:
            self.overflow[i_env] = 0
        if i_p < inp.num_active[i_env]:
            c = ti.floor(inp.x[i_env, i_p] * (1.0 / self.cell_size), ti.i32)
            s = _hash(c, self.table_size - 1)
            self.cell[i_env, i_p] = c
            self.slot[i_env, i_p] = s
            ti.atomic_add(self.slot_count[i_env, s], 1)

    @ti.func
    def _stage_chunk_total(self, i_env, i_c, inp: ti.template()):
        """The prefix sum's first half: each chunk's total."""
        acc = 0
        for k in range(i_c * self.chunk, (i_c + 1) * self.chunk):
            acc += self.slot_count[i_env, k]
        self.chunk_total[i_env, i_c] = acc

    @ti.func
    def _stage_slot_starts(self, i_env, i_c, inp: ti.template()):
        """Then each slot's start: the chunk's offset (the totals of the chunks before it) and the counts
        before it in the chunk."""
        acc = 0
        for i_o in range(i_c):
            acc += self.chunk_total[i_env, i_o]
        for k in range(i_c * self.chunk, (i_c + 1) * self.chunk):
            self.slot_start[i_env, k] = acc
            acc += self.slot_count[i_env, k]
            self.slot_end[i_env, k] = acc
            self.slot_fill[i_env, k] = 0

    @ti.func
    def _stage_scatter(self, i_env, i_p, inp: ti.template()):
        """Each particle into its slot's range, in any order ..."""
        if i_p < inp.num_active[i_env]:
            s = self.slot[i_env, i_p]
            self.sorted_index[i_env, self.slot_start[i_env, s] + ti.atomic_add(self.slot_fill[i_env, s], 1)] = i_p

    @ti.func
    def _stage_slot_sort(self, i_env, k, inp: ti.template()):
        """... then each slot in index order (an insertion sort: a slot holds a few), with the slot-sorted
        copies of the keys and positions; the slot's count cleared for the next build."""
        lo, hi = self.slot_start[i_env, k], self.slot_end[i_env, k]
        for a in range(lo + 1, hi):
            v = self.sorted_index[i_env, a]
            b = a
            while b > lo:
                if self.sorted_index[i_env, b - 1] < v:
                    break
                self.sorted_index[i_env, b] = self.sorted_index[i_env, b - 1]
                b -= 1
            self.sorted_index[i_env, b] = v
        for a in range(lo, hi):
            i_p = self.sorted_index[i_env, a]
            self.sorted_key[i_env, a] = _pack(self.cell[i_env, i_p])
            self.sorted_pos[i_env, a] = inp.x[i_env, i_p]
        self.slot_count[i_env, k] = 0

    @ti.func
    def _stage_scan_block(self, i_env, i_b, inp: ti.template()):
        """The scan of block i_b of the particles in slot order: one cell's 27-cell candidates (slot-sorted
        positions, in scan order) gathered once serve all its particles."""
        mask = self.table_size - 1
        r2 = self.cell_size * self.cell_size
        lo = i_b * SCAN_BLOCK
        cached = -1
        num_cand = 0
        for i_s in range(lo, ti.min(lo + SCAN_BLOCK, inp.num_active[i_env])):
            i_p = self.sorted_index[i_env, i_s]
            xi = self.sorted_pos[i_env, i_s]
            key0 = self.sorted_key[i_env, i_s]
            if key0 != cached:
                num_cand = self._func_gather(i_env, i_b, self.cell[i_env, i_p], key0, mask, r2)
                cached = key0
            found = 0
            if num_cand <= MAX_CANDIDATES:
                for m in range(num_cand):
                    j = self.cand_index[i_env, i_b, m]
                    near = j != i_p and (self.cand_pos[i_env, i_b, m] - xi).norm_sqr() < r2
                    found = self._func_offer(i_env, i_p, j, near, found)
            else:  # a crowded cell: each particle scans the 27 cells itself
                found = self._func_scan(i_env, i_p, xi, mask, r2)
            self._func_close(i_env, i_p, found)

    @ti.func
    def _stage_scan_particle(self, i_env, i_p, inp: ti.template()):
        """The scan, one particle's 27 cells by its own thread (a GPU)."""
        if i_p < inp.num_active[i_env]:
            mask = self.table_size - 1
            r2 = self.cell_size * self.cell_size
            self._func_close(i_env, i_p, self._func_scan(i_env, i_p, inp.x[i_env, i_p], mask, r2))

    @ti.func
    def _func_scan(self, i_env, i_p, xi, mask, r2):
        """Particle i_p's neighbours in the 27 cells around its own, into its list. Returns their count."""
        found = 0
        c0 = self.cell[i_env, i_p]
        for off in ti.static(ti.grouped(ti.ndrange((-1, 2), (-1, 2), (-1, 2)))):
            start, end, key = self._func_slot_range(i_env, c0 + off, mask)
            for k in range(start, end):
                if self.sorted_key[i_env, k] == key:
                    found = self._func_offer_sorted(i_env, i_p, xi, k, r2, found)
        return found

    @ti.func
    def _func_slot_range(self, i_env, c, mask):
        """Cell c's slot: its range [start, end) in the slot-sorted arrays, and the key that c's own
        particles carry there (a collision's other cells carry theirs)."""
        s = _hash(c, mask)
        return self.slot_start[i_env, s], self.slot_end[i_env, s], _pack(c)

    @ti.func
    def _func_offer_sorted(self, i_env, i_p, xi, k, r2, found):
        """The particle at slot-sorted position k offered to particle i_p's list (at xi)."""
        j = self.sorted_index[i_env, k]
        return self._func_offer(i_env, i_p, j, j != i_p and (self.sorted_pos[i_env, k] - xi).norm_sqr() < r2, found)

    @ti.func
    def _func_gather(self, i_env, i_b, c0, key0, mask, r2):
        """The particles in the 27 cells around cell c0 (key key0) that can be within reach of one of
        c0's own, in scan order (cell by cell, each slot in order, other cells' particles rejected by
        key): their indices and positions into block i_b's candidates. Returns their count (more than
        MAX_CANDIDATES: only that many kept).

        Reach is judged against the box bounding c0's particles (a few in a cell: a box much smaller
        than the cell, whose 27 cells hold about six times the neighbours): a candidate at least the
        cell size from that box fails the distance test for every one of them, so leaving it out
        changes no list. The margin REACH_MARGIN keeps the judgement on the safe side of rounding."""
        lo = ti.Vector([1e30, 1e30, 1e30])
        hi = -lo
        s0 = _hash(c0, mask)
        for k in range(self.slot_start[i_env, s0], self.slot_end[i_env, s0]):
            if self.sorted_key[i_env, k] == key0:
                p = self.sorted_pos[i_env, k]
                lo = ti.min(lo, p)
                hi = ti.max(hi, p)
        reach2 = r2 * (1.0 + REACH_MARGIN)
        n = 0
        for off in ti.static(ti.grouped(ti.ndrange((-1, 2), (-1, 2), (-1, 2)))):
            start, end, key = self._func_slot_range(i_env, c0 + off, mask)
            for k in range(start, end):
                if self.sorted_key[i_env, k] == key:
                    p = self.sorted_pos[i_env, k]
                    e = ti.max(ti.max(lo - p, p - hi), 0.0)  # per axis, how far p lies outside the box
                    if n < MAX_CANDIDATES:  # written either way, kept by the outcome (no branch on it)
                        self.cand_index[i_env, i_b, n] = self.sorted_index[i_env, k]
                        self.cand_pos[i_env, i_b, n] = p
                    n += ti.select(e.norm_sqr() < reach2, 1, 0)
        return n
