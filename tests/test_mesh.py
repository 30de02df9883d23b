"""Meshing the phantom at the coarse preset: conformity, joint spaces, orientation, quality, surfaces,
pad; plus small synthetic checks."""

import numpy as np
import pytest

from footfe.geometry import labels as L
from footfe.geometry.phantom import PhantomParams, cached_phantom
from footfe.mesh.pad import make_pad, pad_for_foot
from footfe.mesh.quality import quality_report, report_text, tet_quality
from footfe.mesh.surfaces import is_watertight, triangle_normals
from footfe.mesh.tetmesh import MeshError, TetMesh, carve_joint_spaces, mesh_volume, tet_volumes

pytest.importorskip("pygalmesh")


@pytest.fixture(scope="module")
def phantom():
    return cached_phantom(PhantomParams())


@pytest.fixture(scope="module")
def mesh(phantom):
    return mesh_volume(phantom.labels, phantom.affine, "coarse")


def _nodes_of(mesh, lab):
    return np.unique(mesh.tets[mesh.tet_label == lab])


def test_all_regions_meshed(mesh):
    present = set(np.unique(mesh.tet_label).tolist())
    assert set(L.BONE_LABELS) <= present
    assert L.SOFT_TISSUE in present and L.ACHILLES in present
    assert 20_000 <= mesh.n_tets <= 200_000


def test_positive_c3d4_orientation(mesh):
    v = tet_volumes(mesh.nodes, mesh.tets)
    assert (v > 0).all()
    x = mesh.nodes[mesh.tets]
    det = np.linalg.det(np.stack([x[:, 1] - x[:, 0], x[:, 2] - x[:, 0], x[:, 3] - x[:, 0]], axis=2))
    assert (det > 0).all()


def test_conforming_interfaces_and_no_node_across_joints(mesh):
    soft = set(_nodes_of(mesh, L.SOFT_TISSUE).tolist())
    bone_nodes = {}
    for lab in L.BONE_LABELS:
        nodes = _nodes_of(mesh, lab)
        bone_nodes[lab] = set(nodes.tolist())
        assert len(bone_nodes[lab] & soft) > 20, L.NAMES[lab]     # shares its interface nodes
    for a in L.ARTICULATIONS:
        la, lb = a.labels
        assert not (bone_nodes[la] & bone_nodes[lb]), a.name
    # no node is shared by any two bones at all
    all_pairs = np.concatenate([np.fromiter(s, int) for s in bone_nodes.values()])
    assert len(all_pairs) == len(np.unique(all_pairs))


def test_joint_spaces_are_empty_and_named(mesh):
    rep = quality_report(mesh)
    for a in L.ARTICULATIONS:
        g = rep["joint_gaps"][a.name]
        assert g["present"], a.name
        assert g["area_master_mm2"] > 30 and g["area_slave_mm2"] > 30, a.name
        assert 0.9 <= g["median_mm"] <= 2.0, (a.name, g)


def test_quality_thresholds(mesh):
    rep = quality_report(mesh)
    assert rep["n_inverted"] == 0
    assert rep["n_slivers"] == 0
    assert rep["n_low_radius_ratio"] == 0
    assert all(v["closed"] for v in rep["watertight"].values()), {
        k: v for k, v in rep["watertight"].items() if not v["closed"]}
    assert rep["ok"]
    txt = report_text(rep)
    assert "talocrural" in txt and "min dihedral" in txt


def test_named_surfaces(mesh):
    s = mesh.surfaces
    for name in ("skin", "plantar_skin", "cut_soft_tissue", "cut_tibia", "cut_fibula", "cut_achilles"):
        assert len(s[name]) > 0, name
    n = triangle_normals(mesh.nodes, s["plantar_skin"])
    assert (n[:, 2] < -0.5).all()
    z_top = mesh.nodes[:, 2].max()
    for name in ("cut_soft_tissue", "cut_tibia"):
        dz = np.abs(mesh.nodes[np.unique(s[name]), 2] - z_top)
        assert np.median(dz) < 0.3 and dz.max() < 2.5     # the cut plane plus its rim chamfer
    assert len(mesh.node_sets["superior_cut"]) > 50
    pairs = mesh.info["contact_pairs"]
    assert len(pairs) == 20 and all(p["master"] in s and p["slave"] in s for p in pairs)
    # skin + cut surfaces close the foot
    outer = np.concatenate([s[k] for k in ("skin", "cut_soft_tissue", "cut_achilles", "cut_tibia", "cut_fibula")])
    assert is_watertight(outer)[0]
    for name in L.BONES:
        assert is_watertight(s[f"bone__{name}"])[0], name


def test_npz_roundtrip_and_meshio(mesh, tmp_path):
    p = tmp_path / "m.npz"
    mesh.save_npz(p)
    m2 = TetMesh.load_npz(p)
    assert np.array_equal(m2.tets, mesh.tets) and set(m2.surfaces) == set(mesh.surfaces)
    mm = mesh.to_meshio()
    assert mm.cells[0].type == "tetra"


def test_pad(mesh):
    pad = pad_for_foot(mesh)
    assert (pad.volumes() > 0).all()
    plantar_z = mesh.nodes[np.unique(mesh.surfaces["plantar_skin"]), 2].min()
    top = pad.nodes[pad.node_sets["pad_top"], 2]
    bot = pad.nodes[pad.node_sets["pad_bottom"], 2]
    assert np.allclose(top, plantar_z) and np.allclose(top.max() - bot.min(), 6.8)
    assert pad.info["ground_z"] == pytest.approx(plantar_z - 6.8)
    assert (pad.tet_label == L.PAD).all()
    n = triangle_normals(pad.nodes, pad.surfaces["pad_top"])
    assert (n[:, 2] > 0.99).all()


def test_pad_volume_exact():
    pad = make_pad((0, 0, 30, 20), top_z=5.0, thickness=6.8, size=3.0)
    assert pad.volumes().sum() == pytest.approx(30 * 20 * 6.8)
    assert len(pad.surfaces["pad_top"]) == len(pad.surfaces["pad_bottom"]) == 2 * 10 * 7
    # PAD_LAYERS elements through the thickness whatever the in-plane size (more did not change the
    # push-off's peaks: see footfe.mesh.pad.PAD_LAYERS)
    assert pad.info["layers"] == 3 and len(pad.nodes) == 11 * 8 * 4
    assert make_pad((0, 0, 30, 20), top_z=5.0, thickness=6.8, size=1.0).info["layers"] == 3


def test_tet_quality_regular():
    x = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1.0]])
    t = np.array([[0, 1, 2, 3]])
    if tet_volumes(x, t)[0] < 0:
        t = t[:, [0, 2, 1, 3]]
    q = tet_quality(x, t)
    assert q["radius_ratio"][0] == pytest.approx(1.0)
    assert q["min_dihedral_deg"][0] == pytest.approx(70.5288, abs=1e-3)


def test_carve_joint_spaces_synthetic():
    vol = np.full((40, 20, 20), L.SOFT_TISSUE, np.uint8)
    vol[0, :, :] = vol[-1] = 0
    vol[5:19, 5:15, 5:15] = L.LABELS["tibia"]
    vol[22:35, 5:15, 5:15] = L.LABELS["talus"]     # 3 voxels = 1.5 mm gap at 0.5 mm
    out, counts = carve_joint_spaces(vol, (0.5, 0.5, 0.5), max_gap=2.0)
    assert counts["talocrural"] > 0
    assert (out[19:22, 6:14, 6:14] == 0).all()
    assert (out[19:22, 0:3, :] == L.SOFT_TISSUE).all()


def test_carve_joint_spaces_lines_a_recessed_articular_surface_past_its_partners_rim():
    """The talocrural cavity (Articulation.recess 7 mm) reaches past the tibia's rim over the
    talus's top (the slave's surface): the soft tissue within RECESS_LINING x max_gap (1.5 mm) of
    the talus is empty as far as the distances to the two bones add up to max_gap + h + 7 mm, and
    tissue further out stays, as does the tissue on the tibia's end face; an articulation without
    a recess (talofibular, the same blocks) ends its joint space at the rim."""
    h = 0.5
    vol = np.full((30, 80, 30), L.SOFT_TISSUE, np.uint8)
    vol[5:25, 5:25, 16:26] = L.LABELS["tibia"]      # ends at y index 25 (its rim)
    vol[5:25, 5:75, 4:13] = L.LABELS["talus"]       # 3 voxels below, reaching 25 mm further in y
    out, _ = carve_joint_spaces(vol, (h, h, h), max_gap=2.0)
    lining = out[15, :, 13]                          # the tissue voxel row on the talus's top
    empty = np.flatnonzero(lining == 0)
    assert empty.min() <= 6 and (lining[6:25] == 0).all()
    # the last empty voxel, r past the rim's voxel: 0.5 to the talus + sqrt(r^2 + 1.5^2) to the
    # tibia's rim voxel <= 2 + 0.5 + 7, so r <= 8.87 mm: 8.5 mm on the lattice
    reach = (empty.max() - 24) * h
    assert reach == 8.5, reach
    assert (out[15, 30:38, 15] == 0).all()                # 1.5 mm off the talus: lining (to the sum)
    assert (out[15, 30:45, 16] == L.SOFT_TISSUE).all()   # 2 mm off: not
    assert (out[15, 60:, 13] == L.SOFT_TISSUE).all()      # far past the rim
    assert (out[15, 25, 17:26] == L.SOFT_TISSUE).all()    # on the tibia's end face
    vol[vol == L.LABELS["tibia"]] = L.LABELS["fibula"]
    out2, _ = carve_joint_spaces(vol, (h, h, h), max_gap=2.0)
    assert (out2[15, 28:, 13] == L.SOFT_TISSUE).all()


def test_bad_affine_and_preset(phantom):
    with pytest.raises(MeshError, match="axis-aligned"):
        mesh_volume(phantom.labels, np.array([[0, 0.5, 0, 0], [0.5, 0, 0, 0], [0, 0, 0.5, 0], [0, 0, 0, 1.0]]))
    with pytest.raises(MeshError, match="unknown resolution"):
        mesh_volume(phantom.labels, phantom.affine, "ultra")


def test_smoothing_removes_voxel_terraces():
    """A voxelised ball of bone in tissue, its skin a sphere of radius r + 3: the supersampled,
    blurred labels and the smoothing must bring the bone-tissue interface's and the skin's nodes and
    facet normals onto the spheres (closed form) and keep every tet valid."""
    from dataclasses import replace

    from footfe.mesh.tetmesh import MeshPreset
    h, n, r = 0.5, 56, 8.3
    c = (n - 1) / 2 * h
    g = np.arange(n) * h - c
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    vol = np.zeros((n, n, n), np.uint8)
    vol[X ** 2 + Y ** 2 + Z ** 2 < (r + 3) ** 2] = L.SOFT_TISSUE
    vol[X ** 2 + Y ** 2 + Z ** 2 < r ** 2] = L.LABELS["talus"]
    A = np.diag([h, h, h, 1.0])
    A[:3, 3] = -c
    pr = MeshPreset("t", bone=1.5, soft=3.0, achilles=3.0, facet_size=1.2, facet_distance=0.15)
    raw = replace(pr, supersample=1, label_sigma=0.0)

    def normal_error(m, name):          # facet normal vs the sphere's, deg
        V = m.nodes[m.surfaces[name]]
        nrm = np.cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0])
        cen = V.mean(axis=1)
        cos = np.abs((nrm * cen).sum(1)) / np.linalg.norm(nrm, axis=1) / np.linalg.norm(cen, axis=1)
        return np.degrees(np.arccos(np.clip(cos, 0, 1)))

    err, bone, skin = {}, {}, {}
    for key, preset, smooth in (("raw", raw, False), ("full", pr, True)):
        m = mesh_volume(vol, A, preset, smooth=smooth)
        assert (m.volumes() > 0).all()
        assert tet_quality(m.nodes, m.tets)["min_dihedral_deg"].min() > 2.0
        p = m.nodes[np.unique(m.surfaces["bone__talus"])]
        err[key] = np.linalg.norm(p, axis=1).std()      # roughness about the best-fit sphere
        bone[key], skin[key] = normal_error(m, "bone__talus"), normal_error(m, "skin")
    # measured: radius scatter 0.105 -> 0.041 mm; bone facets 12.4 -> 1.5 deg (median), 24.9 ->
    # 5.8 deg (p90); skin 13.3 -> 1.3 deg, 25.9 -> 3.9 deg
    assert err["full"] < 0.5 * err["raw"], err
    assert np.median(bone["raw"]) > 8.0 and np.median(skin["raw"]) > 8.0
    assert np.median(bone["full"]) < 3.0 and np.percentile(bone["full"], 90) < 10.0, np.median(bone["full"])
    assert np.median(skin["full"]) < 3.0 and np.percentile(skin["full"], 90) < 8.0, np.median(skin["full"])


def test_tets_hinged_on_an_edge_are_removed_or_given_to_the_tissue_that_holds_them():
    """footfe.mesh.smooth.remove_hinged_tets: a bone tet hanging on one edge of its bone (the
    standard phantom's talocalcaneal spike) is removed with its two free nodes; a bone tet whose
    only face neighbour is soft tissue becomes tissue; a tet that shares a face with its bone, and
    every tet of a plain block, stays; no node is left unused."""
    from footfe.geometry import labels as L
    from footfe.mesh.smooth import remove_hinged_tets
    from footfe.verification.box import box_tets

    talus = L.label_of("talus")
    nodes, tets = box_tets((2.0, 2.0, 1.0), (2, 2, 1))
    lab = np.full(len(tets), talus, np.int32)
    plain = TetMesh(nodes.copy(), tets.copy(), lab.copy())
    assert remove_hinged_tets(plain) == {"relabelled": 0, "removed": 0} and len(plain.tets) == len(tets)
    # a spike on the top edge (0,0,1)-(1,0,1): two new nodes above and in front of it
    a = int(np.argmin(np.linalg.norm(nodes - [0.0, 0.0, 1.0], axis=1)))
    b = int(np.argmin(np.linalg.norm(nodes - [1.0, 0.0, 1.0], axis=1)))
    extra = np.array([[0.5, -0.5, 1.3], [0.5, 0.2, 1.6]])
    n0 = len(nodes)
    spike = np.array([[a, b, n0, n0 + 1]])
    # a tissue tet on the top face of the cell at (1..2, 1..2), and a bone tet hanging on its top edge
    top = [int(np.argmin(np.linalg.norm(nodes - p, axis=1))) for p in ([1.0, 1.0, 1.0], [2.0, 1.0, 1.0], [2.0, 2.0, 1.0])]
    tissue = np.array([[top[0], top[1], top[2], n0 + 2]])
    held = np.array([[top[1], top[2], n0 + 2, n0 + 3]])
    allnodes = np.vstack([nodes, extra, [[1.7, 1.4, 1.8], [2.3, 1.6, 2.0]]])
    T = np.vstack([tets, spike, tissue, held])
    v = tet_volumes(allnodes, T)
    T[v < 0] = T[v < 0][:, [0, 2, 1, 3]]
    labels = np.concatenate([lab, [talus, L.SOFT_TISSUE, talus]]).astype(np.int32)
    m = TetMesh(allnodes, T, labels)
    out = remove_hinged_tets(m)
    assert out == {"relabelled": 1, "removed": 1}
    assert len(m.tets) == len(tets) + 2 and len(m.nodes) == len(allnodes) - 2  # the spike's two free nodes gone
    assert (m.tet_label == L.SOFT_TISSUE).sum() == 2  # the tissue tet and the one it holds
    assert np.all(tet_volumes(m.nodes, m.tets) > 0)
    assert not np.isin(np.arange(len(m.nodes)), m.tets.ravel(), invert=True).any()  # no unused node


@pytest.mark.parametrize("dtype", [np.int32, np.int64])
def test_unique_rows_is_numpys_unique_over_rows(dtype):
    """footfe.mesh.surfaces.unique_rows (one int64 key per row) returns what np.unique(axis=0)
    does: rows, first indices, inverse and counts, also where the columns' ranges are too wide
    for one key (NumPy's own then)."""
    from footfe.mesh.surfaces import unique_rows

    rng = np.random.default_rng(3)
    for shape, hi in (((4000, 2), 300), ((6000, 3), 40), ((500, 2), 4), ((300, 3), 2**31 - 1)):
        a = rng.integers(0, hi, shape).astype(dtype)
        for kw in ({}, {"return_index": True}, {"return_inverse": True}, {"return_counts": True},
                   {"return_index": True, "return_inverse": True, "return_counts": True}):
            got, ref = unique_rows(a, **kw), np.unique(a, axis=0, **kw)
            got, ref = (got if isinstance(got, tuple) else (got,)), (ref if isinstance(ref, tuple) else (ref,))
            assert len(got) == len(ref) and got[0].dtype == a.dtype
            assert all(np.array_equal(np.ravel(g), np.ravel(r)) for g, r in zip(got, ref)), (shape, kw)
