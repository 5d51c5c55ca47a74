"""Calibrate the hole radius r/a and the frequency unit W against the paper's band gaps.

The paper (Dong, Wang, Zhang) does not state r/a; it states the complete gaps of its lattice:
SH 0.346-0.781 (77.2%) and in-plane 0.392-0.616 (44.4%), and prints W = omega a/(pi c_t).
Relative gap widths do not depend on the frequency unit, so they fix r/a; the absolute
edges then tell which unit the numbers follow. This script tabulates the gap edges against
r/a for both polarizations at two mesh resolutions, fits r/a to the four edges at the fine
resolution, and prints a Markdown report (the content of docs/calibration.md).

Runtime: about 2 minutes on 2 cores. Run: ``.venv/bin/python examples/calibrate_lattice.py``
"""

import argparse
import math

from scipy.optimize import minimize_scalar

from pncdolfinx import _stack  # noqa: F401
from pncdolfinx.analysis.gaps import find_gaps
from pncdolfinx.geometry.layouts import unit_cell
from pncdolfinx.meshing import create_mesh
from pncdolfinx.params import Lattice, Material, Resolution
from pncdolfinx.solvers.bloch import BlochProblem, band_structure, high_symmetry_path

PAPER = {"sh": (0.346, 0.781, 0.772), "inplane": (0.392, 0.616, 0.444)}
RESOLUTIONS = {"coarse": Resolution(h_bulk=0.1, ligament_elements=2),
               "fine": Resolution(h_bulk=0.05, ligament_elements=4)}


def gaps_at(r: float, res: Resolution, n_per_segment: int = 12) -> dict:
    """Widest complete gap (W = f a / c_t) of each polarization at hole radius r."""
    dm = create_mesh(unit_cell(Lattice(r_over_a=r)), res)
    ks, _, _ = high_symmetry_path(("G", "X", "M", "G"), n_per_segment)
    out = {}
    for pol in ("sh", "inplane"):
        prob = BlochProblem(dm.mesh, polarization=pol, lam_hat=Material().lam_hat,
                            degree=res.degree)
        W = band_structure(prob, ks, 6) / (2 * math.pi)
        out[pol] = max(find_gaps(W), key=lambda g: g.relative)
    return out


def misfit(r: float, res: Resolution) -> float:
    """Sum of squared relative deviations of the four gap edges from the paper's."""
    g = gaps_at(r, res)
    return sum(((g[p].lower - PAPER[p][0]) / PAPER[p][0]) ** 2
               + ((g[p].upper - PAPER[p][1]) / PAPER[p][1]) ** 2 for p in PAPER)


def main() -> None:
    """Print the calibration table and the fitted r/a."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--radii", type=float, nargs="*",
                   default=[0.46, 0.465, 0.47, 0.4725, 0.475, 0.4775, 0.48, 0.485])
    args = p.parse_args()
    print("| r/a | mesh | SH lower | SH upper | SH rel. | in-plane lower | in-plane upper "
          "| in-plane rel. |")
    print("|---|---|---|---|---|---|---|---|")
    for r in args.radii:
        for name, res in RESOLUTIONS.items():
            g = gaps_at(r, res)
            print(f"| {r:.4f} | {name} | {g['sh'].lower:.4f} | {g['sh'].upper:.4f} | "
                  f"{100 * g['sh'].relative:.1f}% | {g['inplane'].lower:.4f} | "
                  f"{g['inplane'].upper:.4f} | {100 * g['inplane'].relative:.1f}% |", flush=True)
    fit = minimize_scalar(misfit, bounds=(0.465, 0.485), args=(RESOLUTIONS["fine"],),
                          method="bounded", options={"xatol": 2e-4})
    r = float(fit.x)
    g = gaps_at(r, RESOLUTIONS["fine"])
    print(f"\nbest fit r/a = {r:.4f} (fine mesh), rms edge deviation "
          f"{math.sqrt(fit.fun / 4) * 100:.2f}%")
    for pol, (lo, hi, rel) in PAPER.items():
        gp = g[pol]
        print(f"  {pol:8s} W = f a/c_t: {gp.lower:.4f}-{gp.upper:.4f} ({100 * gp.relative:.1f}%)"
              f"  paper {lo}-{hi} ({100 * rel:.1f}%);  with the printed W = omega a/(pi c_t) "
              f"the same gap would read {2 * gp.lower:.4f}-{2 * gp.upper:.4f}")


if __name__ == "__main__":
    main()
