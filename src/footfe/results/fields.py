"""Element and nodal result fields of a solved state, and their files (VTU, CSV, JSON).

Stresses are Cauchy (true) stresses in MPa in ABAQUS order S11, S22, S33, S12, S13, S23; strains
are logarithmic (ABAQUS LE); truss force in N along the current axis, truss strain (L - L0) / L0.
"""

from __future__ import annotations

import json
import weakref
from dataclasses import dataclass
from pathlib import Path

import meshio
import numpy as np

from footfe.model.model import Model
from footfe.solver.kinematics import cauchy_stress, deformation_gradient, log_strain, tet_gradients, von_mises


@dataclass
class BlockFields:
    name: str
    labels: np.ndarray
    stress: np.ndarray | None = None  # (m, 6) Cauchy
    mises: np.ndarray | None = None
    log_strain: np.ndarray | None = None
    force: np.ndarray | None = None  # trusses
    strain: np.ndarray | None = None  # trusses


#: the last element_fields call, (weak reference to the model, u, fields): a case's summary,
#: results.vtu and elements.csv ask for the same state (1.4 s each on the standard foot)
_last_fields: tuple | None = None


def element_fields(model: Model, u: np.ndarray) -> list[BlockFields]:
    """Cauchy stress, von Mises and log strain per tet; axial force and strain per truss (the
    arrays are shared with the next call at the same state: read them, do not change them)."""
    global _last_fields
    u3 = np.asarray(u).reshape(-1, 3)
    last = _last_fields
    if last is not None and last[0]() is model and np.array_equal(last[1], u3):
        return last[2]
    out = []
    for b in model.solid_blocks:
        dN, _ = tet_gradients(model.nodes[b.elements])
        F = deformation_gradient(u3[b.elements], dN)
        C = np.einsum("mkI,mkJ->mIJ", F, F)
        sig = cauchy_stress(F, b.material.stress(C))
        out.append(BlockFields(b.name, b.labels, sig, von_mises(sig), log_strain(F)))
    for b in model.truss_blocks:
        L0 = np.linalg.norm(b.chord(model.nodes), axis=1)
        L = np.linalg.norm(b.chord(model.nodes + u3), axis=1)
        N, _ = b.material.axial_force(L, L0, b.area)
        out.append(BlockFields(b.name, b.labels, force=N, strain=(L - L0) / L0))
    _last_fields = (weakref.ref(model), u3.copy(), out)
    return out


def write_vtu(model: Model, u: np.ndarray, reactions: np.ndarray, path: str | Path, cell_fields: bool = True,
              extra_point_data: dict[str, np.ndarray] | None = None,
              extra_cell_data: dict[str, dict[str, np.ndarray]] | None = None,
              field_data: dict[str, float] | None = None) -> Path:
    """ParaView-ready VTU: U and RF at nodes; S, MISES, LE, the principal log strains LE_MAX_PRINCIPAL,
    LE_MIN_PRINCIPAL, LE_MAX_SHEAR ((e1 - e3) / 2) per tet; truss N and strain per line.

    ``cell_fields=False`` writes the mesh and point data only (a light load-history frame).
    ``extra_point_data``: name -> (n_nodes, ...) arrays; ``extra_cell_data``: name -> {block name:
    (m_block, ...) array} (0 in blocks not named); ``field_data``: name -> number (e.g. the TMF)."""
    from footfe.results.tissue import principal_strains

    path = Path(path)
    # a truss with patch ends is drawn from its patches' first nodes
    cells = [("tetra", b.elements) if b.element_type == "C3D4" else ("line", b.end_nodes) for b in model.blocks]
    cd: dict[str, list[np.ndarray]] = {"ELEMENT_LABEL": [b.labels.astype(np.int64) for b in model.blocks]}
    if cell_fields:
        fields = element_fields(model, u)
        for k in ("S", "MISES", "LE", "LE_MAX_PRINCIPAL", "LE_MIN_PRINCIPAL", "LE_MAX_SHEAR", "TRUSS_FORCE", "TRUSS_STRAIN"):
            cd[k] = []
        for b, f in zip(model.blocks, fields):
            m = len(b.elements)
            pr = principal_strains(f.log_strain) if f.log_strain is not None else np.zeros((m, 3))
            cd["S"].append(f.stress if f.stress is not None else np.zeros((m, 6)))
            cd["MISES"].append(f.mises if f.mises is not None else np.zeros(m))
            cd["LE"].append(f.log_strain if f.log_strain is not None else np.zeros((m, 6)))
            cd["LE_MAX_PRINCIPAL"].append(pr[:, 0])
            cd["LE_MIN_PRINCIPAL"].append(pr[:, 2])
            cd["LE_MAX_SHEAR"].append(0.5 * (pr[:, 0] - pr[:, 2]))
            cd["TRUSS_FORCE"].append(f.force if f.force is not None else np.zeros(m))
            cd["TRUSS_STRAIN"].append(f.strain if f.strain is not None else np.zeros(m))
    for name, per_block in (extra_cell_data or {}).items():
        arrays = []
        for b in model.blocks:
            a = per_block.get(b.name)
            if a is None:
                ref = next(iter(per_block.values()))
                a = np.zeros((len(b.elements), *np.shape(ref)[1:]), dtype=np.asarray(ref).dtype)
            arrays.append(np.asarray(a))
        cd[name] = arrays
    pd = {"U": np.asarray(u).reshape(-1, 3), "RF": np.asarray(reactions).reshape(-1, 3), "NODE_LABEL": model.node_labels}
    pd.update(extra_point_data or {})
    meshio.Mesh(model.nodes, cells, point_data=pd, cell_data=cd).write(path)
    if field_data:
        _add_field_data(path, field_data)
    return path


def _add_field_data(path: Path, values: dict[str, float]) -> None:
    """Insert a VTK <FieldData> block (one-value Float64 arrays, ASCII) into a VTU written by meshio
    (meshio 5.3 drops field data on writing); ParaView shows them in the Information panel."""
    from xml.sax.saxutils import quoteattr

    arrays = "".join(f'<DataArray type="Float64" Name={quoteattr(k)} NumberOfTuples="1" format="ascii">{float(v):.17g}</DataArray>'
                     for k, v in values.items())
    data = path.read_bytes()
    tag = b"<UnstructuredGrid>"
    i = data.find(tag)
    if i < 0:
        raise ValueError(f"{path} is not a VTU UnstructuredGrid file")
    i += len(tag)
    path.write_bytes(data[:i] + b"\n<FieldData>" + arrays.encode() + b"</FieldData>" + data[i:])


def read_field_data(path: str | Path) -> dict[str, float]:
    """The one-value <FieldData> arrays of a VTU written by :func:`write_vtu` (e.g. TMF_N)."""
    import re

    with open(path, "rb") as fh:
        head = fh.read(1 << 16).decode("latin-1")
    m = re.search(r"<FieldData>(.*?)</FieldData>", head, re.DOTALL)
    if m is None:
        return {}
    return {name: float(v) for name, v in re.findall(r'<DataArray[^>]*Name="([^"]+)"[^>]*>\s*([^<\s]+)\s*</DataArray>', m.group(1))}


def write_pvd(path: str | Path, datasets: list[dict]) -> Path:
    """A ParaView collection (.pvd). ``datasets``: dicts with ``file`` (a VTU path), ``timestep`` (number,
    default 0), optional ``part`` (int) and ``name``; files are written relative to the PVD's folder."""
    import os
    from xml.sax.saxutils import quoteattr

    path = Path(path)
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">', "  <Collection>"]
    for d in datasets:
        rel = os.path.relpath(Path(d["file"]).resolve(), path.parent.resolve()).replace(os.sep, "/")
        attrs = f'timestep="{float(d.get("timestep", 0.0)):.9g}" part="{int(d.get("part", 0))}"'
        if d.get("name"):
            attrs += f" name={quoteattr(str(d['name']))}"
        lines.append(f"    <DataSet {attrs} file={quoteattr(rel)}/>")
    lines += ["  </Collection>", "</VTKFile>"]
    path.write_text("\n".join(lines) + "\n")
    return path


def _write_rows(fh, row_format: str, table: np.ndarray, chunk: int = 20000) -> None:
    """Rows of ``table`` (n, k) through one %-format per row, formatted a chunk of rows per call:
    csv.writer's per-row loop took 3.6 s for the standard foot's 469k element rows."""
    for i in range(0, len(table), chunk):
        block = table[i:i + chunk]
        fh.write((row_format * len(block)) % tuple(block.ravel().tolist()))


def write_nodal_csv(model: Model, u: np.ndarray, reactions: np.ndarray, path: str | Path) -> Path:
    """``node,u1,u2,u3,rf1,rf2,rf3`` with the deck's node labels."""
    path = Path(path)
    table = np.column_stack([np.asarray(model.node_labels, float), np.asarray(u).reshape(-1, 3),
                             np.asarray(reactions).reshape(-1, 3)])
    with path.open("w") as fh:
        fh.write("node,u1,u2,u3,rf1,rf2,rf3\n")
        _write_rows(fh, "%d" + ",%.9e" * 6 + "\n", table)
    return path


def write_elements_csv(model: Model, u: np.ndarray, path: str | Path) -> Path:
    """``element,type,s11,s22,s33,s12,s13,s23,mises,truss_force,truss_strain`` (MPa, N)."""
    path = Path(path)
    with path.open("w") as fh:
        fh.write("element,type,s11,s22,s33,s12,s13,s23,mises,truss_force,truss_strain\n")
        for b, f in zip(model.blocks, element_fields(model, u)):
            labels = np.asarray(f.labels, float)
            if f.stress is not None:
                _write_rows(fh, f"%d,{b.element_type}" + ",%.9e" * 7 + ",,\n",
                            np.column_stack([labels, f.stress, f.mises]))
            else:
                _write_rows(fh, f"%d,{b.element_type}" + "," * 7 + ",%.9e,%.9e\n",
                            np.column_stack([labels, f.force, f.strain]))
    return path


def solution_summary(solution) -> dict:
    """Per-step increments, iterations, convergence and wall time, for summary.json."""
    return {
        "converged": bool(solution.converged),
        "message": solution.message,
        "steps": [
            {
                "name": s.name,
                "converged": bool(s.converged),
                "increments": s.increments,
                "cutbacks": s.cutbacks,
                "iterations": s.iterations,
                "time_reached": s.time_reached,
                "period": s.period,
                "wall_time_s": round(s.wall_time, 4),
                "message": s.message,
            }
            for s in solution.steps
        ],
    }


#: File-name prefix of every result file of a case that did not converge (its last converged state)
INCOMPLETE = "INCOMPLETE_"


def result_prefix(converged: bool) -> str:
    """The prefix of a case's result files: none when it converged, else :data:`INCOMPLETE`, so that
    no file of an unfinished case can be mistaken for a result (a plot or a CSV carries no flag).

    >>> result_prefix(True), result_prefix(False)
    ('', 'INCOMPLETE_')
    """
    return "" if converged else INCOMPLETE


def write_results(model: Model, solution, out_dir: str | Path, extra: dict | None = None,
                  extra_cell_data: dict[str, dict[str, np.ndarray]] | None = None, field_data: dict[str, float] | None = None,
                  extra_point_data: dict[str, np.ndarray] | None = None) -> Path:
    """Write a results folder. A non-converged solution writes the last converged state under
    names that cannot be mistaken for a finished result (``INCOMPLETE_*``) and ``summary.json``
    with ``converged: false``. ``extra_point_data`` goes into results.vtu with U and RF (the
    contact fields: footfe.results.contact.point_fields)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    prefix = result_prefix(solution.converged)
    write_vtu(model, solution.u, solution.reactions, out / f"{prefix}results.vtu", extra_point_data=extra_point_data,
              extra_cell_data=extra_cell_data, field_data=field_data)
    write_nodal_csv(model, solution.u, solution.reactions, out / f"{prefix}nodal.csv")
    write_elements_csv(model, solution.u, out / f"{prefix}elements.csv")
    summary = solution_summary(solution)
    if extra:
        summary.update(extra)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return out
