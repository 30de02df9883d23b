"""Solver verification: closed forms, independent solves, Newton's convergence rate, bad input."""

import numpy as np
import pytest

from footfe.errors import ModelError
from footfe.materials.elastic import LinearElastic
from footfe.materials.ogden import plantar_tissue
from footfe.model.model import Boundary, Incrementation, Model, NodalLoads, SolidBlock, Step
from footfe.solver.newton import SolverOptions, solve
from footfe.verification import cases
from footfe.verification.box import box_tets, faces


def _assert_rows(rows):
    bad = [r for r in rows if not r.passed]
    assert not bad, cases.format_table(bad)


def test_patch_test_uniform_stress_exact():
    _assert_rows(cases.patch_test())


@pytest.mark.parametrize("stretches,label", [([1.2, 1.5], "tension"), ([0.8, 0.6], "compression")])
def test_uniaxial_ogden_plantar_within_half_percent(stretches, label):
    rows = cases.uniaxial(plantar_tissue(), stretches, label, tol=5e-3)
    _assert_rows(rows)


@pytest.mark.parametrize("stretches", [[1.1, 1.2], [0.8, 0.5]])
def test_uniaxial_hyperfoam_plastazote_within_half_percent(stretches):
    _assert_rows(cases.uniaxial(cases._foam(), stretches, "foam", tol=5e-3))


def test_simple_shear_neo_hookean_closed_form():
    _assert_rows(cases.simple_shear())


def test_cantilever_converges_to_beam_theory():
    rows = cases.cantilever(refinements=((20, 2, 2), (40, 4, 4), (80, 8, 8)), tol=0.03)
    _assert_rows(rows)


def test_large_rigid_rotation_is_strain_free():
    _assert_rows(cases.large_rotation())


def test_tension_only_truss_carries_no_compression():
    _assert_rows(cases.truss_no_compression())


def test_newton_converges_quadratically_on_ogden_compression():
    model = cases.uniaxial_model(plantar_tissue(), [0.6], cells=3)
    st = model.steps[0]
    model = Model(model.nodes, model.solid_blocks, steps=[Step("one", st.boundary, incrementation=Incrementation(1, 1, 1e-3, 1))])
    recs = []
    sol = solve(model, SolverOptions(residual_tol=1e-12, displacement_tol=1e-12, max_iterations=20), on_increment=recs.append)
    assert sol.converged and len(recs) == 1
    r = np.array(recs[0].residuals)
    r = r[r > 1e-13]  # above round-off
    # asymptotic rate p = log(r_k+1 / r_k) / log(r_k / r_k-1) ~ 2 for Newton with a consistent tangent
    p = np.log(r[2:] / r[1:-1]) / np.log(r[1:-1] / r[:-2])
    assert p[-1] > 1.8, (r, p)


def _sparse_spd(n: int, seed: int):
    """A random sparse SPD matrix (n, n), CSC: A A^T + 5 I with A 0.3 % full."""
    import scipy.sparse as sp

    A = sp.random(n, n, density=0.003, random_state=seed)
    return (A @ A.T + 5.0 * sp.eye(n)).tocsc()


def _pardiso_or_skip():
    """footfe.solver.linalg, or the test skipped where PARDISO is not installed."""
    from footfe.solver import linalg

    if "pardiso" not in linalg.available_backends():
        pytest.skip("pypardiso / MKL not installed")
    return linalg


def _cube(material=None, cells=2):
    nodes, tets = box_tets((1.0, 1.0, 1.0), (cells,) * 3)
    return nodes, tets, material or LinearElastic(100.0, 0.3)


def test_unconstrained_model_is_rejected_before_solving():
    nodes, tets, mat = _cube()
    z0 = faces(nodes, 2, 0.0)
    st = Step("s", Boundary(z0, np.full(len(z0), 2), np.zeros(len(z0))))  # only uz held: body can slide/spin
    with pytest.raises(ModelError, match="rigid-body motion.*translation"):
        solve(Model(nodes, [SolidBlock("c", tets, mat)], steps=[st]))


def test_inverted_element_rejected_with_labels():
    nodes, tets, mat = _cube()
    tets = tets.copy()
    tets[5] = tets[5][[1, 0, 2, 3]]
    with pytest.raises(ModelError, match=r"inverted.*labels \[6\].*swap two nodes"):
        Model(nodes, [SolidBlock("c", tets, mat)])


def test_unreferenced_node_rejected():
    nodes, tets, mat = _cube()
    nodes = np.vstack([nodes, [5.0, 5.0, 5.0]])
    with pytest.raises(ModelError, match="belong to no element"):
        Model(nodes, [SolidBlock("c", tets, mat)])


def test_over_constrained_dof_rejected():
    nodes, tets, mat = _cube()
    st = Step("s", Boundary(np.array([0, 0]), np.array([2, 2]), np.array([0.0, 0.1])))
    with pytest.raises(ModelError, match="over-constrained"):
        Model(nodes, [SolidBlock("c", tets, mat)], steps=[st])


def test_failed_step_reports_last_converged_state():
    """A load far beyond what the foam can take: the solver must stop cleanly, not pretend."""
    nodes, tets = box_tets((1.0, 1.0, 1.0), (2, 2, 2))
    z1 = faces(nodes, 2, 1.0)
    x0, y0, z0 = (faces(nodes, a, 0.0) for a in (0, 1, 2))
    bn = np.concatenate([x0, y0, z0])
    bd = np.concatenate([np.zeros(len(x0), int), np.ones(len(y0), int), np.full(len(z0), 2)])
    st = Step("crush", Boundary(bn, bd, np.zeros(len(bn))), NodalLoads(3 * z1 + 2, np.full(len(z1), -50.0)),
              Incrementation(0.5, 1.0, 1e-3, 0.5))
    model = Model(nodes, [SolidBlock("c", tets, plantar_tissue())], steps=[st])
    sol = solve(model)
    assert not sol.converged
    assert "stopped at time" in sol.message and "last converged" in sol.message
    assert sol.steps[0].time_reached < 1.0
    assert np.all(np.isfinite(sol.u))


def test_unstable_material_rejected_before_solving():
    from footfe.errors import MaterialStabilityError
    from footfe.materials.ogden import Ogden

    nodes, tets, _ = _cube()
    bad = Ogden((2.0, -1.95), (2.0, 6.0), (0.05, 0.05))  # mu0 > 0 but unstable beyond ~1 % strain
    z0 = faces(nodes, 2, 0.0)
    st = Step("s", Boundary.fixed(np.repeat(z0, 3), np.tile([0, 1, 2], len(z0))))
    with pytest.raises(MaterialStabilityError, match="block 'c'.*(uniaxial|biaxial|planar|volumetric)"):
        solve(Model(nodes, [SolidBlock("c", tets, bad)], steps=[st]))


def test_unsymmetric_tangent_solved_by_gmres_on_the_cholmod_factor_of_its_symmetric_part():
    """Frictional slip adds a low-rank unsymmetric coupling to a symmetric tangent: GMRES
    preconditioned by the symmetric part's CHOLMOD factor solves it to the LU answer."""
    import scipy.sparse as sp

    from footfe.solver import linalg

    if linalg._cholmod is None:
        pytest.skip("CHOLMOD not installed")
    rng = np.random.default_rng(0)
    n = 3000
    A = sp.random(n, n, density=0.002, random_state=1)
    Ks = (A @ A.T + 5.0 * sp.eye(n)).tocsc()
    rows, cols = rng.integers(0, n, 12), rng.integers(0, n, 12)
    K = (Ks + sp.coo_matrix((rng.normal(size=12), (rows, cols)), shape=(n, n))).tocsc()
    b = rng.normal(size=n)
    ls = linalg.LinearSolver("cholmod")
    x = ls.solve(K, b, symmetric=False)
    assert ls.last_backend == "cholmod+gmres"
    assert np.linalg.norm(K @ x - b) <= 1e-8 * np.linalg.norm(b)
    assert np.allclose(x, sp.linalg.spsolve(K, b), rtol=1e-7, atol=1e-9)


def test_pardiso_ldlt_lu_and_their_failures():
    """PARDISO: LDL^T of a symmetric matrix, definite or indefinite, LU of an unsymmetric one,
    each equal to SuperLU's answer; the analysis is reused while the pattern holds; a singular
    matrix and an empty row are errors, not garbage or a crash."""
    import scipy.sparse as sp

    from footfe.errors import LinearSolverError

    linalg = _pardiso_or_skip()
    rng = np.random.default_rng(0)
    n = 2000
    spd = _sparse_spd(n, 2)
    indefinite = (spd - 6.0 * sp.eye(n)).tocsc()
    unsym = (spd + sp.random(n, n, density=0.001, random_state=3)).tocsc()
    b = rng.normal(size=n)
    ls = linalg.LinearSolver("pardiso", precision="double")
    for K, sym, used, negative in ((spd, True, "pardiso", False), (spd * 2.0, True, "pardiso", False),
                                   (indefinite, True, "pardiso", True), (unsym, False, "pardiso-lu", False)):
        x = ls.solve(K, b, symmetric=sym)
        assert ls.last_backend == used
        assert np.allclose(x, sp.linalg.spsolve(K, b), rtol=1e-8, atol=1e-10)
        assert ls._pardiso[-2, False].indefinite == negative or not sym
    assert ls._pardiso[-2, False].key is not None and len(ls._pardiso) == 2  # one analysis per matrix type
    assert ls._pardiso[-2, False].analyses == 1
    singular = spd.copy()  # DOF 7 without stiffness, its entries kept as stored zeros
    cols = np.repeat(np.arange(n), np.diff(singular.indptr))
    singular.data[(singular.indices == 7) | (cols == 7)] = 0.0
    with pytest.raises(LinearSolverError, match="singular"):
        ls.solve(singular, b)
    singular.eliminate_zeros()
    with pytest.raises(LinearSolverError, match="empty row"):
        ls.solve(singular, b)


class _LaggedSpring:
    """Springs c*u to the ground on every DOF whose stiffness Newton is not told (tangent None):
    Newton turns into a fixed-point iteration that converges linearly, like a point cycling on a
    friction kink that never lets ABAQUS's R_n/R_p criteria hold."""

    def __init__(self, c):
        self.c = c

    def evaluate(self, u, tangent):
        return self.c * u, None, True


def _slow_cube(opts, incrementation=None):
    nodes, tets, mat = _cube(cells=2)
    z0, z1 = faces(nodes, 2, 0.0), faces(nodes, 2, 1.0)
    st = Step("s", Boundary.fixed(np.repeat(z0, 3), np.tile([0, 1, 2], len(z0))),
              NodalLoads(3 * z1 + 2, np.full(len(z1), -0.5)), incrementation or Incrementation(1.0, 1.0, 0.5, 1.0))
    model = Model(nodes, [SolidBlock("c", tets, mat)], steps=[st])
    recs = []
    sol = solve(model, opts, contributions=[_LaggedSpring(10.0)], on_increment=recs.append)
    return sol, recs


class _LaggedNodeSpring(_LaggedSpring):
    """A lagged spring at one node only: everywhere else Newton converges quadratically."""

    def __init__(self, c, node, n_dof):
        super().__init__(c)
        self.mask = np.zeros(n_dof)
        self.mask[3 * node: 3 * node + 3] = 1.0

    def evaluate(self, u, tangent):
        return self.c * self.mask * u, None, True


def _pressed_cube():
    """The 2-cell cube on its base, its top pressed with 0.5 N a node in one increment, and the
    node at the middle of its top face."""
    nodes, tets, mat = _cube(cells=2)
    z0, z1 = faces(nodes, 2, 0.0), faces(nodes, 2, 1.0)
    st = Step("s", Boundary.fixed(np.repeat(z0, 3), np.tile([0, 1, 2], len(z0))),
              NodalLoads(3 * z1 + 2, np.full(len(z1), -0.5)), Incrementation(1.0, 1.0, 0.5, 1.0))
    return Model(nodes, [SolidBlock("c", tets, mat)], steps=[st]), int(z1[len(z1) // 2])


class _HiddenKink:
    """A spring c (u_z - z0) at one node that saturates at +-F, its stiffness hidden from Newton:
    where the solution lies inside its stiff range, every correction overshoots it and the line
    search cuts the step to a few per cent while the residual falls a few per cent an iteration,
    as a plantar skin point on the stick/slip boundary does on the standard foot (s = 0.04,
    7.7e-3 -> 6.9e-3 N over four iterations)."""

    def __init__(self, c, F, node, z0):
        self.c, self.F, self.dof, self.z0 = c, F, 3 * node + 2, z0

    def evaluate(self, u, tangent):
        f = np.zeros_like(u)
        f[self.dof] = np.clip(self.c * (u[self.dof] - self.z0), -self.F, self.F)
        return f, None, True


def test_a_stalled_line_search_within_the_slow_tolerance_ends_the_increment_as_slow_after_would():
    """Measured: without the stall rule the cube's increment runs to slow_after + 1 = 10
    iterations, the residual creeping 2.6e-3 -> 1.6e-3 N at s = 0.08-0.10; with it, the first
    stalled iteration within R_p (the 7th) ends it, 2.6e-3 N, and the states differ by 1.7e-4 of
    the largest displacement (tolerance 1e-3)."""
    model, node = _pressed_cube()
    free = solve(model, SolverOptions())  # where the kink is put: the cube's own solution there
    kink = [_HiddenKink(1e3, 1e-2, node, free.u.reshape(-1)[3 * node + 2])]
    runs = {}
    for stall in (0.1, None):
        recs = []
        sol = solve(model, SolverOptions(displacement_tol=1e-10, stall_step=stall), contributions=kink,
                    on_increment=recs.append)
        assert sol.converged and len(recs) == 1
        runs[stall] = (sol, recs[0])
    (stalled, rec), (slow, rec_slow) = runs[0.1], runs[None]
    assert rec_slow.iterations == 10 and "stalled" not in rec_slow.reason
    assert rec.iterations < 9 and rec.line_steps[-1] <= 0.1 and "stalled: the line search cut iteration" in rec.reason
    assert rec.residuals[-1] > 0.5 * rec.residuals[-2]  # the premise: no progress in its last iteration
    err = np.abs(stalled.u - slow.u).max() / np.abs(slow.u).max()
    assert err < 1e-3, err


def test_a_failed_increment_says_where_its_largest_residual_sat():
    model, node = _pressed_cube()
    strict = SolverOptions(residual_tol=1e-12, residual_tol_slow=1e-12, displacement_tol=1e-12, max_iterations=8)
    recs = []
    sol = solve(model, strict, contributions=[_LaggedNodeSpring(1e3, node, model.n_dof)], on_increment=recs.append)
    assert not sol.converged
    x = model.nodes[node]
    assert f"largest residual at node {node} ({x[0]:.1f}, {x[1]:.1f}, {x[2]:.1f}) mm [c]" in recs[0].reason
    assert recs[0].residual_nodes.count(node) >= 6 and len(recs[0].residual_nodes) == 8


def test_force_norm_criterion_accepts_a_slow_increment_only_once_settled_and_within_its_tolerance():
    strict = SolverOptions(residual_tol=1e-10, residual_tol_slow=1e-10, displacement_tol=1e-10, max_iterations=14)
    sol, recs = _slow_cube(strict)
    assert not sol.converged  # linear convergence: ABAQUS's criteria alone are out of reach in 14 iterations
    r = np.array(recs[0].residuals)
    assert 0.3 < r[-1] / r[-2] < 0.9  # the premise: a linear rate
    exact, _ = _slow_cube(SolverOptions(residual_tol=1e-10, residual_tol_slow=1e-10, displacement_tol=1e-10, max_iterations=80))
    assert exact.converged
    loose = SolverOptions(residual_tol=1e-10, residual_tol_slow=1e-10, displacement_tol=1e-10, max_iterations=14,
                          force_norm_tol=1e-2)
    sol, recs = _slow_cube(loose)
    assert sol.converged and 9 < recs[0].iterations < 14  # never before slow_after (9) iterations
    assert "force-norm criterion" in recs[0].reason  # and the record says how it was accepted
    # and the state it accepts is the solution to about the tolerance
    err = np.abs(sol.u - exact.u).max() / np.abs(exact.u).max()
    assert err < 2e-2, err


def test_force_norm_after_accepts_a_steps_intermediate_increments_early_but_its_last_only_once_settled():
    """Two increments of a slowly (linearly) converging cube: with force_norm_after the first may
    be accepted by the force criterion from that iteration on, the second, whose state the step
    reports, not before slow_after (9), and it ends where the exact solution is."""
    two = Incrementation(0.5, 1.0, 0.5, 0.5)
    strict = dict(residual_tol=1e-10, residual_tol_slow=1e-10, displacement_tol=1e-10)
    exact, _ = _slow_cube(SolverOptions(**strict, max_iterations=80), two)
    late, late_recs = _slow_cube(SolverOptions(**strict, max_iterations=14, force_norm_tol=3e-2), two)
    early, recs = _slow_cube(SolverOptions(**strict, max_iterations=14, force_norm_tol=3e-2, force_norm_after=2), two)
    assert exact.converged and late.converged and early.converged and len(recs) == len(late_recs) == 2
    assert 2 < recs[0].iterations <= 9 < late_recs[0].iterations
    assert "force-norm criterion" in recs[0].reason
    ratios = recs[0].force_ratios  # ||R|| / ||loads and reactions||, one per iteration
    assert len(ratios) == recs[0].iterations and ratios[-1] <= 3e-2 < min(ratios[:-1])
    assert recs[1].iterations > 9 and "force-norm criterion" in recs[1].reason
    err = np.abs(early.u - exact.u).max() / np.abs(exact.u).max()
    assert err < 1e-3, err  # measured 2.1e-4 (4.8e-5 with both increments accepted at iteration 10)


def test_a_step_its_monitor_ends_on_an_early_accepted_increment_iterates_that_state_to_the_final_criteria():
    """The monitor stops the step after its first increment, which the force criterion took early
    (it was not known to be the last): the step iterates on at the same load until a last
    increment's criteria hold, so what it reports is not an early-accepted state."""
    from footfe.solver.newton import NewtonSolver

    nodes, tets, mat = _cube(cells=2)
    z0, z1 = faces(nodes, 2, 0.0), faces(nodes, 2, 1.0)
    half = Step("s", Boundary.fixed(np.repeat(z0, 3), np.tile([0, 1, 2], len(z0))),
                NodalLoads(3 * z1 + 2, np.full(len(z1), -0.25)), Incrementation(1.0, 1.0, 0.5, 1.0))
    strict = dict(residual_tol=1e-10, residual_tol_slow=1e-10, displacement_tol=1e-10)
    exact = solve(Model(nodes, [SolidBlock("c", tets, mat)], steps=[half]), SolverOptions(**strict, max_iterations=80),
                  contributions=[_LaggedSpring(10.0)])
    model = Model(nodes, [SolidBlock("c", tets, mat)], steps=[])
    full = Step("s", half.boundary, NodalLoads(3 * z1 + 2, np.full(len(z1), -0.5)), Incrementation(0.5, 1.0, 0.5, 0.5))
    class Renewals(_LaggedSpring):
        renewals: list = []

        def begin_increment(self, u, renew=True):
            self.renewals.append(renew)

    spring = Renewals(10.0)
    solver = NewtonSolver(model, SolverOptions(**strict, max_iterations=14, force_norm_tol=3e-2, force_norm_after=2),
                          contributions=[spring])
    seen = []  # the state the monitor saw: the early-accepted one
    summ = solver.run_step(full, monitor=lambda t, rf, u: seen.append(u.reshape(-1, 3).copy()) or t)  # "there"
    first, last = solver.history[0], solver.history[-1]
    assert summ.converged and first.early and first.iterations <= 9
    assert len(solver.history) == 2 and last.dt == 0.0 and last.converged and not last.early
    assert summ.iterations == first.iterations + last.iterations
    assert summ.time_reached == pytest.approx(0.5)
    # the iterating on keeps the converged increment's contact facets (a renewal there put 1077 N
    # on the standard foot's talonavicular joint, from 0.05 N)
    assert spring.renewals == [True, False]
    err, early_err = (np.abs(v - exact.u).max() / np.abs(exact.u).max() for v in (solver.u.reshape(-1, 3), seen[0]))
    assert err < 1e-3 and early_err > 10 * err, (err, early_err)  # measured 1.6e-4 and 7.9e-3


def test_the_iterating_on_measures_its_correction_against_the_whole_increment(monkeypatch):
    """The iterating on continues the increment the force criterion accepted early, so ABAQUS's
    correction criterion (c <= C_n Du_max) takes Du over that whole increment. Measured from the
    early-accepted end instead, Du is the corrections themselves and the criterion asks for a
    hundredfold fall: on the slowly converging cube 10 iterations (settled by slow_after) against 8,
    the state within 1e-3 of the exact solution either way (measured 3.4e-4 and 1.6e-4)."""
    import footfe.solver.newton as nw
    from footfe.solver.newton import NewtonSolver

    nodes, tets, mat = _cube(cells=2)
    z0, z1 = faces(nodes, 2, 0.0), faces(nodes, 2, 1.0)
    bc = Boundary.fixed(np.repeat(z0, 3), np.tile([0, 1, 2], len(z0)))
    half = Step("s", bc, NodalLoads(3 * z1 + 2, np.full(len(z1), -0.25)), Incrementation(1.0, 1.0, 0.5, 1.0))
    strict = dict(residual_tol=1e-10, residual_tol_slow=1e-10, displacement_tol=1e-10)
    exact = solve(Model(nodes, [SolidBlock("c", tets, mat)], steps=[half]), SolverOptions(**strict, max_iterations=80),
                  contributions=[_LaggedSpring(10.0)])
    full = Step("s", bc, NodalLoads(3 * z1 + 2, np.full(len(z1), -0.5)), Incrementation(0.5, 1.0, 0.5, 0.5))
    real = nw._increment

    def iterated_on(whole: bool):
        monkeypatch.setattr(nw, "_increment", real if whole else (lambda *a, **k: real(*a, **{**k, "du_before": None})))
        solver = NewtonSolver(Model(nodes, [SolidBlock("c", tets, mat)], steps=[]),
                              SolverOptions(max_iterations=30, force_norm_tol=3e-2, force_norm_after=2),
                              contributions=[_LaggedSpring(10.0)])
        assert solver.run_step(full, monitor=lambda t, rf, u: t).converged
        first, last = solver.history
        assert first.early and last.dt == 0.0 and last.converged
        err = np.abs(solver.u.reshape(-1, 3) - exact.u).max() / np.abs(exact.u).max()
        return last.iterations, err

    (n_whole, err_whole), (n_end, err_end) = iterated_on(True), iterated_on(False)
    assert n_whole < n_end and n_end == 10
    assert err_whole < 1e-3 and err_end < 1e-3


def test_a_monitors_stop_as_is_ends_the_step_unsettled_and_a_restored_state_keeps_its_facets_once():
    """StopAsIs ends the step at the increment just converged, early-accepted as it was (no
    iterating on: the GRF search will go back from it); restore_state brings back the saved state,
    and with keep_facets its next increment keeps the contacts' facets (begin_increment(renew=False)),
    the one after renews."""
    from footfe.solver.newton import NewtonSolver, StopAsIs

    nodes, tets, mat = _cube(cells=2)
    z0, z1 = faces(nodes, 2, 0.0), faces(nodes, 2, 1.0)
    model = Model(nodes, [SolidBlock("c", tets, mat)], steps=[])
    bc = Boundary.fixed(np.repeat(z0, 3), np.tile([0, 1, 2], len(z0)))
    full = Step("s", bc, NodalLoads(3 * z1 + 2, np.full(len(z1), -0.5)), Incrementation(0.5, 1.0, 0.5, 0.5))

    class Renewals(_LaggedSpring):
        renewals: list = []

        def begin_increment(self, u, renew=True):
            self.renewals.append(renew)

    spring = Renewals(10.0)
    strict = dict(residual_tol=1e-10, residual_tol_slow=1e-10, displacement_tol=1e-10)
    solver = NewtonSolver(model, SolverOptions(**strict, max_iterations=14, force_norm_tol=3e-2, force_norm_after=2),
                          contributions=[spring])
    saved, f0 = solver.saved_state(), solver.f_prev.copy()
    summ = solver.run_step(full, monitor=lambda t, rf, u: StopAsIs())
    assert summ.converged and summ.time_reached == pytest.approx(0.5)
    assert len(solver.history) == 1 and solver.history[0].early  # not iterated on
    assert spring.renewals == [True]
    solver.restore_state(saved, f0, keep_facets=True)
    assert np.array_equal(solver.u, saved["u"]) and np.array_equal(solver.f_prev, f0)
    assert solver.run_step(full).converged
    assert spring.renewals == [True, False, True]


def test_a_status_change_cannot_refuse_an_increments_last_iteration_but_an_update_can():
    """A converged iterate refused by contact points changing status (StatusChange: the residual
    is exact) is accepted at the increment's last iteration instead of failing it; a refusal
    that changed the problem (an augmented-Lagrangian update) still fails it there."""
    from footfe.contact.nts import StatusChange

    class Refusing:
        def __init__(self, reason):
            self.reason, self.asked = reason, 0

        def evaluate(self, u, tangent=True):
            return np.zeros(len(u)), None, True

        def check_iteration(self):
            self.asked += 1
            return self.reason

        def status_changes(self):  # flipping points: those iterations' residuals are not a trend
            return 1

    model = cases.uniaxial_model(plantar_tissue(), [0.8], cells=2)
    st = model.steps[0]
    model = Model(model.nodes, model.solid_blocks, steps=[Step("one", st.boundary, incrementation=Incrementation(1.0, 1, 1.0, 1.0))])
    opts = SolverOptions(status_refusals=100, max_iterations=8)
    status = Refusing(StatusChange("contact pair 'A': 3 contact point(s) opened or closed in the last iteration"))
    sol = solve(model, opts, contributions=[status])
    assert sol.converged, sol.message
    assert sol.history[-1].iterations == 8 and status.asked >= 1
    assert "although contact pair 'A'" in sol.history[-1].reason
    update = Refusing("contact pair 'A': augmented-Lagrangian update 1")
    sol = solve(model, opts, contributions=[status, update])  # the update is the reason reported
    assert not sol.converged and sol.history[-1].iterations == 8


def test_growth_after_sets_how_many_easy_increments_in_a_row_grow_the_next():
    """A linear cube converges at once: every increment is easy, so with growth_after = 1 each one
    is 1.5 x the last (0.1, 0.15, 0.225, ...), with ABAQUS's 2 every second one."""
    nodes, tets, mat = _cube(cells=2)
    z0, z1 = faces(nodes, 2, 0.0), faces(nodes, 2, 1.0)
    st = Step("s", Boundary.fixed(np.repeat(z0, 3), np.tile([0, 1, 2], len(z0))),
              NodalLoads(3 * z1 + 2, np.full(len(z1), -1e-3)), Incrementation(0.1, 1.0, 1e-3, 1.0))
    model = Model(nodes, [SolidBlock("c", tets, mat)], steps=[st])
    sizes = {}
    for after in (1, 2):
        recs = []
        assert solve(model, SolverOptions(growth_after=after), on_increment=recs.append).converged
        sizes[after] = [r.dt for r in recs]
    assert sizes[1][:4] == pytest.approx([0.1, 0.15, 0.225, 0.3375])
    assert sizes[2][:5] == pytest.approx([0.1, 0.1, 0.15, 0.15, 0.225])


def test_stabilised_first_increment_ends_at_the_exact_equilibrium_of_a_mechanism():
    """A straight, unstrained string of two tension-only trusses pulled sideways at its middle: at
    the start its transverse stiffness is only the rounding's N0 / L (a mechanism). Closed form:
    2 E A (l / L - 1) v / l = F with l = sqrt(L^2 + v^2). The springs of the stabilised first
    increment must have carried real force (else this tests nothing) and none of it may remain."""
    from scipy.optimize import brentq

    from footfe.materials.truss import TrussElastic
    from footfe.model.model import TrussBlock

    L, E, A, F = 100.0, 260.0, 18.4, 50.0
    nodes = np.array([[-L, 0, 0], [0, 0, 0], [L, 0, 0.0]])
    string = TrussBlock("string", np.array([[0, 1], [1, 2]]), TrussElastic(E, smoothing=1e-3), A)
    bc = Boundary(np.array([0, 0, 0, 2, 2, 2, 1]), np.array([0, 1, 2, 0, 1, 2, 2]), np.zeros(7))
    step = Step("pull", bc, NodalLoads(np.array([4]), np.array([F])), Incrementation(0.5, 1.0, 1e-3, 1.0))
    model = Model(nodes, [], [string], steps=[step])
    v = brentq(lambda v: 2 * E * A * (np.hypot(L, v) / L - 1) * v / np.hypot(L, v) - F, 1e-6, L)
    recs = []
    sol = solve(model, SolverOptions(stabilize=1e-2, check_constraints=False, residual_tol=1e-8), on_increment=recs.append)
    assert sol.converged
    assert sol.u[1, 1] == pytest.approx(v, rel=1e-7)                 # measured: 22.1272010 mm both
    first = recs[0].reason
    assert first.startswith("stabilised first increment")
    spring = float(first.split("spring forces ")[1].split(" N")[0])
    assert spring > 0.1 * F / 2                                      # measured: ~10 N at half the load
    assert all("stabilised" not in r.reason for r in recs[1:])      # the first increment only
    assert "stages" not in first                                     # released at once


def test_a_solver_resumed_at_a_loaded_state_does_not_stabilise_its_first_increment():
    """The string of the test above solved half way and resumed by a fresh solver from that state
    and its load (footfe run --resume): the state is an equilibrium, not a mechanism, so its first
    increment is plain Newton (no springs, no release stage), and it still ends at the closed form."""
    from dataclasses import replace

    from scipy.optimize import brentq

    from footfe.materials.truss import TrussElastic
    from footfe.model.model import TrussBlock
    from footfe.solver.newton import NewtonSolver

    L, E, A, F = 100.0, 260.0, 18.4, 50.0
    nodes = np.array([[-L, 0, 0], [0, 0, 0], [L, 0, 0.0]])
    string = TrussBlock("string", np.array([[0, 1], [1, 2]]), TrussElastic(E, smoothing=1e-3), A)
    bc = Boundary(np.array([0, 0, 0, 2, 2, 2, 1]), np.array([0, 1, 2, 0, 1, 2, 2]), np.zeros(7))
    full = Step("pull", bc, NodalLoads(np.array([4]), np.array([F])), Incrementation(0.5, 1.0, 1e-3, 1.0))
    half = replace(full, loads=NodalLoads(np.array([4]), np.array([F / 2])))
    model = Model(nodes, [], [string], steps=[])
    opt = SolverOptions(stabilize=1e-2, check_constraints=False, residual_tol=1e-8)
    first = NewtonSolver(model, opt)
    assert first.run_step(half).converged and first.history[0].reason.startswith("stabilised")
    recs = []
    resumed = NewtonSolver(model, opt, u0=first.u.copy(), on_increment=recs.append)
    resumed.f_prev = first.f_prev.copy()
    assert resumed.run_step(full).converged
    assert all("stabilised" not in r.reason for r in recs)
    v = brentq(lambda v: 2 * E * A * (np.hypot(L, v) / L - 1) * v / np.hypot(L, v) - F, 1e-6, L)
    assert resumed.u.reshape(-1, 3)[1, 1] == pytest.approx(v, rel=1e-7)


def test_a_failed_one_step_spring_release_is_retried_in_decades_from_the_held_state(monkeypatch):
    """When the springs' release at once fails, the held state is released again through x0.1 and
    x0.01 and still ends at the exact equilibrium (the string of the test above), saying so."""
    from scipy.optimize import brentq

    import footfe.solver.newton as newton
    from footfe.materials.truss import TrussElastic
    from footfe.model.model import TrussBlock

    L, E, A, F = 100.0, 260.0, 18.4, 50.0
    nodes = np.array([[-L, 0, 0], [0, 0, 0], [L, 0, 0.0]])
    string = TrussBlock("string", np.array([[0, 1], [1, 2]]), TrussElastic(E, smoothing=1e-3), A)
    bc = Boundary(np.array([0, 0, 0, 2, 2, 2, 1]), np.array([0, 1, 2, 0, 1, 2, 2]), np.zeros(7))
    step = Step("pull", bc, NodalLoads(np.array([4]), np.array([F])), Incrementation(0.5, 1.0, 1e-3, 1.0))
    v = brentq(lambda v: 2 * E * A * (np.hypot(L, v) / L - 1) * v / np.hypot(L, v) - F, 1e-6, L)
    springs, starts, real = [], [], newton._increment

    def release_fails_once(system, lin, part, u_conv, *a, **k):
        springs.append(None if system.stabilization is None else float(system.stabilization[0].max()))
        starts.append(u_conv.copy())
        if springs == [springs[0], None]:  # the first solve without springs: pretend it cycled
            rec = a[5]
            rec.iterations, rec.reason = 16, "no convergence in 16 iterations (test)"
            return u_conv + 1.0, False, None
        return real(system, lin, part, u_conv, *a, **k)

    monkeypatch.setattr(newton, "_increment", release_fails_once)
    recs = []
    sol = solve(Model(nodes, [], [string], steps=[step]),
                SolverOptions(stabilize=1e-2, check_constraints=False, residual_tol=1e-8), on_increment=recs.append)
    assert sol.converged and sol.u[1, 1] == pytest.approx(v, rel=1e-7)
    k = springs[0]
    assert springs[:5] == [k, None, pytest.approx(0.1 * k), pytest.approx(0.01 * k), None]
    assert np.array_equal(starts[2], starts[1])  # the decades start from the held state, not the failed one
    assert "released in 3 stages after the release at once: no convergence in 16 iterations (test)" in recs[0].reason
    assert recs[0].iterations >= 16  # the failed attempt's iterations are counted


def test_a_crawling_step_stops_with_a_report_after_stall_increments(monkeypatch):
    """Increments that only converge far below the first one (a crawl) stop the step after
    ``stall_increments`` of them, at the last converged state, with a message that says so."""
    import footfe.solver.newton as newton
    from footfe.model.model import Incrementation
    from footfe.verification.cases import cantilever_model

    def only_tiny(system, lin, part, u_conv, f_ext, dofs_c, uc_target, q_hist, opt, rec, flux=None, u_pred=None, **kw):
        rec.iterations = 3
        if rec.dt <= 0.004:
            rec.converged = True
            return u_conv, True, np.zeros_like(u_conv)
        rec.reason = "no convergence (test)"
        return u_conv, False, None

    base = cantilever_model()
    step = base.steps[0]
    step = type(step)(step.name, step.boundary, step.loads, Incrementation(0.25, 1.0, 1e-5, 0.25, 1000))
    monkeypatch.setattr(newton, "_increment", only_tiny)
    for stall, done in ((5, False), (None, True)):
        s = newton.NewtonSolver(base, newton.SolverOptions(stall_increments=stall, check_constraints=False))
        summ = s.run_step(step)
        assert summ.converged is done, summ.message
        if not done:
            assert summ.increments == 5 and 0 < summ.time_reached < 0.05
            assert "stalled" in summ.message and "5 increments in a row" in summ.message


def test_extrapolated_start_cuts_iterations_and_keeps_the_solution():
    """A block pushed along a frictional plane by prescribed motion: starting each increment from
    the last one's change (ABAQUS's extrapolation) reaches the same state in far fewer iterations
    (measured 26 instead of 109)."""
    from footfe.contact import verification as cv

    its, rf = {}, {}
    for ex in (False, True):
        recs = []
        sol = solve(cv.friction_block_model(0.0, push="displacement"), SolverOptions(extrapolate=ex), on_increment=recs.append)
        assert sol.converged
        its[ex], rf[ex] = sum(r.iterations for r in recs), sol.reactions
    assert its[True] < 0.5 * its[False], its
    # the same equilibrium: total push force exact, nodal reactions within the residual tolerance
    assert np.allclose(rf[True].sum(axis=0), rf[False].sum(axis=0), rtol=1e-6, atol=1e-9)
    assert np.abs(rf[True] - rf[False]).max() <= 5e-3 * np.abs(rf[False]).max()  # measured 9e-4


def test_bfgs_direction_is_the_textbook_bfgs_inverse_on_the_factorised_kernel():
    """The two-loop recursion against the dense BFGS inverse update
    H+ = (I - rho s y^T) H (I - rho y s^T) + rho s s^T applied pair by pair to H0 = K0^-1; H
    satisfies the newest secant condition H y = s exactly."""
    from footfe.solver.newton import _bfgs_direction

    rng = np.random.default_rng(4)
    n = 12
    A = rng.normal(size=(n, n))
    K0 = A @ A.T + n * np.eye(n)
    K1 = K0 + np.diag(rng.uniform(0.5, 2.0, n))  # the "true" tangent the secants sample

    class Kernel:
        def resolve(self, b):
            return np.linalg.solve(K0, b)

    updates, H = [], np.linalg.inv(K0)
    for _ in range(4):
        s = rng.normal(size=n)
        y = K1 @ s
        rho = 1.0 / (s @ y)
        updates.append((s, y, rho))
        V = np.eye(n) - rho * np.outer(y, s)
        H = V.T @ H @ V + rho * np.outer(s, s)
    r = rng.normal(size=n)
    assert np.allclose(_bfgs_direction(Kernel(), updates, r), H @ r, rtol=1e-12, atol=1e-12)
    s, y, _ = updates[-1]
    assert np.allclose(_bfgs_direction(Kernel(), updates, y), s, rtol=1e-10)


def test_linear_solver_resolve_reuses_the_last_factorisation_of_every_backend():
    import scipy.sparse as sp

    from footfe.errors import LinearSolverError
    from footfe.solver import linalg

    rng = np.random.default_rng(5)
    n = 300
    A = sp.random(n, n, density=0.01, random_state=6)
    K = (A @ A.T + 4.0 * sp.eye(n)).tocsc()
    b1, b2 = rng.normal(size=n), rng.normal(size=n)
    for backend in linalg.available_backends():
        ls = linalg.LinearSolver(backend, precision="double")
        with pytest.raises(LinearSolverError, match="before any solve"):
            ls.resolve(b1)
        ls.solve(K, b1)
        assert np.allclose(ls.resolve(b2), sp.linalg.spsolve(K, b2), rtol=1e-9, atol=1e-12), backend


def test_mixed_precision_cholesky_is_refined_to_its_tolerance_or_falls_back_to_double():
    """PARDISO's single-precision LDL^T preconditioning CG in double: the solution (and a reused
    factorisation's) within REFINE_TOL of the right-hand side (or the ``rtol`` asked for), as
    spsolve's to that accuracy; a matrix single precision cannot hold (2x2 blocks with eigenvalues
    2e4 and 1e-6 to 1e-2: in float32 the soft one is lost) is solved exactly in double, and the
    next factorisations stay double; an indefinite one in double, and the next one alone."""
    import scipy.sparse as sp

    linalg = _pardiso_or_skip()
    rng = np.random.default_rng(4)
    n = 2000
    # a stiff part (bone, 7300) beside a soft one (tissue, 0.1) in one SPD matrix
    scale = sp.diags(np.where(np.arange(n) < n // 2, np.sqrt(7300.0), np.sqrt(0.1)))
    K = (scale @ _sparse_spd(n, 2) @ scale).tocsc()
    b1, b2 = rng.normal(size=n), rng.normal(size=n)
    ls = linalg.LinearSolver("pardiso")
    assert ls.precision == "mixed"
    exact = sp.linalg.spsolve(K, b1)
    x = ls.solve(K, b1)
    assert ls.last_backend == "pardiso-mixed" and ls.mixed_failures == 0
    assert np.linalg.norm(K @ x - b1) <= linalg.REFINE_TOL * np.linalg.norm(b1)
    assert np.linalg.norm(x - exact) <= 1e-4 * np.linalg.norm(exact)
    assert np.linalg.norm(K @ ls.resolve(b2) - b2) <= linalg.REFINE_TOL * np.linalg.norm(b2)
    # without CG the single-precision solution is well outside that tolerance
    single = ls._pardiso[-2, True]
    r_single = np.linalg.norm(K @ single.resolve(b1) - b1) / np.linalg.norm(b1)
    assert r_single > 10 * linalg.REFINE_TOL
    # a looser forcing term (Newton's linear_rtol) is met by the single-precision solution itself:
    # no CG iteration, that solution returned; a tighter one is met by CG
    for rtol in (2 * r_single, 1e-9):
        y = linalg.LinearSolver("pardiso").solve(K, b1, rtol=rtol)
        r = np.linalg.norm(K @ y - b1) / np.linalg.norm(b1)
        assert r <= rtol and (r > 0.4 * r_single if rtol > r_single else True), (rtol, r, r_single)

    # 2x2 blocks of two stiff DOFs (1e4) whose difference is held by 1e-6 to 1e-2 (a bone on soft
    # tissue): float32 keeps a - c to 1e-3, so the soft pivots are garbled or lost, by factors
    # spread over decades, more than CG_MAXITER iterations of CG can correct
    a, c = 1e4, 10.0 ** rng.uniform(-6.0, -2.0, n // 2)
    bad = sp.block_diag([np.array([[a, a - ci], [a - ci, a]]) for ci in c], format="csc")
    x = ls.solve(bad, b1)
    assert ls.last_backend == "pardiso" and ls.mixed_failures == 1
    assert np.allclose(x, sp.linalg.spsolve(bad, b1), rtol=1e-6, atol=0)
    for _ in range(linalg.DOUBLE_AFTER_FAILURE):
        ls.solve(K, b1)
        assert ls.last_backend == "pardiso"
    ls.solve(K, b1)
    assert ls.last_backend == "pardiso-mixed"
    # an indefinite matrix (negative pivots in single and double precision): its single-precision
    # factor preconditions CG to REFINE_TOL like a definite one's
    indefinite = (K - 1e6 * sp.eye(n)).tocsc()
    x = ls.solve(indefinite, b1)
    assert ls.last_backend == "pardiso-mixed" and ls._pardiso[-2, True].indefinite and ls.mixed_failures == 1
    assert np.linalg.norm(indefinite @ x - b1) <= linalg.REFINE_TOL * np.linalg.norm(b1)
    assert np.linalg.norm(x - sp.linalg.spsolve(indefinite, b1)) <= 1e-4 * np.linalg.norm(x)
    # one whose soft negative eigenvalues float32 loses (each block's are 2a + c and -c, c 1e-6 to 1e-2):
    # solved by the double-precision LDL^T, the next factorisation double too, then mixed again,
    # with no mixed-precision failure counted
    bad_indefinite = sp.block_diag([np.array([[a, a + ci], [a + ci, a]]) for ci in c], format="csc")
    x = ls.solve(bad_indefinite, b1)
    assert ls.last_backend == "pardiso" and ls.mixed_failures == 1 and ls._pardiso[-2, False].indefinite
    exact = sp.linalg.spsolve(bad_indefinite, b1)  # (condition number 2e10: norm-wise to 1e-5)
    assert np.linalg.norm(x - exact) <= 1e-5 * np.linalg.norm(exact)
    ls.solve(K, b1)
    assert ls.last_backend == "pardiso" and not ls._pardiso[-2, False].indefinite
    ls.solve(K, b1)
    assert ls.last_backend == "pardiso-mixed" and ls.mixed_failures == 1
    assert len([k for k in ls._pardiso if k[0] == -2]) == 1  # one symmetric factor kept at a time


def test_pardiso_solves_are_bit_for_bit_reproducible():
    """footfe.solver.linalg sets MKL's conditional numerical reproducibility (MKL_CBWR=AUTO unless
    the user set it) before MKL loads: fresh factorisations of one 52,728-DOF tangent-like matrix
    give the same bits in double and mixed precision. Without it PARDISO's threads changed the
    last bits from call to call (measured on this matrix: 2 of 2 runs of three solves differed),
    and with them a push-off's contact path (the coarse baseline: 71 or 72 iterations)."""
    import os

    import scipy.sparse as sp

    from footfe.verification.box import box_tets

    linalg = _pardiso_or_skip()
    assert os.environ.get("MKL_CBWR")
    nodes, tets = box_tets((1.0, 1.0, 1.0), (25, 25, 25))
    n = len(nodes)
    i, j = np.repeat(tets, 4, axis=1).ravel(), np.tile(tets, (1, 4)).ravel()
    G = sp.coo_matrix((np.where(i == j, 4.0, -1.0), (i, j)), shape=(n, n)).tocsr()  # each tet's graph Laplacian
    K = (sp.kron(G, np.array([[2.0, 0.5, 0.1], [0.5, 2.0, 0.3], [0.1, 0.3, 2.0]])) + 1e-3 * sp.eye(3 * n)).tocsc()
    b = np.random.default_rng(0).standard_normal(3 * n)
    for precision in ("double", "mixed"):
        xs = [linalg.LinearSolver("pardiso", precision=precision).solve(K, b) for _ in range(3)]
        assert all(np.array_equal(xs[0], x) for x in xs[1:]), precision


def test_mixed_precision_factor_keeps_its_analysis_while_the_pattern_only_grows_a_little():
    """A tangent whose pattern grew by a few couplings (contact points reaching new facets) is
    factorised on the analysed pattern, the new entries lumped onto their diagonals, and solved to
    REFINE_TOL by CG with the tangent itself. The pattern is analysed afresh after a lumped solve
    that cost LUMP_CG_EXTRA more CG iterations than the last unlumped one, where CG cannot use the
    lumped factor (couplings far stiffer than their rows), past LUMP_LIMIT, and where entries went."""
    import scipy.sparse as sp

    linalg = _pardiso_or_skip()
    rng = np.random.default_rng(5)
    n = 2000
    K = _sparse_spd(n, 3)
    b = rng.normal(size=n)

    def coupled(K, m, c):
        """K plus m springs of stiffness c between random DOFs it does not couple yet (SPD)."""
        i, j = rng.integers(0, n, 4 * m), rng.integers(0, n, 4 * m)
        new = (i != j) & (np.asarray(abs(K[i, j])).ravel() == 0)
        i, j = i[new][:m], j[new][:m]
        e = np.full(len(i), c)
        C = sp.coo_matrix((np.concatenate([e, e, -e, -e]), (np.concatenate([i, j, i, j]), np.concatenate([i, j, j, i]))),
                          shape=(n, n))
        return (K + C).tocsc(), len(np.unique(np.minimum(i, j) * n + np.maximum(i, j)))

    def solved(ls, K):
        x = ls.solve(K, b)
        assert ls.last_backend == "pardiso-mixed"
        assert np.linalg.norm(K @ x - b) <= linalg.REFINE_TOL * np.linalg.norm(b)

    ls = linalg.LinearSolver("pardiso")
    solved(ls, K)
    single = ls._pardiso[-2, True]
    assert single.analyses == 1 and single.lumped == 0
    K2, m2 = coupled(K, 30, 0.01)  # soft couplings: CG hardly notices
    solved(ls, K2)
    assert single.analyses == 1 and single.lumped == m2 > 20 and not ls._reanalyse
    K3, m3 = coupled(K2, 30, 10.0)  # grown again, stiffer: still the first analysis, but CG paid for it
    solved(ls, K3)
    assert single.analyses == 1 and single.lumped == m2 + m3 and ls._reanalyse
    solved(ls, K3)
    assert single.analyses == 2 and single.lumped == 0 and not ls._reanalyse
    K4, _ = coupled(K3, 100, 1e6)  # a lumped factor CG cannot use: analysed afresh at once
    solved(ls, K4)
    assert single.analyses == 3 and single.lumped == 0 and ls.lumping_failures == 1
    big, m5 = coupled(K4, int(1.5 * linalg.LUMP_LIMIT * K4.nnz / 2), 1e-3)
    solved(ls, big)
    assert m5 > linalg.LUMP_LIMIT * sp.triu(big).nnz and single.analyses == 4 and single.lumped == 0
    solved(ls, K)  # fewer entries than analysed: a new analysis
    assert single.analyses == 5 and single.lumped == 0 and ls.lumping_failures == 1


@pytest.mark.parametrize("problem", ["ogden", "friction"])
def test_quasi_newton_reaches_the_full_newton_solution_with_fewer_factorisations(problem, monkeypatch):
    """ABAQUS's *SOLUTION TECHNIQUE, TYPE=QUASI-NEWTON (FEBio's BFGS): the same equilibrium as
    full Newton, from fewer tangent factorisations (a hyperelastic compression; a block pressed
    and pushed on a frictional plane through contact stick and slip)."""
    from footfe.contact import verification as cv
    from footfe.solver import linalg

    if problem == "ogden":
        model = cases.uniaxial_model(plantar_tissue(), [0.6], cells=3)
        st = model.steps[0]
        model = Model(model.nodes, model.solid_blocks, steps=[Step("one", st.boundary, incrementation=Incrementation(0.25, 1, 1e-3, 0.25))])
    else:
        model = cv.friction_block_model(0.0, push="displacement")
    factorisations = {"n": 0}
    real_solve = linalg.LinearSolver.solve

    def counting(self, K, b, symmetric=True, **kw):
        factorisations["n"] += 1
        return real_solve(self, K, b, symmetric, **kw)

    monkeypatch.setattr(linalg.LinearSolver, "solve", counting)
    out = {}
    for tech in ("full newton", "quasi-newton"):
        factorisations["n"] = 0
        sol = solve(model, SolverOptions(technique=tech, residual_tol=1e-7, displacement_tol=1e-7, max_iterations=40))
        assert sol.converged, (tech, sol.message)
        out[tech] = (sol.u, sol.reactions, factorisations["n"])
    (u_n, rf_n, k_n), (u_q, rf_q, k_q) = out["full newton"], out["quasi-newton"]
    assert k_q < k_n, (k_q, k_n)
    scale = np.abs(u_n).max()
    assert np.abs(u_q - u_n).max() <= 1e-5 * scale, np.abs(u_q - u_n).max() / scale
    assert np.allclose(rf_q.sum(axis=0), rf_n.sum(axis=0), rtol=1e-5, atol=1e-9 * np.abs(rf_n).max())


def test_an_unknown_newton_technique_is_refused_with_the_allowed_ones():
    with pytest.raises(ValueError, match="quasi-newton"):
        SolverOptions(technique="bfgs")


def test_free_block_keeps_its_pattern_when_contact_couplings_vanish_and_grows_for_new_ones():
    """_Partition.K_ff: the values are K_ff + E_ff exactly; a coupling that disappears (a contact
    that opened) stays as a stored zero, so the solver sees the same pattern and keeps its
    symbolic analysis; a new coupling extends the pattern."""
    import scipy.sparse as sp

    from footfe.solver.assembly import Assembler
    from footfe.solver.newton import _Partition

    nodes, tets, mat = _cube(cells=2)
    model = Model(nodes, [SolidBlock("c", tets, mat)])
    asm = Assembler(model)
    _, K, _ = asm.assemble(np.zeros(model.n_dof))
    fixed = np.arange(9)
    part = _Partition(asm, fixed)
    n = model.n_dof
    free = part.free_dofs

    def coupling(pairs, value):
        r, c = np.array(pairs).T
        E = sp.coo_matrix((np.full(len(r), value), (r, c)), shape=(n, n))
        return (E + E.T).tocsr()

    far = [(10, n - 1), (11, n - 2), (3, n - 3)]  # DOF 3 is prescribed: its coupling is not in K_ff
    results = []
    for E in (coupling(far, 2.0), coupling(far[:1], 5.0), None, coupling([(12, n - 5)], 1.0),
              coupling([(13, n - 6), (20, n - 7), (10, n - 1)], 3.0)):
        Kff = part.K_ff((K, E, True))
        dense = K.toarray() + (E.toarray() if E is not None else 0.0)
        assert np.allclose(Kff.toarray(), dense[np.ix_(free, free)], rtol=0, atol=1e-12)
        results.append(Kff)
    same = [np.array_equal(results[0].indices, r.indices) and np.array_equal(results[0].indptr, r.indptr) for r in results[1:3]]
    assert same == [True, True]
    assert results[3].nnz == results[0].nnz + 2  # one new symmetric coupling
    assert results[4].nnz == results[3].nnz + 4  # two more (the third was seen before)
    # the pattern grown in place equals one built from its keys at once
    keys, indptr, indices, base_pos = part.keys, part.indptr, part.indices, part.base_pos
    part._set_pattern(keys)
    assert np.array_equal(indptr, part.indptr) and np.array_equal(indices, part.indices)
    assert np.array_equal(base_pos, part.base_pos)


def test_an_increment_leaving_a_small_remnant_of_the_step_takes_it_too():
    """A bar pulled in increments of 0.45 of the step: the second would leave 0.1 (under a quarter
    of itself), so it runs to the end (0.45, 1.0); without the stretch the step takes a third
    increment for the remnant (0.45, 0.9, 1.0). The solution is the same: F L / (E A)."""
    from footfe.materials.truss import TrussElastic
    from footfe.model.model import TrussBlock

    L, E, A, F = 100.0, 260.0, 18.4, 50.0
    bar = TrussBlock("bar", np.array([[0, 1]]), TrussElastic(E), A)
    bc = Boundary(np.array([0, 0, 0, 1, 1]), np.array([0, 1, 2, 1, 2]), np.zeros(5))
    step = Step("pull", bc, NodalLoads(np.array([3]), np.array([F])), Incrementation(0.45, 1.0, 1e-3, 1.0))
    ends = {}
    for stretch in (0.25, 0.0):
        recs = []
        model = Model(np.array([[0, 0, 0], [L, 0, 0.0]]), [], [bar], steps=[step])
        sol = solve(model, SolverOptions(stretch=stretch, check_constraints=False), on_increment=recs.append)
        assert sol.converged
        ends[stretch] = [round(r.time, 9) for r in recs if r.converged]
        # at ~1 % strain the large-deformation truss is within 1 % of the small-strain F L / (E A)
        assert sol.u[1, 0] == pytest.approx(F * L / (E * A), rel=1e-2)
    assert ends == {0.25: [0.45, 1.0], 0.0: [0.45, 0.9, 1.0]}, ends


def test_without_the_line_search_a_full_step_that_blows_the_residual_up_is_searched():
    """newton._line_search with line_search=False: the full Newton step is taken unless its largest
    residual exceeds SolverOptions.blowup x the iteration's starting one; then the energy search
    runs. One DOF, internal force f(u) = u + 1e4 max(u - 1, 0)^2 (a contact stop at u = 1), load 2:
    from u = 0 the linear tangent steps to u = 2 (residual 1e4 N against 2 N)."""
    from footfe.solver.newton import _line_search

    class Stop:
        def __call__(self, u, tangent=True):
            f = u + 1e4 * np.maximum(u - 1.0, 0.0) ** 2
            return f, None

    u, delta, free, f_ext = np.zeros(1), np.array([2.0]), np.array([0]), np.array([2.0])
    R0 = f_ext - Stop()(u)[0]
    s_full, f_full, _ = _line_search(Stop(), u, delta, free, f_ext, SolverOptions(line_search=False, blowup=None), R0)
    assert s_full == 1.0 and abs(f_full[0] - 2.0) > 1e3
    s, f, _ = _line_search(Stop(), u, delta, free, f_ext, SolverOptions(line_search=False, blowup=100.0), R0)
    # the search's own acceptance (|delta . R| <= 0.8 of the start's): a shorter step that lowers the residual
    assert s < 0.6 and abs(f_ext[0] - f[0]) <= 0.8 * abs(R0[0]), (s, f)
    # a step that raises the residual less than blowup-fold is Newton's own: taken whole
    s_ok, _, _ = _line_search(Stop(), u, np.array([1.02]), free, f_ext, SolverOptions(line_search=False, blowup=100.0), R0)
    assert s_ok == 1.0


def test_the_line_search_evaluates_its_trial_points_without_the_tangent_and_forms_it_once_where_it_stops():
    """The stop of the test above, searched: every trial point is a residual-only evaluation and
    the tangent is formed once, at the accepted step, so the K it returns is that point's (a
    tangent at the standard foot costs 2.9 s, a residual 0.6 s). A full step the search accepts
    at once costs one residual and one tangent there."""
    from footfe.solver.newton import _line_search

    calls = []

    class Stop:
        def __call__(self, u, tangent=True):
            calls.append((float(u[0]), tangent))
            f = u + 1e4 * np.maximum(u - 1.0, 0.0) ** 2
            return f, (np.array([[1.0 + 2e4 * max(u[0] - 1.0, 0.0)]]) if tangent else None)

    u, free, f_ext = np.zeros(1), np.array([0]), np.array([2.0])
    R0 = f_ext - Stop()(u)[0]
    calls.clear()
    s, f, K = _line_search(Stop(), u, np.array([2.0]), free, f_ext, SolverOptions(), R0)
    assert s < 0.6 and len(calls) >= 3
    assert [t for _, t in calls] == [False] * (len(calls) - 1) + [True]
    assert calls[-1][0] == pytest.approx(2.0 * s) and K[0, 0] == pytest.approx(1.0 + 2e4 * max(2.0 * s - 1.0, 0.0))
    calls.clear()
    s, _, K = _line_search(Stop(), u, np.array([0.5]), free, f_ext, SolverOptions(), R0)
    assert s == 1.0 and calls == [(0.5, False), (0.5, True)] and K[0, 0] == 1.0


def test_a_monitor_stops_the_step_where_it_says_and_the_loads_are_the_fraction_reached():
    """NewtonSolver.run_step(monitor=...): the monitor sees each converged increment's reactions;
    once it names a step time (here where the support's reaction would reach 20 N of the 50 N
    pull, from the reactions so far), the increments land on it and the step ends there,
    converged, with the external loads (and reactions) at that fraction: u = 20 L / (E A)."""
    from footfe.materials.truss import TrussElastic
    from footfe.model.model import TrussBlock
    from footfe.solver.newton import NewtonSolver

    L, E, A, F = 100.0, 260.0, 18.4, 50.0
    bar = TrussBlock("bar", np.array([[0, 1]]), TrussElastic(E), A)
    bc = Boundary(np.array([0, 0, 0, 1, 1]), np.array([0, 1, 2, 1, 2]), np.zeros(5))
    step = Step("pull", bc, NodalLoads(np.array([3]), np.array([F])), Incrementation(0.1, 1.0, 1e-3, 1.0))
    model = Model(np.array([[0, 0, 0], [L, 0, 0.0]]), [], [bar], steps=[step])
    seen = []

    def monitor(t, rf, u):
        seen.append((t, -rf[0, 0]))
        return t * 20.0 / seen[-1][1]  # the reaction is linear in the load: where it is 20 N

    recs = []
    solver = NewtonSolver(model, SolverOptions(check_constraints=False), on_increment=recs.append)
    summ = solver.run_step(step, monitor=monitor)
    assert summ.converged and "stopped by its monitor" in summ.message
    assert summ.time_reached == pytest.approx(0.4, rel=1e-9)
    assert seen[0][1] == pytest.approx(0.1 * F, rel=1e-6)  # the reactions of the first increment
    assert solver.f_prev[3] == pytest.approx(0.4 * F, rel=1e-12)
    assert -solver.reactions()[0, 0] == pytest.approx(20.0, rel=1e-6)
    assert solver.u[3] == pytest.approx(20.0 * L / (E * A), rel=1e-2)
    assert [round(r.time, 9) for r in recs if r.converged][-1] == 0.4


def test_after_a_cutback_the_line_search_runs_for_line_search_on_cutback_increments(monkeypatch):
    """Without the line search, the increments after a cutback are damped until
    SolverOptions.line_search_on_cutback of them have converged, then full Newton again (None:
    to the step's end). A bar pulled in 0.1 increments; the second attempt is made to fail."""
    import footfe.solver.newton as nw
    from footfe.materials.truss import TrussElastic
    from footfe.model.model import TrussBlock

    bar = TrussBlock("bar", np.array([[0, 1]]), TrussElastic(260.0), 18.4)
    bc = Boundary(np.array([0, 0, 0, 1, 1]), np.array([0, 1, 2, 1, 2]), np.zeros(5))
    step = Step("pull", bc, NodalLoads(np.array([3]), np.array([50.0])), Incrementation(0.1, 1.0, 1e-3, 0.1, 100))
    real = nw._increment
    for lsc, expected in ((4, [False, False] + [True] * 4 + [False] * 6), (None, [False, False] + [True] * 10)):
        calls = []

        def fake(system, lin, part, u_conv, *a, calls=calls, **kw):
            opt = a[4]
            calls.append(opt.line_search)
            if len(calls) == 2:
                a[5].reason = "made to fail"
                return u_conv, False, None
            return real(system, lin, part, u_conv, *a)

        monkeypatch.setattr(nw, "_increment", fake)
        model = Model(np.array([[0, 0, 0], [100.0, 0, 0.0]]), [], [bar], steps=[step])
        sol = solve(model, SolverOptions(line_search=False, line_search_on_cutback=lsc, check_constraints=False, growth=1.0))
        assert sol.converged
        assert calls[:len(expected)] == expected, (lsc, calls)


def test_a_lurch_along_a_soft_mode_is_limited_to_max_correction_and_converges():
    """A node held by a soft truss (0.01 N/mm: soft tissue round a bone whose joints have opened)
    and a stiff stop 1 mm away (1000 N/mm: the joint closing), pulled by 50 N; beyond 1.5 mm the
    'tissue' inverts. Closed form: 0.01 u + 1000 (u - 1) = 50, u = 1.04999... Newton's first step
    along the soft truss alone is 5000 mm (250 mm at the smallest increment allowed here), inverted
    at every halving: unlimited, the step fails. Limited to max_correction = 2 mm, the line search
    halves what inverts, the node reaches the stop within two iterations and Newton converges."""
    import scipy.sparse as sp

    from footfe.materials.truss import TrussElastic
    from footfe.model.model import TrussBlock
    from footfe.solver.assembly import InvertedElementsError

    class StopAndTissue:
        def evaluate(self, u, tangent=True):
            x = u[3]
            if x > 1.5:
                raise InvertedElementsError(1, "TISSUE")
            f = np.zeros(6)
            f[3] = 1000.0 * max(x - 1.0, 0.0)
            K = sp.csr_matrix(([1000.0 if x > 1.0 else 0.0], ([3], [3])), shape=(6, 6)) if tangent else None
            return f, K, True

    nodes = np.array([[0.0, 0, 0], [10.0, 0, 0]])
    truss = TrussBlock("tissue", np.array([[0, 1]]), TrussElastic(1.0), 0.1)
    bc = Boundary(np.array([0, 0, 0, 1, 1]), np.array([0, 1, 2, 1, 2]), np.zeros(5))
    step = Step("pull", bc, NodalLoads(np.array([3]), np.array([50.0])), Incrementation(1.0, 1.0, 0.05, 1.0))
    model = Model(nodes, [], [truss], steps=[step])
    u_exact = (50.0 + 1000.0) / (1000.0 + 0.01)
    free = solve(model, SolverOptions(max_correction=None, check_constraints=False), contributions=[StopAndTissue()])
    assert not free.converged and "inverted" in free.message
    limited = solve(model, SolverOptions(max_correction=2.0, check_constraints=False, residual_tol=1e-10, displacement_tol=1e-10), contributions=[StopAndTissue()])
    assert limited.converged
    assert limited.u[1, 0] == pytest.approx(u_exact, rel=1e-6)
    assert limited.steps[0].iterations <= 8


def test_the_forcing_term_is_loose_far_from_the_solution_and_tight_near_it(monkeypatch):
    """Eisenstat & Walker's forcing term (SolverOptions.linear_rtol_max): an increment's first
    linear solve stops at linear_rtol_max of its right-hand side, later ones at 0.9 (||R_k|| /
    ||R_k-1||)^2, never under linear_rtol; the hyperelastic cube ends where exact solves take it."""
    import footfe.solver.linalg as linalg

    asked = []
    solve_lin = linalg.LinearSolver.solve

    def spy(self, K, b, symmetric=True, rtol=linalg.REFINE_TOL):
        asked.append((float(np.linalg.norm(b)), rtol))
        return solve_lin(self, K, b, symmetric, rtol)

    nodes, tets, _ = _cube(plantar_tissue(), cells=2)
    z0, z1 = faces(nodes, 2, 0.0), faces(nodes, 2, 1.0)
    st = Step("s", Boundary.fixed(np.repeat(z0, 3), np.tile([0, 1, 2], len(z0))),
              NodalLoads(3 * z1 + 2, np.full(len(z1), -2e-3)), Incrementation(1.0, 1.0, 0.5, 1.0))
    model = Model(nodes, [SolidBlock("c", tets, plantar_tissue())], steps=[st])
    tight = dict(residual_tol=1e-9, displacement_tol=1e-9)
    exact = solve(model, SolverOptions(**tight, linear_rtol_max=None, precision="double"))
    monkeypatch.setattr(linalg.LinearSolver, "solve", spy)
    sol = solve(model, SolverOptions(**tight, linear_rtol=1e-4, linear_rtol_max=1e-2))
    assert exact.converged and sol.converged and len(asked) >= 3
    assert asked[0][1] == 1e-2
    for (r0, _), (r1, eta) in zip(asked, asked[1:]):
        assert eta == pytest.approx(min(max(0.9 * (r1 / r0) ** 2, 1e-4), 1e-2), rel=1e-12)
    assert asked[-1][1] == 1e-4
    np.testing.assert_allclose(sol.u, exact.u, rtol=0, atol=1e-8 * np.abs(exact.u).max())
