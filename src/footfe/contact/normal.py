"""Normal contact laws (pressure-overclosure relations) behind one interface.

Every law maps the overclosure ``h`` (mm; h > 0 = penetration, h < 0 = clearance, h = -COPEN)
at each slave node to a contact pressure ``p`` (MPa, >= 0, CPRESS) and its slope ``dp/dh``
(MPa/mm). ``reach(t_c)`` is the largest clearance (mm) at which a law can carry pressure (0 for
hard and linear contact): the contact search looks that far.

Laws (ABAQUS *SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=...):

* :class:`Hard` (HARD): penalty p = k h for h > 0 with an automatic, unit-independent stiffness
  k = scale * E / L (E the Young's modulus of the softer underlying element, L its size; ABAQUS
  uses scale = 10), or a given ``stiffness``; optionally augmented Lagrangian (Uzawa updates of a
  pressure multiplier until the penetration is below ``penetration_tol`` * L).
* :class:`Linear` (LINEAR): softened contact p = k h for h > 0, k in MPa/mm.
* :class:`Tabular` (TABULAR): piecewise linear p(h) through (pressure, overclosure) points, the
  first at p = 0 (possibly at a clearance, h < 0), extrapolated with the last slope.
* :class:`Exponential` (EXPONENTIAL): ABAQUS's exponential law: p = 0 for clearance >= c0,
  p = p0 / (e - 1) * (h / c0 + 1) * (exp(h / c0 + 1) - 1) otherwise (p0 at zero clearance).
* :class:`ElasticFoundation`: cartilage as an elastic layer of thickness t_c and modulus E_c,
  p = E_c / t_c * (t_c - d) for a gap d < t_c (d = -h), i.e. a linear law that starts carrying
  load at the clearance t_c. t_c defaults to each slave node's initial gap (clipped to
  [t_min, t_max]), so a joint carries load from its initial gap. E_c = 1.01 MPa (thesis, 1st MTP).

>>> import numpy as np
>>> p, dp = ElasticFoundation().pressure(np.array([-0.5, 0.0, -2.0]), np.array([1.0, 1.0, 1.0]))
>>> p.round(4).tolist(), dp.round(4).tolist()
([0.505, 1.01, 0.0], [1.01, 1.01, 0.0])
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from footfe.errors import ModelError


class NormalLaw:
    """Interface: ``pressure(h, t_c) -> (p, dp_dh)`` arrays; ``reach(t_c)`` (mm)."""

    #: ABAQUS PRESSURE-OVERCLOSURE name
    keyword = ""

    def pressure(self, h: np.ndarray, t_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        raise NotImplementedError

    def reach(self, t_c: np.ndarray) -> np.ndarray:
        return np.zeros_like(np.asarray(t_c, float))

    def uses_thickness(self) -> bool:
        return False


@dataclass(frozen=True)
class Hard(NormalLaw):
    """Hard contact by penalty. ``stiffness`` (MPa/mm) or None for automatic k = scale * E / L per
    slave node. ``augmented``: Uzawa augmentation until max penetration <= penetration_tol * L."""

    stiffness: float | None = None
    scale: float = 10.0
    augmented: bool = False
    penetration_tol: float = 1e-3
    max_augmentations: int = 10
    keyword = "HARD"

    def __post_init__(self):
        if self.stiffness is not None and not self.stiffness > 0:
            raise ModelError(f"hard contact: penalty stiffness must be > 0 MPa/mm, got {self.stiffness}")
        if not self.scale > 0:
            raise ModelError(f"hard contact: penalty scale must be > 0, got {self.scale}")

    def pressure(self, h, t_c, k=None, lam=None):
        k = self.stiffness if k is None else k
        q = k * h if lam is None else lam + k * h
        closed = q > 0
        return np.where(closed, q, 0.0), np.where(closed | (h >= 0), k, 0.0) * np.ones_like(h)

    def multiplier(self, h, t_c, lam, k=None):
        """Uzawa update: the new multiplier is the current pressure, lam + k h (>= 0)."""
        return self.pressure(h, t_c, k=k, lam=lam)[0]

    def excess(self, h, L):
        """Penetration past the tolerance, as a multiple of it (> 1: augment again)."""
        return np.maximum(h, 0.0) / (self.penetration_tol * L)


@dataclass(frozen=True)
class Linear(NormalLaw):
    """Softened linear contact p = k * h for h > 0 (k in MPa/mm)."""

    stiffness: float
    keyword = "LINEAR"

    def __post_init__(self):
        if not self.stiffness > 0:
            raise ModelError(f"linear pressure-overclosure: slope must be > 0 MPa/mm, got {self.stiffness}")

    def pressure(self, h, t_c):
        closed = h >= 0
        return np.where(closed, self.stiffness * h, 0.0), np.where(closed, self.stiffness, 0.0)


@dataclass(frozen=True)
class Tabular(NormalLaw):
    """Piecewise linear through (pressure MPa, overclosure mm) points, overclosure increasing."""

    pressures: tuple
    overclosures: tuple
    keyword = "TABULAR"

    def __post_init__(self):
        p = np.asarray(self.pressures, float)
        h = np.asarray(self.overclosures, float)
        if p.ndim != 1 or len(p) < 2 or len(p) != len(h):
            raise ModelError("tabular pressure-overclosure needs at least two (pressure, overclosure) points")
        if np.any(np.diff(h) <= 0) or np.any(np.diff(p) < 0) or p[0] != 0.0 or np.any(p < 0):
            raise ModelError(
                "tabular pressure-overclosure: the first point must have pressure 0, overclosures must increase "
                f"and pressures must not decrease; got pressures {p.tolist()} at overclosures {h.tolist()}"
            )

    def pressure(self, h, t_c):
        p_tab = np.asarray(self.pressures, float)
        h_tab = np.asarray(self.overclosures, float)
        slopes = np.diff(p_tab) / np.diff(h_tab)
        seg = np.clip(np.searchsorted(h_tab, h, side="right") - 1, 0, len(slopes) - 1)
        p = p_tab[seg] + slopes[seg] * (h - h_tab[seg])
        closed = h >= h_tab[0]
        return np.where(closed, np.maximum(p, 0.0), 0.0), np.where(closed, slopes[seg], 0.0)

    def reach(self, t_c):
        return np.full_like(np.asarray(t_c, float), max(-float(self.overclosures[0]), 0.0))


@dataclass(frozen=True)
class Exponential(NormalLaw):
    """ABAQUS exponential law: zero pressure at clearance c0 (mm), p0 (MPa) at contact."""

    c0: float
    p0: float
    keyword = "EXPONENTIAL"

    def __post_init__(self):
        if not (self.c0 > 0 and self.p0 > 0):
            raise ModelError(f"exponential pressure-overclosure needs c0 > 0 mm and p0 > 0 MPa, got {self.c0}, {self.p0}")

    def pressure(self, h, t_c):
        s = h / self.c0 + 1.0
        closed = s > 0
        e = np.exp(np.minimum(s, 50.0))
        c = self.p0 / (np.e - 1.0)
        p = c * s * (e - 1.0)
        dp = c * (e - 1.0 + s * e) / self.c0
        return np.where(closed, p, 0.0), np.where(closed, dp, 0.0)

    def reach(self, t_c):
        return np.full_like(np.asarray(t_c, float), self.c0)


@dataclass(frozen=True)
class ElasticFoundation(NormalLaw):
    """Cartilage layer: p = E_c / t_c * (t_c - d) for gap d < t_c (MPa). ``thickness`` t_c (mm) or
    None for each node's initial gap clipped to [t_min, t_max] mm."""

    modulus: float = 1.01
    thickness: float | None = None
    t_min: float = 0.05
    t_max: float = 5.0
    #: slope (MPa/mm) added once the layer is squeezed through (bone on bone, h > 0); None = none.
    #: Without it a joint under kN loads closes by millimetres and the bones interpenetrate.
    stop_stiffness: float | None = None
    #: width w (mm) over which each kink (layer touched, layer squeezed through) is rounded into a
    #: parabola, so the slope rises continuously from 0 to k: p = k (c + w/2)^2 / (2 w) for
    #: |c| < w / 2, c the compression, and the exact law outside. 0 = the exact piecewise-linear law.
    #: A joint starts with every node exactly at the first kink (t_c = its initial gap), and nodes
    #: hopping across it change the tangent by k between Newton iterations; rounded, Newton sees a
    #: C1 law. The price: at its initial gap a node carries k w / 8 (0.01 MPa for w = 0.1 mm, 1.2 mm
    #: joint) with half the slope, instead of zero.
    smoothing: float = 0.0
    #: rounding width (mm) of the stop's kink only (None = ``smoothing``): the stop is ~100x stiffer
    #: than the layer, so the same width gives it 100x the curvature
    stop_smoothing: float | None = None
    #: augmented Lagrangian on the stop: a per-point multiplier lam (MPa) shifts the stop's kink to
    #: h = -lam / k, p_stop = k ramp(h + lam / k), and is updated to the stop's pressure (Uzawa) at
    #: a converged iterate whose bone-on-bone penetration exceeds ``penetration_tol`` (mm), at most
    #: ``max_augmentations`` times an increment; the multipliers carry over to the next increment.
    #: A penalty alone needs k ~ p / tol: 2.2 GPa on a rim row at 0.2 mm with k = 10000 MPa/mm.
    augmented: bool = False
    penetration_tol: float = 0.1
    max_augmentations: int = 1
    keyword = "FOUNDATION"

    def __post_init__(self):
        if not self.modulus > 0:
            raise ModelError(f"elastic foundation: modulus E_c must be > 0 MPa, got {self.modulus}")
        if self.thickness is not None and not self.thickness > 0:
            raise ModelError(f"elastic foundation: thickness t_c must be > 0 mm, got {self.thickness}")
        if self.stop_stiffness is not None and not self.stop_stiffness > 0:
            raise ModelError(f"elastic foundation: stop stiffness must be > 0 MPa/mm, got {self.stop_stiffness}")
        if not self.smoothing >= 0 or not (self.stop_smoothing is None or self.stop_smoothing >= 0):
            raise ModelError(f"elastic foundation: smoothing widths must be >= 0 mm, got {self.smoothing}, {self.stop_smoothing}")
        if not 0 < self.t_min <= self.t_max:
            raise ModelError(f"elastic foundation: need 0 < t_min <= t_max, got {self.t_min}, {self.t_max}")
        if self.augmented and not self.stop_stiffness:
            raise ModelError("elastic foundation: augmentation acts on the bone stop; give stop_stiffness (MPa/mm) or augmented=False")
        if not self.penetration_tol > 0 or self.max_augmentations < 0:
            raise ModelError(f"elastic foundation: need penetration_tol > 0 mm and max_augmentations >= 0, got "
                             f"{self.penetration_tol}, {self.max_augmentations}")

    def thicknesses(self, initial_gap: np.ndarray) -> np.ndarray:
        if self.thickness is not None:
            return np.full(len(initial_gap), float(self.thickness))
        return np.clip(initial_gap, self.t_min, self.t_max)

    def pressure(self, h, t_c, lam=None):
        h = np.asarray(h, float)
        k = self.modulus / np.asarray(t_c, float)
        if self.smoothing > 0:
            p, dp = _rounded_ramp(t_c + h, k, self.smoothing)
        else:
            closed = h >= -t_c  # touching the layer counts as closed (stiffness present at zero pressure)
            p, dp = np.where(closed, k * (t_c + h), 0.0), np.where(closed, k, 0.0)
        if self.stop_stiffness:
            ps, dps = self._stop(h if lam is None else h + lam / self.stop_stiffness)
            p, dp = p + ps, dp + dps
        return p, dp

    def _stop(self, c):
        ws = self.smoothing if self.stop_smoothing is None else self.stop_smoothing
        if ws > 0:
            return _rounded_ramp(c, self.stop_stiffness, ws)
        through = c > 0
        return np.where(through, self.stop_stiffness * c, 0.0), np.where(through, self.stop_stiffness, 0.0)

    def multiplier(self, h, t_c, lam, k=None):
        """Uzawa update: the new multiplier is the stop's current pressure (the layer's is not
        augmented: it is a constitutive law, not a constraint)."""
        return self._stop(np.asarray(h, float) + lam / self.stop_stiffness)[0]

    def excess(self, h, L):
        """Bone-on-bone penetration past the tolerance (mm), as a multiple of it."""
        return np.maximum(h, 0.0) / self.penetration_tol

    def reach(self, t_c):
        return np.asarray(t_c, float) + 0.5 * self.smoothing  # the rounding carries pressure from t_c + w/2

    def uses_thickness(self) -> bool:
        return True


def _rounded_ramp(c, k, w):
    """k * max(c, 0) with its kink rounded over |c| < w / 2: value and slope (C1, exact outside)."""
    c = np.asarray(c, float)
    k = np.broadcast_to(k, c.shape)
    inner = np.abs(c) < 0.5 * w
    q = c + 0.5 * w
    p = np.where(c >= 0.5 * w, k * c, np.where(inner, k * q * q / (2.0 * w), 0.0))
    dp = np.where(c >= 0.5 * w, k, np.where(inner, k * q / w, 0.0))
    return p, dp


LAWS = {"HARD": Hard, "LINEAR": Linear, "TABULAR": Tabular, "EXPONENTIAL": Exponential, "FOUNDATION": ElasticFoundation}
