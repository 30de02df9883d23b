"""Contact result fields: per slave node CPRESS, CSHEAR1, CSHEAR2, COPEN, CSTATUS (ABAQUS names)
and per-pair totals, as arrays, as ``contact.csv`` and as VTU point data (:func:`point_fields`).

Units: CPRESS and CSHEAR in MPa, COPEN in mm (clearance, negative = penetration), forces in N.
CSHEAR1/2 are the friction tractions on the slave along t1/t2: t1 the normalised projection of
the global x axis on the contact tangent plane (global z if x is within 0.1 deg of the master
normal n), t2 = n x t1. CSTATUS: 0 open, 1 stick, 2 slip (closed frictionless nodes slip).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from footfe.model.model import Model

CSV_HEADER = ["pair", "node", "cpress", "cshear1", "cshear2", "copen", "cstatus"]
_STATUS = {0: "open", 1: "stick", 2: "slip"}


def contact_states(model: Model) -> list:
    """Converged ContactState per pair of the last solve of ``model`` (empty without contact)."""
    from footfe.contact import last_contributions

    return [c.state for c in last_contributions(model) if c.state is not None]


def contact_totals(model: Model) -> list[dict]:
    """Per pair: total normal force (N, sum A p and vector), tangential force vector (N), max
    CPRESS (MPa), max penetration (mm) and node counts by status."""
    out = []
    for st in contact_states(model):
        out.append({
            "pair": st.pair,
            "normal_force_N": st.total_normal,
            "normal_force_vector_N": st.normal_force.tolist(),
            "tangential_force_vector_N": st.tangential_force.tolist(),
            "tangential_force_N": st.total_tangential,
            "max_cpress_MPa": float(st.cpress.max()) if len(st.cpress) else 0.0,
            "max_penetration_mm": st.max_penetration,
            "nodes_open": int((st.cstatus == 0).sum()),
            "nodes_stick": int((st.cstatus == 1).sum()),
            "nodes_slip": int((st.cstatus == 2).sum()),
        })
    return out


def write_contact_csv(model: Model, path: str | Path) -> Path | None:
    """``pair,node,cpress,cshear1,cshear2,copen,cstatus``, one row per slave node (deck labels);
    None (and no file) when the model has no contact."""
    states = contact_states(model)
    if not states:
        return None
    path = Path(path)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_HEADER)
        for st in states:
            labels = model.node_labels[st.nodes]
            copen = np.where(np.isfinite(st.copen), st.copen, np.nan)
            for row in zip(labels, st.cpress, st.cshear1, st.cshear2, copen, st.cstatus):
                w.writerow([st.pair, int(row[0]), *(f"{v:.9e}" for v in row[1:5]), _STATUS[int(row[5])]])
    return path


def point_fields(model: Model) -> dict[str, np.ndarray]:
    """CPRESS, CSHEAR1, CSHEAR2, COPEN, CSTATUS as (n_nodes,) arrays (0 / -1 status off the slave surfaces)."""
    n = model.n_nodes
    out = {k: np.zeros(n) for k in ("CPRESS", "CSHEAR1", "CSHEAR2", "COPEN")}
    out["CSTATUS"] = np.full(n, -1.0)
    for st in contact_states(model):
        out["CPRESS"][st.nodes] = st.cpress
        out["CSHEAR1"][st.nodes] = st.cshear1
        out["CSHEAR2"][st.nodes] = st.cshear2
        out["COPEN"][st.nodes] = np.where(np.isfinite(st.copen), st.copen, 0.0)
        out["CSTATUS"][st.nodes] = st.cstatus
    return out


def write_contact_results(model: Model, out_dir: str | Path, prefix: str = "") -> Path | None:
    """contact.csv and contact.json (totals per pair) in a results folder; the VTU's contact
    point data is :func:`point_fields`, written with the rest (footfe.results.fields.write_results:
    added afterwards, reading and writing the standard foot's results.vtu again took 3.8 s)."""
    if not contact_states(model):
        return None
    out = Path(out_dir)
    path = write_contact_csv(model, out / f"{prefix}contact.csv")
    (out / f"{prefix}contact.json").write_text(json.dumps(contact_totals(model), indent=2))
    return path


def closed_boundary(tets: np.ndarray) -> np.ndarray:
    """The faces (k, 3) of a tet set that belong to one tet only: its closed boundary, oriented
    outward for positively oriented tets."""
    from footfe.mesh.surfaces import face_table

    if len(tets) == 0:
        return np.zeros((0, 3), np.int64)
    tri, _, nb = face_table(tets, np.zeros(len(tets), np.int32))
    return tri[nb < 0]


def winding_number(points: np.ndarray, x: np.ndarray, tri: np.ndarray, chunk: int | None = None) -> np.ndarray:
    """Generalised winding number of the closed, outward-oriented triangle surface ``tri`` (nodes
    at ``x``) at each of ``points``: 1 inside, 0 outside (Jacobson et al. 2013; each triangle's
    solid angle by Van Oosterom and Strackee's formula, summed over 4 pi).

    >>> import numpy as np
    >>> from footfe.verification.box import box_tets
    >>> nodes, tets = box_tets((2.0, 2.0, 2.0), (1, 1, 1))
    >>> np.round(winding_number(np.array([[1.0, 1.0, 1.0], [3.0, 1.0, 1.0]]), nodes, closed_boundary(tets)), 6)
    array([1., 0.])
    """
    out = np.empty(len(points))
    # coordinates as separate (points, triangles) arrays: elementwise products instead of norm,
    # cross and einsum over a trailing axis of 3 (standard foot, all joints: 7.3 s -> 2.0 s)
    A, B, C = (np.ascontiguousarray(x[tri[:, k]].T) for k in range(3))  # (3, triangles) each
    # points per pass such that each (points x triangles) temporary stays near 8 MB
    chunk = chunk or max(1, int(1e6 // max(len(tri), 1)))

    def solid_angles(i: int) -> None:
        p = points[i:i + chunk]
        ax, ay, az = (A[k][None, :] - p[:, k, None] for k in range(3))
        bx, by, bz = (B[k][None, :] - p[:, k, None] for k in range(3))
        cx, cy, cz = (C[k][None, :] - p[:, k, None] for k in range(3))
        la, lb, lc = np.sqrt(ax * ax + ay * ay + az * az), np.sqrt(bx * bx + by * by + bz * bz), np.sqrt(cx * cx + cy * cy + cz * cz)
        det = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
        den = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc + (bx * cx + by * cy + bz * cz) * la
               + (cx * ax + cy * ay + cz * az) * lb)
        out[i:i + chunk] = np.arctan2(det, den).sum(axis=1) / (2.0 * np.pi)

    starts = range(0, len(points), chunk)
    if len(starts) > 1:  # NumPy's elementwise kernels release the GIL: the passes share the cores
        from concurrent.futures import ThreadPoolExecutor

        from footfe.solver.assembly import default_threads

        with ThreadPoolExecutor(default_threads()) as pool:
            list(pool.map(solid_angles, starts))
    else:
        solid_angles(0)
    return out


def bone_overlap(x: np.ndarray, bone_tets: dict[str, np.ndarray], pairs, search: float = 3.0) -> dict[str, dict]:
    """How far the two bones of each articulation overlap at node positions ``x`` (mm): the surface
    nodes of either bone lying inside the other (winding number of its closed boundary > 1/2) and
    the deepest one's distance to that boundary. Both bones are tested: node-to-surface contact
    only keeps the slave's nodes out of the master, so a convex master rim can sink into the slave
    unseen by COPEN.

    ``bone_tets``: bone name -> its tets (m, 4); ``pairs``: (pair name, master bone, slave bone).
    Returns per pair ``max_overlap_mm``, ``nodes_inside`` and ``deepest_bone`` (whose node it is)."""
    from scipy.spatial import cKDTree

    from footfe.contact.search import project_points

    surf = {name: closed_boundary(t) for name, t in bone_tets.items()}
    out = {}
    for pair, a, b in pairs:
        worst, inside_n, deepest = 0.0, 0, None
        for mine, other in ((a, b), (b, a)):
            ts, to = surf.get(mine), surf.get(other)
            if ts is None or to is None or len(ts) == 0 or len(to) == 0:
                continue
            mine_nodes, other_nodes = np.unique(ts), np.unique(to)
            near = cKDTree(x[other_nodes]).query(x[mine_nodes], distance_upper_bound=search)[0]
            cand = mine_nodes[np.isfinite(near)]
            if len(cand) == 0:
                continue
            inside = cand[winding_number(x[cand], x, to) > 0.5]
            if len(inside) == 0:
                continue
            pr = project_points(x[inside], x, to, k=8)
            q = np.einsum("nj,nji->ni", pr.bary, x[to[np.maximum(pr.tri, 0)]])
            depth = np.where(pr.tri >= 0, np.linalg.norm(x[inside] - q, axis=1), 0.0)
            inside_n += len(inside)
            if depth.max() > worst:
                worst, deepest = float(depth.max()), mine
        out[pair] = {"max_overlap_mm": worst, "nodes_inside": inside_n, "deepest_bone": deepest}
    return out
