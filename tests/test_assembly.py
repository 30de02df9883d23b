"""The assembled tangent is the derivative of the assembled internal forces (central differences)."""

import numpy as np
import pytest

from footfe.materials import LinearElastic, TrussElastic, plantar_tissue, plastazote
from footfe.model.model import Model, SolidBlock, TrussBlock
from footfe.solver.assembly import Assembler, InvertedElementsError
from footfe.verification.box import box_tets, distort_interior


def _model(material):
    nodes, tets = box_tets((2.0, 1.0, 1.0), (2, 1, 1))
    nodes = distort_interior(nodes, 0.05)
    trusses = TrussBlock("lig", np.array([[0, len(nodes) - 1], [2, 9]]), TrussElastic(260.0, 0.4), 18.4)
    return Model(nodes, [SolidBlock("s", tets, material)], truss_blocks=[trusses])


@pytest.mark.parametrize("material", [plantar_tissue(), plastazote(), LinearElastic(7300.0, 0.3)],
                         ids=["ogden", "hyperfoam", "svk"])
def test_tangent_matches_central_difference_of_forces(material):
    model = _model(material)
    rng = np.random.default_rng(1)
    # a large deformation: stretch, shear and noise, trusses stretched (one member shortened)
    X = model.nodes
    u = (X @ np.array([[0.25, 0.1, 0.0], [0.0, -0.15, 0.05], [0.1, 0.0, -0.2]]).T + 0.02 * rng.standard_normal(X.shape)).ravel()
    asm = Assembler(model, n_threads=1)
    f, K, _ = asm.assemble(u)
    K = K.toarray()
    h = 1e-6
    Kfd = np.empty_like(K)
    for j in range(len(u)):
        e = np.zeros_like(u)
        e[j] = h
        Kfd[:, j] = (asm.assemble(u + e, tangent=False)[0] - asm.assemble(u - e, tangent=False)[0]) / (2 * h)
    scale = np.abs(K).max()
    assert np.abs(K - Kfd).max() <= 1e-6 * scale
    assert np.abs(K - K.T).max() <= 1e-12 * scale  # hyperelastic + trusses: symmetric


def test_internal_forces_are_energy_gradient_and_threads_agree():
    model = _model(plantar_tissue())
    u = 0.05 * np.random.default_rng(2).standard_normal(model.n_dof)
    a1 = Assembler(model, n_threads=1, chunk=3)
    a2 = Assembler(model, n_threads=2, chunk=3)
    f1, K1, W = a1.assemble(u, energy=True)
    f2, K2, _ = a2.assemble(u)
    assert np.allclose(f1, f2, rtol=0, atol=1e-14) and abs(K1 - K2).max() < 1e-14
    h = 1e-6
    g = np.array([(a1.assemble(u + h * e, tangent=False, energy=True)[2] - a1.assemble(u - h * e, tangent=False, energy=True)[2]) / (2 * h)
                  for e in np.eye(len(u))])
    assert np.abs(g - f1).max() <= 1e-6 * np.abs(f1).max()


def test_inverted_element_in_a_trial_state_is_reported():
    model = _model(plantar_tissue())
    u = np.zeros(model.n_dof)
    u[3 * model.solid_blocks[0].elements[0, 0] + 2] = 5.0  # push a node through its element
    with pytest.raises(InvertedElementsError):
        Assembler(model).assemble(u)


def test_element_order_does_not_change_the_assembly_and_an_inversion_names_its_own_label():
    """The assembler sorts each block's elements by their lowest node (scatter locality): the same
    forces and tangent for any element order, and an inverted element reported by its block label."""
    nodes, tets = box_tets((2.0, 1.0, 1.0), (3, 2, 2))
    nodes = distort_interior(nodes, 0.05)
    perm = np.random.default_rng(3).permutation(len(tets))
    u = 0.03 * np.random.default_rng(4).standard_normal(3 * len(nodes))
    out = []
    for order in (np.arange(len(tets)), perm):
        model = Model(nodes, [SolidBlock("s", tets[order], plantar_tissue(), labels=100 + order)])
        f, K, _ = Assembler(model, n_threads=1).assemble(u)
        out.append((f, K.toarray()))
    assert np.allclose(out[0][0], out[1][0], rtol=0, atol=1e-13)
    assert np.allclose(out[0][1], out[1][1], rtol=0, atol=1e-12)
    model = Model(nodes, [SolidBlock("s", tets[perm], plantar_tissue(), labels=100 + perm)])
    k = len(tets) - 1
    a, b, c, d = nodes[tets[perm[k]]]
    v = np.zeros((len(nodes), 3))
    v[tets[perm[k], 0]] = 2.2 * ((b + c + d) / 3 - a)  # a node through the opposite face of one of its tets
    x = (nodes + v)[tets[perm]]
    inverted = np.einsum("ij,ij->i", np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), x[:, 3] - x[:, 0]) <= 0
    with pytest.raises(InvertedElementsError) as err:
        Assembler(model, n_threads=1).assemble(v.ravel())
    assert sorted(err.value.labels) == sorted((100 + perm)[inverted].tolist()) and inverted.sum() >= 1


def _spread_model():
    """A box with two trusses whose ends spread over node patches (uniform weights, one row padded)."""
    nodes, tets = box_tets((2.0, 1.0, 1.0), (2, 1, 1))
    nodes = distort_interior(nodes, 0.05)
    n = len(nodes)
    el = np.array([[0, 1, 3, n - 1, n - 2, n - 3], [2, 5, 9, 10, 2, 2]])
    w = np.array([[-1 / 3, -1 / 3, -1 / 3, 1 / 3, 1 / 3, 1 / 3], [-0.5, -0.5, 0.5, 0.5, 0.0, 0.0]])
    trusses = TrussBlock("lig", el, TrussElastic(260.0, 0.4, no_compression=False), 18.4, weights=w)
    return Model(nodes, [SolidBlock("s", tets, LinearElastic(7300.0, 0.3))], truss_blocks=[trusses])


def test_spread_truss_tangent_matches_central_difference_and_its_energy():
    """Trusses with patch ends (TrussBlock.weights): K is the central difference of f, and f the
    central difference of the energy, at a large deformation."""
    model = _spread_model()
    only = Model(model.nodes, [], truss_blocks=model.truss_blocks, check_unreferenced=False)
    rng = np.random.default_rng(3)
    X = model.nodes
    u = (X @ np.array([[0.25, 0.1, 0.0], [0.0, -0.15, 0.05], [0.1, 0.0, -0.2]]).T + 0.02 * rng.standard_normal(X.shape)).ravel()
    asm = Assembler(only, n_threads=1)
    f, K, W = asm.assemble(u, energy=True)
    K = K.toarray()
    h = 1e-6
    Kfd, ffd = np.empty_like(K), np.empty_like(f)
    for j in range(len(u)):
        e = np.zeros_like(u)
        e[j] = h
        fp, _, Wp = asm.assemble(u + e, tangent=False, energy=True)
        fm, _, Wm = asm.assemble(u - e, tangent=False, energy=True)
        Kfd[:, j] = (fp - fm) / (2 * h)
        ffd[j] = (Wp - Wm) / (2 * h)
    assert np.abs(K).max() > 0 and np.abs(K - Kfd).max() <= 1e-6 * np.abs(K).max()
    assert np.abs(f - ffd).max() <= 1e-6 * np.abs(f).max()
    assert np.abs(K - K.T).max() <= 1e-12 * np.abs(K).max()


def test_spread_truss_pulls_its_patches_as_the_bar_between_their_centroids():
    """Against the 2-node bar's closed form N = E A (L - L0) / L0 between the patches' centroids:
    a rigid motion of each patch gives each end that force, shared evenly by its nodes, with no
    moment about its centroid."""
    full = _spread_model().truss_blocks[0]
    b = TrussBlock("lig", full.elements[:1], full.material, full.area, weights=full.weights[:1])
    X = _spread_model().nodes
    a_nodes, b_nodes = b.elements[0, :3], b.elements[0, 3:]
    u = np.zeros_like(X)
    u[b_nodes] = [0.3, -0.1, 0.2]  # the second patch translated, the first fixed
    f = Assembler(Model(X, [], truss_blocks=[b], check_unreferenced=False), n_threads=1).assemble(
        u.ravel(), tangent=False)[0].reshape(-1, 3)
    ca, cb = X[a_nodes].mean(0), X[b_nodes].mean(0)
    L0 = np.linalg.norm(cb - ca)
    d = cb + u[b_nodes[0]] - ca
    L = np.linalg.norm(d)
    N = 260.0 * 18.4 * (L - L0) / L0
    np.testing.assert_allclose(f[b_nodes], np.tile(N * d / L / 3, (3, 1)), rtol=1e-10)
    np.testing.assert_allclose(f[a_nodes], np.tile(-N * d / L / 3, (3, 1)), rtol=1e-10)
    x_b = X[b_nodes] + u[b_nodes]
    assert np.abs(np.cross(x_b - x_b.mean(0), f[b_nodes]).sum(0)).max() <= 1e-9 * abs(N)


def test_spread_truss_weights_are_checked():
    from footfe.errors import ModelError

    with pytest.raises(ModelError, match="end weights sum to"):
        TrussBlock("lig", [[0, 1, 2]], TrussElastic(260.0), 18.4, weights=[[-0.5, -0.4, 1.0]])
    with pytest.raises(ModelError, match="weights need the elements' shape"):
        TrussBlock("lig", [[0, 1, 2]], TrussElastic(260.0), 18.4, weights=[[-1.0, 1.0]])


def test_elements_between_held_nodes_are_left_out_and_nothing_else_changes_to_the_bit():
    # 10,368 tets: a block whose tangent scatter (1.5 M entries) splits over two threads, so the
    # split's place among the rows left is checked too
    nodes, tets = box_tets((12.0, 12.0, 12.0), (12, 12, 12))
    nodes = distort_interior(nodes, 0.05)
    model = Model(nodes, [SolidBlock("s", tets, plantar_tissue()), SolidBlock("b", tets[:500], LinearElastic(7300.0, 0.3))])
    held = np.flatnonzero(nodes[:, 0] <= 4.0 + 1e-9)  # a third of the box, fixed
    free_dofs = np.setdiff1d(np.arange(model.n_dof), (3 * held[:, None] + np.arange(3)).ravel())
    u = np.zeros(model.n_dof)
    u[free_dofs] = 0.05 * np.random.default_rng(3).standard_normal(len(free_dofs))
    every, some = Assembler(model, n_threads=2), Assembler(model, n_threads=2)
    some.hold(held)
    n_rows = sum(len(d.V) for _, d in some.solids)
    assert n_rows < len(tets) + 500 - 3000  # the held third's tets are out
    f1, K1, _ = every.assemble(u)
    f2, K2, _ = some.assemble(u)
    assert np.array_equal(f1, f2)  # forces, the supports' reactions included
    assert (K1[free_dofs] != K2[free_dofs]).nnz == 0  # every free row, to the bit
    # a held node that moves after all: its elements count again
    u[3 * held[5] + 1] = 0.01
    f1, K1, _ = every.assemble(u)
    f2, K2, _ = some.assemble(u)
    assert np.abs(f1 - f2).max() <= 1e-12 * np.abs(f1).max() and abs(K1 - K2).max() <= 1e-12 * abs(K1).max()
    # and with no nodes held, every row again, in its place
    some.hold(None)
    assert [len(d.V) for _, d in some.solids] == [len(tets), 500]
    f2, K2, _ = some.assemble(u + 0.0)
    assert np.array_equal(f1, f2) and (K1 != K2).nnz == 0


class _Recorder:
    """A contribution that pulls every node towards the origin and remembers where it was evaluated."""

    def __init__(self):
        self.where = None

    def evaluate(self, u, tangent=True):
        self.where = u.copy()
        import scipy.sparse as sp

        return -0.5 * u, (sp.identity(len(u), format="csr") * 0.5 if tangent else None), True


def test_contributions_evaluated_beside_the_assembly_give_the_same_bits_and_an_inverted_state_leaves_them_untouched():
    from footfe.solver.newton import _System

    model = _model(plantar_tissue())
    u = 0.05 * np.random.default_rng(4).standard_normal(model.n_dof)
    turn, beside = _System(Assembler(model, n_threads=1), [_Recorder()]), _System(Assembler(model, n_threads=2), [_Recorder()])
    assert turn._worker is None and beside._worker is not None
    f1, (K1, E1, _) = turn(u)
    f2, (K2, E2, _) = beside(u)
    assert np.array_equal(f1, f2) and abs(K1 - K2).max() == 0 and abs(E1 - E2).max() == 0
    bad = u.copy()
    bad[3 * model.solid_blocks[0].elements[0, 0] + 2] = 5.0  # a node through its element
    with pytest.raises(InvertedElementsError):
        beside(bad, tangent=False)
    assert np.array_equal(beside.contributions[0].where, u)  # as if it had not been asked
