"""`footfe run` end to end on the coarse phantom at a small target force (the full 623.1 N case is a
benchmark, not a test): every stage runs, the outputs are consistent, resume skips finished cases."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from footfe.cli import app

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


def _muscle_resultant(run_dir, tmf):
    from footfe.config import load_config
    from footfe.mesh.tetmesh import TetMesh
    from footfe.model.build import build_foot_model

    cfg = load_config(run_dir / "config.yaml")
    fm = build_foot_model(TetMesh.load_npz(run_dir / "mesh" / "foot.npz"), TetMesh.load_npz(run_dir / "mesh" / "pad.npz"), cfg)
    return fm.loads(tmf).vector(fm.model.n_dof).reshape(-1, 3).sum(axis=0)


def test_each_converged_increment_reports_its_tmf_and_grf_so_far(run_dir):
    """The progress of the solve (issue 5): every converged increment's line gives the load as
    TMF and the vertical GRF reached, and the last one the GRF the summary reports."""
    import re

    lines = [ln for ln in (run_dir / "run.log").read_text().splitlines() if "[baseline] tmf trial" in ln]
    rows = [re.search(r"TMF ([\d.]+) N, GRF (-?[\d.]+) N", ln) for ln in lines if "cutback" not in ln]
    assert rows and all(rows), lines[:3]
    s = json.loads((run_dir / "baseline" / "summary.json").read_text())
    assert float(rows[-1].group(2)) == pytest.approx(s["grf_N"]["vertical"], abs=0.05)
    assert float(rows[-1].group(1)) == pytest.approx(s["tmf_N"], abs=0.05)


def test_resume_skips_finished_cases_and_existing_folder_is_protected(run_dir):
    r = CliRunner().invoke(app, ["run", "--resume", str(run_dir)])
    assert r.exit_code == 0 and "already solved, skipped" in r.output
    r2 = CliRunner().invoke(app, ["run", "-o", str(run_dir)])
    assert r2.exit_code != 0 and "--resume" in r2.output
