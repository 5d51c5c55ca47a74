"""Gap detection on synthetic band structures."""

import numpy as np
import pytest

from pncdolfinx.analysis.gaps import find_gaps, gaps_violated


def test_complete_gap_and_relative_width():
    k = np.linspace(0, 1, 11)
    bands = np.column_stack([0.3 * k, 0.5 + 0.1 * k, 0.55 + 0.3 * k])  # 2 and 3 overlap
    gaps = find_gaps(bands)
    assert len(gaps) == 1
    g = gaps[0]
    assert (g.lower, g.upper, g.band) == (pytest.approx(0.3), pytest.approx(0.5), 0)
    assert g.relative == pytest.approx(0.2 / 0.4)
    # the paper's definition: 0.346-0.781 is a 77.2% gap
    paper = find_gaps(np.array([[0.346, 0.781]]))[0]
    assert round(100 * paper.relative, 1) == 77.2


def test_crossing_bands_are_sorted_first():
    k = np.linspace(0, 1, 21)
    a, b = 0.2 + 0.2 * k, 0.4 - 0.2 * k  # cross at k = 0.5
    top = np.full_like(k, 0.9)
    assert len(find_gaps(np.column_stack([a, b, top]))) == 1
    assert find_gaps(np.column_stack([a, b, top]))[0].lower == pytest.approx(0.4)


def test_no_gap_and_bad_input():
    assert find_gaps(np.array([[0.1, 0.2], [0.25, 0.3]])) == []
    with pytest.raises(ValueError, match="n_bands >= 2"):
        find_gaps(np.zeros((3, 1)))


def test_interior_intrusion_detected():
    gaps = find_gaps(np.array([[0.3, 0.5], [0.2, 0.6]]))
    assert gaps_violated(gaps, np.array([[0.25, 0.55]])) == []
    bad = gaps_violated(gaps, np.array([[0.32, 0.6]]))
    assert len(bad) == 1 and bad[0][1] == pytest.approx(0.02)
