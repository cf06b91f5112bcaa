"""A recorded launch replayed: env 188 of the robot-scene bench (random joint targets, seed 0) at 0.83 s,
recorded by tests/data/record_launch.py. The filled mug lies tilted on the floor; over the next steps
the thumb and the wrist (panda_link7) drive 6-11 mm into its wall, and proxies squeezed between them
and the wall were pushed out of the wall in full, so the mug left the floor at 30 m/s and 368 rad/s
within a substep. Checked against the health check's physical bound (World.func_mug_bounds: what the
hand's fastest point and a fall can give a mug), every substep."""

from __future__ import annotations

from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[1] / "data" / "launch_r32.npz"
STEPS = 8


def _unflatten(flat) -> dict:
    out: dict = {}
    for name in flat.files:
        part, key = name.split("/", 1)
        out.setdefault(part, {})[key] = flat[name]
    return out


def test_the_recorded_launch_stays_within_the_health_bounds():
    from dexpour_ti.robot.stress import random_target_scene

    sc = random_target_scene(1, "proxy", 32)
    sc.robot.restore(_unflatten(np.load(DATA)))
    world = sc.world
    peak_speed, peak_spin, caps = 0.0, 0.0, 0
    for _ in range(STEPS):
        sc.robot.step()
        assert not world.blown_up_envs()[0], "the health check flagged the env"
        v, omega = world.mug_velocity()
        peak_speed = max(peak_speed, float(np.linalg.norm(v[0])))
        peak_spin = max(peak_spin, float(np.linalg.norm(omega[0])))
        caps += int(world.clamp_counts()["particle_mug_depenetration_caps"][0])
    print(f"peak mug speed {peak_speed:.2f} m/s, spin {peak_spin:.1f} rad/s, particle-mug caps {caps}")
    assert caps > 0  # the squeezed proxies met the push-out cap: the route this state exercises
    assert np.isfinite(world.particle_velocities()).all()
