"""A resumed sweep redoes no solve: its mode searches are kept in ``modes.jsonl``, and a
frequency a last-digit away from a solved one (a new mode solve's window) is that one."""

import json

import numpy as np
import pytest
from conftest import tiny_filter
from mpi4py import MPI

from pncdolfinx.solvers.modes import Mode, ModeNotFoundError
from pncdolfinx.spectrum import ModeRecord


def _mode(W, Q, fraction):
    w = complex(W, -W / (2 * Q))
    return Mode(omega=2 * np.pi * w, W=w, Q=Q, fraction=fraction, u=object())


class _Model:
    """Two modes about any centre above 0.5, none below; counts its searches."""

    comm = MPI.COMM_SELF

    def __init__(self):
        self.calls = []

    def modes(self, W, nev=4):
        self.calls.append((W, nev))
        if W < 0.5:
            raise ModeNotFoundError(f"no eigenpair near W = {W}")
        return [_mode(W + 1e-4, 2.2e5, 0.4), _mode(W - 3e-3, 80.0, 0.01)][:nev]


def _same(a, b) -> bool:
    return [(m.W, m.Q, m.fraction) for m in a] == [(m.W, m.Q, m.fraction) for m in b]


def test_searches_are_taken_from_the_record_and_failures_kept(tmp_path):
    path = tmp_path / "modes.jsonl"
    model = _Model()
    rec = ModeRecord(model, path, "k")
    first = rec.modes(0.5935827, nev=4)
    with pytest.raises(ModeNotFoundError, match="near W = 0.4"):
        rec.modes(0.4)
    assert rec.modes(0.5935827, nev=4) == first  # the same search: not solved again
    assert len(model.calls) == 2 and rec.solved == 2

    fresh = _Model()  # a resumed run
    again = ModeRecord(fresh, path, "k")
    got = again.modes(0.5935827, nev=4)
    assert _same(got, first) and all(m.u is None for m in got)  # exact, without fields
    with pytest.raises(ModeNotFoundError, match="near W = 0.4"):
        again.modes(0.4)
    assert fresh.calls == [] and again.solved == 0
    again.modes(0.5935827, nev=1)  # another search (nev), another centre, another model
    again.modes(0.6)
    ModeRecord(fresh, path, "other model").modes(0.5935827, nev=4)
    assert fresh.calls == [(0.5935827, 1), (0.6, 4), (0.5935827, 4)]
    # about a centre a last digit away (a window from a new mode solve): the same search;
    # 1e-8 away (a twentieth of a linewidth at Q 5e6): another
    assert _same(again.modes(0.5935827 * (1 + 3e-14)), first) and len(fresh.calls) == 3
    again.modes(0.5935827 * (1 + 1e-8))
    assert len(fresh.calls) == 4


def test_a_modes_parity_is_kept_in_the_record_and_old_records_stay_valid(tmp_path):
    from dataclasses import replace

    path = tmp_path / "modes.jsonl"

    class Parities(_Model):
        def modes(self, W, nev=4):
            a, b = super().modes(W, nev)
            return [replace(a, parity=-0.9999), b]  # (b: a device without the mirror)

    ModeRecord(Parities(), path, "k").modes(0.6)
    got = ModeRecord(_Model(), path, "k").modes(0.6)
    assert [m.parity for m in got] == [-0.9999, None]
    old = tmp_path / "old.jsonl"  # written before modes had a parity
    ModeRecord(_Model(), old, "k").modes(0.6)
    assert "parity" not in old.read_text()
    model, said = _Model(), []
    assert [m.parity for m in ModeRecord(model, old, "k", progress=said.append).modes(0.6)] \
        == [None, None]
    assert said == [] and model.calls == []


@pytest.mark.parametrize("damage", ["cut line", "wrong number", "no modes", "not json"])
def test_damaged_mode_records_are_searched_again(tmp_path, damage):
    path = tmp_path / "modes.jsonl"
    first = ModeRecord(_Model(), path, "k").modes(0.6)
    ModeRecord(_Model(), path, "k").modes(0.7)
    lines = path.read_text().splitlines()
    rec = json.loads(lines[0])
    if damage == "cut line":  # the crash's half-written last record
        lines = [lines[1], lines[0][: len(lines[0]) // 2]]
    elif damage == "wrong number":  # valid JSON, caught by the record's checksum
        rec["modes"]["modes"][0]["Q"] *= 1.01
        lines[0] = json.dumps(rec)
    elif damage == "no modes":  # a checksum that matches a malformed record
        from pncdolfinx.spectrum import _digest

        body = {"W_target": 0.6, "nev": 4, "modes": [{"Q": "high"}]}
        lines[0] = json.dumps({"key": "k", "modes": body, "sha256": _digest("k", "modes", body)})
    else:
        lines[0] = "{modes"
    path.write_text("\n".join(lines) + ("" if damage == "cut line" else "\n"))
    model, said = _Model(), []
    rec = ModeRecord(model, path, "k", progress=said.append)
    if damage == "cut line":  # what a kill leaves: not a damaged record
        assert said == []
    else:
        assert said == [f"warning: {path}: 1 damaged record(s) left out (line(s) 1): "
                        "their mode searches are solved again"]
    assert _same(rec.modes(0.6), first) and model.calls == [(0.6, 4)]
    assert rec.modes(0.7) and model.calls == [(0.6, 4)]  # the intact record is used
    assert json.loads(path.read_text().splitlines()[-1])["modes"]["W_target"] == 0.6  # the
    # new record starts on a line of its own


def test_a_resumed_sweep_redoes_no_solve(tmp_path, mesh_cache):
    """A second run into the same folder: no frequency and no mode solved, the same result."""
    from pncdolfinx.params import Sweep
    from pncdolfinx.spectrum import DeviceModel, compute_spectrum

    cfg = tiny_filter(2, np.ones((2, 2)))  # its filled cell's mode: Q ~ 60 near 0.596
    model = DeviceModel(cfg, "sh", cache=mesh_cache)
    calls = {"modes": 0, "evaluate": 0}
    modes, evaluate = model.modes, model.evaluate

    def counted(name, f):
        def g(*args, **kw):
            calls[name] += 1
            return f(*args, **kw)
        return g

    model.modes, model.evaluate = counted("modes", modes), counted("evaluate", evaluate)
    sweep = Sweep(W_min=0.575, W_max=0.615, n_points=5, max_solves=12)
    a = compute_spectrum(cfg, sweep, model=model, outdir=tmp_path)
    assert calls["modes"] >= 1 and calls["evaluate"] >= 9  # (the seeds: one search)
    assert a.modes and a.modes[0]["resolved"]
    calls.update(modes=0, evaluate=0)
    b = compute_spectrum(cfg, sweep, model=model, outdir=tmp_path)
    assert calls == {"modes": 0, "evaluate": 0}
    assert np.array_equal(a.W, b.W) and np.array_equal(a.T, b.T)
    assert json.dumps(a.modes) == json.dumps(b.modes)  # (as text: a NaN strength)
    assert json.dumps(a.poles) == json.dumps(b.poles)
    # and it says so, instead of "0.0 s each" for the model
    from pncdolfinx.cli import _solve_times

    assert (a.resumed, b.resumed) == (0, len(b.W)) and b.to_dict()["resumed"] == len(b.W)
    assert _solve_times(a).endswith(" s each") and float(_solve_times(a).split()[0]) > 0
    assert _solve_times(b) == f"all {len(b.W)} resumed from points.jsonl, none solved in this run"


def test_a_window_a_last_digit_away_reuses_the_solved_points(tmp_path, mesh_cache):
    """A resumed converge sweep gets its window from a new mode solve, which can differ
    from the first run's by 1e-13: its frequencies are the solved ones, not solved again."""
    from pncdolfinx.params import Sweep
    from pncdolfinx.spectrum import DeviceModel, _digest, compute_spectrum

    cfg = tiny_filter(2, np.ones((2, 2)))
    model = DeviceModel(cfg, "sh", cache=mesh_cache)
    count = [0]
    evaluate = model.evaluate

    def counted(W):
        count[0] += 1
        return evaluate(W)

    model.evaluate = counted
    lo, hi = 0.5935665872645537, 0.5977057
    kw = {"n_points": 3, "max_solves": 3, "eigen": False}
    a = compute_spectrum(cfg, Sweep(W_min=lo, W_max=hi, **kw), model=model, outdir=tmp_path)
    assert count[0] == 3
    b = compute_spectrum(cfg, Sweep(W_min=lo * (1 + 2e-13), W_max=hi * (1 - 2e-13), **kw),
                         model=model, outdir=tmp_path)
    assert count[0] == 3 and np.array_equal(a.W, b.W) and np.array_equal(a.T, b.T)
    with (tmp_path / "points.jsonl").open() as f:  # a point solved twice a last digit
        twice = json.loads(f.readline())  # apart (by a version before the tolerance)
    twice["point"]["W"] *= 1 + 7e-14
    twice["sha256"] = _digest(twice["key"], "point", twice["point"])
    with (tmp_path / "points.jsonl").open("a") as f:
        f.write(json.dumps(twice) + "\n")
    d = compute_spectrum(cfg, Sweep(W_min=lo, W_max=hi, **kw), model=model, outdir=tmp_path)
    assert count[0] == 3 and np.array_equal(a.W, d.W)  # one of the two is used
    c = compute_spectrum(cfg, Sweep(W_min=lo * (1 + 1e-8), W_max=hi, **kw), model=model,
                         outdir=tmp_path)  # 1e-8 away: its own frequency (the lower end)
    assert count[0] == 4 and c.W[0] == pytest.approx(lo * (1 + 1e-8), rel=1e-15)
