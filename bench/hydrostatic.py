"""A still PBF column in a box: how tall it stands against V/A and how dense its interior is.

    python bench/hydrostatic.py --spacing 0.01 --columns 8 --layers 16 [--rest-density-scale 1.02] [--json OUT]
    python bench/hydrostatic.py --spacing 0.005 --columns 16 --layers 32 --iterations 8

A lattice of columns x columns x layers particles at `--spacing` settles for `--seconds` in a box that
fits it (the hydrostatic test of tests/physics/test_fluid.py, one env). Prints one JSON object:
height_excess (the top layer's mean height + d/2 over V/A, minus 1), com_height_excess (twice the mean
particle height over V/A, minus 1: the same without the surface's roughness), interior_density_error
mean / max (|rho / rho0 - 1| of the particles more than h from the walls and the surface) and signed
mean, bottom_gap (the lowest layer's mean height over d: 0.5 on the floor), the number of interior
particles, neighbour_overflow and wall_seconds.
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _emit import emit  # noqa: E402

from dexpour_ti import backend, cli  # noqa: E402


def column(spacing: float, columns: int, layers: int, seconds: float, iterations: int,
           rest_density_scale: float) -> dict:
    """Settle the column and measure it (see the module docstring)."""
    from dexpour_ti.physics import scene
    from dexpour_ti.physics.accounting import still_column
    from dexpour_ti.physics.config import BoxContainer, FluidParams, Liquid, WorldConfig
    from dexpour_ti.physics.world import World

    d, n = spacing, columns
    centre = np.array([-0.6, 0.0])
    box = BoxContainer(center_xy=tuple(centre), inner_size=(n * d, n * d), height=max(0.4, 2 * layers * d))
    fluid = replace(FluidParams(), iterations=iterations, rest_density_scale=rest_density_scale)
    cfg = WorldConfig(num_envs=1, max_particles=n * n * layers, liquid=Liquid.FLUID, particle_spacing=d, mug=None,
                      bowl=None, box=box, fluid=fluid)
    world = World(cfg)
    lo, hi = centre - n * d / 2, centre + n * d / 2
    lattice = scene.lattice_block((lo[0], lo[1], 0.0), (hi[0], hi[1], layers * d), d)
    world.set_particles(None, lattice[None], counts=np.array([len(lattice)]))
    t0 = time.perf_counter()
    overflow = 0
    for _ in range(int(round(seconds / cfg.ctrl_dt))):
        world.step()
        overflow = max(overflow, int(world.neighbour_overflow().max()))
    wall = time.perf_counter() - t0
    x = world.particle_positions()[0, : len(lattice)].astype(float)
    rho = world.densities()[0, : len(lattice)] / world.pbf.rho0
    col = still_column(x, rho, lo, hi, d, world.pbf.h)
    err, expected = col["error"], col["expected"]
    return {"spacing_m": d, "particles": len(lattice), "columns": n, "layers": layers, "seconds": seconds,
            "iterations": iterations, "rest_density_scale": rest_density_scale,
            "height_excess": col["top"] / expected - 1.0, "com_height_excess": col["com_height"] / expected - 1.0,
            "interior_particles": int(col["interior"].sum()), "interior_density_error_mean": float(np.abs(err).mean()),
            "interior_density_error_max": float(np.abs(err).max()), "interior_density_signed_mean": float(err.mean()),
            "bottom_gap": col["bottom"] / d, "neighbour_overflow": overflow, "wall_seconds": round(wall, 2),
            "blown_up": bool(world.blown_up_envs().any())}


def main(argv: list[str] | None = None) -> None:
    parser = cli.parser(__doc__, json=True)
    parser.add_argument("--spacing", type=cli.positive_float, default=0.01, help="particle spacing d [m]")
    parser.add_argument("--columns", type=cli.positive_int, default=8, help="particles along each side")
    parser.add_argument("--layers", type=cli.positive_int, default=16)
    parser.add_argument("--seconds", type=cli.positive_float, default=3.0)
    parser.add_argument("--iterations", type=cli.positive_int, default=4, help="PBF constraint iterations")
    parser.add_argument("--rest-density-scale", type=cli.positive_float, default=FluidParams().rest_density_scale,
                        help="rho0 over the cubic lattice's kernel sum (FluidParams.rest_density_scale)")
    args = cli.parse(parser, argv)
    backend.init_backend(args.backend)
    out = column(args.spacing, args.columns, args.layers, args.seconds, args.iterations, args.rest_density_scale)
    emit(out, args.json)


if __name__ == "__main__":
    main()
