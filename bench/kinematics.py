"""Benchmark of the batched Taichi forward kinematics (+ point Jacobians); prints one JSON object.

    python bench/kinematics.py --backend taichi-cpu --num-envs 4096 --iters 50 --json OUT

Keys: backend, num_envs, dof, num_links, num_spheres, compile_seconds (first call, apart from the
timed loop), fk_per_s and fk_jac_per_s (env configurations per second), pinocchio_fk_per_s (the
C++ reference, one configuration at a time, for a ratio measured in the same run).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _emit import emit  # noqa: E402

from dexpour_ti import backend, cli  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    parser = cli.parser(__doc__, json=True)
    parser.add_argument("--num-envs", type=cli.positive_int, default=4096)
    parser.add_argument("--iters", type=cli.positive_int, default=50)
    args = cli.parse(parser, argv)
    backend.init_backend(args.backend)
    import pinocchio as pin
    import taichi as ti

    from dexpour_ti.robot import constants, ik
    from dexpour_ti.robot.kinematics import BatchedKinematics
    from dexpour_ti.robot.model import load_model

    model = load_model()
    kin = BatchedKinematics(model, args.num_envs)
    q = np.random.default_rng(0).uniform(
        constants.POSITION_LOWER, constants.POSITION_UPPER, size=(args.num_envs, constants.DOF)
    )
    kin.q.from_numpy(q.astype(np.float32))
    t0 = time.perf_counter()
    kin._kernel_forward()
    kin._kernel_jacobian()
    ti.sync()
    compile_s = time.perf_counter() - t0

    def rate(fn) -> float:
        fn()
        ti.sync()
        t = time.perf_counter()
        for _ in range(args.iters):
            fn()
        ti.sync()
        return args.num_envs * args.iters / (time.perf_counter() - t)

    fk = rate(kin._kernel_forward)
    fk_jac = rate(lambda: (kin._kernel_forward(), kin._kernel_jacobian()))
    robot = ik.pinocchio_robot()
    data = robot.model.createData()
    qs = [robot.to_pin(x) for x in q[:2000]]
    t = time.perf_counter()
    for x in qs:
        pin.framesForwardKinematics(robot.model, data, x)
    pin_rate = len(qs) / (time.perf_counter() - t)
    out = {
        "backend": args.backend,
        "num_envs": args.num_envs,
        "dof": model.dof,
        "num_links": model.num_links,
        "num_spheres": model.num_spheres,
        "compile_seconds": round(compile_s, 3),
        "fk_per_s": round(fk),
        "fk_jac_per_s": round(fk_jac),
        "pinocchio_fk_per_s": round(pin_rate),
    }
    emit(out, args.json)


if __name__ == "__main__":
    main()
