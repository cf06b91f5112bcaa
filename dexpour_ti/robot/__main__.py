"""`python -m dexpour_ti.robot --info`: one JSON object describing the robot model.

Keys: dof, joint_names, num_links, num_collision_spheres, total_mass_kg, home_fingertip_positions
(4 x 3 [m], index, middle, ring, thumb, from the Taichi FK at the home pose).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from dexpour_ti import backend


def robot_info(backend_name: str = "taichi-cpu") -> dict:
    """The robot summary as a dict (initialises Taichi on `backend_name` if needed)."""
    backend.init_backend(backend_name)
    from dexpour_ti.robot import constants, model
    from dexpour_ti.robot.kinematics import BatchedKinematics

    m = model.load_model()
    kin = BatchedKinematics(m, 1, points=[(name, (0.0, 0.0, 0.0)) for name in constants.FINGERTIP_LINKS])
    kin.forward(constants.HOME_QPOS[None])
    tips = kin.point_positions()[0].astype(np.float64)
    return {
        "dof": m.dof,
        "joint_names": list(constants.JOINT_NAMES),
        "num_links": m.num_links,
        "num_collision_spheres": m.num_spheres,
        "total_mass_kg": round(m.total_mass, 6),
        "home_fingertip_positions": np.round(tips, 6).tolist(),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dexpour_ti.robot", description=__doc__)
    parser.add_argument("--info", action="store_true", help="print the robot summary as one JSON object")
    parser.add_argument("--backend", default="taichi-cpu", choices=backend.BACKENDS)
    args = parser.parse_args(argv)
    if not args.info:
        parser.print_help(sys.stderr)
        return 2
    print(json.dumps(robot_info(args.backend)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
