"""Vectorised assembly of the internal force vector and tangent stiffness (total Lagrangian).

For a C3D4 element with reference gradients dN (4, 3), volume V, F = I + grad u, second
Piola-Kirchhoff S and material tangent D = 4 d2W/dCdC (Voigt), the nodal internal forces are
    f_ai = V (F S)_iJ dN_aJ
and the tangent is K = V (B^T D B + G (x) I3) with the nonlinear strain-displacement matrix
    B[p, (a, i)] = sym(F_iI dN_aJ) for Voigt pair p = (I, J),  G_ab = dN_a . S . dN_b.
A 2-node truss of axial force N(L) along the current unit vector n has
    f_b = -f_a = N n,   K_bb = dN/dL n n^T + N / L (I - n n^T).

Elements are processed in cache-sized chunks on a thread pool (NumPy releases the GIL in its
kernels); the CSR sparsity pattern and the scatter map are computed once per model, when a
tangent is first asked for. Elements whose nodes are all held at zero displacement
(:meth:`Assembler.hold`) stay in their reference state: they are left out while those nodes do
not move.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from footfe.model.model import Model
from footfe.solver.kinematics import deformation_gradient, det3, strain_displacement, tet_gradients, voigt_to_sym

CHUNK = 2048


def default_threads() -> int:
    return max(1, min(len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1, 8))


@dataclass
class SolidData:
    """Per-block reference quantities that never change during a solve."""

    elements: np.ndarray  # (m, 4)
    dofs: np.ndarray  # (m, 12)
    dN: np.ndarray  # (m, 4, 3)
    V: np.ndarray  # (m,)
    material: object
    scatter: np.ndarray | None = None  # (m*144,) positions in the CSR data array
    order: np.ndarray | None = None  # (m,) the block's element index of each row (rows sorted for locality)
    buffers: dict | None = None  # element force / stiffness arrays reused between calls (no page faults)
    rows: np.ndarray | None = None  # (m,) each row's position among all the block's rows (held ones included)
    cuts: np.ndarray | None = None  # entry offsets where the tangent's scatter splits over the thread pool

    def buffer(self, name: str, shape: tuple) -> np.ndarray:
        if self.buffers is None:
            self.buffers = {}
        b = self.buffers.get(name)
        if b is None or b.shape != shape:
            b = self.buffers[name] = np.empty(shape)
        return b


@dataclass
class TrussData:
    elements: np.ndarray  # (m, k): 2 nodes, or each end's patch (footfe.model.model.TrussBlock)
    dofs: np.ndarray  # (m, 3k)
    L0: np.ndarray
    area: float
    material: object
    weights: np.ndarray  # (m, k): the chord x_b - x_a = sum_i w_i x_i
    scatter: np.ndarray | None = None


def _bincount(idx: np.ndarray, w: np.ndarray, n: int, pool: ThreadPoolExecutor | None, cuts: np.ndarray | None) -> np.ndarray:
    """np.bincount(idx, w, minlength=n), split over the thread pool at the entry offsets ``cuts``
    (bincount releases the GIL; None: in one piece). Each part's sums are added in order."""
    if pool is None or cuts is None:
        return np.bincount(idx, weights=w, minlength=n)
    outs = list(pool.map(lambda k: np.bincount(idx[cuts[k]:cuts[k + 1]], weights=w[cuts[k]:cuts[k + 1]], minlength=n),
                         range(len(cuts) - 1)))
    total = outs[0]
    for o in outs[1:]:
        total += o
    return total


def _pool_cuts(rows: np.ndarray, m_all: int, parts: int, per: int = 144) -> np.ndarray | None:
    """The offsets in a block's entries (``per`` a row, of the rows ``rows`` among ``m_all``) where the
    scatter of all ``m_all`` rows would split in ``parts`` (None: not split, under 1 M entries), so
    that each position's sum is taken in the same order and grouping whichever rows are left out."""
    total = m_all * per
    if parts < 2 or total < 1_000_000:
        return None
    full = np.linspace(0, total, parts + 1).astype(np.int64)
    kept = np.zeros(m_all + 1, np.int64)
    kept[rows + 1] = 1
    before = np.cumsum(kept)  # rows kept before each row
    row, within = full // per, full % per
    inside = np.zeros(len(full), bool)
    inside[row < m_all] = kept[row[row < m_all] + 1] == 1
    return before[row] * per + np.where(inside, within, 0)


def _rows_of(d: SolidData, keep: np.ndarray) -> SolidData:
    """The rows ``keep`` (bool) of a block's data, in their order."""
    scatter = None if d.scatter is None else d.scatter.reshape(len(keep), -1)[keep].reshape(-1)
    return SolidData(d.elements[keep], d.dofs[keep], d.dN[keep], d.V[keep], d.material, scatter, d.order[keep],
                     rows=d.rows[keep])


def _all_rows(d: SolidData, held: SolidData | None) -> SolidData:
    """A block's rows, active (``d``) and held, back in their order."""
    if held is None:
        return d
    both = [d, held]
    rows = np.concatenate([x.rows for x in both])
    order = np.argsort(rows, kind="stable")
    cat = lambda f: np.concatenate([getattr(x, f) for x in both])[order]  # noqa: E731
    scatter = None if d.scatter is None else np.concatenate(
        [x.scatter.reshape(len(x.rows), -1) for x in both])[order].reshape(-1)
    return SolidData(cat("elements"), cat("dofs"), cat("dN"), cat("V"), d.material, scatter, cat("order"),
                     rows=rows[order])


class InvertedElementsError(ArithmeticError):
    """Raised inside Newton when a trial state has elements with det F <= 0 (triggers line search / cutback)."""

    def __init__(self, count: int, block: str, labels=(), where=None):
        at = f", labels {list(labels)[:5]}" + (f" near ({where[0]:.1f}, {where[1]:.1f}, {where[2]:.1f}) mm" if where is not None else "")
        super().__init__(f"{count} inverted element(s) (det F <= 0) in block {block!r}{at if len(labels) else ''}")
        self.count = count
        self.block = block
        self.labels = list(labels)


class Assembler:
    """Assembles f_int(u) and K(u) for a Model. Reference data and the CSR pattern are built once."""

    def __init__(self, model: Model, n_threads: int | None = None, chunk: int = CHUNK):
        self.model = model
        self.n_dof = model.n_dof
        self.n_threads = n_threads or default_threads()
        self.chunk = chunk
        X = model.nodes
        self.solids: list[tuple[str, SolidData]] = []
        for b in model.solid_blocks:
            # elements in the order of their lowest node: the tangent's scatter then writes near
            # where it wrote last (a mesher numbers nodes and tets far apart; the standard foot's
            # scatter of 59 M entries took 0.35 s against 0.58 s in the mesh's order, session 21)
            order = np.argsort(b.elements.min(axis=1), kind="stable")
            el = b.elements[order]
            dN, V = tet_gradients(X[el])
            dofs = (3 * el[:, :, None] + np.arange(3)).reshape(-1, 12)
            rows = np.arange(len(el))
            self.solids.append((b.name, SolidData(el, dofs, dN, V, b.material, order=order, rows=rows,
                                                  cuts=_pool_cuts(rows, len(el), self.n_threads))))
        self.trusses: list[tuple[str, TrussData]] = []
        for b in model.truss_blocks:
            L0 = np.linalg.norm(b.chord(X), axis=1)
            if np.any(L0 <= 0):
                from footfe.errors import ModelError

                raise ModelError(f"truss block {b.name!r}: {int((L0 <= 0).sum())} zero-length truss element(s)")
            dofs = (3 * b.elements[:, :, None] + np.arange(3)).reshape(len(b.elements), -1)
            self.trusses.append((b.name, TrussData(b.elements, dofs, L0, b.area, b.material,
                                                   np.ascontiguousarray(b.signed_weights))))
        # the CSR pattern is built when a tangent (or the pattern itself) is first asked for: a
        # residual alone needs none (the ankle moment split assembles each block's forces apart:
        # five patterns of the standard foot built for nothing, seconds each)
        self._indptr = None
        self._last = None  # (u, K or None, energy or None, force_scale, f) of the last evaluation
        self._held_nodes: np.ndarray | None = None  # nodes held at zero (hold), sorted
        self._held: dict[str, SolidData] = {}  # per block, its rows left out while those nodes stay at zero

    # ------------------------------------------------------------------ held nodes
    def hold(self, nodes) -> None:
        """Declare the nodes whose three displacements are prescribed zero (None: none). An element
        with all four nodes among them stays in its reference state, so its forces are zero (a
        stress-free reference: S(C = I) = 0, checked) and its tangent falls on held DOFs only:
        it is left out of the evaluations while every held node's displacement is exactly zero
        (checked at each; else it is evaluated too). The push-off's fixed tibia and fibula: 49k of
        the standard model's 468k tets. The forces and the tangent's free rows are the same to
        the bit as with every element (the pool's split of the scatter is kept where it was);
        the force scale (ABAQUS's q) can differ in its last bits (a shorter sum)."""
        key = None if nodes is None or len(nodes) == 0 else np.unique(np.asarray(nodes, np.int64))
        if (key is None and self._held_nodes is None) or (
                key is not None and self._held_nodes is not None and np.array_equal(key, self._held_nodes)):
            return
        held = np.zeros(self.model.n_nodes, bool)
        if key is not None:
            held[key] = True
        if self._indptr is None and key is not None:
            self._build_pattern()  # the scatter maps, of every row, before any row is set aside
        for i, (name, d) in enumerate(self.solids):
            d = _all_rows(d, self._held.pop(name, None))
            out = held[d.elements].all(axis=1) if key is not None else np.zeros(len(d.elements), bool)
            if out.any() and np.any(d.material.stress(np.eye(3)[None])):
                out[:] = False  # a prestressed reference: its elements carry forces where they are
            if out.any():
                self._held[name] = _rows_of(d, out)
                d = _rows_of(d, ~out)
            d.cuts = _pool_cuts(d.rows, len(out), self.n_threads)
            self.solids[i] = (name, d)
        self._held_nodes = key
        self._last = None

    # ------------------------------------------------------------------ pattern
    @property
    def indptr(self) -> np.ndarray:
        if self._indptr is None:
            self._build_pattern()
        return self._indptr

    @property
    def indices(self) -> np.ndarray:
        if self._indptr is None:
            self._build_pattern()
        return self._indices

    @property
    def nnz(self) -> int:
        if self._indptr is None:
            self._build_pattern()
        return self._nnz

    def _build_pattern(self) -> None:
        """CSR pattern of all element couplings; each element entry gets its position in ``data``.

        The pattern is built on node pairs (16 per tet, not 144 DOF pairs) and expanded to 3x3
        blocks: entry (3a+i, 3b+k) sits at 9 * first_pair(a) + 3 i deg(a) + 3 rank_a(b) + k,
        where rank_a(b) is b's position among a's sorted neighbours.
        """
        blocks = [d for _, d in self.solids] + [d for _, d in self.trusses]
        nn = self.model.n_nodes
        pair_keys = []
        for d in blocks:
            k = d.elements.shape[1]
            a = np.broadcast_to(d.elements[:, :, None], (len(d.elements), k, k))
            b = np.broadcast_to(d.elements[:, None, :], (len(d.elements), k, k))
            pair_keys.append((a.astype(np.int64) * nn + b).ravel())
        allkeys = np.concatenate(pair_keys) if pair_keys else np.zeros(0, np.int64)
        pairs, inverse = np.unique(allkeys, return_inverse=True)
        pa, pb = pairs // nn, pairs % nn
        deg = np.bincount(pa, minlength=nn)
        first = np.zeros(nn + 1, np.int64)
        np.cumsum(deg, out=first[1:])
        rank = np.arange(len(pairs)) - first[pa]
        # CSR arrays: row 3a+i holds, for each neighbour b in order, columns 3b, 3b+1, 3b+2
        row_len = np.repeat(3 * deg, 3)
        indptr = np.zeros(self.n_dof + 1, np.int64)
        np.cumsum(row_len, out=indptr[1:])
        self._nnz = nnz = int(indptr[-1])
        # np.bincount takes intp indices: an int32 scatter was converted at every call (0.15 s of a
        # standard tangent's 2.2 s; 232 MB more kept for its 58 M entries)
        idx_t = np.intp
        self._indices = np.empty(nnz, np.int32)
        for i in range(3):
            for k in range(3):
                self._indices[9 * first[pa] + 3 * i * deg[pa] + 3 * rank + k] = 3 * pb + k
        start = 0
        for d in blocks:
            k = d.elements.shape[1]
            m = len(d.elements)
            p = inverse[start : start + m * k * k].reshape(m, k, 1, k, 1)
            start += m * k * k
            a = pa[p]
            i = np.arange(3, dtype=idx_t).reshape(1, 1, 3, 1, 1)
            kk = np.arange(3, dtype=idx_t).reshape(1, 1, 1, 1, 3)
            # small terms first, in the index type: only the last sum is element-entry sized
            base = (9 * first[a] + 3 * rank[p]).astype(idx_t)  # (m, k, 1, k, 1)
            pos = (base + (3 * deg[a]).astype(idx_t) * i) + kk  # (m, k, 3, k, 3) = element entry order
            d.scatter = pos.reshape(-1)
        self._indptr = indptr  # last: the pattern is complete

    def matrix(self, data: np.ndarray) -> sp.csr_matrix:
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(self.n_dof, self.n_dof))

    # ------------------------------------------------------------------ solids
    def _solid_chunk(self, d: SolidData, sl: slice, u: np.ndarray, tangent: bool, out_f, out_k, out_w, out_j):
        ue = u[d.elements[sl]]
        dN = d.dN[sl]
        V = d.V[sl]
        F = deformation_gradient(ue, dN)
        J = det3(F)
        out_j[sl] = J
        if np.any(J <= 0):
            return
        # matmul takes a slow path for transposed views of 3x3 stacks (354 us against 57 us per
        # 2048 elements): the transposes are copied once
        Ft = np.ascontiguousarray(F.transpose(0, 2, 1))
        C = np.matmul(Ft, F)
        if tangent:
            S, D = d.material.stress_tangent(C)
        else:
            S = d.material.stress(C)
        if out_w is not None:
            out_w[sl] = V * d.material.energy(C)
        VS = voigt_to_sym(S)
        VS *= V[:, None, None]  # the volume folded into S and D once, not into the 144 entries of K
        # f_ai = V P_iJ dN_aJ with P = F S; all products are batched matmuls (NumPy's matmul kernel
        # is 5-10x faster than einsum on stacks of small matrices)
        np.matmul(dN, np.matmul(VS, Ft), out=out_f[sl].reshape(-1, 4, 3))
        if not tangent:
            return
        m = len(V)
        B = strain_displacement(F, dN)
        K = out_k[sl]
        np.matmul(B.transpose(0, 2, 1), np.matmul(D * V[:, None, None], B), out=K)
        geo = np.matmul(dN, np.matmul(VS, np.ascontiguousarray(dN.transpose(0, 2, 1))))  # V dN_a . S . dN_b, (m, 4, 4)
        K4 = K.reshape(m, 4, 3, 4, 3)
        for i in range(3):
            K4[:, :, i, :, i] += geo

    # ------------------------------------------------------------------ trusses
    @staticmethod
    def _truss(d: TrussData, u: np.ndarray, X: np.ndarray, tangent: bool):
        # the chord dx = sum_i w_i x_i (w = (-1, 1) for a 2-node truss): node i takes w_i of the
        # second end's force N n, and the tangent's block (i, j) is w_i w_j of its 3 x 3 block
        w = d.weights
        dx = np.einsum("mk,mki->mi", w, X[d.elements] + u[d.elements])
        L = np.linalg.norm(dx, axis=1)
        n = dx / L[:, None]
        N, dN_dL = d.material.axial_force(L, d.L0, d.area)
        f = (w[:, :, None] * (N[:, None] * n)[:, None, :]).reshape(len(L), -1)
        W = d.material.axial_energy(L, d.L0, d.area)
        if not tangent:
            return f, None, W
        nn = n[:, :, None] * n[:, None, :]
        kbb = dN_dL[:, None, None] * nn + (N / L)[:, None, None] * (np.eye(3) - nn)
        K = (w[:, :, None, None, None] * w[:, None, None, :, None]) * kbb[:, None, :, None, :]  # (m, k, 3, k, 3)
        return f, K.reshape(len(L), -1), W

    # ------------------------------------------------------------------ public
    def assemble(self, u: np.ndarray, tangent: bool = True, energy: bool = False):
        """Internal forces f (n_dof,), tangent K (CSR or None) and, if asked, the strain energy
        (N mm; else None) at displacement u. Raises InvertedElementsError when any tet has det F <= 0.
        """
        want_energy = energy
        # Newton evaluates each converged state twice (its last iteration, then the next increment's
        # start) and the solids carry no history: the last evaluation is kept and served again
        last = self._last
        if last is not None and (last[1] is not None or not tangent) and (last[2] is not None or not want_energy) \
                and np.array_equal(last[0], u):
            self.force_scale = last[3]
            return last[4].copy(), (last[1] if tangent else None), last[2]
        f, K, W = self._assemble(u, tangent, want_energy)
        self._last = (u.copy(), K, W, self.force_scale, f.copy())  # the caller may change its f in place
        return f, K, W

    def _assemble(self, u: np.ndarray, tangent: bool, want_energy: bool):
        u3 = u.reshape(-1, 3)
        f = np.zeros(self.n_dof)
        abs_sum, abs_n = 0.0, 0
        data = np.zeros(self.nnz) if tangent else None
        energy = 0.0
        # the residual alone is cheap per element: the pool's hand-offs cost more than the second
        # core gains (measured on 48k tets: 45 ms serial against 64-74 ms on two threads)
        pool = ThreadPoolExecutor(self.n_threads) if self.n_threads > 1 and tangent else None
        blocks = self.solids
        if self._held and u3[self._held_nodes].any():
            # a held node has moved (not a zero-displacement support after all): its elements too
            blocks = blocks + list(self._held.items())
        try:
            for name, d in blocks:
                m = len(d.V)
                fe = d.buffer("f", (m, 12))
                ke = d.buffer("k", (m, 144)) if tangent else None
                we = np.zeros(m) if want_energy else None
                je = d.buffer("j", (m,))
                slices = [slice(i, min(i + self.chunk, m)) for i in range(0, m, self.chunk)]
                args = (d, u3, tangent, fe, ke.reshape(m, 12, 12) if tangent else None, we, je)
                if pool is not None and len(slices) > 1:
                    list(pool.map(lambda s: self._solid_chunk(d, s, *args[1:]), slices))
                else:
                    for s in slices:
                        self._solid_chunk(d, s, *args[1:])
                bad = np.flatnonzero(je <= 0)
                if len(bad):
                    blk = next(b for b in self.model.solid_blocks if b.name == name)
                    where = self.model.nodes[d.elements[bad[0]]].mean(axis=0)
                    raise InvertedElementsError(len(bad), name, blk.labels[d.order[bad]].tolist(), where)
                f += np.bincount(d.dofs.ravel(), weights=fe.ravel(), minlength=self.n_dof)
                a = np.abs(fe)
                abs_sum += float(a.sum())
                abs_n += int(np.count_nonzero(a))
                if tangent:
                    data += _bincount(d.scatter, ke.ravel(), self.nnz, pool, d.cuts)
                if want_energy:
                    energy += float(we.sum())
        finally:
            if pool is not None:
                pool.shutdown()
        for name, d in self.trusses:
            fe, ke, W = self._truss(d, u3, self.model.nodes, tangent)
            f += np.bincount(d.dofs.ravel(), weights=fe.ravel(), minlength=self.n_dof)
            if tangent:
                data += np.bincount(d.scatter, weights=ke.ravel(), minlength=self.nnz)
            energy += float(W.sum())
        #: ABAQUS's spatial force average: the mean magnitude of the elements' nodal force components
        #: (nonzero ones) at the last evaluation, N; the net assembled force of an interior node is
        #: ~0 at equilibrium, so it cannot serve as the scale of the residual tolerance
        self.force_scale = abs_sum / abs_n if abs_n else 0.0
        return f, (self.matrix(data) if tangent else None), (energy if want_energy else None)
