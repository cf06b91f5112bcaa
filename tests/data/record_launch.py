"""Record a launch as test data: the robot-scene bench's scene (`bench/physics.py --scene robot --liquid
proxy --num-envs 256 --particles 32`, random joint targets, seed 0) run to control step START, and the
state of env ENV there (RobotInWorld.snapshot, one env's slice, with the joint target it holds over
the next steps), written to launch_r32.npz. On the step that let it happen, that env's mug left the
floor at 368 rad/s at step START + 7 (tests/physics/test_recorded_launch.py replays it).

    python tests/data/record_launch.py      # about a minute on 2 cores

The snapshot names the scene's STATE and PARAMS fields: record it again when they change."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

NUM_ENVS, ENV, START, SEED = 256, 188, 50, 0
OUT = Path(__file__).with_name("launch_r32.npz")


def flatten(snap: dict, prefix: str = "") -> dict[str, np.ndarray]:
    """{'world/x': array, ...} of a nested snapshot."""
    out = {}
    for key, value in snap.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "/"))
        else:
            out[name] = np.asarray(value)
    return out


def main() -> None:
    from dexpour_ti import backend

    backend.init_backend("taichi-cpu")
    from dexpour_ti.robot.stress import TARGET_PERIOD_STEPS, random_target_scene

    sc = random_target_scene(NUM_ENVS, "proxy", 32, seed=SEED)
    for k in range(START):
        sc.advance(k)
    # the target of the last draw holds until the next one
    assert START % TARGET_PERIOD_STEPS != 0 and START // TARGET_PERIOD_STEPS == (START + 7) // TARGET_PERIOD_STEPS
    flat = flatten(sc.robot.snapshot())
    one = {k: (v[ENV:ENV + 1] if v.ndim >= 1 and v.shape[0] == NUM_ENVS else v) for k, v in flat.items()}
    np.savez_compressed(OUT, **one)
    print(f"wrote {OUT.relative_to(ROOT)}: env {ENV} at step {START}, {len(one)} fields")


if __name__ == "__main__":
    main()
