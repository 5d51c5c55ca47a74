"""The Q-aware drop objective: T at the target plus T's shortfall below 1/2 at its sides."""

import tomllib
from dataclasses import replace

import numpy as np
import pytest
from conftest import small_optimize_toml

from pncdolfinx.optimize.evaluate import (
    Evaluation,
    SidebandEvaluator,
    sideband_frequencies,
)
from pncdolfinx.optimize.run import Optimization, run_key
from pncdolfinx.params import ParameterError


class _Lorentzian:
    """A stand-in evaluator: the transmission of a full Lorentzian dip at W0 with Q."""

    goal = "drop"

    def __init__(self, W, W0=0.6, Q=1e4, feasible=True):
        self.W, self.W0, self.Q, self.feasible = W, W0, Q, feasible
        self.calls = 0

    def prepare(self, design):
        return design, "key", 0

    def evaluate(self, design):
        self.calls += 1
        x2 = (2 * self.Q * (self.W - self.W0) / self.W0) ** 2
        return Evaluation(x2 / (1 + x2), self.feasible, key="key")


def _sideband(q_min, **kw):
    main = _Lorentzian(0.6, **kw)
    sides = [_Lorentzian(W, **kw) for W in sideband_frequencies(0.6, q_min)]
    return SidebandEvaluator(main, sides, q_min=q_min), main, sides


def test_a_dip_of_q_min_is_half_deep_at_the_sides():
    ev, _, _ = _sideband(1e4, Q=1e4)
    e = ev.evaluate(None)
    assert e.sidebands == pytest.approx([0.5, 0.5], abs=1e-4)
    assert e.fitness == pytest.approx(0.0, abs=1e-4)
    sharper, broader = _sideband(1e4, Q=2e4)[0], _sideband(1e4, Q=5e3)[0]
    assert sharper.evaluate(None).fitness == pytest.approx(0.0, abs=1e-12)  # no penalty
    assert broader.evaluate(None).fitness == pytest.approx(0.5 - 0.2, abs=1e-3)  # x = 1/2


def test_candidates_that_do_not_drop_skip_the_sides_and_rank_below():
    off, _, sides = _sideband(1e4, W0=0.6006)  # dip 1e-3 away: T(W) ~ 1
    e = off.evaluate(None)
    assert e.sidebands == [] and all(s.calls == 0 for s in sides)
    assert e.fitness >= 1.0  # worse than any candidate whose sides were solved (< 1)
    assert off.evaluate(None) is e  # cached
    infeasible, _, sides = _sideband(1e4, feasible=False)
    assert not infeasible.evaluate(None).feasible and all(s.calls == 0 for s in sides)


def test_q_min_is_checked_and_keeps_old_run_keys():
    with pytest.raises(ParameterError, match="Optimization.q_min"):
        Optimization(q_min=5.0)
    with pytest.raises(ParameterError, match="Optimization.q_min"):
        Optimization(q_min=1e4, goal="raise")
    with pytest.raises(ParameterError, match="Optimization.q_min"):
        Optimization(q_min=1e4, method="adjoint")
    from pncdolfinx.config import config_from_dict

    cfg = config_from_dict({}, source="default")
    assert run_key(cfg, Optimization()) == run_key(cfg, Optimization(q_min=0.0))
    assert run_key(cfg, Optimization()) != run_key(cfg, Optimization(q_min=1e4))


@pytest.mark.slow
def test_the_mean_of_the_sides_follows_the_lorentzian_of_the_cavity_mode(tmp_path):
    """The filled cell of the small device: its complex eigenfrequency predicts the sides.

    The dip is not full (T0 = 0.14) and is asymmetric (Fano), but the mean of T at the two
    sides is T0 + (1 - T0) x^2 / (1 + x^2) with x = Q / q_min, the Lorentzian of the mode's
    own Q, to about 1%: the asymmetry cancels to first order in the mean.
    """
    from pncdolfinx.config import config_from_dict
    from pncdolfinx.optimize.pixels import PixelEvaluator
    from pncdolfinx.params import Cavity

    d = tomllib.loads(small_optimize_toml(6, ""))
    d.pop("optimize")
    cfg = replace(config_from_dict(d, source="small"), cavity=Cavity(N=6, H=1))
    solid = np.ones((6, 6), dtype=np.int8)
    probe = PixelEvaluator(cfg, "sh", 0.596, grid=6, cache=tmp_path)
    mode = probe.glued_device(solid).modes(0.596, nev=2)[0]
    assert mode.fraction > 0.3 and 300 < mode.Q < 3000
    W0, Q = mode.W.real, mode.Q
    main = PixelEvaluator(cfg, "sh", W0, grid=6, cache=tmp_path)
    T0 = main.evaluate(solid).fitness
    assert T0 < 0.5
    penalties = []
    for f in (0.5, 2.0):
        sides = [PixelEvaluator(cfg, "sh", W, grid=6, cache=tmp_path)
                 for W in sideband_frequencies(W0, f * Q)]
        e = SidebandEvaluator(main, sides, q_min=f * Q).evaluate(solid)
        x2 = 1 / f**2
        assert np.mean(e.sidebands) == pytest.approx(T0 + (1 - T0) * x2 / (1 + x2), abs=0.02)
        penalties.append(e.fitness - T0)
    assert penalties[0] == pytest.approx(0.0, abs=1e-12) and penalties[1] > 0.1


@pytest.mark.slow
def test_convergence_of_a_design_over_models(tmp_path):
    """converge(): the filled cell of the small device on three models, then resumed.

    Each model's dip is its own cavity mode (the sweep's FWHM Q within 10% of the
    eigenvalue's), the refined models have more dofs and shift W0 by less than the
    discretization error of this coarse mesh (2e-3 relative), and a rerun solves nothing.
    """
    import json

    from mpi4py import MPI

    from pncdolfinx.config import config_from_dict
    from pncdolfinx.optimize.convergence import converge

    d = tomllib.loads(small_optimize_toml(6, ""))
    d.pop("optimize")
    cfg = config_from_dict(d, source="small")
    opt = Optimization(W=0.596, N=6, refine_generations=0)
    solid = np.ones((6, 6), dtype=np.int8)
    said = []
    models = ("optimizer", "remeshed", "p3", "optimizer_sym")
    out = converge(cfg, opt, solid, comm=MPI.COMM_WORLD, outdir=tmp_path, models=models,
                   cache=tmp_path / "c", progress=said.append, max_solves=24)
    assert list(out) == list(models)
    for s in out.values():
        dip, mode = s["dip"], s["mode"]
        assert dip["W0"] == pytest.approx(mode["W0"], rel=5 / mode["Q"])
        assert dip["Q_fwhm"] == pytest.approx(mode["Q"], rel=0.1)
        assert abs(dip["W0"] / out["optimizer"]["dip"]["W0"] - 1) < 2e-3
    assert out["optimizer"]["shift_linewidths"] == 0.0
    assert out["p3"]["dofs"] > out["remeshed"]["dofs"]
    # the optimizer's model with its exterior meshed as mirror halves: the same mode, even
    # exactly (the whole exterior's is even to the mesh's asymmetry)
    assert out["optimizer_sym"]["mode"]["parity"] == pytest.approx(1.0, abs=1e-6)
    assert out["optimizer"]["mode"]["parity"] == pytest.approx(1.0, abs=1e-2)
    assert "shift_linewidths" in out["optimizer_sym"]
    assert (tmp_path / "field.png").exists() and (tmp_path / "field_fe.png").exists()
    assert json.loads((tmp_path / "converge.json").read_text()) == out
    said.clear()
    again = converge(cfg, opt, solid, comm=MPI.COMM_WORLD, outdir=tmp_path, models=models,
                     cache=tmp_path / "c", progress=said.append)
    assert again == out and all("done before" in m for m in said)


def test_converge_frees_each_model_before_the_next(tmp_path, monkeypatch):
    """converge() frees a model's matrices and factors, and drops it, before the next.

    The in-plane P3 model's factors are about 12 GB a rank: ``--models p3,h`` ran out of
    memory with the P3 model still held while the finer P2 one was built. A freed model
    still solves (it assembles and factors again) to the same answer.
    """
    import weakref

    from conftest import tiny_optimize_toml
    from mpi4py import MPI

    import pncdolfinx.spectrum
    from pncdolfinx.config import config_from_dict
    from pncdolfinx.optimize.convergence import converge

    built = []  # (weak reference, its device's HarmonicProblem) of each model built

    class Recorded(pncdolfinx.spectrum.DeviceModel):
        def __init__(self, *args, **kwargs):
            for ref, hp in built:  # the previous models: gone, and their PETSc objects freed
                assert ref() is None
                assert hp._lu is None and hp._A is None and hp._K is None and hp._M is None
            super().__init__(*args, **kwargs)
            built.append((weakref.ref(self), self.device))

    monkeypatch.setattr(pncdolfinx.spectrum, "DeviceModel", Recorded)
    d = tomllib.loads(tiny_optimize_toml(6, "W = 0.596\nN = 6\nrefine_generations = 0\n"))
    d.pop("optimize")
    cfg = config_from_dict(d, source="tiny")
    opt = Optimization(W=0.596, N=6, refine_generations=0)
    out = converge(cfg, opt, np.ones((6, 6), dtype=np.int8), comm=MPI.COMM_WORLD,
                   outdir=tmp_path, models=("remeshed", "p3"), cache=tmp_path / "c",
                   max_solves=14)
    assert list(out) == ["remeshed", "p3"] and len(built) == 2
    assert built[-1][0]() is None and built[-1][1]._lu is None

    from pncdolfinx.optimize.convergence import refined
    from pncdolfinx.optimize.evaluate import with_design

    model = pncdolfinx.spectrum.DeviceModel(
        refined(with_design(cfg, np.ones((6, 6), dtype=np.int8)), "remeshed"), "sh",
        cache=tmp_path / "c")
    before = model.evaluate(0.596)
    model.free()
    assert model.device._lu is None and model.reference._K is None
    after = model.evaluate(0.596)
    for k in ("phi_in", "phi_out", "E", "phi_out_ref"):
        assert after[k] == pytest.approx(before[k], rel=1e-10), k


def test_probe_modes_solves_t_at_a_mode_and_half_a_linewidth_either_side(tmp_path):
    """probe_modes(): T at a cavity mode's W0 and W0 -+ W0/(2Q), one batch, low memory.

    Probed here is the mode the sweep followed, whose sweep solved the same three
    frequencies (by default it is left out): the probe must give the sweep's T there (the
    default route, one frequency at a time, against a held low-memory batch), a dip at W0
    and about half as deep at the sides (a Lorentzian line). A model not run,
    and the optimizer's model, are refused by name.
    """
    import json

    from conftest import tiny_optimize_toml
    from mpi4py import MPI

    from pncdolfinx.config import config_from_dict
    from pncdolfinx.optimize.convergence import converge, probe_modes

    d = tomllib.loads(tiny_optimize_toml(6, ""))
    d.pop("optimize")
    cfg = config_from_dict(d, source="tiny")
    opt = Optimization(W=0.596, N=6, refine_generations=0)
    solid = np.ones((6, 6), dtype=np.int8)
    kw = dict(comm=MPI.COMM_WORLD, outdir=tmp_path, cache=tmp_path / "c")
    out = converge(cfg, opt, solid, models=("remeshed",), max_solves=14, **kw)
    mode = out["remeshed"]["mode"]  # (Q 62: a weak, broad line on this tiny device)
    said = []
    probes = probe_modes(cfg, opt, solid, model="remeshed", modes=[mode], low_memory=True,
                         progress=said.append, **kw)
    assert len(probes) == 1 and len(said) == 3
    pr = probes[0]
    swept = {p["W"]: p["phi_out"] / p["phi_out_ref"] for p in json.loads(
        (tmp_path / "remeshed" / "spectrum.json").read_text())["points"]}
    for W, T in zip(pr["W"], pr["T"], strict=True):
        assert T == pytest.approx(swept[W], rel=1e-8, abs=1e-10), W
    lo, mid, hi = pr["T"]
    assert mid < min(lo, hi) < 1
    # a Lorentzian dip is half as deep half a linewidth off (0.58 here: a sloped background)
    assert 0.3 < ((1 - lo) + (1 - hi)) / 2 / (1 - mid) < 0.7
    assert json.loads((tmp_path / "remeshed" / "probes.json").read_text()) == probes
    # by default the modes the sweep did not follow: here none (its one cavity mode)
    assert [m["W0"] for m in out["remeshed"]["cavity_modes"]] == [mode["W0"]]
    assert probe_modes(cfg, opt, solid, model="remeshed", **kw) == []
    assert json.loads((tmp_path / "remeshed" / "probes.json").read_text()) == []
    with pytest.raises(ValueError, match="optimizer"):
        probe_modes(cfg, opt, solid, model="optimizer", **kw)
    with pytest.raises(ValueError, match="run converge.py --models p3"):
        probe_modes(cfg, opt, solid, model="p3", **kw)


def _converge_on_two_ranks(tmp_path, *args, timeout: float, optimize: str = ""):
    """examples/paper/converge.py under mpiexec -n 2, cold cache, on the filled cell of the
    tiny drop filter (``optimize``: more lines of its [optimize] table): (the finished
    process, its results folder)."""
    import os
    import subprocess
    import sys

    from conftest import ROOT, mpiexec, tiny_optimize_toml

    exe = mpiexec()
    if exe is None:
        pytest.skip("mpiexec not found")
    cfg = tmp_path / "t.toml"
    cfg.write_text(tiny_optimize_toml(6, "W = 0.596\nN = 6\nrefine_generations = 0\n"
                                         + optimize))
    res = tmp_path / "res"
    res.mkdir()
    np.savez(res / "best_design.npz", design=np.ones((6, 6), dtype=np.int8), fitness=0.9)
    env = dict(os.environ, PNC_MESH_CACHE=str(tmp_path / "c"), OMP_NUM_THREADS="1")
    proc = subprocess.run([exe, "-n", "2", sys.executable,
                           str(ROOT / "examples" / "paper" / "converge.py"), str(cfg), str(res),
                           *args], capture_output=True, text=True, timeout=timeout, env=env)
    return proc, res


@pytest.mark.mpi
@pytest.mark.slow
def test_converge_script_on_two_ranks(tmp_path):
    """examples/paper/converge.py under mpiexec -n 2 with a cold cache: the optimizer's model
    is built on rank 0 alone, so PETSc must be up on every rank before (it hung there)."""
    import json

    proc, res = _converge_on_two_ranks(tmp_path, "--models", "optimizer,remeshed",
                                       "--max-solves", "16", timeout=900)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    out = json.loads((res / "converge" / "converge.json").read_text())
    a, b = out["optimizer"]["mode"], out["remeshed"]["mode"]
    assert b["W0"] == pytest.approx(a["W0"], rel=2e-3) and b["Q"] == pytest.approx(a["Q"],
                                                                                  rel=0.05)


@pytest.mark.mpi
def test_converge_script_refuses_the_optimizers_model_alone_on_two_ranks(tmp_path):
    """It hung at exit that way (PETSc's clean-up, after rank-0-only work): a clear refusal."""
    proc, res = _converge_on_two_ranks(tmp_path, "--models", "optimizer", timeout=300)
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "runs on one rank" in proc.stderr and "Traceback" not in proc.stderr
    assert not (res / "converge").exists()


@pytest.mark.mpi
def test_converge_script_refuses_the_optimizers_model_of_the_full_evaluator(tmp_path):
    """The full evaluator has no exterior to glue to: one line on every rank before any work
    (it raised on rank 0 alone, inside the rank-0 branch, and left rank 1 waiting)."""
    proc, res = _converge_on_two_ranks(tmp_path, "--models", "optimizer,remeshed",
                                       timeout=300, optimize='evaluator = "full"\n')
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert 'evaluator = "full"' in proc.stderr and "t.toml" in proc.stderr
    assert proc.stderr.count("error:") == 1 and "Traceback" not in proc.stderr
    assert not (res / "converge").exists()


def test_refined_models_follow_the_optimizers_resonance_not_the_nearest():
    # Fig. 3c: on the remeshed device a broad mode (R_B, Q 2.7e3) lies nearer the target
    # than the sharp one the optimizer made (R_A, Q 5.8e4); the refined model must be
    # reported on R_A, which the optimizer's mode identifies by its Q
    from types import SimpleNamespace

    from pncdolfinx.optimize.convergence import _cavity_mode, _rivals

    def mode(W, Q, fraction=0.18):
        return SimpleNamespace(W=complex(W, W / (2 * Q)), Q=Q, fraction=fraction)

    W = 0.7126512
    sharp, broad = mode(0.7125136, 5.88e4), mode(0.7127445, 2714)
    leaky = mode(0.7126500, 3e5, fraction=0.01)  # not a cavity mode
    modes = [broad, sharp, leaky]
    assert _cavity_mode(modes, W) is broad  # nearest the target
    like = {"W0": 0.7126469, "Q": 5.79e4}
    assert _cavity_mode(modes, W, like) is sharp
    assert _cavity_mode(modes, W, {"W0": 0.7127, "Q": 3000}) is broad
    far = mode(0.75, 5.79e4)  # the same Q far from the target is another resonance
    assert _cavity_mode([broad, far], W, like) is broad
    assert _cavity_mode([leaky], W, like) is None
    # Fig. 10, +1% seed 2 on the finer P2 mesh: its pair moved 0.55% below the target,
    # the followed mode (Q 6.3e5 on the optimizer's model) is the lower one of the two
    W, like = 0.5295448, {"W0": 0.5295459, "Q": 6.29e5}
    followed, partner = mode(0.5266519, 3.53e5, 0.36), mode(0.5266751, 1.57e7, 0.36)
    assert _cavity_mode([followed, partner], W, like) is followed
    assert _cavity_mode([followed, partner], W) is partner  # nearest the target
    assert _rivals([followed, partner], W, like, followed) == []  # Q 25x apart: clear
    # Fig. 11 on P3: the pair's Q (1.3e5, 2.2e5) both near the optimizer's 1.27e5: said
    W, like = 0.5976896, {"W0": 0.5976889, "Q": 1.27e5}
    lower, upper = mode(0.5935400, 1.34e5, 0.29), mode(0.5935827, 2.22e5, 0.29)
    assert _cavity_mode([lower, upper], W, like) is lower
    assert _rivals([lower, upper], W, like, lower) == [upper]


def test_refined_models_follow_the_parity_of_a_pair_where_it_is_clear():
    # Fig. 7, H = 3a: the cavity's pair is even (Q 8.0e6) and odd (Q 3.44e5, the one the
    # optimizer's model drops on) under the mirror through the cavity
    from types import SimpleNamespace

    from pncdolfinx.optimize.convergence import _cavity_mode, _rivals

    def mode(W, Q, parity=None):
        return SimpleNamespace(W=complex(W, W / (2 * Q)), Q=Q, fraction=0.46, parity=parity)

    W, like = 0.6263142, {"W0": 0.6263134, "Q": 3.44e5, "parity": -0.998}
    # a mesh that keeps the parities (P3, or any mesh made of mirror halves): the odd
    # one, though the even one is as near in Q (a pair whose Q is not converged): no rival
    even, odd = mode(0.6256120, 2.0e5, 0.98), mode(0.6256139, 6.0e5, -0.98)
    assert _cavity_mode([even, odd], W, {k: like[k] for k in ("W0", "Q")}) is even
    assert _cavity_mode([even, odd], W, like) is odd
    assert _rivals([even, odd], W, like, odd) == []
    # a gmsh mesh that mixes the pair (P2: parities +-0.52): Q decides, and the note says
    mixed = [mode(0.6260929, 1.268e6, 0.52), mode(0.6260940, 4.485e5, -0.52)]
    assert _cavity_mode(mixed, W, like) is mixed[1]
    assert _rivals(mixed, W, like, mixed[1]) == []  # (Q 2.8x apart)
    # an even followed mode; a mode without parity (an old record) is no candidate then,
    # unless no mode has that parity clearly
    like = {"W0": 0.6263131, "Q": 8.0e6, "parity": 0.998}
    plain = mode(0.6256100, 8.0e6)
    assert _cavity_mode([plain, even, odd], W, like) is even
    assert _cavity_mode([plain, odd], W, like) is plain


def test_a_refined_sweep_says_when_its_followed_mode_has_a_rival(tmp_path, monkeypatch):
    """_sweep names the pair's other mode when both are as near the followed Q (Fig. 11
    on P3), and says nothing when the choice is clear (Fig. 10 +1% seed 2)."""
    from types import SimpleNamespace

    import pncdolfinx.spectrum
    from pncdolfinx.optimize import convergence

    class Stop(Exception):
        pass

    def mode(W, Q, parity=None):
        return SimpleNamespace(W=complex(W, W / (2 * Q)), Q=Q, fraction=0.3, parity=parity)

    found = []

    class Record:  # the mode solve's record, without a model
        def __init__(self, *a, **k):
            pass

        def modes(self, W, nev):
            return found

    def window(*a):
        raise Stop  # past the choice of the mode: no sweep

    monkeypatch.setattr(pncdolfinx.spectrum, "ModeRecord", Record)
    monkeypatch.setattr(pncdolfinx.spectrum, "model_key", lambda *a: "k")
    monkeypatch.setattr(convergence, "sweep_window", window)
    for pair, W, like, rival in (
            ([mode(0.5935400, 1.34e5), mode(0.5935827, 2.22e5)], 0.5976896,
             {"W0": 0.5976889, "Q": 1.27e5}, "0.5935827 (Q 2.22e+05)"),
            ([mode(0.5266519, 3.53e5), mode(0.5266751, 1.57e7)], 0.5295448,
             {"W0": 0.5295459, "Q": 6.29e5}, None),
            # Fig. 11's P3 pair, had the optimizer's model given its mode an odd parity and
            # the P3 mesh mixed the two (+-0.45): following by Q is the guess said
            ([mode(0.5935400, 1.34e5, -0.45), mode(0.5935827, 2.22e5, 0.45)], 0.5976896,
             {"W0": 0.5976889, "Q": 1.27e5, "parity": -0.99},
             "0.5935827 (Q 2.22e+05, mixed +0.45)")):
        found[:] = pair
        said = []
        opt = SimpleNamespace(W=W, polarization="inplane")
        with pytest.raises(Stop):
            convergence._sweep(None, None, opt, tmp_path / "p3", said.append, 11, 40, 0.0,
                               like=like)
        if rival is None:
            assert said == []
        else:
            (msg,) = said
            assert msg.startswith(f"p3: cavity mode {rival}")
            assert "0.5935400" in msg
            assert msg.endswith("the mesh couples the pair") == (like.get("parity") is not None)


def test_refined_models_follow_a_given_mode_without_the_optimizers_model(tmp_path,
                                                                          monkeypatch):
    """converge(follow=...): a committed design solved on the remeshed models alone
    (converge.py --design DESIGN --follow W0,Q) follows its documented mode (Fig. 10 -1%:
    the nearest of a pair to the target is the other one); the optimizer's model's mode,
    when converge.json has it, comes first."""
    import importlib.util
    import json

    from conftest import ROOT, tiny_optimize_toml
    from mpi4py import MPI

    import pncdolfinx.spectrum
    from pncdolfinx.config import ConfigError, config_from_dict
    from pncdolfinx.optimize import convergence

    seen = []

    class Model:  # no mesh, no solve: only which mode _sweep is asked to follow
        dofs = 1

        def __init__(self, *a, **k):
            pass

        def free(self):
            pass

    def sweep(model, cfg, opt, folder, say, n_points, max_solves, t0, like=None):
        seen.append(like)
        return {"dofs": 1, "solves": 0, "seconds": 0.0, "dip": None}

    monkeypatch.setattr(pncdolfinx.spectrum, "DeviceModel", Model)
    monkeypatch.setattr(convergence, "_sweep", sweep)
    d = tomllib.loads(tiny_optimize_toml(6, ""))
    d.pop("optimize")
    cfg = config_from_dict(d, source="tiny")
    opt = Optimization(W=0.596, N=6, refine_generations=0)
    solid = np.ones((6, 6), dtype=np.int8)
    follow = {"W0": 0.5961, "Q": 2.2e5}
    convergence.converge(cfg, opt, solid, comm=MPI.COMM_WORLD, outdir=tmp_path / "a",
                         models=("remeshed",), follow=follow)
    said = []
    convergence.converge(cfg, opt, solid, comm=MPI.COMM_WORLD, outdir=tmp_path / "b",
                         models=("remeshed",), progress=said.append)
    assert "--follow" in said[0] and "nearest the target" in said[0]  # not silently
    mode = {"W0": 0.5959, "Q": 1e4, "fraction": 0.5}
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "converge.json").write_text(json.dumps({"optimizer": {"mode": mode}}))
    convergence.converge(cfg, opt, solid, comm=MPI.COMM_WORLD, outdir=tmp_path / "c",
                         models=("remeshed",), follow=follow)
    assert seen == [follow, None, mode]
    # the script's option: W0,Q, or a clear error
    spec = importlib.util.spec_from_file_location(
        "converge_script", ROOT / "examples" / "paper" / "converge.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    assert script._follow("0.5190597,226751") == {"W0": 0.5190597, "Q": 226751.0}
    assert script._follow(None) is None
    assert script._follow("0.6263134,344000,odd") == {"W0": 0.6263134, "Q": 344000.0,
                                                      "parity": -1.0}
    assert script._follow("0.6263131, 8e6, even")["parity"] == 1.0
    for bad in ("0.519", "0.519,x", "0.519,-3", "1,2,3", "0.519,3,up", "1,2,odd,4"):
        with pytest.raises(ConfigError, match="--follow"):
            script._follow(bad)


def test_a_sweep_resolves_a_mode_sharper_than_the_default_max_q():
    # Fig. 8 H = 3a (Q 8.1e6) and the paper's Fig. 11 (1.6e6): the convergence sweep's
    # max_q follows the sharpest cavity mode in its window, not the default 1e6
    from types import SimpleNamespace

    from pncdolfinx.optimize.convergence import _max_q
    from pncdolfinx.params import Sweep

    def mode(W, Q):
        return SimpleNamespace(W=complex(W, W / (2 * Q)), Q=Q)

    lo, hi = 0.6262, 0.6264
    assert _max_q([mode(0.6263, 5e4)], lo, hi) == Sweep.max_q
    assert _max_q([mode(0.6263, 8.1e6), mode(0.6263, 3e5)], lo, hi) == pytest.approx(8.1e7)
    assert _max_q([mode(0.70, 8.1e6)], lo, hi) == Sweep.max_q  # outside the window
    assert _max_q([mode(0.6263, float("inf"))], lo, hi) == Sweep.max_q  # a real eigenvalue


def test_the_sweep_window_spans_six_linewidths_but_stays_within_four_percent():
    # Fig. 7 at H = 0: a mode of Q 51 at the target gave a window of 0.540-0.698, past the
    # reference guide's band (T = 850 at 0.538); a sharp mode keeps its six linewidths
    from pncdolfinx.optimize.convergence import MAX_SPAN, sweep_window

    W = 0.6263142
    lo, hi = sweep_window(W, 0.6263, W / 3e5)
    assert lo == pytest.approx(0.6263 - 6 * W / 3e5) and hi == pytest.approx(W + 6 * W / 3e5)
    lo, hi = sweep_window(W, 0.619, 0.619 / 51)
    assert (lo, hi) == (pytest.approx(W * (1 - MAX_SPAN)), pytest.approx(W * (1 + MAX_SPAN)))
    assert hi - lo > 2 * 0.619 / 51  # the half-depth points of the broad line stay inside


def test_a_distorted_line_is_flagged_in_the_summary_and_refresh_rebuilds_it(tmp_path):
    # Fig. 3a: two overlapping dips; the FWHM of the one on the cavity mode spans both
    # (Q 1.6e3) while its eigenfrequency's Q is 8.0e3. The spectrum's Q agreement flags
    # it; the convergence summary must carry that flag and the trusted Q, and refresh()
    # must rebuild an older converge.json from the saved spectrum without solving
    import json

    from pncdolfinx.optimize.convergence import _summary, refresh

    W = 0.382547
    data = {"W": [0.3818, 0.38186, 0.38196, 0.38202, 0.3821],
            "T": [0.9, 0.0, 0.44, 0.0, 0.9],
            "resonances": [
                {"kind": "dip", "W0": 0.38186, "T0": 0.0, "efficiency": 1.0, "Q": 5325.0,
                 "samples_in_fwhm": 9},
                {"kind": "dip", "W0": 0.38202, "T0": 0.0, "efficiency": 1.0, "Q": 1637.0,
                 "samples_in_fwhm": 16}],
            "q_estimates": [
                {"eigen": {"Q": 3137.0}, "agreement": {"flag": True, "Q": 3137.0,
                                                       "trust": "eigen"}},
                {"eigen": {"Q": 7976.0}, "rational": {"Q": 7976.0},
                 "agreement": {"flag": True, "Q": 7976.0, "trust": "eigen"}}]}
    mode = {"W0": 0.382024, "Q": 7976.0, "fraction": 0.69}
    s = _summary(data, mode, W, 1000, 1.0, [mode, {"W0": 0.381858, "Q": 3137.0,
                                                   "fraction": 0.5}])
    assert s["dip"]["W0"] == 0.38202 and s["dip"]["Q_fwhm"] == 1637.0
    assert s["dip"]["flagged"] is True
    assert (s["dip"]["Q_trusted"], s["dip"]["trust"]) == (7976.0, "eigen")
    assert [m["W0"] for m in s["cavity_modes"]] == [0.381858, 0.382024]  # sorted by W
    assert s["check"] == {"W": 0.38186, "T": 0.0} and s["T_target"] is None

    (tmp_path / "p3").mkdir()
    (tmp_path / "p3" / "spectrum.json").write_text(json.dumps(data))
    old = {k: v for k, v in s.items() if k != "cavity_modes"}
    old["dip"] = {k: v for k, v in s["dip"].items() if k not in ("Q_trusted", "trust")}
    old["dip"]["flagged"] = False  # what the summary said before it read the agreement
    (tmp_path / "converge.json").write_text(json.dumps({"p3": old}))
    said = []
    got = refresh(tmp_path, W, progress=said.append)["p3"]
    assert got["dip"]["flagged"] is True and got["dip"]["Q_trusted"] == 7976.0
    # this spectrum has no samples (points): its judged estimates are kept, and it says so
    assert len(said) == 1 and said[0].startswith("p3: ") and "kept" in said[0]
    assert json.loads((tmp_path / "converge.json").read_text())["p3"] == got
