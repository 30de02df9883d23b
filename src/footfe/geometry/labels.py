"""The one table of region labels and of the 20 modelled articulations.

Every label volume, tet mesh and report in footfe uses these integer labels:

- 0: background (air) and, in a mesh, the empty joint spaces;
- 1-30: the 30 bony parts of the reference model (MODEL_SPEC.md), right-foot naming;
- 40: the bulk (lumped) soft tissue; 41: the Achilles tendon (a continuum of its own);
- 50: the foam pad (a separate mesh body, never in a label volume).

The 20 articular contact pairs of the thesis ("ankle, tarsus incl. subtalar, 5 tarsometatarsal,
5 metatarsophalangeal"; its per-group counts are garbled in the source) are read here as
2 ankle + 8 tarsal + 5 TMT + 5 MTP. Only these pairs get an empty joint space in the mesh; every other
pair of neighbouring bones (interphalangeal joints, sesamoids, intermetatarsal, the distal
tibiofibular joint, lateral intercuneiform) is bridged by soft-tissue elements that share nodes with
both bones.

Example
-------
>>> from footfe.geometry.labels import BONES, label_of, ARTICULATIONS
>>> len(BONES), label_of("talus"), len(ARTICULATIONS)
(30, 3, 20)
"""

from __future__ import annotations

from dataclasses import dataclass

BACKGROUND = 0
SOFT_TISSUE = 40
ACHILLES = 41
PAD = 50

#: Bony parts, in label order (label = index + 1).
BONES: tuple[str, ...] = (
    "tibia",
    "fibula",
    "talus",
    "calcaneus",
    "navicular",
    "cuboid",
    "medial_cuneiform",
    "intermediate_cuneiform",
    "lateral_cuneiform",
    "metatarsal1",
    "metatarsal2",
    "metatarsal3",
    "metatarsal4",
    "metatarsal5",
    "proximal_phalanx1",
    "proximal_phalanx2",
    "proximal_phalanx3",
    "proximal_phalanx4",
    "proximal_phalanx5",
    "middle_phalanx2",
    "middle_phalanx3",
    "middle_phalanx4",
    "middle_phalanx5",
    "distal_phalanx1",
    "distal_phalanx2",
    "distal_phalanx3",
    "distal_phalanx4",
    "distal_phalanx5",
    "sesamoid_medial",
    "sesamoid_lateral",
)

#: name -> label of every region that may appear in a label volume or a mesh.
LABELS: dict[str, int] = {name: i + 1 for i, name in enumerate(BONES)}
LABELS.update({"soft_tissue": SOFT_TISSUE, "achilles": ACHILLES, "pad": PAD})
NAMES: dict[int, str] = {v: k for k, v in LABELS.items()}
BONE_LABELS: tuple[int, ...] = tuple(range(1, len(BONES) + 1))
#: Bones that reach the proximal cut of the leg.
CUT_BONES: tuple[str, ...] = ("tibia", "fibula")


def label_of(name: str) -> int:
    """Integer label of a region name (see :data:`LABELS`)."""
    try:
        return LABELS[name]
    except KeyError:
        raise KeyError(f"unknown region {name!r}; known: {', '.join(LABELS)}") from None


def is_bone(label: int) -> bool:
    """True for the 30 bony labels."""
    return 1 <= int(label) <= len(BONES)


@dataclass(frozen=True)
class Articulation:
    """One modelled articulation: two bones whose facing surfaces become a contact pair.

    ``slave`` is the bone whose articular surface is convex where one is (a head or a condyle:
    the talar head at the talonavicular, the navicular's distal facets at the naviculocuneiforms,
    the metatarsal heads at the MTPs), else the distal bone; ``master`` is the other (the master
    surface in ABAQUS terms). Node-to-surface contact keeps only the slave's nodes out of the
    master, so a convex master sinks into its partner unseen: with the distal bones as slaves
    (sessions 1-30) the talus sat 0.33 mm inside the navicular, metatarsal 4 0.40 mm inside its
    phalanx and the navicular 0.27 mm inside the medial cuneiform on the coarse push-off, their
    own contact points reading 0.0-0.23 mm (session 31).
    ``recess``: how far (mm, as the distance to the master) the joint's cavity reaches past the
    master's rim over the slave's surface (its synovial recess), so that the articular surface
    the slave turns under the master's rim is a contact surface instead of bone bonded to soft
    tissue: the talar trochlea's arc (about 105 deg) exceeds the tibial plafond's (about 85 deg),
    and under the push-off the talus turns 15.7 deg in the mortise.
    """

    name: str
    group: str  # ankle | tarsal | tarsometatarsal | metatarsophalangeal
    master: str
    slave: str
    recess: float = 0.0

    @property
    def labels(self) -> tuple[int, int]:
        return LABELS[self.master], LABELS[self.slave]


ARTICULATIONS: tuple[Articulation, ...] = (
    Articulation("talocrural", "ankle", "tibia", "talus", recess=7.0),
    Articulation("talofibular", "ankle", "fibula", "talus"),
    Articulation("talocalcaneal", "tarsal", "calcaneus", "talus"),  # subtalar
    Articulation("talonavicular", "tarsal", "navicular", "talus"),  # the talar head convex
    Articulation("calcaneocuboid", "tarsal", "calcaneus", "cuboid"),
    Articulation("naviculocuneiform1", "tarsal", "medial_cuneiform", "navicular"),  # the facets convex
    Articulation("naviculocuneiform2", "tarsal", "intermediate_cuneiform", "navicular"),
    Articulation("naviculocuneiform3", "tarsal", "lateral_cuneiform", "navicular"),
    Articulation("cuneocuboid", "tarsal", "cuboid", "lateral_cuneiform"),
    Articulation("intercuneiform1", "tarsal", "medial_cuneiform", "intermediate_cuneiform"),
    Articulation("tarsometatarsal1", "tarsometatarsal", "medial_cuneiform", "metatarsal1"),
    Articulation("tarsometatarsal2", "tarsometatarsal", "intermediate_cuneiform", "metatarsal2"),
    Articulation("tarsometatarsal3", "tarsometatarsal", "lateral_cuneiform", "metatarsal3"),
    Articulation("tarsometatarsal4", "tarsometatarsal", "cuboid", "metatarsal4"),
    Articulation("tarsometatarsal5", "tarsometatarsal", "cuboid", "metatarsal5"),
    Articulation("metatarsophalangeal1", "metatarsophalangeal", "proximal_phalanx1", "metatarsal1"),  # the heads convex
    Articulation("metatarsophalangeal2", "metatarsophalangeal", "proximal_phalanx2", "metatarsal2"),
    Articulation("metatarsophalangeal3", "metatarsophalangeal", "proximal_phalanx3", "metatarsal3"),
    Articulation("metatarsophalangeal4", "metatarsophalangeal", "proximal_phalanx4", "metatarsal4"),
    Articulation("metatarsophalangeal5", "metatarsophalangeal", "proximal_phalanx5", "metatarsal5"),
)
ARTICULATION_BY_NAME: dict[str, Articulation] = {a.name: a for a in ARTICULATIONS}
assert len(ARTICULATIONS) == 20
