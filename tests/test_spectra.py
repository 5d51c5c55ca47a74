"""Resonance detection, FWHM and adaptive refinement on synthetic line shapes."""

import numpy as np
import pytest

from pncdolfinx.analysis.spectra import find_resonances, refinement_points


def lorentz_dip(W, W0, gamma, depth=0.95):
    return 1.0 - depth / (1.0 + (2 * (W - W0) / gamma) ** 2)


def test_lorentzian_dip_fwhm_q_and_efficiency():
    W0, gamma = 0.6263, 1e-4
    W = np.linspace(W0 - 50 * gamma, W0 + 50 * gamma, 2001)  # base within 1e-4 of 1
    (r,) = find_resonances(W, lorentz_dip(W, W0, gamma))
    assert r.kind == "dip"
    assert r.W0 == pytest.approx(W0, abs=1e-6)
    assert r.fwhm == pytest.approx(gamma, rel=1e-3)
    assert r.Q == pytest.approx(W0 / gamma, rel=1e-3)
    assert r.efficiency == pytest.approx(0.95, abs=1e-6)
    assert r.samples_in_fwhm >= 5


def test_peak_is_a_raising_resonance():
    W = np.linspace(0.5, 0.7, 401)
    T = 0.1 + 0.8 / (1 + ((W - 0.6) / 0.005) ** 2)
    (r,) = find_resonances(W, T)
    assert r.kind == "peak" and r.efficiency == pytest.approx(0.9, abs=1e-4)
    assert r.fwhm == pytest.approx(0.01, rel=1e-2)


def test_adaptive_refinement_converges_to_q():
    W0, gamma = 0.6263, 0.6263 / 2e5  # Q = 2e5
    W = np.linspace(0.62, 0.63, 21)
    W = np.sort(np.append(W, W0 + 0.1 * gamma))  # the coarse grid touches the dip once
    solves = 0
    for _ in range(20):
        res = find_resonances(W, lorentz_dip(W, W0, gamma))
        new = refinement_points(W, res)
        if not len(new):
            break
        solves += len(new)
        W = np.sort(np.concatenate([W, new]))
    (r,) = find_resonances(W, lorentz_dip(W, W0, gamma))
    assert r.samples_in_fwhm >= 5
    assert r.Q == pytest.approx(2e5, rel=0.05)
    assert solves < 120


def test_bad_input():
    with pytest.raises(ValueError, match="strictly increasing"):
        find_resonances([0.3, 0.2, 0.4], [1, 0, 1])
    assert find_resonances([0.1, 0.2], [1, 1]) == []


def test_crossing_without_a_sign_change_returns_the_sample():
    # the walk starts below the level (seen on a remeshed optimized cavity's sparse
    # spectrum): no bracket, so the neighbouring sample, not a brentq error
    from pncdolfinx.analysis.spectra import _crossing

    W = np.array([0.0, 1.0, 2.0, 3.0])
    assert _crossing(W, np.array([0.3, 0.2, 0.8, 1.0]), 0, 0.5, 1) == 1.0
    assert _crossing(W, np.array([1.0, 0.8, 0.2, 0.1]), 0, 0.5, 1) == pytest.approx(
        1.5, abs=0.3)  # a real crossing is still located between the samples
