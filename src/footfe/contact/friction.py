"""Coulomb friction with an elastic-slip (penalty) stick regularisation and a return mapping.

The tangential slip ``g_T`` (mm) of a slave node is measured from its stick anchor, a material
point of the master surface fixed at the start of the increment (the node's last committed
stick point, or its projection at the start of the increment if it was open). Backward-Euler
return mapping on the traction tau (MPa, acting on the slave, in the tangent plane):

    trial  tau* = -k_t g_T                       (k_t the stick slope, MPa/mm)
    stick  |tau*| <= mu p :  tau = tau*
    slip   |tau*| >  mu p :  tau = -mu p g_T / |g_T|

Tangents (per unit area) with respect to g_T and p:

    stick  dtau/dg_T = -k_t I
    slip   dtau/dg_T = -(mu p / |g_T|) (I - s s)  (s = g_T/|g_T|)
           dtau/dp   = -mu s                      (couples normal and tangential: unsymmetric)

acting on dg_T = P d(x_s - x_a) + dP (x_s - x_a), g_T = P(n) (x_s - x_a) with P = I - n n: the
first term at a fixed master normal (symmetric), the second the tangent plane's rotation with the
master facet, dP = -(dn n + n dn) (unsymmetric; footfe.contact.nts builds both).

``tangent="symmetric"`` drops the dtau/dp coupling and the plane's rotation so the system matrix
stays symmetric and CHOLMOD can factorise it; the solution is the same (only the Newton rate
changes: the residual is exact). ``tangent="consistent"`` keeps both (unsymmetric: LU) and is
the derivative of the contact forces (tests/test_contact.py checks it against central
differences). At increment end a slipping node's anchor moves to x_s - (mu p / k_t) s, so the
next increment starts from the elastic slip.

>>> import numpy as np
>>> r = return_map(np.array([[1e-3, 0, 0], [1.0, 0, 0]]), np.array([1.0, 1.0]), 0.5, 100.0)
>>> r.tau[:, 0].round(3).tolist(), r.slip.tolist()
([-0.1, -0.5], [False, True])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from footfe.errors import ModelError


@dataclass(frozen=True)
class Coulomb:
    """Coulomb friction coefficient ``mu`` and stick slope ``stick_slope`` (MPa/mm; None = the
    pair's automatic penalty stiffness, i.e. elastic slip ~ mu p L / (10 E)). ``tangent``:
    'symmetric' (default) or 'consistent'."""

    mu: float
    stick_slope: float | None = None
    tangent: str = "symmetric"

    def __post_init__(self):
        if not (np.isfinite(self.mu) and self.mu >= 0):
            raise ModelError(f"friction coefficient mu must be >= 0, got {self.mu}")
        if self.stick_slope is not None and not self.stick_slope > 0:
            raise ModelError(f"stick slope (CalculiX *FRICTION 2nd value) must be > 0 MPa/mm, got {self.stick_slope}")
        if self.tangent not in ("symmetric", "consistent"):
            raise ModelError(f"friction tangent must be 'symmetric' or 'consistent', got {self.tangent!r}")


@dataclass
class ReturnMap:
    tau: np.ndarray  # (n, 3) traction on the slave (MPa)
    slip: np.ndarray  # (n,) bool
    D: np.ndarray  # (n, 3, 3) dtau/dg_T
    dtau_dp: np.ndarray  # (n, 3)


def return_map(gT: np.ndarray, p: np.ndarray, mu: float, kt) -> ReturnMap:
    """Vectorised Coulomb return mapping of tangential slips ``gT`` (n, 3); ``kt`` scalar or (n,)."""
    kt = np.broadcast_to(np.asarray(kt, float), p.shape)
    trial = -kt[:, None] * gT
    nt = np.linalg.norm(trial, axis=1)
    limit = mu * np.maximum(p, 0.0)
    slip = nt > limit * (1 + 1e-12)
    ng = np.linalg.norm(gT, axis=1)
    s = np.where(ng[:, None] > 0, gT / np.where(ng > 0, ng, 1.0)[:, None], 0.0)
    tau = np.where(slip[:, None], -limit[:, None] * s, trial)
    ratio = np.where(slip, limit / np.where(ng > 0, ng, 1.0), kt)
    D = -ratio[:, None, None] * np.eye(3)[None]
    D[slip] += ratio[slip, None, None] * np.einsum("ni,nj->nij", s[slip], s[slip])
    dtau_dp = np.where(slip[:, None], -mu * s, 0.0)
    return ReturnMap(tau, slip, D, dtau_dp)
