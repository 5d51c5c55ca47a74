"""Paper-scale checks on the full 21a x 14.7a device (marker ``paper``: ``make test-paper``).

They do not fit CI's 90 minutes: the optimizer's model of the default device has 5e5 dofs,
and each final sweep solves it 50-60 times.
"""

from dataclasses import replace

import pytest
from conftest import ROOT

DESIGN = ROOT / "docs/figures/designs/ga-sh-0.6263142-h2-60x60.txt"


@pytest.mark.paper
def test_optimized_sh_cavity_shows_every_resonance_on_its_own_model(tmp_path, mesh_cache):
    """The GA's SH cavity (W = 0.6263142, H = 2a) on the model it was optimized on.

    The first sweep of this design (25 frequencies) showed one dip with Q estimates 17x
    apart; the remeshed device showed a narrow dip, a Fano maximum and a broad dip. The
    pole-guided, eigenfrequency-seeded sweep must find the same three lines on the
    optimizer's model, resolve both cavity modes, and flag every line whose Q estimates
    disagree.
    """
    from mpi4py import MPI

    from pncdolfinx.config import load_config, parse_design
    from pncdolfinx.optimize.final import final_spectra
    from pncdolfinx.optimize.run import Optimization

    cfg = load_config(ROOT / "examples/optimize_sh_drop.toml")
    cfg = replace(cfg, cavity=replace(cfg.cavity, N=60))
    design = parse_design(str(DESIGN), 60)
    # the design was optimized on the condensed evaluator's gmsh cavity mesh
    opt = Optimization(polarization="sh", W=0.6263142, N=60, refine_generations=0,
                       evaluator="condensed")
    res = final_spectra(cfg, opt, design, comm=MPI.COMM_WORLD, outdir=tmp_path,
                        cache=mesh_cache)
    own, remeshed = res["optimizer"], res["remeshed"]
    assert [r.kind for r in own.resonances] == [r.kind for r in remeshed.resonances]
    assert len(own.modes) == 2 and all(m["resolved"] for m in own.modes), own.modes
    narrow, broad = own.modes
    assert narrow["Q"] > 5 * broad["Q"]
    assert abs(broad["W0"] - opt.W) < broad["fwhm"]  # the optimized mode sits on the target
    for r, est in zip(own.resonances, own.q_estimates, strict=True):
        if est.get("own_pole") is False:  # the maximum between the dips: no Q of its own
            assert r.kind == "peak" and est["agreement"]["flag"]
            continue
        assert r.samples_in_fwhm >= 5
        qs = [est[k]["Q"] for k in ("fwhm", "rational", "eigen") if "Q" in est.get(k, {})]
        assert len(qs) == 3, est
        # the same pole two ways: the AAA fit of the sweep and the eigenfrequency
        assert est["rational"]["Q"] == pytest.approx(est["eigen"]["Q"], rel=1e-3)
        assert max(qs) / min(qs) - 1 <= 0.05 or est["agreement"]["flag"], est
    dips = [r for r in own.resonances if r.kind == "dip"]
    assert max(r.efficiency for r in dips) > 0.95
