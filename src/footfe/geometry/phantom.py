"""A deterministic built-in right-foot phantom: label volume + synthetic CT (HU) + affine.

The phantom is what a scanner pipeline would hand over (a label volume and a CT in Hounsfield units
on a regular grid, 0.5 mm by default), so it goes through exactly the same meshing pipeline as a scan.

Frame (the footfe "foot frame", right-handed, mm): x anterior (heel -> toes), y medial for a right foot
(lateral for a left one), z superior; z = 0 is the ground the unloaded foot rests on, x = 0 the back
of the heel. The affine maps voxel indices (i, j, k) to (x, y, z) of the voxel centre.

Construction: every bony part is a smooth union of a few exact (or near-exact) signed-distance
primitives -- round cones for shafts, spheres for heads, ellipsoids and rounded boxes for bases and
tarsals -- placed along each ray. Bones are placed so that articulating neighbours overlap; the
overlap is then split by the carving ``A' = A and (phi_A - phi_B < -gap)``, which leaves the two
facing surfaces exactly ``gap`` apart (1.1 mm by default: measured on the voxels or the mesh this reads 1.2-1.6 mm, as the
facing region includes where the surfaces diverge) and no two bones closer than that anywhere.
The soft tissue is a smooth union of heel, midfoot, ball, toe and leg primitives plus every bone
dilated by 3 mm, flattened where it reaches the ground plane; the leg is cut flat
``leg_cut_above_ankle`` above the talar dome; the Achilles tendon is a flattened band from the
posterior calcaneus to the cut.

Sizes and placement are typical adult-male figures, scaled by ``foot_length / 250 mm``:
- foot length ~250 mm, calcaneal pitch ~20 deg and first-metatarsal declination ~20-25 deg (issue 4 /
  MODEL_SPEC targets; normal radiographic ranges as in e.g. Gentili et al. 1996, Am J Roentgenol
  166:1491, and Lamm et al. 2016);
- metatarsal lengths M1-M5 about 63, 76, 71, 69, 70 mm and the metatarsal parabola (M2 longest,
  M1 ~ M3, then M4, M5), as commonly reported in anatomical series (e.g. Kaipel et al. 2011 -
  approximate);
- phalanx lengths: hallux proximal ~30, distal ~23 mm; lesser proximal 26-20, middle 11-8,
  distal 10-8 mm (standard anatomy texts, approximate);
- plantar soft tissue ~15 mm under MTH2 and ~17 mm under the calcaneus (issue 4 targets; cf. the
  ultrasound heel-pad thickness of 16-18 mm in Prichasuk 1994);
- ankle joint centre and Achilles insertion placed near the Delp (1990)/OpenSim gait2392 positions
  scaled by 0.94 (see shared/reference/TENDON_ROUTES.md), re-expressed in this frame.
These are plausible averages for a shape phantom, not a measured subject.

Example
-------
>>> from footfe.geometry.phantom import PhantomParams, make_phantom
>>> ph = make_phantom(PhantomParams(voxel_mm=1.5))
>>> ph.labels.shape == ph.ct.shape and ph.labels.dtype.name == "uint8"
True
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass, field
from math import radians, cos, tan

import numpy as np
from scipy import ndimage

from footfe.errors import FootFEError
from footfe.geometry import labels as L
from footfe.geometry.sdf import (Cylinder, Difference, Ellipsoid, Intersection, Primitive, RoundBox, RoundCone, Sphere,
                                 Union, direction, frame)


class PhantomError(FootFEError, ValueError):
    """Phantom parameters are out of their plausible range."""


#: mm (x the phantom's scale) over which an articular surface's carve rises back past its margin
ARTICULAR_RAMP = 3.0


@dataclass(frozen=True)
class PhantomParams:
    """Parameters of the built-in phantom (lengths in mm, angles in degrees).

    foot_length: heel-to-toe length of the skin; every length scales with it (250 mm = reference).
    calcaneal_pitch: angle of the calcaneal inferior border to the ground.
    mt1_declination: angle of the first metatarsal axis to the ground (lesser rays decrease from it).
    heel_pad, forefoot_pad: plantar soft-tissue thickness under the calcaneus / MTH2.
    joint_gap: separation of articulating bone surfaces.
    plafond_rim: blend radius of the plafond's rims, where the mortise cut meets the distal tibia
    (0 = sharp). Session 17's augmented two-pass joints needed ~3 mm (at a sharp rim their first
    update inverted a talar element under the posterior-medial rim); with the talocrural recess
    (session 29) the augmented defaults run with 0.
    articular_margin: how far past its partner's rim (mm, as the distance to the partner) an
    articulating bone's surface stays carved by half the gap, then rises back over
    ``ARTICULAR_RAMP`` mm (0: the carve ends where the surfaces are a gap apart, leaving each bone
    half a gap proud just past its partner's rim). The talus turns 15.7 deg in the mortise under
    the push-off (about 5 mm of the trochlea's arc) and the trochlea's cartilage covers more arc
    than the plafond does for that reason; the proud band had turned under the plafond and
    carried the ankle's 4.3 kN on one line of nodes (683 MPa, 0.68 mm into the tibia).
    side: "right" or "left" (left = mirror image in y).
    voxel_mm: voxel edge (isotropic).
    noise_hu, seed: Gaussian CT noise (HU) and its seed (the phantom is deterministic).
    """

    foot_length: float = 250.0
    calcaneal_pitch: float = 20.0
    mt1_declination: float = 22.0
    heel_pad: float = 17.0
    forefoot_pad: float = 15.0
    joint_gap: float = 1.1
    plafond_rim: float = 0.0
    articular_margin: float = 7.0
    leg_cut_above_ankle: float = 90.0
    side: str = "right"
    voxel_mm: float = 0.5
    noise_hu: float = 15.0
    seed: int = 0

    def validate(self) -> None:
        checks = [
            (180 <= self.foot_length <= 320, "foot_length must be 180-320 mm"),
            (5 <= self.calcaneal_pitch <= 35, "calcaneal_pitch must be 5-35 deg"),
            (10 <= self.mt1_declination <= 35, "mt1_declination must be 10-35 deg"),
            (8 <= self.heel_pad <= 30, "heel_pad must be 8-30 mm"),
            (6 <= self.forefoot_pad <= 25, "forefoot_pad must be 6-25 mm"),
            (0.5 <= self.joint_gap <= 3.0, "joint_gap must be 0.5-3 mm"),
            (0.0 <= self.plafond_rim <= 6.0, "plafond_rim must be 0-6 mm"),
            (0.0 <= self.articular_margin <= 12.0, "articular_margin must be 0-12 mm"),
            (40 <= self.leg_cut_above_ankle <= 200, "leg_cut_above_ankle must be 40-200 mm"),
            (self.side in ("right", "left"), "side must be 'right' or 'left'"),
            (0.2 <= self.voxel_mm <= 2.0, "voxel_mm must be 0.2-2 mm"),
        ]
        bad = [msg for ok, msg in checks if not ok]
        if bad:
            raise PhantomError("invalid phantom parameters: " + "; ".join(bad))


@dataclass
class Phantom:
    """A phantom volume. ``labels[i, j, k]`` (uint8, see footfe.geometry.labels) and ``ct`` (int16 HU)
    at voxel centres ``affine @ (i, j, k, 1)`` (mm). ``landmarks`` are named points (mm)."""

    labels: np.ndarray
    ct: np.ndarray
    affine: np.ndarray
    params: PhantomParams
    landmarks: dict = field(default_factory=dict)

    @property
    def spacing(self) -> tuple[float, float, float]:
        return tuple(float(v) for v in np.abs(np.diag(self.affine)[:3]))

    def save_nifti(self, folder) -> tuple[str, str]:
        """Write ``labels.nii.gz`` and ``ct.nii.gz`` (HU) into ``folder``; returns their paths."""
        from pathlib import Path
        from footfe.geometry.scan import Volume, write_nifti
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        lp, cp = folder / "labels.nii.gz", folder / "ct.nii.gz"
        write_nifti(Volume(self.labels, self.affine), lp)
        write_nifti(Volume(self.ct, self.affine), cp)
        return str(lp), str(cp)


# ----------------------------------------------------------------------------------------------
# the skeleton layout

def _ray_bones(p: PhantomParams) -> tuple[dict[str, Primitive], dict]:
    """Primitives of the 30 bones and the Achilles tendon, plus landmarks, for a right foot."""
    s = p.foot_length / 250.0
    bones: dict[str, Primitive] = {}
    lm: dict[str, np.ndarray] = {}
    ov = 1.5 * s  # designed overlap at articulations (carved back to the gap afterwards)

    # --- metatarsals: head centre (x, y, z-above-pad), length, head/shaft/base radii, declination
    decl = [p.mt1_declination, p.mt1_declination - 3, p.mt1_declination - 7,
            p.mt1_declination - 11, p.mt1_declination - 15]
    head_xy = [(187, 30), (192, 12), (186, -5), (178, -21), (168, -36)]
    base_y = [22, 8, -5, -16, -27]
    length = [63, 76, 71, 69, 72]
    r_head = [9.5, 7.0, 6.6, 6.4, 6.4]
    r_shaft = [6.5, 4.6, 4.4, 4.4, 4.8]
    base_half = [(8, 9, 12), (7, 6.5, 9), (7, 6.5, 8.5), (7, 6.5, 8), (7, 7.5, 7.5)]
    head_z = [p.forefoot_pad + 11.0, p.forefoot_pad + 7.0, p.forefoot_pad + 6.8,
              p.forefoot_pad + 6.4, p.forefoot_pad + 5.0]
    mt_axis, mt_p0, mt_head = [], [], []
    for i in range(5):
        hc = np.array([head_xy[i][0] * s, head_xy[i][1] * s, head_z[i]])
        lh = length[i] * s * cos(radians(decl[i]))
        yaw = np.degrees(np.arcsin(np.clip((head_xy[i][1] - base_y[i]) * s / lh, -0.5, 0.5)))
        u = direction(-decl[i], yaw)
        p1 = hc + r_head[i] * s * u
        p0 = p1 - length[i] * s * u
        bh = np.array(base_half[i]) * s
        base_c = p0 + bh[0] * u
        parts = [
            Sphere(tuple(hc), r_head[i] * s),
            RoundCone(tuple(base_c), tuple(hc), r_shaft[i] * s * 1.15, r_shaft[i] * s),
            RoundBox(tuple(base_c), tuple(bh), 3.0 * s, frame(u)),
        ]
        if i == 4:  # styloid process of the 5th metatarsal (peroneus brevis insertion)
            tub = p0 + 4 * s * u + np.array([0, -7 * s, -3 * s])
            parts.append(Ellipsoid(tuple(tub), (9 * s, 6 * s, 5 * s), frame(u)))
            lm["mt5_tuberosity"] = tub
        bones[f"metatarsal{i + 1}"] = Union(parts, k=3.0 * s)
        mt_axis.append(u)
        mt_p0.append(p0)
        mt_head.append(hc)
        lm[f"mth{i + 1}"] = hc
    # sesamoids under the first metatarsal head
    for name, dy in (("sesamoid_medial", 6.5), ("sesamoid_lateral", -6.0)):
        c = mt_head[0] + np.array([-2 * s, dy * s, -10.0 * s])
        bones[name] = Ellipsoid(tuple(c), (6.0 * s, 4.5 * s, 3.8 * s), frame(mt_axis[0]))

    # --- phalanges: chained from each metatarsal head along the toe
    pp_len = [30, 26, 24, 22, 20]
    mp_len = [0, 11, 10, 9, 8]
    dp_len = [23, 10, 9, 9, 8]
    r_ph = [6.0, 4.2, 4.0, 3.8, 3.6]
    # the hallux's interphalangeal joint flexed 6 deg (a nearly straight great toe, as it stands);
    # flexed 18 deg, its distal phalanx pointed 30 deg down and its tip dug into 4.6 mm of pulp,
    # which the push-off crushed between bone and pad by TMF 2.1 kN (the solve stalled there).
    # The lesser toes keep a flexed PIP joint (20 deg) but their DIP joints are flexed 2-4 deg, not
    # 8-10: curled further, their tips dug into the pulp the same way by TMF 3.8 kN.
    toe_pitch = [(-12, -20, -18), (-8, -28, -30), (-8, -28, -30), (-8, -28, -30), (-8, -26, -30)]
    toe_yaw = [-2, 0, -2, -4, -6]
    for i in range(5):
        start = mt_head[i] + (r_head[i] * s - 2.5 * ov) * direction(toe_pitch[i][0], toe_yaw[i])
        segs = [("proximal_phalanx", pp_len[i], toe_pitch[i][0])]
        if i > 0:
            segs.append(("middle_phalanx", mp_len[i], toe_pitch[i][1]))
        segs.append(("distal_phalanx", dp_len[i], toe_pitch[i][2]))
        r = r_ph[i] * s
        for j, (kind, ln, pitch) in enumerate(segs):
            u = direction(pitch, toe_yaw[i])
            ln = ln * s
            a = start
            b = start + ln * u
            if kind == "proximal_phalanx":
                # exact-distance primitives only, so that the carved joint space is the set gap
                parts = [RoundCone(tuple(a + 1.1 * r * u), tuple(b - 0.7 * r * u), 1.4 * r, 0.85 * r)]
            elif kind == "middle_phalanx":
                parts = [RoundCone(tuple(a + 0.8 * r * u), tuple(b - 0.7 * r * u), 1.05 * r, 0.8 * r)]
            else:
                tip_r = 0.75 * r if i else 0.85 * r
                parts = [RoundCone(tuple(a + 0.8 * r * u), tuple(b - tip_r * u), 0.95 * r, tip_r)]
            bones[f"{kind}{i + 1}"] = Union(parts, k=2.0 * s) if len(parts) > 1 else parts[0]
            start = b - ov * u
            if kind == "distal_phalanx":
                lm[f"toe{i + 1}_tip"] = b

    # --- cuneiforms and cuboid: proximal of the metatarsal bases
    nav_c = np.array([100 * s, 12 * s, p.forefoot_pad + 31 * s])
    cune = [("medial_cuneiform", 0, (8.0, 13.0)), ("intermediate_cuneiform", 1, (6.5, 10.5)),
            ("lateral_cuneiform", 2, (7.5, 10.5))]
    for name, i, (hy, hz) in cune:
        u = mt_axis[i]
        distal = mt_p0[i] + ov * u
        # proximal end reaches a few mm into the navicular's distal face
        proximal = np.array([nav_c[0] + 5 * s, distal[1], distal[2] + 0.0])
        proximal[2] = distal[2] + (distal[0] - proximal[0]) * tan(radians(decl[i] * 0.6))
        c = 0.5 * (distal + proximal)
        half = 0.5 * np.linalg.norm(distal - proximal)
        ax = distal - proximal
        zc = c.copy()
        if i == 0:
            zc[2] -= 3.5 * s
        bones[name] = RoundBox(tuple(zc), (half, hy * s, hz * s), 3.0 * s, frame(ax))
    cub_c = np.array([99 * s, -21 * s, p.forefoot_pad + 16.5 * s])
    cub_ax = direction(10, -8)
    # the cuboid's proximal (calcaneal) facet rises to meet the calcaneus's anterior process, so the
    # calcaneocuboid joint spans the height of both bones (without it the two met in an 8 mm strip
    # on the cuboid's dorsal edge, 130 mm^2, and the cuboid hinged about it)
    bones["cuboid"] = Union([
        RoundBox(tuple(cub_c), (16.0 * s, 11.5 * s, 10.0 * s), 4.0 * s, frame(cub_ax)),
        Ellipsoid(tuple(cub_c + np.array([6 * s, -4 * s, -2 * s])), (10 * s, 10 * s, 8 * s), frame(cub_ax)),
        Ellipsoid(tuple(cub_c + np.array([-9 * s, 1 * s, 9 * s])), (9 * s, 9.5 * s, 9 * s), frame(cub_ax)),
    ], k=3 * s)
    # navicular: a disc, lower medially (tuberosity)
    bones["navicular"] = Union([
        Ellipsoid(tuple(nav_c), (9.0 * s, 19.0 * s, 13.0 * s), frame(direction(20, 0), roll_deg=-25)),
        Ellipsoid(tuple(nav_c + np.array([-2 * s, 15 * s, -8 * s])), (7 * s, 7 * s, 7 * s)),
    ], k=3 * s)
    lm["navicular_tuberosity"] = nav_c + np.array([-2 * s, 20 * s, -10 * s])

    # --- talus and calcaneus
    heel_z = p.heel_pad
    # talar body centre (x, y; z below): the ankle centre sits 56 mm in front of the back of the heel
    # bone's 10 mm, as Delp's ankle is 48.8 mm in front of the posterior-inferior calcaneus (x 0.94);
    # with the Achilles on the back of the calcaneus this gives its ~40 mm moment arm (in vivo 40-55)
    tb = np.array([55 * s, 4 * s, 0.0])
    dome_top = heel_z + 61 * s
    tb[2] = dome_top - 15 * s
    head_c = nav_c + np.array([-14 * s, -2 * s, 1 * s])
    # talar trochlea: a cylinder about the medio-lateral ankle axis (sagittal radius ~18-21 mm,
    # width ~28 mm in adult tali), kept above the subtalar facets; the tibia is cut by the same
    # cylinder below, so the mortise is congruent and the joint turns about this axis instead of
    # sliding (an incongruent dome let the talus slide 2 mm and moved the contact off the axis)
    r_troch = 18 * s
    axis_c = np.array([tb[0], tb[1], dome_top - r_troch])
    trochlea = Cylinder(tuple(axis_c), r_troch, 14 * s, 2.5 * s, frame((0.0, 1.0, 0.0)))
    bones["talus"] = Union([
        Union([
            Ellipsoid(tuple(tb), (16 * s, 13.5 * s, 12 * s), frame(direction(8, 8))),
            RoundCone(tuple(tb + np.array([8 * s, 2 * s, -1 * s])), tuple(head_c), 11 * s, 10 * s),
            Sphere(tuple(head_c), 12.5 * s),
            Ellipsoid(tuple(tb + np.array([-4 * s, -8 * s, -8 * s])), (10 * s, 8 * s, 7 * s)),  # lateral process
        ], k=3 * s),
        Intersection([trochlea, RoundBox(tuple(axis_c + np.array([0, 0, 10 * s])), (30 * s, 30 * s, 16 * s), 0.0)]),
    ], k=0.0)
    lm["ankle_centre"] = tb + np.array([0, 0, 4 * s])
    lm["talar_dome_top"] = np.array([tb[0], tb[1], dome_top])
    pitch = radians(p.calcaneal_pitch)
    tub = np.array([26 * s, -3 * s, heel_z])    # plantar-most point of the calcaneal tuberosity
    ant_inf_x = 84 * s                            # anterior-inferior calcaneus on the pitch line
    ant_inf = np.array([ant_inf_x, -15 * s, heel_z + (ant_inf_x - tub[0]) * tan(pitch)])
    post = Ellipsoid((tub[0] + 2 * s, tub[1], heel_z + 21 * s), (18 * s, 15 * s, 21 * s),
                     frame(direction(-10, 0)))
    body_a = np.array([tub[0] + 6 * s, -4 * s, heel_z + 20 * s])
    ant_c = ant_inf + np.array([-4 * s, 0, 11 * s])
    body = RoundCone(tuple(body_a), tuple(ant_c), 17 * s, 11.5 * s)
    antp = Ellipsoid(tuple(ant_c), (10 * s, 12 * s, 11 * s), frame(direction(p.calcaneal_pitch * 0.5, -12)))
    sust = Ellipsoid((tb[0] + 8 * s, 12 * s, tb[2] - 15 * s), (12 * s, 9 * s, 5 * s))
    bones["calcaneus"] = Union([post, body, antp, sust], k=4 * s)
    lm["calcaneal_tuberosity"] = tub
    lm["calcaneus_anterior_inferior"] = ant_inf

    # --- tibia and fibula up to the cut
    z_cut = dome_top + p.leg_cut_above_ankle
    plafond = np.array([tb[0] + 2 * s, tb[1] + 2 * s, dome_top + 9 * s])
    # distal tibia: a block whose lower face (13 mm above the axis) leaves a plafond arc of
    # about +/- 45 deg over the trochlea once the trochlea's cylinder is cut out of it
    block_bottom = axis_c[2] + 13 * s
    bones["tibia"] = Difference(Union([
        RoundBox((plafond[0], plafond[1], 0.5 * (block_bottom + plafond[2] + 8 * s)),
                 (20 * s, 19 * s, 0.5 * (plafond[2] + 8 * s - block_bottom)), 4 * s),
        RoundCone(tuple(plafond + np.array([0, 0, 4 * s])), (tb[0] - 2 * s, tb[1] + 2 * s, z_cut + 10), 17 * s, 12.5 * s),
        # medial malleolus: its tip ~8 mm above the sustentaculum tali (the deltoid ligament spans it)
        Ellipsoid((tb[0] + 2 * s, tb[1] + 17.5 * s, dome_top - 4 * s), (9 * s, 5.5 * s, 13 * s)),
    ], k=4 * s), trochlea, k=p.plafond_rim * s)
    # lateral malleolus: beside the talus, its tip clear of the calcaneus (no bone-bone contact there)
    lat = np.array([tb[0] - 5 * s, tb[1] - 21.0 * s, dome_top - 7 * s])
    bones["fibula"] = Union([
        Ellipsoid(tuple(lat), (9 * s, 6.5 * s, 12 * s)),
        RoundCone(tuple(lat + np.array([0, 0, 8 * s])), (lat[0] - 4 * s, lat[1] - 1 * s, z_cut + 10), 7 * s, 6.5 * s),
    ], k=3 * s)
    lm["medial_malleolus"] = np.array([tb[0] + 2 * s, tb[1] + 23 * s, dome_top - 10 * s])
    lm["lateral_malleolus"] = lat + np.array([0, -6.5 * s, -6 * s])

    # --- Achilles tendon (flattened band; evaluated in a y-stretched space)
    ins = np.array([tub[0] - 15 * s, -3 * s, heel_z + 22 * s])
    lm["achilles_insertion"] = ins
    ach = _Flat(Union([
        RoundCone(tuple(ins), (ins[0] + 1 * s, ins[1], ins[2] + 25 * s), 6 * s, 4.0 * s),
        RoundCone((ins[0] + 1 * s, ins[1], ins[2] + 25 * s), (ins[0] + 12 * s, ins[1] + 1 * s, z_cut + 10), 4.0 * s, 4.5 * s),
    ], k=3 * s), centre_y=ins[1], stretch=0.45)
    lm["z_cut"] = np.array([0.0, 0.0, z_cut])
    return bones, {"landmarks": lm, "achilles": ach, "z_cut": z_cut, "mt_head": mt_head,
                   "r_head": r_head, "s": s}


@dataclass
class _Flat(Primitive):
    """A primitive widened in y by 1/stretch (an approximate distance: used for the tendon only)."""

    inner: Primitive
    centre_y: float
    stretch: float

    def sdf(self, x, y, z):
        return self.inner.sdf(x, self.centre_y + (y - self.centre_y) * self.stretch, z)

    def bounds(self):
        lo, hi = self.inner.bounds()
        lo, hi = lo.copy(), hi.copy()
        lo[1] = self.centre_y + (lo[1] - self.centre_y) / self.stretch
        hi[1] = self.centre_y + (hi[1] - self.centre_y) / self.stretch
        return lo, hi


def _envelope(p: PhantomParams, info: dict) -> list[Primitive]:
    """Primitives of the skin envelope (before the union with the dilated bones)."""
    s = info["s"]
    z_cut = info["z_cut"]
    lm = info["landmarks"]
    mth = info["mt_head"]
    rh = info["r_head"]
    ank = lm["ankle_centre"]
    prims: list[Primitive] = [
        # heel pad: bottom slightly below the ground (flattened there), back at x = 0
        Ellipsoid((33 * s, -3 * s, 31 * s), (33 * s, 28 * s, 32 * s)),
        # midfoot: lifted medially (arch), nearly on the ground laterally
        Ellipsoid((105 * s, -4 * s, 36 * s), (70 * s, 35 * s, 33 * s), frame(direction(0, -4), roll_deg=-8)),
        Ellipsoid((110 * s, 6 * s, 46 * s), (60 * s, 30 * s, 24 * s)),
        # leg up to the cut
        # (its back stays behind the Achilles tendon, which runs ~40 mm behind the ankle centre)
        RoundCone((ank[0] - 14 * s, ank[1] - 1 * s, ank[2] - 6 * s), (ank[0] - 14 * s, ank[1] - 2 * s, z_cut + 20),
                  40 * s, 35 * s),
    ]
    # ball of the foot: capsule across the metatarsal heads, its bottom just below the ground
    ra, rb = 0.5 * (mth[0][2] + 8 * s + 9.5 * s + 1.0), 0.5 * (mth[4][2] + 6 * s + 6.4 * s + 1.0)
    a = np.array([mth[0][0] + 2 * s, mth[0][1] + 9.5 * s + 8 * s - ra, ra - 1.0])
    b = np.array([mth[4][0], mth[4][1] - 6.4 * s - 7 * s + rb, rb - 1.0])
    prims.append(RoundCone(tuple(a), tuple(b), ra, rb))
    r2 = 0.5 * (mth[1][2] + 7 * s + 7 * s + 1.0)
    c2 = np.array([mth[1][0], mth[1][1], r2 - 1.0])
    prims.append(RoundCone(tuple(c2), tuple(c2 + np.array([-35 * s, -4 * s, 6 * s])), r2, r2))
    # toes; each toe's pulp reaches the ground under its distal phalanx (the capsule's end sits
    # 1 mm below the ground and is flattened there): about 8 mm of pulp under the hallux's
    # distal phalanx and 7-10 mm under the lesser toes' (was 4.5-6 mm, 2-5 mm off the ground)
    for i in range(5):
        tip = lm[f"toe{i + 1}_tip"]
        r_tip = 6.5 * s if i == 0 else 5.0 * s
        end = tip - np.array([r_tip * 0.35, 0, 0])
        end[2] = r_tip - 1.0
        prims.append(RoundCone(tuple(mth[i]), tuple(end), rh[i] * s + 5 * s, r_tip))
    return prims


# ----------------------------------------------------------------------------------------------
# evaluation on the grid

def _grid(p: PhantomParams, info: dict, env: list[Primitive]):
    h = p.voxel_mm
    lo = np.min([q.bounds()[0] for q in env], axis=0)
    hi = np.max([q.bounds()[1] for q in env], axis=0)
    lo[2], hi[2] = 0.0, info["z_cut"]
    lo -= 2.0 * h + 8.0
    hi += 2.0 * h + 8.0
    lo[2], hi[2] = -2.0 * h, info["z_cut"] + 2.0 * h
    n = np.ceil((hi - lo) / h).astype(int) + 1
    origin = lo
    return origin, n


def _axes(origin, n, h, lo_idx=None, hi_idx=None):
    lo_idx = np.zeros(3, int) if lo_idx is None else lo_idx
    hi_idx = n if hi_idx is None else hi_idx
    xs = [(origin[d] + h * np.arange(lo_idx[d], hi_idx[d])).astype(np.float32) for d in range(3)]
    return xs[0][:, None, None], xs[1][None, :, None], xs[2][None, None, :]


def _box_idx(prim: Primitive, origin, n, h, pad: float):
    lo, hi = prim.bounds()
    i0 = np.clip(np.floor((lo - pad - origin) / h).astype(int), 0, n)
    i1 = np.clip(np.ceil((hi + pad - origin) / h).astype(int) + 1, 0, n)
    return i0, i1


def make_phantom(params: PhantomParams | None = None) -> Phantom:
    """Build the phantom: labels (uint8), CT (int16 HU) and the voxel-to-mm affine.

    Runs in ~10-20 s and ~1-2 GB at 0.5 mm (about 35 M voxels); vectorised per bone over its own
    bounding box, and per primitive box over the skin envelope. Deterministic for equal ``params``.
    """
    p = params or PhantomParams()
    p.validate()
    h = float(p.voxel_mm)
    g = float(p.joint_gap)
    bones, info = _ray_bones(p)
    env_prims = _envelope(p, info)
    origin, n = _grid(p, info, env_prims)
    z_cut = info["z_cut"]

    # bone distance fields, each on its own padded box
    margin = float(p.articular_margin) * info["s"]
    ramp = ARTICULAR_RAMP * info["s"] if margin > 0 else 0.0
    # the fields must reach past the margin's ramp on both sides: a carve cut off at a box's edge
    # would leave a step of its own
    pad = g + 4.0 + margin + ramp
    articulating = {frozenset((a.master, a.slave)) for a in L.ARTICULATIONS}
    crops: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for name in L.BONES:
        i0, i1 = _box_idx(bones[name], origin, n, h, pad)
        x, y, z = _axes(origin, n, h, i0, i1)
        d = bones[name].sdf(x, y, z)
        d = np.maximum(d, (z - z_cut).astype(np.float32))  # cut at the leg
        crops[name] = (i0, i1, d)
    # carve every overlapping / near pair to the gap, using the uncarved fields on both sides
    carved = {k: v[2].copy() for k, v in crops.items()}
    names = list(L.BONES)
    for a_i, a in enumerate(names):
        a0, a1, da = crops[a]
        for b in names[a_i + 1:]:
            b0, b1, db = crops[b]
            lo, hi = np.maximum(a0, b0), np.minimum(a1, b1)
            if np.any(hi <= lo):
                continue
            sa = tuple(slice(lo[d] - a0[d], hi[d] - a0[d]) for d in range(3))
            sb = tuple(slice(lo[d] - b0[d], hi[d] - b0[d]) for d in range(3))
            fa, fb = da[sa], db[sb]
            if not ((fa < g).any() and (fb < g).any()):
                continue
            # depth of the carve at each point (phi_A + phi_B: how far apart the raw surfaces are
            # there): half the gap plus half the overlap where they touch or overlap, so the carved
            # surfaces lie exactly the gap apart; past the partner's rim an articular surface stays
            # half a gap down for `margin`, then rises back over `ramp` (see PhantomParams)
            q = fa + fb
            depth = 0.5 * (g - q)
            if margin > 0 and frozenset((a, b)) in articulating:
                depth = np.maximum(depth, 0.5 * g * np.clip((margin + ramp - q) / ramp, 0.0, 1.0))
            carved[a][sa] = np.maximum(carved[a][sa], fa + depth)
            carved[b][sb] = np.maximum(carved[b][sb], fb + depth)

    labels = np.zeros(tuple(n), np.uint8)
    bone_min = np.full(tuple(n), 1e3, np.float32)
    for name in L.BONES:
        i0, i1, _ = crops[name]
        sl = tuple(slice(i0[d], i1[d]) for d in range(3))
        d = carved[name]
        labels[sl][d < 0] = L.LABELS[name]
        np.minimum(bone_min[sl], d, out=bone_min[sl])

    # skin envelope: each primitive on its own box (+ blend margin); far away it cannot matter
    ach = info["achilles"]
    kb = 8.0 * info["s"]
    env = np.full(tuple(n), 1e3, np.float32)
    for q in env_prims:
        i0, i1 = _box_idx(q, origin, n, h, kb + 1.0)
        sl = tuple(slice(i0[d], i1[d]) for d in range(3))
        env[sl] = _smin(env[sl], q.sdf(*_axes(origin, n, h, i0, i1)), kb)
    env = _smin(env, bone_min - 3.0, 4.0)
    _, _, zz = _axes(origin, n, h)
    np.maximum(env, -zz, out=env)             # flat where the foot meets the ground
    np.maximum(env, zz - np.float32(z_cut), out=env)   # leg cut
    soft = (env < 0) & (labels == 0)
    del env
    ach_d = np.full(tuple(n), 1e3, np.float32)
    i0, i1 = _box_idx(ach, origin, n, h, 1.0)
    sl = tuple(slice(i0[d], i1[d]) for d in range(3))
    ach_d[sl] = ach.sdf(*_axes(origin, n, h, i0, i1))
    is_ach = soft & (ach_d < 0)
    del ach_d
    labels[soft] = L.SOFT_TISSUE
    labels[is_ach] = L.ACHILLES
    # CT grey values (before blur/noise): air, soft tissue, tendon, cortical shell, cancellous core
    ct_base = np.full(tuple(n), -1000.0, np.float32)
    ct_base[soft] = 30.0
    ct_base[is_ach] = 90.0
    del soft, is_ach
    bone = (labels >= 1) & (labels <= len(L.BONES))
    ct_base[bone] = 350.0
    ct_base[bone & (bone_min > -1.5)] = 1300.0
    del bone_min, bone

    # partial-volume blur and deterministic noise
    ct = ndimage.gaussian_filter(ct_base, sigma=0.25 / h, mode="nearest")
    del ct_base
    if p.noise_hu > 0:
        rng = np.random.default_rng(p.seed)
        ct += rng.standard_normal(ct.shape, dtype=np.float32) * np.float32(p.noise_hu)
    ct = np.clip(np.rint(ct), -1024, 3071).astype(np.int16)

    # crop to the foot plus a background margin of 3 voxels
    nz_idx = [np.flatnonzero(labels.any(axis=ax)) for ax in ((1, 2), (0, 2), (0, 1))]
    c0 = np.array([max(0, v[0] - 3) for v in nz_idx])
    c1 = np.array([min(n[d], v[-1] + 4) for d, v in enumerate(nz_idx)])
    crop = tuple(slice(c0[d], c1[d]) for d in range(3))
    labels, ct = np.ascontiguousarray(labels[crop]), np.ascontiguousarray(ct[crop])
    origin = origin + c0 * h
    n = c1 - c0
    affine = np.eye(4)
    affine[:3, :3] = np.diag([h, h, h])
    affine[:3, 3] = origin
    lm = {k: np.asarray(v, float) for k, v in info["landmarks"].items()}
    if p.side == "left":
        labels = labels[:, ::-1, :].copy()
        ct = ct[:, ::-1, :].copy()
        affine[1, 3] = -(origin[1] + (n[1] - 1) * h)
        lm = {k: v * np.array([1.0, -1.0, 1.0]) for k, v in lm.items()}
    return Phantom(labels=labels, ct=ct, affine=affine, params=p, landmarks=lm)


@functools.lru_cache(maxsize=2)
def cached_phantom(params: PhantomParams | None = None) -> Phantom:
    """:func:`make_phantom`, memoised per parameter set (for tests and notebooks). The arrays are
    shared between callers: copy before modifying."""
    return make_phantom(params)


def _smin(a, b, k):
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return (b * (1 - h) + a * h - k * h * (1 - h)).astype(np.float32)


def params_dict(p: PhantomParams) -> dict:
    """Plain dict of the parameters (for reports and file headers)."""
    return asdict(p)
