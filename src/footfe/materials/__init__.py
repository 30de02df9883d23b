"""Material laws. Solid materials take stacked right Cauchy-Green tensors C (n,3,3) and return
energy W (n,), second Piola-Kirchhoff stress S (n,6) and tangent D (n,6,6), Voigt order
[11, 22, 33, 12, 13, 23], engineering shear strains, MPa. Truss materials give axial force laws.

``MATERIALS`` maps ABAQUS material keywords to classes (each has ``from_abaqus``);
``material_from_dict`` builds one from a config dict.

>>> m = material_from_dict({"type": "ogden", "mu": [0.0375], "alpha": [5.5], "nu": 0.475})
>>> m.abaqus_keyword()[0]
'*HYPERELASTIC, OGDEN, N=1'
"""

from __future__ import annotations

import difflib

from ..errors import MaterialError
from .elastic import LinearElastic, NeoHookean
from .hyperfoam import PLASTAZOTE, Hyperfoam, plastazote
from .ogden import Ogden, plantar_tissue
from .stability import StabilityReport, drucker_check
from .truss import TrussElastic

__all__ = [
    "MATERIALS", "LinearElastic", "NeoHookean", "Ogden", "Hyperfoam", "TrussElastic", "PLASTAZOTE", "plastazote",
    "plantar_tissue", "material_from_dict", "drucker_check", "StabilityReport",
]

#: ABAQUS keyword (ELASTIC, HYPERELASTIC OGDEN -> "OGDEN", HYPERFOAM) -> solid material class
MATERIALS = {"ELASTIC": LinearElastic, "OGDEN": Ogden, "HYPERFOAM": Hyperfoam}

# type -> (required keys, optional keys); exactly one of each tuple in "one_of" must be given
_SCHEMA = {
    "elastic": {"required": ("E", "nu"), "one_of": ()},
    "neo_hookean": {"required": ("E", "nu"), "one_of": ()},
    "ogden": {"required": ("mu", "alpha"), "one_of": (("D", "nu"),), "optional": ("volumetric",)},
    "hyperfoam": {"required": ("mu", "alpha"), "one_of": (("nu", "beta"),)},
    "truss": {"required": ("E",), "one_of": (), "optional": ("nu", "no_compression", "slack_ratio")},
}


def _suggest(word: str, choices) -> str:
    choices = list(choices)
    lower = {str(c).lower(): c for c in choices}
    close = difflib.get_close_matches(str(word).lower(), list(lower), n=1, cutoff=0.5)
    return f" (did you mean {lower[close[0]]!r}?)" if close else ""


def material_from_dict(d: dict):
    """Build a material from a config dict, e.g.

    {"type": "elastic", "E": 7300, "nu": 0.3}                            (St Venant-Kirchhoff)
    {"type": "neo_hookean", "E": 7300, "nu": 0.3}                        (compressible neo-Hookean, Hooke's moduli)
    {"type": "ogden", "mu": [0.0375], "alpha": [5.5], "nu": 0.475}        (or "D": [2.71]; "volumetric": "febio")
    {"type": "hyperfoam", "mu": [0.467, -0.11], "alpha": [15.5, 3.62], "beta": [0.021, -1.05]}  (or "nu")
    {"type": "truss", "E": 260, "nu": 0.4, "no_compression": true}

    Keys are case-sensitive as shown ("E", "D" upper case); "type" is case-insensitive. Unknown keys,
    unknown types and missing parameters raise MaterialError naming them and listing what is allowed.
    """
    if not isinstance(d, dict):
        raise MaterialError(f"a material must be given as a mapping with a 'type' key, got {type(d).__name__}")
    if "type" not in d:
        raise MaterialError(
            f"material {d!r} has no 'type'; give one of {sorted(_SCHEMA)}" + _suggest("type", d.keys())
        )
    typ = str(d["type"]).strip().lower()
    if typ not in _SCHEMA:
        raise MaterialError(
            f"unknown material type {d['type']!r}; allowed types: {sorted(_SCHEMA)}" + _suggest(typ, _SCHEMA)
        )
    sch = _SCHEMA[typ]
    allowed = set(sch["required"]) | {k for grp in sch["one_of"] for k in grp} | set(sch.get("optional", ()))
    params = {k: v for k, v in d.items() if k != "type"}
    for k in params:
        if k not in allowed:
            raise MaterialError(
                f"{typ} material: unknown key {k!r}{_suggest(k, allowed)}; allowed keys: {sorted(allowed)}"
            )
    missing = [k for k in sch["required"] if k not in params]
    for grp in sch["one_of"]:
        given = [k for k in grp if k in params]
        if len(given) != 1:
            missing.append(" or ".join(repr(k) for k in grp) if not given else None)
            if given:
                raise MaterialError(f"{typ} material: give only one of {list(grp)}, got {given}")
    missing = [m for m in missing if m]
    if missing:
        raise MaterialError(f"{typ} material: missing parameter(s) {', '.join(map(str, missing))}; "
                            f"allowed keys: {sorted(allowed)}")
    if typ == "elastic":
        return LinearElastic(params["E"], params["nu"])
    if typ == "neo_hookean":
        return NeoHookean(params["E"], params["nu"])
    if typ == "truss":
        return TrussElastic(params["E"], params.get("nu", 0.3), bool(params.get("no_compression", True)),
                            params.get("slack_ratio", 0.0))
    if typ == "ogden":
        vol = str(params.get("volumetric", "abaqus")).strip().lower()
        if "nu" in params:
            return Ogden.from_poisson(params["mu"], params["alpha"], params["nu"], vol)
        return Ogden(params["mu"], params["alpha"], params["D"], vol)
    if "beta" in params:
        return Hyperfoam.from_beta(params["mu"], params["alpha"], params["beta"])
    return Hyperfoam(params["mu"], params["alpha"], params["nu"])
