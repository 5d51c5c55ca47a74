"""The locally resonant lattice of the paper's Figs. 11-14 (docs/locally_resonant.md)."""

import pytest

from pncdolfinx.bands import compute_bands
from pncdolfinx.params import Bands, DeviceConfig, Lattice, Resolution

#: Our choice of the cell drawn in the paper's Fig. 11 (examples/bands_resonant.toml).
RESONANT = Lattice(r_over_a=0.4748, inclusion="resonant", core_r_over_a=0.30,
                   bridge_width=0.06)
TARGET_SH = 0.5979998  # Fig. 14a
TARGET_P = 0.5976896  # Fig. 11


@pytest.fixture(scope="module")
def resonant_cell(mesh_cache):
    # coarse mesh: the gap edges lie within 1% of those at h = 0.05 a, 4 elements/ligament
    cfg = DeviceConfig(lattice=RESONANT, resolution=Resolution(h_bulk=0.2, ligament_elements=1))
    study = Bands(n_per_segment=4, n_bands=8, n_interior=4, supercell=False)
    return compute_bands(cfg, study, cache=mesh_cache).unit_cell


def test_resonant_geometry_is_meshable():
    assert RESONANT.min_feature >= 0.04  # ligament 0.0504, bridges 0.06, annulus 0.1748
    assert RESONANT.min_feature == pytest.approx(RESONANT.ligament)


@pytest.mark.parametrize(("pol", "target", "band"), [("sh", TARGET_SH, 1),
                                                      ("inplane", TARGET_P, 5)])
def test_targets_lie_deep_inside_complete_gaps(resonant_cell, pol, target, band):
    cell = resonant_cell[pol]
    assert cell.interior["edges_on_path"], cell.interior
    hits = [g for g in cell.gaps if g.lower < target < g.upper]
    assert len(hits) == 1, (pol, [g.to_dict() for g in cell.gaps])
    g = hits[0]
    # the gap opens above the lump's local-resonance bands (2 for SH, 6 in-plane) ...
    assert g.band == band
    # ... it is the widest one (the one pnc bands searches for guided modes) ...
    assert g.relative == max(h.relative for h in cell.gaps)
    # ... and the target sits far from both edges (measured: 30-40% of W)
    assert min(target - g.lower, g.upper - target) > 0.2 * target, g.to_dict()


def test_lump_lifts_the_inplane_gap_edge_above_the_hole_lattice(resonant_cell):
    # the plain hole lattice (r = 0.4748 a) has its in-plane gap at 0.392-0.616, only 3%
    # above the P target; the bridged lump pushes the upper edge to about 0.98
    g = max(resonant_cell["inplane"].gaps, key=lambda h: h.relative)
    assert g.upper > 0.9
    assert g.lower > 0.39
