"""The push-off model assembled on the coarse phantom: landmarks, pose, anatomy placement, loads."""

import numpy as np
import pytest

from footfe.anatomy import atlas
from footfe.anatomy.landmarks import find_landmarks, metatarsal_angle, principal_axis
from footfe.config import Config
from footfe.errors import ModelError
from footfe.geometry import labels as L
from footfe.geometry.phantom import cached_phantom
from footfe.model.checks import check_constraints
from footfe.model.model import tet_volumes

pytest.importorskip("pygalmesh")


@pytest.fixture(scope="module")
def posed():
    from footfe.mesh.tetmesh import mesh_volume
    from footfe.model.build import pose_foot
    from footfe.run import phantom_params

    cfg = Config()
    ph = cached_phantom(phantom_params(cfg))
    foot = mesh_volume(ph.labels, ph.affine, "coarse")
    x0 = foot.nodes.copy()
    info = pose_foot(foot, cfg.loading.metatarsal2_angle, cfg.loading.mtp_extension)
    return ph, foot, x0, info


@pytest.fixture(scope="module")
def foot_model(posed):
    from footfe.model.build import build_foot_model, forefoot_pad

    _, foot, _, _ = posed
    pad = forefoot_pad(foot, find_landmarks(foot), 6.8, 4.0, behind=Config().pad.behind_mth)
    return build_foot_model(foot, pad, Config()), pad


def test_the_pad_reaches_behind_mth_mm_behind_the_metatarsal_heads(posed):
    """pad.behind_mth: the pad lies under every plantar skin point from that far behind the
    rearmost metatarsal head forward, with the 8 mm margin round them; 30 mm more takes its back
    edge more than 20 mm further back on the phantom."""
    from footfe.model.build import forefoot_pad

    _, foot, _, _ = posed
    lm = find_landmarks(foot)
    mth_x = min(lm.frame.local(lm[f"MTH{k}"])[0] for k in range(1, 6))
    skin = foot.nodes[np.unique(foot.surfaces["plantar_skin"])]
    back = {}
    for behind in (35.0, 65.0):
        pad = forefoot_pad(foot, lm, 6.8, 4.0, behind=behind)
        lo, hi = pad.nodes[:, :2].min(axis=0), pad.nodes[:, :2].max(axis=0)
        band = skin[lm.frame.local(skin)[:, 0] > mth_x - behind, :2]
        assert (band >= lo + 8.0 - 1e-6).all() and (band <= hi - 8.0 + 1e-6).all(), behind
        back[behind] = lo[0]
    assert back[65.0] < back[35.0] - 20.0, back


def test_landmarks_found_on_bones_match_the_phantom(posed):
    ph, foot, x0, _ = posed
    mesh0 = type("M", (), {"nodes": x0, "surfaces": foot.surfaces})()
    lm = find_landmarks(mesh0)
    for k in range(1, 6):  # metatarsal head centres within 8 mm of the phantom's construction points
        assert np.linalg.norm(lm[f"MTH{k}"] - ph.landmarks[f"mth{k}"]) < 8.0
    lat = [lm.frame.local(lm[f"MTH{k}"])[1] for k in range(1, 6)]
    assert np.all(np.diff(lat) > 0)  # MTH1 medial ... MTH5 lateral
    assert lm.frame.local(lm["lateral_malleolus"])[1] > lm.frame.local(lm["medial_malleolus"])[1]


def test_pose_reaches_the_metatarsal_angle_without_tearing_elements(posed):
    _, foot, x0, info = posed
    # (the pose drives its own shaft angle to 25 deg exactly; metatarsal_angle's anterior is the
    # calcaneus -> metatarsal direction, 0.03-0.05 deg apart on the phantom: see pose_foot)
    assert metatarsal_angle(foot, 2) == pytest.approx(25.0, abs=0.1)
    assert info["rotation_deg"] > 1.0 and info["min_volume_ratio"] > 0.05
    assert (tet_volumes(foot.nodes, foot.tets) > 0).all()
    # by default the toes only translate (the MTP joints extend by the heel raise), the calcaneus rises
    from footfe.geometry import labels as L

    toe = np.unique(foot.tets[foot.tet_label == L.LABELS["proximal_phalanx2"]])
    d = foot.nodes[toe] - x0[toe]
    assert np.abs(d - d.mean(0)).max() < 1e-9
    assert info["toe_rotation_deg"] == 0.0 and info["mtp2_extension_deg"] > info["mtp2_extension_before_deg"] + 2.0
    calc = np.unique(foot.tets[foot.tet_label == L.LABELS["calcaneus"]])
    assert (foot.nodes[calc, 2] - x0[calc, 2]).mean() > 2.0


def test_pose_turns_the_toes_rigidly_to_a_configured_mtp_extension(posed):
    import copy

    from footfe.geometry import labels as L
    from footfe.model.build import mtp_extension, pose_foot

    _, foot, x0, info = posed
    fresh = copy.copy(foot)
    fresh.nodes = x0.copy()
    want = info["mtp2_extension_deg"] + 0.5  # a few deg more inverts the coarse mesh's thin tissue over the MTP1 dorsum
    got = pose_foot(fresh, 25.0, want)
    bones = {n: np.unique(foot.tets[foot.tet_label == L.LABELS[n]]) for n in ("metatarsal2", "proximal_phalanx2", "distal_phalanx1")}
    assert mtp_extension(fresh.nodes, bones, find_landmarks(fresh).frame.anterior) == pytest.approx(want, abs=0.05)
    assert got["mtp2_extension_deg"] == pytest.approx(want, abs=0.05) and got["toe_rotation_deg"] == pytest.approx(0.5, abs=0.1)
    assert metatarsal_angle(fresh, 2) == pytest.approx(25.0, abs=0.1)  # (see the test above)
    for toe in (bones["proximal_phalanx2"], bones["distal_phalanx1"]):
        dist = lambda x: np.linalg.norm(x[toe[:, None]] - x[toe[None, :40]], axis=2)  # noqa: E731
        assert np.abs(dist(fresh.nodes) - dist(x0)).max() < 1e-6  # rigid
    with pytest.raises(ModelError, match="inverts"):
        pose_foot(copy.copy(fresh), 25.0, want + 15.0)  # the margin is mesh-dependent (1.7 deg on one mesh, over 3.5 on another)


def test_anatomy_placed_and_loads_shared_by_pcsa(foot_model, posed):
    fm, pad = foot_model
    foot = posed[1]
    m = fm.model
    assert fm.info["ligament_elements"] >= 0.85 * atlas.n_ligament_elements()
    lig = [b for b in m.truss_blocks if b.name == "LIGAMENTS"][0].end_nodes  # (each patch's own attachment node)
    length = np.linalg.norm(m.nodes[lig[:, 1]] - m.nodes[lig[:, 0]], axis=1)
    assert length.min() >= atlas.LIGAMENT_MIN_LENGTH - 1e-9   # none just bridges a joint space
    names = [b.name for b in m.truss_blocks]
    assert [n for n in names if n.startswith("FASCIA")] == [f"FASCIA{k}" for k in range(1, 6)]
    assert sum(b.area for b in m.truss_blocks if b.name.startswith("FASCIA")) == pytest.approx(290.7)
    assert len([p for p in m.contact_pairs]) == 21  # 20 joints + foot-pad
    # cartilage as an elastic foundation of the layer's confined modulus (E 1.01 MPa, nu 0.4)
    assert m.contact_pairs[0].interaction.normal.modulus == pytest.approx(1.01 * 0.6 / (1.4 * 0.2))
    # thesis muscle forces at the thesis TMF (Table 2.3.2.2)
    forces = fm.muscle_forces(atlas.THESIS_TMF)
    assert [round(v) for v in forces.values()] == [1620, 267, 130, 81, 91, 193]
    # each muscle's load, on its own (two tendons may share a pulley node), sums to its force
    for mu in fm.muscles:
        alone = {o.name: 0.0 for o in fm.muscles if o.name != mu.name}
        f = fm.loads(atlas.THESIS_TMF, alone).vector(m.n_dof).reshape(-1, 3)
        assert np.linalg.norm(f, axis=1).sum() == pytest.approx(forces[mu.name], rel=1e-9)
    ach = fm.muscles[0]
    # the thesis's 30 proximal nodes, or the whole cut where a coarse mesh has fewer
    assert len(ach.nodes) == min(30, len(foot.node_sets["cut_achilles"])) >= 20
    assert ach.direction[2] > 0.9  # pulls up the leg
    off = fm.loads(1000.0, {"flexor hallucis longus": 0.0, "flexor digitorum longus": 0.0}).vector(m.n_dof)
    assert np.linalg.norm(off.reshape(-1, 3), axis=1).sum() == pytest.approx(1000.0 * (1 - forces["flexor hallucis longus"] / atlas.THESIS_TMF
                                                                                     - forces["flexor digitorum longus"] / atlas.THESIS_TMF))
    with pytest.raises(Exception, match="unknown muscle"):
        fm.loads(100.0, {"soleus": 0.0})
    # the pad lies under the forefoot, its top just below the lowest plantar point
    skin = np.unique(m.surfaces["PLANTAR_SKIN"].triangles)
    assert 0 < m.nodes[skin, 2].min() - m.nodes[fm.ground_nodes, 2].max() - 6.8 < 0.2
    check_constraints(m, fm.step("s", 100.0), [g for c in fm.contributions() for g in c.coupled_bodies(m)])
    # the five extrinsic tendons slide over their pulleys from a free muscle end to their insertions
    loaded = {mu.name: int(mu.nodes[0]) for mu in fm.muscles[1:]}
    assert len(loaded) == 5 and len(fm.tendons) == 8  # FDL has four slips
    for c in fm.tendons:
        end = int(c.path[0])
        assert end in loaded.values() and end >= m.n_nodes - 5  # its own node, pulled by its muscle
        assert np.isin(c.path[1:], np.concatenate(list(fm.landmarks.bone_nodes.values()))).all()
    ins = {c.name: int(c.path[-1]) for c in fm.tendons}
    bn = fm.landmarks.bone_nodes
    assert ins["FLEXOR_HALLUCIS_LONGUS"] in bn["distal_phalanx1"] and ins["PERONEUS_LONGUS"] in bn["metatarsal1"]
    assert ins["TIBIALIS_POSTERIOR"] in bn["navicular"] and ins["FLEXOR_DIGITORUM_LONGUS_4"] in bn["distal_phalanx5"]
    # the toe flexors run in their sheaths under the proximal (and middle) phalanx and insert on the
    # distal phalanx's plantar base, not its tip: no bowstring across the toe joints
    toe_paths = {"FLEXOR_HALLUCIS_LONGUS": 1, **{f"FLEXOR_DIGITORUM_LONGUS_{j}": j + 1 for j in range(1, 5)}}
    paths = {c.name: c.path for c in fm.tendons}
    for name, k in toe_paths.items():
        path = paths[name]
        assert path[-2] in bn[f"middle_phalanx{k}" if k > 1 else "proximal_phalanx1"], name
        assert np.isin(path, bn[f"proximal_phalanx{k}"]).sum() == 1
        dp = m.nodes[bn[f"distal_phalanx{k}"]]
        c, axis = principal_axis(dp)
        axis = axis if axis @ fm.landmarks.frame.anterior > 0 else -axis
        s_ins, s_dp = (m.nodes[path[-1]] - c) @ axis, (dp - c) @ axis
        assert s_ins < s_dp.min() + 0.4 * np.ptp(s_dp), name  # in the proximal 40 % of the phalanx
        assert m.nodes[path[-1]] @ fm.landmarks.frame.superior < dp.mean(0) @ fm.landmarks.frame.superior  # plantar
    # each muscle pulls with a plantarflexing moment arm about the ankle near Delp's (x 0.94: TP 8,
    # FHL 13, FDL 8, PB 10, PL 14 mm; measured on the coarse phantom 8.5, 13.8, 6.2, 8.3, 12.8 mm)
    lm, x = fm.landmarks, m.nodes
    delp = {"TIBIALIS_POSTERIOR": 8.3, "FLEXOR_HALLUCIS_LONGUS": 13.2, "FLEXOR_DIGITORUM_LONGUS_1": 7.5,
            "PERONEUS_BREVIS": 10.2, "PERONEUS_LONGUS": 13.7}
    for c in fm.tendons:
        if c.name in delp:
            pull = x[c.path[0]] - x[c.path[1]]        # the muscle pulls the tendon's first via point up
            arm = np.cross(x[c.path[1]] - lm["ankle_centre"], pull / np.linalg.norm(pull)) @ lm.frame.lateral
            assert 0.6 * delp[c.name] < abs(arm) < 1.4 * delp[c.name], (c.name, arm)
    # no soft tissue is left spanning a modelled joint with every node on its two bones
    soft = np.concatenate([b.elements for b in m.solid_blocks if b.name == "SOFT_TISSUE"])
    for a in L.ARTICULATIONS:
        on_a, on_b = np.isin(soft, bn[a.master]), np.isin(soft, bn[a.slave])
        assert not ((on_a | on_b).all(1) & on_a.any(1) & on_b.any(1)).any(), a.name


def test_achilles_bonded_to_the_calcaneus_only_and_its_tissue_channel_fixed_at_the_cut(foot_model):
    fm, _ = foot_model
    m = fm.model
    blocks = {b.name: b.elements for b in m.solid_blocks}
    ach, soft = np.unique(blocks["ACHILLES"]), np.unique(blocks["SOFT_TISSUE"])
    calc = fm.landmarks.bone_nodes["calcaneus"]
    assert fm.info["achilles_glide_nodes"] > 100
    shared = np.intersect1d(ach, soft)
    assert len(shared) and np.isin(shared, calc).all()  # tissue meets the tendon only on the bone
    assert len(np.intersect1d(ach, calc)) > 20  # the insertion holds
    # the copies sit where the tendon's surface nodes are; at the cut they are fixed, the tendon is not
    n_ends = len(fm.muscles) - 1  # the tendons' free muscle ends come after the copies
    copies = np.arange(m.n_nodes - n_ends - fm.info["achilles_glide_nodes"], m.n_nodes - n_ends)
    assert np.isin(copies, soft).all()
    assert np.isin(copies, fm.fixed_nodes).any() and not np.isin(ach, fm.fixed_nodes).any()
    top = fm.muscles[0].nodes
    assert np.isin(top, ach).all() and not np.isin(top, soft).any()


def test_region_masks_put_each_mth_region_under_its_metatarsal_head(foot_model):
    from footfe.results.plantar import REGIONS, region_masks

    fm, _ = foot_model
    m, lm = fm.model, fm.landmarks
    skin = np.unique(m.surfaces["PLANTAR_SKIN"].triangles)
    masks = region_masks(m.nodes, skin, lm)
    assert set(masks) == set(REGIONS)
    assert sum(mk.sum() for mk in masks.values()) == len(skin)  # a partition
    f = lm.frame
    lat = []
    for k in range(1, 6):
        pts = f.local(m.nodes[skin[masks[f"MTH{k}"]]])
        head = f.local(lm[f"MTH{k}"])
        assert len(pts) >= 3  # coarse preset: a few skin nodes per head
        assert np.linalg.norm(pts[:, :2].mean(0) - head[:2]) < 12.0  # under the head, in the ground plane
        assert (pts[:, 2] < head[2]).all()  # below it
        lat.append(pts[:, 1].mean())
    assert np.all(np.diff(lat) > 0)
    heel = f.local(m.nodes[skin[masks["heel_medial"] | masks["heel_lateral"]]])
    assert heel[:, 0].max() < min(f.local(lm[f"MTH{k}"])[0] for k in range(1, 6)) - 60.0


def test_region_masks_are_drawn_on_the_loaded_foot_and_the_heads_tile_the_forefoot(foot_model):
    """u moves the regions with the foot: a rigid shift of everything leaves them as they are; the
    bones slid 5 mm back over the skin (as the pad's friction holds it at push-off) take the skin now
    under them. Between and beside the head footprints no forefoot skin is left to the midfoot."""
    from footfe.results.plantar import REGIONS, head_centres, region_masks

    fm, _ = foot_model
    m, lm = fm.model, fm.landmarks
    f = lm.frame
    skin = np.unique(m.surfaces["PLANTAR_SKIN"].triangles)
    ref = region_masks(m.nodes, skin, lm)
    shift = np.tile(7.0 * f.anterior - 3.0 * f.lateral, (m.n_nodes, 1))
    moved = region_masks(m.nodes, skin, lm, u=shift)
    assert all((moved[r] == ref[r]).all() for r in REGIONS)
    bones = np.zeros(m.n_nodes, bool)  # the bones' surface nodes: all the masks read of the bones
    bones[np.concatenate(list(lm.bone_nodes.values()))] = True
    back = np.where(bones[:, None], -5.0 * f.anterior, 0.0)
    slid = region_masks(m.nodes, skin, lm, u=back)
    centres = head_centres(m.nodes, lm, back)
    assert np.allclose(centres, np.array([lm[f"MTH{k}"] for k in range(1, 6)]) - 5.0 * f.anterior)
    for k in range(1, 6):
        pts = f.local(m.nodes[skin[slid[f"MTH{k}"]]])[:, :2]
        c_ref, c_new = f.local(lm[f"MTH{k}"])[:2], f.local(centres[k - 1])[:2]
        # the region follows its head: 5 mm back, give or take a node spacing
        shift_k = pts.mean(0)[0] - f.local(m.nodes[skin[ref[f"MTH{k}"]]])[:, :2].mean(0)[0]
        assert -8.0 < shift_k < -2.0, (k, shift_k)
        assert np.linalg.norm(pts.mean(0) - c_new) < np.linalg.norm(pts.mean(0) - c_ref) + 1e-9
    # the tiling: midfoot skin lies more than 12 mm behind its nearest head
    loc = f.local(m.nodes[skin])[:, :2]
    heads = f.local(head_centres(m.nodes, lm))[:, :2]
    mid = loc[ref["midfoot"]]
    nearest = np.linalg.norm(mid[:, None] - heads[None], axis=2).argmin(1)
    assert (mid[:, 0] < heads[nearest, 0] - 12.0 + 1e-9).all()


def test_tissue_between_unmodelled_joints_is_cartilage(foot_model):
    """The interphalangeal, intercuneiform and intermetatarsal layers are a cartilage continuum
    (thesis Table 2.2.2.1: E 1.01 MPa, nu 0.4), not plantar fat; no cartilage tet lies in an
    articulation's gap (the contact pair carries that)."""
    fm, _ = foot_model
    m, bn = fm.model, fm.landmarks.bone_nodes
    cart = next(b for b in m.solid_blocks if b.name == "CARTILAGE")
    mat = cart.material
    K0, mu0 = 2.0 / mat.D[0], sum(mat.mu)
    assert 9 * K0 * mu0 / (3 * K0 + mu0) == pytest.approx(1.01, rel=1e-9)       # small-strain E
    assert (3 * K0 - 2 * mu0) / (2 * (3 * K0 + mu0)) == pytest.approx(0.4, rel=1e-9)  # and nu
    # compressed to 50 % and 30 % of its thickness it still stiffens (2nd PK S_xx, Voigt order)
    s50, s30 = (float(mat.stress_tangent(np.diag([lam, 1.0, 1.0])[None])[0][0, 0]) for lam in (0.5, 0.3))
    assert s30 < s50 < -0.9
    x = m.nodes
    near = lambda bone: np.isin(cart.elements, bn[bone]).any(axis=1)  # noqa: E731
    for toe in ("1", "2", "5"):  # the hallux's and two lesser toes' interphalangeal layers
        prox = f"proximal_phalanx{toe}"
        dist = "distal_phalanx1" if toe == "1" else f"middle_phalanx{toe}"
        assert (near(prox) & near(dist)).sum() >= 3, toe
    assert (near("intermediate_cuneiform") & near("lateral_cuneiform")).sum() >= 10
    assert (near("medial_cuneiform") & near("metatarsal2")).sum() >= 10   # the Lisfranc joint
    for a in L.ARTICULATIONS:  # none bridging a modelled joint: every node on its two bones
        on_a, on_b = np.isin(cart.elements, bn[a.master]), np.isin(cart.elements, bn[a.slave])
        assert not ((on_a | on_b).all(1) & on_a.any(1) & on_b.any(1)).any(), a.name
    assert (tet_volumes(x, cart.elements) > 0).all()


def test_interphalangeal_joints_get_collaterals_and_a_plantar_plate(foot_model, posed):
    """Each of the nine interphalangeal joints (hallux IP, lesser PIP and DIP) is crossed by a
    medial and a lateral collateral and a plantar plate: on its two phalanges, at the joint (each
    attachment within IP_REACH of the other phalanx), 6 mm or more long, on its own side of the
    joint. Off by the config, the model has the thesis's 134 elements."""
    from footfe.model.build import build_foot_model

    fm, pad = foot_model
    m, lm = fm.model, fm.landmarks
    assert len(atlas.INTERPHALANGEAL_LIGAMENTS) == 27 and atlas.n_ligament_elements(True) == 161
    lig = next(t for t in m.truss_blocks if t.name == "LIGAMENTS").end_nodes
    x = m.nodes
    for spec in atlas.INTERPHALANGEAL_LIGAMENTS:
        e = lig[fm.cables[spec.name]]
        assert len(e) == 1, spec.name
        a, b = e[0]
        A, B = lm.bone_nodes[spec.bone_a], lm.bone_nodes[spec.bone_b]
        assert a in A and b in B, spec.name
        assert np.linalg.norm(x[B] - x[a], axis=1).min() <= atlas.IP_REACH + 2.0, spec.name  # at the joint
        assert np.linalg.norm(x[A] - x[b], axis=1).min() <= atlas.IP_REACH + 2.0, spec.name
        assert atlas.LIGAMENT_MIN_LENGTH - 1e-9 <= np.linalg.norm(x[b] - x[a]) <= 12.0, spec.name
    for k, joints in ((1, ["IP1"]), *((k, [f"PIP{k}", f"DIP{k}"]) for k in range(2, 6))):
        for j in joints:
            mid = {side: lm.frame.local(x[lig[fm.cables[f"{side} {j}"]][0]].mean(axis=0))
                   for side in ("medial collateral", "lateral collateral", "plantar plate")}
            assert mid["medial collateral"][1] < mid["lateral collateral"][1], j  # y: medial -> lateral
            assert mid["plantar plate"][2] < max(mid["medial collateral"][2], mid["lateral collateral"][2]), j
    cfg = Config()
    cfg.loading.interphalangeal_ligaments = False
    thesis = build_foot_model(posed[1], pad, cfg)
    assert thesis.info["ligament_elements"] == fm.info["ligament_elements"] - 27
    assert not any(name in thesis.cables for name in (s.name for s in atlas.INTERPHALANGEAL_LIGAMENTS))


def test_ankle_ligaments_arise_from_the_malleoli(foot_model):
    """The deltoid's parts start on the medial malleolus, the lateral collaterals on the lateral
    one, near the ankle's axis (so plantarflexion barely stretches them), at least 6 mm long."""
    fm, _ = foot_model
    m, lm = fm.model, fm.landmarks
    lig = next(t for t in m.truss_blocks if t.name == "LIGAMENTS")
    for spec in atlas.LIGAMENTS:
        if spec.region != "ankle":
            continue
        assert spec.origin in ("medial_malleolus", "lateral_malleolus"), spec.name
        e = lig.end_nodes[fm.cables[spec.name]]
        assert len(e) == spec.bundles, spec.name
        assert np.isin(e[:, 0], lm.bone_nodes[spec.bone_a]).all() and np.isin(e[:, 1], lm.bone_nodes[spec.bone_b]).all()
        assert (np.linalg.norm(m.nodes[e[:, 0]] - lm[spec.origin], axis=1) <= atlas.ORIGIN_RADIUS + 1e-9).all(), spec.name
        assert (np.linalg.norm(m.nodes[e[:, 1]] - m.nodes[e[:, 0]], axis=1) >= atlas.LIGAMENT_MIN_LENGTH - 1e-9).all()


def test_ligaments_fascia_and_tendons_bear_on_patches_of_their_bones(foot_model, posed):
    """loading.attachment_footprint 1: each ligament truss and fascia band end is a patch of its
    bone's surface nodes within sqrt(A / pi) of its attachment node (at least 3 nodes; none of a
    joint's articular surface but the attachment node itself), uniform
    weights summing to 1 at each end; the tendons' via points and insertions likewise (2.0 mm).
    At 0 (the default) the trusses are 2-node and the tendons bear on single nodes."""
    from footfe.model.build import PATCH_MIN_NODES, build_foot_model

    point, pad = foot_model  # the default: single nodes
    cfg = Config()
    cfg.loading.attachment_footprint = 1.0
    fm = build_foot_model(posed[1], pad, cfg)
    m, lm = fm.model, fm.landmarks
    bone_of = {int(n): b for b in L.BONES for n in lm.bone_nodes[b]}
    articular = np.unique(np.concatenate([np.asarray(v).ravel() for k, v in posed[1].surfaces.items()
                                          if any(k.startswith(f"{a.name}__") for a in L.ARTICULATIONS)]))
    assert len(articular) > 500
    x = m.nodes
    sizes = []
    for t in m.truss_blocks:
        radius = np.sqrt(t.area / np.pi)
        assert t.weights is not None, t.name
        for el, w in zip(t.elements, t.weights):
            for end in (w < 0, w > 0):
                nodes = el[end]
                sizes.append(len(nodes))
                assert np.allclose(np.abs(w[end]), 1.0 / len(nodes)), t.name
                assert len({bone_of[int(n)] for n in nodes}) == 1, t.name
                d = np.linalg.norm(x[nodes] - x[nodes[0]], axis=1)
                assert len(nodes) == PATCH_MIN_NODES or d.max() <= radius + 1e-9, t.name
                # every surface node of that bone within the disc is in the patch, but those of its
                # articular surfaces (ligaments attach beside the cartilage)
                bone = lm.bone_nodes[bone_of[int(nodes[0])]]
                inside = bone[np.linalg.norm(x[bone] - x[nodes[0]], axis=1) <= radius]
                assert np.isin(inside[~np.isin(inside, articular)], nodes).all(), t.name
                assert not np.isin(nodes[1:], articular).any(), t.name
    assert min(sizes) >= PATCH_MIN_NODES and np.median(sizes) >= 3
    assert len(fm.tendon_patches) >= 15
    for node, (nodes, w) in fm.tendon_patches.items():
        assert nodes[0] == node and np.isclose(w.sum(), 1.0) and len({bone_of[int(n)] for n in nodes}) == 1
        assert not np.isin(nodes[1:], articular).any()
        assert len(nodes) == PATCH_MIN_NODES or np.linalg.norm(x[nodes] - x[node], axis=1).max() <= np.sqrt(atlas.TENDON_AREA / np.pi) + 1e-9
    assert all(t.weights is None and t.elements.shape[1] == 2 for t in point.model.truss_blocks) and not point.tendon_patches
    np.testing.assert_array_equal(point.model.truss_blocks[0].elements, m.truss_blocks[0].end_nodes)
