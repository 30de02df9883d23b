"""The built-in phantom: determinism, anatomy targets, joint gaps, plantar tissue, mirroring."""

import numpy as np
import pytest
from scipy import ndimage

from footfe.geometry import labels as L
from footfe.geometry.phantom import PhantomError, PhantomParams, cached_phantom, make_phantom


@pytest.fixture(scope="module")
def ph():
    return cached_phantom(PhantomParams())  # 0.5 mm


def _z(ph, k):
    return ph.affine[2, 3] + ph.affine[2, 2] * k


def test_label_table():
    assert len(L.BONES) == 30 and len(set(L.BONES)) == 30
    assert len(L.ARTICULATIONS) == 20
    groups = [a.group for a in L.ARTICULATIONS]
    assert groups.count("tarsometatarsal") == 5 and groups.count("metatarsophalangeal") == 5
    for a in L.ARTICULATIONS:
        assert a.master in L.BONES and a.slave in L.BONES


def test_deterministic_and_left_is_mirror():
    p = PhantomParams(voxel_mm=1.5)
    a, b = make_phantom(p), make_phantom(p)
    assert np.array_equal(a.labels, b.labels) and np.array_equal(a.ct, b.ct)
    assert np.allclose(a.affine, b.affine)
    left = make_phantom(PhantomParams(voxel_mm=1.5, side="left"))
    assert np.array_equal(left.labels, a.labels[:, ::-1, :])
    # world y of the left foot is the negated right one
    j = np.arange(a.labels.shape[1])
    ya = a.affine[1, 3] + 1.5 * j
    yl = left.affine[1, 3] + 1.5 * j
    assert np.allclose(yl, -ya[::-1])


def test_bad_params():
    with pytest.raises(PhantomError, match="foot_length"):
        make_phantom(PhantomParams(foot_length=50))


def test_all_30_bones_single_components(ph):
    assert ph.labels.dtype == np.uint8 and ph.ct.dtype == np.int16
    assert ph.spacing == (0.5, 0.5, 0.5)
    boxes = ndimage.find_objects(ph.labels)
    for i, name in enumerate(L.BONES, start=1):
        m = ph.labels[boxes[i - 1]] == i
        assert m.sum() > 100, name
        assert ndimage.label(m)[1] == 1, name
    assert (ph.labels == L.SOFT_TISSUE).sum() > 0 and (ph.labels == L.ACHILLES).sum() > 0


def test_dimensions(ph):
    h = 0.5
    soft = ph.labels > 0
    xs = np.flatnonzero(soft.any(axis=(1, 2)))
    length = (xs[-1] - xs[0] + 1) * h
    assert 240 <= length <= 260
    dome = ph.landmarks["talar_dome_top"][2]
    top = _z(ph, np.flatnonzero(soft.any(axis=(0, 1)))[-1])
    assert 80 <= top - dome <= 100
    # first metatarsal declination from the principal axis of its voxels
    p = np.argwhere(ph.labels == L.LABELS["metatarsal1"]).astype(float)
    p -= p.mean(axis=0)
    ax = np.linalg.svd(p, full_matrices=False)[2][0]
    decl = np.degrees(np.arcsin(abs(ax[2]) / np.linalg.norm(ax)))
    assert 18 <= decl <= 27
    t, a = ph.landmarks["calcaneal_tuberosity"], ph.landmarks["calcaneus_anterior_inferior"]
    assert np.degrees(np.arctan2(a[2] - t[2], a[0] - t[0])) == pytest.approx(20, abs=0.5)


def _ijk(ph, p):
    return np.rint((np.asarray(p) - ph.affine[:3, 3]) / 0.5).astype(int)


def _plantar_thickness(ph, point, bone):
    i, j, _ = _ijk(ph, point)
    col = ph.labels[i - 2:i + 3, j - 2:j + 3, :]
    soft_k = np.flatnonzero((col > 0).any(axis=(0, 1)))[0]
    bone_k = np.flatnonzero((col == L.LABELS[bone]).any(axis=(0, 1)))[0]
    return (bone_k - soft_k) * 0.5


def test_plantar_thickness(ph):
    assert 14 <= _plantar_thickness(ph, ph.landmarks["mth2"], "metatarsal2") <= 16
    assert 16 <= _plantar_thickness(ph, ph.landmarks["calcaneal_tuberosity"], "calcaneus") <= 18


def test_toes_stand_on_their_pulp(ph):
    """The great toe stands nearly straight (interphalangeal flexion under 10 deg) and every toe's
    pulp reaches the ground under its distal phalanx: 7-10 mm thick under the hallux's, 6.5-10.5 mm
    under the lesser toes'. Curled further (hallux IP 18 deg, lesser DIP 8-10 deg) the tips dug into
    4.5-6 mm of pulp, which the push-off crushed against the pad (stalls at TMF 2.1 and 3.8 kN)."""
    def axis(name):
        q = np.argwhere(ph.labels == L.LABELS[name]).astype(float)
        a = np.linalg.svd(q - q.mean(axis=0), full_matrices=False)[2][0]
        return a if a[0] > 0 else -a
    flexion = np.degrees(np.arccos(axis("proximal_phalanx1") @ axis("distal_phalanx1")))
    assert flexion < 10.0, flexion
    for toe, (lo, hi) in zip(range(1, 6), [(7.0, 10.0)] + [(6.5, 10.5)] * 4):
        dp = np.argwhere(ph.labels == L.LABELS[f"distal_phalanx{toe}"])
        tip_i = dp[:, 0].max()
        for i in range(tip_i - 12, tip_i - 3, 4):  # 2-6 mm behind the tip, 0.5 mm voxels
            at = dp[dp[:, 0] == i]
            j, k = at[np.argmin(at[:, 2])][1:]
            soft = np.flatnonzero(ph.labels[i, j, :k] > 0)
            assert soft.size and soft[0] * 0.5 + ph.affine[2, 3] <= 1.0, (toe, i)  # the skin is on the ground
            assert lo <= (k - soft[0]) * 0.5 <= hi, (toe, i, (k - soft[0]) * 0.5)


def test_joint_gaps_in_volume(ph):
    """Facing bone surfaces of every articulation are about 1-1.5 mm apart. Estimate: voxel-centre
    distance minus one voxel (boundary to boundary), quantised by the 0.5 mm lattice, so the bounds
    carry a lattice allowance."""
    h = 0.5
    for a in L.ARTICULATIONS:
        la, lb = a.labels
        ma, mb = ph.labels == la, ph.labels == lb
        sl = ndimage.find_objects(ma.astype(np.uint8))[0]
        sl = tuple(slice(max(0, s.start - 8), s.stop + 8) for s in sl)
        da = ndimage.distance_transform_edt(~ma[sl], sampling=h)
        mbb = mb[sl]
        surf = mbb & ~ndimage.binary_erosion(mbb)
        d = da[surf]
        d = d[d < 2.5] - h
        assert d.size > 10, a.name
        assert 0.9 <= np.median(d) <= 1.6, (a.name, np.median(d))
        assert d.min() >= 0.5, a.name      # never touching anywhere


def test_ct_values(ph):
    bone = (ph.labels >= 1) & (ph.labels <= 30)
    assert np.median(ph.ct[bone]) > 300
    assert abs(np.median(ph.ct[ph.labels == L.SOFT_TISSUE]) - 30) < 20
    assert np.median(ph.ct[ph.labels == 0]) < -900


def test_smooth_difference_rounds_the_rim_and_leaves_faces_alone():
    """A box with a sphere cut from its top face: the smooth difference (k = 2 mm) removes
    material only within ~k of the rim where the cut meets the face, never adds any, and the
    solid is the plain difference's away from it (the phantom's plafond rims, PhantomParams.plafond_rim)."""
    import numpy as np

    from footfe.geometry.sdf import Difference, RoundBox, Sphere

    base, cut = RoundBox((0.0, 0.0, 0.0), (10.0, 10.0, 5.0), 0.0), Sphere((0.0, 0.0, 5.0), 4.0)
    sharp, round_ = Difference(base, cut), Difference(base, cut, k=2.0)
    g = np.linspace(-9.0, 9.0, 37)
    x, y, z = np.meshgrid(g, g, np.linspace(-4.5, 4.5, 19), indexing="ij")
    d0, d1 = sharp.sdf(x, y, z), round_.sdf(x, y, z)
    assert (d1 >= d0 - 1e-6).all()  # material only removed
    rim = np.abs(np.hypot(x, y) - 4.0) + np.abs(z - 5.0)  # L1 distance to the rim circle (r = 4, z = 5)
    far = rim > 4.0
    assert ((d1[far] < 0) == (d0[far] < 0)).all()
    assert ((d1 >= 0) & (d0 < 0)).sum() > 0  # but some material near the rim is gone
    # at the rim itself the plain field is 0 (on the surface); rounded, the point is outside by k / 4
    assert float(round_.sdf(np.array([4.0]), np.array([0.0]), np.array([5.0]))[0]) == pytest.approx(0.5, abs=1e-6)


def test_trochlea_stays_carved_past_the_plafonds_rim(ph):
    """The talus's surface about the ankle axis (sagittal slab through it, labels) keeps the
    radius it has under the plafond for 20 deg past the plafond's posterior rim (at 44 deg): the
    talus turns ~16 deg in the mortise under the push-off. With articular_margin = 0 the carve
    ended at the rim and the surface stood half the gap proud from 48 deg on (17.8-17.95 mm
    against 17.2-17.45: 0.5 mm bins of the 0.5 mm lattice)."""
    axis = np.asarray(ph.landmarks["talar_dome_top"], float) - np.array([0.0, 0.0, 18.0])
    idx = np.argwhere(ph.labels == L.LABELS["talus"])
    X = ph.affine[:3, 3] + idx * ph.affine[0, 0]
    X = X[np.abs(X[:, 1] - axis[1]) < 2.0]
    r = np.hypot(X[:, 0] - axis[0], X[:, 2] - axis[2])
    behind = np.degrees(np.arctan2(axis[0] - X[:, 0], X[:, 2] - axis[2]))  # + posterior
    under = r[(behind > 0) & (behind < 40)].max()
    past = [r[(behind >= a) & (behind < a + 4)].max() for a in range(44, 64, 4)]
    assert max(past) <= under + 0.3, (under, past)
