"""Reaction-controlled steps (footfe.solver.newton.ReactionControl): the load factor solved for so
that a sum of reactions meets its target, checked against a closed form and against load control."""

import numpy as np
import pytest

from footfe.errors import ModelError
from footfe.materials.ogden import Ogden
from footfe.materials.truss import TrussElastic
from footfe.model.model import Boundary, Incrementation, Model, NodalLoads, SolidBlock, Step, TrussBlock
from footfe.solver.newton import NewtonSolver, ReactionControl, SolverOptions
from footfe.verification.box import box_tets, faces


def _bar(n_el=4, length=40.0):
    """A bar on the x axis fixed at both ends (statically indeterminate), its nodes free along x only."""
    x = np.linspace(0.0, length, n_el + 1)
    nodes = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    el = np.stack([np.arange(n_el), np.arange(1, n_el + 1)], axis=1)
    model = Model(nodes, [], [TrussBlock("bar", el, TrussElastic(200.0, 0.3, no_compression=False), 2.0)])
    ends = np.array([0, n_el])
    inner = np.arange(1, n_el)
    nodes_bc = np.concatenate([np.repeat(ends, 3), np.repeat(inner, 2)])
    dofs_bc = np.concatenate([np.tile([0, 1, 2], 2), np.tile([1, 2], len(inner))])
    bc = Boundary.fixed(nodes_bc, dofs_bc)
    return model, bc


def test_a_load_that_holds_one_wall_reaction_of_an_indeterminate_bar_at_its_target_is_the_closed_form():
    """P at a = 10 mm of a 40 mm bar fixed at both ends: the left wall takes P (L - a) / L. Asked
    for a left reaction of -3 N, the control must find P = 3 L / (L - a) = 4 N, to rounding."""
    model, bc = _bar()
    pattern = np.zeros(model.n_dof)
    pattern[3 * 1] = 1.0  # 1 N along x at node 1 (x = 10 mm)
    step = Step("held", bc, NodalLoads.empty(),
                Incrementation(1.0, 1.0, 1e-3, 1.0, 10))
    # (a line of nodes turning about itself moves none of them: the rigid-mode check cannot tell)
    solver = NewtonSolver(model, SolverOptions(check_constraints=False))
    summ = solver.run_step(step, control=ReactionControl(pattern, np.array([0]), -3.0))
    assert summ.converged, summ.message
    assert summ.load_change == pytest.approx(4.0, rel=1e-10)
    assert solver.reactions()[0, 0] == pytest.approx(-3.0, rel=1e-10)
    assert solver.reactions()[4, 0] == pytest.approx(-1.0, rel=1e-10)  # the right wall the rest
    assert np.allclose(solver.f_prev, 4.0 * pattern)
    assert summ.iterations <= 2  # linear: the bordered Newton step is exact


def _toy():
    """The targeting tests' block: standing on its base, held by the lower half of one side,
    pressed obliquely on its top, so its base carries a nonlinear part of the load."""
    nodes, tets = box_tets((10.0, 10.0, 10.0), (2, 2, 2))
    model = Model(nodes, [SolidBlock("B", tets, Ogden((0.05,), (2.0,), (4.0,)))])
    ground = faces(nodes, 2, 0.0)
    side = faces(nodes, 0, 0.0)
    leg = side[(nodes[side, 2] > 1e-9) & (nodes[side, 2] < 5.0 + 1e-9)]
    top = faces(nodes, 2, 10.0)
    fixed = np.concatenate([ground, leg])
    bc = Boundary.fixed(np.repeat(fixed, 3), np.tile([0, 1, 2], len(fixed)))
    d = np.array([0.6, 0.0, -0.8])
    unit = NodalLoads((3 * top[:, None] + np.arange(3)).ravel(), np.tile(d / len(top), len(top)))
    return model, bc, unit, ground


def test_a_controlled_step_lands_the_ground_reaction_where_load_control_at_the_found_load_puts_it():
    """Ogden block, large strain: the control's load, applied by plain load control from the same
    start, gives the same ground reaction (the target) to the solver's tolerance; the constraint's
    residual falls quadratically once close."""
    model, bc, unit, ground = _toy()
    p = unit.vector(model.n_dof)
    recs = []
    solver = NewtonSolver(model, SolverOptions(), on_increment=recs.append)
    ctl = ReactionControl(p, 3 * ground + 2, 1.5)
    summ = solver.run_step(Step("controlled", bc, unit, Incrementation(0.5, 1.0, 1e-3, 1.0, 20)), control=ctl)
    assert summ.converged, summ.message
    tmf = summ.load_change
    assert solver.reactions()[ground, 2].sum() == pytest.approx(1.5, rel=1e-4)
    assert 1.5 < tmf / 0.8 < 10.0  # the base takes part of the vertical load only
    ref = NewtonSolver(model, SolverOptions())
    loads = NodalLoads(unit.dofs, tmf * unit.values)
    r = ref.run_step(Step("loaded", bc, loads, Incrementation(0.5, 1.0, 1e-3, 1.0, 20)))
    assert r.converged, r.message
    assert ref.reactions()[ground, 2].sum() == pytest.approx(1.5, rel=2e-3)
    assert np.abs(ref.u - solver.u).max() <= 2e-3 * np.abs(ref.u).max()
    # Newton on the bordered system: the last increment's constraint residuals fall quadratically
    c = [x for x in recs[-1].control_residuals if x > 1e-11]
    assert len(c) >= 3 and c[-1] <= 10.0 * c[-2] ** 2 / c[-3] + 1e-12, recs[-1].control_residuals


def test_the_control_also_unloads_and_keeps_the_step_that_reached_it():
    """From a loaded state, a lower target unloads; the summary's load change is negative and
    the loads the solver ends on are the start's plus it."""
    model, bc, unit, ground = _toy()
    p = unit.vector(model.n_dof)
    solver = NewtonSolver(model, SolverOptions())
    first = solver.run_step(Step("up", bc, unit, Incrementation(0.5, 1.0, 1e-3, 1.0, 20)), control=ReactionControl(p, 3 * ground + 2, 1.5))
    f_up = solver.f_prev.copy()
    down = solver.run_step(Step("down", bc, unit, Incrementation(1.0, 1.0, 1e-3, 1.0, 20)), control=ReactionControl(p, 3 * ground + 2, 1.0))
    assert first.converged and down.converged, down.message
    assert down.load_change < 0
    assert np.allclose(solver.f_prev, f_up + down.load_change * p)
    assert solver.reactions()[ground, 2].sum() == pytest.approx(1.0, rel=1e-4)


def test_a_control_on_a_dof_the_step_does_not_prescribe_is_refused_by_name():
    model, bc, unit, ground = _toy()
    solver = NewtonSolver(model, SolverOptions())
    top_free = int(unit.dofs[0])
    with pytest.raises(ModelError, match="not prescribed"):
        solver.run_step(Step("x", bc, unit), control=ReactionControl(unit.vector(model.n_dof), np.array([top_free]), 1.0))
    with pytest.raises(ValueError, match="non-zero load"):
        ReactionControl(np.zeros(model.n_dof), 3 * ground + 2, 1.0)


def test_the_constraint_gradient_is_the_weighted_rows_of_the_whole_tangent():
    """_Partition.K_cf_T_dot: w . (K_cf du) for the solids' tangent plus a contribution's COO
    entries (duplicates, some in the weighted rows, some not), against the dense product."""
    import scipy.sparse as sp

    from footfe.solver.newton import _Partition

    model, bc, unit, ground = _toy()
    solver = NewtonSolver(model, SolverOptions())
    u = 0.01 * np.random.default_rng(1).standard_normal(model.n_dof)
    _, K, _ = solver.asm.assemble(u, tangent=True)
    dofs = np.unique(bc.global_dofs)
    part = _Partition(solver.asm, dofs)
    rng = np.random.default_rng(2)
    rows = np.concatenate([rng.choice(dofs, 40), rng.integers(0, model.n_dof, 40)])
    cols = rng.integers(0, model.n_dof, 80)
    extra = sp.coo_matrix((rng.standard_normal(80), (rows, cols)), shape=K.shape)
    w = np.zeros(len(dofs))
    w[np.searchsorted(dofs, 3 * ground + 2)] = 1.0
    dense = (K + extra).toarray()
    expected = dense[np.ix_(dofs, part.free_dofs)].T @ w
    got = part.K_cf_T_dot((K, extra, False), w)
    assert np.allclose(got, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())
    assert np.allclose(part.K_cf_T_dot((K, None, True), w), dense[np.ix_(dofs, part.free_dofs)].T @ w - extra.toarray()[np.ix_(dofs, part.free_dofs)].T @ w)
