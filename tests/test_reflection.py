"""Bloch-wave fit: recovers a known reflection from synthetic samples."""

import numpy as np
import pytest

from pncdolfinx.analysis.reflection import fit_bloch_waves


@pytest.mark.parametrize("R", [0.0, 1e-4, 0.01, 0.2])
def test_recovers_reflection(R):
    k = 0.7 * np.pi
    n = np.arange(12)
    u = 1.3 * np.exp(-1j * k * n) + np.sqrt(R) * 1.3 * np.exp(0.4j) * np.exp(1j * k * n)
    fit = fit_bloch_waves(u)
    assert fit.reflection == pytest.approx(R, abs=1e-10)
    assert fit.k == pytest.approx(k, rel=1e-10)
    assert fit.residual < 1e-10


def test_noise_and_errors():
    rng = np.random.default_rng(0)
    n = np.arange(20)
    u = np.exp(-0.3j * np.pi * n) + 0.05 * np.exp(0.3j * np.pi * n)
    u += 1e-4 * (rng.standard_normal(20) + 1j * rng.standard_normal(20))
    assert fit_bloch_waves(u).reflection == pytest.approx(0.0025, rel=0.05)
    with pytest.raises(ValueError, match="at least 4"):
        fit_bloch_waves(u[:3])
    with pytest.raises(ValueError, match="not a propagating Bloch wave"):
        fit_bloch_waves(np.exp(-0.5 * n))
