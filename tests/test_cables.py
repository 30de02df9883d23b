"""Sliding cables (tendons over frictionless pulleys) against a finite difference and closed forms."""

import numpy as np
import pytest

from footfe.materials.truss import TrussElastic
from footfe.model.model import Boundary, Incrementation, Model, NodalLoads, Step, TrussBlock
from footfe.solver.cables import CableSet, SlidingCable
from footfe.solver.newton import NewtonSolver, SolverOptions


def test_cable_tangent_equals_central_difference_of_its_forces():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(6, 3)) * 10
    law = TrussElastic(450.0, smoothing=1e-3)
    cs = CableSet([SlidingCable("a", np.array([0, 1, 2, 3]), law, 12.5), SlidingCable("b", np.array([0, 1, 4, 5]), law, 3.0)], X)
    for scale in (0.3, 1e-4):  # taut, and at the rounded slack kink
        u = rng.normal(size=18) * scale
        f, K, sym = cs.evaluate(u, True)
        h = 1e-6
        Kfd = np.column_stack([(cs.evaluate(u + h * e, False)[0] - cs.evaluate(u - h * e, False)[0]) / (2 * h) for e in np.eye(18)])
        assert sym and np.abs(K.toarray() - Kfd).max() <= 1e-6 * np.abs(Kfd).max()
        assert np.abs(K.toarray() - K.toarray().T).max() <= 1e-9 * np.abs(Kfd).max()


def test_muscle_force_reaches_the_insertion_round_a_pulley():
    """A free muscle end pulled by F; the cable wraps a fixed pulley node at a right angle and
    inserts on a fixed node. Closed form: tension F in both segments, pulley reaction F (e_in + e_out),
    insertion reaction F along the last segment, L = L0 (1 + F / (E A))."""
    E, A, F = 450.0, 12.5, 300.0
    X = np.array([[0.0, 0, 20], [0, 0, 0], [30, 0, 0]])  # end (free), pulley, insertion
    law = TrussElastic(E, no_compression=True, smoothing=1e-3)  # exact beyond 0.05 % strain; F / (E A) is 5.3 %
    cable = SlidingCable("FHL", np.array([0, 1, 2]), law, A)
    cs = CableSet([cable], X)
    fixed = np.array([1, 2])
    # (the end's out-of-plane DOF held too: the rigid-body check sees pulley, insertion and end as one body)
    st = Step("pull", Boundary.fixed(np.r_[np.repeat(fixed, 3), 0], np.r_[np.tile([0, 1, 2], 2), 1]),
              NodalLoads(np.array([2]), np.array([F])), Incrementation(1.0, 1.0, 0.1, 1.0))
    frame = TrussBlock("frame", np.array([[1, 2]]), TrussElastic(E), 1.0)  # the bones, held: a model needs an element
    model = Model(X, [], [frame], steps=[st], check_unreferenced=False)
    solver = NewtonSolver(model, SolverOptions(residual_tol=1e-10, displacement_tol=1e-10), contributions=[cs])
    assert solver.run_step(st).converged
    N, eps = cs.tensions(solver.u)
    assert N[0] == pytest.approx(F, rel=1e-9)
    assert cs.lengths(solver.u)[0] == pytest.approx(50.0 * (1 + F / (E * A)), rel=1e-9)
    rf = solver.reactions()
    # reactions on the cable: the pulley is pulled towards both its neighbours, the insertion back
    # along the last segment; the supports push the other way
    assert rf[1] == pytest.approx(-F * (np.array([0, 0, 1.0]) + np.array([1.0, 0, 0])), abs=1e-6 * F)
    assert rf[2] == pytest.approx([F, 0, 0], abs=1e-6 * F)
    # a slack cable (its end pushed 1 mm towards the pulley) carries nothing
    assert cs.tensions(np.r_[0, 0, -1.0, np.zeros(6)])[0][0] == 0.0


def test_cable_points_spread_over_patches_keep_the_tangent_and_the_force():
    """Path nodes whose point is a patch's weighted mean (``patches``): the tangent is still the
    central difference of the forces, and each patch carries the force the point would, split
    by its weights (same resultant as the same cable on the patches' means as nodes)."""
    rng = np.random.default_rng(5)
    X = rng.normal(size=(9, 3)) * 10
    law = TrussElastic(450.0, smoothing=1e-3)
    patches = {1: ([1, 6, 7], [0.5, 0.25, 0.25]), 3: ([3, 8], [0.5, 0.5])}
    cables = [SlidingCable("a", np.array([0, 1, 2, 3]), law, 12.5), SlidingCable("b", np.array([0, 1, 4, 5]), law, 3.0)]
    cs = CableSet(cables, X, patches)
    u = rng.normal(size=27) * 0.3
    f, K, sym = cs.evaluate(u, True)
    h = 1e-6
    Kfd = np.column_stack([(cs.evaluate(u + h * e, False)[0] - cs.evaluate(u - h * e, False)[0]) / (2 * h) for e in np.eye(27)])
    assert sym and np.abs(K.toarray() - Kfd).max() <= 1e-6 * np.abs(Kfd).max()
    # the same cables with their points as nodes at the patches' means
    x = X + u.reshape(-1, 3)
    Xm, um = X.copy(), u.reshape(-1, 3).copy()
    for node, (nodes, w) in patches.items():
        Xm[node] = np.average(X[nodes], axis=0, weights=w)
        um[node] = np.average(x[nodes], axis=0, weights=w) - Xm[node]
    fm = CableSet(cables, Xm).evaluate(um.ravel(), False)[0].reshape(-1, 3)
    f3 = f.reshape(-1, 3)
    for node, (nodes, w) in patches.items():
        np.testing.assert_allclose(f3[nodes], np.outer(w, fm[node]), rtol=1e-9, atol=1e-12)
    others = [0, 2, 4, 5]
    np.testing.assert_allclose(f3[others], fm[others], rtol=1e-9)
    np.testing.assert_allclose(cs.lengths(u), CableSet(cables, Xm).lengths(um.ravel()), rtol=1e-12)
