"""Parameters of a phononic-crystal device: frozen, validated dataclasses.

Units. Inputs are SI where they are physical (density, Lamé constants, lattice constant);
every geometric length is given in units of the lattice constant ``a``. Internally the
package is non-dimensional: lengths in ``a``, moduli in ``mu``, densities in ``rho``, so the
shear speed is 1 and the non-dimensional angular frequency is ``omega_hat = omega a / c_t``.
User-facing frequencies are the paper's normalized frequency ``W``; the conversion lives in
:func:`omega_hat_from_W` / :func:`W_from_omega_hat` and nowhere else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from pncdolfinx.validation import (
    ParameterError,
    check,
    check_count,
    check_positive,
    check_whole_cells,
    is_finite,
)

__all__ = [
    "INCLUSIONS",
    "PML",
    "W_DEFINITION",
    "Bands",
    "Cavity",
    "DeviceConfig",
    "Hetero",
    "Lattice",
    "Material",
    "ModeSearch",
    "ParameterError",
    "Ports",
    "RaisingFilter",
    "Resolution",
    "Sweep",
    "TSplitter",
    "W_from_omega_hat",
    "Waveguide",
    "omega_hat_from_W",
]


_check = check
_finite = is_finite
_positive = check_positive
_whole_cells = check_whole_cells
_count = check_count


# --------------------------------------------------------------------------- frequency unit
#: Definition of the normalized frequency W used for every user-facing frequency.
#: ``"fa/ct"`` means W = omega a / (2 pi c_t) = f a / c_t; ``"omega_a/(pi ct)"`` is the
#: formula printed in the paper, W = omega a / (pi c_t). The paper's numbers follow f a/c_t:
#: with it, one hole radius reproduces both of its gaps to 0.1%, while the printed formula
#: would double every frequency (docs/calibration.md).
W_DEFINITION = "fa/ct"
_W_FACTOR = {"fa/ct": 2.0 * math.pi, "omega_a/(pi ct)": math.pi}


def omega_hat_from_W(W, definition: str = W_DEFINITION):
    """Convert the paper's normalized frequency W to omega_hat = omega a / c_t.

    Args:
        W: normalized frequency (scalar or array).
        definition: one of the W definitions (default: the package's, :data:`W_DEFINITION`).

    Returns:
        omega_hat, a float or an array of the shape of W.
    """
    return np.multiply(W, _W_FACTOR[definition])


def W_from_omega_hat(omega_hat, definition: str = W_DEFINITION):
    """Convert omega_hat = omega a / c_t to the paper's normalized frequency W."""
    return np.divide(omega_hat, _W_FACTOR[definition])


# --------------------------------------------------------------------------- material
@dataclass(frozen=True)
class Material:
    """Isotropic linear-elastic solid, SI units.

    Args:
        rho: mass density [kg/m^3].
        lam: first Lamé constant [Pa].
        mu: shear modulus [Pa].
    """

    rho: float = 2330.0
    lam: float = 85.502e9
    mu: float = 72.835e9

    def __post_init__(self):
        _positive("Material", "rho", self.rho)
        _positive("Material", "mu", self.mu)
        # Plane strain and 3D stability: the bulk modulus lam + 2/3 mu must be positive.
        _check(
            "Material",
            "lam",
            self.lam,
            _finite(self.lam) and self.lam + 2.0 * self.mu / 3.0 > 0,
            f"must satisfy lam > -2/3 mu = {-2.0 * self.mu / 3.0:.6g} Pa (positive bulk modulus)",
        )

    @property
    def c_t(self) -> float:
        """Shear (transverse) wave speed [m/s]."""
        return math.sqrt(self.mu / self.rho)

    @property
    def c_l(self) -> float:
        """Longitudinal (P) wave speed [m/s]."""
        return math.sqrt((self.lam + 2.0 * self.mu) / self.rho)

    @property
    def lam_hat(self) -> float:
        """Non-dimensional Lamé constant lam / mu."""
        return self.lam / self.mu

    @property
    def speed_ratio(self) -> float:
        """c_l / c_t."""
        return math.sqrt(self.lam_hat + 2.0)


# --------------------------------------------------------------------------- lattice
#: Hole radius in units of a, fitted to the paper's SH and in-plane gap edges
#: (docs/calibration.md, examples/calibrate_lattice.py).
DEFAULT_R_OVER_A = 0.4748


#: Unit-cell inclusions: a circular vacuum hole, or the locally resonant cell (a solid lump
#: inside the hole, held to the matrix by four narrow bridges along x and y).
INCLUSIONS = ("hole", "resonant")


@dataclass(frozen=True)
class Lattice:
    """Square lattice of inclusions: circular vacuum holes, or locally resonant cells.

    Args:
        a: lattice constant [m] (only sets the physical frequency scale).
        r_over_a: hole radius in units of a; holes must not touch: 0 < r/a < 0.5.
        inclusion: ``"hole"`` (a circular vacuum hole) or ``"resonant"`` (a solid lump of
            radius ``core_r_over_a`` inside the hole, joined to the matrix by four bridges of
            width ``bridge_width`` along x and y).
        core_r_over_a: radius of the resonant cell's lump (0 < core < r).
        bridge_width: width of the resonant cell's bridges (0 < width < core radius).
    """

    a: float = 1.0e-2
    r_over_a: float = DEFAULT_R_OVER_A
    inclusion: str = "hole"
    core_r_over_a: float = 0.0
    bridge_width: float = 0.0

    def __post_init__(self):
        _positive("Lattice", "a", self.a)
        _check(
            "Lattice",
            "r_over_a",
            self.r_over_a,
            _finite(self.r_over_a) and 0.0 < self.r_over_a < 0.5,
            "the hole radius must satisfy 0 < r/a < 0.5 (r >= a/2 makes neighbouring holes "
            "overlap and the solid fall apart)",
        )
        _check("Lattice", "inclusion", self.inclusion, self.inclusion in INCLUSIONS,
               f"choose from {', '.join(INCLUSIONS)}")
        if self.inclusion == "resonant":
            _check("Lattice", "core_r_over_a", self.core_r_over_a,
                   _finite(self.core_r_over_a) and 0 < self.core_r_over_a < self.r_over_a,
                   f"the lump must fit inside the hole: 0 < core_r_over_a < r_over_a = "
                   f"{self.r_over_a}")
            _check("Lattice", "bridge_width", self.bridge_width,
                   _finite(self.bridge_width) and 0 < self.bridge_width < self.core_r_over_a,
                   f"the bridges must be narrower than the lump: 0 < bridge_width < "
                   f"core_r_over_a = {self.core_r_over_a}")

    @property
    def ligament(self) -> float:
        """Narrowest solid width between neighbouring holes, in units of a."""
        return 1.0 - 2.0 * self.r_over_a

    @property
    def min_feature(self) -> float:
        """Narrowest solid or vacuum width of the unit cell (ligament, bridge, annulus)."""
        if self.inclusion == "resonant":
            return min(self.ligament, self.bridge_width, self.r_over_a - self.core_r_over_a)
        return self.ligament


# --------------------------------------------------------------------------- waveguide
@dataclass(frozen=True)
class Waveguide:
    """W1 line-defect waveguide: two half-crystals separated by a solid strip.

    Args:
        w: width of the inserted solid strip, in units of a (>= 0; 0 joins the halves).
        n_rows: lattice rows on each side of the strip.
        n_cols: lattice columns along the guide (the device length in a).
    """

    w: float = 0.7
    n_rows: int = 7
    n_cols: int = 21

    def __post_init__(self):
        _check("Waveguide", "w", self.w, _finite(self.w) and self.w >= 0,
               "strip width must be >= 0")
        _whole_cells("Waveguide", "n_rows", self.n_rows, minimum=1)
        _whole_cells("Waveguide", "n_cols", self.n_cols, minimum=1)


# --------------------------------------------------------------------------- cavity
@dataclass(frozen=True)
class Cavity:
    """Point-defect cavity: an N x N pixel cell replacing one lattice cell.

    Args:
        N: pixels per side (even, so the 8-fold symmetric encoding exists).
        H: intact rows of holes between the cavity and the strip (0, 1, 2, ...).
        column: column of the cavity counted from the left end of the crystal; ``None``
            puts it in the middle column.
        design: N x N array of 0 (vacuum) / 1 (solid), row 0 at the bottom (smallest y),
            column 0 at the left; ``None`` means all solid (the cell without its hole).
    """

    N: int = 30
    H: int = 2
    column: int | None = None
    design: np.ndarray | None = field(default=None, compare=False, repr=False)

    def __post_init__(self):
        _check(
            "Cavity",
            "N",
            self.N,
            isinstance(self.N, int) and not isinstance(self.N, bool) and self.N >= 2
            and self.N % 2 == 0,
            "pixels per side must be an even integer >= 2",
        )
        _whole_cells("Cavity", "H", self.H)
        if self.column is not None:
            _whole_cells("Cavity", "column", self.column)
        if self.design is not None:
            d = np.asarray(self.design)
            _check(
                "Cavity",
                "design",
                f"array of shape {d.shape}",
                d.shape == (self.N, self.N),
                f"must be an N x N = {self.N} x {self.N} array",
            )
            _check(
                "Cavity",
                "design",
                "array with values " + str(np.unique(d)[:5]),
                bool(np.isin(d, (0, 1)).all()),
                "pixels must be 0 (vacuum) or 1 (solid)",
            )
            d = d.astype(np.int8).copy()
            d.setflags(write=False)
            object.__setattr__(self, "design", d)

    @property
    def pixels(self) -> np.ndarray:
        """The design as an N x N int8 array (all solid when no design was given)."""
        if self.design is None:
            return np.ones((self.N, self.N), dtype=np.int8)
        return self.design


# --------------------------------------------------------------------------- ports
@dataclass(frozen=True)
class Ports:
    """Source line, flux lines and the output monitor, in units of a from the crystal's ends.

    Args:
        source_x: x of the line source, measured from the left end of the crystal.
        gamma_in_x: x of the input flux line Gamma_in, from the left end.
        gamma_out_x: x of the output flux line Gamma_out, measured from the RIGHT end.
        sigma_length: length of the output monitor area Sigma_out (2, 3 or 4 in the paper),
            which ends at the right end of the crystal.
    """

    source_x: float = 1.0
    gamma_in_x: float = 3.0
    gamma_out_x: float = 3.0
    sigma_length: float = 3.0

    def __post_init__(self):
        for name in ("source_x", "gamma_in_x", "gamma_out_x", "sigma_length"):
            _positive("Ports", name, getattr(self, name))
        _check(
            "Ports",
            "gamma_in_x",
            self.gamma_in_x,
            self.gamma_in_x > self.source_x,
            f"Gamma_in must lie downstream of the source (source_x = {self.source_x})",
        )


# --------------------------------------------------------------------------- PML
@dataclass(frozen=True)
class PML:
    """Perfectly matched layers on the four sides of the crystal.

    The lattice continues into every layer, so thicknesses are whole numbers of cells.

    Args:
        left, right, bottom, top: thickness of each layer, in lattice cells.
        profile: stretch profile ``"polynomial"``: s = 1 - i alpha (d/L)^order (frequency
            scaled by the solver).
        alpha: strength of the stretch.
        order: polynomial order of the profile.
    """

    left: int = 10
    right: int = 10
    bottom: int = 2
    top: int = 2
    profile: str = "polynomial"
    alpha: float = 1.0
    order: int = 3

    def __post_init__(self):
        for name in ("left", "right", "bottom", "top"):
            _whole_cells("PML", name, getattr(self, name), minimum=1)
        _check("PML", "profile", self.profile, self.profile in ("polynomial",),
               "allowed profiles: 'polynomial'")
        _positive("PML", "alpha", self.alpha)
        _count("PML", "order", self.order, minimum=1)


# --------------------------------------------------------------------------- resolution
@dataclass(frozen=True)
class Resolution:
    """Mesh and element resolution (lengths in a).

    Args:
        h_bulk: element size away from ligaments.
        ligament_elements: elements across the narrowest ligament between two holes.
        h_cavity: element size in the cavity cell; ``None`` uses one pixel (a/N) or h_bulk,
            whichever is smaller.
        degree: Lagrange degree of the displacement field.
        geometry_order: polynomial order of the mesh geometry (2 = curved hole boundaries).
        max_cells: refuse to mesh when the estimated triangle count exceeds this.
        mirror: mesh the device as two mirror halves about the vertical line through its
            cavity (the drop and raising filters are their own image under it), node for
            node: its modes are then exactly even or odd, and a near-degenerate pair of
            the cavity (one of each) is not mixed by the mesh's asymmetry. The condensed
            evaluator's exterior is meshed whole.
    """

    h_bulk: float = 0.1
    ligament_elements: int = 2
    h_cavity: float | None = None
    degree: int = 2
    geometry_order: int = 2
    max_cells: int = 5_000_000
    mirror: bool = False

    def __post_init__(self):
        _check("Resolution", "h_bulk", self.h_bulk,
               _finite(self.h_bulk) and 0 < self.h_bulk <= 1.0, "must lie in (0, 1] (units of a)")
        _count("Resolution", "ligament_elements", self.ligament_elements, minimum=1)
        if self.h_cavity is not None:
            _check("Resolution", "h_cavity", self.h_cavity,
                   _finite(self.h_cavity) and 0 < self.h_cavity <= 1.0,
                   "must lie in (0, 1] (units of a)")
        _check("Resolution", "degree", self.degree, self.degree in (1, 2, 3, 4),
               "Lagrange degree must be 1, 2, 3 or 4")
        _check("Resolution", "geometry_order", self.geometry_order,
               self.geometry_order in (1, 2), "geometry order must be 1 or 2")
        _count("Resolution", "max_cells", self.max_cells, minimum=1)
        _check("Resolution", "mirror", self.mirror, isinstance(self.mirror, bool),
               "must be true or false")

    def ligament_size(self, lattice: Lattice) -> float:
        """Element size at the ligaments of ``lattice``."""
        return min(self.h_bulk, lattice.ligament / self.ligament_elements)

    def cavity_size(self, N: int) -> float:
        """Element size inside an N x N pixel cavity."""
        h = self.h_cavity if self.h_cavity is not None else 1.0 / N
        return min(h, self.h_bulk)


# --------------------------------------------------------------------------- bands
_POLARIZATIONS = ("sh", "inplane")


@dataclass(frozen=True)
class Bands:
    """What ``pnc bands`` computes.

    Args:
        polarizations: any of ``"sh"`` (out-of-plane) and ``"inplane"`` (plane strain).
        path: high-symmetry points of the k path (``G``, ``X``, ``M``, ``Y``).
        n_per_segment: k-points per path segment.
        n_bands: bands computed on the unit cell.
        n_interior: k-points sampled inside the irreducible zone to check that the gap
            edges lie on the path (0 skips the check).
        supercell: also compute the waveguide dispersion on a one-column supercell.
        n_kx: k_x points over [0, pi/a] for the supercell.
        n_ky: k_y points over [0, pi/a] for the projected bulk bands.
        n_modes: supercell eigenvalues computed around mid-gap (guided and bulk).
        targets_sh, targets_inplane: target frequencies W to mark on the diagram.
    """

    polarizations: tuple[str, ...] = _POLARIZATIONS
    path: tuple[str, ...] = ("G", "X", "M", "G")
    n_per_segment: int = 12
    n_bands: int = 8
    n_interior: int = 0
    supercell: bool = True
    n_kx: int = 21
    n_ky: int = 7
    n_modes: int = 16
    targets_sh: tuple[float, ...] = (0.382547, 0.6263142, 0.7126512)
    targets_inplane: tuple[float, ...] = (0.394831, 0.5243017, 0.6102969)

    def __post_init__(self):
        for name in ("polarizations", "path", "targets_sh", "targets_inplane"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        _check("Bands", "polarizations", self.polarizations,
               len(self.polarizations) > 0 and set(self.polarizations) <= set(_POLARIZATIONS),
               f"choose from {', '.join(_POLARIZATIONS)}")
        _check("Bands", "path", self.path, len(self.path) >= 2
               and set(self.path) <= {"G", "X", "M", "Y"},
               "a k path needs at least 2 of the points G, X, M, Y")
        for name, minimum in (("n_per_segment", 1), ("n_bands", 2), ("n_interior", 0),
                              ("n_kx", 2), ("n_ky", 2), ("n_modes", 1)):
            _count("Bands", name, getattr(self, name), minimum=minimum)
        for name in ("targets_sh", "targets_inplane"):
            _check("Bands", name, getattr(self, name),
                   all(_finite(w) and w > 0 for w in getattr(self, name)),
                   "target frequencies must be > 0")


# --------------------------------------------------------------------------- spectra
@dataclass(frozen=True)
class Sweep:
    """A transmission spectrum: frequency range, adaptive refinement, solve budget.

    Args:
        polarization: ``"sh"`` or ``"inplane"`` (the P wave).
        W_min, W_max: range of the normalized frequency W.
        n_points: points of the initial uniform sweep.
        max_solves: bound on the number of frequencies solved (initial + refinement).
        min_fwhm_samples: refine until every resonance's FWHM holds this many samples.
        max_q: do not resolve resonances narrower than W0 / max_q.
        prominence: smallest dip depth / peak height in T that counts as a resonance.
        force: line-source amplitude.
        check_W: frequencies for ``--check-pml`` (empty: the paper's targets).
        eigen: also compute the complex eigenfrequency (and its Q) of every resonance.
        eigen_targets: more centres for the search of cavity modes in the window (besides
            its middle and the resonances seen): a wide window holding several narrow lines
            far apart, e.g. the two cavities of a hetero-structure (Fig. 15).
    """

    polarization: str = "sh"
    W_min: float = 0.60
    W_max: float = 0.65
    n_points: int = 26
    max_solves: int = 120
    min_fwhm_samples: int = 5
    max_q: float = 1e6
    prominence: float = 0.05
    force: float = 1.0
    check_W: tuple[float, ...] = ()
    eigen: bool = True
    eigen_targets: tuple[float, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "check_W", tuple(self.check_W))
        object.__setattr__(self, "eigen_targets", tuple(self.eigen_targets))
        _check("Sweep", "polarization", self.polarization, self.polarization in _POLARIZATIONS,
               f"choose from {', '.join(_POLARIZATIONS)}")
        for name in ("W_min", "W_max", "max_q", "force"):
            _check("Sweep", name, getattr(self, name),
                   _finite(getattr(self, name)) and getattr(self, name) > 0,
                   "frequencies and amplitudes must lie in (0, inf)")
        _check("Sweep", "W_max", self.W_max, self.W_max > self.W_min,
               f"the range is empty: W_max must exceed W_min = {self.W_min}")
        _count("Sweep", "n_points", self.n_points, minimum=2)
        _count("Sweep", "max_solves", self.max_solves, minimum=self.n_points)
        _count("Sweep", "min_fwhm_samples", self.min_fwhm_samples, minimum=1)
        _check("Sweep", "prominence", self.prominence,
               _finite(self.prominence) and 0 < self.prominence < 1, "must lie in (0, 1)")
        _check("Sweep", "check_W", self.check_W,
               all(_finite(w) and w > 0 for w in self.check_W), "frequencies must be > 0")
        _check("Sweep", "eigen_targets", self.eigen_targets,
               all(_finite(w) and self.W_min <= w <= self.W_max for w in self.eigen_targets),
               f"must lie in the range [{self.W_min}, {self.W_max}]")


# --------------------------------------------------------------------------- modes
@dataclass(frozen=True)
class ModeSearch:
    """What ``pnc mode`` looks for.

    Args:
        polarization: ``"sh"`` or ``"inplane"``.
        W_target: normalized frequency to search around (must lie in a band gap).
        nev: eigenpairs computed around the target.
        model: ``"device"`` (the configured device) or ``"crystal"`` (the cavity in the
            bulk crystal, centred, with PML all round: the cavity's own modes).
        n_cells: rings of lattice cells around the cavity for ``model = "crystal"``.
        pml_cells: PML thickness (cells) for ``model = "crystal"``.
    """

    polarization: str = "sh"
    W_target: float = 0.5958
    nev: int = 6
    model: str = "device"
    n_cells: int = 3
    pml_cells: int = 2

    def __post_init__(self):
        _check("ModeSearch", "polarization", self.polarization,
               self.polarization in _POLARIZATIONS, f"choose from {', '.join(_POLARIZATIONS)}")
        _check("ModeSearch", "W_target", self.W_target,
               _finite(self.W_target) and self.W_target > 0, "must lie in (0, inf)")
        _count("ModeSearch", "nev", self.nev, minimum=1)
        _check("ModeSearch", "model", self.model, self.model in ("device", "crystal"),
               "choose 'device' or 'crystal'")
        _whole_cells("ModeSearch", "n_cells", self.n_cells, minimum=1)
        _whole_cells("ModeSearch", "pml_cells", self.pml_cells, minimum=1)


# --------------------------------------------------------------------------- device families
@dataclass(frozen=True)
class RaisingFilter:
    """Two parallel W1 guides with one or two cavities between them (the paper's Fig. 16).

    The guided wave enters the upper guide from the left; a cavity couples it into the
    lower guide, whose right-hand port measures the raised power.

    Args:
        D: intact rows of holes between each cavity and its nearer guide.
        cavities: 1 (Fig. 16a: one cavity midway) or 2 (Fig. 16b: one below the upper guide,
            one above the lower guide).
        spacing: with two cavities, their centre-to-centre distance in rows (the paper's W).
        offset: with two cavities, the lower one's column offset from the upper one's.
        ends: ``None``: both guides cross the device (a four-port: the wave the cavity does
            not raise runs on along the upper guide). A whole number k >= 0: the upper guide
            ends k cells right of its cavity's column and the lower guide starts k cells
            left of its cavity's column, a row of plug holes closing each dead end (a
            waveguide-cavity-waveguide filter: the wave the cavity does not raise is
            reflected).
        plug_r_over_a: with ``ends``, the radius (in a) of the row of holes, one a cell on
            the strip's centre line, that takes the strip's place beyond each end and
            closes the guide.
    """

    D: int = 3
    cavities: int = 1
    spacing: int = 4
    offset: int = 0
    ends: int | None = None
    plug_r_over_a: float = 0.3

    def __post_init__(self):
        _whole_cells("RaisingFilter", "D", self.D, minimum=0)
        _check("RaisingFilter", "cavities", self.cavities, self.cavities in (1, 2),
               "choose 1 or 2 cavities")
        _whole_cells("RaisingFilter", "spacing", self.spacing, minimum=1)
        _check("RaisingFilter", "offset", self.offset, _finite(self.offset)
               and abs(self.offset - round(self.offset)) < 1e-9,
               "must be a whole number of lattice cells")
        if self.ends is not None:
            _whole_cells("RaisingFilter", "ends", self.ends, minimum=0)
        _check("RaisingFilter", "plug_r_over_a", self.plug_r_over_a,
               _finite(self.plug_r_over_a) and 0 < self.plug_r_over_a < 0.5,
               "must lie in (0, 0.5): a hole inside its cell")


@dataclass(frozen=True)
class TSplitter:
    """A W1 input guide that ends on a perpendicular guide: a T junction (Fig. 17).

    The input arm runs along x from the left; at ``junction`` cells it meets a vertical
    strip of the same width, which carries the power up and down to two output ports. The
    crystal right of the junction is centred on the input axis, so the device is mirror
    symmetric about it.

    Args:
        junction: length of the input arm in cells (the vertical strip starts there).
        n_right: lattice columns right of the vertical strip.
        cavity: put a pixel cavity (``[cavity]``) on the input axis right of the junction.
        gap: intact cells between the vertical strip and the cavity.
        port_offset: distance of the branch flux lines from the top and bottom PMLs.
    """

    junction: int = 7
    n_right: int = 4
    cavity: bool = False
    gap: int = 0
    port_offset: float = 3.0

    def __post_init__(self):
        _whole_cells("TSplitter", "junction", self.junction, minimum=1)
        _whole_cells("TSplitter", "n_right", self.n_right, minimum=1)
        _check("TSplitter", "cavity", self.cavity, isinstance(self.cavity, bool),
               "must be true or false")
        _whole_cells("TSplitter", "gap", self.gap, minimum=0)
        _positive("TSplitter", "port_offset", self.port_offset)


_INCIDENCE = ("left", "right")


@dataclass(frozen=True)
class Hetero:
    """Two drop-filter sections in series along one guide (the paper's Fig. 15).

    The left section uses ``[lattice]`` and ``[cavity]``; the right one this table's
    ``lattice`` and ``cavity`` sub-tables (e.g. the locally resonant lattice).

    Args:
        split: columns of the left section (the hetero-interface lies there); ``None``
            puts it in the middle.
        lattice: the right section's lattice.
        cavity: the right section's cavity (its ``column`` counts from the interface).
        incidence: ``"left"`` (source near the left end) or ``"right"``.
    """

    split: int | None = None
    lattice: Lattice = field(default_factory=Lattice)
    cavity: Cavity = field(default_factory=Cavity)
    incidence: str = "left"

    def __post_init__(self):
        if self.split is not None:
            _whole_cells("Hetero", "split", self.split, minimum=1)
        _check("Hetero", "lattice", type(self.lattice).__name__,
               isinstance(self.lattice, Lattice), "must be a [hetero.lattice] table")
        _check("Hetero", "cavity", type(self.cavity).__name__,
               isinstance(self.cavity, Cavity), "must be a [hetero.cavity] table")
        _check("Hetero", "incidence", self.incidence, self.incidence in _INCIDENCE,
               f"choose from {', '.join(_INCIDENCE)}")


# --------------------------------------------------------------------------- device
@dataclass(frozen=True)
class DeviceConfig:
    """Everything that defines one device model (what a TOML config file holds).

    Args:
        device: name of a registered device family
            (:data:`pncdolfinx.geometry.devices.FAMILIES`).
        material, lattice, waveguide, cavity, ports, pml, resolution: the shared tables;
            for the drop filter they are the whole device.
        options: the family's own parameters (its TOML table), e.g. :class:`RaisingFilter`;
            ``None`` for the drop filter and the unit cells.
    """

    device: str = "drop_filter"
    material: Material = field(default_factory=Material)
    lattice: Lattice = field(default_factory=Lattice)
    waveguide: Waveguide = field(default_factory=Waveguide)
    cavity: Cavity = field(default_factory=Cavity)
    ports: Ports = field(default_factory=Ports)
    pml: PML = field(default_factory=PML)
    resolution: Resolution = field(default_factory=Resolution)
    options: object = None

    def __post_init__(self):
        _check("DeviceConfig", "device", self.device, isinstance(self.device, str),
               "must be the name of a device family")
        for f in fields(self):
            if f.name in ("device", "options"):
                continue
            if not isinstance(getattr(self, f.name), f.default_factory):
                raise ParameterError(
                    f"DeviceConfig.{f.name} must be a {f.default_factory.__name__}, "
                    f"got {type(getattr(self, f.name)).__name__}"
                )
