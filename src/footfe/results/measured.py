"""Measured plantar pressure: read a platform export, align it to footfe's simulated sensor grid,
and compare (error map, RMSE, regional peaks and forces).

Accepted files
--------------
``format="matrix"`` -- a plain ASCII matrix holding one frame:

* one text line per sensor row; the cells of a line are separated by commas, or by semicolons
  (then a comma inside a cell is a decimal comma: ``12,5;0;3,25``), or by tabs / spaces: a line
  containing ``,`` and no ``;`` is comma separated, a line containing ``;`` is semicolon separated,
  any other line is whitespace separated; one empty cell after a trailing separator is ignored;
* lines whose first non-blank character is ``#`` or ``%`` are comments; blank lines before the
  first and after the last row are ignored, a blank line between two rows is an error (a plain
  matrix is one frame: use ``tekscan`` for a movie);
* every row has the same number of cells, and each cell is a finite number >= 0: the pressure in
  ``units`` (default kPa; see :data:`PRESSURE_UNITS`);
* the file carries no geometry: ``pitch`` (mm) is required, one number (square sensors) or
  ``(row_pitch, col_pitch)`` -- the distance between consecutive rows and between consecutive
  columns.

``format="tekscan"`` -- a Tekscan-style ASCII / CSV export (I-Scan, F-Scan "Export ASCII"):

* header lines before the first frame, each ``KEY VALUE [UNIT]`` with the fields separated by spaces
  or commas (trailing commas ignored), ``KEY`` a word of letters, digits and ``_``. Required:
  ``ROW_SPACING`` and ``COL_SPACING`` (a number and a length unit: mm, cm, m or in, spelt out or
  not) and ``UNITS`` (a pressure unit of :data:`PRESSURE_UNITS`, e.g. ``KPa``; raw sensel counts
  are refused). ``ROWS`` and ``COLS``, when present, must match every frame. Any other key
  (``DATA_TYPE``, ``SENSEL_AREA``, ``NOISE_THRESHOLD``, ``SECONDS_PER_FRAME``, ...) is read and
  ignored; lines ``@@`` and blank lines are ignored;
* then one or more frames: a line ``Frame N`` (N an integer; anything after it, e.g. a time stamp,
  is ignored) followed by the frame's rows, one line each, cells separated by commas (or semicolons
  / whitespace as above); a cell is a number >= 0 or ``B`` (a sensel outside the sensor's outline,
  read as 0);
* ``frame`` selects what is compared: an integer (the frame numbered so in the file),
  ``"max_force"`` (default: the frame with the largest total force, i.e. the loaded instant) or
  ``"peak"`` (each sensel's maximum over all frames, the "peak pressure picture"; it mixes instants,
  so it is not a state a quasi-static model can be compared with exactly).

Anything else is refused with a :class:`MeasuredFileError` naming the file, the line and what was
expected.

Geometry and alignment
----------------------
Sensor (r, c) of a measured grid (r = line / row index from 0, c = cell / column index) has its
centre at the platform coordinates ``q = ((r + 1/2) row_pitch, (c + 1/2) col_pitch)`` (mm). The
simulated grid (``sensor_grid.csv``, :func:`footfe.results.plantar.sensor_grid`) is in the foot
frame: x anterior, y lateral (mm). Alignment finds the rigid 2-D map

    foot = R(angle) diag(1, m) q + t,    m = -1 when mirrored, +1 otherwise,

so the un-mirrored, zero-angle orientation is "row index towards the toes, column index towards
the lateral side"; any other layout of the export is a rotation or a mirror of it (a left foot on a
platform compared with footfe's right-foot convention is mirrored), which the registration finds.

Registration maximises agreement with the simulated grid in the least-squares sense: it minimises
``sum (S - M~)^2 / sum S^2`` over the simulated grid's lattice, extended to hold the whole
transformed measured footprint, where S is the simulated sensor pressure and M~ the bilinear
interpolant of the measured sensors (zero outside the platform) at the lattice cell centres.
Starting points: the centres of pressure matched, and the principal axes of the two pressure
distributions matched at 0, 90, 180 and 270 deg (and each mirror choice when ``mirror="auto"``);
each start is refined by Nelder-Mead, the best is kept and all are reported.

The aligned measured grid is then resampled onto the simulated grid conserving force: every measured
sensor is split into sub-cells no larger than 1/8 of the simulated pitch, each carrying its share
of the sensor's force (pressure x sensor area), and each sub-cell's force goes to the simulated
sensor its centre falls in. The total force is conserved exactly (what falls outside the simulated
grid is reported as ``force_outside_grid_N``), and when the two grids coincide after the transform
(same pitch, whole-sensor shifts, multiples of 90 deg) the resampling is exact.

Comparison
----------
Differences are simulated - measured (kPa; positive: the model over-predicts). Loaded cells are
those where either pressure exceeds ``threshold_kPa``; RMSE and correlation are over loaded cells
(per region: over the region's loaded cells); contact area counts the cells above the threshold.
Each simulated sensor takes the plantar region (footfe.results.plantar.REGIONS) of the nearest
plantar skin node in ``plantar.csv``, or ``outside`` when no node lies within max(pitch, 1.5 x the
median node spacing). Forces N, pressures kPa, areas mm^2, lengths mm, angles deg.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from footfe.errors import FootFEError

#: pressure unit (lower case, spaces removed) -> kPa
PRESSURE_UNITS: dict[str, float] = {
    "kpa": 1.0, "pa": 1e-3, "hpa": 0.1, "mpa": 1e3, "n/mm2": 1e3, "n/mm^2": 1e3, "n/cm2": 10.0, "n/cm^2": 10.0,
    "kg/cm2": 98.0665, "kg/cm^2": 98.0665, "kgf/cm2": 98.0665, "kgf/cm^2": 98.0665, "psi": 6.894757293168361,
    "mmhg": 0.13332236842105263, "bar": 100.0, "mbar": 0.1,
}
#: length unit -> mm
LENGTH_UNITS: dict[str, float] = {
    "mm": 1.0, "millimeter": 1.0, "millimeters": 1.0, "millimetre": 1.0, "millimetres": 1.0,
    "cm": 10.0, "centimeter": 10.0, "centimeters": 10.0, "centimetre": 10.0, "centimetres": 10.0,
    "m": 1000.0, "meter": 1000.0, "meters": 1000.0, "metre": 1000.0, "metres": 1000.0,
    "in": 25.4, "inch": 25.4, "inches": 25.4,
}
FORMATS = ("matrix", "tekscan")


class MeasuredFileError(FootFEError, ValueError):
    """A measured-pressure file that cannot be read as the documented layout (names file, line, expectation)."""


@dataclass
class MeasuredGrid:
    """One measured pressure frame on a rectangular sensor grid (see the module docstring for the geometry)."""

    pressure_kPa: np.ndarray  # (n_rows, n_cols)
    row_pitch_mm: float
    col_pitch_mm: float
    source: str = ""
    format: str = "matrix"
    unit: str = "kPa"  # the unit the file was written in
    frame: int | str | None = None
    n_frames: int = 1
    header: dict = field(default_factory=dict)

    @property
    def sensor_area_mm2(self) -> float:
        return self.row_pitch_mm * self.col_pitch_mm

    @property
    def force_N(self) -> float:
        return float(self.pressure_kPa.sum() * self.sensor_area_mm2 * 1e-3)

    def centres(self) -> np.ndarray:
        """Platform coordinates (mm) of the sensor centres, (n_rows, n_cols, 2)."""
        r = (np.arange(self.pressure_kPa.shape[0]) + 0.5) * self.row_pitch_mm
        c = (np.arange(self.pressure_kPa.shape[1]) + 0.5) * self.col_pitch_mm
        return np.stack(np.meshgrid(r, c, indexing="ij"), axis=-1)


# ----------------------------------------------------------------------------------- reading


def _err(path, line: int | None, msg: str) -> MeasuredFileError:
    where = f"{path}, line {line}" if line is not None else f"{path}"
    return MeasuredFileError(f"{where}: {msg}")


def _split(line: str) -> list[str]:
    if ";" in line:
        cells = [c.strip().replace(",", ".") for c in line.split(";")]
    elif "," in line:
        cells = [c.strip() for c in line.split(",")]
    else:
        cells = line.split()
    if len(cells) > 1 and cells[-1] == "":
        cells = cells[:-1]  # a trailing separator
    return cells


def _parse_row(path, lineno: int, line: str, blank_cells: tuple[str, ...] = ()) -> np.ndarray:
    cells = _split(line)
    if blank_cells:
        cells = ["0" if c in blank_cells else c for c in cells]
    try:
        row = np.array(cells, dtype=float)
    except ValueError:
        for k, c in enumerate(cells, start=1):
            try:
                float(c)
            except ValueError:
                what = "an empty cell" if c == "" else f"{c[:40]!r}"
                extra = " or B (outside the sensor)" if blank_cells else ""
                raise _err(path, lineno, f"column {k}: {what} is not a number; expected a pressure >= 0{extra}") from None
        raise
    bad = np.flatnonzero(~np.isfinite(row))
    if len(bad):
        raise _err(path, lineno, f"column {bad[0] + 1}: {cells[bad[0]]!r} is not a finite number")
    neg = np.flatnonzero(row < 0)
    if len(neg):
        raise _err(path, lineno, f"column {neg[0] + 1}: negative pressure {row[neg[0]]:g}; expected a pressure >= 0 "
                                 "(subtract the offset / zero the platform before exporting)")
    return row


def _stack(path, rows: list[np.ndarray], linenos: list[int]) -> np.ndarray:
    n = len(rows[0])
    for r, ln in zip(rows, linenos):
        if len(r) != n:
            raise _err(path, ln, f"ragged matrix: {len(r)} cells, expected {n} as in line {linenos[0]} (every row needs the same number of cells)")
    return np.vstack(rows)


def pressure_factor(unit: str, path="<units>", line: int | None = None) -> float:
    """kPa per ``unit`` (case-insensitive, spaces ignored)."""
    key = unit.strip().lower().replace(" ", "")
    if key in PRESSURE_UNITS:
        return PRESSURE_UNITS[key]
    hint = " (raw sensel values are not pressures: export calibrated pressure)" if key in ("raw", "rawsum", "counts") else ""
    raise _err(path, line, f"unknown pressure unit {unit!r}{hint}; known: {', '.join(sorted(PRESSURE_UNITS))}")


def _pitches(pitch, path) -> tuple[float, float]:
    if pitch is None:
        raise _err(path, None, "a plain matrix holds no sensor pitch: pass the pitch in mm (--pitch 5, or "
                               "--pitch 5.08,7.62 for row and column spacing)")
    p = np.atleast_1d(np.asarray(pitch, float)).ravel()
    if len(p) == 1:
        p = np.array([p[0], p[0]])
    if len(p) != 2 or not np.all(np.isfinite(p)) or np.any(p <= 0):
        raise _err(path, None, f"sensor pitch must be one or two positive numbers (mm), got {pitch!r}")
    return float(p[0]), float(p[1])


def read_matrix(path: str | Path, pitch, units: str = "kPa") -> MeasuredGrid:
    """Read a plain ASCII matrix (layout in the module docstring). ``pitch``: mm, one or (row, col)."""
    path = Path(path)
    row_pitch, col_pitch = _pitches(pitch, path)
    factor = pressure_factor(units, path)
    rows, linenos = [], []
    blank_after: int | None = None
    for lineno, raw in enumerate(_read_lines(path), start=1):
        s = raw.strip()
        if s.startswith(("#", "%")):
            continue
        if not s:
            if rows and blank_after is None:
                blank_after = lineno
            continue
        if blank_after is not None:
            raise _err(path, blank_after, "blank line between matrix rows; a plain matrix is one frame "
                                          "(several frames: use --format tekscan with 'Frame N' lines)")
        rows.append(_parse_row(path, lineno, s))
        linenos.append(lineno)
    if not rows:
        raise _err(path, None, "no matrix rows found (expected lines of numbers separated by commas, semicolons or spaces)")
    p = _stack(path, rows, linenos) * factor
    return MeasuredGrid(p, row_pitch, col_pitch, str(path), "matrix", units)


def _read_lines(path: Path) -> list[str]:
    if not path.is_file():
        raise MeasuredFileError(f"measured pressure file {str(path)!r} does not exist")
    data = path.read_bytes()
    if b"\x00" in data[:4096]:
        raise _err(path, None, "binary file; expected an ASCII export")
    return data.decode("utf-8-sig", errors="replace").splitlines()


_KEY = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)(?:[\s,]+(.*?))?[\s,]*$")
_FRAME = re.compile(r"^frame\b[\s,:]*(\S*)", re.IGNORECASE)


def read_tekscan(path: str | Path, frame: int | str = "max_force", pitch=None) -> MeasuredGrid:
    """Read a Tekscan-style ASCII / CSV export (layout in the module docstring)."""
    path = Path(path)
    lines = _read_lines(path)
    header: dict[str, tuple[list[str], int]] = {}
    frames: list[tuple[int, int, list[np.ndarray], list[int]]] = []  # (number, line, rows, row lines)
    for lineno, raw in enumerate(lines, start=1):
        s = raw.strip()
        if not s or s.strip(",") == "" or s == "@@":
            continue
        m = _FRAME.match(s)
        if m:
            tok = m.group(1).strip(",")
            try:
                num = int(tok)
            except ValueError:
                raise _err(path, lineno, f"expected 'Frame N' with an integer N, got {s[:60]!r}") from None
            frames.append((num, lineno, [], []))
            continue
        if not frames:
            km = _KEY.match(s)
            if km is None:
                raise _err(path, lineno, f"expected a header line 'KEY VALUE [UNIT]' (e.g. 'ROW_SPACING 0.508 cm') or "
                                         f"'Frame 1' before the data, got {s[:60]!r}")
            vals = [v for v in re.split(r"[\s,]+", km.group(2) or "") if v]
            header[km.group(1).upper()] = (vals, lineno)
            continue
        frames[-1][2].append(_parse_row(path, lineno, s, blank_cells=("B", "b")))
        frames[-1][3].append(lineno)

    def spacing(key: str) -> float:
        if key not in header:
            raise _err(path, None, f"no {key} header line before the first frame (expected e.g. '{key} 0.508 cm'); "
                                   "the sensor pitch is required")
        vals, ln = header[key]
        if len(vals) != 2:
            raise _err(path, ln, f"{key}: expected a number and a length unit (mm, cm, m, in), got {' '.join(vals)!r}")
        try:
            v = float(vals[0])
        except ValueError:
            raise _err(path, ln, f"{key}: {vals[0]!r} is not a number") from None
        unit = vals[1].lower()
        if unit not in LENGTH_UNITS:
            raise _err(path, ln, f"{key}: unknown length unit {vals[1]!r}; known: mm, cm, m, in")
        if not (v > 0 and math.isfinite(v)):
            raise _err(path, ln, f"{key}: the spacing must be > 0, got {vals[0]}")
        return v * LENGTH_UNITS[unit]

    row_pitch, col_pitch = spacing("ROW_SPACING"), spacing("COL_SPACING")
    if pitch is not None:
        given = _pitches(pitch, path)
        if not np.allclose(given, (row_pitch, col_pitch), rtol=1e-6):
            raise _err(path, None, f"the pitch given ({given[0]:g}, {given[1]:g} mm) contradicts the file's "
                                   f"ROW_SPACING / COL_SPACING ({row_pitch:g}, {col_pitch:g} mm); leave the pitch out")
    if "UNITS" not in header:
        raise _err(path, None, "no UNITS header line before the first frame (expected e.g. 'UNITS KPa')")
    uvals, uline = header["UNITS"]
    if not uvals:
        raise _err(path, uline, "UNITS: expected a pressure unit, e.g. 'UNITS KPa'")
    unit = " ".join(uvals)
    factor = pressure_factor(unit, path, uline)
    if not frames:
        raise _err(path, None, "no 'Frame N' line: expected the header, then 'Frame 1' and the frame's rows")
    expect = {}
    for key in ("ROWS", "COLS"):
        if key in header:
            vals, ln = header[key]
            try:
                expect[key] = int(vals[0])
            except (ValueError, IndexError):
                raise _err(path, ln, f"{key}: expected an integer, got {' '.join(vals)!r}") from None
    mats = []
    for num, ln, rows, row_lines in frames:
        if not rows:
            raise _err(path, ln, f"Frame {num} has no rows")
        a = _stack(path, rows, row_lines)
        if "ROWS" in expect and a.shape[0] != expect["ROWS"]:
            raise _err(path, ln, f"Frame {num} has {a.shape[0]} rows, the header says ROWS {expect['ROWS']}")
        if "COLS" in expect and a.shape[1] != expect["COLS"]:
            raise _err(path, row_lines[0], f"Frame {num} has {a.shape[1]} columns, the header says COLS {expect['COLS']}")
        if mats and a.shape != mats[0].shape:
            raise _err(path, ln, f"Frame {num} is {a.shape[0]} x {a.shape[1]}, the first frame {mats[0].shape[0]} x {mats[0].shape[1]}")
        mats.append(a)
    stack = np.stack(mats) * factor
    numbers = [f[0] for f in frames]
    if frame == "max_force":
        k = int(np.argmax(stack.sum(axis=(1, 2))))
        p, chosen = stack[k], numbers[k]
    elif frame == "peak":
        p, chosen = stack.max(axis=0), "peak"
    else:
        try:
            want = int(frame)
        except (TypeError, ValueError):
            raise MeasuredFileError(f"frame must be an integer frame number, 'max_force' or 'peak', got {frame!r}") from None
        if want not in numbers:
            raise _err(path, None, f"no Frame {want} in the file; frames {numbers[0]}..{numbers[-1]}")
        k = numbers.index(want)
        p, chosen = stack[k], want
    hdr = {k: " ".join(v) for k, (v, _) in header.items()}
    return MeasuredGrid(p, row_pitch, col_pitch, str(path), "tekscan", unit, chosen, len(mats), hdr)


def read_measured(path: str | Path, format: str = "matrix", pitch=None, units: str = "kPa",
                  frame: int | str = "max_force") -> MeasuredGrid:
    """Read a measured plantar pressure file of ``format`` (``matrix`` or ``tekscan``)."""
    if format == "matrix":
        return read_matrix(path, pitch, units)
    if format == "tekscan":
        return read_tekscan(path, frame, pitch)
    raise MeasuredFileError(f"unknown measured-pressure format {format!r}; known: {', '.join(FORMATS)}")


# ----------------------------------------------------------------------------------- alignment


@dataclass
class Alignment:
    """foot = R(angle_deg) diag(1, -1 if mirrored else 1) q + translation_mm (q: platform coordinates)."""

    angle_deg: float
    translation_mm: np.ndarray
    mirrored: bool
    objective: float = float("nan")  # sum (S - M~)^2 / sum S^2 at the optimum
    candidates: list[dict] = field(default_factory=list)

    @property
    def matrix(self) -> np.ndarray:
        a = math.radians(self.angle_deg)
        R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        return R @ np.diag([1.0, -1.0 if self.mirrored else 1.0])

    def to_foot(self, q: np.ndarray) -> np.ndarray:
        return np.asarray(q, float) @ self.matrix.T + self.translation_mm

    def to_platform(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x, float) - self.translation_mm) @ self.matrix

    def as_dict(self) -> dict:
        return {"angle_deg": self.angle_deg, "translation_mm": [float(v) for v in self.translation_mm],
                "mirrored": self.mirrored, "objective": self.objective,
                "convention": "foot (x anterior, y lateral) = R(angle) diag(1, -1 if mirrored else 1) q + t; "
                              "q = ((row + 1/2) row_pitch, (col + 1/2) col_pitch)",
                "candidates": self.candidates}


def _moments(points: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, float]:
    """Weighted centroid and angle (rad) of the major principal axis of a 2-D distribution."""
    W = w.sum()
    c = (points * w[:, None]).sum(0) / W
    d = points - c
    cov = np.einsum("n,ni,nj->ij", w, d, d) / W
    v = np.linalg.eigh(cov)[1][:, -1]
    return c, math.atan2(v[1], v[0])


def sample_measured(meas: MeasuredGrid, align: Alignment, x: np.ndarray) -> np.ndarray:
    """Bilinear interpolant of the measured sensor pressures (kPa, zero beyond the platform) at foot points x (n, 2)."""
    from scipy.ndimage import map_coordinates

    q = align.to_platform(x)
    idx = np.stack([q[:, 0] / meas.row_pitch_mm - 0.5, q[:, 1] / meas.col_pitch_mm - 0.5])
    return map_coordinates(meas.pressure_kPa, idx, order=1, mode="grid-constant", cval=0.0)


def register(meas: MeasuredGrid, sim_kPa: np.ndarray, x_edges: np.ndarray, y_edges: np.ndarray,
             mirror: bool | str = "auto") -> Alignment:
    """Rigid 2-D transform (rotation, translation, optional mirror) putting ``meas`` on the simulated grid
    (``sim_kPa`` (ny, nx), kPa, cells spanning x_edges / y_edges). See the module docstring."""
    from scipy.optimize import minimize

    sim = np.asarray(sim_kPa, float)
    P = meas.pressure_kPa
    if not np.any(P > 0):
        raise FootFEError(f"{meas.source}: the measured frame carries no pressure (all cells are 0)")
    if not np.any(sim > 0):
        raise FootFEError("the simulated sensor grid carries no pressure: nothing to align the measurement to")
    pitch = float(x_edges[1] - x_edges[0])
    x0, y0 = float(x_edges[0]), float(y_edges[0])
    ny, nx = sim.shape
    xc = 0.5 * (x_edges[:-1] + x_edges[1:])
    yc = 0.5 * (y_edges[:-1] + y_edges[1:])
    X, Y = np.meshgrid(xc, yc)  # (ny, nx)
    sw = sim.ravel() > 0
    sim_pts = np.column_stack([X.ravel(), Y.ravel()])[sw]
    cs, phis = _moments(sim_pts, sim.ravel()[sw])
    norm = float((sim**2).sum())
    q = meas.centres().reshape(-1, 2)
    mw = P.ravel() > 0
    cm, phim = _moments(q[mw], P.ravel()[mw])
    # the measured footprint's corners (platform) for the extended evaluation lattice
    R_, C_ = P.shape[0] * meas.row_pitch_mm, P.shape[1] * meas.col_pitch_mm
    corners = np.array([[0, 0], [R_, 0], [0, C_], [R_, C_]], float)

    def objective(params, mirrored):
        al = Alignment(params[0], np.array(params[1:3]), mirrored)
        cf = al.to_foot(corners)
        lo = np.floor((np.minimum(cf.min(0), [x0, y0]) - np.array([x0, y0])) / pitch).astype(int) - 1
        hi = np.ceil((np.maximum(cf.max(0), [x_edges[-1], y_edges[-1]]) - np.array([x0, y0])) / pitch).astype(int) + 1
        # the lattice part outside the simulated grid: S = 0 there, so only M~^2 counts
        ii = np.arange(lo[0], hi[0])
        jj = np.arange(lo[1], hi[1])
        I, J = np.meshgrid(ii, jj)
        inside = (I >= 0) & (I < nx) & (J >= 0) & (J < ny)
        pts = np.column_stack([x0 + (I.ravel() + 0.5) * pitch, y0 + (J.ravel() + 0.5) * pitch])
        m = sample_measured(meas, al, pts).reshape(I.shape)
        s = np.zeros_like(m)
        s[inside] = sim[J[inside], I[inside]]
        return float(((s - m) ** 2).sum() / norm)

    mirrors = [False, True] if mirror == "auto" else [bool(mirror)]
    cands = []
    for mi in mirrors:
        sign = -1.0 if mi else 1.0
        phim_f = math.atan2(sign * math.sin(phim), math.cos(phim))  # the measured axis after the mirror
        for k in range(4):
            ang = math.degrees(phis - phim_f) + 90.0 * k
            ang = (ang + 180.0) % 360.0 - 180.0
            A = Alignment(ang, np.zeros(2), mi).matrix
            t = cs - A @ cm
            x_init = np.array([ang, t[0], t[1]])
            simplex = x_init + np.array([[0, 0, 0], [8.0, 0, 0], [0, pitch, 0], [0, 0, pitch]])
            res = minimize(objective, x_init, args=(mi,), method="Nelder-Mead",
                           options={"initial_simplex": simplex, "xatol": 1e-4, "fatol": 1e-12, "maxiter": 4000, "maxfev": 8000})
            cands.append({"mirrored": mi, "start_angle_deg": ang, "angle_deg": float((res.x[0] + 180.0) % 360.0 - 180.0),
                          "translation_mm": [float(res.x[1]), float(res.x[2])], "objective": float(res.fun)})
    best = min(cands, key=lambda c: c["objective"])
    return Alignment(best["angle_deg"], np.array(best["translation_mm"]), best["mirrored"], best["objective"], cands)


def resample_conservative(meas: MeasuredGrid, align: Alignment, x_edges: np.ndarray, y_edges: np.ndarray,
                          subdivisions: int | None = None, smooth: bool = True) -> tuple[np.ndarray, float]:
    """The aligned measured pressure on the simulated grid (ny, nx) kPa, conserving force, and the force (N)
    that falls outside the grid. Each measured sensor is split into sub-cells no larger than
    pitch / 8 (or ``subdivisions`` per side) whose forces go to the simulated sensor holding their centre."""
    pitch = float(x_edges[1] - x_edges[0])
    nx, ny = len(x_edges) - 1, len(y_edges) - 1
    P = meas.pressure_kPa
    sr = subdivisions or max(1, math.ceil(meas.row_pitch_mm / (pitch / 8.0)))
    sc = subdivisions or max(1, math.ceil(meas.col_pitch_mm / (pitch / 8.0)))
    r, c = np.nonzero(P > 0)
    ur = (np.arange(sr) + 0.5) / sr
    uc = (np.arange(sc) + 0.5) / sc
    shape = (len(r), sr, sc)
    ir = np.broadcast_to(r[:, None, None] + ur[None, :, None], shape)  # fractional row / column index
    ic = np.broadcast_to(c[:, None, None] + uc[None, None, :], shape)
    if smooth:
        # the sensor's force shared by the bilinear interpolant of the sensor values, renormalised per sensor
        from scipy.ndimage import map_coordinates

        w = np.maximum(map_coordinates(P, [ir.ravel() - 0.5, ic.ravel() - 0.5], order=1, mode="nearest"), 0.0).reshape(shape)
        s = w.sum(axis=(1, 2), keepdims=True)
        w = np.where(s > 0, w / np.where(s > 0, s, 1.0), 1.0 / (sr * sc))
    else:
        w = np.full(shape, 1.0 / (sr * sc))
    fs = (w * (P[r, c] * meas.sensor_area_mm2 * 1e-3)[:, None, None]).ravel()  # N per sub-cell
    q = np.column_stack([ir.ravel() * meas.row_pitch_mm, ic.ravel() * meas.col_pitch_mm])
    x = align.to_foot(q)
    i = np.floor((x[:, 0] - x_edges[0]) / pitch).astype(np.int64)
    j = np.floor((x[:, 1] - y_edges[0]) / pitch).astype(np.int64)
    inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
    force = np.bincount(j[inside] * nx + i[inside], weights=fs[inside], minlength=nx * ny).reshape(ny, nx)
    return force / pitch**2 * 1e3, float(fs[~inside].sum())


# ----------------------------------------------------------------------------------- comparison


def cell_regions(x_edges: np.ndarray, y_edges: np.ndarray, node_xy: np.ndarray, node_region: np.ndarray) -> np.ndarray:
    """Region name per simulated sensor (ny, nx): that of the nearest plantar node, ``outside`` beyond reach."""
    from scipy.spatial import cKDTree

    pitch = float(x_edges[1] - x_edges[0])
    xc = 0.5 * (x_edges[:-1] + x_edges[1:])
    yc = 0.5 * (y_edges[:-1] + y_edges[1:])
    X, Y = np.meshgrid(xc, yc)
    tree = cKDTree(node_xy)
    spacing = float(np.median(tree.query(node_xy, k=2)[0][:, 1])) if len(node_xy) > 1 else pitch
    d, k = tree.query(np.column_stack([X.ravel(), Y.ravel()]))
    reach = max(pitch, 1.5 * spacing)
    out = np.asarray(node_region, dtype=object)[k]
    out[d > reach] = "outside"
    return out.reshape(X.shape)


def read_plantar_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(xy (n, 2) mm, region (n,)) of the plantar skin nodes written by ``footfe run`` (plantar.csv)."""
    path = Path(path)
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows or not {"x_anterior_mm", "y_lateral_mm", "region"} <= set(rows[0]):
        raise FootFEError(f"{path}: expected footfe's plantar.csv (columns node, x_anterior_mm, y_lateral_mm, ..., region)")
    xy = np.array([[float(r["x_anterior_mm"]), float(r["y_lateral_mm"])] for r in rows])
    return xy, np.array([r["region"] for r in rows], dtype=object)


def _stats(sim: np.ndarray, meas: np.ndarray, mask: np.ndarray, cell_area: float, threshold: float) -> dict:
    s, m = sim[mask], meas[mask]
    loaded = (s > threshold) | (m > threshold)
    d = (s - m)[loaded]
    out = {
        "simulated_peak_kPa": float(s.max()) if s.size else 0.0,
        "measured_peak_kPa": float(m.max()) if m.size else 0.0,
        "simulated_force_N": float(s.sum() * cell_area * 1e-3),
        "measured_force_N": float(m.sum() * cell_area * 1e-3),
        "simulated_contact_area_mm2": float((s > threshold).sum() * cell_area),
        "measured_contact_area_mm2": float((m > threshold).sum() * cell_area),
        "loaded_cells": int(loaded.sum()),
        "rmse_kPa": float(np.sqrt(np.mean(d**2))) if d.size else 0.0,
    }
    out["peak_difference_kPa"] = out["simulated_peak_kPa"] - out["measured_peak_kPa"]
    out["force_difference_N"] = out["simulated_force_N"] - out["measured_force_N"]
    return out


def compare_grids(sim_kPa: np.ndarray, meas_kPa: np.ndarray, x_edges: np.ndarray, y_edges: np.ndarray,
                  regions: np.ndarray | None = None, threshold_kPa: float = 10.0) -> dict:
    """Totals and per-region statistics of two pressure grids on the same cells (kPa)."""
    from footfe.results.plantar import REGIONS

    pitch = float(x_edges[1] - x_edges[0])
    area = pitch**2
    sim, meas = np.asarray(sim_kPa, float), np.asarray(meas_kPa, float)
    everything = np.ones(sim.shape, bool)
    total = _stats(sim, meas, everything, area, threshold_kPa)
    loaded = (sim > threshold_kPa) | (meas > threshold_kPa)
    s, m = sim[loaded], meas[loaded]
    total["correlation"] = float(np.corrcoef(s, m)[0, 1]) if loaded.sum() > 2 and s.std() > 0 and m.std() > 0 else float("nan")
    total["nrmse_of_measured_peak"] = total["rmse_kPa"] / total["measured_peak_kPa"] if total["measured_peak_kPa"] > 0 else float("nan")
    xc = 0.5 * (x_edges[:-1] + x_edges[1:])
    yc = 0.5 * (y_edges[:-1] + y_edges[1:])
    X, Y = np.meshgrid(xc, yc)
    for name, g in (("simulated", sim), ("measured", meas)):
        w = g.sum()
        total[f"{name}_cop_mm"] = [float((X * g).sum() / w), float((Y * g).sum() / w)] if w > 0 else [float("nan")] * 2
    total["cop_offset_mm"] = float(np.hypot(*np.subtract(total["simulated_cop_mm"], total["measured_cop_mm"])))
    out = {"threshold_kPa": threshold_kPa, "pitch_mm": pitch, "totals": total, "regions": {}}
    if regions is not None:
        for r in (*REGIONS, "outside"):
            mask = regions == r
            if mask.any():
                out["regions"][r] = _stats(sim, meas, mask, area, threshold_kPa)
    return out


def plot_error_map(path, sim_kPa: np.ndarray, meas_kPa: np.ndarray, x_edges: np.ndarray, y_edges: np.ndarray,
                   regions: np.ndarray | None = None, title: str = "") -> None:
    """Three panels on the simulated grid: simulated, aligned measured (same kPa scale) and simulated - measured."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    diff = sim_kPa - meas_kPa
    vmax = max(float(sim_kPa.max()), float(meas_kPa.max()), 1e-9)
    dmax = max(float(np.abs(diff).max()), 0.01 * vmax)  # a near-perfect match is not painted as noise at full scale
    ext = (y_edges[0], y_edges[-1], x_edges[0], x_edges[-1])  # horizontal: lateral, vertical: anterior
    fig, axes = plt.subplots(1, 3, figsize=(10.5, 6.8), dpi=110, sharey=True)
    panels = [(sim_kPa, "simulated", "jet", 0.0, vmax), (meas_kPa, "measured (aligned)", "jet", 0.0, vmax),
              (diff, "simulated - measured", "RdBu_r", -dmax, dmax)]
    for ax, (g, name, cmap, lo, hi) in zip(axes, panels):
        im = ax.imshow(g.T, origin="lower", extent=ext, cmap=cmap, vmin=lo, vmax=hi, interpolation="nearest", aspect="equal")
        fig.colorbar(im, ax=ax, label="kPa", shrink=0.6)
        if regions is not None:
            yc = 0.5 * (y_edges[:-1] + y_edges[1:])
            xc = 0.5 * (x_edges[:-1] + x_edges[1:])
            for r in np.unique(regions):
                if r == "outside":
                    continue
                mask = (regions == r).astype(float).T
                if mask.sum() >= 2:
                    ax.contour(yc, xc, mask, levels=[0.5], colors="k", linewidths=0.5)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("medial - lateral (mm)")
    axes[0].set_ylabel("posterior - anterior (mm)")
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def compare_with_measured(case_dir: str | Path, measured: str | Path | MeasuredGrid, format: str = "matrix",
                          pitch=None, units: str = "kPa", frame: int | str = "max_force", mirror: bool | str = "auto",
                          threshold_kPa: float = 10.0, prefix: str | None = None) -> dict:
    """Read a measured pressure file, align it to the case's simulated sensor grid and write, into the case folder:

    * ``measured_comparison.json`` -- source, alignment, totals and per-region statistics;
    * ``measured_comparison.csv`` -- one row per region (and ``total``): peaks, forces, areas, RMSE;
    * ``measured_aligned.csv`` -- the aligned, force-conserving resampled measurement, in the
      ``sensor_grid.csv`` layout (kPa); ``measured_difference.csv`` -- simulated - measured, same layout;
    * ``measured_error.png`` -- simulated, measured and difference maps (kPa).

    A case that did not converge has ``INCOMPLETE_sensor_grid.csv`` (its last converged state):
    ``prefix`` None takes that when no finished grid is there, and every file written carries the
    same prefix, so no comparison of an unfinished case can pass for a result.

    Returns the JSON content."""
    from footfe.results.fields import INCOMPLETE
    from footfe.results.plantar import read_sensor_grid_csv, write_sensor_grid_csv

    cdir = Path(case_dir)
    if prefix is None:
        prefix = INCOMPLETE if not (cdir / "sensor_grid.csv").exists() and (cdir / f"{INCOMPLETE}sensor_grid.csv").exists() else ""
    grid_file = cdir / f"{prefix}sensor_grid.csv"
    if not grid_file.exists():
        raise FootFEError(f"{cdir} has no {grid_file.name}: is it a case folder of a 'footfe run' with a pad?")
    sim_MPa, xe, ye = read_sensor_grid_csv(grid_file)
    sim = sim_MPa * 1e3
    mg = measured if isinstance(measured, MeasuredGrid) else read_measured(measured, format, pitch, units, frame)
    al = register(mg, sim, xe, ye, mirror)
    aligned, outside = resample_conservative(mg, al, xe, ye)
    regions = None
    if (cdir / f"{prefix}plantar.csv").exists():
        xy, reg = read_plantar_csv(cdir / f"{prefix}plantar.csv")
        regions = cell_regions(xe, ye, xy, reg)
    stats = compare_grids(sim, aligned, xe, ye, regions, threshold_kPa)
    src = Path(mg.source)
    result = {
        "measured": {"file": str(src.resolve()) if src.exists() else mg.source,
                     "sha256": _sha256(src) if src.is_file() else None, "format": mg.format, "unit_in_file": mg.unit,
                     "row_pitch_mm": mg.row_pitch_mm, "col_pitch_mm": mg.col_pitch_mm, "shape": list(mg.pressure_kPa.shape),
                     "frame": mg.frame, "frames_in_file": mg.n_frames, "force_N": mg.force_N,
                     "peak_kPa": float(mg.pressure_kPa.max())},
        "alignment": al.as_dict(),
        "force_outside_grid_N": outside,
        "difference": "simulated - measured",
        **stats,
        "files": [prefix + f for f in ("measured_comparison.json", "measured_comparison.csv", "measured_aligned.csv",
                                       "measured_difference.csv", "measured_error.png")],
    }
    write_sensor_grid_csv(cdir / f"{prefix}measured_aligned.csv", aligned * 1e-3, xe, ye)
    write_sensor_grid_csv(cdir / f"{prefix}measured_difference.csv", (sim - aligned) * 1e-3, xe, ye)
    cols = ["simulated_peak_kPa", "measured_peak_kPa", "peak_difference_kPa", "simulated_force_N", "measured_force_N",
            "force_difference_N", "simulated_contact_area_mm2", "measured_contact_area_mm2", "rmse_kPa", "loaded_cells"]
    with open(cdir / f"{prefix}measured_comparison.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["region", *cols])
        for name, st in [("total", stats["totals"]), *stats["regions"].items()]:
            w.writerow([name, *(f"{st[c]:.6g}" if isinstance(st[c], float) else st[c] for c in cols)])
    t = stats["totals"]
    plot_error_map(cdir / f"{prefix}measured_error.png", sim, aligned, xe, ye, regions,
                   f"{src.name}: RMSE {t['rmse_kPa']:.1f} kPa over loaded cells, peak {t['simulated_peak_kPa']:.0f} (model) / "
                   f"{t['measured_peak_kPa']:.0f} (measured) kPa, rotation {al.angle_deg:.1f} deg{', mirrored' if al.mirrored else ''}")
    (cdir / f"{prefix}measured_comparison.json").write_text(json.dumps(_jsonable(result), indent=2))
    return result


def _jsonable(v):
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, np.generic):
        return _jsonable(v.item())
    return v
