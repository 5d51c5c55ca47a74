"""Field pictures: a cavity 100x brighter than its guide shows both; glued pieces all drawn."""

import numpy as np
import pytest


def test_log_scale_keeps_a_dim_guide_visible():
    from pncdolfinx.viz import field_norm

    mag = np.array([1.0, 0.01, 0.0, np.nan])  # cavity, guide, hole, outside
    log, lin = field_norm(mag, "log"), field_norm(mag, "linear")
    assert log(0.01) == pytest.approx(1 / 3)  # three decades: the guide a third up
    assert lin(0.01) == pytest.approx(0.01)  # linear: black
    clip = field_norm(np.r_[np.full(99, 0.01), 1.0], "clip")
    assert clip.vmax == pytest.approx(0.01)  # the bright 1% saturates
    with pytest.raises(ValueError, match="choose from log, clip, linear"):
        field_norm(mag, "sqrt")


def test_log_scale_reaches_down_to_the_guide_beside_a_very_bright_cavity():
    # Fig. 9b's field: the guide's median |u| is 1.5e-4 of the cavity's maximum, the 90th
    # percentile of the device 4.9e-4; three fixed decades put the guide below the floor
    from pncdolfinx.viz import field_norm

    rng = np.random.default_rng(0)
    mag = np.r_[1.0, np.full(20, 0.1),  # the cavity
                rng.uniform(1e-4, 3e-4, 150),  # the guide, 15% of the device
                rng.uniform(1e-9, 1e-7, 829)]  # the crystal: evanescent
    norm = field_norm(mag, "log")
    assert norm.vmax == 1.0
    assert norm(1.5e-4) > 0.2  # the guide well above black ...
    assert norm(1e-7) == 0.0  # ... the crystal's evanescent tail at the floor
    assert norm.vmin >= 1e-6  # never deeper than six decades
    assert field_norm(np.r_[1.0, np.full(99, 1e-12)], "log").vmin == pytest.approx(1e-6)


def test_every_piece_of_a_glued_field_is_rendered_and_cropped(tmp_path):
    """Two meshes tiling [0, 2] x [0, 1] (an exterior and a cavity piece), |u| = 1e-2 and 1.

    The rendering must show both halves in colour (neither white nor the log scale's
    black), and cropping to [0, 2] x [0, 1] leaves no empty margin above or below.
    """
    import dolfinx.fem
    import dolfinx.mesh
    from mpi4py import MPI
    from PIL import Image

    from pncdolfinx.viz import render_field_pyvista

    if MPI.COMM_WORLD.size > 1:
        pytest.skip("serial rendering")
    pieces = []
    for x0, value in ((0.0, 0.01), (1.0, 1.0)):
        m = dolfinx.mesh.create_rectangle(MPI.COMM_SELF, [[x0, 0.0], [x0 + 1.0, 1.0]], [8, 8])
        f = dolfinx.fem.Function(dolfinx.fem.functionspace(m, ("Lagrange", 2)))
        f.x.array[:] = value
        pieces.append(f)
    out = render_field_pyvista(tuple(pieces), tmp_path / "f.png", box=(0.0, 0.0, 2.0, 1.0))
    img = np.asarray(Image.open(out).convert("RGB"), dtype=float)
    h, w, _ = img.shape
    row = img[int(0.4 * h)]  # a row through both pieces, above the scalar bar
    left, right = row[int(0.25 * w)], row[int(0.75 * w)]
    assert all(np.ptp(px) > 30 or px.max() < 250 for px in (left, right))  # not white
    assert left.sum() > 60 and right.sum() > 300  # the dim piece is not black on log scale
    assert np.abs(left - right).sum() > 100  # and the two differ
    column = img[:, int(0.5 * w)].sum(axis=1)
    assert (column[: int(0.1 * h)] < 740).mean() > 0.9  # field up to the top edge


def test_the_pixel_cavity_piece_leaves_void_pixels_out():
    """A ring design: its field restricted to the solid pixels equals the field there, and
    the sampled picture has NaN (vacuum, white) in the void centre, not u = 0."""
    from types import SimpleNamespace

    import dolfinx.fem

    from pncdolfinx.optimize.pixels import PixelCell
    from pncdolfinx.solvers.sampling import sample_on_grid

    rect = SimpleNamespace(x0=0.0, y0=0.0, x1=1.0, y1=1.0)
    pc = PixelCell(rect, 6, polarization="sh")
    w = np.ones((6, 6))
    w[2:4, 2:4] = 0.0  # a void centre
    f = dolfinx.fem.Function(pc.V)
    f.interpolate(lambda x: 1.0 + x[0] + 2 * x[1] ** 2)
    g = pc.solid_piece(f, w.ravel())
    grid = sample_on_grid(g, rect, n=60)
    u = grid["u"][..., 0]
    X, Y = np.meshgrid(grid["x"], grid["y"])
    inside = (abs(X - 0.5) < 0.15) & (abs(Y - 0.5) < 0.15)
    assert np.isnan(u[inside]).all()
    ring = np.isfinite(u)
    assert ring.sum() > 0.7 * u.size
    assert np.allclose(u[ring], 1.0 + X[ring] + 2 * Y[ring] ** 2, atol=1e-10)  # P2 exact
    assert pc.solid_piece(f, np.ones(36)) is f


def test_an_extremum_without_a_pole_is_not_listed_as_a_raising_line():
    """The maximum of T between two close dips (own_pole False) gets no Q nor efficiency."""
    from pncdolfinx.viz import resonance_rows

    dip = {"kind": "dip", "W0": 0.5978861, "T0": 0.0, "Q": 9.9e4, "efficiency": 1.0}
    bump = {"kind": "peak", "W0": 0.6259827, "T0": 1.004, "Q": 812.0, "efficiency": 1.004}
    data = {"resonances": [dip, bump],
            "q_estimates": [{"agreement": {"trust": "eigen", "flag": True}},
                            {"agreement": {"trust": "none", "flag": True}}]}
    rows = resonance_rows(data)
    assert rows[0].endswith("drop 100.0% !")
    assert "between lines (no pole)" in rows[1]
    assert "raise" not in rows[1] and "Q" not in rows[1]
