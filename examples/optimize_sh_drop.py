"""GA optimization of an SH drop filter at the paper's W = 0.6263142, H = 2a (Fig. 3b).

Runs the configuration ``examples/optimize_sh_drop.toml`` (the paper's 21a x 14.7a device,
30 x 30 cavity, 20 individuals x 300 generations, condensed evaluator) through the same
driver as ``pnc optimize`` (resumable: rerun with ``--resume`` after an interruption), then
reports the drop efficiency and Q of the optimized cavity from its spectrum. On 2 cores with
``mpiexec -n 2`` it takes about 15 minutes; ``--generations 3`` makes a quick check.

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
        spec = json.loads((Path(args.output) / "spectrum.json").read_text())
        print(f"best E/E_ref = {result['best_fitness']:.4g} after "
              f"{result['evaluations']} evaluations")
        for r, est in zip(spec["resonances"], spec["q_estimates"], strict=True):
            print(f"{r['kind']} at W0 = {r['W0']:.7f}: efficiency {100 * r['efficiency']:.1f}%,"
                  f" Q = {r['Q']:.4g} (FWHM), {est.get('eigen', {}).get('Q', float('nan')):.4g}"
                  " (eigenvalue)")
        # headline check: the optimized cavity lowers the output energy at the target
        assert result["best_fitness"] < 1.0, "the GA did not find a dropping cavity"


if __name__ == "__main__":
    main()
