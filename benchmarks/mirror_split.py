"""Mirror-symmetric exterior: the pixel evaluator's Gamma system solved as two halves.

With ``[resolution] mirror = true`` the exterior of the condensed and pixel evaluators is
meshed as two mirror halves about the cavity's vertical axis, so that the Gamma system of
a GA design (1/8 symmetric) commutes with the mirror and splits into its even and odd
halves (:class:`~pncdolfinx.solvers.dense.MirrorSplit`: two factorizations of n/2, a
quarter of the flops). On the default 21a x 14.7a drop filter (SH and P, N = 60 and 30 on
the 60 x 60 grid), in one run, on the same random feasible designs:

- per-candidate time on the whole exterior (the default);
- on the mirrored exterior, its Gamma system solved whole and by halves (the same
  evaluator, so that the ratio is the split's alone), with the largest fitness difference
  between the two (round-off) and against the whole exterior (the two meshes'
  discretization difference);
- the time of the Gamma solve alone, whole and by halves;
- the paper-scale extrapolation (20 individuals x 1000 generations at 30 x 30 + 2000 at
  60 x 60) on 2 ranks for each.

Each pass starts with an empty design cache and block memo. Run it with nothing else on
the machine (about 10 min, most of it the exteriors' precomputations).

    .venv/bin/python benchmarks/mirror_split.py [--designs 12] [--polarizations sh inplane]
        [--N 60 30] [--cache DIR]
"""

import argparse
import dataclasses
import tempfile
import time

import numpy as np
from threadpoolctl import threadpool_limits

from pncdolfinx import _stack  # noqa: F401
from pncdolfinx.optimize.convergence import mirrored
from pncdolfinx.optimize.filters import random_feasible_designs
from pncdolfinx.optimize.pixels import PixelEvaluator
from pncdolfinx.parallel import one_blas_thread
from pncdolfinx.params import Cavity, DeviceConfig
from pncdolfinx.solvers.dense import solve_refined

TARGET = {"sh": 0.6263142, "inplane": 0.5243017}


def per_candidate(pe, designs, passes: int = 2) -> float:
    """Best over ``passes`` of the mean time of one evaluation (cold caches each pass)."""
    best = np.inf
    for _ in range(passes):
        pe.cache.clear()
        pe.nested._memo = None
        t0 = time.perf_counter()
        for d in designs:
            pe.evaluate(d)
        best = min(best, (time.perf_counter() - t0) / len(designs))
    return best


def gamma_solve_times(pe, design, repeat: int = 10) -> tuple[float, float]:
    """Mean time of the Gamma solve alone: whole (single-precision LU refined), by halves."""
    w = pe.weights(design)
    T = pe.nested.schur(w, w, pe.omega, out=pe._S_ord.copy())
    out = []
    with one_blas_thread():
        for solve in (lambda: solve_refined(T, pe._g_ord, symmetric=True),
                      lambda: pe._split.solve(T, pe._g_ord, symmetric=True)):
            solve()
            t0 = time.perf_counter()
            for _ in range(repeat):
                solve()
            out.append((time.perf_counter() - t0) / repeat)
    return tuple(out)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--designs", type=int, default=12)
    p.add_argument("--polarizations", nargs="*", default=["sh", "inplane"])
    p.add_argument("--N", nargs="*", type=int, default=[60, 30])
    p.add_argument("--cache", help="reuse this mesh cache (default: a new temporary one)")
    args = p.parse_args()
    threadpool_limits(limits=1, user_api="blas")
    print("BLAS threads per process: 1 (one core, as each rank of a 2-rank run)", flush=True)
    times = {}
    with tempfile.TemporaryDirectory() as tmp:
        cache = args.cache or tmp
        for pol in args.polarizations:
            for N in args.N:
                cfg = dataclasses.replace(DeviceConfig(), cavity=Cavity(N=N, H=2))
                W = TARGET[pol]
                whole = PixelEvaluator(cfg, pol, W, grid=60, cache=cache)
                t0 = time.perf_counter()
                sym = PixelEvaluator(mirrored(cfg), pol, W, grid=60, cache=cache)
                pre = time.perf_counter() - t0
                ds = [whole.prepare(d)[0] for d in random_feasible_designs(N, args.designs,
                                                                           seed=2)]
                for pe in (whole, sym):
                    pe.evaluate(ds[0])  # (warm-up)
                t_whole = per_candidate(whole, ds)
                split = sym._split
                t_halves = per_candidate(sym, ds)
                f_halves = [sym.evaluate(d).fitness for d in ds]
                sym._split = None  # the same mirrored evaluator, its Gamma system whole
                t_one = per_candidate(sym, ds)
                f_one = [sym.evaluate(d).fitness for d in ds]
                sym._split = split
                f_whole = [whole.evaluate(d).fitness for d in ds]
                g_one, g_halves = gamma_solve_times(sym, ds[1])
                times[(pol, N)] = (t_whole, t_halves)
                print(f"{pol:8s} N = {N} (60 x 60 grid): Gamma {len(sym.gamma)} dofs, halves "
                      f"{split.sizes()}; mirrored exterior {sym.n_ext} dofs (whole "
                      f"{whole.n_ext}), built in {pre:.0f} s\n"
                      f"    per candidate: whole exterior {t_whole:.4f} s; mirrored, Gamma "
                      f"system whole {t_one:.4f} s, by halves {t_halves:.4f} s "
                      f"({t_one / t_halves:.2f}x; {t_whole / t_halves:.2f}x against the "
                      f"whole exterior)\n"
                      f"    Gamma solve alone: whole {1e3 * g_one:.1f} ms, by halves "
                      f"{1e3 * g_halves:.1f} ms ({g_one / g_halves:.2f}x)\n"
                      f"    max |fitness difference|: halves against whole system "
                      f"{max(abs(a - b) for a, b in zip(f_halves, f_one, strict=True)):.1e}, "
                      f"mirrored against whole exterior "
                      f"{max(abs(a - b) for a, b in zip(f_halves, f_whole, strict=True)):.1e}",
                      flush=True)
                del whole, sym
    for pol in args.polarizations:
        if (pol, 30) in times and (pol, 60) in times:
            evals30, evals60 = 19 * 1000 + 1, 19 * 2000 + 1  # elites are not re-evaluated
            for k, label in enumerate(("whole exterior", "mirrored exterior, halves")):
                total = evals30 * times[(pol, 30)][k] + evals60 * times[(pol, 60)][k]
                print(f"{pol}: paper-scale run ({evals30 + evals60} evaluations), {label}: "
                      f"{total / 120:.1f} min on 2 ranks", flush=True)


if __name__ == "__main__":
    main()
