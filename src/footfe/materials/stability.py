"""Drucker stability check of isotropic hyperelastic constants, as ABAQUS evaluates it.

Criterion (ABAQUS Analysis User's Guide, hyperelastic stability): the change of Kirchhoff stress
following an infinitesimal change of logarithmic strain satisfies d tau : d eps > 0. In principal
directions d tau_a = A_ab d eps_b with A_ab = d2W / d ln(lambda_a) d ln(lambda_b) (3x3), so the material is
stable at a state iff A is positive definite. (The shear-like modes between principal directions are
not part of ABAQUS's test and not tested here.)

Modes, each in tension and compression, driven by the nominal strain eps = lambda - 1 of the loaded
direction(s); the free directions carry zero stress (their stretch is solved for, by Newton with a
bracketing fallback, continuing from the previous strain):

* uniaxial     lambda1 = 1 + eps,            tau2 = tau3 = 0 (lambda2 = lambda3)
* equibiaxial  lambda1 = lambda2 = 1 + eps,  tau3 = 0
* planar       lambda1 = 1 + eps, lambda2 = 1, tau3 = 0
* volumetric   lambda1 = lambda2 = lambda3 = J^(1/3), reported as the volume strain J - 1

Default ranges: nominal strain -0.9..+1.0 (stretch 0.1..2: ABAQUS scans compression down to stretch 0.1
too, and tension to stretch 10 — far beyond anything in a foot model, and where the alpha = 15.5
foam term overflows), J 0.1..2. Check the range the model actually sees with ``strain_range`` and
``volume_range``.

Findings for the reference model (asserted in tests/test_materials_stability.py; first unstable strain):

* Plastazote hyperfoam (thesis set; its second term has mu2 alpha2 < 0 and beta2 = -1.05 < -1/3):
  uniaxial compression, planar compression and tension, equibiaxial tension and volumetric tension are
  stable over the whole default range (confined compression lambda = (1+eps, 1, 1) too, down to -0.9),
  but it fails in uniaxial TENSION at +0.41, equibiaxial compression at -0.115 and volumetric
  compression at J = 0.694. Over the strains a 6.8 mm pad sees (-0.7..+0.3 nominal, J >= 0.3) it
  therefore fails in equibiaxial and volumetric compression: the per-term violation matters. A pad
  loaded mostly in uniaxial/confined compression may still work, but only a check of the element
  states actually reached can tell.
* Plantar Ogden (mu = 0.0375, alpha = 5.5, nu = 0.475): never fails for J > 0.5. The volumetric
  term U = (J-1)^2/D1 has d(J U')/d ln J = 2 J (2J - 1)/D1, negative below J = 0.5 (any first-order
  D), i.e. beyond a Kirchhoff mean pressure of 0.18 MPa at nu = 0.475. With K0/mu0 = 19.7 the tissue
  loses that much volume in strong compression: uniaxial compression fails at -0.79 (J = 0.52 there),
  planar at -0.64, equibiaxial at -0.40, volumetric at J = 0.5; tension is stable everywhere. Over the
  tissue's range -0.6..+1.0 uniaxial / planar it passes; nu = 0.49 moves the limits to -0.85 / -0.69
  / -0.45. With FEBio's volumetric term K0/2 ((J^2-1)/2 - ln J) instead (``volumetric="febio"``, the
  same K0) the Kirchhoff mean stress rises with J everywhere (slope K0 J^2): every mode passes down to
  -0.95 and J = 0.02.

>>> from footfe.materials.ogden import plantar_tissue
>>> r = drucker_check(plantar_tissue(), enforce=False)
>>> round(r.first_unstable["uniaxial compression"], 2), round(r.first_unstable["volumetric compression"], 3)
(-0.79, -0.5)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

from ..errors import MaterialError, MaterialStabilityError

MODES = ("uniaxial", "equibiaxial", "planar", "volumetric")


@dataclass
class StabilityReport:
    """Result of drucker_check: for each of the 8 mode/sign combinations ("uniaxial tension", ...,
    "volumetric compression") the first nominal strain (volumetric: J - 1) at which the Drucker
    condition fails, or None if it holds over the whole range checked."""

    material: str
    strain_range: tuple[float, float]
    volume_range: tuple[float, float]
    first_unstable: dict[str, float | None] = field(default_factory=dict)
    notes: dict[str, str] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return all(v is None for v in self.first_unstable.values())

    @property
    def failures(self) -> dict[str, float]:
        return {k: v for k, v in self.first_unstable.items() if v is not None}

    def message(self) -> str:
        lo, hi = self.strain_range
        vlo, vhi = self.volume_range
        checked = f"checked nominal strains {lo:+.3g}..{hi:+.3g} and J {vlo:.3g}..{vhi:.3g}"
        if self.ok:
            return f"{self.material} is Drucker-stable in all modes ({checked})"
        parts = []
        for k, v in self.failures.items():
            if k.startswith("volumetric"):
                parts.append(f"{k} at J = {1.0 + v:.3f} (volume strain {v:+.3f})")
            else:
                parts.append(f"{k} at nominal strain {v:+.3f}")
            if k in self.notes:
                parts[-1] += f" ({self.notes[k]})"
        return (
            f"{self.material} fails the Drucker stability check (d tau : d ln V > 0): unstable in "
            + "; ".join(parts)
            + f" ({checked}). Fit the constants over the strain range your model sees, check only that "
            "range with check_stability(strain_range=(lo, hi), volume_range=(J_lo, J_hi)) if the model never "
            "goes further, or use constants with mu_i * alpha_i > 0 (and, for hyperfoam, beta_i > -1/3)"
        )


# ----------------------------------------------------------------------------------------------
def _tangent(material, lam) -> tuple[np.ndarray, np.ndarray]:
    tau, A = material.principal_tangent(np.asarray(lam, dtype=float)[None, :])
    return tau[0], A[0]


def _min_eig(A: np.ndarray) -> float:
    return float(np.linalg.eigvalsh(0.5 * (A + A.T))[0])


def _stretches(mode: str, lam: float, y: float) -> np.ndarray:
    t = np.exp(y)
    if mode == "uniaxial":
        return np.array([lam, t, t])
    if mode == "equibiaxial":
        return np.array([lam, lam, t])
    if mode == "planar":
        return np.array([lam, 1.0, t])
    raise MaterialError(f"unknown mode {mode!r}; modes are {MODES}")


def _lateral(material, mode: str, lam: float, y: float) -> tuple[float, float]:
    """(lateral stress, its derivative wrt ln t) in the given mode."""
    tau, A = _tangent(material, _stretches(mode, lam, y))
    if mode == "uniaxial":
        return tau[1], A[1, 1] + A[1, 2]
    return tau[2], A[2, 2]


def solve_lateral(material, mode: str, lam: float, y0: float = 0.0) -> float | None:
    """ln of the free stretch that makes the free-direction stress zero at loaded stretch lam
    (uniaxial, equibiaxial, planar), starting from y0; None if no such state is found near y0."""
    y = y0
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(50):
            f, df = _lateral(material, mode, lam, y)
            if not np.isfinite(f):
                break
            scale = max(abs(df), 1e-300)
            if abs(f) <= 1e-13 * max(scale, 1.0) and abs(f) <= 1e-12:
                return y
            if not (df > 0.0 and np.isfinite(df)):
                break
            dy = -f / df
            dy = float(np.clip(dy, -0.5, 0.5))
            y += dy
            if abs(dy) < 1e-15:
                return y
        # bracketing fallback around y0
        def fn(v):
            return _lateral(material, mode, lam, v)[0]

        f0 = fn(y0)
        for width in (0.05, 0.2, 0.5, 1.0, 2.0, 4.0):
            for a, b in ((y0 - width, y0), (y0, y0 + width)):
                fa, fb = fn(a), fn(b)
                if np.isfinite(fa) and np.isfinite(fb) and fa * fb <= 0.0:
                    return brentq(fn, a, b, xtol=1e-14, rtol=1e-14)
            if not np.isfinite(f0):
                break
    return None


def _state_ok(material, mode: str, eps: float, y0: float) -> tuple[bool, float | None]:
    """(stable?, lateral log stretch) at nominal strain eps of a mode."""
    if mode == "volumetric":
        lam = (1.0 + eps) ** (1.0 / 3.0)
        with np.errstate(over="ignore", invalid="ignore"):
            _, A = _tangent(material, np.full(3, lam))
        return bool(np.all(np.isfinite(A)) and _min_eig(A) > 0.0), 0.0
    lam = 1.0 + eps
    y = solve_lateral(material, mode, lam, y0)
    if y is None:
        return False, None
    with np.errstate(over="ignore", invalid="ignore"):
        _, A = _tangent(material, _stretches(mode, lam, y))
    return bool(np.all(np.isfinite(A)) and _min_eig(A) > 0.0), y


def first_unstable(material, mode: str, limit: float, step: float = 0.01) -> tuple[float | None, str]:
    """First nominal strain (volumetric: J - 1) between 0 and ``limit`` (either sign) where the
    Drucker condition fails, to 1e-6, or None; plus a note when the free-direction equilibrium
    could not be found there."""
    if limit == 0.0:
        return None, ""
    n = max(1, int(np.ceil(abs(limit) / step - 1e-9)))
    grid = np.linspace(0.0, limit, n + 1)[1:]
    y = 0.0
    prev = 0.0
    ok0, _ = _state_ok(material, mode, 0.0, 0.0)
    if not ok0:
        return 0.0, "unstable in the undeformed state"
    for eps in grid:
        ok, ynew = _state_ok(material, mode, float(eps), y)
        if not ok:
            # bisect between prev (stable, lateral y) and eps
            a, b, ya = prev, float(eps), y
            while abs(b - a) > 1e-6:
                m = 0.5 * (a + b)
                okm, ym = _state_ok(material, mode, m, ya)
                if okm:
                    a, ya = m, ym
                else:
                    b = m
            note = "" if _state_ok(material, mode, b, ya)[1] is not None else "no zero-stress lateral state"
            return b, note
        prev, y = float(eps), ynew
    return None, ""


def drucker_check(material, strain_range=(-0.9, 1.0), volume_range=(0.1, 2.0), enforce: bool = True,
                  step: float = 0.01) -> StabilityReport:
    """Drucker stability of ``material`` (anything with ``principal_tangent``) in uniaxial, equibiaxial,
    planar (nominal strains in strain_range) and volumetric (J in volume_range) tension and
    compression. Returns a StabilityReport; with enforce=True raises MaterialStabilityError naming each
    failing mode and the first unstable strain."""
    lo, hi = (float(v) for v in strain_range)
    vlo, vhi = (float(v) for v in volume_range)
    if not (-1.0 < lo <= 0.0 <= hi):
        raise MaterialError(f"strain_range {strain_range} must satisfy -1 < lo <= 0 <= hi (nominal strains)")
    if not (0.0 < vlo <= 1.0 <= vhi):
        raise MaterialError(f"volume_range {volume_range} must satisfy 0 < J_lo <= 1 <= J_hi")
    if not hasattr(material, "principal_tangent"):
        raise MaterialError(f"{material!r} has no principal_tangent: the Drucker check applies to solid materials")
    rep = StabilityReport(repr(material), (lo, hi), (vlo, vhi))
    for mode in MODES:
        if mode == "volumetric":
            limits = (("tension", vhi - 1.0), ("compression", vlo - 1.0))
        else:
            limits = (("tension", hi), ("compression", lo))
        for sign, lim in limits:
            v, note = first_unstable(material, mode, lim, step)
            key = f"{mode} {sign}"
            rep.first_unstable[key] = v
            if note:
                rep.notes[key] = note
    if enforce and not rep.ok:
        raise MaterialStabilityError(rep.message())
    return rep
