"""Joint motion per bone: rigid fits recover exact synthetic rigid motions (single and chained), the
residual measures the non-rigid part, and the anatomical angles have the documented signs on both feet."""

import numpy as np
import pytest

from footfe.anatomy.landmarks import FootFrame
from footfe.geometry import labels as L
from footfe.results.motion import PROXIMAL, fit_rigid_motions, joint_motion, write_joint_motion_csv

RIGHT = FootFrame(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, -1.0, 0]), np.array([0, 0, 1.0]))
LEFT = FootFrame(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0]))


def rodrigues(axis, deg):
    """Rotation matrix by Rodrigues' formula (independent of scipy)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    t = np.radians(deg)
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


def test_kabsch_recovers_many_rigid_motions_at_once():
    rng = np.random.default_rng(1)
    k = 7
    sizes = rng.integers(3, 200, k)
    g = np.repeat(np.arange(k), sizes)
    X = rng.normal(size=(len(g), 3)) * 20 + rng.normal(size=(k, 3))[g] * 100
    Rs = np.stack([rodrigues(rng.normal(size=3), a) for a in [0.0, 1e-4, 3.0, 45.0, 120.0, 179.0, 90.0]])
    ts = rng.normal(size=(k, 3)) * 30
    x = np.einsum("nij,nj->ni", Rs[g], X) + ts[g]
    R, t, rms, rmax, n = fit_rigid_motions(X, x, g)
    np.testing.assert_allclose(R, Rs, atol=1e-9)
    np.testing.assert_allclose(t, ts, atol=1e-9 * 100)
    assert rms.max() <= 1e-9 and rmax.max() <= 1e-9
    assert (n == sizes).all()
    # a reflected point set is not a rotation: the fit stays proper (det +1)
    assert np.allclose(np.linalg.det(fit_rigid_motions(X, X * np.array([1, 1, -1]), g)[0]), 1.0)


def test_residual_is_the_non_rigid_part():
    """A pure stretch about the centroid of a symmetric point set: the best rigid motion is the identity and
    the residual rms is exactly rms |(U - I) dX|."""
    c = np.array([10.0, -5.0, 3.0])
    grid = np.stack(np.meshgrid(*[np.linspace(-4, 4, 5)] * 3, indexing="ij"), -1).reshape(-1, 3)
    X = c + grid * np.array([3.0, 1.0, 0.5])
    U = np.diag([1.02, 0.99, 1.0])
    x = c + (X - c) @ U.T
    R, _, rms, rmax, _ = fit_rigid_motions(X, x, np.zeros(len(X), int))
    np.testing.assert_allclose(R[0], np.eye(3), atol=1e-12)
    expect = np.sqrt(np.mean(np.sum(((X - c) @ (U - np.eye(3)).T) ** 2, axis=1)))
    assert rms[0] == pytest.approx(expect, rel=1e-12)
    assert rmax[0] == pytest.approx(np.linalg.norm((np.array([4 * 3.0, 4.0, 2.0])) * [0.02, -0.01, 0]), rel=1e-12)


def test_degenerate_groups_give_nan():
    X = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0], [1, 0, 0], [2, 0, 0]], float)
    R, t, *_ = fit_rigid_motions(X, X, np.array([0, 0, 1, 1, 1]))
    assert np.isnan(R).all() and np.isnan(t).all()  # 2 points; 3 collinear points


def _bones(rng):
    """Point clouds for the 30 bones (names of footfe.geometry.labels), laid out along a foot."""
    nodes, sets, start = [], {}, 0
    for i, b in enumerate(L.BONES):
        n = int(rng.integers(20, 60))
        nodes.append(rng.normal(size=(n, 3)) * [8, 4, 3] + [8.0 * i, 2.0 * (i % 5), 10.0])
        sets[b] = np.arange(start, start + n)
        start += n
    return np.vstack(nodes), sets


@pytest.mark.parametrize("frame", [RIGHT, LEFT], ids=["right", "left"])
def test_chain_of_two_motions_gives_the_relative_motion(frame):
    rng = np.random.default_rng(2)
    X, sets = _bones(rng)
    u = np.zeros_like(X)
    # parent: metatarsal2 moves by A; child: proximal_phalanx2 by A after B (B relative to the parent):
    # B = 12 deg of dorsiflexion about an axis through the MTP joint, plus a 0.5 mm slide
    RA, tA = rodrigues([0.3, 1.0, -0.2], 7.0), np.array([1.5, -2.0, 0.7])
    mtp = X[sets["metatarsal2"]].mean(0) + [6.0, 0, 0]
    # the axis that lifts the distal end (anterior point) of the phalanx: lateral x anterior direction check below
    axis_B = np.cross(frame.anterior, frame.superior)  # rotating +deg about it moves +anterior towards +superior
    RB = rodrigues(axis_B, 12.0)
    tB = mtp - RB @ mtp + [0.5, 0, 0]
    par, ch = sets["metatarsal2"], sets["proximal_phalanx2"]
    u[par] = X[par] @ RA.T + tA - X[par]
    xb = X[ch] @ RB.T + tB
    u[ch] = xb @ RA.T + tA - X[ch]
    jm = joint_motion(X, u, sets, frame)
    rel = jm["proximal_phalanx2"]["relative"]
    assert jm["proximal_phalanx2"]["proximal"] == "metatarsal2"
    # independent: B's angle is 12 deg about +-lateral; the sign is dorsiflexion (distal end up)
    tip = X[ch].mean(0) + 10 * frame.anterior
    assert ((RB @ tip + tB) - tip) @ frame.superior > 0  # B lifts the distal end
    assert rel["rotation_deg"]["angle"] == pytest.approx(12.0, abs=1e-9)
    assert rel["rotation_deg"]["dorsiflexion"] == pytest.approx(12.0, abs=1e-9)
    assert abs(rel["rotation_deg"]["inversion"]) <= 1e-9 and abs(rel["rotation_deg"]["adduction"]) <= 1e-9
    ax = np.asarray(rel["rotation_deg"]["axis"])  # +-lateral: (0, +-1, 0) along (anterior, lateral, superior)
    np.testing.assert_allclose(np.abs(ax), [0, 1, 0], atol=1e-9)
    dc = (X[ch] @ RB.T + tB).mean(0) - X[ch].mean(0)  # B's centroid displacement
    np.testing.assert_allclose([rel["translation_mm"][k] for k in ("anterior", "lateral", "superior")],
                               [dc @ frame.anterior, dc @ frame.lateral, dc @ frame.superior], atol=1e-9)
    # absolute motion of the parent: A (angle, centroid displacement)
    p = jm["metatarsal2"]
    assert p["rotation_deg"]["angle"] == pytest.approx(7.0, abs=1e-9)
    dA = (X[par] @ RA.T + tA).mean(0) - X[par].mean(0)
    assert p["translation_mm"]["magnitude"] == pytest.approx(np.linalg.norm(dA), abs=1e-9)
    assert p["residual_rms_mm"] <= 1e-9 and jm["proximal_phalanx2"]["residual_rms_mm"] <= 1e-9
    # bones that did not move: zero motion, relative to a moving parent the inverse of A
    assert jm["tibia"]["relative"] is None and jm["tibia"]["rotation_deg"]["angle"] <= 1e-9
    # middle_phalanx2 did not move, its parent moved by A after B: relative rotation (RA RB)^T
    expect = np.degrees(np.arccos((np.trace(RA @ RB) - 1) / 2))
    assert jm["middle_phalanx2"]["relative"]["rotation_deg"]["angle"] == pytest.approx(expect, abs=1e-9)


def test_signs_of_inversion_and_adduction_on_both_feet():
    """Inversion: the lateral border goes down; adduction: the distal end goes medially (both feet)."""
    for frame in (RIGHT, LEFT):
        rng = np.random.default_rng(4)
        X, sets = _bones(rng)
        b = sets["calcaneus"]
        c = X[b].mean(0)
        for name, axis, check in [
            ("inversion", frame.anterior, lambda d, c=c, f=frame: (d(c + 10 * f.lateral) @ f.superior) < 0),
            ("adduction", frame.superior, lambda d, c=c, f=frame: (d(c + 10 * f.anterior) @ f.lateral) < 0),
        ]:
            for sign in (1.0, -1.0):
                R = rodrigues(axis, sign * 5.0)
                u = np.zeros_like(X)
                u[b] = (X[b] - c) @ R.T + c - X[b]
                jm = joint_motion(X, u, sets, frame)
                ang = jm["calcaneus"]["rotation_deg"][name]
                assert abs(ang) == pytest.approx(5.0, abs=1e-9)

                def disp(p, R=R, c=c):
                    return R @ (p - c) + c - p
                assert (ang > 0) == bool(check(disp)), (name, sign, frame.lateral)


def test_proximal_table_and_csv(tmp_path):
    assert set(PROXIMAL) == set(L.BONES) and PROXIMAL["tibia"] is None
    # the two bones of every modelled proximal-distal articulation are neighbours in the table (its
    # slave is the convex bone, which is the proximal one at the talonavicular, naviculocuneiform
    # and MTP joints), and the table is a tree
    # (the subtalar, talofibular, cuneocuboid and intercuneiform pairs are not proximal-distal chains)
    chain = [a for a in L.ARTICULATIONS if a.group in ("tarsometatarsal", "metatarsophalangeal")
             or a.name in ("talocrural", "talonavicular", "calcaneocuboid") or a.name.startswith("naviculocuneiform")]
    assert len(chain) == 16
    for a in chain:
        assert PROXIMAL[a.slave] == a.master or PROXIMAL[a.master] == a.slave, a.name
    for b in L.BONES:
        seen, p = set(), b
        while p is not None:
            assert p not in seen
            seen.add(p)
            p = PROXIMAL[p]
        assert "tibia" in seen
    rng = np.random.default_rng(5)
    X, sets = _bones(rng)
    jm = joint_motion(X, np.zeros_like(X), sets, RIGHT)
    path = write_joint_motion_csv(jm, tmp_path / "joint_motion.csv")
    rows = path.read_text().splitlines()
    assert len(rows) == 31 and rows[0].startswith("bone,proximal,nodes,residual_rms_mm")
    assert rows[1].startswith("tibia,,")
