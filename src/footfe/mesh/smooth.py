"""Smoothing of the stair steps a labelled-image mesher leaves on skin and bone surfaces.

CGAL places surface vertices on the (trilinearly interpolated) label boundary, so at 0.5 mm voxels the
skin and bones carry terraces of about half a voxel. This pass removes them while keeping the mesh
conforming and valid:

1. every boundary / interface triangle belongs to a *patch* = (label on one side, label on the other,
   on-the-cut-plane flag); nodes on one patch only are smoothed, nodes on two or more patches (junction
   curves: skin/cut rim, joint-space rims, pinch copies) and cut-plane nodes stay fixed;
2. Taubin lambda/mu smoothing (no shrinkage) of those surface nodes over their surface neighbours;
3. when the label volume is given, each smoothed node is then projected onto the 0.5 level set of
   its region's indicator blurred by a Gaussian of ``sigma`` mm (the bone's for a bone surface, the
   whole foot's for the skin, the tendon's for the Achilles): that level set is smooth and lies
   within a few hundredths of a mm of the true boundary for curvature radii well above ``sigma``,
   which Taubin alone cannot reach (it only averages the terraces: on the coarse phantom 10 % of the
   tibial plafond's facets stayed > 30 deg off the dome's normal, and joint contact forces followed
   those facets instead of the joint's axis);
4. the surface displacement is extended into the volume by Jacobi iterations of a graph Laplacian;
5. surface moves are clamped to ``max_move`` (terraces are about half a voxel high); any tet that
   would become inverted, or drop below min(its own min dihedral, ``min_dihedral``), has its nodes'
   displacement halved, repeatedly, then reverted.

All vectorised (scipy.sparse); lengths in mm.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage, sparse

from footfe.geometry import labels as L
from footfe.mesh.quality import tet_quality
from footfe.mesh.surfaces import face_table, unique_rows


def _adjacency(edges: np.ndarray, n: int) -> sparse.csr_matrix:
    e = np.concatenate([edges, edges[:, ::-1]])
    A = sparse.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    A.data[:] = 1.0
    return A


def smooth_surfaces(mesh, iterations: int = 15, lam: float = 0.5, mu: float = -0.53,
                    max_move: float = 0.4, volume_iterations: int = 30, min_dihedral: float = 5.0,
                    cut_tol: float = 0.3, volume: tuple | None = None, sigma: float = 0.75) -> dict:
    """Smooth ``mesh`` in place (see module docstring). Returns statistics (moved nodes, max move).

    ``volume``: ``(labels, spacing, origin)`` of the label volume the mesh was made from (voxel
    (i, j, k) centred at origin + (i, j, k) * spacing, mm); with it the surface nodes are projected
    onto the smoothed label boundaries (step 3) and may move up to ``max(max_move, 1.5 voxels)``."""
    nodes, tets, lab = mesh.nodes, mesh.tets, mesh.tet_label
    n = len(nodes)
    tri, owner, nb = face_table(tets, lab)
    olab = lab[owner]
    nlab = np.where(nb >= 0, lab[np.maximum(nb, 0)], 0)
    bnd = olab != nlab
    tri, olab, nlab = tri[bnd], olab[bnd], nlab[bnd]
    # one copy per interface face
    key = np.sort(tri, axis=1)
    _, first = unique_rows(key, return_index=True)
    tri, olab, nlab = tri[first], olab[first], nlab[first]
    z_top = nodes[:, 2].max()
    on_cut = (nodes[tri][:, :, 2] > z_top - cut_tol).all(axis=1)
    pa, pb = np.minimum(olab, nlab), np.maximum(olab, nlab)
    patch = (pa.astype(np.int64) * 256 + pb) * 2 + on_cut
    # nodes -> number of distinct patches
    np_pairs = unique_rows(np.stack([tri.ravel(), np.repeat(patch, 3)], 1))
    n_patch = np.bincount(np_pairs[:, 0], minlength=n)
    on_surface = n_patch > 0
    cut_nodes = np.zeros(n, bool)
    cut_nodes[tri[on_cut].ravel()] = True
    movable = (n_patch == 1) & ~cut_nodes
    edges = tri[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2)
    A = _adjacency(edges, n)
    deg = np.asarray(A.sum(axis=1)).ravel()
    Dinv = sparse.diags(np.where(deg > 0, 1.0 / np.maximum(deg, 1), 0.0))
    P = Dinv @ A
    x0 = nodes.copy()
    x = nodes.copy()
    mv = movable[:, None]
    for it in range(iterations):
        for f in (lam, mu):
            x = np.where(mv, x + f * (P @ x - x), x)
    n_projected, n_caps = 0, 0
    if volume is not None:
        labels, spacing, origin = volume
        spacing = np.asarray(spacing, float)
        # the region whose boundary each face is: on free boundaries its bone, the tendon, else the
        # whole foot (skin); on a bone's interface with soft tissue or tendon the bone; on the
        # tissue-tendon interface the tendon (bone-bone faces do not occur: joints are empty)
        is_bone = (pb >= 1) & (pb <= len(L.BONES))
        a_bone = (pa >= 1) & (pa <= len(L.BONES))
        region = np.where(pa == 0, np.where(is_bone, pb, np.where(pb == L.ACHILLES, L.ACHILLES, -1)),
                          np.where(a_bone & (pb > len(L.BONES)), pa,
                                   np.where((pa == L.SOFT_TISSUE) & (pb == L.ACHILLES), L.ACHILLES, -2)))
        node_region = np.full(n, -2, np.int64)
        node_region[tri.ravel()] = np.repeat(region, 3)
        proj = movable & (node_region != -2)
        # each label's mask on its own bounding box (one pass over the volume for all of them, where
        # a mask of the whole volume per label cost ~0.11 s each, 3.6 s for the phantom's 32);
        # the margin covers project_to_level_set's own (4 sigma and two voxels), so nothing changes
        boxes = ndimage.find_objects(labels)
        margin = int(np.ceil(4 * sigma / float(np.min(spacing)))) + 3
        for r in np.unique(node_region[proj]):
            idx = np.flatnonzero(proj & (node_region == r))
            if r == -1 or r > len(boxes) or boxes[r - 1] is None:
                mask, org = (labels > 0 if r == -1 else labels == r), origin
            else:
                box = tuple(slice(max(b.start - margin, 0), min(b.stop + margin, n_d))
                            for b, n_d in zip(boxes[r - 1], labels.shape))
                mask = labels[box] == r
                org = np.asarray(origin, float) + np.asarray(spacing, float) * [b.start for b in box]
            x[idx] = project_to_level_set(mask, spacing, org, x[idx], sigma)
            n_projected += len(idx)
        max_move = max(max_move, 1.5 * float(spacing.max()))
        # a tet with all four nodes on a free boundary (a terrace's filling, or a bump) has nothing
        # left once they lie on one smooth surface: remove it rather than keep the terrace
        bface = np.zeros(len(tets), bool)
        bface[owner[nb < 0]] = True
        # (all four on free boundaries: a cap reaching an interface would open it to the outside)
        free_node = np.zeros(n, bool)
        free_node[tri[pa == 0].ravel()] = True
        cand = np.flatnonzero(bface & (proj & free_node)[tets].all(axis=1))
        if len(cand):
            qc = tet_quality(x, tets[cand])
            cap = cand[(qc["volume"] <= 0) | (qc["radius_ratio"] < 0.05)]
            if len(cap):
                keep = np.ones(len(tets), bool)
                keep[cap] = False
                used = np.zeros(n, bool)
                used[tets[keep].ravel()] = True
                remap = np.cumsum(used) - 1
                tets, lab = remap[tets[keep]], lab[keep]
                x, x0 = x[used], x0[used]
                movable, on_surface, mv = movable[used], on_surface[used], mv[used]
                mesh.tets, mesh.tet_label = tets, lab
                n, n_caps = len(x0), len(cap)
    disp = np.where(mv, x - x0, 0.0)
    ln = np.linalg.norm(disp, axis=1, keepdims=True)
    disp *= np.minimum(1.0, max_move / np.maximum(ln, 1e-12))      # terraces are ~half a voxel high
    # extend into the volume (interior nodes only), surface displacements held
    tedges = tets[:, [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]].reshape(-1, 2)
    Av = _adjacency(unique_rows(np.sort(tedges, axis=1)), n)
    dv = np.asarray(Av.sum(axis=1)).ravel()
    Pv = sparse.diags(1.0 / np.maximum(dv, 1)) @ Av
    interior = ~on_surface
    for _ in range(volume_iterations):
        disp = np.where(interior[:, None], Pv @ disp, disp)
    # validity guard
    scale = np.ones(n)
    n_bad = 0
    moved = np.linalg.norm(disp, axis=1) > 1e-9
    aff = np.flatnonzero(moved[tets].any(axis=1))     # only tets touching a moved node can change
    ta = tets[aff]
    q0 = tet_quality(x0, ta)
    floor = np.minimum(q0["min_dihedral_deg"], min_dihedral)   # never below min(own, min_dihedral)
    rfloor = np.minimum(q0["radius_ratio"], 0.1)
    for attempt in range(12):
        trial = x0 + disp * scale[:, None]
        q = tet_quality(trial, ta)
        bad = ((q["volume"] <= 0) | (q["min_dihedral_deg"] < floor - 1e-9)
               | (q["radius_ratio"] < rfloor - 1e-12))
        if not bad.any():
            break
        n_bad = int(bad.sum())
        # hold back only the node of each bad tet that moved most: a cap tet (all four nodes on
        # one smooth surface) needs just one node left off it, and halving all four would spread
        # to every neighbour and undo the smoothing of the whole surface
        tb = ta[bad]
        mvd = np.linalg.norm(disp[tb] * scale[tb][:, :, None], axis=2)
        bn = np.unique(tb[np.arange(len(tb)), mvd.argmax(axis=1)])
        scale[bn] = 0.0 if attempt >= 10 else scale[bn] * 0.5
    else:
        trial = x0 + disp * scale[:, None]
    mesh.nodes = trial
    mv_len = np.linalg.norm(trial - x0, axis=1)
    stats = {"smoothed_surface_nodes": int(movable.sum()), "projected_nodes": n_projected,
             "cap_tets_removed": n_caps,
             "max_move_mm": float(mv_len.max()),
             "mean_surface_move_mm": float(mv_len[movable].mean()) if movable.any() else 0.0,
             "tets_guarded": n_bad}
    mesh.info.setdefault("smoothing", stats)
    return stats


def project_to_level_set(mask: np.ndarray, spacing, origin, points: np.ndarray, sigma: float = 0.75,
                         iterations: int = 5) -> np.ndarray:
    """Points (n, 3), mm, moved onto the 0.5 level set of ``mask`` (a boolean voxel volume) blurred by
    a Gaussian of ``sigma`` mm: Newton steps along the gradient of the trilinearly interpolated
    field, each at most half a voxel. Points where the field is flat (far from the boundary) stay.
    Like the mesher, this puts a boundary midway between inside and outside voxel centres; the blur
    shifts it inwards by about sigma^2 / R on a surface of mean radius R.

    The blur is evaluated on the mask's bounding box only (plus 4 sigma and two voxels).

    >>> import numpy as np
    >>> g = np.arange(40) * 0.5 - 10.0                 # voxel centres, mm
    >>> X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    >>> ball = X**2 + Y**2 + Z**2 < 6.25**2             # its boundary lies between voxel centres
    >>> p = project_to_level_set(ball, (0.5, 0.5, 0.5), (-10.0, -10.0, -10.0), np.array([[6.6, 0.4, 0.2]]))
    >>> bool(abs(np.linalg.norm(p) - 6.25) < 0.1)
    True
    """
    h = np.asarray(spacing, float)
    origin = np.asarray(origin, float)
    pts = np.asarray(points, float)
    if len(pts) == 0 or not mask.any():
        return pts.copy()
    box = ndimage.find_objects(mask.astype(np.uint8))[0]
    pad = (np.ceil(4 * sigma / h) + 2).astype(int)
    lo = np.maximum([b.start for b in box] - pad, 0)
    hi = np.minimum([b.stop for b in box] + pad, mask.shape)
    sub = mask[tuple(slice(lo[d], hi[d]) for d in range(3))].astype(np.float32)
    phi = ndimage.gaussian_filter(sub, sigma / h, mode="constant") - np.float32(0.5)

    def field(v):
        return ndimage.map_coordinates(phi, v.T, order=1, mode="nearest")

    v = (pts - origin) / h - lo
    for _ in range(iterations):
        f = field(v)
        grad = np.stack([0.5 * (field(v + e) - field(v - e)) for e in 0.5 * np.eye(3)], axis=1) / 0.5
        g2 = (grad ** 2).sum(axis=1)
        ok = g2 > 1e-4                       # |grad| per voxel; flat far from the boundary
        step = np.where(ok[:, None], -(f / np.maximum(g2, 1e-12))[:, None] * grad, 0.0)
        ln = np.linalg.norm(step, axis=1, keepdims=True)
        v = v + step * np.minimum(1.0, 0.5 / np.maximum(ln, 1e-12))
    return (v + lo) * h + origin


def improve_slivers(mesh, threshold: float = 5.0, rounds: int = 4) -> dict:
    """Smart-Laplacian relocation of the interior nodes of tets whose min dihedral angle is below
    ``threshold`` (deg): each such node moves to the mean of its edge neighbours when that raises the
    worst min dihedral angle among its tets (and inverts nothing). Deterministic (unlike CGAL's
    time-limited perturbation). Surface and interface nodes never move. Modifies ``mesh.nodes``."""
    nodes, tets = mesh.nodes, mesh.tets
    n = len(nodes)
    tri, owner, nb = face_table(tets, mesh.tet_label)
    lab = mesh.tet_label
    on_surface = np.zeros(n, bool)
    iface = (nb < 0) | (lab[owner] != lab[np.maximum(nb, 0)])
    on_surface[tri[iface].ravel()] = True
    tedges = unique_rows(np.sort(tets[:, [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]].reshape(-1, 2), axis=1))
    A = _adjacency(tedges, n)
    deg = np.asarray(A.sum(axis=1)).ravel()
    P = sparse.diags(1.0 / np.maximum(deg, 1)) @ A
    # node -> incident tets (CSR)
    inc = sparse.csr_matrix((np.ones(tets.size), (tets.ravel(), np.repeat(np.arange(len(tets)), 4))),
                            shape=(n, len(tets)))
    moved_total = 0
    q = tet_quality(nodes, tets)["min_dihedral_deg"]
    start_min = float(q.min())
    for _ in range(rounds):
        bad = q < threshold
        cand = np.unique(tets[bad].ravel())
        cand = cand[~on_surface[cand]]
        if cand.size == 0:
            break
        new = nodes.copy()
        new[cand] = (P @ nodes)[cand]
        sub = inc[cand]                                  # candidate x incident tets
        t_aff = np.unique(sub.indices)
        q_new = q.copy()
        qq = tet_quality(new, tets[t_aff])
        q_new[t_aff] = np.where(qq["volume"] > 0, qq["min_dihedral_deg"], -1.0)
        # per candidate: worst incident tet before / after
        worst_old = _row_min(sub, q)
        worst_new = _row_min(sub, q_new)
        accept = worst_new > worst_old + 1e-6
        if not accept.any():
            break
        trial = nodes.copy()
        trial[cand[accept]] = new[cand[accept]]
        # simultaneous moves interact: verify and drop the ones that made any incident tet worse than
        # before, in min dihedral angle or in radius ratio (a wedge can gain angle yet flatten)
        rr_floor = np.minimum(tet_quality(nodes, tets[t_aff])["radius_ratio"], 0.1)
        for _ in range(5):
            qq = tet_quality(trial, tets[t_aff])
            qt = q.copy()
            qt[t_aff] = np.where(qq["volume"] > 0, qq["min_dihedral_deg"], -1.0)
            flat = np.zeros(len(tets))
            flat[t_aff] = (qq["radius_ratio"] < rr_floor - 1e-12).astype(float)
            worse = ((_row_min(sub, qt) < np.minimum(worst_old, threshold) - 1e-9)
                     | (_row_min(sub, -flat) < 0))
            drop = accept & worse
            if not drop.any():
                break
            trial[cand[drop]] = nodes[cand[drop]]
            accept &= ~drop
        nodes = trial
        q = tet_quality(nodes, tets)["min_dihedral_deg"]
        moved_total += int(accept.sum())
    mesh.nodes = nodes
    stats = {"sliver_nodes_moved": moved_total, "min_dihedral_before": start_min,
             "min_dihedral_after": float(q.min()), "below_threshold_after": int((q < threshold).sum())}
    mesh.info.setdefault("sliver_improvement", stats)
    return stats


def _row_min(m: sparse.csr_matrix, values: np.ndarray) -> np.ndarray:
    """Minimum of ``values[j]`` over the nonzero columns j of each row of ``m``."""
    v = values[m.indices]
    out = np.full(m.shape[0], np.inf)
    rows = np.repeat(np.arange(m.shape[0]), np.diff(m.indptr))
    np.minimum.at(out, rows, v)
    return out


def collapse_surface_slivers(mesh, threshold: float = 2.0, min_radius_ratio: float = 0.02,
                             cut_tol: float = 0.3) -> dict:
    """Remove the slivers :func:`improve_slivers` cannot: tets (min dihedral below ``threshold`` deg
    or radius ratio below ``min_radius_ratio``, the quality report's limits) whose four nodes all lie on surfaces
    or interfaces (typically a ridge tet of a bone-soft interface, two faces on each side; four
    nodes on one smooth surface make it flat whatever they do along it). Each is removed by
    collapsing one of its edges (v merged into u, shortest first): the tets holding both vanish,
    the others take u for v. An edge is admissible when u and v touch the same set of materials
    and the same free boundary, v is not on the top cut, and the collapse inverts nothing, lowers
    no changed tet below min(its own quality, ``threshold`` / radius ratio 0.05) and leaves every
    face shared by at most two tets. A few tets per mesh: a loop over them is fine. Modifies
    ``mesh`` (tets, labels, nodes renumbered)."""
    if mesh.surfaces or mesh.node_sets:
        raise ValueError("collapse_surface_slivers renumbers nodes: call it before the named surfaces are made")
    nodes, tets, lab = mesh.nodes, mesh.tets, mesh.tet_label
    n = len(nodes)
    tri, owner, nb = face_table(tets, lab)
    free = np.zeros(n, bool)
    free[tri[nb < 0].ravel()] = True
    surf = np.zeros(n, bool)
    iface = (nb < 0) | (lab[owner] != lab[np.maximum(nb, 0)])
    surf[tri[iface].ravel()] = True
    sig = np.zeros(n, np.uint64)                        # materials around each node, as bits
    np.bitwise_or.at(sig, tets.ravel(), np.repeat(np.left_shift(np.uint64(1), lab.astype(np.uint64) % 64), 4))
    on_cut = nodes[:, 2] > nodes[:, 2].max() - cut_tol
    q = tet_quality(nodes, tets)
    bad = (q["min_dihedral_deg"] < threshold) | (q["radius_ratio"] < min_radius_ratio)
    slivers = np.flatnonzero(bad & surf[tets].all(axis=1))
    alive = np.ones(len(tets), bool)
    done, failed = 0, 0
    for t in slivers:
        if not alive[t]:
            continue
        vs = tets[t]
        edges = [(vs[i], vs[j]) for i in range(4) for j in range(i + 1, 4)]
        edges.sort(key=lambda e: np.linalg.norm(nodes[e[0]] - nodes[e[1]]))
        ok = False
        for a, b in edges:
            for u, v in ((a, b), (b, a)):
                if sig[u] != sig[v] or free[u] != free[v] or on_cut[v]:
                    continue
                has_v = alive & (tets == v).any(axis=1)
                both = has_v & (tets == u).any(axis=1)
                change = np.flatnonzero(has_v & ~both)
                new = tets[change].copy()
                new[new == v] = u
                qn = tet_quality(nodes, new)
                qo = {k: q[k][change] for k in ("min_dihedral_deg", "radius_ratio")}
                if not ((qn["volume"] > 0).all()
                        and (qn["min_dihedral_deg"] >= np.minimum(qo["min_dihedral_deg"], threshold) - 1e-9).all()
                        and (qn["radius_ratio"] >= np.minimum(qo["radius_ratio"], 0.05) - 1e-12).all()):
                    continue
                trial = tets.copy()
                trial[change] = new
                keep = alive & ~both
                key = np.sort(trial[keep][:, [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]].reshape(-1, 3), axis=1)
                if unique_rows(key, return_counts=True)[1].max() > 2:
                    continue
                tets, alive = trial, keep
                for k in ("min_dihedral_deg", "radius_ratio", "volume"):
                    q[k][change] = qn[k]
                ok = True
                break
            if ok:
                break
        done += ok
        failed += not ok
    if done:
        used = np.zeros(n, bool)
        used[tets[alive].ravel()] = True
        remap = np.cumsum(used) - 1
        mesh.tets = remap[tets[alive]]
        mesh.tet_label = lab[alive]
        mesh.nodes = nodes[used]
    stats = {"surface_slivers": int(len(slivers)), "collapsed": int(done), "left": int(failed)}
    mesh.info.setdefault("sliver_collapse", stats)
    return stats


def remove_hinged_tets(mesh, rounds: int = 5) -> dict:
    """Tets held to their body by an edge or a vertex only, not by a face: such a tet turns about
    its hinge at no cost, a zero-stiffness mode of the tangent that only a contact restrains. On
    the standard phantom one talar tet (0.017 mm^3) on the talocalcaneal joint's master surface hung
    on one edge; at 1.3 kN of muscle force an iteration that started from 0.6 N of residual needed
    its correction scaled to the 2 mm cap, and the residual at that tet's free node jumped to 1.3 kN
    (session 23).

    A bone tet sharing no face with its own bone becomes soft tissue when it shares one with the
    tissue (it is tissue's now, held by that face), else it is removed; any other tet sharing no
    face with any tet is removed. Repeated while a removal leaves new ones (at most ``rounds``
    times). Nodes left unused are dropped (renumbered). Returns {"relabelled": n, "removed": n}.
    Modifies ``mesh``; call it before the named surfaces are made."""
    if mesh.surfaces or mesh.node_sets:
        raise ValueError("remove_hinged_tets renumbers nodes: call it before the named surfaces are made")
    relabelled = removed = 0
    for _ in range(rounds):
        tets, lab = mesh.tets, mesh.tet_label
        _, owner, nb = face_table(tets, lab)
        has = nb >= 0
        nb_lab = lab[np.maximum(nb, 0)]
        any_face = has.reshape(-1, 4).any(axis=1)
        own_face = (has & (nb_lab == lab[owner])).reshape(-1, 4).any(axis=1)
        tissue_face = (has & (nb_lab == L.SOFT_TISSUE)).reshape(-1, 4).any(axis=1)
        bone = (lab >= 1) & (lab <= len(L.BONES))  # footfe.geometry.labels.is_bone
        hinged = bone & ~own_face
        relabel = hinged & tissue_face
        drop = ~any_face | (hinged & ~tissue_face)
        if not (relabel.any() or drop.any()):
            break
        lab = lab.copy()
        lab[relabel] = L.SOFT_TISSUE
        tets, lab = tets[~drop], lab[~drop]
        used = np.unique(tets)
        remap = np.full(len(mesh.nodes), -1, np.int64)
        remap[used] = np.arange(len(used))
        mesh.nodes, mesh.tets, mesh.tet_label = mesh.nodes[used], remap[tets], lab
        relabelled += int(relabel.sum())
        removed += int(drop.sum())
    return {"relabelled": relabelled, "removed": removed}
