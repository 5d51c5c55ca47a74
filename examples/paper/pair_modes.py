r"""The cavity modes of a committed design on one model, with their parity about the cavity.

A near-degenerate pair of a square-symmetric cavity (the guide splits its doublet) is one
mode even and one odd under the mirror through the cavity. A gmsh mesh of the whole
device is not mirror symmetric and mixes the two; a mesh made of mirror halves (the
``*_sym`` models) does not. For each mode near the target: W0, Q, its energy share in
the cavity and its parity (+1 even, -1 odd, between: mixed). No sweep: about 0.5-1.5 min
for an SH model on 2 ranks (the optimizer's model on one rank).

    mpiexec -n 2 .venv/bin/python examples/paper/pair_modes.py examples/paper/fig07_h3.toml \
        docs/figures/paper/fig07_h3-design.txt remeshed remeshed_sym h h_sym
    .venv/bin/python examples/paper/pair_modes.py CONFIG DESIGN optimizer optimizer_sym
"""

import argparse
import os
import sys
import time

from pncdolfinx import _stack  # noqa: F401  (the FEniCSx stack's import order)


def main(argv=None) -> int:
    """Solve each model's modes near the target; print them (rank 0)."""
    from mpi4py import MPI

    from pncdolfinx.analysis.symmetry import parity_label
    from pncdolfinx.config import ConfigError, load_config, load_study, parse_design
    from pncdolfinx.optimize.convergence import (
        GLUED,
        MODELS,
        mirror_problem,
        mirrored,
        optimizer_model,
        refined,
    )
    from pncdolfinx.optimize.evaluate import with_design
    from pncdolfinx.params import ParameterError
    from pncdolfinx.spectrum import DeviceModel

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("config")
    p.add_argument("design", help="0/1 text file (docs/figures/paper/figNN-design.txt)")
    p.add_argument("models", nargs="+", help=f"from {', '.join(MODELS)}")
    p.add_argument("--W", type=float, default=None, help="where to look (default: the target)")
    p.add_argument("--nev", type=int, default=4)
    p.add_argument("--cache", default=None, help="mesh cache (default: $PNC_MESH_CACHE)")
    args = p.parse_args(argv)
    comm = MPI.COMM_WORLD
    bad = [m for m in args.models if m not in MODELS]
    if bad:
        p.error(f"unknown model(s) {', '.join(bad)}: choose from {', '.join(MODELS)}")
    glued = [m for m in args.models if m in GLUED]
    if glued and comm.size > 1:
        if comm.rank == 0:
            print(f"error: the optimizer's model ({', '.join(glued)}) runs on one rank: run "
                  "it without mpiexec", file=sys.stderr)
        return 2
    cache = args.cache or os.environ.get("PNC_MESH_CACHE")
    try:
        cfg, opt = load_config(args.config), load_study(args.config, "optimize")
        design = parse_design(args.design, 0)
    except (ConfigError, ParameterError) as e:
        if comm.rank == 0:
            print(f"error: {e}", file=sys.stderr)
        return 2
    why = mirror_problem(cfg, design, args.models)
    if why:  # (every rank: the same config)
        if comm.rank == 0:
            print(f"error: {args.config}: {why}", file=sys.stderr)
        return 2
    W = args.W if args.W is not None else opt.W
    for name in args.models:
        t0 = time.perf_counter()
        if name in GLUED:
            model = optimizer_model(mirrored(cfg) if name != "optimizer" else cfg, opt,
                                    design, cache=cache)
        else:
            model = DeviceModel(refined(with_design(cfg, design), name), opt.polarization,
                                comm=comm, cache=cache, reference=False)
        modes = model.modes(W, nev=args.nev)
        if comm.rank == 0:
            print(f"{name} ({model.dofs} dofs, {time.perf_counter() - t0:.0f} s):")
            for m in sorted(modes, key=lambda m: m.W.real):
                par = "" if m.parity is None else f", {parity_label(m.parity)} {m.parity:+.4f}"
                print(f"  W0 {m.W.real:.7f}  Q {m.Q:.4g}  {100 * m.fraction:.0f}% in the "
                      f"cavity{par}", flush=True)
        model.free()
        del model
    return 0


if __name__ == "__main__":
    sys.exit(main())
