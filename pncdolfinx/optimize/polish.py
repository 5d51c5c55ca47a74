"""Discrete refinement of a binary design by exact flips of pixel orbits (``polish``).

Thresholding the density optimizer's design moves a resonance of Q ~ 1e4 by more than its
width: the grey pixels it leaves are few, but they sit where the mode is strong. The polish
starts from the binary design and searches the binary designs next to it, with the exact
pixel model:

- a move flips one gene (one orbit of the square's symmetry group: up to 8 pixels) that
  lies on the solid-void interface, or such a gene and a neighbour of the same state, or a
  2 x 2 square of one state anywhere (:func:`moves`); the flipped design is filtered and
  checked like a GA candidate, and infeasible or unchanged designs are skipped;
- every move of a round is scored, split over the MPI ranks, and the best one is taken if
  it lowers the objective (steepest descent); a round without improvement ends the level;
- the levels are the objective at the complex frequencies omega (1 - i / (2 Q_s)) of
  ``polish_q`` (a Lorentzian average that still sees a resonance a few widths away) and
  last the real frequency, whose value is the result.

The state is saved after every round (``polish.npz``, with a SHA-256 of its content), so
``--resume`` continues a polish where it stopped.
"""

from __future__ import annotations

import hashlib
import json
import time
import zipfile
from pathlib import Path

import numpy as np

from pncdolfinx.geometry.design import decode, encode, gene_count

__all__ = ["gene_map", "gene_neighbours", "interface_genes", "moves", "polish"]


def interface_genes(design: np.ndarray) -> np.ndarray:
    """Genes whose pixels touch (4-neighbourhood) a pixel of the other state."""
    d = np.asarray(design, dtype=np.int8)
    edge = np.zeros(d.shape, dtype=bool)
    edge[1:, :] |= d[1:, :] != d[:-1, :]
    edge[:-1, :] |= d[:-1, :] != d[1:, :]
    edge[:, 1:] |= d[:, 1:] != d[:, :-1]
    edge[:, :-1] |= d[:, :-1] != d[:, 1:]
    return np.flatnonzero(encode(edge.astype(np.int8)))


def gene_map(N: int) -> np.ndarray:
    """The gene of every pixel of the N x N design (the layout of ``decode``)."""
    m = N // 2
    genes = np.arange(gene_count(N))
    idx = np.zeros((m, m), dtype=np.int64)
    rows, cols = np.tril_indices(m)
    idx[rows, cols] = genes
    idx[cols, rows] = genes
    top = np.concatenate([idx, idx[:, ::-1]], axis=1)
    return np.concatenate([top, top[::-1, :]], axis=0)


def gene_neighbours(N: int) -> list[np.ndarray]:
    """The genes whose pixels are 4-neighbours of each gene's pixels (under the symmetry)."""
    full = gene_map(N)
    genes = np.arange(gene_count(N))
    pairs = set()
    for a, b in ((full[1:, :], full[:-1, :]), (full[:, 1:], full[:, :-1])):
        for g, h in zip(a.ravel().tolist(), b.ravel().tolist(), strict=True):
            if g != h:
                pairs.add((g, h))
                pairs.add((h, g))
    out = [[] for _ in genes]
    for g, h in sorted(pairs):
        out[g].append(h)
    return [np.array(o, dtype=np.int64) for o in out]


def moves(design: np.ndarray, prepare, *, block: int = 2) -> list[tuple[tuple, np.ndarray, str]]:
    """(genes, filtered design, key) of every feasible move of a design.

    The moves:

    - one interface gene flipped, or an interface gene and one of its neighbours of the
      same state (the interface moved by up to two pixels);
    - a ``block`` x ``block`` square of pixels of one state flipped, anywhere in the cell
      (with its symmetry images): a small hole in the solid or a small island in the
      void. Where the mode is weak such a move shifts the resonance by a small fraction of
      what a flip at the interface does, which is how a resonance of Q ~ 1e4 is tuned onto
      the target on a 60 x 60 grid.

    Args:
        design: a square-symmetric binary N x N design.
        prepare: the evaluator's ``prepare`` (filtered design, key, min-width violation).
        block: the side of the square moves in pixels (the minimum width; 0: none).
    """
    genes = encode(design)
    N = design.shape[0]
    nbrs = gene_neighbours(N)
    full = gene_map(N)
    flips = []
    for g in interface_genes(design).tolist():
        flips.append((g,))
        flips += [(g, h) for h in nbrs[g].tolist() if genes[h] == genes[g]]
    if block:
        m = N // 2  # block origins in one quadrant: the others are its images
        for i in range(m):
            for j in range(i, m):
                sq = design[i:i + block, j:j + block]
                if sq.shape == (block, block) and (sq == sq[0, 0]).all():
                    flips.append(tuple(sorted(set(full[i:i + block, j:j + block].ravel()
                                                  .tolist()))))
    _, own, _ = prepare(design)
    seen, done, out = {own}, set(), []
    for flip in flips:
        if flip in done:
            continue
        done.add(flip)
        flipped = genes.copy()
        flipped[list(flip)] ^= 1
        filtered, key, violation = prepare(decode(flipped, N))
        if violation or key in seen:
            continue
        seen.add(key)
        out.append((flip, filtered, key))
    return out


_SAVED = ("design", "level", "J", "history", "key", "solves")


def _save(path: Path, state: dict, key: str) -> None:
    from pncdolfinx.optimize.checkpoint import save_npz_checked

    save_npz_checked(path, dict(design=state["design"], level=state["level"], J=state["J"],
                                history=json.dumps(state["history"]), key=key,
                                solves=state["solves"]), _SAVED)


def _load(path: Path, key: str) -> dict:
    from pncdolfinx.optimize.checkpoint import CheckpointError, arrays_digest

    try:
        d = np.load(path)
        arrays = {k: d[k] for k in _SAVED}
        if str(d["sha256"]) != arrays_digest(arrays, _SAVED):
            raise CheckpointError(f"{path} is corrupted: its content does not match its "
                                  "SHA-256; delete it to polish again from the adjoint design")
    except CheckpointError:
        raise
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as e:
        raise CheckpointError(f"{path} is unreadable ({e}); delete it to polish again from "
                              "the adjoint design") from e
    if str(arrays["key"]) != key:
        raise CheckpointError(f"{path} belongs to another configuration")
    J = float(arrays["J"])
    return {"design": np.asarray(arrays["design"], dtype=np.int8),
            "level": int(arrays["level"]), "J": None if np.isnan(J) else J,
            "history": json.loads(str(arrays["history"])), "solves": int(arrays["solves"])}


def polish(design: np.ndarray, make_evaluator, levels: list, *, rounds: int, comm,
           path: Path, key: str = "", resume: bool = False, progress=None,
           iteration0: int = 0) -> dict:
    """Steepest descent over the moves of :func:`moves`, level by level (collective).

    Args:
        design: the binary, filtered, feasible starting design (N x N).
        make_evaluator: ``q -> evaluator`` (an :class:`~pncdolfinx.optimize.evaluate.Evaluator`
            at the complex frequency of Q_s = q, or at the real one for ``None``), called on
            every rank.
        levels: the Q_s values, in order; the real frequency is added last.
        rounds: the most rounds (accepted moves) in all levels together.
        comm: the ranks that share the moves of a round.
        path: the state file (``polish.npz``), written by rank 0.
        key: the run's configuration key (a resumed state of another key is refused).
        resume: continue from ``path`` if it exists.
        progress: ``callable(str)`` for progress lines (rank 0).
        iteration0: the number of iterations before the polish (for the history).

    Returns:
        ``{"design", "J" (real-frequency objective), "history", "solves"}``, on every rank.
    """
    from pncdolfinx.optimize.checkpoint import CheckpointError
    from pncdolfinx.parallel import idle_barrier

    say = progress or (lambda m: None)
    levels = [*levels, None]
    state, error = None, None
    if comm.rank == 0 and resume and path.exists():
        try:
            state = _load(path, key)
        except CheckpointError as e:
            error = e
    state, error = comm.bcast((state, error), root=0)  # every rank fails together
    if error is not None:
        raise error
    if state is None:
        state = {"design": np.asarray(design, dtype=np.int8), "level": 0, "J": None,
                 "history": [], "solves": 0}
    t0 = time.perf_counter()
    while state["level"] < len(levels) and len(state["history"]) < rounds:
        q = levels[state["level"]]
        # every rank builds its own (a cold cache entry is computed by each, written under
        # a name unique to the writer and renamed: a second writer only repeats the work)
        ev = make_evaluator(q)
        idle_barrier(comm)
        label = f"Q_s {q:g}" if q else "real W"
        if state["J"] is None:
            state["J"] = comm.bcast(ev.evaluate(state["design"]).fitness if comm.rank == 0
                                    else None, root=0)
            state["solves"] += 1
        while len(state["history"]) < rounds:
            cands = moves(state["design"], ev.prepare)
            # a design goes to the same rank in every round, whose evaluator cache knows it
            mine, solved = [], 0
            for i, (_, d, k) in enumerate(cands):
                if _owner(k, comm.size) == comm.rank:
                    solved += k not in ev.cache
                    mine.append((i, ev.evaluate(d).fitness))
            scores = np.full(len(cands), np.inf)
            for part in comm.allgather(mine):
                for i, f in part:
                    scores[i] = f
            state["solves"] += comm.allreduce(solved)
            best = int(np.argmin(scores)) if cands else -1
            # a strict decrease (the fitness of a raising filter, 1 - E/E_ref, can be < 0)
            if best < 0 or not scores[best] < state["J"] - 1e-9 * abs(state["J"]):
                break
            state["design"] = cands[best][1]
            state["J"] = float(scores[best])
            entry = {"iteration": iteration0 + len(state["history"]) + 1, "J": state["J"],
                     "q_smooth": q, "stage": "polish", "genes": list(cands[best][0]),
                     "moves": len(cands), "grayness": 0.0}
            if q is None:
                entry["J_binary"] = state["J"]
            state["history"].append(entry)
            if comm.rank == 0:
                _save(path, state, key)
                say(f"polish ({label}) round {len(state['history'])}: genes "
                    f"{list(cands[best][0])} flipped of {len(cands)} moves, "
                    f"J = {state['J']:.5g} "
                    f"({time.perf_counter() - t0:.0f} s)")
        else:
            break  # the round limit, inside this level: a resume continues it
        state["level"] += 1
        if state["level"] < len(levels):
            state["J"] = None  # re-scored at the next level's frequency
        if comm.rank == 0:
            _save(path, {**state, "J": np.nan if state["J"] is None else state["J"]}, key)
            say(f"polish: level {label} done after {len(state['history'])} rounds, "
                f"{state['solves']} solves")
        del ev
    if state["level"] < len(levels) and levels[state["level"]] is not None:
        # stopped by the round limit before the real level: score the design there
        J = make_evaluator(None).evaluate(state["design"]).fitness if comm.rank == 0 else None
        state = {**state, "J": comm.bcast(J, root=0), "solves": state["solves"] + 1}
    return state


def _owner(key: str, size: int) -> int:
    return int(hashlib.sha256(key.encode()).hexdigest()[:8], 16) % size
