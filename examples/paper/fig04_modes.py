"""Fig. 4: the Fig. 3b cavity's mode on the three model sizes, with P2 and P3 elements.

The same cavity (docs/figures/paper/fig03b-design.txt) in the 19a x 12.7a, 21a x 14.7a and
23a x 16.7a devices (examples/paper/fig04_model_*.toml): the complex eigenfrequency of its
cavity mode on each remeshed device, P2 and P3, so that a change of Q with the model size
can be told from the discretization's change of Q. Writes RESULTS/modes.json (resumable:
a case already there is skipped).

    mpiexec -n 2 .venv/bin/python examples/paper/fig04_modes.py [-o results/paper/fig04]

About 12 min on 2 cores (three P2 and three P3 eigenvalue solves, 0.4 to 1.5 M dofs).
"""

import argparse
import json
import sys
import time
from pathlib import Path

from pncdolfinx import _stack  # noqa: F401  (the FEniCSx stack's import order)

HERE = Path(__file__).resolve().parent
MODELS = {"19a x 12.7a": "fig04_model_19x12.7.toml", "21a x 14.7a": "fig04_model_21x14.7.toml",
          "23a x 16.7a": "fig04_model_23x16.7.toml"}


def main(argv=None) -> int:
    """Solve the cases not in modes.json yet; print one line per case."""
    import os

    from mpi4py import MPI

    from pncdolfinx.atomic import write_json
    from pncdolfinx.config import load_config, load_study
    from pncdolfinx.optimize.convergence import refined
    from pncdolfinx.resonance import find_modes

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-o", "--output", default="results/paper/fig04")
    p.add_argument("--cache", default=None, help="mesh cache (default: $PNC_MESH_CACHE)")
    args = p.parse_args(argv)
    comm = MPI.COMM_WORLD
    cache = args.cache or os.environ.get("PNC_MESH_CACHE")
    out = Path(args.output)
    path = out / "modes.json"
    done = json.loads(path.read_text()) if comm.rank == 0 and path.exists() else {}
    done = comm.bcast(done, root=0)
    for size, name in MODELS.items():
        cfg = load_config(HERE / name)
        search = load_study(HERE / name, "mode")
        for model, degree in (("remeshed", 2), ("p3", 3)):
            key = f"{size}, P{degree}"
            if key in done:
                continue
            t0 = time.perf_counter()
            res = find_modes(refined(cfg, model), search, comm=comm, cache=cache)
            best = res.modes[0]
            done[key] = {"model": size, "degree": degree, "W0": best.W.real, "Q": best.Q,
                         "fraction": best.fraction, "seconds": time.perf_counter() - t0}
            if comm.rank == 0:
                print(f"{key}: W0 = {best.W.real:.7f}, Q = {best.Q:.5g} "
                      f"({100 * best.fraction:.1f}% in the cavity, "
                      f"{done[key]['seconds']:.0f} s)", flush=True)
                out.mkdir(parents=True, exist_ok=True)
                write_json(path, done)
    return 0


if __name__ == "__main__":
    sys.exit(main())
