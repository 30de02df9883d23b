"""Internal strains of the plantar soft tissue under each metatarsal head (MTH).

Strains are logarithmic (Hencky, ABAQUS LE) per tet: principal values e1 >= e2 >= e3, maximum
principal strain e1, minimum principal strain e3 (the largest compression, negative) and maximum
shear strain (e1 - e3) / 2 (tensor shear; the engineering shear is twice that).

"Under MTH k" (all in the reference, i.e. posed but unloaded, configuration and the foot frame of
footfe.anatomy.landmarks): a soft-tissue tet whose centroid

1. projects, in the ground plane (anterior, lateral), inside the convex hull of the projection of
   the head's nodes -- the nodes of metatarsal k no further than ``head_length`` (12 mm, as for the
   plantar pressure regions of footfe.results.plantar) behind the head centre (landmark MTHk) along
   the anterior axis; for MTH1 the sesamoids' nodes are added (they lie under the first head);
2. lies below the head centre (its superior coordinate is less than that of MTHk).

So the region is the tissue column between the head (and, for MTH1, the sesamoids) and the skin,
within the head's footprint. Percentiles are volume-weighted (each tet counts with its reference
volume: the 95th percentile is the smallest strain such that tets holding 95 % of the region's
volume have at most that strain), so they do not depend on how finely the mesh is graded.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from footfe.solver.kinematics import voigt_to_sym
from footfe.results.plantar import head_footprint, inside_outline

STAT_COLUMNS = ["elements", "volume_mm3", "max_principal_peak", "max_principal_p95", "min_principal_min",
                "min_principal_p5", "max_shear_peak", "max_shear_p95"]


def principal_strains(le_voigt: np.ndarray) -> np.ndarray:
    """(m, 3) principal values, descending (e1, e2, e3), of strains in ABAQUS Voigt order (tensor components)."""
    return np.linalg.eigvalsh(voigt_to_sym(np.asarray(le_voigt, float)))[:, ::-1]


def weighted_percentile(values: np.ndarray, weights: np.ndarray, q: float) -> float:
    """Weighted percentile ``q`` (0-100): the smallest value such that the elements at or below it carry at
    least q % of the total weight (inverse of the weighted step CDF; numpy's ``inverted_cdf`` for equal
    weights). Splitting an element into parts of the same value does not change it."""
    v = np.asarray(values, float)
    w = np.asarray(weights, float)
    if v.size == 0:
        return float("nan")
    order = np.argsort(v, kind="stable")
    v, w = v[order], w[order]
    cw = np.cumsum(w)
    k = int(np.searchsorted(cw, q / 100.0 * cw[-1] * (1 - 1e-12), side="left"))
    return float(v[min(k, len(v) - 1)])


def mth_masks(nodes: np.ndarray, tets: np.ndarray, landmarks, head_length: float = 12.0) -> dict[str, np.ndarray]:
    """Boolean masks over ``tets`` (reference ``nodes``) of the tissue under MTH1..MTH5 (module docstring)."""
    f = landmarks.frame
    cen = f.local(np.asarray(nodes, float)[np.asarray(tets)].mean(axis=1))
    out = {}
    for k in range(1, 6):
        c = f.local(landmarks[f"MTH{k}"])
        out[f"MTH{k}"] = (cen[:, 2] < c[2]) & inside_outline(cen[:, :2], head_footprint(nodes, landmarks, k, head_length))
    return out


def strain_statistics(principal: np.ndarray, volume: np.ndarray) -> dict[str, float]:
    """Peak / percentile statistics of principal strains (m, 3) with tet volumes (m,)."""
    if len(principal) == 0:
        return {"elements": 0, "volume_mm3": 0.0, **{c: float("nan") for c in STAT_COLUMNS[2:]}}
    e1, e3 = principal[:, 0], principal[:, 2]
    g = 0.5 * (e1 - e3)
    return {
        "elements": len(principal),
        "volume_mm3": float(volume.sum()),
        "max_principal_peak": float(e1.max()),
        "max_principal_p95": weighted_percentile(e1, volume, 95),
        "min_principal_min": float(e3.min()),
        "min_principal_p5": weighted_percentile(e3, volume, 5),
        "max_shear_peak": float(g.max()),
        "max_shear_p95": weighted_percentile(g, volume, 95),
    }


def mth_soft_tissue_strains(nodes: np.ndarray, tets: np.ndarray, le_voigt: np.ndarray, landmarks,
                            head_length: float = 12.0) -> tuple[dict[str, dict], np.ndarray]:
    """Per MTH: strain statistics of the soft tissue under it (log strain, see the module docstring).

    ``tets`` (m, 4) and ``le_voigt`` (m, 6): the soft-tissue block's elements and their log strains.
    Returns ({MTHk: stats}, region (m,) int: k for the tissue under MTHk, 0 elsewhere)."""
    from footfe.model.model import tet_volumes

    masks = mth_masks(nodes, tets, landmarks, head_length)
    pr = principal_strains(le_voigt)
    vol = np.abs(tet_volumes(np.asarray(nodes, float), np.asarray(tets)))
    region = np.zeros(len(tets), np.int64)
    stats = {}
    for k in range(1, 6):
        m = masks[f"MTH{k}"]
        region[m & (region == 0)] = k
        stats[f"MTH{k}"] = strain_statistics(pr[m], vol[m])
    return stats, region


def write_strain_csv(stats: dict[str, dict], path: str | Path) -> Path:
    """``region`` + :data:`STAT_COLUMNS`, one row per MTH (log strain, dimensionless; volume mm^3)."""
    path = Path(path)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["region", *STAT_COLUMNS])
        for r, s in stats.items():
            w.writerow([r, *(f"{s[c]:.6g}" if isinstance(s[c], float) else s[c] for c in STAT_COLUMNS)])
    return path
