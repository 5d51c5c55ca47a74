"""Cavity modes too sharp for a sweep's max_q are reported, never dropped silently."""

from types import SimpleNamespace

from pncdolfinx.params import Sweep
from pncdolfinx.spectrum import eigen_seeds


def _mode(W, Q, fraction=0.35):
    return SimpleNamespace(W=complex(W, W / (2 * Q)), Q=Q, fraction=fraction)


class _Model:
    """Stands in for a device model: the same complex eigenfrequencies about any centre."""

    def __init__(self, modes):
        self._modes = modes

    def modes(self, W, nev=4):
        return self._modes


def test_a_mode_above_max_q_is_set_aside_and_reported():
    # Fig. 8: the Fig. 3b cavity moved to H = 3a has Q 8.1e6, above the default
    # max_q = 1e6; the sweep must not seed it (it cannot resolve it) and must say so
    sharp, ok = _mode(0.6260754, 8.13e6), _mode(0.6262, 3.2e5)
    bulk = _mode(0.6263, 20.0, fraction=0.0)  # not a cavity mode
    outside = _mode(0.63, 5e6)  # outside the window
    sweep = Sweep(polarization="sh", W_min=0.6244, W_max=0.6282)
    assert sweep.max_q == 1e6
    too_sharp = []
    seeds = eigen_seeds(_Model([sharp, ok, bulk, outside]), sweep, [], too_sharp=too_sharp)
    assert seeds == [ok]
    assert too_sharp == [sharp]
    # with a larger max_q the same mode is a seed
    wide = Sweep(polarization="sh", W_min=0.6244, W_max=0.6282, max_q=1e8)
    again = []
    assert eigen_seeds(_Model([sharp, ok]), wide, [], too_sharp=again) == [sharp, ok]
    assert again == []


class _NearModel:
    """A shift-invert search: only the modes within ``reach`` of the centre come back."""

    def __init__(self, modes, reach):
        self._modes, self._reach = modes, reach

    def modes(self, W, nev=4):
        return [m for m in self._modes if abs(m.W.real - W) < self._reach]


def test_eigen_targets_find_the_narrow_lines_of_a_wide_window():
    # Fig. 15: one window over both cavities of the hetero-structure, 0.594-0.630; the
    # search about its middle (0.612) reaches neither line, nor do the coarse samples
    left, right = _mode(0.62608, 3.2e5), _mode(0.59795, 2e5)
    model = _NearModel([left, right], reach=2e-3)
    sweep = Sweep(polarization="sh", W_min=0.594, W_max=0.630)
    assert eigen_seeds(model, sweep, []) == []
    aimed = Sweep(polarization="sh", W_min=0.594, W_max=0.630,
                  eigen_targets=[0.598, 0.626])
    assert eigen_seeds(model, aimed, []) == [right, left]


def test_eigen_targets_outside_the_window_are_refused():
    import pytest

    from pncdolfinx.params import ParameterError

    with pytest.raises(ParameterError, match="eigen_targets"):
        Sweep(polarization="sh", W_min=0.594, W_max=0.630, eigen_targets=[0.65])
