"""Named surfaces and node sets of a labelled tet mesh (mm).

Surface names (triangles oriented outward from the region that owns them):
- ``skin``: the outer surface of soft tissue and Achilles tendon, without the cut;
- ``plantar_skin``: the part of ``skin`` facing the ground (outward normal z < -0.5, within
  ``plantar_height`` of the lowest point) -- the foot side of foot-pad contact;
- ``cut_soft_tissue``, ``cut_achilles``, ``cut_tibia``, ``cut_fibula``: faces on the proximal cut plane;
- ``bone__<name>``: the closed boundary of each bone;
- ``<articulation>__<bone>``: the facing surface of ``<bone>`` in each of the 20 articulations
  (e.g. ``talocrural__tibia`` and ``talocrural__talus``), ready for contact; master = first bone of
  the articulation table;
- ``joint_capsule``: soft-tissue walls of the joint spaces.
Node sets: one per surface (same name) plus ``superior_cut`` (everything on the cut: the fixed BC).
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from footfe.geometry import labels as L

#: outward faces of a positively oriented tet (0,1,2,3)
TET_FACES = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])


def unique_rows(a: np.ndarray, return_index: bool = False, return_inverse: bool = False, return_counts: bool = False):
    """``np.unique(a, axis=0, ...)`` for a 2-D array of non-negative integers (faces, edges, pairs):
    the same rows in the same lexicographic order, with the same first indices, inverse (1-D) and
    counts, from one int64 key per row where the columns' ranges allow it. NumPy's axis=0 sorts a
    structured view of the rows: 0.31 s of face_table's 0.35 s on a standard mesh's faces.

    >>> import numpy as np
    >>> rows, first = unique_rows(np.array([[2, 1], [0, 5], [2, 1]]), return_index=True)
    >>> rows.tolist(), first.tolist()
    ([[0, 5], [2, 1]], [1, 0])
    """
    a = np.asarray(a)
    flags = dict(return_index=return_index, return_inverse=return_inverse, return_counts=return_counts)
    span = a.max(axis=0).astype(np.int64) + 1 if a.ndim == 2 and len(a) and a.dtype.kind in "iu" else None
    if span is None or a.min() < 0 or float(np.prod(span.astype(float))) >= 2.0 ** 62:
        out = np.unique(a, axis=0, **flags)
        if return_inverse:
            out = list(out)
            out[1 + return_index] = out[1 + return_index].ravel()
            out = tuple(out)
        return out
    key = a[:, 0].astype(np.int64)
    for j in range(1, a.shape[1]):
        key = key * span[j] + a[:, j]
    out = np.unique(key, **flags)
    keys = out[0] if isinstance(out, tuple) else out
    rows = np.empty((len(keys), a.shape[1]), a.dtype)
    for j in range(a.shape[1] - 1, 0, -1):
        keys, rows[:, j] = np.divmod(keys, span[j])
    rows[:, 0] = keys
    return (rows, *out[1:]) if isinstance(out, tuple) else rows


def face_table(tets: np.ndarray, tet_label: np.ndarray):
    """Every face of the mesh once: (tri (f,3) outward from owner, owner tet, neighbour tet or -1).

    A face between two tets appears twice (once per side); both are returned.
    """
    tri = tets[:, TET_FACES].reshape(-1, 3)
    owner = np.repeat(np.arange(len(tets)), 4)
    _, inv, cnt = unique_rows(np.sort(tri, axis=1), return_inverse=True, return_counts=True)
    order = np.argsort(inv, kind="stable")
    nb = np.full(len(tri), -1, np.int64)
    # faces with count 2: pair them up
    sinv = inv[order]
    two = cnt[sinv] == 2
    idx = order[two]
    first, second = idx[0::2], idx[1::2]
    nb[first] = owner[second]
    nb[second] = owner[first]
    return tri, owner, nb


def triangle_normals(nodes: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Unit normals of triangles (right-hand rule)."""
    x = nodes[tri]
    n = np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def triangle_components(tri: np.ndarray) -> np.ndarray:
    """Connected component id of each triangle (triangles connected through shared edges)."""
    if len(tri) == 0:
        return np.zeros(0, int)
    e = np.sort(tri[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
    _, eid = unique_rows(e, return_inverse=True)
    f = np.repeat(np.arange(len(tri)), 3)
    n_e = eid.max() + 1
    g = sparse.coo_matrix((np.ones(len(f)), (f, len(tri) + eid)), shape=(len(tri) + n_e,) * 2)
    _, comp = csgraph.connected_components(g, directed=False)
    return comp[: len(tri)]


def add_named_surfaces(mesh, plantar_height: float = 20.0, joint_search: float = 3.5, cut_tol: float = 0.3) -> None:
    """Fill ``mesh.surfaces`` and ``mesh.node_sets`` (see module docstring). Modifies ``mesh``."""
    nodes, tets, lab = mesh.nodes, mesh.tets, mesh.tet_label
    tri, owner, nb = face_table(tets, lab)
    olab = lab[owner]
    nlab = np.where(nb >= 0, lab[np.maximum(nb, 0)], 0)
    bnd = olab != nlab                      # faces of a region's boundary
    tri, owner, olab, nlab = tri[bnd], owner[bnd], olab[bnd], nlab[bnd]
    normal = triangle_normals(nodes, tri)
    cz = nodes[tri][:, :, 2]
    z_top = nodes[:, 2].max()
    on_cut = (cz > z_top - cut_tol).all(axis=1) & (normal[:, 2] > 0.95)
    free = nlab == 0
    surfaces: dict[str, np.ndarray] = {}
    is_bone = (olab >= 1) & (olab <= len(L.BONES))
    is_soft = (olab == L.SOFT_TISSUE) | (olab == L.ACHILLES)
    # the outer boundary = the free-face component that contains the cut; others are joint cavities
    free_idx = np.flatnonzero(free)
    comp = triangle_components(tri[free_idx])
    outer = np.zeros(len(tri), bool)
    if on_cut[free_idx].any():
        outer_ids = np.unique(comp[on_cut[free_idx]])
        outer[free_idx[np.isin(comp, outer_ids)]] = True
    else:
        big = np.bincount(comp).argmax()
        outer[free_idx[comp == big]] = True
    # cut faces: soft tissue on the cut plane; bones exposed on the outer boundary (only at the cut)
    surfaces["cut_soft_tissue"] = tri[free & on_cut & (olab == L.SOFT_TISSUE)]
    surfaces["cut_achilles"] = tri[free & on_cut & (olab == L.ACHILLES)]
    surfaces["cut_tibia"] = tri[free & outer & (olab == L.LABELS["tibia"])]
    surfaces["cut_fibula"] = tri[free & outer & (olab == L.LABELS["fibula"])]
    exposed = free & outer & is_bone & ~np.isin(olab, [L.LABELS["tibia"], L.LABELS["fibula"]])
    surfaces["exposed_bone"] = tri[exposed]
    skin = free & is_soft & outer & ~on_cut
    surfaces["skin"] = tri[skin]
    zmin = nodes[tri[skin]][:, :, 2].min() if skin.any() else 0.0
    plantar = skin.copy()
    plantar[skin] = (normal[skin, 2] < -0.5) & (nodes[tri[skin]][:, :, 2].mean(axis=1) < zmin + plantar_height)
    surfaces["plantar_skin"] = tri[plantar]
    surfaces["joint_capsule"] = tri[free & is_soft & ~outer]
    # bones
    for i, name in enumerate(L.BONES, start=1):
        surfaces[f"bone__{name}"] = tri[olab == i]
    # articular faces: bone faces on a joint space, assigned to the nearest partner bone
    art_face = free & is_bone & ~outer
    cent = nodes[tri].mean(axis=1)
    for a in L.ARTICULATIONS:
        la, lb = a.labels
        fa = np.flatnonzero(art_face & (olab == la))
        fb = np.flatnonzero(art_face & (olab == lb))
        if len(fa) == 0 or len(fb) == 0:
            surfaces[f"{a.name}__{a.master}"] = np.zeros((0, 3), np.int64)
            surfaces[f"{a.name}__{a.slave}"] = np.zeros((0, 3), np.int64)
            continue
        ta, tb = cKDTree(cent[fa]), cKDTree(cent[fb])
        reach = joint_search + a.recess  # a recess's lining lies up to that much further from the partner
        da, _ = tb.query(cent[fa], distance_upper_bound=reach)
        db, _ = ta.query(cent[fb], distance_upper_bound=reach)
        surfaces[f"{a.name}__{a.master}"] = tri[fa[np.isfinite(da)]]
        surfaces[f"{a.name}__{a.slave}"] = tri[fb[np.isfinite(db)]]
    mesh.surfaces = {k: np.ascontiguousarray(v, np.int64) for k, v in surfaces.items()}
    mesh.info["contact_pairs"] = [
        {"name": a.name, "group": a.group, "master": f"{a.name}__{a.master}", "slave": f"{a.name}__{a.slave}"}
        for a in L.ARTICULATIONS]
    ns = {k: np.unique(v) for k, v in mesh.surfaces.items() if not k.startswith("bone__")}
    ns["superior_cut"] = np.unique(np.concatenate([mesh.surfaces[k].ravel() for k in
                                                   ("cut_soft_tissue", "cut_achilles", "cut_tibia", "cut_fibula")]))
    mesh.node_sets = {k: v.astype(np.int64) for k, v in ns.items()}


def is_watertight(tri: np.ndarray) -> tuple[bool, int]:
    """A triangle set is closed when every edge is used by an even number (2, or 4 at a pinch) of
    triangles. Returns (closed, number of open edges)."""
    if len(tri) == 0:
        return False, 0
    e = np.sort(tri[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
    _, cnt = unique_rows(e, return_counts=True)
    n_open = int((cnt % 2 == 1).sum())
    return n_open == 0, n_open
