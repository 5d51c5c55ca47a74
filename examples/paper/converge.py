"""Mesh convergence of an optimized filter: its resonance on the optimizer's model and refined.

For the design in RESULTS/best_design.npz (a ``pnc optimize CONFIG -o RESULTS`` run), or
the one given by ``--design`` (a committed 0/1 text file, docs/figures/paper/figNN-design.txt):
the cavity mode and a resolved sweep of T on the optimizer's own model, on the remeshed
device (P2), with cubic elements (P3) and on a finer P2 mesh. Writes
RESULTS/converge/converge.json (one summary per model, shift of W0 in linewidths),
a spectrum per model and the field at the optimizer's model's dip. Resumable: a model
already in converge.json is skipped, and each sweep keeps its solved points. With
``--probe``, T at each remeshed model's cavity modes that its sweep did not follow (a
pair's second mode outside the window: bright or dark) goes to
RESULTS/converge/<model>/probes.json. A committed design solved on the refined models
alone (``--design``, no optimizer's model in converge.json) follows the cavity mode
nearest the target, unless ``--follow W0,Q`` names its documented mode (numbers.json:
the case's ``optimizer`` ``mode``): of a near-degenerate pair, the same one. The models
``optimizer_sym``, ``remeshed_sym``, ``p3_sym`` and ``h_sym`` (asked for by name) mesh the
device (the optimizer's model: its exterior) as two mirror halves about the cavity: their
modes are exactly even or odd, so a pair is not mixed by the mesh, and
``--follow W0,Q,odd`` (or the optimizer's model's mode, which records its parity) picks
the member of that parity.

    mpiexec -n 2 .venv/bin/python examples/paper/converge.py CONFIG RESULTS [--models ...]

About 20-40 min on 2 cores for an SH filter of the paper's device (four models; the P3 and
finer models have 2-2.3x the dofs).
"""

import argparse
import os
import sys
from pathlib import Path

from pncdolfinx import _stack  # noqa: F401  (the FEniCSx stack's import order)


def main(argv=None) -> int:
    """Run the models that are not in converge.json yet; print the headline check."""
    import numpy as np
    from mpi4py import MPI

    from pncdolfinx.config import ConfigError, load_config, load_study, parse_design
    from pncdolfinx.optimize.convergence import (
        DEFAULT_MODELS,
        GLUED,
        MODELS,
        converge,
        mirror_problem,
        probe_modes,
        refresh,
    )
    from pncdolfinx.params import ParameterError

    def load_design(path: Path):
        if path.suffix != ".npz":
            return parse_design(str(path), 0)
        if not path.is_file():
            raise ConfigError(f"{path}: no such design (run pnc optimize, or give --design)")
        return np.load(path)["design"]

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("config")
    p.add_argument("results")
    p.add_argument("--models", default=",".join(DEFAULT_MODELS),
                   help=f"comma-separated, from {', '.join(MODELS)} (the *_sym models are "
                        "meshed as two mirror halves about the cavity: exactly even and odd "
                        "modes)")
    p.add_argument("--design", default=None,
                   help="design file (.npz of a GA run, .npy or 0/1 text; default: "
                        "RESULTS/best_design.npz)")
    p.add_argument("--follow", metavar="W0,Q[,even|odd]", default=None,
                   help="the cavity mode the refined models follow when converge.json has "
                        "no optimizer's model (a committed design: its documented mode, "
                        "numbers.json; with its parity, the member of a near-degenerate "
                        "pair of that parity); default: the optimizer's model's mode, else "
                        "the cavity mode nearest the target")
    p.add_argument("--max-solves", type=int, default=40)
    p.add_argument("--cache", default=None, help="mesh cache (default: $PNC_MESH_CACHE)")
    p.add_argument("--out-of-core", metavar="FOLDER", default=None,
                   help="write the MUMPS factors to FOLDER instead of memory (default: "
                        "$PNC_OUT_OF_CORE): slower, for models whose factors do not fit "
                        "in memory (the matrices stay in memory: see --low-memory)")
    p.add_argument("--low-memory", action="store_true",
                   help="solve the remeshed models with one matrix in memory at a time "
                        "(device and reference one after the other, each factorization "
                        "freed after its solve): slower, for models whose matrices do "
                        "not fit side by side")
    p.add_argument("--probe", action="store_true",
                   help="after the sweeps, solve T at each remeshed model's other cavity "
                        "modes (W0 and W0 -+ W0/(2Q)): bright or dark "
                        "(RESULTS/converge/<model>/probes.json)")
    p.add_argument("--refresh", action="store_true",
                   help="rebuild converge.json's summaries from the saved spectra (no solving)")
    args = p.parse_args(argv)
    comm = MPI.COMM_WORLD
    try:
        follow = _follow(args.follow)
        cfg = load_config(args.config)
        opt = load_study(args.config, "optimize")
        design = None if args.refresh else load_design(
            Path(args.design) if args.design else Path(args.results) / "best_design.npz")
    except (ConfigError, ParameterError) as e:  # every rank sees the same files
        if comm.rank == 0:
            print(f"error: {e}", file=sys.stderr)
        return 2
    if args.refresh:
        if comm.rank == 0:
            done = refresh(Path(args.results) / "converge", opt.W, progress=print)
            print(f"rebuilt the summaries of {', '.join(done)} from their spectra")
        return 0
    models = [m for m in args.models.split(",") if m]
    bad = [m for m in models if m not in MODELS]
    if bad:
        p.error(f"unknown model(s) {', '.join(bad)}: choose from {', '.join(MODELS)}")
    why = mirror_problem(cfg, design, models) if design is not None else None
    if why:  # (every rank: the same config)
        if comm.rank == 0:
            print(f"error: {args.config}: {why}", file=sys.stderr)
        return 2
    glued = [m for m in models if m in GLUED]
    if glued and opt.evaluator == "full":  # (every rank: the same config)
        if comm.rank == 0:
            print(f"error: {args.config}: [optimize] evaluator = \"full\" has no optimizer's "
                  "model to glue a design to (converge.py needs the pixel or condensed "
                  f"evaluator's exterior): leave out --models {','.join(glued)}",
                  file=sys.stderr)
        return 2
    if models == glued and comm.size > 1:
        # the optimizer's model is solved on rank 0 alone; on its own, under mpiexec, the
        # ranks then left PETSc in different states and hung in its clean-up at exit,
        # after the results were written (with a remeshed model after it they do not)
        if comm.rank == 0:
            print(f"error: --models {','.join(glued)} runs on one rank (rank 0 does all its "
                  "work): run it without mpiexec, or together with a remeshed model",
                  file=sys.stderr)
        return 2
    cache = args.cache or os.environ.get("PNC_MESH_CACHE")
    if args.out_of_core:
        from pncdolfinx.solvers.lu import set_out_of_core

        try:
            set_out_of_core(args.out_of_core)
        except ParameterError as e:  # (every rank: the same folder)
            if comm.rank == 0:
                print(f"error: {e}", file=sys.stderr)
            return 2

    def say(msg):
        print(msg, flush=True)

    done = converge(cfg, opt, design, comm=comm, outdir=Path(args.results) / "converge",
                    models=models, cache=cache, progress=say, max_solves=args.max_solves,
                    low_memory=args.low_memory, follow=follow)
    for name in models if args.probe else ():
        if name in GLUED:
            continue  # (its sweep follows the pair on the optimizer's model)
        if comm.rank == 0:
            say(f"{name}: T at the cavity modes its sweep did not follow")
        probes = probe_modes(cfg, opt, design, comm=comm, outdir=Path(args.results) / "converge",
                             model=name, cache=cache, low_memory=args.low_memory, progress=say)
        if comm.rank == 0 and not probes:
            say(f"{name}: no other cavity mode to probe")
        for pr in probes if comm.rank == 0 else ():
            say(f"{name}: mode {pr['W0']:.7f} (Q {pr['Q']:.4g}): T = "
                + " / ".join(f"{t:.4f}" for t in pr["T"]) + " at W0 - W0/(2Q), W0, W0 + W0/(2Q)")
    if comm.rank == 0:
        base = done.get("optimizer", {}).get("dip")
        if base:  # the headline check: the optimizer's dip is on its target
            off = base["offset_linewidths"]
            print(f"optimizer's model: dip {abs(off):.2f} linewidths from the target"
                  + ("" if abs(off) <= 1 else " (more than one)"))
    return 0


def _follow(text: str | None) -> dict | None:
    """``--follow W0,Q[,even|odd]`` as ``{"W0", "Q"[, "parity"]}``.

    A ConfigError names the problem.
    """
    from pncdolfinx.config import ConfigError

    if text is None:
        return None
    parts = text.split(",")
    parity = {"even": 1.0, "odd": -1.0}
    extra = {}
    if len(parts) == 3 and parts[2].strip() in parity:
        extra = {"parity": parity[parts.pop().strip()]}
    try:
        W0, Q = (float(x) for x in parts)
    except ValueError:
        raise ConfigError(f"--follow {text!r}: give the mode as W0,Q or W0,Q,even or "
                          "W0,Q,odd (for example 0.5190597,226751)") from None
    if not (W0 > 0 and Q > 0):
        raise ConfigError(f"--follow {text!r}: W0 and Q must be positive")
    return {"W0": W0, "Q": Q, **extra}


if __name__ == "__main__":
    sys.exit(main())
