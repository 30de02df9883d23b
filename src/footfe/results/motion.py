"""Joint motion per bone: the rigid-body motion that best fits each bone's nodes, absolute and relative
to the bone's proximal neighbour.

Fit: for the reference positions X_a and deformed positions x_a of a bone's nodes, R and t minimise
sum |R X_a + t - x_a|^2 (Kabsch / Horn least squares, with the reflection excluded); all bones are
fitted at once (per-bone centroids and cross-covariances by ``bincount``, one batched 3 x 3 SVD).
The residual rms |R X_a + t - x_a| is the bone's own (non-rigid) deformation, in mm.

Reported per bone (mm, deg):

* ``translation_mm``: displacement of the bone's node centroid, as components along the foot frame's
  anterior, lateral and superior axes (footfe.anatomy.landmarks.FootFrame), and its length;
* ``rotation_deg``: the helical angle of R and its axis (unit; components along anterior, lateral,
  superior), and the rotation-vector (attitude vector, Woltring 1994, J Biomech 27:1399)
  components about the foot frame axes with anatomical signs, the same for a left and a right foot: ``dorsiflexion`` about the
  lateral axis (+ = the distal end up; - = plantarflexion), ``inversion`` about the anterior axis
  (+ = the plantar surface turns medially; - = eversion), ``adduction`` about the superior axis
  (+ = the distal end moves medially, internal rotation; - = abduction). The components are
  sequence-free and add up exactly to the rotation vector; for small angles they equal any Cardan
  decomposition;
* ``relative``: the same for the motion relative to the proximal neighbour p
  (:data:`PROXIMAL`): R_rel = R_p^T R_b, and the translation of b's centroid seen from p's moving
  body, R_p^T (c_b' - t_p) - c_b (both expressed along the reference foot-frame axes, which p's
  body axes coincide with before loading).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from footfe.geometry import labels as L

#: The proximal neighbour of each bone (None: the root, the fixed tibia). Bones of a modelled
#: articulation are neighbours here, whichever of them is its contact slave.
PROXIMAL: dict[str, str | None] = {
    "tibia": None,
    "fibula": "tibia",
    "talus": "tibia",
    "calcaneus": "talus",
    "navicular": "talus",
    "cuboid": "calcaneus",
    "medial_cuneiform": "navicular",
    "intermediate_cuneiform": "navicular",
    "lateral_cuneiform": "navicular",
    "metatarsal1": "medial_cuneiform",
    "metatarsal2": "intermediate_cuneiform",
    "metatarsal3": "lateral_cuneiform",
    "metatarsal4": "cuboid",
    "metatarsal5": "cuboid",
    **{f"proximal_phalanx{k}": f"metatarsal{k}" for k in range(1, 6)},
    **{f"middle_phalanx{k}": f"proximal_phalanx{k}" for k in range(2, 6)},
    "distal_phalanx1": "proximal_phalanx1",
    **{f"distal_phalanx{k}": f"middle_phalanx{k}" for k in range(2, 6)},
    "sesamoid_medial": "metatarsal1",
    "sesamoid_lateral": "metatarsal1",
}
assert set(PROXIMAL) == set(L.BONES)

#: CSV columns of joint_motion.csv
CSV_COLUMNS = ["bone", "proximal", "nodes", "residual_rms_mm", "residual_max_mm",
               "t_anterior_mm", "t_lateral_mm", "t_superior_mm", "t_mm", "angle_deg",
               "dorsiflexion_deg", "inversion_deg", "adduction_deg",
               "rel_t_anterior_mm", "rel_t_lateral_mm", "rel_t_superior_mm", "rel_t_mm", "rel_angle_deg",
               "rel_dorsiflexion_deg", "rel_inversion_deg", "rel_adduction_deg"]


def fit_rigid_motions(X: np.ndarray, x: np.ndarray, group: np.ndarray, n_groups: int | None = None):
    """Least-squares rigid motions x ~ R_g X + t_g of point groups, all at once.

    ``X``, ``x`` (n, 3): reference and deformed positions; ``group`` (n,) integer group of each point.
    Returns R (k, 3, 3), t (k, 3), residual rms (k,), residual max (k,) and point counts (k,).
    A group needs 3 non-collinear points; groups with fewer points give NaN."""
    X = np.asarray(X, float)
    x = np.asarray(x, float)
    g = np.asarray(group, np.int64)
    k = int(n_groups if n_groups is not None else g.max() + 1)
    n = np.bincount(g, minlength=k).astype(float)
    safe = np.where(n > 0, n, 1.0)
    cX = np.stack([np.bincount(g, X[:, i], minlength=k) for i in range(3)], axis=1) / safe[:, None]
    cx = np.stack([np.bincount(g, x[:, i], minlength=k) for i in range(3)], axis=1) / safe[:, None]
    dX = X - cX[g]
    dx = x - cx[g]
    outer = (dX[:, :, None] * dx[:, None, :]).reshape(-1, 9)
    H = np.stack([np.bincount(g, outer[:, i], minlength=k) for i in range(9)], axis=1).reshape(k, 3, 3)
    U, S, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("kji,klj->kil", Vt, U)))  # det(V U^T)
    d[d == 0] = 1.0
    D = np.zeros((k, 3, 3))
    D[:, 0, 0] = 1.0
    D[:, 1, 1] = 1.0
    D[:, 2, 2] = d
    R = np.einsum("kji,kjl,kml->kim", Vt, D, U)  # V D U^T
    t = cx - np.einsum("kij,kj->ki", R, cX)
    res = np.linalg.norm(np.einsum("nij,nj->ni", R[g], X) + t[g] - x, axis=1)
    rms = np.sqrt(np.bincount(g, res**2, minlength=k) / safe)
    rmax = np.zeros(k)
    np.maximum.at(rmax, g, res)
    # degenerate groups (fewer than 3 points or collinear): no unique rotation
    degenerate = (n < 3) | (S[:, 1] <= 1e-12 * np.maximum(S[:, 0], 1e-300))
    R[degenerate] = np.nan
    t[degenerate] = np.nan
    return R, t, rms, rmax, n.astype(int)


def rotation_vectors(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (k, 3) (axis x angle, rad) of rotation matrices (k, 3, 3); NaN in, NaN out."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, float).reshape(-1, 3, 3)
    out = np.full((len(R), 3), np.nan)
    ok = np.all(np.isfinite(R), axis=(1, 2))
    if ok.any():
        out[ok] = Rotation.from_matrix(R[ok]).as_rotvec()
    return out


def anatomical_angles(rotvec: np.ndarray, frame) -> np.ndarray:
    """(k, 3) dorsiflexion, inversion, adduction (deg) from rotation vectors (rad, world frame); see the module docstring."""
    lat, ant, sup = (np.asarray(v, float) for v in (frame.lateral, frame.anterior, frame.superior))
    h = np.sign(np.linalg.det(np.column_stack([lat, ant, sup])))  # +1 for a right foot, -1 for a left foot
    return np.degrees(h * np.column_stack([rotvec @ lat, rotvec @ ant, rotvec @ sup]))


def joint_motion(nodes: np.ndarray, u: np.ndarray, bone_nodes: dict[str, np.ndarray], frame,
                 proximal: dict[str, str | None] = PROXIMAL) -> dict[str, dict]:
    """Rigid motion of every bone of ``bone_nodes`` (name -> node indices) from ``nodes`` to ``nodes + u``,
    absolute and relative to its proximal neighbour. Returns {bone: {...}} (see the module docstring)."""
    names = [b for b in L.BONES if b in bone_nodes] + [b for b in bone_nodes if b not in L.BONES]
    idx = np.concatenate([np.asarray(bone_nodes[b], np.int64) for b in names])
    grp = np.repeat(np.arange(len(names)), [len(bone_nodes[b]) for b in names])
    X = np.asarray(nodes, float)[idx]
    x = X + np.asarray(u, float).reshape(-1, 3)[idx]
    R, t, rms, rmax, count = fit_rigid_motions(X, x, grp, len(names))
    cX = np.stack([np.bincount(grp, X[:, i]) for i in range(3)], axis=1) / count[:, None]
    cx = np.stack([np.bincount(grp, x[:, i]) for i in range(3)], axis=1) / count[:, None]
    pos = {b: i for i, b in enumerate(names)}
    par = np.array([pos.get(proximal.get(b) or "", -1) for b in names])
    has = par >= 0
    Rp = np.where(has[:, None, None], R[np.maximum(par, 0)], np.eye(3))
    tp = np.where(has[:, None], t[np.maximum(par, 0)], 0.0)
    R_rel = np.einsum("kji,kjl->kil", Rp, R)
    t_rel = np.einsum("kji,kj->ki", Rp, cx - tp) - cX
    E = np.column_stack([frame.anterior, frame.lateral, frame.superior])  # world -> (ant, lat, sup) by d @ E
    rv, rv_rel = rotation_vectors(R), rotation_vectors(R_rel)
    ang, ang_rel = anatomical_angles(rv, frame), anatomical_angles(rv_rel, frame)
    disp = (cx - cX) @ E
    disp_rel = t_rel @ E
    theta = np.degrees(np.linalg.norm(rv, axis=1))
    theta_rel = np.degrees(np.linalg.norm(rv_rel, axis=1))

    def unit_axis(v):  # helical axes along (anterior, lateral, superior); zero for no rotation
        n = np.linalg.norm(v, axis=1)
        return (v / np.where(n > 0, n, 1.0)[:, None]) @ E

    axis, axis_rel = unit_axis(rv), unit_axis(rv_rel)

    def tr(v):
        return {"anterior": float(v[0]), "lateral": float(v[1]), "superior": float(v[2]), "magnitude": float(np.linalg.norm(v))}

    def rot(th, a):
        return {"angle": float(th), "dorsiflexion": float(a[0]), "inversion": float(a[1]), "adduction": float(a[2])}

    out = {}
    for i, b in enumerate(names):
        out[b] = {
            "proximal": proximal.get(b) if has[i] else None,
            "nodes": int(count[i]),
            "residual_rms_mm": float(rms[i]),
            "residual_max_mm": float(rmax[i]),
            "centroid_mm": [float(v) for v in frame.local(cX[i])],
            "translation_mm": tr(disp[i]),
            "rotation_deg": {**rot(theta[i], ang[i]), "axis": [float(v) for v in axis[i]]},
            "relative": {"translation_mm": tr(disp_rel[i]),
                         "rotation_deg": {**rot(theta_rel[i], ang_rel[i]), "axis": [float(v) for v in axis_rel[i]]}} if has[i] else None,
        }
    return out


def write_joint_motion_csv(motion: dict[str, dict], path: str | Path) -> Path:
    """One row per bone: :data:`CSV_COLUMNS` (mm, deg; translations along anterior / lateral / superior)."""
    path = Path(path)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for b, m in motion.items():
            t, r = m["translation_mm"], m["rotation_deg"]
            row = [b, m["proximal"] or "", m["nodes"], m["residual_rms_mm"], m["residual_max_mm"],
                   t["anterior"], t["lateral"], t["superior"], t["magnitude"], r["angle"],
                   r["dorsiflexion"], r["inversion"], r["adduction"]]
            rel = m["relative"]
            if rel is None:
                row += [""] * 8
            else:
                rt, rr = rel["translation_mm"], rel["rotation_deg"]
                row += [rt["anterior"], rt["lateral"], rt["superior"], rt["magnitude"], rr["angle"],
                        rr["dorsiflexion"], rr["inversion"], rr["adduction"]]
            w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in row])
    return path
