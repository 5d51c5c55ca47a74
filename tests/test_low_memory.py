"""Low-memory solves: one matrix in memory at a time, the same solutions.

A model whose device and reference matrices do not fit side by side (the P3 model of
Fig. 11) is solved with ``low_memory``: each solve assembles A(omega) from its form,
factors, solves and frees it all, and a mode solve shifts K in place. These checks hold
that route to the default one on a small device, and check that it leaves nothing behind.
"""

import json

import numpy as np
import pytest
from conftest import tiny_filter

from pncdolfinx import _stack  # noqa: F401

# isort: split

W = 0.55


def _held(problem) -> list[str]:
    """The matrices and factorizations a harmonic problem holds."""
    return [name for name in ("_K", "_M", "_A", "_lu") if getattr(problem, name) is not None]


@pytest.mark.parametrize("pol", ["sh", "inplane"])
def test_low_memory_solves_agree_and_hold_nothing(tmp_path, pol):
    """Fluxes, energies and field equal the default route's to round-off; no matrix is kept."""
    from pncdolfinx.spectrum import DeviceModel

    cfg, cache = tiny_filter(2), tmp_path / "cache"
    full = DeviceModel(cfg, pol, cache=cache)
    ref = full.evaluate(W)
    u_ref = full.last_field.x.array.copy()
    full.free()
    lean = DeviceModel(cfg, pol, cache=cache, low_memory=True)
    assert _held(lean.device) == [] and _held(lean.reference) == [], "nothing assembled yet"
    out = lean.evaluate(W)
    assert _held(lean.device) == [] and _held(lean.reference) == [], "nothing left after"
    u = lean.last_field.x.array
    assert np.linalg.norm(u - u_ref) <= 1e-11 * np.linalg.norm(u_ref)
    for key in ("P_in", "P_out", "P_in_ref", "P_out_ref", "E", "cavity_energy", "u_out_re"):
        assert out[key] == pytest.approx(ref[key], rel=1e-10, abs=1e-14), key
    # the operator from its own form is K - omega^2 M, entry by entry
    om = 2 * np.pi * W
    A = lean.device.operator(om)
    B = full.device.operator(om)
    B.axpy(-1.0, A)
    assert B.norm() <= 1e-13 * A.norm()
    assert lean.device.symmetric(), "decided on A(omega), as K and M are"
    A.destroy(), B.destroy()
    full.free()


def test_low_memory_modes_agree_and_free_k_and_m(tmp_path):
    """The mode solve shifts K in place (SLEPc INPLACE) to the same eigenfrequencies."""
    from pncdolfinx.spectrum import DeviceModel

    cfg, cache = tiny_filter(2), tmp_path / "cache"
    full = DeviceModel(cfg, "inplane", cache=cache, reference=False)
    ref = full.modes(W, nev=3)
    full.free()
    lean = DeviceModel(cfg, "inplane", cache=cache, reference=False, low_memory=True)
    out = lean.modes(W, nev=3)
    assert _held(lean.device) == [], "K and M freed after the mode solve"
    assert len(out) == len(ref) >= 1
    for a, b in zip(sorted(out, key=lambda m: m.W.real), sorted(ref, key=lambda m: m.W.real),
                    strict=True):
        assert abs(a.W - b.W) <= 1e-10 * abs(b.W)
        assert a.fraction == pytest.approx(b.fraction, rel=1e-8)
    # a solve after a mode solve: the same field as the default route's
    assert lean.device.solve(2 * np.pi * W).x.array == pytest.approx(
        full.device.solve(2 * np.pi * W).x.array, rel=1e-9, abs=1e-12)
    full.free()


TWO_RANKS = """
import json, sys
sys.path.insert(0, sys.argv[2])  # (conftest)
from pncdolfinx import _stack
from mpi4py import MPI
from pathlib import Path
from conftest import tiny_filter
from pncdolfinx.solvers import lu
from pncdolfinx.spectrum import DeviceModel

tmp = Path(sys.argv[1])
cfg = tiny_filter(2)
full = DeviceModel(cfg, "inplane", comm=MPI.COMM_WORLD, cache=tmp / "cache")
ref = full.evaluate(0.55)
ref2 = full.evaluate(0.56)
modes_ref = [[m.W.real, m.W.imag] for m in full.modes(0.55, nev=2)]
full.free()
lu.set_out_of_core(tmp / "ooc")  # (the P3 route: low memory and out of core together)
lean = DeviceModel(cfg, "inplane", comm=MPI.COMM_WORLD, cache=tmp / "cache", low_memory=True)
out = lean.evaluate(0.55)
many = list(lean.evaluate_many([0.55, 0.56]))  # (a batch: each model held, then freed)
modes = [[m.W.real, m.W.imag] for m in lean.modes(0.55, nev=2)]
held = [n for p in (lean.device, lean.reference) for n in ("_K", "_M", "_A", "_lu")
        if getattr(p, n) is not None]
MPI.COMM_WORLD.barrier()
left = sorted(p.name for p in (tmp / "ooc").iterdir() if "_mumps_" in p.name)
if MPI.COMM_WORLD.rank == 0:
    print(json.dumps({"ref": ref, "ref2": ref2, "out": out, "many": many,
                      "modes_ref": modes_ref, "modes": modes, "held": held, "left": left}))
"""


def test_low_memory_on_two_ranks_out_of_core(tmp_path):
    """On 2 ranks, with the factors out of core: the fluxes (one by one and in a batch) and
    modes of the default route."""
    from conftest import ROOT, run_mpi

    got = run_mpi(TWO_RANKS, n=2, args=(str(tmp_path), str(ROOT / "tests")))
    assert got["held"] == [] and got["left"] == [], "no matrix, factor or file left"
    for key in ("P_in", "P_out", "P_in_ref", "P_out_ref", "cavity_energy"):
        assert got["out"][key] == pytest.approx(got["ref"][key], rel=1e-10, abs=1e-14), key
        for a, b in zip(got["many"], (got["ref"], got["ref2"]), strict=True):
            assert a[key] == pytest.approx(b[key], rel=1e-10, abs=1e-14), key
    a, b = np.array(sorted(got["modes"])), np.array(sorted(got["modes_ref"]))
    assert a.shape == b.shape and a.size
    assert np.abs(a - b).max() <= 1e-10 * np.abs(b).max()


def test_pnc_spectrum_low_memory_gives_the_default_spectrum(tmp_path, monkeypatch):
    """``pnc spectrum --low-memory``: the sweep's frequencies in low-memory batches, the
    default's spectrum."""
    from conftest import tiny_optimize_toml

    from pncdolfinx.cli import main
    from pncdolfinx.solvers.harmonic import HarmonicProblem

    cfg = tmp_path / "tiny.toml"
    cfg.write_text(tiny_optimize_toml(2, "W = 0.55").split("[optimize]")[0]
                   + "[spectrum]\nW_min = 0.54\nW_max = 0.56\nn_points = 3\n"
                     "max_solves = 3\neigen = false\n")
    held = []  # the solves made within a held() batch
    solve = HarmonicProblem.solve

    def counted(self, *args):
        if self._hold:
            held.append(self)
        return solve(self, *args)

    monkeypatch.setattr(HarmonicProblem, "solve", counted)
    cache = str(tmp_path / "cache")
    assert main(["spectrum", str(cfg), "-o", str(tmp_path / "a"), "--cache", cache,
                 "--no-field"]) == 0
    assert held == []
    assert main(["spectrum", str(cfg), "-o", str(tmp_path / "b"), "--cache", cache,
                 "--no-field", "--low-memory"]) == 0
    assert len(held) == 6  # device and reference at each of the 3 frequencies, a batch
    a, b = (json.loads((tmp_path / d / "spectrum.json").read_text()) for d in "ab")
    assert a["W"] == b["W"]
    assert np.allclose(b["T"], a["T"], rtol=1e-10, atol=0)


def _factorizations() -> tuple[int, int]:
    """PETSc's counts of symbolic and numeric factorizations so far (LU and Cholesky)."""
    from petsc4py import PETSc

    PETSc.Log.begin()
    ev = PETSc.Log.Event
    return (sum(ev(n).getPerfInfo()["count"] for n in ("MatCholFctrSym", "MatLUFactorSym")),
            sum(ev(n).getPerfInfo()["count"] for n in ("MatCholFctrNum", "MatLUFactorNum")))


def test_a_low_memory_batch_analyses_each_model_once(tmp_path):
    """evaluate_many: the device at every frequency, then the reference, each analysed once
    (one matrix held at a time, nothing after); the default route's points."""
    from pncdolfinx.spectrum import DeviceModel

    cfg, cache, Ws = tiny_filter(2), tmp_path / "cache", [0.54, 0.55, 0.56]
    full = DeviceModel(cfg, "inplane", cache=cache)
    ref = [full.evaluate(w) for w in Ws]
    full.free()
    lean = DeviceModel(cfg, "inplane", cache=cache, low_memory=True)
    beside = []  # what the device holds while the reference solves
    solve = lean.reference.solve
    lean.reference.solve = lambda om: beside.append(_held(lean.device)) or solve(om)
    halves, (sym, num) = [], _factorizations()
    out = list(lean.evaluate_many(Ws, on_device=halves.append))
    sym2, num2 = _factorizations()
    assert (sym2 - sym, num2 - num) == (2, 6), "one analysis a model, one factor a solve"
    assert beside == [[], [], []] and _held(lean.device) == _held(lean.reference) == []
    assert [h["W"] for h in halves] == Ws and all("P_out_ref" not in h for h in halves)
    for a, b in zip(out, ref, strict=True):
        for key in ("W", "P_in", "P_out", "P_in_ref", "P_out_ref", "E", "cavity_energy",
                    "u_out_re", "u_out_im_ref"):
            assert a[key] == pytest.approx(b[key], rel=1e-10, abs=1e-14), key
    # the device halves of a killed batch: only the references are solved
    again = list(lean.evaluate_many(Ws, devices={h["W"]: h for h in halves[:2]}))
    assert _factorizations()[1] - num2 == 4  # the third device, the three references
    assert all(a[k] == b[k] for a, b in zip(again, out, strict=True) for k in b)


def test_a_sweep_killed_between_its_halves_resumes_without_the_device_solves(tmp_path):
    """compute_spectrum, low memory: a kill after the device halves of a batch loses none;
    the resumed sweep solves the references only and gives the default's spectrum."""
    from pncdolfinx.params import Sweep
    from pncdolfinx.spectrum import DeviceModel, compute_spectrum

    cfg, cache = tiny_filter(2), tmp_path / "cache"
    sweep = Sweep(polarization="sh", W_min=0.54, W_max=0.56, n_points=3, max_solves=3,
                  eigen=False)
    ref = compute_spectrum(cfg, sweep, model=DeviceModel(cfg, "sh", cache=cache))
    lean = DeviceModel(cfg, "sh", cache=cache, low_memory=True)
    solve = lean.reference.solve

    def killed(om):
        raise KeyboardInterrupt("killed")

    lean.reference.solve = killed
    (tmp_path / "run").mkdir()
    with pytest.raises(KeyboardInterrupt):
        compute_spectrum(cfg, sweep, model=lean, outdir=tmp_path / "run")
    assert not (tmp_path / "run" / "points.jsonl").exists()
    assert len((tmp_path / "run" / "halves.jsonl").read_text().splitlines()) == 3
    assert _held(lean.device) == _held(lean.reference) == [], "freed on the way out"
    lean.reference.solve = solve
    devices = []
    solve_device = lean.device.solve
    lean.device.solve = lambda om: devices.append(om) or solve_device(om)
    said = []
    out = compute_spectrum(cfg, sweep, model=lean, outdir=tmp_path / "run",
                           progress=said.append)
    assert devices == [] and not any("device 1/" in m for m in said)
    assert np.array_equal(out.W, ref.W)
    assert np.allclose(out.T, ref.T, rtol=1e-10, atol=0)
