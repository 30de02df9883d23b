"""Plantar soft-tissue strains under the metatarsal heads: analytic homogeneous deformations, the
region definition (column under each head's footprint, below its centre) and volume weighting."""

import numpy as np
import pytest

from footfe.anatomy.landmarks import FootFrame, Landmarks
from footfe.materials import material_from_dict
from footfe.model.model import Model, SolidBlock
from footfe.results.fields import element_fields
from footfe.results.tissue import mth_masks, mth_soft_tissue_strains, principal_strains, weighted_percentile
from footfe.verification.box import box_tets

FRAME = FootFrame(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, -1.0, 0]), np.array([0, 0, 1.0]))
HEADS = {k: (np.array([150.0 + 4 * k, -40.0 + 18 * k, 16.0]), 6.0) for k in range(1, 6)}  # centre, radius (mm)


def _sphere(c, r, n=400):
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    th = np.pi * (1 + 5**0.5) * i
    return c + r * np.column_stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)])


def _landmarks(extra_nodes):
    """Bone 'metatarsal k' = a sphere of head nodes (no shaft), MTHk = its centre."""
    pts, sets, start = [], {}, extra_nodes
    for k, (c, r) in HEADS.items():
        s = _sphere(c, r)
        pts.append(s)
        sets[f"metatarsal{k}"] = np.arange(start, start + len(s))
        start += len(s)
    return np.vstack(pts), Landmarks(FRAME, {f"MTH{k}": c for k, (c, _) in HEADS.items()}, sets)


def _tissue_model():
    """A plantar tissue slab 140..190 x -40..60 x 0..22 mm of tets, and the head spheres' nodes."""
    nodes, tets = box_tets((50.0, 100.0, 22.0), (25, 50, 11), origin=(140.0, -40.0, 0.0))
    head_pts, lm = _landmarks(len(nodes))
    return np.vstack([nodes, head_pts]), tets, lm


@pytest.mark.parametrize("stretch,rot_deg", [((1.10, 1.0, 0.80), 0.0), ((0.95, 1.02, 0.70), 25.0)])
def test_homogeneous_deformation_has_the_analytic_principal_strains(stretch, rot_deg):
    nodes, tets, lm = _tissue_model()
    a = np.radians(rot_deg)
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    F = Rz @ np.diag(stretch)
    u = nodes @ (F - np.eye(3)).T
    model = Model(nodes, [SolidBlock("SOFT_TISSUE", tets, material_from_dict({"type": "elastic", "E": 1.0, "nu": 0.3}))],
                  check_unreferenced=False)
    le = element_fields(model, u)[0].log_strain  # the run's own strain path
    e = np.sort(np.log(stretch))[::-1]  # ln of the principal stretches
    np.testing.assert_allclose(principal_strains(le), np.tile(e, (len(tets), 1)), atol=1e-12)
    stats, region = mth_soft_tissue_strains(nodes, tets, le, lm)
    for k in range(1, 6):
        s = stats[f"MTH{k}"]
        assert s["elements"] > 50
        for key, v in [("max_principal_peak", e[0]), ("max_principal_p95", e[0]), ("min_principal_min", e[2]),
                       ("min_principal_p5", e[2]), ("max_shear_peak", 0.5 * (e[0] - e[2])), ("max_shear_p95", 0.5 * (e[0] - e[2]))]:
            assert s[key] == pytest.approx(v, abs=1e-12), (k, key)
        assert (region == k).sum() == s["elements"]


def test_region_is_the_tissue_column_under_each_head():
    nodes, tets, lm = _tissue_model()
    masks = mth_masks(nodes, tets, lm)
    cen = nodes[tets].mean(axis=1)
    for k, (c, r) in HEADS.items():
        m = masks[f"MTH{k}"]
        d = np.hypot(cen[:, 0] - c[0], cen[:, 1] - c[1])
        # the hull of 400 points on the sphere is within the disc of radius r, and contains the disc of 0.97 r
        assert (d[m] <= r + 1e-9).all() and (cen[m, 2] < c[2]).all()
        assert m[(d <= 0.97 * r) & (cen[:, 2] < c[2])].all()
        # nothing beside or above the head
        assert not m[(d > r) | (cen[:, 2] >= c[2])].any()
    # the columns under neighbouring heads do not overlap here
    assert sum(m.astype(int) for m in masks.values()).max() == 1


def test_head_length_limits_the_footprint_behind_the_head():
    """Only metatarsal nodes no further than head_length behind the head centre make the footprint."""
    nodes, tets, lm = _tissue_model()
    k = 3
    c = lm[f"MTH{k}"]
    shaft = c + np.column_stack([np.linspace(-40, 0, 81), np.zeros(81), np.full(81, 2.0)])  # a shaft line behind
    nodes2 = np.vstack([nodes, shaft])
    lm.bone_nodes[f"metatarsal{k}"] = np.concatenate([lm.bone_nodes[f"metatarsal{k}"], np.arange(len(nodes), len(nodes2))])
    m12 = mth_masks(nodes2, tets, lm, head_length=12.0)[f"MTH{k}"]
    m30 = mth_masks(nodes2, tets, lm, head_length=30.0)[f"MTH{k}"]
    cen = nodes2[tets].mean(axis=1)
    assert cen[m12, 0].min() >= c[0] - 12.0 - 1e-9 and cen[m30, 0].min() < c[0] - 12.0
    assert cen[m30, 0].min() >= c[0] - 30.0 - 1e-9


def test_weighted_percentile_is_volume_weighted_and_mesh_independent():
    assert weighted_percentile([4, 1, 3, 2], [1, 1, 1, 1], 50) == 2.0  # half the weight is at or below 2
    assert weighted_percentile([4, 1, 3, 2], [1, 1, 1, 1], 51) == 3.0
    assert weighted_percentile([0, 1], [3, 1], 75) == 0.0 and weighted_percentile([0, 1], [3, 1], 76) == 1.0
    rng = np.random.default_rng(0)
    v, w = rng.normal(size=50), rng.uniform(1, 3, 50)
    # splitting every element into two halves of the same strain changes nothing
    assert weighted_percentile(np.repeat(v, 2), np.repeat(w / 2, 2), 95) == pytest.approx(weighted_percentile(v, w, 95), abs=1e-12)
    assert weighted_percentile(v, np.ones(50), 95) == pytest.approx(np.percentile(v, 95, method="inverted_cdf"), abs=1e-12)
