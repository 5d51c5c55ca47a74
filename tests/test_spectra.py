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


def test_between_two_raising_peaks_there_is_no_drop():
    # Fig. 16b: two supermodes raise 25% each and the raise spectrum falls back to 0
    # between them; that gap is not a dip with a "100% drop"
    W = np.linspace(0.6259, 0.6262, 601)
    peak = lambda W0: 0.25 / (1 + ((W - W0) / 1e-6) ** 2)  # noqa: E731
    rs = find_resonances(W, peak(0.6260323) + peak(0.6261189))
    assert [r.kind for r in rs] == ["peak", "peak"]
    # a drop line on a broad dip's flank (Fig. 3c: R_A beside R_B) is still found
    T = lorentz_dip(W, 0.62605, 3e-5, depth=0.3) * lorentz_dip(W, 0.62610, 2e-6, depth=0.99)
    assert len([r for r in find_resonances(W, T) if r.kind == "dip"]) == 2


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


def test_dip_sampled_once_on_its_floor_stays_physical():
    # the spectrum of a remeshed optimized cavity (25 solves): one sample inside a dip far
    # narrower than the step. The 1/(y - base) parabola puts its vertex at T = -6.8; a dip
    # cannot go below 0, so its floor is held there (this used to end in a brentq error)
    W = np.array([0.62443526, 0.62474841, 0.62506157, 0.62537473, 0.62568789, 0.62600104,
                  0.62612631, 0.62625157, 0.62629541, 0.62630794, 0.62631232, 0.62631357,
                  0.62631420, 0.62631483, 0.62631608, 0.62632046, 0.62633299, 0.62637683,
                  0.62650209, 0.62662736, 0.62694051, 0.62725367, 0.62756683, 0.62787999,
                  0.62819314])
    T = np.array([0.99936, 0.99926, 0.99909, 0.99874, 0.99776, 0.99253, 0.98390, 0.27997,
                  0.44643, 0.65335, 0.70382, 0.71655, 0.72265, 0.72859, 0.73999, 0.77534,
                  0.84674, 0.94431, 0.98861, 0.99525, 0.99853, 0.99917, 0.99940, 0.99950,
                  0.99956])
    (r,) = [r for r in find_resonances(W, T) if r.kind == "dip"]
    assert 0.0 <= r.T0 <= T[7] and 0.0 <= r.efficiency <= 1.0
    assert W[6] < r.W0 < W[8]
    assert W[6] < r.W_left < r.W0 < r.W_right < W[-1]


def test_crossing_without_a_sign_change_returns_the_sample():
    # a peak narrower than the step whose vertex stands more than twice as high as its
    # best sample: the half level lies above sample p, and the next sample bounds the width
    from pncdolfinx.analysis.spectra import _crossing

    W = np.array([0.0, 1.0, 2.0, 3.0])
    assert _crossing(W, np.array([0.3, 0.2, 0.8, 1.0]), 0, 0.5, 1) == 1.0
    assert _crossing(W, np.array([1.0, 0.8, 0.2, 0.1]), 0, 0.5, 1) == pytest.approx(
        1.5, abs=0.3)  # a real crossing is still located between the samples


def test_a_transmission_above_one_is_warned_where_it_happens():
    # energy conservation: T <= 1 up to the flux lines' error (< 1%); Fig. 7 at H = 0 had
    # T = 850 at W = 0.538, outside the reference guide's band, with no warning
    from pncdolfinx.spectrum import excess_transmission

    W = np.linspace(0.538, 0.70, 9)
    assert excess_transmission(W, np.r_[np.full(8, 1.03), 0.2]) is None
    T = np.r_[850.0, 1.2, np.full(6, 0.99), 0.1]
    msg = excess_transmission(W, T)
    assert "2 of 9" in msg and "T = 850 at W = 0.5380000" in msg
    assert "[0.5380000, 0.5582500]" in msg
    assert excess_transmission(W, np.full(9, np.nan)) is None
