"""find_tmf (the GRF targeting) on a toy 'foot' whose ground carries only part of the load.

The toy is a hyperelastic block standing on the 'ground' (its base) and held by a 'leg' (the
lower half of one side face): the 'muscles' press its top obliquely, so the vertical ground
reaction is a nonlinear, smaller-than-one fraction of their total force, as in the foot.
"""

import re
from dataclasses import dataclass, replace

import numpy as np
import pytest

from footfe.materials.ogden import Ogden
from footfe.model.model import Boundary, Incrementation, Model, NodalLoads, SolidBlock, Step
from footfe.model.targeting import find_tmf
from footfe.solver.newton import NewtonSolver, SolverOptions
from footfe.verification.box import box_tets, faces


@dataclass
class _Toy:
    max_increments: int = 50
    initial_increment: float = 0.25

    def __post_init__(self):
        nodes, tets = box_tets((10.0, 10.0, 10.0), (2, 2, 2))
        self.model = Model(nodes, [SolidBlock("B", tets, Ogden((0.05,), (2.0,), (4.0,)))])
        self.ground_nodes = faces(nodes, 2, 0.0)
        side = faces(nodes, 0, 0.0)
        self.leg = side[(nodes[side, 2] > 1e-9) & (nodes[side, 2] < 5.0 + 1e-9)]
        self.top = faces(nodes, 2, 10.0)

    def loads(self, tmf, muscle_scale=None):
        d = np.array([0.6, 0.0, -0.8])  # the 'tendon' pulls down and forward
        f = tmf / len(self.top) * d
        return NodalLoads((3 * self.top[:, None] + np.arange(3)).ravel(), np.tile(f, len(self.top)))

    def step(self, name, tmf, muscle_scale=None):
        fixed = np.concatenate([self.ground_nodes, self.leg])
        bc = Boundary(np.repeat(fixed, 3), np.tile([0, 1, 2], len(fixed)), np.zeros(3 * len(fixed)))
        return Step(name, bc, self.loads(tmf), Incrementation(self.initial_increment, 1.0, 1e-4, 0.25, self.max_increments))

    def grf(self, reactions):
        return reactions[self.ground_nodes].sum(axis=0)  # as FootModel.grf


def test_the_monitored_trial_lands_the_grf_on_its_target_within_1_percent():
    """One trial: the GRF monitor stops the step once the landing it predicts is about one
    increment ahead, whatever the guess (the step runs towards 10 x it), and the controlled step
    lands the GRF on the target from there."""
    toy = _Toy(initial_increment=0.05)
    recs = []
    solver = NewtonSolver(toy.model, SolverOptions(), on_increment=recs.append)
    saved = []
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.01, tmf0=0.5, checkpoint=lambda u, t: saved.append((u.copy(), t)))
    assert r.converged, r.message
    assert abs(r.grf[2] - 1.0) <= 0.01
    tmf, grf = np.array(r.history).T
    assert 0.3 < grf[0] / tmf[0] < 0.9  # the ground takes only part of the load, as in the foot
    assert len(r.history) == 2 and tmf[0] > 0.5 * 1.5  # past the guess, in one trial, then landed
    assert grf[0] < 0.99 and grf[1] == pytest.approx(1.0, abs=1e-4)
    assert {x.step for x in recs} == {"tmf trial 1", "tmf landing"}
    # a checkpoint after every converged increment, the last one the final state (a resume's start)
    assert len(saved) == len([x for x in recs if x.converged])
    assert np.array_equal(saved[-1][0], solver.u) and saved[-1][1] == pytest.approx(r.tmf, rel=1e-12)
    # the reported GRF is the solver's final state's, and the TMF the load it carries
    assert np.isclose(toy.grf(solver.reactions())[2], r.grf[2])
    unit = toy.loads(1.0).vector(toy.model.n_dof)
    assert np.isclose(solver.f_prev @ unit / (unit @ unit), r.tmf, rtol=1e-12)
    # the first increment is the size it would have been in a step to the guess (0.05 x 0.5 N)
    assert np.isclose(recs[0].dt * 10 * 0.5, 0.05 * 0.5, rtol=1e-9)


def test_a_target_beyond_the_first_trials_reach_is_landed_by_the_controlled_step():
    """The target lies beyond the first trial's reach (2 x its guess): the trial ends short of it,
    on the pad, and the controlled step lands it from there."""
    toy = _Toy()
    solver = NewtonSolver(toy.model, SolverOptions())
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.01, tmf0=0.05, reach=2.0)
    assert r.converged, r.message
    assert abs(r.grf[2] - 1.0) <= 1e-4
    assert len(r.history) == 2 and r.history[0][1] < 0.99  # the trial short of the band, then landed
    assert np.isclose(r.history[0][0], 0.1)  # trial 1 ran to its reach, 2 x 0.05 N


def test_a_failed_trial_reports_the_load_its_kept_state_carries():
    """A trial that stops part-way keeps its last converged increment: the TMF and GRF reported
    are that state's, not the last converged trial's (which the displacement no longer shows)."""
    toy = _Toy(max_increments=2)  # trial 1, towards 10 x 0.5 N, stops after two increments
    solver = NewtonSolver(toy.model, SolverOptions())
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.01, tmf0=0.5)
    assert not r.converged
    last = solver.summaries[-1]
    reached = 5.0 * last.time_reached / last.period
    assert 0 < last.time_reached < last.period
    assert np.isclose(r.tmf, reached, rtol=1e-9), (r.tmf, reached)
    assert np.isclose(r.grf[2], toy.grf(solver.reactions())[2]) and r.grf[2] > 0
    # the message's one decimal, not its string: a TMF that prints as 0.2 or 0.3 with the last bit
    said = re.search(r"last converged increment, TMF ([\d.]+) N", r.message)
    assert said and abs(float(said.group(1)) - reached) <= 0.05 + 1e-9, r.message


def test_a_failed_landing_reports_the_load_its_kept_state_carries():
    """The controlled landing that cannot converge (here: one iteration allowed once the trial
    is over) keeps the trial's state; the TMF reported is the load that state carries."""
    toy = _Toy(initial_increment=0.05)
    solver = NewtonSolver(toy.model, SolverOptions())
    msgs = []

    def log(m, solver=solver):
        msgs.append(m)
        if m.startswith("TMF trial 1"):
            solver.options = replace(solver.options, max_iterations=1)
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.001, tmf0=0.5, log=log)
    assert not r.converged and "did not converge" in r.message, r.message
    (t1, g1), = r.history
    unit = toy.loads(1.0).vector(toy.model.n_dof)
    assert np.isclose(r.tmf, solver.f_prev @ unit / (unit @ unit), rtol=1e-12) and np.isclose(r.tmf, t1, rtol=1e-12)
    assert np.isclose(r.grf[2], g1) and g1 < 0.999


def test_a_later_trial_starts_with_the_increment_the_last_one_ended_on():
    """Trial 2 starts with the load increment (in N of TMF) trial 1 ended on, not with its own
    step's initial fraction (the foot's stiffness does not reset between trials), and goes no
    further than its guess, half way to the step's end (the monitor lands it from there)."""
    toy = _Toy(initial_increment=0.02)
    recs = []
    solver = NewtonSolver(toy.model, SolverOptions(), on_increment=recs.append)
    # a target so far that trial 1 ends under 1 % of it (the foot not yet on the pad): a second
    # load trial, not the controlled landing
    r = find_tmf(toy, solver, target=1000.0, rel_tol=0.001, tmf0=0.1, max_trials=2, reach=4.0)
    assert not r.converged and "not on the pad" in r.message, r.message
    (t1, _), _ = r.history
    assert np.isclose(t1, 0.4)  # trial 1 ran to its reach, 4 x 0.1 N, short of the target
    first = [x for x in recs if x.step == "tmf trial 1" and x.converged]
    second = [x for x in recs if x.step == "tmf trial 2"]
    carried = max(x.dt for x in first[-2:]) * t1  # N of TMF
    assert carried > 0.05 * 0.1  # the test means something: trial 1 grew its increments
    unit = toy.loads(1.0).vector(toy.model.n_dof)
    end2 = float(solver.last_step.loads.vector(toy.model.n_dof) @ unit / (unit @ unit))
    assert np.isclose(second[0].dt * (end2 - t1), min(carried, (end2 - t1) / 2), rtol=1e-9), (second[0].dt, carried, t1, end2)


def test_an_overshooting_increment_is_undone_and_the_target_landed_from_the_state_under_it(monkeypatch):
    """An increment that lands the GRF past the tolerance is not unloaded from: the search goes
    back to the last converged increment under the target (its displacements and contact history)
    and the controlled step lands the target from there, in one increment. Checked against a
    step straight to the TMF found: the same state (monotonic loading, nothing unloaded). (The
    trial hands over to the controlled step before it can overshoot a smooth GRF: the hand-over
    is switched off here, so the trial lands on its own prediction and overshoots a 1e-4 band.)"""
    import footfe.model.targeting as targeting

    monkeypatch.setattr(targeting, "SWITCH_REACH", 0.0)
    toy = _Toy(initial_increment=0.05)
    recs, msgs, saved = [], [], []
    solver = NewtonSolver(toy.model, SolverOptions(), on_increment=recs.append)
    r = find_tmf(toy, solver, target=1.0, rel_tol=1e-4, tmf0=1.0, log=msgs.append,
                 checkpoint=lambda u, t: saved.append(t))
    assert r.converged and abs(r.grf[2] - 1.0) <= 1e-4, r.message
    assert "over the target by more than 0.0%: back to the converged increment" in msgs[0], msgs
    (t_back, g_back), (t_end, _) = r.history
    assert g_back < 1.0 and t_back < t_end
    # the going back is checkpointed (a resume starts from it), and only one increment loads on
    assert saved[-2] == pytest.approx(t_back, rel=1e-12) and saved[-1] == pytest.approx(t_end, rel=1e-12)
    assert len([x for x in recs if x.step == "tmf landing"]) == 1
    unit = toy.loads(1.0).vector(toy.model.n_dof)
    assert np.isclose(solver.f_prev @ unit / (unit @ unit), r.tmf, rtol=1e-12)
    # an independent solve straight to that TMF (the toy has no history: the same equilibrium, to
    # the force-norm criterion's 0.5 % of the residual that accepted the search's increments)
    toy2 = _Toy(initial_increment=0.05)
    ref = NewtonSolver(toy2.model, SolverOptions())
    assert ref.run_step(toy2.step("straight", r.tmf)).converged
    assert np.allclose(ref.u, solver.u, rtol=0, atol=1e-4 * np.abs(ref.u).max())


def test_the_last_checkpoint_is_the_state_iterated_on_after_an_early_accepted_landing():
    """The force criterion accepts a trial's intermediate increments early; the one the monitor
    ends the trial on is then iterated on to a step's last criteria (an increment of no load,
    after the monitor's last call). The last checkpoint, a resume's start, is that final state."""
    toy = _Toy(initial_increment=0.05)
    recs = []
    # a strict residual test and a 10 % band: the increment entering the band was meant to be an
    # intermediate one, so the force criterion took it early
    opts = SolverOptions(residual_tol=1e-12, force_norm_tol=1e-3, force_norm_after=1)
    solver = NewtonSolver(toy.model, opts, on_increment=recs.append)
    saved = []
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.1, tmf0=0.5, checkpoint=lambda u, t: saved.append((u.copy(), t)))
    assert r.converged, r.message
    assert recs[-1].dt == 0.0 and recs[-1].converged  # the landed increment was iterated on
    assert np.array_equal(saved[-1][0], solver.u) and saved[-1][1] == pytest.approx(r.tmf, rel=1e-12)
    assert not np.array_equal(saved[-2][0], solver.u)  # the monitored state was not yet the final one


def test_the_first_state_inside_the_tolerance_ends_the_trial_even_far_under_the_target():
    """A GRF that would jump past the 10 % band once it passes 0.94 (by 0.3): the first increment
    to land inside the band, under 0.94, ends the trial there, in one trial with no overshoot and
    no going back, its last increment iterated on to a last increment's criteria (before session
    27 a trial asked for half the tolerance, 0.95, so it loaded on, overshot, and went back)."""

    class Jumpy(_Toy):
        def grf(self, reactions):
            g = super().grf(reactions)
            return g + np.array([0.0, 0.0, 0.3]) * (g[2] > 0.94)

    toy = Jumpy(initial_increment=0.1)
    recs, msgs = [], []
    solver = NewtonSolver(toy.model, SolverOptions(), on_increment=recs.append)
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.1, tmf0=1.0, log=msgs.append)
    assert r.converged, r.message
    assert 0.9 <= r.grf[2] <= 0.94 and len(r.history) == 1
    assert not any("over the target" in m for m in msgs), msgs
    assert {x.step for x in recs} == {"tmf trial 1"} and recs[-1].converged and not recs[-1].early
    assert np.isclose(toy.grf(solver.reactions())[2], r.grf[2])


def test_the_landing_is_the_parabola_through_the_last_three_points_where_it_crosses_ahead():
    """targeting._landing: a GRF that bends as g = 2 x - 0.1 x^2 meets 4.5 at x = 10 - sqrt(55) =
    2.5838 (the parabola through x = 1, 1.5, 2 is exact); the secant through the last two would
    say 2.5455; two points give the secant; a GRF that does not grow, nothing."""
    from footfe.model.targeting import _landing

    g = lambda x: 2 * x - 0.1 * x * x  # noqa: E731
    pts = [(x, g(x)) for x in (1.0, 1.5, 2.0)]
    assert _landing(pts, 4.5) == pytest.approx(10 - np.sqrt(55), rel=1e-9)
    secant = 2.0 + (4.5 - g(2.0)) * 0.5 / (g(2.0) - g(1.5))
    assert _landing(pts[1:], 4.5) == pytest.approx(secant, rel=1e-12)
    assert _landing([(1.0, 0.0), (2.0, 0.0)], 4.5) is None
    assert _landing([(1.0, 1.0), (2.0, 0.9)], 4.5) is None
    # beyond twice the last increment the parabola is not trusted: the secant
    assert _landing(pts, 9.0) == pytest.approx(2.0 + (9.0 - g(2.0)) * 0.5 / (g(2.0) - g(1.5)), rel=1e-12)


def test_max_increment_caps_every_increment_in_n_of_tmf_and_still_lands_the_target():
    """With ``max_increment`` no converged increment carries more than that much TMF (the step
    runs towards 10 x the guess, so uncapped they grow to several times it), and the trial still
    lands the GRF within 1 %."""
    toy = _Toy(initial_increment=0.05)
    recs = []
    solver = NewtonSolver(toy.model, SolverOptions(), on_increment=recs.append)
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.01, tmf0=0.5, max_increment=0.1)
    assert r.converged, r.message
    assert abs(r.grf[2] - 1.0) <= 0.01
    steps = [x.dt * 10 * 0.5 for x in recs if x.converged and x.step == "tmf trial 1"]  # N of TMF
    assert max(steps) <= 0.1 * (1 + 1e-9) and max(steps) > 0.09  # capped, and the cap was reached
    free, toy2 = [], _Toy(initial_increment=0.05)
    find_tmf(toy2, NewtonSolver(toy2.model, SolverOptions(), on_increment=free.append), target=1.0, rel_tol=0.01, tmf0=0.5)
    assert max(x.dt * 10 * 0.5 for x in free if x.converged) > 0.15  # the premise: uncapped they grow past it


def test_a_resumed_search_loads_from_the_saved_state_on_its_first_increment():
    """`footfe run --resume` restarts the search from a saved state with the state's own TMF as
    the guess: a state on the pad short of the target is landed by the controlled step, whose
    first increment raises the load (not a step of no load re-solving the saved state)."""
    toy = _Toy(initial_increment=0.05)
    solver = NewtonSolver(toy.model, SolverOptions())
    assert solver.run_step(toy.step("part-way", 0.4)).converged
    g1 = toy.grf(solver.reactions())[2]
    assert 0.05 < g1 < 0.5  # the premise: on the ground, short of the target
    resumed = NewtonSolver(toy.model, SolverOptions(), u0=solver.u.copy())
    resumed.f_prev = toy.loads(0.4).vector(toy.model.n_dof)
    loads, steps = [], []
    r = find_tmf(toy, resumed, target=1.0, rel_tol=0.01, tmf0=0.4, progress=lambda rec, tmf, g: (loads.append(tmf), steps.append(rec.step)))
    assert r.converged and abs(r.grf[2] - 1.0) <= 1e-4 and len(r.history) == 1, r.message
    assert set(steps) == {"tmf landing"} and loads[0] > 0.4 * 1.01


def test_a_resumed_search_from_a_state_with_no_grf_yet_still_loads():
    """A run stopped in its first increments saves a state whose GRF is still 0 (the foot not yet
    on the ground): resumed with that state's TMF as its guess, the search has no GRF / TMF ratio
    to guess from. It must not run a trial of no span (an initial increment of 1e-17 was refused
    with an incrementation error) but load on from the state and land the target."""
    toy = _Toy(initial_increment=0.05)
    t0 = 0.05
    resumed = NewtonSolver(toy.model, SolverOptions(), u0=np.zeros(toy.model.n_dof))
    resumed.f_prev = toy.loads(t0).vector(toy.model.n_dof)  # the load is there, the reactions are 0
    loads = []
    r = find_tmf(toy, resumed, target=1.0, rel_tol=0.01, tmf0=t0, progress=lambda rec, tmf, g: loads.append(tmf))
    assert r.converged and abs(r.grf[2] - 1.0) <= 0.01, r.message
    assert loads[0] > t0 * 1.01


class _Augmented:
    """A stand-in for an augmented contact: no force, a penetration 'excess' that each Uzawa
    update (a refusal of a converged iterate while ``augment`` is on) divides by 3, taking effect
    when the increment is accepted (as NodeToSurface.max_excess)."""

    def __init__(self, n_dof, excess=20.0, fail_full_update=False, fail_always=False, fail_once=False):
        self.n_dof, self.excess, self.augment, self.updates = n_dof, excess, False, 0
        self.relaxation, self.fail, self.fail_always, self._pending = 1.0, fail_full_update, fail_always, None
        self.force_augment = False
        self.fail_once, self._failed = fail_once, False  # the first update's first attempt fails, its retry not

    def evaluate(self, u, tangent=True):
        f = np.zeros(self.n_dof)
        once = self.fail_once and not self._failed
        if self._pending is not None and ((self.fail and self.relaxation == 1.0) or self.fail_always or once):
            f[-3:] = 1e6  # a full update this model cannot take: it turns the block inside out
        return f, None, True

    def max_excess(self):
        return self.excess

    def current_excess(self):
        return self.excess

    def begin_increment(self, u, renew=True):
        if self._pending is not None and self.fail_once:
            self._failed = True  # the attempt with an update pending did not converge: this is its retry
        self._pending = None

    def check_iteration(self):
        if self.augment and (self.excess > 1.0 or self.force_augment) and self._pending is None:
            self._pending = self.excess / 3.0
            return "augmented-Lagrangian update"
        return None

    def accept_increment(self, u):
        if self._pending is not None:
            self.excess, self.updates = self._pending, self.updates + 1


def test_the_landed_state_is_settled_by_augmentation_then_checked_again():
    """With ``augment``, the search lands with the plain law, then a step controlled by the GRF runs
    one update an increment until no contribution exceeds its tolerance (20 -> 6.7 -> 2.2 ->
    0.74: three increments), and ends there with the GRF checked again."""
    toy = _Toy(initial_increment=0.05)
    aug = _Augmented(3 * len(toy.model.nodes))
    recs, msgs = [], []
    solver = NewtonSolver(toy.model, SolverOptions(), contributions=[aug], on_increment=recs.append)
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.01, tmf0=0.5, augment=[aug], log=msgs.append)
    assert r.converged, r.message
    assert aug.updates == 3 and aug.excess <= 1.0
    settle = [x for x in recs if x.step.startswith("augmentation") and x.converged]
    assert len(settle) == 3
    assert r.history[-1][0] == pytest.approx(r.history[-2][0]) and abs(r.grf[2] - 1.0) <= 0.01
    assert any(m.startswith("settled:") and "0.74 x its tolerance" in m for m in msgs), msgs
    # each update says what asked for it
    assert [m for m in msgs if m.startswith("augmentation ")] == [
        f"augmentation {k}: the worst joint penetration is {e:.2f} x its tolerance" for k, e in ((1, 20.0), (2, 20 / 3), (3, 20 / 9))]
    # updates happen only once the search has landed
    assert [x.step for x in recs[-3:]] == ["augmentation 1", "augmentation 2", "augmentation 3"]
    assert not any(x.step.startswith("augmentation") for x in recs[:-3])


def test_an_update_whose_increment_fails_is_retried_with_half_of_it():
    toy = _Toy(initial_increment=0.05)
    aug = _Augmented(3 * len(toy.model.nodes), excess=2.0, fail_full_update=True)
    msgs = []
    solver = NewtonSolver(toy.model, SolverOptions(), contributions=[aug])
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.01, tmf0=0.5, augment=[aug], log=msgs.append)
    assert r.converged, r.message
    assert aug.relaxation == 0.5 and aug.excess <= 1.0
    assert any("retried with 0.5 of the update" in m for m in msgs), msgs


def test_an_update_that_fails_once_is_retried_whole_before_it_is_halved():
    """The retry starts from the converged increment's contact facets, so an update that failed
    for a renewal Newton could not follow converges when retried as it was: it stays whole, and
    so do the updates after it (halved at once, the coarse foot crept through 8 updates)."""
    toy = _Toy(initial_increment=0.05)
    aug = _Augmented(3 * len(toy.model.nodes), fail_once=True)
    msgs = []
    solver = NewtonSolver(toy.model, SolverOptions(), contributions=[aug])
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.01, tmf0=0.5, augment=[aug], log=msgs.append)
    assert r.converged and aug._failed, r.message
    assert aug.relaxation == 1.0 and aug.updates == 3 and aug.excess <= 1.0
    assert sum("retried with 1 of the update" in m for m in msgs) == 1, msgs
    # the failed attempt is set aside, not the solution's: the case's files are its results, not
    # INCOMPLETE_ ones (session 31's standard run: converged on the target, written as INCOMPLETE_)
    failed = [s for s in solver.summaries if not s.converged]
    assert len(failed) == 1 and failed[0].superseded
    assert solver.converged and solver.solution().converged


def test_a_settling_that_cannot_converge_keeps_the_landed_state_and_says_so():
    """Past 1/8 of an update the settling stops: the case keeps its last converged state (on the
    target), the multipliers frozen, and its message says the tolerance is not met."""
    toy = _Toy(initial_increment=0.05)
    aug = _Augmented(3 * len(toy.model.nodes), excess=2.0, fail_always=True)
    msgs = []
    solver = NewtonSolver(toy.model, SolverOptions(), contributions=[aug])
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.01, tmf0=0.5, augment=[aug], log=msgs.append)
    assert r.converged and abs(r.grf[2] - 1.0) <= 0.01
    assert "tolerance is not met" in r.message and "2.00 x the tolerance" in r.message, r.message
    assert aug.augment is False and aug.updates == 0
    assert sum("retried with" in m for m in msgs) == 4  # the same update once, then 1/2, 1/4, 1/8
    # the state kept is an equilibrium on the target (the message says what is unmet), not a failed solve
    assert all(s.superseded for s in solver.summaries if not s.converged) and solver.solution().converged


def test_an_overlap_over_the_tolerance_earns_updates_the_contact_points_do_not_ask_for():
    """The contact points within their tolerance (excess 0.9) but the bodies' own overlap measure
    over it (1.8, then 0.6 after each update's division by 3): one forced update, then done."""
    toy = _Toy(initial_increment=0.05)
    aug = _Augmented(3 * len(toy.model.nodes), excess=0.9)
    solver = NewtonSolver(toy.model, SolverOptions(), contributions=[aug])
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.01, tmf0=0.5, augment=[aug],
                 overlap_excess=lambda u: 2.0 * aug.excess)
    assert r.converged, r.message
    assert aug.updates == 1 and aug.force_augment is False
    assert 2.0 * aug.excess <= 1.0


def test_an_overlap_the_updates_do_not_lower_stops_them_after_one_and_says_so():
    """An overlap where no contact point is (a master's rim, bone beside the partner's articular
    surface) stays whatever the multipliers do: after one forced update that does not lower it by
    a tenth the updates stop (the coarse toe-flexors-off case spent 13 on one, about 130
    iterations), the case is on its target, and its message names the overlap left."""
    toy = _Toy(initial_increment=0.05)
    aug = _Augmented(3 * len(toy.model.nodes), excess=0.9)
    msgs = []
    solver = NewtonSolver(toy.model, SolverOptions(), contributions=[aug])
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.01, tmf0=0.5, augment=[aug], log=msgs.append,
                 overlap_excess=lambda u: 1.4 - 0.05 * aug.updates)  # 1.40 -> 1.35: under a tenth
    assert r.converged and abs(r.grf[2] - 1.0) <= 0.01, r.message
    assert aug.updates == 1 and aug.augment is False and aug.force_augment is False
    assert "overlap is 1.35 x the bone-penetration tolerance" in r.message and "1.40 x before" in r.message, r.message
    assert any("does not reach it" in m for m in msgs), msgs


def test_an_overlap_update_that_raises_the_overlap_is_undone_and_stops_them():
    """A forced update after which the bones overlap more (the standard push-off, session 35:
    1.51 -> 1.97 x the tolerance) is undone: the state before it is the one kept, on the target,
    and the message names the overlap there and the one the update made."""
    toy = _Toy(initial_increment=0.05)
    aug = _Augmented(3 * len(toy.model.nodes), excess=0.9)
    saved = []
    solver = NewtonSolver(toy.model, SolverOptions(), contributions=[aug])
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.01, tmf0=0.5, augment=[aug],
                 checkpoint=lambda u, t: saved.append((u.copy(), t)),
                 overlap_excess=lambda u: 1.4 + 0.3 * aug.updates)
    assert r.converged and abs(r.grf[2] - 1.0) <= 1e-4, r.message
    assert aug.updates == 1 and aug.augment is False
    assert "overlap is 1.40 x" in r.message and "took it to 1.70 x, so the state before that update is kept" in r.message, r.message
    # the last checkpoint (a resume's start) is the state before the update, the solver's own
    assert np.array_equal(saved[-1][0], solver.u) and np.array_equal(saved[-1][0], saved[-3][0])
    assert saved[-1][1] == pytest.approx(r.tmf, rel=1e-12)


def test_an_overlap_update_is_judged_at_its_first_iterate_within_the_force_criterion():
    """With the force criterion on, a forced update is judged at the first iterate after it that the
    criterion would take: where the overlap there is not under 0.9 x what it was (the standard
    push-off: 1.43 -> 1.45 x, 9 iterations to converge, session 37) the step ends at that iterate
    and the state before the update is kept (the last checkpoint, the solver's), as when a converged
    update raised it; where the overlap fell, the update converges to a step's last criteria."""
    class _Kicked(_Augmented):
        # the update moves the forces (as new multipliers do) until its increment is accepted
        def evaluate(self, u, tangent=True):
            f, K, ok = super().evaluate(u, tangent)
            if self._pending is not None:
                f[3 * toy.top + 2] += 1e-3
            return f, K, ok

    for raised in (True, False):
        toy = _Toy(initial_increment=0.05)
        aug = _Kicked(3 * len(toy.model.nodes), excess=0.9)
        recs, saved = [], []
        opts = SolverOptions(force_norm_tol=0.05, residual_tol=1e-9, displacement_tol=1e-9)
        solver = NewtonSolver(toy.model, opts, contributions=[aug], on_increment=recs.append)
        # the update's effect is seen at the iterates after it (aug._pending), before it is accepted
        made = lambda: aug._pending is not None or aug.updates > 0  # noqa: E731
        r = find_tmf(toy, solver, target=1.0, rel_tol=0.01, tmf0=0.5, augment=[aug],
                     checkpoint=lambda u, t: saved.append((u.copy(), t)),
                     overlap_excess=lambda u: 1.4 + (0.3 if raised else -0.9) * made())
        assert r.converged and abs(r.grf[2] - 1.0) <= 0.01, r.message
        update = [x for x in recs if x.step == "augmentation 1"]
        assert len(update) == 1 and update[0].converged and update[0].early == raised
        if raised:
            assert "left it at 1.70 x at its first iterate within the force criterion" in r.message, r.message
            assert "overlap is 1.40 x" in r.message and np.array_equal(saved[-1][0], solver.u)
        else:
            assert "overlap" not in r.message and not recs[-1].early, r.message


def test_a_penetration_over_the_tolerance_once_the_updates_stopped_is_named_too():
    """Once the updates stop (an overlap they could not lower), the contacts' multipliers are
    frozen; a penetration over the tolerance at the end (here it grows to 1.2 once they are
    off, as a later trial's load can make it) is named beside the overlap."""

    class _Growing(_Augmented):
        def max_excess(self):
            return self.excess if self.augment or self.updates == 0 else 1.2

    toy = _Toy(initial_increment=0.05)
    aug = _Growing(3 * len(toy.model.nodes), excess=0.9)
    solver = NewtonSolver(toy.model, SolverOptions(), contributions=[aug])
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.01, tmf0=0.5, augment=[aug],
                 overlap_excess=lambda u: 1.4)
    assert r.converged and aug.updates == 1, r.message
    assert "overlap is 1.40 x" in r.message and "the worst bone penetration is 1.20 x the tolerance at the end" in r.message, r.message


def test_an_overlap_still_over_the_tolerance_after_the_last_update_is_named():
    """Lowered by 15 % an update (progress enough to go on), the overlap is still 2.17 x the
    tolerance when the updates run out: the message says so (the contact points' own excess is
    within its tolerance, so nothing else would)."""
    toy = _Toy(initial_increment=0.05)
    aug = _Augmented(3 * len(toy.model.nodes), excess=0.9)
    solver = NewtonSolver(toy.model, SolverOptions(), contributions=[aug])
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.01, tmf0=0.5, augment=[aug], max_updates=2,
                 overlap_excess=lambda u: 3.0 * 0.85 ** aug.updates)
    assert r.converged and aug.updates == 2, r.message
    assert "overlap is 2.17 x the bone-penetration tolerance" in r.message and "after 2 updates" in r.message, r.message


def test_a_resumed_search_from_a_state_past_the_target_unloads_on_its_first_increment():
    """A state saved above the target (the push-off after its multiplier updates raised the GRF
    1.4 % past it) resumed with its own TMF as the guess: the controlled step unloads to the
    target at once, in one increment (a step of no load re-solving the state took four increments
    before a second trial, and an unloading trial by the GRF / TMF ratio crossed the band by luck:
    4994.0 N -> 623.3 N, then 633.8, 624.1, 627.5 N on the standard foot, session 34)."""
    toy = _Toy(initial_increment=0.05)
    solver = NewtonSolver(toy.model, SolverOptions())
    first = find_tmf(toy, solver, target=1.2, rel_tol=0.01, tmf0=0.5)
    assert first.converged
    t1 = first.tmf
    resumed = NewtonSolver(toy.model, SolverOptions(), u0=solver.u.copy())
    resumed.f_prev = toy.loads(t1).vector(toy.model.n_dof)
    loads = []
    r = find_tmf(toy, resumed, target=1.0, rel_tol=0.01, tmf0=t1, progress=lambda rec, tmf, g: loads.append(tmf))
    assert r.converged and abs(r.grf[2] - 1.0) <= 1e-4, r.message
    assert loads[0] < t1 * (1 - 1e-6) and r.tmf < t1  # before: loads[0] == t1, a step of no load
    assert len(loads) == 1 and r.tmf == pytest.approx(loads[0], rel=1e-12)


def test_a_resumed_state_already_on_the_target_is_not_solved_again():
    """Resumed at a state within the tolerance with its own TMF as the guess (a run stopped after
    its last increment), the search has nothing to do: no increment (a trial of no load re-solved
    the coarse push-off's baseline in 4 increments, 15 iterations)."""
    toy = _Toy(initial_increment=0.05)
    solver = NewtonSolver(toy.model, SolverOptions())
    first = find_tmf(toy, solver, target=1.0, rel_tol=0.01, tmf0=0.5)
    assert first.converged
    recs = []
    resumed = NewtonSolver(toy.model, SolverOptions(), u0=solver.u.copy(), on_increment=recs.append)
    resumed.f_prev = toy.loads(first.tmf).vector(toy.model.n_dof)
    r = find_tmf(toy, resumed, target=1.0, rel_tol=0.01, tmf0=first.tmf)
    assert r.converged and not recs and r.tmf == pytest.approx(first.tmf)
    assert r.grf[2] == pytest.approx(first.grf[2], rel=1e-6)


def test_an_overlap_update_that_pushes_a_joint_past_its_tolerance_is_undone_and_stops_them():
    """The overlap alone asks for an update (contact excess 0.9, overlap 1.5) and that update
    stiffens the joints so that another joint's penetration goes to 1.4 x its tolerance (the
    standard push-off, session 33: 0.91 -> 1.38, and 8 oscillating updates after it): the state
    before the update is restored (its contact history with it), the updates stop, and the
    message says why."""

    class _Shifting(_Augmented):
        def check_iteration(self):
            out = super().check_iteration()
            if out is not None and self.force_augment:
                self._pending = 1.4  # the load moved to another joint
            return out

        def history_state(self):
            return {"excess": np.array(self.excess), "updates": np.array(self.updates)}

        def restore_history(self, h, u):
            self.excess, self.updates = float(h["excess"]), int(h["updates"])

    toy = _Toy(initial_increment=0.05)
    aug = _Shifting(3 * len(toy.model.nodes), excess=0.9)
    msgs = []
    solver = NewtonSolver(toy.model, SolverOptions(), contributions=[aug])
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.01, tmf0=0.5, augment=[aug], log=msgs.append,
                 overlap_excess=lambda u: 1.5)
    assert r.converged and abs(r.grf[2] - 1.0) <= 0.01, r.message
    assert aug.excess == 0.9 and aug.updates == 0 and aug.augment is False and aug.force_augment is False
    assert "took a joint's penetration to 1.40 x its tolerance" in r.message and "overlap is 1.50 x" in r.message, r.message
    assert sum(m.startswith("augmentation 1: ") for m in msgs) >= 1 and not any(m.startswith("augmentation 2") for m in msgs), msgs


@pytest.mark.parametrize("excess", [20.0, 0.5])
def test_a_landing_that_an_update_follows_is_taken_by_the_force_criterion_else_converged_as_the_last(excess):
    """With augmented contacts, the landing's last increment is accepted by the force criterion, as
    an intermediate one, at an iterate where a contact is over its tolerance (an update's step starts
    from it); where every contact is within it, the landing is the reported state and converges to
    a step's last criteria (not taken early and iterated on: that cost the coarse landing 4 more
    iterations), so the reported state meets them either way."""
    toy = _Toy()
    aug = _Augmented(3 * len(toy.model.nodes), excess=excess)
    recs = []
    opts = SolverOptions(force_norm_tol=0.05, force_norm_after=1, residual_tol=1e-9, displacement_tol=1e-9)
    solver = NewtonSolver(toy.model, opts, contributions=[aug], on_increment=recs.append)
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.01, tmf0=0.05, reach=2.0, augment=[aug])
    assert r.converged, r.message
    landing = [x for x in recs if x.step == "tmf landing" and x.converged]
    assert len(landing) == 1 and landing[0].dt > 0 and landing[0].early == (excess > 1.0)
    assert (aug.updates > 0) == (excess > 1.0)
    # the state reported: within a step's last criteria, by an update's step or the iterating on
    assert not recs[-1].early
