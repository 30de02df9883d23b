"""Anatomical landmarks and the foot frame, found on any subject's bone geometry (mm).

The foot frame has unit axes ``anterior`` (heel -> toes, horizontal), ``lateral`` (towards the
fibula, horizontal) and ``superior`` (+z of the scan, the leg's long axis up). Landmarks are found
from the labelled tet mesh alone, so a scan and the phantom go through the same code; a config may
override any of them by name.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from footfe.errors import ModelError
from footfe.geometry import labels as L


@dataclass
class FootFrame:
    origin: np.ndarray  # posterior-inferior point of the calcaneus (mm)
    anterior: np.ndarray
    lateral: np.ndarray
    superior: np.ndarray

    def to_world(self, v_local) -> np.ndarray:
        """(anterior, lateral, superior) components -> world vector(s)."""
        v = np.asarray(v_local, float)
        return v[..., :1] * self.anterior + v[..., 1:2] * self.lateral + v[..., 2:3] * self.superior

    def local(self, x) -> np.ndarray:
        """World points -> (anterior, lateral, superior) coordinates from the origin."""
        d = np.asarray(x, float) - self.origin
        return np.stack([d @ self.anterior, d @ self.lateral, d @ self.superior], axis=-1)


@dataclass
class Landmarks:
    frame: FootFrame
    points: dict[str, np.ndarray] = field(default_factory=dict)
    bone_nodes: dict[str, np.ndarray] = field(default_factory=dict)  # surface node indices per bone

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.points[name]
        except KeyError:
            raise ModelError(f"unknown landmark {name!r}; known: {sorted(self.points)}") from None


def bone_node_sets(mesh) -> dict[str, np.ndarray]:
    """Surface node indices of each bone (from its 'bone__NAME' surface)."""
    out = {}
    for name in L.BONES:
        tri = mesh.surfaces.get(f"bone__{name}")
        if tri is None or len(tri) == 0:
            raise ModelError(f"the mesh has no surface for bone {name!r}; every one of the 30 bones is required")
        out[name] = np.unique(tri)
    return out


def principal_axis(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid and unit principal (longest) axis of a point cloud."""
    c = x.mean(axis=0)
    w, v = np.linalg.eigh(np.cov((x - c).T))
    return c, v[:, -1]


def plantar_along(x: np.ndarray, frame: FootFrame, lo: float, hi: float) -> np.ndarray:
    """The most plantar of the points ``x`` (a bone's nodes) lying between fractions ``lo`` and
    ``hi`` of its length along its principal axis, counted from its posterior end.

    >>> f = FootFrame(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0]))
    >>> x = np.array([[0.0, 0, 0], [5, 0, -1], [5, 0, 1], [10, 0, -2]])
    >>> plantar_along(x, f, 0.3, 0.7).tolist()
    [5.0, 0.0, -1.0]
    """
    c, axis = principal_axis(x)
    if axis @ frame.anterior < 0:
        axis = -axis
    s = (x - c) @ axis
    t = (s - s.min()) / max(float(np.ptp(s)), 1e-12)
    sel = x[(t >= lo) & (t <= hi)]
    if not len(sel):
        sel = x
    return sel[np.argmin(frame.local(sel)[:, 2])]


def find_landmarks(mesh, overrides: dict[str, list[float]] | None = None) -> Landmarks:
    """Foot frame and landmarks of a labelled foot mesh (``footfe.mesh.tetmesh.TetMesh``)."""
    nodes = mesh.nodes
    bones = bone_node_sets(mesh)
    up = np.array([0.0, 0.0, 1.0])
    calc = nodes[bones["calcaneus"]]
    mt2 = nodes[bones["metatarsal2"]]
    ant = mt2.mean(0) - calc.mean(0)
    ant -= (ant @ up) * up
    if np.linalg.norm(ant) < 1e-9:
        raise ModelError("cannot orient the foot: metatarsal 2 lies straight above the calcaneus")
    ant /= np.linalg.norm(ant)
    lat = np.cross(up, ant)  # right-handed: for a right foot (x ant, z up) this points ...
    fib = nodes[bones["fibula"]].mean(0) - nodes[bones["tibia"]].mean(0)
    if fib @ lat < 0:  # ... whichever way the fibula is: lateral is towards it
        lat = -lat
    frame_tmp = FootFrame(np.zeros(3), ant, lat, up)
    loc = frame_tmp.local(calc)
    origin = calc[np.argmin(loc[:, 0] + 0.5 * loc[:, 2])]  # posterior-inferior heel
    frame = FootFrame(origin, ant, lat, up)
    pts: dict[str, np.ndarray] = {}

    def extreme(bone: str, weights) -> np.ndarray:
        x = nodes[bones[bone]]
        score = frame.local(x) @ np.asarray(weights, float)
        return x[np.argmax(score)]

    for k in range(1, 6):
        x = nodes[bones[f"metatarsal{k}"]]
        c, axis = principal_axis(x)
        if axis @ ant < 0:
            axis = -axis
        s = (x - c) @ axis
        pts[f"MTH{k}"] = x[s > np.quantile(s, 0.9)].mean(0)  # centre of the head (distal 10 %)
        pts[f"MTB{k}"] = x[s < np.quantile(s, 0.1)].mean(0)  # base
        pts[f"MTH{k}_plantar"] = extreme(f"metatarsal{k}", (0.3, 0.0, -1.0))
        pts[f"metatarsal{k}_axis"] = axis
        pp = nodes[bones[f"proximal_phalanx{k}"]]
        pts[f"PP{k}_base_plantar"] = pp[np.argmax(frame.local(pp) @ np.array([-1.0, 0.0, -0.6]))]
        dp = nodes[bones[f"distal_phalanx{k}"]]
        # the long flexors' sheath and insertion: plantar mid-shaft of the proximal (and middle)
        # phalanx, where the fibrous sheath holds the tendon to the bone, and the plantar base of
        # the distal phalanx, where FHL and the FDL slips insert (Gray's Anatomy)
        pts[f"PP{k}_plantar"] = plantar_along(nodes[bones[f"proximal_phalanx{k}"]], frame, 0.35, 0.65)
        if k > 1:
            pts[f"MP{k}_plantar"] = plantar_along(nodes[bones[f"middle_phalanx{k}"]], frame, 0.3, 0.7)
        pts[f"DP{k}_base_plantar"] = plantar_along(dp, frame, 0.0, 0.35)
    pts["calcaneal_tuberosity_medial"] = extreme("calcaneus", (-0.3, -0.5, -1.0))
    pts["calcaneus_posterior"] = extreme("calcaneus", (-1.0, 0.0, 0.3))
    pts["navicular_tuberosity"] = extreme("navicular", (0.0, -1.0, -0.3))
    pts["medial_malleolus"] = extreme("tibia", (0.0, -1.0, -1.5))
    pts["lateral_malleolus"] = extreme("fibula", (0.0, 1.0, -1.5))
    pts["ankle_centre"] = 0.5 * (pts["medial_malleolus"] + pts["lateral_malleolus"])
    for name, v in (overrides or {}).items():
        v = np.asarray(v, float)
        if v.shape != (3,):
            raise ModelError(f"landmark override {name!r} must be [x, y, z] in mm, got {v.tolist()}")
        pts[name] = v
    return Landmarks(frame, pts, bones)


def shaft_angle(x: np.ndarray, anterior: np.ndarray) -> float:
    """Angle (deg) of the principal axis of bone points ``x`` to the horizontal plane, positive when
    the end towards ``anterior`` is lower (a metatarsal's declination)."""
    _, axis = principal_axis(x)
    if axis @ anterior < 0:
        axis = -axis
    return float(np.degrees(np.arcsin(np.clip(-axis[2], -1, 1))))


def metatarsal_angle(mesh, k: int = 2) -> float:
    """Angle (deg) of metatarsal ``k``'s shaft axis to the horizontal plane, positive when the head is lower."""
    bones = bone_node_sets(mesh)
    x = mesh.nodes[bones[f"metatarsal{k}"]]
    return shaft_angle(x, x.mean(0) - mesh.nodes[bones["calcaneus"]].mean(0))
