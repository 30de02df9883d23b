"""Quasi-static Newton-Raphson with line search and automatic load incrementation.

Each step ramps prescribed displacements and nodal forces linearly from their values at the end
of the previous step (ABAQUS *STATIC, AMPLITUDE=RAMP). An increment converges, in the ABAQUS
spirit, when both
    max |R_free| <= R_n * q~       (R_n = 5e-3; q~ = time-averaged mean internal force magnitude)
    max |du|     <= C_n * max |Du| (C_n = 1e-2; du = last correction, Du = increment so far)
                    (or the next one, estimated from the residual's rate as |du| r_i / r_(i-1), is;
                    CalculiX's checkconvergence)
hold. Increments grow by 1.5 after two consecutive increments that converged in <= 5 iterations,
and are cut back by 0.25 on divergence, on inverted elements, on a singular tangent or after
``max_iterations``; below the minimum increment the step stops with a report of the last
converged state (``Solution.converged`` is False and the message says why).

The first iteration of an increment linearises about the last converged state and carries the
prescribed-displacement increment through the coupling block K_fc, so a prescribed stretch does
not invert elements next to the boundary; after a step's first increment it starts instead from
the last increment's change scaled to the new size (ABAQUS's and CalculiX's linear extrapolation)
when that guess leaves the smaller residual. A step whose increments keep converging far below
its first (``stall_increments``) stops with a report rather than crawl.

A step may instead be controlled by a reaction (:class:`ReactionControl`): its loads are a pattern
times a load factor that is one more unknown, and its increments ramp the sum of chosen reactions
(the push-off's vertical ground reaction) to a target. Each iteration solves the bordered system

    [ K_ff   -p ] [du]   [ R           ]
    [ g^T     0 ] [dl] = [ G* - w.r(u) ]      g = K_cf^T w: the reactions' change per du

by two solves with one factorisation, du = a + dl b with K_ff a = R and K_ff b = p (the load
factor is solved for, not searched for: the constraint meets its target to Newton's own rate).
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, fields, replace
from typing import Callable

import numpy as np
import scipy.sparse as sp

from footfe.errors import LinearSolverError, MaterialStabilityError, ModelError
from footfe.model.checks import check_constraints
from footfe.model.model import Model, Step
from footfe.solver.assembly import Assembler, InvertedElementsError
from footfe.solver.linalg import LinearSolver, coo_sum
from footfe.solver.rigid import StiffBodies, straight


TECHNIQUES = ("full newton", "quasi-newton")


#: how the stabilisation springs are released once the held first increment has converged (x their
#: stiffness, one solve per entry): all at once, and if that fails, from the held state again in
#: decades. On four coarse push-off meshes with stabilize 1e-5 the one-step release converged
#: every time (the whole first increment 18 iterations, 20-21 s, where 1e-4 and the decades took
#: 24-26 and 27-30 s; 1e-5 with the decades: 29).
RELEASE_SCHEDULES = ((0.0,), (0.1, 0.01, 0.0))


@dataclass
class SolverOptions:
    residual_tol: float = 5e-3  # ABAQUS R_n^alpha
    residual_tol_slow: float = 2e-2  # ABAQUS R_p^alpha, used after slow_after iterations (I_P = 9)
    slow_after: int = 9
    # a Newton iteration whose line search cut its correction to at most this fraction without
    # halving the largest residual has stalled: the residual sits at a kink of the energy (a skin
    # point on a facet edge or the stick/slip boundary) that the tangent does not see, and every
    # further iteration gains a few per cent (the standard push-off: 7.7e-3 -> 6.9e-3 N over four
    # iterations of s = 0.04, q ~ 1 N). There the slow tolerance (R_p) holds at once, as it would
    # after slow_after iterations. None: only slow_after makes an increment slow (ABAQUS's rule)
    stall_step: float | None = 0.1
    # ANSYS's force criterion (CNVTOL,F,,FTOL,2; FTOL = 0.5 % by default there): past slow_after
    # iterations, ||R_free||_2 <= force_norm_tol * ||F_ref||_2 with F_ref the applied loads and the
    # reactions. None: ABAQUS's criteria only. It bounds what a point cycling on a friction or
    # contact-stop kink leaves (measured on the foot: 0.05-0.16 N at one plantar node, period 3-6,
    # while ABAQUS's 0.02 q is 0.004-0.011 N and ||F_ref|| ~ 100 N)
    force_norm_tol: float | None = None
    # the iteration after which the force criterion may accept an increment that is not its step's
    # last (None: slow_after, as for the last). A step's intermediate increments only carry the
    # path to its end, whose state is accepted as before (measured: a coarse push-off baseline took
    # 76 iterations with 4 instead of 91, and ended at the same TMF and peak pressures)
    force_norm_after: int | None = None
    # the iteration after which the force criterion may take an iterate that an augmented-Lagrangian
    # update will refuse (a contribution's update_pending()), in any increment: that iterate is
    # the update's starting point, never a reported state. The settling's update steps otherwise
    # met ABAQUS's criteria only past slow_after, the load unchanged making C_n Du tiny: at
    # standard, iterations 4-10 of an update step at 4.6-6.8e-3 N (||R|| / ||F|| 1.7e-5 -> 5.9e-6)
    # before the update at iteration 10 (session 34). 0: from the first iteration (footfe run's: an
    # update step that keeps its facets starts in equilibrium, and took 5 iterations at 1e-2 to
    # 1.3e-3 N before the update at iteration 6, session 36). None: as any other iterate
    force_norm_before_update: int | None = None
    # where set (NewtonSolver.run_step's last_early, a callable), the force criterion takes an
    # increment early only where early_if(u, iteration) returns True: asked at an iterate within
    # it (past force_norm_after or not: the callable decides) where no update is pending
    early_if: Callable[[np.ndarray, int], bool] | None = None
    displacement_tol: float = 1e-2  # ABAQUS C_n^alpha
    max_iterations: int = 16
    # mm: a Newton correction moving any DOF further than this is scaled down to it before the line
    # search. At a converged state a bone whose joints have just opened is held by soft tissue
    # alone (~1 N/mm against bone's 1e4), and the first iteration of the next increment sent the
    # coarse foot's navicular 37 mm with tissue 114 mm (any increment size: the converged state's
    # own residual, inside tolerance, was enough), inverting the tissue at every halving down to
    # 1/16: the toe-flexors-off case stalled. Limited, the bone moves until its joints close again
    # and Newton goes on from there. None: unlimited
    max_correction: float | None = 2.0
    divergence_checks: int = 2  # consecutive residual increases that count as divergence (ABAQUS: 2)
    easy_iterations: int = 5
    growth: float = 1.5
    growth_after: int = 2  # easy increments in a row before the next grows (ABAQUS: 2)
    stretch: float = 0.25  # an increment leaving less than this x itself of the step takes the rest too
    cutback: float = 0.25
    line_search: bool = True
    # without the line search, a full Newton step whose largest residual exceeds this many times the
    # iteration's starting one is searched anyway: Newton's good steps raise the residual a few
    # times at most (the foot: up to x4), a lurch into a stiff contact by thousands (the foot's TMF
    # trial 2, its 5th iteration: 2.4e3 -> 1.5e7 N, after which the increment crawled to its
    # cutback at x0.4 per iteration). None: never
    blowup: float | None = 100.0
    # without the line search, the increments after a cutback run with it, until this many have
    # converged since the last cutback: a full Newton step can cycle where a damped one does not
    # (measured: the foot at TMF 14.5 N, a toe's skin point cycling at 0.85 N down to 7e-5 of the
    # step; the standard foot's first increments, 16 iterations and a cutback each), but damped
    # for good, a one-trial push-off that cut back early would crawl through the rest of the case
    # (damped increments took 10-12 iterations where full Newton's took 6-9). None: to the step's
    # end; 0: never
    line_search_on_cutback: int | None = 4
    # ABAQUS's *SOLUTION TECHNIQUE: "full newton" forms and factorises the tangent every iteration;
    # "quasi-newton" (FEBio's default, BFGS) factorises it at the start of each increment and then
    # corrects that factorisation with BFGS updates built from the residuals, each iteration costing a
    # residual evaluation and a back-substitution; the kernel is reformed after reform_kernel
    # updates (ABAQUS's REFORM KERNEL, 8) or when an update fails to lower the residual
    technique: str = "full newton"
    reform_kernel: int = 8
    # ABAQUS's *STATIC default (EXTRAPOLATION=LINEAR): an increment after the first of a step starts
    # from the last increment's change scaled to the new size instead of from the converged state
    extrapolate: bool = True
    # a step that crawls (this many converged increments in a row each under stall_fraction of its
    # first or largest allowed increment, whichever is smaller) stops with a report instead of
    # spending its max_increments (the foot near 2 kN: 14 N increments of 10-14 iterations,
    # ~40 s each, would take hours to its target). None: off (ABAQUS has no such rule)
    stall_increments: int | None = None
    stall_fraction: float = 0.1
    status_refusals: int = 3  # converged iterates contact points opening or closing may refuse per increment
    backend: str = "auto"
    precision: str = "mixed"  # footfe.solver.linalg.LinearSolver's: a single-precision LDL^T preconditioning CG in double
    # the inexact-Newton forcing term: a mixed-precision solve of K delta = R stops at
    # ||R - K delta|| <= linear_rtol ||R|| (Dembo, Eisenstat & Steihaug 1982). The next residual is
    # then that plus the step's quadratic part, and the convergence tests see the exact residual,
    # so a forcing term under the largest reduction one iteration needs (the push-off's: 3-70 x)
    # leaves the iterates as an exact solve's. 1e-6 cost the standard push-off about 1 s of CG a
    # solve (some 14 iterations of a single-precision back-substitution and a product with K);
    # coarse, one mesh: CG 5.3 s against 8.3 s a case, the same 63 iterations (session 28)
    linear_rtol: float = 1e-4
    # where set, and with the line search on, the forcing term follows Eisenstat & Walker's choice
    # 2 (1996): 0.9 (||R_k|| / ||R_k-1||)^2 between linear_rtol and this, and this at an increment's
    # first iteration: the iterations far from the solution are not solved more exactly than their
    # step can use. Coarse push-off, one mesh: CG 1.8 s against 5.2 s, 68 iterations against 69,
    # the peaks within 0.7 kPa (session 37; footfe run's default, config solver.linear_rtol_max).
    # Without the line search a full step is taken along the inexact direction, whose error in a
    # soft mode is not small, so there linear_rtol holds throughout. Not the default here: the
    # tilting lever's straight-line reference (tests/test_rigid.py: no line search, then damped
    # increments after a cutback) ran out of its 100 increments with 1e-2, where exact solves take 80
    linear_rtol_max: float | None = None
    n_threads: int | None = None
    check_constraints: bool = True
    # ABAQUS's *STATIC, STABILIZE, for the first increment only: a spring of stiffness
    # stabilize * max_i |K_ii(u0)| (over the node's DOFs) on every free node ties that increment's
    # motion to its start, so a model that is a mechanism until its contacts close and its
    # ligaments tighten (a skeleton in soft tissue with joints at their initial gap) gets a bounded
    # first step instead of a linearised lurch (measured on the foot with 6 mm ligaments: 37 mm
    # under 1 N, every cutback inverted tissue). Once the stabilised increment converges it is
    # solved again at the same load without the springs (RELEASE_SCHEDULES), so no accepted state
    # carries their force. Stiff parts (bone: K_ii ~ 1e4 N/mm) get a real spring; soft tissue
    # (~0.1 N/mm) next to none. None: off.
    stabilize: float | None = None
    # Drucker check of every solid material before solving: constants unstable within these nominal
    # strains (and volume ratios) are rejected; the full report over wider ranges is the user's to ask
    # for (materials' check_stability), since the thesis foam and tissue sets fail at large strains.
    stability_strain_range: tuple[float, float] | None = (-0.1, 0.1)
    stability_volume_range: tuple[float, float] = (0.8, 1.2)

    def __post_init__(self):
        if self.technique not in TECHNIQUES:
            raise ValueError(f"SolverOptions.technique must be one of {TECHNIQUES}, got {self.technique!r}")
        if self.reform_kernel < 1:
            raise ValueError(f"SolverOptions.reform_kernel must be >= 1, got {self.reform_kernel}")


@dataclass
class IncrementRecord:
    step: str
    increment: int
    time: float  # step time reached (if converged) or attempted
    dt: float
    iterations: int
    converged: bool
    residuals: list[float] = field(default_factory=list)  # max |R_free| per iteration
    corrections: list[float] = field(default_factory=list)  # max |applied correction| per iteration, mm
    # per iteration: the line search's step and the max_correction scaling (1: the full Newton
    # correction), as ABAQUS's message file reports them
    line_steps: list[float] = field(default_factory=list)
    correction_scales: list[float] = field(default_factory=list)
    reason: str = ""
    residual_nodes: list[int] = field(default_factory=list)  # node of the largest residual per iteration
    # node of the largest Newton correction per iteration (before max_correction scales it): where a
    # capped iteration's motion goes (a bone held by nothing stiff)
    correction_nodes: list[int] = field(default_factory=list)
    # ||R_free||_2 / ||loads and reactions||_2 per iteration (the force-norm criterion's ratio; nan
    # where the increment has no loads or reactions)
    force_ratios: list[float] = field(default_factory=list)
    # accepted by the force criterion before slow_after (SolverOptions.force_norm_after)
    early: bool = False
    # a reaction-controlled increment (ReactionControl): |target - w . r| per iteration, N
    control_residuals: list[float] = field(default_factory=list)
    #: and the load factor's change from the step's start to this increment's end
    load_change: float | None = None

    def absorb(self, later: "IncrementRecord") -> None:
        """Append a later stage's iterations (a stabilised increment's release) to this record:
        every per-iteration list, whichever fields it has."""
        self.iterations += later.iterations
        for f in fields(self):
            if isinstance(getattr(self, f.name), list):
                getattr(self, f.name).extend(getattr(later, f.name))


@dataclass(frozen=True)
class StopAsIs:
    """A step monitor's answer that ends the step at the increment just converged, as it was
    accepted: not iterated on to a last increment's criteria, because the caller will not keep it
    (the GRF search going back from an increment that overshot its target)."""


@dataclass(frozen=True)
class ReactionControl:
    """A step whose loads are ``f_start + mu * pattern`` with ``mu`` unknown, found so that the
    sum of reactions ``weights . r[dofs]`` (prescribed DOFs; weights default 1) reaches
    ``target`` at the step's end, ramping linearly from its value at the start over the step's
    increments. The step's own loads are not used. ``tol``: the constraint's tolerance relative
    to ``|target|`` (an increment converges when it and the force criteria are met).

    The push-off's muscles: ``pattern`` the loads of 1 N of total muscle force, ``dofs`` the pad
    bottom's vertical DOFs, ``target`` the vertical GRF (ABAQUS has no such control; its users
    search the load by trials, as this code did until session 35, about 30 iterations a case)."""

    pattern: np.ndarray
    dofs: np.ndarray
    target: float
    weights: np.ndarray | None = None
    tol: float = 1e-4

    def __post_init__(self):
        p = np.asarray(self.pattern, float).reshape(-1)
        if not np.any(p) or not np.all(np.isfinite(p)):
            raise ValueError("ReactionControl.pattern must be a finite, non-zero load vector (n_dof,)")
        if not np.isfinite(float(self.target)) or not self.tol > 0:
            raise ValueError(f"ReactionControl needs a finite target and tol > 0; got {self.target!r}, {self.tol!r}")
        d = np.asarray(self.dofs, np.int64).reshape(-1)
        w = np.ones(len(d)) if self.weights is None else np.asarray(self.weights, float).reshape(-1)
        if len(w) != len(d) or not len(d):
            raise ValueError(f"ReactionControl: {len(d)} DOFs and {len(w)} weights; they must match and not be empty")
        object.__setattr__(self, "pattern", p)
        object.__setattr__(self, "dofs", d)
        object.__setattr__(self, "weights", w)


@dataclass
class _Control:
    """A controlled increment's state: the load pattern (n_dof,), the weights on the step's
    prescribed DOFs (``dofs_c`` order), the increment's target and tolerance (N), and the load
    factor reached (from the step's start)."""

    pattern: np.ndarray
    w_c: np.ndarray
    target: float
    tol: float
    mu: float

    def value(self, f_int: np.ndarray, f_ext: np.ndarray, dofs_c: np.ndarray) -> float:
        """w . r: the controlled sum of reactions (f_int - f_ext at the prescribed DOFs)."""
        return float(self.w_c @ (f_int[dofs_c] - f_ext[dofs_c]))


@dataclass
class StepSummary:
    name: str
    converged: bool
    increments: int = 0
    cutbacks: int = 0
    iterations: int = 0
    wall_time: float = 0.0
    time_reached: float = 0.0
    period: float = 1.0
    message: str = ""
    #: a failed step its caller set aside, the solver back at the state the step began from (an
    #: augmented-Lagrangian update retried or given up, a landed state's settling that could not
    #: converge): the solve goes on from that state, so the failure is not the solution's
    superseded: bool = False
    #: a reaction-controlled step (ReactionControl): the load factor's change over it, its loads
    #: ending at f_start + load_change * pattern
    load_change: float = 0.0


@dataclass
class Solution:
    """End state of a solve. When ``converged`` is False, ``u`` is the last converged state."""

    u: np.ndarray  # (n_nodes, 3)
    reactions: np.ndarray  # (n_nodes, 3) at prescribed DOFs, zero elsewhere
    f_int: np.ndarray
    converged: bool
    steps: list[StepSummary]
    history: list[IncrementRecord]
    message: str = ""


class _System:
    """Internal forces and tangent of the solids and trusses plus any extra contributions.

    A contribution (e.g. a contact pair) provides ``evaluate(u, tangent) -> (f, K, symmetric)``
    with f (n_dof,) and K a sparse (n_dof, n_dof) matrix or None, and optionally
    ``begin_increment(u, renew)`` (renew False: an increment at the last converged one's load and
    state, which keeps its contact facets), ``accept_increment(u)``, ``check_iteration() -> str | None`` (a reason
    to refuse convergence: an augmented-Lagrangian update, or contact points opening or closing,
    a str whose ``status_only`` is True, footfe.contact.nts.StatusChange, which the solver lets
    pass at an increment's last iteration), ``status_changes() -> int`` (points whose
    status changed in the last iteration), ``end_iteration()`` (called after every iteration that
    did not converge), ``begin_line_search()`` and ``full_step_evaluated()`` (the line search's
    first evaluation was its longest step: the tangents at the shorter ones may take its contact
    status) and ``coupled_bodies(model)``.
    """

    def __init__(self, asm: Assembler, contributions):
        self.asm = asm
        self.contributions = list(contributions or [])
        #: one thread that evaluates the contributions while the assembler works (None: in turn)
        self._worker = ThreadPoolExecutor(1) if self.contributions and asm.n_threads > 1 else None
        #: (spring stiffness per DOF, state the springs hold to) while an increment is stabilised
        self.stabilization: tuple[np.ndarray, np.ndarray] | None = None
        #: footfe.solver.rigid.StiffBodies whose corrections turn them exactly (None: all linear)
        self.stiff_bodies = None

    def advance(self, u: np.ndarray, free: np.ndarray, delta: np.ndarray, s: float) -> np.ndarray:
        """The state a correction ``delta`` of the free DOFs reaches with step ``s``: u + s delta,
        except that stiff bodies take their rigid part as a finite rotation (footfe.solver.rigid)."""
        if self.stiff_bodies is None:
            return straight(u, free, delta, s)
        return self.stiff_bodies.advance(u, free, delta, s)

    def __call__(self, u: np.ndarray, tangent: bool = True):
        def contributions():
            return [c.evaluate(u, tangent) for c in self.contributions]

        if self._worker is None:
            f, K, _ = self.asm.assemble(u, tangent=tangent)
            evaluated = contributions()
        else:
            # the contributions (contact, tendons) on a second thread while the solids assemble,
            # their sums taken in the same order as in turn: the same bits. A standard push-off
            # run: its residuals 0.59 -> 0.48 s, its tangents 2.27 -> 2.09 s (the assembler's own
            # pool has the second core then; alone on one state: 0.76 -> 0.54 and 2.83 -> 1.94). An
            # evaluation the assembler refuses (inverted elements) leaves the contributions as they
            # were: an evaluation only rebinds their attributes (the last evaluation, the search's
            # preferred facets), which a shallow copy restores
            kept = [dict(vars(c)) for c in self.contributions]
            job = self._worker.submit(contributions)
            try:
                f, K, _ = self.asm.assemble(u, tangent=tangent)
            except BaseException:
                try:
                    job.result()
                except Exception:  # the assembler's error is the one to report
                    pass
                for c, d in zip(self.contributions, kept):
                    vars(c).clear()
                    vars(c).update(d)
                raise
            evaluated = job.result()
        extras, symmetric = [], True
        if self.stabilization is not None:
            k_s, u_s = self.stabilization
            f = f + k_s * (u - u_s)
            if tangent:
                extras.append(sp.diags(k_s, format="csr"))
        for fc, Kc, sym in evaluated:
            f = f + fc
            if Kc is not None:
                extras.append(Kc)
                symmetric &= bool(sym)
        # summed once here, so every use of the tangent sees one extra matrix (or None)
        return f, (K, coo_sum(extras) if extras else None, symmetric) if tangent else None

    def hook(self, name: str, *args):
        out = None
        for c in self.contributions:
            fn = getattr(c, name, None)
            if fn is not None:
                r = fn(*args)
                out = out or r
        return out

    def refusal(self):
        """Every contribution's ``check_iteration``, reduced by :func:`first_refusal`."""
        return first_refusal([c.check_iteration() for c in self.contributions if hasattr(c, "check_iteration")])


def first_refusal(found: list):
    """Of ``check_iteration`` reasons (None: no refusal), one that changed the problem (an
    augmented-Lagrangian update) before one that only reports contact points changing status
    (``status_only``), which leaves the residual exact; None if there is none."""
    found = [r for r in found if r is not None]
    return next((r for r in found if not getattr(r, "status_only", False)), found[0] if found else None)


class _Partition:
    """Free / prescribed DOF split of a CSR pattern, computed once per step."""

    def __init__(self, asm: Assembler, prescribed: np.ndarray):
        n = asm.n_dof
        self.fixed = np.zeros(n, bool)
        self.fixed[prescribed] = True
        self.free_dofs = np.flatnonzero(~self.fixed)
        self.fixed_dofs = np.flatnonzero(self.fixed)
        newpos = np.full(n, -1, np.int64)
        newpos[self.free_dofs] = np.arange(len(self.free_dofs))
        newpos_c = np.full(n, -1, np.int64)
        newpos_c[self.fixed_dofs] = np.arange(len(self.fixed_dofs))
        row = np.repeat(np.arange(n), np.diff(asm.indptr))
        col = asm.indices
        rf = ~self.fixed[row]
        self.idx_ff = np.flatnonzero(rf & ~self.fixed[col])
        self.idx_fc = np.flatnonzero(rf & self.fixed[col])
        nf = len(self.free_dofs)
        self.ff_indices = newpos[col[self.idx_ff]].astype(np.int32)
        self.ff_indptr = np.zeros(nf + 1, np.int64)
        np.cumsum(np.bincount(newpos[row[self.idx_ff]], minlength=nf), out=self.ff_indptr[1:])
        self.fc_rows = newpos[row[self.idx_fc]]
        self.fc_cols = newpos_c[col[self.idx_fc]]
        self.nf, self.nc = nf, len(self.fixed_dofs)
        self.newpos = newpos
        # K_ff's pattern: the elements' plus every contact coupling seen so far in this step, as
        # sorted CSC keys col * nf + row; entries of contacts that opened stay as stored zeros
        ff_cols = np.repeat(np.arange(nf, dtype=np.int64), np.diff(self.ff_indptr))
        self._base_keys = ff_cols * nf + self.ff_indices
        self._set_pattern(self._base_keys)

    def _set_pattern(self, keys: np.ndarray) -> None:
        nf = self.nf
        self.keys = keys
        self.indptr = np.zeros(nf + 1, np.int64)
        np.cumsum(np.bincount(keys // nf, minlength=nf), out=self.indptr[1:])
        self.indices = (keys % nf).astype(np.int32)
        self.base_pos = np.searchsorted(keys, self._base_keys)

    def _insert(self, add: np.ndarray) -> None:
        """Add sorted keys absent from the pattern, updating its arrays in place of rebuilding them
        (the foot's pattern grows in about half its iterations: 0.155 s a rebuild of 3M keys)."""
        at = np.searchsorted(self.keys, add)
        shift = np.cumsum(np.bincount(at, minlength=len(self.keys) + 1))[:-1]  # added keys before each old one
        self.base_pos = self.base_pos + shift[self.base_pos]
        self.keys = np.insert(self.keys, at, add)
        self.indices = np.insert(self.indices, at, (add % self.nf).astype(np.int32))
        self.indptr = self.indptr.copy()
        self.indptr[1:] += np.cumsum(np.bincount(add // self.nf, minlength=self.nf))

    def K_ff(self, Ks) -> sp.csc_matrix:
        """The free-free block, on a pattern that only grows within a step: a contact point that
        closes or opens changes the values, not the pattern, so the linear solver's symbolic
        analysis (PARDISO: 0.1-0.2 s on the 26k-DOF contact benchmark, in 12 of its iterations
        before) is redone only when a new coupling appears."""
        K, extra, _ = Ks
        # K is symmetric, so its CSR arrays read as CSC are the same matrix (no transpose needed)
        base = K.data[self.idx_ff]
        if extra is None:
            if len(self.keys) == len(self._base_keys):
                return sp.csc_matrix((base, self.ff_indices, self.ff_indptr), shape=(self.nf, self.nf))
            data = np.zeros(len(self.keys))
            data[self.base_pos] = base
            return sp.csc_matrix((data, self.indices, self.indptr), shape=(self.nf, self.nf))
        # summed first (SciPy's C++ CSR conversion): the contacts' element blocks overlap, on the
        # foot 3.3M entries on 0.36M positions, and mapping them one by one took 0.22 s an iteration
        # column-major like the pattern's keys, so the keys come sorted and their search below walks
        # the pattern once (random needles cost the coarse foot 51 ms a call, sorted ones 17 ms)
        E = extra.tocsc()
        E.sum_duplicates()
        cols = np.repeat(np.arange(E.shape[1]), np.diff(E.indptr))
        r, c = self.newpos[E.indices], self.newpos[cols]
        keep = (r >= 0) & (c >= 0)
        ekeys = c[keep] * self.nf + r[keep]
        pos = np.searchsorted(self.keys, ekeys)
        found = pos < len(self.keys)
        found[found] = self.keys[pos[found]] == ekeys[found]
        if not found.all():
            # a sorted merge: np.union1d / np.unique take NumPy 2.4's hash path, 3-5 s for the
            # foot's 3M keys (measured: 42 s of a 126 s solve) against 40 ms for sort + insert
            add = np.sort(ekeys[~found])
            self._insert(add[np.concatenate(([True], add[1:] != add[:-1]))])
            pos = np.searchsorted(self.keys, ekeys)
        # astype: NumPy's bincount of no entries is int64 even with weights (no contact coupling
        # on a free DOF yet), which the float add below refuses
        data = np.bincount(pos, weights=E.data[keep], minlength=len(self.keys)).astype(np.float64, copy=False)
        data[self.base_pos] += base
        return sp.csc_matrix((data, self.indices, self.indptr), shape=(self.nf, self.nf))

    def K_fc_dot(self, Ks, du_c: np.ndarray) -> np.ndarray:
        K, extra, _ = Ks
        out = np.bincount(self.fc_rows, weights=K.data[self.idx_fc] * du_c[self.fc_cols], minlength=self.nf).astype(float)
        if extra is not None and self.nc and np.any(du_c):
            out += extra.tocsr()[self.free_dofs][:, self.fixed_dofs] @ du_c
        return out

    def K_cf_T_dot(self, Ks, w_c: np.ndarray) -> np.ndarray:
        """K_cf^T w: how the reactions' combination w . r changes with the free DOFs (the solids'
        K is symmetric, so its K_fc serves; the contributions' part is taken from its rows)."""
        K, extra, _ = Ks
        out = np.bincount(self.fc_rows, weights=K.data[self.idx_fc] * w_c[self.fc_cols], minlength=self.nf).astype(float)
        if extra is not None and self.nc:
            # the contributions' COO entries in the weighted rows only (the foot's pad and joints
            # have none there; a CSR conversion of their 3.3M entries cost more than the rest)
            E = extra.tocoo()
            w = np.zeros(len(self.fixed))
            w[self.fixed_dofs] = w_c
            wr = w[E.row]
            col = self.newpos[E.col]
            hit = (wr != 0) & (col >= 0)
            if hit.any():
                out += np.bincount(col[hit], weights=E.data[hit] * wr[hit], minlength=self.nf)
        return out


def _forcing_term(opt: SolverOptions, r: float, r_last: float | None) -> float:
    """The relative residual the next linear solve stops at (SolverOptions.linear_rtol_max).

    >>> opt = SolverOptions(linear_rtol=1e-4, linear_rtol_max=1e-2)
    >>> _forcing_term(opt, 50.0, None), _forcing_term(opt, 1.0, 100.0), _forcing_term(opt, 1e-3, 1.0)
    (0.01, 0.0001, 0.0001)
    >>> round(_forcing_term(opt, 5.0, 100.0), 6)
    0.00225
    >>> _forcing_term(SolverOptions(linear_rtol=1e-4, linear_rtol_max=1e-2, line_search=False), 50.0, None)
    0.0001
    """
    if opt.linear_rtol_max is None or not opt.line_search:
        return opt.linear_rtol
    if r_last is None or r_last <= 0.0:
        return opt.linear_rtol_max
    return float(min(max(0.9 * (r / r_last) ** 2, opt.linear_rtol), opt.linear_rtol_max))


def _step_options(options: SolverOptions, step: Step) -> SolverOptions:
    """The solver's options with the step's own *SOLUTION TECHNIQUE, if it has one."""
    if step.technique is None and step.reform_kernel is None:
        return options
    return replace(options, technique=step.technique or options.technique,
                   reform_kernel=step.reform_kernel or options.reform_kernel)


def _unique_bc(step: Step) -> tuple[np.ndarray, np.ndarray]:
    g = step.boundary.global_dofs
    g_u, first = np.unique(g, return_index=True)
    return g_u, step.boundary.values[first]


class NewtonSolver:
    """Incremental solution of a model, one step at a time, keeping the state between steps.

    ``solve()`` runs ``model.steps``; drivers that decide the next step from the last result (e.g.
    the ground-reaction targeting of footfe.model.targeting) call :meth:`run_step` with new Step
    objects, so the converged state, the load level and any contact history carry over.
    """

    def __init__(self, model: Model, options: SolverOptions | None = None, contributions: list | None = None,
                 u0: np.ndarray | None = None,
                 on_increment: Callable[[IncrementRecord], None] | None = None,
                 stiff_bodies: list[np.ndarray] | None = None) -> None:
        """``stiff_bodies``: node index arrays of bodies (bones) whose Newton corrections are
        applied as finite rotations (footfe.solver.rigid.StiffBodies); None: every node linearly."""
        opt = self.options = options or SolverOptions()
        self.model = model
        if model.contact_pairs:
            from footfe.contact import contributions_for

            contributions = [*contributions_for(model), *(contributions or [])]
        if opt.stability_strain_range is not None:
            for b in model.solid_blocks:
                if hasattr(b.material, "check_stability"):
                    try:
                        b.material.check_stability(strain_range=opt.stability_strain_range,
                                                   volume_range=opt.stability_volume_range, enforce=True)
                    except MaterialStabilityError as exc:
                        raise MaterialStabilityError(f"block {b.name!r}: {exc}") from None
        self.coupled = [g for c in (contributions or []) if hasattr(c, "coupled_bodies") for g in c.coupled_bodies(model)]
        if opt.check_constraints:
            for st in model.steps:
                check_constraints(model, st, self.coupled)
        self.asm = Assembler(model, n_threads=opt.n_threads)
        self.system = _System(self.asm, contributions)
        if stiff_bodies:
            self.system.stiff_bodies = StiffBodies(model.nodes, stiff_bodies)
        self.lin = LinearSolver(opt.backend, opt.precision)
        self.on_increment = on_increment
        n = model.n_dof
        self.u = np.zeros(n) if u0 is None else np.asarray(u0, float).reshape(-1).copy()
        self.f_prev = np.zeros(n)  # external loads at the end of the last converged step
        self.history: list[IncrementRecord] = []
        self.summaries: list[StepSummary] = []
        self.f_int, _ = self.system(self.u, tangent=False)
        self.last_step: Step | None = None
        self._part: _Partition | None = None
        self._renew_next = True  # False: the next increment keeps the contacts' facets (restore_state)

    @property
    def converged(self) -> bool:
        return all(s.converged or s.superseded for s in self.summaries)

    def keep_facets(self) -> None:
        """The next increment keeps the contacts' facets of the converged state (as after
        ``restore_state(..., keep_facets=True)``), so it starts in that state's equilibrium."""
        self._renew_next = False

    def contribution_history(self) -> dict[str, np.ndarray]:
        """The history the contributions carry from one converged increment to the next (contact
        anchors, status, multipliers, facets), keyed ``"<i>:<pair>:<field>"``: with ``u`` and the load
        level it is the whole state a checkpoint must hold (numpy.savez-able arrays)."""
        out = {}
        for i, c in enumerate(self.system.contributions):
            if hasattr(c, "history_state"):
                name = getattr(getattr(c, "pair", None), "name", type(c).__name__)
                out.update({f"{i}:{name}:{k}": v for k, v in c.history_state().items()})
        return out

    def restore_contribution_history(self, saved) -> bool:
        """Take up a :meth:`contribution_history` saved with the converged state ``self.u``
        (``saved`` may hold other keys too, e.g. a checkpoint's ``u``); the internal forces are
        evaluated again with it. Returns False, changing nothing, when ``saved`` holds no history
        at all (a checkpoint written without it); a model whose contributions differ from the
        saved ones is refused (ModelError naming the first that does not fit)."""
        keys = [k for k in saved if k.count(":") >= 2]
        if not keys:
            return False
        for i, c in enumerate(self.system.contributions):
            if not hasattr(c, "history_state"):
                continue
            name = getattr(getattr(c, "pair", None), "name", type(c).__name__)
            prefix = f"{i}:{name}:"
            mine = {k[len(prefix):]: saved[k] for k in keys if k.startswith(prefix)}
            if not mine:
                raise ModelError(f"the saved state has no contact history for contribution {i} ({name!r}): it was "
                                 "written for another model or contact set-up")
            c.restore_history(mine, self.u)
        self.f_int, _ = self.system(self.u, tangent=False)
        return True

    def saved_state(self, u: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """A converged state to come back to (:meth:`restore_state`): the displacements ``u``
        (default the solver's; a step monitor passes the increment's) and the contributions'
        history there (contact anchors, status, facets, multipliers). Call it at the converged
        increment it describes: the history is the contributions' current one (after a failed
        increment the solver is back at the last converged u, but its contacts have begun the
        failed one: their facets renewed, a lagged update taken up)."""
        return {"u": np.array(self.u if u is None else u, float), **self.contribution_history()}

    def restore_state(self, saved: dict[str, np.ndarray], f_prev: np.ndarray, keep_facets: bool = False) -> None:
        """Go back to a :meth:`saved_state`, whose external loads were ``f_prev``: the next step
        starts from it as if nothing had been solved after it (its contact history included).
        ``keep_facets``: the next increment keeps the contacts' facets of that state instead of
        renewing them, so that it starts in the state's equilibrium (a cut-back retry renews).
        Renewed, the facets that points slid past during the increment that converged there move
        the equilibrium: a two-pass push-off's GRF by 23 N at the same TMF (session 24)."""
        self.u = np.array(saved["u"], float)
        self.f_prev = np.array(f_prev, float)
        if not self.restore_contribution_history(saved):
            self.f_int, _ = self.system(self.u, tangent=False)
        self._renew_next = not keep_facets

    def reactions(self) -> np.ndarray:
        """Reaction forces (n_nodes, 3) at the DOFs prescribed in the last step: f_int - f_ext there."""
        rf = np.zeros(self.model.n_dof)
        if self.last_step is not None:
            dofs_c, _ = _unique_bc(self.last_step)
            rf[dofs_c] = self.f_int[dofs_c] - self.f_prev[dofs_c]
        return rf.reshape(-1, 3)

    def run_step(self, step: Step,
                 monitor: Callable[[float, np.ndarray, np.ndarray], float | StopAsIs | None] | None = None,
                 control: ReactionControl | None = None,
                 last_early: bool | Callable[[np.ndarray, int], bool] = False) -> StepSummary:
        """Solve one step from the current state; on failure the state stays at the last converged increment.

        ``monitor(t, reactions, u)`` is called after every converged increment with the step time
        reached, the reactions (n_nodes, 3) and the displacement (n_dof,) there; it may return a step time at which the step
        is to end instead of at its period (ABAQUS's *STATIC, STOP CONDITION; an output-controlled
        load, e.g. the push-off's muscle force that lands the ground reaction on its target). The
        increments that follow are shortened to land on it; a time already reached ends the step
        there, converged, with the loads at that fraction; :class:`StopAsIs` ends it there without
        iterating an increment the force criterion accepted early on to the last one's criteria.

        ``control``: the step's loads are ``control.pattern`` times a load factor solved for so that
        its reactions' sum ramps to ``control.target`` (:class:`ReactionControl`; the step's own
        loads are not used, its boundary is); ``StepSummary.load_change`` reports the factor's
        change, and the solver's loads end at f_start + load_change * pattern.

        ``last_early``: the step's last increment may be taken by the force criterion as an
        intermediate one is (SolverOptions.force_norm_after); a callable ``(u, iteration) -> bool``:
        only at an iterate where it returns True (SolverOptions.early_if), from whichever iteration
        it says. The monitor then decides: StopAsIs keeps it (a caller whose next step
        starts from it anyway), anything else has it iterated on at the same load to the last
        one's criteria."""
        opt, system, n = _step_options(self.options, step), self.system, self.model.n_dof
        if opt.check_constraints and step not in self.model.steps:
            check_constraints(self.model, step, self.coupled)
        u, f_int = self.u, self.f_int
        t0 = time.perf_counter()
        dofs_c, vals_end = _unique_bc(step)
        vals_start = u[dofs_c].copy()
        if self._part is None or not np.array_equal(self._part.fixed_dofs, dofs_c):
            # kept while the prescribed DOFs are the same (the push-off's TMF trials), with the
            # contact couplings its pattern has gathered: a fresh one re-adds them (143k keys on
            # the coarse foot) and the first iteration of the step redoes the analysis
            self._part = _Partition(self.asm, dofs_c)
        part = self._part
        # supports held at zero all through the step (the push-off's tibia and fibula): the elements
        # between them stay in their reference state and are left out of the assembly
        zero = (vals_start == 0) & (vals_end == 0)
        nodes, count = np.unique(dofs_c[zero] // 3, return_counts=True)
        self.asm.hold(nodes[count == 3])
        f_start = self.f_prev
        f_end = step.loads.vector(n)
        if control is not None:
            w_c, mu = self._control_weights(control, dofs_c, step), 0.0
            G0 = float(w_c @ (f_int[dofs_c] - f_start[dofs_c]))
        inc = step.incrementation
        T = inc.period
        summ = StepSummary(step.name, converged=False, period=T)
        t, dt = 0.0, min(inc.initial, T)
        easy_streak = 0
        damped = None  # converged increments since this step's last cutback (None: no cutback yet)
        q_hist: list[float] = []
        last = None  # (change of u, size) of the step's last converged increment
        small, small_dt = 0, opt.stall_fraction * min(inc.initial, inc.maximum)
        T_stop = T  # where the step ends: its period unless the monitor says otherwise
        as_is = False  # the monitor ended the step with StopAsIs
        while t < T_stop * (1 - 1e-12):
            if summ.increments >= inc.max_increments:
                summ.message = f"step {step.name!r}: maximum number of increments ({inc.max_increments}) reached at time {t:g}/{T:g}"
                break
            dt = min(dt, T_stop - t, inc.maximum)
            if 0 < T_stop - t - dt < opt.stretch * dt and T_stop - t <= inc.maximum:
                # a remnant this small would cost a whole increment's iterations (the push-off: 7
                # for the last 3 % of a TMF trial): take it with this one
                dt = T_stop - t
            frac = (t + dt) / T
            ctl = None
            if control is None:
                f_ext = f_start + (f_end - f_start) * frac
            else:
                f_ext = f_start + mu * control.pattern
                target = G0 + (control.target - G0) * frac
                ctl = _Control(control.pattern, w_c, target, control.tol * max(abs(control.target), abs(G0)), mu)
            uc_target = vals_start + (vals_end - vals_start) * frac
            rec = IncrementRecord(step.name, summ.increments + 1, t + dt, dt, 0, False)
            flux = np.union1d(dofs_c, np.flatnonzero(f_ext if control is None else f_ext + control.pattern))
            lsc = opt.line_search_on_cutback
            opt_i = (replace(opt, line_search=True) if damped is not None and (lsc is None or damped < lsc) else opt)
            if t + dt >= T_stop * (1 - 1e-12):
                # the step's last: the state it reports, unless the caller's last_early says it is not
                opt_i = (replace(opt_i, force_norm_after=None) if not last_early
                         else replace(opt_i, early_if=last_early) if callable(last_early) else opt_i)
            # only the first increment from an unloaded state: a resumed or restored loaded state is
            # an equilibrium whose contacts have closed, and held and released there it paid a
            # release stage on every resume
            if (opt.stabilize is not None and control is None and not any(r.converged for r in self.history)
                    and not self.f_prev.any()):
                u_new, ok, f_new = self._stabilised_increment(part, u, f_ext, dofs_c, uc_target, q_hist, rec, flux, opt)
            else:
                # (a controlled increment's load is its unknown: an extrapolated guess of u would
                # carry the last increment's load change, not this one's)
                u_pred = (u + (dt / last[1]) * last[0] if opt.extrapolate and last is not None and control is None
                          else None)
                u_new, ok, f_new = _increment(system, self.lin, part, u, f_ext, dofs_c, uc_target, q_hist, opt_i, rec,
                                              flux, u_pred, renew=self._renew_next, control=ctl)
            if ok and ctl is not None:
                rec.load_change = ctl.mu
            self._renew_next = True
            damped = 0 if not ok else (None if damped is None else damped + 1)
            summ.iterations += rec.iterations
            self.history.append(rec)
            if self.on_increment:
                self.on_increment(rec)
            if ok:
                last = (u_new - u, dt)
                u, f_int = u_new, f_new
                t += dt
                if control is not None:
                    mu = ctl.mu
                    f_ext = f_start + mu * control.pattern
                summ.increments += 1
                q_hist.append(_force_scale(f_int, flux, self.asm))
                easy_streak = easy_streak + 1 if rec.iterations <= opt.easy_iterations else 0
                small = small + 1 if dt < small_dt * (1 - 1e-9) else 0
                if opt.stall_increments is not None and small >= opt.stall_increments and t < T * (1 - 1e-12):
                    summ.message = (
                        f"step {step.name!r} stalled at time {t:.4g} of {T:g}: {small} increments in a row converged "
                        f"under {opt.stall_fraction:g} of the first increment (the last {dt:.3g}). The state returned "
                        "is the last converged one; the model is crawling (a contact cycling or stiffening, "
                        "crushed elements: see the residual history), so reduce the load or refine the mesh")
                    break
                if easy_streak >= opt.growth_after:
                    dt *= opt.growth
                    easy_streak = 0
                if monitor is not None:
                    rf = np.zeros(n)
                    rf[dofs_c] = f_int[dofs_c] - f_ext[dofs_c]
                    stop = monitor(t, rf.reshape(-1, 3), u)
                    as_is = isinstance(stop, StopAsIs)
                    T_stop = T if stop is None else t if as_is else min(T, max(float(stop), t))
            else:
                summ.cutbacks += 1
                easy_streak = 0
                dt *= opt.cutback
                if dt < inc.minimum * (1 - 1e-9):
                    summ.message = (
                        f"step {step.name!r} stopped at time {t:g} of {T:g}: increment {dt:.3g} is below the minimum "
                        f"{inc.minimum:g} after cutbacks (last failure: {rec.reason}). The state returned is the last "
                        "converged one; reduce the load, refine the mesh or check the materials"
                    )
                    break
        if t >= T_stop * (1 - 1e-12) and summ.increments and self.history[-1].early and not as_is:
            # the monitor ended the step on an increment the force criterion took early (it could
            # not know that one would be the last): the state the step reports is iterated on, at
            # the same load, to the criteria of a step's last increment. With the joints' facets
            # it converged with: renewed, they put 1077 N of residual on a talonavicular node of the
            # standard foot (from 0.05 N), and the iterating on took 10 iterations (session 22)
            rec = IncrementRecord(step.name, summ.increments + 1, t, 0.0, 0, False)
            ctl = None if control is None else _Control(control.pattern, w_c, control.target, ctl.tol, mu)
            u_new, ok, f_new = _increment(system, self.lin, part, u, f_ext, dofs_c, uc_target, q_hist,
                                          replace(opt, force_norm_after=None), rec, flux, renew=False,
                                          du_before=last[0] if last is not None else None, control=ctl)
            if ok and ctl is not None:
                rec.load_change = ctl.mu
            summ.iterations += rec.iterations
            self.history.append(rec)
            if self.on_increment:
                self.on_increment(rec)
            if ok:
                u, f_int = u_new, f_new
                if control is not None:
                    mu = ctl.mu
            else:
                T_stop = np.inf  # not converged: the state kept is an intermediate increment's
                summ.message = (f"step {step.name!r}: its last increment, accepted early by the force criterion, "
                                f"did not converge to a step's final criteria at the same load ({rec.reason})")
        summ.time_reached = t
        summ.wall_time = time.perf_counter() - t0
        summ.converged = t >= T_stop * (1 - 1e-12)
        if summ.converged:
            summ.message = f"step {step.name!r} converged in {summ.increments} increments, {summ.iterations} iterations"
            if T_stop < T:
                summ.message += f", stopped by its monitor at time {t:.4g} of {T:g}"
        # the loads reached at the last converged increment (the step's end unless it stopped short), so
        # reactions stay consistent
        if control is not None:
            self.f_prev = f_start + mu * control.pattern
            summ.load_change = mu
        else:
            self.f_prev = f_end if t >= T * (1 - 1e-12) else f_start + (f_end - f_start) * (t / T)
        self.last_step = step
        self.u, self.f_int = u, f_int
        self.summaries.append(summ)
        return summ

    def _control_weights(self, control: ReactionControl, dofs_c: np.ndarray, step: Step) -> np.ndarray:
        """The control's weights on the step's prescribed DOFs (``dofs_c`` order); a DOF the step
        does not prescribe has no reaction to control."""
        if control.pattern.shape != (self.model.n_dof,):
            raise ValueError(f"ReactionControl.pattern has {control.pattern.shape[0]} entries; the model has "
                             f"{self.model.n_dof} DOFs")
        pos = np.searchsorted(dofs_c, control.dofs)
        ok = pos < len(dofs_c)
        ok[ok] = dofs_c[pos[ok]] == control.dofs[ok]
        if not ok.all():
            raise ModelError(f"ReactionControl: DOF(s) {control.dofs[~ok][:5].tolist()} are not prescribed in step "
                             f"{step.name!r}; only a reaction (a prescribed DOF's) can be controlled")
        w_c = np.zeros(len(dofs_c))
        np.add.at(w_c, pos, control.weights)
        return w_c

    def _stabilised_increment(self, part, u, f_ext, dofs_c, uc_target, q_hist, rec, flux, opt):
        """The first increment with SolverOptions.stabilize: solved held by springs to its start, then
        again at the same load without them, so the accepted state is an equilibrium: released at
        once, or if that fails, from the held state again in decades (a homotopy: the mechanism's
        state can lie far from where the springs held it; RELEASE_SCHEDULES). Returns like _increment.
        Always with the line search: released, the mechanism moves far from where the springs held
        it (on the push-off without it: 3 cutbacks of 33-42 iterations each, then a 0.3 % increment)."""
        system = self.system
        opt = replace(opt, line_search=True)
        # one isotropic spring per node (its stiffest direction), so that a node whose own
        # direction is the mechanism's still gets one
        k_node = np.abs(self.asm.assemble(u, tangent=True)[1].diagonal()).reshape(-1, 3).max(axis=1)
        k_s = np.zeros(len(u))
        k_s[part.free_dofs] = opt.stabilize * np.repeat(k_node, 3)[part.free_dofs]
        system.stabilization = (k_s, u.copy())
        try:
            u_new, ok, f_new = _increment(system, self.lin, part, u, f_ext, dofs_c, uc_target, q_hist, opt, rec, flux)
            if not ok:
                return u_new, ok, f_new
            f_s = float(np.abs(k_s * (u_new - u)).sum())
            u_held, failed = u_new, []
            for schedule in RELEASE_SCHEDULES:
                u_new = u_held
                for factor in schedule:
                    system.stabilization = (factor * k_s, u_new.copy()) if factor else None
                    rec2 = IncrementRecord(rec.step, rec.increment, rec.time, rec.dt, 0, False)
                    u_new, ok, f_new = _increment(system, self.lin, part, u_new, f_ext, dofs_c, uc_target, q_hist,
                                                  opt, rec2, flux)
                    rec.absorb(rec2)
                    if not ok:
                        break
                if ok:
                    break
                failed.append(f"{'at once' if len(schedule) == 1 else 'in ' + str(len(schedule)) + ' stages'}: "
                              f"{rec2.reason}")
        finally:
            system.stabilization = None
        rec.converged = ok
        held = f"stabilised first increment (spring forces {f_s:.3g} N in all)"
        if ok:
            note = (f"{held}, springs released" + (f" in {len(schedule)} stages" if len(schedule) > 1 else "")
                    + (f" after the release {'; '.join(failed)}" if failed else ""))
            rec.reason = f"{note}; {rec2.reason}" if rec2.reason else note
        else:
            rec.reason = f"{held}: the springs' release failed {'; '.join(failed)}"
        return u_new, ok, f_new

    def solution(self) -> Solution:
        failed = [s for s in self.summaries if not (s.converged or s.superseded)]
        message = failed[0].message if failed else "all steps converged"
        return Solution(self.u.reshape(-1, 3).copy(), self.reactions(), self.f_int, not failed, self.summaries,
                        self.history, message)


def solve(
    model: Model,
    options: SolverOptions | None = None,
    on_increment: Callable[[IncrementRecord], None] | None = None,
    u0: np.ndarray | None = None,
    contributions: list | None = None,
    on_step: Callable[[Step, np.ndarray, np.ndarray], None] | None = None,
) -> Solution:
    """Solve all steps of ``model``. Returns a Solution; never raises for non-convergence
    (``Solution.converged`` says it), but raises ModelError for an ill-posed model before starting.

    ``on_increment(record)`` is called after every attempted increment; ``on_step(step, u, rf)``
    after every converged step with displacements and reactions (n_nodes, 3)."""
    solver = NewtonSolver(model, options, contributions, u0, on_increment)
    for step in model.steps:
        summ = solver.run_step(step)
        if not summ.converged:
            break
        if on_step is not None:
            on_step(step, solver.u.reshape(-1, 3).copy(), solver.reactions())
    return solver.solution()


def _force_scale(f_int: np.ndarray, flux_dofs: np.ndarray | None = None, asm=None) -> float:
    """ABAQUS's q: the average force magnitude the model carries: the larger of the elements' mean
    nodal force (``asm.force_scale``, ABAQUS's definition) and the mean force where it enters or
    leaves (loads and reactions, ``flux_dofs``; this alone covers truss-only models). The net
    assembled force of an interior node is the residual itself, ~0 at equilibrium: averaged over
    all DOFs it made q, and with it the tolerance, tiny (0.005 q ~ 1e-4 N on a foot carrying 600 N)."""
    a = np.abs(f_int if flux_dofs is None or not len(flux_dofs) else f_int[flux_dofs])
    nz = a[a > 1e-300]
    q = float(nz.mean()) if nz.size else 0.0
    return max(q, float(getattr(asm, "force_scale", 0.0) or 0.0))


def _increment(system, lin, part, u_conv, f_ext, dofs_c, uc_target, q_hist, opt, rec, flux=None, u_pred=None,
               renew=True, du_before=None, control: _Control | None = None):
    """One increment; returns (u, converged, f_int). ``u_pred``: an extrapolated guess of the
    solution, taken as the start instead of ``u_conv`` when its residual is smaller than the force
    the first iteration from ``u_conv`` would correct (the imbalance of the new loads and of the
    prescribed motion, linearised); a guess that overshoots (a stiffening foot, an extrapolation
    into contact) or inverts elements is dropped. ``renew=False``: the contributions keep the
    converged increment's contact facets (an increment at its load and state). ``du_before``: the
    displacement change an early-accepted increment at this load already made, which this one
    continues: the correction criterion's increment (ABAQUS's C_n Du_max) is measured from that
    increment's start, not from its early-accepted end (there Du is the corrections themselves, and
    the criterion asked for a hundredfold fall: 8 iterations from 0.007 N to 8e-6 N on the standard
    foot, session 24). ``control``: the load factor is an unknown (the bordered system of the
    module's docstring), ``control.mu`` the value the increment ends on; ``f_ext`` is then the
    loads at its start."""
    free = part.free_dofs
    p_free = None if control is None else control.pattern[free]
    system.hook("begin_increment", u_conv, renew)
    try:
        f_int, K = system(u_conv, tangent=True)
    except InvertedElementsError as exc:  # cannot happen at a converged state unless u0 was bad
        rec.reason = str(exc)
        return u_conv, False, None
    du_c = uc_target - u_conv[dofs_c]
    R = f_ext - f_int
    rhs = R[free] - part.K_fc_dot(K, du_c)
    u = u_conv.copy()
    u[dofs_c] = uc_target
    qn = opt.technique == "quasi-newton"
    if u_pred is not None and len(free):
        up = u_pred.copy()
        up[dofs_c] = uc_target
        try:
            # quasi-Newton: the guess's residual alone decides; its tangent only if it is taken
            f_p, K_p = system(up, tangent=not qn)
        except InvertedElementsError:
            f_p = None
        if f_p is not None and np.abs((f_ext - f_p)[free]).max() < np.abs(rhs).max():
            u, f_int, K, du_c = up, f_p, (system(up, tangent=True)[1] if qn else K_p), np.zeros(len(dofs_c))
            R = f_ext - f_int
            rhs = R[free]
    prev_r = np.inf
    grow = 0
    refusals = 0
    updates: list[tuple[np.ndarray, np.ndarray, float]] = []  # BFGS pairs (du, dR, 1 / du.dR) since the kernel
    reform = fresh = False
    r_last = None
    for it in range(1, opt.max_iterations + 1):
        rec.iterations = it
        r_now = float(np.linalg.norm(rhs))
        eta, r_last = _forcing_term(opt, r_now, r_last), r_now
        try:
            if reform:
                f_int, K = system(u, tangent=True)
                updates.clear()
            fresh = it == 1 or reform or not qn  # this iteration's direction comes from a new tangent
            delta = (lin.solve(part.K_ff(K), rhs, symmetric=K[2], rtol=eta) if fresh
                     else _bfgs_direction(lin, updates, rhs))
        except LinearSolverError as exc:
            rec.reason = str(exc)
            return u_conv, False, None
        except InvertedElementsError as exc:  # pragma: no cover - u was evaluated before
            rec.reason = f"iteration {it}: {exc}"
            return u_conv, False, None
        reform = False
        if control is not None:
            # the bordered system by two solves on one factorisation (the BFGS inverse where that
            # is the direction's): du = a + dmu b meets g . du = the constraint's residual. The
            # second to the first's forcing term: refined to REFINE_TOL, its CG missed that within
            # CG_MAXITER and fell back to a double-precision factorisation (10 s) in the standard
            # push-off's landing and first update, and the run took 64 s longer (16 min 09 s now)
            try:
                b = lin.resolve(p_free, rtol=eta) if fresh else _bfgs_direction(lin, updates, p_free)
            except LinearSolverError as exc:
                rec.reason = str(exc)
                return u_conv, False, None
            g = part.K_cf_T_dot(K, control.w_c)
            gb = float(g @ b)
            if not (np.isfinite(gb) and abs(gb) > 1e-12 * float(np.linalg.norm(g) * np.linalg.norm(b))):
                rec.reason = (f"iteration {it}: the controlled reactions do not respond to the load pattern "
                              f"(g . K^-1 p = {gb:.3g}): the load cannot steer them (a body not yet on its support?)")
                return u_conv, False, None
            dmu = (control.target - control.value(f_int, f_ext, dofs_c) - float(g @ delta)) / gb
            delta = delta + dmu * b
            # the load factor is taken whole and the line search runs at the new load, as a
            # load-controlled increment's first iteration does
            control.mu += dmu
            f_ext = f_ext + dmu * control.pattern
            R = f_ext - f_int
        scale = 1.0
        big_at = int(np.argmax(np.abs(delta))) if len(delta) else -1
        if opt.max_correction is not None and len(delta):
            big = float(np.abs(delta[big_at]))
            if big > opt.max_correction:
                scale = opt.max_correction / big
                delta = delta * scale
        step_u = u.copy()
        try:
            # the first iteration of an increment with prescribed motion starts from a state whose
            # residual is not known (the prescribed DOFs just moved); without it, it is R at u_conv
            searchable = it > 1 or not np.any(du_c)
            s, f_int, K_new = _line_search(system, step_u, delta, free, f_ext, opt, R[free] if searchable else None,
                                           tangent=not qn)
        except InvertedElementsError as exc:
            rec.reason = f"iteration {it}: {exc}"
            return u_conv, False, None
        K = K if qn else K_new
        u = system.advance(step_u, free, delta, s)
        R_before = R[free] if searchable else None
        R = f_ext - f_int
        if qn:
            if R_before is not None:
                du, dR = s * delta, R_before - R[free]  # the secant K du = dR the BFGS update satisfies
                curvature = float(du @ dR)
                if curvature > 1e-12 * float(np.linalg.norm(du) * np.linalg.norm(dR)):
                    updates.append((du, dR, 1.0 / curvature))
                else:  # not a descent pair (a contact opening, an unstable state): start afresh
                    reform = True
            reform |= len(updates) >= opt.reform_kernel
        a_R = np.abs(R[free])
        worst = int(np.argmax(a_R)) if len(free) else -1
        r_max = float(a_R[worst]) if len(free) else 0.0
        c_max = float(np.abs(s * delta).max()) if len(free) else 0.0
        du_max = float(np.abs(u - u_conv if du_before is None else u - u_conv + du_before).max())
        q = np.mean([*q_hist, _force_scale(f_int, flux, system.asm)])
        rec.residuals.append(r_max)
        rec.corrections.append(c_max)
        rec.line_steps.append(float(s))
        rec.correction_scales.append(scale)
        rec.residual_nodes.append(int(free[worst]) // 3 if len(free) else -1)
        rec.correction_nodes.append(int(free[big_at]) // 3 if big_at >= 0 else -1)
        if not np.isfinite(r_max):
            rec.reason = f"iteration {it}: non-finite residual"
            return u_conv, False, None
        # ABAQUS's R_p: once convergence is slow (past I_P iterations, or stalled), 0.02 q is accepted
        stalled = (opt.stall_step is not None and it > 1 and s <= opt.stall_step
                   and r_max > 0.5 * rec.residuals[-2] and r_max <= opt.residual_tol_slow * q)
        slow = it > opt.slow_after or stalled
        tol = max(opt.residual_tol, opt.residual_tol_slow) if slow else opt.residual_tol
        res_ok = r_max <= tol * q
        settled = slow
        by_norm = ""
        r2, f2 = float(np.linalg.norm(R[free])), (float(np.linalg.norm(f_int[flux])) if flux is not None and len(flux) else 0.0)
        rec.force_ratios.append(r2 / f2 if f2 > 0 else float("nan"))
        norm_from = opt.slow_after if opt.force_norm_after is None else opt.force_norm_after
        within = opt.force_norm_tol is not None and f2 > 0 and r2 <= opt.force_norm_tol * f2
        if res_ok or not within:
            by_force = False
        elif opt.early_if is None:
            by_force = it > norm_from
        else:
            # not asked while an update is pending: that iterate is refused for the update anyway
            by_force = not system.hook("update_pending") and opt.early_if(u, it)
        rec.early = by_force and not settled
        if by_force:
            res_ok = settled = True  # the force criterion needs no small correction (ANSYS's alone)
            by_norm = f"accepted by the force-norm criterion (||R|| {r2:.3g} N <= {opt.force_norm_tol:g} x {f2:.3g} N)"
        # a node cycling between two near-equilibria (a contact point at a facet edge or stick/slip
        # boundary) keeps the correction large while the residual dips inside the tolerance once
        # per cycle (measured: period-3 cycles 0.1 / 0.016 / 0.0044 N, q ~ 0.5 N): once slow, a
        # residual within R_p is equilibrium enough (the residual is exact; the correction is not)
        # CalculiX's checkconvergence (and ABAQUS's rate estimate): once the residual is within its
        # tolerance and still falling, the next correction is estimated as c r_i / r_(i-1); when that
        # is under C_n Du the increment has converged (measured on bench_contact: 2 of 43 iterations)
        c_next = c_max * r_max / rec.residuals[-2] if it > 1 and 0 < r_max < rec.residuals[-2] else np.inf
        small_c = min(c_max, c_next) <= opt.displacement_tol * max(du_max, 1e-300)
        refused_update = False
        converged = (res_ok and (small_c or settled)) or r_max <= 1e-13 * max(q, 1e-300) or (q == 0 and r_max == 0)
        if control is not None:
            off = abs(control.target - control.value(f_int, f_ext, dofs_c))
            rec.control_residuals.append(off)
            converged = converged and off <= control.tol
        if (not converged and opt.force_norm_before_update is not None and it > opt.force_norm_before_update
                and opt.force_norm_tol is not None and f2 > 0 and r2 <= opt.force_norm_tol * f2
                and (control is None or off <= control.tol) and system.hook("update_pending")):
            # within the force criterion, and an augmented-Lagrangian update will refuse this
            # iterate anyway (SolverOptions.force_norm_before_update): the update is made here
            refusal = system.refusal()
            refused_update = refusal is not None and not getattr(refusal, "status_only", False)
        elif converged:
            stall_note = (f"stalled: the line search cut iteration {it} to s = {s:.2g} with |R|max {r_max:.3g} N "
                          f"within the slow tolerance ({opt.residual_tol_slow:g} q)") if (
                              stalled and it <= opt.slow_after and r_max > opt.residual_tol * q) else ""
            by_norm = "; ".join(r for r in (by_norm, stall_note) if r)
            refusal = system.refusal()
            # the residual is exact whatever the contact status (penalty laws are continuous), so a
            # status flip only earns more iterations a few times: points cycling on the stick/slip
            # or open/closed boundary would otherwise refuse a converged state forever (measured:
            # a period-4 cycle at |R| = 0.008-0.16 N, far inside the tolerance); and none past the
            # increment's last iteration, where a refusal would only cut it back (the fresh
            # standard foot, session 25: inside the force criterion from iteration 14, refused at
            # 14, 15 and 16, then 10 more iterations at a quarter of the increment)
            # (an update that changed the problem, an augmented multiplier, always refuses: the
            # iterate is in equilibrium with the old multipliers, not the new)
            status_only = getattr(refusal, "status_only", False)
            refusals += status_only
            last_chance = it == opt.max_iterations and status_only
            if refusal is None or (status_only and refusals > opt.status_refusals) or last_chance:
                rec.reason = by_norm
                if refusal is not None:
                    rec.reason = "; ".join(r for r in (by_norm, f"accepted within tolerance although {refusal[0].lower()}{refusal[1:]}") if r)
                rec.converged = True
                system.hook("accept_increment", u)
                return u, True, f_int
            refused_update = refusal is not None and not status_only
        if refused_update:
            # the refusal changed the problem (an augmented multiplier): R is the old problem's
            # residual, ~0, and a direction solved for it wasted an iteration (a linear solve and
            # the line search's tangents cutting the step to s ~ 0: every update of the coarse
            # push-off, session 33). The new problem's residual and tangent at u instead; the
            # status it gives the contact points is the next iteration's reference, and its
            # residual the divergence check's
            f_int, K_now = system(u, tangent=not qn)
            K, reform = (K, True) if qn else (K_now, reform)
            R = f_ext - f_int
        # an iteration in which contact points changed status is, as ABAQUS's severe-discontinuity
        # iterations, not an equilibrium iteration: its residual neither counts towards divergence
        # nor becomes the reference (measured on the foot near 2 kN: stick/slip changes made
        # residuals of 0.045-0.13 N, ~10 x the tolerance, rise twice and cut the increment back)
        changed = system.hook("status_changes")
        system.hook("end_iteration")
        if qn and not fresh and r_max > rec.residuals[-2]:
            reform = True  # the updated kernel no longer leads downhill: a new tangent, not divergence
        elif not changed:
            grow = grow + 1 if r_max > prev_r else 0
            prev_r = r_max
        if refused_update:
            prev_r, grow = np.inf, 0
        if grow >= opt.divergence_checks and it >= 4:
            rec.reason = f"iteration {it}: residual diverging ({r_max:.3g} N); {_where_residual(system, rec)}"
            return u_conv, False, None
        rhs = R[free]
    rec.reason = (f"no convergence in {opt.max_iterations} iterations (residual {rec.residuals[-1]:.3g} N); "
                  f"{_where_residual(system, rec)}")
    return u_conv, False, None


def _bfgs_direction(lin, updates, r: np.ndarray) -> np.ndarray:
    """H r for the BFGS inverse H built on the factorised kernel K0 from the pairs (du, dR, rho):
    the two-loop recursion (Nocedal & Wright, Alg. 7.4) with H0 = K0^-1, one back-substitution.
    H satisfies every pair's secant condition H dR = du and equals what the Matthies-Strang product
    form (FEBio's BFGS) would give."""
    q = r.copy()
    alphas = []
    for du, dR, rho in reversed(updates):
        a = rho * float(du @ q)
        alphas.append(a)
        q -= a * dR
    x = lin.resolve(q)
    for (du, dR, rho), a in zip(updates, reversed(alphas)):
        x += (a - rho * float(dR @ x)) * du
    return x


def _where_residual(system, rec: IncrementRecord) -> str:
    """Where an increment's largest residual sat, as ABAQUS's message file and CalculiX's log say
    it: the node seen most often, its reference position, the blocks and contact pairs it belongs
    to. One node holding it iteration after iteration (a contact point cycling between facets, a
    crushed element) is the usual reason Newton stops converging."""
    nodes = np.asarray(rec.residual_nodes)
    nodes = nodes[nodes >= 0]
    if not len(nodes):
        return "no free DOF"
    values, counts = np.unique(nodes, return_counts=True)
    node = int(values[np.argmax(counts)])
    model = system.asm.model
    x = model.nodes[node]
    parts = [b.name for b in model.solid_blocks if np.any(b.elements == node)]
    parts += [b.name for b in model.truss_blocks if np.any(b.elements == node)]
    pairs = [c.pair.name for c in system.contributions if hasattr(c, "pair") and np.any(getattr(c, "slave", ()) == node)]
    owner = ", ".join(parts) + (f"; slave of contact pair(s) {', '.join(pairs)}" if pairs else "")
    return (f"largest residual at node {node} ({x[0]:.1f}, {x[1]:.1f}, {x[2]:.1f}) mm [{owner or 'no element'}] "
            f"in {int(counts.max())} of {len(nodes)} iterations")


def _line_search(system, u, delta, free, f_ext, opt, R0_free, tangent: bool = True):
    """Energy line search along delta: find s in (0, 1] with |delta . R(u + s delta)| small.
    Without ``opt.line_search``, the full step unless its residual blows up (``opt.blowup``).

    Returns (s, f_int, K) at the accepted point (K None without ``tangent``). With the search on,
    its trial points are evaluated for their residual alone and the tangent once, at the point
    it accepts: 80 of session 33's 194 standard push-off iterations tried 1-3 points, 109 tangents
    (2.9 s each then) that no iteration used; a residual costs 0.6 s, a tangent now 2.4 s. Inverted trial
    states are halved away; if even s = 1/16 inverts elements, InvertedElementsError propagates
    (-> cutback).
    """
    lazy = tangent and opt.line_search and R0_free is not None

    def evaluate(s, with_tangent=tangent and not lazy):
        # a system without stiff bodies (or a bare residual function) moves along the straight line
        return system(getattr(system, "advance", straight)(u, free, delta, s), tangent=with_tangent)

    def accept(s, f, K):
        return (s, *evaluate(s, True)) if lazy else (s, f, K)

    hook = getattr(system, "hook", None)
    if hook is not None:
        hook("begin_line_search")
    s = 1.0
    for _ in range(5):
        try:
            f, K = evaluate(s)
            break
        except InvertedElementsError:
            s *= 0.5
            if s < 1.0 / 16:
                raise
    else:  # pragma: no cover
        raise InvertedElementsError(-1, "?")
    if R0_free is None:
        return s, f, K
    if hook is not None:
        # the tangents at shorter steps take the contact status this (longest) step reached
        # (footfe.contact.nts.NodeToSurface.full_step_evaluated)
        hook("full_step_evaluated")
    if not opt.line_search and (opt.blowup is None or s < 1.0
                                or np.abs(f_ext[free] - f[free]).max() <= opt.blowup * np.abs(R0_free).max()):
        return s, f, K
    g0 = float(delta @ R0_free)
    g = float(delta @ (f_ext[free] - f[free]))
    if g0 <= 0 or abs(g) <= 0.8 * abs(g0) or g > 0:
        # descent not guaranteed (indefinite tangent) or good enough or still going downhill: accept
        return accept(s, f, K)
    # g changed sign: the energy minimum along delta lies in (0, s); secant steps towards g = 0
    lo, glo, hi, ghi = 0.0, g0, s, g
    best = (s, f, K, abs(g))
    for _ in range(4):
        s_try = min(max(lo - glo * (hi - lo) / (ghi - glo), lo + 0.1 * (hi - lo)), hi - 0.1 * (hi - lo))
        try:
            f_t, K_t = evaluate(s_try)
        except InvertedElementsError:
            hi, ghi = s_try, ghi
            continue
        g_t = float(delta @ (f_ext[free] - f_t[free]))
        if abs(g_t) < best[3]:
            best = (s_try, f_t, K_t, abs(g_t))
        if abs(g_t) <= 0.8 * abs(g0):
            break
        if g_t > 0:
            lo, glo = s_try, g_t
        else:
            hi, ghi = s_try, g_t
    return accept(best[0], best[1], best[2])
