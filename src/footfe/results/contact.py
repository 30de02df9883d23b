"""Contact result fields: per slave node CPRESS, CSHEAR1, CSHEAR2, COPEN, CSTATUS (ABAQUS names)
and per-pair totals, as arrays, as ``contact.csv`` and as VTU point data.

Units: CPRESS and CSHEAR in MPa, COPEN in mm (clearance, negative = penetration), forces in N.
CSHEAR1/2 are the friction tractions on the slave along t1/t2: t1 the normalised projection of
the global x axis on the contact tangent plane (global z if x is within 0.1 deg of the master
normal n), t2 = n x t1. CSTATUS: 0 open, 1 stick, 2 slip (closed frictionless nodes slip).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from footfe.model.model import Model

CSV_HEADER = ["pair", "node", "cpress", "cshear1", "cshear2", "copen", "cstatus"]
_STATUS = {0: "open", 1: "stick", 2: "slip"}


def contact_states(model: Model) -> list:
    """Converged ContactState per pair of the last solve of ``model`` (empty without contact)."""
    from footfe.contact import last_contributions

    return [c.state for c in last_contributions(model) if c.state is not None]


def contact_totals(model: Model) -> list[dict]:
    """Per pair: total normal force (N, sum A p and vector), tangential force vector (N), max
    CPRESS (MPa), max penetration (mm) and node counts by status."""
    out = []
    for st in contact_states(model):
        out.append({
            "pair": st.pair,
            "normal_force_N": st.total_normal,
            "normal_force_vector_N": st.normal_force.tolist(),
            "tangential_force_vector_N": st.tangential_force.tolist(),
            "tangential_force_N": st.total_tangential,
            "max_cpress_MPa": float(st.cpress.max()) if len(st.cpress) else 0.0,
            "max_penetration_mm": st.max_penetration,
            "nodes_open": int((st.cstatus == 0).sum()),
            "nodes_stick": int((st.cstatus == 1).sum()),
            "nodes_slip": int((st.cstatus == 2).sum()),
        })
    return out


def write_contact_csv(model: Model, path: str | Path) -> Path | None:
    """``pair,node,cpress,cshear1,cshear2,copen,cstatus``, one row per slave node (deck labels);
    None (and no file) when the model has no contact."""
    states = contact_states(model)
    if not states:
        return None
    path = Path(path)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_HEADER)
        for st in states:
            labels = model.node_labels[st.nodes]
            copen = np.where(np.isfinite(st.copen), st.copen, np.nan)
            for row in zip(labels, st.cpress, st.cshear1, st.cshear2, copen, st.cstatus):
                w.writerow([st.pair, int(row[0]), *(f"{v:.9e}" for v in row[1:5]), _STATUS[int(row[5])]])
    return path


def point_fields(model: Model) -> dict[str, np.ndarray]:
    """CPRESS, CSHEAR1, CSHEAR2, COPEN, CSTATUS as (n_nodes,) arrays (0 / -1 status off the slave surfaces)."""
    n = model.n_nodes
    out = {k: np.zeros(n) for k in ("CPRESS", "CSHEAR1", "CSHEAR2", "COPEN")}
    out["CSTATUS"] = np.full(n, -1.0)
    for st in contact_states(model):
        out["CPRESS"][st.nodes] = st.cpress
        out["CSHEAR1"][st.nodes] = st.cshear1
        out["CSHEAR2"][st.nodes] = st.cshear2
        out["COPEN"][st.nodes] = np.where(np.isfinite(st.copen), st.copen, 0.0)
        out["CSTATUS"][st.nodes] = st.cstatus
    return out


def add_to_vtu(model: Model, vtu: str | Path) -> None:
    """Add the contact point data to an existing VTU written by footfe.results.fields."""
    import meshio

    from footfe.results.fields import _add_field_data, read_field_data

    keep = read_field_data(vtu)  # meshio does not write field data back
    mesh = meshio.read(vtu)
    mesh.point_data.update(point_fields(model))
    mesh.field_data = {}
    mesh.write(vtu)
    if keep:
        _add_field_data(Path(vtu), keep)


def write_contact_results(model: Model, out_dir: str | Path, prefix: str = "") -> Path | None:
    """contact.csv, contact.json (totals per pair) and the VTU point data, in a results folder."""
    if not contact_states(model):
        return None
    out = Path(out_dir)
    path = write_contact_csv(model, out / f"{prefix}contact.csv")
    (out / f"{prefix}contact.json").write_text(json.dumps(contact_totals(model), indent=2))
    vtu = out / f"{prefix}results.vtu"
    if vtu.exists():
        add_to_vtu(model, vtu)
    return path
