"""find_tmf (the GRF targeting) on a toy 'foot' whose ground carries only part of the load.

The toy is a hyperelastic block standing on the 'ground' (its base) and held by a 'leg' (the
lower half of one side face): the 'muscles' press its top obliquely, so the vertical ground
reaction is a nonlinear, smaller-than-one fraction of their total force, as in the foot.
"""

from dataclasses import dataclass

import numpy as np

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


def test_secant_trials_reach_the_target_grf_within_1_percent():
    toy = _Toy()
    solver = NewtonSolver(toy.model, SolverOptions())
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.01, tmf0=0.5)
    assert r.converged, r.message
    assert abs(r.grf[2] - 1.0) <= 0.01
    tmf, grf = np.array(r.history).T
    assert 0.3 < grf[0] / tmf[0] < 0.9  # the ground takes only part of the load, as in the foot
    assert len(r.history) <= 5
    # the reported GRF is the solver's final state's
    assert np.isclose(toy.grf(solver.reactions())[2], r.grf[2])


def test_a_failed_trial_reports_the_load_its_kept_state_carries():
    """A trial that stops part-way keeps its last converged increment: the TMF and GRF reported
    are that state's, not the last converged trial's (which the displacement no longer shows)."""
    toy = _Toy()
    solver = NewtonSolver(toy.model, SolverOptions())
    first = find_tmf(toy, solver, target=10.0, rel_tol=0.01, tmf0=0.5, max_trials=1)
    g1 = first.history[0][1]
    toy.max_increments = 2  # the next trial (3 x 0.5 N, the clip) stops at half its load
    r = find_tmf(toy, solver, target=10.0, rel_tol=0.01, tmf0=1.5, max_trials=1)
    assert not r.converged
    reached = 0.5 + 0.5 * (1.5 - 0.5)
    assert np.isclose(r.tmf, reached, rtol=1e-9), r.tmf
    assert np.isclose(r.grf[2], toy.grf(solver.reactions())[2])
    assert g1 < r.grf[2] < 3 * g1
    assert f"TMF {reached:.1f} N" in r.message


def test_a_later_trial_starts_with_the_increment_the_last_one_ended_on():
    """Trial 2 starts with the load increment (in N of TMF) trial 1 ended on, not with its own
    step's initial fraction: the foot's stiffness does not reset between trials."""
    toy = _Toy(initial_increment=0.05)
    recs = []
    solver = NewtonSolver(toy.model, SolverOptions(), on_increment=recs.append)
    r = find_tmf(toy, solver, target=1.0, rel_tol=0.001, tmf0=1.0, max_trials=2)
    (t1, _), (t2, _) = r.history
    first = [x for x in recs if x.step == "tmf trial 1" and x.converged]
    second = [x for x in recs if x.step == "tmf trial 2"]
    carried = max(x.dt for x in first[-2:]) * t1  # N of TMF
    expected = float(np.clip(carried / abs(t2 - t1), 0.05, max(0.25, min(1.0, carried / abs(t2 - t1)))))
    assert expected > 0.05  # the test means something: trial 1 grew its increments
    assert np.isclose(second[0].dt, expected, rtol=1e-9), (second[0].dt, expected, carried, t1, t2)


def test_a_short_last_trial_is_one_increment():
    """A trial whose whole step is smaller than the increment the last one ended on is solved in
    one increment (the step's own maximum fraction would otherwise split it)."""
    toy = _Toy(initial_increment=0.05)
    recs = []
    solver = NewtonSolver(toy.model, SolverOptions(), on_increment=recs.append)
    r = find_tmf(toy, solver, target=1.0, rel_tol=1e-4, tmf0=1.0, max_trials=4)
    short = [k for k in range(2, len(r.history) + 1)
             if abs(r.history[k - 1][0] - r.history[k - 2][0]) < 0.05 * r.history[k - 2][0]]
    assert short  # the secant's last corrections are small steps
    for k in short:
        assert len([x for x in recs if x.step == f"tmf trial {k}"]) == 1
