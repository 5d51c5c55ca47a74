"""Genetic algorithm, checkpoints, resume after a kill, evaluation log."""

import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pncdolfinx.geometry import design as dz
from pncdolfinx.optimize import checkpoint as ck
from pncdolfinx.optimize.ga import GAOptions, GeneticAlgorithm, refine_genes, run_serial
from pncdolfinx.params import ParameterError

ROOT = Path(__file__).resolve().parents[1]


def hamming_problem(N, seed=123):
    """Cheap analytic fitness: pixels differing from a hidden symmetric pattern (optimum 0)."""
    target = dz.decode(np.random.default_rng(seed).integers(0, 2, dz.gene_count(N)), N)

    def fitness(genes):
        return float((dz.decode(genes, N) != target).sum())

    return fitness, dz.encode(target)


def new_ga(n_genes, **kw):
    ga = GeneticAlgorithm(GAOptions(**kw))
    ga.initial_population(n_genes)
    return ga


def stop_at_zero(ga, entry):
    return entry["best"] == 0


# --------------------------------------------------------------------------- options
@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"population": 1}, r"GAOptions.population = 1 is invalid: must be an integer >= 2"),
        ({"crossover": 1.5}, r"GAOptions.crossover = 1.5 is invalid: must be a probability"),
        ({"mutation": -0.1}, r"GAOptions.mutation = -0.1 is invalid"),
        ({"elitism": 20}, r"GAOptions.elitism = 20 is invalid: .*< population = 20"),
        ({"selection": "rank"}, r"GAOptions.selection = 'rank' is invalid: must be one of"),
        ({"tournament_size": 0}, r"GAOptions.tournament_size = 0 is invalid"),
        ({"crossover_kind": "x"}, r"GAOptions.crossover_kind = 'x' is invalid"),
        ({"generations": -1}, r"GAOptions.generations = -1 is invalid"),
        ({"seed": 1.5}, r"GAOptions.seed = 1.5 is invalid"),
        ({"adaptive": 1}, r"GAOptions.adaptive = 1 is invalid"),
    ],
)
def test_options_validation(kw, match):
    with pytest.raises(ParameterError, match=match):
        GAOptions(**kw)


def test_paper_defaults():
    o = GAOptions()
    assert (o.population, o.crossover, o.mutation, o.elitism) == (20, 0.9, 0.02, 1)
    assert o.adaptive and o.generations == 1000


# --------------------------------------------------------------------------- search
@pytest.mark.parametrize(
    ("N", "kw", "budget"),
    [
        (12, {"selection": "tournament"}, 200),  # measured: optimum at generation 13
        (12, {"selection": "roulette"}, 200),  # measured: 7
        (12, {"crossover_kind": "uniform"}, 200),  # measured: 13
        (12, {"crossover_kind": "one_point", "adaptive": False}, 300),  # measured: 15
        (12, {"unique": False}, 300),  # measured: 36
        (30, {}, 600),  # 120 genes, paper defaults; measured: 138 (167 without novelty)
    ],
)
def test_reaches_optimum(N, kw, budget):
    fitness, target = hamming_problem(N)
    ga = new_ga(dz.gene_count(N), seed=0, **kw)
    run_serial(ga, fitness, budget, callback=stop_at_zero)
    genes, f = ga.best()
    assert f == 0.0
    assert np.array_equal(genes, target)
    assert ga.history[-1]["generation"] < budget
    best = [h["best"] for h in ga.history]
    assert all(b1 <= b0 for b0, b1 in itertools.pairwise(best))
    # the random start is far from the optimum: the search did the work
    assert best[0] > 0.2 * N * N


def test_novelty_every_child_is_a_new_design():
    # key: designs that differ only in the last gene count as the same design (like two gene
    # vectors that filter to the same cavity)
    def key(genes):
        return "".join(map(str, genes[:-1]))

    fitness, _ = hamming_problem(8)
    ga = GeneticAlgorithm(GAOptions(seed=3, population=10, mutation=0.0, crossover=0.0),
                          key=key)
    ga.initial_population(dz.gene_count(8))
    seen = {key(g) for g in ga.population}
    for _ in range(30):
        # no mutation and no crossover: without the novelty rule every child would be a copy
        genes = ga.ask()
        keys = [key(g) for g in genes]
        assert len(set(keys)) == len(keys)
        if ga.generation:
            assert not seen.intersection(keys)
        seen.update(keys)
        ga.tell([fitness(g) for g in genes])
    # the same settings without the rule: the population collapses onto known designs
    plain = GeneticAlgorithm(GAOptions(seed=3, population=10, mutation=0.0, crossover=0.0,
                                       unique=False), key=key)
    plain.initial_population(dz.gene_count(8))
    run_serial(plain, fitness, 5)
    assert len({key(g) for g in plain.ask()}) < 9
    # the seen set is part of the state: a resumed GA keeps refusing old designs
    twin = GeneticAlgorithm.from_state(json.loads(json.dumps(ga.state())), key=key)
    run_serial(ga, fitness, 5)
    run_serial(twin, fitness, 5)
    assert twin.state() == ga.state()


def test_elitism_and_evaluation_count():
    fitness, _ = hamming_problem(10)
    calls = []

    def counted(genes):
        calls.append(1)
        return fitness(genes)

    ga = new_ga(dz.gene_count(10), seed=4, population=12, elitism=2)
    for g in range(15):
        entry = ga.step(lambda genes: [counted(x) for x in genes])
        assert entry["generation"] == g
        # the two elites lead the next population, unchanged and with their fitness
        assert np.array_equal(ga.population[0], ga.best()[0])
        assert ga.fitness[0] == ga.best()[1] == entry["best"]
        assert np.isnan(ga.fitness[2:]).all() and np.isfinite(ga.fitness[:2]).all()
        assert len(ga.ask()) == 10
    # generation 0 evaluates 12, every later one 12 - 2 (elites are not re-evaluated)
    assert len(calls) == ga.n_evaluations == 12 + 14 * 10
    assert ga.history[-1]["n_evaluations"] == len(calls)


def test_same_seed_same_run_different_seed_different_run():
    fitness, _ = hamming_problem(12)
    runs = [run_serial(new_ga(21, seed=s), fitness, 30).history for s in (5, 5, 6)]
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]
    assert [h["best_genes"] for h in runs[0]] != [h["best_genes"] for h in runs[2]]


def test_independent_of_evaluation_order_and_ask_is_pure():
    # the MPI layer may evaluate in any order on any number of ranks: only the order of the
    # fitnesses passed to tell() matters, and ask() draws no random numbers
    fitness, _ = hamming_problem(12)
    serial = run_serial(new_ga(21, seed=2), fitness, 20)
    ga = new_ga(21, seed=2)
    rng = np.random.default_rng(99)
    for _ in range(20):
        rng_before = json.dumps(ga.rng.bit_generator.state)
        genes = ga.ask()
        assert [g.tolist() for g in ga.ask()] == [g.tolist() for g in genes]
        assert json.dumps(ga.rng.bit_generator.state) == rng_before
        results = {}
        for chunk in np.array_split(rng.permutation(len(genes)), 3):  # 3 "ranks"
            for i in chunk[::-1]:
                results[int(i)] = fitness(genes[i])
        ga.tell([results[i] for i in range(len(genes))])
    assert ga.state() == serial.state()


def test_failed_evaluations_rank_last():
    fitness, _ = hamming_problem(10)
    ga = new_ga(15, seed=1, population=10)
    genes = ga.ask()
    f = [fitness(g) for g in genes]
    f[0] = f[3] = float("nan")  # e.g. a solver that did not converge
    entry = ga.tell(f, feasible=[True] * 8 + [False] * 2)
    assert entry["best"] == min(x for x in f if x == x)
    assert entry["feasible_fraction"] == pytest.approx(0.8)
    assert len(ga.ask()) == 9
    with pytest.raises(ValueError, match="expects 9 fitness values"):
        ga.tell([1.0] * 3)


def test_adaptive_mutation_rule():
    ga = new_ga(15, seed=0, population=4, mutation=0.1, mutation_floor=0.25)
    f = np.array([1.0, 2.0, 3.0, 6.0])  # f_min = 1, f_avg = 3
    rates = ga._rates(np.array([1.0, 2.0, 3.0, 6.0, np.inf]), f)
    # best parents at floor * P_m, linear up to P_m at the mean, P_m above it
    assert rates == pytest.approx([0.025, 0.0625, 0.1, 0.1, 0.1])
    assert ga._rates(np.ones(3), np.ones(4)) == pytest.approx([0.1] * 3)  # collapsed
    fixed = new_ga(15, seed=0, population=4, mutation=0.1, adaptive=False)
    assert fixed._rates(np.array([1.0, 6.0]), f) == pytest.approx([0.1, 0.1])


def test_seeded_two_step_run():
    # the paper's two steps, in miniature: the best 6x6 design, refined, seeds the 12x12 run
    fit6, _ = hamming_problem(6)
    coarse = run_serial(new_ga(dz.gene_count(6), seed=0), fit6, 10)
    g6, _ = coarse.best()
    g12 = refine_genes(g6, 6)
    assert g12.shape == (dz.gene_count(12),)
    assert np.array_equal(dz.decode(g12, 12), dz.refine(dz.decode(g6, 6)))
    fit12, _ = hamming_problem(12)
    fine = GeneticAlgorithm(GAOptions(seed=1))
    pop = fine.initial_population(dz.gene_count(12), seed_genes=g12)
    assert np.array_equal(pop[0], g12)
    run_serial(fine, fit12, 3)
    assert fine.history[0]["best"] <= fit12(g12)
    with pytest.raises(ParameterError, match="seed_genes of shape"):
        GeneticAlgorithm().initial_population(21, seed_genes=np.zeros(20, dtype=int))


def test_state_survives_json():
    fitness, _ = hamming_problem(12)
    ga = run_serial(new_ga(21, seed=3, selection="roulette"), fitness, 7)
    state = json.loads(json.dumps(ga.state(), allow_nan=False))
    twin = GeneticAlgorithm.from_state(state)
    assert twin.state() == ga.state()
    run_serial(ga, fitness, 5)
    run_serial(twin, fitness, 5)
    assert twin.state() == ga.state()


# --------------------------------------------------------------------------- checkpoints
def test_resume_from_checkpoint_is_bit_for_bit(tmp_path):
    fitness, _ = hamming_problem(12)
    reference = run_serial(new_ga(21, seed=8), fitness, 10)

    path = tmp_path / "ga.json"
    ga = new_ga(21, seed=8)

    def save_at_5(ga, entry):
        if entry["generation"] == 4:  # five generations done
            ck.save_checkpoint(path, ga, "cfg-1", {"stage": "30x30"})
            return True
        return None

    run_serial(ga, fitness, 10, callback=save_at_5)
    assert ga.generation == 5
    del ga
    state = ck.load_checkpoint(path, "cfg-1")
    assert state["generation"] == 5 and state["extra"] == {"stage": "30x30"}
    resumed = GeneticAlgorithm.from_state(state["ga"])
    run_serial(resumed, fitness, 5)
    assert resumed.state() == reference.state()
    assert resumed.history == reference.history
    assert [p.name for p in tmp_path.iterdir()] == ["ga.json"]  # no temporary files left


def test_refuses_corrupted_and_foreign_checkpoints(tmp_path):
    fitness, _ = hamming_problem(10)
    ga = run_serial(new_ga(15, seed=0), fitness, 3)
    path = ck.save_checkpoint(tmp_path / "ga.json", ga, "key-A", {})
    text = path.read_text()

    with pytest.raises(ck.CheckpointError, match=r"was written for a different configuration "
                       r"\(key 'key-A'.*refusing to resume; use a new output folder"):
        ck.load_checkpoint(path, "key-B")

    bad = tmp_path / "truncated.json"
    bad.write_text(text[: len(text) // 2])
    with pytest.raises(ck.CheckpointError, match=r"checkpoint .*truncated.json is corrupted"):
        ck.load_checkpoint(bad, "key-A")
    bad.write_bytes(b"\x00\xff garbage")
    with pytest.raises(ck.CheckpointError, match=r"is corrupted: not valid JSON"):
        ck.load_checkpoint(bad, "key-A")
    # still valid JSON, but a number changed: caught by the checksum
    doc = json.loads(text)
    doc["content"]["ga"]["generation"] += 1
    bad.write_text(json.dumps(doc))
    with pytest.raises(ck.CheckpointError, match=r"is corrupted: .*checksum"):
        ck.load_checkpoint(bad, "key-A")
    assert issubclass(ck.CheckpointError, ValueError)

    # a failed save (extra not serializable) leaves the previous checkpoint intact
    with pytest.raises(TypeError):
        ck.save_checkpoint(path, ga, "key-A", {"x": object()})
    assert path.read_text() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ga.json", "truncated.json"]


CHILD = r"""
import sys, time
import numpy as np
from pncdolfinx.geometry import design as dz
from pncdolfinx.optimize import checkpoint as ck
from pncdolfinx.optimize.ga import GAOptions, GeneticAlgorithm

folder, N, G = sys.argv[1], 12, int(sys.argv[2])
target = dz.decode(np.random.default_rng(123).integers(0, 2, dz.gene_count(N)), N)
log = ck.EvaluationLog(folder + "/evals.jsonl")
ga = GeneticAlgorithm(GAOptions(seed=11, population=16))
ga.initial_population(dz.gene_count(N))
while ga.generation < G:
    f = []
    for g in ga.ask():
        time.sleep(0.002)  # a slow solver
        f.append(float((dz.decode(g, N) != target).sum()))
        log.append(ck.design_key(g), f[-1], {"rank": 0})
    ga.tell(f)
    ck.save_checkpoint(folder + "/ga.json", ga, "cfg", {"G": G})
print("finished")
"""


def test_resume_after_sigkill(tmp_path):
    G = 60
    fitness, _ = hamming_problem(12)
    reference = GeneticAlgorithm(GAOptions(seed=11, population=16))
    reference.initial_population(dz.gene_count(12))
    run_serial(reference, fitness, G)

    env = dict(os.environ, PYTHONPATH=str(ROOT))
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(tmp_path), str(G)], env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    path = tmp_path / "ga.json"
    deadline = time.monotonic() + 30
    try:
        while time.monotonic() < deadline and child.poll() is None:
            if path.exists():
                st = ck.load_checkpoint(path, "cfg")
                logged = (tmp_path / "evals.jsonl").read_text().count("\n")
                # past generation 5, with evaluations of the next generation in flight
                if st["generation"] >= 5 and logged > st["ga"]["n_evaluations"]:
                    break
            time.sleep(0.005)
        child.send_signal(signal.SIGKILL)
    finally:
        child.wait(timeout=10)
    assert child.returncode == -signal.SIGKILL, child.stderr.read().decode()[-2000:]

    state = ck.load_checkpoint(path, "cfg")
    assert 5 <= state["generation"] < G  # killed mid-run
    cache = ck.EvaluationLog(tmp_path / "evals.jsonl").load()
    assert len(cache) > 0
    assert all(rec["diagnostics"] == {"rank": 0} for rec in cache.values())

    # resume, reusing the logged evaluations as a cache
    ga = GeneticAlgorithm.from_state(state["ga"])
    hits = 0

    def evaluate(genes):
        nonlocal hits
        out = []
        for g in genes:
            rec = cache.get(ck.design_key(g))
            hits += rec is not None
            out.append(rec["fitness"] if rec else fitness(g))
        return out

    while ga.generation < G:
        ga.step(evaluate)
    assert hits > 0  # the evaluations in the log past the checkpoint were reused
    assert ga.state() == reference.state()
    assert np.array_equal(ga.best()[0], reference.best()[0])


def test_evaluation_log_tolerates_truncated_tail(tmp_path):
    path = tmp_path / "evals.jsonl"
    log = ck.EvaluationLog(path)
    genes = [np.array([0, 1, 1]), np.array([1, 1, 1])]
    log.append(ck.design_key(genes[0]), 3.5, {"Q": 120.0})
    log.append(ck.design_key(genes[1]), float("inf"), None)
    with open(path, "a") as fh:
        fh.write('{"key": "g3:20", "fitn')  # killed mid-write
    cache = log.load()  # the file as the killed process left it
    assert cache == {
        ck.design_key(genes[0]): {"fitness": 3.5, "diagnostics": {"Q": 120.0}},
        ck.design_key(genes[1]): {"fitness": float("inf"), "diagnostics": None},
    }
    # reopening cuts the partial line, so the next append starts on a fresh line
    log2 = ck.EvaluationLog(path)
    log2.append("g3:20", 1.0)
    assert log2.load()["g3:20"]["fitness"] == 1.0 and len(log2) == 3
    # damage in the middle is not a truncation: the line is left out and reported
    lines = path.read_text().splitlines()
    path.write_text("\n".join([lines[0], "{broken", *lines[1:]]) + "\n")
    damaged = ck.EvaluationLog(path)
    assert damaged.load() == log2.load() and damaged.damaged == [2]
    # a flipped digit keeps the line valid JSON: its checksum catches it
    path.write_text(path.read_text().replace('"fitness": 3.5', '"fitness": 3.6'))
    flipped = ck.EvaluationLog(path)
    cache = flipped.load()
    assert ck.design_key(genes[0]) not in cache and flipped.damaged == [1, 2]  # and {broken
    assert cache["g3:20"]["fitness"] == 1.0


def test_design_key():
    d = dz.decode(np.array([1, 0, 1, 1, 0, 0]), 6)
    assert ck.design_key(d) == ck.design_key(d.copy())
    assert ck.design_key(d).startswith("d6x6:")
    assert ck.design_key(np.array([1, 0, 1])) != ck.design_key(np.array([1, 0, 1, 0]))
    assert ck.design_key(np.array([1, 0, 1])) != ck.design_key(np.array([1, 0, 0]))
