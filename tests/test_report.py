"""The HTML report and run comparison read a results folder without the model in memory."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from footfe.cli import app
from footfe.results.plantar import plot_plantar_map


def _case(grf, tmf, mth2):
    return {
        "case": "c", "converged": True, "message": "ok", "tmf_N": tmf, "target_grf_N": 623.1,
        "tmf_history": [{"tmf_N": tmf, "grf_z_N": grf}],
        "muscle_forces_N": {"gastrocnemius-soleus": 0.68 * tmf},
        "grf_N": {"vertical": grf, "anterior": 10.0, "lateral": -2.0},
        "plantar_regions": {"MTH2": {"peak_pressure_kPa": mth2, "mean_pressure_kPa": mth2 / 2, "force_N": 50.0,
                                     "contact_area_mm2": 300.0, "peak_shear_kPa": 20.0}},
        "von_mises_metatarsals": {"metatarsal2": {"peak_MPa": 12.0, "p99_MPa": 8.0}},
        "metatarsal2_angle_deg": {"initial": 25.0, "loaded": 26.1},
        "trusses": {"LIGAMENTS": {"max_force_N": 40.0, "max_strain": 0.01, "compressed_members": 3}},
        "convergence": [{"residuals_N": [10.0, 1.0, 1e-2, 1e-6]}],
        "joint_motion": {
            "tibia": {"proximal": None, "nodes": 100, "residual_rms_mm": 0.0, "residual_max_mm": 0.0,
                      "translation_mm": {"anterior": 0.0, "lateral": 0.0, "superior": 0.0, "magnitude": 0.0},
                      "rotation_deg": {"angle": 0.0, "dorsiflexion": 0.0, "inversion": 0.0, "adduction": 0.0}, "relative": None},
            "proximal_phalanx2": {"proximal": "metatarsal2", "nodes": 80, "residual_rms_mm": 0.002, "residual_max_mm": 0.01,
                                  "translation_mm": {"anterior": 0.4, "lateral": 0.1, "superior": -1.2, "magnitude": 1.27},
                                  "rotation_deg": {"angle": 3.0, "dorsiflexion": 2.9, "inversion": 0.3, "adduction": 0.1},
                                  "relative": {"translation_mm": {"anterior": 0.1, "lateral": 0.0, "superior": 0.2, "magnitude": 0.22},
                                               "rotation_deg": {"angle": 12.5, "dorsiflexion": 12.34, "inversion": 0.2, "adduction": -0.1}}},
        },
        "soft_tissue_strain_under_mth": {f"MTH{k}": {"elements": 100 + k, "volume_mm3": 2000.0, "max_principal_peak": 0.05,
                                                     "max_principal_p95": 0.03, "min_principal_min": -0.3, "min_principal_p5": -0.2,
                                                     "max_shear_peak": 0.17, "max_shear_p95": 0.1 + k / 100} for k in range(1, 6)},
    }


def _folder(tmp_path, name, grf, tmf, mth2, measured=True):
    d = tmp_path / name
    (d / "baseline").mkdir(parents=True)
    c = _case(grf, tmf, mth2)
    (d / "baseline" / "summary.json").write_text(json.dumps(c))
    prov = {"footfe_version": "0.1.0", "footfe_git": {"commit": "0123456789abcdef", "modified": False}, "created_utc": "2026-12-13T00:00:00+00:00",
            "config_sha256": "ab" * 32, "inputs": {"scan": "built-in phantom"}, "mesh_sha256": {"mesh/foot.npz": "cd" * 32},
            "python": "3.11.7", "platform": "Linux", "packages": {"numpy": "2.0", "scipy": "1.14"},
            "solver": {"baseline": {"steps": 3, "increments": 12, "iterations": 57, "cutbacks": 1, "solve_wall_time_s": 9.5}}}
    (d / "summary.json").write_text(json.dumps({"footfe_version": "0.1.0", "resolution": "coarse", "input": {"scan": "phantom"},
                                                "provenance": prov, "cases": {"baseline": c}, "wall_time_s": 1.0,
                                                "peak_memory_MB": 1, "converged": True}))
    xy = np.random.default_rng(0).uniform(0, 100, (200, 2))
    plot_plantar_map(d / "baseline" / "pressure.png", xy, xy[:, 0])
    if measured:
        _measured_files(d / "baseline")
    return d


def _measured_files(cdir):
    """A simulated sensor grid, a measured matrix of the same field shifted by 2 sensors, and the comparison."""
    from footfe.results.fields import write_pvd
    from footfe.results.measured import compare_with_measured
    from footfe.results.plantar import write_sensor_grid_csv

    xe, ye = 5.0 * np.arange(-2, 45), 5.0 * np.arange(-12, 13)
    X, Y = np.meshgrid(0.5 * (xe[:-1] + xe[1:]), 0.5 * (ye[:-1] + ye[1:]))
    sim = 300 * np.exp(-((X - 180) ** 2 + (Y + 5) ** 2) / 150) + 150 * np.exp(-((X - 120) ** 2 + (Y - 20) ** 2) / 400)
    write_sensor_grid_csv(cdir / "sensor_grid.csv", sim * 1e-3, xe, ye)
    m = np.zeros((60, 40))
    m[2:2 + sim.shape[1], 3:3 + sim.shape[0]] = sim.T
    (cdir / "walk.txt").write_text("\n".join(" ".join(f"{v:.4f}" for v in row) for row in m))
    compare_with_measured(cdir, cdir / "walk.txt", "matrix", pitch=5.0)
    (cdir / "results.vtu").write_text("")
    write_pvd(cdir / "results.pvd", [{"file": cdir / "results.vtu", "timestep": 2400.0}])


def test_report_is_self_contained_with_sections(tmp_path):
    d = _folder(tmp_path, "a", 620.0, 2400.0, 300.0)
    r = CliRunner().invoke(app, ["report", str(d)])
    assert r.exit_code == 0, r.output
    page = (d / "report.html").read_text()
    for section in ("Case baseline", "Plantar pressure and shear", "in-vivo", "Bone stresses", "Convergence", "data:image/png;base64",
                    "Joint motion per bone", "Plantar soft-tissue strains under the metatarsal heads",
                    "Comparison with measured plantar pressure", "Provenance", "Solver statistics", "results.pvd"):
        assert section in page, section
    assert "src=\"http" not in page and "href=\"http" not in page  # nothing external
    assert "12.34" in page and "0.15" in page and "ab" * 32 in page  # relative MTP2 dorsiflexion, MTH5 shear p95, config hash
    assert page.count("data:image/png;base64") == 2  # pressure.png and measured_error.png (the shear maps are absent here)
    # the measured comparison: a pure 2-sensor shift is found (rotation 0, RMSE 0)
    res = json.loads((d / "baseline" / "measured_comparison.json").read_text())
    assert abs(res["alignment"]["angle_deg"]) < 1e-3 and res["totals"]["rmse_kPa"] < 2e-3  # the CSVs hold 3-4 decimals
    # a folder without the new parts (an older run) still renders
    old = _folder(tmp_path, "old", 620.0, 2400.0, 300.0, measured=False)
    s = json.loads((old / "baseline" / "summary.json").read_text())
    for k in ("joint_motion", "soft_tissue_strain_under_mth"):
        s.pop(k)
    (old / "baseline" / "summary.json").write_text(json.dumps(s))
    assert CliRunner().invoke(app, ["report", str(old)]).exit_code == 0


def test_compare_tabulates_differences(tmp_path):
    a = _folder(tmp_path, "a", 620.0, 2400.0, 300.0)
    b = _folder(tmp_path, "b", 625.0, 2300.0, 330.0)
    r = CliRunner().invoke(app, ["compare", str(a), str(b)])
    assert r.exit_code == 0, r.output
    line = next(l for l in r.output.splitlines() if l.startswith("MTH2 peak pressure"))
    assert "30.000" in line and "+10.0%" in line
    assert any(l.startswith("MTP2 rel. dorsiflexion (deg)") and "12.340" in l for l in r.output.splitlines())
    assert any(l.startswith("MTH5 tissue max shear p95") and "0.15000" in l for l in r.output.splitlines())
    bad = CliRunner().invoke(app, ["report", str(tmp_path / "missing")])
    assert bad.exit_code != 0 and "summary.json" in bad.output


def _chromium():
    import shutil

    return shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(_chromium() is None and not __import__("os").environ.get("CI"), reason="Debian chromium not installed")
def test_report_renders_in_headless_chromium(tmp_path):
    """Open the report in a real headless browser: it must load without errors and show the sections."""
    import subprocess

    d = _folder(tmp_path, "a", 620.0, 2400.0, 300.0)
    CliRunner().invoke(app, ["report", str(d)])
    profile = tmp_path / "profile"
    cmd = [_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={profile}", "--dump-dom", (d / "report.html").as_uri()]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    dom = out.stdout
    assert "<h1>footfe push-off results</h1>" in dom and "Case baseline" in dom and "<svg" in dom
    for section in ("Joint motion per bone", "Plantar soft-tissue strains under the metatarsal heads",
                    "Comparison with measured plantar pressure", "Provenance"):
        assert section in dom, section
    # every inlined picture decoded and laid out by the browser (a broken image has no natural size)
    assert dom.count("<img") == 2
    shot = tmp_path / "shot.png"
    subprocess.run(cmd[:-2] + [f"--screenshot={shot}", "--window-size=1200,2000", (d / "report.html").as_uri()],
                   capture_output=True, text=True, timeout=120)
    assert shot.exists() and shot.stat().st_size > 20_000  # something was painted, not a blank page
