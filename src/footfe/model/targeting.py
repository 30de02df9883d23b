"""Find the total muscle force (TMF) that makes the vertical ground reaction force equal a target.

The muscles drive the foot into the ground; nothing displaces the ground. Each trial TMF is a new
quasi-static step continuing from the last converged state (so friction history carries over),
and the next trial comes from the secant through the last two (TMF, GRF) points — the first from
proportionality, GRF ~ TMF. Typically 2-4 steps reach 1 %.

A trial after the first starts with the load increment (in N of TMF) the last trial ended on, not
with its step's initial fraction: the foot's stiffness does not reset between trials, and a
restart at 5 % of a 3.5 kN trial costs a dozen needless increments.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from footfe.errors import SolverError
from footfe.solver.newton import NewtonSolver


@dataclass
class TargetingResult:
    tmf: float
    grf: np.ndarray  # (3,) N, ground reaction on the foot at the final state
    converged: bool
    history: list[tuple[float, float]] = field(default_factory=list)  # (TMF, vertical GRF) per trial
    message: str = ""


def find_tmf(fm, solver: NewtonSolver, target: float, rel_tol: float = 0.01, muscle_scale=None,
             tmf0: float | None = None, max_trials: int = 8, log=None, on_trial=None) -> TargetingResult:
    """Drive ``solver`` (a NewtonSolver on ``fm.model``) through TMF trials until |GRF_z - target| <= rel_tol * target.

    ``log(message)`` reports each trial; ``on_trial(tmf, grf)`` is called after each converged trial
    (e.g. to save the state for a resume)."""
    from footfe.anatomy.atlas import THESIS_TMF

    tmf = float(tmf0 if tmf0 is not None else THESIS_TMF * 0.5)
    hist: list[tuple[float, float]] = [(0.0, 0.0)]
    grf = np.zeros(3)
    carried = None  # size (N of TMF) of the increments the last trial ended on
    for k in range(1, max_trials + 1):
        step = fm.step(f"tmf trial {k}", tmf, muscle_scale)
        delta = abs(tmf - hist[-1][0])
        if carried is not None and delta > 0:
            inc = step.incrementation
            # a short trial (the last few % of the GRF) that the carried increment spans is one increment
            top = max(inc.maximum, min(inc.period, carried / delta))
            step = replace(step, incrementation=replace(
                inc, initial=float(np.clip(carried / delta, inc.initial, top)), maximum=top))
        n_rec = len(solver.history)
        summ = solver.run_step(step)
        done = [r.dt for r in solver.history[n_rec:] if r.converged]
        if done:
            # the last increment is often cut short to land on the step's end: take the larger of two
            carried = max(done[-2:]) / step.incrementation.period * delta
        if not summ.converged:
            # the solver keeps the trial's last converged increment: report the load it carries
            # there (loads are linear in TMF), not the last converged trial's
            unit = fm.loads(1.0, muscle_scale).vector(fm.model.n_dof)
            reached = float(solver.f_prev @ unit / (unit @ unit))
            grf = fm.grf(solver.reactions())
            return TargetingResult(reached, grf, False, hist[1:],
                                   f"TMF trial {k} ({tmf:.1f} N) did not converge: {summ.message}; the state kept is its "
                                   f"last converged increment, TMF {reached:.1f} N (vertical GRF {grf[2]:.1f} N)")
        grf = fm.grf(solver.reactions())
        hist.append((tmf, float(grf[2])))
        if on_trial:
            on_trial(tmf, grf)
        if log:
            log(f"TMF trial {k}: TMF = {tmf:.1f} N -> vertical GRF = {grf[2]:.1f} N (target {target:.1f} N)")
        if abs(grf[2] - target) <= rel_tol * target:
            return TargetingResult(tmf, grf, True, hist[1:], f"GRF within {rel_tol:.1%} after {k} trial(s)")
        (t0, g0), (t1, g1) = hist[-2], hist[-1]
        if g1 <= 0:
            nxt = 2.0 * t1  # the forefoot has not reached the pad yet
        elif abs(g1 - g0) < 1e-9 * target:
            nxt = t1 * target / g1
        else:
            nxt = t1 + (target - g1) * (t1 - t0) / (g1 - g0)
        # unloading is cheap and safe (each trial continues from the last state); a far overshoot
        # is not, but GRF / TMF changes by at most ~10 % over the foot's range (0.128 -> 0.118 from
        # 1.2 to 4.9 kN on the coarse phantom), so the secant through the origin may reach far
        tmf = float(np.clip(nxt, 0.25 * t1, 6.0 * t1))
    return TargetingResult(hist[-1][0], grf, False, hist[1:],
                           f"GRF target not reached within {max_trials} trials (last {grf[2]:.1f} N)")


def require(result: TargetingResult) -> TargetingResult:
    if not result.converged:
        raise SolverError(result.message)
    return result
