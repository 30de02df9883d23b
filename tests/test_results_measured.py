"""Measured plantar pressure: import (plain matrix, Tekscan ASCII), alignment and comparison.

References independent of footfe's code: an analytic pressure field (sum of Gaussians in the foot
frame) averaged over each sensor by Gauss-Legendre quadrature, once on the simulated 5 mm grid and
once on a platform grid placed by a known rotation / translation / mirror; and exact whole-sensor
rigid motions of a grid (np.rot90 / index shifts).
"""

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from footfe.cli import app
from footfe.results.measured import (Alignment, MeasuredFileError, MeasuredGrid, compare_with_measured, read_matrix,
                                     read_measured, read_tekscan, register, resample_conservative)
from footfe.results.plantar import write_sensor_grid_csv

# (x centre, y centre, sigma x, sigma y, peak kPa) in the foot frame (x anterior, y lateral), mm
PADS = [(185, -25, 8, 7, 350), (190, -8, 7, 6, 450), (185, 5, 7, 6, 300), (178, 17, 7, 6, 220),
        (168, 30, 8, 7, 180), (232, -22, 9, 8, 250), (120, 32, 25, 6, 60)]
PITCH = 5.0
X0, Y0, NX, NY = -40.0, -60.0, 63, 24  # the simulated grid: x -40..275, y -60..60 mm


def field(x, y):
    p = np.zeros_like(x, dtype=float)
    for cx, cy, sx, sy, a in PADS:
        p += a * np.exp(-0.5 * (((x - cx) / sx) ** 2 + ((y - cy) / sy) ** 2))
    return p


def _gauss(nq=8):
    g, w = np.polynomial.legendre.leggauss(nq)
    return 0.5 * (g + 1), 0.5 * w


def sim_grid():
    """Cell averages of the field on the simulated grid, (NY, NX) kPa, and its edges."""
    u, w = _gauss()
    X = X0 + (np.arange(NX)[None, :, None, None] + u[None, None, :, None]) * PITCH
    Y = Y0 + (np.arange(NY)[:, None, None, None] + u[None, None, None, :]) * PITCH
    X, Y = np.broadcast_arrays(X, Y)
    return np.einsum("jiab,a,b->ji", field(X, Y), w, w), X0 + PITCH * np.arange(NX + 1), Y0 + PITCH * np.arange(NY + 1)


def platform(al: Alignment, nr, nc, ar, ac):
    """Sensor averages (nr, nc) of the field on a platform grid placed by ``al`` (platform -> foot)."""
    u, w = _gauss()
    Q1 = (np.arange(nr)[:, None, None, None] + u[None, None, :, None]) * ar
    Q2 = (np.arange(nc)[None, :, None, None] + u[None, None, None, :]) * ac
    Q1, Q2 = np.broadcast_arrays(Q1, Q2)
    F = al.to_foot(np.stack([Q1, Q2], -1).reshape(-1, 2))
    return np.einsum("rcab,a,b->rc", field(F[:, 0], F[:, 1]).reshape(Q1.shape), w, w)


def placed(angle, mirrored, nr, nc, ar, ac, offset=(1.3, -2.1)):
    """A transform that puts the platform's centre near the forefoot (foot point (160, 3) + offset)."""
    A = Alignment(angle, np.zeros(2), mirrored).matrix
    t = np.array([160.0, 3.0]) + np.asarray(offset) - A @ np.array([nr * ar / 2, nc * ac / 2])
    return Alignment(angle, t, mirrored)


def test_field_is_inside_the_simulated_grid():
    sim, _, _ = sim_grid()
    exact = sum(a * 2 * math.pi * sx * sy for _, _, sx, sy, a in PADS) * 1e-3  # N
    assert sim.sum() * PITCH**2 * 1e-3 == pytest.approx(exact, rel=1e-5)


@pytest.mark.parametrize("angle,mirrored,ar,ac", [(17.0, True, 5.08, 5.08), (-123.0, False, 5.08, 7.62), (40.0, True, 2.5, 2.5)])
def test_rotated_shifted_recording_is_recovered(angle, mirrored, ar, ac):
    sim, xe, ye = sim_grid()
    nr, nc = int(330 / ar), int(330 / ac)
    true = placed(angle, mirrored, nr, nc, ar, ac)
    mg = MeasuredGrid(platform(true, nr, nc, ar, ac), ar, ac)
    al = register(mg, sim, xe, ye, mirror="auto")
    # the transform: within 0.15 deg and 0.4 mm (the 7.62 mm columns sample the 6-7 mm wide peaks coarsely)
    assert al.mirrored is mirrored
    assert abs((al.angle_deg - angle + 180) % 360 - 180) <= 0.15
    assert np.linalg.norm(al.translation_mm - true.translation_mm) <= 0.4
    aligned, outside = resample_conservative(mg, al, xe, ye)
    # force conserved exactly (the platform's total = what lands on the grid + what falls outside)
    assert aligned.sum() * PITCH**2 * 1e-3 + outside == pytest.approx(mg.force_N, rel=1e-12)
    assert outside <= 1e-5 * mg.force_N
    # near-zero error map: RMSE over loaded cells <= 1 % of the 452 kPa peak for 2.5-5.08 mm sensors,
    # <= 1.2 % for 7.62 mm columns (resampling a sensor average to another grid is exact only for
    # linear fields: the bound is the quadrature-free part of the error, measured with the exact transform)
    err = aligned - sim
    loaded = (sim > 10) | (aligned > 10)
    rmse = np.sqrt(np.mean(err[loaded] ** 2))
    assert rmse <= (0.012 if ac > 6 else 0.01) * sim.max()
    exact_T, _ = resample_conservative(mg, true, xe, ye)
    assert rmse <= 1.1 * np.sqrt(np.mean((exact_T - sim)[loaded] ** 2)) + 0.2  # registration adds < 10 %
    # forefoot regional forces: the MTH2 pad's neighbourhood
    box = (np.abs(0.5 * (xe[:-1] + xe[1:]) - 190)[None, :] < 10) & (np.abs(0.5 * (ye[:-1] + ye[1:]) + 8)[:, None] < 8)
    assert aligned[box].sum() == pytest.approx(sim[box].sum(), rel=0.02)


def test_whole_sensor_rigid_motions_are_exact():
    """Same pitch, 90 deg multiples and whole-sensor shifts: resampling reproduces the grid exactly."""
    rng = np.random.default_rng(3)
    M = rng.uniform(0, 400, (12, 7)) * (rng.uniform(size=(12, 7)) > 0.3)
    xe, ye = PITCH * np.arange(-20, 31), PITCH * np.arange(-20, 21)
    for k, mir in [(0, False), (1, False), (2, True), (3, True)]:
        al = Alignment(90.0 * k, np.array([3 * PITCH, -4 * PITCH]), mir)
        out, outside = resample_conservative(MeasuredGrid(M, PITCH, PITCH), al, xe, ye)
        # expected: each sensor's value at the cell holding its transformed centre (independent index maths)
        expect = np.zeros((len(ye) - 1, len(xe) - 1))
        r, c = np.indices(M.shape)
        q = np.column_stack([(r.ravel() + 0.5) * PITCH, (c.ravel() + 0.5) * PITCH])
        ang = math.radians(90.0 * k)
        A = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]]) @ np.diag([1, -1 if mir else 1])
        f = q @ A.T + al.translation_mm
        i = np.floor((f[:, 0] - xe[0]) / PITCH).astype(int)
        j = np.floor((f[:, 1] - ye[0]) / PITCH).astype(int)
        expect[j, i] = M.ravel()
        assert outside == 0.0
        np.testing.assert_allclose(out, expect, rtol=0, atol=1e-9)


@pytest.mark.parametrize("layout,angle,mirrored,t", [
    ("transpose", 0.0, False, (X0, Y0)),  # rows along x (anterior), columns along y: the identity orientation
    ("as_is", 90.0, True, (X0, Y0)),  # rows along y: (q1, q2) -> (q2, q1) = R(90) diag(1, -1)
    ("transpose_flipped", 180.0, False, (X0 + NX * PITCH, Y0 + NY * PITCH)),  # both axes reversed: R(180)
])
def test_registration_is_exact_for_a_whole_sensor_motion(layout, angle, mirrored, t):
    sim, xe, ye = sim_grid()
    M = {"transpose": sim.T, "as_is": sim, "transpose_flipped": sim.T[::-1, ::-1]}[layout].copy()
    al = register(MeasuredGrid(M, PITCH, PITCH), sim, xe, ye, mirror="auto")
    assert al.mirrored is mirrored and abs((al.angle_deg - angle + 180) % 360 - 180) <= 1e-3
    np.testing.assert_allclose(al.translation_mm, t, atol=1e-3)
    assert al.objective <= 1e-10
    aligned, _ = resample_conservative(MeasuredGrid(M, PITCH, PITCH), Alignment(angle, np.array(t), mirrored), xe, ye)
    np.testing.assert_allclose(aligned, sim, rtol=0, atol=1e-9 * sim.max())


def _write_matrix(path, M, sep=",", fmt="{:.6f}"):
    path.write_text("# a plain matrix, kPa\n" + "\n".join(sep.join(fmt.format(v) for v in row) for row in M) + "\n")


def _tekscan(M_frames, spacing="0.508 cm", units="KPa", rows=None, cols=None, extra=""):
    nr, nc = M_frames[0].shape
    head = ["DATA_TYPE MOVIE", "VERSION 7.50", "SENSOR_TYPE 3000", f"ROWS {rows or nr}", f"COLS {cols or nc}",
            f"ROW_SPACING {spacing}", f"COL_SPACING {spacing}", "SENSEL_AREA 0.258 sq cm", "NOISE_THRESHOLD 3",
            f"UNITS {units}", "SECONDS_PER_FRAME 0.01", "START_FRAME 1", f"END_FRAME {len(M_frames)}", extra, "@@", ""]
    body = []
    for k, M in enumerate(M_frames, start=1):
        body.append(f"Frame {k} (00:00.{k:03d})")
        for row in M:
            body.append(",".join("B" if v == -1 else f"{v:.4f}" for v in row) + ",")
        body.append("")
    return "\n".join(head + body)


def test_tekscan_and_matrix_files_round_trip_and_compare_writes_outputs(tmp_path):
    sim, xe, ye = sim_grid()
    ar = 5.08
    nr, nc = 65, 65
    true = placed(-33.0, False, nr, nc, ar, ar)
    M = platform(true, nr, nc, ar, ar)
    # Tekscan movie: the max-force frame is the real one; frame 1 is half of it; 'B' outside the sensor
    Mb = M.copy()
    Mb[0, 0] = -1
    f = tmp_path / "walk.csv"
    f.write_text(_tekscan([0.5 * M, Mb, 0.2 * M]))
    mg = read_tekscan(f)
    assert mg.frame == 2 and mg.n_frames == 3 and mg.row_pitch_mm == pytest.approx(5.08) and mg.pressure_kPa[0, 0] == 0
    np.testing.assert_allclose(mg.pressure_kPa[1:], M[1:], atol=5e-5)
    assert read_tekscan(f, frame=1).pressure_kPa[5, 5] == pytest.approx(0.5 * M[5, 5], abs=5e-5)
    assert read_tekscan(f, frame="peak").pressure_kPa.max() == pytest.approx(M.max(), abs=5e-5)
    # the same frame in N/cm^2 as a semicolon / decimal-comma matrix
    g = tmp_path / "walk.txt"
    g.write_text("\n".join(";".join(f"{v / 10:.7f}".replace(".", ",") for v in row) for row in M))
    mm = read_matrix(g, pitch=5.08, units="N/cm2")
    np.testing.assert_allclose(mm.pressure_kPa, M, atol=1e-5)
    # a case folder with the simulated grid and plantar nodes carrying regions
    case = tmp_path / "case"
    case.mkdir()
    write_sensor_grid_csv(case / "sensor_grid.csv", sim * 1e-3, xe, ye)
    gx, gy = np.meshgrid(np.arange(0, 250, 3.0), np.arange(-45, 50, 3.0))
    reg = np.where(gx > 205, "hallux", np.where(gx > 160, np.where(gy < -15, "MTH1", np.where(gy < 0, "MTH2", "MTH3")), "midfoot"))
    with open(case / "plantar.csv", "w") as fh:
        fh.write("node,x_anterior_mm,y_lateral_mm,cpress_kPa,shear_ap_kPa,shear_ml_kPa,area_mm2,region\n")
        for k, (x, y, r) in enumerate(zip(gx.ravel(), gy.ravel(), reg.ravel())):
            fh.write(f"{k},{x},{y},0,0,0,9,{r}\n")
    r = CliRunner().invoke(app, ["measured", str(case), str(f), "--format", "tekscan"])
    assert r.exit_code == 0, r.output
    res = json.loads((case / "measured_comparison.json").read_text())
    for name in res["files"]:
        assert (case / name).exists(), name
    assert (case / "measured_error.png").stat().st_size > 20_000
    assert abs(res["alignment"]["angle_deg"] + 33.0) <= 0.15 and not res["alignment"]["mirrored"]
    t = res["totals"]
    assert t["rmse_kPa"] <= 0.01 * t["simulated_peak_kPa"] and t["correlation"] >= 0.999
    assert t["measured_force_N"] == pytest.approx(t["simulated_force_N"], rel=2e-3)
    assert res["regions"]["MTH2"]["measured_force_N"] == pytest.approx(res["regions"]["MTH2"]["simulated_force_N"], rel=0.02)
    assert res["regions"]["MTH2"]["measured_peak_kPa"] == pytest.approx(res["regions"]["MTH2"]["simulated_peak_kPa"], rel=0.03)
    rows = (case / "measured_comparison.csv").read_text().splitlines()
    assert rows[0].startswith("region,simulated_peak_kPa") and rows[1].startswith("total,")
    # the aligned grid has the sensor_grid.csv layout, and its force is the measured one
    aligned = np.loadtxt(case / "measured_aligned.csv", delimiter=",", comments="#")
    assert aligned.shape == sim.shape and aligned.sum() * 25e-3 == pytest.approx(mg.force_N, rel=1e-4)
    # the plain matrix gives the same comparison
    res2 = compare_with_measured(case, g, "matrix", pitch=5.08, units="N/cm2")
    assert res2["totals"]["rmse_kPa"] == pytest.approx(t["rmse_kPa"], rel=0.05, abs=0.05)
    # a case that did not converge has only INCOMPLETE_ grids: its comparison is written so too
    unfinished = tmp_path / "unfinished"
    unfinished.mkdir()
    for name in ("sensor_grid.csv", "plantar.csv"):
        (unfinished / f"INCOMPLETE_{name}").write_bytes((case / name).read_bytes())
    res3 = compare_with_measured(unfinished, g, "matrix", pitch=5.08, units="N/cm2")
    assert res3["totals"]["rmse_kPa"] == pytest.approx(res2["totals"]["rmse_kPa"], rel=1e-9)
    assert res3["regions"].keys() == res2["regions"].keys()  # the regions came from INCOMPLETE_plantar.csv
    assert sorted(p.name for p in unfinished.iterdir()) == sorted(
        ["INCOMPLETE_sensor_grid.csv", "INCOMPLETE_plantar.csv", *res3["files"]])
    assert all(f.startswith("INCOMPLETE_measured_") for f in res3["files"])


@pytest.mark.parametrize("text,match", [
    ("1,2,3\n4,5\n", r"line 2: ragged matrix: 2 cells, expected 3 as in line 1"),
    ("1,2,3\n4,x5,6\n", r"line 2: column 2: 'x5' is not a number"),
    ("1,2,3\n4,,6\n", r"line 2: column 2: an empty cell is not a number"),
    ("1 2 3\n4 -5 6\n", r"line 2: column 2: negative pressure -5"),
    ("1 2 3\n\n4 5 6\n", r"line 2: blank line between matrix rows"),
    ("1 nan 3\n", r"line 1: column 2: 'nan' is not a finite number"),
    ("# only a comment\n", "no matrix rows found"),
])
def test_malformed_matrix_files_are_refused_naming_the_line(tmp_path, text, match):
    f = tmp_path / "m.txt"
    f.write_text(text)
    with pytest.raises(MeasuredFileError, match=match):
        read_matrix(f, pitch=5.0)


def test_matrix_needs_pitch_and_known_units(tmp_path):
    f = tmp_path / "m.txt"
    f.write_text("1 2\n3 4\n")
    with pytest.raises(MeasuredFileError, match="holds no sensor pitch"):
        read_matrix(f, pitch=None)
    with pytest.raises(MeasuredFileError, match="one or two positive numbers"):
        read_matrix(f, pitch=(5.0, -1.0))
    with pytest.raises(MeasuredFileError, match="unknown pressure unit 'furlong'"):
        read_matrix(f, pitch=5.0, units="furlong")
    with pytest.raises(MeasuredFileError, match="does not exist"):
        read_matrix(tmp_path / "missing.txt", pitch=5.0)
    with pytest.raises(MeasuredFileError, match="unknown measured-pressure format 'emed'"):
        read_measured(f, "emed", pitch=5.0)
    g = read_matrix(f, pitch=(5.0, 7.5), units="MPa")
    assert g.pressure_kPa[1, 1] == 4000.0 and g.force_N == pytest.approx(10000 * 37.5e-3)


@pytest.mark.parametrize("mutate,match", [
    (lambda t: t.replace("ROW_SPACING 0.508 cm\n", ""), r"no ROW_SPACING header line before the first frame"),
    (lambda t: t.replace("COL_SPACING 0.508 cm", "COL_SPACING 0.508"), r"line 7: COL_SPACING: expected a number and a length unit"),
    (lambda t: t.replace("ROW_SPACING 0.508 cm", "ROW_SPACING 0.508 furlong"), r"line 6: ROW_SPACING: unknown length unit 'furlong'"),
    (lambda t: t.replace("UNITS KPa", "UNITS Raw"), r"line 10: unknown pressure unit 'Raw' \(raw sensel values are not pressures"),
    (lambda t: t.replace("UNITS KPa\n", ""), r"no UNITS header line"),
    (lambda t: t.replace("ROWS 4", "ROWS 5"), r"line 17: Frame 1 has 4 rows, the header says ROWS 5"),
    (lambda t: t.replace("Frame 1 (00:00.001)", "Frame one"), r"line 17: expected 'Frame N' with an integer N"),
    (lambda t: t.replace("DATA_TYPE MOVIE", "0,1,2"), r"line 1: expected a header line 'KEY VALUE \[UNIT\]'"),
    (lambda t: t.replace("0.0000,1.0000,2.0000,", "0.0000,-1.0000,2.0000,", 1), r"line 18: column 2: negative pressure -1"),
    (lambda t: t.replace("3.0000,4.0000,5.0000,", "3.0000,4.0000,", 1), r"line 19: ragged matrix: 2 cells, expected 3 as in line 18"),
    (lambda t: t.replace("0.0000,1.0000,2.0000,", "0.0000,1.0000,C,", 1), r"line 18: column 3: 'C' is not a number; expected a pressure >= 0 or B"),
    (lambda t: t.split("Frame 1")[0], r"no 'Frame N' line"),
])
def test_malformed_tekscan_files_are_refused_naming_the_line(tmp_path, mutate, match):
    M = np.arange(12.0).reshape(4, 3)
    text = _tekscan([M, M + 1])
    assert text.splitlines()[16].startswith("Frame 1") and text.splitlines()[17] == "0.0000,1.0000,2.0000,"  # lines 17, 18
    f = tmp_path / "t.csv"
    f.write_text(mutate(text))
    with pytest.raises(MeasuredFileError, match=match):
        read_tekscan(f)


def test_tekscan_frame_choice_and_pitch_conflict(tmp_path):
    M = np.arange(12.0).reshape(4, 3)
    f = tmp_path / "t.csv"
    f.write_text(_tekscan([M, 2 * M], spacing="5.08 mm"))
    assert read_tekscan(f, frame=2).pressure_kPa[3, 2] == 22.0
    with pytest.raises(MeasuredFileError, match=r"no Frame 7 in the file; frames 1..2"):
        read_tekscan(f, frame=7)
    with pytest.raises(MeasuredFileError, match="contradicts the file's ROW_SPACING"):
        read_tekscan(f, pitch=5.0)
    assert read_tekscan(f, pitch=5.08).col_pitch_mm == 5.08


def test_cli_reports_bad_input_without_traceback(tmp_path):
    f = tmp_path / "m.txt"
    f.write_text("1 2\n3\n")
    case = tmp_path / "case"
    case.mkdir()
    r = CliRunner().invoke(app, ["measured", str(case), str(f), "--pitch", "5"])
    assert r.exit_code != 0 and "sensor_grid.csv" in r.output
    sim, xe, ye = sim_grid()
    write_sensor_grid_csv(case / "sensor_grid.csv", sim * 1e-3, xe, ye)
    r = CliRunner().invoke(app, ["measured", str(case), str(f), "--pitch", "5"])
    assert r.exit_code != 0 and "line 2: ragged matrix" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(app, ["measured", str(case), str(f)])
    assert r.exit_code != 0 and "--pitch" in r.output
