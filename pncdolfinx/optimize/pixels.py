"""Pixel-exact cavity operators: the design cell meshed once, candidates summed from pixels.

A pixel design needs no remeshing. The union of the solid pixels of an M x M design is a
union of grid squares, so a structured mesh of the cell in which every pixel is split into
the same two triangles resolves every design exactly. Each pixel's element matrices
(K_p, M_p) are computed once; a candidate's cavity operator is the sum over its pixels,
weighted by the material of each (1 solid, 0 void; anything between for the density
optimizer):

    K(w) = sum_p w_K[p] K_p,    M(w) = sum_p w_M[p] M_p.

Interior dofs that no solid pixel touches are decoupled by the equation u = 0 (a one on
the diagonal of K): they carry no field, void pixels are free boundary, and the assembled
system keeps one sparsity pattern for every candidate.

The two triangles of a pixel share its diagonal, which alternates from pixel to pixel like
a checkerboard, so the mesh has the cell's full square symmetry (for even M) and a design
with the 1/8 symmetry of the GA has a field with it too. The sides of the cell carry M
equal segments: the exterior mesh of :class:`~pncdolfinx.optimize.condensed.CondensedEvaluator`
with ``boundary_segments = M`` conforms to it node for node.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from pncdolfinx import jitcache
from pncdolfinx.optimize.condensed import CondensedEvaluator
from pncdolfinx.optimize.evaluate import Evaluation
from pncdolfinx.optimize.nested import GridCondensation
from pncdolfinx.params import DeviceConfig, ParameterError
from pncdolfinx.solvers.dense import MirrorSplit, solve_refined
from pncdolfinx.solvers.lu import PatternLU

__all__ = ["PixelCell", "PixelEvaluator", "upsample"]


def upsample(design: np.ndarray, M: int) -> np.ndarray:
    """An N x N design (or density) on the M x M grid: each pixel a block of (M/N)^2."""
    design = np.asarray(design)
    N = design.shape[0]
    if M % N:
        raise ValueError(f"a {N} x {N} design does not divide the {M} x {M} pixel grid")
    r = M // N
    return np.kron(design, np.ones((r, r), dtype=design.dtype)) if r > 1 else design


class PixelCell:
    """Structured mesh of a design cell and the element matrices of its pixels.

    Args:
        rect: the cell's rectangle (:class:`~pncdolfinx.geometry.layouts.Rect`).
        M: pixels per side (even).
        polarization: ``"sh"`` (scalar u_z) or ``"inplane"`` (u_x, u_y).
        degree: Lagrange degree of the displacement.
        lam_hat: lambda / mu of the solid (in-plane only).
        geometry_order: 1 or 2 (straight cells either way; 2 matches the gmsh meshes, so
            fields of degree 2 can be written to XDMF).

    Attributes:
        V: the DOLFINx function space on the structured mesh.
        coords: coordinates of every scalar dof (node-major, component-minor).
        bs: components per node.
        pixel_dofs: ``(M*M, n_loc)`` scalar dofs of each pixel in one canonical local
            order; pixel ``p = row * M + col``, row 0 at the bottom (the design's order).
        kind: ``(M*M,)`` 0 or 1, the pixel's diagonal.
        K_loc, M_loc: ``(2, n_loc, n_loc)`` the pixel matrices of either kind (the same
            for every pixel of a kind: the mesh is translation invariant).
    """

    def __init__(self, rect, M: int, *, polarization: str, degree: int = 2,
                 lam_hat: float = 1.0, geometry_order: int = 2):
        import basix.ufl
        import dolfinx.fem
        import dolfinx.mesh
        import ufl
        from mpi4py import MPI

        from pncdolfinx.physics.elastic import inplane_forms, sh_forms

        if M < 2 or M % 2:
            raise ValueError(f"the pixel grid needs an even M >= 2, got {M}")
        self.rect, self.M, self.polarization = rect, int(M), polarization
        h = (rect.x1 - rect.x0) / M
        self.h = h
        j, i = np.meshgrid(np.arange(M + 1), np.arange(M + 1))
        x = np.column_stack([rect.x0 + j.ravel() * h, rect.y0 + i.ravel() * h])
        vid = lambda r, c: r * (M + 1) + c  # noqa: E731
        cells = []
        for r in range(M):
            for c in range(M):
                v00, v10, v01, v11 = vid(r, c), vid(r, c + 1), vid(r + 1, c), vid(r + 1, c + 1)
                if (r + c) % 2 == 0:  # diagonal "/"
                    cells += [(v00, v10, v11), (v00, v11, v01)]
                else:  # diagonal "\"
                    cells += [(v00, v10, v01), (v10, v11, v01)]
        cells = np.array(cells, dtype=np.int64)
        if geometry_order == 2:  # straight triangles with mid-edge nodes, like gmsh's
            edges = np.concatenate([cells[:, [1, 2]], cells[:, [0, 2]], cells[:, [0, 1]]])
            edges.sort(axis=1)
            uniq, inv = np.unique(edges, axis=0, return_inverse=True)
            x = np.concatenate([x, 0.5 * (x[uniq[:, 0]] + x[uniq[:, 1]])])
            mids = len(j.ravel()) + inv.reshape(3, -1).T
            cells = np.concatenate([cells, mids], axis=1)
        elif geometry_order != 1:
            raise ValueError(f"geometry_order must be 1 or 2, got {geometry_order}")
        coord_el = basix.ufl.element("Lagrange", "triangle", geometry_order, shape=(2,))
        mesh = dolfinx.mesh.create_mesh(MPI.COMM_SELF, cells, ufl.Mesh(coord_el), x)
        self.mesh = mesh
        shape = () if polarization == "sh" else (2,)
        V = dolfinx.fem.functionspace(mesh, ("Lagrange", degree, shape))
        self.V = V
        bs = V.dofmap.index_map_bs
        self.bs = bs
        node_xy = V.tabulate_dof_coordinates()[:, :2]
        self.coords = np.repeat(node_xy, bs, axis=0)
        self.n_dofs = len(self.coords)
        # cells of each pixel, from their midpoints (DOLFINx reorders the cells)
        tdim = mesh.topology.dim
        n_cells = mesh.topology.index_map(tdim).size_local
        mid = dolfinx.mesh.compute_midpoints(mesh, tdim, np.arange(n_cells, dtype=np.int32))
        col = np.floor((mid[:, 0] - rect.x0) / h).astype(int)
        row = np.floor((mid[:, 1] - rect.y0) / h).astype(int)
        pix = row * M + col
        self.cell_pixel = pix  # the pixel of every cell
        self.kind = ((np.arange(M * M) // M + np.arange(M * M) % M) % 2).astype(np.int8)
        order = np.argsort(pix, kind="stable")
        if not np.array_equal(np.bincount(pix, minlength=M * M), np.full(M * M, 2)):
            raise RuntimeError("the structured cell mesh lost a triangle of a pixel")
        dofmap = V.dofmap.list
        nodes = dofmap[order].reshape(M * M, -1)  # both triangles' nodes, per pixel
        comp = np.arange(bs)
        pixel_dofs = []
        origin = np.column_stack([rect.x0 + (np.arange(M * M) % M) * h,
                                  rect.y0 + (np.arange(M * M) // M) * h])
        for p in range(M * M):
            nd = np.unique(nodes[p])
            rel = np.rint((node_xy[nd] - origin[p]) / h * 2 * degree)
            nd = nd[np.lexsort((rel[:, 0], rel[:, 1]))]  # by y, then x: canonical
            pixel_dofs.append((nd[:, None] * bs + comp[None, :]).ravel())
        self.pixel_dofs = np.array(pixel_dofs)
        self.n_loc = self.pixel_dofs.shape[1]
        # the element matrices of one pixel of each kind, from a DG0 indicator
        Q = dolfinx.fem.functionspace(mesh, ("DG", 0))
        chi = dolfinx.fem.Function(Q)
        u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
        dx = ufl.dx(domain=mesh)
        if polarization == "sh":
            k, m = sh_forms(u, v, 1.0, 1.0, dx)
        else:
            k, m = inplane_forms(u, v, lam_hat, 1.0, 1.0, dx)
        k_form, m_form = (jitcache.form(chi * f.integrals()[0].integrand() * dx)
                          for f in (k, m))
        self._k_form, self._m_form, self._chi = k_form, m_form, chi
        self._cells_of_pixel = order.reshape(M * M, 2)
        self.K_loc = np.zeros((2, self.n_loc, self.n_loc))
        self.M_loc = np.zeros((2, self.n_loc, self.n_loc))
        for kd, p in ((0, 0), (1, 1)):  # pixel (0, 0) is "/", pixel (0, 1) is "\"
            w = np.zeros(M * M)
            w[p] = 1.0
            Kf, Mf = self.assemble_dolfinx(w, w)
            dofs = self.pixel_dofs[p]
            self.K_loc[kd] = np.real(Kf[dofs][:, dofs].toarray())
            self.M_loc[kd] = np.real(Mf[dofs][:, dofs].toarray())
        # scatter of pixel weights into the values of the fixed CSR pattern
        rows = np.repeat(self.pixel_dofs, self.n_loc, axis=1).ravel()
        cols = np.tile(self.pixel_dofs, (1, self.n_loc)).ravel()
        key = rows.astype(np.int64) * self.n_dofs + cols
        keys, self._slot = np.unique(key, return_inverse=True)
        self.pattern = sp.csr_matrix((np.ones(len(keys)), (keys // self.n_dofs,
                                                           keys % self.n_dofs)),
                                     shape=(self.n_dofs, self.n_dofs))
        pix_of_entry = np.repeat(np.arange(M * M), self.n_loc**2)
        kval = self.K_loc[self.kind].reshape(M * M, -1).ravel()
        mval = self.M_loc[self.kind].reshape(M * M, -1).ravel()
        shape = (len(keys), M * M)
        self._GK = sp.csr_matrix((kval, (self._slot, pix_of_entry)), shape=shape)
        self._GM = sp.csr_matrix((mval, (self._slot, pix_of_entry)), shape=shape)
        self._touch = sp.csr_matrix((np.ones(self.pixel_dofs.size),
                                     (self.pixel_dofs.ravel(), np.repeat(np.arange(M * M),
                                                                         self.n_loc))),
                                    shape=(self.n_dofs, M * M))
        self._sides = self.boundary()
        self.pattern.sort_indices()
        if self.pattern.nnz != len(keys):
            raise RuntimeError("the pixel pattern lost entries")
        # every dof is touched by some pixel, so its diagonal is in the pattern
        r = np.arange(self.n_dofs, dtype=np.int64)
        self._diag_slot = np.searchsorted(keys, r * self.n_dofs + r)

    # ------------------------------------------------------------------ assembly
    def solid_piece(self, f, w: np.ndarray):
        """``f`` restricted to the solid pixels (``w`` > 1/2), for pictures and files.

        On the whole structured mesh the void pixels carry u = 0, which a picture would
        draw as solid at rest; on the solid pixels' submesh they are vacuum, as in the
        gmsh meshes. Returns ``f`` itself when every pixel is solid.
        """
        import dolfinx.fem
        import dolfinx.mesh

        solid = np.asarray(w).ravel()[self.cell_pixel] > 0.5
        if solid.all():
            return f
        cells = np.flatnonzero(solid).astype(np.int32)
        sub, cell_map, _, _ = dolfinx.mesh.create_submesh(self.mesh, self.mesh.topology.dim,
                                                          cells)
        g = dolfinx.fem.Function(dolfinx.fem.functionspace(sub, f.function_space.ufl_element()),
                                 name=f.name)
        own = np.arange(len(cells), dtype=np.int32)
        g.interpolate(f, cells0=cell_map.sub_topology_to_topology(own, False), cells1=own)
        return g

    def untouched(self, w: np.ndarray) -> np.ndarray:
        """Interior dofs that no pixel of nonzero weight touches.

        Dofs on the cell's sides are never decoupled: they are shared with the exterior.
        """
        out = (self._touch @ (np.asarray(w, dtype=float) != 0)) == 0
        out[self._sides] = False
        return out

    def values(self, wk: np.ndarray, wm: np.ndarray, omega: float) -> np.ndarray:
        """The values of K(wk) - omega^2 M(wm) on :attr:`pattern` (u = 0 where untouched)."""
        data = self._GK @ np.asarray(wk, dtype=float) - omega**2 * (
            self._GM @ np.asarray(wm, dtype=float))
        data = data.astype(complex)
        data[self._diag_slot[self.untouched(np.maximum(np.abs(wk), np.abs(wm)))]] += 1.0
        return data

    def matrices(self, wk: np.ndarray, wm: np.ndarray | None = None):
        """K(wk) and M(wm) as scipy CSR on :attr:`pattern` (K = 1 on untouched diagonals).

        Args:
            wk: stiffness weight of every pixel (``M*M``, design order).
            wm: mass weight (default ``wk``).
        """
        wm = wk if wm is None else wm
        K = self.pattern.copy()
        K.data = self._GK @ np.asarray(wk, dtype=float)
        K.data[self._diag_slot[self.untouched(np.maximum(np.abs(wk), np.abs(wm)))]] += 1.0
        Mm = self.pattern.copy()
        Mm.data = self._GM @ np.asarray(wm, dtype=float)
        return K, Mm

    def assemble_dolfinx(self, wk: np.ndarray, wm: np.ndarray):
        """K(wk) and M(wm) assembled by DOLFINx with a DG0 weight (the independent check)."""
        import dolfinx.fem

        out = []
        for form, w in ((self._k_form, wk), (self._m_form, wm)):
            cell_w = np.zeros(2 * self.M * self.M)
            cell_w[self._cells_of_pixel[:, 0]] = w
            cell_w[self._cells_of_pixel[:, 1]] = w
            self._chi.x.array[:] = cell_w
            out.append(dolfinx.fem.assemble_matrix(form).to_scipy().tocsr())
        return out[0], out[1]

    def boundary(self, tol: float = 1e-9) -> np.ndarray:
        """Dofs on the cell's sides."""
        x, y = self.coords[:, 0], self.coords[:, 1]
        r = self.rect
        return np.flatnonzero((np.abs(x - r.x0) < tol) | (np.abs(x - r.x1) < tol)
                              | (np.abs(y - r.y0) < tol) | (np.abs(y - r.y1) < tol))

    def gradient_terms(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per pixel a_p^T K_p b_p and a_p^T M_p b_p (the derivatives' building blocks).

        ``a`` and ``b`` are vectors over the cell's dofs (not conjugated: the operators are
        complex-symmetric).
        """
        A, B = a[self.pixel_dofs], b[self.pixel_dofs]
        tk = np.einsum("pi,pij,pj->p", A, self.K_loc[self.kind], B)
        tm = np.einsum("pi,pij,pj->p", A, self.M_loc[self.kind], B)
        return tk, tm


class PixelEvaluator(CondensedEvaluator):
    """The condensed evaluator with candidates assembled from pixel matrices (no meshing).

    The exterior is condensed onto the cell boundary exactly as in
    :class:`~pncdolfinx.optimize.condensed.CondensedEvaluator`, its sides split into
    ``grid`` segments; the cavity is the structured mesh of :class:`PixelCell` on the
    ``grid x grid`` pixels. An N x N design is upsampled to the grid (each of its pixels a
    block of (grid/N)^2), so designs of both GA stages (N and 2N on a 2N grid) are scored
    on one discretisation, and a refined design keeps its fitness to round-off.

    Per candidate: the cavity is condensed onto Gamma by nested dissection of the pixel grid
    (:class:`~pncdolfinx.optimize.nested.GridCondensation`, dense batched LAPACK; one
    quadrant for the GA's symmetric designs), added to the exterior's S, and the dense
    Gamma system is solved. The gradient of the density optimizer needs the cavity's
    interior field as well: :meth:`solve_gamma` factors the bordered system of the cavity
    and S, whose sparsity pattern is the same for every design, so MUMPS analyses it once
    (:class:`~pncdolfinx.solvers.lu.PatternLU`).

    Args:
        cfg, polarization, W, comm, cache, e_star, port, goal: as for the condensed
            evaluator (``cfg.cavity.N`` is the design's N).
        grid: pixels per side of the cavity mesh (a multiple of N; default N).
        q_smooth: as for the condensed evaluator (complex frequency).
    """

    def __init__(self, cfg: DeviceConfig, polarization: str, W: float, *, grid: int | None = None,
                 comm=None, cache=None, e_star: float = 1 / 30, port: str = "",
                 goal: str = "drop", q_smooth: float | None = None, condense: bool = True):
        N = cfg.cavity.N
        grid = int(grid or N)
        if grid % N or grid % 2:
            raise ParameterError(f"the pixel grid ({grid}) must be an even multiple of the "
                                 f"design's N = {N}")
        self.grid = grid
        super().__init__(cfg, polarization, W, comm=comm, cache=cache, e_star=e_star,
                         segments_per_pixel=grid // N, port=port, goal=goal,
                         q_smooth=q_smooth, condense=condense)
        self.pixels = PixelCell(self.cell.rect, grid, polarization=polarization,
                                degree=cfg.resolution.degree, lam_hat=cfg.material.lam_hat,
                                geometry_order=cfg.resolution.geometry_order)
        pc = self.pixels
        self._bnd, self._match, self._inner = self._match_gamma(pc.coords, pc.bs)
        self._bordered = self._split = None
        if not self.condensed:  # (the glued device needs the pixel cell only)
            return
        # the GA's path: the cavity condensed onto Gamma by nested dissection of the grid
        self.nested = GridCondensation(pc)
        gpos = np.full(pc.n_dofs, -1)
        gpos[self._bnd] = self._match
        # the Gamma system kept in the nested dissection's order (its last merge writes
        # blocks): S and the load permuted once
        p = self._order_in_gamma = gpos[self.nested.order]
        if (p < 0).any() or len(p) != len(self.gamma):
            raise RuntimeError("the pixel cell's sides do not match the exterior's Gamma")
        self._S_ord = np.ascontiguousarray(self.S[np.ix_(p, p)])
        self._g_ord = self.g[p]
        self._bordered = None
        self._split = self._mirror_split(p)

    def _mirror_split(self, p: np.ndarray):
        """The Gamma system's even and odd halves, when the exterior is mirror symmetric.

        ``[resolution] mirror`` meshes the exterior as two mirror halves about the cavity's
        vertical axis, and the pixel mesh is symmetric: the Gamma system of a design with
        that mirror symmetry (every GA design) then commutes with the mirror, and
        :class:`~pncdolfinx.solvers.dense.MirrorSplit` solves it as two halves. None for a
        whole exterior mesh.
        """
        from pncdolfinx.meshing import mirror_line_x

        xm = mirror_line_x(self.ext_layout, self.cfg.resolution)
        if xm is None:
            return None
        return MirrorSplit(self.gamma_coords[p], self.gamma_comp[p], xm,
                           vector=self.polarization != "sh")

    def _bordered_system(self):
        """The bordered system [cavity interior; Gamma] on one pattern, and its MUMPS LU.

        Built on first use (the gradient needs the cavity's interior field, the GA does not).
        """
        if self._bordered is not None:
            return
        pc = self.pixels
        nC, nG = len(self._inner), len(self.gamma)
        # position of every cavity dof in the bordered system [interior; Gamma]
        sidx = self.sidx = np.empty(pc.n_dofs, dtype=np.int64)
        sidx[self._inner] = np.arange(nC)
        sidx[self._bnd] = nC + self._match
        n = nC + nG
        P = pc.pattern.tocoo()
        k_cav = sidx[P.row] * n + sidx[P.col]
        g = nC + np.arange(nG, dtype=np.int64)
        k_s = (g[:, None] * n + g[None, :]).ravel()
        keys = np.unique(np.concatenate([k_cav, k_s]))
        self._slot_cav = np.searchsorted(keys, k_cav)
        self._slot_s = np.searchsorted(keys, k_s)
        # P.row/P.col follow pattern.data's order (CSR, sorted), the order of pc.values
        self._n_sys, self._nC = n, nC
        rows = keys // n
        indptr = np.searchsorted(rows, np.arange(n + 1))
        self._lu = PatternLU(indptr, keys % n, symmetric=True)
        self._base = np.zeros(len(keys), dtype=complex)
        self._base[self._slot_s] = self.S.ravel()
        self._rhs = np.concatenate([np.zeros(nC, dtype=complex), self.g])
        self._bordered = True

    def weights(self, design: np.ndarray) -> np.ndarray:
        """Pixel weights on the grid (design order, raveled) of an N x N design."""
        return upsample(np.asarray(design, dtype=float), self.grid).ravel()

    def system_values(self, wk: np.ndarray, wm: np.ndarray) -> np.ndarray:
        """Values of the bordered system for pixel weights ``wk`` (stiffness), ``wm`` (mass)."""
        self._bordered_system()
        data = self._base.copy()
        data[self._slot_cav] += self.pixels.values(wk, wm, self.omega)
        return data

    def solve_gamma(self, wk: np.ndarray, wm: np.ndarray) -> np.ndarray:
        """Factor the bordered system of these weights and return its full solution."""
        self._bordered_system()
        self._lu.factor(self.system_values(wk, wm))
        return self._lu.solve(self._rhs)

    def _cavity_matrices(self, design: np.ndarray):
        w = self.weights(design)
        K, Mm = self.pixels.matrices(w)
        return K, Mm, self._bnd, self._match, self._inner, self.pixels.V

    def gamma_solution(self, wk: np.ndarray, wm: np.ndarray) -> np.ndarray:
        """The solution on Gamma for these pixel weights (cavity condensed, one dense solve)."""
        T = self.nested.schur(wk, wm, self.omega, out=self._S_ord.copy())
        # LU in single precision refined to double round-off (complex-symmetric: the PML
        # operator and both Schur complements; an LDL^T in double if refinement stalls);
        # as its even and odd halves when the exterior and the weights are mirror symmetric
        if self._split is not None and self._mirror_symmetric(wk, wm):
            v = self._split.solve(T, self._g_ord, symmetric=True)
        else:
            v = solve_refined(T, self._g_ord, symmetric=True)
        u = np.empty_like(v)
        u[self._order_in_gamma] = v
        return u

    def _mirror_symmetric(self, wk: np.ndarray, wm: np.ndarray) -> bool:
        """Whether pixel weights are their own image under the mirror x -> -x of the cell."""
        g = self.grid
        return all(np.array_equal(w.reshape(g, g), w.reshape(g, g)[:, ::-1]) for w in (wk, wm))

    def _solve(self, design: np.ndarray, key: str) -> Evaluation:
        from pncdolfinx.parallel import one_blas_thread

        t0 = time.perf_counter()
        w = self.weights(design)
        with one_blas_thread():  # small dense matrices: threads only cost here
            u = self.gamma_solution(w, w)
        t1 = time.perf_counter()
        E, phi_out = self._outputs(self.u0_mon - self.X_mon @ u)
        return Evaluation(self.fitness(E), True, E=E, key=key,
                          seconds={"solve": t1 - t0, "phi_out": phi_out})
