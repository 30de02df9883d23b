"""Contact mechanics: node-to-surface contact pairs with pluggable normal laws and Coulomb friction.

``Model.contact_pairs`` holds :class:`ContactPair` definitions; ``footfe.solver.newton.solve``
calls :func:`contributions_for` to turn them into Newton contributions (one
:class:`~footfe.contact.nts.NodeToSurface` per pair, or a :class:`~footfe.contact.nts.TwoPass` of
two for a ``two_pass`` pair). After a solve, :func:`last_contributions`
returns the contributions the last solve of a model used, whose ``state`` holds the converged
contact fields (CPRESS, CSHEAR1/2, COPEN, CSTATUS) per slave node; see footfe.results.contact.
"""

from __future__ import annotations

import weakref

from footfe.contact.friction import Coulomb
from footfe.contact.normal import ElasticFoundation, Exponential, Hard, Linear, NormalLaw, Tabular
from footfe.contact.pairs import ContactPair, Interaction, RigidPlane
from footfe.errors import ModelError

__all__ = ["ContactPair", "Interaction", "RigidPlane", "Coulomb", "Hard", "Linear", "Tabular", "Exponential",
           "ElasticFoundation", "NormalLaw", "contributions_for", "last_contributions"]

_LAST: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def contributions_for(model) -> list:
    """One contribution per ``model.contact_pairs`` entry (validated here): a NodeToSurface, or a
    TwoPass for a ``two_pass`` pair."""
    from footfe.contact.nts import NodeToSurface, TwoPass

    names = [getattr(p, "name", None) for p in model.contact_pairs]
    if len(set(names)) != len(names):
        raise ModelError(f"contact pair names must be unique, got {names}")
    out = []
    for p in model.contact_pairs:
        if not isinstance(p, ContactPair):
            raise ModelError(f"Model.contact_pairs must hold footfe.contact.ContactPair objects, got {type(p).__name__}")
        out.append(TwoPass(model, p) if p.two_pass else NodeToSurface(model, p))
    _LAST[model] = out
    return out


def last_contributions(model) -> list:
    """The contributions of the last ``contributions_for(model)`` call (empty if none)."""
    return _LAST.get(model, [])
