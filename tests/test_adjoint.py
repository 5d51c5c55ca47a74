"""Adjoint density optimizer: exact gradients, no spurious void modes, the map's pieces."""

import numpy as np
import pytest
from conftest import small_optimize_toml, tiny_filter

from pncdolfinx.optimize.adjoint import AdjointObjective, DensityMap, adjoint_schedule
from pncdolfinx.optimize.pixels import PixelEvaluator

W = {"sh": 0.5958, "inplane": 0.5243}


@pytest.mark.parametrize("q", [None, 300.0])
@pytest.mark.parametrize("pol", ["sh", pytest.param("inplane", marks=pytest.mark.slow)])
def test_gradient_matches_central_differences(pol, q, mesh_cache):
    """dJ/dx from one adjoint solve against central differences on random grey designs."""
    N = 6
    ev = PixelEvaluator(tiny_filter(N), pol, W[pol], grid=2 * N, cache=mesh_cache, q_smooth=q)
    f = AdjointObjective(ev)
    dmap = DensityMap(N, 2 * N, filter_radius=1 / 6)
    rng = np.random.default_rng(4)
    beta = 4.0

    def J(x):
        return f(*dmap.weights(x, beta))[0]

    for _ in range(2):
        x = rng.uniform(0.2, 0.8, dmap.n)
        J0, gk, gm = f(*dmap.weights(x, beta))
        g = dmap.gradient(x, beta, gk, gm)
        d = rng.standard_normal(dmap.n)
        h = 1e-4
        fd = (J(x + h * d) - J(x - h * d)) / (2 * h)
        assert g @ d == pytest.approx(fd, rel=1e-5), (g @ d, fd)
        assert 0 < J0 < 2


@pytest.mark.slow
def test_void_cell_has_the_empty_cells_spectrum(mesh_cache):
    """rho = 0 everywhere (the ersatz void) transmits like the cell with no material."""
    N = 6
    dmap = DensityMap(N, N, filter_radius=1 / 6)
    x = np.zeros(dmap.n)
    for Wt in np.linspace(0.57, 0.63, 3):
        ev = PixelEvaluator(tiny_filter(N), "sh", Wt, grid=N, cache=mesh_cache)
        wk, wm = dmap.weights(x, 64.0)
        J_void = AdjointObjective(ev)(wk, wm)[0]
        J_empty = ev.evaluate(np.zeros((N, N), dtype=np.int8)).fitness
        assert J_void == pytest.approx(J_empty, abs=1e-3), Wt


def test_density_map_pieces():
    dmap = DensityMap(8, 16, filter_radius=0.2)
    x = np.random.default_rng(0).random(dmap.n)
    rho, _ = dmap.projected(x, 8.0)
    r = rho.reshape(8, 8)
    assert np.allclose(r, r.T) and np.allclose(r, r[::-1]) and np.allclose(r, r[:, ::-1])
    assert np.allclose(dmap.F @ np.ones(64), 1.0)  # a filter keeps a uniform density
    wk, wm = dmap.weights(x, 8.0)
    assert (wk >= wm).all()  # never slower than the solid: no slow grey material
    assert dmap.grayness(np.ones(dmap.n), 64.0) < 1e-6
    sched = adjoint_schedule(64, (1e3, 1e4))
    assert [b for b, _ in sched] == [1, 2, 4, 8, 16, 32, 64]
    assert sched[0][1] == 1e3 and sched[-1][1] is None


@pytest.mark.slow
def test_adjoint_run_through_the_cli_lowers_the_objective_and_resumes(tmp_path, mesh_cache):
    import json

    from pncdolfinx.cli import main

    cfg_file = tmp_path / "a.toml"
    cfg_file.write_text(small_optimize_toml(30, """W = 0.6263142
N = 30
refine_generations = 0
method = "adjoint"
iterations = 100
beta_max = 64
q_smooth = [30.0, 100.0, 1000.0]
filter_radius = 0.0667
polish_rounds = 2
polish_q = [1000.0]"""))
    out = tmp_path / "out"
    argv = ["optimize", str(cfg_file), "-o", str(out), "--cache", str(mesh_cache),
            "--no-spectrum"]
    assert main(argv) == 0
    hist = json.loads((out / "adjoint_history.json").read_text())
    # from the filled cell (its defect mode near W = 0.596) MMA moves a resonance onto the
    # target 0.6263: the smoothed and the real-frequency objectives fall well below 1
    assert min(h["J"] for h in hist if h["q_smooth"] is None) < 0.3
    res = json.loads((out / "result.json").read_text())
    mma = [h for h in hist if "stage" not in h]
    polished = [h for h in hist if h.get("stage") == "polish"]
    assert len(mma) <= 100 and len(polished) <= 2
    scored = [h["J_binary"] for h in mma if "J_binary" in h]
    # the polish starts from the best binary design seen and never makes it worse
    assert res["best_fitness"] <= min(scored) + 1e-12
    assert res["best_fitness"] < 0.9
    final = [h for h in hist if h.get("stage") == "result"]
    assert len(final) == 1 and final[0]["J"] == pytest.approx(res["best_fitness"], abs=0)
    assert (out / "polish.npz").exists()
    assert (out / "history.png").stat().st_size > 5000
    assert main(argv) == 2  # a second run into the same folder is refused
    assert main([*argv, "--resume"]) == 0  # a finished run resumes to its end


def test_density_map_is_exactly_symmetric_near_the_threshold():
    """rho^ and its thresholded design keep the 1/8 symmetry bit for bit.

    The cone filter sums the same values in different orders for the images of a pixel, so
    without symmetrization a design near rho = 1/2 (early iterations) thresholds into an
    asymmetric 0/1 design, which the GA's encoding refuses.
    """
    from pncdolfinx.optimize.adjoint import DensityMap

    dm = DensityMap(30, 60, 2 / 30)
    x = 0.5 + 1e-13 * np.random.default_rng(7).standard_normal(dm.n)
    rho, _ = dm.projected(x, 256.0)
    r = rho.reshape(30, 30)
    b = dm.binary(x, 256.0)
    for g in (r, b):
        assert np.array_equal(g, g.T) and np.array_equal(g, g[::-1])
        assert np.array_equal(g, g[:, ::-1])
    assert 0 < b.mean() < 1  # both states occur: the test is near the threshold
