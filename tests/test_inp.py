"""ABAQUS .inp subset: reading, writing, carry-over semantics, errors, and `footfe solve`."""

import csv
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from footfe.cli import app
from footfe.errors import InpError
from footfe.model.inp import parse_inp, read_inp, write_inp
from footfe.solver.newton import solve
from footfe.verification import cases

DECK = """*HEADING
two tets and a truss
** a comment
*NODE, NSET=NALL
1, 0, 0, 0
2, 1, 0, 0
3, 0, 1, 0
4, 0, 0, 1
5, 1, 1, 1
*ELEMENT, TYPE=C3D4, ELSET=SOLID
10, 1, 2, 3, 4
11, 2, 3, 4,
5
*ELEMENT, TYPE=T3D2, ELSET=LIG
20, 1, 5
*NSET, NSET=BASE, GENERATE
1, 3, 1
*ELSET, ELSET=ALLSOLID
SOLID
*SURFACE, NAME=TOP
10, S3
*MATERIAL, NAME=TISSUE
*HYPERELASTIC, OGDEN, N=1
0.0375, 5.5, 2.7118644
*MATERIAL, NAME=LIGAMENT
*ELASTIC
260., 0.4
*NO COMPRESSION
*SOLID SECTION, ELSET=ALLSOLID, MATERIAL=TISSUE
*SOLID SECTION, ELSET=LIG, MATERIAL=LIGAMENT
18.4
*BOUNDARY
BASE, 1, 3
*STEP, NLGEOM, INC=50
*STATIC
0.5, 1., 1e-4, 0.5
*BOUNDARY
4, 1, 2
*CLOAD
5, 3, 0.01
4, 3, 0.002
*NODE PRINT, NSET=NALL
U
*END STEP
*STEP, NLGEOM=YES
*STATIC
1., 1.
*CLOAD, OP=NEW
5, 3, -0.01
*END STEP
"""


def test_parse_deck_sets_sections_and_carry_over():
    m = parse_inp(DECK)
    assert m.n_nodes == 5 and m.heading == "two tets and a truss"
    assert [b.name for b in m.solid_blocks] == ["ALLSOLID"] and m.solid_blocks[0].labels.tolist() == [10, 11]
    assert m.truss_blocks[0].area == pytest.approx(18.4) and m.truss_blocks[0].material.no_compression
    assert m.node_sets["BASE"].tolist() == [0, 1, 2]
    assert m.surfaces["TOP"].triangles.tolist() == [[1, 3, 2]]  # C3D4 face S3 = nodes 2, 4, 3
    s1, s2 = m.steps
    assert s1.incrementation.initial == 0.5 and s1.incrementation.max_increments == 50
    assert sorted(s1.boundary.global_dofs.tolist()) == [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
    # model-level and step-1 BCs carry over into step 2 (OP=MOD default)
    assert sorted(s2.boundary.global_dofs.tolist()) == sorted(s1.boundary.global_dofs.tolist())
    # OP=NEW removed the node-4 load; the node-5 load is replaced
    assert dict(zip(s2.loads.dofs.tolist(), s2.loads.values.tolist())) == {14: -0.01}
    assert dict(zip(s1.loads.dofs.tolist(), s1.loads.values.tolist())) == {14: 0.01, 11: 0.002}


def test_write_read_round_trip_solves_identically(tmp_path):
    model = cases.uniaxial_model(cases.plantar_tissue(), [0.8])
    path = write_inp(model, tmp_path / "cube.inp")
    again = read_inp(path)
    assert np.allclose(again.nodes, model.nodes)
    a, b = solve(model), solve(again)
    assert np.allclose(a.u, b.u, atol=1e-12)


@pytest.mark.parametrize(
    "bad,match",
    [
        ("*DYNAMIC\n", r"\*DYNAMIC is not supported inside a step"),
        ("*BOUNDARY\n99, 1, 1\n", "unknown node label"),
        ("*BOUNDARY\n4, 1, 1, 0.1\n*BOUNDARY\n4, 1, 1, 0.2\n", "over-constrained"),
        ("*BOUNDARY\n4, 4, 6\n", "DOFs 1-3 only"),
        ("*SOLUTION TECHNIQUE, TYPE=SEPARATED\n", "TYPE=SEPARATED is not supported"),
        ("*SOLUTION TECHNIQUE, TYPE=QUASI-NEWTON, REFORM KERNEL=0\n", "REFORM KERNEL must be >= 1"),
    ],
)
def test_bad_step_content_is_named(bad, match):
    deck = DECK.replace("*NODE PRINT, NSET=NALL\nU\n", bad)
    with pytest.raises(InpError, match=match):
        parse_inp(deck)


def test_unknown_model_keyword_and_missing_material():
    with pytest.raises(InpError, match=r"\*CONN3D2"):
        parse_inp(DECK.replace("*NSET, NSET=BASE", "*CONN3D2\n*NSET, NSET=BASE"))
    with pytest.raises(InpError, match="unknown MATERIAL=NOPE"):
        parse_inp(DECK.replace("MATERIAL=TISSUE", "MATERIAL=NOPE"))
    with pytest.raises(InpError, match="does not exist"):
        read_inp("/nonexistent/deck.inp")


def test_cli_solve_writes_results(tmp_path):
    model = cases.uniaxial_model(cases.plantar_tissue(), [0.7])
    deck = write_inp(model, tmp_path / "cube.inp")
    out = tmp_path / "res"
    r = CliRunner().invoke(app, ["solve", str(deck), "-o", str(out)])
    assert r.exit_code == 0, r.output
    rows = list(csv.DictReader((out / "nodal.csv").open()))
    assert list(rows[0]) == ["node", "u1", "u2", "u3", "rf1", "rf2", "rf3"]
    top = model.node_sets["top"]
    assert sum(float(rows[i]["rf3"]) for i in top) == pytest.approx(
        cases.closed_form.uniaxial_nominal_stress(cases.plantar_tissue(), 0.7), rel=5e-3)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["converged"] and summary["steps"][0]["increments"] >= 1
    assert (out / "results.vtu").stat().st_size > 0 and (out / "elements.csv").exists()
    # an existing results folder is not overwritten silently
    r2 = CliRunner().invoke(app, ["solve", str(deck), "-o", str(out)])
    assert r2.exit_code != 0 and "--overwrite" in r2.output


def test_solution_technique_is_read_per_step_written_for_abaqus_and_solved_with(tmp_path, monkeypatch):
    """*SOLUTION TECHNIQUE, TYPE=QUASI-NEWTON, REFORM KERNEL=4 in step 1 only: step 1 is solved by
    quasi-Newton (fewer factorisations), step 2 by the solver's default; the ABAQUS deck written
    keeps it, the CalculiX one (which has no such keyword) does not."""
    from footfe.solver import linalg

    deck = DECK.replace("*NODE PRINT, NSET=NALL\nU\n", "*SOLUTION TECHNIQUE, TYPE=QUASI-NEWTON, REFORM KERNEL=4\n")
    m = parse_inp(deck)
    s1, s2 = m.steps
    assert (s1.technique, s1.reform_kernel) == ("quasi-newton", 4) and (s2.technique, s2.reform_kernel) == (None, None)
    abaqus = write_inp(m, tmp_path / "a.inp").read_text()
    assert "*SOLUTION TECHNIQUE, TYPE=QUASI-NEWTON, REFORM KERNEL=4" in abaqus
    assert parse_inp(abaqus).steps[0].technique == "quasi-newton"
    assert "SOLUTION TECHNIQUE" not in write_inp(m, tmp_path / "c.inp", dialect="calculix").read_text()
    # solved with it: an Ogden cube compressed to stretch 0.6 in four increments
    cube = write_inp(cases.uniaxial_model(cases.plantar_tissue(), [0.6], cells=3), tmp_path / "cube.inp").read_text()
    lines = cube.splitlines()
    at = next(k for k, line in enumerate(lines) if line.startswith("*STATIC")) + 2
    qn = parse_inp("\n".join(lines[:at] + ["*SOLUTION TECHNIQUE, TYPE=QUASI-NEWTON"] + lines[at:]))
    assert qn.steps[0].technique == "quasi-newton" and qn.steps[0].reform_kernel is None
    counts = []
    real = linalg.LinearSolver.solve
    monkeypatch.setattr(linalg.LinearSolver, "solve", lambda self, K, b, symmetric=True, **kw: (counts.append(1), real(self, K, b, symmetric, **kw))[1])
    recs = []
    sol = solve(qn, on_increment=recs.append)
    n_qn = len(counts)
    plain = solve(parse_inp(cube))
    assert sol.converged and plain.converged
    assert np.allclose(sol.u, plain.u, rtol=0, atol=1e-4 * np.abs(plain.u).max())
    assert n_qn < sum(r.iterations for r in recs), (n_qn, [r.iterations for r in recs])


def test_trusses_with_patch_ends_are_refused_by_the_writer_by_name(tmp_path):
    """A truss whose ends spread over node patches (TrussBlock.weights) has no T3D2 line of its
    own; the writer names the block and the config switch instead of writing a different model."""
    from footfe.errors import InpError
    from footfe.materials import LinearElastic, TrussElastic
    from footfe.model.inp import write_inp
    from footfe.model.model import Model, SolidBlock, TrussBlock
    from footfe.verification.box import box_tets

    nodes, tets = box_tets((2.0, 1.0, 1.0), (2, 1, 1))
    lig = TrussBlock("LIGAMENTS", [[0, 1, 5]], TrussElastic(260.0), 18.4, weights=[[-0.5, -0.5, 1.0]])
    model = Model(nodes, [SolidBlock("s", tets, LinearElastic(7300.0, 0.3))], truss_blocks=[lig])
    with pytest.raises(InpError, match="LIGAMENTS.*attachment_footprint: 0"):
        write_inp(model, tmp_path / "m.inp")
    assert not (tmp_path / "m.inp").exists()
