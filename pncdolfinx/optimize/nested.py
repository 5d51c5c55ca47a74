"""Nested dissection of the pixel grid: the cavity condensed onto its sides with dense LAPACK.

The structured mesh of :class:`~pncdolfinx.optimize.pixels.PixelCell` is the same in every
pixel, so the cavity's operator can be condensed onto the cell's sides without a sparse
solver. Each pixel's interior dofs are eliminated first (every pixel at once, one batched
solve); then blocks of pixels are merged two by two along the longer side, and the dofs a
merge leaves inside the merged block are eliminated:

    S_block = A_bb - A_bi A_ii^-1 A_ib.

Blocks of one shape at one level are translates of each other, so their merges share one
index map and run as one batched LAPACK call. At the top the whole cell's Schur complement
onto its sides, the cavity's Dirichlet-to-Neumann matrix, is left. This is the elimination
a multifrontal solver does with a nested-dissection ordering, but the fronts are formed by
index maps computed once, and the large top fronts run at dense-BLAS speed.

A design with the cell's mirror symmetries (the GA's 1/8 symmetry has them) needs one
quadrant only: the other three are its mirror images. A block merged with its own mirror
image has an operator that commutes with the mirror, so the merge splits into the
mirror-even and mirror-odd parts (u_x changes sign under x -> -x in plane), each about a
quarter of the elimination work, and neither needs the image's matrix.

Interior dofs that no pixel of nonzero weight touches are decoupled by u = 0, as in
:meth:`PixelCell.values`, so the result is algebraically the Schur complement of the
assembled cavity matrix (tested against a sparse direct solve).
"""

from __future__ import annotations

import numpy as np

__all__ = ["GridCondensation"]


class _Batch:
    """Blocks of one shape: their boundary dofs (canonical order) and Schur complements."""

    __slots__ = ("S", "dofs")

    def __init__(self, dofs: np.ndarray, S: np.ndarray):
        self.dofs, self.S = dofs, S


class GridCondensation:
    """Condense a :class:`~pncdolfinx.optimize.pixels.PixelCell` operator onto the cell's sides.

    Args:
        cell: the pixel cell (its mesh, dofs and pixel matrices).

    Attributes:
        sides: the cell dofs on its four sides, in the order of :meth:`schur`'s result.
    """

    def __init__(self, cell):
        self.cell = cell
        M, h = cell.M, cell.h
        r = cell.rect
        # integer coordinates of every dof (in units of h / 2^20), with its component
        self._ij = np.rint(np.column_stack([(cell.coords[:, 0] - r.x0) / h,
                                            (cell.coords[:, 1] - r.y0) / h]) * 2**20
                           ).astype(np.int64)
        self._comp = np.arange(cell.n_dofs) % cell.bs
        self._unit = 2**20
        # per pixel: its dofs on the pixel's sides (canonical order) and inside it
        rel = self._ij[cell.pixel_dofs] - self._origin(np.arange(M * M))[:, None, :]
        on_side = ((rel == 0) | (rel == self._unit)).any(axis=2)
        if not (on_side == on_side[0]).all():
            raise RuntimeError("pixels of the two diagonals place their side dofs differently")
        side0 = np.flatnonzero(on_side[0])
        inner0 = np.flatnonzero(~on_side[0])
        dofs0 = cell.pixel_dofs[:, side0]
        # canonical order of a block's dofs: by (y, x, component) relative to its origin
        order = self._canonical(dofs0[0], self._origin(np.array([0]))[0])
        same = [np.array_equal(self._key(dofs0[p][order], self._origin(np.array([p]))[0]),
                               self._key(dofs0[0][order], self._origin(np.array([0]))[0]))
                for p in (0, 1)]
        if not all(same):
            raise RuntimeError("the pixel's side dofs are not translation invariant")
        self._leaf_side = side0[order]
        self._leaf_inner = inner0
        self._leaf_dofs = cell.pixel_dofs[:, self._leaf_side]
        self._maps: dict = {}
        self._share = np.bincount(cell.pixel_dofs.ravel(), minlength=cell.n_dofs)
        self._solid = None
        self.sides = np.sort(cell.boundary())
        # mirror images of the dofs: x -> 1 - x and y -> 1 - y (with the sign of u_x, u_y)
        self._mirror = [self._mirror_map(axis) for axis in (0, 1)]

    # ------------------------------------------------------------------ geometry
    def _origin(self, pixels: np.ndarray) -> np.ndarray:
        M = self.cell.M
        return np.column_stack([pixels % M, pixels // M]).astype(np.int64) * self._unit

    def _key(self, dofs: np.ndarray, origin: np.ndarray) -> np.ndarray:
        rel = self._ij[dofs] - origin
        return np.column_stack([rel[:, 1], rel[:, 0], self._comp[dofs]])

    def _canonical(self, dofs: np.ndarray, origin: np.ndarray) -> np.ndarray:
        k = self._key(dofs, origin)
        return np.lexsort((k[:, 2], k[:, 1], k[:, 0]))

    def _mirror_map(self, axis: int) -> tuple[np.ndarray, np.ndarray]:
        ij = self._ij.copy()
        ij[:, axis] = self.cell.M * self._unit - ij[:, axis]
        lookup = {(a, b, c): k for k, (a, b, c) in
                  enumerate(zip(self._ij[:, 0], self._ij[:, 1], self._comp, strict=True))}
        perm = np.array([lookup[(a, b, c)] for a, b, c in
                         zip(ij[:, 0], ij[:, 1], self._comp, strict=True)])
        sign = np.ones(self.cell.n_dofs)
        if self.cell.bs == 2:
            sign[self._comp == axis] = -1.0
        return perm, sign

    # ------------------------------------------------------------------ numerics
    def _leaves(self, wk, wm, omega, decouple) -> np.ndarray:
        """Schur complement of every pixel onto its side dofs: ``(M*M, n_side, n_side)``."""
        c = self.cell
        s = self._leaf_side
        add = decouple[c.pixel_dofs] / self._share[c.pixel_dofs]  # u = 0, shared by pixels
        if np.array_equal(wk, wm) and np.isin(wk, (0.0, 1.0)).all():
            # a 0/1 design: every pixel is a solid one (cached per frequency) or nothing
            if self._solid is None or self._solid[0] != omega:
                self._solid = (omega, self._schur_pixel(c.K_loc - omega**2 * c.M_loc))
            L = self._solid[1][c.kind] * wk[:, None, None]
            k = np.arange(len(s))
            L[:, k, k] += add[:, s]
            return L
        A = (wk[:, None, None] * c.K_loc[c.kind] - omega**2 * wm[:, None, None]
             * c.M_loc[c.kind]).astype(complex)
        k = np.arange(c.n_loc)
        A[:, k, k] += add
        return self._schur_pixel(A)

    def _schur_pixel(self, A: np.ndarray) -> np.ndarray:
        s, i = self._leaf_side, self._leaf_inner
        Abb = A[:, s][:, :, s].astype(complex)
        if len(i) == 0:
            return Abb
        Aii, Aib, Abi = A[:, i][:, :, i], A[:, i][:, :, s], A[:, s][:, :, i]
        return Abb - Abi @ np.linalg.solve(Aii, Aib)

    def _merge_map(self, a: _Batch, b: _Batch, shape_a, offset_b, shape):
        """Index maps of merging block a with block b, ``offset_b = (rows, cols)`` from a."""
        key = (a.dofs.shape[1], b.dofs.shape[1], shape_a, offset_b, shape)
        if key in self._maps:
            return self._maps[key]
        u = self._unit
        da, db = a.dofs[0], b.dofs[0]
        ka = self._key(da, self._ij[da].min(axis=0))
        kb = self._key(db, self._ij[db].min(axis=0)) + np.array([offset_b[0] * u,
                                                                offset_b[1] * u, 0])
        allk = np.concatenate([ka, kb])
        uniq, inv = np.unique(allk, axis=0, return_inverse=True)
        inv = inv.ravel()
        h, w = shape
        on_side = ((uniq[:, 0] == 0) | (uniq[:, 0] == h * u)
                   | (uniq[:, 1] == 0) | (uniq[:, 1] == w * u))
        # the union ordered [eliminated; kept], so that the four blocks are slices
        order = np.concatenate([np.flatnonzero(~on_side), np.flatnonzero(on_side)])
        pos = np.empty(len(uniq), dtype=np.int64)
        pos[order] = np.arange(len(uniq))
        n, ni = len(uniq), int((~on_side).sum())
        ia, ib = pos[inv[:len(da)]], pos[inv[len(da):]]
        # the merged matrix as a gather from [S_a, S_b, 0] (faster than scattering)
        na, nb_ = len(da), len(db)
        ga = np.full((n, n), na * na + nb_ * nb_, dtype=np.int64)  # the zero at the end
        gb = ga.copy()
        ga[ia[:, None], ia[None, :]] = np.arange(na * na).reshape(na, na)
        gb[ib[:, None], ib[None, :]] = na * na + np.arange(nb_ * nb_).reshape(nb_, nb_)
        both = (ga < na * na) & (gb < na * na + nb_ * nb_)
        gb_only = np.where(both, na * na + nb_ * nb_, gb)
        first = np.where(ga < na * na, ga, gb_only).ravel()
        second = np.flatnonzero(both.ravel())
        # which child holds each kept dof (for the merged block's global dof ids)
        src = np.full(n, -1)
        src[ib] = na + np.arange(nb_)
        src[ia] = np.arange(na)
        out = (first, second, gb.ravel()[second], n, ni, src[ni:])
        self._maps[key] = out
        return out

    def _merge(self, a: _Batch, b: _Batch, shape_a, offset_b, shape) -> _Batch:
        first, second, from_b, n, ni, src = self._merge_map(a, b, shape_a, offset_b, shape)
        nb = a.S.shape[0]
        pool = np.concatenate([a.S.reshape(nb, -1), b.S.reshape(nb, -1),
                               np.zeros((nb, 1), dtype=complex)], axis=1)
        A = pool[:, first]
        A[:, second] += pool[:, from_b]
        A = A.reshape(nb, n, n)
        S = A[:, ni:, ni:]
        if ni:
            S -= A[:, ni:, :ni] @ np.linalg.solve(A[:, :ni, :ni], A[:, :ni, ni:])
        dofs = np.concatenate([a.dofs, b.dofs], axis=1)[:, src]
        return _Batch(dofs, S)

    def _mirror_merge_map(self, a: _Batch, axis: int, shape):
        key = ("mirror", a.dofs.shape[1], axis, shape)
        if key in self._maps:
            return self._maps[key]
        u = self._unit
        perm, sign = self._mirror[axis]
        d = a.dofs[0]
        iface = perm[d] == d  # a's dofs on the mirror line (self-images)
        sig = sign[d]
        union = np.concatenate([d, perm[d[~iface]]])
        k = self._key(union, self._ij[d].min(axis=0))
        h, w = shape
        outer = ((k[:, 0] == 0) | (k[:, 0] == h * u) | (k[:, 1] == 0) | (k[:, 1] == w * u))
        n_a = len(d)
        keep = np.concatenate([~iface | outer[:n_a], np.ones(len(union) - n_a, bool)])
        kept = union[keep]
        canon = np.lexsort(tuple(k[keep][:, c] for c in (2, 1, 0)))
        kept = kept[canon]
        where = {dof: i for i, dof in enumerate(kept)}
        n_a, nk = len(d), len(kept)
        pools, coef = [], np.zeros((2, nk))
        pos = np.zeros((2, nk), dtype=np.int64)
        offset = 0
        for q, s in enumerate((1.0, -1.0)):
            sel = np.flatnonzero(~iface | (sig == s))  # a-only dofs, the line's of this parity
            elim = iface[sel] & ~outer[sel]
            sel = np.concatenate([sel[elim], sel[~elim]])  # eliminated first: slices below
            ne = int(elim.sum())
            scale = np.where(iface[sel], 1.0, np.sqrt(0.5))
            gather = (sel[:, None] * n_a + sel[None, :]).ravel()
            pools.append((gather, 2.0 * np.outer(scale, scale).ravel(), len(sel), ne))
            # the merged block's kept dofs in this sector's basis: coefficient and position
            pos[q] = -1
            for j, loc in enumerate(sel[ne:]):
                dof = d[loc]
                if iface[loc]:
                    coef[q, where[dof]], pos[q, where[dof]] = 1.0, j
                else:
                    coef[q, where[dof]], pos[q, where[dof]] = np.sqrt(0.5), j
                    img = where[perm[dof]]
                    coef[q, img], pos[q, img] = s * sig[loc] * np.sqrt(0.5), j
            nkq = len(sel) - ne
            flat = np.where((pos[q][:, None] >= 0) & (pos[q][None, :] >= 0),
                            offset + pos[q][:, None] * nkq + pos[q][None, :], -1)
            pools[-1] = (*pools[-1], flat.ravel(), np.outer(coef[q], coef[q]).ravel())
            offset += nkq * nkq
        out = (pools, kept, offset)
        self._maps[key] = out
        return out

    def _merge_mirror(self, a: _Batch, axis: int, shape) -> _Batch:
        """Merge a single block with its mirror image (across the cell's centre line).

        The merged operator commutes with the mirror, so it splits into the mirror-even
        and mirror-odd parts, each a quarter of the work of the merged block's elimination:
        in either part the operator is twice a's, scaled by 1/sqrt(2) on the dofs off the
        mirror line.
        """
        pools, kept, _ = self._mirror_merge_map(a, axis, shape)
        flat_a = a.S[0].ravel()
        parts = []
        for gather, scale, n, ne, _, _ in pools:
            A = (flat_a[gather] * scale).reshape(n, n)
            R = A[ne:, ne:]
            if ne:
                R = R - A[ne:, :ne] @ np.linalg.solve(A[:ne, :ne], A[:ne, ne:])
            parts.append(R.ravel())
        pool = np.concatenate([*parts, np.zeros(1, dtype=complex)])
        S = np.zeros(len(kept) ** 2, dtype=complex)
        for _, _, _, _, flat, coef in pools:
            S += coef * pool[flat]  # -1: the zero at the end
        return _Batch(kept[None, :], S.reshape(1, len(kept), len(kept)))

    def _block(self, leaves: np.ndarray, shape, origins: np.ndarray) -> _Batch:
        """Schur complements of the blocks of ``shape`` (rows, cols) at pixel ``origins``."""
        M = self.cell.M
        h, w = shape
        if h == w == 1:
            p = origins[:, 0] * M + origins[:, 1]
            return _Batch(self._leaf_dofs[p], leaves[p])
        if h >= w:
            h1 = h // 2
            sa, sb, off = (h1, w), (h - h1, w), np.array([h1, 0])
        else:
            w1 = w // 2
            sa, sb, off = (h, w1), (h, w - w1), np.array([0, w1])
        if sa == sb:
            both = self._block(leaves, sa, np.concatenate([origins, origins + off]))
            n = len(origins)
            a = _Batch(both.dofs[:n], both.S[:n])
            b = _Batch(both.dofs[n:], both.S[n:])
        else:
            a = self._block(leaves, sa, origins)
            b = self._block(leaves, sb, origins + off)
        return self._merge(a, b, sa, (int(off[0]), int(off[1])), shape)

    def schur(self, wk: np.ndarray, wm: np.ndarray, omega: complex,
              *, symmetric: bool | None = None) -> np.ndarray:
        """The cavity operator K(wk) - omega^2 M(wm) condensed onto :attr:`sides`.

        Args:
            wk: stiffness weight of every pixel, ``M*M`` in design order.
            wm: mass weight of every pixel.
            omega: the (possibly complex) frequency.
            symmetric: the weights have both mirror symmetries of the cell (default:
                checked), so one quadrant is computed and mirrored.

        Returns:
            The dense Schur complement, rows and columns in :attr:`sides` order.
        """
        c = self.cell
        M = c.M
        wk, wm = np.asarray(wk, dtype=float), np.asarray(wm, dtype=float)
        decouple = c.untouched(np.maximum(np.abs(wk), np.abs(wm))).astype(float)
        leaves = self._leaves(wk, wm, omega, decouple)
        if symmetric is None:
            grids = (wk.reshape(M, M), wm.reshape(M, M))
            symmetric = all(np.array_equal(g, g[:, ::-1]) and np.array_equal(g, g[::-1])
                            for g in grids)
        m = M // 2
        if symmetric:  # one quadrant, its mirror image, and the bottom half's
            bl = self._block(leaves, (m, m), np.array([[0, 0]]))
            bottom = self._merge_mirror(bl, 0, (m, M))
            top = self._merge_mirror(bottom, 1, (M, M))
        else:
            halves = self._block(leaves, (m, M), np.array([[0, 0], [m, 0]]))
            top = self._merge(_Batch(halves.dofs[:1], halves.S[:1]),
                              _Batch(halves.dofs[1:], halves.S[1:]), (m, M), (m, 0), (M, M))
        order = np.argsort(top.dofs[0])
        if not np.array_equal(top.dofs[0][order], self.sides):
            raise RuntimeError("the nested dissection did not end on the cell's sides")
        return top.S[0][np.ix_(order, order)]
