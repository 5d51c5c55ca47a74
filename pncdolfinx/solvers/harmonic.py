"""Time-harmonic SH and plane-strain solves with PML, MUMPS LU through PETSc.

The PML stretch is frequency-scaled (see :mod:`pncdolfinx.physics`), so the stiffness K and
mass M are assembled once per mesh and every frequency costs one LU factorization of
A(omega) = K - omega^2 M (the symbolic analysis of MUMPS is reused across frequencies). The
source is a line load on the facet group ``source``: a force along z for SH, along x for the
in-plane (P) problem. Everything is non-dimensional (a = 1, mu = 1, rho = 1, c_t = 1);
``omega`` below is omega_hat = omega a / c_t.

Energy quantities (time averages, e^{+i omega t}):

- line flux through a facet group, normal +x: Phi = int <P_x> dGamma;
- area-averaged flux over a cell group (the paper's E(omega), Eq. 5);
- source power (omega/2) Im int f . conj(u);
- power absorbed in the PML, (omega/2) Im a_PML(u, u), which equals the source power for
  any discrete solution (a consistency check of the forms and the solve).
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from pncdolfinx import (
    _stack,  # noqa: F401  (must precede dolfinx/petsc4py)
    jitcache,
)

# isort: split

import dolfinx
import dolfinx.fem.petsc
import ufl
from petsc4py import PETSc

from pncdolfinx.params import PML
from pncdolfinx.physics.elastic import inplane_forms, poynting_n, sh_forms
from pncdolfinx.physics.pml import stretch
from pncdolfinx.solvers.lu import factor_failure, mumps_ksp
from pncdolfinx.validation import ParameterError

__all__ = ["BOUNDARY_KINDS", "POLARIZATIONS", "Factorization", "HarmonicProblem"]

POLARIZATIONS = ("sh", "inplane")
#: Boundary conditions by facet group: clamped (u = 0), free (traction-free), roller_x
#: (u_x = 0, in-plane only), roller_y (u_y = 0, in-plane only).
BOUNDARY_KINDS = ("clamped", "free", "roller_x", "roller_y")


class Factorization:
    """A factorization of A(omega) (MUMPS LU, or L D L^T), reusable for many right-hand sides.

    ``symmetric``: A^T = A (no conjugation), as K - omega^2 M with a PML: MUMPS factors it as
    L D L^T, about half the memory of the LU (the factors are the sweep's peak).
    """

    def __init__(self, A, comm, *, prefix: str = "pnc_harmonic_", symmetric: bool = False):
        self.A = A
        self.ksp = mumps_ksp(PETSc.KSP().create(comm), operator=A, prefix=prefix,
                             symmetric=symmetric)
        self.ksp.setFromOptions()

    def refactor(self) -> None:
        """Factor again after the values of A changed (same pattern: symbolic reused)."""
        self.ksp.setOperators(self.A)
        try:
            self.ksp.setUp()
        except PETSc.Error as e:
            raise factor_failure(self.ksp, "the factorization of A(omega)", str(e)) from None

    def solve(self, b, x) -> None:
        """Solve A x = b (PETSc vectors); raises when MUMPS fails."""
        self.ksp.solve(b, x)
        reason = self.ksp.getConvergedReason()
        if reason < 0:
            raise factor_failure(self.ksp, "the LU solve", f"PETSc reason {reason}")

    def solve_transpose(self, b, x) -> None:
        """Solve A^T x = b (for adjoints; A is complex-symmetric, so A^T = A)."""
        self.ksp.solveTranspose(b, x)


@dataclass
class _Bc:
    kind: str
    group: str


class HarmonicProblem:
    """Harmonic response of a meshed device to the line source.

    Args:
        dm: the :class:`~pncdolfinx.meshing.DeviceMesh`.
        polarization: ``"sh"`` or ``"inplane"``.
        lam_hat: lambda / mu.
        pml: stretch strength and profile (thicknesses come from the layout).
        degree: Lagrange degree.
        boundary: facet group -> condition (see :data:`BOUNDARY_KINDS`); default: the four
            outer sides clamped behind the PML.
        force: line-load amplitude per unit length.
        low_memory: hold one matrix at a time, for models whose K, M, A(omega) and factors
            do not fit side by side. K and M are not kept: each solve assembles A(omega)
            from its form, factors it, solves and frees it all (the next solve analyses
            and factors again), and a mode solve (:attr:`K`, :attr:`M`) assembles them
            for itself, to be freed by :meth:`free_operators`. Slower per solve (the
            symbolic analysis and the assembly are redone), the same result. Within
            :meth:`held`, a batch of solves keeps its A(omega) and factors instead.
    """

    def __init__(self, dm, *, polarization: str, lam_hat: float, pml: PML | None = None,
                 degree: int = 2, boundary: dict[str, str] | None = None, force: float = 1.0,
                 low_memory: bool = False):
        if polarization not in POLARIZATIONS:
            raise ParameterError(f"polarization {polarization!r} must be one of {POLARIZATIONS}")
        pml = pml or PML()
        self.dm, self.mesh, self.comm = dm, dm.mesh, dm.mesh.comm
        self.polarization, self.lam = polarization, float(lam_hat)
        self.pml = pml
        layout = dm.layout
        self._check_pml(layout, dm.resolution)
        shape = () if polarization == "sh" else (2,)
        self.V = dolfinx.fem.functionspace(self.mesh, ("Lagrange", degree, shape))
        u, v = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
        self.sx, self.sy = stretch(self.mesh, layout.interior, layout.pml_thickness,
                                   alpha=pml.alpha, order=pml.order)
        dx = dm.measure("dx")
        if polarization == "sh":
            k, m = sh_forms(u, v, self.sx, self.sy, dx)
        else:
            k, m = inplane_forms(u, v, self.lam, self.sx, self.sy, dx)
        self._k_form, self._m_form = k, m
        self.bcs = self._boundary_conditions(boundary or {"outer": "clamped"})
        self._compiled = (jitcache.form(k), jitcache.form(m))
        self.low_memory = bool(low_memory)
        self._K = self._M = None
        self._w2 = self._a_form = None  # A(omega)'s own form (low memory)
        if not self.low_memory:
            self._assemble()
        self.b = self._load(force)
        self._A = None
        self._lu: Factorization | None = None
        self._hold = False

    # ------------------------------------------------------------------ set-up
    def _check_pml(self, layout, resolution) -> None:
        h = resolution.h_bulk
        for side, t in zip(("left", "right", "bottom", "top"), layout.pml_thickness,
                           strict=True):
            if 0 < t < h:
                raise ParameterError(f"PML.{side} = {t:g} a is thinner than one element "
                                     f"(h_bulk = {h:g} a): it cannot absorb anything")

    def _boundary_conditions(self, boundary: dict[str, str]):
        fdim = self.mesh.topology.dim - 1
        self.mesh.topology.create_connectivity(fdim, fdim + 1)
        bcs = []
        zero = np.zeros((), dtype=PETSc.ScalarType)
        for group, kind in boundary.items():
            if kind not in BOUNDARY_KINDS:
                raise ParameterError(f"boundary condition {kind!r} on {group!r} must be one of "
                                     f"{BOUNDARY_KINDS}")
            if kind == "free":
                continue
            facets = self.dm.facets(group)
            if kind == "clamped":
                value = zero if self.polarization == "sh" else np.zeros(2, PETSc.ScalarType)
                dofs = dolfinx.fem.locate_dofs_topological(self.V, fdim, facets)
                bcs.append(dolfinx.fem.dirichletbc(value, dofs, self.V))
            else:
                if self.polarization == "sh":
                    raise ParameterError(f"{kind} on {group!r} needs the in-plane problem")
                comp = 0 if kind == "roller_x" else 1
                Vc = self.V.sub(comp)
                dofs = dolfinx.fem.locate_dofs_topological(Vc, fdim, facets)
                bcs.append(dolfinx.fem.dirichletbc(zero, dofs, Vc))
        return bcs

    def _load(self, force: float):
        self.has_source = "source" in self.dm.facet_groups
        if not self.has_source:  # e.g. a cavity in the bulk crystal, for its modes only
            return dolfinx.fem.petsc.create_vector(self.V)
        v = ufl.TestFunction(self.V)
        dS = self.dm.measure("dS")(self.dm.facet_groups["source"])
        ds = self.dm.measure("ds")(self.dm.facet_groups["source"])
        f = self.force_density(force)
        form = ufl.inner(f, ufl.avg(v)) * dS + ufl.inner(f, v) * ds
        b = dolfinx.fem.petsc.assemble_vector(jitcache.form(form))
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        dolfinx.fem.petsc.set_bc(b, self.bcs)
        total = self.comm.allreduce(len(self.dm.facets("source")))
        if total == 0:
            raise ParameterError("the layout has no 'source' facets: no line source to drive")
        return b

    def force_density(self, force: float = 1.0):
        """The line load as a UFL constant: along z (SH) or along x (in-plane)."""
        if self.polarization == "sh":
            return dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(force))
        return dolfinx.fem.Constant(self.mesh, np.array([force, 0.0], dtype=PETSc.ScalarType))

    # ------------------------------------------------------------------ solves
    def _check_omega(self, omega: float) -> float:
        """A real omega > 0, or a complex one with positive real part (smoothed objectives)."""
        w = complex(omega)
        if not (np.isfinite(w) and w.real > 0):
            raise ParameterError(f"frequency omega = {omega!r} must lie in (0, inf)")
        return w.real if w.imag == 0 else w

    def _assemble(self) -> None:
        k, m = self._compiled
        self._K = dolfinx.fem.petsc.assemble_matrix(k, bcs=self.bcs)
        self._K.assemble()
        self._M = dolfinx.fem.petsc.assemble_matrix(m, bcs=self.bcs, diag=0.0)
        self._M.assemble()

    @property
    def K(self):
        """Stiffness matrix (PETSc; assembled again when freed by :meth:`free_operators`)."""
        if self._K is None:
            self._assemble()
        return self._K

    @property
    def M(self):
        """Mass matrix (PETSc; assembled again when freed by :meth:`free_operators`)."""
        if self._M is None:
            self._assemble()
        return self._M

    def free_factors(self) -> None:
        """Free the sweep's A(omega) and its factors (the next solve builds them again)."""
        if self._lu is not None:
            self._lu.ksp.destroy()
        if self._A is not None:
            self._A.destroy()
        self._A = self._lu = None

    def free_operators(self) -> None:
        """Free K, M and the sweep's factors (assembled again when next asked for).

        For a problem kept for its space, load and fluxes, as the condensed evaluator's
        exterior once condensed.
        """
        self.free_factors()
        for A in (self._K, self._M):
            if A is not None:
                A.destroy()
        self._K = self._M = None

    def operator(self, omega: float):
        """A(omega) = K - omega^2 M (a new PETSc matrix).

        With ``low_memory`` and K, M not assembled: assembled from the form k - omega^2 m
        itself, without K and M.
        """
        omega = self._check_omega(omega)
        if self.low_memory and self._K is None:
            return self._assemble_form(omega)
        A = self.K.copy()
        A.axpy(-(omega**2), self.M, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        return A

    def _assemble_form(self, omega: float, A=None):
        """A(omega) assembled from the form k - omega^2 m (into ``A``, of its pattern, if given)."""
        if self._a_form is None:
            self._w2 = dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(0.0))
            self._a_form = jitcache.form(self._k_form - self._w2 * self._m_form)
        self._w2.value = omega**2
        # (diagonal 1 on the constrained rows: K's 1 minus omega^2 times M's 0)
        if A is None:
            A = dolfinx.fem.petsc.assemble_matrix(self._a_form, bcs=self.bcs)
        else:
            A.zeroEntries()
            dolfinx.fem.petsc.assemble_matrix(A, self._a_form, bcs=self.bcs)
        A.assemble()
        return A

    def factor(self, omega: float) -> Factorization:
        """An independent factorization of A(omega) (e.g. for adjoint solves)."""
        lu = Factorization(self.operator(omega), self.comm)
        lu.refactor()
        return lu

    def solve(self, omega: float, rhs=None) -> dolfinx.fem.Function:
        """Displacement field at ``omega`` (one factorization, reused sweep to sweep)."""
        omega = self._check_omega(omega)
        if rhs is None and not self.has_source:
            raise ParameterError(f"{self.dm.layout.name} has no 'source' line to drive it")
        if self.low_memory and not self._hold:
            return self._solve_alone(omega, rhs)
        # the default route, and low-memory solves within held(): A(omega) and its
        # factorization's analysis kept from solve to solve
        if self._A is None:
            if self.low_memory:
                self.free_operators()  # (K and M of a mode solve: not beside the factors)
            self._A = self.operator(omega)
            self._lu = Factorization(self._A, self.comm, symmetric=self._is_symmetric(self._A))
        elif self.low_memory:  # (K and M not kept: reassembled from the form, same pattern)
            self._assemble_form(omega, self._A)
        else:
            self.K.copy(self._A, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
            self._A.axpy(-(omega**2), self.M,
                         structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        self._lu.refactor()
        return self._apply(self._lu, rhs)

    def _apply(self, lu: Factorization, rhs) -> dolfinx.fem.Function:
        """The field of a factorized A(omega) for ``rhs`` (the source's load when None)."""
        u = dolfinx.fem.Function(self.V, name="u")
        lu.solve(self.b if rhs is None else rhs, u.x.petsc_vec)
        u.x.scatter_forward()
        return u

    def _solve_alone(self, omega, rhs) -> dolfinx.fem.Function:
        """A solve that leaves no matrix behind (``low_memory``): assemble, factor, solve, free.

        K and M held for a mode solve are freed first: the factorization is the peak.
        """
        self.free_operators()
        A = self.operator(omega)
        lu = Factorization(A, self.comm, symmetric=self._is_symmetric(A))
        try:
            lu.refactor()
            return self._apply(lu, rhs)
        finally:
            lu.ksp.destroy()
            A.destroy()

    @contextmanager
    def held(self):
        """A batch of ``low_memory`` solves that keep their one matrix between them.

        Inside the block each solve assembles A(omega) into the same matrix (from its form,
        K and M still not kept) and factors it numerically: the assembly's sparsity and
        MUMPS's symbolic analysis (the ordering, 39 s of a 3 min solve of Fig. 11's P3
        model) are made once a batch instead of once a solve. The block frees them at its
        end, on an error too. The memory is a single solve's. Without ``low_memory``
        nothing changes (the default route keeps them anyway).
        """
        if not self.low_memory or self._hold:
            yield self
            return
        self._hold = True
        try:
            yield self
        finally:
            self._hold = False
            self.free_factors()

    def _is_symmetric(self, A, rtol: float = 1e-12) -> bool:
        """:meth:`symmetric`, decided on A(omega) when K and M are not assembled."""
        if getattr(self, "_symmetric", None) is None and self._K is None:
            self._symmetric = bool(A.isSymmetric(
                rtol * max(A.norm(PETSc.NormType.INFINITY), 1e-300)))
        return self.symmetric(rtol)

    def symmetric(self, rtol: float = 1e-12) -> bool:
        """Whether K and M equal their transposes (no conjugation) to ``rtol`` of their size.

        They do with every PML and boundary condition of the package (checked once per
        problem, not assumed: a form that broke it would be factored as LU, not wrongly).
        """
        if getattr(self, "_symmetric", None) is None:
            self._symmetric = all(
                A.isSymmetric(rtol * max(A.norm(PETSc.NormType.INFINITY), 1e-300))
                for A in (self.K, self.M))
        return self._symmetric

    # ------------------------------------------------------------------ energy
    def _scalar(self, form) -> complex:
        local = dolfinx.fem.assemble_scalar(jitcache.form(form))
        return complex(self.comm.allreduce(local))

    def line_flux(self, u, omega: float, group: str, normal=(1.0, 0.0)) -> float:
        """Time-averaged power through a facet group along ``normal`` (default +x)."""
        tag = self.dm.facet_groups[group]
        p = poynting_n(u, omega, self.polarization, self.lam, normal)
        form = ufl.avg(p) * self.dm.measure("dS")(tag) + p * self.dm.measure("ds")(tag)
        return self._scalar(form).real

    def area_flux(self, u, omega: float, group: str = "sigma_out", normal=(1.0, 0.0)) -> float:
        """Area average of <P>.n over a cell group: the paper's objective E(omega)."""
        tag = self.dm.cell_groups[group]
        dx = self.dm.measure("dx")(tag)
        one = dolfinx.fem.Constant(self.mesh, PETSc.ScalarType(1.0))
        area = self._scalar(one * dx).real
        p = poynting_n(u, omega, self.polarization, self.lam, normal)
        return self._scalar(p * dx).real / area

    def boundary_fluxes(self, u, omega: float) -> dict[str, float]:
        """Outward power through the boundary of the physical region, piece by piece.

        The boundary of ``layout.interior`` (where the PMLs begin) is cut into the ends of the
        guides, named ``<side>:<k>`` (k the index of the guide's strip; each facet of a side
        that guides cross belongs to the guide whose axis is nearest, since a guided mode's
        tails run through the crystal beside the strip), and the sides that no guide
        crosses, named ``<side>``. Their sum is all the power that reaches the PMLs.
        """
        if getattr(self, "_boundary_tags", None) is None:
            self._boundary_tags = _boundary_tags(self.dm)
        mt, names = self._boundary_tags
        dS = ufl.Measure("dS", domain=self.mesh, subdomain_data=mt)
        ds = ufl.Measure("ds", domain=self.mesh, subdomain_data=mt)
        out = {}
        for tag, (name, normal) in names.items():
            p = poynting_n(u, omega, self.polarization, self.lam, normal)
            out[name] = self._scalar(ufl.avg(p) * dS(tag) + p * ds(tag)).real
        return out

    def cell_energy(self, u, group: str) -> float:
        """Int |u|^2 over a cell group (the cavity intensity of the paper's Figs. 6, 12)."""
        tag = self.dm.cell_groups[group]
        return self._scalar(ufl.inner(u, u) * self.dm.measure("dx")(tag)).real

    def source_power(self, u, omega: float, force: float = 1.0) -> float:
        """Time-averaged power injected by the line load: (omega/2) Im int f . conj(u)."""
        tag = self.dm.facet_groups["source"]
        f = self.force_density(force)
        w = ufl.inner(f, u)  # f . conj(u)
        form = ufl.avg(w) * self.dm.measure("dS")(tag) + w * self.dm.measure("ds")(tag)
        return 0.5 * omega * self._scalar(form).imag

    def pml_absorption(self, u, omega: float) -> float:
        """Power absorbed in the PML: (omega/2) Im a_PML(u, u)."""
        names = [n for n in self.dm.cell_groups if n.startswith("pml_")]
        tags = tuple(self.dm.cell_groups[n] for n in names)
        dx = self.dm.measure("dx")(tags)
        if self.polarization == "sh":
            k, m = sh_forms(u, u, self.sx, self.sy, dx)
        else:
            k, m = inplane_forms(u, u, self.lam, self.sx, self.sy, dx)
        return 0.5 * omega * self._scalar(k - omega**2 * m).imag


_SIDES = {"left": (-1.0, 0.0), "right": (1.0, 0.0), "bottom": (0.0, -1.0), "top": (0.0, 1.0)}


def _boundary_tags(dm):
    """Facet tags of the physical region's boundary: guide crossings and the rest per side."""
    layout = dm.layout
    r = layout.interior
    mesh = dm.mesh
    fdim = mesh.topology.dim - 1
    tol = 1e-7
    names: dict[int, tuple[str, tuple[float, float]]] = {}
    facets, values = [], []
    sides = {"left": (0, r.x0, r.y0, r.y1), "right": (0, r.x1, r.y0, r.y1),
             "bottom": (1, r.y0, r.x0, r.x1), "top": (1, r.y1, r.x0, r.x1)}
    tag = 0
    for side, (axis, c, lo, hi) in sides.items():
        if layout.pml_thickness[list(_SIDES).index(side)] <= 0:
            continue
        pieces = []  # strips crossing this side: the ends of guides
        for k, s in enumerate(layout.strips):
            a0, a1 = (s.y0, s.y1) if axis == 0 else (s.x0, s.x1)
            b0, b1 = (s.x0, s.x1) if axis == 0 else (s.y0, s.y1)
            if b0 < c - tol and b1 > c + tol and a0 >= lo - tol and a1 <= hi + tol:
                pieces.append((f"{side}:{k}", 0.5 * (a0 + a1)))

        def on(x, axis=axis, c=c, lo=lo, hi=hi):
            t = x[1 - axis]
            return (np.abs(x[axis] - c) < tol) & (t > lo - tol) & (t < hi + tol)

        found = dolfinx.mesh.locate_entities(mesh, fdim, on)
        if not pieces:  # no guide ends here: the crystal's side, all of it
            pieces = [(side, None)]
        mid = dolfinx.mesh.compute_midpoints(mesh, fdim, found)[:, 1 - axis] if len(
            found) else np.zeros(0)
        centres = np.array([0.0 if m is None else m for _, m in pieces])
        # a guided mode's tails run through the crystal beside its strip: every facet of a
        # side belongs to the guide whose axis is nearest
        nearest = np.argmin(np.abs(mid[:, None] - centres[None, :]), axis=1) if len(
            found) else np.zeros(0, dtype=int)
        for k, (name, _) in enumerate(pieces):
            tag += 1
            names[tag] = (name, _SIDES[side])
            sel = nearest == k
            facets.append(found[sel])
            values.append(np.full(sel.sum(), tag, dtype=np.int32))
    f = np.concatenate(facets) if facets else np.zeros(0, dtype=np.int32)
    v = np.concatenate(values) if values else np.zeros(0, dtype=np.int32)
    order = np.argsort(f)
    return dolfinx.mesh.meshtags(mesh, fdim, f[order].astype(np.int32), v[order]), names
