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


class TwoPoleModel:
    """A stand-in device: transmission ``two_poles`` plus a third, weakly coupled mode.

    The third mode (Q 3e5) carves a dip of 1e-4 only: the |T| analysis and the AAA fit
    drop it, but it is a cavity mode, and its complex eigenfrequency is known (``modes``).
    """

    dofs = 1
    W3, Q3 = W0 * (1 - 1.7e-3), 3e5

    def __init__(self):
        from mpi4py import MPI

        self.comm = MPI.COMM_SELF
        self.solves = 0
        self.eigensolves = 0

    def t(self, W):
        p3 = self.W3 + 0.5j * self.W3 / self.Q3
        return two_poles(W) - 1e-4 * (self.W3 / self.Q3) / (2j * (W - p3))

    def evaluate(self, W):
        self.solves += 1
        t = complex(self.t(W))
        return {"W": W, "phi_in": 1.0, "phi_out": abs(t) ** 2, "E": abs(t) ** 2,
                "phi_in_ref": 1.0, "phi_out_ref": 1.0, "u_out_re": t.real,
                "u_out_im": t.imag, "u_out_re_ref": 1.0, "u_out_im_ref": 0.0}

    def modes(self, W_target, nev=4):
        from pncdolfinx.params import omega_hat_from_W
        from pncdolfinx.solvers.modes import make_mode

        self.eigensolves += 1
        poles = [(W0, 1e4), (W0 * (1 + 1e-4), 1e5), (self.W3, self.Q3)]
        return [make_mode(complex(omega_hat_from_W(w)) * (1 - 0.5j / q), 0.9, None)
                for w, q in poles]


def test_complex_eigenfrequencies_seed_the_sampler():
    """A mode the samples do not show is sampled anyway, and reported resolved."""
    from pncdolfinx.params import DeviceConfig, Sweep
    from pncdolfinx.spectrum import compute_spectrum

    model = TwoPoleModel()
    sweep = Sweep(polarization="sh", W_min=W0 * 0.997, W_max=W0 * 1.003, n_points=13,
                  max_solves=80)
    spec = compute_spectrum(DeviceConfig(), sweep, model=model)
    assert model.solves <= 80 and model.eigensolves >= 1
    assert [m["Q"] for m in spec.modes] == pytest.approx([3e5, 1e4, 1e5])
    assert all(m["resolved"] for m in spec.modes), spec.modes
    weak = spec.modes[0]
    assert weak["samples_in_fwhm"] >= 5
    # without the eigenfrequencies nothing is sampled near the weak mode
    blind = compute_spectrum(DeviceConfig(), sweep, model=_NoModes(TwoPoleModel()))
    W = np.array(blind.W)
    assert np.sum(np.abs(W - weak["W0"]) <= 0.5 * weak["fwhm"]) == 0


def test_a_tight_budget_goes_to_the_known_modes_first():
    """The eigenfrequencies are sampled before the |T| refinement spends the budget.

    With 40 solves the |T| refinement alone would spend them all on the broad line (Q 1e4)
    and leave the two sharp modes (Q 1e5, 3e5) with no sample in their FWHM (the Fig. 13
    sweep did so); seeded first, the narrowest first, all three are resolved.
    """
    from pncdolfinx.params import DeviceConfig, Sweep
    from pncdolfinx.spectrum import compute_spectrum

    model = TwoPoleModel()
    sweep = Sweep(polarization="sh", W_min=W0 * 0.997, W_max=W0 * 1.003, n_points=13,
                  max_solves=40)
    spec = compute_spectrum(DeviceConfig(), sweep, model=model)
    assert model.solves <= 40
    assert [m["Q"] for m in spec.modes] == pytest.approx([3e5, 1e4, 1e5])
    assert all(m["resolved"] for m in spec.modes), spec.modes
    assert model.eigensolves == 1  # the window's centre is not searched twice


class _NoModes:
    """The same model without its eigenfrequencies."""

    def __init__(self, model):
        self.m = model
        self.comm, self.dofs = model.comm, model.dofs

    def evaluate(self, W):
        return self.m.evaluate(W)


@pytest.mark.parametrize(("est", "flag", "trust"), [
    # five estimates within 3%: the eigenfrequency is trusted, nothing flagged
    ({"fwhm": 1.00e4, "fano": 1.02e4, "rational": 1.01e4, "intensity": 0.99e4,
      "eigen": 1.01e4}, False, "eigen"),
    # all within 20%, but the width of the line is 14% off its pole (a narrow line on the
    # flank of a broad one, as the optimized SH cavity shows): flagged
    ({"fwhm": 8.26e4, "fano": 7.20e4, "rational": 7.22e4, "intensity": 7.05e4,
      "eigen": 7.22e4}, True, "eigen"),
    # a factor of two apart, no eigenfrequency: the resolved pole is trusted, flagged
    ({"fwhm": 1e4, "fano": 2e4, "rational": 1.1e4}, True, "rational"),
])
def test_q_agreement_flags_what_disagrees(est, flag, trust):
    from pncdolfinx.analysis.spectra import Resonance
    from pncdolfinx.spectrum import q_agreement

    r = Resonance("dip", W0, 0.0, W0 / est["fwhm"], est["fwhm"], 1.0, 7, W0, W0)
    a = q_agreement({k: {"Q": q} for k, q in est.items()}, r, 5)
    assert a["flag"] is flag and a["trust"] == trust
    assert a["Q"] == est[trust]


def test_a_line_without_a_pole_of_its_own_is_flagged():
    from pncdolfinx.analysis.spectra import Resonance
    from pncdolfinx.spectrum import q_agreement

    r = Resonance("peak", W0, 0.66, 5e-5, W0 / 5e-5, 0.66, 10, W0, W0)
    a = q_agreement({"fwhm": {"Q": W0 / 5e-5}, "own_pole": False}, r, 5)
    assert a["flag"] and a["trust"] == "none" and a["Q"] is None
    assert "no pole of its own" in a["why"]


#: the re-optimized Fig. 14a's remeshed pair: a bright line and, 19 of its linewidths above,
#: a dark one of 300 times its Q whose cavity stores 300 times the energy
Q_BRIGHT, Q_DARK = 1.56e5, 4.7e7


def _bright_and_dark():
    """The two dips sampled with their cavity energy: (spectrum, bright half width, its W)."""
    from pncdolfinx.analysis.spectra import find_resonances
    from pncdolfinx.spectrum import Spectrum

    w1, w2 = W0, W0 + 19 * W0 / Q_BRIGHT
    g1, g2 = w1 / (2 * Q_BRIGHT), w2 / (2 * Q_DARK)
    W = np.unique(np.concatenate([np.linspace(w1 - 8 * g1, w2 + 8 * g1, 200),
                                  w1 + g1 * np.linspace(-4, 4, 41),
                                  w2 + g2 * np.linspace(-12, 12, 241)]))
    lor = lambda w0, g: g**2 / ((W - w0) ** 2 + g**2)  # noqa: E731
    T = (1 - lor(w1, g1)) * (1 - lor(w2, g2))
    res = [r for r in find_resonances(W, T) if r.kind == "dip"]
    spec = Spectrum("sh", W, T, T, T, [{"W": float(w)} for w in W], res,
                    intensity=lor(w1, g1) + 300.0 * lor(w2, g2))
    return spec, g1, w1


def test_a_lines_intensity_q_is_its_own_peak_not_a_sharper_modes_elsewhere():
    """Fig. 14a re-optimized: a bright line (Q 1.6e5) and, 19 linewidths above it, a dark
    mode (Q 4.7e7) whose cavity energy is far higher. The bright line's intensity estimate
    is its own peak; the dark line's is its own."""
    from pncdolfinx.spectrum import _spectral_estimates

    q1, q2 = Q_BRIGHT, Q_DARK
    spec, g1, w1 = _bright_and_dark()
    got = {round(r.Q, -3): _spectral_estimates(spec, r, spec.T)["intensity"]
           for r in spec.resonances}
    assert len(got) == 2
    bright = next(v for k, v in got.items() if k < 1e6)
    dark = next(v for k, v in got.items() if k > 1e6)
    assert bright["W0"] == pytest.approx(w1, abs=0.1 * g1)
    assert bright["Q"] == pytest.approx(q1, rel=0.05)
    assert dark["Q"] == pytest.approx(q2, rel=0.05)


def test_reestimate_derives_a_saved_spectrums_estimates_again_and_keeps_the_solved_ones():
    """``converge.py --refresh`` on a spectrum saved with the old intensity estimate (the
    dark mode's peak for the bright line, which flagged it): the estimate is the line's own
    now, the eigenfrequency and the whole sweep's pole are kept, and the flag is lifted."""
    from pncdolfinx.spectrum import reestimate

    q1, q2 = Q_BRIGHT, Q_DARK
    spec, _, _ = _bright_and_dark()
    res = spec.resonances
    stale = {"W0": res[1].W0, "Q": q2}  # what the sweep-wide search picked for both lines
    spec.q_estimates = [{"fwhm": {"Q": r.Q}, "intensity": stale, "own_pole": True,
                         "rational": {"W0": r.W0, "Q": q, "fit": "whole sweep"},
                         "eigen": {"W0": r.W0, "Q": q}, "agreement": {"flag": True}}
                        for r, q in zip(res, (q1, q2), strict=True)]
    data = reestimate(spec.to_dict())
    bright = data["q_estimates"][0]
    assert bright["intensity"]["Q"] == pytest.approx(q1, rel=0.05)
    assert bright["eigen"] == {"W0": res[0].W0, "Q": q1}
    assert bright["rational"]["fit"] == "whole sweep"
    assert bright["agreement"]["flag"] is False and bright["agreement"]["Q"] == q1
    assert data["W"] == spec.to_dict()["W"] and data["resonances"] == spec.to_dict()["resonances"]
    # a spectrum saved without its samples (older, or reduced to its resonances) cannot be
    # derived again: it comes back as it was, its judged estimates with it
    reduced = {k: v for k, v in spec.to_dict().items() if k != "points"}
    assert reestimate(reduced) == reduced
