"""`footfe run` end to end on the coarse phantom at a small target force (the full 623.1 N case is a
benchmark, not a test): every stage runs, the outputs are consistent, resume skips finished cases."""

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from footfe.cli import app
from footfe.run import format_case_table

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

pytest.importorskip("pygalmesh")

CASE = """
loading:
  target_grf: 2.0
  grf_tolerance: 0.15
  initial_tmf: 20.0
  max_trials: 3
  cases:
    - name: baseline
solver:
  initial_increment: 0.25
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    (d / "case.yaml").write_text(CASE)
    r = CliRunner().invoke(app, ["run", str(d / "case.yaml"), "-o", str(d / "out")])
    assert r.exit_code == 0, r.output[-3000:]
    (d / "out" / "run.log").write_text(r.output)
    return d / "out"


def test_run_writes_a_consistent_results_folder(run_dir):
    total = json.loads((run_dir / "summary.json").read_text())
    assert total["converged"]
    s = json.loads((run_dir / "baseline" / "summary.json").read_text())
    assert abs(s["grf_N"]["vertical"] - 2.0) <= 0.15 * 2.0
    from footfe.solver.linalg import available_backends

    used = s["solver_statistics"]["linear_solver_used"]  # what 'auto' picked: the first installed backend
    assert used.split("-")[0].split("+")[0] == available_backends()[0], used
    for f in ("results.vtu", "contact.csv", "plantar.csv", "sensor_grid.csv", "pressure.png", "nodal.csv", "state.npz",
              "joint_motion.csv", "soft_tissue_strain.csv", "results.pvd", "history.pvd"):
        assert (run_dir / "baseline" / f).exists(), f
    assert (run_dir / "results.pvd").exists()
    prov = total["provenance"]
    assert len(prov["config_sha256"]) == 64 and prov["footfe_version"]
    # the simulated platform grid carries the foot-pad contact force
    # every articulation's bone overlap is reported, and on this nearly unloaded foot (2 N) none overlaps
    from footfe.geometry.labels import ARTICULATIONS

    assert set(s["bone_overlap"]) == {a.name.upper() for a in ARTICULATIONS}
    assert max(v["max_overlap_mm"] for v in s["bone_overlap"].values()) <= 0.1, s["bone_overlap"]
    pad = next(p for p in s["contact_pairs"] if p["pair"] == "FOOT_PAD")
    grid = np.loadtxt(run_dir / "baseline" / "sensor_grid.csv", delimiter=",", comments="#")
    assert grid.sum() * 25.0 / 1e3 == pytest.approx(pad["normal_force_N"], rel=0.01)
    # plantar totals: the centre of pressure lies under the forefoot (the pad's footprint)
    pt = s["plantar_totals"]
    assert pt["contact_area_mm2"] > 0 and pt["normal_force_N"] == pytest.approx(pad["normal_force_N"], rel=1e-6)
    plantar = np.genfromtxt(run_dir / "baseline" / "plantar.csv", delimiter=",", names=True, dtype=None, encoding=None)
    x = plantar["x_anterior_mm"][plantar["cpress_kPa"] > 0]
    assert x.min() - 1e-6 <= pt["centre_of_pressure_mm"][0] <= x.max() + 1e-6
    # von Mises for every bone, and every named ligament's force (tension only)
    assert len(s["von_mises_bones"]) == 30 and s["von_mises_metatarsals"]["metatarsal2"] == s["von_mises_bones"]["metatarsal2"]
    assert len(s["ligaments"]) >= 60 and all(v["max_force_N"] >= 0 for v in s["ligaments"].values())
    # the muscles' ankle moment is fully accounted for by the parts that carry it to the supports
    split = s["ankle_moment_split_Nm"]
    assert split["closure"] <= 0.01 and split["muscles"] > 0
    assert sum(split["parts"]["PAD"].values()) > 0  # the ground takes part of it
    # the ground's moment is its vertical GRF's (at the centre of pressure's lever) plus its shear's,
    # and the vertical GRF reached is under the bound where the whole muscle moment went into it
    g = split["ground"]
    assert g["vertical_grf"] + g["shear"] == pytest.approx(sum(split["parts"]["PAD"].values()), rel=1e-9)
    assert g["vertical_grf"] == pytest.approx(s["grf_N"]["vertical"] * g["centre_of_pressure_lever_mm"] / 1e3, rel=1e-3)
    assert s["grf_N"]["vertical"] / s["tmf_N"] < split["grf_per_tmf_bound"] == pytest.approx(
        split["muscles"] * 1e3 / (s["tmf_N"] * g["centre_of_pressure_lever_mm"]), rel=1e-9)
    # tension-only members never push
    assert all(t["max_force_N"] >= 0 for t in s["trusses"].values())
    # global equilibrium: muscle forces + support reactions (incl. ground) balance
    nodal = np.loadtxt(run_dir / "baseline" / "nodal.csv", delimiter=",", skiprows=1)
    reactions = nodal[:, 4:7].sum(axis=0)
    tmf = s["tmf_N"]
    assert np.linalg.norm(reactions + _muscle_resultant(run_dir, tmf)) <= 0.005 * tmf
    # a report can be made from the folder
    r = CliRunner().invoke(app, ["report", str(run_dir)])
    assert r.exit_code == 0 and (run_dir / "report.html").exists()


def _muscle_resultant(run_dir, tmf, muscle_scale=None):
    from footfe.config import load_config
    from footfe.mesh.tetmesh import TetMesh
    from footfe.model.build import build_foot_model

    cfg = load_config(run_dir / "config.yaml")
    fm = build_foot_model(TetMesh.load_npz(run_dir / "mesh" / "foot.npz"), TetMesh.load_npz(run_dir / "mesh" / "pad.npz"), cfg)
    return fm.loads(tmf, muscle_scale).vector(fm.model.n_dof).reshape(-1, 3).sum(axis=0)


def test_each_converged_increment_reports_its_tmf_and_grf_so_far(run_dir):
    """The progress of the solve (issue 5): every converged increment's line gives the load as
    TMF and the vertical GRF reached, and the last one the GRF the summary reports."""
    import re

    # (the trial's increments, the controlled landing's and the augmentation updates')
    lines = [ln for ln in (run_dir / "run.log").read_text().splitlines() if "[baseline] " in ln and ": inc " in ln]
    rows = [re.search(r"TMF ([\d.]+) N, GRF (-?[\d.]+) N", ln) for ln in lines if "cutback" not in ln]
    assert rows and all(rows), lines[:3]
    s = json.loads((run_dir / "baseline" / "summary.json").read_text())
    assert float(rows[-1].group(2)) == pytest.approx(s["grf_N"]["vertical"], abs=0.05)
    assert float(rows[-1].group(1)) == pytest.approx(s["tmf_N"], abs=0.05)


def test_a_case_the_config_does_not_define_is_refused_before_anything_is_written(tmp_path):
    r = CliRunner().invoke(app, ["run", "--case", "toe_flexors_off", "-o", str(tmp_path / "out")])
    assert r.exit_code != 0
    assert "toe_flexors_off" in r.output and "baseline" in r.output and "examples/thesis_cases.yaml" in r.output
    assert not (tmp_path / "out").exists()


def test_resume_skips_finished_cases_and_existing_folder_is_protected(run_dir):
    r = CliRunner().invoke(app, ["run", "--resume", str(run_dir)])
    assert r.exit_code == 0 and "already solved, skipped" in r.output
    r2 = CliRunner().invoke(app, ["run", "-o", str(run_dir)])
    assert r2.exit_code != 0 and "--resume" in r2.output


def test_a_case_that_does_not_converge_writes_no_file_that_passes_for_a_result(run_dir, tmp_path):
    """Newton allowed 2 iterations cannot take the stabilised first increment: the case ends not
    converged, and every file it writes (maps, tables, fields) carries INCOMPLETE_, which the
    report and the measured comparison follow."""
    import shutil

    import yaml

    d = tmp_path / "failed"
    d.mkdir()
    shutil.copytree(run_dir / "mesh", d / "mesh")
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    cfg["solver"]["max_iterations"] = 2
    cfg["loading"]["max_trials"] = 1
    (d / "config.yaml").write_text(yaml.safe_dump(cfg))
    r = CliRunner().invoke(app, ["run", "--resume", str(d)])
    assert r.exit_code != 0 and "NOT CONVERGED" in r.output, r.output[-2000:]
    s = _case(d, "baseline")
    assert not s["converged"] and s["paraview"]["final"] == "INCOMPLETE_results.vtu"
    written = {p.name for p in (d / "baseline").iterdir() if p.is_file()}
    for f in ("results.vtu", "contact.csv", "plantar.csv", "sensor_grid.csv", "pressure.png", "shear_ap.png",
              "shear_ml.png", "nodal.csv", "joint_motion.csv", "soft_tissue_strain.csv"):
        assert f"INCOMPLETE_{f}" in written and f not in written, (f, sorted(written))
    assert "summary.json" in written  # with converged: false; and the report shows the INCOMPLETE_ maps
    from footfe.results.report import build_report

    page = build_report(d).read_text()
    assert "NOT CONVERGED" in page and "Not every case converged" in page
    assert page.count("data:image/png;base64,") >= 3  # the three INCOMPLETE_ maps, embedded


# ---------------------------------------------------------------------------------------------
# The plausibility checks of issue 5 on the coarse phantom's push-off itself, both cases at the
# thesis's 623.1 N: `footfe run examples/thesis_cases.yaml` (the no-argument run's baseline plus
# the toe flexors off; about 7 minutes on a 2-core machine since session 31).

TARGET = 623.1


@pytest.fixture(scope="module")
def pushoff_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("pushoff")
    r = CliRunner().invoke(app, ["run", str(EXAMPLES / "thesis_cases.yaml"), "-o", str(d / "out")])
    assert r.exit_code == 0, r.output[-3000:]
    return d / "out"


def _case(run_dir, name):
    return json.loads((run_dir / name / "summary.json").read_text())


def test_a_loaded_case_resumes_from_its_checkpoint(pushoff_dir, tmp_path):
    """`footfe run --resume` from the baseline's last checkpoint (the loaded foot at the target,
    with its contact history) goes on where the run stopped: on the target already, it is not
    solved again, and its results are those of the run. Without the history (before session 19)
    the skin's stick anchors restarted under load and the first increment failed at every
    cutback (441 N of residual)."""
    import shutil

    d = tmp_path / "resumed"
    (d / "baseline").mkdir(parents=True)
    shutil.copy(pushoff_dir / "config.yaml", d / "config.yaml")
    shutil.copytree(pushoff_dir / "mesh", d / "mesh")
    shutil.copy(pushoff_dir / "baseline" / "state.npz", d / "baseline" / "state.npz")
    r = CliRunner().invoke(app, ["run", "--resume", str(d), "--case", "baseline"])
    assert r.exit_code == 0, r.output[-3000:]
    assert "holds no contact history" not in r.output
    s, before = _case(d, "baseline"), _case(pushoff_dir, "baseline")
    assert s["converged"], s["message"]
    assert s["grf_N"]["vertical"] == pytest.approx(TARGET, rel=0.01)
    assert s["tmf_N"] == pytest.approx(before["tmf_N"], rel=1e-9)
    assert s["solver_statistics"]["iterations"] == 0, s["solver_statistics"]  # before: 4 increments of no load, 15
    # the restored state is the run's own: the same ground reaction and peak pressures
    assert s["grf_N"]["vertical"] == pytest.approx(before["grf_N"]["vertical"], rel=1e-6)
    for region in ("MTH2", "hallux"):
        assert s["plantar_regions"][region]["peak_pressure_kPa"] == pytest.approx(
            before["plantar_regions"][region]["peak_pressure_kPa"], rel=1e-6)


def test_pushoff_reaches_the_target_grf_in_equilibrium_with_tension_only_members(pushoff_dir):
    assert json.loads((pushoff_dir / "summary.json").read_text())["converged"]
    for name in ("baseline", "toe_flexors_off"):
        s = _case(pushoff_dir, name)
        assert s["converged"], s["message"]
        assert s["grf_N"]["vertical"] == pytest.approx(TARGET, rel=0.01)
        # every muscle's force is its PCSA share of the TMF (eq. 2.13), the thesis's table at 2382 N
        mf = s["muscle_forces_N"]
        if name == "baseline":
            shares = np.array([1620, 267, 130, 81, 91, 193]) / 2382.0
            assert np.allclose(list(mf.values()), shares * s["tmf_N"], rtol=1e-6)
        else:
            assert mf["flexor hallucis longus"] == 0 and mf["flexor digitorum longus"] == 0
        # muscle forces + fixed-support reactions + the ground's contact force balance within 0.5 %
        nodal = np.loadtxt(pushoff_dir / name / "nodal.csv", delimiter=",", skiprows=1)
        scale = None if name == "baseline" else {"flexor hallucis longus": 0.0, "flexor digitorum longus": 0.0}
        resultant = _muscle_resultant(pushoff_dir, s["tmf_N"], scale)
        assert np.linalg.norm(nodal[:, 4:7].sum(axis=0) + resultant) <= 0.005 * np.linalg.norm(resultant)
        # no ligament, fascia band or tendon pushes
        assert all(t["max_force_N"] >= 0 for t in s["trusses"].values())
        assert all(v["max_force_N"] >= 0 for v in s["ligaments"].values())
        assert all(t["tension_N"] >= 0 for t in s["tendons"].values())


def test_pushoff_loads_the_forefoot_with_physiological_pressures(pushoff_dir):
    """Heel off, the forefoot (heads and toes) carrying at least 80 % of the plantar force, the
    sub-MTH2 peak under the barefoot in-vivo 0.36 +/- 0.10 MPa (a soft pad lowers it) but above
    0.1 MPa, and the toe-flexors-off case loading the toes less and the heads more (thesis).

    "The heads more" is asserted on the sub-MTH peak pressures, the thesis's measure: MTH2's and
    their mean over the five heads. On the 17 runs kept from sessions 11-16 they rose by 3-13 %
    (MTH2 and the highest head; 11-13 % with session 16's model). The highest head is now MTH5, at
    the lateral border, and its peak barely moves with the toe flexors (session 35, two fresh runs:
    307.6 -> 307.7 and 307.4 -> 305.2 kPa) while MTH1-4 rise by 1-10 %: its max is no measure. The heads' summed *force* does not move reliably: the toes' lost load goes mostly
    to the midfoot (82-88 -> 120 N with session 16's model; the long toe flexors also hold the arch
    up), and the heads' share changed by -12 to +16 N between meshes of the same phantom."""
    toes, peak2, peak = {}, {}, {}
    for name in ("baseline", "toe_flexors_off"):
        r = _case(pushoff_dir, name)["plantar_regions"]
        f = {k: v["force_N"] for k, v in r.items()}
        total = sum(f.values())
        assert f["heel_medial"] == 0 and f["heel_lateral"] == 0
        heads = sum(f[f"MTH{k}"] for k in range(1, 6))
        toes[name] = f["hallux"] + f["lesser_toes"]
        assert heads + toes[name] >= 0.8 * total, f
        assert 100.0 < r["MTH2"]["peak_pressure_kPa"] < 460.0
        # and every head's on a 5 mm platform (in vivo values are sensor means; the coarse and
        # standard foot read 149-211 and 150-213 kPa there, session 36)
        for k in range(1, 6):
            assert 50.0 < r[f"MTH{k}"]["peak_pressure_sensor_kPa"] < 460.0, (k, r[f"MTH{k}"])
        peak2[name] = r["MTH2"]["peak_pressure_kPa"]
        peak[name] = np.mean([r[f"MTH{k}"]["peak_pressure_kPa"] for k in range(1, 6)])
    assert toes["toe_flexors_off"] < toes["baseline"], toes
    assert peak2["toe_flexors_off"] > peak2["baseline"], peak2
    assert peak["toe_flexors_off"] > peak["baseline"], peak
    # the second metatarsal stays near its posed 25 deg (thesis: 26.8 deg after loading)
    assert abs(_case(pushoff_dir, "baseline")["metatarsal2_angle_deg"]["loaded"] - 25.0) < 5.0


def test_pushoff_bones_do_not_interpenetrate(pushoff_dir):
    """No articular contact closes more than 0.2 mm past bone-on-bone (COPEN < 0: the cartilage
    layer squeezed out and the bones overlapping), a fifth of the phantom's 1.1 mm joint space; and
    no bone's surface lies more than 0.25 mm inside its partner's (either way round: the contact's
    COPEN sees only its slave's nodes, each articulation's convex bone), and where it is over the
    0.15 mm augmentation tolerance (materials.bone_penetration_tol) the case's message says so.
    Session 31's baseline on a fresh coarse mesh ended at 0.06 mm of penetration and 0.14 mm of
    overlap, where the 1000 MPa/mm stop with the distal bones as slaves left 0.49 mm and 0.79 mm.
    The overlap's bound is looser than the contact's: in 1 of 6 fresh cases (session 32's suite,
    toe flexors off) a cuboid rim node ended 0.21 mm inside metatarsal 5, 0.56 mm beside its
    articular surface, where no contact point of the joint is (the others: 0.08-0.14 mm)."""
    for name in ("baseline", "toe_flexors_off"):
        s = _case(pushoff_dir, name)
        worst = {p["pair"]: p["max_penetration_mm"] for p in s["contact_pairs"] if p["pair"] != "FOOT_PAD"}
        assert max(worst.values()) <= 0.2, worst
        overlap = {k: v["max_overlap_mm"] for k, v in s["bone_overlap"].items()}
        assert max(overlap.values()) <= 0.25, overlap
        if max(overlap.values()) > 0.15:
            assert f"at the end the bones overlap {max(overlap.values()):.2f} mm" in s["message"], (s["message"], overlap)
        # and the end-of-run table says what the message does
        head = format_case_table(s).splitlines()[0]
        assert head.startswith(f"case {name}: converged") and ((", but " in head) == ("; " in s["message"])), (head, s["message"])


def test_the_case_table_says_what_a_converged_case_did_not_meet():
    """The end-of-run table's first line: 'converged' alone where the message holds nothing but
    the GRF's landing, ', but ...' with what follows it where it says more (a tolerance the
    augmentation could not meet), and the whole message where the case did not converge."""
    s = {"case": "baseline", "converged": True, "message": "GRF within 1.0% after 2 trial(s)",
         "grf_N": {"vertical": 622.5, "anterior": 160.0, "lateral": 20.0}, "target_grf_N": 623.1, "tmf_N": 4107.8,
         "muscle_forces_N": {"gastrocnemius-soleus": 2790.0}, "plantar_regions": {}, "von_mises_metatarsals": {},
         "metatarsal2_angle_deg": {"initial": 25.0, "loaded": 27.0}, "wall_time_s": 100.0}
    assert format_case_table(s).splitlines()[0] == "case baseline: converged"
    s["message"] += "; at the end the bones overlap 0.21 mm at tarsometatarsal5 (tolerance 0.15 mm)"
    assert format_case_table(s).splitlines()[0] == (
        "case baseline: converged, but at the end the bones overlap 0.21 mm at tarsometatarsal5 (tolerance 0.15 mm)")
    s["converged"], s["message"] = False, "GRF target not reached within 8 trials; x"
    assert format_case_table(s).splitlines()[0] == "case baseline: NOT CONVERGED: GRF target not reached within 8 trials; x"
