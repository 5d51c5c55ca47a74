"""Joining sampled guided modes into branches."""

import numpy as np
import pytest

from pncdolfinx.analysis.dispersion import branch_crossings


def test_two_crossing_branches_of_opposite_parity():
    kx = np.linspace(0, np.pi, 11)
    up, down = 0.4 + 0.04 * kx, 0.5 - 0.04 * kx  # cross each other at k = 1.25
    modes = np.column_stack([np.minimum(up, down), np.maximum(up, down)])  # sorted per k
    parity = np.where(up < down, 1.0, -1.0)[:, None] * np.array([1.0, -1.0])
    guided = np.ones_like(modes, dtype=bool)
    hits = branch_crossings(kx, modes, guided, parity, 0.43)
    assert len(hits) == 2
    k_up = next(k for k, s in hits if s > 0)
    k_down = next(k for k, s in hits if s < 0)
    assert k_up == pytest.approx(0.75, abs=1e-9)  # 0.4 + 0.04 k = 0.43
    assert k_down == pytest.approx(1.75, abs=1e-9)  # 0.5 - 0.04 k = 0.43
    # sorted-index tracking would invent a crossing at the swap; parity tracking does not
    assert branch_crossings(kx, modes, guided, parity, 0.449) != []
    assert len(branch_crossings(kx, modes, guided, parity, 0.3)) == 0


def test_unguided_samples_break_a_branch():
    kx = np.linspace(0, 1, 5)
    modes = np.linspace(0.4, 0.5, 5)[:, None]
    guided = np.array([[True], [True], [False], [True], [True]])
    assert branch_crossings(kx, modes, guided, np.ones_like(modes), 0.46) == []
    assert len(branch_crossings(kx, modes, guided, np.ones_like(modes), 0.41)) == 1


def test_a_branch_entering_the_gap_between_samples_crosses_a_frequency_in_the_gap():
    # a steep branch: in the bulk bands (below the gap at 0.392) at the first sample,
    # guided at the second; W = 0.3948 lies in the gap, so the branch is guided where it
    # crosses W (the in-plane target of the paper's Fig. 9a, missed on a 21-point grid)
    kx = np.array([0.50, 0.55]) * np.pi
    modes = np.array([[0.3905], [0.4103]])
    guided = np.array([[False], [True]])
    parity = np.ones_like(modes)
    assert branch_crossings(kx, modes, guided, parity, 0.394831) == []  # gap unknown
    hits = branch_crossings(kx, modes, guided, parity, 0.394831, gap=(0.392, 0.617))
    assert len(hits) == 1
    k = 0.50 * np.pi + (0.394831 - 0.3905) / (0.4103 - 0.3905) * 0.05 * np.pi
    assert hits[0] == (pytest.approx(k, abs=1e-12), 1)
    # a frequency in the bulk bands: an unguided sample still breaks the branch
    assert branch_crossings(kx, modes, guided, parity, 0.391, gap=(0.392, 0.617)) == []
    # two guided samples on one branch count once, whichever side it is joined from
    assert len(branch_crossings(kx, modes, np.ones_like(guided), parity, 0.40,
                                gap=(0.392, 0.617))) == 1
