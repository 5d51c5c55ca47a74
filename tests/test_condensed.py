"""Condensed evaluator: exact against the glued full solve, close to the remesh-everything
evaluator, cached precomputation, and a GA run that uses it."""

import itertools
import json
from dataclasses import replace

import numpy as np
import pytest
from conftest import ROOT, run_mpi, small_optimize_toml, tiny_filter

from pncdolfinx.optimize.condensed import CondensedEvaluator
from pncdolfinx.optimize.evaluate import FullEvaluator
from pncdolfinx.optimize.filters import random_feasible_designs
from pncdolfinx.params import PML, Cavity, DeviceConfig, Resolution, Waveguide

W = {"sh": 0.5958, "inplane": 0.5243}


def cfg(N, h=0.2):
    return DeviceConfig(waveguide=Waveguide(n_cols=9, n_rows=3), cavity=Cavity(N=N, H=1),
                        pml=PML(left=6, right=6, bottom=1, top=1),
                        resolution=Resolution(h_bulk=h))


def feasible(N, n, seed):
    return random_feasible_designs(N, n, seed)


@pytest.mark.parametrize("pol", ["sh", "inplane"])
@pytest.mark.parametrize("N", [30, 60])
def test_condensed_equals_glued_full_solve(pol, N, mesh_cache):
    ev = CondensedEvaluator(tiny_filter(N), pol, W[pol], cache=mesh_cache)
    for d in [*feasible(N, 2, seed=N), np.ones((N, N), dtype=np.int8)]:
        res = ev.evaluate(d)
        E, phi_out = ev.glued_solve(d)
        assert res.E == pytest.approx(E, rel=1e-8)
        assert res.seconds["phi_out"] == pytest.approx(phi_out, rel=1e-8)
        assert res.fitness == pytest.approx(E / ev.E_ref, rel=1e-8)


@pytest.mark.parametrize("pol", ["sh", pytest.param("inplane", marks=pytest.mark.slow)])
def test_glued_device_sweeps_the_optimizers_discretization(pol, mesh_cache):
    from pncdolfinx.spectrum import DeviceModel

    d = feasible(30, 1, seed=7)[0]
    ev = CondensedEvaluator(cfg(30), pol, W[pol], cache=mesh_cache)
    dev = ev.glued_device(ev.prepare(d)[0])
    p = dev.evaluate(W[pol])
    # at the target: the condensed evaluation and its reference, to round-off
    assert p["E"] == pytest.approx(ev.evaluate(d).E, rel=1e-8)
    assert p["E_ref"] == pytest.approx(ev.E_ref, rel=1e-8)
    # at another frequency: an independent condensation there
    W2 = W[pol] * 1.002
    q = dev.evaluate(W2)
    assert q["E"] == pytest.approx(CondensedEvaluator(cfg(30), pol, W2, cache=mesh_cache)
                                   .evaluate(d).E, rel=1e-8)
    if pol == "inplane":
        return  # at h_bulk = 0.2a in-plane meshes differ by ~2% (see the test below)
    # against the remeshed full model of the same design: fluxes equal within the
    # discretization error (measured: E 4e-5 apart, changing 5e-5 per cavity refinement)
    full = DeviceModel(replace(cfg(30), cavity=Cavity(N=30, H=1, design=ev.prepare(d)[0])),
                       pol, cache=mesh_cache, reference=False).evaluate(W2)
    for k in ("phi_in", "phi_out", "E"):
        assert q[k] == pytest.approx(full[k], rel=2e-3), k
    # the cavity energy of a pixel design is far from converged at one element per pixel
    # (measured: -3 to -4% per halving of h_cavity on both meshes, 3-5% apart); with the
    # cell all solid it is smooth, and both meshes agree (measured 1e-4 at resonance)
    solid = np.ones((30, 30), dtype=np.int8)
    q = ev.glued_device(solid, reference=False).evaluate(W2)
    full = DeviceModel(replace(cfg(30), cavity=Cavity(N=30, H=1, design=solid)), pol,
                       cache=mesh_cache, reference=False).evaluate(W2)
    assert q["cavity_energy"] == pytest.approx(full["cavity_energy"], rel=1e-3)


def test_glued_device_keeps_only_what_its_sweep_needs(mesh_cache):
    """The evaluator frees its exterior's K and M once condensed (and the glued device once
    glued), the reference's factors go after each frequency: the answers stay the same;
    the glued modes (L D L^T shift-invert) are the LU ones."""
    from mpi4py import MPI

    from pncdolfinx.solvers.modes import eigenpairs

    w = W["sh"]
    ev = CondensedEvaluator(tiny_filter(30), "sh", w, cache=mesh_cache)
    assert ev.ext._K is None and ev.ext._M is None
    d = ev.prepare(feasible(30, 1, seed=3)[0])[0]
    E, _ = ev.glued_solve(d)  # assembles the exterior again
    assert ev.evaluate(d).E == pytest.approx(E, rel=1e-8)
    dev = ev.glued_device(d)
    assert ev.ext._K is None
    for _ in range(2):  # the reference factored afresh at each frequency
        q = dev.evaluate(w)
        assert dev.reference._lu is None
        assert q["E"] == pytest.approx(E, rel=1e-8)
        assert q["E_ref"] == pytest.approx(ev.E_ref, rel=1e-8)
    lu = [om for om, _ in eigenpairs(dev._petsc(dev._kd), dev._petsc(dev._md),
                                     MPI.COMM_SELF, w, nev=3)]
    modes = dev.modes(w, nev=3)
    assert len(modes) == len(lu)
    for m in modes:
        assert min(abs(m.omega - om) for om in lu) <= 1e-9 * abs(m.omega)


def test_reference_energy_is_solved_once_per_model_and_frequency(tmp_path, monkeypatch):
    from mpi4py import MPI

    import pncdolfinx.spectrum as spectrum
    from pncdolfinx.optimize.evaluate import reference_energy

    w, one = W["sh"], MPI.COMM_SELF
    E = reference_energy(tiny_filter(30), "sh", w, comm=one, cache=tmp_path)
    assert len(list(tmp_path.glob("reference-*.json"))) == 1

    def solve(*args, **kw):
        raise AssertionError("solved again")

    monkeypatch.setattr(spectrum, "reference_problem", solve)
    assert reference_energy(tiny_filter(30), "sh", w, comm=one, cache=tmp_path) == E
    for other in [dict(polarization="sh", W=w * 1.001), dict(polarization="inplane", W=w),
                  dict(polarization="sh", W=w, cfg=cfg(30))]:  # another model
        with pytest.raises(AssertionError, match="solved again"):
            reference_energy(other.pop("cfg", tiny_filter(30)), comm=one, cache=tmp_path,
                             **other)
    monkeypatch.undo()
    (path,) = tmp_path.glob("reference-*.json")
    path.write_text("{")  # a damaged entry is solved again and mended
    assert reference_energy(tiny_filter(30), "sh", w, comm=one, cache=tmp_path) == \
        pytest.approx(E, rel=1e-12)
    assert json.loads(path.read_text())["E"] == pytest.approx(E, rel=1e-12)


def test_precomputation_is_cached(mesh_cache):
    a = CondensedEvaluator(tiny_filter(30), "sh", W["sh"], cache=mesh_cache)
    b = CondensedEvaluator(tiny_filter(30), "sh", W["sh"], cache=mesh_cache)
    assert b.precompute_info["cached"]
    assert np.array_equal(a.S, b.S) and np.array_equal(a.X_mon, b.X_mon)
    c = CondensedEvaluator(tiny_filter(30), "sh", W["sh"] * 1.001, cache=mesh_cache)
    assert not c.precompute_info["cached"]  # another frequency: another precomputation


@pytest.mark.slow
@pytest.mark.parametrize("pol", ["sh", "inplane"])
def test_condensed_agrees_with_the_remesh_everything_evaluator(pol, mesh_cache):
    """Two different meshes of the same device at the same resolution: their difference is
    below the discretisation error, measured as the full evaluator's change when the whole
    mesh (bulk and cavity) is refined twice."""
    d = feasible(30, 1, seed=5)[0]
    c = CondensedEvaluator(cfg(30), pol, W[pol], cache=mesh_cache).evaluate(d)
    f = FullEvaluator(cfg(30), pol, W[pol], cache=mesh_cache).evaluate(d)
    fine = replace(cfg(30, 0.1), resolution=Resolution(h_bulk=0.1, h_cavity=1 / 60))
    f_fine = FullEvaluator(fine, pol, W[pol], cache=mesh_cache).evaluate(d)
    diff = abs(c.fitness - f.fitness) / abs(f.fitness)
    err = abs(f_fine.fitness - f.fitness) / abs(f.fitness)  # discretisation error estimate
    # measured: SH diff 9.5e-6 (err 2.0e-6), P diff 4.6e-3 (err larger); 1e-4 is far below
    # the 0.2% accuracy of the fluxes at this resolution
    assert diff < max(3 * err, 1e-4), (c.fitness, f.fitness, f_fine.fitness)


def _small_run(tmp_path, mesh_cache, evaluator="condensed"):
    """A 6-generation GA run of a small device through the CLI."""
    from pncdolfinx.cli import main

    cfg_file = tmp_path / "o.toml"
    cfg_file.write_text(small_optimize_toml(8, f"""W = 0.5958
N = 8
generations = 6
refine_generations = 0
population = 8
seed = 2
evaluator = "{evaluator}"
"""))
    out = tmp_path / "out"
    assert main(["optimize", str(cfg_file), "-o", str(out), "--cache", str(mesh_cache),
                 "--no-spectrum"]) == 0
    return cfg_file, out


def test_ga_with_the_condensed_evaluator(tmp_path, mesh_cache):
    _, out = _small_run(tmp_path, mesh_cache)
    hist = json.loads((out / "history.json").read_text())["history"]
    assert all(b["best"] <= a["best"] for a, b in itertools.pairwise(hist))
    logs = list(out.glob("evaluations-*.jsonl"))
    rec = json.loads(logs[0].read_text().splitlines()[0])
    assert "mesh_assemble" in rec["diagnostics"]["seconds"]  # the condensed evaluator ran


@pytest.mark.slow
@pytest.mark.parametrize("evaluator", ["condensed", "pixel"])
def test_spectrum_of_the_optimized_design_on_the_optimizers_mesh(evaluator, tmp_path,
                                                                  mesh_cache):
    from pncdolfinx.cli import main

    cfg_file, out = _small_run(tmp_path, mesh_cache, evaluator)
    # the finished run, resumed, goes straight to the spectrum of its best design: on the
    # optimizer's own mesh its target point reproduces the GA's best fitness to round-off
    assert main(["optimize", str(cfg_file), "-o", str(out), "--cache", str(mesh_cache),
                 "--resume"]) == 0
    best = json.loads((out / "result.json").read_text())["best_fitness"]
    spec = json.loads((out / "spectrum.json").read_text())
    at = [p for p in spec["points"] if abs(p["W"] - 0.5958) < 1e-12]
    assert len(at) == 1
    assert at[0]["E"] / at[0]["E_ref"] == pytest.approx(best, rel=1e-8)
    assert spec["dofs"] > 0 and len(spec["points"]) >= 13
    for name in ("spectrum.png", "field.png", "field.xdmf", "field_1.xdmf",
                 "remeshed/spectrum.json", "remeshed/spectrum.png", "remeshed/field.png"):
        assert (out / name).exists(), name
    remeshed = json.loads((out / "remeshed" / "spectrum.json").read_text())
    assert remeshed["dofs"] != spec["dofs"]  # another mesh of the same device


@pytest.mark.parametrize("pol", ["sh", "inplane"])
def test_precomputation_factors_the_symmetric_exterior_once_as_ldlt(pol, tmp_path, monkeypatch):
    """The exterior operator (PML included) is complex symmetric: its L D L^T condensation
    equals the LU one to round-off, also solved one Gamma column at a time."""
    import pncdolfinx.solvers.lu as lu

    ev = CondensedEvaluator(tiny_filter(30), pol, W[pol], cache=tmp_path / "a")
    assert ev.precompute_info == {"cached": False, "factorization": "LDL^T",
                                  "seconds": ev.precompute_info["seconds"]}
    S, X_mon, g = ev.S.copy(), ev.X_mon.copy(), ev.g.copy()
    scale = abs(S).max()
    ev._precompute(block_bytes=1)  # chunks of one column
    assert abs(ev.S - S).max() <= 1e-10 * scale
    monkeypatch.setattr(lu, "is_symmetric", lambda A, rtol=1e-12: False)
    ev._precompute()
    assert ev.precompute_factorization == "LU"
    assert abs(ev.S - S).max() <= 1e-9 * scale
    assert abs(ev.X_mon - X_mon).max() <= 1e-9 * abs(X_mon).max()
    assert abs(ev.g - g).max() <= 1e-9 * abs(g).max()


def test_is_symmetric_tells_transpose_from_conjugate_transpose():
    import scipy.sparse as sp

    from pncdolfinx.solvers.lu import is_symmetric

    A = sp.csr_matrix(np.array([[2, 1 + 1j], [1 + 1j, 3j]]))
    assert is_symmetric(A)
    assert not is_symmetric(sp.csr_matrix(np.array([[2, 1 + 1j], [1 - 1j, 3]])))  # Hermitian


SHARED = r"""
import json, sys
sys.path.insert(0, sys.argv[2])
from pncdolfinx import _stack
from mpi4py import MPI
from conftest import tiny_filter
from pncdolfinx.optimize.run import Optimization, make_evaluator
world = MPI.COMM_WORLD
opt = Optimization(polarization="sh", W=0.5958, N=30, evaluator="condensed", q_min=200.0,
                   generations=1)
said = []
ev = make_evaluator(tiny_filter(30), opt, MPI.COMM_SELF, 30, cache=sys.argv[1], world=world,
                    progress=said.append)
parts = [ev.main, *ev.sides]
mine = [not p.precompute_info["cached"] for p in parts]
other = [bool(p.precompute_info.get("other_group")) for p in parts]
S = [float(abs(p.S).sum()) for p in parts]
got = world.gather({"built": mine, "other": other, "S": S, "said": said}, root=0)
if world.rank == 0:
    print(json.dumps({"ranks": got}))
"""


@pytest.mark.mpi
def test_evaluation_groups_share_the_condensations_out(tmp_path):
    """On 2 ranks, the target and its two sidebands are each condensed by one rank only (rank 0
    the target and the upper sideband, rank 1 the lower), and both ranks hold the same S."""
    got = run_mpi(SHARED, n=2, args=(str(tmp_path), str(ROOT / "tests")))["ranks"]
    assert [r["built"] for r in got] == [[True, False, True], [False, True, False]]
    # each rank knows which ones the other condensed in this run (the set-up note's count)
    assert [r["other"] for r in got] == [[False, True, False], [True, False, True]]
    assert got[0]["S"] == got[1]["S"]
    # each rank tells of each frequency as it is set up: its own share first, then the rest
    for rank, order in ((0, [0, 2, 1]), (1, [1, 0, 2])):
        said = got[rank]["said"]
        assert len(said) == 3, said
        for line, i in zip(said, order, strict=True):
            made = got[rank]["built"][i]  # its own share, on a cold cache
            assert f"({'target' if i == 0 else 'sideband'}, {i + 1} of 3" in line, line
            assert (f"group {rank + 1} of 2's share" in line) == made, line
            assert line.endswith("condensation made" if made else
                                 "condensation read from the cache"), line
