"""Isotropic linear elasticity for large rotations: the St Venant-Kirchhoff law (bone, Achilles tendon).

    S = lambda tr(E) I + 2 mu E,   E = (C - I)/2,   W = lambda/2 tr(E)^2 + mu E:E,   D constant.

Why St Venant-Kirchhoff: it is exactly Hooke's law at small strain, objective under any rigid rotation
(it is written in the material frame), and it is what CalculiX (and ABAQUS/Standard for *ELASTIC with
NLGEOM in total-Lagrangian elements) evaluates, so footfe and the CalculiX cross-check agree.
Limitation: the law is meant for small strains; in compression it softens (uniaxial nominal stress
peaks at stretch 1/sqrt(3)) and loses Drucker stability near -0.3 nominal strain (see
check_stability), and in large strain it is not a good material model. Bone strains stay below
~1 %, where the difference to any other finite-strain extension of Hooke's law is < 1 %.

>>> import numpy as np
>>> m = LinearElastic(7300.0, 0.3)
>>> S, D = m.stress_tangent(np.eye(3)[None])
>>> round(float(D[0, 0, 0]), 1), round(float(D[0, 3, 3]), 1)   # lambda + 2 mu, mu
(9826.9, 2807.7)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MaterialError
from .ogden import check_options, data_lines
from .principal import as_C


def hooke_matrix(E: float, nu: float) -> np.ndarray:
    """Isotropic 6x6 elasticity matrix (MPa), Voigt [11,22,33,12,13,23], engineering shear strains."""
    lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    mu = E / (2.0 * (1.0 + nu))
    D = np.zeros((6, 6))
    D[:3, :3] = lam
    D[[0, 1, 2], [0, 1, 2]] += 2.0 * mu
    D[[3, 4, 5], [3, 4, 5]] = mu
    return D


@dataclass(frozen=True)
class LinearElastic:
    """Isotropic linear elastic material (St Venant-Kirchhoff at finite strain): E (MPa), nu (-)."""

    E: float
    nu: float

    def __post_init__(self):
        try:
            E, nu = float(self.E), float(self.nu)
        except (TypeError, ValueError):
            raise MaterialError(f"*ELASTIC needs numbers E, nu; got E={self.E!r}, nu={self.nu!r}") from None
        if not (np.isfinite(E) and E > 0.0):
            raise MaterialError(f"Young's modulus E = {E} MPa must be > 0 (bone: 7300 MPa)")
        if not (-1.0 < nu < 0.5):
            raise MaterialError(
                f"Poisson's ratio nu = {nu} must lie in (-1, 0.5); 0.5 (incompressible) is not supported "
                "by displacement-only elements, use e.g. 0.3 for bone or 0.49 at most"
            )
        object.__setattr__(self, "E", E)
        object.__setattr__(self, "nu", nu)
        D = hooke_matrix(E, nu)
        D.setflags(write=False)
        object.__setattr__(self, "_D", D)

    @property
    def lame(self) -> tuple[float, float]:
        """(lambda, mu) in MPa."""
        return (self.E * self.nu / ((1.0 + self.nu) * (1.0 - 2.0 * self.nu)), self.E / (2.0 * (1.0 + self.nu)))

    # ------------------------------------------------------------------ ABAQUS
    @classmethod
    def from_abaqus(cls, options: dict, data: list[float]) -> "LinearElastic":
        """From ``*ELASTIC`` (TYPE=ISOTROPIC): data line E, nu (one trailing temperature ignored)."""
        check_options(options, {"TYPE", "MODULI"}, "*ELASTIC")
        typ = {k.upper(): str(v).strip().upper() for k, v in (options or {}).items()}.get("TYPE", "ISOTROPIC")
        if typ != "ISOTROPIC":
            raise MaterialError(f"*ELASTIC, TYPE={typ} is not supported; only TYPE=ISOTROPIC (E, nu)")
        data = [float(v) for v in data]
        if len(data) not in (2, 3):
            raise MaterialError(
                f"*ELASTIC expects 2 numbers (E, nu), got {len(data)}; temperature-dependent tables are not supported"
            )
        return cls(data[0], data[1])

    def abaqus_keyword(self) -> tuple[str, list[str]]:
        """('*ELASTIC', ['E, nu'])."""
        return "*ELASTIC", data_lines([self.E, self.nu])

    # ------------------------------------------------------------------ kernel
    def small_strain_moduli(self) -> tuple[float, float]:
        """(E, nu)."""
        return self.E, self.nu

    def _green(self, C):
        C = as_C(C)
        return 0.5 * (C - np.eye(3))

    def energy(self, C) -> np.ndarray:
        """W = lambda/2 tr(E)^2 + mu E:E (n,), MPa."""
        E = self._green(C)
        lam, mu = self.lame
        tr = np.einsum("nii->n", E)
        return 0.5 * lam * tr * tr + mu * np.einsum("nij,nij->n", E, E)

    def stress(self, C) -> np.ndarray:
        """S (n,6) = D : E, MPa."""
        E = self._green(C)
        Ev = np.stack([E[:, 0, 0], E[:, 1, 1], E[:, 2, 2],
                       E[:, 0, 1] + E[:, 1, 0], E[:, 0, 2] + E[:, 2, 0], E[:, 1, 2] + E[:, 2, 1]], axis=1)
        return Ev @ self._D

    def stress_tangent(self, C) -> tuple[np.ndarray, np.ndarray]:
        """(S (n,6), D): D is a read-only broadcast view (n,6,6) of the constant Hooke matrix."""
        S = self.stress(C)
        return S, np.broadcast_to(self._D, (S.shape[0], 6, 6))

    # ------------------------------------------------------------------ principal form (stability)
    def _tau_A(self, e):
        c = np.exp(2.0 * e)
        lam, mu = self.lame
        Ep = 0.5 * (c - 1.0)
        Sp = lam * Ep.sum(axis=0) + 2.0 * mu * Ep
        tau = c * Sp
        A = lam * c[:, None] * c[None, :]
        for a in range(3):
            A[a, a] += 2.0 * mu * c[a] * c[a] + 2.0 * tau[a]
        return tau, A

    def principal_tangent(self, lam) -> tuple[np.ndarray, np.ndarray]:
        """(tau (n,3), A (n,3,3)) at principal stretches lam (n,3): Kirchhoff stress and d tau/d ln(lambda)."""
        lam = np.atleast_2d(np.asarray(lam, dtype=float))
        tau, A = self._tau_A(np.log(lam).T)
        return tau.T, A.transpose(2, 0, 1)

    def check_stability(self, strain_range=(-0.05, 0.05), volume_range=(0.9, 1.1), enforce=True, step=0.001):
        """Drucker check of the St Venant-Kirchhoff law; the default range is the small-strain range this
        law is meant for (it fails near -0.3 uniaxial nominal strain, see module docstring)."""
        from .stability import drucker_check

        return drucker_check(self, strain_range=strain_range, volume_range=volume_range,
                             enforce=enforce, step=step)


@dataclass(frozen=True)
class NeoHookean(LinearElastic):
    """Compressible neo-Hookean solid with Hooke's small-strain moduli E (MPa), nu (-) (Bonet & Wood,
    Nonlinear Continuum Mechanics for Finite Element Analysis, 2nd ed., eqs. 6.28 and 6.40; FEBio's
    ``neo-Hookean``), lambda and mu the Lame constants:

        W = mu/2 (I1 - 3) - mu ln J + lambda/2 (ln J)^2
        S = mu (I - C^-1) + lambda ln J C^-1
        D = lambda C^-1 (x) C^-1 + (mu - lambda ln J) (C^-1_ik C^-1_jl + C^-1_il C^-1_jk)

    Equal to St Venant-Kirchhoff (LinearElastic) to first order in the strain (their stresses differ
    by about 2.4 x the largest principal strain, relative: 1.2 % at bone's 0.5 %), but W grows
    without bound as J -> 0: an element cannot be squashed flat.
    Why the foot's bones use it: on the standard phantom, St Venant-Kirchhoff let the joint contact
    at the navicular's naviculocuneiform rim crush one bone tet (0.035 mm^3) to J = 0.0002 at 4.4 kN
    of muscle force, and from there every Newton correction that moved its nodes inverted it, so the
    line search halved each one and the residual only halved an iteration (session 23).
    No ABAQUS keyword reproduces it (*HYPERELASTIC, NEO HOOKE splits off the volumetric part).

    >>> import numpy as np
    >>> m = NeoHookean(7300.0, 0.3)
    >>> S, D = m.stress_tangent(np.eye(3)[None])
    >>> round(float(D[0, 0, 0]), 1), round(float(D[0, 3, 3]), 1), float(np.abs(S).max())   # Hooke's at C = I
    (9826.9, 2807.7, 0.0)
    """

    @classmethod
    def from_abaqus(cls, options: dict, data: list[float]) -> "NeoHookean":  # pragma: no cover - not a deck material
        raise MaterialError("the compressible neo-Hookean law has no ABAQUS/CalculiX keyword")

    def abaqus_keyword(self) -> tuple[str, list[str]]:
        raise MaterialError("the compressible neo-Hookean law (W = mu/2 (I1 - 3) - mu ln J + lambda/2 (ln J)^2) has no "
                            "ABAQUS/CalculiX keyword (*HYPERELASTIC, NEO HOOKE splits off the volumetric part); write the "
                            "deck with {type: elastic} (St Venant-Kirchhoff, the same at small strain)")

    def _invariants(self, C):
        """(C (n,3,3), C^-1 flattened (n,9), ln J (n,)): the inverse from the adjugate, about twice as
        fast as np.linalg.inv on a stack of 3x3 (the bones' kernel runs on 160k tets at standard)."""
        C = as_C(C)
        a, b, c, d, e, f, g, h, k = (C.reshape(-1, 9)[:, q] for q in range(9))
        A, B, Cc = e * k - f * h, f * g - d * k, d * h - e * g
        det = a * A + b * B + c * Cc
        if np.any(det <= 0.0):
            raise MaterialError("neo-Hookean: det C <= 0 (an inverted element)")
        adj = np.stack([A, c * h - b * k, b * f - c * e, B, a * k - c * g, c * d - a * f, Cc, b * g - a * h, a * e - b * d], axis=1)
        return C, adj / det[:, None], 0.5 * np.log(det)

    def energy(self, C) -> np.ndarray:
        C, _, lnJ = self._invariants(C)
        lam, mu = self.lame
        return 0.5 * mu * (np.einsum("nii->n", C) - 3.0) - mu * lnJ + 0.5 * lam * lnJ * lnJ

    def _stress(self, cv, lnJ) -> np.ndarray:
        lam, mu = self.lame
        S = (lam * lnJ - mu)[:, None] * cv
        S[:, :3] += mu
        return S

    def stress(self, C) -> np.ndarray:
        """S (n,6), without the tangent (the residual-only assemblies of the line search)."""
        _, Ci, lnJ = self._invariants(C)
        return self._stress(Ci[:, _VOIGT_FLAT], lnJ)

    def stress_tangent(self, C) -> tuple[np.ndarray, np.ndarray]:
        """(S (n,6), D (n,6,6)) in footfe's Voigt order, engineering shear strains."""
        _, Ci, lnJ = self._invariants(C)
        lam, mu = self.lame
        cv = Ci[:, _VOIGT_FLAT]  # C^-1_ij over the Voigt pairs (n, 6)
        S = self._stress(cv, lnJ)
        # D_IJ = lam C^-1_ij C^-1_kl + (mu - lam ln J) (C^-1_ik C^-1_jl + C^-1_il C^-1_jk), I = (i, j), J = (k, l)
        D = lam * (cv[:, :, None] * cv[:, None, :]).reshape(-1, 36) + (mu - lam * lnJ)[:, None] * (
            Ci[:, _IK] * Ci[:, _JL] + Ci[:, _IL] * Ci[:, _JK])
        return S, D.reshape(-1, 6, 6)

    def _tau_A(self, e):
        # principal form (Drucker check): tau_a = mu (lambda_a^2 - 1) + lam ln J, d tau_a / d ln lambda_b = 2 mu lambda_a^2 delta_ab + lam
        c = np.exp(2.0 * e)
        lam, mu = self.lame
        tau = mu * (c - 1.0) + lam * e.sum(axis=0)
        A = np.full((3, 3) + c.shape[1:], lam)
        for a_ in range(3):
            A[a_, a_] = A[a_, a_] + 2.0 * mu * c[a_]
        return tau, A

    def check_stability(self, strain_range=(-0.9, 1.0), volume_range=(0.1, 2.0), enforce=True, step=0.01):
        """Drucker check over the full default range: the compressible neo-Hookean law is stable there."""
        from .stability import drucker_check

        return drucker_check(self, strain_range=strain_range, volume_range=volume_range, enforce=enforce, step=step)


#: Voigt order [11, 22, 33, 12, 13, 23] as index pairs, their positions in a row-major 3x3, and for
#: each of the 36 (I, J) = ((i, j), (k, l)) the positions of ik, jl, il and jk
_VOIGT = np.array([[0, 0], [1, 1], [2, 2], [0, 1], [0, 2], [1, 2]])
_VOIGT_FLAT = 3 * _VOIGT[:, 0] + _VOIGT[:, 1]
_I, _J = _VOIGT[np.repeat(np.arange(6), 6)], _VOIGT[np.tile(np.arange(6), 6)]
_IK, _JL, _IL, _JK = (3 * _I[:, 0] + _J[:, 0], 3 * _I[:, 1] + _J[:, 1], 3 * _I[:, 0] + _J[:, 1], 3 * _I[:, 1] + _J[:, 0])
