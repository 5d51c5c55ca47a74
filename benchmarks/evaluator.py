"""Evaluator benchmark: pixel, gmsh-cavity condensed and full evaluators, in one run.

On the default 21a x 14.7a drop filter (SH and P) at N = 60 and N = 30, both on the 60 x 60
pixel grid of the two GA stages: the one-off precomputation (time and memory), the
per-candidate time of the pixel evaluator (candidates assembled from pixel matrices; also
for mutants of one parent, as in a GA's late generations, where the memo of block Schur
complements is reused), the
gmsh-cavity condensed evaluator (each cavity meshed by gmsh) and the remesh-everything
evaluator, on the same random feasible designs, with their ratios and fitness differences.
Ends with the time of a paper-scale run (20 individuals x 1000 generations at 30 x 30 +
2000 at 60 x 60) extrapolated from the measured pixel-evaluator times, on 1 and 2 ranks.
Run it with nothing else on the machine.

    .venv/bin/python benchmarks/evaluator.py [--small] [--full-designs 2] [--designs 8]
        [--polarizations sh inplane] [--N 60 30] [--cache DIR]
"""

import argparse
import dataclasses
import resource
import tempfile
import time

from threadpoolctl import threadpool_limits

from pncdolfinx import _stack  # noqa: F401
from pncdolfinx.optimize.condensed import CondensedEvaluator
from pncdolfinx.optimize.evaluate import FullEvaluator
from pncdolfinx.optimize.filters import random_feasible_designs
from pncdolfinx.optimize.pixels import PixelEvaluator
from pncdolfinx.params import PML, Cavity, DeviceConfig, Waveguide

TARGET = {"sh": 0.6263142, "inplane": 0.5243017}


def rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def children(pe, parent, n: int, rate: float = 0.02) -> float:
    """Per-candidate time of feasible mutants of ``parent`` (a GA's late generations)."""
    import numpy as np

    from pncdolfinx.geometry.design import decode, encode

    rng = np.random.default_rng(5)
    genes = encode(parent)
    kids = []
    while len(kids) < n:
        g = genes ^ (rng.random(len(genes)) < rate).astype(genes.dtype)
        d, key, violation = pe.prepare(decode(g, parent.shape[0]))
        if not violation and key not in pe.cache:
            kids.append(d)
    t0 = time.perf_counter()
    for d in kids:
        pe.evaluate(d)
    return (time.perf_counter() - t0) / n


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--small", action="store_true", help="a 9a x 6.7a device (quick check)")
    p.add_argument("--designs", type=int, default=8)
    p.add_argument("--full-designs", type=int, default=0)
    p.add_argument("--polarizations", nargs="*", default=["sh", "inplane"])
    p.add_argument("--N", nargs="*", type=int, default=[60, 30])
    p.add_argument("--cache", help="reuse this mesh cache (default: a new temporary one)")
    p.add_argument("--threads", type=int, default=1,
                   help="BLAS threads (default 1: one core, as each rank of a 2-rank run)")
    args = p.parse_args()
    threadpool_limits(limits=args.threads, user_api="blas")
    print(f"BLAS threads per process: {args.threads}", flush=True)
    base = DeviceConfig()
    if args.small:
        base = DeviceConfig(waveguide=Waveguide(n_cols=9, n_rows=3),
                            pml=PML(left=6, right=6, bottom=1, top=1))
    per_candidate = {}
    with tempfile.TemporaryDirectory() as tmp:
        cache = args.cache or tmp
        for pol in args.polarizations:
            for N in args.N:
                cfg = dataclasses.replace(base, cavity=Cavity(N=N, H=2))
                W = TARGET[pol]
                m0 = rss_mib()
                t0 = time.perf_counter()
                pe = PixelEvaluator(cfg, pol, W, grid=60, cache=cache)
                pre = time.perf_counter() - t0
                m1 = rss_mib()
                ds = [pe.prepare(d)[0] for d in random_feasible_designs(N, args.designs,
                                                                        seed=1)]
                pe.evaluate(ds[0])  # first factorization: MUMPS's symbolic analysis
                t0 = time.perf_counter()
                pix = [pe.evaluate(d) for d in ds[1:]]
                tp = (time.perf_counter() - t0) / len(pix)
                t_solve = sum(e.seconds["solve"] for e in pix) / len(pix)
                tk = children(pe, ds[1], args.designs)
                ce = CondensedEvaluator(cfg, pol, W, cache=cache, segments_per_pixel=60 // N)
                t0 = time.perf_counter()
                cond = [ce.evaluate(d) for d in ds[1:]]
                tc = (time.perf_counter() - t0) / len(cond)
                diff = max(abs(a.fitness - b.fitness) for a, b in zip(pix, cond, strict=True))
                line = (f"{pol:8s} N = {N} (60 x 60 grid): exterior {pe.n_ext} dofs, boundary "
                        f"{len(pe.gamma)} dofs, cavity {pe.pixels.n_dofs} dofs; "
                        f"precomputation {pre:.1f} s, +{m1 - m0:.0f} MiB peak RSS\n"
                        f"    pixel {tp:.4f} s per candidate (condensation + solve "
                        f"{t_solve:.4f} s); GA-like children of one parent (2% of the "
                        f"genes flipped) {tk:.4f} s, the block memo reused; "
                        f"gmsh cavity {tc:.4f} s; ratio {tc / tp:.1f}x; max |fitness "
                        f"difference| {diff:.2e}")
                if args.full_designs:
                    fe = FullEvaluator(cfg, pol, W, cache=cache)
                    k = args.full_designs
                    t0 = time.perf_counter()
                    full = [fe.evaluate(d) for d in ds[1:k + 1]]
                    tf = (time.perf_counter() - t0) / k
                    diff = max(abs(a.fitness - b.fitness) for a, b in zip(pix, full,
                                                                          strict=False))
                    line += (f"\n    full {tf:.2f} s per candidate; ratio to pixel "
                             f"{tf / tp:.0f}x; max |fitness difference| {diff:.2e}")
                per_candidate[(pol, N)] = tp
                print(line, flush=True)
    for pol in args.polarizations:
        if (pol, 30) in per_candidate and (pol, 60) in per_candidate:
            evals30, evals60 = 19 * 1000 + 1, 19 * 2000 + 1  # elites are not re-evaluated
            total = evals30 * per_candidate[(pol, 30)] + evals60 * per_candidate[(pol, 60)]
            print(f"{pol}: paper-scale run ({evals30 + evals60} evaluations) extrapolated: "
                  f"{total / 60:.1f} min on 1 rank, {total / 120:.1f} min on 2 ranks "
                  f"(pixel evaluator, per-candidate times above)")


if __name__ == "__main__":
    main()
