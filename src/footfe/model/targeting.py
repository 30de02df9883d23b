"""Find the total muscle force (TMF) that makes the vertical ground reaction force equal a target.

The muscles drive the foot into the ground; nothing displaces the ground. Each trial TMF is a
quasi-static step continuing from the last converged state (so friction history carries over).
A trial's step runs towards a generous TMF and is stopped by a monitor of the GRF (ABAQUS's stop
condition): after every converged increment the parabola through the last three increments'
(TMF, GRF) predicts where the GRF meets the target, and the step ends there, its increments
shortened to land on it (the secant through two landed 1 % short on the foot). The foot's GRF(TMF) bends (GRF / TMF 0.128 at 1.2 kN, 0.118 at 4.9 kN on the
coarse phantom), so the secant through whole trials, as before, needed 4 trials where the
landing needs one or two: the same increments to the target, without trials 3 and 4's.

An increment that lands the GRF past the tolerance is undone: the search goes back to the last
converged increment under the target (displacements and contact history) and loads on from there
to the chord's TMF, so the state it ends on is one of monotonic loading, as the push-off's is. On
the foot the skin's friction makes the GRF path-dependent: unloading from an overshoot took the
standard phantom's GRF down 2.4 x as steeply as loading had raised it (session 23), so the secant
missed and a third trial followed.

A trial after the first starts with the load increment (in N of TMF) the last trial ended on, not
with its step's initial fraction: the foot's stiffness does not reset between trials, and a
restart at 5 % of a 3.5 kN trial costs a dozen needless increments.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from footfe.errors import SolverError
from footfe.solver.newton import NewtonSolver, StopAsIs


@dataclass
class TargetingResult:
    tmf: float
    grf: np.ndarray  # (3,) N, ground reaction on the foot at the final state
    converged: bool
    #: (TMF, vertical GRF) per trial; for a trial that overshot, the state the search went back to
    history: list[tuple[float, float]] = field(default_factory=list)
    message: str = ""


# an update forced by the bodies' overlap alone (every contact point within its tolerance) must
# lower that overlap to at least this fraction of itself, else the updates stop (they cannot reach it)
OVERLAP_PROGRESS = 0.9


def find_tmf(fm, solver: NewtonSolver, target: float, rel_tol: float = 0.01, muscle_scale=None,
             tmf0: float | None = None, max_trials: int = 8, log=None, on_trial=None, reach: float = 10.0,
             progress=None, checkpoint=None, max_increment: float | None = None, augment=None,
             max_updates: int = 8, overlap_excess=None) -> TargetingResult:
    """Drive ``solver`` (a NewtonSolver on ``fm.model``) through TMF trials until |GRF_z - target| <= rel_tol * target.

    ``tmf0``: the first guess (default half the thesis TMF); the first trial's step runs towards
    ``reach`` x it, with its first increment the size the step would have had at ``tmf0``, and
    stops where the GRF monitor lands it. ``log(message)`` reports each trial; ``on_trial(tmf,
    grf)`` is called after each converged trial (e.g. to save the state for a resume);
    ``progress(record, tmf, grf_z)`` after each converged increment (the solver's IncrementRecord)
    and ``checkpoint(u, tmf)`` with its state (e.g. to resume from the last converged increment).
    ``max_increment``: the largest increment, N of TMF (None: the step's own maximum).

    ``augment``: contact contributions (``augment``, ``force_augment`` and ``relaxation``
    switches, ``max_excess()``) whose penetration is driven under their law's tolerance at the
    landed state: their augmented-Lagrangian updates are switched on there, and one-increment steps
    at the same TMF (up to ``max_updates``, one update each) settle the multipliers; its GRF is
    checked again, and the search goes on (with the updates on) while it is off the target.
    Landing with the plain penalty and settling once costs a few iterations an update; updating in every increment of the search cost 10-16
    iterations an increment instead of 6-9 (coarse push-off, session 17). ``overlap_excess(u)``:
    an independent measure of the remaining overlap as a multiple of the tolerance (the bodies'
    overlap, which sees what the contact points' own gaps miss at rims): while it is over 1 the
    settling makes one more update even where every contact point is within its tolerance."""
    from footfe.anatomy.atlas import THESIS_TMF

    tmf = float(tmf0 if tmf0 is not None else THESIS_TMF * 0.5)
    unit = fm.loads(1.0, muscle_scale).vector(fm.model.n_dof)
    # the solver's state: unloaded, or a resumed or earlier search's (loads are linear in TMF)
    now = float(solver.f_prev @ unit / (unit @ unit))
    if now > 0 and solver.last_step is None:
        # a solver started from a saved state (resume) has run no step: its reactions are taken at
        # the supports of the steps this search will run
        solver.last_step = fm.step("resumed state", now, muscle_scale)
    grf = fm.grf(solver.reactions()) if now > 0 else np.zeros(3)
    hist: list[tuple[float, float]] = [(now, float(grf[2]))]
    if now > 0 and abs(hist[0][1] - target) > rel_tol * target and abs(tmf - now) <= 1e-9 * now:
        # a resumed state off the target whose guess is its own load (footfe run --resume
        # passes the state's TMF): the first trial would be a step of no load, every
        # increment solving the same state again (measured at standard: 8 increments, 35
        # iterations, ~7 min; above the target, a coarse push-off resumed after its multiplier
        # updates: 4 increments). Guess from the GRF / TMF ratio there instead; a state barely on
        # the ground (GRF under 1 % of the target, 0 for a run stopped in its first increments)
        # has no ratio to trust, and with the ratio of a GRF of 0 the trial had no span at all
        # (an initial increment of 1e-17 refused).
        tmf = now * target / hist[0][1] if hist[0][1] > 0.01 * target else max(THESIS_TMF * 0.5, 2.0 * now)
    elif now > 0 and abs(tmf - now) <= 1e-9 * now and (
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
    upper = None  # (TMF, GRF_z) of the last increment that overshot: the landing stays under it
    for k in range(1, max_trials + 1):
        start = hist[-1][0]
        loading = tmf > start
        # the last converged state under the target of this loading trial, (TMF, GRF_z, state)
        back = (start, hist[-1][1], solver.saved_state()) if loading else None
        overshot = False
        # a loading trial runs past its guess and lets the monitor land it; unloading goes to the guess
        end = start + (reach if k == 1 else 2.0) * (tmf - start) if loading else tmf
        step = fm.step(f"tmf trial {k}", end, muscle_scale)
        span = abs(end - start)
        inc = step.incrementation
        if span > 0:
            guess = abs(tmf - start) / span  # the step time of the guess: the first increment goes no further
            first = inc.initial * guess if carried is None else carried / span
            # a short trial (the last few % of the GRF) that the carried increment spans is one increment
            top = max(inc.maximum, min(inc.period, first))
            if max_increment is not None:
                top = min(top, max_increment / span)
                first = min(first, top)
            # and the smallest increment after cutbacks is in N of TMF what it was in a step to the guess
            step = replace(step, incrementation=replace(
                inc, initial=float(np.clip(first, inc.initial * guess, min(top, guess * inc.period))), maximum=top,
                minimum=min(inc.minimum, inc.minimum * guess)))

        monitored = [None]  # the state of the monitor's last call

        def monitor(t, rf, u, start=start, end=end, T=step.incrementation.period, loading=loading, monitored=monitored):
            nonlocal back, overshot
            monitored[0] = u.copy()
            points.append((start + (end - start) * t / T, float(fm.grf(rf)[2])))
            if progress:
                progress(solver.history[-1], *points[-1])
            if not loading:
                if checkpoint:
                    checkpoint(u, points[-1][0])
                # an unloading trial ends, as a loading one does, at its first state inside the
                # tolerance: at standard the GRF is not monotonic in the TMF near the target (one
                # unloading trial, session 34: 4994.0 N -> 623.3 N, 4982.6 N -> 633.8 N, 4959.9 N ->
                # 624.1 N, 4914.5 N -> 627.5 N, on to its guess) and each further increment costs 5
                # iterations or more
                return t if abs(points[-1][1] - target) <= rel_tol * target else None
            if points[-1][1] > target * (1 + rel_tol):
                overshot = True  # past the tolerance: the search goes back to ``back`` (no checkpoint of it)
                return StopAsIs()
            if checkpoint:
                checkpoint(u, points[-1][0])
            # there: anywhere inside the tolerance (the step's last increment is then iterated on to
            # its criteria, and the state's GRF checked again below). Until session 27 a trial that
            # had not overshot asked for half the tolerance: the fresh standard run landed at
            # -0.85 % after 100 iterations, loaded on, and took 24 more (GRF 617.8 -> 616.6 ->
            # 634.4 N, past the band, back, a second trial)
            if points[-1][1] >= target * (1 - rel_tol):
                return t
            back = (*points[-1], solver.saved_state(u))
            landing = _landing(points[-3:], target)
            if upper is not None and upper[0] > points[-1][0]:
                # under an overshoot already seen on this load path: no further than the chord to it
                (t1, g1), (t2, g2) = points[-1], upper
                chord = t1 + (target - g1) * (t2 - t1) / (g2 - g1) if g2 > g1 else 0.5 * (t1 + t2)
                landing = chord if landing is None else min(landing, chord)
            return None if landing is None else (landing - start) / (end - start) * T

        n_rec = len(solver.history)
        summ = solver.run_step(step, monitor=monitor)
        done = [r.dt for r in solver.history[n_rec:] if r.converged]
        if done:
            # the last increment is often cut short to land on the step's end: take the larger of two
            carried = max(done[-2:]) / step.incrementation.period * span
        if not summ.converged:
            # the solver keeps the trial's last converged increment: report the load it carries
            # there (loads are linear in TMF), not the last converged trial's
            reached = float(solver.f_prev @ unit / (unit @ unit))
            grf = fm.grf(solver.reactions())
            return TargetingResult(reached, grf, False, hist[1:],
                                   f"TMF trial {k} ({end:.1f} N) did not converge: {summ.message}; the state kept is its "
                                   f"last converged increment, TMF {reached:.1f} N (vertical GRF {grf[2]:.1f} N)")
        reached = start + (end - start) * summ.time_reached / step.incrementation.period
        if checkpoint and not overshot and summ.converged and not np.array_equal(monitored[0], solver.u):
            # the state the step ended on: an increment the force criterion took early is iterated
            # on after the monitor's last call (NewtonSolver.run_step), and a resume starts from
            # the state the run reported (the coarse push-off's, 0.05 mm from its last monitored one)
            checkpoint(solver.u, reached)
        if overshot:
            # go back to the last converged increment under the target and load again from there,
            # to a TMF inside the bracket: the state kept is then one of monotonic loading, as the
            # push-off's. Unloading from the overshoot instead leaves the skin's friction where the
            # overshoot put it: on the standard foot that GRF fell 2.4 x as fast per N of TMF as it
            # had risen, the secant missed, and a third trial followed (session 23)
            over = points.pop()
            t_b, g_b, state = back
            # its facets kept: renewed, the facets points slid past in the increment that converged
            # there moved the GRF of a two-pass push-off by 23 N at the same TMF (session 24)
            solver.restore_state(state, fm.loads(t_b, muscle_scale).vector(n_dof), keep_facets=True)
            if checkpoint:
                checkpoint(solver.u, t_b)
            upper = over
            within = abs(g_b - target) <= rel_tol * target
            if log:
                log(f"TMF trial {k}: TMF = {over[0]:.1f} N -> vertical GRF = {over[1]:.1f} N, over the target by more than "
                    f"{rel_tol:.1%}: back to the converged increment at TMF {t_b:.1f} N (GRF {g_b:.1f} N), "
                    + ("within the tolerance: solved there to a last increment's criteria" if within else "loading on from there"))
            if not within:
                hist.append((t_b, g_b))
                tmf = t_b + (target - g_b) * (over[0] - t_b) / (over[1] - g_b) if over[1] > g_b else 0.5 * (t_b + over[0])
                continue
            # one increment at the same load, to the criteria the step's last would have met
            settle = fm.step(f"tmf trial {k} settled", t_b, muscle_scale)
            settle = replace(settle, incrementation=replace(settle.incrementation, initial=1.0, maximum=1.0, minimum=1.0))
            summ = solver.run_step(settle)
            if summ.converged and checkpoint:
                checkpoint(solver.u, t_b)
            elif not summ.converged:
                # the solver keeps the state gone back to, an equilibrium to the force criterion
                solver.restore_state(state, fm.loads(t_b, muscle_scale).vector(n_dof))
                summ.superseded = True
                warning = (f"the landed state at TMF {t_b:.1f} N is accepted by the force criterion only (iterated on at "
                           f"its load it did not converge further: {summ.message})")
                if log:
                    log(warning)
            reached = t_b
        grf = fm.grf(solver.reactions())
        hist.append((reached, float(grf[2])))
        if on_trial:
            on_trial(reached, grf)
        if log:
            log(f"TMF trial {k}: TMF = {reached:.1f} N -> vertical GRF = {grf[2]:.1f} N (target {target:.1f} N)")
        if abs(grf[2] - target) <= rel_tol * target and augment:
            updates, unmet = _settle(fm, solver, reached, muscle_scale, augment, max_updates, log, progress, checkpoint,
                                     overlap_excess)
            worst = max(c.max_excess() for c in augment)
            if unmet is not None:
                warning, augment = unmet, None
            if updates:
                grf = fm.grf(solver.reactions())
                hist.append((reached, float(grf[2])))
                points.append(hist[-1])
                if on_trial:
                    on_trial(reached, grf)
            if log and (updates or unmet):
                log(unmet or f"settled: {updates} update(s), TMF = {reached:.1f} N -> vertical GRF = {grf[2]:.1f} N, "
                              f"the worst penetration {worst:.2f} x its tolerance")
        if abs(grf[2] - target) <= rel_tol * target:
            if augment and max(c.max_excess() for c in augment) > 1.0:
                warning = (f"the bone-penetration tolerance is not met after {max_updates} updates: the worst "
                           f"penetration is {max(c.max_excess() for c in augment):.2f} x the tolerance")
            elif watched and not augment:
                # the updates stopped (a message above says why) and a later trial moved the joints
                # with the multipliers frozen (the standard push-off, session 32: TMT5 0.166 mm)
                left = max(c.max_excess() for c in watched)
                if left > 1.0:
                    warning = "; ".join(w for w in (warning, f"the worst bone penetration is {left:.2f} x the tolerance "
                                                             "at the end (its updates stopped before)") if w)
            return TargetingResult(reached, grf, True, hist[1:], f"GRF within {rel_tol:.1%} after {k} trial(s)" + (f"; {warning}" if warning else ""))
        (t0, g0), (t1, g1) = points[-2], points[-1]
        if g1 <= 0:
            nxt = 2.0 * t1  # the forefoot has not reached the pad yet
        elif abs(g1 - g0) < 1e-9 * target or t1 == t0:
            nxt = t1 * target / g1
        else:
            nxt = t1 + (target - g1) * (t1 - t0) / (g1 - g0)
        # unloading is cheap and safe (each trial continues from the last state); a far overshoot
        # is not, but GRF / TMF changes by at most ~10 % over the foot's range (0.128 -> 0.118 from
        # 1.2 to 4.9 kN on the coarse phantom), so the secant may reach far
        tmf = float(np.clip(nxt, 0.25 * t1, 6.0 * t1))
    # the state kept is the last converged one (after an overshoot, the one gone back to): its
    # GRF, not the last trial's start (an overshooting last trial left the zeros it began with)
    grf = fm.grf(solver.reactions())
    t, g = hist[-1][0], float(grf[2])
    msg = f"GRF target not reached within {max_trials} trials (the state kept: TMF {t:.5g} N, vertical GRF {g:.5g} N"
    if upper is not None and upper[0] > t > 0 and g > 0 and (upper[1] - g) / (upper[0] - t) > 5.0 * g / t:
        # the GRF rises far faster across the last bracket than GRF / TMF (the push-off: ~0.12)
        msg += (f"; at TMF {upper[0]:.5g} N it is {upper[1]:.5g} N: the GRF jumps across the tolerance band there "
                "(a snap-through, e.g. a contact passing a rim), and no TMF lands in it")
    return TargetingResult(hist[-1][0], grf, False, hist[1:], msg + ")")


def _settle(fm, solver, tmf, muscle_scale, augment, n, log, progress, checkpoint, overlap_excess=None) -> tuple[int, str | None]:
    """Augmented-Lagrangian updates at a fixed TMF: up to ``n`` one-increment steps of no load
    change, each updating the multipliers once (the contact refuses its converged iterate and
    Newton re-converges), until no contribution exceeds its tolerance. An update whose increment
    fails is retried (the solver keeps the last converged state, the contacts their multipliers
    there): once as it was, then with half the update, down to 1/8; past that the updates stop,
    the multipliers frozen where they are. So do they where ``overlap_excess`` alone asked for
    an update and it lowered that overlap by less than ``OVERLAP_PROGRESS`` requires, or took a
    joint's own penetration past its tolerance (then the state before it is kept), or where it
    is still over 1 after the last. Returns the updates made and None when the tolerance was
    met, else what was not."""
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
        return _update_multipliers(fm, solver, tmf, muscle_scale, augment, n, log, progress, checkpoint, overlap_excess)
    finally:
        for c in held:
            c.hold_on_retry = False


def _update_multipliers(fm, solver, tmf, muscle_scale, augment, n, log, progress, checkpoint, overlap_excess):
    w, done, retried = 1.0, 0, False
    forced_from = None  # the overlap excess before the last converged update the overlap alone asked for
    while True:
        contact = max(c.max_excess() for c in augment)
        overlap = overlap_excess(solver.u) if overlap_excess is not None and contact <= 1.0 else 0.0
        if contact <= 1.0 and overlap <= 1.0:
            break
        if done >= n:
            if contact <= 1.0:  # (the contact points' own excess is the caller's to report)
                return _frozen(augment, done, f"the bones' overlap is {overlap:.2f} x the bone-penetration tolerance "
                                              f"at TMF {tmf:.1f} N after {done} updates")
            break
        if contact <= 1.0 and forced_from is not None and overlap > OVERLAP_PROGRESS * forced_from:
            # the contact points' multipliers push only their own nodes: an overlap they do not
            # lower lies where no contact point is (a master's rim, a bone's surface beside its
            # partner's articular one). Measured on the coarse push-off (toe flexors off, session
            # 32): 13 forced updates (about 130 iterations) left a cuboid rim node 0.21 mm inside
            # metatarsal 5, 0.56 mm from its articular surface
            return _frozen(augment, done, f"the bones' overlap is {overlap:.2f} x the bone-penetration tolerance at TMF "
                                          f"{tmf:.1f} N ({forced_from:.2f} x before the last update): the stop's augmentation "
                                          "does not reach it (it lies where no contact point of the joint is), so the updates stop there")
        for c in augment:
            c.relaxation, c.force_augment = w, contact <= 1.0
        if log:
            # what asks for this update: the contact points' own penetration, or the overlap alone
            log(f"augmentation {done + 1}: the worst joint penetration is {contact:.2f} x its tolerance"
                + (f", the bones' overlap {overlap:.2f} x (the overlap alone asks for it)" if contact <= 1.0 else ""))
        before = solver.saved_state() if contact <= 1.0 else None
        step = fm.step(f"augmentation {done + 1}", tmf, muscle_scale)
        # one increment, no cutback: a cut-back increment would repeat the same update
        step = replace(step, incrementation=replace(step.incrementation, initial=1.0, maximum=1.0, minimum=1.0))
        summ = solver.run_step(step)
        for c in augment:
            c.force_augment = False
        if not summ.converged:
            # the solver is back at the last converged state, from which the search goes on
            # (whether the update is retried or given up): this failure is not the solution's
            summ.superseded = True
        if summ.converged and before is not None and max(c.max_excess() for c in augment) > 1.0:
            # the update the overlap alone asked for stiffened every closed point and pushed the
            # load onto a joint that then went past its tolerance: chasing the overlap costs the
            # contact's own bound. Measured at standard (session 33): 0.91 -> 1.38 x, two updates
            # for it, another forced one, 8 updates in all with the GRF swinging 624-642 N. The
            # state before it is kept (every contact point within its tolerance) and the updates stop
            worst = max(c.max_excess() for c in augment)
            solver.restore_state(before, fm.loads(tmf, muscle_scale).vector(fm.model.n_dof), keep_facets=True)
            if checkpoint:
                checkpoint(solver.u, tmf)
            return _frozen(augment, done, f"the bones' overlap is {overlap:.2f} x the bone-penetration tolerance at TMF "
                                          f"{tmf:.1f} N: the update it asked for took a joint's penetration to {worst:.2f} x "
                                          "its tolerance, so the state before that update is kept and the updates stop")
        if summ.converged:
            done, retried = done + 1, False
            forced_from = overlap if contact <= 1.0 else None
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
                log(f"augmentation {done + 1} did not converge ({summ.message}); retried with {w:g} of the update")
        elif w > 0.125:
            # kept for the updates after it too (a choice, not measured: a foot that could not take
            # one full update is taken to be near others it cannot take)
            w *= 0.5
            if log:
                log(f"augmentation {done + 1} did not converge ({summ.message}); retried with {w:g} of the update")
        else:
            # the state is the last converged one (an equilibrium at this TMF with the multipliers
            # so far): the case goes on from it, the multipliers frozen, and says so
            worst = max(c.max_excess() for c in augment)
            return _frozen(augment, done, f"the bone-penetration tolerance is not met: the augmented-Lagrangian update {done + 1} at TMF "
                                          f"{tmf:.1f} N did not converge even at 1/8 ({summ.message}); the worst penetration is {worst:.2f} x "
                                          "the tolerance, its multipliers frozen there")
    return done, None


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
