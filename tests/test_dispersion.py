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
