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

``rounding`` delta > 0 rounds the stick/slip kink: with t = |tau*| and L = mu p, the traction's
magnitude is t below L - w/2, L above L + w/2 and t - (t - L + w/2)^2 / (2 w) between (w = delta L),
so its slope in the slip direction falls continuously from k_t to 0 and the return map is C1:
Newton's tangent no longer jumps by k_t in the slip direction as a point crosses the kink
(measured on the push-off with the consistent tangent: a 700 N increment from 4.7 kN in 6
iterations instead of 7; the period-2 swing of the toes seen there with the symmetric tangent is
that tangent's, and rounding alone does not remove it). The traction differs from the sharp law
by at most w / 8 (at t = L); a slipping point's anchor then moves to the elastic slip
(L + w/2) / k_t, where the rounded law gives exactly L, so an increment starts where the last
one ended.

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
    #: width of the rounded stick/slip transition, a fraction of mu p (see the module docstring); 0: sharp
    rounding: float = 0.0

    def __post_init__(self):
        if not (np.isfinite(self.mu) and self.mu >= 0):
            raise ModelError(f"friction coefficient mu must be >= 0, got {self.mu}")
        if not 0 <= self.rounding < 1:
            raise ModelError(f"friction rounding (a fraction of mu p) must be in [0, 1), got {self.rounding}")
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


def return_map(gT: np.ndarray, p: np.ndarray, mu: float, kt, rounding: float = 0.0) -> ReturnMap:
    """Vectorised Coulomb return mapping of tangential slips ``gT`` (n, 3); ``kt`` scalar or (n,);
    ``rounding``: the stick/slip kink's rounding width, a fraction of mu p (0: sharp).

    >>> import numpy as np
    >>> g = np.array([[0.7, 0, 0], [1.0, 0, 0], [1.3, 0, 0]])  # trial tractions 0.7, 1.0, 1.3 MPa
    >>> r = return_map(g, np.ones(3), 1.0, 1.0, rounding=0.4)  # L = 1 MPa, rounded over 0.8-1.2
    >>> (-r.tau[:, 0]).round(4).tolist(), r.slip.tolist()  # 1 - 0.4 / 8 at the kink
    ([0.7, 0.95, 1.0], [False, False, True])
    """
    kt = np.broadcast_to(np.asarray(kt, float), p.shape)
    trial = -kt[:, None] * gT
    nt = np.linalg.norm(trial, axis=1)
    limit = mu * np.maximum(p, 0.0)
    w = rounding * limit
    ng = np.linalg.norm(gT, axis=1)
    s = np.where(ng[:, None] > 0, gT / np.where(ng > 0, ng, 1.0)[:, None], 0.0)
    slip = nt > (limit + 0.5 * w) * (1 + 1e-12)
    band = ~slip & (w > 0) & (nt > limit - 0.5 * w)
    # traction magnitude tm(t, L), its slopes dtm/dt and dtm/dL (stick: t, 1, 0; slip: L, 0, 1)
    tm = np.where(slip, limit, nt)
    dt_ = np.where(slip, 0.0, 1.0)
    dL = np.where(slip, 1.0, 0.0)
    if band.any():
        b = np.flatnonzero(band)
        wb, c = w[b], nt[b] - limit[b] + 0.5 * w[b]  # c in (0, w)
        tm[b] = nt[b] - c * c / (2.0 * wb)
        dt_[b] = 1.0 - c / wb
        # w = rounding L: d/dL of -c^2 / (2 rounding L), c = t - L (1 - rounding / 2)
        dL[b] = c * (1.0 - 0.5 * rounding) / wb + c * c / (2.0 * wb * limit[b])
    tau = np.where(slip[:, None] | band[:, None], -tm[:, None] * s, trial)
    # dtau/dg_T = -k_t dtm/dt s s - (tm / |g|) (I - s s)  (stick: -k_t I)
    ratio = np.where(slip | band, tm / np.where(ng > 0, ng, 1.0), kt)
    D = -ratio[:, None, None] * np.eye(3)[None]
    soft = slip | band
    D[soft] += (ratio[soft] - kt[soft] * dt_[soft])[:, None, None] * np.einsum("ni,nj->nij", s[soft], s[soft])
    dtau_dp = -mu * dL[:, None] * s
    return ReturnMap(tau, slip, D, dtau_dp)
