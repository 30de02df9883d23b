"""Differences between two results folders, case by case (B - A)."""

from __future__ import annotations

import json
from pathlib import Path

from footfe.errors import FootFEError


def _load(d: Path) -> dict:
    f = Path(d) / "summary.json"
    if not f.exists():
        raise FootFEError(f"{d} has no summary.json: is it a footfe results folder?")
    return json.loads(f.read_text())


def _rows(s: dict) -> dict[str, float]:
    out = {"vertical GRF (N)": s["grf_N"]["vertical"], "AP shear (N)": s["grf_N"]["anterior"],
           "ML shear (N)": s["grf_N"]["lateral"], "TMF (N)": s["tmf_N"]}
    for r, m in s.get("plantar_regions", {}).items():
        out[f"{r} peak pressure (kPa)"] = m["peak_pressure_kPa"]
        out[f"{r} force (N)"] = m["force_N"]
    for k, v in s.get("von_mises_metatarsals", {}).items():
        out[f"{k} von Mises p99 (MPa)"] = v["p99_MPa"]
    for k, v in (s.get("soft_tissue_strain_under_mth") or {}).items():
        out[f"{k} tissue max shear p95"] = v["max_shear_p95"]
        out[f"{k} tissue min principal p5"] = v["min_principal_p5"]
    jm = s.get("joint_motion") or {}
    for bone, label in [("talus", "ankle (talus/tibia)"), ("calcaneus", "subtalar (calcaneus/talus)"),
                        *[(f"metatarsal{k}", f"TMT{k}") for k in range(1, 6)], *[(f"proximal_phalanx{k}", f"MTP{k}") for k in range(1, 6)]]:
        rel = (jm.get(bone) or {}).get("relative")
        if rel:
            out[f"{label} rel. dorsiflexion (deg)"] = rel["rotation_deg"]["dorsiflexion"]
    mc = s.get("measured_comparison")
    if mc:
        out["RMSE vs measured (kPa)"] = mc["totals"]["rmse_kPa"]
    return out


def compare_runs(a: Path, b: Path) -> str:
    """A text table of every case present in both runs; also compares two cases of one run when
    a and b are case folders' parents that hold different case names (e.g. baseline vs toe flexors off)."""
    sa, sb = _load(a)["cases"], _load(b)["cases"]
    pairs = [(n, n) for n in sa if n in sb] or [(na, nb) for na in sa for nb in sb if na != nb]
    if not pairs:
        raise FootFEError(f"no cases to compare between {a} and {b}")
    lines = []
    for na, nb in pairs:
        ra, rb = _rows(sa[na]), _rows(sb[nb])
        lines += [f"{a}/{na}  vs  {b}/{nb}", f"{'quantity':40s} {'A':>10s} {'B':>10s} {'B - A':>10s} {'change':>8s}"]
        for k in ra:
            if k in rb:
                d = rb[k] - ra[k]
                rel = f"{d / ra[k]:+.1%}" if abs(ra[k]) > 1e-12 else ""
                fmt = ".3f" if max(abs(ra[k]), abs(rb[k])) >= 1 or ra[k] == rb[k] == 0 else ".5f"
                lines.append(f"{k:40s} {ra[k]:10{fmt}} {rb[k]:10{fmt}} {d:10{fmt}} {rel:>8s}")
        lines.append("")
    return "\n".join(lines)
