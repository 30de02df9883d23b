"""Sliding cables: tendons running over frictionless bony pulleys.

A cable is a path of nodes x_0 ... x_k (the muscle end, via points on the bones it wraps, its
insertion). Its length is the sum of its segments and its tension N follows a truss law
(footfe.materials.truss, tension-only) of that length:

    L = sum_s |x_b(s) - x_a(s)|,   N = N(L, L0)
    f_int = N dL/dx,               dL/dx_a = -e_s,  dL/dx_b = +e_s     (e_s: unit vector a -> b)
    K = (dN/dL) g g^T + N sum_s (I - e_s e_s^T) / L_s [[1, -1], [-1, 1]]     (g = dL/dx)

The tension is the same in every segment, so a muscle force pulling the free end reaches the
insertion and each via point is pulled along the bisector of its two segments: the tendon glides
in its sheath round the malleoli and under the sustentaculum or the cuboid, as in a
musculoskeletal path model (OpenSim's via points; ABAQUS builds it from SLIPRING connectors). A
chain of separate two-node trusses between bone nodes instead ends the muscle's pull at the first
bone it touches.

>>> import numpy as np
>>> from footfe.materials.truss import TrussElastic
>>> x = np.array([[0.0, 0, 0], [10, 0, 0], [10, 10, 0]])        # one pulley at node 1
>>> cab = CableSet([SlidingCable("T", np.array([0, 1, 2]), TrussElastic(100.0), 1.0)], x)
>>> f, K, sym = cab.evaluate(np.array([-0.2, 0, 0, 0, 0, 0, 0, 0, 0]), True)   # stretched 1 %
>>> np.round(f.reshape(-1, 3), 6).tolist()                      # N = E A 0.01 = 1 N everywhere
[[-1.0, 0.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, 0.0]]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from footfe.errors import ModelError


@dataclass(frozen=True, eq=False)
class SlidingCable:
    """A cable along node ``path`` (>= 2 nodes, muscle end first), truss ``material`` and ``area`` (mm^2)."""

    name: str
    path: np.ndarray
    material: object
    area: float

    def __post_init__(self):
        p = np.asarray(self.path, np.int64)
        if p.ndim != 1 or len(p) < 2 or np.any(p[1:] == p[:-1]):
            raise ModelError(f"cable {self.name!r}: its path needs >= 2 nodes, no node twice in a row")
        object.__setattr__(self, "path", p)


class CableSet:
    """Newton contribution of sliding cables on reference nodes ``X`` (n, 3): ``evaluate(u, tangent)``
    returns (f_int (3n,), K or None, symmetric=True).

    ``patches``: path nodes whose point is the weighted mean of a patch of nodes, {node: (patch
    nodes, weights summing to 1)} (ABAQUS's distributing coupling): the force the cable puts on that
    point is spread over the patch, f_patch = w f, and the tangent is P^T K P with x_points = P x."""

    def __init__(self, cables: list[SlidingCable], X: np.ndarray, patches: dict | None = None):
        self.cables = list(cables)
        self.X = np.asarray(X, float)
        self.a = np.concatenate([c.path[:-1] for c in self.cables]) if self.cables else np.zeros(0, np.int64)
        self.b = np.concatenate([c.path[1:] for c in self.cables]) if self.cables else np.zeros(0, np.int64)
        self.owner = np.repeat(np.arange(len(self.cables)), [len(c.path) - 1 for c in self.cables])
        self.P = None  # (3n, 3n) x_points = P x, identity but at the patched nodes
        if patches:
            n = len(self.X)
            rows, cols, vals = [np.arange(n)], [np.arange(n)], [np.ones(n)]
            for node, (nodes, w) in patches.items():
                w = np.asarray(w, float)
                if len(nodes) != len(w) or not np.isclose(w.sum(), 1.0) or np.any(w < 0):
                    raise ModelError(f"cable point at node {node}: its patch's weights must be >= 0 and sum to 1")
                vals[0][node] = 0.0
                rows.append(np.full(len(nodes), node))
                cols.append(np.asarray(nodes, np.int64))
                vals.append(w)
            P = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
            self.P = sp.kron(P, sp.identity(3), format="csr")
            self._PT = self.P.T.tocsr()
        self.L0 = self.lengths(np.zeros(self.X.size))
        if np.any(self.L0 <= 0):
            raise ModelError(f"cable(s) {[c.name for c, l in zip(self.cables, self.L0) if l <= 0]} have zero length")

    def _points(self, u) -> np.ndarray:
        """(n, 3) positions of the cables' points: the nodes', or their patches' weighted means."""
        x = self.X + np.asarray(u).reshape(-1, 3)
        return x if self.P is None else (self.P @ x.ravel()).reshape(-1, 3)

    def _segments(self, u):
        x = self._points(u)
        d = x[self.b] - x[self.a]
        Ls = np.linalg.norm(d, axis=1)
        return d / Ls[:, None], Ls

    def lengths(self, u) -> np.ndarray:
        """Current length of every cable (mm)."""
        return np.bincount(self.owner, self._segments(u)[1], minlength=len(self.cables))

    def _law(self, L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, dN/dL) per cable at lengths ``L``; a handful of cables: the law per cable, not per element."""
        out = [c.material.axial_force(np.array([l]), np.array([l0]), c.area) for c, l, l0 in zip(self.cables, L, self.L0)]
        return np.array([o[0][0] for o in out]), np.array([o[1][0] for o in out])

    def tensions(self, u) -> tuple[np.ndarray, np.ndarray]:
        """(N, strain) per cable at displacement ``u``."""
        L = self.lengths(u)
        return self._law(L)[0], L / self.L0 - 1.0

    def evaluate(self, u, tangent: bool = True):
        n_dof = self.X.size
        f = np.zeros(n_dof)
        if not self.cables:
            return f, None, True
        e, Ls = self._segments(u)
        L = np.bincount(self.owner, Ls, minlength=len(self.cables))
        N, k = self._law(L)
        Ns = N[self.owner][:, None] * e
        dofs_a = 3 * self.a[:, None] + np.arange(3)
        dofs_b = 3 * self.b[:, None] + np.arange(3)
        np.add.at(f, dofs_a, -Ns)
        np.add.at(f, dofs_b, Ns)
        if self.P is not None:
            f = self._PT @ f
        if not tangent:
            return f, None, True
        rows, cols, vals = [], [], []
        # geometric part, per segment: N / L_s (I - e e^T) on [[1, -1], [-1, 1]]
        G = (N[self.owner] / Ls)[:, None, None] * (np.eye(3) - np.einsum("si,sj->sij", e, e))
        for da, db, sgn in ((dofs_a, dofs_a, 1.0), (dofs_b, dofs_b, 1.0), (dofs_a, dofs_b, -1.0), (dofs_b, dofs_a, -1.0)):
            rows.append(np.repeat(da, 3, axis=1).ravel())
            cols.append(np.tile(db, (1, 3)).ravel())
            vals.append((sgn * G).ravel())
        # material part, per cable: dN/dL g g^T with g = dL/dx over the cable's segment ends
        for i in range(len(self.cables)):
            s = np.flatnonzero(self.owner == i)
            gd = np.concatenate([dofs_a[s].ravel(), dofs_b[s].ravel()])
            gv = np.concatenate([-e[s].ravel(), e[s].ravel()])
            rows.append(np.repeat(gd, len(gd)))
            cols.append(np.tile(gd, len(gd)))
            vals.append(k[i] * np.outer(gv, gv).ravel())
        K = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n_dof, n_dof))
        if self.P is not None:
            K = (self._PT @ K @ self.P).tocsr()
        return f, K, True

    def coupled_bodies(self, model) -> list[set[int]]:
        """Each cable ties the bodies its path touches (its free muscle end is a body of its own)."""
        from footfe.model.checks import bodies

        _, comp = bodies(model)
        touched = [c.path if self.P is None else np.unique((self.P[3 * c.path].nonzero()[1]) // 3) for c in self.cables]
        return [set(np.unique(comp[t]).tolist()) for t in touched]
