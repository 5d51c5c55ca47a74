r"""Bloch (Floquet) eigen-solver for 2D periodic elastic unit cells.

Everything is non-dimensional: lengths in units of the lattice constant :math:`a`, shear
modulus :math:`\mu = 1` and density :math:`\rho = 1`, so the shear speed is :math:`c_t = 1`
and the eigen-frequency returned is :math:`\hat\omega = \omega a / c_t`. The only material
parameter is :math:`\hat\lambda = \lambda/\mu` (plane strain); :math:`c_l/c_t =
\sqrt{\hat\lambda + 2}`.

Two polarizations are supported:

* ``"sh"``: anti-plane shear, scalar :math:`u_z`,
  :math:`\int \nabla u\cdot\overline{\nabla v} = \hat\omega^2 \int u\,\bar v`;
* ``"inplane"``: plane strain, :math:`(u_x, u_y)`,
  :math:`\sigma = \hat\lambda\,\mathrm{tr}(\varepsilon) I + 2\varepsilon`,
  :math:`\int \sigma(u) : \overline{\varepsilon(v)} = \hat\omega^2 \int u\cdot\bar v`.

Interior boundaries (holes) and non-periodic outer sides are traction free (natural).

Periodicity. The full stiffness and mass matrices :math:`A`, :math:`B` are assembled once
per mesh (they do not depend on :math:`k`). The degrees of freedom on the "image" sides
(``x = x_max``, ``y = y_max``) are identified with their partners on ``x = x_min`` /
``y = y_min`` by dof coordinates; the Bloch condition
:math:`u(\mathrm{slave}) = e^{i k\cdot \Delta} u(\mathrm{master})` (:math:`\Delta` the
period vector between them) defines a prolongation :math:`P(k)` from the full dof space to
itself whose slave columns are zero. The reduced operators are
:math:`A_k = P^H A P + c\,I_S` and :math:`B_k = P^H B P` where :math:`I_S` is the identity
on the slave rows, so the slave rows/columns are decoupled with an infinite eigenvalue
(:math:`B_k[s, s] = 0`) that shift-and-invert never returns. Because every row of
:math:`P` holds exactly one entry, :math:`P^H A P` is a re-indexing of the entries of
:math:`A` with a phase :math:`e^{i k\cdot(\Delta_j - \Delta_i)}` per entry; it is built with
PETSc's COO assembly (global indices, off-process entries allowed), whose pattern is fixed
once per mesh, so each new :math:`k` only recomputes the phases of the few entries that
couple to image-side dofs. Works unchanged in parallel: masters and slaves may live on
different ranks.

Example:
    >>> prob = BlochProblem(mesh, polarization="inplane", lam_hat=1.17391)  # doctest: +SKIP
    >>> ks, labels, ticks = high_symmetry_path(("G", "X", "M", "G"), 10)  # doctest: +SKIP
    >>> bands = band_structure(prob, ks, nev=8)  # doctest: +SKIP
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from typing import Any

from pncdolfinx import (
    _stack,  # noqa: F401  (must precede dolfinx/petsc4py/slepc4py)
    jitcache,
)

# isort: split

import dolfinx
import dolfinx.fem.petsc
import numpy as np
import numpy.typing as npt
import ufl
from mpi4py import MPI
from petsc4py import PETSc
from scipy.spatial import cKDTree
from slepc4py import SLEPc

from pncdolfinx.solvers.lu import mumps_ksp

__all__ = [
    "POLARIZATIONS",
    "BlochProblem",
    "band_structure",
    "high_symmetry_path",
    "path_coordinate",
    "square_lattice_points",
]

#: Supported polarizations.
POLARIZATIONS: tuple[str, ...] = ("sh", "inplane")

_DIRS = {"x": 0, "y": 1}


def square_lattice_points(lattice_constant: float = 1.0) -> dict[str, np.ndarray]:
    """High-symmetry points of the square lattice's first Brillouin zone.

    Args:
        lattice_constant: Lattice constant in the length unit of the mesh (1 for a unit cell
            in units of ``a``).

    Returns:
        Mapping ``name -> (kx, ky)`` for ``"G"`` (also ``"Γ"``), ``"X"``, ``"Y"`` and ``"M"``.
    """
    q = np.pi / lattice_constant
    g = np.array([0.0, 0.0])
    return {
        "G": g,
        "Γ": g.copy(),
        "X": np.array([q, 0.0]),
        "Y": np.array([0.0, q]),
        "M": np.array([q, q]),
    }


def high_symmetry_path(
    points: Sequence[str] = ("G", "X", "M", "G"),
    n_per_segment: int = 10,
    *,
    lattice_constant: float = 1.0,
) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Sample a piecewise-linear path through high-symmetry points of a square lattice.

    Each segment is split into ``n_per_segment`` equal steps; shared end points are not
    repeated, so the path has ``(len(points) - 1) * n_per_segment + 1`` wave vectors.

    Args:
        points: Names of the corner points (see :func:`square_lattice_points`), at least 2.
        n_per_segment: Number of steps per segment (>= 1).
        lattice_constant: Lattice constant (1 in non-dimensional units).

    Returns:
        ``(ks, labels, ticks)``: wave vectors of shape ``(nk, 2)``, the point names, and the
        indices into ``ks`` of the named points.

    Raises:
        ValueError: Fewer than 2 points, an unknown name or ``n_per_segment < 1``.
    """
    points = list(points)
    if len(points) < 2:
        raise ValueError(f"a k-path needs at least 2 points, got {len(points)}: {points}")
    if isinstance(n_per_segment, bool) or not isinstance(n_per_segment, int | np.integer):
        raise TypeError(f"n_per_segment must be an int, got {type(n_per_segment).__name__}")
    if n_per_segment < 1:
        raise ValueError(f"n_per_segment must be >= 1, got {n_per_segment}")
    if not lattice_constant > 0:
        raise ValueError(f"lattice_constant must be positive, got {lattice_constant}")
    table = square_lattice_points(lattice_constant)
    unknown = [p for p in points if p not in table]
    if unknown:
        raise ValueError(f"unknown high-symmetry point(s) {unknown}; known: {sorted(table)}")
    corners = [table[p] for p in points]
    t = np.arange(n_per_segment) / n_per_segment
    segs = [a + np.outer(t, b - a) for a, b in itertools.pairwise(corners)]
    ks = np.vstack([*segs, corners[-1][None, :]])
    ticks = np.arange(len(points)) * n_per_segment
    return ks, points, ticks


def path_coordinate(ks: npt.ArrayLike) -> np.ndarray:
    """Cumulative arc length along a k-path (x axis of a band diagram).

    Args:
        ks: Wave vectors, shape ``(nk, 2)``.

    Returns:
        Array of shape ``(nk,)`` starting at 0.
    """
    ks = np.asarray(ks, dtype=float)
    if ks.ndim != 2 or ks.shape[1] != 2:
        raise ValueError(f"ks must have shape (nk, 2), got {ks.shape}")
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(ks, axis=0), axis=1))])


class BlochProblem:
    """Bloch eigenproblem on a 2D periodic cell.

    Holds the mesh, the function space, the k-independent full matrices ``A`` (stiffness)
    and ``B`` (mass), the periodic dof map and the COO patterns of the reduced operators.
    Build once per mesh; :meth:`operators` and :meth:`solve` may then be called for any
    number of wave vectors.

    Attributes:
        mesh: The DOLFINx mesh.
        V: Lagrange function space (scalar for ``"sh"``, 2-vector for ``"inplane"``).
        polarization: ``"sh"`` or ``"inplane"``.
        lam_hat: ``lambda / mu``.
        periodic: Periodic directions, a subset of ``("x", "y")``.
        origin: Lower-left corner of the global bounding box, shape ``(2,)``.
        period: Side lengths ``(Lx, Ly)`` of the global bounding box.
        A: Full stiffness matrix (no periodicity).
        B: Full mass matrix (no periodicity).
        num_slaves: Global number of scalar dofs eliminated by periodicity.
        num_decoupled: Global number of decoupled rows (slaves plus void dofs).
    """

    def __init__(
        self,
        mesh: dolfinx.mesh.Mesh,
        *,
        polarization: str,
        lam_hat: float,
        degree: int = 2,
        periodic: Sequence[str] = ("x", "y"),
        cell_tags: dolfinx.mesh.MeshTags | None = None,
        solid_tags: Sequence[int] | None = None,
        match_tol: float = 1e-8,
    ) -> None:
        """Assemble the full operators and build the periodic map.

        Args:
            mesh: 2D triangle/quadrilateral mesh (straight or curved). Its bounding box
                defines the periods; opposite periodic sides must carry matching nodes.
            polarization: ``"sh"`` or ``"inplane"``.
            lam_hat: ``lambda / mu`` (only used for ``"inplane"``; must exceed -1 there).
            degree: Lagrange degree (>= 1).
            periodic: Periodic directions: ``("x", "y")`` for a unit cell, ``("x",)`` for a
                waveguide supercell (the y sides are then traction free), ``()`` for none.
            cell_tags: Cell markers, needed with ``solid_tags``.
            solid_tags: If given, integrate only over cells with these tags (the others are
                void); dofs touching no solid cell are removed like slaves.
            match_tol: Matching tolerance for boundary detection and partner search,
                relative to ``max(Lx, Ly)``.

        Raises:
            ValueError: Invalid arguments, or the mesh is not periodic (a boundary dof has
                no partner on the opposite side).
        """
        if not isinstance(polarization, str) or polarization.lower() not in POLARIZATIONS:
            raise ValueError(
                f"unknown polarization {polarization!r}; expected one of {POLARIZATIONS}"
            )
        self.polarization = polarization.lower()
        lam_hat = float(lam_hat)
        if not np.isfinite(lam_hat):
            raise ValueError(f"lam_hat must be finite, got {lam_hat}")
        if self.polarization == "inplane" and lam_hat <= -1.0:
            raise ValueError(
                f"lam_hat = lambda/mu must be > -1 for a stable plane-strain solid, got {lam_hat}"
            )
        self.lam_hat = lam_hat
        if isinstance(degree, bool) or not isinstance(degree, int | np.integer) or degree < 1:
            raise ValueError(f"degree must be an integer >= 1, got {degree!r}")
        self.degree = int(degree)
        if isinstance(periodic, str):
            periodic = (periodic,)
        periodic = tuple(periodic)
        bad = [p for p in periodic if p not in _DIRS]
        if bad or len(set(periodic)) != len(periodic):
            raise ValueError(
                f"periodic must be a subset of ('x', 'y') without repeats, got {periodic}"
            )
        self.periodic = tuple(sorted(periodic, key=_DIRS.get))
        if mesh.geometry.dim != 2 or mesh.topology.dim != 2:
            raise ValueError(
                f"BlochProblem needs a 2D mesh (gdim = tdim = 2), got gdim = "
                f"{mesh.geometry.dim}, tdim = {mesh.topology.dim}"
            )
        if solid_tags is not None and cell_tags is None:
            raise ValueError("solid_tags needs cell_tags")
        if not match_tol > 0:
            raise ValueError(f"match_tol must be positive, got {match_tol}")
        self.mesh = mesh
        self.comm = mesh.comm

        # --- bounding box (global) ---
        xg = mesh.geometry.x[:, :2]
        lo_loc = np.full(2, np.inf) if xg.size == 0 else xg.min(axis=0).astype(float)
        hi_loc = np.full(2, -np.inf) if xg.size == 0 else xg.max(axis=0).astype(float)
        lo, hi = np.empty(2), np.empty(2)
        self.comm.Allreduce(lo_loc, lo, op=MPI.MIN)
        self.comm.Allreduce(hi_loc, hi, op=MPI.MAX)
        self.origin = np.asarray(lo, dtype=float)
        self.period = np.asarray(hi - lo, dtype=float)
        self._tol = match_tol * float(self.period.max())

        # --- function space and full operators ---
        shape = () if self.polarization == "sh" else (2,)
        self.V = dolfinx.fem.functionspace(mesh, ("Lagrange", self.degree, shape))
        if cell_tags is None:
            dx = ufl.dx(domain=mesh)
        else:
            meas = ufl.Measure("dx", domain=mesh, subdomain_data=cell_tags)
            tags = sorted({int(t) for t in solid_tags}) if solid_tags is not None else None
            if tags is None:
                dx = meas
            else:
                if not tags:
                    raise ValueError("solid_tags is empty")
                dx = meas(tags[0])
                for t in tags[1:]:
                    dx = dx + meas(t)
        u, v = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
        if self.polarization == "sh":
            a = ufl.inner(ufl.grad(u), ufl.grad(v)) * dx
        else:
            lam = dolfinx.fem.Constant(mesh, PETSc.ScalarType(lam_hat))

            def eps(w: Any) -> Any:
                return ufl.sym(ufl.grad(w))

            def sigma(w: Any) -> Any:
                return lam * ufl.tr(eps(w)) * ufl.Identity(2) + 2.0 * eps(w)

            a = ufl.inner(sigma(u), eps(v)) * dx
        m = ufl.inner(u, v) * dx
        self.A = dolfinx.fem.petsc.assemble_matrix(jitcache.form(a))
        self.A.assemble()
        self.B = dolfinx.fem.petsc.assemble_matrix(jitcache.form(m))
        self.B.assemble()

        self._build_periodic_map()
        self._build_reduction()
        self._eps: SLEPc.EPS | None = None

    # ------------------------------------------------------------------ periodic map
    def _build_periodic_map(self) -> None:
        """Find the image-side dofs and their masters (identical result on every rank)."""
        imap = self.V.dofmap.index_map
        bs = self.V.dofmap.index_map_bs
        n_own = imap.size_local
        x = self.V.tabulate_dof_coordinates()[:n_own, :2]
        gidx = imap.local_to_global(np.arange(n_own, dtype=np.int32)).astype(np.int64)
        tol, lo, per = self._tol, self.origin, self.period
        dirs = [_DIRS[p] for p in self.periodic]

        on_bnd = np.zeros(n_own, dtype=bool)
        for d in dirs:
            on_bnd |= (np.abs(x[:, d] - lo[d]) < tol) | (np.abs(x[:, d] - lo[d] - per[d]) < tol)
        xb = np.concatenate(self.comm.allgather(x[on_bnd])) if dirs else np.zeros((0, 2))
        gb = (
            np.concatenate(self.comm.allgather(gidx[on_bnd]))
            if dirs
            else np.zeros(0, dtype=np.int64)
        )

        shifts = np.zeros((len(gb), 2), dtype=np.int64)
        for d in dirs:
            name = "xy"[d]
            on_min = np.abs(xb[:, d] - lo[d]) < tol
            on_max = np.abs(xb[:, d] - lo[d] - per[d]) < tol
            if on_min.sum() != on_max.sum():
                raise ValueError(
                    f"mesh is not periodic in {name}: {on_min.sum()} dofs on "
                    f"{name} = {lo[d]:g} but {on_max.sum()} on {name} = {lo[d] + per[d]:g}; "
                    "opposite sides need matching nodes (use a gmsh periodic mesh)"
                )
            if not on_max.any():
                continue
            tree = cKDTree(xb[on_min])
            target = xb[on_max].copy()
            target[:, d] -= per[d]
            dist, hit = tree.query(target)
            if np.any(dist > tol) or len(np.unique(hit)) != len(hit):
                i = int(np.argmax(dist))
                p = xb[on_max][i]
                raise ValueError(
                    f"mesh is not periodic in {name}: the dof at ({p[0]:.6g}, {p[1]:.6g}) on "
                    f"{name} = {lo[d] + per[d]:g} has no partner on {name} = {lo[d]:g} "
                    f"(nearest at distance {dist[i]:.3g}, tolerance {tol:.3g}); opposite "
                    "sides need matching nodes (use a gmsh periodic mesh)"
                )
            shifts[on_max, d] = 1

        is_slave = shifts.any(axis=1)
        if is_slave.any():
            tree = cKDTree(xb)
            target = xb[is_slave] - shifts[is_slave] * per
            dist, hit = tree.query(target)
            if np.any(dist > tol):  # pragma: no cover - excluded by the per-direction checks
                raise ValueError("periodic map failed: a corner dof has no partner")
            if shifts[hit].any():  # pragma: no cover
                raise ValueError("periodic map failed: master dof lies on an image side")
            order = np.argsort(gb[is_slave])
            self._slave_blocks = gb[is_slave][order]
            self._master_blocks = gb[hit][order]
            self._slave_shift = (shifts[is_slave] * per)[order]
        else:
            self._slave_blocks = np.zeros(0, dtype=np.int64)
            self._master_blocks = np.zeros(0, dtype=np.int64)
            self._slave_shift = np.zeros((0, 2))
        self._bs = bs
        self.num_slaves = len(self._slave_blocks) * bs

    def _map(self, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return target index and period shift for global scalar dof indices ``g``."""
        bs = self._bs
        blk, comp = np.divmod(g, bs)
        ns = len(self._slave_blocks)
        if ns == 0:
            return g.copy(), np.zeros((len(g), 2))
        pos = np.minimum(np.searchsorted(self._slave_blocks, blk), ns - 1)
        hit = self._slave_blocks[pos] == blk
        tgt = np.where(hit, self._master_blocks[pos] * bs + comp, g)
        shift = np.where(hit[:, None], self._slave_shift[pos], 0.0)
        return tgt, shift

    # ------------------------------------------------------------------ reduction
    def _coo_of(self, M: PETSc.Mat) -> dict[str, np.ndarray]:
        """Re-index the local rows of ``M`` through the periodic map."""
        indptr, cols, vals = M.getValuesCSR()
        r0, r1 = M.getOwnershipRange()
        rows = r0 + np.repeat(np.arange(r1 - r0, dtype=np.int64), np.diff(indptr))
        cols = cols.astype(np.int64)
        tr, sr = self._map(rows)
        tc, sc = self._map(cols)
        delta = sc - sr
        ph = np.flatnonzero(np.any(delta != 0.0, axis=1))
        return {"i": tr, "j": tc, "v": np.asarray(vals), "ph": ph, "delta": delta[ph]}

    def _build_reduction(self) -> None:
        """Fix COO patterns for A(k), B(k) and P(k); find the decoupled rows."""
        r0, r1 = self.A.getOwnershipRange()
        own = np.arange(r0, r1, dtype=np.int64)
        self._own = own
        self._coo = {"A": self._coo_of(self.A), "B": self._coo_of(self.B)}
        same = all(np.array_equal(self._coo["A"][c], self._coo["B"][c]) for c in ("i", "j"))
        self._same_pattern = bool(self.comm.allreduce(same, op=MPI.LAND))
        self._diag = {"A": np.zeros(r1 - r0), "B": np.zeros(r1 - r0)}

        def new_mat(c: dict[str, np.ndarray]) -> PETSc.Mat:
            M = PETSc.Mat().create(self.comm)
            M.setSizes(self.A.getSizes())
            M.setType(PETSc.Mat.Type.AIJ)
            M.setPreallocationCOO(
                np.concatenate([c["i"], own]).astype(PETSc.IntType),
                np.concatenate([c["j"], own]).astype(PETSc.IntType),
            )
            return M

        self._mats = {key: new_mat(c) for key, c in self._coo.items()}
        # The decoupled rows: slaves (no entries left) and dofs outside the solid (zero mass).
        self._fill("B", np.zeros(2))
        dB = self._mats["B"].getDiagonal().getArray(readonly=True)
        inactive = np.abs(dB) == 0.0
        self.num_decoupled = self.comm.allreduce(int(inactive.sum()), op=MPI.SUM)
        dA = self.A.getDiagonal().getArray(readonly=True)
        scale = self.comm.allreduce(float(np.abs(dA).sum()), op=MPI.SUM) / max(
            self.A.getSize()[0], 1
        )
        self._diag["A"] = np.where(inactive, scale if scale > 0 else 1.0, 0.0)
        self._inactive = inactive
        # Prolongation P(k): one entry per row, u_full[g] = phase_g * x[target(g)].
        tgt, shift = self._map(own)
        self._P_ph = np.flatnonzero(np.any(shift != 0.0, axis=1))
        self._P_shift = shift[self._P_ph]
        P = PETSc.Mat().create(self.comm)
        P.setSizes(self.A.getSizes())
        P.setType(PETSc.Mat.Type.AIJ)
        P.setPreallocationCOO(own.astype(PETSc.IntType), tgt.astype(PETSc.IntType))
        self._P = P

    def _check_k(self, k: npt.ArrayLike) -> np.ndarray:
        """Validate a wave vector and return it as a float array of shape (2,)."""
        arr = np.asarray(k)
        if not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr):
            raise ValueError(f"k must be real, got {k!r}")
        arr = arr.astype(float)
        if arr.ndim == 0 or arr.shape == (1,):
            if len(self.periodic) != 1:
                raise ValueError(
                    f"k must have shape (2,) (kx, ky) for periodic = {self.periodic}, got "
                    f"{arr.shape}"
                )
            kk = np.zeros(2)
            kk[_DIRS[self.periodic[0]]] = arr.reshape(())
            arr = kk
        if arr.shape != (2,):
            raise ValueError(f"k must have shape (2,) (kx, ky), got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"k must be finite, got {arr}")
        for name, d in _DIRS.items():
            if name not in self.periodic and arr[d] != 0.0:
                raise ValueError(
                    f"k{name} = {arr[d]} but the cell is not periodic in {name} "
                    f"(periodic = {self.periodic}); set k{name} = 0"
                )
        return arr

    def _fill(self, key: str, k: np.ndarray) -> PETSc.Mat:
        """Write the values of the reduced operator ``key`` at wave vector ``k``."""
        c = self._coo[key]
        vals = c["v"].astype(PETSc.ScalarType, copy=True)
        if len(c["ph"]):
            vals[c["ph"]] *= np.exp(1j * (c["delta"] @ k))
        M = self._mats[key]
        M.setValuesCOO(np.concatenate([vals, self._diag[key]]).astype(PETSc.ScalarType))
        return M

    def prolongation(self, k: npt.ArrayLike) -> PETSc.Mat:
        """Prolongation ``P(k)`` from the reduced to the full (Bloch-periodic) dof vector.

        ``P`` has the full dof layout; row ``g`` holds ``exp(i k·Δ_g)`` in the column of its
        master (``Δ_g`` the period shift, 0 for non-image dofs) and the slave columns are
        empty. The returned matrix is reused (overwritten) by the next call.

        Args:
            k: Wave vector ``(kx, ky)``.

        Returns:
            The PETSc matrix ``P(k)``.
        """
        k = self._check_k(k)
        vals = np.ones(len(self._own), dtype=PETSc.ScalarType)
        if len(self._P_ph):
            vals[self._P_ph] = np.exp(1j * (self._P_shift @ k))
        self._P.setValuesCOO(vals)
        return self._P

    def operators(self, k: npt.ArrayLike) -> tuple[PETSc.Mat, PETSc.Mat]:
        """Reduced operators ``A(k) = P^H A P + c I_S`` and ``B(k) = P^H B P``.

        Rows/columns of eliminated dofs (slaves, void dofs) are decoupled: ``A(k)`` has a
        positive constant on their diagonal and ``B(k)`` a zero, i.e. an infinite eigenvalue.

        Args:
            k: Wave vector ``(kx, ky)`` in units of ``1/a`` (a scalar is accepted when the
                cell is periodic in one direction only).

        Returns:
            New (caller-owned) Hermitian matrices ``(A_k, B_k)`` in the full dof layout.
        """
        k = self._check_k(k)
        return self._fill("A", k).copy(), self._fill("B", k).copy()

    def _solver(self) -> SLEPc.EPS:
        """Create (once) the shift-and-invert Krylov-Schur solver."""
        if self._eps is None:
            eps = SLEPc.EPS().create(self.comm)
            eps.setOptionsPrefix("bloch_")
            eps.setProblemType(SLEPc.EPS.ProblemType.GHEP)
            eps.setWhichEigenpairs(SLEPc.EPS.Which.TARGET_MAGNITUDE)
            st = eps.getST()
            st.setType(SLEPc.ST.Type.SINVERT)
            st.setMatStructure(
                PETSc.Mat.Structure.SAME_NONZERO_PATTERN
                if self._same_pattern
                else PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN
            )
            mumps_ksp(st.getKSP())
            self._eps = eps
        return self._eps

    def solve(
        self,
        k: npt.ArrayLike,
        nev: int,
        *,
        tol: float = 1e-10,
        shift: float = -0.1,
        ncv: int | None = None,
        extra: int | None = None,
        max_it: int = 500,
        imag_tol: float = 1e-6,
        return_vectors: bool = False,
    ) -> np.ndarray | tuple[np.ndarray, list[dolfinx.fem.Function]]:
        """Lowest ``nev`` Bloch frequencies at wave vector ``k``.

        Solves the generalized Hermitian problem ``A(k) x = omega^2 B(k) x`` with SLEPc
        Krylov-Schur, shift-and-invert about ``shift`` (slightly negative so that the
        rigid-body modes at ``k = 0`` are found) and a MUMPS LU factorization. SLEPc options
        with prefix ``bloch_`` override the defaults.

        Args:
            k: Wave vector ``(kx, ky)`` in units of ``1/a``.
            nev: Number of bands (>= 1).
            tol: Relative residual tolerance of SLEPc.
            shift: Spectral shift (target) for ``omega^2``. Below 0 (default) the lowest
                ``nev`` bands are returned; above 0 the ``nev`` eigenvalues nearest to it
                (e.g. the modes inside a gap), in ascending order.
            ncv: Krylov subspace size (SLEPc default if None).
            extra: Guard eigenpairs requested from SLEPc beyond ``nev`` (default
                ``max(4, nev // 2)``) and discarded: a Krylov method can converge a later
                copy of a (near-)degenerate cluster before an earlier one, so a cluster
                straddling band ``nev`` would otherwise lose a member.
            max_it: Maximum number of restarts.
            imag_tol: Admissible ``|Im omega^2| / max(1, |omega^2|)``, and the admissible
                negative ``omega^2`` relative to ``max(1, max |omega^2|)``.
            return_vectors: Also return the Bloch modes.

        Returns:
            Sorted ``omega_hat`` of shape ``(nev,)``; with ``return_vectors`` also a list of
            ``nev`` :class:`dolfinx.fem.Function` in the full space ``V`` holding the Bloch
            modes (``u(slave) = exp(i k·Δ) u(master)``, normalized to ``u^H B u = 1``).

        Raises:
            ValueError: Invalid ``k`` or ``nev``.
            RuntimeError: SLEPc converged fewer than ``nev`` eigenpairs, or the eigenvalues
                are not real / are negative beyond tolerance.
        """
        if isinstance(nev, bool) or not isinstance(nev, int | np.integer):
            raise TypeError(f"nev must be an int, got {type(nev).__name__}")
        n_free = self.A.getSize()[0] - self.num_decoupled
        if nev < 1 or nev > n_free:
            raise ValueError(f"nev must be between 1 and {n_free} (free dofs), got {nev}")
        if not tol > 0:
            raise ValueError(f"tol must be positive, got {tol}")
        k = self._check_k(k)
        extra = max(4, nev // 2) if extra is None else int(extra)
        if extra < 0:
            raise ValueError(f"extra must be >= 0, got {extra}")
        n_req = min(nev + extra, n_free)
        if ncv is not None and ncv <= n_req:
            raise ValueError(f"ncv must exceed nev + extra = {n_req}, got {ncv}")
        A = self._fill("A", k)
        B = self._fill("B", k)
        eps = self._solver()
        eps.setOperators(A, B)
        eps.setDimensions(n_req, ncv if ncv is not None else PETSc.DECIDE)
        eps.setTarget(shift)
        eps.getST().setShift(shift)
        eps.setTolerances(tol, max_it)
        eps.setFromOptions()
        eps.solve()
        nconv = eps.getConverged()
        if nconv < nev:
            raise RuntimeError(
                f"SLEPc converged only {nconv} of the {nev} requested eigenpairs "
                f"(+{n_req - nev} guard) at k = {k} "
                f"(reason {eps.getConvergedReason()}, {eps.getIterationNumber()} iterations); "
                "try a larger ncv or max_it"
            )
        lam = np.array([eps.getEigenvalue(i) for i in range(nconv)], dtype=complex)
        if shift > 0:  # interior target: the nev nearest to it, then in ascending order
            order = np.argsort(np.abs(lam.real - shift))[:nev]
            order = order[np.argsort(lam.real[order])]
        else:  # the lowest nev
            order = np.argsort(lam.real)[:nev]
        lam = lam[order]
        bad = np.abs(lam.imag) > imag_tol * np.maximum(1.0, np.abs(lam))
        if bad.any():
            raise RuntimeError(f"complex eigenvalues omega^2 = {lam[bad]} at k = {k}")
        lr = lam.real
        if lr.min() < -imag_tol * max(1.0, float(np.abs(lr).max())):
            raise RuntimeError(f"negative eigenvalue omega^2 = {lr.min():.3e} at k = {k}")
        omega = np.sqrt(np.clip(lr, 0.0, None))
        if not return_vectors:
            return omega
        P = self.prolongation(k)
        x = A.createVecRight()
        modes = []
        for i in order:
            eps.getEigenvector(int(i), x)
            uf = dolfinx.fem.Function(self.V)
            P.mult(x, uf.x.petsc_vec)
            uf.x.scatter_forward()
            bx = B.createVecLeft()
            B.mult(x, bx)
            nrm = np.sqrt(abs(bx.dot(x)))
            if nrm > 0:
                uf.x.array[:] /= nrm
            modes.append(uf)
        return omega, modes


def band_structure(
    problem: BlochProblem,
    ks: npt.ArrayLike,
    nev: int,
    progress: Callable[[int, int], Any] | None = None,
    **solve_kwargs: Any,
) -> np.ndarray:
    """Bands ``omega_hat`` along a list of wave vectors.

    Args:
        problem: The Bloch problem.
        ks: Wave vectors, shape ``(nk, 2)`` (or ``(nk,)`` for one periodic direction).
        nev: Number of bands.
        progress: Optional callback ``progress(i, nk)`` called after each k-point.
        **solve_kwargs: Passed to :meth:`BlochProblem.solve`.

    Returns:
        Array of shape ``(nk, nev)``, each row sorted.
    """
    ks = np.asarray(ks, dtype=float)
    if ks.ndim == 1 and len(problem.periodic) == 1:
        ks = ks[:, None]
    if ks.ndim != 2 or ks.shape[1] not in (1, 2) or ks.shape[0] < 1:
        raise ValueError(f"ks must have shape (nk, 2) with nk >= 1, got {ks.shape}")
    out = np.empty((ks.shape[0], nev))
    for i, k in enumerate(ks):
        out[i] = problem.solve(k if k.shape == (2,) else k[0], nev, **solve_kwargs)
        if progress is not None:
            progress(i, ks.shape[0])
    return out
