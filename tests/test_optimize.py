"""The optimization driver: determinism over ranks, resume, kill -9, refusals, real run."""

import itertools
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, run_mpi, small_optimize_toml

from pncdolfinx.geometry.design import decode, gene_count
from pncdolfinx.optimize.checkpoint import CheckpointError, design_key
from pncdolfinx.optimize.evaluate import Evaluation
from pncdolfinx.optimize.ga import genes_from_string
from pncdolfinx.optimize.run import Optimization, run_optimization
from pncdolfinx.params import DeviceConfig, ParameterError


class HammingEvaluator:
    """Cheap analytic fitness: pixels differing from a hidden symmetric pattern."""

    def __init__(self, N, delay=0.0):
        rng = np.random.default_rng(12345)
        self.target = decode(rng.integers(0, 2, gene_count(N)), N)
        self.delay = delay

    def prepare(self, design):
        return design, design_key(design), 0

    def evaluate(self, design):
        time.sleep(self.delay)
        return Evaluation(float(np.sum(design != self.target)), True, key=design_key(design))


def factory(cfg, opt, group, N):
    return HammingEvaluator(N)


OPT = Optimization(N=8, generations=12, refine_generations=0, population=10, seed=3)


def run(tmp, opt=OPT, **kw):
    from mpi4py import MPI

    return run_optimization(DeviceConfig(), opt, comm=MPI.COMM_WORLD, outdir=tmp,
                            evaluator_factory=factory, config_key="k", **kw)


def test_driver_improves_and_resumes_bit_for_bit(tmp_path):
    full = run(tmp_path / "a")
    hist = [h["best"] for h in full.history]
    assert all(b2 <= b1 for b1, b2 in itertools.pairwise(hist))  # elitism
    assert hist[-1] < hist[0]
    part = run(tmp_path / "b", stop_after=5)
    assert len(part.history) == 5
    resumed = run(tmp_path / "b", resume=True)
    assert resumed.history == full.history
    assert np.array_equal(resumed.best_design, full.best_design)
    assert json.loads((tmp_path / "b/history.json").read_text())["history"] == full.history


def test_the_checkpoint_alone_carries_a_run_to_another_folder(tmp_path):
    """A run moved to another machine with its checkpoint.json only (the evaluation logs
    are a cache, as under examples/paper/checkpoints/) resumes to the unbroken result."""
    import shutil

    full = run(tmp_path / "a")
    run(tmp_path / "b", stop_after=5)
    assert list((tmp_path / "b").glob("evaluations-*.jsonl"))
    (tmp_path / "c").mkdir()
    shutil.copy(tmp_path / "b" / "checkpoint.json", tmp_path / "c")
    moved = run(tmp_path / "c", resume=True)
    assert moved.history == full.history
    assert np.array_equal(moved.best_design, full.best_design)
    # a finished run too: its history.json (which `pnc optimize` plots) is written again
    # (its design: test_resuming_a_finished_run_sets_up_no_evaluator)
    (tmp_path / "d").mkdir()
    shutil.copy(tmp_path / "a" / "checkpoint.json", tmp_path / "d")
    done = run(tmp_path / "d", resume=True)
    assert done.best_fitness == full.best_fitness and done.history == full.history
    assert (json.loads((tmp_path / "d/history.json").read_text())
            == json.loads((tmp_path / "a/history.json").read_text()))


def test_resuming_a_finished_run_sets_up_no_evaluator(tmp_path):
    """--resume of a finished GA (killed in its final spectra) needs only the design filter.

    Setting the evaluator up again cost 41 s on the Fig. 9a device (minutes uncached).
    The result is the run's: same best design, fitness, history and evaluation count.
    """
    from mpi4py import MPI

    from pncdolfinx.optimize.evaluate import prepare_design

    opt = Optimization(N=8, generations=4, refine_generations=3, population=8, seed=5)

    class Filtered(HammingEvaluator):
        def prepare(self, design):
            return prepare_design(design, opt.e_star)

    def refuse(cfg, opt, group, N):
        raise AssertionError(f"an evaluator was set up for the finished stage at N = {N}")

    def go(factory, **kw):
        return run_optimization(DeviceConfig(), opt, comm=MPI.COMM_WORLD, outdir=tmp_path,
                                evaluator_factory=factory, config_key="k", **kw)

    full = go(lambda cfg, o, group, N: Filtered(N))
    again = go(refuse, resume=True)
    assert np.array_equal(again.best_design, full.best_design)
    assert (again.best_fitness, again.history, again.evaluations) == (
        full.best_fitness, full.history, full.evaluations)


def test_refusals(tmp_path):
    run(tmp_path, stop_after=1)
    with pytest.raises(CheckpointError, match="already holds a run"):
        run(tmp_path)
    from mpi4py import MPI

    with pytest.raises(CheckpointError, match="different configuration"):
        run_optimization(DeviceConfig(), OPT, comm=MPI.COMM_WORLD, outdir=tmp_path,
                         evaluator_factory=factory, config_key="other", resume=True)
    (tmp_path / "checkpoint.json").write_text('{"format": "pncdolfinx.checkp')
    with pytest.raises(CheckpointError, match="corrupted"):
        run(tmp_path, resume=True)
    with pytest.raises(CheckpointError, match="no checkpoint"):
        run(tmp_path / "empty", resume=True)
    with pytest.raises(ParameterError, match="Optimization.N = 7"):
        Optimization(N=7)


def test_two_stages_refine_the_best(tmp_path):
    opt = Optimization(N=4, generations=4, refine_generations=3, population=6, seed=0)
    res = run(tmp_path, opt)
    assert res.best_design.shape == (8, 8)
    hist = json.loads((tmp_path / "history.json").read_text())
    assert hist["stage"] == 1 and hist["N"] == 8 and len(hist["history"]) == 3
    # the first stage's history is kept, and every generation's evaluation rate
    (first,) = hist["previous"]
    assert first["N"] == 4 and len(first["history"]) == len(first["timing"]) == 4
    assert len(hist["timing"]) == 3
    rates = [t["evaluations_per_second"] for t in hist["timing"] + first["timing"]]
    assert all(r >= 0 for r in rates) and max(rates) > 0  # (4x4 has only 8 designs)
    assert res.evaluations == first["history"][-1]["n_evaluations"] + res.history[-1][
        "n_evaluations"]
    # resumed inside the second stage: the same record
    part = run(tmp_path / "b", opt, stop_after=5)
    assert len(part.history) == 1
    run(tmp_path / "b", opt, resume=True)
    again = json.loads((tmp_path / "b" / "history.json").read_text())
    assert again["previous"][0]["history"] == first["history"]
    assert again["history"] == hist["history"]
    from pncdolfinx.viz import plot_history

    assert plot_history(hist, tmp_path / "h.png").stat().st_size > 5000


class FilteringHamming(HammingEvaluator):
    """Hamming fitness of the abuttal-filtered design, infeasible below the minimum width."""

    def prepare(self, design):
        from pncdolfinx.optimize.evaluate import prepare_design

        return prepare_design(design, 1 / 30)

    def evaluate(self, design):
        f, key, violation = self.prepare(design)
        return Evaluation(float(np.sum(f != self.target)) + 100 * violation, not violation,
                          key=key)


def test_second_stage_is_seeded_with_the_refined_filtered_design(tmp_path):
    from mpi4py import MPI

    from pncdolfinx.geometry.design import refine

    opt = Optimization(N=30, generations=3, refine_generations=1, population=6, seed=0)
    seen = {}

    def fac(cfg, o, group, N):
        seen[N] = FilteringHamming(N)
        return seen[N]

    run_optimization(DeviceConfig(), opt, comm=MPI.COMM_WORLD, outdir=tmp_path,
                     evaluator_factory=fac, config_key="k")
    hist = json.loads((tmp_path / "history.json").read_text())
    best30 = decode(genes_from_string(hist["previous"][0]["history"][-1]["best_genes"]), 30)
    from pncdolfinx.optimize.checkpoint import load_checkpoint

    state = load_checkpoint(tmp_path / "checkpoint.json", "k")["ga"]
    seed = decode(genes_from_string(state["history"][0]["best_genes"]), 60)
    filtered = seen[30].prepare(best30)[0]
    assert not np.array_equal(filtered, best30)  # the filter changed the raw best genes
    # the elite of the 60 x 60 stage is the refined filtered design, and it stays feasible
    assert np.array_equal(seed, refine(filtered, 2))
    assert seen[60].prepare(seed)[2] == 0


def test_a_run_killed_between_stages_resumes_without_the_finished_stage_evaluator(tmp_path):
    # Fig. 9a: killed (out of memory) while the 60 x 60 evaluator was set up; the resume
    # spent 204 s building the 30 x 30 one again only to hand its best design on
    from mpi4py import MPI

    opt = Optimization(N=30, generations=3, refine_generations=2, population=6, seed=0)
    built = []

    def fac(cfg, o, group, N):
        built.append(N)
        return FilteringHamming(N)

    def go(out, **kw):
        return run_optimization(DeviceConfig(), opt, comm=MPI.COMM_WORLD, outdir=out,
                                evaluator_factory=fac, config_key="k", **kw)

    full = go(tmp_path / "a")
    go(tmp_path / "b", stop_after=3)  # the checkpoint: stage 1 complete, stage 2 not begun
    built.clear()
    resumed = go(tmp_path / "b", resume=True)
    assert built == [60]
    assert resumed.history == full.history
    assert np.array_equal(resumed.best_design, full.best_design)


SCRIPT = """
import json, sys, time
import numpy as np
from mpi4py import MPI
sys.path.insert(0, "tests")
from test_optimize import OPT, factory, run_optimization, HammingEvaluator
from pncdolfinx.params import DeviceConfig
import test_optimize
delay = float(sys.argv[2])
test_optimize.factory = lambda c, o, g, N: HammingEvaluator(N, delay)
res = run_optimization(DeviceConfig(), OPT, comm=MPI.COMM_WORLD, outdir=sys.argv[1],
                       evaluator_factory=test_optimize.factory, config_key="k",
                       resume=len(sys.argv) > 3)
if MPI.COMM_WORLD.rank == 0:
    print(json.dumps({"history": res.history, "best": res.best_design.tolist()}))
"""


@pytest.mark.mpi
def test_same_history_on_one_and_two_ranks(tmp_path):
    one = run_mpi(SCRIPT, n=1, args=(str(tmp_path / "1"), "0"))
    two = run_mpi(SCRIPT, n=2, args=(str(tmp_path / "2"), "0"))
    assert one == two
    logs = sorted((tmp_path / "2").glob("evaluations-*.jsonl"))
    assert len(logs) == 2 and all(p.stat().st_size > 0 for p in logs)  # both groups worked


def test_kill_9_then_resume_matches_uninterrupted(tmp_path):
    ref = run(tmp_path / "ref")
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT, str(out), "0.02"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    ckpt = out / "checkpoint.json"
    deadline = time.time() + 60
    while time.time() < deadline:
        if ckpt.exists():
            try:
                if json.loads(ckpt.read_text())["generation"] >= 4:
                    break
            except (json.JSONDecodeError, KeyError):
                pass
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    gen_at_kill = json.loads(ckpt.read_text())["generation"]
    assert gen_at_kill < OPT.generations  # really interrupted
    resumed = run(out, resume=True)
    assert resumed.history == ref.history
    assert np.array_equal(resumed.best_design, ref.best_design)


@pytest.mark.slow
def test_real_optimization_lowers_the_output_energy(tmp_path, mesh_cache):
    from pncdolfinx.cli import main

    cfg = Path(tmp_path) / "o.toml"
    cfg.write_text(small_optimize_toml(8, """polarization = "sh"
W = 0.5958
N = 8
generations = 8
refine_generations = 0
population = 8
seed = 2
evaluator = "full"
""", resolution="ligament_elements = 1"))
    out = tmp_path / "out"
    assert main(["optimize", str(cfg), "-o", str(out), "--cache", str(mesh_cache),
                 "--no-spectrum"]) == 0
    hist = json.loads((out / "history.json").read_text())["history"]
    # the GA found a cavity that lets less power through than any initial one (measured:
    # 0.9908 -> 0.9716 of the reference E(W) in 8 generations)
    assert hist[-1]["best"] < hist[0]["population_best"]
    res = json.loads((out / "result.json").read_text())
    assert res["best_fitness"] == pytest.approx(hist[-1]["best"])
    assert (out / "best_design.png").stat().st_size > 5000
    assert (out / "history.png").stat().st_size > 5000
