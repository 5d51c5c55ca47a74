"""Evaluator benchmark: condensed versus full (remesh-everything), measured in one run.

On the default 21a x 14.7a drop filter (SH and P) at N = 60 (and N = 30): the one-off
precomputation of the condensed evaluator (time and memory), and the per-candidate time of
both evaluators on the same random feasible designs, with their ratio and the fitness
difference between them. Ends with the time of a paper-scale run (20 individuals x 1000
generations at 30 x 30 + 2000 at 60 x 60) extrapolated from the measured per-candidate
times, on 1 and 2 ranks (one evaluation group per rank).

    .venv/bin/python benchmarks/evaluator.py [--small] [--full-designs 2] [--designs 6]
"""

import argparse
import dataclasses
import resource
import tempfile
import time

from pncdolfinx import _stack  # noqa: F401
from pncdolfinx.optimize.condensed import CondensedEvaluator
from pncdolfinx.optimize.evaluate import FullEvaluator
from pncdolfinx.optimize.filters import random_feasible_designs
from pncdolfinx.params import PML, Cavity, DeviceConfig, Waveguide

TARGET = {"sh": 0.6263142, "inplane": 0.5243017}


def rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--small", action="store_true", help="a 9a x 6.7a device (quick check)")
    p.add_argument("--designs", type=int, default=6)
    p.add_argument("--full-designs", type=int, default=2)
    p.add_argument("--polarizations", nargs="*", default=["sh", "inplane"])
    args = p.parse_args()
    base = DeviceConfig()
    if args.small:
        base = DeviceConfig(waveguide=Waveguide(n_cols=9, n_rows=3),
                            pml=PML(left=6, right=6, bottom=1, top=1))
    per_candidate = {}
    with tempfile.TemporaryDirectory() as cache:
        for pol in args.polarizations:
            for N in (60, 30):
                cfg = dataclasses.replace(base, cavity=Cavity(N=N, H=2))
                W = TARGET[pol]
                m0 = rss_mib()
                t0 = time.perf_counter()
                ce = CondensedEvaluator(cfg, pol, W, cache=cache)
                pre = time.perf_counter() - t0
                m1 = rss_mib()
                ds = random_feasible_designs(N, args.designs, seed=1)
                t0 = time.perf_counter()
                cond = [ce.evaluate(d) for d in ds]
                tc = (time.perf_counter() - t0) / len(ds)
                line = (f"{pol:8s} N = {N}: exterior {ce.n_ext} dofs, boundary {len(ce.gamma)} "
                        f"dofs; precomputation {pre:.1f} s, +{m1 - m0:.0f} MiB peak RSS; "
                        f"condensed {tc:.3f} s per candidate")
                if N == 60 or args.full_designs:
                    fe = FullEvaluator(cfg, pol, W, cache=cache)
                    k = max(1, args.full_designs)
                    t0 = time.perf_counter()
                    full = [fe.evaluate(d) for d in ds[:k]]
                    tf = (time.perf_counter() - t0) / k
                    diff = max(abs(a.fitness - b.fitness) / abs(b.fitness)
                               for a, b in zip(cond, full, strict=False))
                    line += (f"; full {tf:.2f} s per candidate; ratio {tf / tc:.0f}x; "
                             f"max fitness difference {diff:.2e}")
                per_candidate[(pol, N)] = tc
                print(line, flush=True)
    for pol in args.polarizations:
        if (pol, 30) in per_candidate and (pol, 60) in per_candidate:
            evals30, evals60 = 19 * 1000 + 1, 19 * 2000 + 1  # elites are not re-evaluated
            total = evals30 * per_candidate[(pol, 30)] + evals60 * per_candidate[(pol, 60)]
            print(f"{pol}: paper-scale run ({evals30 + evals60} evaluations) extrapolated: "
                  f"{total / 3600:.1f} h on 1 rank, {total / 7200:.1f} h on 2 ranks "
                  f"(condensed evaluator, per-candidate times above)")


if __name__ == "__main__":
    main()
