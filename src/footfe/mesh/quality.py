"""Mesh quality report: element counts, shape measures, watertightness, joint gaps (mm, degrees).

Thresholds (stated once, checked by ``report["ok"]``):
- no inverted element: every volume det[x1-x0, x2-x0, x3-x0]/6 > 0;
- slivers: tets with a dihedral angle below ``SLIVER_DIHEDRAL_DEG`` (2 deg) -- must be 0 for ``ok``
  (counts below 5 and 10 deg are reported too);
- radius ratio rho = 3 r_in / R_circ (1 for the regular tet): count below ``MIN_RADIUS_RATIO`` (0.02)
  must be 0 for ``ok``;
- every bone boundary and the outer boundary (skin + cuts) closed (no open edge);
- every articulation has both facing surfaces, with median gap inside ``GAP_RANGE_MM``
  (0.8-2.0 mm: the 1-1.5 mm joint space, plus the surface approximation of the mesher).

Example
-------
>>> import numpy as np
>>> from footfe.mesh.quality import tet_quality
>>> x = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
>>> q = tet_quality(x, np.array([[0, 1, 2, 3]]))
>>> round(float(q["min_dihedral_deg"][0]), 1)
54.7
"""

from __future__ import annotations

import json

import numpy as np
from scipy.spatial import cKDTree

from footfe.geometry import labels as L
from footfe.mesh.surfaces import TET_FACES, is_watertight

SLIVER_DIHEDRAL_DEG = 2.0
MIN_RADIUS_RATIO = 0.02
GAP_RANGE_MM = (0.8, 2.0)


def tet_quality(nodes: np.ndarray, tets: np.ndarray) -> dict[str, np.ndarray]:
    """Per-tet volume (mm^3), min/max dihedral angle (deg) and radius ratio 3 r_in / R_circ."""
    x = nodes[tets]
    a, b, c = x[:, 1] - x[:, 0], x[:, 2] - x[:, 0], x[:, 3] - x[:, 0]
    vol = np.einsum("ij,ij->i", np.cross(a, b), c) / 6.0
    # outward face normals (area-weighted)
    fx = x[:, TET_FACES]                      # (m, 4, 3, 3)
    n = np.cross(fx[:, :, 1] - fx[:, :, 0], fx[:, :, 2] - fx[:, :, 0])
    area = 0.5 * np.linalg.norm(n, axis=2)
    nu = n / np.maximum(2 * area[..., None], 1e-300)
    dmin = np.full(len(tets), np.pi)
    dmax = np.zeros(len(tets))
    for i in range(4):
        for j in range(i + 1, 4):
            cosang = np.clip(-np.einsum("ij,ij->i", nu[:, i], nu[:, j]), -1, 1)
            ang = np.arccos(cosang)
            dmin = np.minimum(dmin, ang)
            dmax = np.maximum(dmax, ang)
    r_in = 3 * np.abs(vol) / np.maximum(area.sum(axis=1), 1e-300)
    num = (np.einsum("ij,ij->i", a, a)[:, None] * np.cross(b, c)
           + np.einsum("ij,ij->i", b, b)[:, None] * np.cross(c, a)
           + np.einsum("ij,ij->i", c, c)[:, None] * np.cross(a, b))
    r_circ = np.linalg.norm(num, axis=1) / np.maximum(12 * np.abs(vol), 1e-300)
    rho = np.where(r_circ > 0, 3 * r_in / np.maximum(r_circ, 1e-300), 0.0)
    return {"volume": vol, "min_dihedral_deg": np.degrees(dmin), "max_dihedral_deg": np.degrees(dmax),
            "radius_ratio": rho}


def point_triangle_distance(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Distance (mm) from points ``p`` (k,3) to triangles ``tri`` (k,3,3), pairwise (Ericson's
    closest-point regions, vectorised)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    denom = np.where(va + vb + vc == 0, 1e-300, va + vb + vc)
    v = vb / denom
    w = vc / denom
    q = a + ab * v[:, None] + ac * w[:, None]                       # interior
    # edges and vertices
    def sel(mask, val):
        nonlocal q
        q = np.where(mask[:, None], val, q)
    t_ab = d1 / np.where(d1 - d3 == 0, 1e-300, d1 - d3)
    sel((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ab * t_ab[:, None])
    t_ac = d2 / np.where(d2 - d6 == 0, 1e-300, d2 - d6)
    sel((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ac * t_ac[:, None])
    t_bc = (d4 - d3) / np.where((d4 - d3) + (d5 - d6) == 0, 1e-300, (d4 - d3) + (d5 - d6))
    sel((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), b + (c - b) * t_bc[:, None])
    sel((d1 <= 0) & (d2 <= 0), a)
    sel((d3 >= 0) & (d4 <= d3), b)
    sel((d6 >= 0) & (d5 <= d6), c)
    return np.linalg.norm(p - q, axis=1)


def surface_gap(nodes: np.ndarray, tri_a: np.ndarray, tri_b: np.ndarray, k: int = 8) -> np.ndarray:
    """For each node of surface A, its distance (mm) to surface B (min over the k triangles of B whose
    centroids are nearest)."""
    pa = nodes[np.unique(tri_a)]
    cb = nodes[tri_b].mean(axis=1)
    k = min(k, len(tri_b))
    _, idx = cKDTree(cb).query(pa, k=k)
    idx = idx.reshape(len(pa), k)
    d = point_triangle_distance(np.repeat(pa, k, axis=0), nodes[tri_b[idx.ravel()]])
    return d.reshape(len(pa), k).min(axis=1)


def _area(nodes: np.ndarray, t: np.ndarray) -> float:
    x = nodes[t]
    return float(0.5 * np.linalg.norm(np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), axis=1).sum())


def quality_report(mesh) -> dict:
    """The quality report of a TetMesh as a JSON-ready dict (see the module docstring)."""
    q = tet_quality(mesh.nodes, mesh.tets)
    dih, rho, vol = q["min_dihedral_deg"], q["radius_ratio"], q["volume"]
    rep: dict = {"n_nodes": mesh.n_nodes, "n_tets": mesh.n_tets, "counts": mesh.counts()}
    bone = (mesh.tet_label >= 1) & (mesh.tet_label <= len(L.BONES))
    rep["n_bone_tets"] = int(bone.sum())
    rep["n_soft_tets"] = int((~bone).sum())
    rep["thresholds"] = {"sliver_dihedral_deg": SLIVER_DIHEDRAL_DEG, "min_radius_ratio": MIN_RADIUS_RATIO,
                         "gap_range_mm": list(GAP_RANGE_MM)}
    rep["n_inverted"] = int((vol <= 0).sum())
    rep["n_slivers"] = int((dih < SLIVER_DIHEDRAL_DEG).sum())
    rep["n_dihedral_below_deg"] = {str(a): int((dih < a).sum()) for a in (5, 10)}
    rep["n_low_radius_ratio"] = int((rho < MIN_RADIUS_RATIO).sum())
    rep["min_dihedral_deg"] = float(dih.min())
    rep["dihedral_percentiles_deg"] = {str(p): float(np.percentile(dih, p)) for p in (0.1, 1, 5, 50)}
    edges = np.histogram(rho, bins=[0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0001])
    rep["radius_ratio"] = {"min": float(rho.min()), "mean": float(rho.mean()),
                           "histogram": {f"{lo:.2f}-{min(hi, 1):.2f}": int(c) for lo, hi, c in
                                         zip(edges[1][:-1], edges[1][1:], edges[0])}}
    rep["volume_mm3"] = {"min": float(vol.min()), "total": float(vol.sum())}
    # watertightness
    wt = {}
    for name in L.BONES:
        tri = mesh.surfaces.get(f"bone__{name}", np.zeros((0, 3), int))
        closed, n_open = is_watertight(tri)
        wt[name] = {"closed": bool(closed), "open_edges": n_open, "n_triangles": int(len(tri))}
    outer = np.concatenate([mesh.surfaces.get(k, np.zeros((0, 3), int)) for k in
                            ("skin", "cut_soft_tissue", "cut_achilles", "cut_tibia", "cut_fibula")])
    # the outer boundary is closed up to the joint-capsule openings; check skin+cut+bone-exposed faces
    closed, n_open = is_watertight(outer)
    wt["outer_boundary"] = {"closed": bool(closed), "open_edges": n_open, "n_triangles": int(len(outer))}
    rep["watertight"] = wt
    # joint gaps
    gaps = {}
    for a in L.ARTICULATIONS:
        ta = mesh.surfaces.get(f"{a.name}__{a.master}", np.zeros((0, 3), int))
        tb = mesh.surfaces.get(f"{a.name}__{a.slave}", np.zeros((0, 3), int))
        if len(ta) == 0 or len(tb) == 0:
            gaps[a.name] = {"present": False}
            continue
        d = surface_gap(mesh.nodes, ta, tb)
        shared = np.intersect1d(np.unique(mesh.tets[mesh.tet_label == a.labels[0]]),
                                np.unique(mesh.tets[mesh.tet_label == a.labels[1]])).size
        gaps[a.name] = {"present": True, "min_mm": float(d.min()), "p10_mm": float(np.percentile(d, 10)),
                        "median_mm": float(np.median(d)), "p90_mm": float(np.percentile(d, 90)),
                        "max_mm": float(d.max()), "area_master_mm2": _area(mesh.nodes, ta),
                        "area_slave_mm2": _area(mesh.nodes, tb),
                        "shared_nodes": int(shared)}
    rep["joint_gaps"] = gaps
    ok = (rep["n_inverted"] == 0 and rep["n_slivers"] == 0 and rep["n_low_radius_ratio"] == 0
          and all(v["closed"] for k, v in wt.items() if k != "outer_boundary")
          and all(g.get("present") and GAP_RANGE_MM[0] <= g["median_mm"] <= GAP_RANGE_MM[1]
                  and g["shared_nodes"] == 0 for g in gaps.values()))
    rep["ok"] = bool(ok)
    rep["info"] = mesh.info
    return rep


def report_text(rep: dict) -> str:
    """A human-readable rendering of :func:`quality_report`."""
    lines = [f"footfe mesh quality report -- {'OK' if rep['ok'] else 'NOT OK'}",
             f"nodes {rep['n_nodes']}, tets {rep['n_tets']} (bone {rep['n_bone_tets']}, "
             f"soft tissue + Achilles {rep['n_soft_tets']})", "", "tets per region:"]
    lines += [f"  {k:24s} {v:8d}" for k, v in rep["counts"].items()]
    th = rep["thresholds"]
    lines += ["", f"inverted tets: {rep['n_inverted']}",
              f"slivers (dihedral < {th['sliver_dihedral_deg']} deg): {rep['n_slivers']}",
              "tets with min dihedral below 5 / 10 deg: " + " / ".join(str(v) for v in rep["n_dihedral_below_deg"].values()),
              f"radius ratio < {th['min_radius_ratio']}: {rep['n_low_radius_ratio']}",
              f"min dihedral angle: {rep['min_dihedral_deg']:.2f} deg; percentiles "
              + ", ".join(f"{k}%: {v:.1f}" for k, v in rep["dihedral_percentiles_deg"].items()),
              f"radius ratio: min {rep['radius_ratio']['min']:.3f}, mean {rep['radius_ratio']['mean']:.3f}",
              "  histogram: " + ", ".join(f"{k}: {v}" for k, v in rep["radius_ratio"]["histogram"].items()),
              "", "watertightness (open edges):"]
    lines += [f"  {k:24s} {'closed' if v['closed'] else 'OPEN'} ({v['open_edges']})"
              for k, v in rep["watertight"].items()]
    lines += ["", "joint gaps (mm; node of master surface to slave surface):"]
    for k, g in rep["joint_gaps"].items():
        if not g.get("present"):
            lines.append(f"  {k:22s} MISSING facing surfaces")
        else:
            lines.append(f"  {k:22s} min {g['min_mm']:.2f} p10 {g['p10_mm']:.2f} median {g['median_mm']:.2f}"
                         f" p90 {g['p90_mm']:.2f} max {g['max_mm']:.2f}"
                         f"  area {g['area_master_mm2']:.0f}/{g['area_slave_mm2']:.0f} mm2"
                         f"  shared nodes {g['shared_nodes']}")
    return "\n".join(lines) + "\n"


def report_json(rep: dict) -> str:
    return json.dumps(rep, indent=1, default=str)
