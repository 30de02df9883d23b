"""Assemble the thesis push-off model from a labelled foot mesh: materials, ligaments, plantar
fascia, tendons, joint contact, the foam pad, boundary conditions and muscle loads.

Everything anatomical comes from footfe.anatomy (atlas + landmarks found on the bones); this module
only places it on the mesh. Units mm, N, MPa.

Pose: the whole foot is rotated rigidly about the medio-lateral axis through the 2nd metatarsal
head until the 2nd metatarsal shaft makes ``loading.metatarsal2_angle`` with the horizontal
(push-off); the pad is then put under the lowest plantar point with its bottom tied to the rigid
ground. Tibia, fibula and the superior cut of the soft tissue are fixed; the muscles pull and
drive the forefoot into the pad.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from footfe.anatomy import atlas
from footfe.anatomy.landmarks import Landmarks, find_landmarks, shaft_angle
from footfe.config import Config
from footfe.contact import Coulomb, ContactPair, ElasticFoundation, Hard, Interaction
from footfe.errors import ModelError
from footfe.geometry import labels as L
from footfe.materials import material_from_dict
from footfe.mesh.pad import make_pad
from footfe.model.model import tet_volumes
from footfe.model.model import Boundary, Incrementation, Model, NodalLoads, SolidBlock, Step, Surface, TrussBlock
from footfe.solver.cables import CableSet, SlidingCable


#: mm over which the cartilage law's kinks are rounded (contact.normal.ElasticFoundation.smoothing):
#: small against the 1-3 mm joint closures under load, and it keeps the thousands of joint nodes
#: that start exactly at the first kink from flipping the tangent between Newton iterations
JOINT_ROUNDING = 0.1


#: strain over which tension-only ligaments, fascia and tendon cables are rounded at their slack
#: length (materials.truss.TrussElastic.smoothing): 0.1 % (0.02 mm on a 20 mm ligament), 0.6 N
#: pretension at L0; a member hovering at L0 made Newton cycle (a tendon slip to a lesser toe)
TRUSS_ROUNDING = 1e-3

#: mm from a tendon's first via point to its free muscle end, along the muscle's line of action:
#: the end hangs from the cable like a pendulum in the pull's direction, so any length works
MUSCLE_END = 20.0

#: mm: skin nodes this close to the pad start touching it (ABAQUS ADJUST=, strain-free). The foot
#: rests on the pad from the start, so the first Newton step already sees the pad's support instead
#: of driving the unsupported forefoot metres into it
PAD_ADJUST = 0.5


@dataclass
class MuscleLoad:
    """A muscle's line of action: the nodes its force is applied at and the unit direction there."""

    name: str
    nodes: np.ndarray
    direction: np.ndarray  # (3,) unit, the pull on the foot
    share: float  # PCSA share of the total muscle force


@dataclass
class FootModel:
    model: Model
    landmarks: Landmarks
    muscles: list[MuscleLoad]
    ground_nodes: np.ndarray  # pad-bottom nodes (their reactions are the ground reaction force)
    fixed_nodes: np.ndarray
    cables: dict[str, list[int]] = field(default_factory=dict)  # truss element rows per structure
    info: dict = field(default_factory=dict)
    initial_increment: float = 0.25  # first increment of each loading step (fraction)
    tendons: list = field(default_factory=list)  # SlidingCable per extrinsic tendon (slip)
    #: the tendons' bone points spread over surface patches, {node: (patch nodes, weights)} (CableSet)
    tendon_patches: dict = field(default_factory=dict)
    _cable_set: CableSet | None = field(default=None, init=False, repr=False)

    def contributions(self) -> list:
        """What the solver adds to the model's own elements and contact: the sliding tendons
        (one CableSet, built once per FootModel so results read the state the solve used)."""
        if not self.tendons:
            return []
        if self._cable_set is None:
            self._cable_set = CableSet(self.tendons, self.model.nodes, self.tendon_patches)
        return [self._cable_set]

    def tendon_table(self, u: np.ndarray) -> dict[str, dict]:
        """Per tendon (slip): tension (N), strain, and length change (mm) at displacement ``u``."""
        if not self.tendons:
            return {}
        cs = self.contributions()[0]
        N, eps = cs.tensions(u)
        return {c.name: {"tension_N": float(n), "strain": float(e), "elongation_mm": float(e * l0)}
                for c, n, e, l0 in zip(self.tendons, N, eps, cs.L0)}

    def loads(self, tmf: float, muscle_scale: dict[str, float] | None = None) -> NodalLoads:
        """Nodal forces for a total muscle force ``tmf`` (N), shared by PCSA (eq. 2.13)."""
        scale = muscle_scale or {}
        unknown = set(scale) - {m.name for m in self.muscles}
        if unknown:
            raise ModelError(f"unknown muscle(s) {sorted(unknown)}; known: {[m.name for m in self.muscles]}")
        dofs, vals = [], []
        for m in self.muscles:
            f = tmf * m.share * scale.get(m.name, 1.0) / len(m.nodes)
            dofs.append((3 * m.nodes[:, None] + np.arange(3)).ravel())
            vals.append(np.tile(f * m.direction, len(m.nodes)))
        return NodalLoads(np.concatenate(dofs), np.concatenate(vals))

    def muscle_forces(self, tmf: float, muscle_scale: dict[str, float] | None = None) -> dict[str, float]:
        scale = muscle_scale or {}
        return {m.name: tmf * m.share * scale.get(m.name, 1.0) for m in self.muscles}

    def boundary(self) -> Boundary:
        nodes = np.concatenate([self.fixed_nodes, self.ground_nodes])
        return Boundary.fixed(np.repeat(nodes, 3), np.tile([0, 1, 2], len(nodes)))

    def step(self, name: str, tmf: float, muscle_scale=None) -> Step:
        return Step(name, self.boundary(), self.loads(tmf, muscle_scale),
                    Incrementation(self.initial_increment, 1.0, 1e-4, 0.5, 200))

    def grf(self, reactions: np.ndarray) -> np.ndarray:
        """Ground reaction force on the foot (N, world frame) from the reactions at the pad bottom."""
        return reactions[self.ground_nodes].sum(axis=0)


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def mtp_extension(nodes: np.ndarray, bone_nodes: dict, anterior: np.ndarray, k: int = 2) -> float:
    """Extension (dorsiflexion) of metatarsophalangeal joint ``k``, deg: the metatarsal's
    declination minus its proximal phalanx's, both shaft axes against the horizontal plane."""
    return shaft_angle(nodes[bone_nodes[f"metatarsal{k}"]], anterior) - shaft_angle(nodes[bone_nodes[f"proximal_phalanx{k}"]], anterior)


def pose_foot(mesh, angle_deg: float, mtp_extension_deg: float | None = None) -> dict:
    """Put the foot in push-off: raise the heel by rotating the leg, hind-, mid- and forefoot bones
    about the metatarsophalangeal (MTP) axis through the 1st and 5th metatarsal heads until
    metatarsal 2 makes ``angle_deg`` with the horizontal. The toes follow their metatarsal head's
    centre and turn about it (about the same axis) so that MTP 2 is extended by
    ``mtp_extension_deg`` (None: the toes do not turn, and the MTP joints extend by the heel's
    rotation, as in heel rise). Bones move rigidly; the soft tissue's displacement is the harmonic
    (graph-Laplace) interpolation of the bones' displacements, so it deforms smoothly and no
    element inverts (checked). The posed geometry is the new stress-free reference. Modifies
    ``mesh.nodes``."""
    lm = find_landmarks(mesh)
    x0 = mesh.nodes.copy()
    pivot = lm["MTH1"]
    axis = lm["MTH5"] - lm["MTH1"]
    axis /= np.linalg.norm(axis)
    target = float(angle_deg)
    lab = mesh.tet_label
    bone_nodes = {name: np.unique(mesh.tets[lab == i]) for i, name in enumerate(L.BONES, start=1)}
    ext0 = mtp_extension(x0, bone_nodes, lm.frame.anterior)
    mt2 = x0[bone_nodes["metatarsal2"]]

    def angle_after(theta):
        return shaft_angle((mt2 - pivot) @ _rotation(axis, theta).T + pivot, lm.frame.anterior)

    # the angle the root finder drives, not metatarsal_angle's (whose anterior is the calcaneus ->
    # metatarsal direction, 0.03 deg apart on the phantom): with two definitions a foot already at
    # the target read as 0.03 deg off, and the bracket [0, 45 deg] held no sign change
    current = angle_after(0.0)
    info = {"mt2_before_deg": current, "mtp2_extension_before_deg": ext0}

    from scipy.optimize import brentq

    theta = 0.0
    if abs(target - current) >= 1e-3:
        sense = 1.0 if angle_after(np.radians(1.0)) > current else -1.0
        span = sense * np.radians(45.0) * np.sign(target - current)
        theta = brentq(lambda t: angle_after(t) - target, *sorted((0.0, span)), xtol=1e-10)
    # the toes only translate in the heel raise, so MTP 2's extension then is the metatarsal's new
    # declination minus the phalanx's unchanged one; a toe turn of +phi about the axis lowers the
    # phalanx's declination by phi times the sense found here
    pp2, c2 = x0[bone_nodes["proximal_phalanx2"]], lm["MTH2"]
    decl = lambda ph: shaft_angle((pp2 - c2) @ _rotation(axis, ph).T + c2, lm.frame.anterior)  # noqa: E731
    phi = 0.0
    if mtp_extension_deg is not None:
        want = target - float(mtp_extension_deg)  # the proximal phalanx's declination that gives it
        if abs(decl(0.0) - want) >= 1e-3:
            sense = 1.0 if decl(np.radians(1.0)) > decl(0.0) else -1.0
            span = sense * np.radians(60.0) * np.sign(want - decl(0.0))
            phi = brentq(lambda t: decl(t) - want, *sorted((0.0, span)), xtol=1e-10)
    if theta == 0.0 and phi == 0.0:
        return {**info, "rotation_deg": 0.0, "toe_rotation_deg": 0.0, "mt2_after_deg": current, "mtp2_extension_deg": ext0}
    # in sub-steps of <= 0.5 deg, each interpolated on the current geometry with edge weights
    # 1 / length^2, which keeps the small elements near the joints from collapsing
    n_sub = max(1, int(np.ceil(max(np.degrees(abs(theta)), np.degrees(abs(phi))) / 0.5)))
    for k in range(1, n_sub + 1):
        R = _rotation(axis, theta * k / n_sub)
        Rt = _rotation(axis, phi * k / n_sub)
        disp = np.full(x0.shape, np.nan)
        for name, nd in bone_nodes.items():
            if "phalanx" in name:
                c = lm[f"MTH{name[-1]}"]
                disp[nd] = (x0[nd] - c) @ Rt.T + (R @ (c - pivot) + pivot) - x0[nd]
            else:
                disp[nd] = (x0[nd] - pivot) @ R.T + pivot - x0[nd]
        # bones go to their target positions; the tissue follows from where it is now
        mesh.nodes = mesh.nodes + _harmonic_fill(mesh, x0 + disp - mesh.nodes)
    vol = tet_volumes(mesh.nodes, mesh.tets)
    ratio = vol / tet_volumes(x0, mesh.tets)
    if np.any(vol <= 0):
        mesh.nodes = x0
        raise ModelError(f"posing to {angle_deg} deg (MTP extension {mtp_extension_deg} deg) inverts {(vol <= 0).sum()} "
                         "elements; use smaller angles or a scan taken closer to the push-off posture")
    return {**info, "rotation_deg": float(np.degrees(abs(theta))), "toe_rotation_deg": float(np.degrees(phi)),
            "mt2_after_deg": angle_after(theta),
            "mtp2_extension_deg": mtp_extension(mesh.nodes, bone_nodes, lm.frame.anterior),
            "min_volume_ratio": float(ratio.min())}


def _harmonic_fill(mesh, values: np.ndarray) -> np.ndarray:
    """Fill the NaN rows of ``values`` (n, 3) by harmonic interpolation on the tet-edge graph
    (edge weights 1 / length^2 on the current geometry)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    n = mesh.n_nodes
    e = np.sort(mesh.tets[:, [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]].reshape(-1, 2), axis=1)
    key = np.unique(e[:, 0].astype(np.int64) * n + e[:, 1])  # 1-D keys: 0.39 s -> 0.03 (np.unique axis=0)
    e = np.stack([key // n, key % n], axis=1)
    wgt = 1.0 / np.maximum(np.sum((mesh.nodes[e[:, 0]] - mesh.nodes[e[:, 1]]) ** 2, axis=1), 1e-12)
    A = sp.coo_matrix((wgt, (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    A = A + A.T
    lap = (sp.diags(np.asarray(A.sum(1)).ravel()) - A).tocsr()
    known = ~np.isnan(values[:, 0])
    free, kn = np.flatnonzero(~known), np.flatnonzero(known)
    out = np.where(known[:, None], values, 0.0)
    if len(free):
        lu = spla.splu(lap[free][:, free].tocsc())
        out[free] = lu.solve(-(lap[free][:, kn] @ values[kn]))
    return out


def _spread(points: np.ndarray, k: int) -> np.ndarray:
    """Indices of k points spread by farthest-point sampling (first = index 0)."""
    chosen = [0]
    d = np.linalg.norm(points - points[0], axis=1)
    while len(chosen) < min(k, len(points)):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(points - points[i], axis=1))
    return np.array(chosen)


def bone_tets(model: Model) -> dict[str, np.ndarray]:
    """Each bone's tets (node index rows of the BONE block), by name, in footfe.geometry.labels.BONES
    order. (Landmarks.bone_nodes holds the surface nodes only.)"""
    blk = next(b for b in model.solid_blocks if b.name == "BONE")
    return {name: blk.elements[model.element_sets[name][0][1]] for name in L.BONES if name in model.element_sets}


def place_ligament(nodes, lm: Landmarks, lig: atlas.Ligament,
                   min_length: float = atlas.LIGAMENT_MIN_LENGTH) -> list[tuple[int, int]]:
    """Attachment node pairs of one ligament: on the facing parts of its two bones (within
    ``lig.reach`` mm of their closest approach), towards its side, each at least ``min_length`` mm
    apart (so that no truss just bridges the joint space)."""
    reach = lig.reach
    A, B = lm.bone_nodes[lig.bone_a], lm.bone_nodes[lig.bone_b]
    if lig.origin is not None:
        near = np.linalg.norm(nodes[A] - lm[lig.origin], axis=1) <= atlas.ORIGIN_RADIUS
        if not near.any():
            raise ModelError(f"ligament {lig.name!r}: no {lig.bone_a} node within {atlas.ORIGIN_RADIUS:g} mm of the "
                             f"landmark {lig.origin!r}; check that landmark (it can be overridden in the config)")
        A = A[near]
    xa, xb = nodes[A], nodes[B]
    da, _ = cKDTree(xb).query(xa)
    db, _ = cKDTree(xa).query(xb)
    dmin = float(da.min())
    ca, cb = A[da <= dmin + reach], B[db <= dmin + reach]
    centre = 0.5 * (nodes[A[np.argmin(da)]] + nodes[B[np.argmin(db)]])
    side = lm.frame.to_world(np.array(atlas.SIDES[lig.side]))
    if np.linalg.norm(side) > 0:
        score_a = (nodes[ca] - centre) @ side - 0.3 * da[da <= dmin + reach]
    else:
        score_a = -da[da <= dmin + reach]
    order = np.argsort(-score_a)[: max(6 * lig.bundles, 12)]
    picks = ca[order][_spread(nodes[ca[order]], lig.bundles)]
    pairs = []
    for a in picks:
        dist = np.linalg.norm(nodes[cb] - nodes[a], axis=1)
        sb = ((nodes[cb] - centre) @ side if np.linalg.norm(side) > 0 else 0.0) - 0.5 * dist
        sb = np.where(dist >= min_length, sb, -np.inf)
        if np.isfinite(sb).any():
            pairs.append((int(a), int(cb[np.argmax(sb)])))
    return pairs


#: the fewest nodes an attachment patch spreads its force over (a triangle of the surface), however
#: few its disc holds on a coarse mesh
PATCH_MIN_NODES = 3


def attachment_patch(nodes: np.ndarray, bone_nodes: np.ndarray, node: int, radius: float,
                     articular: np.ndarray | None = None) -> np.ndarray:
    """The bone-surface nodes within ``radius`` mm of the attachment ``node`` (it first), at least
    the PATCH_MIN_NODES nearest: where a truss's end spreads its force (TrussBlock.weights). Nodes
    of ``articular`` surfaces are left out: ligaments attach beside the cartilage, and a patch
    reaching onto a joint's contact surface pulls its contact points (one coarse push-off: four
    cutbacks at MTP3 from 3.2 kN, 319 iterations; without them that mesh met a snap-through
    instead, see loading.attachment_footprint)."""
    others = bone_nodes[bone_nodes != node]
    if articular is not None:
        others = others[~np.isin(others, articular)]
    d = np.linalg.norm(nodes[others] - nodes[node], axis=1)
    k = max(PATCH_MIN_NODES - 1, int((d <= radius).sum()))
    return np.concatenate(([node], others[np.argsort(d, kind="stable")[:k]])).astype(np.int64)


def spread_trusses(nodes: np.ndarray, pairs: list[tuple[int, int]], bones: list[tuple[np.ndarray, np.ndarray]],
                   radius: float, articular: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """(elements, weights) of trusses between the node ``pairs`` whose ends spread over their
    bones' surface patches of ``radius`` mm (``bones``: the two ends' candidate surface nodes per
    truss), uniform weights on each end, rows padded with their first node at weight 0;
    ``radius`` 0: the 2-node trusses themselves (weights None)."""
    if radius <= 0:
        return np.array(pairs, np.int64).reshape(-1, 2), None
    rows = []
    for (a, b), (bone_a, bone_b) in zip(pairs, bones):
        pa, pb = attachment_patch(nodes, bone_a, a, radius, articular), attachment_patch(nodes, bone_b, b, radius, articular)
        rows.append((np.concatenate([pa, pb]), np.concatenate([np.full(len(pa), -1.0 / len(pa)), np.full(len(pb), 1.0 / len(pb))])))
    k = max(len(r[0]) for r in rows)
    el = np.array([np.concatenate([e, np.full(k - len(e), e[0])]) for e, _ in rows], np.int64)
    w = np.array([np.concatenate([c, np.zeros(k - len(c))]) for _, c in rows])
    return el, w


def _snap(nodes, candidates: np.ndarray, point: np.ndarray) -> int:
    return int(candidates[np.argmin(np.linalg.norm(nodes[candidates] - point, axis=1))])


#: Delp's talocrural joint centre in the same (calcaneus) frame as the routes (TENDON_ROUTES.md)
DELP_ANKLE = np.array([48.8, 42.0, -7.9])


def tendon_routes(lm: Landmarks, foot_length: float) -> dict[str, dict]:
    """Cable routes (via points in world mm) of the five extrinsic flexor tendons, from the published
    Delp (1990) paths in TENDON_ROUTES.md, scaled by foot length, plus insertion bones.

    Returns name -> {"pulley": point above the foot (the line of action), "points": foot-side via
    points, "insertions": bones (one per slip)}."""
    # calcaneus frame of the source model: x anterior, y superior, z lateral (right foot)
    routes = {
        "tibialis posterior": ([34.4, 66.8, -30.8], [[41.7, 33.4, -28.6]], ["navicular"]),
        "flexor hallucis longus": ([30.2, 64.0, -25.3], [[37.4, 27.6, -24.1], [103.8, 6.8, -25.6], [172.6, -5.3, -26.9]],
                                   ["distal_phalanx1"]),
        "flexor digitorum longus": ([33.4, 66.8, -27.5], [[43.6, 31.5, -28.0], [70.8, 17.6, -26.3], [165.8, -8.1, 11.6]],
                                    ["distal_phalanx2", "distal_phalanx3", "distal_phalanx4", "distal_phalanx5"]),
        "peroneus brevis": ([34.4, 42.4, 21.0], [[47.1, 27.0, 23.3]], ["metatarsal5"]),
        "peroneus longus": ([32.6, 40.0, 21.0], [[43.8, 23.0, 22.1], [68.1, 10.6, 28.4], [85.2, 6.9, 11.8]],
                            ["metatarsal1"]),
    }
    s = 0.94 * foot_length / 250.0
    f = lm.frame

    def world(p, from_ankle=False):
        """Delp point -> world, from the heel origin or (``from_ankle``) from the ankle centre
        (Delp's and ours), which keeps the moment arm about the ankle whatever the foot's
        heel-to-ankle offset."""
        base, ref = (lm["ankle_centre"], DELP_ANKLE) if from_ankle else (f.origin, 0.0)
        x, y, z = (np.asarray(p, float) - ref) * s
        return base + x * f.anterior + y * f.superior + z * f.lateral

    # the muscle's line of action (the retro-malleolar pulley) and its first via point set the
    # tendon's moment arm about the ankle: placed relative to the ankle centre (Delp's arms, x 0.94:
    # TP 8, FHL 13, FDL 8, PB 10, PL 14 mm; in vivo 10-15 mm, Klein et al. 1996); the phantom's
    # ankle sits 9 mm further forward and 10 mm higher over the heel than Delp's, which left TP and
    # FDL with arms under 1 mm when every point was placed from the heel
    return {k: {"pulley": world(p, True), "points": [world(q, i == 0) for i, q in enumerate(pts)],
                "insertions": ins} for k, (p, pts, ins) in routes.items()}


def foundation_modulus(E: float, nu: float | None) -> float:
    """Modulus (MPa) of the elastic foundation standing for a cartilage layer: the layer's confined
    (aggregate) modulus E (1 - nu) / ((1 + nu) (1 - 2 nu)), since a thin layer pressed between bones
    cannot expand sideways; ``nu`` None: E itself.

    >>> round(foundation_modulus(1.01, 0.4), 3), foundation_modulus(1.01, None)
    (2.164, 1.01)
    """
    if nu is None:
        return float(E)
    if not 0 <= nu < 0.5:
        raise ModelError(f"cartilage Poisson ratio must be in [0, 0.5), got {nu}")
    return float(E) * (1 - nu) / ((1 + nu) * (1 - 2 * nu))


def forefoot_pad(foot, lm: Landmarks, thickness: float, size: float, behind: float, margin: float = 8.0,
                 gap: float = 0.05):
    """The foam pad under the forefoot (from ``behind`` mm behind the metatarsal heads, plus
    ``margin``, to beyond the toes), its top ``gap`` mm below the lowest plantar point so nothing
    starts in penetration."""
    tri = foot.surfaces.get("plantar_skin")
    if tri is None or len(tri) == 0:
        raise ModelError("the foot mesh has no 'plantar_skin' surface")
    p = foot.nodes[np.unique(tri)]
    loc = lm.frame.local(p)
    mth_x = min(lm.frame.local(lm[f"MTH{k}"])[0] for k in range(1, 6))
    fore = p[loc[:, 0] > mth_x - behind]
    if abs(lm.frame.anterior[2]) > 1e-6 or abs(lm.frame.lateral[2]) > 1e-6:
        raise ModelError("the foot frame must be horizontal to lay the pad")
    lo, hi = fore.min(axis=0), fore.max(axis=0)
    return make_pad((lo[0] - margin, lo[1] - margin, hi[0] + margin, hi[1] + margin), float(p[:, 2].min()) - gap,
                    thickness, size)


def joint_bridges(foot, lm: Landmarks, clearance: float) -> np.ndarray:
    """Soft-tissue tets that glue the two bones of one of the 20 modelled articulations together:
    all of their nodes lie within ``clearance`` (mm) of both bones. In the body that space is
    cartilage and synovial fluid, which the joint contact models; left as solid tissue these thin,
    nearly incompressible layers carry the joint load instead of the contact (measured: ~1.9 kN
    of a 2.4 kN muscle pull went through them at the ankle)."""
    lab = foot.tet_label
    soft = np.flatnonzero(lab == L.SOFT_TISSUE)
    out = np.zeros(len(lab), bool)
    if clearance <= 0:
        return out
    x = foot.nodes
    st = foot.tets[soft]
    for a in L.ARTICULATIONS:
        A, Bn = lm.bone_nodes[a.master], lm.bone_nodes[a.slave]
        dA = cKDTree(x[A]).query(x, distance_upper_bound=clearance)[0]
        dB = cKDTree(x[Bn]).query(x, distance_upper_bound=clearance)[0]
        near = np.isfinite(dA) & np.isfinite(dB)
        # and a tet spanning the joint's rim with every node on one of the two bones, however
        # large: it fills the joint recess and is crushed as the joint turns (measured: one such
        # tet at the posterior talocrural rim, squeezed to J = 0.06, took 6 of the muscles' 26 N m)
        on_a, on_b = np.zeros(len(x), bool), np.zeros(len(x), bool)
        on_a[A], on_b[Bn] = True, True
        spans = (on_a | on_b)[st].all(axis=1) & on_a[st].any(axis=1) & on_b[st].any(axis=1)
        out[soft[near[st].all(axis=1) | spans]] = True
    return out


def cartilage_layers(foot, lm: Landmarks, clearance: float) -> np.ndarray:
    """Soft-tissue tets lying between two bones that no contact pair models: every node within
    ``clearance`` (mm) of both. These are the interphalangeal, intercuneiform, Lisfranc,
    intermetatarsal and sesamoid joints, whose cartilage and interosseous ligaments the label map
    lumps with the bulk tissue. Left as plantar fat (initial E ~ 0.11 MPa) the hallux's distal
    phalanx hinged on its interphalangeal layer under the flexor hallucis longus and sheared the
    skin under it inside out at TMF ~ 1.5 kN (measured on the coarse phantom). The thesis lists
    cartilage as a tetrahedral continuum (Table 2.2.2.1: E 1.01 MPa, nu 0.4); the articulations'
    own gaps are emptied by :func:`joint_bridges` and carried by their contact pairs instead."""
    lab = foot.tet_label
    soft = np.flatnonzero(lab == L.SOFT_TISSUE)
    out = np.zeros(len(lab), bool)
    if clearance <= 0 or not len(soft):
        return out
    x, st = foot.nodes, foot.tets[soft]
    near_bones = np.zeros(len(soft), np.int64)
    for b in L.BONES:
        if len(lm.bone_nodes[b]):
            d = cKDTree(x[lm.bone_nodes[b]]).query(x, distance_upper_bound=clearance)[0]
            near_bones += np.isfinite(d)[st].all(axis=1)
    out[soft[near_bones >= 2]] = True
    return out


def cartilage_material(mats):
    """The cartilage continuum: neo-Hookean (Ogden, alpha = 2) with the small-strain E and nu of
    the config's cartilage, and FEBio's volumetric term, which stays stable in the large compression
    a 1 mm layer sees. Linear elastic St Venant-Kirchhoff softens past ~40 % and collapses; ABAQUS's
    (J - 1)^2 / D1 loses Drucker stability below J = 0.5, which the hallux's interphalangeal layer
    reached by TMF 894 N (19 tets at J 0.34-0.42 on the coarse phantom)."""
    from footfe.materials.ogden import Ogden

    nu = 0.4 if mats.cartilage_poisson is None else mats.cartilage_poisson
    return Ogden.from_poisson((mats.cartilage_modulus / (2.0 * (1.0 + nu)),), (2.0,), nu=nu, volumetric="febio")


def glide_achilles(nodes: np.ndarray, soft_tets: np.ndarray, achilles_tets: np.ndarray,
                   insertion: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Let the Achilles tendon slide in its paratenon: every node the tendon shares with the soft
    tissue, except those of its bony ``insertion`` (the calcaneus), is split in two, the tendon
    keeping the original and the tissue taking a copy appended to ``nodes``.

    Bonded along its length the tendon dragged the tissue round it up to the fixed leg cut: on the
    coarse phantom at 2382 N of muscle force 504 N of its 1604 N went into the tissue, 468 N of it
    through 16 cut nodes 5-10 mm from the tendon, a third of the muscles' ankle moment taken
    straight to the fixed cut. The thesis built its tendon as its own body on the calcaneus.

    Returns (nodes with the copies, soft-tissue tets renumbered, original ids split, their copies).

    >>> import numpy as np
    >>> x = np.eye(4)
    >>> nodes, soft, split, copy = glide_achilles(x, np.array([[0, 1, 2, 3]]), np.array([[1, 2, 3, 0]]), np.array([0]))
    >>> split.tolist(), copy.tolist(), soft.tolist(), len(nodes)
    ([1, 2, 3], [4, 5, 6], [[0, 4, 5, 6]], 7)
    """
    split = np.setdiff1d(np.intersect1d(np.unique(achilles_tets), np.unique(soft_tets)), insertion)
    copy = len(nodes) + np.arange(len(split))
    renumber = np.arange(len(nodes))
    renumber[split] = copy
    return np.vstack([nodes, nodes[split]]), renumber[soft_tets], split, copy


def build_foot_model(foot, pad, cfg: Config) -> FootModel:
    """The push-off model of a posed foot mesh and its pad (footfe.mesh TetMesh objects)."""
    lm = find_landmarks(foot)
    nf = foot.n_nodes
    nodes = np.vstack([foot.nodes, pad.nodes]) if pad is not None else foot.nodes.copy()
    mats = cfg.materials
    lab = foot.tet_label
    bone = (lab >= 1) & (lab <= len(L.BONES))
    bridges = joint_bridges(foot, lm, cfg.loading.joint_clearance)
    layers = cartilage_layers(foot, lm, cfg.loading.cartilage_clearance) & ~bridges
    if np.any(lab == L.ACHILLES):  # the tendon's paratenon split (glide_achilles) sees soft tissue only
        layers &= ~np.isin(foot.tets, foot.tets[lab == L.ACHILLES]).any(axis=1)
    soft = (lab == L.SOFT_TISSUE) & ~bridges & ~layers
    soft_tets = foot.tets[soft]
    split = copy = np.zeros(0, np.int64)
    if cfg.loading.achilles_glides and np.any(lab == L.ACHILLES):
        nodes, soft_tets, split, copy = glide_achilles(nodes, soft_tets, foot.tets[lab == L.ACHILLES],
                                                       lm.bone_nodes["calcaneus"])
    blocks = [
        SolidBlock("BONE", foot.tets[bone], material_from_dict(mats.bone)),
        SolidBlock("SOFT_TISSUE", soft_tets, material_from_dict(mats.soft_tissue)),
    ]
    if layers.any():
        blocks.append(SolidBlock("CARTILAGE", foot.tets[layers], cartilage_material(mats)))
    if np.any(lab == L.ACHILLES):
        blocks.append(SolidBlock("ACHILLES", foot.tets[lab == L.ACHILLES], material_from_dict(mats.achilles)))
    if pad is not None:
        blocks.append(SolidBlock("PAD", pad.tets + nf, material_from_dict(mats.pad)))
    bone_rows = np.flatnonzero(bone)
    elsets = {name: [("BONE", np.flatnonzero(lab[bone_rows] == i))] for i, name in enumerate(L.BONES, start=1)}

    # ---- trusses: ligaments, plantar fascia, tendon cables
    # with attachment_footprint > 0 each end spreads its force over a disc of that x the member's
    # cross-section (ABAQUS's distributing coupling): at a single node the point force's stress is
    # the mesh's, not the bone's (metatarsal 5's von Mises peak 1063 MPa coarse, 3.0 GPa at
    # standard); opt-in while it makes some meshes' push-off fragile (config's description)
    footprint = cfg.loading.attachment_footprint
    joint_faces = [v for a in L.ARTICULATIONS for k, v in foot.surfaces.items() if k.startswith(f"{a.name}__") and len(v)]
    articular = np.unique(np.concatenate([np.asarray(v).ravel() for v in joint_faces])) if joint_faces else None

    def disc(area: float) -> float:
        return float(np.sqrt(footprint * area / np.pi))

    lig_pairs, lig_names, lig_bones = [], [], []
    for lig in atlas.LIGAMENTS + (atlas.INTERPHALANGEAL_LIGAMENTS if cfg.loading.interphalangeal_ligaments else ()):
        pairs = place_ligament(nodes, lm, lig)
        lig_pairs += pairs
        lig_names += [lig.name] * len(pairs)
        lig_bones += [(lm.bone_nodes[lig.bone_a], lm.bone_nodes[lig.bone_b])] * len(pairs)
    trusses = []
    cables: dict[str, list[int]] = {}
    if lig_pairs:
        el, w = spread_trusses(nodes, lig_pairs, lig_bones, disc(atlas.LIGAMENT_AREA), articular)
        trusses.append(TrussBlock("LIGAMENTS", el, material_from_dict(mats.ligament), atlas.LIGAMENT_AREA, weights=w))
        for i, n in enumerate(lig_names):
            cables.setdefault(n, []).append(i)
    calc_nodes = lm.bone_nodes["calcaneus"]
    origin = lm["calcaneal_tuberosity_medial"]
    near = calc_nodes[np.argsort(np.linalg.norm(nodes[calc_nodes] - origin, axis=1))[:25]]
    fan_origin = near[_spread(nodes[near], 5)]
    for k in range(1, 6):
        phalanx = lm.bone_nodes[f"proximal_phalanx{k}"]
        ins = _snap(nodes, phalanx, lm[f"PP{k}_base_plantar"])
        area = atlas.FASCIA_TOTAL_AREA * atlas.FASCIA_BAND_SHARES[k - 1]
        el, w = spread_trusses(nodes, [(int(fan_origin[k - 1]), ins)], [(calc_nodes, phalanx)], disc(area), articular)
        trusses.append(TrussBlock(f"FASCIA{k}", el, material_from_dict(mats.fascia), area, weights=w))
    foot_bone_nodes = np.concatenate([lm.bone_nodes[b] for b in L.BONES if b not in L.CUT_BONES])
    muscles: list[MuscleLoad] = []
    shares = atlas.muscle_shares(cfg.loading.muscle_shares)
    foot_length = float(np.ptp(lm.frame.local(foot.nodes)[:, 0]))
    # the five extrinsic tendons glide over their bony pulleys (footfe.solver.cables): each is a
    # sliding cable from a free muscle end, MUSCLE_END mm up its line of action, through its via
    # points (bone nodes) to its insertion(s); the muscle force pulls the free end
    tendon_material = dataclasses.replace(material_from_dict(mats.tendon), smoothing=TRUSS_ROUNDING)
    tendons: list[SlidingCable] = []
    ends = []
    for name, r in tendon_routes(lm, foot_length).items():
        chain = [_snap(nodes, foot_bone_nodes, p) for p in r["points"]]
        chain = [c for i, c in enumerate(chain) if i == 0 or c != chain[i - 1]]
        d = r["pulley"] - nodes[chain[0]]
        d /= np.linalg.norm(d)
        end = len(nodes) + len(ends)
        ends.append(nodes[chain[0]] + MUSCLE_END * d)
        slips = []
        for bone_name in r["insertions"]:
            sheath = []
            if bone_name.startswith("distal"):
                # FHL and the FDL slips run in the toe's fibrous sheath under the proximal (and middle)
                # phalanx to the distal phalanx's plantar base (Delp's route: P6 under the toes, P7-P8
                # along them). Straight from the metatarsal head to the phalanx's tip, the tendon was
                # a bowstring across both toe joints: its pull compressed the toe like a column, the
                # hallux's distal phalanx turned 58-60 deg (52 of them adduction) on its interphalangeal
                # layer at the target (8 with the sheath) and swung sideways every other Newton
                # iteration from ~2 kN (coarse phantom; the baseline's iterations 111 -> 95)
                k = bone_name[-1]
                sheath = [_snap(nodes, lm.bone_nodes[f"proximal_phalanx{k}"], lm[f"PP{k}_plantar"])]
                if k != "1":
                    sheath.append(_snap(nodes, lm.bone_nodes[f"middle_phalanx{k}"], lm[f"MP{k}_plantar"]))
                target = lm[f"DP{k}_base_plantar"]
            else:
                target = lm[f"MTB{bone_name[-1]}"] if bone_name.startswith("metatarsal") else lm["navicular_tuberosity"]
            ins = _snap(nodes, lm.bone_nodes[bone_name], target)
            path = [end, *chain, *sheath, ins]
            slips.append([n for i, n in enumerate(path) if i == 0 or n != path[i - 1]])
        key = name.upper().replace(" ", "_")
        for k, path in enumerate(slips):  # the slips of one tendon share its cross-section
            tendons.append(SlidingCable(key if len(slips) == 1 else f"{key}_{k + 1}", np.array(path),
                                        tendon_material, atlas.TENDON_AREA / len(slips)))
        muscles.append(MuscleLoad(name, np.array([end]), d, shares[name]))
    # the tendons' via points and insertions press and pull their bones over a patch too
    tendon_patches = {}
    if footprint > 0:
        owner = {int(n): b for b in L.BONES for n in lm.bone_nodes[b]}
        for cab in tendons:
            for node in cab.path[1:]:  # (the free muscle end is no bone's)
                if int(node) not in tendon_patches:
                    patch = attachment_patch(nodes, lm.bone_nodes[owner[int(node)]], int(node), disc(atlas.TENDON_AREA),
                                             articular)
                    tendon_patches[int(node)] = (patch, np.full(len(patch), 1.0 / len(patch)))
    nodes = np.vstack([nodes, np.array(ends).reshape(-1, 3)])

    # ---- Achilles: force over the 30 proximal nodes, along the tendon axis
    cut_a = foot.node_sets.get("cut_achilles", np.zeros(0, np.int64))
    if len(cut_a) == 0:
        raise ModelError("the mesh has no Achilles tendon cut surface ('cut_achilles'); the gastrocnemius-soleus force needs it")
    cen = nodes[cut_a].mean(0)
    top = cut_a[np.argsort(np.linalg.norm(nodes[cut_a] - cen, axis=1))[: atlas.ACHILLES_LOAD_NODES]]
    ach_nodes = np.flatnonzero(np.isin(np.arange(nf), np.unique(foot.tets[lab == L.ACHILLES])))
    axis = cen - nodes[ach_nodes].mean(0)
    axis /= np.linalg.norm(axis)
    muscles.insert(0, MuscleLoad("gastrocnemius-soleus", top, axis, shares["gastrocnemius-soleus"]))

    # ---- boundary: tibia, fibula and the superior soft-tissue cut; the Achilles cut stays free
    cut_soft = foot.node_sets.get("cut_soft_tissue", np.zeros(0, np.int64))
    cut_soft = np.union1d(cut_soft, copy[np.isin(split, cut_soft)])  # the tissue's own copies at the cut
    fixed = np.unique(np.concatenate([lm.bone_nodes["tibia"], lm.bone_nodes["fibula"],
                                      np.unique(foot.tets[(lab == L.LABELS["tibia"]) | (lab == L.LABELS["fibula"])]),
                                      cut_soft]))
    # the soft tissue right round the Achilles moves with it: fixing it next to the loaded tendon
    # would shear millimetre-sized elements inside out
    if cfg.loading.achilles_free_radius > 0:
        near_ach = cKDTree(nodes[ach_nodes]).query(nodes[fixed], distance_upper_bound=cfg.loading.achilles_free_radius)[0]
        fixed = fixed[~np.isfinite(near_ach) | np.isin(fixed, lm.bone_nodes["tibia"]) | np.isin(fixed, lm.bone_nodes["fibula"])]
    fixed = np.setdiff1d(fixed, ach_nodes)
    surfaces = {k.upper(): Surface(k.upper(), v) for k, v in foot.surfaces.items() if len(v)}
    pairs = []
    joint = Interaction("CARTILAGE", ElasticFoundation(foundation_modulus(cfg.materials.cartilage_modulus,
                                                                          cfg.materials.cartilage_poisson),
                                                       stop_stiffness=cfg.materials.bone_contact_stiffness,
                                                       smoothing=JOINT_ROUNDING,
                                                       penetration_tol=cfg.materials.bone_penetration_tol or 0.1))
    for a in L.ARTICULATIONS:
        ms, ss = f"{a.name}__{a.master}".upper(), f"{a.name}__{a.slave}".upper()
        if ms in surfaces and ss in surfaces:
            # renewed each increment: the talus turns 4-8 deg in the mortise by TMF 0.9-1.5 kN; held
            # on its first facets the talocrural contact would resist that with F r sin(theta), an
            # estimated 1.6 N m at 1174 N, r 20 mm and 4 deg (see ContactPair.renew_each_increment)
            pairs.append(ContactPair(a.name.upper(), ss, ms, joint, small_sliding=True, renew_each_increment=True,
                                     two_pass=cfg.materials.joint_two_pass))
    ground = np.zeros(0, np.int64)
    if pad is not None:
        for k, v in pad.surfaces.items():
            surfaces[k.upper()] = Surface(k.upper(), v + nf)
        ground = np.unique(pad.surfaces["pad_bottom"]) + nf
        # surface to surface: under the hallux the pad folds, its top facets' normals differ by up
        # to 5 deg, and a skin node crossing a facet edge turned its whole force (and its stick /
        # slip state) every iteration: node to surface left Newton cycling at |R| 0.3-4 N
        # (10-11 iterations per increment, accepted by the force norm); with 7 points per skin
        # facet each crossing moves 1/7 of the force and the residual falls to 1e-5 N in 7-8
        # (measured on the coarse phantom, benchmarks/bench_pushoff.py: 244 s instead of 533 s)
        pairs.append(ContactPair("FOOT_PAD", "PLANTAR_SKIN", "PAD_TOP",
                                 Interaction("SKIN_PAD", Hard(), Coulomb(cfg.friction.mu, tangent=cfg.friction.tangent, rounding=cfg.friction.rounding)), adjust=PAD_ADJUST,
                                 formulation="SURFACE TO SURFACE"))
    # nodes that only belonged to removed joint-bridging tissue carry nothing: hold them
    used = np.zeros(len(nodes), bool)
    for b in blocks:
        used[b.elements.ravel()] = True
    for t in trusses:
        used[t.elements.ravel()] = True
    for c in tendons:
        used[c.path] = True
    orphans = np.flatnonzero(~used)
    fixed = np.union1d(fixed, orphans)
    # tension-only members start exactly at their slack length: round that kink (see TRUSS_ROUNDING)
    trusses = [dataclasses.replace(t, material=dataclasses.replace(t.material, smoothing=TRUSS_ROUNDING))
               if getattr(t.material, "no_compression", False) else t for t in trusses]
    model = Model(nodes, blocks, trusses, steps=[], element_sets=elsets, surfaces=surfaces, contact_pairs=pairs,
                  node_sets={"FIXED": fixed, "GROUND": ground, **{k.upper(): v for k, v in foot.node_sets.items()}},
                  heading="footfe push-off model", check_unreferenced=False)
    info = {"ligament_elements": len(lig_pairs), "joint_bridging_tets_removed": int(bridges.sum()), "achilles_glide_nodes": len(split), "contact_pairs": len(pairs), "nodes": len(nodes),
            "tets": {b.name: len(b.elements) for b in blocks}, "foot_length_mm": foot_length}
    info["tendons"] = {c.name: len(c.path) - 2 for c in tendons}  # via points per tendon (slip)
    return FootModel(model, lm, muscles, ground, fixed, cables, info, tendons=tendons, tendon_patches=tendon_patches)
