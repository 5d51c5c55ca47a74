"""Pixel-exact cavity assembly: matrices, the bordered solve, stage continuity, the GA path."""

from dataclasses import replace

import numpy as np
import pytest
from conftest import tiny_filter

from pncdolfinx.geometry.layouts import Rect
from pncdolfinx.optimize.condensed import CondensedEvaluator
from pncdolfinx.optimize.filters import random_feasible_designs
from pncdolfinx.optimize.pixels import PixelCell, PixelEvaluator, upsample
from pncdolfinx.params import PML, Cavity, DeviceConfig, Resolution, Waveguide

W = {"sh": 0.5958, "inplane": 0.5243}


def cfg(N, h=0.2):
    return DeviceConfig(waveguide=Waveguide(n_cols=9, n_rows=3), cavity=Cavity(N=N, H=1),
                        pml=PML(left=6, right=6, bottom=1, top=1),
                        resolution=Resolution(h_bulk=h))


@pytest.mark.parametrize("pol", ["sh", "inplane"])
def test_pixel_sums_equal_the_assembled_design(pol):
    """sum_p w_p K_p equals DOLFINx's assembly with a DG0 weight; rigid motion, mass."""
    M = 8
    pc = PixelCell(Rect(0.0, 0.0, 1.0, 1.0), M, polarization=pol, lam_hat=1.17)
    rng = np.random.default_rng(0)
    wk, wm = rng.random(M * M), rng.random(M * M)
    wk[rng.random(M * M) < 0.3] = 0.0
    wm[wk == 0] = 0.0
    K, Mm = pc.matrices(wk, wm)
    K_ref, M_ref = pc.assemble_dolfinx(wk, wm)
    K = K - sp_diag(pc.untouched(np.maximum(wk, wm)).astype(float))  # the u = 0 rows
    assert abs(K - K_ref).max() < 1e-12 * abs(K_ref).max()
    assert abs(Mm - M_ref).max() < 1e-12 * abs(M_ref).max()
    one = np.ones(pc.n_dofs) if pol == "sh" else np.tile([1.0, 0.0], pc.n_dofs // 2)
    Kf, _ = pc.matrices(np.ones(M * M))
    assert np.abs(Kf @ one).max() < 1e-12  # a rigid translation stores no energy
    design = rng.random((M, M)) < 0.5
    _, Md = pc.matrices(design.ravel().astype(float))
    assert one @ Md @ one == pytest.approx(design.mean(), rel=1e-12)  # solid area, a = 1


def sp_diag(v):
    import scipy.sparse as sp

    return sp.diags(v)


def test_mesh_has_the_square_symmetry():
    """A design with the GA's 1/8 symmetry gets a symmetric operator: mirror and transpose."""
    M = 6
    pc = PixelCell(Rect(0.0, 0.0, 1.0, 1.0), M, polarization="sh")
    x, y = pc.coords[:, 0], pc.coords[:, 1]
    from scipy.spatial import cKDTree

    tree = cKDTree(pc.coords)
    from pncdolfinx.geometry.design import decode, gene_count

    d = decode(np.random.default_rng(1).integers(0, 2, gene_count(M)), M).ravel()
    K, _ = pc.matrices(d.astype(float))
    for image in (np.column_stack([1 - x, y]), np.column_stack([y, x])):
        perm = tree.query(image)[1]
        assert abs(K[perm][:, perm] - K).max() < 1e-12


@pytest.mark.parametrize("pol", ["sh", "inplane"])
def test_nested_dissection_equals_the_sparse_schur_complement(pol):
    """GridCondensation = A_ss - A_si A_ii^-1 A_is of the assembled cavity (splu).

    Both paths (one mirrored quadrant, four quadrants), 0/1 and grey weights, a complex
    frequency, and a grid whose blocks split unevenly (M = 10: 5 = 2 + 3). The 0/1 designs
    share their repeated blocks within a call and across calls (the memo of block Schur
    complements), also when the memo evicts all but one block (``tiny``). Added in place
    into a matrix in the order of its last merge (the pixel evaluator's Gamma system), it
    is the same.
    """
    import scipy.sparse.linalg as spl

    from pncdolfinx.optimize.nested import GridCondensation

    rng, place = np.random.default_rng(4), np.random.default_rng(5)
    for M in (2, 6, 10):
        pc = PixelCell(Rect(0.0, 0.0, 1.0, 1.0), M, polarization=pol, lam_hat=1.17)
        gc = GridCondensation(pc)
        tiny = GridCondensation(pc)
        tiny.memo_bytes = 1
        s = gc.sides
        i = np.setdiff1d(np.arange(pc.n_dofs), s)
        for symmetric in (False, True):
            for grey in (False, True):
                d = rng.random((M, M)) < 0.6
                if symmetric:
                    d = d | d[:, ::-1]
                    d = d | d[::-1]
                wk = d.ravel().astype(float)
                wm = wk.copy()
                if grey:
                    wk *= rng.uniform(0.01, 1.0, M * M)
                    wm *= rng.uniform(0.01, 1.0, M * M)
                    if symmetric:
                        wk = (wk.reshape(M, M) + wk.reshape(M, M)[::-1]).ravel()
                        wk = (wk.reshape(M, M) + wk.reshape(M, M)[:, ::-1]).ravel()
                        wm = (wm.reshape(M, M) + wm.reshape(M, M)[::-1]).ravel()
                        wm = (wm.reshape(M, M) + wm.reshape(M, M)[:, ::-1]).ravel()
                omega = 3.1 * (1 - 0.5j / 300)
                A = pc.pattern.copy().astype(complex)
                A.data = pc.values(wk, wm, omega)
                A_ss, A_si = A[s][:, s].toarray(), A[s][:, i]
                ref = A_ss - A_si @ spl.splu(A[i][:, i].tocsc()).solve(A[i][:, s].toarray())
                S = gc.schur(wk, wm, omega)
                assert np.abs(S - ref).max() < 1e-11 * np.abs(ref).max(), (M, symmetric, grey)
                assert np.abs(tiny.schur(wk, wm, omega) - S).max() < 1e-13 * np.abs(S).max()
                if symmetric:  # the general path gives the same
                    S4 = gc.schur(wk, wm, omega, symmetric=False)
                    assert np.abs(S4 - ref).max() < 1e-11 * np.abs(ref).max()
                # added in place into a matrix in the order of gc.order, both paths
                r = np.searchsorted(s, gc.order)
                base = place.random((len(s), len(s))) + 0j
                for sym in {symmetric, False}:
                    got = gc.schur(wk, wm, omega, out=base.copy(), symmetric=sym)
                    assert np.abs(got - base - ref[np.ix_(r, r)]).max() <= (
                        1e-11 * np.abs(ref).max())


def test_upsample_keeps_blocks():
    d = np.array([[1, 0], [0, 1]])
    assert np.array_equal(upsample(d, 4), np.kron(d, np.ones((2, 2))))
    with pytest.raises(ValueError, match="does not divide"):
        upsample(d, 5)


@pytest.mark.parametrize("pol", ["sh", pytest.param("inplane", marks=pytest.mark.slow)])
def test_pixel_evaluator_equals_the_glued_solve(pol, mesh_cache):
    """Condensed pixel solve = direct solve of the exterior glued to the pixel mesh."""
    ev = PixelEvaluator(tiny_filter(6), pol, W[pol], grid=12, cache=mesh_cache)
    for d in [*random_feasible_designs(6, 2, seed=3), np.ones((6, 6), dtype=np.int8)]:
        f = ev.prepare(d)[0]
        res = ev.evaluate(f)
        E, phi_out = ev.glued_solve(f)
        assert res.E == pytest.approx(E, rel=1e-10)
        assert res.seconds["phi_out"] == pytest.approx(phi_out, rel=1e-10)


@pytest.mark.parametrize("pol", ["sh", "inplane"])
def test_a_mirrored_exterior_solves_the_gamma_system_by_halves(pol, mesh_cache):
    """[resolution] mirror: the exterior meshed as two mirror halves about the cavity. The
    pixel evaluator then solves a symmetric design's Gamma system as its even and odd
    halves, and still equals the direct solve of the exterior glued to the pixel mesh;
    an asymmetric design is solved whole, to the same agreement; the glued device's
    cavity modes are exactly even or odd."""
    from scipy.spatial import cKDTree

    from pncdolfinx.optimize.convergence import mirrored

    ev = PixelEvaluator(mirrored(tiny_filter(6)), pol, W[pol], grid=12, cache=mesh_cache)
    assert sum(ev._split.sizes()) == len(ev.gamma)
    x = ev.ext.dm.mesh.geometry.x[:, :2]
    xm = ev.cell.rect.center[0]
    dist, _ = cKDTree(x).query(np.column_stack([2 * xm - x[:, 0], x[:, 1]]))
    assert dist.max() < 1e-12  # the exterior mesh is its own mirror image
    for d in [*random_feasible_designs(6, 2, seed=3), np.ones((6, 6), dtype=np.int8)]:
        f = ev.prepare(d)[0]
        E, phi_out = ev.glued_solve(f)
        res = ev.evaluate(f)
        assert res.E == pytest.approx(E, rel=1e-9)
        assert res.seconds["phi_out"] == pytest.approx(phi_out, rel=1e-9)
    lopsided = np.ones((6, 6), dtype=np.int8)
    lopsided[0, 0] = 0  # not its own mirror image: the whole Gamma system
    assert not ev._mirror_symmetric(*(2 * [ev.weights(lopsided)]))
    assert ev._solve(lopsided, "lopsided").E == pytest.approx(ev.glued_solve(lopsided)[0],
                                                              rel=1e-9)
    for m in ev.glued_device(np.ones((6, 6), dtype=np.int8)).modes(W[pol], nev=3,
                                                                    window=0.1):
        assert abs(m.parity) == pytest.approx(1.0, abs=1e-5), m


@pytest.mark.parametrize("kind", ["pixel", "condensed"])
def test_an_evaluator_without_its_condensation_glues_the_same_device(kind, mesh_cache):
    """condense=False (converge.py's optimizer's model): no condensation computed or read,
    the glued device's T, E and cavity energy those of the condensed evaluator's to
    round-off, and scoring a design refused by name instead of penalized."""
    from pncdolfinx.optimize.condensed import CondensedEvaluator

    def build(**kw):
        if kind == "pixel":
            return PixelEvaluator(tiny_filter(6), "sh", W["sh"], grid=12, cache=mesh_cache,
                                  **kw)
        return CondensedEvaluator(tiny_filter(30), "sh", W["sh"], cache=mesh_cache, **kw)

    full, bare = build(), build(condense=False)
    assert bare.precompute_info["condensed"] is False and not hasattr(bare, "S")
    N = full.N
    d = full.prepare(random_feasible_designs(N, 1, seed=5)[0])[0]
    for w in (W["sh"], W["sh"] * 1.003):  # at the target and away from it
        a, b = full.glued_device(d).evaluate(w), bare.glued_device(d).evaluate(w)
        for k in ("phi_out", "phi_out_ref", "E", "cavity_energy"):
            assert b[k] == pytest.approx(a[k], rel=1e-10), (k, w)
    assert full.glued_device(d).evaluate(W["sh"])["E"] == pytest.approx(full.evaluate(d).E,
                                                                        rel=1e-8)
    with pytest.raises(RuntimeError, match="without its condensation"):
        bare.evaluate(d)


@pytest.mark.parametrize("pol", ["sh", pytest.param("inplane", marks=pytest.mark.slow)])
def test_pixel_and_gmsh_cavities_agree_within_discretisation(pol, mesh_cache):
    """Same exterior, two cavity meshes of the same pixels.

    The pixel cavity's E lies inside the scatter of the gmsh cavity's E over three cavity
    mesh sizes (one pixel, a/40, a/80): the two differ by no more than the gmsh cavity's
    own discretisation error. Measured (N = 30 on the 60 grid, h_bulk = 0.2a): SH 2e-6
    relative apart within a scatter of 3e-5; P 4e-4 apart within a scatter of 2e-3.
    """
    N, grid = 30, 60
    ev = PixelEvaluator(cfg(N), pol, W[pol], grid=grid, cache=mesh_cache)
    designs = [ev.prepare(d)[0] for d in random_feasible_designs(N, 2, seed=11)]
    E_gmsh = []
    for h in (None, 0.025, 0.0125):
        c = replace(cfg(N), resolution=replace(cfg(N).resolution, h_cavity=h))
        gm = CondensedEvaluator(c, pol, W[pol], cache=mesh_cache, segments_per_pixel=grid // N)
        E_gmsh.append([gm.evaluate(f).E for f in designs])
    E_gmsh = np.array(E_gmsh)
    for f, col in zip(designs, E_gmsh.T, strict=True):
        E = ev.evaluate(f).E
        spread = col.max() - col.min()
        assert spread < 5e-3 * abs(col.mean())  # the gmsh cavity is converged that far
        assert col.min() - 0.5 * spread <= E <= col.max() + 0.5 * spread, (E, col)


@pytest.mark.parametrize("pol, grids, rel", [("sh", (6, 12, 24), 1e-4),
                                             pytest.param("inplane", (6, 12, 24, 48), 5e-3,
                                                          marks=pytest.mark.slow)])
def test_a_finer_pixel_grid_converges(pol, grids, rel, mesh_cache):
    """``pixel_grid``: each design pixel split into (grid / N)^2 mesh squares converges.

    E of the same designs on grids N, 2N, 4N (and 8N): each halving of the mesh at least
    halves the change of E. The re-entrant 270-degree corners of the solid pixels set the
    rate: r^(2/3) for SH (E error ~ h^(4/3)), r^0.545 for the traction-free corner in plane
    strain (~ h^1.09, a ratio of 2.1 per halving). Measured on the tiny filter, N = 6, two
    random designs and the filled cell: ratios 2.2-2.9 and 11-14 (SH), 2.4-26 and 2.8-11
    (P). The last change, relative to E: at most 4.6e-5 (SH, 24 grid) and 2.6e-3 (P, 48
    grid, the design with L-shaped corner pieces, whose inner corner is re-entrant).
    """
    N = 6
    designs = None
    E = []
    for g in grids:
        ev = PixelEvaluator(tiny_filter(N), pol, W[pol], grid=g, cache=mesh_cache)
        if designs is None:
            designs = [ev.prepare(d)[0] for d in [*random_feasible_designs(N, 2, seed=3),
                                                  np.ones((N, N), dtype=np.int8)]]
        E.append([ev.evaluate(d).E for d in designs])
    change = np.abs(np.diff(np.array(E), axis=0))
    assert (change[-1] < rel * np.abs(E[-1])).all(), change[-1] / np.abs(E[-1])
    assert (change[:-1] >= 2 * change[1:]).all(), change


def test_refined_design_keeps_its_fitness(mesh_cache):
    """A stage-1 design and its 2 x 2 refinement are the same pixels on the 2N grid."""
    N = 6
    ev1 = PixelEvaluator(tiny_filter(N), "sh", W["sh"], grid=2 * N, cache=mesh_cache)
    ev2 = PixelEvaluator(tiny_filter(2 * N), "sh", W["sh"],
                         grid=2 * N, cache=mesh_cache)
    assert ev1._key() == ev2._key()  # one exterior, one precomputation for both stages
    for d in random_feasible_designs(N, 3, seed=5):
        f = ev1.prepare(d)[0]
        fine = upsample(f, 2 * N)
        a, b = ev1.evaluate(f), ev2.evaluate(fine)
        assert a.fitness == pytest.approx(b.fitness, rel=1e-10, abs=1e-12)


@pytest.mark.slow
def test_ga_continues_across_stages_with_the_pixel_evaluator(tmp_path, mesh_cache):
    """The best fitness of stage 1 is where stage 2 starts, to 1e-10."""
    import json

    from mpi4py import MPI

    from pncdolfinx.optimize.run import Optimization, evaluator_factory, run_optimization

    opt = Optimization(polarization="sh", W=W["sh"], N=6, generations=3, refine_generations=2,
                       population=6, seed=1, evaluator="pixel")
    res = run_optimization(tiny_filter(6), opt, comm=MPI.COMM_WORLD, outdir=tmp_path,
                           evaluator_factory=evaluator_factory(mesh_cache), config_key="k")
    hist = json.loads((tmp_path / "history.json").read_text())
    assert hist["stage"] == 1 and hist["N"] == 12
    end_1 = hist["previous"][0]["history"][-1]["best"]
    start_2 = hist["history"][0]["population_best"]
    assert start_2 <= end_1 + 1e-10  # the seed (refined best) kept its fitness
    assert res.best_fitness <= end_1 + 1e-10
