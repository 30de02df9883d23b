"""Contact search: slave points against a triangulated master surface, no all-pairs.

A k-d tree (scipy.spatial.cKDTree) over the current master facet centroids gives each slave
point its ``k`` nearest facets within a search radius; the closest-point projection onto each
candidate is computed in one vectorised pass and the best candidate kept:

* facets whose plane projection falls inside the triangle (barycentric coordinates >= -tol) are
  preferred, the one with the smallest |normal distance| winning (so the far side of a thin body
  is never chosen over the near side);
* otherwise the nearest clamped point (an edge or vertex) is used with that facet's normal.

The tree is rebuilt on the deformed master at every call (finite sliding: re-projection every
Newton iteration); building it for 40k facets costs a few milliseconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass
class Projection:
    """Per slave point: facet index (-1 = none found), barycentric coordinates (n, 3) of the
    closest point, unit facet normal (n, 3) and signed normal gap (mm, > 0 outside the master)."""

    tri: np.ndarray
    bary: np.ndarray
    normal: np.ndarray
    gap: np.ndarray

    @property
    def found(self) -> np.ndarray:
        return self.tri >= 0


def facet_normals(a, b, c) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (right-hand rule a->b->c) and areas (mm^2) of triangles."""
    cr = np.cross(b - a, c - a)
    area2 = np.linalg.norm(cr, axis=-1)
    return cr / np.where(area2 > 0, area2, 1.0)[..., None], 0.5 * area2


def plane_coordinates(p, a, b, c):
    """Barycentric coordinates (..., 3) of the projections of p on the planes of triangles (a, b, c),
    all (..., 3), unclamped, and whether each lies inside its triangle (...,)."""
    ab, ac, ap = b - a, c - a, p - a
    d00 = np.einsum("...i,...i->...", ab, ab)
    d01 = np.einsum("...i,...i->...", ab, ac)
    d11 = np.einsum("...i,...i->...", ac, ac)
    d20 = np.einsum("...i,...i->...", ap, ab)
    d21 = np.einsum("...i,...i->...", ap, ac)
    den = d00 * d11 - d01 * d01
    den = np.where(den > 0, den, 1.0)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    return np.stack([1 - v - w, v, w], axis=-1), (v >= 0) & (w >= 0) & (v + w <= 1)


def clamped_coordinates(p, a, b, c, plane, out):
    """The barycentric coordinates ``plane`` (..., 3) of p on triangles (a, b, c) with those where
    ``out`` (...,) replaced by the closest point's on the triangle's edges, for projections that lie
    outside (Ericson, Real-Time Collision Detection 5.1.5, vectorised by region masks)."""
    best = plane.copy()
    if out.any():
        cand = []
        for (i, j) in ((0, 1), (0, 2), (1, 2)):
            P = (a, b, c)
            e0, e1 = P[i][out], P[j][out]
            e = e1 - e0
            t = np.clip(np.einsum("...i,...i->...", p[out] - e0, e) / np.maximum(np.einsum("...i,...i->...", e, e), 1e-300), 0, 1)
            q = e0 + t[..., None] * e
            bc = np.zeros(t.shape + (3,))
            bc[..., i] = 1 - t
            bc[..., j] = t
            cand.append((np.linalg.norm(p[out] - q, axis=-1), bc))
        dist = np.stack([c_[0] for c_ in cand], axis=-1)
        k = np.argmin(dist, axis=-1)
        bcs = np.stack([c_[1] for c_ in cand], axis=-2)
        best[out] = np.take_along_axis(bcs, k[..., None, None], axis=-2)[..., 0, :]
    return best


def project_points(points: np.ndarray, x_master: np.ndarray, tris: np.ndarray, k: int = 8,
                   radius: float = np.inf, inside_tol: float = 1e-6, prefer: np.ndarray | None = None) -> Projection:
    """Project ``points`` (n, 3) on the surface of triangles ``tris`` (m, 3) with node positions
    ``x_master``; candidates farther than ``radius`` (mm, from the facet centroid) are ignored.
    ``prefer`` (n,) facet per point (e.g. the last iteration's) kept whenever the point still
    is within 1e-4 facet sizes of the best candidate's distance: this removes
    the flip-flop between two facets of a shared edge that stalls Newton at ~p A x (kink angle)."""
    n = len(points)
    out = Projection(np.full(n, -1, np.int64), np.zeros((n, 3)), np.zeros((n, 3)), np.full(n, np.inf))
    if n == 0 or len(tris) == 0:
        return out
    A, B, C = x_master[tris[:, 0]], x_master[tris[:, 1]], x_master[tris[:, 2]]
    cent = (A + B + C) / 3.0
    k = min(k, len(tris))
    tree = cKDTree(cent)
    dist, idx = tree.query(points, k=k, distance_upper_bound=radius)
    if k == 1:
        dist, idx = dist[:, None], idx[:, None]
    valid = idx < len(tris)
    # points with no facet within the radius keep the empty projection, and the closest-point
    # algebra runs for the rest only (the foot's heel and arch skin points lie beyond the pad's)
    near = np.flatnonzero(valid.any(axis=1))
    if len(near) == 0:
        return out
    valid, idx, points = valid[near], idx[near], points[near]
    prefer = None if prefer is None else prefer[near]
    n = len(near)
    idx_c = np.where(valid, idx, 0)
    a, b, c = A[idx_c], B[idx_c], C[idx_c]
    pk = np.broadcast_to(points[:, None, :], a.shape)
    nrm, _ = facet_normals(a, b, c)
    plane, strict = plane_coordinates(pk, a, b, c)
    inside = np.all(plane >= -inside_tol, axis=-1) & valid
    has_in = inside.any(axis=1)
    # a candidate's clamped point counts only where it can be picked: inside within the tolerance,
    # the point's preferred facet, or any of a point with none inside. The standard pad's search
    # (38k points near it, 303k candidates) clamps 13k instead of 268k: 0.42 -> 0.25 s, the same bits
    clamp = valid & (inside | ~has_in[:, None])
    if prefer is not None:
        clamp |= valid & (idx_c == prefer[:, None])
    best = clamped_coordinates(pk, a, b, c, plane, clamp & ~strict)
    q = np.einsum("nkj,nkji->nki", best, np.stack([a, b, c], axis=-2))
    gap = np.einsum("nki,nki->nk", pk - q, nrm)
    dclamp = np.linalg.norm(pk - q, axis=-1)
    # score: inside candidates by |gap|, others by clamped distance, inside always first
    big = np.inf
    score_in = np.where(inside, np.abs(gap), big)
    score_out = np.where(valid, dclamp, big)
    pick = np.where(has_in, np.argmin(score_in, axis=1), np.argmin(score_out, axis=1))
    if prefer is not None:
        rows = np.arange(n)
        val = np.where(inside, np.abs(gap), np.where(valid, dclamp, big))
        best_val = val[rows, pick]
        size = np.linalg.norm(b - a, axis=-1)
        keep = valid & (idx_c == prefer[:, None]) & (val <= best_val[:, None] + 1e-4 * size)
        has_keep = keep.any(axis=1)
        pick = np.where(has_keep, np.argmax(keep, axis=1), pick)
    ok = valid[np.arange(n), pick]
    rows = np.arange(n)
    out.tri[near] = np.where(ok, idx_c[rows, pick], -1)
    out.bary[near] = np.where(ok[:, None], best[rows, pick], 0.0)
    out.normal[near] = np.where(ok[:, None], nrm[rows, pick], 0.0)
    out.gap[near] = np.where(ok, gap[rows, pick], np.inf)
    return out
