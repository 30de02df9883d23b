"""Newton corrections of stiff bodies taken as finite rotations.

A Newton correction ``d`` moves every node along a straight line. For a stiff body that turns (a
bone, E = 7300 MPa, in soft tissue of ~0.1 MPa), the straight line is not a rigid motion: turning
by an angle theta along it stretches the body by theta^2 / 2 in the plane of the turn, and that
spurious strain costs E theta^2 / 2 of stress. In the coarse push-off's first increments, Newton's
corrections turned the distal phalanges 3.5-5.5 deg and the calcaneus 2.5-3 deg an iteration; the
energy's cubic and higher terms along the line were 8-23 times its linear and quadratic ones, all
of them in the bone at one calcaneus node (session 22's probe of the line search), and the line
search cut those steps to 0.19-0.40 of the correction.

Here each body's part of the correction is split (least squares) into a rigid motion -- a
translation ``a`` and a small rotation ``w`` about the body's centroid ``c`` -- and the rest; the
rigid part is then applied exactly (Rodrigues' rotation by ``s w`` for a step ``s``), the rest
linearly:

    x_new = c + s a + R(s w) (x - c) + s (d - a - w x (x - c))

It is the same correction to first order (the converged solution and every convergence test are
unchanged); only the path between iterates changes, onto the manifold of the bodies' rigid motions.
Bodies with a prescribed degree of freedom are updated linearly.

The rest of the mesh is linear, so the turn's second-order part, (R(s w) - I - s W) (x - c), would
jump from full on a body's nodes to none on its neighbours'. Across one element of size h that is a
strain of about theta^2 |x - c| / h, harmless in soft tissue but not in the Achilles tendon
(816 MPa) next to the turning calcaneus: at the standard resolution (h ~ 2 mm) its nodes 3 mm
from the bone took 3-23 N of residual and the line search cut the steps to 0.4. So nodes within
``blend`` mm of a body take that part with the weight 1 - distance / blend (a weighted mean of the
bodies near them), and the jump spreads over ``blend`` instead of h.

>>> import numpy as np
>>> X = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
>>> sb = StiffBodies(X, [np.arange(4)])
>>> w = np.array([0.0, 0.0, 0.5])             # a 0.5 rad turn about z, linearised
>>> c = X.mean(axis=0)
>>> d = np.cross(w, X - c).ravel()
>>> u = sb.advance(np.zeros(12), np.arange(12), d, 1.0).reshape(-1, 3)
>>> x = X + u                                # turned exactly: no edge length changes
>>> bool(np.allclose(np.linalg.norm(x[1:] - x[0], axis=1), 1.0))
True
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from footfe.errors import ModelError


def straight(u: np.ndarray, free: np.ndarray, delta: np.ndarray, s: float) -> np.ndarray:
    """u + s delta on the free DOFs ``free``: Newton's own update, for every node not in a body."""
    out = u.copy()
    out[free] += s * delta
    return out


def rotate(r: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Rodrigues: rows of ``r`` (m, 3) turned by the rotation vectors ``theta`` (m, 3), rad."""
    t = np.linalg.norm(theta, axis=1, keepdims=True)
    k = np.divide(theta, t, out=np.zeros_like(theta), where=t > 0)
    cos, sin = np.cos(t), np.sin(t)
    return r * cos + np.cross(k, r) * sin + k * np.einsum("ij,ij->i", k, r)[:, None] * (1.0 - cos)


#: mm over which a body's turn fades out into the nodes round it (see the module docstring)
BLEND = 8.0


class StiffBodies:
    """Node groups (one per stiff body) whose Newton corrections are applied as finite rotations.

    ``X``: reference coordinates (n_nodes, 3); ``groups``: node index arrays, disjoint; ``blend``:
    mm over which the turn's second-order part fades out into the other nodes (0: none)."""

    def __init__(self, X: np.ndarray, groups: Sequence[np.ndarray], blend: float = BLEND):
        from scipy.spatial import cKDTree

        groups = [np.asarray(g, dtype=np.int64).ravel() for g in groups]
        groups = [g for g in groups if len(g) >= 3]  # fewer nodes cannot carry a rotation
        self.X = np.asarray(X, dtype=float)
        self.nodes = np.concatenate(groups) if groups else np.zeros(0, np.int64)
        self.group = np.repeat(np.arange(len(groups)), [len(g) for g in groups])
        self.n_groups = len(groups)
        if len(np.unique(self.nodes)) != len(self.nodes):
            raise ModelError("stiff bodies share nodes: each node may belong to one body only")
        # (node, body, weight) of the nodes round the bodies: 1 - distance / blend (reference frame)
        member = np.full(len(self.X), -1, np.int64)
        member[self.nodes] = self.group
        others = np.flatnonzero(member < 0)
        rows = [(self.nodes, self.group, np.ones(len(self.nodes)))]
        if blend > 0 and len(others):
            for k, gnodes in enumerate(groups):
                dist, _ = cKDTree(self.X[gnodes]).query(self.X[others], distance_upper_bound=blend)
                near = np.isfinite(dist)
                rows.append((others[near], np.full(near.sum(), k), 1.0 - dist[near] / blend))
        self.w_node = np.concatenate([r[0] for r in rows])
        self.w_group = np.concatenate([r[1] for r in rows])
        self.weight = np.concatenate([r[2] for r in rows])
        # a node near several bodies takes their weighted mean, faded by its largest weight
        total = np.bincount(self.w_node, weights=self.weight, minlength=len(self.X))
        peak = np.zeros(len(self.X))
        np.maximum.at(peak, self.w_node, self.weight)
        self.weight = self.weight * (peak / np.where(total > 0, total, 1.0))[self.w_node]
        self._free: np.ndarray | None = None
        self._rotating = np.zeros(0, bool)
        self._node_free = np.zeros(0, bool)

    def _rotating_groups(self, free: np.ndarray, n_dof: int) -> np.ndarray:
        # the free DOFs are one array per step; holding it keeps the identity test sound
        if free is not self._free:
            is_free = np.zeros(n_dof, bool)
            is_free[free] = True
            self._node_free = is_free.reshape(-1, 3).all(axis=1)
            # a body with any prescribed DOF moves as Newton says (its turn is not free)
            fixed_groups = np.bincount(self.group[~self._node_free[self.nodes]], minlength=self.n_groups) > 0
            self._rotating, self._free = ~fixed_groups, free
        return self._rotating

    def advance(self, u: np.ndarray, free: np.ndarray, delta: np.ndarray, s: float) -> np.ndarray:
        """u + s delta on the free DOFs ``free``, with each stiff body's rigid part turned exactly
        (and the nodes round it taking that turn's second-order part in part)."""
        out = straight(u, free, delta, s)
        if not self.n_groups or s == 0.0:
            return out
        rotating = self._rotating_groups(free, len(u))
        sel = rotating[self.group]
        if not sel.any():
            return out
        nodes, g = self.nodes[sel], self.group[sel]
        d_full = np.zeros(len(u))
        d_full[free] = delta
        D = d_full.reshape(-1, 3)[nodes]
        x3 = self.X + u.reshape(-1, 3)
        x = x3[nodes]
        count = np.bincount(g, minlength=self.n_groups)[:, None].astype(float)
        count[count == 0] = 1.0

        def per_group(v):  # (m, k) -> (n_groups, k) sums
            return np.stack([np.bincount(g, weights=v[:, j], minlength=self.n_groups) for j in range(v.shape[1])], axis=1)

        c = per_group(x) / count
        r = x - c[g]
        a = per_group(D) / count
        b = per_group(np.cross(r, D - a[g]))
        # J = sum(|r|^2 I - r r^T): the body's "inertia" about its centroid, J w = sum r x d
        rr = np.einsum("ij,ik->ijk", r, r).reshape(-1, 9)
        J = (per_group(np.einsum("ij,ij->i", r, r)[:, None])[:, :, None] * np.eye(3)
             - per_group(rr).reshape(-1, 3, 3))
        ok = np.linalg.det(J) > 1e-12 * np.einsum("kii->k", J) ** 3
        w = np.zeros_like(b)
        w[ok] = np.linalg.solve(J[ok], b[ok][:, :, None])[:, :, 0]
        # the turn's second-order part, (R(s w) - I - s W) r, on the bodies (weight 1) and round them
        take = rotating[self.w_group] & self._node_free[self.w_node]
        wn, wg, wt = self.w_node[take], self.w_group[take], self.weight[take]
        rj = x3[wn] - c[wg]
        second = (rotate(rj, s * w[wg]) - rj - s * np.cross(w[wg], rj)) * wt[:, None]
        o3 = out.reshape(-1, 3)
        np.add.at(o3, wn, second)
        return out
