"""Materials: energy/stress/tangent consistency (central differences), small-strain limit, objectivity,
the vectorised eigensolver, closed forms, ABAQUS keywords, registry errors, trusses.

Tolerances: finite differences use a step h = 1e-6 * (smallest eigenvalue of C) and must agree to
1e-6 relative to the largest entry (truncation ~h^2 f''' stays below 1e-8 even for alpha = 15.5 at
stretch 0.3). Closed forms agree to 1e-8 relative, exact identities to ~1e-12.
"""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from footfe.errors import MaterialError
from footfe.materials import (MATERIALS, Hyperfoam, LinearElastic, NeoHookean, Ogden, TrussElastic, material_from_dict,
                              plantar_tissue, plastazote)
from footfe.materials.elastic import hooke_matrix
from footfe.materials.principal import EQUAL_TOL, VOIGT_I, VOIGT_J, eigh3, eigh_lapack
from footfe.verification import closed_form

RNG = np.random.default_rng(20240607)

MATS = {
    "plantar_ogden": plantar_tissue(),
    "plantar_ogden_febio": plantar_tissue(volumetric="febio"),
    "ogden_2term": Ogden((0.05, -0.01), (3.0, -2.0), (1.5, 0.3)),
    "neo_hookean": Ogden.from_poisson((0.5,), (2.0,), 0.45),
    "plastazote": plastazote(),
    "foam_nu0": Hyperfoam((0.3,), (8.0,), (0.0,)),
    "svk_bone": LinearElastic(7300.0, 0.3),
    "neohookean_bone": NeoHookean(7300.0, 0.3),
}


def rot(n=1):
    q, r = np.linalg.qr(RNG.standard_normal((n, 3, 3)))
    q *= np.sign(np.einsum("nii->ni", r))[:, None, :]
    q[np.linalg.det(q) < 0, :, 0] *= -1
    return q


def C_from_stretches(lams, R=None):
    lams = np.atleast_2d(lams).astype(float)
    R = rot(len(lams)) if R is None else R
    return np.einsum("nia,na,nja->nij", R, lams ** 2, R)


def tensor(v, engineering=False):
    """Voigt (n,6) -> symmetric tensors (n,3,3); engineering=True halves the shear entries."""
    T = np.zeros(v.shape[:-1] + (3, 3))
    f = np.array([1, 1, 1, 0.5, 0.5, 0.5]) if engineering else np.ones(6)
    T[..., VOIGT_I, VOIGT_J] = v * f
    T[..., VOIGT_J, VOIGT_I] = v * f
    return T


def voigt(T, engineering=False):
    v = T[..., VOIGT_I, VOIGT_J].copy()
    if engineering:
        v[..., 3:] *= 2.0
    return v


def states(name):
    """A stack of C: random moderate F, C = I, two equal, nearly equal (1e-7), three equal (not 1),
    gaps just above and below EQUAL_TOL, and large compression (stretch 0.3 for the foams)."""
    F = np.eye(3) + 0.15 * RNG.standard_normal((4, 3, 3))
    C_rand = np.einsum("nki,nkj->nij", F, F)
    lam = [[1.0, 1.0, 1.0], [1.3, 0.9, 0.9], [0.8, 1.1, 1.1], [1.2, 1.2 * (1 + 1e-7), 0.85],
           [1.1, 1.1 * (1 + 1e-7), 1.1 * (1 - 1e-7)], [0.9, 0.9, 0.9]]
    if name in ("plastazote", "foam_nu0"):
        lam.append([0.3, 1.0, 1.0])
        lam.append([0.3, 0.99, 1.01])
    elif name != "svk_bone":
        lam.append([0.5, 1.4, 1.4])
    lam += [[0.9, 0.9 * np.sqrt(1 + 3 * EQUAL_TOL), 1.2], [0.9, 0.9 * np.sqrt(1 + 0.5 * EQUAL_TOL), 1.2]]
    Cs = [C_from_stretches(lam)]
    Cs.append(np.eye(3)[None])
    Cs.append(np.diag([1.3 ** 2, 0.9 ** 2, 0.9 ** 2])[None])  # exact diagonal, exactly two equal
    return np.concatenate([C_rand] + Cs)


def fd_S(mat, C, h):
    S = np.zeros((len(C), 6))
    for k, (i, j) in enumerate(zip(VOIGT_I, VOIGT_J)):
        dC = np.zeros((len(C), 3, 3))
        dC[:, i, j] = h[:, 0, 0]
        dC[:, j, i] = h[:, 0, 0]
        fac = 1.0 if i == j else 0.5  # diagonal: dW = S_ii h / 2 ; off-diagonal: dW = S_ij h
        S[:, k] = (mat.energy(C + dC) - mat.energy(C - dC)) / (2 * h[:, 0, 0]) * (2.0 * fac)
    return S


def fd_D(mat, C, h):
    D = np.zeros((len(C), 6, 6))
    for k in range(6):
        dE = np.zeros((len(C), 6))
        dE[:, k] = h[:, 0, 0]
        dC = 2.0 * tensor(dE, engineering=True)
        D[:, :, k] = (mat.stress(C + dC) - mat.stress(C - dC)) / (2 * h[:, 0, 0, None])
    return D


@pytest.mark.parametrize("name", list(MATS))
def test_stress_is_energy_derivative_and_tangent_is_stress_derivative(name):
    mat = MATS[name]
    C = states(name)
    h = 1e-6 * np.linalg.eigvalsh(C)[:, :1, None]
    S, D = mat.stress_tangent(C)
    assert np.all(np.isfinite(S)) and np.all(np.isfinite(D))
    assert np.allclose(mat.stress(C), S, rtol=1e-13, atol=1e-13 * np.abs(S).max())
    Sfd = fd_S(mat, C, h)
    Dfd = fd_D(mat, C, h)
    sc_S = np.abs(S).max(axis=1, keepdims=True) + 1e-3 * np.abs(D).max(axis=(1, 2))[:, None]
    assert np.all(np.abs(Sfd - S) <= 1e-6 * sc_S), np.abs(Sfd - S).max(axis=1) / sc_S[:, 0]
    sc_D = np.abs(D).max(axis=(1, 2), keepdims=True)
    assert np.all(np.abs(Dfd - D) <= 1e-6 * sc_D), (np.abs(Dfd - D).max(axis=(1, 2)) / sc_D[:, 0, 0])
    assert np.allclose(D, D.transpose(0, 2, 1), rtol=0, atol=1e-12 * sc_D.max())


@pytest.mark.parametrize("name", list(MATS))
def test_undeformed_state_is_stress_free_and_hooke(name):
    mat = MATS[name]
    S, D = mat.stress_tangent(np.tile(np.eye(3), (3, 1, 1)))
    E, nu = mat.small_strain_moduli()
    H = hooke_matrix(E, nu)
    assert np.abs(S).max() <= 1e-14 * np.abs(H).max()
    assert np.allclose(D, H, rtol=0, atol=1e-12 * np.abs(H).max())
    assert np.abs(mat.energy(np.eye(3)[None])).max() <= 1e-15 * E


def test_small_strain_moduli_values():
    m = plantar_tissue()
    E, nu = m.small_strain_moduli()
    assert nu == pytest.approx(0.475, rel=1e-12)
    assert E == pytest.approx(2 * 0.0375 * 1.475, rel=1e-12)  # E = 2 mu (1 + nu)
    assert m.D[0] == pytest.approx(2.0 / (2 * 0.0375 * 1.475 / (3 * 0.05)), rel=1e-12)
    f = plastazote()
    K = 2 * 0.467 * (1 / 3 + 0.021) + 2 * -0.11 * (1 / 3 - 1.05)
    G = 0.467 - 0.11
    assert f.K0 == pytest.approx(K, rel=1e-12) and f.mu0 == pytest.approx(G, rel=1e-12)
    assert f.small_strain_moduli()[1] == pytest.approx((3 * K - 2 * G) / (2 * (3 * K + G)), rel=1e-12)
    assert f.nu == pytest.approx((0.021 / 1.042, 1.05 / 1.1), rel=1e-12)


@pytest.mark.parametrize("name", list(MATS))
def test_objectivity_and_material_frame_rotation(name):
    mat = MATS[name]
    F = np.eye(3) + 0.2 * RNG.standard_normal((5, 3, 3))
    Q = rot(5)
    C = np.einsum("nki,nkj->nij", F, F)
    # spatial rotation x -> Q x leaves C unchanged; a material-frame rotation F -> F Q gives Q^T C Q
    C_sp = np.einsum("nki,nkj->nij", Q @ F, Q @ F)
    Cr = np.einsum("nki,nkl,nlj->nij", Q, C, Q)
    S, D = mat.stress_tangent(C)
    Ssp = mat.stress(C_sp)
    Sr, Dr = mat.stress_tangent(Cr)
    sc = np.abs(S).max()
    assert np.allclose(Ssp, S, rtol=0, atol=1e-11 * sc)
    assert np.allclose(mat.energy(Cr), mat.energy(C), rtol=1e-12, atol=1e-14)
    St = tensor(S)
    assert np.allclose(tensor(Sr), np.einsum("nki,nkl,nlj->nij", Q, St, Q), rtol=0, atol=1e-11 * sc)
    dE = tensor(RNG.standard_normal((5, 6)))
    dS = tensor(np.einsum("nij,nj->ni", D, voigt(dE, engineering=True)))
    dEr = np.einsum("nki,nkl,nlj->nij", Q, dE, Q)
    dSr = tensor(np.einsum("nij,nj->ni", Dr, voigt(dEr, engineering=True)))
    assert np.allclose(dSr, np.einsum("nki,nkl,nlj->nij", Q, dS, Q), rtol=0, atol=1e-11 * np.abs(D).max())


# ----------------------------------------------------------------------------------- eigensolver
def test_eigh3_matches_lapack_and_handles_degenerate_spectra():
    n = 4000
    F = np.eye(3) + 0.4 * RNG.standard_normal((n, 3, 3))
    mats = [np.einsum("nki,nkj->nij", F, F)]
    R = rot(n)
    for d in ([1, 1, 1], [2, 1, 1], [1, 1, 3], [0.09, 1, 1], [1, 1 + 1e-7, 1], [1, 1 + 1e-9, 1 - 1e-9],
              [4.0, 1e-3, 1e-3 * (1 + 1e-8)], [1 + 1e-13, 1, 1]):
        mats.append(np.einsum("nia,a,nja->nij", R, np.array(d, float), R))
        mats.append(np.tile(np.diag(d).astype(float), (2, 1, 1)))
    C = np.concatenate(mats)
    c, V = eigh3(C)
    assert np.all(np.isfinite(c)) and np.all(np.isfinite(V))
    sc = np.abs(C).max(axis=(1, 2))
    rec = np.einsum("ain,an,ajn->nij", V, c, V)
    assert (np.abs(rec - C).max(axis=(1, 2)) / sc).max() < 1e-14
    assert np.abs(np.einsum("ain,bin->nab", V, V) - np.eye(3)).max() < 1e-14
    cl, _ = eigh_lapack(C)
    assert (np.abs(np.sort(c, axis=0) - cl).max(axis=0) / sc).max() < 1e-14
    cI, VI = eigh3(np.eye(3)[None] * 2.5)
    assert np.array_equal(cI[:, 0], [2.5, 2.5, 2.5])


def test_equal_tolerance_is_small_and_limit_matches_quotient():
    # just above and just below the switch between divided difference and its limit
    m = plastazote()
    for gap in (0.5 * EQUAL_TOL, 2.0 * EQUAL_TOL, 1e-3):
        C = C_from_stretches([[0.7, 0.7 * np.sqrt(1 + gap), 1.1]])
        D0 = m.stress_tangent(C_from_stretches([[0.7, 0.7, 1.1]], R=np.eye(3)[None]))[1]
        R = np.eye(3)[None]
        D1 = m.stress_tangent(C_from_stretches([[0.7, 0.7 * np.sqrt(1 + gap), 1.1]], R=R))[1]
        assert np.abs(D1 - D0).max() <= 10 * gap * np.abs(D0).max()
        assert np.all(np.isfinite(m.stress_tangent(C)[1]))


def test_threads_blocks_and_single_matrix_give_identical_results():
    m = plantar_tissue()
    F = np.eye(3) + 0.2 * RNG.standard_normal((10000, 3, 3))
    C = np.einsum("nki,nkj->nij", F, F)
    S, D = m.stress_tangent(C)  # internally blocked (n > 8192)
    chunks = [C[i:i + 2000] for i in range(0, len(C), 2000)]
    with ThreadPoolExecutor(2) as ex:
        parts = list(ex.map(m.stress_tangent, chunks))
    assert np.array_equal(np.concatenate([p[0] for p in parts]), S)
    assert np.array_equal(np.concatenate([p[1] for p in parts]), D)
    S1, D1 = m.stress_tangent(C[7])
    assert np.allclose(S1[0], S[7], rtol=1e-14, atol=1e-16) and D1.shape == (1, 6, 6)
    assert np.allclose(m.energy(C), np.concatenate([m.energy(c) for c in chunks]), rtol=1e-14, atol=1e-16)


def test_elastic_is_st_venant_kirchhoff_with_constant_tangent():
    m = LinearElastic(200.0, 0.3)
    F = np.eye(3) + 0.3 * RNG.standard_normal((3, 3, 3))
    C = np.einsum("nki,nkj->nij", F, F)
    S, D = m.stress_tangent(C)
    lam, mu = m.lame
    E = 0.5 * (C - np.eye(3))
    Sref = lam * np.einsum("nii->n", E)[:, None, None] * np.eye(3) + 2 * mu * E
    assert np.allclose(tensor(S), Sref, rtol=1e-14, atol=1e-12)
    assert D.shape == (3, 6, 6) and not D.flags.writeable
    assert np.array_equal(D[0], hooke_matrix(200.0, 0.3))


def test_non_positive_C_is_reported():
    with pytest.raises(MaterialError, match="not positive definite"):
        plantar_tissue().stress_tangent(np.array([np.eye(3), np.diag([1.0, -1.0, 1.0])]))
    with pytest.raises(MaterialError, match=r"shape \(n, 3, 3\)"):
        plantar_tissue().stress(np.zeros((4, 6)))


# ----------------------------------------------------------------------------------- closed forms
@pytest.mark.parametrize("name", ["plantar_ogden", "plantar_ogden_febio", "ogden_2term", "neo_hookean", "plastazote",
                                  "foam_nu0", "svk_bone", "neohookean_bone"])
@pytest.mark.parametrize("lam", [0.35, 0.6, 0.95, 1.05, 1.3])
def test_uniaxial_closed_form_matches_kernel(name, lam):
    mat = MATS[name]
    if name == "svk_bone" and lam < 0.6:
        pytest.skip("SVK is meant for small strains")
    t = closed_form.uniaxial_lateral_stretch(mat, lam)
    P = closed_form.uniaxial_nominal_stress(mat, lam)
    R = rot(1)
    C = C_from_stretches([[lam, t, t]], R=R)
    S = np.einsum("nia,nij,njb->nab", R, tensor(mat.stress(C)), R)[0]  # back to the principal frame
    assert abs(S[1, 1]) <= 1e-8 * abs(S[0, 0]) and abs(S[2, 2]) <= 1e-8 * abs(S[0, 0])
    assert lam * S[0, 0] == pytest.approx(P, rel=1e-8)


@pytest.mark.parametrize("name", ["neo_hookean", "plantar_ogden", "plantar_ogden_febio", "ogden_2term", "plastazote"])
@pytest.mark.parametrize("gamma", [0.3, 1.0])
def test_simple_shear_closed_form_matches_kernel(name, gamma):
    mat = MATS[name]
    F = np.array([[1.0, gamma, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    S = tensor(mat.stress((F.T @ F)[None]))[0]
    sig = F @ S @ F.T
    ref = closed_form.simple_shear_cauchy(mat, gamma)
    sc = max(abs(v) for v in ref.values())
    for key, (i, j) in {"s11": (0, 0), "s22": (1, 1), "s33": (2, 2), "s12": (0, 1)}.items():
        assert sig[i, j] == pytest.approx(ref[key], rel=1e-8, abs=1e-10 * sc)
    P = sig @ np.linalg.inv(F).T
    pk = closed_form.simple_shear_pk1(mat, gamma)
    assert P[1, 0] == pytest.approx(pk["P21"], rel=1e-8) and P[0, 0] == pytest.approx(pk["P11"], rel=1e-8)
    if name == "neo_hookean":
        nh = closed_form.simple_shear_neo_hookean(0.5, gamma)
        assert all(ref[k] == pytest.approx(nh[k], rel=1e-12) for k in nh)


def test_plastazote_curve_matches_model_spec():
    # MODEL_SPEC: about 0.03 MPa nominal at 5 % and 0.14 MPa at 50 % uniaxial compression
    f = plastazote()
    assert -closed_form.uniaxial_nominal_stress(f, 0.95) == pytest.approx(0.0319, abs=5e-4)
    assert -closed_form.uniaxial_nominal_stress(f, 0.5) == pytest.approx(0.1424, abs=5e-4)


# ----------------------------------------------------------------------------------- ABAQUS keywords
def _parse(kw_line, data_lines):
    parts = [p.strip() for p in kw_line.split(",")]
    opts = {}
    for p in parts[1:]:
        k, _, v = p.partition("=")
        opts[k.strip().upper()] = v.strip()
    data = [float(x) for line in data_lines for x in line.split(",") if x.strip()]
    return parts[0].upper(), opts, data


@pytest.mark.parametrize("mat", [plantar_tissue(), Ogden((0.1, 0.02, -0.01), (2.0, 5.0, -3.0), (0.5, 0.01, 0.002)),
                                 plastazote(), Hyperfoam((0.2,) * 3, (4.0, 8.0, 12.0), (0.1, 0.2, 0.3)),
                                 LinearElastic(7300.0, 0.3)])
def test_abaqus_round_trip(mat):
    kw, lines = mat.abaqus_keyword()
    assert all(len(line.split(",")) <= 8 for line in lines)
    _, opts, data = _parse(kw, lines)
    cls = type(mat)
    assert cls.from_abaqus(opts, data) == mat
    assert MATERIALS[{"LinearElastic": "ELASTIC", "Ogden": "OGDEN", "Hyperfoam": "HYPERFOAM"}[cls.__name__]] is cls


def test_abaqus_layouts_and_errors():
    m = Ogden.from_abaqus({"OGDEN": "", "N": "1"}, [0.0375, 5.5, 2.71])
    assert (m.mu, m.alpha, m.D) == ((0.0375,), (5.5,), (2.71,))
    assert plantar_tissue().abaqus_keyword() == ("*HYPERELASTIC, OGDEN, N=1", ["0.0375, 5.5, 2.711864406779663"])
    f = Hyperfoam.from_abaqus({"N": "2"}, [0.467, 15.5, -0.11, 3.62, 0.0201536, 0.954545])
    assert f.mu == (0.467, -0.11) and f.alpha == (15.5, 3.62) and f.nu == (0.0201536, 0.954545)
    assert Hyperfoam.from_abaqus({"N": "1"}, [0.3, 8.0]).nu == (0.0,)
    kw, lines = Hyperfoam((0.3,), (8.0,), (0.1,)).abaqus_keyword(calculix_n2=True)
    assert kw == "*HYPERFOAM, N=2" and lines == ["0.3, 8.0, 0.0, 2.0, 0.1, 0.0"]
    with pytest.raises(MaterialError, match=r"N=2 expects 6 numbers"):
        Hyperfoam.from_abaqus({"N": "2"}, [0.467, 15.5, -0.11, 3.62, 0.02])
    with pytest.raises(MaterialError, match="incompressible"):
        Ogden.from_abaqus({"OGDEN": "", "N": "1"}, [0.0375, 5.5])
    with pytest.raises(MaterialError, match="expects 6 numbers"):
        Ogden.from_abaqus({"N": "2"}, [1.0, 2.0, 3.0, 4.0, 5.0])
    with pytest.raises(MaterialError, match="TEST DATA INPUT"):
        Hyperfoam.from_abaqus({"N": "1", "TEST DATA INPUT": ""}, [0.3, 8.0, 0.1])
    with pytest.raises(MaterialError, match="expects 2 numbers"):
        LinearElastic.from_abaqus({}, [7300.0])
    with pytest.raises(MaterialError, match="TYPE=ORTHOTROPIC"):
        LinearElastic.from_abaqus({"TYPE": "ORTHOTROPIC"}, [1.0] * 9)


def test_parameter_validation_messages():
    with pytest.raises(MaterialError, match="D1 = 0 means fully incompressible.*nu=0.475"):
        Ogden((0.0375,), (5.5,), (0.0,))
    with pytest.raises(MaterialError, match="as many alpha"):
        Ogden((0.1, 0.2), (2.0,), (1.0,))
    with pytest.raises(MaterialError, match="mu0"):
        Ogden((-0.1,), (2.0,), (1.0,))
    with pytest.raises(MaterialError, match=r"\(-1, 0.5\)"):
        Ogden.from_poisson((0.1,), (2.0,), 0.5)
    with pytest.raises(MaterialError, match="E = -1"):
        LinearElastic(-1.0, 0.3)
    with pytest.raises(MaterialError, match="nu = 0.5"):
        LinearElastic(100.0, 0.5)
    with pytest.raises(MaterialError, match="beta_i = nu_i/\\(1-2 nu_i\\) infinite"):
        Hyperfoam((0.3,), (8.0,), (0.5,))
    with pytest.raises(MaterialError, match="K0"):
        Hyperfoam.from_beta((0.3,), (8.0,), (-0.4,))


# ----------------------------------------------------------------------------------- registry
def test_material_from_dict_builds_each_type():
    assert material_from_dict({"type": "Ogden", "mu": [0.0375], "alpha": [5.5], "nu": 0.475}) == plantar_tissue()
    assert material_from_dict({"type": "ogden", "mu": 0.0375, "alpha": 5.5, "D": [2.7]}).D == (2.7,)
    foam = material_from_dict({"type": "hyperfoam", "mu": [0.467, -0.11], "alpha": [15.5, 3.62],
                               "beta": [0.021, -1.05]})
    assert foam == plastazote()
    assert material_from_dict({"type": "elastic", "E": 7300, "nu": 0.3}) == LinearElastic(7300.0, 0.3)
    t = material_from_dict({"type": "truss", "E": 260, "nu": 0.4})
    assert t == TrussElastic(260.0, 0.4, True)


def test_material_from_dict_errors_are_helpful():
    with pytest.raises(MaterialError, match=r"unknown material type 'ogdn'.*did you mean 'ogden'"):
        material_from_dict({"type": "ogdn", "mu": [1.0]})
    with pytest.raises(MaterialError, match=r"unknown key 'alpah'.*did you mean 'alpha'.*allowed keys"):
        material_from_dict({"type": "ogden", "mu": [0.0375], "alpah": [5.5], "nu": 0.475})
    with pytest.raises(MaterialError, match=r"missing parameter\(s\) alpha"):
        material_from_dict({"type": "ogden", "mu": [0.0375], "nu": 0.475})
    with pytest.raises(MaterialError, match=r"missing parameter\(s\) 'D' or 'nu'"):
        material_from_dict({"type": "ogden", "mu": [0.0375], "alpha": [5.5]})
    with pytest.raises(MaterialError, match="only one of"):
        material_from_dict({"type": "hyperfoam", "mu": [0.3], "alpha": [8.0], "nu": [0.1], "beta": [0.1]})
    with pytest.raises(MaterialError, match="has no 'type'"):
        material_from_dict({"E": 1.0, "nu": 0.3})
    with pytest.raises(MaterialError, match="unknown key 'e'.*did you mean 'E'"):
        material_from_dict({"type": "elastic", "e": 1.0, "nu": 0.3})


# ----------------------------------------------------------------------------------- trusses
def test_truss_tension_only_and_elastic():
    lig = TrussElastic(260.0, 0.4)
    L0 = np.array([10.0, 10.0, 10.0, 5.0])
    L = np.array([10.2, 9.8, 10.0, 5.5])
    A = np.array([18.4, 18.4, 18.4, 290.7])
    N, k = lig.axial_force(L, L0, A)
    assert np.allclose(N, [260 * 18.4 * 0.02, 0.0, 0.0, 260 * 290.7 * 0.1], rtol=1e-14)
    assert np.allclose(k, [260 * 18.4 / 10, 0.0, 260 * 18.4 / 10, 260 * 290.7 / 5], rtol=1e-14)
    assert not np.signbit(N).any()
    both = TrussElastic(260.0, 0.4, no_compression=False)
    N2, k2 = both.axial_force(L, L0, 18.4)
    assert N2[1] == pytest.approx(-260 * 18.4 * 0.02, rel=1e-14) and k2[1] == pytest.approx(260 * 18.4 / 10)
    assert np.allclose(lig.strain(L, L0), [0.02, -0.02, 0.0, 0.1])
    slack = TrussElastic(260.0, 0.4, slack_ratio=1e-6)
    N3, k3 = slack.axial_force(L, L0, 18.4)
    assert k3[1] == pytest.approx(1e-6 * 260 * 18.4 / 10) and N3[1] == pytest.approx(-1e-6 * 260 * 18.4 * 0.02)
    # energy is the integral of the force
    h = 1e-6
    W = lambda x: lig.axial_energy(x, L0, A)  # noqa: E731
    assert np.allclose((W(L + h) - W(L - h)) / (2 * h), N, rtol=1e-7, atol=1e-3)  # kink at L = L0


def test_truss_abaqus_mapping():
    t = TrussElastic.from_abaqus({"NO COMPRESSION": ""}, [260.0, 0.4])
    assert t == TrussElastic(260.0, 0.4, True)
    assert TrussElastic.from_abaqus({}, [350.0]).no_compression is False
    assert TrussElastic.from_abaqus({}, [350.0], no_compression=True).nu == 0.3
    assert t.abaqus_keywords() == [("*ELASTIC", ["260.0, 0.4"]), ("*NO COMPRESSION", [])]
    with pytest.raises(MaterialError, match="E = 0"):
        TrussElastic(0.0)


def test_rounded_tension_only_truss_is_c1_consistent_and_exact_outside_the_band():
    w = 1e-3
    t = TrussElastic(260.0, 0.4, smoothing=w)
    exact = TrussElastic(260.0, 0.4)
    L0 = np.full(7, 20.0)
    eps = np.array([-0.01, -w / 2 - 1e-6, -w / 4, 0.0, w / 4, w / 2 + 1e-6, 0.02])
    L = L0 * (1 + eps)
    N, k = t.axial_force(L, L0, 18.4)
    Ne, ke = exact.axial_force(L, L0, 18.4)
    EA = 260.0 * 18.4
    outside = np.abs(eps) > w / 2
    assert np.allclose(N[outside], Ne[outside], rtol=1e-12, atol=1e-12) and np.allclose(k[outside], ke[outside])
    assert np.isclose(N[3], EA * w / 8) and np.isclose(k[3], EA / 20.0 / 2)  # at L0: E A w / 8, half the slope
    # dN/dL and the energy's derivative against central differences, across the band
    Ls = 20.0 * (1 + np.linspace(-2 * w, 2 * w, 81))
    h = 1e-7
    fdN = (t.axial_force(Ls + h, 20.0, 18.4)[0] - t.axial_force(Ls - h, 20.0, 18.4)[0]) / (2 * h)
    fdW = (t.axial_energy(Ls + h, 20.0, 18.4) - t.axial_energy(Ls - h, 20.0, 18.4)) / (2 * h)
    Nn, kn = t.axial_force(Ls, 20.0, 18.4)
    assert np.allclose(fdN, kn, rtol=1e-5, atol=1e-3) and np.allclose(fdW, Nn, rtol=1e-6, atol=1e-6)
    with pytest.raises(MaterialError, match="smoothing"):
        TrussElastic(260.0, smoothing=0.5)


def test_febio_volumetric_term_pressure_small_strain_and_errors():
    """FEBio's U = K/2 ((J^2-1)/2 - ln J): pure dilatation gives the Cauchy pressure K/2 (J - 1/J)
    (deviatoric part zero) for any J, rising without bound as J -> 0; near J = 1 it is ABAQUS's
    (J-1)^2/D1 with the same K = 2/D1; it has no ABAQUS keyword."""
    feb, aba = plantar_tissue(volumetric="febio"), plantar_tissue()
    K = 2.0 / feb.D[0]
    for J in (0.05, 0.3, 0.5, 0.9, 1.2, 1.8):
        s = J ** (1.0 / 3.0)
        sig = feb.stress(C_from_stretches([[s, s, s]]))[0] / J  # S = J sigma C^-1 = J sigma / s^2 ...
        sigma = sig[:3] * s ** 2  # ... so the Cauchy stress is S s^2 / J
        assert sigma == pytest.approx([K / 2 * (J - 1 / J)] * 3, rel=1e-10)
        assert np.abs(sig[3:]).max() <= 1e-12 * K
    assert feb.small_strain_moduli() == pytest.approx(aba.small_strain_moduli(), rel=1e-12)
    C = C_from_stretches([[1 - 2e-5, 1 + 1e-5, 1 - 1e-5]])
    assert feb.stress(C) == pytest.approx(aba.stress(C), rel=1e-4, abs=1e-12)
    with pytest.raises(MaterialError, match="no ABAQUS/CalculiX keyword"):
        feb.abaqus_keyword()
    with pytest.raises(MaterialError, match="takes D1 only"):
        Ogden((0.1, 0.01), (2.0, 4.0), (0.5, 0.1), volumetric="febio")
    with pytest.raises(MaterialError, match="volumetric term 'abacus' unknown"):
        Ogden((0.1,), (2.0,), (0.5,), volumetric="abacus")
    m = material_from_dict({"type": "ogden", "mu": [0.0375], "alpha": [5.5], "nu": 0.475, "volumetric": "FEBio"})
    assert m == feb


def test_neo_hookean_bone_is_hooke_at_small_strain_and_cannot_be_squashed_flat():
    """The compressible neo-Hookean law with Hooke's moduli: its stress differs from St
    Venant-Kirchhoff's (LinearElastic) by a second-order term, under 3 x the largest strain relative
    (measured 2.2-2.4 x at strains of 5e-4 and 7e-3), while
    its energy grows without bound as J -> 0 where SVK's stays below 0.7 E: an element pressed flat by
    a contact resists it (the SVK bone tet crushed to J = 0.0002 on the standard foot, session 23).
    Drucker-stable over the full check range, where SVK is not; no ABAQUS keyword, said so."""
    nh, svk = NeoHookean(7300.0, 0.3), LinearElastic(7300.0, 0.3)
    F = np.eye(3) + 2e-4 * RNG.standard_normal((20, 3, 3))
    C = np.einsum("nki,nkj->nij", F, F)
    strain = np.abs(np.linalg.eigvalsh(0.5 * (C - np.eye(3)))).max()
    S_nh, S_svk = nh.stress(C), svk.stress(C)
    assert np.abs(S_nh - S_svk).max() <= 3.0 * strain * np.abs(S_svk).max()
    for J in (1e-2, 1e-4, 1e-6):
        Cs = C_from_stretches([[J, 1.0, 1.0]])  # squashed flat along one axis
        assert svk.energy(Cs)[0] < 0.7 * 7300.0
        assert nh.energy(Cs)[0] > 0.5 * nh.lame[0] * np.log(J) ** 2
    assert nh.energy(C_from_stretches([[1e-6, 1.0, 1.0]]))[0] > 5 * nh.energy(C_from_stretches([[1e-2, 1.0, 1.0]]))[0]
    assert nh.check_stability().ok
    assert not svk.check_stability(strain_range=(-0.9, 1.0), volume_range=(0.1, 2.0), enforce=False).ok
    assert material_from_dict({"type": "neo_hookean", "E": 7300.0, "nu": 0.3}) == nh
    with pytest.raises(MaterialError, match="no ABAQUS/CalculiX keyword"):
        nh.abaqus_keyword()
    with pytest.raises(MaterialError, match="det C <= 0"):
        nh.stress(np.diag([1.0, -1.0, 1.0])[None])
