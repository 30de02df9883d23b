"""Tetrahedron kinematics in the total Lagrangian frame: shape-function gradients, F, strains.

Linear tets have constant gradients: with reference coordinates X_a (a = 0..3),
dN_a/dX = rows of inv([X_1-X_0, X_2-X_0, X_3-X_0]^T) for a = 1..3 and dN_0 = -sum of the others.
"""

from __future__ import annotations

import numpy as np

# ABAQUS Voigt order [11, 22, 33, 12, 13, 23] as index pairs
VOIGT_PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
_VI = np.array([p[0] for p in VOIGT_PAIRS])
_VJ = np.array([p[1] for p in VOIGT_PAIRS])


def tet_gradients(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reference gradients dN (m, 4, 3) and volumes V (m,) of tets with nodal coordinates X (m, 4, 3)."""
    Jm = np.stack([X[:, 1] - X[:, 0], X[:, 2] - X[:, 0], X[:, 3] - X[:, 0]], axis=1)  # rows = edge vectors
    V = np.linalg.det(Jm) / 6.0
    inv = np.linalg.inv(Jm)  # columns of inv are gradients of N1..N3
    dN = np.empty((len(X), 4, 3))
    dN[:, 1:, :] = np.swapaxes(inv, 1, 2)
    dN[:, 0, :] = -dN[:, 1:, :].sum(axis=1)
    return dN, V


def deformation_gradient(ue: np.ndarray, dN: np.ndarray) -> np.ndarray:
    """F = I + sum_a u_a (x) dN_a for element displacements ue (m, 4, 3); returns (m, 3, 3)."""
    # batched matmul, not einsum: NumPy's matmul kernel is 5-10x faster on stacks of 3x4 matrices
    F = np.matmul(ue.transpose(0, 2, 1), dN)
    F[:, 0, 0] += 1.0
    F[:, 1, 1] += 1.0
    F[:, 2, 2] += 1.0
    return F


def det3(F: np.ndarray) -> np.ndarray:
    """Determinant of (m, 3, 3) arrays by the explicit cofactor formula (much faster than LAPACK per matrix)."""
    return (
        F[:, 0, 0] * (F[:, 1, 1] * F[:, 2, 2] - F[:, 1, 2] * F[:, 2, 1])
        - F[:, 0, 1] * (F[:, 1, 0] * F[:, 2, 2] - F[:, 1, 2] * F[:, 2, 0])
        + F[:, 0, 2] * (F[:, 1, 0] * F[:, 2, 1] - F[:, 1, 1] * F[:, 2, 0])
    )


def strain_displacement(F: np.ndarray, dN: np.ndarray) -> np.ndarray:
    """Nonlinear strain-displacement matrix B (m, 6, 12): dE_p = B[p, 3a+i] du_ai (engineering shear).

    B[p, (a, i)] = F_iI dN_aJ + F_iJ dN_aI for shear pairs p = (I, J), and F_iI dN_aI for I = J.
    """
    m = len(F)
    # outer products by broadcasting: (m, 6, 4, 1) * (m, 6, 1, 3) -> (m, 6 p, 4 a, 3 i)
    B = dN[:, :, _VJ].transpose(0, 2, 1)[:, :, :, None] * F[:, :, _VI].transpose(0, 2, 1)[:, :, None, :]
    B[:, 3:] += dN[:, :, _VI[3:]].transpose(0, 2, 1)[:, :, :, None] * F[:, :, _VJ[3:]].transpose(0, 2, 1)[:, :, None, :]
    return B.reshape(m, 6, 12)


def sym_to_voigt(A: np.ndarray) -> np.ndarray:
    """(..., 3, 3) symmetric tensor -> (..., 6) in ABAQUS order, tensor (not engineering) components."""
    return A[..., _VI, _VJ]


def voigt_to_sym(v: np.ndarray) -> np.ndarray:
    """(..., 6) -> (..., 3, 3) symmetric tensor."""
    A = np.empty((*v.shape[:-1], 3, 3))
    A[..., _VI, _VJ] = v
    A[..., _VJ, _VI] = v
    return A


def von_mises(sigma: np.ndarray) -> np.ndarray:
    """Von Mises stress of Voigt stresses (..., 6) in ABAQUS order."""
    s11, s22, s33, s12, s13, s23 = np.moveaxis(sigma, -1, 0)
    return np.sqrt(0.5 * ((s11 - s22) ** 2 + (s22 - s33) ** 2 + (s33 - s11) ** 2) + 3.0 * (s12**2 + s13**2 + s23**2))


def cauchy_stress(F: np.ndarray, S_voigt: np.ndarray) -> np.ndarray:
    """Cauchy stress sigma = F S F^T / J in Voigt (m, 6) from second Piola-Kirchhoff S."""
    J = np.linalg.det(F)
    sig = np.einsum("miI,mIJ,mjJ->mij", F, voigt_to_sym(S_voigt), F) / J[:, None, None]
    return sym_to_voigt(sig)


def log_strain(F: np.ndarray) -> np.ndarray:
    """Logarithmic (Hencky) strain 1/2 ln(F F^T) in Voigt (m, 6), tensor components (ABAQUS LE)."""
    b = np.einsum("miK,mjK->mij", F, F)
    w, v = np.linalg.eigh(b)
    le = np.einsum("mia,ma,mja->mij", v, 0.5 * np.log(w), v)
    return sym_to_voigt(le)
