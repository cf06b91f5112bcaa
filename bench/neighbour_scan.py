"""How many candidates the CPU neighbour scan tests: in the pour scene (one env, the prescribed tilt),
per cell, the particles of its 27 cells and those of them within reach of the box bounding the cell's
particles (the ones `NeighbourGrid` keeps), and the neighbours found per particle; prints one JSON object.

    python bench/neighbour_scan.py [--particles 8000] [--steps 5] --backend taichi-cpu --json OUT

Keys: particles, steps, cells, particles_per_cell, candidates_27_cells, candidates_in_reach (means per
cell), neighbours_per_particle. Counted in numpy from the positions after `--steps` control steps.
"""

import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _emit import emit

from dexpour_ti import backend, cli


def counts(x: np.ndarray, cell: float) -> dict:
    """Per-cell candidate counts for positions x (n, 3) and cells of edge `cell` [m]."""
    members = defaultdict(list)
    for i, c in enumerate(map(tuple, np.floor(x / cell).astype(np.int64))):
        members[c].append(i)
    all27, reach = [], []
    for c, own in members.items():
        lo, hi = x[own].min(axis=0), x[own].max(axis=0)
        cand = [j for o in np.ndindex(3, 3, 3)
                for j in members.get((c[0] + o[0] - 1, c[1] + o[1] - 1, c[2] + o[2] - 1), [])]
        e = np.maximum(np.maximum(lo - x[cand], x[cand] - hi), 0.0)
        all27.append(len(cand))
        reach.append(int(((e**2).sum(axis=1) < cell * cell).sum()))
    return {"cells": len(members), "particles_per_cell": round(len(x) / len(members), 2),
            "candidates_27_cells": round(float(np.mean(all27)), 1),
            "candidates_in_reach": round(float(np.mean(reach)), 1)}


def main(argv: list[str] | None = None) -> None:
    parser = cli.parser(__doc__, json=True)
    parser.add_argument("--particles", type=cli.positive_int, default=8000)
    parser.add_argument("--steps", type=cli.positive_int, default=5)
    args = cli.parse(parser, argv)
    backend.init_backend(args.backend)
    import physics as bench_physics

    world, _ = bench_physics.build("fluid", 1, args.particles)
    if world.grid.brute_force:
        parser.error(f"{args.particles} particles take the all-pairs search: no cells to count")
    for k in range(args.steps):
        world.set_mug_target(None, bench_physics.POUR_ORIGIN, bench_physics.tilt_quat((k + 1) * world.cfg.ctrl_dt))
        world.step()
    n = int(world.num_active_particles()[0])
    out = counts(world.particle_positions()[0, :n].astype(np.float64), world.grid.cell_size)
    out["neighbours_per_particle"] = round(float(world.grid.num_neighbours.to_numpy()[0, :n].mean()), 1)
    emit({"particles": n, "steps": args.steps, **out, "backend": args.backend}, args.json)


if __name__ == "__main__":
    main()
