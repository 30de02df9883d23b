"""Compressible Ogden hyperelasticity in ABAQUS's form (plantar soft tissue).

    U = sum_i 2 mu_i / alpha_i^2 (lb1^a_i + lb2^a_i + lb3^a_i - 3) + sum_i 1/D_i (J - 1)^(2 i)

with lb_a = J^(-1/3) lambda_a the deviatoric principal stretches. Initial shear modulus
mu0 = sum mu_i, initial bulk modulus K0 = 2 / D1. Units MPa.

``volumetric="febio"`` replaces the volumetric sum by FEBio's uncoupled-material term

    U_vol = K0 / 2 ((J^2 - 1) / 2 - ln J),     K0 = 2 / D1,

the same initial bulk modulus, whose Kirchhoff mean stress K0 (J^2 - 1) / 2 rises with J for every J
(dtau_m / d ln J = K0 J^2 > 0) and whose pressure grows without bound as J -> 0. ABAQUS's
(J - 1)^2 / D1 loses Drucker stability below J = 0.5 (footfe.materials.stability): tissue pinched
between two bones or under a toe's tip gets there (two tets at J 0.27-0.33 by TMF 298 N on the
coarse phantom), and a material with a falling pressure there lets the element collapse.

>>> import numpy as np
>>> m = Ogden.from_poisson((0.0375,), (5.5,), nu=0.475)
>>> round(m.D[0], 4)
2.7119
>>> S, D = m.stress_tangent(np.eye(3)[None])
>>> bool(abs(S).max() < 1e-12)
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MaterialError
from .principal import PrincipalHyperelastic

#: Default Poisson's ratio of plantar soft tissue when its compressibility is not given (see
#: Ogden.from_poisson).
PLANTAR_NU = 0.475

#: Volumetric terms: "abaqus" sum_k (J - 1)^(2k) / D_k (ABAQUS, CalculiX), "febio" K0/2 ((J^2-1)/2 - ln J)
VOLUMETRIC = ("abaqus", "febio")


def _as_tuple(x, name: str) -> tuple[float, ...]:
    if np.isscalar(x):
        x = (x,)
    try:
        t = tuple(float(v) for v in x)
    except (TypeError, ValueError):
        raise MaterialError(f"{name} must be a number or a list of numbers, got {x!r}") from None
    if not all(np.isfinite(t)):
        raise MaterialError(f"{name} must be finite, got {t}")
    return t


def format_number(x: float) -> str:
    """Shortest text that reads back to the same float (for .inp data lines)."""
    return repr(float(x))


def data_lines(values, per_line: int = 8) -> list[str]:
    """ABAQUS data lines, at most ``per_line`` numbers each."""
    vals = [format_number(v) for v in values]
    return [", ".join(vals[i:i + per_line]) for i in range(0, len(vals), per_line)]


def check_options(options: dict, allowed: set[str], keyword: str) -> None:
    """Reject keyword options footfe does not implement (instead of silently ignoring them)."""
    bad = sorted(k for k in (options or {}) if k.upper() not in allowed)
    if bad:
        raise MaterialError(
            f"{keyword}: option(s) {', '.join(bad)} not supported; supported options are "
            f"{', '.join(sorted(allowed))}. Give the constants directly on the data lines."
        )


def order_from_options(options: dict, keyword: str) -> int:
    raw = {k.upper(): v for k, v in (options or {}).items()}.get("N", "1")
    try:
        n = int(str(raw).strip())
    except ValueError:
        raise MaterialError(f"{keyword}: N={raw!r} is not an integer; write e.g. N=2") from None
    if not 1 <= n <= 6:
        raise MaterialError(f"{keyword}: N={n} out of range; ABAQUS allows N = 1..6")
    return n


@dataclass(frozen=True)
class Ogden(PrincipalHyperelastic):
    """ABAQUS compressible Ogden material, N = len(mu) terms.

    mu (MPa), alpha (-), D (1/MPa): tuples; D may be shorter than mu (missing D_i = 0, i.e. that
    volumetric term is absent) but D1 must be > 0: D1 = 0 (incompressible) cannot be represented by
    displacement-only tetrahedra. Use ``Ogden.from_poisson`` to derive D1 from a Poisson's ratio.
    ``volumetric``: "abaqus" (default; what .inp decks mean) or "febio" (see the module docstring;
    first-order D only).
    """

    mu: tuple[float, ...]
    alpha: tuple[float, ...]
    D: tuple[float, ...]
    volumetric: str = "abaqus"

    def __post_init__(self):
        mu = _as_tuple(self.mu, "Ogden mu")
        alpha = _as_tuple(self.alpha, "Ogden alpha")
        D = _as_tuple(self.D, "Ogden D")
        n = len(mu)
        if n == 0 or len(alpha) != n:
            raise MaterialError(
                f"Ogden needs as many alpha as mu values (N >= 1); got {n} mu and {len(alpha)} alpha"
            )
        if any(a == 0.0 for a in alpha):
            raise MaterialError(f"Ogden alpha_i must be non-zero (U divides by alpha_i^2), got {alpha}")
        if sum(mu) <= 0.0:
            raise MaterialError(
                f"Ogden initial shear modulus mu0 = sum(mu_i) = {sum(mu):g} MPa must be > 0; check the signs of mu"
            )
        if len(D) > n:
            raise MaterialError(f"Ogden with N={n} takes at most {n} D values, got {len(D)}")
        if len(D) == 0 or D[0] == 0.0:
            raise MaterialError(
                "Ogden D1 = 0 means fully incompressible, which footfe's displacement-only tetrahedra cannot "
                "represent (they lock); give D1 > 0, e.g. Ogden.from_poisson(mu, alpha, nu=0.475) "
                "or {'type': 'ogden', 'mu': [...], 'alpha': [...], 'nu': 0.475}"
            )
        if any(d < 0.0 for d in D):
            raise MaterialError(f"Ogden D_i must be >= 0 (1/MPa), got {D}")
        if self.volumetric not in VOLUMETRIC:
            raise MaterialError(f"Ogden volumetric term {self.volumetric!r} unknown; use one of {list(VOLUMETRIC)}")
        if self.volumetric == "febio" and any(d != 0.0 for d in D[1:]):
            raise MaterialError(f"Ogden volumetric 'febio' takes D1 only (K0 = 2/D1), got D = {D}")
        D = D + (0.0,) * (n - len(D))
        object.__setattr__(self, "mu", mu)
        object.__setattr__(self, "alpha", alpha)
        object.__setattr__(self, "D", D)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_poisson(cls, mu, alpha, nu: float = PLANTAR_NU, volumetric: str = "abaqus") -> "Ogden":
        """Ogden with D1 from an initial Poisson's ratio: K0 = 2 mu0 (1+nu) / (3 (1-2nu)), D1 = 2/K0
        (inverse of nu = (3K0/mu0 - 2) / (6K0/mu0 + 2)).

        Why nu = 0.475 by default: the thesis gives no compressibility for plantar tissue. The tissue
        is nearly incompressible (fluid-rich), but a (nearly) incompressible material locks linear
        tetrahedra (C3D4) without a mixed u/p formulation. Foot FE studies use roughly 0.45-0.49 for the
        bulk soft tissue (the brief names Cheung et al. 2005 with 0.49; the individual papers were not
        checked here). We rely only on that range: 0.475 (K0/mu0 = 19.7) is a compromise between volume
        preservation and locking, i.e. an assumption whose influence must be studied, not a datum.
        Note: with U = (J-1)^2/D1 the volumetric mode loses Drucker stability below J = 0.5 (see
        footfe.materials.stability); a smaller nu lowers the pressure at which that is reached.
        """
        mu = _as_tuple(mu, "Ogden mu")
        nu = float(nu)
        if not -1.0 < nu < 0.5:
            raise MaterialError(
                f"Poisson's ratio nu = {nu} must lie in (-1, 0.5); 0.5 (incompressible) is not supported, "
                "use e.g. 0.475-0.49"
            )
        mu0 = sum(mu)
        if mu0 <= 0.0:
            raise MaterialError(f"Ogden initial shear modulus sum(mu) = {mu0:g} MPa must be > 0")
        K0 = 2.0 * mu0 * (1.0 + nu) / (3.0 * (1.0 - 2.0 * nu))
        return cls(mu, alpha, (2.0 / K0,), volumetric)

    @classmethod
    def from_abaqus(cls, options: dict, data: list[float]) -> "Ogden":
        """From ``*HYPERELASTIC, OGDEN, N=n``: data mu1, alpha1, ..., muN, alphaN, D1..DN (one optional
        trailing temperature is ignored)."""
        check_options(options, {"OGDEN", "N", "MODULI"}, "*HYPERELASTIC, OGDEN")
        n = order_from_options(options, "*HYPERELASTIC, OGDEN")
        data = [float(v) for v in data]
        if len(data) == 2 * n:
            raise MaterialError(
                f"*HYPERELASTIC, OGDEN, N={n}: D1..D{n} are missing (ABAQUS then means incompressible), which "
                "displacement-only tetrahedra cannot model; add D1 > 0 (D1 = 2/K0; nu = 0.475 gives "
                f"D1 = {Ogden.from_poisson(data[0::2][:n], data[1::2][:n]).D[0]:.6g} for these mu)"
                if sum(data[0:2 * n:2]) > 0 else
                f"*HYPERELASTIC, OGDEN, N={n}: D1..D{n} are missing; add D1 > 0"
            )
        if len(data) not in (3 * n, 3 * n + 1):
            raise MaterialError(
                f"*HYPERELASTIC, OGDEN, N={n} expects {3 * n} numbers (mu1, alpha1, ..., mu{n}, alpha{n}, "
                f"D1..D{n}; 8 per line), got {len(data)}; temperature-dependent tables are not supported"
            )
        return cls(tuple(data[0:2 * n:2]), tuple(data[1:2 * n:2]), tuple(data[2 * n:3 * n]))

    def abaqus_keyword(self) -> tuple[str, list[str]]:
        """('*HYPERELASTIC, OGDEN, N=n', data lines mu1, alpha1, ..., D1..Dn)."""
        if self.volumetric != "abaqus":
            raise MaterialError(f"Ogden with the {self.volumetric!r} volumetric term has no ABAQUS/CalculiX keyword "
                                "(*HYPERELASTIC, OGDEN means (J-1)^2/D1); write the deck with volumetric 'abaqus'")
        n = len(self.mu)
        vals = [v for pair in zip(self.mu, self.alpha) for v in pair] + list(self.D)
        return f"*HYPERELASTIC, OGDEN, N={n}", data_lines(vals)

    # ------------------------------------------------------------------ moduli
    @property
    def mu0(self) -> float:
        """Initial shear modulus sum(mu_i), MPa."""
        return float(sum(self.mu))

    @property
    def K0(self) -> float:
        """Initial bulk modulus 2/D1, MPa."""
        return 2.0 / self.D[0]

    def small_strain_moduli(self) -> tuple[float, float]:
        """(E, nu) at the undeformed state: E = 9 K0 mu0/(3K0+mu0), nu = (3K0-2mu0)/(2(3K0+mu0))."""
        K, G = self.K0, self.mu0
        return 9.0 * K * G / (3.0 * K + G), (3.0 * K - 2.0 * G) / (2.0 * (3.0 * K + G))

    # ------------------------------------------------------------------ principal kernel
    def _split(self, e):
        lnJ = e.sum(axis=0)
        eb = e - lnJ / 3.0
        x = [np.exp(a * eb) for a in self.alpha]  # lb_a^alpha_i, each (3, n)
        return lnJ, x

    def _vol(self, lnJ, order: int):
        """U(J), U'(J), U''(J) (each (n,), MPa) of the volumetric term."""
        if self.volumetric == "febio":
            K, J = 2.0 / self.D[0], np.exp(lnJ)
            # (J^2 - 1)/2 - ln J = (J - 1)^2/2 + (J - 1 - ln J): both parts without cancellation near J = 1
            Jm1 = np.expm1(lnJ)
            U = 0.5 * K * (0.5 * Jm1 ** 2 + (Jm1 - lnJ))
            return U, 0.5 * K * (J - 1.0 / J), 0.5 * K * (1.0 + 1.0 / J ** 2)
        Jm1 = np.expm1(lnJ)
        U = np.zeros_like(lnJ)
        dU = np.zeros_like(lnJ)
        ddU = np.zeros_like(lnJ)
        for k, Dk in enumerate(self.D, start=1):
            if Dk == 0.0:
                continue
            p = 2 * k
            U += Jm1 ** p / Dk
            if order >= 1:
                dU += p * Jm1 ** (p - 1) / Dk
            if order >= 2:
                ddU += p * (p - 1) * Jm1 ** (p - 2) / Dk
        return U, dU, ddU

    def _energy_e(self, e):
        lnJ, x = self._split(e)
        Wd = sum(2.0 * m / a ** 2 * (xi.sum(axis=0) - 3.0) for m, a, xi in zip(self.mu, self.alpha, x))
        return Wd + self._vol(lnJ, 0)[0]

    def _tau(self, e):
        lnJ, x = self._split(e)
        s = sum(2.0 * m / a * xi for m, a, xi in zip(self.mu, self.alpha, x))  # dW_dev / d eb_a
        _, dU, _ = self._vol(lnJ, 1)
        return s - s.mean(axis=0) + np.exp(lnJ) * dU

    def _tau_A(self, e):
        lnJ, x = self._split(e)
        s = sum(2.0 * m / a * xi for m, a, xi in zip(self.mu, self.alpha, x))  # dW_dev / d eb_a
        H = sum(2.0 * m * xi for m, xi in zip(self.mu, x))  # d2W_dev / d eb_a^2
        J = np.exp(lnJ)
        _, dU, ddU = self._vol(lnJ, 2)
        tau = s - s.mean(axis=0) + J * dU
        # A = P diag(H) P + J (U' + J U'') 1 1^T,  P = I - 1 1^T / 3
        A = np.empty((3, 3) + lnJ.shape)
        A[:] = H.sum(axis=0) / 9.0 + J * (dU + J * ddU)
        A -= (H[:, None] + H[None, :]) / 3.0
        A[0, 0] += H[0]
        A[1, 1] += H[1]
        A[2, 2] += H[2]
        return tau, A


#: Plantar soft tissue of the reference model (thesis Table 2.2.3): first-order Ogden, mu = 0.0375 MPa,
#: alpha = 5.5, with nu = 0.475 (assumed, see Ogden.from_poisson).
def plantar_tissue(nu: float = PLANTAR_NU, volumetric: str = "abaqus") -> Ogden:
    """The reference model's plantar soft tissue: Ogden N=1, mu = 0.0375 MPa, alpha = 5.5, D1 from nu."""
    return Ogden.from_poisson((0.0375,), (5.5,), nu, volumetric)
