"""Newton corrections of stiff bodies applied as finite rotations (footfe.solver.rigid)."""

import numpy as np
import pytest

from footfe.errors import ModelError
from footfe.materials.elastic import LinearElastic
from footfe.materials.ogden import Ogden
from footfe.model.model import Boundary, Incrementation, Model, NodalLoads, SolidBlock, Step
from footfe.solver.newton import NewtonSolver, SolverOptions
from footfe.solver.rigid import StiffBodies, rotate
from footfe.verification.box import box_tets, faces


def _cloud(n=40, seed=1):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 3)) * [3.0, 1.0, 0.5] + [10.0, -2.0, 5.0]


def test_rodrigues_matches_the_rotation_matrix():
    r = _cloud(5)
    th = np.array([0.3, -0.2, 0.9])
    t = np.linalg.norm(th)
    k = th / t
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    R = np.eye(3) + np.sin(t) * Kx + (1 - np.cos(t)) * Kx @ Kx
    np.testing.assert_allclose(rotate(r, np.tile(th, (5, 1))), r @ R.T, atol=1e-12)
    np.testing.assert_allclose(rotate(r, np.zeros((5, 3))), r, atol=0)


def test_a_linearised_rigid_correction_is_applied_as_the_exact_rigid_motion():
    """d = a + w x (x - c): the body moves by a and turns by s w about its centroid, every distance
    kept (to round-off), where the straight line would stretch it by |w|^2 / 2 = 12.5 %."""
    X = _cloud()
    u0 = 0.1 * _cloud(seed=2)
    x0 = X + u0
    c = x0.mean(axis=0)
    a, w = np.array([0.5, -1.0, 2.0]), np.array([0.1, 0.4, -0.3])
    d = (a + np.cross(w, x0 - c)).ravel()
    sb = StiffBodies(X, [np.arange(len(X))])
    free = np.arange(3 * len(X))
    dist = lambda x: np.linalg.norm(x[:, None] - x[None], axis=2)  # noqa: E731
    for s in (1.0, 0.5):
        x = X + sb.advance(u0.ravel(), free, d, s).reshape(-1, 3)
        np.testing.assert_allclose(dist(x), dist(x0), atol=1e-10)
        np.testing.assert_allclose(x.mean(axis=0), c + s * a, atol=1e-10)
        np.testing.assert_allclose(x - x.mean(axis=0), rotate(x0 - c, np.tile(s * w, (len(X), 1))), atol=1e-10)
    straight = x0 + d.reshape(-1, 3)
    assert np.abs(dist(straight) - dist(x0)).max() > 0.05 * dist(x0).max()


def test_the_update_agrees_with_the_correction_to_first_order_and_leaves_deformation_linear():
    """The difference from u + s d is O(s^2) (the correction itself is unchanged), and a body whose
    correction has no rotation (a stretch of a cube's corners about its centre) moves linearly."""
    X = _cloud()
    rng = np.random.default_rng(3)
    d = rng.normal(size=3 * len(X))
    sb = StiffBodies(X, [np.arange(len(X))])
    free = np.arange(3 * len(X))
    u = np.zeros(3 * len(X))
    gap = [np.abs(sb.advance(u, free, d, s) - s * d).max() for s in (0.1, 0.05)]
    assert gap[0] / gap[1] == pytest.approx(4.0, rel=0.05)
    cube = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
    stretch = ((cube - 0.5) * [0.2, -0.1, 0.05]).ravel()
    sb = StiffBodies(cube, [np.arange(8)])
    np.testing.assert_allclose(sb.advance(np.zeros(24), np.arange(24), stretch, 0.7), 0.7 * stretch, atol=1e-14)


def test_bodies_with_a_prescribed_dof_move_linearly_and_overlapping_bodies_are_refused():
    X = _cloud()
    d = np.random.default_rng(4).normal(size=3 * len(X))
    sb = StiffBodies(X, [np.arange(20), np.arange(20, 40)])
    free = np.setdiff1d(np.arange(3 * len(X)), [0])  # body 1 has node 0's x prescribed
    out = sb.advance(np.zeros(3 * len(X)), free, d[free], 1.0)
    lin = np.zeros(3 * len(X))
    lin[free] = d[free]
    np.testing.assert_allclose(out[:60], lin[:60], atol=0)   # body 1: linear
    assert np.abs(out[60:] - lin[60:]).max() > 1e-3          # body 2: turned
    with pytest.raises(ModelError, match="share nodes"):
        StiffBodies(X, [np.arange(20), np.arange(15, 30)])


def test_the_turn_fades_out_over_blend_into_the_nodes_round_a_body():
    """A node 2 mm from a body (blend 8 mm) takes 3/4 of the turn's second-order part, one 10 mm
    away none, and one with a prescribed DOF none, so no element next to the body is stretched by
    the whole jump from an exact turn to a straight line."""
    body = np.array([[0.0, 0, 0], [4, 0, 0], [0, 4, 0], [0, 0, 4], [4, 4, 4]])
    X = np.vstack([body, [[6.0, 4, 4], [14.0, 4, 4], [4, 6.0, 4]]])
    sb = StiffBodies(X, [np.arange(5)], blend=8.0)
    c = body.mean(axis=0)
    w = np.array([0.0, 0.0, 0.3])
    d = np.zeros((8, 3))
    d[:5] = np.cross(w, body - c)
    d[5:] = np.cross(w, X[5:] - c)  # the neighbours follow the turn, linearised
    free = np.setdiff1d(np.arange(24), [7 * 3 + 2])  # node 7's z prescribed
    out = sb.advance(np.zeros(24), free, d.ravel()[free], 1.0).reshape(-1, 3)
    r = X - c
    second = rotate(r, np.tile(w, (8, 1))) - r - np.cross(w, r)
    np.testing.assert_allclose(out[5], d[5] + 0.75 * second[5], atol=1e-12)
    np.testing.assert_allclose(out[6], d[6], atol=1e-12)
    lin7 = d[7].copy()
    lin7[2] = 0.0
    np.testing.assert_allclose(out[7], lin7, atol=1e-12)
    np.testing.assert_allclose(out[:5] + body - (out[:5] + body).mean(axis=0), rotate(body - c, np.tile(w, (5, 1))), atol=1e-12)


def _lever(force):
    """A 10 mm 'bone' (E 7300 MPa) on a 2 mm layer of soft tissue (neo-Hookean, mu 0.05 MPa) fixed at
    its base, pushed sideways at its top: the bone tilts on the shearing layer."""
    nodes, tets = box_tets((2.0, 2.0, 12.0), (2, 2, 12))
    zc = nodes[tets].mean(axis=1)[:, 2]
    soft = Ogden.from_poisson((0.05,), (2.0,), nu=0.45, volumetric="febio")
    blocks = [SolidBlock("SOFT", tets[zc < 2.0], soft), SolidBlock("BONE", tets[zc >= 2.0], LinearElastic(7300.0, 0.3))]
    base, top = faces(nodes, 2, 0.0), faces(nodes, 2, 12.0)
    bc = Boundary(np.repeat(base, 3), np.tile([0, 1, 2], len(base)), np.zeros(3 * len(base)))
    loads = NodalLoads(3 * top, np.full(len(top), force / len(top)))
    return nodes, blocks, bc, loads, top, np.unique(tets[zc >= 2.0])


def test_a_stiff_lever_tilting_on_soft_tissue_converges_in_one_increment_to_the_linear_updates_solution():
    """Measured: 1 increment of 7 iterations to the top's 3.0921003 mm sideways (a 17 deg tilt);
    the straight-line update without a line search takes 80 increments and 673 iterations to the
    same state, and with the line search (steps cut to 0.02-0.2) it did not finish in 100."""
    nodes, blocks, bc, loads, top, bone = _lever(0.01)
    opts = SolverOptions(line_search=True, residual_tol=1e-8, displacement_tol=1e-8, max_iterations=40, stall_increments=None)
    one = Step("push", bc, loads, Incrementation(1.0, 1.0, 1e-4, 1.0))
    turned = NewtonSolver(Model(nodes, blocks, [], steps=[one]), opts, stiff_bodies=[bone])
    assert turned.run_step(one).converged
    assert [r.iterations for r in turned.history] == [pytest.approx(7, abs=2)]
    small = Step("push", bc, loads, Incrementation(0.05, 1.0, 1e-4, 0.05))
    import dataclasses

    straight = NewtonSolver(Model(nodes, blocks, [], steps=[small]), dataclasses.replace(opts, line_search=False))
    assert straight.run_step(small).converged
    assert sum(r.iterations for r in straight.history) > 20 * sum(r.iterations for r in turned.history)
    ux = lambda s: s.u.reshape(-1, 3)[top, 0].mean()  # noqa: E731
    assert ux(turned) == pytest.approx(ux(straight), rel=1e-7)
    assert ux(turned) == pytest.approx(3.0921003, rel=1e-6)
