"""What a foot is made of beyond its bones: ligaments, plantar fascia, extrinsic muscles and tendons.

Data only (names, relations, bundle counts, published constants); the numerics that place them on a
subject's bones live in footfe.model.build.

Sources
-------
- Ligament list and attachments: the named ligaments of the ankle, subtalar, midtarsal
  (Chopart), intertarsal, tarsometatarsal (Lisfranc), intermetatarsal and metatarsophalangeal
  regions as described in Sarrafian's Anatomy of the Foot and Ankle (3rd ed., Kelikian 2011,
  ch. 4 "Syndesmology") and Gray's Anatomy (41st ed., 2016, ch. 84). The thesis took them from
  Primal Pictures (ANATOMY.TV); it models "134 ligaments (multiple elements for major bundles)",
  so bundle counts here are chosen per ligament size to total 134 truss elements.
- Ligament material: E = 260 MPa, A = 18.4 mm^2 (Siegler et al. 1988 via Cheung et al. 2005);
  plantar fascia: E = 350 MPa, total A = 290.7 mm^2 (thesis Table 2.2.2.1); tendon cables:
  E = 450 MPa, A = 12.5 mm^2 (Garcia-Gonzalez et al. 2009); Achilles continuum E = 816 MPa,
  nu = 0.3 (Wren et al. 2001).
- Muscle force shares: thesis Table 2.3.2.2 (1620, 267, 130, 81, 91, 193 N), i.e. PCSA-proportional
  shares of the total muscle force (eq. 2.13); tendon routes from Delp et al. (1990) as tabulated
  in ../shared/reference/TENDON_ROUTES.md.

``side`` says where on the joint a ligament lies, in the foot frame (x anterior, y medial->lateral
... see ``SIDES``): the builder picks attachment nodes on the facing parts of the two bones that
lie furthest towards that side.
"""

from __future__ import annotations

from dataclasses import dataclass

#: Unit direction hints in the foot frame: x anterior (heel -> toes), y lateral (right foot), z superior.
SIDES: dict[str, tuple[float, float, float]] = {
    "dorsal": (0.0, 0.0, 1.0),
    "plantar": (0.0, 0.0, -1.0),
    "medial": (0.0, -1.0, 0.0),
    "lateral": (0.0, 1.0, 0.0),
    "anterior": (1.0, 0.0, 0.0),
    "posterior": (-1.0, 0.0, 0.0),
    "anterolateral": (0.7071, 0.7071, 0.0),
    "posterolateral": (-0.7071, 0.7071, 0.0),
    "anteromedial": (0.7071, -0.7071, 0.0),
    "posteromedial": (-0.7071, -0.7071, 0.0),
    "interosseous": (0.0, 0.0, 0.0),  # between the bones, no side preference
}


@dataclass(frozen=True)
class Ligament:
    name: str
    region: str  # ankle | subtalar | midtarsal | intertarsal | tarsometatarsal | intermetatarsal | metatarsophalangeal | interphalangeal
    bone_a: str
    bone_b: str
    bundles: int
    side: str
    #: landmark that bone_a's attachment lies within ORIGIN_RADIUS of (None: anywhere facing bone_b)
    origin: str | None = None
    #: mm beyond the bones' closest approach that the attachments may lie (the joint's margins)
    reach: float = 12.0


#: mm round a ligament's ``origin`` landmark that its bone_a attachments are taken from
ORIGIN_RADIUS = 10.0


def _lig(name, region, a, b, n, side, origin=None, reach=12.0) -> Ligament:
    return Ligament(name, region, a, b, n, side, origin, reach)


LIGAMENTS: tuple[Ligament, ...] = (
    # ---- ankle (talocrural): lateral collateral complex and deltoid
    # the ankle's collateral ligaments arise from the malleoli (the deltoid's layers from the medial
    # malleolus's colliculi, the lateral three from the lateral malleolus; Sarrafian ch. 4), close
    # to the joint's axis, so sagittal rotation barely stretches them: taken from the facing
    # tibia anywhere, the anterior tibiotalar arose on the plafond's anterior lip and carried
    # 4.1 of the muscles' 26 N m at 3.4 % strain by TMF 894 N
    _lig("anterior talofibular", "ankle", "fibula", "talus", 3, "anterolateral", "lateral_malleolus"),
    _lig("posterior talofibular", "ankle", "fibula", "talus", 3, "posterolateral", "lateral_malleolus"),
    _lig("calcaneofibular", "ankle", "fibula", "calcaneus", 4, "lateral", "lateral_malleolus"),
    _lig("tibionavicular (deltoid)", "ankle", "tibia", "navicular", 3, "anteromedial", "medial_malleolus"),
    _lig("tibiocalcaneal (deltoid)", "ankle", "tibia", "calcaneus", 3, "medial", "medial_malleolus"),
    _lig("anterior tibiotalar (deltoid)", "ankle", "tibia", "talus", 3, "anteromedial", "medial_malleolus"),
    _lig("posterior tibiotalar (deltoid)", "ankle", "tibia", "talus", 3, "posteromedial", "medial_malleolus"),
    # ---- subtalar
    _lig("interosseous talocalcaneal", "subtalar", "talus", "calcaneus", 5, "interosseous"),
    _lig("cervical", "subtalar", "talus", "calcaneus", 2, "anterolateral"),
    _lig("lateral talocalcaneal", "subtalar", "talus", "calcaneus", 2, "lateral"),
    _lig("medial talocalcaneal", "subtalar", "talus", "calcaneus", 2, "medial"),
    _lig("posterior talocalcaneal", "subtalar", "talus", "calcaneus", 2, "posterior"),
    # ---- midtarsal (Chopart)
    _lig("dorsal talonavicular", "midtarsal", "talus", "navicular", 4, "dorsal"),
    _lig("bifurcate, calcaneonavicular part", "midtarsal", "calcaneus", "navicular", 2, "dorsal"),
    _lig("bifurcate, calcaneocuboid part", "midtarsal", "calcaneus", "cuboid", 2, "dorsal"),
    _lig("dorsal calcaneocuboid", "midtarsal", "calcaneus", "cuboid", 3, "dorsal"),
    _lig("plantar calcaneonavicular (spring)", "midtarsal", "calcaneus", "navicular", 5, "plantar"),
    _lig("short plantar (plantar calcaneocuboid)", "midtarsal", "calcaneus", "cuboid", 4, "plantar"),
    _lig("long plantar, cuboid part", "midtarsal", "calcaneus", "cuboid", 3, "plantar"),
    _lig("long plantar to metatarsal 2", "midtarsal", "calcaneus", "metatarsal2", 1, "plantar"),
    _lig("long plantar to metatarsal 3", "midtarsal", "calcaneus", "metatarsal3", 1, "plantar"),
    _lig("long plantar to metatarsal 4", "midtarsal", "calcaneus", "metatarsal4", 1, "plantar"),
    _lig("long plantar to metatarsal 5", "midtarsal", "calcaneus", "metatarsal5", 1, "plantar"),
    # ---- intertarsal: naviculocuneiform, cuboideonavicular, intercuneiform, cuneocuboid
    _lig("dorsal naviculocuneiform 1", "intertarsal", "navicular", "medial_cuneiform", 1, "dorsal"),
    _lig("dorsal naviculocuneiform 2", "intertarsal", "navicular", "intermediate_cuneiform", 1, "dorsal"),
    _lig("dorsal naviculocuneiform 3", "intertarsal", "navicular", "lateral_cuneiform", 1, "dorsal"),
    _lig("plantar naviculocuneiform 1", "intertarsal", "navicular", "medial_cuneiform", 1, "plantar"),
    _lig("plantar naviculocuneiform 2", "intertarsal", "navicular", "intermediate_cuneiform", 1, "plantar"),
    _lig("plantar naviculocuneiform 3", "intertarsal", "navicular", "lateral_cuneiform", 1, "plantar"),
    _lig("dorsal cuboideonavicular", "intertarsal", "navicular", "cuboid", 1, "dorsal"),
    _lig("plantar cuboideonavicular", "intertarsal", "navicular", "cuboid", 1, "plantar"),
    _lig("dorsal intercuneiform 1-2", "intertarsal", "medial_cuneiform", "intermediate_cuneiform", 1, "dorsal"),
    _lig("dorsal intercuneiform 2-3", "intertarsal", "intermediate_cuneiform", "lateral_cuneiform", 1, "dorsal"),
    _lig("plantar intercuneiform 1-2", "intertarsal", "medial_cuneiform", "intermediate_cuneiform", 1, "plantar"),
    _lig("plantar intercuneiform 2-3", "intertarsal", "intermediate_cuneiform", "lateral_cuneiform", 1, "plantar"),
    _lig("interosseous intercuneiform 1-2", "intertarsal", "medial_cuneiform", "intermediate_cuneiform", 1, "interosseous"),
    _lig("interosseous intercuneiform 2-3", "intertarsal", "intermediate_cuneiform", "lateral_cuneiform", 1, "interosseous"),
    _lig("dorsal cuneocuboid", "intertarsal", "lateral_cuneiform", "cuboid", 1, "dorsal"),
    _lig("plantar cuneocuboid", "intertarsal", "lateral_cuneiform", "cuboid", 1, "plantar"),
    _lig("interosseous cuneocuboid", "intertarsal", "lateral_cuneiform", "cuboid", 1, "interosseous"),
    # ---- tarsometatarsal (Lisfranc joint complex)
    _lig("dorsal tarsometatarsal 1", "tarsometatarsal", "medial_cuneiform", "metatarsal1", 2, "dorsal"),
    _lig("dorsal tarsometatarsal cun1-mt2", "tarsometatarsal", "medial_cuneiform", "metatarsal2", 1, "dorsal"),
    _lig("dorsal tarsometatarsal 2", "tarsometatarsal", "intermediate_cuneiform", "metatarsal2", 1, "dorsal"),
    _lig("dorsal tarsometatarsal cun3-mt2", "tarsometatarsal", "lateral_cuneiform", "metatarsal2", 1, "dorsal"),
    _lig("dorsal tarsometatarsal 3", "tarsometatarsal", "lateral_cuneiform", "metatarsal3", 1, "dorsal"),
    _lig("dorsal tarsometatarsal 4", "tarsometatarsal", "cuboid", "metatarsal4", 1, "dorsal"),
    _lig("dorsal tarsometatarsal 5", "tarsometatarsal", "cuboid", "metatarsal5", 1, "dorsal"),
    _lig("plantar tarsometatarsal 1", "tarsometatarsal", "medial_cuneiform", "metatarsal1", 2, "plantar"),
    _lig("plantar tarsometatarsal cun1-mt2", "tarsometatarsal", "medial_cuneiform", "metatarsal2", 1, "plantar"),
    _lig("plantar tarsometatarsal 3", "tarsometatarsal", "lateral_cuneiform", "metatarsal3", 1, "plantar"),
    _lig("plantar tarsometatarsal 4", "tarsometatarsal", "cuboid", "metatarsal4", 1, "plantar"),
    _lig("plantar tarsometatarsal 5", "tarsometatarsal", "cuboid", "metatarsal5", 1, "plantar"),
    _lig("Lisfranc (interosseous cun1-mt2)", "tarsometatarsal", "medial_cuneiform", "metatarsal2", 3, "interosseous"),
    # ---- intermetatarsal (bases) and deep transverse metatarsal (heads)
    _lig("dorsal intermetatarsal 2-3", "intermetatarsal", "metatarsal2", "metatarsal3", 1, "dorsal"),
    _lig("dorsal intermetatarsal 3-4", "intermetatarsal", "metatarsal3", "metatarsal4", 1, "dorsal"),
    _lig("dorsal intermetatarsal 4-5", "intermetatarsal", "metatarsal4", "metatarsal5", 1, "dorsal"),
    _lig("plantar intermetatarsal 2-3", "intermetatarsal", "metatarsal2", "metatarsal3", 1, "plantar"),
    _lig("plantar intermetatarsal 3-4", "intermetatarsal", "metatarsal3", "metatarsal4", 1, "plantar"),
    _lig("plantar intermetatarsal 4-5", "intermetatarsal", "metatarsal4", "metatarsal5", 1, "plantar"),
    _lig("interosseous intermetatarsal 2-3", "intermetatarsal", "metatarsal2", "metatarsal3", 1, "interosseous"),
    _lig("interosseous intermetatarsal 3-4", "intermetatarsal", "metatarsal3", "metatarsal4", 1, "interosseous"),
    _lig("interosseous intermetatarsal 4-5", "intermetatarsal", "metatarsal4", "metatarsal5", 1, "interosseous"),
    _lig("deep transverse metatarsal 1-2", "intermetatarsal", "metatarsal1", "metatarsal2", 1, "plantar"),
    _lig("deep transverse metatarsal 2-3", "intermetatarsal", "metatarsal2", "metatarsal3", 1, "plantar"),
    _lig("deep transverse metatarsal 3-4", "intermetatarsal", "metatarsal3", "metatarsal4", 1, "plantar"),
    _lig("deep transverse metatarsal 4-5", "intermetatarsal", "metatarsal4", "metatarsal5", 1, "plantar"),
    # ---- metatarsophalangeal: collaterals (proper + accessory bundles) and plantar plates
    *(
        _lig(f"{side} collateral MTP{k}", "metatarsophalangeal", f"metatarsal{k}", f"proximal_phalanx{k}", 2, side)
        for k in range(1, 6)
        for side in ("medial", "lateral")
    ),
    *(
        _lig(f"plantar plate MTP{k}", "metatarsophalangeal", f"metatarsal{k}", f"proximal_phalanx{k}", 1, "plantar")
        for k in range(1, 6)
    ),
)

#: The toes' interphalangeal joints (hallux IP, lesser PIP and DIP): each is a hinge held by two
#: collateral ligaments and a plantar plate (Sarrafian ch. 4, "Interphalangeal articulations";
#: Gray's ch. 84). The thesis's 134 elements stop at the metatarsophalangeal joints, which left
#: every phalanx beyond the proximal one held by its cartilage layer and the tissue round it.
#: They are here as anatomy, not for Newton: with them the standard mesh's crawl at the third
#: distal phalanx (session 21) moved to the fifth proximal phalanx and the iteration counts did not
#: fall (coarse 81 against 79; session 22); most are slack at the target. Placed with the other
#: ligaments' material unless ``loading.interphalangeal_ligaments`` is false.
#: The phalanges are 8-30 mm long, so the other ligaments' 12 mm reach would let a collateral
#: arise anywhere along a middle phalanx (14 mm trusses from the fifth proximal phalanx's base).
IP_REACH = 5.0
INTERPHALANGEAL_LIGAMENTS: tuple[Ligament, ...] = tuple(
    _lig(f"{part} {'IP' if k == 1 else ('PIP' if a == 'proximal' else 'DIP')}{k}", "interphalangeal",
         f"{a}_phalanx{k}", f"{b}_phalanx{k}", 1, side, reach=IP_REACH)
    for k in range(1, 6)
    for a, b in ((("proximal", "distal"),) if k == 1 else (("proximal", "middle"), ("middle", "distal")))
    for part, side in (("medial collateral", "medial"), ("lateral collateral", "lateral"), ("plantar plate", "plantar"))
)

LIGAMENT_E = 260.0  # MPa
LIGAMENT_NU = 0.4
LIGAMENT_AREA = 18.4  # mm^2 per truss element
#: Shortest truss a ligament may be (mm). Ligaments attach at the joint margins, outside the
#: articular cartilage; the shortest in the foot (interosseous intermetatarsal, Lisfranc,
#: interosseous talocalcaneal) are about 5-10 mm long (Sarrafian ch. 4). Without a floor the
#: nearest-node placement put 10 % of the trusses straight across a joint space, 0.6-1.1 mm long:
#: springs of EA/L ~ 5 kN/mm that weld the joint at that point. Without those welds the unloaded
#: skeleton is a mechanism (slack ligaments, joints at their initial gap): the push-off's first
#: Newton step moved the forefoot 37 mm under 1 N, which the solver's stabilised first increment
#: (SolverOptions.stabilize) bounds.
LIGAMENT_MIN_LENGTH = 6.0

#: Plantar fascia: a fan from the medial calcaneal tubercle to the five proximal phalanges.
FASCIA_E = 350.0  # MPa
FASCIA_NU = 0.4
FASCIA_TOTAL_AREA = 290.7  # mm^2, shared by the five bands
#: Share of the fascia cross-section per band (central bands are the thickest; Sarrafian: the central
#: component divides into five digital slips of decreasing width medial -> lateral).
FASCIA_BAND_SHARES = (0.26, 0.22, 0.20, 0.17, 0.15)

TENDON_E = 450.0  # MPa
TENDON_NU = 0.3
TENDON_AREA = 12.5  # mm^2
ACHILLES_E = 816.0  # MPa
ACHILLES_NU = 0.3
ACHILLES_LOAD_NODES = 30


@dataclass(frozen=True)
class Muscle:
    name: str
    tendon: str  # "achilles" (continuum) or a cable name
    force: float  # N in the thesis push-off case (PCSA share of TMF = 2382 N)
    insertion: str  # bone
    delp_max_force: float  # N, Delp 1990 max isometric force (proportional to PCSA), alternative set


MUSCLES: tuple[Muscle, ...] = (
    Muscle("gastrocnemius-soleus", "achilles", 1620.0, "calcaneus", 3549.0 + 1558.0 + 683.0),
    Muscle("tibialis posterior", "tibialis_posterior", 267.0, "navicular", 1588.0),
    Muscle("flexor hallucis longus", "flexor_hallucis_longus", 130.0, "distal_phalanx1", 322.0),
    Muscle("flexor digitorum longus", "flexor_digitorum_longus", 81.0, "distal_phalanx2", 310.0),
    Muscle("peroneus brevis", "peroneus_brevis", 91.0, "metatarsal5", 435.0),
    Muscle("peroneus longus", "peroneus_longus", 193.0, "metatarsal1", 943.0),
)
THESIS_TMF = sum(m.force for m in MUSCLES)  # 2382 N


def muscle_shares(source: str = "thesis") -> dict[str, float]:
    """PCSA shares PCSA_i / sum_j PCSA_j (eq. 2.13) from the thesis table or from Delp 1990."""
    if source not in ("thesis", "delp1990"):
        raise ValueError(f"unknown muscle share source {source!r}; use 'thesis' or 'delp1990'")
    w = {m.name: (m.force if source == "thesis" else m.delp_max_force) for m in MUSCLES}
    total = sum(w.values())
    return {k: v / total for k, v in w.items()}


def n_ligament_elements(interphalangeal: bool = False) -> int:
    """Truss elements the atlas asks for: the thesis's 134, plus 27 with the interphalangeal joints."""
    return sum(lig.bundles for lig in LIGAMENTS + (INTERPHALANGEAL_LIGAMENTS if interphalangeal else ()))
