"""The polish of a binary design by exact orbit flips (optimize/polish.py)."""

import itertools
from types import SimpleNamespace

import numpy as np
import pytest
from mpi4py import MPI

from pncdolfinx.geometry.design import decode, encode, gene_count, is_square_symmetric
from pncdolfinx.optimize.evaluate import Evaluator
from pncdolfinx.optimize.polish import gene_neighbours, interface_genes, moves, polish


class StandIn:
    """A cheap evaluator: the GA's filter and width check, a fitness known in closed form.

    The fitness at level q is the distance of the solid fraction from a level-dependent
    target (the real level's target 0.55), so the best design of each level is known.
    """

    prepare = Evaluator.prepare

    def __init__(self, q):
        self.e_star, self.q, self.cache, self.solves = 1 / 30, q, {}, 0
        self.target = {None: 0.55, 1e3: 0.6}[q]

    def evaluate(self, design):
        filtered, key, violation = self.prepare(design)
        assert violation == 0
        if key not in self.cache:
            self.solves += 1
            self.cache[key] = SimpleNamespace(fitness=abs(filtered.mean() - self.target) + 1e-3)
        return self.cache[key]


def start_design(N=12):
    d = np.ones((N, N), dtype=np.int8)
    d[3:-3, 3:-3] = 0  # a square void in the middle
    return d


def test_gene_neighbours_are_symmetric_and_adjacent():
    nbrs = gene_neighbours(12)
    for g, hs in enumerate(nbrs):
        for h in hs:
            assert g in nbrs[h]
            one = np.zeros(gene_count(12), dtype=np.int8)
            one[[g, h]] = 1
            d = decode(one, 12)
            # some pixel of g's orbit touches a pixel of h's orbit
            og = decode(np.eye(gene_count(12), dtype=np.int8)[g], 12)
            oh = d - og
            near = np.zeros_like(og, dtype=bool)
            near[1:] |= oh[:-1] == 1
            near[:-1] |= oh[1:] == 1
            near[:, 1:] |= oh[:, :-1] == 1
            near[:, :-1] |= oh[:, 1:] == 1
            assert (near & (og == 1)).any()


def test_interface_genes_and_moves_are_feasible_flips_of_the_boundary():
    d = start_design()
    edge = interface_genes(d)
    assert 0 < len(edge) < gene_count(12)
    for g in range(gene_count(12)):
        orbit = np.zeros(gene_count(12), dtype=np.int8)
        orbit[g] = 1
        # an interface gene has a pixel with a 4-neighbour of the other state
        touches = any(d[i, j] != d[i + di, j + dj]
                      for i, j in np.argwhere(decode(orbit, 12))
                      for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
                      if 0 <= i + di < 12 and 0 <= j + dj < 12)
        assert touches == (g in edge)
    ev = StandIn(None)
    ms = moves(d, ev.prepare)
    assert ms and len({k for _, _, k in ms}) == len(ms)
    nbrs = gene_neighbours(12)
    assert any(len(f) == 2 for f, _, _ in ms)
    assert any(len(f) > 2 for f, _, _ in ms)  # 2 x 2 squares
    for flip, filtered, _ in ms:
        genes = encode(d)
        assert len({genes[g] for g in flip}) == 1  # genes of one state
        one = np.zeros(gene_count(12), dtype=np.int8)
        one[list(flip)] = 1
        win = np.lib.stride_tricks.sliding_window_view(decode(one, 12), (2, 2))
        at_interface = flip[0] in edge and (len(flip) == 1 or flip[1] in nbrs[flip[0]])
        assert at_interface or (win.sum(axis=(2, 3)) == 4).any()  # or a 2 x 2 square
        assert ev.prepare(filtered)[2] == 0 and is_square_symmetric(filtered)


def test_polish_descends_to_a_local_minimum_and_resumes_exactly(tmp_path):
    made = []

    def make(q):
        made.append(q)
        return StandIn(q)

    d0 = start_design()
    full = polish(d0, make, [1e3], rounds=50, comm=MPI.COMM_SELF, path=tmp_path / "a.npz")
    assert made == [1e3, None]
    J0 = StandIn(None).evaluate(d0).fitness
    assert full["J"] < J0
    assert full["J"] == pytest.approx(StandIn(None).evaluate(full["design"]).fitness, abs=0)
    real = [h for h in full["history"] if h["q_smooth"] is None]
    assert real and all(a["J"] > b["J"] for a, b in itertools.pairwise(real))
    # the result is a local minimum: no feasible flip on the interface lowers J
    ev = StandIn(None)
    assert all(ev.evaluate(m).fitness >= full["J"] for _, m, _ in moves(full["design"],
                                                                      ev.prepare))
    assert is_square_symmetric(full["design"])
    # stopped after 2 rounds, then resumed: the same result as the uninterrupted run
    part = polish(d0, make, [1e3], rounds=2, comm=MPI.COMM_SELF, path=tmp_path / "b.npz")
    assert len(part["history"]) == 2
    resumed = polish(d0, make, [1e3], rounds=50, comm=MPI.COMM_SELF, path=tmp_path / "b.npz",
                     resume=True)
    assert np.array_equal(resumed["design"], full["design"])
    assert resumed["J"] == full["J"]
    assert [h["genes"] for h in resumed["history"]] == [h["genes"] for h in full["history"]]


def test_a_damaged_polish_state_is_refused(tmp_path):
    from pncdolfinx.optimize.checkpoint import CheckpointError

    path = tmp_path / "p.npz"
    polish(start_design(), StandIn, [1e3], rounds=1, comm=MPI.COMM_SELF, path=path, key="k")
    with pytest.raises(CheckpointError, match="another configuration"):
        polish(start_design(), StandIn, [1e3], rounds=5, comm=MPI.COMM_SELF, path=path,
               key="other", resume=True)
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    path.write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match="corrupted|unreadable"):
        polish(start_design(), StandIn, [1e3], rounds=5, comm=MPI.COMM_SELF, path=path,
               key="k", resume=True)
