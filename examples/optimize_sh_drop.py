"""GA optimization of an SH drop filter at the paper's W = 0.6263142, H = 2a (Fig. 3b).

Runs the configuration ``examples/optimize_sh_drop.toml`` (the paper's 21a x 14.7a device,
20 individuals, 30 x 30 for 500 generations then 60 x 60 for 300, pixel evaluator)
through the same driver as ``pnc optimize`` (resumable: rerun with ``--resume`` after an
interruption), then reports the drop efficiency and Q of the optimized cavity from its
spectrum on the optimizer's mesh (and on the remeshed device, ``remeshed/``). On 2 cores
with ``mpiexec -n 2`` it takes about 35 minutes; ``--generations 3`` shortens the first
stage for a quick check.

    mpiexec -n 2 .venv/bin/python examples/optimize_sh_drop.py [--generations G] [--resume]
"""

import argparse
import json
from pathlib import Path

from pncdolfinx.cli import main as pnc

HERE = Path(__file__).parent


def main() -> None:
    """Run the optimization and check that the optimized cavity drops the guided wave."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--generations", type=int)
    p.add_argument("--resume", action="store_true")
    p.add_argument("-o", "--output", default="results/optimize_sh_drop")
    args = p.parse_args()
    argv = ["optimize", str(HERE / "optimize_sh_drop.toml"), "-o", args.output]
    if args.generations:
        argv += ["--generations", str(args.generations)]
    if args.resume:
        argv.append("--resume")
    if pnc(argv) != 0:
        raise SystemExit("the optimization failed")
    from mpi4py import MPI

    if MPI.COMM_WORLD.rank == 0:
        result = json.loads((Path(args.output) / "result.json").read_text())
        print(f"best E/E_ref = {result['best_fitness']:.4g} after "
              f"{result['evaluations']} evaluations")
        for where, path in (("optimizer's mesh", "spectrum.json"),
                            ("remeshed device", "remeshed/spectrum.json")):
            spec = json.loads((Path(args.output) / path).read_text())
            for r, est in zip(spec["resonances"], spec["q_estimates"], strict=True):
                fits = ", ".join(f"{est[k]['Q']:.4g} ({k})" for k in ("fano", "rational", "eigen")
                                 if "Q" in est.get(k, {}))
                print(f"[{where}] {r['kind']} at W0 = {r['W0']:.7f}: efficiency "
                      f"{100 * r['efficiency']:.1f}%, Q = {r['Q']:.4g} (FWHM), {fits}")
        # headline check: the optimized cavity lowers the output energy at the target
        assert result["best_fitness"] < 1.0, "the GA did not find a dropping cavity"


if __name__ == "__main__":
    main()
