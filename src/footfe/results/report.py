"""A self-contained HTML report of a results folder (pictures inlined as base64, no external files).

``footfe report DIR`` regenerates it from the files a run wrote (summary.json and each case's
summary.json and PNG maps), so it never needs the model in memory.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

from footfe.results.fields import result_prefix

#: Published in-vivo ranges for comparison (barefoot walking, peak plantar pressure, kPa).
IN_VIVO = {
    "MTH2": (360.0, 100.0, "barefoot in-vivo MTH2 peak pressure, mean +- SD, as quoted in footfe issue 5 (a soft pad should give less)"),
}


def _img(path: Path, width: str = "32%") -> str:
    if not path.exists():
        return "<p><em>(no picture)</em></p>"
    data = base64.b64encode(path.read_bytes()).decode()
    return f'<img alt="{html.escape(path.stem)}" src="data:image/png;base64,{data}" style="max-width:{width}">'


def _table(rows: list[list], head: list[str]) -> str:
    th = "".join(f"<th>{html.escape(str(h))}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_fmt(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>"


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _convergence_svg(conv: list[dict]) -> str:
    """Residual per Newton iteration over the whole run (log scale), as inline SVG."""
    import math

    pts = [r for inc in conv for r in inc.get("residuals_N", []) if r > 0]
    if not pts:
        return "<p><em>(no iterations recorded)</em></p>"
    w, h = 640, 200
    lo, hi = math.log10(min(pts)), math.log10(max(pts))
    span = max(hi - lo, 1e-9)
    coords = " ".join(f"{5 + i * (w - 10) / max(len(pts) - 1, 1):.1f},{5 + (hi - math.log10(p)) / span * (h - 10):.1f}"
                      for i, p in enumerate(pts))
    return (f'<svg class="convergence" width="{w}" height="{h}" style="border:1px solid #ccc">'
            f'<polyline fill="none" stroke="#1f77b4" points="{coords}"/></svg>'
            f"<p>max |R| per Newton iteration (N), log scale from {min(pts):.1e} to {max(pts):.1e}; {len(pts)} iterations</p>")


def _fixed(v, digits: int) -> str:
    """Fixed-point text (no 1e-14 noise in tables of small motions); '-' for a missing value."""
    if v is None or not isinstance(v, (int, float)):
        return "-"
    out = f"{v:.{digits}f}"
    return out[1:] if out.startswith("-") and float(out) == 0 else out


def _joint_motion(jm: dict) -> str:
    if not jm:
        return "<p><em>(no joint motion recorded)</em></p>"
    rows = []
    for b, m in jm.items():
        t = m["translation_mm"]
        rel = m.get("relative") or {}
        rr = rel.get("rotation_deg", {})
        rows.append([b, m.get("proximal") or "-", *(_fixed(t[k], 3) for k in ("anterior", "lateral", "superior")),
                     _fixed(m["rotation_deg"]["angle"], 2),
                     *(_fixed(rr.get(k), 2) for k in ("angle", "dorsiflexion", "inversion", "adduction")),
                     _fixed(m["residual_rms_mm"], 4)])
    return ("<p>Rigid motion fitted to each bone's nodes (least squares). Translation: the bone centroid's displacement "
            "along the foot frame (mm). Rotations (deg) relative to the proximal neighbour, as rotation-vector components: "
            "dorsiflexion + / plantarflexion -, inversion + / eversion -, adduction + / abduction -. Residual: rms "
            "non-rigid deformation of the bone (mm).</p>"
            + _table(rows, ["bone", "proximal", "d anterior (mm)", "d lateral (mm)", "d superior (mm)", "rotation (deg)",
                            "rel. rotation (deg)", "rel. dorsiflexion", "rel. inversion", "rel. adduction", "residual rms (mm)"]))


def _tissue(st: dict) -> str:
    if not st:
        return "<p><em>(no soft-tissue strains recorded)</em></p>"
    rows = [[r, s["elements"], s["volume_mm3"], s["max_principal_peak"], s["max_principal_p95"], s["min_principal_min"],
             s["min_principal_p5"], s["max_shear_peak"], s["max_shear_p95"]] for r, s in st.items()]
    return ("<p>Logarithmic strains of the soft-tissue tets under each metatarsal head (the column within the head's "
            "footprint, below its centre); percentiles volume-weighted; max shear = (e1 - e3) / 2.</p>"
            + _table(rows, ["region", "tets", "volume (mm3)", "max principal peak", "max principal p95", "min principal min",
                            "min principal p5", "max shear peak", "max shear p95"]))


def _measured(cdir: Path, prefix: str = "") -> str:
    f = cdir / f"{prefix}measured_comparison.json"
    if not f.exists():
        return ""
    res = json.loads(f.read_text())
    a, t, m = res["alignment"], res["totals"], res["measured"]
    head = (f"<p>{html.escape(str(m['file']))} ({html.escape(str(m['format']))}, {m['shape'][0]} x {m['shape'][1]} sensors of "
            f"{m['row_pitch_mm']:.4g} x {m['col_pitch_mm']:.4g} mm" + (f", frame {html.escape(str(m['frame']))}" if m.get("frame") is not None else "")
            + f"), aligned by a rotation "
            f"of {a['angle_deg']:.2f} deg and a translation of ({a['translation_mm'][0]:.1f}, {a['translation_mm'][1]:.1f}) mm"
            f"{', mirrored' if a['mirrored'] else ''}; resampled to the simulated grid conserving force. Differences are "
            f"simulated - measured; loaded cells: either pressure above {res['threshold_kPa']:g} kPa.</p>")
    keys = ["simulated_peak_kPa", "measured_peak_kPa", "simulated_force_N", "measured_force_N", "simulated_contact_area_mm2",
            "measured_contact_area_mm2", "rmse_kPa"]
    totals = _table([["RMSE (kPa)", t["rmse_kPa"]], ["RMSE / measured peak", t["nrmse_of_measured_peak"]],
                     ["correlation", t["correlation"]], ["centre-of-pressure offset (mm)", t["cop_offset_mm"]],
                     ["force outside the simulated grid (N)", res["force_outside_grid_N"]]], ["quantity", "value"])
    regions = _table([[r, *(s[k] for k in keys)] for r, s in [("total", t), *res["regions"].items()]],
                     ["region", "model peak (kPa)", "measured peak (kPa)", "model force (N)", "measured force (N)",
                      "model area (mm2)", "measured area (mm2)", "RMSE (kPa)"])
    return ("<h3 id='measured'>Comparison with measured plantar pressure</h3>" + head + totals + regions
            + _img(cdir / f"{prefix}measured_error.png", "100%"))


def _paraview(cdir: Path) -> str:
    files = [p.name for p in (cdir / "results.pvd", cdir / "history.pvd") if p.exists()]
    if not files:
        return ""
    frames = len(list((cdir / "history").glob("trial_*.vtu"))) if (cdir / "history").exists() else 0
    return (f"<p class='paraview'>ParaView: {', '.join(html.escape(f) for f in files)}"
            + (f" (load history: {frames} converged TMF trials, time = trial number)" if frames else "") + "</p>")


def _provenance(p: dict) -> str:
    if not p:
        return ""
    git = p.get("footfe_git") or {}
    rows = [["footfe", f"{p.get('footfe_version')}" + (f" (git {git['commit'][:12]}{', modified' if git.get('modified') else ''})"
                                                      if git.get("commit") else "")],
            ["created (UTC)", p.get("created_utc")], ["python", p.get("python")], ["platform", p.get("platform")],
            *[[k, v] for k, v in (p.get("packages") or {}).items()],
            ["config.yaml sha256", p.get("config_sha256")],
            *[[k, v] for k, v in (p.get("inputs") or {}).items() if v is not None],
            *[[f"{k} sha256", v] for k, v in (p.get("mesh_sha256") or {}).items()]]
    solver = _table([[c, s.get("steps"), s.get("increments"), s.get("iterations"), s.get("cutbacks"), s.get("solve_wall_time_s")]
                     for c, s in (p.get("solver") or {}).items() if s],
                    ["case", "steps (TMF trials)", "increments", "iterations", "cutbacks", "solve wall time (s)"])
    return "<h2 id='provenance'>Provenance</h2>" + _table(rows, ["item", "value"]) + "<h3>Solver statistics</h3>" + solver


def build_report(out_dir: str | Path) -> Path:
    """Write ``out_dir/report.html`` from the results folder and return its path."""
    out = Path(out_dir)
    summary_file = out / "summary.json"
    if not summary_file.exists():
        from footfe.errors import FootFEError

        raise FootFEError(f"{out} has no summary.json: is it a footfe results folder?")
    total = json.loads(summary_file.read_text())
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>footfe report</title>",
        "<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse;margin:1em 0}"
        "td,th{border:1px solid #bbb;padding:2px 8px;text-align:right}th{background:#eee}.bad{color:#b00}</style>",
        "</head><body>",
        "<h1>footfe push-off results</h1>",
        f"<p>footfe {html.escape(str(total.get('footfe_version')))}, resolution {html.escape(str(total.get('resolution')))}, "
        f"input {html.escape(str(total.get('input', {}).get('scan')))}, wall time {total.get('wall_time_s')} s, "
        f"peak memory {total.get('peak_memory_MB')} MB.</p>",
    ]
    if not total.get("converged"):
        parts.append("<p class='bad'><strong>Not every case converged: the figures of such a case are its last "
                     "converged state, not a result.</strong></p>")
    quality = out / "mesh" / "quality.json"
    if quality.exists():
        q = json.loads(quality.read_text())
        keep = {k: v for k, v in q.items() if isinstance(v, (int, float, str, bool))}
        parts += ["<h2 id='mesh'>Mesh quality</h2>", _table([[k, v] for k, v in keep.items()], ["quantity", "value"])]
    for name, s in total.get("cases", {}).items():
        cdir = out / name
        cs = json.loads((cdir / "summary.json").read_text()) if (cdir / "summary.json").exists() else s
        g = cs["grf_N"]
        pre = result_prefix(cs["converged"])  # an unfinished case's maps are its INCOMPLETE_ files
        parts += [
            f"<h2 id='case-{html.escape(name)}'>Case {html.escape(name)}</h2>",
            f"<p>{'converged' if cs['converged'] else '<span class=bad>NOT CONVERGED</span>'}: {html.escape(cs['message'])}</p>",
            _table([["vertical GRF (N)", g["vertical"]], ["target GRF (N)", cs["target_grf_N"]], ["AP shear (N)", g["anterior"]],
                    ["ML shear (N)", g["lateral"]], ["total muscle force (N)", cs["tmf_N"]],
                    ["metatarsal 2 angle initial / loaded (deg)",
                     f"{cs['metatarsal2_angle_deg']['initial']:.1f} / {cs['metatarsal2_angle_deg']['loaded']:.1f}"]],
                   ["quantity", "value"]),
            "<h3>Muscle forces</h3>", _table([[k, v] for k, v in cs["muscle_forces_N"].items()], ["muscle", "force (N)"]),
            "<h3 id='plantar'>Plantar pressure and shear</h3>",
            _img(cdir / f"{pre}pressure.png") + _img(cdir / f"{pre}shear_ap.png") + _img(cdir / f"{pre}shear_ml.png"),
            _table([[r, m["peak_pressure_kPa"], m.get("peak_pressure_sensor_kPa", float("nan")), m["mean_pressure_kPa"],
                     m["peak_shear_kPa"], m["force_N"], m["contact_area_mm2"]]
                    for r, m in cs.get("plantar_regions", {}).items()],
                   ["region", "peak pressure (kPa)", "peak on 5 mm sensors (kPa)", "mean pressure (kPa)", "peak shear (kPa)",
                    "force (N)", "contact area (mm2)"]),
            "<h3>Comparison with published in-vivo ranges</h3>",
            # in vivo peaks are pressure-platform sensor means: the 5 mm sensor peak is the like-for-like one
            _table([[r, cs.get("plantar_regions", {}).get(r, {}).get("peak_pressure_kPa", float("nan")),
                     cs.get("plantar_regions", {}).get(r, {}).get("peak_pressure_sensor_kPa", float("nan")), f"{m:.0f} +- {sd:.0f}", src]
                    for r, (m, sd, src) in IN_VIVO.items()],
                   ["region", "footfe nodal peak (kPa)", "footfe peak on 5 mm sensors (kPa)", "in vivo (kPa)", "source"]),
            "<h3>Bone stresses</h3>",
            _table([[f"{k} *" if k.startswith("metatarsal") else k, v["peak_MPa"], v["p99_MPa"]]
                    for k, v in sorted((cs.get("von_mises_bones") or cs["von_mises_metatarsals"]).items(),
                                       key=lambda kv: not kv[0].startswith("metatarsal"))],
                   ["bone (* metatarsals, listed first)", "peak von Mises (MPa)", "99th percentile (MPa)"]),
            "<h3 id='joint-motion'>Joint motion per bone</h3>", _joint_motion(cs.get("joint_motion", {})),
            "<h3 id='soft-tissue'>Plantar soft-tissue strains under the metatarsal heads</h3>",
            _tissue(cs.get("soft_tissue_strain_under_mth", {})),
            _measured(cdir, pre),
            "<h3>Ligaments, fascia, tendons</h3>",
            _table([[k, v["max_force_N"], v["max_strain"], v["compressed_members"]] for k, v in cs.get("trusses", {}).items()],
                   ["structure", "max force (N)", "max strain", "members shortened (carry 0)"]),
            _table([[k, v["tension_N"], v["strain"], v["elongation_mm"]] for k, v in cs.get("tendons", {}).items()],
                   ["tendon (sliding over its pulleys)", "tension (N)", "strain", "elongation (mm)"]),
            _table([[k, v["elements"], v["max_force_N"], v["total_force_N"], v["max_strain"]] for k, v in cs.get("ligaments", {}).items()],
                   ["ligament", "truss elements", "max force (N)", "total force (N)", "max strain"]),
            "<h3 id='convergence'>Convergence</h3>", _convergence_svg(cs.get("convergence", [])),
            _table([[t["tmf_N"], t["grf_z_N"]] for t in cs.get("tmf_history", [])], ["TMF trial (N)", "vertical GRF (N)"]),
            _paraview(cdir),
        ]
    parts.append(_provenance(total.get("provenance", {})))
    parts.append("</body></html>")
    path = out / "report.html"
    path.write_text("\n".join(parts))
    return path
