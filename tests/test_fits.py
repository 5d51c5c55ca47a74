"""Fano fit and AAA rational fit on synthetic line shapes with known parameters."""

import numpy as np
import pytest

from pncdolfinx.analysis.fano import fano, fit_fano
from pncdolfinx.analysis.rational import aaa, resonances_from_poles


@pytest.mark.parametrize("q", [0.0, 0.7, -1.8, 4.0])
def test_fano_fit_recovers_parameters_with_noise(q):
    W0, gamma = 0.6263142, 0.6263142 / 2e4
    W = W0 + np.linspace(-6, 6, 61) * gamma
    A = 0.9 / max(1.0, q**2)
    T = fano(W, W0, gamma, q, A, 0.05)
    rng = np.random.default_rng(1)
    T_noisy = T + 1e-3 * rng.standard_normal(len(W))
    fit = fit_fano(W, T_noisy)
    assert fit.W0 == pytest.approx(W0, abs=0.01 * gamma)
    assert fit.gamma == pytest.approx(gamma, rel=0.01)
    assert fit.q == pytest.approx(q, abs=max(0.01, 0.01 * abs(q)))
    assert fit.Q == pytest.approx(W0 / gamma, rel=0.01)
    assert 0 < fit.dgamma < 0.01 * gamma  # the reported uncertainty is small and positive
    assert fit.rms == pytest.approx(1e-3, rel=0.3)  # residual at the noise level


def test_aaa_recovers_two_poles():
    p1 = 0.6263142 + 1.5e-5j  # Q ~ 2e4
    p2 = 0.6281 + 4.0e-4j  # Q ~ 800
    W = np.linspace(0.624, 0.630, 40)
    t = 1.0 - 2e-5j / (W - p1) + (3e-4 + 1e-4j) / (W - p2) + 0.1 * (W - 0.627)
    r = aaa(W, t)
    assert np.max(np.abs(r(W) - t)) < 1e-12
    poles = r.poles()
    for p in (p1, p2):
        assert np.min(np.abs(poles - p)) < 1e-6 * abs(p)
    res = resonances_from_poles(poles, 0.624, 0.630)
    assert res[0][1] == pytest.approx(p1.real / (2 * p1.imag), rel=1e-4)


def test_bad_input():
    with pytest.raises(ValueError, match="at least 6 samples"):
        fit_fano([1, 2, 3], [1, 0, 1])
    with pytest.raises(ValueError, match="at least 2"):
        aaa([1.0], [1.0])
