"""The case configuration: a YAML file validated by a pydantic schema whose defaults are the thesis model.

Unknown keys are errors (a typo never silently falls back to a default); messages name the key and
list the allowed ones.

>>> cfg = load_config_text("resolution: coarse\\nfriction: {mu: 0.5}")
>>> cfg.friction.mu, cfg.loading.target_grf
(0.5, 623.1)
"""

from __future__ import annotations

import difflib
from pathlib import Path
from typing import Literal, get_args

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from footfe.errors import FootFEError


class ConfigError(FootFEError, ValueError):
    """The case file is not valid: names the key, the problem and what is allowed."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class PhantomConfig(_Strict):
    """The built-in anatomical phantom (used when no scan is given)."""

    foot_length: float = Field(250.0, gt=150, lt=350, description="heel to hallux tip, mm")
    side: Literal["right", "left"] = "right"
    plantar_tissue_scale: float = Field(1.0, gt=0.3, lt=3.0, description="scales plantar soft-tissue thickness")
    arch_scale: float = Field(1.0, gt=0.3, lt=2.0, description="scales calcaneal pitch and 1st metatarsal declination")
    plafond_rim: float = Field(0.0, ge=0.0, le=6.0, description=(
        "blend radius of the tibial plafond's rims, mm (0 = sharp). Session 17's augmented two-pass joints "
        "needed 3 (a talar element inverted under a sharp rim); with the talocrural recess (session 29) the "
        "augmented defaults do not"))


class MaterialsConfig(_Strict):
    """Material dicts as accepted by footfe.materials.material_from_dict (ABAQUS conventions)."""

    bone: dict = Field({"type": "neo_hookean", "E": 7300.0, "nu": 0.3}, description=(
        "thesis: linear elastic, E 7300 MPa, nu 0.3. neo_hookean: Hooke's law at small strain (the stresses 2.4 x the "
        "strain apart, relative), and an element cannot be squashed flat; elastic (St Venant-Kirchhoff) let a joint "
        "contact crush a standard-mesh navicular rim tet to J = 0.0002, and Newton then halved every correction "
        "(session 23). Coarse baseline, one mesh: the same 67 iterations, TMF 4599.0 N against 4586.8 N, the "
        "sub-MTH peaks within 0.5 %"))
    soft_tissue: dict = Field({"type": "ogden", "mu": [0.0375], "alpha": [5.5], "nu": 0.475, "volumetric": "febio"},
                              description=(
        "thesis Ogden (mu 0.0375 MPa, alpha 5.5; nu assumed); volumetric: febio = K/2 ((J^2-1)/2 - ln J), "
        "stable for every J, or abaqus (also when the key is absent) = (J-1)^2/D1, the thesis solver's form, which loses Drucker stability "
        "below J = 0.5 (64 pinched tissue tets there by TMF 894 N on the coarse phantom); both have K = 2/D1"))
    achilles: dict = {"type": "elastic", "E": 816.0, "nu": 0.3}
    pad: dict = {"type": "hyperfoam", "mu": [0.467, -0.11], "alpha": [15.5, 3.62], "beta": [0.021, -1.05]}
    ligament: dict = {"type": "truss", "E": 260.0, "nu": 0.4, "no_compression": True}
    fascia: dict = {"type": "truss", "E": 350.0, "nu": 0.4, "no_compression": True}
    tendon: dict = {"type": "truss", "E": 450.0, "nu": 0.3, "no_compression": True}
    cartilage_modulus: float = Field(1.01, gt=0, description="cartilage Young's modulus E_c, MPa (thesis: 1.01, Athanasiou et al. 1998)")
    cartilage_poisson: float | None = Field(0.4, ge=0, lt=0.5, description=(
        "cartilage Poisson ratio nu (thesis Table 2.2.2.1: 0.4): the joint's elastic foundation then uses the "
        "layer's confined modulus E_c (1 - nu) / ((1 + nu) (1 - 2 nu)), 2.16 MPa, as the elastic-foundation "
        "model of articular contact does (Blankevoort et al. 1991, Bei & Fregly 2004); null: E_c itself"))
    bone_contact_stiffness: float | None = Field(3000.0, gt=0, description=(
        "extra slope once a joint's cartilage layer is squeezed through (bone on bone), MPa/mm; null = none. "
        "With 1000 and no augmentation (sessions 16-30) the coarse phantom's rims sat up to 0.49 mm deep at "
        "the target (TMT5, 491 MPa); with 3000 alone (session 31, convex slaves) 0.25 mm"))
    bone_penetration_tol: float | None = Field(0.15, gt=0, description=(
        "augmented Lagrangian on the bone stop once the GRF search has landed: while a joint's bone-on-bone "
        "penetration or the bones' overlap exceeds this (mm), each contact point's stop multiplier is updated to "
        "its pressure (Uzawa), one update an increment of a step at the same TMF, and the GRF is checked again "
        "(issue 5's check is 0.2 mm); updates the overlap alone asks for stop once one lowers it by less than a "
        "tenth (it lies where no contact point is), the case's message naming it; null: the plain penalty. "
        "Coarse baseline, session 31: 2 updates of 8 iterations and a second TMF trial of 4 (the stiffened joints raise the GRF 628 -> 635 N); worst "
        "penetration 0.06 mm, overlap 0.14 mm"))
    joint_two_pass: bool = Field(False, description=(
        "joint contact both ways round (balanced two-pass: each bone's surface nodes kept out of the other, each on "
        "half its area); false: node-to-surface from each articulation's convex bone (footfe.geometry.labels."
        "Articulation). About 1.15x the time an iteration; with 3000 MPa/mm and the augmentation (session 31) "
        "the coarse baseline snapped through on one of two fresh meshes (GRF 613 -> 636 N between TMF 4205 and "
        "4242 N: the lateral column locking, calcaneocuboid +144 N and TMT5 +167 N at one TMF) and the standard "
        "baseline took 37 min, its MTH5 peak 1028 kPa"))

    @model_validator(mode="after")
    def _augmentation_needs_a_stop(self):
        if self.bone_penetration_tol is not None and self.bone_contact_stiffness is None:
            raise ValueError("bone_penetration_tol augments the bone stop, but bone_contact_stiffness is null: "
                             "give bone_contact_stiffness (MPa/mm, default 1000) or set bone_penetration_tol to null")
        return self


class PadConfig(_Strict):
    enabled: bool = True
    thickness: float = Field(6.8, gt=0, description="foam pad thickness, mm (thesis: 6.8 mm Plastazote)")
    behind_mth: float = Field(65.0, ge=0, description=(
        "the pad reaches this far behind the rearmost metatarsal head, mm (plus an 8 mm margin): under "
        "the push-off load the midfoot sinks onto the pad, and at 35 mm its skin bore on the pad's back "
        "edge (coarse baseline, one mesh: 1.8 N on the edge's last 3 mm at the target, 0.03 N at 65 mm; "
        "MTH5's peak 311.1 kPa against 296.4 kPa, MTH1-4 0.9-1.6 % higher, TMF 4598 N against 4562 N)"))


class FrictionConfig(_Strict):
    mu: float = Field(0.6, ge=0, le=2.0, description="skin-pad Coulomb friction coefficient (0.6 as in Cheung et al. 2005, J Biomech 38:1045)")
    tangent: Literal["symmetric", "consistent"] = Field("symmetric", description=(
        "friction's Newton tangent: 'symmetric' (without the pressure coupling of slipping points and "
        "the tangent plane's turn: Cholesky) or 'consistent' (the derivative, unsymmetric: LU). On one "
        "coarse mesh (session 20) symmetric took 93 / 108 iterations, 94 / 104 s of solving for the "
        "baseline / toe flexors off, consistent 91 / 101 iterations, 113 / 131 s, the same TMF, GRF and "
        "peak pressures within 0.2 %; at standard an iteration took 8-9 s instead of ~13 s"))
    rounding: float = Field(0.2, ge=0, lt=1, description=(
        "width of the rounded stick/slip transition, a fraction of mu p: the traction is at most "
        "rounding / 8 x mu p below Coulomb's sharp law there, and Newton's tangent no longer jumps "
        "as a skin point crosses the kink (a 700 N push-off increment: 6 iterations instead of 7); 0: sharp"))


class CaseConfig(_Strict):
    """A loading case: per-muscle force multipliers on top of the PCSA shares (0 switches a muscle off)."""

    name: str
    muscle_scale: dict[str, float] = {}


class LoadingConfig(_Strict):
    target_grf: float = Field(623.1, gt=0, description="vertical ground reaction force to reach, N")
    grf_tolerance: float = Field(0.01, gt=0, lt=0.2, description="relative tolerance on the GRF")
    initial_tmf: float | None = Field(None, gt=0, description=(
        "first guess of the total muscle force, N (default: half the thesis TMF); the first trial's increments start as "
        "they would in a step to it, and its GRF monitor stops it where the GRF meets the target, up to 10 x the guess"))
    max_trials: int = Field(8, ge=1, description="load-controlled TMF trials while the foot is not yet on the pad (GRF under 1 % of the target) before the targeting gives up; on the pad a reaction-controlled step lands the target")
    metatarsal2_angle: float = Field(25.0, ge=0, le=60, description="2nd metatarsal shaft to horizontal, deg")
    mtp_extension: float | None = Field(None, ge=0, le=60, description=(
        "metatarsophalangeal extension at the start, deg: metatarsal 2's declination minus its proximal phalanx's; "
        "all toes turn together about their metatarsal heads to reach it. null (default): they only follow the heads, "
        "and the joints extend by the heel raise alone (the coarse phantom: 14.0 -> 17.1 deg); on the coarse phantom "
        "a further turn of 1.7 deg inverts the thin tissue over the first MTP joint's dorsum"))
    muscle_shares: Literal["thesis", "delp1990"] = "thesis"
    joint_clearance: float = Field(4.0, ge=0, description="soft tissue within this distance of both bones of a modelled joint is removed (the joint contact carries that load; at 2 mm the thin tissue left in the joint recesses was pinched and inverted under load), mm")
    cartilage_clearance: float = Field(2.5, ge=0, description="soft tissue with every node within this distance of two bones that no contact pair models (interphalangeal, intercuneiform, Lisfranc, intermetatarsal and sesamoid joints) is cartilage, a continuum with the cartilage's E and nu (thesis Table 2.2.2.1), not plantar fat; 0: off, mm")
    interphalangeal_ligaments: bool = Field(True, description=(
        "the toes' interphalangeal joints get their collateral ligaments and plantar plates (27 ligament trusses "
        "beyond the thesis's 134, footfe.anatomy.atlas.INTERPHALANGEAL_LIGAMENTS); false: the thesis's set, the "
        "phalanges beyond the proximal ones held by their cartilage layers and the tissue alone"))
    attachment_footprint: float = Field(0.0, ge=0, le=10, description=(
        "each ligament truss and fascia band ends, and each tendon bears on a pulley or inserts, on a patch of its "
        "bone's surface nodes (none of a joint's articular surface), a disc of this many times its cross-section "
        "(1: ligaments 18.4 mm^2, 2.4 mm radius; tendons 12.5 mm^2, 2.0 mm), its force spread evenly over them "
        "(ABAQUS *COUPLING, *DISTRIBUTING, uniform weights); 0 (default): single nodes, where the point force makes "
        "the bone's von Mises peak a mesh artefact (coarse push-off, session 33: metatarsal 5 1063 MPa at a "
        "ligament's node, 443 MPa with 1; 3.0 GPa at standard, 1.56 GPa with 1). Not the default: on a second "
        "fresh coarse mesh 1 cut back four times at MTP3 (319 iterations) and, with the articular nodes left out, "
        "met a snap-through at 4271 N that no TMF landed in, where single nodes converged in 2 min 18 s"))
    achilles_glides: bool = Field(True, description="the Achilles tendon slides in its paratenon: bonded to the calcaneus only, not to the soft tissue round it (bonded, it dragged a third of its force into the fixed leg cut)")
    achilles_free_radius: float = Field(0.0, ge=0, description="soft tissue of the cut within this distance of the Achilles is not fixed, mm (for a tendon bonded to the tissue, achilles_glides false: fixed right next to the loaded tendon, that tissue is sheared inside out)")
    cases: list[CaseConfig] = Field([CaseConfig(name="baseline")], min_length=1, description=(
        "loading cases, each solved to the target GRF; muscle_scale multiplies a muscle's PCSA share "
        "(0 = off). The thesis's second case, the toe flexors off, is "
        "{name: toe_flexors_off, muscle_scale: {flexor hallucis longus: 0.0, flexor digitorum longus: 0.0}} "
        "(examples/thesis_cases.yaml runs both)"))

    @field_validator("cases")
    @classmethod
    def _unique_case_names(cls, v: list[CaseConfig]) -> list[CaseConfig]:
        names = [c.name for c in v]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:  # each case writes its own folder DIR/<name>
            raise ValueError(f"case names must be unique (each gets its own results folder); repeated: {', '.join(dup)}")
        return v


class SolverConfig(_Strict):
    backend: Literal["auto", "pardiso", "cholmod", "superlu"] = "auto"
    precision: Literal["mixed", "double"] = Field("mixed", description=(
        "PARDISO's LDL^T of a symmetric tangent: 'mixed' factorises in single precision and solves with "
        "conjugate gradients in double, that factorisation the preconditioner, to 1e-6 of the right-hand "
        "side (a double-precision factorisation where that fails or the factor has negative pivots); "
        "'double' only double. A standard "
        "push-off tangent (259k equations) refactorised and solved: 3.07 s against 4.19 s; a fresh standard "
        "run (session 26): 111 iterations at 7.3 s each, another 129 at 8.3 s (session 25's, in double: 8.8 s)"))
    technique: Literal["full newton", "quasi-newton"] = Field("full newton", description=(
        "ABAQUS's *SOLUTION TECHNIQUE: 'full newton' factorises the tangent every iteration; "
        "'quasi-newton' (FEBio's BFGS) once per increment, then BFGS updates"))
    reform_kernel: int = Field(8, ge=1, description="quasi-newton: BFGS updates before the tangent is formed again")
    finite_rotations: bool = Field(True, description=(
        "each bone's share of a Newton correction is split into a rigid motion and the rest, and the "
        "rigid part is applied as an exact rotation (footfe.solver.rigid): a straight-line correction "
        "stretches a turning bone by theta^2 / 2, which made the line search cut steps to 0.2-0.4; the "
        "converged state and the convergence tests are the same either way"))
    line_search: bool | None = Field(True, description=(
        "energy line search on each Newton correction; null: ABAQUS's default (*CONTROLS: off for full "
        "Newton, on for quasi-Newton). On: the coarse push-off's baseline took 96-104 iterations on four "
        "meshes, none cut back; off: 97-100 on the same meshes, but one of them cut back (+550 N at 2.5 kN, "
        "16 iterations) and took 125 (session 15). Before the toe flexors ran in their sheaths it had cut "
        "the toes' corrections to 0.2-0.45 and doubled the iterations"))
    residual_tol: float = Field(5e-3, gt=0)
    displacement_tol: float = Field(1e-2, gt=0)
    force_norm_tol: float | None = Field(5e-3, gt=0, lt=0.1, description=(
        "after 9 iterations (force_norm_after for a trial's intermediate increments) an increment is also "
        "accepted when ||R||_2 <= this x ||loads and reactions||_2 "
        "(ANSYS's force criterion, 0.5 % there too): a skin point cycling on the stick/slip boundary "
        "leaves ~0.1 N that ABAQUS's 0.02 q (~0.01 N here) never accepts; null: ABAQUS's criteria only"))
    force_norm_after: int | None = Field(4, ge=1, description=(
        "the iteration after which force_norm_tol may accept an increment that is not the last of its TMF "
        "trial (the last, whose state is reported, and the augmentation updates keep 9; an iterate that "
        "an augmentation update will refuse, its starting point and never reported, it takes from the first "
        "iteration on); null: 9, for both. Coarse "
        "baseline on one mesh (session 21): 76 iterations instead of 91 (solve and results 106 s instead of "
        "132 s), the same TMF within 0.2 N and the same peak pressures to 0.1 kPa; 2 instead of 4: 75"))
    linear_rtol_max: float | None = Field(1e-2, gt=0, lt=1, description=(
        "the loosest relative residual a linear solve stops at (Eisenstat & Walker's forcing term: this at "
        "an increment's first iteration, then 0.9 (||R_k|| / ||R_k-1||)^2, never under 1e-4; with the line "
        "search only). Coarse baseline on one mesh (session 37): CG 1.8 s instead of 5.2 s, 68 iterations "
        "instead of 69, the peaks within 0.7 kPa; standard: CG 39 s instead of 80 s; null: 1e-4 throughout"))
    stall_step: float | None = Field(0.1, gt=0, lt=1, description=(
        "an iteration whose line search cut the correction to at most this fraction without halving the "
        "largest residual has stalled (a skin point on a kink of the contact energy): there ABAQUS's slow "
        "tolerance R_p (0.02 q) holds at once instead of after 9 iterations; null: only after 9"))
    status_refusals: int = Field(0, ge=0, description=(
        "converged iterates an increment's contact points opening or closing may refuse before it is accepted "
        "anyway (the solver's default, 3, follows ABAQUS's severe-discontinuity iterations); the residual is "
        "exact whatever the points' status, so 0 accepts any iterate inside the convergence criteria. An "
        "augmented-Lagrangian update still refuses. Standard baseline, one mesh (session 26): 126 Newton iterations with 0 against 161 with 3 (35 of those 161 came after the force criterion first held); TMF 4391.6 against 4365.7 N; coarse: 64 against 67, the same peak pressures to 0.1 kPa"))
    max_iterations: int = Field(16, ge=2, description=(
        "Newton iterations before an increment is cut back (ABAQUS's I_C, 16): the push-off's increments "
        "converge in 5-10 at coarse and 7-14 at standard (session 20, symmetric friction tangent; the "
        "stabilised first increment takes 16-23 over its stages), and one that had not by 16 was cycling "
        "(measured: residual 0.3-2 N from iteration 3 to 25)"))
    divergence_checks: int = Field(3, ge=1, description="consecutive residual increases taken as divergence")
    max_correction: float | None = Field(2.0, gt=0, description=(
        "mm: a Newton correction moving any DOF further is scaled down to this before the line search; "
        "null: unlimited. A bone whose joints have just opened is held by soft tissue alone, and the first "
        "iteration after a converged increment sent the coarse foot's navicular 37 mm (tissue 114 mm), "
        "inverting tissue at any increment size: the toe-flexors-off case stalled at 1.07 kN of TMF on one "
        "mesh (session 18); limited to 2 mm it converged there with no cutback"))
    easy_iterations: int = Field(12, ge=1, description=(
        "increments converging in at most this many iterations (growth_after in a row) grow by `growth`"))
    growth: float = Field(2.0, gt=1.0, le=4.0, description=(
        "factor an increment grows by after growth_after easy ones (ABAQUS: 1.5). 2.0 (session 28): the "
        "standard baseline reached the 550 N increments (1.5 kN of TMF) after 49 Newton iterations instead of "
        "62-65 and the target after 89 instead of 106 on one mesh, 103 on a fresh one (an increment's "
        "iterations barely depend on its size there, 5-8 from 60 to 550 N); coarse, whose first increment is "
        "238 N already: 65-68 against 63-64, landing after an overshoot"))
    growth_after: int = Field(1, ge=1, description=(
        "easy increments in a row before the next one grows by `growth` (ABAQUS: 2). 1 (session 25): coarse baseline, "
        "one mesh, 63 Newton iterations instead of 67, TMF within 0.5 %, MTH5's peak 294.1 against 296.4 kPa; "
        "standard (with its increments capped at 550 N): 85 iterations to 1877 N of TMF where 2 took about 94, "
        "and with the longer pad too 153 to the target against 166 on the same mesh"))
    initial_increment: float | None = Field(None, gt=0, le=1, description=(
        "first increment of each TMF trial, fraction of the step to its guess; null: 0.2 at coarse (238 N of TMF: "
        "on two meshes, both cases, 454 Newton iterations in all instead of 534 with 0.05; 0.4 failed its "
        "stabilised first increment), 0.1 at standard (there 0.2 failed it after 33 iterations, about 8 min, in "
        "session 20; 0.05 reached 238 N in 3 increments, 31 iterations, 0.1 in 2, 20)"))
    max_increment: float | None = Field(None, gt=0, description=(
        "largest increment of a TMF trial, N of TMF; null: footfe.run.MAX_INCREMENT's for the resolution "
        "(coarse 550 N: there the +804 N increments from 2.5 kN failed in 2 of 3 fresh runs, 16 or 12 "
        "iterations and a cutback to 201 N each, while the +536 N ones before them converged in 7-10; "
        "standard 550 N too: growing after every easy increment from 59.6 N, uncapped its eighth increment, from 1.9 kN, would be 1.02 kN)"))
    stabilize: float | None = Field(1e-5, gt=0, lt=1, description=(
        "the first increment is held by a spring of this x each node's own stiffness to its start, then "
        "solved again without it (ABAQUS's STABILIZE): the unloaded skeleton is a mechanism until its "
        "joints close; null: off. 1e-5 lets the held foot move nearly as far as the free one (4 coarse "
        "meshes: the first increment 18 iterations, 20-21 s; 1e-4 held it 4 mm short of where it went, "
        "24-26 iterations, 27-30 s)"))
    stall_increments: int | None = Field(10, ge=2, description=(
        "a TMF trial stops, reporting where, once this many increments in a row converged under a tenth "
        "of its first increment (a crawling model would otherwise take hours); null: off"))
    threads: int | None = Field(None, ge=1)


class MeasuredPressureConfig(_Strict):
    """A measured plantar pressure recording each case is compared with (footfe.results.measured)."""

    path: Path = Field(..., description="the export file (plain matrix or Tekscan ASCII / CSV)")
    format: Literal["matrix", "tekscan"] = "matrix"
    pitch: float | list[float] | None = Field(None, description="sensor pitch, mm: one number or [row, column]; required for 'matrix', read from the file for 'tekscan'")
    units: str = Field("kPa", description="pressure unit of a 'matrix' file (kPa, MPa, N/cm2, psi, ...)")
    frame: int | Literal["max_force", "peak"] = Field("max_force", description="Tekscan frame: its number, 'max_force' or 'peak'")
    mirror: bool | Literal["auto"] = Field("auto", description="mirror the recording (a left foot against the right-foot model); auto = the better fit")
    threshold_kPa: float = Field(10.0, ge=0, description="loaded-cell / contact threshold for RMSE and contact area, kPa")

    @field_validator("path")
    @classmethod
    def _exists(cls, v: Path) -> Path:
        if not Path(v).is_file():
            raise ValueError(f"measured pressure file {str(v)!r} does not exist")
        return Path(v).resolve()

    @field_validator("pitch")
    @classmethod
    def _pitch(cls, v):
        vals = [v] if isinstance(v, (int, float)) else v
        if vals is not None and (len(vals) not in (1, 2) or any(p <= 0 for p in vals)):
            raise ValueError(f"pitch must be one or two positive numbers (mm), got {v!r}")
        return v

    @field_validator("units")
    @classmethod
    def _units(cls, v: str) -> str:
        from footfe.results.measured import PRESSURE_UNITS

        if v.strip().lower().replace(" ", "") not in PRESSURE_UNITS:
            raise ValueError(f"unknown pressure unit {v!r}; known: {', '.join(sorted(PRESSURE_UNITS))}")
        return v

    @model_validator(mode="after")
    def _needs_pitch(self):
        if self.format == "matrix" and self.pitch is None:
            raise ValueError("a plain matrix holds no sensor pitch: give 'pitch' (mm)")
        return self


class ResultsConfig(_Strict):
    """What a run writes besides the standard results (footfe.results)."""

    measured_pressure: MeasuredPressureConfig | None = Field(
        None, description="measured plantar pressure to compare each case with, e.g. {path: walk.csv, format: matrix, pitch: 5.0}; "
                          "keys: path, format (matrix | tekscan), pitch (mm), units, frame, mirror (true | false | auto), threshold_kPa; null = none")
    history_vtu: Literal["none", "point", "full"] = Field(
        "point", description="one VTU per converged TMF trial (history.pvd): none, point (U, RF, contact) or full (also stresses, strains)")


class Config(_Strict):
    """A footfe case. Every default reproduces the thesis model."""

    scan: Path | None = Field(None, description="CT (DICOM folder, NIfTI, NRRD) or label map; none = phantom")
    label_map: Path | None = None
    phantom: PhantomConfig = PhantomConfig()
    resolution: Literal["coarse", "standard"] = "coarse"
    materials: MaterialsConfig = MaterialsConfig()
    pad: PadConfig = PadConfig()
    friction: FrictionConfig = FrictionConfig()
    loading: LoadingConfig = LoadingConfig()
    solver: SolverConfig = SolverConfig()
    results: ResultsConfig = ResultsConfig()
    output: Path = Path("footfe-results")

    @field_validator("scan", "label_map")
    @classmethod
    def _exists(cls, v: Path | None) -> Path | None:
        if v is not None and not Path(v).exists():
            raise ValueError(f"file or folder {str(v)!r} does not exist")
        return v


def _model_type(annotation):
    """The pydantic model class of a field annotation (unwrapping ``X | None``), else None."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for a in get_args(annotation):
        if isinstance(a, type) and issubclass(a, BaseModel):
            return a
    return None


def _format(exc: ValidationError, model: type[BaseModel]) -> str:
    lines = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"])
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            parent = model
            for p in err["loc"][:-1]:
                f = parent.model_fields.get(str(p)) if isinstance(parent, type) else None
                parent = _model_type(f.annotation) if f is not None else None
                if parent is None:
                    break
            allowed = list(parent.model_fields) if isinstance(parent, type) and issubclass(parent, BaseModel) else []
            close = difflib.get_close_matches(str(err["loc"][-1]), allowed, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            msg = f"unknown key{hint}; allowed: {', '.join(allowed)}"
        lines.append(f"  {loc}: {msg}")
    return "invalid case configuration:\n" + "\n".join(lines)


def load_config_text(text: str, source: str = "<config>") -> Config:
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source} is not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{source} must be a mapping of keys to values, got {type(data).__name__}")
    try:
        return Config.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{source}: " + _format(exc, Config)) from None


def load_config(path: str | Path) -> Config:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"case file {str(path)!r} does not exist")
    return load_config_text(path.read_text(), str(path))


def default_config_yaml() -> str:
    """The full default configuration as commented YAML."""
    out = ["# footfe case file: every default reproduces the thesis push-off model. Units: mm, N, MPa, deg."]

    def emit(model: BaseModel, indent: int) -> None:
        for name, field in type(model).model_fields.items():
            value = getattr(model, name)
            pad = "  " * indent
            if field.description:
                out.append(f"{pad}# {field.description}")
            if isinstance(value, BaseModel):
                out.append(f"{pad}{name}:")
                emit(value, indent + 1)
            elif isinstance(value, (dict, list)):
                dumped = yaml.safe_dump({name: _plain(value)}, default_flow_style=None, sort_keys=False).rstrip()
                out.extend(pad + line for line in dumped.splitlines())
            else:
                scalar = yaml.safe_dump(_plain(value)).replace("\n...", "").strip()
                out.append(f"{pad}{name}: {scalar}")

    emit(Config(), 0)
    return "\n".join(out) + "\n"


def _plain(v):
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, BaseModel):
        return {k: _plain(x) for k, x in v.model_dump().items()}
    if isinstance(v, list):
        return [_plain(x) for x in v]
    return v
