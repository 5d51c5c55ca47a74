"""Binary genetic algorithm over gene vectors, in ask/tell form.

The GA minimizes a fitness (the paper's E(W)) over binary gene vectors (the 1/8 triangle
of a square-symmetric pixel design, :mod:`pncdolfinx.geometry.design`). One generation is::

    genes = ga.ask()                 # the individuals that still need a fitness
    ga.tell(fitnesses, feasible)     # record them, log the generation, breed the next one

Breeding (inside :meth:`GeneticAlgorithm.tell`):

* elitism: the ``elitism`` best individuals are copied unchanged, with their fitness, so
  they are not re-evaluated and the best fitness never increases;
* selection (fitness-based, minimization): tournaments of ``tournament_size`` contestants
  drawn with replacement (lowest fitness wins, ties to the first drawn), or roulette with
  weights ``f_max - f + (f_max - f_min)/P`` (failed evaluations weight 0);
* crossover with probability ``crossover`` on each pair of parents: ``"two_point"``
  (default; swaps one contiguous run of the row-major gene vector, i.e. a band of rows of
  the 1/8 triangle, keeping neighbouring pixels together), ``"one_point"`` or ``"uniform"``;
* mutation: independent bit flips at a per-child rate;
* novelty (``unique``, default on): a child whose design was already seen (evaluated in an
  earlier generation, an elite, or an earlier child of this generation) gets one more random
  bit flip, repeatedly, until it is new (at most ``4 * n_genes`` extra flips). Without it
  a converged population breeds mostly copies of known designs: in a 300-generation run
  of the paper's SH problem only 666 of 5701 requested evaluations were new designs and
  the search stalled. "Same design" is decided by the ``key`` function given to the GA
  (e.g. the filtered pixel design, so gene vectors that filter to the same cavity count as
  one); the default key is the gene vector itself.

Adaptive mutation (Srinivas and Patnaik 1994, written for minimization). With f_min and
f_avg the best and mean fitness of the evaluated generation and f' the fitness of the better
parent of a child, the child's bit-flip rate is::

    p_m = P_m * (floor + (1 - floor) * (f' - f_min) / (f_avg - f_min))   if f' < f_avg
    p_m = P_m                                                            otherwise

so children of the best parents mutate at ``floor * P_m`` (the floor, default 0.25, keeps
the best from freezing, which the original rule allows), average and worse ones at the full
rate, and a collapsed population (f_avg = f_min) at the full rate. ``adaptive=False`` uses
P_m for every child.

Failed evaluations are reported as NaN (or inf) and rank last. Constraints enter through
the fitness (add a penalty, :func:`pncdolfinx.optimize.filters.feasibility_penalty`); the
optional ``feasible`` flags are only recorded (``feasible_fraction`` in the history).

Determinism. All randomness comes from one ``numpy.random.Generator(PCG64(seed))`` owned by
the GA, drawn in a fixed order in :meth:`~GeneticAlgorithm.initial_population` and
:meth:`~GeneticAlgorithm.tell`, never during evaluation. The designs therefore do not depend
on the number of MPI ranks or on the order in which evaluations finish, as long as the
fitnesses are passed to ``tell`` in the order of ``ask``. :meth:`~GeneticAlgorithm.state`
(JSON-ready, includes the bit-generator state) and :meth:`~GeneticAlgorithm.from_state`
resume a run bit for bit.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from pncdolfinx.geometry import design as _design
from pncdolfinx.params import ParameterError

__all__ = [
    "STATE_FORMAT",
    "GAOptions",
    "GeneticAlgorithm",
    "genes_from_string",
    "genes_to_string",
    "refine_genes",
    "run_serial",
]

#: Format tag of :meth:`GeneticAlgorithm.state`.
STATE_FORMAT = "pncdolfinx.ga/1"

_SELECTIONS = ("tournament", "roulette")
_CROSSOVERS = ("two_point", "one_point", "uniform")


def _check(name: str, value, ok: bool, allowed: str) -> None:
    if not ok:
        raise ParameterError(f"GAOptions.{name} = {value!r} is invalid: {allowed}")


def _is_int(x) -> bool:
    return isinstance(x, int | np.integer) and not isinstance(x, bool)


def _is_prob(x) -> bool:
    return (
        isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
        and 0.0 <= x <= 1.0
    )


@dataclass(frozen=True)
class GAOptions:
    """Settings of the genetic algorithm (defaults: the paper's).

    Args:
        population: individuals per generation N_p (>= 2).
        crossover: crossover probability P_c per pair of parents, in [0, 1].
        mutation: bit-flip probability P_m per gene, in [0, 1].
        adaptive: Srinivas-Patnaik adaptive mutation (module docstring) instead of P_m.
        mutation_floor: in the adaptive rule, the rate of the best parents' children as a
            fraction of P_m, in [0, 1].
        elitism: best individuals copied unchanged to the next generation, 0 <= elitism <
            population.
        selection: ``"tournament"`` or ``"roulette"`` (both fitness-based, minimization).
        tournament_size: contestants per tournament, 1 <= size <= population.
        crossover_kind: ``"two_point"``, ``"one_point"`` or ``"uniform"``.
        unique: mutate children further until their design is new (module docstring).
        generations: generation budget of a run (>= 0; used by the drivers).
        seed: seed of the PCG64 generator (integer >= 0).
    """

    population: int = 20
    crossover: float = 0.9
    mutation: float = 0.02
    adaptive: bool = True
    mutation_floor: float = 0.25
    elitism: int = 1
    selection: str = "tournament"
    tournament_size: int = 2
    crossover_kind: str = "two_point"
    unique: bool = True
    generations: int = 1000
    seed: int = 0

    def __post_init__(self):
        _check("population", self.population, _is_int(self.population) and self.population >= 2,
               "must be an integer >= 2")
        _check("crossover", self.crossover, _is_prob(self.crossover),
               "must be a probability in [0, 1]")
        _check("mutation", self.mutation, _is_prob(self.mutation),
               "must be a probability in [0, 1]")
        _check("adaptive", self.adaptive, isinstance(self.adaptive, bool),
               "must be True or False")
        _check("mutation_floor", self.mutation_floor, _is_prob(self.mutation_floor),
               "must be a fraction of the mutation rate in [0, 1]")
        _check("elitism", self.elitism,
               _is_int(self.elitism) and 0 <= self.elitism < _int_or(self.population),
               f"must be an integer with 0 <= elitism < population = {self.population!r}")
        _check("selection", self.selection, self.selection in _SELECTIONS,
               f"must be one of {', '.join(map(repr, _SELECTIONS))}")
        _check("tournament_size", self.tournament_size,
               _is_int(self.tournament_size)
               and 1 <= self.tournament_size <= _int_or(self.population),
               f"must be an integer with 1 <= tournament_size <= population = "
               f"{self.population!r}")
        _check("crossover_kind", self.crossover_kind, self.crossover_kind in _CROSSOVERS,
               f"must be one of {', '.join(map(repr, _CROSSOVERS))}")
        _check("unique", self.unique, isinstance(self.unique, bool), "must be True or False")
        _check("generations", self.generations,
               _is_int(self.generations) and self.generations >= 0, "must be an integer >= 0")
        _check("seed", self.seed, _is_int(self.seed) and self.seed >= 0,
               "must be an integer >= 0")


def _int_or(x, default: int = 0) -> int:
    return int(x) if _is_int(x) else default


# --------------------------------------------------------------------------- helpers
def genes_to_string(genes) -> str:
    """Gene vector as a string of '0' and '1' (compact, JSON-friendly)."""
    return "".join("1" if g else "0" for g in np.asarray(genes).ravel())


def genes_from_string(text: str) -> np.ndarray:
    """Inverse of :func:`genes_to_string`: an int8 gene vector."""
    if not isinstance(text, str) or set(text) - {"0", "1"}:
        raise ValueError(f"a gene string holds only '0' and '1', got {str(text)[:40]!r}")
    return np.frombuffer(text.encode("ascii"), dtype=np.uint8).astype(np.int8) - ord("0")


def _float_to_json(x: float):
    """NaN -> None, +-inf -> "inf"/"-inf", finite -> float (exact through JSON)."""
    x = float(x)
    if math.isnan(x):
        return None
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return x


def _float_from_json(x) -> float:
    if x is None:
        return math.nan
    if isinstance(x, str):
        if x not in ("inf", "-inf"):
            raise ValueError(f"bad float {x!r}")
        return float(x)
    return float(x)


def _digest(key) -> str:
    """Short stable digest of a design key (the GA remembers digests, not whole keys)."""
    return hashlib.blake2b(str(key).encode(), digest_size=8).hexdigest()


def refine_genes(genes, N: int) -> np.ndarray:
    """Genes of the 2N x 2N design obtained by refining the N x N design of ``genes``.

    The paper's two-step optimization: the best 30 x 30 design, each pixel split into
    2 x 2, seeds the 60 x 60 run (decode, :func:`~pncdolfinx.geometry.design.refine`,
    encode).
    """
    return _design.encode(_design.refine(_design.decode(genes, N), 2))


# --------------------------------------------------------------------------- the GA
class GeneticAlgorithm:
    """Ask/tell binary GA (module docstring for the operators and the determinism rules).

    Args:
        options: the :class:`GAOptions`.
        key: ``key(genes)`` -> str identifying the design of a gene vector, for the novelty
            rule (default: the gene string). It must be deterministic; it is not stored in
            :meth:`state`, so pass the same function to :meth:`from_state`.

    Attributes:
        options: the :class:`GAOptions`.
        generation: index of the current generation (0 = initial population).
        population: P x n_genes int8 array of the current generation.
        fitness: length-P float array, NaN where not yet evaluated.
        feasible: length-P object array of True/False/None (None = not reported).
        history: one dict per completed generation: ``generation``, ``best`` (best fitness
            so far), ``population_best``, ``mean`` (over finite fitnesses),
            ``feasible_fraction`` (of the individuals with a reported flag),
            ``n_evaluations`` (cumulative), ``best_genes`` (string of '0'/'1'); non-finite
            values are stored as None.
        n_evaluations: fitness evaluations requested so far (elites are not re-evaluated).
        rng: the ``numpy.random.Generator`` (PCG64).
    """

    def __init__(self, options: GAOptions | None = None,
                 key: Callable[[np.ndarray], str] | None = None):
        self.options = options if options is not None else GAOptions()
        if not isinstance(self.options, GAOptions):
            raise TypeError("options must be a GAOptions")
        self.key = key if key is not None else genes_to_string
        self._seen: set[str] = set()  # digests of the designs put into a population
        self.rng = np.random.Generator(np.random.PCG64(self.options.seed))
        self.generation = 0
        self.n_genes = 0
        self.population = np.zeros((0, 0), dtype=np.int8)
        self.fitness = np.zeros(0)
        self.feasible = np.zeros(0, dtype=object)
        self.history: list[dict[str, Any]] = []
        self.n_evaluations = 0
        self._best_genes: np.ndarray | None = None
        self._best_fitness = math.inf

    # ------------------------------------------------------------------ set-up
    def initial_population(self, n_genes: int, seed_genes=None) -> np.ndarray:
        """Create generation 0: the seed individuals first, the rest uniformly random.

        Args:
            n_genes: length of a gene vector (>= 1), e.g. ``design.gene_count(N)``.
            seed_genes: optional gene vector or k x n_genes array (k <= population) of
                individuals to include unchanged, e.g. :func:`refine_genes` of the best
                30 x 30 design for the 60 x 60 run.

        Returns:
            The population (also stored in :attr:`population`).
        """
        if self.population.size:
            raise RuntimeError("the population is already initialised")
        if not _is_int(n_genes) or n_genes < 1:
            raise ParameterError(f"n_genes = {n_genes!r} is invalid: must be an integer >= 1")
        P = self.options.population
        pop = self.rng.integers(0, 2, size=(P, n_genes), dtype=np.int8)
        if seed_genes is not None:
            seeds = np.atleast_2d(np.asarray(seed_genes))
            if seeds.ndim != 2 or seeds.shape[1] != n_genes or seeds.shape[0] > P:
                raise ParameterError(
                    f"seed_genes of shape {np.shape(seed_genes)} is invalid: must be a vector "
                    f"of {n_genes} genes or a k x {n_genes} array with k <= population = {P}"
                )
            if not np.isin(seeds, (0, 1)).all():
                raise ParameterError("seed_genes is invalid: genes must be 0 or 1")
            pop[: seeds.shape[0]] = seeds
        self.n_genes = int(n_genes)
        self.population = pop
        if self.options.unique:  # the seen set is kept only for the novelty rule
            n_seeds = 0 if seed_genes is None else seeds.shape[0]
            self._seen.update(_digest(self.key(g)) for g in pop[:n_seeds])
            self._make_new(pop[n_seeds:])  # random individuals: distinct designs
        self.fitness = np.full(P, np.nan)
        self.feasible = np.full(P, None, dtype=object)
        return pop.copy()

    # ------------------------------------------------------------------ ask / tell
    def pending(self) -> np.ndarray:
        """Indices (into :attr:`population`) of the individuals awaiting a fitness."""
        return np.flatnonzero(np.isnan(self.fitness))

    def ask(self) -> list[np.ndarray]:
        """Gene vectors (copies) to evaluate, in population order.

        After a :meth:`tell` these are the new children; the elites keep their fitness.
        """
        if not self.population.size:
            raise RuntimeError("call initial_population() before ask()")
        return [self.population[i].copy() for i in self.pending()]

    def tell(self, fitnesses: Sequence[float], feasible: Sequence[bool] | None = None) -> dict:
        """Record the fitnesses of the last :meth:`ask`, log the generation and breed.

        Args:
            fitnesses: one value per asked individual, same order; NaN/inf = failed.
            feasible: optional flags of the same length (recorded, not used for ranking).

        Returns:
            The history entry of the completed generation.
        """
        idx = self.pending()
        f = np.asarray(fitnesses, dtype=float).ravel()
        if f.shape != idx.shape:
            raise ValueError(f"tell() expects {idx.size} fitness values (one per asked "
                             f"individual), got {f.size}")
        if feasible is not None:
            feas = list(feasible)
            if len(feas) != idx.size:
                raise ValueError(f"tell() expects {idx.size} feasibility flags, got {len(feas)}")
            for i, v in zip(idx, feas, strict=True):
                self.feasible[i] = bool(v)
        # a failed evaluation ranks last; store it as +inf so it is not asked again
        self.fitness[idx] = np.where(np.isnan(f), np.inf, f)
        self.n_evaluations += int(idx.size)
        entry = self._record()
        self._breed()
        self.generation += 1
        return entry

    def step(self, evaluate_many: Callable) -> dict:
        """Run one generation and return its history entry.

        Args:
            evaluate_many: ``evaluate_many(list_of_genes)`` returns the fitnesses in the
                same order, or a pair ``(fitnesses, feasible)``.
        """
        out = evaluate_many(self.ask())
        if isinstance(out, tuple) and len(out) == 2:
            return self.tell(out[0], out[1])
        return self.tell(out)

    def best(self) -> tuple[np.ndarray, float]:
        """Best gene vector evaluated so far and its fitness (``inf`` before any)."""
        if self._best_genes is None:
            raise RuntimeError("no individual has been evaluated yet")
        return self._best_genes.copy(), self._best_fitness

    # ------------------------------------------------------------------ internals
    def _record(self) -> dict:
        f = self.fitness
        i_best = int(np.argmin(f))  # first minimum: deterministic tie-break
        if f[i_best] < self._best_fitness or self._best_genes is None:
            self._best_fitness = float(f[i_best])
            self._best_genes = self.population[i_best].copy()
        finite = f[np.isfinite(f)]
        flags = [v for v in self.feasible if v is not None]
        entry = {
            "generation": int(self.generation),
            "best": self._best_fitness if math.isfinite(self._best_fitness) else None,
            "population_best": float(finite.min()) if finite.size else None,
            "mean": float(finite.mean()) if finite.size else None,
            "feasible_fraction": (sum(flags) / len(flags)) if flags else None,
            "n_evaluations": int(self.n_evaluations),
            "best_genes": genes_to_string(self._best_genes),
        }
        self.history.append(entry)
        return entry

    def _select(self, f: np.ndarray, n: int) -> np.ndarray:
        P = f.size
        if self.options.selection == "tournament":
            k = self.options.tournament_size
            contestants = self.rng.integers(0, P, size=(n, k))
            # lowest fitness wins (inf = failed loses); ties go to the first contestant drawn
            order = np.argmin(f[contestants], axis=1)
            return contestants[np.arange(n), order]
        finite = np.isfinite(f)
        if not finite.any():
            w = np.ones(P)
        else:
            fmax, fmin = f[finite].max(), f[finite].min()
            w = np.where(finite, fmax - np.where(finite, f, fmax) + (fmax - fmin) / P, 0.0)
            if fmax == fmin:
                w = finite.astype(float)
        return self.rng.choice(P, size=n, p=w / w.sum())

    def _rates(self, f_parent: np.ndarray, f: np.ndarray) -> np.ndarray:
        o = self.options
        if not o.adaptive:
            return np.full(f_parent.shape, o.mutation)
        finite = f[np.isfinite(f)]
        if finite.size == 0:
            return np.full(f_parent.shape, o.mutation)
        fmin, favg = finite.min(), finite.mean()
        rates = np.full(f_parent.shape, o.mutation)
        if favg > fmin:
            good = np.isfinite(f_parent) & (f_parent < favg)
            ratio = (f_parent[good] - fmin) / (favg - fmin)
            rates[good] = o.mutation * (o.mutation_floor + (1.0 - o.mutation_floor) * ratio)
        return rates

    def _breed(self) -> None:
        o, P, n = self.options, self.options.population, self.n_genes
        f = self.fitness
        order = np.argsort(f, kind="stable")
        elites = order[: o.elitism]
        n_children = P - o.elitism
        n_pairs = (n_children + 1) // 2
        parents = self._select(f, 2 * n_pairs).reshape(n_pairs, 2)
        a = self.population[parents[:, 0]].copy()
        b = self.population[parents[:, 1]].copy()
        do_cross = self.rng.random(n_pairs) < o.crossover
        if n >= 2 and do_cross.any():
            if o.crossover_kind == "uniform":
                swap = self.rng.random((n_pairs, n)) < 0.5
            else:
                cuts = self.rng.integers(1, n, size=(n_pairs, 2))
                if o.crossover_kind == "one_point":
                    lo, hi = cuts[:, 0], np.full(n_pairs, n)
                else:
                    lo, hi = cuts.min(axis=1), cuts.max(axis=1)
                    hi = np.where(lo == hi, n, hi)  # equal cuts: swap the tail
                pos = np.arange(n)
                swap = (pos >= lo[:, None]) & (pos < hi[:, None])
            swap &= do_cross[:, None]
            a_new = np.where(swap, b, a)
            b = np.where(swap, a, b)
            a = a_new
        children = np.empty((2 * n_pairs, n), dtype=np.int8)
        children[0::2], children[1::2] = a, b
        f_parent = np.minimum(f[parents[:, 0]], f[parents[:, 1]]).repeat(2)
        rates = self._rates(f_parent, f)
        flips = self.rng.random((2 * n_pairs, n)) < rates[:, None]
        children = (children ^ flips).astype(np.int8)[:n_children]
        if o.unique:
            self._make_new(children)

        new_pop = np.empty((P, n), dtype=np.int8)
        new_fit = np.full(P, np.nan)
        new_feas = np.full(P, None, dtype=object)
        new_pop[: o.elitism] = self.population[elites]
        new_fit[: o.elitism] = f[elites]
        new_feas[: o.elitism] = self.feasible[elites]
        new_pop[o.elitism:] = children
        self.population, self.fitness, self.feasible = new_pop, new_fit, new_feas

    def _make_new(self, children: np.ndarray) -> None:
        """Flip one more random bit of a child, repeatedly, until its design is unseen."""
        n = self.n_genes
        for child in children:
            d = _digest(self.key(child))
            for _ in range(4 * n):
                if d not in self._seen:
                    break
                j = int(self.rng.integers(0, n))
                child[j] ^= 1
                d = _digest(self.key(child))
            self._seen.add(d)

    # ------------------------------------------------------------------ state
    def state(self) -> dict[str, Any]:
        """Everything needed to resume bit for bit, as JSON-ready Python objects."""
        return {
            "format": STATE_FORMAT,
            "options": asdict(self.options),
            "generation": int(self.generation),
            "n_genes": int(self.n_genes),
            "population": self.population.astype(int).tolist(),
            "fitness": [_float_to_json(x) for x in self.fitness],
            "feasible": [None if v is None else bool(v) for v in self.feasible],
            "history": [dict(h) for h in self.history],
            "n_evaluations": int(self.n_evaluations),
            "best_genes": None if self._best_genes is None else genes_to_string(self._best_genes),
            "best_fitness": _float_to_json(self._best_fitness),
            "rng_state": self.rng.bit_generator.state,
            "seen": sorted(self._seen),
        }

    @classmethod
    def from_state(cls, state: dict[str, Any],
                   key: Callable[[np.ndarray], str] | None = None) -> GeneticAlgorithm:
        """Rebuild a GA from :meth:`state` (e.g. after a JSON round trip).

        ``key`` is the design key of the original run (see the class).

        Raises:
            ValueError: when the state is malformed (wrong format, shapes or values).
        """
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            got = state.get("format") if isinstance(state, dict) else type(state).__name__
            raise ValueError(f"not a GA state of format {STATE_FORMAT!r} (got {got!r})")
        try:
            known = {fl.name for fl in fields(GAOptions)}
            opts = GAOptions(**{k: v for k, v in state["options"].items() if k in known})
            ga = cls(opts, key=key)
            ga.generation = int(state["generation"])
            ga.n_genes = int(state["n_genes"])
            P = opts.population
            pop = np.asarray(state["population"], dtype=np.int8)
            if pop.size == 0:
                pop = np.zeros((0, 0), dtype=np.int8)
            elif pop.shape != (P, ga.n_genes) or not np.isin(pop, (0, 1)).all():
                raise ValueError(f"population of shape {pop.shape}, expected {(P, ga.n_genes)}")
            fit = np.array([_float_from_json(x) for x in state["fitness"]], dtype=float)
            feas = np.empty(len(state["feasible"]), dtype=object)
            feas[:] = [None if v is None else bool(v) for v in state["feasible"]]
            if pop.size and (fit.shape != (P,) or feas.shape != (P,)):
                raise ValueError("fitness/feasible lengths do not match the population")
            ga.population, ga.fitness, ga.feasible = pop, fit, feas
            ga.history = [dict(h) for h in state["history"]]
            ga.n_evaluations = int(state["n_evaluations"])
            bg = state["best_genes"]
            ga._best_genes = None if bg is None else genes_from_string(bg)
            ga._best_fitness = _float_from_json(state["best_fitness"])
            ga.rng.bit_generator.state = state["rng_state"]
            ga._seen = set(state.get("seen", ()))
        except (KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"malformed GA state: {exc!r}") from exc
        return ga


def run_serial(
    ga: GeneticAlgorithm,
    fitness_fn: Callable[[np.ndarray], float],
    generations: int,
    callback: Callable[[GeneticAlgorithm, dict], Any] | None = None,
) -> GeneticAlgorithm:
    """Run ``generations`` more generations in this process (tests, small problems).

    Args:
        ga: an initialised GA (:meth:`GeneticAlgorithm.initial_population` called).
        fitness_fn: gene vector -> fitness (lower is better).
        generations: number of ask/tell cycles to run.
        callback: called as ``callback(ga, entry)`` after each generation; returning True
            stops the run early.

    Returns:
        The same GA.
    """
    for _ in range(int(generations)):
        entry = ga.step(lambda genes: [float(fitness_fn(g)) for g in genes])
        if callback is not None and callback(ga, entry) is True:
            break
    return ga
