"""Pole-guided sampling: two close resonances of very different Q, found and resolved."""

import numpy as np
import pytest

from pncdolfinx.analysis.poles import fit_poles, pole_points, sample_poles

W0 = 0.6263


def two_poles(W, q1=1e4, q2=1e5, sep=1.0):
    """A Fano background plus a broad and a narrow resonance one broad linewidth apart."""
    p1 = W0 + 0.5j * W0 / q1
    p2 = W0 + sep * W0 / q1 + 0.5j * W0 / q2
    W = np.asarray(W, dtype=float)
    return (0.9 + 0.3j + 2.0 * (W - W0)
            - 0.8 * (W0 / q1) / (2j * (W - p1)) * (0.5 + 0.5j)
            - 0.6 * (W0 / q2) / (2j * (W - p2)))


def test_sampler_finds_both_poles_within_60_solves():
    calls = []

    def f(W):
        calls.append(W)
        return two_poles(W)

    *_, poles = sample_poles(f, W0 * 0.997, W0 * 1.003, n_initial=13, max_solves=60)
    assert len(calls) <= 60
    found = sorted(poles, key=lambda p: p.Q)
    assert len(found) == 2, found
    assert found[0].Q == pytest.approx(1e4, rel=0.05)
    assert found[1].Q == pytest.approx(1e5, rel=0.05)
    assert found[1].W0 == pytest.approx(W0 * (1 + 1e-4), rel=1e-7)
    assert all(p.resolved(5) for p in found)  # each FWHM sampled 5 times at least


def test_uniform_sampling_alone_misses_the_narrow_one():
    """The reason for the sampler: 13 uniform points hold no sample in either FWHM."""
    W = np.linspace(W0 * 0.997, W0 * 1.003, 13)
    assert np.sum(np.abs(W - W0 * (1 + 1e-4)) < 0.5 * W0 / 1e5) == 0
    poles = fit_poles(W, two_poles(W), W.min(), W.max())
    assert not all(p.resolved(5) for p in poles)
    assert len(pole_points(W, poles)) > 0


def test_spurious_poles_of_noise_are_dropped():
    rng = np.random.default_rng(0)
    W = np.linspace(0.6, 0.61, 30)
    t = 1.0 + 0.01 * (W - 0.6) + 1e-9 * rng.standard_normal(30)
    assert fit_poles(W, t, 0.6, 0.61) == []
