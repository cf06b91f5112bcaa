"""How stages run on the CPU: particle loops cut into blocks that Taichi accepts (powers of two) and that
give every thread about TASKS_PER_THREAD hand-outs, bounded; a one-env loop skips the pool; a crew runs a
chain of dependent stages, and a world's whole step, bitwise as Taichi's loops do."""

import numpy as np
import pytest
import taichi as ti

from dexpour_ti.physics import pool

needs_cpu = pytest.mark.skipif(not pool.on_cpu(), reason="a crew's workers are CPU threads; on a GPU a world "
                               "steps as loops (World.step_loops), which every other world test runs there")


def test_particle_loops_get_power_of_two_blocks_of_about_the_wanted_hand_outs(monkeypatch):
    monkeypatch.setattr(pool, "on_cpu", lambda: True)  # (the CPU's blocks on any backend)
    threads = pool.cpu_threads()
    for items in (1, 64, 1170, 2048, 8000, 12000, 16384, 10**6):
        b = pool.block_dim(items)
        assert b & (b - 1) == 0 and pool.MIN_BLOCK <= b <= pool.MAX_BLOCK, (items, b)
        per_thread = items / b / threads
        if pool.MIN_BLOCK < b < pool.MAX_BLOCK:  # not clamped: within a factor sqrt(2) of the target
            assert pool.TASKS_PER_THREAD / 2**0.5 <= per_thread <= pool.TASKS_PER_THREAD * 2**0.5, (items, b)
    assert pool.block_dim(8000 * threads // 2) == 256  # one env of 8000 particles on two threads


def test_a_robot_substep_loop_hands_out_one_env_at_a_time_on_the_cpu(monkeypatch):
    monkeypatch.setattr(pool, "on_cpu", lambda: True)
    assert pool.env_block_dim() == 1


def test_only_a_single_env_loop_is_serial():
    assert pool.serial(1) and not pool.serial(2) and not pool.serial(64)


def test_off_the_cpu_loops_keep_the_backends_blocks_and_no_crew_is_built(monkeypatch):
    monkeypatch.setattr(pool, "on_cpu", lambda: False)
    assert pool.block_dim(8000) is None and pool.env_block_dim() is None
    with pytest.raises(ValueError, match="CPU only"):
        pool.Crew(max_stages=4)


N_CHAIN, N_ENVS, CHAIN_STAGES = 20000, 3, 24
SLOW_ITEM_STEPS = 200_000_000


@ti.data_oriented
class _Chain:
    """A chain of stages each of which first reads the items that the stage before wrote last (so a
    missing barrier shows), in both layouts: Taichi's loops and a crew's stages."""

    def __init__(self, crew: pool.Crew | None) -> None:
        self.crew = crew
        self.a = ti.field(ti.f32, shape=(N_ENVS, N_CHAIN))
        self.b = ti.field(ti.f32, shape=(N_ENVS, N_CHAIN))
        self.env_sum = ti.field(ti.f32, shape=N_ENVS)

    @ti.func
    def _a_to_b(self, i, j, s):
        self.b[i, j] = (0.5 * self.a[i, N_CHAIN - 1 - j] + 0.25 * self.a[i, (j * 7 + s) % N_CHAIN]
                        + self.env_sum[N_ENVS - 1 - i])

    @ti.func
    def _b_to_a(self, i, j, s):
        self.a[i, j] = self.b[N_ENVS - 1 - i, N_CHAIN - 1 - j] - 0.5 * self.b[i, j] + s

    @ti.func
    def _env_total(self, i, j, s):
        acc = 0.0
        for k in range(N_CHAIN):
            acc += self.a[i, k]
        self.env_sum[i] = acc / N_CHAIN

    @ti.func
    def _slow(self, i, j, s):
        """Env 0's item runs far longer (0.3-1 s) than a crew's spin budget lasts."""
        if i == 0:
            dummy = 0.0
            for k in range(SLOW_ITEM_STEPS):
                dummy = dummy * 0.999999 + 1.0
            self.a[i, 0] += dummy * 0.0  # (kept: x * 0 is not folded without fast math)

    @ti.func
    def _sequence(self, run: ti.template(), w, s):
        run.func_stage(w, N_ENVS, N_CHAIN, 64, self._a_to_b, s)
        run.func_stage(w, N_ENVS, N_CHAIN, None, self._b_to_a, s)
        run.func_env_stage(w, N_ENVS, self._env_total, s)

    @ti.kernel
    def loops(self, s: ti.i32):
        self._sequence(pool.LOOPS, 0, s)

    @ti.kernel
    def crewed(self, slow_first: ti.template()):
        self.crew.func_begin()
        ti.loop_config(block_dim=1)
        for w in range(self.crew.workers):
            if ti.static(slow_first):
                self.crew.func_env_stage(w, N_ENVS, self._slow, 0)
            for s in range(CHAIN_STAGES):
                self._sequence(self.crew, w, s)


def _chain_by_loops(start: np.ndarray) -> "_Chain":
    by_loops = _Chain(None)
    by_loops.a.from_numpy(start)
    for s in range(CHAIN_STAGES):
        by_loops.loops(s)
    return by_loops


@needs_cpu
def test_a_crew_runs_stages_as_the_loops_do_bitwise():
    start = np.random.default_rng(0).standard_normal((N_ENVS, N_CHAIN)).astype(np.float32)
    by_loops = _chain_by_loops(start)
    crew = pool.Crew(max_stages=3 * CHAIN_STAGES)
    by_crew = _Chain(crew)
    for _ in range(2):  # a second launch starts from cleared counters
        by_crew.a.from_numpy(start)
        by_crew.env_sum.fill(0)
        by_crew.crewed(False)
        assert crew.stages_run() == 3 * CHAIN_STAGES
        np.testing.assert_array_equal(by_crew.a.to_numpy(), by_loops.a.to_numpy())
        np.testing.assert_array_equal(by_crew.env_sum.to_numpy(), by_loops.env_sum.to_numpy())


@needs_cpu
def test_a_worker_that_spun_its_budget_leaves_and_the_rest_finish_the_stages():
    start = np.random.default_rng(1).standard_normal((N_ENVS, N_CHAIN)).astype(np.float32)
    by_loops = _chain_by_loops(start)
    crew = pool.Crew(max_stages=1 + 3 * CHAIN_STAGES)
    by_crew = _Chain(crew)
    by_crew.a.from_numpy(start)
    by_crew.crewed(True)  # the others wait out env 0's slow item at the first barrier
    left = crew.left.to_numpy()
    assert crew.retired() == left.sum() == crew.workers - 1  # all but the last leave ...
    assert (crew.spins.to_numpy()[left == 1] >= pool.SPIN_BUDGET).all()  # ... once they spun the budget
    np.testing.assert_array_equal(by_crew.a.to_numpy(), by_loops.a.to_numpy())
    np.testing.assert_array_equal(by_crew.env_sum.to_numpy(), by_loops.env_sum.to_numpy())


def _falling_mug(liquid: str):
    """Two envs of a filled mug dropped tilted and spinning onto the floor beside the bowl: every stage
    of a step has work (the mug's contacts and pass, the liquid's walls, spills)."""
    from dexpour_ti.physics import scene
    from dexpour_ti.physics.config import MugGeometry
    from dexpour_ti.robot.pour_scene import build_scene

    mug = MugGeometry()
    if liquid == "fluid":
        sc = build_scene(2, liquid, spacing=scene.spacing_for_count(mug, 0.7, 300), mug=mug, robot=False)
    else:
        sc = build_scene(2, liquid, num_proxies=32, mug=mug, robot=False)
    pos = np.array([[0.45, 0.05, 0.03], [0.5, -0.05, 0.05]])
    quat = scene.axis_angle_quat((0, 1, 0), 0.5)
    sc.world.set_mug_pose(None, pos, quat, velocity=np.array([0.3, 0.0, 0.0]), omega=np.array([0.0, 2.0, 1.0]))
    sc.place_liquid(None, pos, quat)
    return sc.world


@needs_cpu
@pytest.mark.parametrize("liquid", ["fluid", "proxy"])
def test_a_world_steps_by_its_crew_as_by_loops_bitwise(liquid):
    by_crew, by_loops = _falling_mug(liquid), _falling_mug(liquid)
    assert by_crew.crew is not None  # (the CPU)
    for _ in range(6):
        by_crew.step()
        by_loops.step_loops()
    assert by_crew.crew.stages_run() <= by_crew.crew.max_stages
    for get in ("particle_positions", "particle_velocities", "mug_pose", "mug_velocity", "mug_static_contact_force",
                "densities" if liquid == "fluid" else "num_active_particles"):
        a, b = getattr(by_crew, get)(), getattr(by_loops, get)()
        for x, y in zip(a, b) if isinstance(a, tuple) else [(a, b)]:
            np.testing.assert_array_equal(x, y, err_msg=get)
    for name, count in by_crew.clamp_counts().items():
        np.testing.assert_array_equal(count, by_loops.clamp_counts()[name], err_msg=name)
    moved = np.abs(by_crew.particle_positions() - _falling_mug(liquid).particle_positions()).max()
    assert moved > 0.005  # the liquid moved: the comparison saw a step's work
