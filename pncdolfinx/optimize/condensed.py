"""Condensed evaluator: the fixed device is solved once, candidates only in the cavity.

For a target frequency the device outside the cavity cell (lattice, waveguide, PML,
source, monitors) is the same for every candidate. Its mesh is built once with the cavity
cell left empty and the cell's sides split into ``n = k N`` equal segments; its operator
A = K - omega^2 M is split into the dofs on the cell boundary (Gamma) and the rest (I), and
condensed onto Gamma with one MUMPS factorization of A_II:

    S = A_GG - A_GI A_II^-1 A_IG,   g = b_G - A_GI A_II^-1 b_I,
    u_mon = u0_mon - X_mon u_G      (X = A_II^-1 A_IG, u0 = A_II^-1 b_I)

where "mon" are the dofs the output quantities need (Sigma_out and Gamma_out). A candidate
then costs a gmsh mesh of the cavity cell alone (same boundary segments, so it conforms),
its assembly and one small sparse solve of

    [A_CC       A_CG P        ] [u_C]   [0]
    [P^T A_GC   P^T A_GG P + S] [u_G] = [g]

(MUMPS, whose multifrontal ordering keeps the dense S block as its last front). This is
algebraically the finite-element system of the exterior mesh glued to the cavity mesh, so
the results equal a full solve of that glued mesh to round-off
(:meth:`CondensedEvaluator.glued_solve` does that full solve, for checks). The
precomputation is cached per (layout, frequency, resolution, material, PML) as an NPZ file
in the mesh cache, so a resumed run does not redo it.
"""

from __future__ import annotations

import hashlib
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from pncdolfinx import jitcache
from pncdolfinx.analysis.symmetry import with_parity
from pncdolfinx.geometry.devices import device_layout
from pncdolfinx.optimize.evaluate import Evaluation, Evaluator, model_key, reference_energy
from pncdolfinx.params import DeviceConfig, ParameterError, omega_hat_from_W
from pncdolfinx.solvers.lu import mumps_lu as _mumps_lu
from pncdolfinx.solvers.lu import mumps_solve as _mumps_solve

__all__ = ["CondensedEvaluator", "GluedDevice", "design_cell"]


def design_cell(cfg: DeviceConfig) -> str:
    """Name of the device's design cell: the one cavity whose pixels are ``[cavity]``'s.

    A family may hold other cavities with designs of their own (the hetero-structure's
    right section); they stay fixed. Raises when no cavity, or more than one, takes the
    ``[cavity]`` design (the raising filter with two cavities): every candidate would
    change them all.
    """
    N = cfg.cavity.N
    lays = [device_layout(replace(cfg, cavity=replace(cfg.cavity, design=np.full((N, N), v))))
            for v in (0, 1)]
    names = [a.name for a, b in zip(lays[0].cavities, lays[1].cavities, strict=True)
             if not np.array_equal(a.design, b.design)]
    if not names:
        raise ParameterError(f"{lays[0].name} has no design cell to optimize (no cavity takes "
                             "the [cavity] design)")
    if len(names) > 1:
        raise ParameterError(f"{lays[0].name} has two cavities or more of the [cavity] design "
                             f"({', '.join(names)}): every candidate would change them all; "
                             "optimize a device with one (e.g. RaisingFilter.cavities = 1)")
    return names[0]


_PRECOMPUTE_FORMAT = 2  # 2: with a checksum


def _to_scipy(A) -> sp.csr_matrix:
    indptr, indices, data = A.getValuesCSR()
    n = A.getSize()
    return sp.csr_matrix((data, indices, indptr), shape=n)


def _boundary_mask(coords: np.ndarray, rect, tol: float = 1e-9) -> np.ndarray:
    x, y = coords[:, 0], coords[:, 1]
    inside = (x > rect.x0 - tol) & (x < rect.x1 + tol) & (y > rect.y0 - tol) & (y < rect.y1 + tol)
    on = (np.abs(x - rect.x0) < tol) | (np.abs(x - rect.x1) < tol) | (
        np.abs(y - rect.y0) < tol) | (np.abs(y - rect.y1) < tol)
    return inside & on


def _scalar_dofs(V) -> tuple[np.ndarray, int]:
    """Coordinates of every scalar dof (node-major, component-minor) and the block size."""
    bs = V.dofmap.index_map_bs
    xyz = V.tabulate_dof_coordinates()[:, :2]
    return np.repeat(xyz, bs, axis=0), bs


class CondensedEvaluator(Evaluator):
    """Exterior condensed onto the cavity boundary; candidates solve the cavity only.

    Args:
        cfg: device configuration (its cavity gives N, H and the column).
        polarization: ``"sh"`` or ``"inplane"``.
        W: target normalized frequency.
        comm: must be a one-rank communicator (each evaluation group holds its own copy).
        cache: mesh cache folder; the precomputation is cached there too.
        e_star: minimum solid width in units of a.
        segments_per_pixel: boundary segments per pixel side (k in n = k N).
        q_smooth: evaluate at the complex frequency omega (1 - i / (2 Q_s)) instead of
            omega (a Lorentzian average of width omega / Q_s: the adjoint optimizer's
            regularisation near a resonance); the normalization E_ref stays real.
        condense: False builds the exterior only, for :meth:`glued_device` (the optimizer's
            model of a design, as ``converge.py`` and the reproduction test solve it): no
            condensation is computed or read, and :meth:`evaluate` refuses.
    """

    def __init__(self, cfg: DeviceConfig, polarization: str, W: float, *, comm=None,
                 cache=None, e_star: float = 1 / 30, segments_per_pixel: int = 1,
                 port: str = "", goal: str = "drop", q_smooth: float | None = None,
                 condense: bool = True):
        super().__init__(cfg, polarization, W, e_star=e_star, port=port, goal=goal)
        from mpi4py import MPI

        from pncdolfinx.meshing import cache_dir

        self.comm = comm or MPI.COMM_SELF
        if self.comm.size != 1:
            raise ParameterError("the condensed evaluator runs on one rank per evaluation "
                                 "group (Optimization.ranks_per_group = 1)")
        self.mesh_cache = cache
        self.omega = float(omega_hat_from_W(W))
        self.q_smooth = q_smooth
        if q_smooth is not None:  # the objective at omega (1 - i / (2 Q_s))
            if not (np.isfinite(q_smooth) and q_smooth > 0):
                raise ParameterError(f"q_smooth = {q_smooth!r} must lie in (0, inf)")
            self.omega = self.omega * (1 - 0.5j / q_smooth)
        self.N = cfg.cavity.N
        self.n_seg = int(segments_per_pixel) * self.N
        t0 = time.perf_counter()
        self.E_ref = reference_energy(cfg, polarization, W, comm=self.comm, cache=cache)
        self._build_exterior()
        self.scratch = tempfile.mkdtemp(prefix="pnc-cavities-")  # (the gmsh cavity meshes)
        self.condensed = bool(condense)
        if not self.condensed:  # the exterior is kept assembled, for the glued device
            self.precompute_info = {"cached": False, "condensed": False,
                                    "seconds": time.perf_counter() - t0}
            return
        folder = cache_dir(cache)
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"condensed-{self._key()}.npz"
        if path.exists() and self._load(path):
            self.precompute_info = {"cached": True}
        else:
            self._precompute()
            self._save(path)
            self.precompute_info = {"cached": False,
                                    "factorization": self.precompute_factorization}
        self.precompute_info["seconds"] = time.perf_counter() - t0
        # the evaluations need the condensation only: the exterior's K and M (1.5 GB each on
        # the in-plane locally resonant device, and a GA stage holds three evaluators a
        # rank) are assembled again when a glued solve asks for them
        self.ext.free_operators()

    def evaluate(self, design) -> Evaluation:
        """Fitness of a design (:meth:`Evaluator.evaluate`); refused without condensation."""
        if not self.condensed:  # (raised here: a failing _solve is a penalized candidate)
            raise RuntimeError("this evaluator was built without its condensation "
                               "(condense=False): it glues devices, it does not score designs")
        return super().evaluate(design)

    # ------------------------------------------------------------------ exterior
    def _build_exterior(self) -> None:
        from pncdolfinx.spectrum import harmonic_problem

        # the empty cell at the boundary's own resolution: the exterior's mesh (its sizing
        # near the cell) depends on the segments only, not on the design's N, so the stages
        # of a GA that share the segments share the exterior
        n = self.n_seg
        empty = replace(self.cfg, cavity=replace(self.cfg.cavity, N=n, design=np.zeros((n, n))))
        self.ext_layout = replace(device_layout(empty), boundary_segments=self.n_seg)
        name = design_cell(self.cfg)
        self.cell = next(c for c in self.ext_layout.cavities if c.name == name)
        self.ext = harmonic_problem(self.cfg, self.ext_layout, self.polarization,
                                    comm=self.comm, cache=self.mesh_cache)
        coords, self.bs = _scalar_dofs(self.ext.V)
        gamma = np.flatnonzero(_boundary_mask(coords, self.cell.rect))
        self.gamma = gamma
        self.gamma_coords = coords[gamma]
        self.gamma_comp = gamma % self.bs
        self.n_ext = len(coords)
        self.monitor, self.B_E, self.B_out, self.S_area = self._monitors()

    def _monitors(self):
        """Dofs the outputs need, and their sesquilinear forms restricted to them."""
        import dolfinx.fem
        import dolfinx.fem.petsc
        import ufl

        from pncdolfinx.physics.elastic import traction

        hp, dm = self.ext, self.ext.dm
        u, v = ufl.TrialFunction(hp.V), ufl.TestFunction(hp.V)
        t = traction(u, self.polarization, hp.lam, self.port.normal)
        bf = ufl.inner(t, v)  # b(u, v) = (sigma n)(u) . conj(v): <P>.n = -(w/2) Im b(u, u)
        dx = dm.measure("dx")(dm.cell_groups[self.port.region])
        dS = dm.measure("dS")(dm.facet_groups[self.port.line])
        B_E = _to_scipy(_assembled(bf * dx))
        B_out = _to_scipy(_assembled(ufl.avg(bf) * dS))
        one = dolfinx.fem.Constant(dm.mesh, dolfinx.default_scalar_type(1.0))
        area = float(np.real(dolfinx.fem.assemble_scalar(jitcache.form(one * dx))))
        rows = np.unique(np.concatenate([sp.find(B_E)[0], sp.find(B_E)[1],
                                         sp.find(B_out)[0], sp.find(B_out)[1]]))
        if np.intersect1d(rows, self.gamma).size:
            raise ParameterError(f"the objective's Sigma region or flux line ({self.port.region}"
                                 f", {self.port.line}) touches the cavity cell: the condensed "
                                 "evaluator needs them apart")
        return rows, B_E[rows][:, rows], B_out[rows][:, rows], area

    def _key(self) -> str:
        return model_key(self.ext_layout, self.port, self.cfg, self.polarization, self.W,
                         format=_PRECOMPUTE_FORMAT,
                         **({"q_smooth": self.q_smooth} if self.q_smooth else {}))

    def _precompute(self, chunk: int = 64, block_bytes: float = 2.5e8) -> None:
        """S, g and the monitors' responses from one factorization of A_II.

        The exterior operator is complex symmetric (PML included), so A_II is factored as
        L D L^T (checked; LU otherwise). The Gamma columns are solved ``chunk`` at a time,
        fewer when a dense block of right-hand sides would exceed ``block_bytes``: on the
        paper's in-plane exterior (1e6 dofs) blocks of 64 took about 3 GB, and the set-up
        peaked at 8.7 GB a rank, 5.0 GB with these blocks (``pnc optimize`` of Fig. 10).
        """
        from petsc4py import PETSc

        from pncdolfinx.solvers.lu import is_symmetric

        A = _to_scipy(self.ext.operator(self.omega)).tocsr()
        b = self.ext.b.array.copy()
        interior = np.setdiff1d(np.arange(self.n_ext), self.gamma)
        A_IG = A[interior][:, self.gamma].tocsc()
        A_GI = A[self.gamma][:, interior].tocsr()
        A_GG = A[self.gamma][:, self.gamma].toarray()
        A_II = A[interior][:, interior].tocsr()
        del A  # the full operator: only its blocks are needed from here
        symmetric = is_symmetric(A_II)  # the matrix MUMPS factors
        M, ksp = _mumps_lu(A_II, symmetric=symmetric)
        del A_II  # MUMPS holds its own copy
        self.precompute_factorization = "LDL^T" if symmetric else "LU"
        pos = np.full(self.n_ext, -1)
        pos[interior] = np.arange(len(interior))
        mon_i = pos[self.monitor]
        x, rhs = M.createVecRight(), M.createVecLeft()
        rhs.array[:] = b[interior]
        ksp.solve(rhs, x)
        u0 = x.array.copy()
        nG = len(self.gamma)
        chunk = max(1, min(chunk, int(block_bytes // (16 * max(len(interior), 1)))))
        X_mon = np.zeros((len(self.monitor), nG), dtype=complex)
        AGI_X = np.zeros((nG, nG), dtype=complex)
        for start in range(0, nG, chunk):
            cols = slice(start, min(start + chunk, nG))
            Bd = A_IG[:, cols].toarray(order="F")
            Bm = PETSc.Mat().createDense(Bd.shape, array=Bd, comm=PETSc.COMM_SELF)
            Xm = PETSc.Mat().createDense(Bd.shape, comm=PETSc.COMM_SELF)
            Xm.setUp()
            ksp.matSolve(Bm, Xm)
            Xd = Xm.getDenseArray()
            X_mon[:, cols] = Xd[mon_i]
            AGI_X[:, cols] = A_GI @ Xd
            Bm.destroy()
            Xm.destroy()
        self.S = A_GG - AGI_X
        self.g = b[self.gamma] - A_GI @ u0
        self.u0_mon = u0[mon_i]
        self.X_mon = X_mon
        ksp.destroy()
        M.destroy()

    _ARRAYS = ("S", "g", "u0_mon", "X_mon")

    def _checksum(self, arrays) -> str:
        h = hashlib.sha256()
        for a in arrays:
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()

    def _save(self, path: Path) -> None:
        """Write the precomputation atomically (:mod:`pncdolfinx.atomic`).

        Evaluation groups of one run may compute the same entry at once; each writes its
        own temporary file and renames it, so the last rename wins with a complete file.
        """
        from pncdolfinx.atomic import write_npz

        arrays = [getattr(self, k) for k in self._ARRAYS]
        write_npz(path, **dict(zip(self._ARRAYS, arrays, strict=True)),
                  checksum=self._checksum(arrays))

    def _load(self, path: Path) -> bool:
        """Read a cached precomputation; False (and a warning) when it is corrupt."""
        import warnings
        import zipfile

        try:
            with np.load(path, allow_pickle=False) as d:
                arrays = [d[k] for k in self._ARRAYS]
                ok = str(d["checksum"]) == self._checksum(arrays)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
            ok, arrays = False, str(e)
        if not ok:
            warnings.warn(f"condensed cache {path} is corrupt or incomplete; rebuilding it",
                          stacklevel=3)
            return False
        self.S, self.g, self.u0_mon, self.X_mon = arrays
        return True

    # ------------------------------------------------------------------ candidates
    def _cavity_system(self, design: np.ndarray):
        """Cavity operator, its boundary dofs' positions in Gamma, and its interior dofs."""
        K, Mm, bnd, match, inner, _ = self._cavity_matrices(design)
        return (K - self.omega**2 * Mm).tocsr(), bnd, match, inner

    def _cavity_matrices(self, design: np.ndarray):
        """Cavity K and M (scipy), boundary dofs, their Gamma positions, interior dofs, V."""
        import dolfinx.fem
        import ufl

        from pncdolfinx.geometry.layouts import CavityCell, cavity_cell_alone
        from pncdolfinx.meshing import create_mesh
        from pncdolfinx.physics.elastic import inplane_forms, sh_forms

        cell = CavityCell("cavity", self.cell.x0, self.cell.y0, design)
        dm = create_mesh(cavity_cell_alone(cell, self.n_seg), self.cfg.resolution, self.comm,
                         cache=self.scratch)
        Path(dm.path).unlink(missing_ok=True)
        Path(dm.path).with_suffix(".json").unlink(missing_ok=True)
        shape = () if self.polarization == "sh" else (2,)
        V = dolfinx.fem.functionspace(dm.mesh, ("Lagrange", self.cfg.resolution.degree, shape))
        u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
        dx = ufl.dx(domain=dm.mesh)
        if self.polarization == "sh":
            k, m = sh_forms(u, v, 1.0, 1.0, dx)
        else:
            k, m = inplane_forms(u, v, self.cfg.material.lam_hat, 1.0, 1.0, dx)
        K = dolfinx.fem.assemble_matrix(jitcache.form(k)).to_scipy()
        Mm = dolfinx.fem.assemble_matrix(jitcache.form(m)).to_scipy()
        coords, bs = _scalar_dofs(V)
        bnd, match, inner = self._match_gamma(coords, bs)
        return K.tocsr(), Mm.tocsr(), bnd, match, inner, V

    def _match_gamma(self, coords: np.ndarray, bs: int):
        """A cavity mesh's boundary dofs, their positions in Gamma, and its interior dofs."""
        bnd = np.flatnonzero(_boundary_mask(coords, self.cell.rect))
        tree = cKDTree(self.gamma_coords)
        # match node by coordinates, then component
        dist, idx = tree.query(coords[bnd], k=bs)
        idx = np.atleast_2d(idx.reshape(len(bnd), -1))
        dist = np.atleast_2d(dist.reshape(len(bnd), -1))
        comp = bnd % bs
        match = np.full(len(bnd), -1)
        for j in range(idx.shape[1]):
            ok = (dist[:, j] < 1e-9) & (self.gamma_comp[idx[:, j]] == comp) & (match < 0)
            match[ok] = idx[ok, j]
        if (match < 0).any():
            raise RuntimeError("the cavity mesh does not conform to the exterior on the cell "
                               "boundary")
        inner = np.setdiff1d(np.arange(len(coords)), bnd)
        return bnd, match, inner

    def _solve(self, design: np.ndarray, key: str) -> Evaluation:
        t0 = time.perf_counter()
        A, bnd, match, inner = self._cavity_system(design)
        t1 = time.perf_counter()
        nG = len(self.gamma)
        P = sp.csr_matrix((np.ones(len(bnd)), (np.arange(len(bnd)), match)),
                          shape=(len(bnd), nG))
        A_CC = A[inner][:, inner]
        A_CB = A[inner][:, bnd] @ P
        A_BB = P.T @ A[bnd][:, bnd] @ P
        if getattr(self, "_S_sparse", None) is None:
            self._S_sparse = sp.csr_matrix(self.S)  # converted once, reused per candidate
        system = sp.bmat([[A_CC, A_CB], [A_CB.T, A_BB + self._S_sparse]], format="csr")
        rhs = np.concatenate([np.zeros(len(inner), dtype=complex), self.g])
        u_G = _mumps_solve(system, rhs)[len(inner):]  # the dense S block is MUMPS's root front
        t2 = time.perf_counter()
        E, phi_out = self._outputs(self.u0_mon - self.X_mon @ u_G)
        return Evaluation(self.fitness(E), True, E=E, key=key,
                          seconds={"mesh_assemble": t1 - t0, "solve": t2 - t1,
                                   "phi_out": phi_out})

    def _outputs(self, u_mon: np.ndarray) -> tuple[float, float]:
        """E (Sigma_out mean flux) and the Gamma_out line flux from the monitor dofs."""
        w = np.real(self.omega)  # a complex omega (smoothed objective) keeps the real form
        e = -0.5 * w * np.imag(np.conj(u_mon) @ (self.B_E @ u_mon)) / self.S_area
        p = -0.5 * w * np.imag(np.conj(u_mon) @ (self.B_out @ u_mon))
        return float(e), float(p)

    # ------------------------------------------------------------------ checks
    def glued_solve(self, design: np.ndarray) -> tuple[float, float]:
        """E and Phi_out from a direct solve of the exterior glued to the cavity mesh."""
        A_c, bnd, match, inner = self._cavity_system(design)
        glue = _Glue(self, bnd, match, inner)
        A = glue.matrix(_to_scipy(self.ext.operator(self.omega)), A_c)
        u = _mumps_solve(A, glue.rhs(self.ext.b.array))
        return self._outputs(u[self.monitor])

    def glued_device(self, design: np.ndarray, *, reference: bool = True) -> GluedDevice:
        """The device with this cavity on the optimizer's own mesh, for spectra."""
        return GluedDevice(self, design, reference=reference)


class _Glue:
    """Index map of the exterior mesh glued to a cavity mesh (shared Gamma dofs).

    Glued unknowns: the exterior's dofs first (same order), then the cavity's interior.
    """

    def __init__(self, ev: CondensedEvaluator, bnd, match, inner):
        self.n_e, self.n_c = ev.n_ext, len(inner)
        self.where = np.empty(len(bnd) + len(inner), dtype=int)
        self.where[bnd] = ev.gamma[match]  # a cavity boundary dof is an exterior Gamma dof
        self.where[inner] = self.n_e + np.arange(self.n_c)

    @property
    def size(self) -> int:
        return self.n_e + self.n_c

    def matrix(self, A_ext: sp.spmatrix, A_cav: sp.spmatrix) -> sp.csr_matrix:
        """Glued operator: exterior and cavity matrices summed on the shared dofs."""
        Ac, Ae = A_cav.tocoo(), A_ext.tocoo()
        rows = np.concatenate([Ae.row, self.where[Ac.row]])
        cols = np.concatenate([Ae.col, self.where[Ac.col]])
        return sp.csr_matrix((np.concatenate([Ae.data, Ac.data]), (rows, cols)),
                             shape=(self.size, self.size))

    def rhs(self, b_ext: np.ndarray) -> np.ndarray:
        """Glued load: the exterior's (the source lies outside the cavity)."""
        return np.concatenate([b_ext, np.zeros(self.n_c, dtype=complex)])

    def cavity_values(self, u: np.ndarray) -> np.ndarray:
        """The cavity mesh's dof values of a glued solution."""
        return u[self.where]


class GluedDevice:
    """A candidate on the optimizer's own discretization, swept in frequency.

    The condensed evaluator scores a design on the exterior mesh glued to the cavity mesh
    (:meth:`CondensedEvaluator.glued_solve` equals its condensed answer to round-off). A
    resonance of Q ~ 1e5 is narrower than the discretization error of its frequency, so a
    remeshed model of the same design puts the resonance elsewhere by many linewidths; the
    optimized design's spectrum is only meaningful on this same mesh. This class offers what
    :func:`pncdolfinx.spectrum.compute_spectrum` needs of a model (``comm``, ``dofs``,
    ``evaluate(W)``): per frequency one serial MUMPS solve of the glued system (and of the
    reference device when ``reference``).

    Args:
        evaluator: the condensed evaluator the design was optimized with.
        design: the filtered N x N design (1 = solid).
        reference: also solve the reference device (normal lattice cell) for T.
    """

    def __init__(self, evaluator: CondensedEvaluator, design: np.ndarray, *,
                 reference: bool = True):
        from pncdolfinx.spectrum import reference_problem

        ev = self.ev = evaluator
        self.design = np.asarray(design)
        self.comm = ev.comm
        self.K_c, self.M_c, bnd, match, inner, self.V_c = ev._cavity_matrices(
            np.asarray(design))
        self.glue = _Glue(ev, bnd, match, inner)
        # the glued K and M, kept as one CSR pattern and two value arrays: on the in-plane
        # locally resonant device (2.4e6 dofs) each whole-device matrix copy is ~1.5 GB
        K, M = (self.glue.matrix(_to_scipy(A_e), A_c) for A_e, A_c in
                ((ev.ext.K, self.K_c), (ev.ext.M, self.M_c)))
        pattern = (abs(K) + abs(M)).tocsr()
        pattern.sort_indices()
        self._kd, self._md = (_on_pattern(A, pattern) for A in (K, M))
        del K, M
        ev.ext.free_operators()  # (assembled again for the evaluator when it needs them)
        self._indptr, self._indices = pattern.indptr, pattern.indices
        del pattern
        self._lu = None
        self.reference = None
        if reference:
            self.reference = reference_problem(ev.cfg, ev.polarization, comm=self.comm,
                                               cache=ev.mesh_cache)

    def free(self) -> None:
        """Free the sweep's factors and the reference's matrices (the next solve refactors)."""
        if self._lu is not None:
            self._lu.destroy()
            self._lu = None
        if self.reference is not None:
            self.reference.free_operators()

    @property
    def dofs(self) -> int:
        """Unknowns of the glued system."""
        return self.glue.size

    def _petsc(self, data: np.ndarray):
        """A serial PETSc matrix of the glued pattern with these values."""
        from pncdolfinx.solvers.lu import scipy_to_petsc

        n = self.glue.size
        return scipy_to_petsc(sp.csr_matrix((data, self._indices, self._indptr), shape=(n, n)))

    def solve(self, omega: float) -> np.ndarray:
        """Glued solution at omega (exterior dofs first, then the cavity interior).

        K - omega^2 M keeps one pattern across a sweep and is complex symmetric: MUMPS
        analyses it once and factors it as L D L^T at every frequency.
        """
        if self._lu is None:
            from pncdolfinx.solvers.lu import PatternLU

            self._lu = PatternLU(self._indptr, self._indices, symmetric=True, amd=False)
        self._lu.factor(self._kd - omega**2 * self._md)
        return self._lu.solve(self.glue.rhs(self.ev.ext.b.array))

    def modes(self, W_target: float, *, nev: int = 4, window: float = 0.02) -> list:
        """Complex-frequency modes of the glued system near W (serial SLEPc, MUMPS).

        The same eigenproblem K x = omega^2 M x as
        :func:`pncdolfinx.solvers.modes.complex_modes` on this discretization; a mode's
        ``fraction`` is its share of int |u|^2 (physical region) in the cavity cell, and
        its field is ``(exterior, cavity)`` as :attr:`last_field`.
        """
        import dolfinx.fem

        from pncdolfinx.solvers.modes import _energy, eigenpairs, make_mode, rank_modes

        if self._lu is not None:  # the sweep's factors: not beside the eigensolve's
            self._lu.destroy()
            self._lu = None
        K, M = self._petsc(self._kd), self._petsc(self._md)
        ext = self.ev.ext
        physical = [g for g in ext.dm.cell_groups if not g.startswith("pml_")]
        modes = []
        try:
            pairs = eigenpairs(K, M, self.comm, W_target, nev=nev, symmetric=True)
        finally:
            K.destroy()
            M.destroy()
        for omega, x in pairs:
            f = dolfinx.fem.Function(ext.V, name="mode")
            f.x.array[:] = x[: self.glue.n_e]
            u_c = self.glue.cavity_values(x)
            e_cav = float(np.real(np.conj(u_c) @ (self.M_c @ u_c)))
            total = e_cav + _energy(ext, f, physical)
            peak = float(np.max(np.abs(x)))
            f.x.array[:] /= peak
            fc = dolfinx.fem.Function(self.V_c, name="mode")
            fc.x.array[:] = u_c / peak
            modes.append(make_mode(omega, e_cav / total if total > 0 else 0.0, (f, fc)))
        cfg = self.ev.cfg  # (the layout's cell holds the design: its solid pixels are sampled)
        layout = device_layout(replace(cfg, cavity=replace(cfg.cavity, design=self.design)))
        return rank_modes(with_parity(modes, layout, self.ev.polarization, piece=1),
                          W_target, window)

    def evaluate(self, W: float) -> dict[str, float]:
        """The same quantities as :meth:`pncdolfinx.spectrum.DeviceModel.evaluate`."""
        import dolfinx.fem

        from pncdolfinx.geometry.devices import family_of
        from pncdolfinx.spectrum import measure

        om = float(omega_hat_from_W(W))
        u = self.solve(om)
        f = dolfinx.fem.Function(self.ev.ext.V, name="u")
        f.x.array[:] = u[: self.glue.n_e]
        out = {"W": float(W)}
        out.update(measure(self.ev.ext, f, om, ""))
        u_c = self.glue.cavity_values(u)
        out["cavity_energy"] = float(np.real(np.conj(u_c) @ (self.M_c @ u_c)))
        if self.reference is not None:
            out.update(measure(self.reference, self.reference.solve(om), om, "_ref",
                               output=family_of(self.ev.cfg).norm_port))
            # its factors are not kept beside the glued system's to the next frequency (on
            # the in-plane locally resonant device they are several GB each)
            self.reference.free_factors()
        fc = dolfinx.fem.Function(self.V_c, name="u")
        fc.x.array[:] = u_c
        pixels = getattr(self.ev, "pixels", None)
        if pixels is not None:  # the pixel mesh: its void pixels are vacuum, not solid
            fc = pixels.solid_piece(fc, self.ev.weights(self.design))
        self.last_field = (f, fc)  # exterior and cavity pieces of the glued field
        return out


def _on_pattern(A: sp.csr_matrix, pattern: sp.csr_matrix) -> np.ndarray:
    """The values of A on a CSR pattern that holds A's (zeros elsewhere)."""
    A = A.tocsr()
    A.sum_duplicates()
    n = pattern.shape[1]
    rows = np.repeat(np.arange(pattern.shape[0]), np.diff(pattern.indptr))
    keys = rows.astype(np.int64) * n + pattern.indices
    a_rows = np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))
    where = np.searchsorted(keys, a_rows.astype(np.int64) * n + A.indices)
    out = np.zeros(len(keys), dtype=complex)
    out[where] = A.data
    return out


def _assembled(form):
    import dolfinx.fem
    import dolfinx.fem.petsc

    A = dolfinx.fem.petsc.assemble_matrix(jitcache.form(form))
    A.assemble()
    return A
