"""Memory and time of a device's sweep step and mode solve, by default and with low_memory.

Builds a paper config's device (its committed design, remeshed P2 by default) as
``examples/paper/converge.py`` does, twice: with ``low_memory`` (one matrix at a time:
device and reference one after the other, each A(omega) assembled from its form and
freed with its factors after its solve, K shifted in place for the mode solve), then by
default (K and M of both problems assembled up front, both factorizations kept through
the sweep). Each time it solves the mode near the target, then one frequency of the
sweep (device and reference), then the next one, then a batch of three more as a sweep
solves them (``evaluate_many``: with low memory the device at the three, then the
reference, each analysed once). Prints, per rank, the peak resident memory of each step
(from /proc/self/status, reset before it), the times, and their ratios measured in this
run, and checks that the two routes give the same fluxes. Linux only.

    mpiexec -n 2 .venv/bin/python benchmarks/low_memory.py [CONFIG] [--design F] [--model M]

Default: the Fig. 9b in-plane filter on P2 (about 1 M dofs, 4-5 min on 2 ranks). Add
``--out-of-core FOLDER`` to put the factors on disk in both routes (the P3 route).
"""

import argparse
import gc
import os
import time
from pathlib import Path

from mpi4py import MPI
from out_of_core import peak_rss_mib  # (this folder's: the same reading of /proc)

from pncdolfinx import _stack  # noqa: F401

ROOT = Path(__file__).resolve().parents[1]


def steps(cfg, opt, comm, cache, low_memory: bool):
    """Peak RSS (MiB) and seconds of each step; the fluxes at W, the modes, the dofs."""
    from pncdolfinx.spectrum import DeviceModel

    out = {}

    def step(name, fn):
        comm.barrier()
        peak_rss_mib(reset=True)
        t0 = time.perf_counter()
        result = fn()
        comm.barrier()
        out[name] = (peak_rss_mib(), time.perf_counter() - t0)
        return result

    model = step("set-up", lambda: DeviceModel(cfg, opt.polarization, comm=comm, cache=cache,
                                               low_memory=low_memory))
    modes = step("mode solve", lambda: model.modes(opt.W, nev=4))
    fluxes = step("first frequency", lambda: model.evaluate(opt.W))
    # (by default the next frequency reuses the symbolic analysis; low memory redoes it)
    step("next frequency", lambda: model.evaluate(opt.W * (1 + 1e-5)))
    batch = [opt.W * (1 + k * 1e-5) for k in (2, 3, 4)]
    step(f"batch of {len(batch)}", lambda: list(model.evaluate_many(batch)))
    dofs = model.dofs
    model.free()
    model = None  # (dropped before the next route's model is built)
    gc.collect()
    return out, fluxes, [m.W for m in modes], dofs


def main() -> None:
    from pncdolfinx.config import load_config, load_study, parse_design
    from pncdolfinx.optimize.convergence import refined
    from pncdolfinx.optimize.evaluate import with_design
    from pncdolfinx.solvers import lu

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("config", nargs="?", default=str(ROOT / "examples/paper/fig09b_p_drop.toml"))
    p.add_argument("--design", default=str(ROOT / "docs/figures/paper/fig09b-design.txt"))
    p.add_argument("--model", default="remeshed", choices=("remeshed", "p3", "h"))
    p.add_argument("--out-of-core", metavar="FOLDER", default=None)
    args = p.parse_args()
    comm = MPI.COMM_WORLD
    cfg, opt = load_config(args.config), load_study(args.config, "optimize")
    cfg = refined(with_design(cfg, parse_design(args.design, 0)), args.model)
    cache = os.environ.get("PNC_MESH_CACHE")
    if args.out_of_core:
        lu.set_out_of_core(args.out_of_core)
    start = peak_rss_mib()
    low, f_low, m_low, dofs = steps(cfg, opt, comm, cache, low_memory=True)
    full, f_full, m_full, _ = steps(cfg, opt, comm, cache, low_memory=False)
    keys = ("P_in", "P_out", "P_in_ref", "P_out_ref")
    flux = max(abs(f_low[k] - f_full[k]) / abs(f_full[k]) for k in keys)
    mode = max(abs(a - b) / abs(b) for a, b in zip(sorted(m_low, key=lambda w: w.real),
                                                   sorted(m_full, key=lambda w: w.real),
                                                   strict=True))
    rows = comm.gather((start, low, full), root=0)
    if comm.rank == 0:
        print(f"{comm.size} rank(s), {Path(args.config).name} ({args.model}), {dofs} dofs, "
              f"W = {opt.W}" + (f", out of core in {args.out_of_core}" if args.out_of_core
                                else ""))
        for r, (s, a, b) in enumerate(rows):
            print(f"rank {r} (resident before: {s:.0f} MiB): peak RSS of each step, "
                  "low memory / default")
            for name in a:
                print(f"  {name:16s} {a[name][0]:7.0f} / {b[name][0]:7.0f} MiB "
                      f"({a[name][0] / b[name][0]:.2f})")
            peak_a, peak_b = max(v[0] for v in a.values()), max(v[0] for v in b.values())
            print(f"  {'largest':16s} {peak_a:7.0f} / {peak_b:7.0f} MiB ({peak_a / peak_b:.2f})")
        a, b = rows[0][1], rows[0][2]
        for name in a:
            print(f"time, {name:16s} {a[name][1]:6.1f} s low memory, {b[name][1]:6.1f} s "
                  f"default ({a[name][1] / b[name][1]:.2f})")
        batch = next(n for n in a if n.startswith("batch of "))
        n = int(batch.split()[-1])
        per = a[batch][1] / n
        print(f"low memory, a frequency in a batch of {n}: {per:.1f} s, against "
              f"{a['next frequency'][1]:.1f} s alone ({per / a['next frequency'][1]:.2f}) "
              f"and {b[batch][1] / n:.1f} s by default ({per / (b[batch][1] / n):.2f})")
        print(f"largest relative difference: fluxes {flux:.1e}, eigenfrequencies {mode:.1e}")


if __name__ == "__main__":
    main()
