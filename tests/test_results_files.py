"""ParaView files (VTU fields, field data, PVD collections), the load-history frames and provenance."""

import hashlib
import json
import sys
import xml.etree.ElementTree as ET
from types import SimpleNamespace

import meshio
import numpy as np
import pytest
import scipy

from footfe.materials import material_from_dict
from footfe.model.model import Model, SolidBlock
from footfe.results.fields import read_field_data, write_pvd, write_vtu
from footfe.verification.box import box_tets


def _model():
    nodes, tets = box_tets((2.0, 1.0, 1.0), (4, 2, 2))
    return Model(nodes, [SolidBlock("SOFT_TISSUE", tets, material_from_dict({"type": "elastic", "E": 1.0, "nu": 0.3}))])


def test_vtu_has_principal_strains_extra_cell_data_and_field_data(tmp_path):
    model = _model()
    lam = np.array([1.2, 0.9, 0.75])
    u = model.nodes * (lam - 1)
    region = np.arange(len(model.solid_blocks[0].elements)) % 3
    path = write_vtu(model, u, np.zeros_like(u), tmp_path / "r.vtu", extra_cell_data={"UNDER_MTH": {"SOFT_TISSUE": region}},
                     field_data={"TMF_N": 2382.5, "GRF_Z_N": 623.1}, extra_point_data={"CPRESS": np.full(len(u), 0.25)})
    m = meshio.read(path)
    np.testing.assert_allclose(m.cell_data["LE_MAX_PRINCIPAL"][0], np.log(1.2), atol=1e-12)
    np.testing.assert_allclose(m.cell_data["LE_MIN_PRINCIPAL"][0], np.log(0.75), atol=1e-12)
    np.testing.assert_allclose(m.cell_data["LE_MAX_SHEAR"][0], 0.5 * np.log(1.2 / 0.75), atol=1e-12)
    assert (m.cell_data["UNDER_MTH"][0] == region).all()
    assert read_field_data(path) == {"TMF_N": 2382.5, "GRF_Z_N": 623.1}
    assert (m.point_data["CPRESS"] == 0.25).all()
    # a light frame: mesh and point data only
    light = write_vtu(model, u, np.zeros_like(u), tmp_path / "l.vtu", cell_fields=False, extra_point_data={"CPRESS": np.ones(len(u))})
    ml = meshio.read(light)
    assert set(ml.cell_data) == {"ELEMENT_LABEL"} and (ml.point_data["CPRESS"] == 1).all()


def test_pvd_collection_is_valid_xml_with_relative_files(tmp_path):
    (tmp_path / "case" / "history").mkdir(parents=True)
    files = [tmp_path / "case" / "history" / f"trial_{k:02d}.vtu" for k in (1, 2)]
    pvd = write_pvd(tmp_path / "case" / "history.pvd",
                    [{"file": f, "timestep": k + 1, "name": f'trial {k + 1} "<&>"'} for k, f in enumerate(files)])
    root = ET.parse(pvd).getroot()
    assert root.tag == "VTKFile" and root.get("type") == "Collection"
    ds = root.find("Collection").findall("DataSet")
    assert [d.get("file") for d in ds] == ["history/trial_01.vtu", "history/trial_02.vtu"]
    assert [float(d.get("timestep")) for d in ds] == [1.0, 2.0] and ds[0].get("name") == 'trial 1 "<&>"'
    top = write_pvd(tmp_path / "results.pvd", [{"file": files[0], "part": 3, "name": "baseline"}])
    d = ET.parse(top).getroot().find("Collection/DataSet")
    assert d.get("file") == "case/history/trial_01.vtu" and d.get("part") == "3" and float(d.get("timestep")) == 0.0


def test_history_frames_and_pvd(tmp_path):
    from footfe.run import write_history

    model = _model()
    fm = SimpleNamespace(model=model, landmarks=None)
    u = model.nodes * 0.01
    trials = [{"tmf": t, "grf_z": 0.26 * t, "u": u * t / 100, "rf": np.zeros_like(u), "contact": {"CPRESS": np.full(len(u), t)}}
              for t in (100.0, 180.0, 150.0)]
    info = write_history(fm, tmp_path, trials, "point")
    assert [f["tmf_N"] for f in info["history_frames"]] == [100.0, 180.0, 150.0] and info["history"] == "history.pvd"
    ds = ET.parse(tmp_path / "history.pvd").getroot().findall("Collection/DataSet")
    assert [float(d.get("timestep")) for d in ds] == [1.0, 2.0, 3.0]  # the load order, not the (non-monotonic) TMF
    for k, d in enumerate(ds, start=1):
        f = tmp_path / d.get("file")
        assert read_field_data(f) == {"TMF_N": trials[k - 1]["tmf"], "GRF_Z_N": trials[k - 1]["grf_z"], "TRIAL": float(k)}
        np.testing.assert_allclose(meshio.read(f).point_data["U"], trials[k - 1]["u"])
    # a rerun replaces the frames; 'none' removes them
    write_history(fm, tmp_path, trials[:1], "point")
    assert len(list((tmp_path / "history").glob("*.vtu"))) == 1
    assert write_history(fm, tmp_path, trials, "none")["history"] is None and not (tmp_path / "history.pvd").exists()


def test_sha256_and_provenance(tmp_path):
    from footfe.config import Config
    from footfe.run import provenance, sha256_of

    f = tmp_path / "scan.nii"
    f.write_bytes(b"\x00\x01voxels" * 1000)
    assert sha256_of(f) == hashlib.sha256(f.read_bytes()).hexdigest() and sha256_of(None) is None
    d = tmp_path / "dicom"
    d.mkdir()
    (d / "a.dcm").write_bytes(b"1")
    (d / "b.dcm").write_bytes(b"2")
    h1 = sha256_of(d)
    (d / "b.dcm").rename(d / "c.dcm")
    assert sha256_of(d) != h1  # names count, not only contents
    out = tmp_path / "out"
    (out / "mesh").mkdir(parents=True)
    (out / "mesh" / "foot.npz").write_bytes(b"mesh")
    cfg = Config(scan=f)
    text = "resolution: coarse\n"
    p = provenance(cfg, out, text, {"baseline": {"solver_statistics": {"increments": 7, "cutbacks": 1}}})
    assert p["config_sha256"] == hashlib.sha256(text.encode()).hexdigest()
    assert p["inputs"]["scan_sha256"] == sha256_of(f) and p["inputs"]["measured_pressure"] is None
    assert p["mesh_sha256"] == {"mesh/foot.npz": hashlib.sha256(b"mesh").hexdigest()}
    assert p["packages"]["numpy"] == np.__version__ and p["packages"]["scipy"] == scipy.__version__
    assert p["python"] == sys.version.split()[0] and p["solver"]["baseline"]["cutbacks"] == 1
    json.dumps(p)  # JSON-ready


def test_winding_number_is_the_solid_angle_a_closed_box_subtends_over_4_pi():
    """Exact values of the generalised winding number (Jacobson et al. 2013) for a closed box: 1
    inside, 0 outside, 1/2 on a face, 1/4 on an edge, 1/8 at a corner; chunked passes (on the
    thread pool) agree with one."""
    from footfe.results.contact import closed_boundary, winding_number
    from footfe.verification.box import box_tets

    nodes, tets = box_tets((2.0, 3.0, 4.0), (2, 3, 2))
    tri = closed_boundary(tets)
    p = np.array([[1.0, 1.5, 2.0], [5.0, 1.0, 1.0], [1.0, 1.5, 0.0], [0.0, 0.0, 2.0], [0.0, 0.0, 0.0]])
    w = winding_number(p, nodes, tri)
    assert w == pytest.approx([1.0, 0.0, 0.5, 0.25, 0.125], abs=1e-12)
    np.testing.assert_allclose(winding_number(p, nodes, tri, chunk=2), w, rtol=0, atol=1e-15)


def test_bone_overlap_finds_either_bone_inside_the_other_to_its_depth():
    """Two boxes, B's end pushed 0.5 mm into A's face (B narrower, so A's face is the nearest A
    boundary to every B node inside A): B's end nodes are inside A at 0.5 mm, and A's face nodes
    over B's section inside B at 0.5 mm (the master-into-slave overlap that node-to-surface
    contact does not see); apart, nothing overlaps."""
    from footfe.results.contact import bone_overlap
    from footfe.verification.box import box_tets

    na, ta = box_tets((10.0, 10.0, 10.0), (4, 4, 4))
    nb, tb = box_tets((10.0, 6.0, 6.0), (4, 3, 3), origin=(9.5, 2.0, 2.0))
    x = np.vstack([na, nb])
    tets = {"a": ta, "b": tb + len(na)}
    r = bone_overlap(x, tets, [("AB", "a", "b")])["AB"]
    assert r["max_overlap_mm"] == pytest.approx(0.5, abs=1e-9)
    # inside A: B's 4 x 4 end nodes (y, z in 2..8 every 2 mm); inside B: A's face nodes at y, z = 5
    # (A's grid is every 2.5 mm: 2.5, 5, 7.5 fall within B's 2..8 section)
    assert r["nodes_inside"] == 16 + 9
    apart = x.copy()
    apart[len(na):, 0] += 1.0
    assert bone_overlap(apart, tets, [("AB", "a", "b")])["AB"] == {"max_overlap_mm": 0.0, "nodes_inside": 0,
                                                                  "deepest_bone": None}
