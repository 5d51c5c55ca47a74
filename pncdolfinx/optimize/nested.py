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


class _Memo:
    """Classes of pixels and blocks, and an LRU store of block Schur complements.

    A leaf class is named by its defining row (kind, weights, decoupling terms); a block
    class by (shape, class of half a, class of half b). With ``budget`` 0 nothing is kept
    between calls (grey designs, whose blocks hardly repeat).
    """

    def __init__(self, budget: int):
        from collections import OrderedDict

        self.budget, self.bytes = budget, 0
        self.names: dict = {}
        self.keys: dict = {}  # block class -> its key (dropped with its values)
        self.values: OrderedDict = OrderedDict()
        self._next = 0

    def _name(self, key) -> int:
        c = self.names.get(key)
        if c is None:
            c = self.names[key] = self._next
            self._next += 1
        return c

    def leaf(self, row: bytes) -> int:
        return self._name(row)

    def lookup(self, key) -> int | None:
        c = self.names.get(key)
        if c is None or c not in self.values:
            return None
        self.values.move_to_end(c)
        return c

    def store(self, key, S: np.ndarray) -> int:
        c = self._name(key)
        if self.budget:
            self.values[c] = S
            self.keys[c] = key
            self.bytes += S.nbytes
            while self.bytes > self.budget and len(self.values) > 1:
                old, S_old = self.values.popitem(last=False)
                self.bytes -= S_old.nbytes
                del self.names[self.keys.pop(old)]
        return c


class GridCondensation:
    """Condense a :class:`~pncdolfinx.optimize.pixels.PixelCell` operator onto the cell's sides.

    Args:
        cell: the pixel cell (its mesh, dofs and pixel matrices).

    Attributes:
        sides: the cell dofs on its four sides, in the order of :meth:`schur`'s result.
        order: the same dofs in the order :meth:`schur` accumulates into ``out`` (the
            order the last mirror merge produces by blocks).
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
        self._memo = None  # (omega, _Memo) of the 0/1 designs at the last frequency
        self.memo_bytes = 256 * 2**20
        self.sides = np.sort(cell.boundary())
        # mirror images of the dofs: x -> 1 - x and y -> 1 - y (with the sign of u_x, u_y)
        self._mirror = [self._mirror_map(axis) for axis in (0, 1)]
        # the order of the result: that of the symmetric path's last merge (by blocks)
        m, o = M // 2, np.zeros((1, 2), dtype=np.int64)
        quad = _Batch(self._block_dofs((m, m), o), None)
        kept = self._mirror_merge_map(quad, 0, (m, M), then=(1, (M, M)))[1]
        self.order = self._top_layout(kept, 1, (M, M))[3]
        if not np.array_equal(np.sort(self.order), self.sides):
            raise RuntimeError("the nested dissection does not end on the cell's sides")
        self._in_order = np.full(cell.n_dofs, -1)
        self._in_order[self.order] = np.arange(len(self.order))

    # ------------------------------------------------------------------ geometry
    def _origin(self, pixels: np.ndarray) -> np.ndarray:
        M = self.cell.M
        return np.column_stack([pixels % M, pixels // M]).astype(np.int64) * self._unit

    def _key(self, dofs: np.ndarray, origin: np.ndarray) -> np.ndarray:
        rel = self._ij[dofs] - origin
        return np.column_stack([rel[:, 1], rel[:, 0], self._comp[dofs]])

    def _on_sides(self, k: np.ndarray, shape) -> np.ndarray:
        """Which keys (rows of :meth:`_key`) lie on the sides of a block of ``shape``."""
        h, w = shape
        u = self._unit
        return (k[:, 0] == 0) | (k[:, 0] == h * u) | (k[:, 1] == 0) | (k[:, 1] == w * u)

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
    def _leaves(self, wk, wm, omega, add, pixels: np.ndarray) -> np.ndarray:
        """Schur complement of ``pixels`` onto their side dofs: ``(len(pixels), n_s, n_s)``.

        ``add`` holds each pixel's share of the decoupling terms (u = 0 on dofs no weighted
        pixel touches), per local dof.
        """
        c = self.cell
        s = self._leaf_side
        kind, wk, wm, add = c.kind[pixels], wk[pixels], wm[pixels], add[pixels]
        if np.array_equal(wk, wm) and np.isin(wk, (0.0, 1.0)).all():
            # 0/1 weights: a solid pixel (cached per frequency) or nothing
            if self._solid is None or self._solid[0] != omega:
                self._solid = (omega, self._schur_pixel(c.K_loc - omega**2 * c.M_loc))
            L = self._solid[1][kind] * wk[:, None, None]
            k = np.arange(len(s))
            L[:, k, k] += add[:, s]
            return L
        A = (wk[:, None, None] * c.K_loc[kind] - omega**2 * wm[:, None, None]
             * c.M_loc[kind]).astype(complex)
        k = np.arange(c.n_loc)
        A[:, k, k] += add
        return self._schur_pixel(A)

    def _classes(self, wk, wm, add, memo: _Memo) -> np.ndarray:
        """A class per pixel: pixels of one class have the same leaf matrix.

        A leaf is a function of the pixel's kind (its diagonal), its two weights and the
        decoupling terms on its dofs (which count the pixels sharing each dof).
        """
        c = self.cell
        rows = np.column_stack([c.kind, wk, wm, add])
        order = np.lexsort(rows.T[::-1])  # exact row classes (np.unique(axis=0) is slow)
        srt = rows[order]
        step = (srt[1:] != srt[:-1]).any(axis=1)
        local = np.concatenate([[0], np.cumsum(step)])
        first = np.concatenate([[0], np.flatnonzero(step) + 1])
        names = np.array([memo.leaf(srt[k].tobytes()) for k in first], dtype=np.int64)
        classes = np.empty(len(rows), dtype=np.int64)
        classes[order] = names[local]
        return classes

    def _schur_pixel(self, A: np.ndarray) -> np.ndarray:
        s, i = self._leaf_side, self._leaf_inner
        Abb = A[:, s][:, :, s].astype(complex)
        if len(i) == 0:
            return Abb
        Aii, Aib, Abi = A[:, i][:, :, i], A[:, i][:, :, s], A[:, s][:, :, i]
        return Abb - Abi @ np.linalg.solve(Aii, Aib)

    def _merge_map(self, dofs_a: np.ndarray, dofs_b: np.ndarray, shape_a, offset_b, shape):
        """Index maps of merging block a with block b, ``offset_b = (rows, cols)`` from a."""
        offset_b = (int(offset_b[0]), int(offset_b[1]))
        key = (dofs_a.shape[1], dofs_b.shape[1], shape_a, offset_b, shape)
        if key in self._maps:
            return self._maps[key]
        u = self._unit
        da, db = dofs_a[0], dofs_b[0]
        ka = self._key(da, self._ij[da].min(axis=0))
        kb = self._key(db, self._ij[db].min(axis=0)) + np.array([offset_b[0] * u,
                                                                offset_b[1] * u, 0])
        allk = np.concatenate([ka, kb])
        uniq, inv = np.unique(allk, axis=0, return_inverse=True)
        inv = inv.ravel()
        on_side = self._on_sides(uniq, shape)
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

    @staticmethod
    def _merge_values(Sa, Sb, first, second, from_b, n, ni) -> np.ndarray:
        nb = Sa.shape[0]
        pool = np.concatenate([Sa.reshape(nb, -1), Sb.reshape(nb, -1),
                               np.zeros((nb, 1), dtype=complex)], axis=1)
        A = pool[:, first]
        A[:, second] += pool[:, from_b]
        A = A.reshape(nb, n, n)
        S = A[:, ni:, ni:]
        if ni:
            S -= A[:, ni:, :ni] @ np.linalg.solve(A[:, :ni, :ni], A[:, :ni, ni:])
        return S

    def _merge(self, a: _Batch, b: _Batch, shape_a, offset_b, shape) -> _Batch:
        first, second, from_b, n, ni, src = self._merge_map(a.dofs, b.dofs, shape_a,
                                                            offset_b, shape)
        S = self._merge_values(a.S, b.S, first, second, from_b, n, ni)
        return _Batch(np.concatenate([a.dofs, b.dofs], axis=1)[:, src], S)

    def _mirror_merge_map(self, a: _Batch, axis: int, shape, then=None):
        """Index maps of :meth:`_merge_mirror`.

        ``then = (axis, shape)`` of the next mirror merge orders the merged block's dofs as
        :meth:`_top_layout` wants them.
        """
        key = ("mirror", a.dofs.shape[1], axis, shape, then)
        if key in self._maps:
            return self._maps[key]
        perm, sign = self._mirror[axis]
        d = a.dofs[0]
        iface = perm[d] == d  # a's dofs on the mirror line (self-images)
        sig = sign[d]
        union = np.concatenate([d, perm[d[~iface]]])
        k = self._key(union, self._ij[d].min(axis=0))
        outer = self._on_sides(k, shape)
        n_a = len(d)
        keep = np.concatenate([~iface | outer[:n_a], np.ones(len(union) - n_a, bool)])
        kept = union[keep]
        canon = np.lexsort(tuple(k[keep][:, c] for c in (2, 1, 0)))
        kept = kept[canon]
        if then is not None:
            kept = kept[self._top_layout(kept, *then)[0]]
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

    def _merge_mirror(self, a: _Batch, axis: int, shape, then=None) -> _Batch:
        """Merge a single block with its mirror image (across the cell's centre line).

        The merged operator commutes with the mirror, so it splits into the mirror-even
        and mirror-odd parts, each a quarter of the work of the merged block's elimination:
        in either part the operator is twice a's, scaled by 1/sqrt(2) on the dofs off the
        mirror line. ``then``: see :meth:`_mirror_merge_map`.
        """
        pools, kept, _ = self._mirror_merge_map(a, axis, shape, then)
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

    def _top_layout(self, dofs: np.ndarray, axis: int, shape):
        """The last mirror merge as slices: its input order, and the merged block's.

        A block's dofs ordered ``[L-e, L+e, L+o, A, L-o]`` (on the mirror line: odd and even
        ones, eliminated ``e`` or on the outer sides ``o``; then the dofs off the line, A)
        make both parts of the merge contiguous slices: even ``[L+e | L+o, A]``, odd
        ``[L-e | A, L-o]``. The merged block's dofs are ``[A, A', L+o, L-o]`` with A' the
        images of A, so the result is written in blocks, with no index maps.

        Returns ``(order, counts, sigma, merged)``: the permutation of ``dofs`` into that
        order, the five counts, the mirror's sign of each A dof and the merged dofs.
        """
        key = ("top", dofs.tobytes(), axis, shape)
        if key in self._maps:
            return self._maps[key]
        perm, sign = self._mirror[axis]
        iface = perm[dofs] == dofs
        sig = sign[dofs]
        k = self._key(dofs, self._ij[dofs].min(axis=0))
        outer = self._on_sides(k, shape)
        groups = [iface & (sig < 0) & ~outer, iface & (sig > 0) & ~outer,
                  iface & (sig > 0) & outer, ~iface, iface & (sig < 0) & outer]
        order = np.concatenate([np.flatnonzero(g) for g in groups])
        counts = tuple(int(g.sum()) for g in groups)
        A = dofs[groups[3]]
        merged = np.concatenate([A, perm[A], dofs[groups[2]], dofs[groups[4]]])
        self._maps[key] = out = (order, counts, sign[A], merged)
        return out

    def _merge_top(self, a: _Batch, axis: int, shape, out: np.ndarray) -> None:
        """The last mirror merge (a in :meth:`_top_layout` order), added into ``out``.

        ``out`` is in the order of :attr:`order`. Each part of the merge is eliminated on
        slices of a's matrix, and mapped back by blocks:

            [A, A]  = (P + Q) / 2          [A, A']  = (P - Q) s / 2
            [A', A'] = s (P + Q) s / 2     [L+, L+] = 2 E+,  [L-, L-] = 2 D-
            [A, L+] = E_A+,  [A', L+] = s E_A+,  [A, L-] = D_A-,  [A', L-] = -s D_A-

        with E, D the even and odd parts' Schur complements (P, Q their A blocks) and s the
        mirror's sign of each A dof.
        """
        order, (n1, n2, n3, nA, n5), sig, _ = self._top_layout(a.dofs[0], axis, shape)
        if not np.array_equal(order, np.arange(len(order))):
            raise RuntimeError("the last mirror merge got a block out of its layout order")
        S = a.S[0]

        def part(e: slice, k: slice):
            R = S[k, k]
            if e.stop > e.start:
                R = R - S[k, e] @ np.linalg.solve(S[e, e], S[e, k])
            return R

        E = part(slice(n1, n1 + n2), slice(n1 + n2, n1 + n2 + n3 + nA))  # [L+o, A]
        D = part(slice(0, n1), slice(n1 + n2 + n3, n1 + n2 + n3 + nA + n5))  # [A, L-o]
        P, Q = E[n3:, n3:], D[:nA, :nA]
        a_, b_ = slice(0, nA), slice(nA, 2 * nA)
        lp, lm = slice(2 * nA, 2 * nA + n3), slice(2 * nA + n3, 2 * nA + n3 + n5)
        plus, minus = 0.5 * (P + Q), 0.5 * (P - Q)
        out[a_, a_] += plus
        out[a_, b_] += minus * sig[None, :]
        out[b_, a_] += sig[:, None] * minus
        out[b_, b_] += sig[:, None] * plus * sig[None, :]
        if n3:
            EA, EL = E[n3:, :n3], E[:n3, n3:]
            out[a_, lp] += EA
            out[b_, lp] += sig[:, None] * EA
            out[lp, a_] += EL
            out[lp, b_] += EL * sig[None, :]
            out[lp, lp] += 2.0 * E[:n3, :n3]
        if n5:
            DA, DL = D[:nA, nA:], D[nA:, :nA]
            out[a_, lm] += DA
            out[b_, lm] -= sig[:, None] * DA
            out[lm, a_] += DL
            out[lm, b_] -= DL * sig[None, :]
            out[lm, lm] += 2.0 * D[nA:, nA:]

    def _split(self, shape):
        """The two halves of a block (along its longer side) and the second's offset."""
        h, w = shape
        if h >= w:
            h1 = h // 2
            return (h1, w), (h - h1, w), (h1, 0)
        w1 = w // 2
        return (h, w1), (h, w - w1), (0, w1)

    def _block_dofs(self, shape, origins: np.ndarray) -> np.ndarray:
        """Boundary dofs of the blocks of ``shape`` at ``origins`` (index work, cached)."""
        key = ("dofs", shape, origins.tobytes())
        if key in self._maps:
            return self._maps[key]
        h, w = shape
        if h == w == 1:
            dofs = self._leaf_dofs[origins[:, 0] * self.cell.M + origins[:, 1]]
        else:
            sa, sb, off = self._split(shape)
            a = self._block_dofs(sa, origins)
            b = self._block_dofs(sb, origins + np.array(off))
            src = self._merge_map(a[:1], b[:1], sa, off, shape)[-1]
            dofs = np.concatenate([a, b], axis=1)[:, src]
        self._maps[key] = dofs
        return dofs

    def _plan(self, shape, origins: np.ndarray):
        """The merge tree of the blocks of ``shape`` at ``origins``, grouped by shape.

        Returns ``[(shape, origins, a, b), ...]`` by increasing area: the blocks of one shape
        anywhere in the tree, and the indices of their two halves in their shapes' groups
        (``a``, ``b`` are None for the pixels). Blocks of one shape are merged in one batched
        call, so the number of calls is the number of shapes, not of tree paths.
        """
        key = ("plan", shape, origins.tobytes())
        if key in self._maps:
            return self._maps[key]
        groups: dict = {}

        def add(shape, origin) -> int:
            g = groups.setdefault(shape, {"origins": [], "a": [], "b": []})
            if shape != (1, 1):
                sa, sb, off = self._split(shape)
                g["a"].append(add(sa, origin))
                g["b"].append(add(sb, (origin[0] + off[0], origin[1] + off[1])))
            g["origins"].append(origin)
            return len(g["origins"]) - 1

        for o in origins:
            add(shape, (int(o[0]), int(o[1])))
        plan = [(sh, np.array(g["origins"], dtype=np.int64),
                 np.array(g["a"], dtype=np.int64) if g["a"] else None,
                 np.array(g["b"], dtype=np.int64) if g["b"] else None)
                for sh, g in sorted(groups.items(), key=lambda kv: kv[0][0] * kv[0][1])]
        self._maps[key] = plan
        return plan

    def _block(self, leaves, classes: np.ndarray, shape, origins: np.ndarray,
               memo: _Memo) -> np.ndarray:
        """Schur complements of the blocks of ``shape`` (rows, cols) at pixel ``origins``.

        A block is fixed by the classes of its two halves, so every distinct block is
        merged once (all-solid and all-void regions, repeated patterns), and blocks already
        in ``memo`` (from earlier designs at this frequency) are not merged again.
        ``leaves(pixels)`` gives the leaf matrices of pixels (one per class is asked for).
        """
        M = self.cell.M
        o = np.zeros((1, 2), dtype=np.int64)  # index maps are those of any translate
        ids: dict = {}  # shape -> the class of every block of that shape in the plan
        vals: dict = {}  # class -> Schur complement, for this call (the memo may evict)
        for sh, origs, ia, ib in self._plan(tuple(shape), np.asarray(origins)):
            if ia is None:
                p = origs[:, 0] * M + origs[:, 1]
                ids[sh] = classes.ravel()[p]
                uc, k = np.unique(ids[sh], return_index=True)
                for c, L in zip(uc.tolist(), leaves(p[k]), strict=True):
                    vals[c] = L
                continue
            sa, sb, off = self._split(sh)
            # the pair of classes as one integer (classes are counted from 0, < 2^31)
            pk, inv = np.unique((ids[sa][ia] << 31) | ids[sb][ib], return_inverse=True)
            pairs = np.column_stack([pk >> 31, pk & (2**31 - 1)])
            out = np.empty(len(pairs), dtype=np.int64)
            todo = []
            for k, (a, b) in enumerate(pairs.tolist()):
                c = memo.lookup((sh, a, b))
                if c is None:
                    todo.append(k)
                else:
                    out[k] = c
                    vals[c] = memo.values[c]
            if todo:
                f1, f2, from_b, n, ni, _ = self._merge_map(
                    self._block_dofs(sa, o), self._block_dofs(sb, o + off), sa, off, sh)
                S = self._merge_values(np.stack([vals[a] for a, _ in pairs[todo].tolist()]),
                                       np.stack([vals[b] for _, b in pairs[todo].tolist()]),
                                       f1, f2, from_b, n, ni)
                for k, Sk in zip(todo, S, strict=True):
                    out[k] = c = memo.store((sh, *pairs[k].tolist()), Sk)
                    vals[c] = Sk
            ids[sh] = out[inv.ravel()]
        return np.stack([vals[int(c)] for c in ids[tuple(shape)]])

    def _memo_for(self, omega, wk, wm) -> _Memo:
        """The store of block Schur complements at ``omega``.

        0/1 designs share one store across calls; grey weights get a fresh one that keeps
        nothing.
        """
        if not (np.array_equal(wk, wm) and np.isin(wk, (0.0, 1.0)).all()):
            return _Memo(0)
        if self._memo is None or self._memo[0] != omega:
            self._memo = (omega, _Memo(self.memo_bytes))
        return self._memo[1]

    def schur(self, wk: np.ndarray, wm: np.ndarray, omega: complex, *,
              symmetric: bool | None = None, out: np.ndarray | None = None) -> np.ndarray:
        """The cavity operator K(wk) - omega^2 M(wm) condensed onto the cell's sides.

        Args:
            wk: stiffness weight of every pixel, ``M*M`` in design order.
            wm: mass weight of every pixel.
            omega: the (possibly complex) frequency.
            symmetric: the weights have both mirror symmetries of the cell (default:
                checked), so one quadrant is computed and mirrored.
            out: add the result to this square complex matrix, whose rows and columns are
                the dofs of :attr:`order`, and return it. The last merge then writes its
                blocks in place (the pixel evaluator keeps its Gamma system in that order).

        Returns:
            The dense Schur complement, rows and columns in :attr:`sides` order, or ``out``.
        """
        c = self.cell
        M = c.M
        wk, wm = np.asarray(wk, dtype=float), np.asarray(wm, dtype=float)
        if out is None:
            S = self.schur(wk, wm, omega, symmetric=symmetric,
                           out=np.zeros((len(self.order),) * 2, dtype=complex))
            q = self._in_order[self.sides]
            return S[np.ix_(q, q)]
        decouple = c.untouched(np.maximum(np.abs(wk), np.abs(wm))).astype(float)
        add = decouple[c.pixel_dofs] / self._share[c.pixel_dofs]  # u = 0, shared by pixels

        def leaves(pixels):
            return self._leaves(wk, wm, omega, add, pixels)

        memo = self._memo_for(omega, wk, wm)
        classes = self._classes(wk, wm, add, memo).reshape(M, M)
        if symmetric is None:
            grids = (wk.reshape(M, M), wm.reshape(M, M))
            symmetric = all(np.array_equal(g, g[:, ::-1]) and np.array_equal(g, g[::-1])
                            for g in grids)
        m = M // 2
        if symmetric:  # one quadrant, its mirror image, and the bottom half's
            o = np.array([[0, 0]])
            bl = _Batch(self._block_dofs((m, m), o),
                        self._block(leaves, classes, (m, m), o, memo))
            bottom = self._merge_mirror(bl, 0, (m, M), then=(1, (M, M)))
            self._merge_top(bottom, 1, (M, M), out)
            return out
        o = np.array([[0, 0], [m, 0]])
        dofs, S = self._block_dofs((m, M), o), self._block(leaves, classes, (m, M), o, memo)
        top = self._merge(_Batch(dofs[:1], S[:1]), _Batch(dofs[1:], S[1:]), (m, M),
                          (m, 0), (M, M))
        t = self._in_order[top.dofs[0]]
        if len(t) != len(self.order) or (t < 0).any():
            raise RuntimeError("the nested dissection did not end on the cell's sides")
        out[np.ix_(t, t)] += top.S[0]
        return out
