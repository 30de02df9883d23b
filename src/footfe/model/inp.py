"""ABAQUS input deck (.inp) subset: read into a Model, write a Model (also as a CalculiX deck).

Supported keywords: *HEADING, *NODE, *ELEMENT (TYPE=C3D4 | T3D2), *NSET / *ELSET (incl. GENERATE),
*SURFACE (TYPE=ELEMENT with faces S1..S4, TYPE=NODE), *MATERIAL with *ELASTIC,
*HYPERELASTIC, OGDEN / *HYPERFOAM / *NO COMPRESSION, *SOLID SECTION (truss area on the data line),
*BOUNDARY (fixed, and prescribed values in steps; OP=MOD / OP=NEW), *CLOAD (OP=MOD / OP=NEW),
*STEP (NLGEOM, INC), *STATIC, *SOLUTION TECHNIQUE (TYPE=FULL NEWTON / QUASI-NEWTON, REFORM KERNEL;
not written for CalculiX, which has no such keyword), *END STEP; contact: *CONTACT PAIR, *SURFACE INTERACTION,
*SURFACE BEHAVIOR (PRESSURE-OVERCLOSURE=HARD/LINEAR/TABULAR/EXPONENTIAL, and footfe's FOUNDATION),
*FRICTION (see the contact section at the end of this file). Output requests (*NODE PRINT, *EL PRINT, *NODE FILE,
*EL FILE, *OUTPUT, *NODE OUTPUT, *ELEMENT OUTPUT) are accepted and ignored: footfe always writes
its full results. Any other keyword is an InpError naming it (never silently skipped).

Names of sets, materials and surfaces are case-insensitive (as in ABAQUS) and stored upper-case.
Carry-over: boundary conditions and loads persist into later steps; OP=NEW on *BOUNDARY or *CLOAD
removes all that were in effect before that keyword block.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from footfe.errors import InpError, MaterialError, ModelError
from footfe.materials import MATERIALS
from footfe.materials.truss import TrussElastic
from footfe.model.model import (
    C3D4_FACES,
    Boundary,
    Incrementation,
    Model,
    NodalLoads,
    SolidBlock,
    Step,
    Surface,
    TrussBlock,
)

_IGNORED_OUTPUT = {"NODE PRINT", "EL PRINT", "NODE FILE", "EL FILE", "OUTPUT", "NODE OUTPUT", "ELEMENT OUTPUT",
                   "CONTACT PRINT", "CONTACT FILE", "CONTACT OUTPUT"}
_CONTACT_KEYWORDS = {"CONTACT PAIR", "SURFACE INTERACTION", "SURFACE BEHAVIOR", "FRICTION"}
_SOLID_KEYWORDS = {"ELASTIC": "ELASTIC", "HYPERELASTIC": "OGDEN", "HYPERFOAM": "HYPERFOAM"}


@dataclass
class _Block:
    keyword: str
    options: dict[str, str]
    data: list[list[str]]
    line: int


def _parse_blocks(text: str, source: str) -> list[_Block]:
    blocks: list[_Block] = []
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("**"):
            continue
        if line.startswith("*"):
            parts = [p.strip() for p in line[1:].split(",")]
            kw = " ".join(parts[0].upper().split())
            opts: dict[str, str] = {}
            for p in parts[1:]:
                if not p:
                    continue
                if "=" in p:
                    k, v = p.split("=", 1)
                    opts[k.strip().upper()] = v.strip()
                else:
                    opts[p.strip().upper()] = ""
            blocks.append(_Block(kw, opts, [], lineno))
        else:
            if not blocks:
                raise InpError(f"{source}:{lineno}: data line before any keyword: {raw!r}")
            blocks[-1].data.append([t.strip() for t in line.split(",") if t.strip() != ""])
    return blocks


def _floats(tokens: list[str], where: str) -> list[float]:
    try:
        return [float(t) for t in tokens]
    except ValueError as exc:
        raise InpError(f"{where}: expected numbers, got {tokens}") from exc


def _ints(tokens: list[str], where: str) -> list[int]:
    try:
        return [int(float(t)) for t in tokens]
    except ValueError as exc:
        raise InpError(f"{where}: expected integer labels, got {tokens}") from exc


@dataclass
class _Deck:
    source: str
    heading: list[str] = field(default_factory=list)
    node_labels: list[int] = field(default_factory=list)
    coords: list[list[float]] = field(default_factory=list)
    elements: dict[str, tuple[str, list[int], list[list[int]]]] = field(default_factory=dict)  # elset -> (type, labels, conn)
    elem_type: dict[int, str] = field(default_factory=dict)
    nsets: dict[str, list[int]] = field(default_factory=dict)
    elsets: dict[str, list[int]] = field(default_factory=dict)
    surfaces_raw: dict[str, tuple[str, list[list[str]], int]] = field(default_factory=dict)
    materials: dict[str, dict[str, tuple[dict, list[float]]]] = field(default_factory=dict)
    sections: list[tuple[str, str, float | None, int]] = field(default_factory=list)


def read_inp(path: str | Path) -> Model:
    """Read an ABAQUS/CalculiX deck of the supported subset into a Model."""
    path = Path(path)
    if not path.is_file():
        raise InpError(f"input deck {str(path)!r} does not exist")
    return parse_inp(path.read_text(errors="replace"), source=str(path))


def parse_inp(text: str, source: str = "<deck>") -> Model:
    blocks = _parse_blocks(text, source)
    deck = _Deck(source)
    i = 0
    material: str | None = None
    contact_raw = _ContactDeck()
    # ---- model data, up to the first *STEP
    while i < len(blocks) and blocks[i].keyword != "STEP":
        b = blocks[i]
        where = f"{source}:{b.line} *{b.keyword}"
        kw = b.keyword
        if kw == "HEADING":
            deck.heading += [" ".join(d) for d in b.data]
        elif kw == "NODE":
            for d in b.data:
                if len(d) < 4:
                    raise InpError(f"{where}: node lines need label, x, y, z; got {d}")
                deck.node_labels.append(_ints(d[:1], where)[0])
                deck.coords.append(_floats(d[1:4], where))
            if "NSET" in b.options:
                deck.nsets.setdefault(b.options["NSET"].upper(), []).extend(int(float(d[0])) for d in b.data)
        elif kw == "ELEMENT":
            etype = b.options.get("TYPE", "").upper()
            nnode = {"C3D4": 4, "T3D2": 2}.get(etype)
            if nnode is None:
                raise InpError(f"{where}: element TYPE={etype or '?'} is not supported; footfe solves C3D4 and T3D2")
            elset = b.options.get("ELSET", f"_{etype}_{b.line}").upper()
            labels, conn = deck.elements.setdefault(elset, (etype, [], []))[1:]
            if deck.elements[elset][0] != etype:
                raise InpError(f"{where}: ELSET={elset} mixes element types")
            flat: list[int] = []
            for d in b.data:  # an element's nodes may continue on the next line
                flat += _ints(d, where)
                while len(flat) >= nnode + 1:
                    labels.append(flat[0])
                    conn.append(flat[1 : nnode + 1])
                    flat = flat[nnode + 1 :]
            if flat:
                raise InpError(f"{where}: incomplete element definition {flat}")
            for lab in labels:
                deck.elem_type[lab] = etype
        elif kw in ("NSET", "ELSET"):
            name_key = "NSET" if kw == "NSET" else "ELSET"
            name = b.options.get(name_key)
            if not name:
                raise InpError(f"{where}: missing {name_key}= name")
            target = deck.nsets if kw == "NSET" else deck.elsets
            members = target.setdefault(name.upper(), [])
            for d in b.data:
                if "GENERATE" in b.options:
                    v = _ints(d, where)
                    if len(v) not in (2, 3):
                        raise InpError(f"{where}: GENERATE needs first, last[, increment]")
                    members.extend(range(v[0], v[1] + 1, v[2] if len(v) == 3 else 1))
                else:
                    for t in d:
                        if t.lstrip("-").isdigit():
                            members.append(int(t))
                        else:  # a set name
                            src = (deck.nsets if kw == "NSET" else _all_elsets(deck)).get(t.upper())
                            if src is None:
                                raise InpError(f"{where}: unknown {'node' if kw == 'NSET' else 'element'} set {t!r}")
                            members.extend(src)
        elif kw == "SURFACE":
            name = b.options.get("NAME")
            if not name:
                raise InpError(f"{where}: *SURFACE needs NAME=")
            deck.surfaces_raw[name.upper()] = (b.options.get("TYPE", "ELEMENT").upper(), b.data, b.line)
        elif kw == "MATERIAL":
            material = b.options.get("NAME", "").upper()
            if not material:
                raise InpError(f"{where}: *MATERIAL needs NAME=")
            deck.materials[material] = {}
        elif kw in ("ELASTIC", "HYPERELASTIC", "HYPERFOAM", "NO COMPRESSION"):
            if material is None:
                raise InpError(f"{where}: material behaviour outside a *MATERIAL block")
            if kw == "ELASTIC" and b.options.get("TYPE", "ISOTROPIC").upper() != "ISOTROPIC":
                raise InpError(f"{where}: only *ELASTIC, TYPE=ISOTROPIC is supported")
            if kw == "HYPERELASTIC" and "OGDEN" not in b.options:
                raise InpError(f"{where}: only *HYPERELASTIC, OGDEN is supported (got {list(b.options)})")
            data = [x for d in b.data for x in _floats(d, where)]
            deck.materials[material][kw] = (b.options, data)
        elif kw == "SOLID SECTION":
            elset = b.options.get("ELSET", "").upper()
            mat = b.options.get("MATERIAL", "").upper()
            if not elset or not mat:
                raise InpError(f"{where}: *SOLID SECTION needs ELSET= and MATERIAL=")
            area = _floats(b.data[0][:1], where)[0] if b.data and b.data[0] else None
            deck.sections.append((elset, mat, area, b.line))
        elif kw in _IGNORED_OUTPUT:
            pass
        elif kw in _CONTACT_KEYWORDS:
            _read_contact_keyword(contact_raw, b, where)
        elif kw in ("BOUNDARY", "CLOAD"):
            break  # model-level BCs are handled with the steps
        else:
            raise InpError(f"{where}: keyword *{kw} is not in the subset footfe supports (see footfe.model.inp)")
        i += 1
    model_parts = _build_parts(deck)
    steps, i = _read_history(blocks, i, deck, model_parts)
    nodes, node_labels, solid_blocks, truss_blocks, elsets, surfaces = model_parts
    nsets = {k: _node_index(node_labels, v, f"node set {k}") for k, v in deck.nsets.items()}
    return Model(
        nodes,
        solid_blocks=solid_blocks,
        truss_blocks=truss_blocks,
        steps=steps,
        node_labels=node_labels,
        node_sets=nsets,
        element_sets=elsets,
        surfaces=surfaces,
        contact_pairs=_build_contact_pairs(contact_raw, surfaces, source),
        heading="\n".join(deck.heading),
    )


def _all_elsets(deck: _Deck) -> dict[str, list[int]]:
    out = {k: list(v[1]) for k, v in deck.elements.items()}
    for k, v in deck.elsets.items():
        out.setdefault(k, []).extend(v)
    return out


def _node_index(node_labels: np.ndarray, labels, what: str) -> np.ndarray:
    labels = np.asarray(labels, np.int64)
    order = np.argsort(node_labels)
    pos = np.clip(np.searchsorted(node_labels, labels, sorter=order), 0, len(order) - 1)
    idx = order[pos]
    bad = node_labels[idx] != labels
    if np.any(bad):
        raise InpError(f"{what}: unknown node label(s) {labels[bad][:10].tolist()}")
    return idx


def _build_material(name: str, props: dict, truss: bool, where: str):
    if truss:
        if set(props) - {"ELASTIC", "NO COMPRESSION"} or "ELASTIC" not in props:
            raise InpError(f"{where}: truss material {name} needs *ELASTIC (optionally *NO COMPRESSION) only")
        opts, data = props["ELASTIC"]
        if len(data) < 1:
            raise InpError(f"{where}: *ELASTIC of {name} needs E[, nu]")
        return TrussElastic.from_abaqus({**opts, **({"NO COMPRESSION": ""} if "NO COMPRESSION" in props else {})}, data)
    kinds = [k for k in props if k in _SOLID_KEYWORDS]
    if len(kinds) != 1:
        raise InpError(f"{where}: material {name} must have exactly one of *ELASTIC, *HYPERELASTIC, OGDEN, *HYPERFOAM (has {list(props)})")
    if "NO COMPRESSION" in props:
        raise InpError(f"{where}: *NO COMPRESSION of material {name} applies to trusses only")
    opts, data = props[kinds[0]]
    try:
        return MATERIALS[_SOLID_KEYWORDS[kinds[0]]].from_abaqus(opts, data)
    except MaterialError as exc:
        raise InpError(f"{where}: material {name}: {exc}") from exc


def _build_parts(deck: _Deck):
    if not deck.node_labels:
        raise InpError(f"{deck.source}: the deck defines no *NODE")
    node_labels = np.asarray(deck.node_labels, np.int64)
    nodes = np.asarray(deck.coords, float)
    all_elsets = _all_elsets(deck)
    # element label -> (elset of definition, row)
    conn_of: dict[int, list[int]] = {}
    for _, (etype, labels, conn) in deck.elements.items():
        for lab, c in zip(labels, conn):
            if lab in conn_of:
                raise InpError(f"{deck.source}: element {lab} is defined twice")
            conn_of[lab] = c
    assigned: dict[int, str] = {}
    solid_blocks, truss_blocks = [], []
    for elset, mat, area, line in deck.sections:
        where = f"{deck.source}:{line} *SOLID SECTION"
        if elset not in all_elsets:
            raise InpError(f"{where}: unknown ELSET={elset}")
        if mat not in deck.materials:
            raise InpError(f"{where}: unknown MATERIAL={mat}; defined: {sorted(deck.materials)}")
        labels = list(dict.fromkeys(all_elsets[elset]))
        for lab in labels:
            if lab in assigned:
                raise InpError(f"{where}: element {lab} already has a section (ELSET={assigned[lab]})")
            assigned[lab] = elset
        by_type: dict[str, list[int]] = {}
        for lab in labels:
            by_type.setdefault(deck.elem_type[lab], []).append(lab)
        for etype, labs in by_type.items():
            conn = _node_index(node_labels, np.asarray([conn_of[l] for l in labs]).ravel(), where)
            conn = conn.reshape(len(labs), -1)
            name = elset if len(by_type) == 1 else f"{elset}_{etype}"
            material = _build_material(mat, deck.materials[mat], etype == "T3D2", where)
            if etype == "T3D2":
                if area is None:
                    raise InpError(f"{where}: truss section ELSET={elset} needs the cross-section area on its data line")
                truss_blocks.append(TrussBlock(name, conn, material, float(area), labels=np.asarray(labs)))
            else:
                solid_blocks.append(SolidBlock(name, conn, material, labels=np.asarray(labs)))
    missing = [lab for lab in conn_of if lab not in assigned]
    if missing:
        raise InpError(f"{deck.source}: element(s) {missing[:10]} have no *SOLID SECTION (no material)")
    # element sets as (block name, row indices)
    where_el = {}
    for blk in [*solid_blocks, *truss_blocks]:
        for row, lab in enumerate(blk.labels):
            where_el[int(lab)] = (blk.name, row)
    elsets = {}
    for name, labs in all_elsets.items():
        groups: dict[str, list[int]] = {}
        for lab in labs:
            if lab not in where_el:
                raise InpError(f"{deck.source}: element set {name} names unknown element {lab}")
            b, r = where_el[lab]
            groups.setdefault(b, []).append(r)
        elsets[name] = [(b, np.asarray(r, np.int64)) for b, r in groups.items()]
    surfaces = {}
    blocks_by_name = {b.name: b for b in solid_blocks}
    for sname, (stype, data, line) in deck.surfaces_raw.items():
        where = f"{deck.source}:{line} *SURFACE NAME={sname}"
        if stype == "NODE":
            labs = []
            for d in data:
                t = d[0]
                labs += deck.nsets[t.upper()] if t.upper() in deck.nsets else [int(t)]
            idx = _node_index(node_labels, labs, where)
            surfaces[sname] = _NodeSurface(sname, np.empty((0, 3), np.int64), idx)
            continue
        if stype != "ELEMENT":
            raise InpError(f"{where}: TYPE={stype} is not supported (ELEMENT or NODE)")
        tris = []
        for d in data:
            if len(d) < 2 or not d[1].upper().startswith("S"):
                raise InpError(f"{where}: element-face lines need 'element or elset, S1..S4', got {d}")
            face = int(d[1][1:]) - 1
            if not 0 <= face <= 3:
                raise InpError(f"{where}: C3D4 faces are S1..S4, got {d[1]}")
            labs = all_elsets[d[0].upper()] if d[0].upper() in all_elsets else [int(d[0])]
            for lab in labs:
                if lab not in where_el or where_el[lab][0] not in blocks_by_name:
                    raise InpError(f"{where}: element {lab} is not a C3D4 element")
                b, r = where_el[lab]
                tris.append(blocks_by_name[b].elements[r][C3D4_FACES[face]])
        surfaces[sname] = Surface(sname, np.asarray(tris, np.int64).reshape(-1, 3))
    return nodes, node_labels, solid_blocks, truss_blocks, elsets, surfaces


@dataclass(frozen=True, eq=False)
class _NodeSurface(Surface):
    """A TYPE=NODE surface: a set of nodes with no facets."""

    node_indices: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


def _read_history(blocks, i, deck, parts):
    nodes, node_labels = parts[0], parts[1]
    active_bc: dict[int, float] = {}
    active_load: dict[int, float] = {}
    steps: list[Step] = []

    def targets(token: str, where: str) -> np.ndarray:
        t = token.upper()
        if t in deck.nsets:
            return _node_index(node_labels, deck.nsets[t], where)
        if not token.lstrip("-").isdigit():
            raise InpError(f"{where}: unknown node set {token!r}; defined: {sorted(deck.nsets)[:20]}")
        return _node_index(node_labels, [int(token)], where)

    def apply_boundary(b, in_step: bool, seen: dict[int, float]):
        where = f"{deck.source}:{b.line} *BOUNDARY"
        if b.options.get("OP", "MOD").upper() == "NEW":
            active_bc.clear()
        if b.options.get("TYPE", "DISPLACEMENT").upper() != "DISPLACEMENT":
            raise InpError(f"{where}: only TYPE=DISPLACEMENT is supported")
        for d in b.data:
            if len(d) < 2:
                raise InpError(f"{where}: data line needs node/nset, first DOF[, last DOF[, value]]")
            idx = targets(d[0], where)
            first = _ints(d[1:2], where)[0]
            last = _ints(d[2:3], where)[0] if len(d) > 2 else first
            value = _floats(d[3:4], where)[0] if len(d) > 3 else 0.0
            if not (1 <= first <= last <= 3):
                raise InpError(f"{where}: DOFs {first}..{last} invalid; C3D4/T3D2 nodes have DOFs 1-3 only")
            if value != 0.0 and not in_step:
                raise InpError(f"{where}: non-zero prescribed values belong inside a *STEP")
            for dof in range(first - 1, last):
                for g in (3 * idx + dof).tolist():
                    if g in seen and abs(seen[g] - value) > 1e-12 * (1 + abs(value)):
                        raise InpError(
                            f"{where}: node {node_labels[g // 3]} DOF {dof + 1} is prescribed twice in this step "
                            f"({seen[g]} and {value}): over-constrained"
                        )
                    seen[g] = value
                    active_bc[g] = value

    def apply_cload(b):
        where = f"{deck.source}:{b.line} *CLOAD"
        if b.options.get("OP", "MOD").upper() == "NEW":
            active_load.clear()
        block_vals: dict[int, float] = {}
        for d in b.data:
            if len(d) < 3:
                raise InpError(f"{where}: data line needs node/nset, DOF, magnitude")
            idx = targets(d[0], where)
            dof = _ints(d[1:2], where)[0]
            if not 1 <= dof <= 3:
                raise InpError(f"{where}: DOF {dof} invalid; forces act on DOFs 1-3")
            val = _floats(d[2:3], where)[0]
            for g in (3 * idx + dof - 1).tolist():
                block_vals[g] = block_vals.get(g, 0.0) + val
        active_load.update(block_vals)

    # model-level *BOUNDARY (zero values) before the first step
    while i < len(blocks) and blocks[i].keyword != "STEP":
        b = blocks[i]
        if b.keyword == "BOUNDARY":
            apply_boundary(b, False, {})
        elif b.keyword == "CLOAD":
            raise InpError(f"{deck.source}:{b.line}: *CLOAD belongs inside a *STEP")
        elif b.keyword not in _IGNORED_OUTPUT:
            raise InpError(f"{deck.source}:{b.line}: *{b.keyword} must come before the first *BOUNDARY")
        i += 1
    while i < len(blocks):
        b = blocks[i]
        if b.keyword != "STEP":
            raise InpError(f"{deck.source}:{b.line}: *{b.keyword} outside a *STEP")
        opts = b.options
        nlgeom = opts.get("NLGEOM", "NO").upper() in ("", "YES")
        max_inc = int(opts.get("INC", 100))
        name = opts.get("NAME", f"Step-{len(steps) + 1}")
        incr = Incrementation(max_increments=max_inc)
        technique, reform = None, None
        seen: dict[int, float] = {}
        i += 1
        ended = False
        while i < len(blocks):
            b = blocks[i]
            where = f"{deck.source}:{b.line} *{b.keyword}"
            if b.keyword == "STATIC":
                if "DIRECT" in b.options:
                    raise InpError(f"{where}: DIRECT (fixed) incrementation is not supported; footfe increments automatically")
                v = _floats(b.data[0], where) if b.data else []
                period = v[1] if len(v) > 1 and v[1] > 0 else 1.0
                initial = v[0] if v and v[0] > 0 else period
                minimum = v[2] if len(v) > 2 and v[2] > 0 else min(1e-5 * period, initial)
                maximum = v[3] if len(v) > 3 and v[3] > 0 else period
                try:
                    incr = Incrementation(initial, period, minimum, maximum, max_inc)
                except ModelError as exc:
                    raise InpError(f"{where}: {exc}") from exc
            elif b.keyword == "SOLUTION TECHNIQUE":
                kind = " ".join(b.options.get("TYPE", "FULL NEWTON").upper().split())
                if kind not in ("FULL NEWTON", "QUASI-NEWTON"):
                    raise InpError(f"{where}: TYPE={kind} is not supported; footfe has TYPE=FULL NEWTON and TYPE=QUASI-NEWTON")
                technique = kind.lower()
                if "REFORM KERNEL" in b.options:
                    try:
                        reform = int(b.options["REFORM KERNEL"])
                    except ValueError:
                        raise InpError(f"{where}: REFORM KERNEL={b.options['REFORM KERNEL']!r} is not an integer") from None
                    if reform < 1:
                        raise InpError(f"{where}: REFORM KERNEL must be >= 1, got {reform}")
            elif b.keyword == "BOUNDARY":
                apply_boundary(b, True, seen)
            elif b.keyword == "CLOAD":
                apply_cload(b)
            elif b.keyword in _IGNORED_OUTPUT:
                pass
            elif b.keyword == "END STEP":
                ended = True
                i += 1
                break
            else:
                raise InpError(f"{where}: keyword *{b.keyword} is not supported inside a step")
            i += 1
        if not ended:
            raise InpError(f"{deck.source}: step {name!r} has no *END STEP")
        g = np.fromiter(active_bc.keys(), np.int64, len(active_bc))
        bc = Boundary(g // 3, g % 3, np.fromiter(active_bc.values(), float, len(active_bc)))
        gl = np.fromiter(active_load.keys(), np.int64, len(active_load))
        loads = NodalLoads(gl, np.fromiter(active_load.values(), float, len(active_load)))
        steps.append(Step(name, bc, loads, incr, nlgeom, technique, reform))
    if not steps:
        raise InpError(f"{deck.source}: the deck has no *STEP; nothing to solve")
    return steps, i


# --------------------------------------------------------------------------------------- writing
def write_inp(model: Model, path: str | Path, dialect: str = "abaqus", node_print: bool = True) -> Path:
    """Write ``model`` as a deck. ``dialect='calculix'`` writes tension-only trusses as SPRINGA
    elements with a force-elongation table (CalculiX ignores *NO COMPRESSION), and *NODE PRINT /
    *EL PRINT requests so the .dat file carries U, RF and S."""
    if dialect not in ("abaqus", "calculix"):
        raise InpError(f"unknown dialect {dialect!r}; use 'abaqus' or 'calculix'")
    out: list[str] = ["*HEADING", model.heading or "footfe model"]
    lab = model.node_labels
    out.append("*NODE, NSET=NALL")
    out += [f"{l}, {x:.12g}, {y:.12g}, {z:.12g}" for l, (x, y, z) in zip(lab, model.nodes)]
    for b in model.solid_blocks:
        out.append(f"*ELEMENT, TYPE=C3D4, ELSET={b.name}")
        out += [", ".join(map(str, [e, *lab[c]])) for e, c in zip(b.labels, b.elements)]
    spread = [b.name for b in model.truss_blocks if b.weights is not None]
    if spread:
        raise InpError(f"truss block(s) {', '.join(spread)} have ends spread over node patches (a distributing coupling), "
                       "which this writer does not write; build the model with point ends "
                       "(loading.attachment_footprint: 0) to export it")
    for b in model.truss_blocks:
        tension_only = getattr(b.material, "no_compression", False)
        etype = "SPRINGA" if dialect == "calculix" and tension_only else "T3D2"
        out.append(f"*ELEMENT, TYPE={etype}, ELSET={b.name}")
        out += [", ".join(map(str, [e, *lab[c]])) for e, c in zip(b.labels, b.elements)]
    for name, idx in model.node_sets.items():
        out.append(f"*NSET, NSET={name}")
        out += _wrap(lab[idx])
    for name, parts in model.element_sets.items():
        if any(blk == name for blk, _ in parts) and len(parts) == 1:
            continue  # the block's own ELSET
        labels = np.concatenate([_block(model, blk).labels[rows] for blk, rows in parts])
        out.append(f"*ELSET, ELSET={name}")
        out += _wrap(labels)
    for b in model.solid_blocks:
        out += [f"*MATERIAL, NAME=M_{b.name}", *_material_lines(b.material)]
        out.append(f"*SOLID SECTION, ELSET={b.name}, MATERIAL=M_{b.name}")
    for b in model.truss_blocks:
        if dialect == "calculix" and getattr(b.material, "no_compression", False):
            out += _springa_lines(model, b)
            continue
        out += [f"*MATERIAL, NAME=M_{b.name}", f"*ELASTIC", f"{b.material.E:.12g}, {b.material.nu:.12g}"]
        if getattr(b.material, "no_compression", False):
            out.append("*NO COMPRESSION")
        out += [f"*SOLID SECTION, ELSET={b.name}, MATERIAL=M_{b.name}", f"{b.area:.12g}"]
    out += contact_lines(model, dialect)
    prev_bc: dict[int, float] = {}
    prev_load: dict[int, float] = {}
    for st in model.steps:
        inc = st.incrementation
        out.append(f"*STEP, NLGEOM={'YES' if st.nlgeom else 'NO'}, INC={inc.max_increments}")
        out += ["*STATIC", f"{inc.initial:.6g}, {inc.period:.6g}, {inc.minimum:.6g}, {inc.maximum:.6g}"]
        if st.technique is not None and dialect != "calculix":  # CalculiX has no *SOLUTION TECHNIQUE
            out.append(f"*SOLUTION TECHNIQUE, TYPE={st.technique.upper()}"
                       + (f", REFORM KERNEL={st.reform_kernel}" if st.reform_kernel is not None else ""))
        bc = dict(zip(st.boundary.global_dofs.tolist(), st.boundary.values.tolist()))
        out.append("*BOUNDARY, OP=NEW" if set(prev_bc) - set(bc) else "*BOUNDARY")
        out += [f"{lab[g // 3]}, {g % 3 + 1}, {g % 3 + 1}, {v:.12g}" for g, v in bc.items()]
        loads = dict(zip(st.loads.dofs.tolist(), st.loads.values.tolist()))
        if loads or prev_load:
            out.append("*CLOAD, OP=NEW")
            out += [f"{lab[g // 3]}, {g % 3 + 1}, {v:.12g}" for g, v in loads.items()]
        if node_print and model.contact_pairs:
            out += ["*CONTACT PRINT", "CSTR"]
        if node_print:
            out += ["*NODE PRINT, NSET=NALL", "U, RF", "*EL PRINT, ELSET=" + (model.solid_blocks[0].name if model.solid_blocks else model.truss_blocks[0].name), "S"]
        out.append("*END STEP")
        prev_bc, prev_load = bc, loads
    path = Path(path)
    path.write_text("\n".join(out) + "\n")
    return path


def _block(model: Model, name: str):
    for b in model.blocks:
        if b.name == name:
            return b
    raise ModelError(f"unknown block {name!r}")


def _wrap(labels, per_line: int = 16) -> list[str]:
    labels = [str(int(v)) for v in labels]
    return [", ".join(labels[i : i + per_line]) for i in range(0, len(labels), per_line)]


def _material_lines(material) -> list[str]:
    kw, data = material.abaqus_keyword()
    return [kw, *data]


def _springa_lines(model: Model, b: TrussBlock) -> list[str]:
    """CalculiX stand-in for a tension-only truss: one SPRINGA set per element with a nonlinear
    force-elongation table: slope E A / L0 in tension, 1e-6 of it in compression (a slack member
    must not leave a node without stiffness)."""
    L0 = np.linalg.norm(b.chord(model.nodes), axis=1)
    lines: list[str] = []
    for lab, l0 in zip(b.labels, L0):
        k = b.material.E * b.area / l0
        # CalculiX tables are per ELSET and the slope depends on L0: one set per element
        lines += [f"*ELSET, ELSET=SPR{lab}", str(lab), f"*SPRING, ELSET=SPR{lab}, NONLINEAR"]
        pts = [(-10 * l0, -10 * l0 * k * 1e-6), (0.0, 0.0), (10 * l0, 10 * l0 * k)]
        lines += [f"{f:.12g}, {d:.12g}" for d, f in pts]
    return lines


# --------------------------------------------------------------------------------------- contact
@dataclass
class _ContactDeck:
    interactions: dict[str, dict] = field(default_factory=dict)  # name -> {"behavior": (opts, data, where), "friction": ...}
    pairs: list[tuple[dict, list[str], str]] = field(default_factory=list)  # (options, [slave, master], where)
    current: str | None = None


def _read_contact_keyword(raw: _ContactDeck, b: _Block, where: str) -> None:
    """Collect *SURFACE INTERACTION / *SURFACE BEHAVIOR / *FRICTION / *CONTACT PAIR blocks."""
    kw = b.keyword
    if kw == "SURFACE INTERACTION":
        name = b.options.get("NAME", "").upper()
        if not name:
            raise InpError(f"{where}: *SURFACE INTERACTION needs NAME=")
        raw.interactions[name] = {}
        raw.current = name
        return
    if kw in ("SURFACE BEHAVIOR", "FRICTION"):
        if raw.current is None:
            raise InpError(f"{where}: *{kw} must follow a *SURFACE INTERACTION, NAME=... line")
        raw.interactions[raw.current]["behavior" if kw == "SURFACE BEHAVIOR" else "friction"] = (
            b.options, [x for d in b.data for x in _floats(d, where)], where)
        return
    # CONTACT PAIR
    if "INTERACTION" not in b.options:
        raise InpError(f"{where}: *CONTACT PAIR needs INTERACTION=")
    for d in b.data:
        if len(d) < 2:
            raise InpError(f"{where}: *CONTACT PAIR data lines are 'slave surface, master surface', got {d}")
        raw.pairs.append((b.options, d[:2], where))


def _normal_law(opts: dict, data: list[float], where: str):
    from footfe.contact.normal import ElasticFoundation, Exponential, Hard, Linear, Tabular

    kind = opts.get("PRESSURE-OVERCLOSURE", "HARD").upper()
    try:
        if kind == "HARD":
            return Hard(stiffness=data[0]) if data else Hard()
        if kind == "LINEAR":
            if not data:
                raise InpError(f"{where}: PRESSURE-OVERCLOSURE=LINEAR needs the slope (MPa/mm) on the data line")
            if any(v != 0 for v in data[1:]):
                raise InpError(f"{where}: LINEAR with sigma_inf / c0 (CalculiX's 2nd and 3rd values) is not supported; give the slope only")
            return Linear(data[0])
        if kind == "TABULAR":
            if len(data) < 4 or len(data) % 2:
                raise InpError(f"{where}: PRESSURE-OVERCLOSURE=TABULAR needs pairs 'pressure, overclosure' (at least two)")
            return Tabular(tuple(data[0::2]), tuple(data[1::2]))
        if kind == "EXPONENTIAL":
            if len(data) < 2:
                raise InpError(f"{where}: PRESSURE-OVERCLOSURE=EXPONENTIAL needs 'c0, p0'")
            return Exponential(data[0], data[1])
        if kind == "FOUNDATION":
            # footfe extension: E_c[, t_c[, stop, rounding, stop rounding, augmented, penetration tol]]
            # (t_c 0 or blank = each node's initial gap; stop 0 = none; stop rounding < 0 = the rounding)
            d = list(data) + [None] * (7 - len(data))
            return ElasticFoundation(d[0] if d[0] is not None else 1.01, d[1] if d[1] else None,
                                     stop_stiffness=d[2] or None, smoothing=d[3] or 0.0,
                                     stop_smoothing=None if d[4] is None or d[4] < 0 else d[4],
                                     augmented=bool(d[5]), penetration_tol=d[6] if d[6] else 0.1)
    except ModelError as exc:
        raise InpError(f"{where}: {exc}") from exc
    raise InpError(f"{where}: PRESSURE-OVERCLOSURE={kind} is not supported (HARD, LINEAR, TABULAR, EXPONENTIAL, FOUNDATION)")


def _build_contact_pairs(raw: _ContactDeck, surfaces: dict, source: str) -> list:
    if not raw.pairs:
        return []
    from footfe.contact import ContactPair, Coulomb, Interaction

    interactions = {}
    for name, parts in raw.interactions.items():
        opts, data, where = parts.get("behavior", ({}, [], source))
        law = _normal_law(opts, data, where)
        fr = None
        if "friction" in parts:
            fopts, fdata, fwhere = parts["friction"]
            bad = sorted(set(fopts) - set())
            if bad:
                raise InpError(f"{fwhere}: *FRICTION options {bad} are not supported; give 'mu[, stick slope]' on the data line")
            if not fdata:
                raise InpError(f"{fwhere}: *FRICTION needs the friction coefficient on its data line")
            try:
                fr = Coulomb(fdata[0], fdata[1] if len(fdata) > 1 and fdata[1] > 0 else None) if fdata[0] > 0 else None
            except ModelError as exc:
                raise InpError(f"{fwhere}: {exc}") from exc
        interactions[name] = Interaction(name, law, fr)
    pairs = []
    for k, (opts, (slave, master), where) in enumerate(raw.pairs):
        iname = opts["INTERACTION"].upper()
        if iname not in interactions:
            raise InpError(f"{where}: unknown INTERACTION={iname}; defined: {sorted(interactions)}")
        for sname in (slave, master):
            if sname.upper() not in surfaces:
                raise InpError(f"{where}: unknown surface {sname!r}; defined: {sorted(surfaces)}")
        ptype = " ".join(opts.get("TYPE", "NODE TO SURFACE").upper().replace("-", " ").split())
        if ptype not in ("NODE TO SURFACE", "SURFACE TO SURFACE"):
            raise InpError(f"{where}: TYPE={ptype} is not supported (NODE TO SURFACE or SURFACE TO SURFACE)")
        adjust = None
        if "ADJUST" in opts:
            try:
                adjust = float(opts["ADJUST"])
            except ValueError:
                raise InpError(f"{where}: ADJUST= must be a distance (mm); adjusting a node set is not supported") from None
        try:
            pairs.append(ContactPair(f"{slave.upper()}-{master.upper()}", slave.upper(), master.upper(), interactions[iname],
                                     small_sliding="SMALL SLIDING" in opts, adjust=adjust, formulation=ptype))
        except ModelError as exc:
            raise InpError(f"{where}: {exc}") from exc
    return pairs


def _surface_face_lines(model: Model, name: str, tris: np.ndarray) -> list[str]:
    """*SURFACE, TYPE=ELEMENT lines 'element label, Sk' for facets that are C3D4 faces."""
    if not model.solid_blocks:
        raise InpError(f"surface {name}: no C3D4 elements to attach faces to")
    tets = np.vstack([b.elements for b in model.solid_blocks])
    labels = np.concatenate([b.labels for b in model.solid_blocks])
    n = model.n_nodes
    w = np.array([n * n, n, 1], dtype=np.int64)
    kf = (np.sort(tets[:, C3D4_FACES].reshape(-1, 3), axis=1) @ w)
    order = np.argsort(kf)
    kt = np.sort(tris, axis=1) @ w
    pos = np.clip(np.searchsorted(kf, kt, sorter=order), 0, len(kf) - 1)
    hit = order[pos]
    if np.any(kf[hit] != kt):
        raise InpError(f"surface {name}: {int((kf[hit] != kt).sum())} facet(s) are not faces of any C3D4 element; "
                       "only element-face surfaces can be written")
    return [f"*SURFACE, NAME={name}, TYPE=ELEMENT"] + [f"{labels[h // 4]}, S{h % 4 + 1}" for h in hit]


def contact_lines(model: Model, dialect: str = "abaqus") -> list[str]:
    """Deck lines for the surfaces, interactions and pairs of ``model.contact_pairs``.

    CalculiX dialect: hard contact becomes PRESSURE-OVERCLOSURE=LINEAR with footfe's penalty
    stiffness (median over the slave points), and the elastic foundation becomes TABULAR with
    the median cartilage thickness (CalculiX has no per-node t_c); a rigid plane cannot be
    written (model the ground as a fixed body)."""
    if not model.contact_pairs:
        return []
    from footfe.contact import ElasticFoundation, Exponential, Hard, Linear, RigidPlane, Tabular
    from footfe.contact.nts import NodeToSurface

    out: list[str] = []
    written: set[str] = set()
    lab = model.node_labels
    inter_done: dict[int, str] = {}
    for k, pair in enumerate(model.contact_pairs):
        if isinstance(pair.master, RigidPlane):
            raise InpError(f"contact pair {pair.name!r}: a rigid analytical plane cannot be written to a deck; model the ground "
                           "as a fixed C3D4 body with an element-face master surface")
        for sname in (pair.slave, pair.master):
            s_ = model.surfaces[sname]
            if sname in written:
                continue
            written.add(sname)
            nodes_only = getattr(s_, "node_indices", None)
            if nodes_only is not None and len(nodes_only) and not len(s_.triangles):
                out += [f"*SURFACE, NAME={sname}, TYPE=NODE", *_wrap(lab[nodes_only])]
            else:
                out += _surface_face_lines(model, sname, s_.triangles)
        inter = pair.interaction
        law = inter.normal
        iname = f"{inter.name}_{k + 1}" if dialect == "calculix" else inter.name
        if dialect != "calculix" and id(inter) in inter_done:
            iname = inter_done[id(inter)]
        else:
            inter_done[id(inter)] = iname
            out.append(f"*SURFACE INTERACTION, NAME={iname}")
            if isinstance(law, Hard):
                if dialect == "calculix" or law.stiffness:
                    kpen = law.stiffness or float(np.median(NodeToSurface(model, pair).k_pen))
                    out += ["*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=" + ("LINEAR" if dialect == "calculix" else "HARD"), f"{kpen:.12g}"]
                else:
                    out.append("*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=HARD")
            elif isinstance(law, Linear):
                out += ["*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=LINEAR", f"{law.stiffness:.12g}"]
            elif isinstance(law, Tabular):
                out.append("*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=TABULAR")
                out += [f"{p:.12g}, {h:.12g}" for p, h in zip(law.pressures, law.overclosures)]
            elif isinstance(law, Exponential):
                out += ["*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=EXPONENTIAL", f"{law.c0:.12g}, {law.p0:.12g}"]
            elif isinstance(law, ElasticFoundation):
                if dialect == "calculix":
                    t = law.thickness or float(np.median(NodeToSurface(model, pair).t_c))
                    out += [f"** footfe elastic foundation E_c = {law.modulus:g} MPa, t_c = {t:.6g} mm (median of the initial gaps)",
                            "*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=TABULAR", f"0, {-t:.12g}", f"{law.modulus:.12g}, 0"]
                else:
                    out += ["*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=FOUNDATION",
                            f"{law.modulus:.12g}, {law.thickness or 0:.12g}, {law.stop_stiffness or 0:.12g}, {law.smoothing:.12g}, "
                            f"{-1 if law.stop_smoothing is None else law.stop_smoothing:.12g}, {int(law.augmented)}, {law.penetration_tol:.12g}"]
            if inter.friction is not None:
                fr = inter.friction
                kt = fr.stick_slope
                if kt is None and dialect == "calculix":
                    kt = float(np.median(NodeToSurface(model, pair).kt))
                out += ["*FRICTION", f"{fr.mu:.12g}" + (f", {kt:.12g}" if kt else "")]
        opts = [f"INTERACTION={iname}", f"TYPE={pair.formulation.upper()}"]
        if pair.small_sliding:
            opts.append("SMALL SLIDING")
        if pair.adjust is not None:
            opts.append(f"ADJUST={pair.adjust:.12g}")
        if pair.small_sliding and pair.renew_each_increment:  # no keyword for it: said, not lost silently
            out.append(f"** footfe: pair {pair.name} renews its small-sliding facets at each increment (ABAQUS and CalculiX hold them from the start)")
        out += ["*CONTACT PAIR, " + ", ".join(opts), f"{pair.slave}, {pair.master}"]
        if pair.two_pass:  # the mirror as a second data line; said, since each pass runs in full there
            out.insert(len(out) - 2, f"** footfe: pair {pair.name} is balanced two-pass (each pass on half the contact area); "
                                     "written as both pairs, each in full")
            out.append(f"{pair.master}, {pair.slave}")
    return out
