"""Fig. 16 with closed guides: does the cavity's Q follow two-port coupled-mode theory?

A single standing-wave mode between two open W1 guides decays into four guide directions
alike, at the rate Gamma (its Q is Q_open, the D = 2a run ``fig16a_d2``). Where each guide
ends k cells past the cavity (``RaisingFilter.ends = k``), the wave the mode sends towards
the dead end comes back with the round-trip phase theta_k = theta_0 + 2 k_B a k (k_B the
guided mode's Bloch wavenumber at the resonance) and adds to the wave it sends the other
way, so each guide takes (1 + cos theta_k) times its open rate:

    Q_k = Q_open / (1 + cos(theta_0 + 2 k_B a k)),

and the raised power is 100% whatever k (two equal channels, by the device's inversion
symmetry about the cavity). This script computes k_B from the waveguide's supercell
dispersion (an independent computation: no run of the closed device enters it), fits the
one phase theta_0 to the closed runs with k >= 1 (ends = 0 puts the plug within the
cavity's near field, where a phase alone does not describe the end), and prints and
writes the predicted and the measured Q of every run.

    .venv/bin/python examples/paper/fig16c_cmt.py -o results/paper/fig16c_cmt

(about a minute on one rank or two, after the ``pnc spectrum`` runs of ``fig16a_d2`` and
``fig16c_d2_ends{0,1,2,3}``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parent))  # collect.py, beside this script
CONFIG = ROOT / "examples" / "paper" / "fig16c_d2_ends0.toml"


def _peak_mode(folder: Path) -> dict:
    """W0, Q (eigen) and raised power of the highest raising peak of a saved spectrum."""
    from collect import _peak  # the peak and its cavity mode, as the tables read them

    path = folder / "spectrum.json"
    if not path.exists():
        raise SystemExit(f"{path}: no spectrum; run its `pnc spectrum` command first (see "
                         "docs/reproduction.md, Fig. 16)")
    pk = _peak(json.loads(path.read_text()))
    if pk is None:
        raise SystemExit(f"{path}: no raising peak in the window")
    if pk["Q_eigen"] is None:
        raise SystemExit(f"{path}: no cavity mode within the peak's width")
    return {"W0": pk["W0"], "Q": pk["Q_eigen"], "efficiency": pk["efficiency"]}


def bloch_wavenumber(W: float, cache: str | None) -> float:
    """k_x a of the guided SH branch of the configs' W1 guide at frequency W."""
    from pncdolfinx.bands import compute_bands
    from pncdolfinx.config import load_config
    from pncdolfinx.params import Bands

    cfg = load_config(CONFIG)
    study = Bands(polarizations=("sh",), n_per_segment=3, n_interior=0, supercell=True,
                  n_kx=41, targets_sh=(W,))
    guide = compute_bands(cfg, study, cache=cache).waveguide["sh"]
    crossings = guide.crossings(W)
    if len(crossings) != 1:
        raise SystemExit(f"expected one guided SH branch at W = {W}, found {crossings}")
    return float(crossings[0][0])


def fit_phase(q_open: float, ends: np.ndarray, q: np.ndarray, step: float) -> float:
    """theta_0 minimizing the squared log-error of Q_open / (1 + cos(theta_0 + step k))."""
    grid = np.linspace(0.0, 2 * np.pi, 72001)[:-1]
    pred = q_open / np.maximum(1 + np.cos(grid[:, None] + step * ends[None, :]), 1e-12)
    err = ((np.log(pred) - np.log(q)[None, :]) ** 2).sum(axis=1)
    return float(grid[np.argmin(err)])


def main(argv=None) -> int:
    """Fit theta_0, compare every closed run's Q with coupled-mode theory, write cmt.json."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", default=str(ROOT / "results" / "paper"))
    p.add_argument("-o", "--output", default=str(ROOT / "results" / "paper" / "fig16c_cmt"))
    p.add_argument("--cache", default=None, help="mesh cache folder")
    args = p.parse_args(argv)
    res = Path(args.results)
    open_ = _peak_mode(res / "fig16a_d2")
    closed = {k: _peak_mode(res / f"fig16c_d2_ends{k}") for k in range(4)}
    kb = bloch_wavenumber(open_["W0"], args.cache)
    step = 2 * kb  # round-trip phase per cell of the guide's length past the cavity
    ks = np.array([k for k in closed if k >= 1])
    theta0 = fit_phase(open_["Q"], ks, np.array([closed[k]["Q"] for k in ks]), step)
    rows = []
    for k, m in closed.items():
        pred = open_["Q"] / (1 + np.cos(theta0 + step * k))
        rows.append({"ends": k, "W0": m["W0"], "Q": m["Q"], "Q_cmt": float(pred),
                     "efficiency": m["efficiency"], "fitted": bool(k >= 1)})
    out = {"Q_open": open_["Q"], "W0_open": open_["W0"], "kB_a": kb,
           "theta0": theta0, "rows": rows}
    from mpi4py import MPI

    if MPI.COMM_WORLD.rank != 0:  # (the dispersion runs on every rank; one writes)
        return 0
    folder = Path(args.output)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "cmt.json").write_text(json.dumps(out, indent=1) + "\n")
    print(f"open guides (fig16a_d2): W0 = {open_['W0']:.7f}, Q = {open_['Q']:,.0f}")
    print(f"guided SH branch at W0: k_B a = {kb:.4f} ({kb / np.pi:.4f} pi); fitted "
          f"theta_0 = {np.degrees(theta0):.1f} deg")
    for r in rows:
        print(f"  ends = {r['ends']}: W0 = {r['W0']:.7f}, raised {100 * r['efficiency']:.1f}%, "
              f"Q = {r['Q']:,.0f}, coupled-mode theory {r['Q_cmt']:,.0f} "
              f"({'fitted' if r['fitted'] else 'not fitted: near field'})")
    print(f"wrote {folder / 'cmt.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
