"""Square-symmetric pixel designs: encoding, symmetry, refinement, connectivity."""

import numpy as np
import pytest

from pncdolfinx.geometry import design as dz


@pytest.mark.parametrize("N", range(2, 61, 2))
def test_round_trip_and_symmetry(N):
    rng = np.random.default_rng(N)
    genes = rng.integers(0, 2, dz.gene_count(N))
    d = dz.decode(genes, N)
    assert d.shape == (N, N)
    images = dz.symmetry_images(d)
    assert len(images) == 8
    assert all(np.array_equal(img, d) for img in images)
    assert np.array_equal(dz.encode(d), genes)


def test_gene_counts():
    assert dz.gene_count(30) == 120
    assert dz.gene_count(60) == 465
    assert dz.gene_count(2) == 1


def test_every_gene_matters():
    # each gene controls a distinct orbit of the symmetry group: flipping one changes 4 or 8
    N = 8
    base = dz.decode(np.zeros(dz.gene_count(N), dtype=int), N)
    sizes = []
    for k in range(dz.gene_count(N)):
        g = np.zeros(dz.gene_count(N), dtype=int)
        g[k] = 1
        sizes.append(int((dz.decode(g, N) != base).sum()))
    assert set(sizes) == {4, 8}
    assert sum(sizes) == N * N


def test_encode_rejects_asymmetric():
    d = np.ones((4, 4), dtype=int)
    d[0, 1] = 0
    with pytest.raises(dz.DesignError, match="not invariant"):
        dz.encode(d)


def test_bad_genes():
    with pytest.raises(dz.DesignError, match="needs 6 genes"):
        dz.decode(np.zeros(5), 6)
    with pytest.raises(dz.DesignError, match="even integer"):
        dz.gene_count(5)


def test_refine_30_to_60():
    rng = np.random.default_rng(1)
    d30 = dz.decode(rng.integers(0, 2, 120), 30)
    d60 = dz.refine(d30)
    assert d60.shape == (60, 60)
    assert dz.is_square_symmetric(d60)
    assert np.array_equal(d60[::2, ::2], d30)
    assert d60.sum() == 4 * d30.sum()


def test_islands_and_repair():
    d = np.zeros((6, 6), dtype=np.int8)
    d[2:4, 2:4] = 1  # floating solid block in a vacuum cell
    with pytest.raises(dz.DesignError, match="1 solid island.*remove them from the design"):
        dz.check_connected(d)
    assert dz.check_connected(d, repair=True).sum() == 0
    d[1, 1] = 1  # corner contact only... still floating (no path to the boundary)
    assert dz.solid_islands(d).sum() == 5
    d[0, 0] = 1  # now a diagonal chain reaches the boundary: connected through corners
    assert dz.solid_islands(d).sum() == 0
    assert dz.check_connected(dz.checkerboard(6)).sum() == 18


def test_checkerboard_symmetries():
    for N in (2, 6, 30):
        c = dz.checkerboard(N)
        assert np.array_equal(c, c.T) and np.array_equal(c, np.rot90(c, 2))
        assert not dz.is_square_symmetric(c)  # x mirror swaps the colours for even N
        assert c.sum() == N * N // 2
