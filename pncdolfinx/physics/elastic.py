"""SH (anti-plane) and plane-strain forms with PML stretching, stresses, Poynting flux.

All forms are pure functions of UFL arguments. Non-dimensional: mu = 1, rho = 1; the only
material parameter is lam = lambda/mu. ``inner(a, b)`` conjugates b, so every complex
coefficient is applied to the trial function; with real basis functions the matrices are
then complex-symmetric.
"""

from __future__ import annotations

import ufl

__all__ = [
    "inplane_forms",
    "inplane_stress",
    "poynting_n",
    "poynting_x",
    "sh_forms",
    "sh_stress",
    "traction",
]


def sh_forms(u, v, sx, sy, dx):
    """Stiffness and mass forms of the SH problem: K - omega^2 M.

    mu div(grad u) + rho omega^2 u = 0 in stretched coordinates:
    K = int D grad u . grad v,  D = diag(s_y/s_x, s_x/s_y);  M = int s_x s_y u v.
    """
    d = ufl.as_matrix(((sy / sx, 0), (0, sx / sy)))
    k = ufl.inner(d * ufl.grad(u), ufl.grad(v)) * dx
    m = ufl.inner(sx * sy * u, v) * dx
    return k, m


def _stretched_grad(u, sx, sy):
    """The gradient of u, columns divided by s_x and s_y (d/dx~ = 1/s_x d/dx)."""
    sinv = ufl.as_matrix(((1.0 / sx, 0), (0, 1.0 / sy)))
    return ufl.grad(u) * sinv, sinv


def inplane_forms(u, v, lam, sx, sy, dx):
    """Stiffness and mass forms of plane strain: K - omega^2 M.

    K = int [C : eps~(u)] S^{-1} s_x s_y : grad v with eps~ the symmetric stretched
    gradient and C the isotropic tensor (lam, mu = 1); M = int s_x s_y u . v.
    """
    g, sinv = _stretched_grad(u, sx, sy)
    eps = ufl.sym(g)
    sig = lam * ufl.tr(eps) * ufl.Identity(2) + 2.0 * eps
    k = ufl.inner(sig * sinv * (sx * sy), ufl.grad(v)) * dx
    m = ufl.inner(sx * sy * u, v) * dx
    return k, m


def sh_stress(u):
    """Stress vector (sigma_xz, sigma_yz) of the SH field (physical region, mu = 1)."""
    return ufl.grad(u)


def inplane_stress(u, lam):
    """Plane-strain Cauchy stress (physical region, mu = 1)."""
    eps = ufl.sym(ufl.grad(u))
    return lam * ufl.tr(eps) * ufl.Identity(2) + 2.0 * eps


def poynting_x(u, omega: float, polarization: str, lam: float = 0.0):
    """Time-averaged Poynting flux density <P_x> = -(omega/2) Im(sigma_ix conj(u_i)).

    With e^{+i omega t}, a wave travelling in +x carries positive <P_x>. Valid in the
    physical (unstretched) region.
    """
    if polarization == "sh":
        s = sh_stress(u)
        return -0.5 * omega * ufl.imag(s[0] * ufl.conj(u))
    s = inplane_stress(u, lam)
    return -0.5 * omega * ufl.imag(s[0, 0] * ufl.conj(u[0]) + s[1, 0] * ufl.conj(u[1]))


def traction(u, polarization: str, lam: float, normal):
    """Traction sigma . n of the field on a line of unit normal ``normal`` (physical region).

    SH: the scalar sigma_zj n_j; in-plane: the vector sigma_ij n_j.
    """
    nx, ny = (float(c) for c in normal)
    if polarization == "sh":
        s = sh_stress(u)
        return s[0] if (nx, ny) == (1.0, 0.0) else nx * s[0] + ny * s[1]
    s = inplane_stress(u, lam)
    if (nx, ny) == (1.0, 0.0):
        return ufl.as_vector([s[0, 0], s[1, 0]])
    return ufl.as_vector([nx * s[0, 0] + ny * s[0, 1], nx * s[1, 0] + ny * s[1, 1]])


def poynting_n(u, omega: float, polarization: str, lam: float, normal):
    """Time-averaged power flux density along ``normal``: <P>.n = -(omega/2) Im(t . conj u).

    ``t = sigma . n`` is the traction; for n = +x this is :func:`poynting_x` exactly, and
    n = -x gives its negative.
    """
    nx, ny = (float(c) for c in normal)
    if (nx, ny) == (1.0, 0.0):
        return poynting_x(u, omega, polarization, lam)
    if (nx, ny) == (-1.0, 0.0):
        return -poynting_x(u, omega, polarization, lam)
    t = traction(u, polarization, lam, normal)
    if polarization == "sh":
        return -0.5 * omega * ufl.imag(t * ufl.conj(u))
    return -0.5 * omega * ufl.imag(t[0] * ufl.conj(u[0]) + t[1] * ufl.conj(u[1]))
