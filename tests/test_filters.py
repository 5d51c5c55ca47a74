"""Abuttal filter and minimum-width constraint of pixel designs."""

import numpy as np
import pytest
from scipy import ndimage

from pncdolfinx.geometry import design as dz
from pncdolfinx.optimize import filters as fl
from pncdolfinx.params import ParameterError

CROSS = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]])


def solid_neighbours(d):
    """Oracle: solid edge-neighbours, the outside of the cell counting as solid."""
    return ndimage.convolve(d.astype(int), CROSS, mode="constant", cval=1)


def random_symmetric(rng, N):
    p = rng.uniform(0.2, 0.8)
    return dz.decode((rng.random(dz.gene_count(N)) < p).astype(np.int8), N)


def blank(N=10):
    return np.zeros((N, N), dtype=np.int8)


# --------------------------------------------------------------------------- minimum width
def test_min_width_pixels():
    assert fl.min_width_pixels(30) == 1
    assert fl.min_width_pixels(60) == 2
    assert fl.min_width_pixels(8) == 1  # never below one pixel
    assert fl.min_width_pixels(90) == 3
    assert fl.min_width_pixels(60, e_star=0.05) == 3
    with pytest.raises(ParameterError, match=r"N = 0 is invalid"):
        fl.min_width_pixels(0)
    with pytest.raises(ParameterError, match=r"e_star = -0.1 is invalid: must satisfy 0 <"):
        fl.min_width_pixels(30, e_star=-0.1)
    with pytest.raises(ParameterError, match=r"e_pixels = 0 is invalid"):
        fl.min_width_violation(blank(), 0)


def test_hinge_violates_at_one_pixel():
    d = blank()
    d[4, 4] = d[5, 5] = 1  # corner-only contact, other two pixels of the block vacuum
    assert fl.min_width_violation(d, 1) == 2
    assert not fl.check_min_width(d, 1)
    d2 = blank()
    d2[4, 5] = d2[5, 4] = 1  # the other diagonal
    assert fl.min_width_violation(d2, 1) == 2
    # two 2x2 solid blocks touching at a corner: fine for the opening, but still a hinge
    d3 = blank()
    d3[2:4, 2:4] = d3[4:6, 4:6] = 1
    assert fl.min_width_violation(d3, 1) == 2
    assert fl.min_width_violation(d3, 2) == 2
    # the same blocks joined by an edge: no hinge
    d3[4, 3] = 1
    assert fl.check_min_width(d3, 1)


def test_one_pixel_bar():
    d = blank()
    d[2:8, 4] = 1  # vertical bar, one pixel wide, floating in vacuum
    assert fl.check_min_width(d, 1)
    assert fl.min_width_violation(d, 1) == 0
    assert fl.min_width_violation(d, 2) == 6
    assert fl.feasibility_penalty(d, 2) == pytest.approx(6 / 100)
    assert fl.feasibility_penalty(d, 1) == 0.0


def test_two_pixel_bar():
    d = blank()
    d[2:8, 4:6] = 1
    assert fl.check_min_width(d, 2)
    assert fl.feasibility_penalty(d, 2) == 0.0
    assert fl.min_width_violation(d, 3) == 12  # too thin for three pixels


def test_bars_at_the_cell_border():
    # a one-pixel layer against the cell border thickens the (solid) lattice wall: allowed
    d = blank()
    d[0, :] = 1
    assert fl.check_min_width(d, 2)
    # a one-pixel bar sticking out of the border is a thin bar, down to its root: a 2x2
    # block over the root pixel reaching into the lattice still contains a vacuum pixel
    d = blank()
    d[0:5, 4] = 1
    assert fl.min_width_violation(d, 2) == 5
    d[0, 3] = d[0, 5] = 1  # widen the root along the wall: it is covered now
    assert fl.min_width_violation(d, 2) == 4
    assert fl.check_min_width(d, 1)


def test_opening_matches_brute_force():
    rng = np.random.default_rng(7)

    def brute(s, e):
        p = np.pad(s, e, constant_values=1)
        cov = np.zeros_like(p)
        for i in range(p.shape[0] - e + 1):
            for j in range(p.shape[1] - e + 1):
                if p[i:i + e, j:j + e].all():
                    cov[i:i + e, j:j + e] = 1
        return s.astype(bool) & ~cov[e:-e, e:-e].astype(bool)

    for _ in range(60):
        s = (rng.random((10, 10)) < rng.uniform(0.3, 0.9)).astype(np.int8)
        for e in (2, 3):
            expected = brute(s, e) | fl.hinge_pixels(s)
            assert np.array_equal(fl.min_width_violations(s, e), expected)


def test_refined_feasible_design_stays_feasible():
    # a 30x30 design without hinges, refined to 60x60, satisfies the 2-pixel width
    rng = np.random.default_rng(3)
    n_checked = 0
    for _ in range(40):
        d30 = fl.abuttal_filter(random_symmetric(rng, 30))
        if not fl.check_min_width(d30, fl.min_width_pixels(30)):
            continue
        n_checked += 1
        assert fl.check_min_width(dz.refine(d30), fl.min_width_pixels(60))
    assert n_checked >= 5


# --------------------------------------------------------------------------- abuttal filter
def test_removes_lonely_solid_and_fills_single_voids():
    d = blank()
    d[5, 5] = 1  # solid pixel without a solid edge-neighbour
    d[0, 3] = 1  # on the border: touches the solid lattice, kept
    out = fl.abuttal_filter(d)
    assert out[5, 5] == 0 and out[0, 3] == 1
    # single void inside solid, and a single void at the border (outside counts as solid)
    s = np.ones((10, 10), dtype=np.int8)
    s[3:7, 3:7] = 0  # the main cavity
    s[1, 8] = 0
    s[0, 0] = 0
    out = fl.abuttal_filter(s, fill_enclosed=False)
    assert out[1, 8] == 1 and out[0, 0] == 1
    assert not out[3:7, 3:7].any()


def test_secondary_voids_filled_main_cavity_kept():
    d = np.ones((12, 12), dtype=np.int8)
    d[3:9, 3:9] = 0  # main cavity, 36 pixels, not touching the border
    d[0:2, 0:2] = 0  # a 4-pixel secondary void in each corner
    d[0:2, 10:12] = 0
    d[10:12, 0:2] = 0
    d[10:12, 10:12] = 0
    assert dz.is_square_symmetric(d)
    out = fl.abuttal_filter(d)
    assert out.dtype == np.int8
    assert not out[3:9, 3:9].any()
    assert out.sum() == 144 - 36
    kept = fl.abuttal_filter(d, fill_enclosed=False)
    assert np.array_equal(kept, d)


def test_lattice_hole_is_kept():
    # the plain lattice cell (hole r = 0.4748 a) is a fixed point: the hole does not touch
    # the cell border, so "vacuum not connected to the border" would have filled it
    N = 30
    i, j = np.indices((N, N))
    hole = (np.hypot((j + 0.5) / N - 0.5, (i + 0.5) / N - 0.5) > 0.4748).astype(np.int8)
    assert 0 < hole.sum() < N * N / 2
    assert np.array_equal(fl.abuttal_filter(hole), hole)
    assert fl.check_min_width(hole, 1)


def test_floating_island_removed_and_input_untouched():
    d = blank(12)
    d[4:8, 4:8] = 1  # a solid block floating in the cavity
    d[0, :] = 1
    before = d.copy()
    out = fl.abuttal_filter(d)
    assert np.array_equal(d, before)
    assert not out[4:8, 4:8].any()
    assert out[0].all()


@pytest.mark.parametrize("N", [8, 30, 60])
@pytest.mark.parametrize("fill_enclosed", [True, False])
def test_filter_properties_on_random_designs(N, fill_enclosed):
    rng = np.random.default_rng(N + 1000 * fill_enclosed)
    changed = 0
    for _ in range(40 if N < 60 else 20):
        d = random_symmetric(rng, N)
        out = fl.abuttal_filter(d, fill_enclosed=fill_enclosed)
        changed += not np.array_equal(out, d)
        assert out.dtype == np.int8 and out.shape == (N, N)
        assert np.array_equal(fl.abuttal_filter(out, fill_enclosed=fill_enclosed), out)
        assert dz.is_square_symmetric(out)
        nb = solid_neighbours(out)
        assert not ((out == 1) & (nb == 0)).any(), "isolated solid pixel left"
        assert not ((out == 0) & (nb == 4)).any(), "single enclosed void left"
        assert not dz.solid_islands(out).any()
        if fill_enclosed:
            labels, n = ndimage.label(out == 0, structure=ndimage.generate_binary_structure(2, 1))
            sizes = np.bincount(labels.ravel())[1:]
            assert n == 0 or sizes.min() == sizes.max(), "a secondary void was kept"
    assert changed > 0
