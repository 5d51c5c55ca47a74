"""Optimization benchmark: time split per candidate and evaluations per second.

1. Time split of one candidate for random feasible designs at N = 30 and N = 60 on the
   default 21a x 14.7a SH drop filter (serial): the condensed evaluator (the default:
   filter, cavity mesh + assembly, solve) and the full evaluator (filter, mesh, assemble,
   solve).
2. Evaluations per second through the MPI driver (``pnc optimize``, the default pixel
   evaluator, 30 x 30) on 1 and 2 ranks, measured in this run by starting the driver under mpiexec:
   the steady rate (median over generations 1.. of new evaluations / wall time, from
   ``history.json``) and the rate with the set-up included.

    .venv/bin/python benchmarks/optimize.py [--small] [--designs 3] [--population 20]
        [--generations 30] [--rate-only] [--cache DIR]

``--small`` uses a 9a x 6.7a device (a quick check of the script itself).
"""

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pncdolfinx import _stack  # noqa: F401
from pncdolfinx.optimize.condensed import CondensedEvaluator
from pncdolfinx.optimize.evaluate import FullEvaluator
from pncdolfinx.optimize.filters import random_feasible_designs
from pncdolfinx.params import PML, Cavity, DeviceConfig, Waveguide

SMALL = {"waveguide": Waveguide(n_cols=9, n_rows=3), "pml": PML(left=6, right=6, bottom=1,
                                                               top=1)}


def time_split(cfg: DeviceConfig, n: int, cache: str) -> None:
    for N in (30, 60):
        c = dataclasses.replace(cfg, cavity=Cavity(N=N, H=2))
        designs = random_feasible_designs(N, n)
        for cls, keys in ((CondensedEvaluator, ("filter", "mesh_assemble", "solve")),
                          (FullEvaluator, ("filter", "mesh", "assemble", "solve"))):
            t0 = time.perf_counter()
            ev = cls(c, "sh", 0.6263142, cache=cache)
            setup = time.perf_counter() - t0
            rows = [ev.evaluate(d) for d in designs]
            split = {k: np.mean([r.seconds[k] for r in rows]) for k in keys}
            total = sum(split.values())
            print(f"N = {N}, {cls.__name__}: set-up {setup:.1f} s; per candidate "
                  f"{total:.3f} s = " + ", ".join(f"{k} {v:.3f} s" for k, v in split.items())
                  + f"; fitness {[round(r.fitness, 4) for r in rows]}", flush=True)


DRIVER = """
import json, sys, time
from mpi4py import MPI
from pncdolfinx.config import load_config, load_study
from pncdolfinx.cli import main
t0 = time.perf_counter()
rc = main(["optimize", sys.argv[1], "-o", sys.argv[2], "--no-spectrum", "--cache", sys.argv[3]])
if MPI.COMM_WORLD.rank == 0:
    res = json.load(open(sys.argv[2] + "/result.json"))
    print("RESULT", json.dumps({"seconds": time.perf_counter() - t0,
                                "evaluations": res["evaluations"]}))
"""


def eval_rate(small: bool, population: int, generations: int, cache: str) -> None:
    toml = [f"[optimize]\nN = 30\ngenerations = {generations}\nrefine_generations = 0\n"
            f"population = {population}\n"]
    if small:
        toml.append("[waveguide]\nn_cols = 9\nn_rows = 3\n[pml]\nleft = 6\nright = 6\n"
                    "bottom = 1\ntop = 1\n")
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "b.toml"
        cfg.write_text("\n".join(toml))
        mpiexec = str(Path(sys.executable).with_name("mpiexec"))
        rates = {}
        for n in (1, 2):
            out = Path(tmp) / f"o{n}"
            proc = subprocess.run([mpiexec, "-n", str(n), sys.executable, "-c", DRIVER,
                                   str(cfg), str(out), cache], capture_output=True, text=True)
            line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT")]
            if not line:
                print(proc.stdout[-2000:], proc.stderr[-2000:])
                raise SystemExit("driver failed")
            r = json.loads(line[0][7:])
            timing = json.loads((out / "history.json").read_text())["timing"][1:]
            steady = [t for t in timing if t["new_evaluations"]]
            rates[n] = float(np.median([t["evaluations_per_second"] for t in steady]))
            new = sum(t["new_evaluations"] for t in timing)
            print(f"{n} rank(s): steady {rates[n]:.2f} new evaluations/s (median of "
                  f"{len(steady)} generations, {new} new evaluations); with set-up: "
                  f"{r['evaluations']} evaluations in {r['seconds']:.1f} s", flush=True)
        print(f"speed-up 2 ranks / 1 rank: {rates[2] / rates[1]:.2f}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--small", action="store_true")
    p.add_argument("--designs", type=int, default=3)
    p.add_argument("--population", type=int, default=20)
    p.add_argument("--generations", type=int, default=30)
    p.add_argument("--rate-only", action="store_true",
                   help="only part 2 (the MPI driver's evaluations per second)")
    p.add_argument("--cache", help="reuse this mesh cache (default: a new temporary one)")
    args = p.parse_args()
    cfg = DeviceConfig(**SMALL) if args.small else DeviceConfig()
    with tempfile.TemporaryDirectory() as tmp:
        cache = args.cache or tmp
        if not args.rate_only:
            time_split(cfg, args.designs, cache)
        eval_rate(args.small, args.population, args.generations, cache)


if __name__ == "__main__":
    main()
