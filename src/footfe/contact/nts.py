"""Node-to-surface contact of one pair as a Newton contribution (see footfe.solver.newton._System).

Kinematics (mm): slave node s at x_s, its closest point x_p = sum_i N_i x_i on a master facet
with unit outward normal n (from the master towards the slave); gap g = (x_s - x_p) . n,
overclosure h = -g (+ the ADJUST offset). With A_s the slave node's tributary area (mm^2, one
third of each undeformed slave facet touching it; 1 mm^2 per node for TYPE=NODE surfaces, as
ABAQUS) and p(h) the normal law (MPa), the contact forces are (in the internal-force sense the
solver adds to f_int, i.e. minus the force on the body)

    f_s = -A_s p n,   f_i = +A_s p N_i n                     (normal)
    f_s = -A_s tau,   f_i = +A_s N^a_i tau                   (friction, tau on the slave)

with the friction anchored at master point N^a (footfe.contact.friction). The tangent is

    K = A_s p'(h) G G^T  (+ friction blocks),   G = dh/du = [-n; N_1 n; N_2 n; N_3 n]

plus the geometric term A_s p d2h/du2 (rotation of the master facet normal, see gap_hessian),
which is symmetric: it is small for hard contact (relative size penetration / facet size) but
dominates for a law that carries pressure across a finite gap (the elastic foundation).
Frictionless contact is symmetric. With ``Coulomb.tangent='symmetric'`` the friction blocks are
too (sliding's normal coupling and the tangent plane's rotation left out: CHOLMOD, linear Newton
rate where they matter); ``'consistent'`` adds both (unsymmetric, LU) and is the exact derivative.

Outputs per slave node (ABAQUS names): CPRESS (MPa), CSHEAR1/2 (MPa, traction on the slave
along t1/t2), COPEN (mm, clearance; negative = penetration), CSTATUS (0 open, 1 stick, 2 slip;
closed frictionless nodes count as slipping, as in ABAQUS). Local basis: n is the master normal
at the contact point (pointing to the slave), t1 the normalised projection of the global x axis
on the tangent plane (the global z axis if x is within 0.1 deg of n), t2 = n x t1.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from footfe.contact.friction import return_map
from footfe.contact.normal import Hard
from footfe.contact.pairs import ContactPair, RigidPlane
from footfe.contact.search import Projection, facet_normals, plane_coordinates, project_points
from footfe.errors import ModelError
from footfe.solver.newton import first_refusal
from footfe.solver.linalg import coo_sum
from footfe.model.checks import GROUND, bodies, free_modes, rigid_body_modes
from footfe.model.model import Model

OPEN, STICK, SLIP = 0, 1, 2
STATUS_NAMES = {OPEN: "open", STICK: "stick", SLIP: "slip"}


@dataclass
class ContactState:
    """Contact state of one pair at a displacement field (arrays over the pair's slave nodes)."""

    pair: str
    nodes: np.ndarray  # slave node indices
    area: np.ndarray  # tributary area (mm^2)
    cpress: np.ndarray  # MPa
    cshear1: np.ndarray
    cshear2: np.ndarray
    copen: np.ndarray  # mm (inf where no master point was found)
    cstatus: np.ndarray  # 0 open, 1 stick, 2 slip
    normal: np.ndarray  # (n, 3) master normal
    tau: np.ndarray  # (n, 3) friction traction on the slave (MPa)

    @property
    def normal_force(self) -> np.ndarray:
        """Total force (N, vector) the master exerts on the slave through pressure."""
        return (self.area * self.cpress) @ self.normal

    @property
    def tangential_force(self) -> np.ndarray:
        """Total friction force (N, vector) on the slave."""
        return self.area @ self.tau

    @property
    def total_normal(self) -> float:
        """Sum of A p over the slave nodes (N)."""
        return float(self.area @ self.cpress)

    @property
    def total_tangential(self) -> float:
        return float(np.linalg.norm(self.tangential_force))

    @property
    def max_penetration(self) -> float:
        closed = self.cstatus > 0
        return float(max(0.0, -self.copen[closed].min())) if closed.any() else 0.0


def local_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ABAQUS-style tangent directions t1, t2 (n, 3) for unit normals n (n, 3)."""
    e = np.zeros_like(n)
    e[:, 0] = 1.0
    near = np.abs(n[:, 0]) > np.cos(np.radians(0.1))
    e[near] = [0.0, 0.0, 1.0]
    t1 = e - np.einsum("ni,ni->n", e, n)[:, None] * n
    t1 /= np.maximum(np.linalg.norm(t1, axis=1), 1e-300)[:, None]
    return t1, np.cross(n, t1)


#: per-model arrays every pair of a model needs (the solids' face table, node stiffness): made once
#: per model, not once per pair (with 48 pairs over 100k nodes that was 15 s of set-up, now 1.5 s)
_PER_MODEL: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _cached(model: Model, name: str, make):
    key = (id(model.nodes), model.nodes.shape, tuple(id(b.elements) for b in model.solid_blocks))
    store = _PER_MODEL.setdefault(model, {})
    if store.get("key") != key:
        store.clear()
        store["key"] = key
    if name not in store:
        store[name] = make()
    return store[name]


def _node_stiffness(model: Model) -> tuple[np.ndarray, np.ndarray]:
    """Per node: representative Young's modulus E (MPa) and element size L (mm) of the solids
    that contain it (mean over incident tets); 0 where no solid touches the node."""
    return _cached(model, "stiffness", lambda: _node_stiffness_uncached(model))


def _node_stiffness_uncached(model: Model) -> tuple[np.ndarray, np.ndarray]:
    n = model.n_nodes
    Esum, Lsum, cnt = np.zeros(n), np.zeros(n), np.zeros(n)
    X = model.nodes
    for b in model.solid_blocks:
        fn = getattr(b.material, "small_strain_moduli", None)
        E = float(fn()[0]) if fn is not None else 1.0
        x = X[b.elements]
        V = np.abs(np.einsum("ij,ij->i", np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), x[:, 3] - x[:, 0])) / 6.0
        L = np.cbrt(6 * np.sqrt(2) * V)  # edge of the regular tet of that volume
        e = b.elements.ravel()
        Esum += np.bincount(e, weights=np.full(e.size, E), minlength=n)
        Lsum += np.bincount(e, weights=np.repeat(L, 4), minlength=n)
        cnt += np.bincount(e, minlength=n)
    c = np.maximum(cnt, 1)
    return Esum / c, Lsum / c


def orient_outward(model: Model, tris: np.ndarray) -> np.ndarray:
    """Re-order facets so that their right-hand normals point out of the tet they bound (ABAQUS
    face node orders S1..S4 give inward right-hand normals); facets that bound no tet are kept."""
    tris = np.asarray(tris, np.int64)
    if not len(tris) or not model.solid_blocks:
        return tris
    n = model.n_nodes
    key = lambda t: np.sort(t, axis=1) @ np.array([n * n, n, 1], dtype=np.int64)  # noqa: E731

    def face_index():
        from footfe.model.model import C3D4_FACES

        tets = np.vstack([b.elements for b in model.solid_blocks])
        kf = key(tets[:, C3D4_FACES].reshape(-1, 3))
        return kf, np.argsort(kf), tets[:, [3, 2, 0, 1]].reshape(-1)  # opp: node not on face S1..S4

    kf, order, opp = _cached(model, "faces", face_index)
    kt = key(tris)
    pos = np.clip(np.searchsorted(kf, kt, sorter=order), 0, len(kf) - 1)
    hit = kf[order[pos]] == kt
    X = model.nodes
    nrm, _ = facet_normals(X[tris[:, 0]], X[tris[:, 1]], X[tris[:, 2]])
    towards_opp = np.einsum("ij,ij->i", X[opp[order[pos]]] - X[tris].mean(axis=1), nrm) > 0
    flip = hit & towards_opp
    out = tris.copy()
    out[flip] = tris[flip][:, [0, 2, 1]]
    return out


#: a small-sliding point whose projection lies this far (in barycentric units, about facet sizes)
#: beyond a boundary edge of its master surface overhangs it: it has no master to press on. Held
#: on the boundary facet it would be measured against that facet's extended plane (measured on the
#: foot at 4.8 kN: points up to 1.9 facets past the talonavicular, talocalcaneal and MTP1 masters'
#: edges carried 50-100 MPa on the bone stop, the largest joint "penetrations" after the talocrural)
OVERHANG = 0.25


def boundary_edges(tris: np.ndarray) -> np.ndarray:
    """(m, 3) bool: whether the edge of each triangle opposite its vertex i belongs to no other
    triangle of the surface (its boundary).

    >>> boundary_edges(np.array([[0, 1, 2], [2, 1, 3]])).tolist()
    [[False, True, True], [True, True, False]]
    """
    e = np.stack([tris[:, [1, 2]], tris[:, [2, 0]], tris[:, [0, 1]]], axis=1)  # opposite vertex 0, 1, 2
    key = np.sort(e, axis=2).reshape(-1, 2)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return (cnt[inv.ravel()] == 1).reshape(len(tris), 3)


def overhangs(tri: np.ndarray, bary: np.ndarray, boundary: np.ndarray, tol: float = OVERHANG) -> np.ndarray:
    """(n,) bool: points whose (unclamped) plane coordinates ``bary`` on facet ``tri`` lie more than
    ``tol`` past one of its boundary edges (``boundary`` from boundary_edges)."""
    ok = tri >= 0
    be = boundary[np.where(ok, tri, 0)]
    return ok & (be & (bary < -tol)).any(axis=1)


def _plane_coordinates(xs: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (m, 3) of the projections of points xs (m, 3) onto the planes of
    facets v (m, 3, 3), unclamped (they may leave [0, 1] when a point slides past an edge)."""
    return plane_coordinates(xs, v[:, 0], v[:, 1], v[:, 2])[0]


def _gap_gradient(X4: np.ndarray) -> np.ndarray:
    """d g / d(x_s, x_1, x_2, x_3) (m, 4, 3) of the signed distance g = (x_s - x_1) . n of a point
    from the plane of facet (x_1, x_2, x_3): [n, -N_1 n, -N_2 n, -N_3 n], N the barycentric
    coordinates of the (unclamped) projection."""
    xs, a, b, c = X4[:, 0], X4[:, 1], X4[:, 2], X4[:, 3]
    e1, e2, d = b - a, c - a, xs - a
    cr = np.cross(e1, e2)
    n = cr / np.linalg.norm(cr, axis=1)[:, None]
    d00, d01, d11 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    d20, d21 = (d * e1).sum(1), (d * e2).sum(1)
    den = d00 * d11 - d01 * d01
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    N = np.stack([np.ones_like(v), -(1 - v - w), -v, -w], axis=1)
    return N[:, :, None] * n[:, None, :]


def gap_hessian(X4: np.ndarray) -> np.ndarray:
    """Second derivative (m, 12, 12) of the point-to-facet-plane distance g (see _gap_gradient),
    by forward differences of its exact gradient (step 1e-8 of the facet size, about the square
    root of the rounding unit, so truncation and rounding each leave ~1e-8; symmetrised). It
    carries the rotation of the facet normal, which dominates the tangent when a law transmits
    pressure across a finite gap (elastic foundation). The 12 perturbed gradients and the
    unperturbed one are one call: twelve columns of small calls cost the foot's 21 pairs 30 s of
    a 5-minute solve, and central differences (24 gradients) twice the time of these 13.

    >>> X4 = np.array([[[0.2, 0.3, 0.5], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])
    >>> H = gap_hessian(X4)[0]
    >>> bool(np.allclose(H[:3, :3], 0.0, atol=1e-6))   # g is linear in the point's own position
    True
    >>> bool(np.allclose(H, H.T))
    True
    """
    m = len(X4)
    size = np.linalg.norm(X4[:, 2] - X4[:, 1], axis=1) + np.linalg.norm(X4[:, 3] - X4[:, 1], axis=1)
    eps = 1e-8 * size
    cols = np.arange(12)
    X = np.repeat(X4.reshape(1, m, 12), 13, axis=0)  # (0: unperturbed, 1 + j: +eps on coordinate j, point, coordinate)
    X[1 + cols, :, cols] += eps
    g = _gap_gradient(X.reshape(13 * m, 4, 3)).reshape(13, m, 12)
    H = ((g[1:] - g[0]) / eps[None, :, None]).transpose(1, 2, 0)  # (point, component, column)
    return 0.5 * (H + H.transpose(0, 2, 1))


def _expand_hessian(H4: np.ndarray, Ns: np.ndarray) -> np.ndarray:
    """The Hessian H4 (m, 4, 3, 4, 3) over (x_s, facet nodes) expanded to (slave nodes, facet
    nodes), (m, 3k, 3k): x_s = sum_k N_k x_k, so the slave blocks carry N_k (and N_k N_l)."""
    m, ks = Ns.shape
    k = ks + 3
    He = np.empty((m, k, 3, k, 3))
    He[:, :ks, :, :ks] = Ns[:, :, None, None, None] * Ns[:, None, None, :, None] * H4[:, 0, :, 0][:, None, :, None, :]
    He[:, :ks, :, ks:] = Ns[:, :, None, None, None] * H4[:, None, 0, :, 1:]
    He[:, ks:, :, :ks] = H4[:, 1:, :, 0][:, :, :, None, :] * Ns[:, None, None, :, None]
    He[:, ks:, :, ks:] = H4[:, 1:, :, 1:]
    return He.reshape(m, 3 * k, 3 * k)


def _normal_derivative(v: np.ndarray, n: np.ndarray) -> np.ndarray:
    """d n / d y_j (m, 3, 3, 3) of the unit normal n = c / |c|, c = (y_2 - y_1) x (y_3 - y_1), of
    facets v = (y_1, y_2, y_3) (m, 3, 3): dn = (I - n n) dc / |c|, with dc/dy_1 = [e_2 - e_1]x,
    dc/dy_2 = -[e_2]x, dc/dy_3 = [e_1]x ([a]x b = a x b). ``n`` gives the sign (a master whose
    outward normal is -c)."""
    e1, e2 = v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]
    c = np.cross(e1, e2)
    nc = np.linalg.norm(c, axis=1)
    sign = np.sign((c * n).sum(1))

    def skew(a):
        z = np.zeros(len(a))
        return np.stack([np.stack([z, -a[:, 2], a[:, 1]], 1), np.stack([a[:, 2], z, -a[:, 0]], 1),
                         np.stack([-a[:, 1], a[:, 0], z], 1)], 1)

    dc = np.stack([skew(e2 - e1), -skew(e2), skew(e1)], axis=1)  # (m, 3, 3, 3): node j, dc_i/dy_jk
    proj = (np.eye(3)[None] - np.einsum("mi,mj->mij", n, n)) * (sign / nc)[:, None, None]
    return np.einsum("mik,mjkl->mjil", proj, dc)


def _scatter(nodes: np.ndarray, Ke: np.ndarray, n_dof: int, col_nodes: np.ndarray | None = None) -> sp.coo_matrix:
    """Element matrices Ke (m, 3k, 3l) over node lists (m, k) (rows) and ``col_nodes`` (m, l)
    (columns; default the same nodes) as a COO (n_dof, n_dof) with duplicates: the solver sums
    every contribution in one pass (footfe.solver.newton), so a CSR here is a sort for nothing."""
    m, k = nodes.shape
    # int32 indices (any foot's DOFs fit): half the memory traffic of the copies below and of the
    # solver's sum (a pad tangent of 4300 points: 4.5 ms against 9.7 ms with int64 repeat / tile)
    idx = np.int32 if n_dof < 2**31 else np.int64
    rdofs = (3 * nodes[:, :, None] + np.arange(3)).reshape(m, 3 * k).astype(idx)
    cdofs = rdofs if col_nodes is None else (3 * col_nodes[:, :, None] + np.arange(3)).reshape(m, -1).astype(idx)
    shape = (m, rdofs.shape[1], cdofs.shape[1])
    rows = np.broadcast_to(rdofs[:, :, None], shape).ravel()
    cols = np.broadcast_to(cdofs[:, None, :], shape).ravel()
    return sp.coo_matrix((Ke.ravel(), (rows, cols)), shape=(n_dof, n_dof))


def _forces(nodes: np.ndarray, fe: np.ndarray, n_dof: int) -> np.ndarray:
    m, k = nodes.shape
    dofs = (3 * nodes[:, :, None] + np.arange(3)).reshape(m, 3 * k)
    return np.bincount(dofs.ravel(), weights=fe.reshape(m, 3 * k).ravel(), minlength=n_dof)


def triangle_rule(points: int = 7, subdivisions: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Quadrature on the unit triangle: barycentric coordinates (q, 3) and weights (q,) summing
    to 1. ``points``: 1 (centroid), 3 (degree 2) or 7 (Dunavant degree 5); each of the
    ``subdivisions``**2 congruent sub-triangles gets the rule."""
    if points == 1:
        b, w = np.array([[1 / 3, 1 / 3, 1 / 3]]), np.array([1.0])
    elif points == 3:
        b = np.array([[2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3]])
        w = np.full(3, 1 / 3)
    elif points == 7:
        a1, b1, a2, b2 = 0.059715871789770, 0.470142064105115, 0.797426985353087, 0.101286507323456
        b = np.array([[1 / 3] * 3, [a1, b1, b1], [b1, a1, b1], [b1, b1, a1], [a2, b2, b2], [b2, a2, b2], [b2, b2, a2]])
        w = np.array([0.225, *[0.132394152788506] * 3, *[0.125939180544827] * 3])
    else:
        raise ModelError(f"surface-to-surface integration: points must be 1, 3 or 7, got {points}")
    m = int(subdivisions)
    if m < 1:
        raise ModelError(f"surface-to-surface integration: subdivisions must be >= 1, got {subdivisions}")
    if m == 1:
        return b, w
    subs = []
    for i in range(m):
        for j in range(m - i):
            subs.append([(i, j), (i + 1, j), (i, j + 1)])
            if i + j < m - 1:
                subs.append([(i + 1, j), (i + 1, j + 1), (i, j + 1)])
    out_b, out_w = [], []
    for tri in subs:
        V = np.array([[1 - (a + c) / m, a / m, c / m] for a, c in tri])  # corners in barycentric coords
        out_b.append(b @ V)
        out_w.append(w / m**2)
    return np.vstack(out_b), np.concatenate(out_w)


class StatusChange(str):
    """A refusal of a converged iterate that only reports contact points opening or closing: the
    problem is unchanged and the residual exact (the solver grants it a few more iterations at most)."""

    status_only = True


class NodeToSurface:
    """The contribution of one ContactPair (see the module docstring). Built by
    footfe.contact.contributions_for; ``messages`` lists what was found/adjusted at set-up.

    Contact is enforced at *contact points* of the slave surface: its nodes (node-to-surface,
    weight = tributary area) or quadrature points of its facets (``pair.formulation ==
    'SURFACE TO SURFACE'``: weight = facet area x rule weight, slave shape functions N^s),
    so f_s = -w p N^s n. The segment form transmits a uniform pressure exactly across
    non-matching meshes (the contact patch test), node-to-surface does not. Nodal outputs are
    the area-weighted averages sum_q w_q N^s_qa v_q / sum_q w_q N^s_qa. ``weight`` scales every
    w_q (each pass of a TwoPass: 0.5)."""

    def __init__(self, model: Model, pair: ContactPair, weight: float = 1.0):
        self.model, self.pair = model, pair
        self.n_dof = model.n_dof
        self.law = pair.interaction.normal
        self.friction = pair.interaction.friction if pair.interaction.mu > 0 else None
        self.geometric_stiffness = True
        self.messages: list[str] = []
        surf = model.surfaces.get(str(pair.slave).upper(), model.surfaces.get(pair.slave))
        if surf is None:
            raise ModelError(f"contact pair {pair.name!r}: slave surface {pair.slave!r} is not defined; defined: {sorted(model.surfaces)}")
        X = model.nodes
        node_idx = getattr(surf, "node_indices", None)
        segment = pair.formulation.upper().replace("-", " ") == "SURFACE TO SURFACE"
        if node_idx is not None and len(node_idx) and not len(surf.triangles):
            if segment:
                raise ModelError(f"contact pair {pair.name!r}: surface-to-surface contact needs an element-face slave surface, "
                                 f"but {pair.slave!r} is a node surface; use TYPE=NODE TO SURFACE")
            self.slave = np.unique(np.asarray(node_idx, np.int64))
            pt_nodes, pt_N = self.slave[:, None], np.ones((len(self.slave), 1))
            pt_w = np.ones(len(self.slave))  # ABAQUS: 1 mm^2 per node of a node-based surface
        else:
            tri = surf.triangles
            if not len(tri):
                raise ModelError(f"contact pair {pair.name!r}: slave surface {pair.slave!r} is empty")
            _, a = facet_normals(X[tri[:, 0]], X[tri[:, 1]], X[tri[:, 2]])
            if segment:
                qb, qw = triangle_rule(pair.integration_points, pair.integration_subdivisions)
                pt_nodes = np.repeat(tri, len(qw), axis=0)
                pt_N = np.tile(qb, (len(tri), 1))
                pt_w = (a[:, None] * qw[None, :]).ravel()
                self.slave = np.unique(tri)
            else:
                self.slave, inv = np.unique(tri.ravel(), return_inverse=True)
                pt_nodes, pt_N = self.slave[:, None], np.ones((len(self.slave), 1))
                pt_w = np.bincount(inv, weights=np.repeat(a / 3.0, 3), minlength=len(self.slave))
        pt_w = pt_w * float(weight)  # a pass of two-pass contact carries half (TwoPass)
        self.pt_nodes, self.pt_N, self.pt_w = pt_nodes, pt_N, pt_w
        nq = len(pt_w)
        # nodal averaging operator M (n_slave, nq): entries w_q N_qa
        local = np.searchsorted(self.slave, pt_nodes)
        self.M = sp.csr_matrix((( pt_w[:, None] * pt_N).ravel(), (local.ravel(), np.repeat(np.arange(nq), pt_N.shape[1]))),
                               shape=(len(self.slave), nq))
        self.area = np.asarray(self.M.sum(axis=1)).ravel()  # tributary area per slave node (mm^2)
        # master
        self.plane = pair.master if isinstance(pair.master, RigidPlane) else None
        if self.plane is None:
            msurf = model.surfaces.get(str(pair.master).upper(), model.surfaces.get(pair.master))
            if msurf is None:
                raise ModelError(f"contact pair {pair.name!r}: master surface {pair.master!r} is not defined; defined: {sorted(model.surfaces)}")
            if not len(msurf.triangles):
                raise ModelError(f"contact pair {pair.name!r}: master surface {pair.master!r} has no element faces; a master must be "
                                 "an element-face surface (*SURFACE, TYPE=ELEMENT) or a rigid plane")
            self.tris = orient_outward(model, msurf.triangles)
            if np.isin(self.slave, self.tris).any():
                raise ModelError(f"contact pair {pair.name!r}: slave and master surfaces share nodes; a node cannot contact its own facets")
            edges = X[self.tris[:, [1, 2, 0]]] - X[self.tris]
            self.h_edge = float(np.median(np.linalg.norm(edges, axis=2)))
        else:
            self.tris = np.zeros((0, 3), np.int64)
            self.h_edge = np.inf
        # stiffness scale: softer of slave element and master surface, E / L (MPa/mm), per point
        E, L = _node_stiffness(model)
        Ls = np.where(L[self.slave] > 0, L[self.slave], np.sqrt(np.maximum(self.area, 1e-300)))
        Es = np.where(E[self.slave] > 0, E[self.slave], 1.0)
        Lq = np.einsum("qk,qk->q", pt_N, Ls[local])
        kq = np.einsum("qk,qk->q", pt_N, (Es / Ls)[local])
        if self.plane is None:
            mn = np.unique(self.tris)
            km = np.where(L[mn] > 0, E[mn] / np.maximum(L[mn], 1e-300), np.inf)
            kq = np.minimum(kq, float(np.median(km)))
        self.L, self.k_ref = Lq, kq
        self.k_pen = (np.full(nq, float(self.law.stiffness)) if isinstance(self.law, Hard) and self.law.stiffness
                      else (self.law.scale * kq if isinstance(self.law, Hard) else None))
        if self.friction is not None:
            self.kt = (np.full(nq, float(self.friction.stick_slope)) if self.friction.stick_slope
                       else (self.k_pen if self.k_pen is not None else 10.0 * kq))
        # initial state
        self.h_offset = np.zeros(nq)
        self.small = None
        self.reach = np.full(nq, np.inf)
        self.h_max = np.inf
        self._prefer = None
        self._search_cache = None  # (points, facets, prefer, projection) of the last search (see _search)
        proj0 = self._project(X)
        gap0 = proj0.gap
        self.t_c = self.law.thicknesses(np.where(np.isfinite(gap0), gap0, 0.0)) if self.law.uses_thickness() else np.zeros(nq)
        self.reach = self.law.reach(self.t_c)
        self.off = np.zeros(nq, bool)  # small sliding: points overhanging their master (inactive)
        if pair.small_sliding:
            self.small = (proj0.tri.copy(), proj0.bary.copy())
            if self.plane is None:
                self._boundary = boundary_edges(self.tris)
                self.off = overhangs(*self.small, self._boundary)
        found = proj0.found
        pen = found & (gap0 < -1e-9 * self.L)
        # a joint's bones start apart (footfe.results.contact.bone_overlap is 0 on the unloaded
        # foot), so a joint's slave point behind its master facet's plane is a projection artefact
        # at the surfaces' rims, measured against an edge facet's extended plane (the coarse
        # phantom: 0-3 such points per joint and pass, up to 2.5 mm "deep"). Pressed, it would
        # push the joint apart through the bone stop at no load (two-pass, 1000 MPa/mm: the first
        # increment inverted bone elements). It is left out of the contact for good.
        self.behind = pen if self.law.uses_thickness() else np.zeros(nq, bool)
        if self.behind.any():
            self.messages.append(f"contact pair {pair.name!r}: {int(pen.sum())} slave point(s) of {pair.slave} lie behind their master "
                                 f"facet's plane initially (up to {-gap0[pen].min():.3g} mm; bones cannot start inside bones): left out")
            self.off |= self.behind
            pen = np.zeros(nq, bool)
        if pair.adjust is not None and not self.law.uses_thickness():
            adj = found & (gap0 < pair.adjust)
            self.h_offset[adj] = gap0[adj]
            if adj.any():
                self.messages.append(f"contact pair {pair.name!r}: ADJUST={pair.adjust:g} moved {int(adj.sum())} slave point(s) onto the "
                                     f"master (largest move {np.abs(gap0[adj]).max():.3g} mm), strain-free")
        elif pen.any():
            self.messages.append(f"contact pair {pair.name!r}: {int(pen.sum())} slave point(s) penetrate the master initially (max "
                                 f"{-gap0[pen].min():.3g} mm); the overclosure is resolved in the first increment (use ADJUST= to remove it strain-free)")
        if self.plane is None:
            worst = float(-(gap0[pen] - self.h_offset[pen]).min()) if pen.any() else 0.0
            self.h_max = 2.0 * self.h_edge + max(0.0, worst)
        self.initial_gap = gap0
        # history (per contact point)
        self.status_conv = np.zeros(nq, np.int8)
        self.anchor_tri = np.full(nq, -1, np.int64)  # committed stick anchors
        self.anchor_bary = np.zeros((nq, 3)) if self.plane is None else np.full((nq, 3), np.nan)  # barycentric / plane point
        self.lam_conv = np.zeros(nq)
        self.lam = np.zeros(nq)
        #: Uzawa updates of the multipliers at converged iterates (laws with ``multiplier``); the
        #: law's ``augmented`` switches them on from the start, a caller may switch them on later
        #: (the push-off search at its landed state: footfe.model.targeting.find_tmf)
        self.augment = bool(getattr(self.law, "augmented", False))
        #: fraction of the Uzawa update taken (1: the multiplier becomes the pressure); a caller
        #: halves it when an update's increment fails
        self.relaxation = 1.0
        self.excess_conv = 0.0
        #: update even within the tolerance (any penetration): a caller whose own measure of the
        #: overlap is still over it asks for one more round
        self.force_augment = False
        #: the Uzawa update made as each increment is accepted, no iterate refused: the next
        #: increment starts from the new multipliers and absorbs their change with its load's (a
        #: caller's switch while it loads towards the state whose refused updates settle them)
        self.lagged_augment = False
        #: that update, taken up by the next increment as it begins: the accepted state keeps the
        #: multipliers it is in equilibrium with, so one that no increment follows stays consistent
        self._lam_pending = None
        #: whether the last increment begun converged (else the next begin_increment is its retry)
        self._accepted = True
        #: set by a caller whose steps keep the load (footfe.model.targeting._settle): a retry then
        #: starts from the converged increment's facets instead of renewing them
        self.hold_on_retry = False
        #: an increment begun from an accepted one at the same load (a caller's multiplier-update
        #: step) makes the update that state asks for as it begins, not at its first iterate's
        #: check: that iterate, a Newton step on the accepted state's tiny residual, would
        #: only find the update still to make (the standard push-off's forced update: 8 s)
        self.update_at_begin = False
        self._small_conv, self._off_conv = self.small, self.off
        self._start_tri, self._start_bary = self.anchor_tri.copy(), self.anchor_bary.copy()
        self._status_check = self.status_conv.copy()
        self._n_aug = 0
        self._last: dict | None = None
        #: (status, traction) of every point at the line search's full Newton step (see
        #: full_step_evaluated); None outside a line search
        self._full_step: tuple[np.ndarray, np.ndarray] | None = None
        self.state: ContactState | None = None
        self.state = self._evaluate(np.zeros(model.n_dof), False)[2]
        self._last = None

    @property
    def n_points(self) -> int:
        return len(self.pt_w)

    # --------------------------------------------------------------------------- geometry
    def _points(self, x: np.ndarray) -> np.ndarray:
        return np.einsum("qk,qki->qi", self.pt_N, x[self.pt_nodes])

    def _project(self, x: np.ndarray) -> Projection:
        xs = self._points(x)
        nq = len(xs)
        if self.plane is not None:
            n0 = np.asarray(self.plane.normal)
            g = (xs - np.asarray(self.plane.point)) @ n0
            return Projection(np.zeros(nq, np.int64), np.zeros((nq, 3)), np.tile(n0, (nq, 1)), g)
        if self.small is not None:
            tri, bary = self.small
            ok = tri >= 0
            t = np.where(ok, tri, 0)
            v = x[self.tris[t]]
            nrm, _ = facet_normals(v[:, 0], v[:, 1], v[:, 2])
            xp = np.einsum("nj,nji->ni", bary, v)
            g = np.where(ok, np.einsum("ni,ni->n", xs - xp, nrm), np.inf)
            # the gap is the distance from the facet's plane; its gradient spreads the force over the
            # facet by the current (unclamped) projection's coordinates, not the initial ones, or the
            # force would not be the gradient of the contact energy and the tangent would be off by
            # 10-45 % (measured on the foot's joints)
            return Projection(tri, _plane_coordinates(xs, v), nrm, g)
        return self._search(x, xs)

    def _search(self, x: np.ndarray, xs: np.ndarray) -> Projection:
        """Finite-sliding projection of the points ``xs`` on the master facets at positions ``x``."""
        v = x[self.tris]
        # the line search's accepted point is evaluated again for its tangent (after its residual
        # alone): the same points on the same facets project as they did, so that search is not
        # repeated (the standard foot's pad: about 0.2 s an iteration). With the preference the
        # search left, a repeated search picks what it picked: each pick is then its own preference.
        c = self._search_cache
        if c is not None and c[2] is self._prefer and np.array_equal(c[0], xs) and np.array_equal(c[1], v):
            pr = c[3]
            return Projection(pr.tri.copy(), pr.bary.copy(), pr.normal.copy(), pr.gap.copy())
        edge = float(np.linalg.norm(v[:, [1, 2, 0]] - v, axis=2).max())
        reach = float(self.reach.max()) if len(self.reach) else 0.0
        radius = reach + (self.h_max if np.isfinite(self.h_max) else 4 * self.h_edge) + edge
        pr = project_points(xs, x, self.tris, k=self.pair.search_candidates, radius=radius, prefer=self._prefer)
        self._prefer = pr.tri
        # as for small sliding: the force follows the gradient of the plane distance (the search's
        # clamped closest point differs for points just past a facet's edge)
        ok = pr.tri >= 0
        if ok.any():
            pr.bary[ok] = _plane_coordinates(xs[ok], x[self.tris[pr.tri[ok]]])
        self._search_cache = (xs.copy(), v, self._prefer, Projection(pr.tri.copy(), pr.bary.copy(), pr.normal.copy(), pr.gap.copy()))
        return pr

    def _anchor_position(self, tri, bary, x):
        if self.plane is not None:
            return bary
        v = x[self.tris[np.where(tri >= 0, tri, 0)]]
        return np.einsum("nj,nji->ni", bary, v)

    def _anchor_from_points(self, pts, x):
        """(tri, bary) of master points nearest to pts (plane: the points themselves)."""
        if self.plane is not None:
            n0 = np.asarray(self.plane.normal)
            on = pts - ((pts - np.asarray(self.plane.point)) @ n0)[:, None] * n0
            return np.zeros(len(pts), np.int64), on
        pr = project_points(pts, x, self.tris, k=self.pair.search_candidates)
        return pr.tri, pr.bary

    def _fresh(self, tri, bary):
        return tri < 0 if self.plane is None else np.isnan(bary[:, 0])

    # --------------------------------------------------------------------------- evaluation
    def _evaluate(self, u, tangent):
        x = self.model.nodes + np.asarray(u).reshape(-1, 3)
        xs = self._points(x)
        pr = self._project(x)
        nq = self.n_points
        h = np.where(np.isfinite(pr.gap), -pr.gap + self.h_offset, -np.inf)
        valid = (pr.tri >= 0) & (h <= self.h_max) & (h > -(self.reach + 1e-12 * self.L)) & ~self.off
        hv = np.where(valid, h, -1e30)
        if isinstance(self.law, Hard):
            p, dp = self.law.pressure(hv, self.t_c, k=self.k_pen, lam=self.lam)
        elif hasattr(self.law, "multiplier"):
            p, dp = self.law.pressure(hv, self.t_c, lam=self.lam)
        else:
            p, dp = self.law.pressure(hv, self.t_c)
        closed = valid & ((p > 0) | (dp > 0))
        p = np.where(closed, p, 0.0)
        dp = np.where(closed, dp, 0.0)
        n = pr.normal
        W = self.pt_w
        status = np.where(closed, SLIP, OPEN).astype(np.int8)
        tau = np.zeros((nq, 3))
        f = np.zeros(self.n_dof)
        K = None
        sym = True
        ci = np.flatnonzero(closed)
        Ns = self.pt_N[ci]
        if self.plane is None:
            el_n = np.column_stack([self.pt_nodes[ci], self.tris[pr.tri[ci]]])
            wN = np.column_stack([-Ns, pr.bary[ci]])  # G = wN (x) n
        else:
            el_n = self.pt_nodes[ci]
            wN = -Ns
        Gn = wN[:, :, None] * n[ci][:, None, :]  # (m, k, 3)
        fN = (W * p)[ci]
        f += _forces(el_n, fN[:, None, None] * Gn, self.n_dof)
        mats = []
        Ke = None  # the closed points' element matrices over el_n, the friction's added where it shares el_n
        if tangent and len(ci):
            m, k = el_n.shape
            G = Gn.reshape(m, 3 * k)
            Ke = (W * dp)[ci][:, None, None] * np.einsum("mi,mj->mij", G, G)
            if self.plane is None and self.geometric_stiffness:
                # + w p d2h/du2 (h = -g): facet rotation; expanded from (x_s, facet) to (slave nodes, facet)
                X4 = np.concatenate([xs[ci][:, None, :], x[self.tris[pr.tri[ci]]]], axis=1)
                H4 = -gap_hessian(X4).reshape(m, 4, 3, 4, 3)
                Ke += (W * p)[ci][:, None, None] * _expand_hessian(H4, Ns)
        if self.friction is not None and len(ci):
            st, sb = self._start_tri[ci], self._start_bary[ci]
            fresh = self._fresh(st, sb)
            if self.plane is None:
                st = np.where(fresh, pr.tri[ci], st)
                sb = np.where(fresh[:, None], pr.bary[ci], sb)
            else:
                sb = np.where(fresh[:, None], xs[ci] - pr.gap[ci][:, None] * n[ci], sb)
            xa = self._anchor_position(st, sb, x)
            nc = n[ci]
            P = np.eye(3)[None] - np.einsum("ni,nj->nij", nc, nc)
            gT = np.einsum("nij,nj->ni", P, xs[ci] - xa)
            rm = return_map(gT, p[ci], self.friction.mu, self.kt[ci], self.friction.rounding)
            if tangent and self._full_step is not None:
                rm = self._stick_where_full_step_turns_back(rm, ci)
            tau[ci] = rm.tau
            status[ci] = np.where(rm.slip, SLIP, STICK)
            if self.plane is None:
                el_t = np.column_stack([self.pt_nodes[ci], self.tris[st]])
                wT = np.column_stack([Ns, -sb])
            else:
                el_t = self.pt_nodes[ci]
                wT = Ns
            Wc = W[ci]
            f += _forces(el_t, -(Wc[:, None, None] * wT[:, :, None] * rm.tau[:, None, :]), self.n_dof)
            if tangent:
                m, k = el_t.shape
                # a point anchored on the facet it is projected on has the same element nodes for
                # friction as for pressure: its friction blocks are added to its pressure block
                # (the standard foot's pad: 2.5x fewer entries for the solver to sum, see _scatter)
                same = np.ones(m, bool) if self.plane is not None else st == pr.tri[ci]

                def add(block, rows, cols_of, cols_at=slice(None)):
                    """block (len(rows), 3k, c) at the points ``rows`` (indices into ci): onto Ke where
                    they share el_n (its columns ``cols_at``), else scattered over el_t x cols_of(rows)."""
                    sh = same[rows]
                    if sh.all() and len(rows) == len(Ke):
                        Ke[:, :, cols_at] += block
                    else:
                        Ke[rows[sh], :, cols_at] += block[sh]
                    if not sh.all():
                        mats.append(_scatter(el_t[rows[~sh]], block[~sh], self.n_dof, cols_of(rows[~sh])))

                # a broadcast product: einsum's three-operand path loops in C over every index (88 ms a call on the pad)
                ww = -Wc[:, None, None] * wT[:, :, None] * wT[:, None, :]
                KT = ww[:, :, None, :, None] * (rm.D @ P)[:, None, :, None, :]
                add(KT.reshape(m, 3 * k, 3 * k), np.arange(m), lambda r: el_t[r])
                coupled = np.abs(rm.dtau_dp).sum(axis=1) > 0  # slipping, or on the rounded transition
                if self.friction.tangent == "consistent" and coupled.any():
                    s_ = np.flatnonzero(coupled)
                    # d f_T / d u through p(h): rows friction element dofs, cols normal element dofs
                    Rw = (wT[s_, :, None] * rm.dtau_dp[s_][:, None, :]).reshape(len(s_), -1)
                    Gc = Gn[s_].reshape(len(s_), -1)
                    Kc = -(Wc[s_] * dp[ci][s_])[:, None, None] * np.einsum("mi,mj->mij", Rw, Gc)
                    add(Kc, s_, lambda r: el_n[r])
                    sym = False
                if self.friction.tangent == "consistent" and self.plane is None:
                    # the tangent plane turns with the current facet: dg_T = dP (x_s - x_a) = Q dn,
                    # dn = sum_j B_j dy_j over the facet's nodes y_j
                    fn = self.tris[pr.tri[ci]]
                    Bn = _normal_derivative(x[fn], nc)  # (m, 3 facet nodes, 3, 3)
                    d = xs[ci] - xa
                    Q = -((d * nc).sum(1)[:, None, None] * np.eye(3) + np.einsum("mi,mj->mij", nc, d))
                    DQB = np.einsum("mik,mkl,mjlq->mijq", rm.D, Q, Bn)  # (m, 3, facet node, 3)
                    Kr = -Wc[:, None, None, None, None] * np.einsum("ma,mijq->maijq", wT, DQB)
                    add(Kr.reshape(m, 3 * k, 9), np.arange(m), lambda r: fn[r], slice(3 * (k - 3), None))
                    sym = False
        if Ke is not None:
            mats.insert(0, _scatter(el_n, Ke, self.n_dof))
        if tangent:
            K = coo_sum(mats) if mats else sp.coo_matrix((self.n_dof, self.n_dof))
        self._last = {"p": p, "h": h, "status": status, "tau": tau, "proj": pr, "x": x, "xs": xs, "closed": closed}
        return f, K, self._nodal_state(p, h, status, tau, n), sym

    def _nodal_state(self, p, h, status, tau, n) -> ContactState:
        M, area = self.M, np.maximum(self.area, 1e-300)
        avg = lambda v: (M @ v) / area  # noqa: E731
        cp = avg(p)
        nn = M @ np.where(np.isfinite(h)[:, None], n, 0.0)
        nrm = np.linalg.norm(nn, axis=1)
        nn = np.where(nrm[:, None] > 0, nn / np.where(nrm > 0, nrm, 1)[:, None], [0.0, 0.0, 1.0])
        tn = np.column_stack([avg(tau[:, i]) for i in range(3)])
        hf = np.isfinite(h)
        cover = (M @ hf.astype(float)) / area
        copen = np.where(cover > 0.5, (M @ np.where(hf, -h, 0.0)) / np.maximum(M @ hf.astype(float), 1e-300), np.inf)
        Mb = (M > 0).astype(np.int8)
        st_node = np.zeros(len(self.slave), np.int8)
        for code in (STICK, SLIP):  # a node slips if any of its points slips, else sticks if any sticks
            has = np.asarray(Mb @ (status == code).astype(np.int64)).ravel() > 0
            st_node[has] = code
        t1, t2 = local_basis(nn)
        return ContactState(self.pair.name, self.slave, self.area, cp, np.einsum("ni,ni->n", tn, t1), np.einsum("ni,ni->n", tn, t2),
                            copen, st_node, nn, tn)

    # --------------------------------------------------------------------------- protocol
    def evaluate(self, u, tangent=True):
        f, K, _, sym = self._evaluate(u, tangent)
        return f, K, sym

    def begin_increment(self, u_conv, renew: bool = True):
        """Start an increment from the converged ``u_conv``. ``renew=False``: an increment at the
        converged one's load and state (a step's last increment iterated on to tighter criteria)
        keeps its facets, so it starts in that equilibrium."""
        self._full_step = None
        after_accepted = self._accepted
        if self.small is not None and self.pair.renew_each_increment:
            if not self._accepted and self.hold_on_retry:
                # a retry at an unchanged load (the push-off's multiplier updates) starts again from
                # the facets the last converged increment had, so it starts in that equilibrium (a
                # renewal Newton could not follow fails at every increment size: the state is the
                # same). Loading increments renew on retry too: held facets there let the penetration-
                # free toe case's cut-back increments converge, but each next renewal inverted a
                # calcaneal element again and the increments shrank to nothing
                self.small, self.off = self._small_conv, self._off_conv
                renew = False
            elif self._accepted:
                self._small_conv, self._off_conv = self.small, self.off
            if renew:
                x = self.model.nodes + np.asarray(u_conv).reshape(-1, 3)
                pr, held = self._search(x, self._points(x)), self.small
                ok = pr.tri >= 0  # a point off every master facet keeps the facet it had
                self.small = (np.where(ok, pr.tri, held[0]), np.where(ok[:, None], pr.bary, held[1]))
                # decided once per increment, as the facet: a point that slid off during the
                # increment keeps pressing until the next renewal, so Newton never sees it switch
                if self.plane is None:
                    self.off = overhangs(*self.small, self._boundary) | self.behind
        # (for every pair, not only the renewing ones: update_at_begin must not take a failed
        # increment's last evaluation for an accepted state's)
        self._accepted = False
        if self._lam_pending is not None:  # the lagged update of the increment accepted last
            self.lam_conv, self._lam_pending = self._lam_pending, None
        self.lam = self.lam_conv.copy()
        self._n_aug = 0
        if self.update_at_begin and after_accepted and self.augment and self._last is not None:
            # (the last evaluation is the accepted state's, from accept_increment: a restored
            # state has none, and then the first iterate's check makes the update as before)
            self._uzawa_update(self._last)
        self._status_check = self.status_conv.copy()
        if self.friction is not None:
            x = self.model.nodes + np.asarray(u_conv).reshape(-1, 3)
            pr = self._project(x)
            keep = self.status_conv > 0
            if self.plane is None:
                self._start_tri = np.where(keep, self.anchor_tri, pr.tri)
                self._start_bary = np.where(keep[:, None], self.anchor_bary, pr.bary)
            else:
                here = self._points(x) - pr.gap[:, None] * pr.normal
                self._start_tri = np.zeros(self.n_points, np.int64)
                self._start_bary = np.where(keep[:, None], self.anchor_bary, here)

    def accept_increment(self, u):
        self._accepted = True
        self._full_step = None
        _, _, st, _ = self._evaluate(u, False)
        self.state = st
        last = self._last
        self.excess_conv = self._excess(last)
        self.lam_conv = self.lam.copy()
        self._lam_pending = self._updated_multipliers(last) if self.lagged_augment and self.excess_conv > 0.0 else None
        status = last["status"]
        if self.friction is not None:
            x, pr, xs = last["x"], last["proj"], last["xs"]
            stick, slip = status == STICK, status == SLIP
            tri = np.full(self.n_points, -1, np.int64)
            bary = np.full((self.n_points, 3), np.nan) if self.plane is not None else np.zeros((self.n_points, 3))
            tri[stick] = self._start_tri[stick]
            bary[stick] = self._start_bary[stick]
            fresh_stick = stick & self._fresh(self._start_tri, self._start_bary)
            # current master point (points with no projection have an infinite gap; they are never used)
            xp = xs - np.where(np.isfinite(pr.gap), pr.gap, 0.0)[:, None] * pr.normal
            if fresh_stick.any():  # anchored at the current point during the increment
                tri[fresh_stick], bary[fresh_stick] = self._anchor_from_points(xp[fresh_stick], x)
            if slip.any():  # new anchor: the elastic slip mu p / k_t (rounded: (1 + rounding / 2) x) back along -slip
                pts = xp[slip] + (1.0 + 0.5 * self.friction.rounding) * last["tau"][slip] / self.kt[slip][:, None]
                tri[slip], bary[slip] = self._anchor_from_points(pts, x)
            self.anchor_tri, self.anchor_bary = tri, bary
        self.status_conv = status.copy()

    def history_state(self) -> dict[str, np.ndarray]:
        """The converged increment's contact history: what the next increment starts from besides
        the displacements (stick anchors, status, multipliers, small-sliding facets and overhangs,
        the search's preferred facets). A checkpoint holds it so that a resumed run goes on where it
        stopped: without it the stick anchors restart at the current points, the skin's friction
        drops to 0 under load and the first increment starts out of equilibrium (measured: the
        coarse push-off resumed at TMF 4.8 kN failed at every cutback, 441 N of residual)."""
        h = {"status": self.status_conv, "lam": self.lam_conv, "excess": np.array(self.excess_conv),
             "anchor_tri": self.anchor_tri, "anchor_bary": self.anchor_bary, "off": self.off}
        if self.small is not None:
            h["small_tri"], h["small_bary"] = self.small
        if self._prefer is not None:
            h["prefer"] = self._prefer
        if self._lam_pending is not None:
            h["lam_pending"] = self._lam_pending
        return {k: np.asarray(v).copy() for k, v in h.items()}

    def restore_history(self, h: dict[str, np.ndarray], u: np.ndarray) -> None:
        """Take up a :meth:`history_state` saved at the converged state ``u`` (a resume)."""
        nq = self.n_points
        need = {"status", "lam", "excess", "anchor_tri", "anchor_bary", "off"} | ({"small_tri", "small_bary"} if self.small is not None else set())
        missing = sorted(need - set(h))
        bad = sorted(k for k, v in h.items() if k != "excess" and (np.ndim(v) == 0 or len(v) != nq))
        if missing or bad:
            raise ModelError(f"contact pair {self.pair.name!r}: the saved contact history does not fit this model "
                             f"({nq} contact points; missing {missing or 'nothing'}, wrong length {bad or 'none'}): "
                             "it was written for another mesh or contact set-up; resume only on the run folder's own mesh")
        self.status_conv = np.asarray(h["status"], np.int8).copy()
        self.lam_conv = np.asarray(h["lam"], float).copy()
        self.lam = self.lam_conv.copy()
        self._lam_pending = np.asarray(h["lam_pending"], float).copy() if "lam_pending" in h else None
        self.excess_conv = float(h["excess"])
        self.anchor_tri = np.asarray(h["anchor_tri"], np.int64).copy()
        self.anchor_bary = np.asarray(h["anchor_bary"], float).copy()
        self.off = np.asarray(h["off"], bool).copy()
        if self.small is not None:
            self.small = (np.asarray(h["small_tri"], np.int64).copy(), np.asarray(h["small_bary"], float).copy())
        self._prefer = np.asarray(h["prefer"], np.int64).copy() if "prefer" in h else None
        self._search_cache = None
        self._accepted = True
        self._small_conv, self._off_conv = self.small, self.off
        self._status_check = self.status_conv.copy()
        self._start_tri, self._start_bary = self.anchor_tri.copy(), self.anchor_bary.copy()
        self.state = self._evaluate(u, False)[2]
        self._last = None

    def status_changes(self, closure_only: bool = False) -> int:
        """Contact points carrying pressure (> 1 % of the peak) whose status (open / stick / slip)
        differs from the previous iterate's; with ``closure_only``, those that opened or closed."""
        if self._last is None:
            return 0
        p, status = self._last["p"], self._last["status"]
        pmax = float(p.max()) if len(p) else 0.0
        differs = (status > 0) != (self._status_check > 0) if closure_only else status != self._status_check
        return int((differs & (p > 1e-2 * pmax)).sum())

    def begin_line_search(self):
        self._full_step = None

    def full_step_evaluated(self):
        """The last evaluation was the line search's full Newton step: the tangents at the shorter
        steps it tries next take its stick / slip status (see _stick_where_full_step_turns_back)."""
        if self.friction is not None and self._last is not None:
            self._full_step = (self._last["status"].copy(), self._last["tau"].copy())

    def _stick_where_full_step_turns_back(self, rm, ci):
        """The return map's tangent with stick's (-k_t I) at the sliding points that the full
        Newton step turned back (stuck there, or sliding the other way).

        A sliding point's tangent has no stiffness along its slip, the one-sided derivative of
        Coulomb's law going on: the next Newton step moves it back as if nothing held it, past its
        anchor, where stick holds it with k_t. On the standard push-off 380-2960 skin points did so
        in most cut iterations, the pair's work along the step 4-80 x what its tangent predicted:
        the energy line search cut the steps to 0.35-0.55 and each iteration took off half the
        residual. The cut step leaves those points sliding forward, so the next tangent would be
        the same. The full step's status is the one a semi-smooth Newton method takes as the next
        iteration's (the primal-dual active set, Hueber, Stadler & Wohlmuth 2008); where the line
        search cut the step, the shorter step's tangent takes it too."""
        pst, ptau = self._full_step
        sliding = np.abs(rm.dtau_dp).sum(axis=1) > 0  # slipping, or on the rounded transition
        back = sliding & ((pst[ci] == STICK) | (np.einsum("ni,ni->n", ptau[ci], rm.tau) < 0))
        if not back.any():
            return rm
        D, dtau_dp = rm.D.copy(), rm.dtau_dp.copy()
        D[back] = -self.kt[ci][back][:, None, None] * np.eye(3)[None]
        dtau_dp[back] = 0.0
        return replace(rm, D=D, dtau_dp=dtau_dp)

    def end_iteration(self):
        """The Newton iterate is final: its status is what the next iteration's is compared with
        (ABAQUS's rule: a state is accepted when no point changed status in the last iteration,
        not since the increment began)."""
        self._full_step = None
        if self._last is not None:
            self._status_check = self._last["status"].copy()

    def check_iteration(self):
        if self._last is None:
            return None
        if self.augment:
            update = self._uzawa_update(self._last)
            if update is not None:
                return update
        # CalculiX's rule (checkconvergence: the contact set must be stable): a point that opened or
        # closed refuses convergence; one that only changed between stick and slip does not, the
        # residual being exact either way (measured on bench_contact: 3 of 42 iterations)
        changed = self.status_changes(closure_only=True)
        if changed:
            return StatusChange(f"contact pair {self.pair.name!r}: {changed} contact point(s) opened or closed in the last iteration")
        return None

    def update_pending(self) -> bool:
        """check_iteration would update the multipliers at the last evaluation (asked without
        making the update: footfe.solver.newton lets the force criterion take such an iterate
        early, SolverOptions.force_norm_before_update)."""
        return self.augment and self._last is not None and self._wants_update(self._excess(self._last))

    def _wants_update(self, worst: float) -> bool:
        return (worst > 1.0 or (self.force_augment and worst > 0.0)) and self._n_aug < self.law.max_augmentations

    def _uzawa_update(self, last) -> str | None:
        """The multipliers' augmented-Lagrangian (Uzawa) update from the evaluation ``last``, if
        its penetration asks for one and this increment has one left; what it did, or None."""
        worst = self._excess(last)
        if not self._wants_update(worst):
            return None
        self._n_aug += 1
        self.lam = self._updated_multipliers(last)
        return f"contact pair {self.pair.name!r}: augmented-Lagrangian update {self._n_aug} (penetration {worst:.2g} x tolerance)"

    def _updated_multipliers(self, last) -> np.ndarray:
        """Uzawa: each closed point's multiplier moved ``relaxation`` of the way to its pressure at
        the evaluation ``last``; an open point's to 0."""
        k = self.k_pen if isinstance(self.law, Hard) else None
        full = np.where(last["status"] > 0, self.law.multiplier(last["h"], self.t_c, self.lam, k=k), 0.0)
        return self.lam + self.relaxation * (full - self.lam)

    def _excess(self, last) -> float:
        if last is None or not hasattr(self.law, "excess") or not len(last["p"]):
            return 0.0
        return float(np.where(last["status"] > 0, self.law.excess(last["h"], self.L), 0.0).max())

    def max_excess(self) -> float:
        """The last accepted increment's largest penetration past the law's tolerance, as a
        multiple of it (> 1: an augmentation would follow); 0 for a law without one."""
        return self.excess_conv

    def current_excess(self) -> float:
        """:meth:`max_excess` at the last evaluated iterate (not yet accepted)."""
        return self._excess(self._last)

    # --------------------------------------------------------------------------- constraints
    def coupled_bodies(self, model: Model) -> list[set[int]]:
        """Groups of bodies this pair ties together for the rigid-body check. A body held only
        through this pair is checked here: frictionless contact holds it only along the normals
        of the initially closed contact points, so in-plane translations and the spin about the
        normal stay free (ModelError naming them); friction holds all six modes only where slave
        points touch at the start."""
        _, comp = bodies(model)
        sb = set(np.unique(comp[self.slave]).tolist())
        mb = set() if self.plane is not None else set(np.unique(comp[np.unique(self.tris)]).tolist())
        init_closed = np.isfinite(self.initial_gap) & (self.initial_gap - self.h_offset <= self.reach + 1e-9 * self.L)
        X = model.nodes
        pr0 = self._project(X)
        for body in sb:
            nodes = np.flatnonzero(comp == body)
            x = X[nodes]
            centre = x.mean(axis=0)
            size = max(float(np.ptp(x, axis=0).max()), 1e-12)
            scale = np.array([1, 1, 1, size, size, size])
            R = rigid_body_modes(x, centre) / scale
            mine = init_closed & np.isin(self.pt_nodes[:, 0], nodes)
            rows_c = []
            if mine.any():
                xq = self._points(X)[mine]
                Rq = rigid_body_modes(xq, centre) / scale
                nq_ = pr0.normal[mine]
                rows_c.append(np.einsum("ki,kij->kj", nq_, Rq))
                if self.friction is not None:
                    t1, t2 = local_basis(nq_)
                    rows_c += [np.einsum("ki,kij->kj", t1, Rq), np.einsum("ki,kij->kj", t2, Rq)]
            for step in model.steps:
                held = np.zeros(model.n_dof, bool)
                held[step.boundary.global_dofs] = True
                Rb = R[held.reshape(-1, 3)[nodes]]
                if not free_modes(Rb):
                    continue
                free = free_modes(np.vstack([Rb, *rows_c]) if rows_c else Rb)
                if free:
                    why = ("frictionless contact transmits only normal forces" if self.friction is None
                           else "too few of its slave points touch the master at the start")
                    raise ModelError(
                        f"step {step.name!r}: a body of {len(nodes)} nodes (e.g. nodes {model.node_labels[nodes[:3]].tolist()}) is held "
                        f"only through contact pair {self.pair.name!r}, but {why}: it can still move in {', '.join(free)}. "
                        "Add *BOUNDARY conditions against these motions (e.g. symmetry planes), friction, or close the initial gap (ADJUST=)"
                    )
        return [sb | mb] if mb else [sb | {GROUND}]


def _on_both_passes(name: str) -> property:
    """A TwoPass attribute that reads its first pass's and sets both passes'."""

    def set_(self, value) -> None:
        for c in self.passes:
            setattr(c, name, value)

    return property(lambda self: getattr(self.passes[0], name), set_)


class TwoPass:
    """Balanced two-pass contact of a ContactPair with ``two_pass``: the pair as given and its
    mirror (slave and master swapped), each a NodeToSurface whose contact points carry half their
    tributary area. Where both surfaces touch, the two halves add up to one pass's force; at a
    convex rim of either surface, its own pass keeps it out of the other (half the stiffness).
    Reported as one pair: the state holds both surfaces' nodes, with the pressure each pass's
    law gives and the halved areas, so forces and totals add up.

    Measured on the coarse push-off (session 16): one-pass, master nodes sat up to 0.54 mm inside
    the slave bone at joints where the slave's COPEN read 0.00-0.12 mm (footfe.results.contact.bone_overlap).
    """

    def __init__(self, model: Model, pair: ContactPair):
        self.model, self.pair = model, pair
        mirror = replace(pair, slave=pair.master, master=pair.slave, two_pass=False)
        self.passes = (NodeToSurface(model, replace(pair, two_pass=False), weight=0.5), NodeToSurface(model, mirror, weight=0.5))
        self.slave = np.concatenate([c.slave for c in self.passes])
        self.messages = [m for c in self.passes for m in c.messages]
        self.state = None

    def evaluate(self, u, tangent=True):
        (f1, K1, s1), (f2, K2, s2) = (c.evaluate(u, tangent) for c in self.passes)
        return f1 + f2, (coo_sum([K1, K2]) if tangent else None), s1 and s2

    def begin_increment(self, u_conv, renew: bool = True):
        for c in self.passes:
            c.begin_increment(u_conv, renew)

    def accept_increment(self, u):
        for c in self.passes:
            c.accept_increment(u)
        self._join_states()

    def _join_states(self) -> None:
        """The pair's state: its passes' states together."""
        a, b = (c.state for c in self.passes)
        self.state = ContactState(self.pair.name, *(np.concatenate([getattr(a, k), getattr(b, k)])
                                                    for k in ("nodes", "area", "cpress", "cshear1", "cshear2", "copen",
                                                              "cstatus", "normal", "tau")))

    def history_state(self) -> dict[str, np.ndarray]:
        return {f"pass{i}.{k}": v for i, c in enumerate(self.passes) for k, v in c.history_state().items()}

    def restore_history(self, h: dict[str, np.ndarray], u: np.ndarray) -> None:
        for i, c in enumerate(self.passes):
            c.restore_history({k.split(".", 1)[1]: v for k, v in h.items() if k.startswith(f"pass{i}.")}, u)
        self._join_states()

    def status_changes(self, closure_only: bool = False) -> int:
        return sum(c.status_changes(closure_only) for c in self.passes)

    def end_iteration(self):
        for c in self.passes:
            c.end_iteration()

    def begin_line_search(self):
        for c in self.passes:
            c.begin_line_search()

    def full_step_evaluated(self):
        for c in self.passes:
            c.full_step_evaluated()

    def update_pending(self) -> bool:
        return any(c.update_pending() for c in self.passes)

    def check_iteration(self):
        # every pass, so that both update their multipliers in the same iterate
        return first_refusal([c.check_iteration() for c in self.passes])

    # the augmentation's switches, set on both passes together
    augment = _on_both_passes("augment")
    force_augment = _on_both_passes("force_augment")
    relaxation = _on_both_passes("relaxation")
    lagged_augment = _on_both_passes("lagged_augment")
    hold_on_retry = _on_both_passes("hold_on_retry")
    update_at_begin = _on_both_passes("update_at_begin")

    def max_excess(self) -> float:
        return max(c.max_excess() for c in self.passes)

    def current_excess(self) -> float:
        return max(c.current_excess() for c in self.passes)

    def coupled_bodies(self, model: Model) -> list[set[int]]:
        return [g for c in self.passes for g in c.coupled_bodies(model)]
