"""Linear elastic, optionally tension-only law for 2-node trusses (ligaments, plantar fascia, tendons).

    strain = (L - L0) / L0                 (engineering / Biot strain)
    N      = E A strain,   dN/dL = E A / L0   for L >= L0 (or always, without no_compression)
    N      = 0,            dN/dL = 0          for L < L0 with no_compression

This is the law of a CalculiX SPRINGA with a linear force-elongation table (how it is cross-checked).
Design: the cross-section area A is a section property (ABAQUS *SOLID SECTION on T3D2 elements), so it is
not stored in the material; the solver passes it to every call (scalar or per element). The material
maps to ABAQUS *ELASTIC (E, nu; nu only matters to reports) plus the *NO COMPRESSION flag.
A slack member has zero stiffness: give ``slack_ratio`` > 0 (e.g. 1e-6) to keep a tiny compressive
stiffness ``slack_ratio * E A / L0`` (and force) when the solver needs a non-singular matrix.

>>> import numpy as np
>>> lig = TrussElastic(260.0, 0.4)
>>> N, k = lig.axial_force(np.array([10.1, 9.9]), np.array([10.0, 10.0]), 18.4)
>>> [round(float(x), 6) for x in N], [round(float(x), 3) for x in k]
([47.84, 0.0], [478.4, 0.0])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MaterialError
from .ogden import data_lines


@dataclass(frozen=True)
class TrussElastic:
    """Truss material: E (MPa), nu (-, reports only), no_compression (ABAQUS *NO COMPRESSION),
    slack_ratio (fraction of E kept in compression when no_compression, default 0)."""

    E: float
    nu: float = 0.3
    no_compression: bool = True
    slack_ratio: float = 0.0
    #: strain width w over which a tension-only member's kink at L = L0 is rounded (C1):
    #: N = E A (eps + w/2)^2 / (2 w) for |eps| < w/2, exact outside; 0 = the exact law. Members that
    #: hover at their slack length flip taut/slack between Newton iterations and make it cycle
    #: (measured: a tendon slip of the foot model); the price is E A w / 8 at L0 (0.6 N for a
    #: ligament with w = 1e-3).
    smoothing: float = 0.0

    def __post_init__(self):
        try:
            E, nu, r = float(self.E), float(self.nu), float(self.slack_ratio)
        except (TypeError, ValueError):
            raise MaterialError(f"truss material needs numbers E, nu; got E={self.E!r}, nu={self.nu!r}") from None
        if not (np.isfinite(E) and E > 0.0):
            raise MaterialError(f"truss Young's modulus E = {E} MPa must be > 0 (ligaments: 260 MPa)")
        if not -1.0 < nu < 0.5:
            raise MaterialError(f"truss Poisson's ratio nu = {nu} must lie in (-1, 0.5)")
        if not (np.isfinite(float(self.smoothing)) and 0.0 <= float(self.smoothing) < 0.1):
            raise MaterialError(f"truss smoothing = {self.smoothing} must be a strain width in [0, 0.1) (e.g. 1e-3)")
        if not 0.0 <= r < 1.0:
            raise MaterialError(f"slack_ratio = {r} must be in [0, 1) (e.g. 1e-6 for a tiny slack stiffness)")
        object.__setattr__(self, "E", E)
        object.__setattr__(self, "nu", nu)
        object.__setattr__(self, "no_compression", bool(self.no_compression))
        object.__setattr__(self, "slack_ratio", r)

    @staticmethod
    def strain(L, L0) -> np.ndarray:
        """Engineering axial strain (L - L0) / L0 (-); L, L0 in mm."""
        L0 = np.asarray(L0, dtype=float)
        return (np.asarray(L, dtype=float) - L0) / L0

    def _factor(self, eps):
        """Modulus multiplier: 1 in tension (and at eps = 0), slack_ratio in compression if tension-only."""
        if not self.no_compression:
            return np.ones_like(eps)
        return np.where(eps >= 0.0, 1.0, self.slack_ratio)

    def axial_force(self, L, L0, A) -> tuple[np.ndarray, np.ndarray]:
        """(N, dN/dL): axial force (N, tension positive) and its derivative (N/mm) for current lengths L,
        reference lengths L0 (mm) and cross-section area A (mm^2, scalar or per element)."""
        L0 = np.asarray(L0, dtype=float)
        eps = self.strain(L, L0)
        if self._rounded:
            EA = self.E * np.asarray(A, dtype=float)
            w = self.smoothing
            q = eps + 0.5 * w
            band = np.abs(eps) < 0.5 * w
            r = np.where(eps >= 0.5 * w, eps, np.where(band, q * q / (2 * w), 0.0))
            dr = np.where(eps >= 0.5 * w, 1.0, np.where(band, q / w, 0.0))
            # the slack side keeps slack_ratio of the linear law, as without rounding
            r = r + self.slack_ratio * np.minimum(eps, 0.0)
            dr = dr + self.slack_ratio * (eps < 0)
            return EA * r + 0.0, EA * dr / L0
        EA = self.E * np.asarray(A, dtype=float) * self._factor(eps)
        return EA * eps + 0.0, np.broadcast_to(EA / L0, eps.shape).copy()  # + 0.0: no -0.0

    @property
    def _rounded(self) -> bool:
        return self.no_compression and self.smoothing > 0

    def axial_energy(self, L, L0, A) -> np.ndarray:
        """Stored energy E A L0 strain^2 / 2 (N mm) per element (compression part scaled like the force)."""
        L0 = np.asarray(L0, dtype=float)
        eps = self.strain(L, L0)
        if self._rounded:
            w = self.smoothing
            q = eps + 0.5 * w
            e = np.where(eps >= 0.5 * w, 0.5 * eps * eps + w * w / 24, np.where(np.abs(eps) < 0.5 * w, q ** 3 / (6 * w), 0.0))
            e = e + 0.5 * self.slack_ratio * np.minimum(eps, 0.0) ** 2
            return self.E * np.asarray(A, dtype=float) * L0 * e
        return 0.5 * self.E * np.asarray(A, dtype=float) * self._factor(eps) * L0 * eps * eps

    def small_strain_moduli(self) -> tuple[float, float]:
        """(E, nu)."""
        return self.E, self.nu

    # ------------------------------------------------------------------ ABAQUS
    @classmethod
    def from_abaqus(cls, options: dict, data: list[float], no_compression: bool | None = None) -> "TrussElastic":
        """From ``*ELASTIC`` data E[, nu] (nu defaults to 0.3). Tension-only if ``no_compression`` is True or
        the options contain the key "NO COMPRESSION" (the material's *NO COMPRESSION keyword)."""
        opts = {k.upper(): v for k, v in (options or {}).items()}
        nc = "NO COMPRESSION" in opts if no_compression is None else bool(no_compression)
        opts.pop("NO COMPRESSION", None)
        bad = sorted(k for k in opts if k not in {"TYPE", "MODULI"})
        typ = str(opts.get("TYPE", "ISOTROPIC")).strip().upper()
        if bad or typ != "ISOTROPIC":
            raise MaterialError(
                f"*ELASTIC for trusses: unsupported option(s) {bad or ['TYPE=' + typ]}; use TYPE=ISOTROPIC with E, nu"
            )
        data = [float(v) for v in data]
        if not 1 <= len(data) <= 3:
            raise MaterialError(f"*ELASTIC for trusses expects E[, nu], got {len(data)} numbers")
        return cls(data[0], data[1] if len(data) > 1 else 0.3, nc)

    def abaqus_keyword(self) -> tuple[str, list[str]]:
        """('*ELASTIC', ['E, nu']); see abaqus_keywords for the *NO COMPRESSION line."""
        return "*ELASTIC", data_lines([self.E, self.nu])

    def abaqus_keywords(self) -> list[tuple[str, list[str]]]:
        """All material keywords: *ELASTIC and, if tension-only, *NO COMPRESSION (no data lines)."""
        out = [self.abaqus_keyword()]
        if self.no_compression:
            out.append(("*NO COMPRESSION", []))
        return out
