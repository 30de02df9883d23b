"""Find the total muscle force (TMF) that makes the vertical ground reaction force equal a target.

The muscles drive the foot into the ground; nothing displaces the ground. The search is two
stages, each a quasi-static step continuing from the last converged state (so friction history
carries over):

1. A load-controlled trial runs towards a generous TMF, watched by a monitor of the GRF (ABAQUS's
   stop condition): after every converged increment the parabola through the last three
   increments' (TMF, GRF) predicts where the GRF meets the target; the increments are shortened
   not to pass it, and once it lies within about one increment the trial hands over.
2. A reaction-controlled step (footfe.solver.newton.ReactionControl) lands the GRF on the target:
   the TMF is one more unknown of Newton's system, so the landing is exact (to 1e-4) in the
   iterations of one increment. The augmented-Lagrangian updates of the joints that follow are
   controlled steps too, so the GRF stays on the target while they move it; most of those updates
   are made on the way, lagged, as the trial's increments from half the target are accepted.

Until session 34 the landing was the trial's own last increment, and a miss meant more trials: on
the standard foot the GRF is not monotonic in the TMF within the 1 % band (friction history), so
the trials landed by luck (trial 1 overshot to 640.4 N, trial 2 to 629.6 N, a third landed; the
updates moved it to 638.8 N and a fourth unloaded to 623.6 N: 29 iterations past the first trial).

An increment that lands the GRF past the tolerance is undone: the search goes back to the last
converged increment under the target (displacements and contact history) and lands from there, so
the state it ends on is one of monotonic loading, as the push-off's is. On the foot the skin's
friction makes the GRF path-dependent: unloading from an overshoot took the standard phantom's GRF
down 2.4 x as steeply as loading had raised it (session 23).

A trial ending with the foot still off the pad (a GRF under 1 % of the target) is followed by
another, by the secant; it starts with the load increment (in N of TMF) the last trial ended on,
not with its step's initial fraction: the foot's stiffness does not reset between trials.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from footfe.errors import SolverError
from footfe.solver.newton import NewtonSolver, ReactionControl, StopAsIs


@dataclass
class TargetingResult:
    tmf: float
    grf: np.ndarray  # (3,) N, ground reaction on the foot at the final state
    converged: bool
    #: (TMF, vertical GRF) per trial; for a trial that overshot, the state the search went back to
    history: list[tuple[float, float]] = field(default_factory=list)
    message: str = ""


#: from this fraction of the target GRF on, the trial's increments update the joints' multipliers as
#: each is accepted (NodeToSurface.lagged_augment), so the landed state needs fewer refused updates
LAGGED_FROM = 0.5

#: the first trial hands over to the controlled step once the landing it predicts lies within this
#: many of its last increments (a last increment up to the solver's stretch, 0.25, past it)
SWITCH_REACH = 1.25

# an update forced by the bodies' overlap alone (every contact point within its tolerance) must
# lower that overlap to at least this fraction of itself, else the updates stop (they cannot reach it)
OVERLAP_PROGRESS = 0.9


def find_tmf(fm, solver: NewtonSolver, target: float, rel_tol: float = 0.01, muscle_scale=None,
             tmf0: float | None = None, max_trials: int = 8, log=None, on_trial=None, reach: float = 10.0,
             progress=None, checkpoint=None, max_increment: float | None = None, augment=None,
             max_updates: int = 8, overlap_excess=None) -> TargetingResult:
    """Drive ``solver`` (a NewtonSolver on ``fm.model``) to the TMF at which the vertical GRF is
    ``target`` (within ``rel_tol``; the controlled steps land it to 1e-4).

    ``fm``: the model's ``loads(tmf, muscle_scale)``, ``step(name, tmf, muscle_scale)``,
    ``grf(reactions)`` (the sum of the reactions at ``fm.ground_nodes``) and ``ground_nodes``.
    ``tmf0``: the first guess (default half the thesis TMF); the first trial's step runs towards
    ``reach`` x it, with its first increment the size the step would have had at ``tmf0``.
    Once the GRF is on the pad, the last stretch is a reaction-controlled step (the TMF an unknown,
    footfe.solver.newton.ReactionControl); while it is not (a GRF under 1 % of the target), further
    trials load on by the secant (at most ``max_trials`` in all). ``log(message)`` reports each
    trial; ``on_trial(tmf, grf)`` is called after each converged trial (e.g. to save the state for
    a resume); ``progress(record, tmf, grf_z)`` after each converged increment (the solver's
    IncrementRecord) and ``checkpoint(u, tmf)`` with its state (e.g. to resume from the last
    converged increment). ``max_increment``: the largest increment, N of TMF (None: the step's own
    maximum).

    ``augment``: contact contributions (``augment``, ``force_augment``, ``update_at_begin`` and ``relaxation``
    switches, ``max_excess()``) whose penetration is driven under their law's tolerance at the
    landed state: their augmented-Lagrangian updates are switched on there, and one-increment
    controlled steps (up to ``max_updates``, one update each, the GRF held at the target) settle
    the multipliers. From ``LAGGED_FROM`` of the target GRF on, the trial's increments update
    them as each is accepted (no iterate refused: the next increment absorbs the change with its
    load's), so the landed state starts near its tolerance: coarse, no refused update was left
    (72 iterations against 85, session 35). Updates refusing a converged iterate in every increment
    of the search had cost 10-16 iterations an increment instead of 6-9 (coarse, session 17). ``overlap_excess(u)``: an independent measure of the
    remaining overlap as a multiple of the tolerance (the bodies' overlap, which sees what the
    contact points' own gaps miss at rims): while it is over 1 the settling makes one more update
    even where every contact point is within its tolerance."""
    from footfe.anatomy.atlas import THESIS_TMF

    tmf = float(tmf0 if tmf0 is not None else THESIS_TMF * 0.5)
    unit = fm.loads(1.0, muscle_scale).vector(fm.model.n_dof)
    control = ReactionControl(unit, 3 * np.asarray(fm.ground_nodes, np.int64) + 2, float(target))
    # the solver's state: unloaded, or a resumed or earlier search's (loads are linear in TMF)
    now = float(solver.f_prev @ unit / (unit @ unit))
    if now > 0 and solver.last_step is None:
        # a solver started from a saved state (resume) has run no step: its reactions are taken at
        # the supports of the steps this search will run
        solver.last_step = fm.step("resumed state", now, muscle_scale)
    grf = fm.grf(solver.reactions()) if now > 0 else np.zeros(3)
    hist: list[tuple[float, float]] = [(now, float(grf[2]))]
    within = lambda g: abs(g - target) <= rel_tol * target  # noqa: E731
    if now > 0 and within(hist[0][1]) and (
            not augment or (max(c.max_excess() for c in augment) <= 1.0
                            and (overlap_excess is None or overlap_excess(solver.u) <= 1.0))):
        # a resumed state already on the target (a run stopped after its last increment, or one
        # resumed to be written again): nothing to solve. A trial of no load re-solved it in 4
        # increments, 15 iterations (the coarse push-off's baseline)
        return TargetingResult(now, grf, True, [], f"GRF within {rel_tol:.1%} at the resumed state")
    points = list(hist)  # (TMF, GRF_z) at every converged increment
    warning = ""  # a settling that could not meet its tolerance
    watched = list(augment or ())  # the augmented contacts, checked at the end even once their updates stopped
    carried = None  # size (N of TMF) of the increments the last trial ended on
    n_dof = fm.model.n_dof
    k = 0
    # a resumed state on the pad (its GRF over 1 % of the target) is landed from where it is
    on_pad = now > 0 and hist[0][1] > 0.01 * target
    if not on_pad and now > 0 and tmf <= now * (1 + 1e-9):
        # a resumed state not yet on the pad, its own load passed as the guess (footfe run
        # --resume): a trial to it would have no span
        tmf = max(THESIS_TMF * 0.5, 2.0 * now)
    while not on_pad and k < max_trials:
        k += 1
        start = hist[-1][0]
        # the last converged state of this trial, (TMF, GRF_z, state): an increment that overshoots
        # the band is undone back to it
        back = (start, hist[-1][1], solver.saved_state())
        overshot, over = False, None
        end = start + (reach if k == 1 else 2.0) * (tmf - start)
        step = fm.step(f"tmf trial {k}", end, muscle_scale)
        span = abs(end - start)
        inc = step.incrementation
        guess = abs(tmf - start) / span  # the step time of the guess: the first increment goes no further
        first = inc.initial * guess if carried is None else carried / span
        top = max(inc.maximum, min(inc.period, first))
        if max_increment is not None:
            top = min(top, max_increment / span)
            first = min(first, top)
        # and the smallest increment after cutbacks is in N of TMF what it was in a step to the guess
        step = replace(step, incrementation=replace(
            inc, initial=float(np.clip(first, inc.initial * guess, min(top, guess * inc.period))), maximum=top,
            minimum=min(inc.minimum, inc.minimum * guess)))
        monitored = [None]  # the state of the monitor's last call

        def monitor(t, rf, u, start=start, end=end, T=step.incrementation.period, monitored=monitored):
            nonlocal back, overshot
            monitored[0] = u.copy()
            points.append((start + (end - start) * t / T, float(fm.grf(rf)[2])))
            if progress:
                progress(solver.history[-1], *points[-1])
            if augment and LAGGED_FROM is not None and points[-1][1] >= LAGGED_FROM * target:
                for c in augment:
                    c.lagged_augment = True  # from the next accepted increment on
            if points[-1][1] > target * (1 + rel_tol):
                overshot = True  # past the tolerance: the search goes back to ``back`` (no checkpoint of it)
                return StopAsIs()
            if checkpoint:
                checkpoint(u, points[-1][0])
            if points[-1][1] >= target * (1 - rel_tol):
                # inside the tolerance: the step's last increment is iterated on to its criteria
                return t
            back = (*points[-1], solver.saved_state(u))
            landing = _landing(points[-3:], target)
            if landing is not None and landing - points[-1][0] <= SWITCH_REACH * (points[-1][0] - points[-2][0]):
                # the target within about one increment: the controlled step lands it from here
                # (load-controlled, the last increment of the standard foot's first trial landed
                # at 640.4 N for 623.1, 10 iterations, undone, and two more trials took 19)
                return StopAsIs()
            # else the increments are shortened to end at the landing, not to pass it
            return None if landing is None else (landing - start) / (end - start) * T

        n_rec = len(solver.history)
        try:
            summ = solver.run_step(step, monitor=monitor)
        finally:
            for c in augment or ():
                c.lagged_augment = False
        done = [r.dt for r in solver.history[n_rec:] if r.converged]
        if done:
            # the last increment is often cut short to land on the step's end: take the larger of two
            carried = max(done[-2:]) / step.incrementation.period * span
        if not summ.converged:
            return _failed(fm, solver, unit, hist, f"TMF trial {k} ({end:.1f} N) did not converge: {summ.message}")
        reached = start + (end - start) * summ.time_reached / step.incrementation.period
        if overshot:
            # back to the last converged increment under the target, from which the controlled
            # step lands it: the state kept is then one of monotonic loading, as the push-off's.
            # Unloading from the overshoot instead leaves the skin's friction where the overshoot
            # put it: on the standard foot that GRF fell 2.4 x as fast per N of TMF as it had
            # risen (session 23). The facets kept: renewed, the facets points slid past in the
            # increment that converged there moved the GRF of a two-pass push-off by 23 N at the
            # same TMF (session 24)
            over = points.pop()
            reached, g_b, state = back
            solver.restore_state(state, fm.loads(reached, muscle_scale).vector(n_dof), keep_facets=True)
            if checkpoint:
                checkpoint(solver.u, reached)
            if log:
                log(f"TMF trial {k}: TMF = {over[0]:.1f} N -> vertical GRF = {over[1]:.1f} N, over the target by more than "
                    f"{rel_tol:.1%}: back to the converged increment at TMF {reached:.1f} N (GRF {g_b:.1f} N)")
        elif not np.array_equal(monitored[0], solver.u):
            # the state the step ended on: an increment the force criterion took early is iterated
            # on after the monitor's last call (NewtonSolver.run_step), and a resume starts from
            # the state the run reported (the coarse push-off's, 0.05 mm from its last monitored one)
            if progress:
                progress(solver.history[-1], reached, float(fm.grf(solver.reactions())[2]))
            if checkpoint:
                checkpoint(solver.u, reached)
        grf = fm.grf(solver.reactions())
        hist.append((reached, float(grf[2])))
        if not overshot:
            if on_trial:
                on_trial(reached, grf)
            if log:
                log(f"TMF trial {k}: TMF = {reached:.1f} N -> vertical GRF = {grf[2]:.1f} N (target {target:.1f} N)")
        if hist[-1][1] > 0.01 * target:
            on_pad = True
            break
        # the forefoot has not reached the pad yet: the next trial's guess is the chord to the
        # overshoot, or the secant through the last two increments
        (t0, g0), (t1, g1) = (hist[-1], over) if overshot else points[-2:] if len(points) > 1 else ((0.0, 0.0), hist[-1])
        if overshot:
            tmf = t0 + (target - g0) * (t1 - t0) / (g1 - g0) if g1 > g0 else 0.5 * (t0 + t1)
        else:
            tmf = 2.0 * t1 if g1 <= 0 or t1 == t0 or g1 <= g0 else float(np.clip(t1 + (target - g1) * (t1 - t0) / (g1 - g0), t1, 6.0 * t1))
    if not on_pad:
        grf = fm.grf(solver.reactions())
        return TargetingResult(hist[-1][0], grf, False, hist[1:],
                               f"GRF target not reached within {max_trials} trials: the foot is not on the pad yet "
                               f"(the state kept: TMF {hist[-1][0]:.5g} N, vertical GRF {grf[2]:.5g} N)")
    reached, landed = hist[-1][0], not within(hist[-1][1])
    if landed:
        # the landing's accepted state updates the joints' multipliers lagged, as the trial's did
        # (no iterate refused; taken up by the next increment): the settling's first step starts
        # from them and its renewed facets together. Measured at standard (session 36) that step
        # still made a refused update of its own, in 10 iterations as before, two updates for one
        for c in augment or ():
            c.lagged_augment = True
        try:
            reached, ok, msg = _controlled(fm, solver, reached, control, muscle_scale, "tmf landing", progress, checkpoint,
                                           settling=augment)
        finally:
            for c in augment or ():
                c.lagged_augment = False
        if not ok:
            return _failed(fm, solver, unit, hist, msg)
        grf = fm.grf(solver.reactions())
        hist.append((reached, float(grf[2])))
        if on_trial:
            on_trial(reached, grf)
        if log:
            log(f"TMF landed: TMF = {reached:.1f} N -> vertical GRF = {grf[2]:.1f} N (target {target:.1f} N)")
    if augment:
        reached, updates, unmet = _settle(fm, solver, reached, muscle_scale, augment, max_updates, log, progress,
                                          checkpoint, overlap_excess, control)
        worst = max(c.max_excess() for c in augment)
        if unmet is not None:
            warning, augment = unmet, None
        if updates:
            grf = fm.grf(solver.reactions())
            hist.append((reached, float(grf[2])))
            if on_trial:
                on_trial(reached, grf)
        if log and (updates or unmet):
            log(unmet or f"settled: {updates} update(s), TMF = {reached:.1f} N -> vertical GRF = {grf[2]:.1f} N, "
                          f"the worst penetration {worst:.2f} x its tolerance")
    grf = fm.grf(solver.reactions())
    if not within(grf[2]):
        # (a settling that failed keeps its last converged state, off the target only if an
        # update's controlled step could not hold it there)
        return TargetingResult(reached, grf, False, hist[1:], f"the vertical GRF ended at {grf[2]:.1f} N, off the target "
                               f"{target:.1f} N by more than {rel_tol:.1%}" + (f"; {warning}" if warning else ""))
    if augment and max(c.max_excess() for c in augment) > 1.0:
        warning = (f"the bone-penetration tolerance is not met after {max_updates} updates: the worst "
                   f"penetration is {max(c.max_excess() for c in augment):.2f} x the tolerance")
    elif watched and not augment:
        # the updates stopped (a message above says why) and a later step moved the joints with
        # the multipliers frozen (the standard push-off, session 32: TMT5 0.166 mm)
        left = max(c.max_excess() for c in watched)
        if left > 1.0:
            warning = "; ".join(w for w in (warning, f"the worst bone penetration is {left:.2f} x the tolerance "
                                                     "at the end (its updates stopped before)") if w)
    how = ", ".join(w for w in (f"{k} load trial(s)" if k else "", "the controlled landing" if landed else "") if w)
    return TargetingResult(reached, grf, True, hist[1:], f"GRF within {rel_tol:.1%}" + (f" after {how}" if how else "")
                           + (f"; {warning}" if warning else ""))


def _failed(fm, solver, unit, hist, why: str) -> TargetingResult:
    """The search's answer when a step failed: the solver keeps its last converged increment, so
    the load reported is the one that state carries (loads are linear in TMF), not the last
    converged trial's."""
    reached = float(solver.f_prev @ unit / (unit @ unit))
    grf = fm.grf(solver.reactions())
    return TargetingResult(reached, grf, False, hist[1:],
                           f"{why}; the state kept is its last converged increment, TMF {reached:.1f} N (vertical GRF "
                           f"{grf[2]:.1f} N)")


def _controlled(fm, solver, tmf, control, muscle_scale, name, progress, checkpoint, one_increment=False,
                settling=None, judge=None):
    """A reaction-controlled step from the solver's state (at ``tmf``) to ``control.target``:
    returns (TMF reached, converged, message). Its increments ramp the GRF target (the whole way at
    once, halved on a cutback); ``one_increment``: no cutback (an augmentation update, which a
    cut-back increment would repeat). ``settling``: the augmented contacts whose updates follow
    this step where any of them ends it over its tolerance: its last increment may then be taken
    by the force criterion at an iterate where one is over it (``current_excess``), as an
    intermediate one (the update's step starts from it, renews the facets and converges to the last
    one's criteria; the standard landing spent iterations 6-10 at 0.02-1.3 N on a plantar node
    cycling on its contact kink, session 36). ``judge(u)``: True where the iterate u shows the step
    is not worth converging (an overlap-forced update that does not lower the overlap): the force
    criterion then takes it at once and the step ends there (its caller goes back to the state
    before it)."""
    step = fm.step(name, tmf, muscle_scale)
    inc = step.incrementation
    step = replace(step, incrementation=replace(inc, initial=1.0, maximum=1.0,
                                                minimum=1.0 if one_increment else min(inc.minimum, 1e-3)))

    def monitor(t, rf, u):
        at = tmf + solver.history[-1].load_change
        if progress:
            progress(solver.history[-1], at, float(fm.grf(rf)[2]))
        if checkpoint:
            checkpoint(u, at)
        last = t >= step.incrementation.period * (1 - 1e-12)
        if last and ((settling and max(c.max_excess() for c in settling) > 1.0) or (judge and solver.history[-1].early)):
            return StopAsIs()
        return None

    # early only at an iterate an update will follow: where none does, the landing is the reported
    # state, and taking it early then iterating on cost the coarse landing 4 more iterations than
    # converging it to the last one's criteria at once (session 36)
    opt = solver.options
    after = opt.slow_after if opt.force_norm_after is None else opt.force_norm_after
    early = (lambda u, it: it > after and max(c.current_excess() for c in settling) > 1.0) if settling else False
    if judge is not None:
        early = lambda u, it: judge(u)  # noqa: E731 - from the first iterate within the force criterion
    summ = solver.run_step(step, monitor=monitor, control=control, last_early=early)
    reached = tmf + summ.load_change
    if summ.converged and solver.history[-1].dt == 0.0:  # the last increment iterated on after the monitor's call
        if progress:
            progress(solver.history[-1], reached, float(fm.grf(solver.reactions())[2]))
        if checkpoint:
            checkpoint(solver.u, reached)
    return reached, summ.converged, (summ.message if summ.converged else
                                     f"the controlled step {name!r} to the GRF target did not converge: {summ.message}")


def _settle(fm, solver, tmf, muscle_scale, augment, n, log, progress, checkpoint, overlap_excess,
            control) -> tuple[float, int, str | None]:
    """Augmented-Lagrangian updates at the target GRF: up to ``n`` one-increment steps controlled
    by it (``control``, a ReactionControl), each updating the multipliers once (the contact
    refuses its converged iterate and Newton re-converges), until no contribution exceeds its
    tolerance. Held at a fixed TMF the updates moved the standard foot's GRF 618 -> 637-640 N and
    a fifth trial followed (session 34, 10 iterations). An update whose increment
    fails is retried (the solver keeps the last converged state, the contacts their multipliers
    there): once as it was, then with half the update, down to 1/8; past that the updates stop,
    the multipliers frozen where they are. So do they where ``overlap_excess`` alone asked for
    an update and it lowered that overlap by less than ``OVERLAP_PROGRESS`` requires, or took a
    joint's own penetration past its tolerance (then the state before it is kept), or where it
    is still over 1 after the last. Returns the TMF reached, the updates made and None when the
    tolerance was met, else what was not."""
    for c in augment:
        c.augment = True
    # (making each update as its increment begins, from the converged state with renewed facets,
    # took the coarse push-off's two updates from 9 + 9 iterations to 5 + 4 but not the standard's,
    # 6-10 each, and a suite run with it ended the toe-flexors-off case with 0.44 mm of overlap at
    # MTP4, neither traced to it nor cleared of it: removed, session 33)
    held = [c for c in augment if hasattr(c, "hold_on_retry")]
    for c in held:
        c.hold_on_retry = True
    try:
        return _update_multipliers(fm, solver, tmf, muscle_scale, augment, n, log, progress, checkpoint, overlap_excess,
                                   control)
    finally:
        for c in held:
            c.hold_on_retry = False


def _update_multipliers(fm, solver, tmf, muscle_scale, augment, n, log, progress, checkpoint, overlap_excess, control):
    w, done, retried = 1.0, 0, False
    forced_from = None  # the overlap excess before the last converged update the overlap alone asked for
    forced_before = None  # and (state, TMF) before it
    before = None  # (state, TMF) before this update, taken at its first attempt
    while True:
        contact = max(c.max_excess() for c in augment)
        overlap = overlap_excess(solver.u) if overlap_excess is not None and contact <= 1.0 else 0.0
        if contact <= 1.0 and overlap <= 1.0:
            break
        if done >= n:
            if contact <= 1.0:  # (the contact points' own excess is the caller's to report)
                return tmf, *_frozen(augment, done, f"the bones' overlap is {overlap:.2f} x the bone-penetration tolerance "
                                              f"at TMF {tmf:.1f} N after {done} updates")
            break
        if contact <= 1.0 and forced_from is not None and overlap > OVERLAP_PROGRESS * forced_from:
            # the contact points' multipliers push only their own nodes: an overlap they do not
            # lower lies where no contact point is (a master's rim, a bone's surface beside its
            # partner's articular one). Measured on the coarse push-off (toe flexors off, session
            # 32): 13 forced updates (about 130 iterations) left a cuboid rim node 0.21 mm inside
            # metatarsal 5, 0.56 mm from its articular surface. One that raised the overlap is
            # undone (the standard push-off, session 35: 1.51 -> 1.97 x, talonavicular 0.30 mm)
            if overlap > forced_from:
                tmf = _back_to(fm, solver, forced_before, muscle_scale, checkpoint)
                return tmf, *_frozen(augment, done - 1, f"the bones' overlap is {forced_from:.2f} x the bone-penetration "
                                     f"tolerance at TMF {tmf:.1f} N: the update it asked for took it to {overlap:.2f} x, so the state "
                                     "before that update is kept; the stop's augmentation does not reach it (it lies where no contact "
                                     "point of the joint is), so the updates stop there")
            return tmf, *_frozen(augment, done, f"the bones' overlap is {overlap:.2f} x the bone-penetration tolerance at TMF "
                                          f"{tmf:.1f} N ({forced_from:.2f} x before the last update): the stop's augmentation "
                                          "does not reach it (it lies where no contact point of the joint is), so the updates stop there")
        for c in augment:
            c.relaxation, c.force_augment, c.update_at_begin = w, contact <= 1.0, True
        if log:
            # what asks for this update: the contact points' own penetration, or the overlap alone
            log(f"augmentation {done + 1}: the worst joint penetration is {contact:.2f} x its tolerance"
                + (f", the bones' overlap {overlap:.2f} x (the overlap alone asks for it)" if contact <= 1.0 else ""))
        if not retried:
            # at the converged state: after a failed attempt the contacts have begun that
            # increment (its lagged multipliers taken up, its facets renewed), and a state saved
            # there and restored was 228 N out of balance (the coarse toe-flexors-off case, session 37)
            before = (solver.saved_state(), tmf) if contact <= 1.0 else None
        if done:
            # an update at the state the last one converged to: that step renewed the facets, so
            # this one keeps them and starts in its equilibrium. Renewed again, points at facet
            # edges flipped (the standard push-off's second update began 228 N out of balance and
            # took 5 iterations before its update could act, session 35)
            solver.keep_facets()
        judged = {}

        def judge(u, forced=overlap):
            # an update the overlap alone asked for is judged at its first iterate within the force
            # criterion: at standard every one was undone once converged, 5-9 iterations later
            # (sessions 35-37; MTP 3's 0.22 mm, a phalanx rim node in metatarsal 3's head)
            # (once it has lowered the overlap enough the update is converged as any other)
            if judged.get("progress"):
                return False
            judged["excess"] = overlap_excess(u)
            judged["progress"] = judged["excess"] <= OVERLAP_PROGRESS * forced
            return not judged["progress"]

        # one increment, no cutback: a cut-back increment would repeat the same update
        reached, converged, message = _controlled(fm, solver, tmf, control, muscle_scale, f"augmentation {done + 1}",
                                                  None, None, one_increment=True,
                                                  judge=judge if before is not None and overlap_excess is not None else None)
        for c in augment:
            c.force_augment = c.update_at_begin = False
        if converged and before is not None and solver.history[-1].early:
            tmf = _back_to(fm, solver, before, muscle_scale, checkpoint)
            return tmf, *_frozen(augment, done, f"the bones' overlap is {overlap:.2f} x the bone-penetration tolerance at "
                                 f"TMF {tmf:.1f} N: the update it asked for left it at {judged['excess']:.2f} x at its first "
                                 f"iterate within the force criterion (over {OVERLAP_PROGRESS:g} x of it), so the state before "
                                 "that update is kept; the stop's augmentation does not reach it (it lies where no contact point "
                                 "of the joint is), so the updates stop there")
        if not converged:
            # the solver is back at the last converged state, from which the search goes on
            # (whether the update is retried or given up): this failure is not the solution's
            solver.summaries[-1].superseded = True
        if converged and before is not None and max(c.max_excess() for c in augment) > 1.0:
            # the update the overlap alone asked for stiffened every closed point and pushed the
            # load onto a joint that then went past its tolerance: chasing the overlap costs the
            # contact's own bound. Measured at standard (session 33): 0.91 -> 1.38 x, two updates
            # for it, another forced one, 8 updates in all with the GRF swinging 624-642 N. The
            # state before it is kept (every contact point within its tolerance) and the updates stop
            worst = max(c.max_excess() for c in augment)
            tmf = _back_to(fm, solver, before, muscle_scale, checkpoint)
            return tmf, *_frozen(augment, done, f"the bones' overlap is {overlap:.2f} x the bone-penetration tolerance at TMF "
                                          f"{tmf:.1f} N: the update it asked for took a joint's penetration to {worst:.2f} x "
                                          "its tolerance, so the state before that update is kept and the updates stop")
        if converged:
            tmf, done, retried = reached, done + 1, False
            forced_from, forced_before = (overlap, before) if contact <= 1.0 else (None, None)
            rf = solver.reactions()
            if progress:
                progress(solver.history[-1], tmf, float(fm.grf(rf)[2]))
            if checkpoint:
                checkpoint(solver.u, tmf)
        elif not retried:
            # first the same update again: the retry starts from the converged increment's contact
            # facets (NodeToSurface.begin_increment), and a renewal Newton could not follow, not the
            # update, is what failed on the foot (session 18's MTP 2 node: the retry converged in 6
            # iterations). Halved at once, the rest of the updates crept at 1/2: 8 updates, worst
            # 0.91 x the tolerance, where 3-4 full ones met it
            retried = True
            if log:
                log(f"augmentation {done + 1} did not converge ({message}); retried with {w:g} of the update")
        elif w > 0.125:
            # kept for the updates after it too (a choice, not measured: a foot that could not take
            # one full update is taken to be near others it cannot take)
            w *= 0.5
            if log:
                log(f"augmentation {done + 1} did not converge ({message}); retried with {w:g} of the update")
        else:
            # the state is the last converged one (an equilibrium at this TMF with the multipliers
            # so far): the case goes on from it, the multipliers frozen, and says so
            worst = max(c.max_excess() for c in augment)
            return tmf, *_frozen(augment, done, f"the bone-penetration tolerance is not met: the augmented-Lagrangian update {done + 1} at TMF "
                                          f"{tmf:.1f} N did not converge even at 1/8 ({message}); the worst penetration is {worst:.2f} x "
                                          "the tolerance, its multipliers frozen there")
    return tmf, done, None


def _back_to(fm, solver, before, muscle_scale, checkpoint) -> float:
    """Go back to the state ``before`` = (saved state, TMF) an update started from, its facets kept
    (it is an equilibrium with them), and checkpoint it (a resume starts there). Returns its TMF."""
    state, tmf = before
    solver.restore_state(state, fm.loads(tmf, muscle_scale).vector(fm.model.n_dof), keep_facets=True)
    if checkpoint:
        checkpoint(solver.u, tmf)
    return tmf


def _frozen(augment, done: int, why: str) -> tuple[int, str]:
    """Stop the contacts' multiplier updates (their multipliers stay where they are): the
    settling's answer when it cannot go on, ``why`` saying what is not met."""
    for c in augment:
        c.augment = False
    return done, why


def _landing(points: list[tuple[float, float]], target: float) -> float | None:
    """The TMF at which the GRF meets ``target``, extrapolated from the last (TMF, GRF) points:
    the parabola through the last three where it crosses within twice the last increment ahead
    (GRF(TMF) bends: the secant through the last two lands ~1 % short on the foot), else the
    secant; None while the GRF does not grow (the forefoot not yet on the pad)."""
    (t0, g0), (t1, g1) = points[-2], points[-1]
    if g1 <= 0 or g1 <= g0 or t1 <= t0:
        return None
    secant = t1 + (target - g1) * (t1 - t0) / (g1 - g0)
    if len(points) < 3 or not points[0][0] < t0:
        return secant
    x, g = np.array(points).T
    c2, c1, c0 = np.polyfit(x - t1, g - target, 2)  # g - target = c2 d^2 + c1 d + c0, d = TMF - t1
    roots = np.roots([c2, c1, c0]) if abs(c2) > 1e-14 * abs(c1) else np.array([-c0 / c1])
    ahead = [float(r.real) for r in np.atleast_1d(roots) if abs(r.imag) < 1e-12 and 0 <= r.real <= 2 * (t1 - t0)]
    return t1 + min(ahead) if ahead else secant


def require(result: TargetingResult) -> TargetingResult:
    if not result.converged:
        raise SolverError(result.message)
    return result
