"""Independent closed forms for verification: homogeneous states of the materials in footfe.materials,
written directly in principal stretches (scalar code, scipy.optimize.brentq for the free stretch).
This module reads the material parameters only; it never calls the tensor kernel of footfe.materials.

Boundary-value problems they are exact for (unit cube, homogeneous deformation):

* uniaxial: stretch lam along 1, lateral faces traction free (lambda2 = lambda3 = t with zero lateral
  nominal stress); nominal stress P1 = dW/dlambda1 = reaction force / undeformed area.
* simple shear: every node prescribed, x = X + gamma * Y (J = 1, principal stretches
  l1 = gamma/2 + sqrt(1 + gamma^2/4), l2 = 1/l1, l3 = 1, Eulerian principal axes at
  tan(2 theta) = 2/gamma). For compressible Ogden with alpha = 2 (neo-Hookean, mu = mu1):
  sigma12 = mu gamma, sigma11 = 2/3 mu gamma^2, sigma22 = sigma33 = -mu gamma^2/3 (the volumetric
  term vanishes at J = 1); PK1: P12 = mu gamma, P21 = mu gamma (1 + gamma^2/3), P11 = P22 = -mu gamma^2/3.

>>> from footfe.materials.hyperfoam import plastazote
>>> round(-uniaxial_nominal_stress(plastazote(), 0.95), 4), round(-uniaxial_nominal_stress(plastazote(), 0.5), 4)
(0.0319, 0.1424)
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from footfe.errors import MaterialError


# ------------------------------------------------------------------------------ principal nominal stress
def ogden_nominal(mu, alpha, D, l1: float, l2: float, l3: float, volumetric: str = "abaqus") -> tuple[float, float, float]:
    """Principal nominal (PK1) stresses dW/dlambda_a (MPa) of the ABAQUS compressible Ogden energy
    sum 2mu/alpha^2 (lb1^a + lb2^a + lb3^a - 3) + sum (J-1)^(2k)/D_k at principal stretches l1, l2, l3;
    ``volumetric="febio"``: the volumetric part is K/2 ((J^2-1)/2 - ln J), K = 2/D1, so U' = K/2 (J - 1/J)."""
    lam = (l1, l2, l3)
    J = l1 * l2 * l3
    if volumetric == "febio":
        dU = (1.0 / D[0]) * (J - 1.0 / J)
    else:
        dU = sum(2 * k * (J - 1.0) ** (2 * k - 1) / Dk for k, Dk in enumerate(D, start=1) if Dk != 0.0)
    out = []
    for a in range(3):
        dev = 0.0
        for m, al in zip(mu, alpha):
            lb = [J ** (-1.0 / 3.0) * x for x in lam]
            s = sum(x ** al for x in lb)
            dev += 2.0 * m / al * (lb[a] ** al - s / 3.0) / lam[a]
        out.append(dev + dU * J / lam[a])
    return tuple(out)


def hyperfoam_nominal(mu, alpha, nu, l1: float, l2: float, l3: float) -> tuple[float, float, float]:
    """Principal nominal stresses dW/dlambda_a (MPa) of the ABAQUS hyperfoam energy
    sum 2mu/alpha^2 (l1^a + l2^a + l3^a - 3 + (J^(-a b) - 1)/b), b = nu/(1-2nu)."""
    lam = (l1, l2, l3)
    J = l1 * l2 * l3
    out = []
    for a in range(3):
        p = 0.0
        for m, al, v in zip(mu, alpha, nu):
            b = v / (1.0 - 2.0 * v)
            p += 2.0 * m / al * (lam[a] ** al - J ** (-al * b)) / lam[a]
        out.append(p)
    return tuple(out)


def svk_nominal(E: float, nu: float, l1: float, l2: float, l3: float) -> tuple[float, float, float]:
    """Principal nominal stresses lambda_a S_a of St Venant-Kirchhoff, S_a = lam tr(E) + 2 mu E_a."""
    la = E * nu / ((1 + nu) * (1 - 2 * nu))
    G = E / (2 * (1 + nu))
    Eg = [(x * x - 1.0) / 2.0 for x in (l1, l2, l3)]
    tr = sum(Eg)
    return tuple(x * (la * tr + 2 * G * e) for x, e in zip((l1, l2, l3), Eg))


def neo_hookean_nominal(E: float, nu: float, l1: float, l2: float, l3: float) -> tuple[float, float, float]:
    """Principal nominal stresses tau_a / lambda_a of the compressible neo-Hookean law (Bonet & Wood),
    Kirchhoff tau_a = mu (lambda_a^2 - 1) + lam ln J."""
    la = E * nu / ((1 + nu) * (1 - 2 * nu))
    G = E / (2 * (1 + nu))
    lnJ = math.log(l1 * l2 * l3)
    return tuple((G * (x * x - 1.0) + la * lnJ) / x for x in (l1, l2, l3))


def principal_nominal(material, l1: float, l2: float, l3: float) -> tuple[float, float, float]:
    """Principal nominal stresses of any footfe solid material (read from its parameters)."""
    name = type(material).__name__
    if name == "Ogden":
        return ogden_nominal(material.mu, material.alpha, material.D, l1, l2, l3, material.volumetric)
    if name == "Hyperfoam":
        return hyperfoam_nominal(material.mu, material.alpha, material.nu, l1, l2, l3)
    if name == "LinearElastic":
        return svk_nominal(material.E, material.nu, l1, l2, l3)
    if name == "NeoHookean":
        return neo_hookean_nominal(material.E, material.nu, l1, l2, l3)
    raise MaterialError(f"no closed form for {name}; supported: Ogden, Hyperfoam, LinearElastic, NeoHookean")


# ------------------------------------------------------------------------------ uniaxial stress
def uniaxial_lateral_stretch(material, lam: float) -> float:
    """Lateral stretch t of uniaxial stress at axial stretch lam: P2(lam, t, t) = 0 (brentq)."""

    def f(t):
        return principal_nominal(material, lam, t, t)[1]

    if lam == 1.0:
        return 1.0
    # in compression the lateral faces expand (t > 1) unless the material is auxetic; search both ways
    f1 = f(1.0)
    for direction in ((1.25, 0.8) if lam < 1.0 else (0.8, 1.25)):
        a, fa = 1.0, f1
        for _ in range(60):
            b = a * direction
            fb = f(b)
            if np.isfinite(fb) and fa * fb <= 0.0:
                lo, hi = (a, b) if a < b else (b, a)
                return brentq(f, lo, hi, xtol=1e-15, rtol=1e-15, maxiter=200)
            if not np.isfinite(fb):
                break
            a, fa = b, fb
    raise MaterialError(f"no traction-free lateral stretch found for uniaxial stretch {lam} of {material!r}")


def uniaxial_nominal_stress(material, lam: float) -> float:
    """Nominal (engineering) stress P1 = force / undeformed area (MPa) in uniaxial stress at stretch lam."""
    t = uniaxial_lateral_stretch(material, float(lam))
    return float(principal_nominal(material, float(lam), t, t)[0])


def uniaxial_curve(material, stretches) -> np.ndarray:
    """Nominal stress (MPa) at each stretch (scalar solves, a reference, not fast)."""
    return np.array([uniaxial_nominal_stress(material, float(x)) for x in np.atleast_1d(stretches)])


# ------------------------------------------------------------------------------ simple shear
def simple_shear_stretches(gamma: float) -> tuple[float, float, float, float]:
    """(l1, l2, l3, theta): principal stretches of x = X + gamma Y and the angle of the first Eulerian
    principal axis from e1 (tan 2 theta = 2 / gamma)."""
    l1 = gamma / 2.0 + math.sqrt(1.0 + gamma * gamma / 4.0)
    return l1, 1.0 / l1, 1.0, 0.5 * math.atan2(2.0, gamma)


def simple_shear_cauchy(material, gamma: float) -> dict[str, float]:
    """Cauchy stress (MPa) of homogeneous simple shear x = X + gamma Y (all displacements prescribed):
    keys s11, s22, s33, s12 (s13 = s23 = 0). J = 1, so sigma_a = lambda_a dW/dlambda_a."""
    l1, l2, l3, th = simple_shear_stretches(float(gamma))
    P = principal_nominal(material, l1, l2, l3)
    s1, s2, s3 = P[0] * l1, P[1] * l2, P[2] * l3
    c, s = math.cos(th), math.sin(th)
    return {"s11": s1 * c * c + s2 * s * s, "s22": s1 * s * s + s2 * c * c, "s33": s3, "s12": (s1 - s2) * s * c}


def simple_shear_pk1(material, gamma: float) -> dict[str, float]:
    """First Piola-Kirchhoff stress P = sigma F^-T (J = 1) of simple shear: keys P11, P12, P21, P22, P33."""
    g = float(gamma)
    s = simple_shear_cauchy(material, g)
    return {"P11": s["s11"] - g * s["s12"], "P12": s["s12"], "P21": s["s12"] - g * s["s22"],
            "P22": s["s22"], "P33": s["s33"]}


def simple_shear_neo_hookean(mu: float, gamma: float) -> dict[str, float]:
    """Ogden alpha = 2 (any D) in simple shear: sigma12 = mu g, sigma11 = 2/3 mu g^2,
    sigma22 = sigma33 = -mu g^2 / 3 (MPa)."""
    return {"s11": 2.0 / 3.0 * mu * gamma ** 2, "s22": -mu * gamma ** 2 / 3.0, "s33": -mu * gamma ** 2 / 3.0,
            "s12": mu * gamma}
