"""Conforming multi-material tetrahedral mesh (C3D4) from a labelled volume.

Pipeline: label volume (footfe.geometry.labels) -> empty joint spaces carved between the bones of the
20 modelled articulations -> CGAL Mesh_3 labelled-image mesher (through pygalmesh) -> tets oriented
positive, labels restored, nodes across joint spaces checked -> named surfaces and node sets.

Why CGAL Mesh_3 (pygalmesh): it meshes a labelled image directly into one tet mesh whose material
interfaces conform by construction (bone and soft tissue share the interface nodes; label 0 -- the
joint spaces -- gets no elements), with per-material size control, Delaunay refinement with angle /
distance bounds and sliver exudation. gmsh (PyPI wheel) and fTetWild mesh *surfaces*: for a labelled
volume they need a conforming multi-material surface extraction first (non-manifold junction curves
where bone, soft tissue, joint space and air meet), which they do not provide. See
``benchmarks/bench_mesh.py`` for the measured comparison.

Units: mm. Example (takes ~30 s)::

    from footfe.geometry.phantom import make_phantom
    from footfe.mesh.tetmesh import mesh_volume
    ph = make_phantom()
    m = mesh_volume(ph.labels, ph.affine, "coarse")
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import time
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from footfe.errors import FootFEError
from footfe.geometry import labels as L
from footfe.model.model import tet_volumes  # noqa: F401  (one definition, re-exported for mesh users)


class MeshError(FootFEError, RuntimeError):
    """Meshing failed or produced an invalid mesh."""


@dataclass
class MeshPreset:
    """Mesh size control (mm). ``bone`` / ``soft`` / ``achilles``: max tet circumradius per material;
    ``facet_size``: max surface Delaunay-ball radius; ``facet_distance``: max distance from the
    surface facets to the label boundary; ``joint_void``: bone surfaces closer than this across an
    articulation get an empty joint space between them; ``perturb`` / ``exude``: CGAL's sliver
    removal. CGAL's perturbation is time-limited, so with ``perturb=True`` the mesh of the same volume
    can differ slightly between runs (a few tens of tets in 80k); ``perturb=False`` is bit-for-bit
    deterministic but keeps boundary slivers (min dihedral ~1.7 deg instead of ~4 deg on the coarse
    phantom)."""

    name: str
    bone: float
    soft: float
    achilles: float
    facet_size: float
    facet_distance: float
    min_facet_angle: float = 25.0
    radius_edge: float = 3.0
    exude: bool = True
    #: CGAL's sliver exudation stops once every tet's smallest dihedral angle is above this (deg;
    #: 0: it works on every tet while it can improve one). The standard phantom: CGAL 14.8 s with
    #: 20 deg against 50.2 s unbounded, the final mesh's worst angles alike (min 3.72 deg both, 21
    #: tets under 5 deg both, 3318 against 3237 under 10 deg, 405,335 tets against 403,566); 10
    #: deg 12.3 s, 4413 under 10 deg; no exudation 10.8 s, min 2.85 deg, 85 under 5 deg. Not the
    #: standard default: the push-off on the 20-deg mesh took 133 Newton iterations (an increment
    #: failed at MTH 5 and was cut back) and 20 min 12 s, and 123 (21 min 42 s) once runs were
    #: reproducible (session 39, meshing 52.1 s), where the unbounded mesh takes 100 (17 min 13 s)
    exude_bound: float = 0.0
    perturb: bool = True
    joint_void: float = 2.0
    #: the label volume is resampled this many times finer, each label's indicator blurred by
    #: ``label_sigma`` mm (argmax), before CGAL sees it: its labelled-image domain then places the
    #: boundaries on a smooth field instead of voxel terraces (1 = the volume as given)
    supersample: int = 2
    label_sigma: float = 0.4
    plantar: float | None = None       # max circumradius in the forefoot plantar pad (None: = soft)
    plantar_height: float = 22.0       # height of that pad region above the lowest skin point
    #: in-plane element edge of the foam pad (footfe.mesh.pad), for `footfe mesh` and `footfe run`
    #: alike (the run's forefoot pad: 4 mm at coarse; at standard 2 mm, 3 mm measured no faster)
    pad: float = 3.0


PRESETS: dict[str, MeshPreset] = {
    "coarse": MeshPreset("coarse", bone=7.0, soft=14.0, achilles=8.0, facet_size=6.0, facet_distance=0.45,
                         min_facet_angle=20.0, plantar=7.0, pad=4.0),
    # sizes chosen for the thesis's counts (about 160k bone + 240k soft-tissue tets) on the phantom
    "standard": MeshPreset("standard", bone=2.2, soft=3.2, achilles=3.6, facet_size=1.85,
                           facet_distance=0.21, plantar=2.2, pad=2.0),
}


@dataclass
class TetMesh:
    """A linear-tet (C3D4) mesh, mm.

    nodes: (n, 3) float64 coordinates; tets: (m, 4) int64 node indices, positive orientation
    (det[x1-x0, x2-x0, x3-x0] > 0); tet_label: (m,) int32 region label (footfe.geometry.labels);
    surfaces: name -> (k, 3) int64 triangles, oriented outward from the region that owns them;
    node_sets: name -> sorted node indices; info: free-form provenance (preset, timings, notes).
    """

    nodes: np.ndarray
    tets: np.ndarray
    tet_label: np.ndarray
    surfaces: dict[str, np.ndarray] = field(default_factory=dict)
    node_sets: dict[str, np.ndarray] = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    @property
    def n_nodes(self) -> int:
        return int(self.nodes.shape[0])

    @property
    def n_tets(self) -> int:
        return int(self.tets.shape[0])

    def volumes(self) -> np.ndarray:
        """Signed tet volumes (mm^3)."""
        return tet_volumes(self.nodes, self.tets)

    def counts(self) -> dict[str, int]:
        """Tets per region name."""
        lab, cnt = np.unique(self.tet_label, return_counts=True)
        return {L.NAMES.get(int(k), str(int(k))): int(c) for k, c in zip(lab, cnt)}

    def save_npz(self, path) -> None:
        """Write the mesh to one .npz (footfe's own mesh format)."""
        arrays = {"nodes": self.nodes, "tets": self.tets, "tet_label": self.tet_label}
        for k, v in self.surfaces.items():
            arrays[f"surface__{k}"] = v
        for k, v in self.node_sets.items():
            arrays[f"nset__{k}"] = v
        import json
        arrays["info_json"] = np.array(json.dumps(self.info, default=str))
        np.savez_compressed(path, **arrays)

    @classmethod
    def load_npz(cls, path) -> "TetMesh":
        import json
        with np.load(path, allow_pickle=False) as z:
            surfaces = {k[len("surface__"):]: z[k] for k in z.files if k.startswith("surface__")}
            nsets = {k[len("nset__"):]: z[k] for k in z.files if k.startswith("nset__")}
            info = json.loads(str(z["info_json"])) if "info_json" in z.files else {}
            return cls(z["nodes"], z["tets"], z["tet_label"], surfaces, nsets, info)

    def to_meshio(self):
        """A meshio.Mesh with the tets, their labels and every named surface as triangle cells."""
        import meshio
        cells = [("tetra", self.tets)]
        labels = [self.tet_label.astype(np.int32)]
        sid = [np.zeros(self.n_tets, np.int32)]
        for i, (k, tri) in enumerate(sorted(self.surfaces.items()), start=1):
            if len(tri):
                cells.append(("triangle", tri))
                labels.append(np.zeros(len(tri), np.int32))
                sid.append(np.full(len(tri), i, np.int32))
        return meshio.Mesh(self.nodes, cells, cell_data={"label": labels, "surface_id": sid})


# ----------------------------------------------------------------------------------------------

#: thickness of a recess's lining over the slave's surface, as a fraction of the joint space's
#: ``max_gap`` (see carve_joint_spaces)
RECESS_LINING = 0.75


def carve_joint_spaces(labels: np.ndarray, spacing, max_gap: float = 2.0,
                       articulations=L.ARTICULATIONS) -> tuple[np.ndarray, dict]:
    """Set to 0 (empty) the soft-tissue voxels lying between the two bones of each articulation.

    A soft-tissue voxel is joint space of pair (A, B) when its distances to A and to B (voxel centre
    to voxel centre, mm) add up to at most ``max_gap + max(spacing)``: the thin lens where the two
    bone surfaces are within ``max_gap`` of each other; and, for an articulation with a ``recess``,
    where it lies within ``RECESS_LINING`` x ``max_gap`` of the slave bone and those distances add up to at most
    ``max_gap + max(spacing) + recess``: a cavity lining the slave's articular surface past the
    master's rim. Returns the new volume and, per articulation, the number of joint-space voxels (0 means
    the bones are not close there).
    """
    out = labels.copy()
    h = np.asarray(spacing, float)
    pad = np.ceil((max_gap + 1.0 + max((a.recess for a in articulations), default=0.0)) / h).astype(int)
    objs = ndimage.find_objects(labels)
    counts = {}
    for a in articulations:
        la, lb = a.labels
        if la > len(objs) or lb > len(objs) or objs[la - 1] is None or objs[lb - 1] is None:
            counts[a.name] = 0
            continue
        lo = np.maximum([max(s1.start, s2.start) for s1, s2 in zip(objs[la - 1], objs[lb - 1])] - pad, 0)
        hi = np.minimum([min(s1.stop, s2.stop) for s1, s2 in zip(objs[la - 1], objs[lb - 1])] + pad,
                        labels.shape)
        if np.any(hi <= lo):
            counts[a.name] = 0
            continue
        sl = tuple(slice(lo[d], hi[d]) for d in range(3))
        sub = labels[sl]
        ma, mb = sub == la, sub == lb
        if not ma.any() or not mb.any():
            counts[a.name] = 0
            continue
        da = ndimage.distance_transform_edt(~ma, sampling=h)
        db = ndimage.distance_transform_edt(~mb, sampling=h)
        void = (da + db <= max_gap + h.max()) & (sub == L.SOFT_TISSUE)
        if a.recess > 0:
            # lining the slave's surface only: lining the master's too (the tibia's posterior face
            # above the plafond) made master facets that talar points past the rim were measured
            # against along their extended planes, wedging the talus (11.9 kN through the ankle)
            void |= (db <= RECESS_LINING * max_gap) & (da + db <= max_gap + h.max() + a.recess) & (sub == L.SOFT_TISSUE)
        out[sl][void] = L.BACKGROUND
        counts[a.name] = int(void.sum())
    return out, counts


def smooth_labels(labels: np.ndarray, spacing, factor: int = 2, sigma: float = 0.4) -> np.ndarray:
    """The label volume ``factor`` times finer, each voxel the label whose indicator, blurred by a
    Gaussian of ``sigma`` mm and interpolated trilinearly, is largest there (background included:
    its blurred indicator is one minus the others', the blur being linear).

    A labelled-image mesher (CGAL's Mesh_3) puts each boundary where the trilinearly interpolated
    labels change, so a 0.5 mm volume hands it terraces half a voxel high; on this field they are
    gone and only the fine grid's own steps (half as high) remain. Fine voxel (i, j, k) is centred
    at coarse index ((i, j, k) + 0.5) / factor - 0.5. Features thinner than about ``sigma`` (one-voxel
    slivers of a label) disappear; joint spaces of 1 mm survive a 0.4 mm blur (the gap's own blurred
    indicator is ~0.8 in its middle).

    >>> import numpy as np
    >>> g = np.arange(24) * 0.5 - 5.75
    >>> X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    >>> ball = (X**2 + Y**2 + Z**2 < 4.0**2).astype(np.uint8)
    >>> fine = smooth_labels(ball, (0.5, 0.5, 0.5), 2, 0.4)
    >>> fine.shape, round(float(fine.sum()) * 0.25**3 / (4 / 3 * np.pi * 4.0**3), 2)  # blur: -sigma^2/R
    ((48, 48, 48), 0.97)
    """
    h = np.asarray(spacing, float)
    f = int(factor)
    if f < 1:
        raise MeshError(f"supersampling factor must be >= 1, got {factor}")
    out = labels
    for d in range(3):
        out = np.repeat(out, f, axis=d)
    if sigma <= 0:
        return np.ascontiguousarray(out)
    sig = sigma / h
    # only voxels near a boundary can change: a band where the labels differ within 2 voxels
    # (the blurred 0.5 level lies within half a voxel of the voxel boundary for sigma <~ 1 voxel)
    band = ndimage.maximum_filter(labels, size=5) != ndimage.minimum_filter(labels, size=5)
    cb = np.argwhere(band).astype(np.int32) + 1        # (m, 3) coarse voxels (in ``lp``), sorted by i
    del band
    lp = np.pad(labels, 1, mode="edge")                # every band voxel has its 26 neighbours
    # trilinear weights of fine sub-voxel s (offset o = (s + 0.5) / f - 0.5 coarse voxels) on the
    # coarse neighbours -1, 0, +1 along one axis; separable, so the f^3 values of a coarse voxel
    # come from its 27 neighbours by three small contractions
    o = (np.arange(f) + 0.5) / f - 0.5
    W = np.zeros((f, 3), np.float32)
    W[:, 0] = np.maximum(-o, 0)
    W[:, 2] = np.maximum(o, 0)
    W[:, 1] = 1.0 - np.abs(o)
    nb = np.stack(np.meshgrid(*[np.arange(-1, 2)] * 3, indexing="ij"), -1).reshape(-1, 3)
    best = np.zeros((len(cb), f, f, f), np.float32)
    total = np.zeros((len(cb), f, f, f), np.float32)
    win = np.zeros((len(cb), f, f, f), np.uint8)
    pad = (np.ceil(3 * sig) + 2).astype(int)
    for lab, box in enumerate(ndimage.find_objects(lp), start=1):
        if box is None:
            continue
        lo = np.maximum([b.start for b in box] - pad, 0)
        hi = np.minimum([b.stop for b in box] + pad, lp.shape)
        a, b = np.searchsorted(cb[:, 0], [lo[0] + 1, hi[0] - 1])
        c = cb[a:b]
        ic = a + np.flatnonzero((c[:, 1] > lo[1]) & (c[:, 1] < hi[1] - 1) & (c[:, 2] > lo[2]) & (c[:, 2] < hi[2] - 1))
        if ic.size == 0:
            continue
        mask = lp[tuple(slice(lo[d], hi[d]) for d in range(3))] == lab
        li = cb[ic] - lo
        if mask.size < 0.25 * lp.size:
            # only band voxels within reach of this label's blur: a bone's box holds its
            # neighbours' surfaces too
            near = ndimage.maximum_filter(mask, size=tuple(2 * pad - 1))
            keep = near[li[:, 0], li[:, 1], li[:, 2]]
            ic, li = ic[keep], li[keep]
            if ic.size == 0:
                continue
        ind = ndimage.gaussian_filter(mask.astype(np.float32), sig, mode="nearest")
        st = np.array(ind.strides) // ind.itemsize
        flat, nbo = ind.ravel(), nb @ st
        for c0 in range(0, len(ic), 1 << 17):          # chunks keep the temporaries in cache
            icc, lic = ic[c0:c0 + (1 << 17)], li[c0:c0 + (1 << 17)]
            g = flat[(lic[:, 0] * st[0] + lic[:, 1] * st[1] + lic[:, 2] * st[2])[:, None] + nbo].reshape(-1, 3, 3, 3)
            v = np.einsum("mijk,ai->majk", g, W)
            v = np.einsum("majk,bj->mabk", v, W)
            v = np.einsum("mabk,ck->mabc", v, W)
            total[icc] += v
            bi = best[icc]
            w = v > bi
            best[icc] = np.where(w, v, bi)
            win[icc] = np.where(w, np.uint8(lab), win[icc])
    win[(1.0 - total) > best] = 0
    out = np.ascontiguousarray(out)
    n1, n2 = out.shape[1], out.shape[2]
    base = (((cb[:, 0] - 1).astype(np.int64) * f) * n1 + (cb[:, 1] - 1) * f) * n2 + (cb[:, 2] - 1) * f
    flat = out.reshape(-1)
    for a in range(f):
        for b in range(f):
            for c in range(f):
                flat[base + (a * n1 + b) * n2 + c] = win[:, a, b, c]
    return out


@contextlib.contextmanager
def _quiet_fd(path):
    """Redirect the process's stdout/stderr file descriptors (CGAL prints progress to stdout)."""
    import sys
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with open(path, "wb") as f:
        os.dup2(f.fileno(), 1)
        os.dup2(f.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])


PLANTAR_FOREFOOT = 42  # temporary label of the refined plantar region (merged back into soft tissue)


def mark_plantar_forefoot(vol: np.ndarray, spacing, height: float) -> tuple[np.ndarray, dict]:
    """Relabel the soft tissue under the metatarsal heads (lowest ``height`` mm of the foot, from
    15 mm behind the most proximal metatarsal head tip to 15 mm beyond the most distal one) as
    :data:`PLANTAR_FOREFOOT`, so that it can be meshed finer."""
    h = np.asarray(spacing, float)
    tips = []
    for i in range(1, 6):
        idx = np.flatnonzero((vol == L.LABELS[f"metatarsal{i}"]).any(axis=(1, 2)))
        if idx.size:
            tips.append(idx.max())
    soft_k = np.flatnonzero((vol == L.SOFT_TISSUE).any(axis=(0, 1)))
    if not tips or soft_k.size == 0:
        return vol, {}
    i0 = max(0, int(min(tips) - 15.0 / h[0]))
    i1 = min(vol.shape[0], int(max(tips) + 15.0 / h[0]) + 1)
    k1 = min(vol.shape[2], int(soft_k.min() + height / h[2]) + 1)
    sub = vol[i0:i1, :, :k1]
    sub[sub == L.SOFT_TISSUE] = PLANTAR_FOREFOOT
    return vol, {"plantar_region_index_box": [i0, i1, 0, vol.shape[1], 0, k1]}


def _cgal_mesh(vol: np.ndarray, spacing, preset: MeshPreset, seed: int = 0):
    try:
        import pygalmesh
    except ImportError as e:  # pragma: no cover - depends on the install
        raise MeshError("pygalmesh is not installed: apt-get install libcgal-dev libeigen3-dev, then "
                        "pip install 'pygalmesh>=0.10.7' (builds from source, ~6 min)") from e
    # the labels present, by bincount in slabs (np.unique sorted the whole volume: 1.1 s; one
    # bincount of it casts it to int64: 2.2 GB at coarse)
    present = np.zeros(256, np.int64)
    for i in range(0, vol.shape[0], 32):
        present += np.bincount(vol[i:i + 32].ravel(), minlength=256)[:256]
    sizes = {}
    for lab in np.flatnonzero(present):
        lab = int(lab)
        if lab == 0:
            continue
        sizes[lab] = (preset.bone if L.is_bone(lab) else preset.achilles if lab == L.ACHILLES else
                      (preset.plantar or preset.soft) if lab == PLANTAR_FOREFOOT else preset.soft)
    import meshio
    try:
        from _pygalmesh import _generate_from_inr_with_subdomain_sizing
    except ImportError as e:  # pragma: no cover - depends on the install
        raise MeshError("this pygalmesh has no binding _pygalmesh._generate_from_inr_with_subdomain_sizing "
                        "(footfe calls it for the exudation's bound): pip install 'pygalmesh>=0.10.7,<0.11'") from e

    with tempfile.TemporaryDirectory() as td:
        log, inr, out = (os.path.join(td, f) for f in ("cgal.log", "volume.inr", "mesh.mesh"))
        pygalmesh.save_inr(vol, tuple(float(v) for v in spacing), inr)
        with _quiet_fd(log):
            # pygalmesh's own wrappers (0.10.7) drop the exudation's bound where each subdomain
            # has its own size (and shift ``seed`` into it): its binding takes both
            _generate_from_inr_with_subdomain_sizing(
                inr, out, 0.0, [float(v) for v in sizes.values()], list(sizes), lloyd=False, odt=False,
                perturb=preset.perturb, exude=preset.exude, max_radius_surface_delaunay_ball=preset.facet_size,
                max_facet_distance=preset.facet_distance, min_facet_angle=preset.min_facet_angle,
                max_circumradius_edge_ratio=preset.radius_edge, exude_time_limit=0.0,
                exude_sliver_bound=float(preset.exude_bound), verbose=False, seed=seed)
        m = meshio.read(out)
    tets = m.get_cells_type("tetra").astype(np.int64)
    ref = np.asarray(m.cell_data_dict["medit:ref"]["tetra"]).astype(np.int64)
    return np.asarray(m.points, float), tets, ref


def _restore_labels(nodes_vox, tets, ref, vol):
    """Map CGAL's subdomain numbers back to the volume's labels by majority vote of the voxel under
    each tet centroid (medit output renumbers subdomains)."""
    c = nodes_vox[tets].mean(axis=1)
    idx = np.clip(np.rint(c).astype(int), 0, np.array(vol.shape) - 1)
    sampled = vol[idx[:, 0], idx[:, 1], idx[:, 2]]
    mapping = {}
    for r in np.unique(ref):
        s = sampled[ref == r]
        s = s[s > 0]
        if s.size == 0:
            raise MeshError(f"cannot identify CGAL subdomain {r}: no labelled voxel under its tets")
        mapping[int(r)] = int(np.bincount(s).argmax())
    lut = np.zeros(ref.max() + 1, np.int32)
    for r, v in mapping.items():
        lut[r] = v
    return lut[ref]


def _split_shared_bone_nodes(nodes, tets, tet_label):
    """Give each bone its own copy of any node shared with another bone (no node may be shared across
    a joint; CGAL can pinch two bones together where a joint space is thinner than a voxel). The node
    stays with the lowest bone label (and the soft tissue); the other bones get copies. Returns new
    nodes, tets and the number of nodes that were shared."""
    nb = len(L.BONES)
    bone_tet = np.flatnonzero((tet_label >= 1) & (tet_label <= nb))
    corner_node = tets[bone_tet].ravel()
    corner_lab = np.repeat(tet_label[bone_tet].astype(np.int64), 4)
    key = corner_node * 64 + corner_lab
    ukey = np.unique(key)
    unode = ukey // 64
    first = np.r_[True, unode[1:] != unode[:-1]]           # lowest label of each node
    n_per = np.bincount(unode, minlength=len(nodes))
    copy = ~first                                           # (node, label) pairs needing a copy
    n_shared = int((n_per > 1).sum())
    if not copy.any():
        return nodes, tets, 0, np.zeros(0, np.int64)
    copy_keys = ukey[copy]
    new_ids = len(nodes) + np.arange(copy_keys.size)
    pos = np.searchsorted(copy_keys, key)
    pos = np.minimum(pos, copy_keys.size - 1)
    hit = copy_keys[pos] == key
    corner_new = np.where(hit, new_ids[pos], corner_node)
    tets = tets.copy()
    tets[bone_tet] = corner_new.reshape(-1, 4)
    nodes = np.concatenate([nodes, nodes[copy_keys // 64]])
    pinched = np.concatenate([np.unique(copy_keys // 64), new_ids])
    return nodes, tets, n_shared, pinched


def _open_pinches(nodes, tets, tet_label, pinched, gap: float = 0.5):
    """Move each pinched node (and its copies) up to ``gap``/2 into its own bone, towards the mean
    centroid of its bone tets, halving the move wherever a tet would invert or drop below
    min(its own quality, 5 deg / radius ratio 0.1). Returns nodes."""
    if pinched.size == 0:
        return nodes
    nb = len(L.BONES)
    bone = (tet_label >= 1) & (tet_label <= nb)
    bt = np.flatnonzero(bone)
    cent = nodes[tets[bt]].mean(axis=1)
    corner = tets[bt].ravel()
    sel = np.isin(corner, pinched)
    acc = np.zeros((len(nodes), 3))
    cnt = np.zeros(len(nodes))
    np.add.at(acc, corner[sel], np.repeat(cent, 4, axis=0)[sel])
    np.add.at(cnt, corner[sel], 1)
    d = np.zeros((len(nodes), 3))
    m = cnt > 0
    d[m] = acc[m] / cnt[m, None] - nodes[m]
    ln = np.linalg.norm(d, axis=1, keepdims=True)
    d = np.where(ln > 1e-12, d / np.maximum(ln, 1e-12) * np.minimum(0.5 * gap, 0.3 * ln), 0.0)
    from footfe.mesh.quality import tet_quality
    scale = np.ones(len(nodes))
    touched = np.flatnonzero(np.isin(tets, pinched).any(axis=1))
    q0 = tet_quality(nodes, tets[touched])
    floor = np.minimum(q0["min_dihedral_deg"], 5.0)
    rfloor = np.minimum(q0["radius_ratio"], 0.1)
    for attempt in range(10):
        trial = nodes + d * scale[:, None]
        q = tet_quality(trial, tets[touched])
        bad = ((q["volume"] <= 0) | (q["min_dihedral_deg"] < floor - 1e-9)
               | (q["radius_ratio"] < rfloor - 1e-12))
        if not bad.any():
            return trial
        idx = np.unique(tets[touched[bad]])
        scale[idx] = 0.0 if attempt >= 7 else scale[idx] * 0.5
    return nodes


def mesh_volume(labels: np.ndarray, affine: np.ndarray, preset: str | MeshPreset = "coarse",
                seed: int = 0, with_surfaces: bool = True, smooth: bool = True) -> TetMesh:
    """Mesh a labelled volume (uint8 labels of footfe.geometry.labels, voxel-to-mm ``affine`` with a
    diagonal 3x3 part) into a conforming C3D4 TetMesh with named surfaces and node sets.

    The 20 articulations get empty joint spaces (see :func:`carve_joint_spaces`); bones and soft
    tissue share their interface nodes; no node is shared by two bones. ``smooth``: remove the voxel
    terraces from skin and bone surfaces (footfe.mesh.smooth), keeping every tet valid.
    """
    if isinstance(preset, str) and preset not in PRESETS:
        raise MeshError(f"unknown resolution {preset!r}; choose one of {', '.join(PRESETS)}")
    pr = PRESETS[preset] if isinstance(preset, str) else preset
    A = np.asarray(affine, float)
    if np.abs(A[:3, :3] - np.diag(np.diag(A[:3, :3]))).max() > 1e-9 or np.any(np.diag(A)[:3] <= 0):
        raise MeshError("mesh_volume needs an axis-aligned affine with positive spacing; reorient the "
                        "volume first (footfe.geometry.scan.to_foot_frame)")
    spacing = np.diag(A)[:3].copy()
    origin = A[:3, 3].copy()
    t0 = time.perf_counter()
    vol, void_counts = carve_joint_spaces(np.ascontiguousarray(labels, np.uint8), spacing, pr.joint_void)
    f = int(pr.supersample)
    vol = smooth_labels(vol, spacing, f, pr.label_sigma)
    h_mesh = spacing / f
    origin_mesh = origin - 0.5 * spacing + 0.5 * h_mesh       # centre of fine voxel (0, 0, 0)
    plantar_info = {}
    if pr.plantar is not None:
        vol, plantar_info = mark_plantar_forefoot(vol, h_mesh, pr.plantar_height)
    t_lab = time.perf_counter()
    pts, tets, ref = _cgal_mesh(vol, h_mesh, pr, seed)
    t2 = time.perf_counter()
    if len(tets) == 0:
        raise MeshError("CGAL returned no tetrahedra: is the label volume empty or too thin for the "
                        f"{pr.name!r} sizes?")
    # pygalmesh writes the image with voxel (i,j,k) at (i*h, j*h, k*h)
    tet_label = _restore_labels(pts / h_mesh, tets, ref, vol)
    del vol
    tet_label[tet_label == PLANTAR_FOREFOOT] = L.SOFT_TISSUE
    nodes = pts + origin_mesh
    used = np.unique(tets)
    remap = np.full(len(nodes), -1, np.int64)
    remap[used] = np.arange(len(used))
    nodes, tets = nodes[used], remap[tets]
    v = tet_volumes(nodes, tets)
    neg = v < 0
    tets[neg] = tets[neg][:, [0, 2, 1, 3]]
    nodes, tets, n_split, pinched = _split_shared_bone_nodes(nodes, tets, tet_label)
    nodes = _open_pinches(nodes, tets, tet_label, pinched)
    mesh = TetMesh(nodes, tets, tet_label.astype(np.int32), info={
        "preset": pr.name, "preset_params": {k: getattr(pr, k) for k in pr.__dataclass_fields__},
        "spacing_mm": spacing.tolist(), "origin_mm": origin.tolist(),
        "joint_space_voxels": void_counts, "bone_nodes_split": n_split, **plantar_info,
        "supersample": f, "label_sigma_mm": pr.label_sigma,
        "time_s": {"joint_spaces_and_labels": t_lab - t0, "cgal": t2 - t_lab},
    })
    if smooth:
        from footfe.mesh.smooth import collapse_surface_slivers, improve_slivers, smooth_surfaces
        t_s = time.perf_counter()
        smooth_surfaces(mesh, volume=(labels, spacing, origin))
        improve_slivers(mesh)
        collapse_surface_slivers(mesh)
        mesh.info["time_s"]["smoothing"] = time.perf_counter() - t_s
    from footfe.mesh.smooth import remove_hinged_tets
    mesh.info["hinged_tets"] = remove_hinged_tets(mesh)
    if with_surfaces:
        from footfe.mesh.surfaces import add_named_surfaces
        t3 = time.perf_counter()
        add_named_surfaces(mesh)
        mesh.info["time_s"]["surfaces"] = time.perf_counter() - t3
    mesh.info["time_s"]["total"] = time.perf_counter() - t0
    return mesh
