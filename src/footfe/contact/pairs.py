"""Contact pair definitions (plain data, as in ABAQUS *CONTACT PAIR / *SURFACE INTERACTION).

A pair names a slave surface (node set or element faces, ``Model.surfaces``) and a master: an
element-face surface of a deformable body or a rigid analytical plane. Units mm, N, MPa.

>>> from footfe.contact.normal import Linear
>>> pair = ContactPair("pad", "SKIN", "PAD_TOP", Interaction("I", Linear(10.0), Coulomb(0.5)))
>>> pair.interaction.friction.mu
0.5
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from footfe.contact.friction import Coulomb
from footfe.contact.normal import Hard, NormalLaw
from footfe.errors import ModelError

__all__ = ["ContactPair", "Interaction", "RigidPlane", "Coulomb"]


@dataclass(frozen=True)
class RigidPlane:
    """Fixed rigid analytical plane through ``point`` (mm) with unit ``normal`` pointing towards
    the slave side (the half-space the slave nodes may occupy)."""

    point: tuple = (0.0, 0.0, 0.0)
    normal: tuple = (0.0, 0.0, 1.0)
    name: str = "RIGID_PLANE"

    def __post_init__(self):
        n = np.asarray(self.normal, float)
        if n.shape != (3,) or not np.linalg.norm(n) > 0:
            raise ModelError(f"rigid plane {self.name!r}: normal must be a non-zero 3-vector, got {self.normal}")
        object.__setattr__(self, "normal", tuple((n / np.linalg.norm(n)).tolist()))
        object.__setattr__(self, "point", tuple(np.asarray(self.point, float).reshape(3).tolist()))


@dataclass(frozen=True)
class Interaction:
    """*SURFACE INTERACTION: a normal law and optional Coulomb friction (None = frictionless)."""

    name: str = "INTERACTION"
    normal: NormalLaw = field(default_factory=Hard)
    friction: Coulomb | None = None

    def __post_init__(self):
        if not isinstance(self.normal, NormalLaw):
            raise ModelError(f"interaction {self.name!r}: normal must be a footfe.contact.normal law, got {self.normal!r}")
        if self.friction is not None and not isinstance(self.friction, Coulomb):
            raise ModelError(f"interaction {self.name!r}: friction must be Coulomb(mu, ...) or None")

    @property
    def mu(self) -> float:
        return 0.0 if self.friction is None else float(self.friction.mu)


@dataclass(frozen=True, eq=False)
class ContactPair:
    """Node-to-surface contact of ``slave`` (surface name) against ``master`` (surface name or
    RigidPlane). ``small_sliding``: the projection is computed once on the undeformed
    configuration (finite sliding re-projects every iteration). ``adjust`` (mm, ABAQUS ADJUST=):
    slave nodes whose initial gap is below it are moved, strain-free, onto the master (their
    initial overclosure or clearance is offset); None leaves initial overclosures to be resolved
    in the first increment (reported).
    ``formulation``: 'NODE TO SURFACE' (contact at the slave nodes) or 'SURFACE TO SURFACE'
    (contact at ``integration_points`` quadrature points of each slave facet, on
    ``integration_subdivisions``**2 sub-triangles; passes the contact patch test).
    ``renew_each_increment`` (small sliding only): the slave points' master facets are found again
    on the converged state at the start of every increment and then held through its Newton
    iterations. Held from the start instead, a slave point that has slid along a curved master
    keeps its first facet's normal, which no longer points at the centre of curvature: a joint
    turned by theta then resists with a moment ~ F r sin(theta) that a frictionless congruent
    joint cannot carry. Renewing only between increments keeps each Newton solve smooth (no
    facet-edge switching in the iterations).
    ``two_pass``: balanced two-pass contact (ABAQUS's balanced master-slave weighting): the pair is
    enforced both ways round, each surface's contact points carrying half their weight, so a
    convex master rim cannot sink into the slave between its nodes unseen (node-to-surface keeps
    only the slave's nodes out of the master). Both passes' nodal fields report as the pair's.
    Needs a deformable element-face master."""

    name: str
    slave: str
    master: str | RigidPlane
    interaction: Interaction = field(default_factory=Interaction)
    small_sliding: bool = False
    adjust: float | None = None
    renew_each_increment: bool = False
    formulation: str = "NODE TO SURFACE"
    search_candidates: int = 8
    integration_points: int = 7
    integration_subdivisions: int = 1
    two_pass: bool = False

    def __post_init__(self):
        if not isinstance(self.interaction, Interaction):
            raise ModelError(f"contact pair {self.name!r}: interaction must be an Interaction")
        if self.formulation.upper().replace("-", " ") not in ("NODE TO SURFACE", "SURFACE TO SURFACE"):
            raise ModelError(f"contact pair {self.name!r}: formulation must be 'NODE TO SURFACE' or 'SURFACE TO SURFACE', got {self.formulation!r}")
        if self.adjust is not None and not self.adjust >= 0:
            raise ModelError(f"contact pair {self.name!r}: ADJUST must be >= 0 mm, got {self.adjust}")
        if self.two_pass and isinstance(self.master, RigidPlane):
            raise ModelError(f"contact pair {self.name!r}: two-pass contact needs a deformable master surface, not a rigid plane")
        if isinstance(self.master, str) and self.master.upper() == str(self.slave).upper():
            raise ModelError(f"contact pair {self.name!r}: slave and master are the same surface {self.slave!r}; self-contact is not supported")
