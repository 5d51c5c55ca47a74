"""Adjoint-gradient density optimization of the design cell (``method = "adjoint"``).

Design variables x in [0, 1], one per pixel of the 1/8 triangle of the N x N cell (the
GA's symmetry), become pixel weights of the pixel evaluator's cavity in four steps:

1. symmetry: rho = P x on the N x N grid;
2. density filter: rho~ = F rho, a cone of radius ``filter_radius`` (tied to the minimum
   width e* = a/30), normalized per pixel;
3. Heaviside projection: rho^ = (tanh(b eta) + tanh(b (rho~ - eta))) /
   (tanh(b eta) + tanh(b (1 - eta))), with b raised in continuation;
4. material interpolation: stiffness w_K = e_K + (1 - e_K) rho^3 and mass
   w_M = e_M + (1 - e_M) rho^3, upsampled to the pixel grid.

Void is a weak ersatz material (e_K = 1e-3, e_M = 1e-7). Stiffness and mass follow the
same power law, so a grey pixel has the solid's wave speed (w_K / w_M >= 1 for every rho)
and the void's speed is sqrt(e_K / e_M) = 100 times the solid's: the first local mode of a
void region of the cell's size lies near W = 50, far above the band gap, so neither grey nor
void pixels carry spurious local modes in it (``tests/test_adjoint.py`` checks that a cell
at rho = 0 everywhere has the empty cell's spectrum).

The objective is the GA's fitness E(W)/E_ref (or 1 - E/E_ref for a raising filter). Near a
high-Q resonance it is a needle in the design space, so the early iterations evaluate it at
the complex frequency omega (1 - i / (2 Q_s)) (a Lorentzian average of width W/Q_s), with
Q_s raised in continuation and the real frequency last. The gradient comes from one adjoint
solve with the forward factorization: the bordered system A(w) is complex-symmetric, so
A^T lambda = X^T g is a second solve with the same factors, and

    dJ/dw_K[p] = c Im(lambda_p^T K_p u_p),   dJ/dw_M[p] = c Im(-omega^2 lambda_p^T M_p u_p).

MMA (nlopt's ``LD_MMA``) takes the steps. The run is checkpointed after every iteration
(``adjoint.npz``); ``--resume`` continues from the last iterate (MMA's moving asymptotes
restart, so a resumed run is not bit for bit the uninterrupted one). The final design is
the best of the binary designs seen in the real-frequency steps with beta >=
``binary_from``: the projected density thresholded at 1/2, filtered and checked like a GA
candidate, and scored by the same evaluator.
"""

from __future__ import annotations

import json
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from pncdolfinx.geometry.design import gene_count

__all__ = ["AdjointObjective", "DensityMap", "adjoint_schedule", "run_adjoint"]

E_K, E_M, POWER = 1e-3, 1e-7, 3.0


def _symmetry_matrix(N: int) -> sp.csr_matrix:
    """P: the 1/8-triangle variables onto the N x N grid (row-major, row 0 at the bottom)."""
    m = N // 2
    rows, cols = np.tril_indices(m)
    idx = np.full((m, m), -1)
    idx[rows, cols] = np.arange(len(rows))
    idx[cols, rows] = np.arange(len(rows))
    top = np.concatenate([idx, idx[:, ::-1]], axis=1)
    full = np.concatenate([top, top[::-1, :]], axis=0)
    return sp.csr_matrix((np.ones(N * N), (np.arange(N * N), full.ravel())),
                         shape=(N * N, gene_count(N)))


def _cone_filter(N: int, radius_pixels: float) -> sp.csr_matrix:
    """Row-normalized cone filter on the N x N grid (weights max(0, R - distance))."""
    r = int(np.ceil(radius_pixels))
    i, j = np.divmod(np.arange(N * N), N)
    rows, cols, vals = [], [], []
    for di in range(-r, r + 1):
        for dj in range(-r, r + 1):
            w = radius_pixels - np.hypot(di, dj)
            if w <= 0:
                continue
            ii, jj = i + di, j + dj
            ok = (ii >= 0) & (ii < N) & (jj >= 0) & (jj < N)
            rows.append(np.flatnonzero(ok))
            cols.append(ii[ok] * N + jj[ok])
            vals.append(np.full(ok.sum(), w))
    F = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(N * N, N * N))
    return sp.diags(1.0 / np.asarray(F.sum(axis=1)).ravel()) @ F


@dataclass
class DensityMap:
    """Design variables to pixel weights and back (chain rule).

    Args:
        N: design pixels per side.
        grid: pixels per side of the evaluator's cavity mesh (a multiple of N).
        filter_radius: cone filter radius in units of a.
        eta: projection threshold.
    """

    N: int
    grid: int
    filter_radius: float
    eta: float = 0.5

    def __post_init__(self):
        self.P = _symmetry_matrix(self.N)
        self.F = _cone_filter(self.N, self.filter_radius * self.N)
        self.r = self.grid // self.N
        # one pixel per orbit: the filtered field is read there and copied to the orbit, so
        # that it keeps the symmetry bit for bit (the filter sums an orbit's values in
        # different orders, and a design near rho = 1/2 would threshold asymmetrically)
        self._rep = np.asarray(self.P.argmax(axis=0)).ravel()

    @property
    def n(self) -> int:
        """Number of design variables."""
        return self.P.shape[1]

    def projected(self, x: np.ndarray, beta: float) -> tuple[np.ndarray, np.ndarray]:
        """rho^ on the N x N grid (raveled) and d rho^ / d rho~."""
        rt = self.P @ (self.F @ (self.P @ x))[self._rep]
        a, b = np.tanh(beta * self.eta), np.tanh(beta * (1 - self.eta))
        t = np.tanh(beta * (rt - self.eta))
        return (a + t) / (a + b), beta * (1 - t**2) / (a + b)

    def _up(self, v: np.ndarray) -> np.ndarray:
        return np.kron(v.reshape(self.N, self.N), np.ones((self.r, self.r))).ravel()

    def _down(self, v: np.ndarray) -> np.ndarray:
        g = v.reshape(self.N, self.r, self.N, self.r)
        return g.sum(axis=(1, 3)).ravel()

    def weights(self, x: np.ndarray, beta: float) -> tuple[np.ndarray, np.ndarray]:
        """(w_K, w_M) on the evaluator's grid."""
        rho, _ = self.projected(x, beta)
        wk = E_K + (1 - E_K) * rho**POWER
        wm = E_M + (1 - E_M) * rho**POWER
        return self._up(wk), self._up(wm)

    def gradient(self, x: np.ndarray, beta: float, g_k: np.ndarray, g_m: np.ndarray
                 ) -> np.ndarray:
        """dJ/dx from dJ/dw_K and dJ/dw_M on the grid."""
        rho, drho = self.projected(x, beta)
        d = POWER * rho ** (POWER - 1)
        g_rho = self._down(g_k) * (1 - E_K) * d + self._down(g_m) * (1 - E_M) * d
        return self.P.T @ (self.F.T @ (g_rho * drho))

    def binary(self, x: np.ndarray, beta: float) -> np.ndarray:
        """The projected design thresholded at 1/2 (N x N, int8)."""
        rho, _ = self.projected(x, beta)
        return (rho.reshape(self.N, self.N) > 0.5).astype(np.int8)

    def grayness(self, x: np.ndarray, beta: float) -> float:
        """Mean 4 rho^ (1 - rho^): 0 for a binary design, 1 for rho^ = 1/2 everywhere."""
        rho, _ = self.projected(x, beta)
        return float(np.mean(4 * rho * (1 - rho)))


class AdjointObjective:
    """J(w) = E/E_ref (goal drop) or 1 - E/E_ref (raise) and its gradient, by one adjoint.

    Args:
        evaluator: a :class:`~pncdolfinx.optimize.pixels.PixelEvaluator` (real or complex
            frequency).
    """

    def __init__(self, evaluator):
        ev = self.ev = evaluator
        self.c = -0.5 * np.real(ev.omega) / ev.S_area / ev.E_ref
        self.sign = 1.0 if ev.goal == "drop" else -1.0
        self.BB = (ev.B_E.conj().T - ev.B_E).tocsr()

    def __call__(self, wk: np.ndarray, wm: np.ndarray):
        """(J, dJ/dw_K, dJ/dw_M) on the pixel grid."""
        ev = self.ev
        U = ev.solve_gamma(wk, wm)
        u_mon = ev.u0_mon - ev.X_mon @ U[ev._nC:]
        ratio = self.c * np.imag(np.conj(u_mon) @ (ev.B_E @ u_mon))
        J = ratio if self.sign > 0 else 1.0 - ratio
        g = np.conj(self.BB @ u_mon)  # dJ = c Im(g^T du_mon)
        rhs = np.concatenate([np.zeros(ev._nC, dtype=complex), ev.X_mon.T @ g])
        lam = ev._lu.solve(rhs)  # A is complex-symmetric: the forward factors serve
        tk, tm = ev.pixels.gradient_terms(lam[ev.sidx], U[ev.sidx])
        gk = self.sign * self.c * np.imag(tk)
        gm = self.sign * self.c * np.imag(-(ev.omega**2) * tm)
        return float(J), gk, gm


def adjoint_schedule(beta_max: float, q_smooth: tuple) -> list[tuple[float, float | None]]:
    """(beta, Q_s) of each continuation step.

    beta doubles from 1 to ``beta_max``; the Q_s values are spread over the steps in order,
    the last steps at the real frequency (Q_s None).
    """
    betas = []
    b = 1.0
    while b < beta_max:
        betas.append(b)
        b *= 2
    betas.append(float(beta_max))
    qs = [*q_smooth, None]
    out = []
    for k, beta in enumerate(betas):
        i = min(len(qs) - 1, k * len(qs) // len(betas))
        out.append((beta, qs[i]))
    return out


def run_adjoint(cfg, opt, *, comm, outdir, cache=None, resume: bool = False,
                progress=None, config_key: str = ""):
    """Density optimization with MMA (serial, on world rank 0; other ranks wait).

    Returns:
        ``OptimizationResult`` (broadcast to every rank).
    """
    from pncdolfinx.optimize.checkpoint import CheckpointError
    from pncdolfinx.parallel import idle_barrier

    out = Path(outdir)
    ckpt = out / "adjoint.npz"
    result = None
    error = None
    if comm.rank == 0:
        try:
            result = _run(cfg, opt, out, ckpt, cache, resume, progress, config_key)
        except CheckpointError as e:
            error = e
    idle_barrier(comm)
    error = comm.bcast(error, root=0)
    if error is not None:
        raise error
    result = comm.bcast(result, root=0)
    if opt.polish_rounds == 0:
        return result
    return _polished(result, cfg, opt, out, comm, cache, resume, progress, config_key)


def _polished(result, cfg, opt, out, comm, cache, resume, progress, config_key):
    """The binary design of the density run refined by exact orbit flips (all ranks)."""
    from mpi4py import MPI

    from pncdolfinx.optimize.pixels import PixelEvaluator
    from pncdolfinx.optimize.polish import polish
    from pncdolfinx.optimize.run import OptimizationResult

    c = _design_config(cfg, opt.N)

    def make(q):
        return PixelEvaluator(c, opt.polarization, opt.W, grid=opt.grid(), comm=MPI.COMM_SELF,
                              cache=cache, e_star=opt.e_star, port=opt.port, goal=opt.goal,
                              q_smooth=q)

    say = progress or (lambda m: None)
    say(f"polishing the binary design (E/E_ref = {result.best_fitness:.5g}) by orbit flips "
        f"on {comm.size} rank(s): Q_s {', '.join(f'{q:g}' for q in opt.polish_q)}, then "
        f"the real frequency, at most {opt.polish_rounds} rounds")
    n_mma = len(result.history)
    state = polish(result.best_design, make, list(opt.polish_q), rounds=opt.polish_rounds,
                   comm=comm, path=out / "polish.npz", key=config_key, resume=resume,
                   progress=say, iteration0=n_mma)
    # the result: the polished design at the real frequency (also when no round improved it)
    history = result.history + state["history"] + [
        {"iteration": n_mma + len(state["history"]) + 1, "J": float(state["J"]),
         "q_smooth": None, "stage": "result", "J_binary": float(state["J"]),
         "grayness": 0.0}]
    if comm.rank == 0:
        (out / "adjoint_history.json").write_text(json.dumps(history, indent=1))
    say(f"polish: E/E_ref = {state['J']:.5g} after {len(state['history'])} rounds "
        f"({state['solves']} solves)")
    return OptimizationResult(np.asarray(state["design"]), float(state["J"]), history,
                              result.evaluations + state["solves"])


def _design_config(cfg, N):
    import dataclasses

    return dataclasses.replace(cfg, cavity=dataclasses.replace(cfg.cavity, N=N, design=None))


def _run(cfg, opt, out, ckpt, cache, resume, progress, config_key):
    import nlopt
    from mpi4py import MPI

    from pncdolfinx.optimize.checkpoint import CheckpointError, arrays_digest
    from pncdolfinx.optimize.pixels import PixelEvaluator
    from pncdolfinx.optimize.run import OptimizationResult

    say = progress or (lambda m: None)
    N = opt.N
    c = _design_config(cfg, N)
    dmap = DensityMap(N, opt.grid(), opt.filter_radius)
    schedule = adjoint_schedule(opt.beta_max, tuple(opt.q_smooth))
    per_step = max(1, opt.iterations // len(schedule))
    x = np.full(dmap.n, float(opt.start))
    step0, inner0, history = 0, 0, []
    if resume:
        if not ckpt.exists():
            raise CheckpointError(f"--resume: no adjoint checkpoint in {out}")
        try:
            d = np.load(ckpt)
            if "sha256" in d.files and str(d["sha256"]) != arrays_digest(
                    {k: d[k] for k in _SAVED}, _SAVED):
                raise CheckpointError(f"{ckpt} is corrupted: its content does not match its "
                                      "SHA-256; delete it and run again without --resume")
            if str(d["key"]) != config_key:
                raise CheckpointError(f"{ckpt} belongs to another configuration")
            x, step0, inner0 = d["x"], int(d["step"]), int(d["inner"])
            history = json.loads(str(d["history"]))
        except CheckpointError:
            raise
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as e:
            raise CheckpointError(f"{ckpt} is unreadable ({e}); delete it and run again "
                                  "without --resume") from e
    elif ckpt.exists():
        raise CheckpointError(f"{out} already holds an adjoint run (adjoint.npz): use "
                              "--resume to continue it or choose another output folder")
    evaluators: dict = {}

    def objective_for(q):
        for k in [k for k in evaluators if k not in (q, None)]:
            del evaluators[k]  # one smoothed model at a time (each holds its exterior)
        if q not in evaluators:
            evaluators[q] = AdjointObjective(PixelEvaluator(
                c, opt.polarization, opt.W, grid=opt.grid(), comm=MPI.COMM_SELF, cache=cache,
                e_star=opt.e_star, port=opt.port, goal=opt.goal, q_smooth=q))
        return evaluators[q]

    def real():
        return objective_for(None).ev

    binary = {"J": np.inf, "design": None, "iteration": 0}
    if resume and "binary" in d.files and int(d["binary_iteration"]) > 0:
        binary.update(J=float(d["binary_J"]), design=d["binary"],
                      iteration=int(d["binary_iteration"]))
    t_start = time.perf_counter()
    n_start = len(history)
    for step, (beta, q) in enumerate(schedule):
        if step < step0:
            continue
        f = objective_for(q)
        inner = inner0 if step == step0 else 0
        if per_step - inner <= 0:
            continue
        best = {"J": np.inf, "x": x.copy()}

        def fun(xv, grad, beta=beta, q=q, f=f, step=step, best=best):
            nonlocal inner
            wk, wm = dmap.weights(xv, beta)
            J, gk, gm = f(wk, wm)
            if grad.size:
                grad[:] = dmap.gradient(xv, beta, gk, gm)
            inner += 1
            if J < best["J"]:
                best.update(J=J, x=xv.copy())
            entry = {"iteration": len(history) + 1, "J": J, "beta": beta, "q_smooth": q,
                     "grayness": dmap.grayness(xv, beta)}
            if q is None and beta >= opt.binary_from:
                # the design the run returns: the best thresholded, filtered, feasible one
                filtered, _, violation = real().prepare(dmap.binary(xv, beta))
                if violation == 0:
                    fb = real().evaluate(filtered).fitness
                    entry["J_binary"] = fb
                    if fb < binary["J"]:
                        binary.update(J=fb, design=filtered, iteration=entry["iteration"])
            history.append(entry)
            _save(ckpt, best["x"], step, inner, history, config_key, binary)
            n = len(history)
            if n % 10 == 0 or n == 1:
                say(f"adjoint iteration {n}: J = {J:.5g} (beta {beta:g}, Q_s "
                    f"{q if q else 'real'}), grayness {history[-1]['grayness']:.3f}, "
                    f"{(time.perf_counter() - t_start) / max(1, n - n_start):.2f} s "
                    "per iteration")
            return J

        o = nlopt.opt(nlopt.LD_MMA, dmap.n)
        o.set_lower_bounds(0.0)
        o.set_upper_bounds(1.0)
        o.set_min_objective(fun)
        o.set_maxeval(per_step - inner)
        o.set_xtol_rel(1e-8)
        try:
            o.optimize(x)
        except (nlopt.RoundoffLimited, RuntimeError):
            pass  # MMA stopped early; the best point of the step is kept
        x = best["x"]
        _save(ckpt, x, step + 1, 0, history, config_key, binary)
    iteration = len(history)
    if binary["design"] is None:  # no feasible binary iterate: threshold the last one
        filtered = real().prepare(dmap.binary(x, schedule[-1][0]))[0]
        binary.update(J=real().evaluate(filtered).fitness, design=filtered,
                      iteration=iteration)
    say(f"adjoint: {iteration} iterations in {time.perf_counter() - t_start:.1f} s; best "
        f"binary design (iteration {binary['iteration']}) E/E_ref = {binary['J']:.5g}")
    (out / "adjoint_history.json").write_text(json.dumps(history, indent=1))
    return OptimizationResult(np.asarray(binary["design"]), float(binary["J"]), history,
                              iteration)


_SAVED = ("x", "step", "inner", "history", "key", "binary", "binary_J", "binary_iteration")


def _save(path: Path, x, step, inner, history, key, binary) -> None:
    from pncdolfinx.optimize.checkpoint import save_npz_checked

    design = binary["design"] if binary["design"] is not None else np.zeros((0, 0))
    save_npz_checked(path, dict(x=x, step=step, inner=inner, history=json.dumps(history),
                                key=key, binary=design, binary_J=binary["J"],
                                binary_iteration=binary["iteration"]), _SAVED)
