"""Contact verification: patch test, Hertz, friction, elastic foundation, laws, search, bad input."""

import os

import numpy as np
import pytest

from footfe.contact import ContactPair, Coulomb, ElasticFoundation, Exponential, Hard, Interaction, Linear, RigidPlane, Tabular
from footfe.contact import verification as cv
from footfe.contact.nts import SLIP, STICK
from footfe.contact.search import project_points
from footfe.errors import ModelError
from footfe.model.model import Model, Step
from footfe.solver.newton import SolverOptions, solve
from footfe.verification import cases


def _assert_rows(rows):
    bad = [r for r in rows if not r.passed]
    assert not bad, cases.format_table(bad)


def test_contact_patch_test_uniform_pressure_within_1_percent():
    _assert_rows(cv.patch_case("SURFACE TO SURFACE", tol=0.01))


def test_node_to_surface_patch_error_is_reported_not_hidden():
    """Node-to-surface does not pass the patch test on non-matching meshes (known limitation of
    single-pass NTS): the nodal pressure varies by ~17 %, but the total force is exact."""
    rows = cv.patch_case("NODE TO SURFACE", tol=0.25)
    _assert_rows(rows)
    assert rows[1].footfe > 0.05


def test_hertz_cylinder_coarse_within_5_percent():
    _assert_rows(cv.hertz_case((40, 20), tol=0.05))


@pytest.mark.skipif(not os.environ.get("FOOTFE_SLOW"), reason="converged-mesh Hertz (~10 s); set FOOTFE_SLOW=1")
def test_hertz_cylinder_fine_within_5_percent():
    _assert_rows(cv.hertz_case((80, 40), tol=0.05, formulation="SURFACE TO SURFACE"))


def test_friction_block_stick_and_slip_boundary_within_2_percent():
    _assert_rows(cv.friction_cases(mu=0.3, tol=0.02))


def test_elastic_foundation_law_reproduced():
    _assert_rows(cv.foundation_case())
    _assert_rows(cv.foundation_closure_case())


def test_consistent_friction_tangent_converges_faster_than_symmetric():
    its = {}
    for tg in ("symmetric", "consistent"):
        m = cv.friction_block_model(0.0, push="displacement", tangent=tg)
        recs = []
        sol = solve(m, SolverOptions(), on_increment=recs.append)
        assert sol.converged
        its[tg] = sum(r.iterations for r in recs if r.step == "push")
    assert its["consistent"] < its["symmetric"] <= 3 * its["consistent"], its


@pytest.mark.parametrize("law,h,p", [
    (Linear(10.0), [-0.1, 0.0, 0.2], [0.0, 0.0, 2.0]),
    (Tabular((0.0, 1.0, 3.0), (-0.1, 0.0, 0.1)), [-0.2, -0.05, 0.05, 0.2], [0.0, 0.5, 2.0, 5.0]),
    (Exponential(0.1, 2.0), [-0.2, 0.0], [0.0, 2.0]),
    (ElasticFoundation(1.01), [-1.0, -0.5, 0.0], [0.0, 0.505, 1.01]),
])
def test_pressure_overclosure_laws(law, h, p):
    t_c = np.ones(len(h))
    got, dp = law.pressure(np.asarray(h, float), t_c)
    assert np.allclose(got, p)
    eps = 1e-7
    hh = np.asarray(h, float) + 0.013
    fd = (law.pressure(hh + eps, t_c)[0] - law.pressure(hh - eps, t_c)[0]) / (2 * eps)
    assert np.allclose(law.pressure(hh, t_c)[1], fd, rtol=1e-5, atol=1e-6)


def test_bad_laws_rejected_with_fix():
    with pytest.raises(ModelError, match="slope must be > 0"):
        Linear(-1.0)
    with pytest.raises(ModelError, match="first point must have pressure 0"):
        Tabular((1.0, 2.0), (0.0, 0.1))
    with pytest.raises(ModelError, match="mu must be >= 0"):
        Coulomb(-0.1)


def test_search_finds_closest_facet_without_all_pairs():
    rng = np.random.default_rng(0)
    g = np.linspace(0, 10, 41)
    X, Y = np.meshgrid(g, g, indexing="ij")
    nodes = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    idx = np.arange(X.size).reshape(41, 41)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    tris = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    pts = np.column_stack([rng.uniform(0.5, 9.5, (2000, 2)), rng.uniform(-0.3, 0.3, 2000)])
    pr = project_points(pts, nodes, tris, k=8)
    assert pr.found.all()
    assert np.allclose(pr.gap, pts[:, 2])
    xp = np.einsum("nj,nji->ni", pr.bary, nodes[tris[pr.tri]])
    assert np.allclose(xp[:, :2], pts[:, :2])
    # within a search radius: the points near the surface project as before, the rest find none
    far = np.column_stack([pts[:, :2], np.where(np.arange(len(pts)) % 3 == 0, 5.0, pts[:, 2])])
    prf = project_points(far, nodes, tris, k=8, radius=1.0, prefer=pr.tri)
    lost = np.arange(len(pts)) % 3 == 0
    assert (prf.tri[lost] == -1).all() and np.isinf(prf.gap[lost]).all() and not prf.bary[lost].any()
    assert (prf.tri[~lost] == pr.tri[~lost]).all() and np.allclose(prf.gap[~lost], pr.gap[~lost])


def test_frictionless_body_held_only_by_contact_is_rejected():
    m = cv.friction_block_model(0.3)
    pair = m.contact_pairs[0]
    frictionless = ContactPair(pair.name, pair.slave, pair.master, Interaction("I", Hard()))
    m2 = Model(m.nodes, m.solid_blocks, steps=m.steps, surfaces=m.surfaces, contact_pairs=[frictionless])
    with pytest.raises(ModelError, match="frictionless contact transmits only normal forces.*translation x"):
        solve(m2)


def test_unknown_surface_rejected():
    m = cv.friction_block_model(0.3)
    bad = ContactPair("p", "NOPE", RigidPlane(), Interaction())
    m2 = Model(m.nodes, m.solid_blocks, steps=m.steps, surfaces=m.surfaces, contact_pairs=[bad])
    with pytest.raises(ModelError, match="slave surface 'NOPE' is not defined"):
        solve(m2)


def test_initial_penetration_reported_and_adjust_removes_it():
    from footfe.contact import contributions_for

    m = cv.friction_block_model(0.3)
    shifted = m.nodes.copy()
    shifted[:, 2] -= 0.01  # whole block 0.01 mm into the plane
    pair = m.contact_pairs[0]
    m1 = Model(shifted, m.solid_blocks, steps=m.steps, surfaces=m.surfaces, contact_pairs=[pair])
    (c1,) = contributions_for(m1)
    assert any("penetrate the master initially (max 0.01 mm)" in s for s in c1.messages)
    adj = ContactPair(pair.name, pair.slave, pair.master, pair.interaction, adjust=0.02)
    m2 = Model(shifted, m.solid_blocks, steps=m.steps, surfaces=m.surfaces, contact_pairs=[adj])
    (c2,) = contributions_for(m2)
    assert any("ADJUST=0.02 moved 36" in s for s in c2.messages)
    sol = solve(m2)
    assert sol.converged
    base = m.node_sets["BASE"]
    assert np.abs(sol.u[base, 2]).max() < 1e-3  # strain-free: the block is not pushed out by 0.01 mm


def test_inp_round_trip_of_contact_keywords(tmp_path):
    from footfe.contact.ccx import block_on_plate
    from footfe.model.inp import read_inp, write_inp

    m = block_on_plate(mu=0.3, slide=0.3)
    write_inp(m, tmp_path / "a.inp")
    text = (tmp_path / "a.inp").read_text()
    assert "*CONTACT PAIR, INTERACTION=SI, TYPE=NODE TO SURFACE" in text and "*FRICTION\n0.3" in text
    m2 = read_inp(tmp_path / "a.inp")
    (p,) = m2.contact_pairs
    assert isinstance(p.interaction.normal, Linear) and p.interaction.normal.stiffness == 50.0
    assert p.interaction.friction.mu == 0.3
    assert len(m2.surfaces[p.slave].triangles) == len(m.surfaces["BLOCK_BOTTOM"].triangles)
    for kind, data, cls in [("TABULAR", "0, -0.1\n1, 0\n3, 0.1", Tabular), ("EXPONENTIAL", "0.1, 2.0", Exponential),
                            ("HARD", "", Hard), ("FOUNDATION", "1.01", ElasticFoundation)]:
        t2 = text.replace("*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=LINEAR\n50", f"*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE={kind}" + (f"\n{data}" if data else ""))
        (tmp_path / "b.inp").write_text(t2)
        assert isinstance(read_inp(tmp_path / "b.inp").contact_pairs[0].interaction.normal, cls)


def test_cli_solve_writes_contact_csv(tmp_path):
    from typer.testing import CliRunner

    from footfe.cli import app
    from footfe.contact.ccx import block_on_plate
    from footfe.model.inp import write_inp

    write_inp(block_on_plate(mu=0.3, slide=0.1), tmp_path / "c.inp")
    res = CliRunner().invoke(app, ["solve", str(tmp_path / "c.inp"), "-o", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    lines = (tmp_path / "out" / "contact.csv").read_text().splitlines()
    assert lines[0] == "pair,node,cpress,cshear1,cshear2,copen,cstatus"
    assert len(lines) == 1 + 36 and lines[1].endswith(("stick", "slip", "open"))
    import meshio

    assert "CPRESS" in meshio.read(tmp_path / "out" / "results.vtu").point_data


@pytest.mark.skipif(__import__("shutil").which("ccx") is None, reason="CalculiX (ccx) not installed")
def test_calculix_cross_check_softened_and_frictional(tmp_path):
    from footfe.contact.ccx import calculix_contact_cases

    _assert_rows(calculix_contact_cases(tmp_path))


def test_foundation_stop_slope_only_once_the_layer_is_squeezed_through():
    import numpy as np

    from footfe.contact.normal import ElasticFoundation

    law = ElasticFoundation(1.01, stop_stiffness=100.0)
    h = np.array([-2.0, -0.5, 0.0, 0.1])  # overclosure: gap 2 (open), inside the layer, layer gone, through
    p, dp = law.pressure(h, np.ones(4))
    assert np.allclose(p, [0.0, 0.505, 1.01, 1.01 * 1.1 + 10.0]) and np.allclose(dp, [0.0, 1.01, 1.01, 101.01])
    # central difference of the law
    e = 1e-7
    for x in (-0.5, 0.05):
        fd = (law.pressure(np.array([x + e]), np.ones(1))[0] - law.pressure(np.array([x - e]), np.ones(1))[0]) / (2 * e)
        assert abs(fd[0] - law.pressure(np.array([x]), np.ones(1))[1][0]) < 1e-6


def test_rounded_foundation_is_c1_and_exact_outside_the_rounding():
    import numpy as np

    from footfe.contact.normal import ElasticFoundation

    w, tc = 0.1, 1.2
    law = ElasticFoundation(1.01, stop_stiffness=100.0, smoothing=w)
    exact = ElasticFoundation(1.01, stop_stiffness=100.0)
    k = 1.01 / tc
    t = lambda x: np.full(len(x), tc)
    # outside the rounding bands the law is the exact one
    h = np.array([-tc - 0.2, -tc + 0.06, -0.3, -0.06, 0.06, 0.5])
    p, dp = law.pressure(h, t(h))
    pe, dpe = exact.pressure(h, t(h))
    assert np.allclose(p, pe, rtol=1e-12, atol=0) and np.allclose(dp, dpe, rtol=1e-12)
    # at the first touch (the initial gap) k w / 8 with half the slope; zero and flat at -w/2
    p0, dp0 = law.pressure(np.array([-tc, -tc - w / 2]), t([0, 0]))
    assert np.allclose(p0, [k * w / 8, 0.0]) and np.allclose(dp0, [k / 2, 0.0])
    # the slope is continuous and equals the central difference of the pressure everywhere
    xs = np.concatenate([np.linspace(-tc - 0.1, -tc + 0.1, 41), np.linspace(-0.1, 0.1, 41)])
    e = 1e-7
    fd = (law.pressure(xs + e, t(xs))[0] - law.pressure(xs - e, t(xs))[0]) / (2 * e)
    slope = law.pressure(xs, t(xs))[1]
    assert np.allclose(fd, slope, atol=1e-4)  # FD error at the band ends (C1 points): k e / (4 w)
    assert np.max(np.abs(np.diff(slope))) < 1.01 * (100.0 + k) * (xs[1] - xs[0]) / w
    # the stop may have its own, wider rounding: exact beyond it, C1 inside
    wide = ElasticFoundation(1.01, stop_stiffness=100.0, smoothing=w, stop_smoothing=0.5)
    p1, dp1 = wide.pressure(np.array([0.3, 0.0]), t([0, 0]))
    assert np.isclose(p1[0], exact.pressure(np.array([0.3]), t([0]))[0][0]) and np.isclose(dp1[1], k + 50.0)


@pytest.mark.parametrize("small_sliding", [True, False])
@pytest.mark.parametrize("law", ["foundation", "rounded", "hard"])
def test_contact_tangent_equals_central_difference_of_contact_forces(small_sliding, law):
    """The pair's tangent is the derivative of its forces (so Newton converges quadratically),
    checked along a random direction at a randomly perturbed, sheared and tilted state."""
    import dataclasses

    import numpy as np

    from footfe.contact import Hard, ContactPair, ElasticFoundation, Interaction
    from footfe.contact.nts import NodeToSurface
    from footfe.contact.verification import joint_model

    laws = {"foundation": ElasticFoundation(1.01, stop_stiffness=100.0),
            "rounded": ElasticFoundation(1.01, stop_stiffness=100.0, smoothing=0.1), "hard": Hard(stiffness=50.0)}
    m = joint_model(gap0=0.2, gap1=0.6, law=laws[law])
    pair = dataclasses.replace(m.contact_pairs[0], small_sliding=small_sliding)
    c = NodeToSurface(m, pair)
    rng = np.random.default_rng(3)
    up = m.nodes[:, 2] > 1.0 + 1e-9
    u = np.zeros((m.n_nodes, 3))
    # upper block pushed down into the layer (and past it for the hard law), slid and tilted
    u[up] = [0.03, -0.02, -0.45 if law != "hard" else -0.25]
    u[up, 2] += 0.05 * (m.nodes[up, 1] - 0.5)
    u = (u + rng.normal(scale=2e-3, size=u.shape)).ravel()
    c.begin_increment(u)
    f, K, _ = c.evaluate(u, True)
    assert np.abs(f).sum() > 1e-3  # in contact
    v = rng.normal(size=u.size)
    e = 1e-7
    fd = (c.evaluate(u + e * v, False)[0] - c.evaluate(u - e * v, False)[0]) / (2 * e)
    err = np.linalg.norm(K @ v - fd) / np.linalg.norm(fd)
    assert err <= 1e-5, err


def test_rounded_return_map_is_c1_and_its_derivatives_are_central_differences():
    """The rounded stick/slip law: the sharp law outside the band (L -+ w/2), at most w / 8 below
    it inside, continuous slopes across both band edges, and D = dtau/dg_T, dtau/dp equal to
    central differences (to 1e-7) in and out of the band."""
    from footfe.contact.friction import return_map

    mu, kt, p, rnd = 0.4, 20.0, 2.0, 0.3
    L, w = mu * p, rnd * mu * p
    rng = np.random.default_rng(0)
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    t = np.linspace(0.5 * L, 1.5 * L, 401)
    g = (t / kt)[:, None] * d[None]
    sharp = return_map(g, np.full(len(t), p), mu, kt)
    r = return_map(g, np.full(len(t), p), mu, kt, rounding=rnd)
    tm, ts = np.linalg.norm(r.tau, axis=1), np.linalg.norm(sharp.tau, axis=1)
    out = np.abs(t - L) > 0.5 * w + 1e-12
    assert np.allclose(tm[out], ts[out], rtol=1e-12) and np.all(ts - tm >= -1e-12)
    assert (ts - tm).max() == pytest.approx(w / 8, rel=1e-3)
    slope = np.gradient(tm, t)  # in the slip direction: 1 in stick, 0 in slip, no jump in between
    assert np.abs(np.diff(slope)).max() < 5 * (t[1] - t[0]) / w
    # derivatives at random points, a third in the band
    n = 30
    gs = rng.normal(size=(n, 3))
    mag = np.where(np.arange(n) % 3 == 0, L + w * (rng.random(n) - 0.5) * 0.9, L * (0.3 + 1.4 * rng.random(n)))
    gs *= (mag / kt / np.linalg.norm(gs, axis=1))[:, None]
    ps = np.full(n, p)
    r = return_map(gs, ps, mu, kt, rounding=rnd)
    assert (np.abs(np.linalg.norm(r.tau, axis=1) - mag) > 1e-9).sum() >= n // 3  # some rounded
    e = 1e-7
    for j in range(3):
        dg = np.zeros((n, 3))
        dg[:, j] = e
        fd = (return_map(gs + dg, ps, mu, kt, rnd).tau - return_map(gs - dg, ps, mu, kt, rnd).tau) / (2 * e)
        assert np.allclose(r.D[:, :, j], fd, atol=1e-6 * kt)
    fd = (return_map(gs, ps + e, mu, kt, rnd).tau - return_map(gs, ps - e, mu, kt, rnd).tau) / (2 * e)
    assert np.allclose(r.dtau_dp, fd, atol=1e-6)


def _anchored_frictional_joint(rounding=0.0, small_sliding=False, formulation="NODE TO SURFACE"):
    """The joint block pressed 0.25 mm together and its closed points anchored there, with
    consistent Coulomb friction: (model, contribution, upper block's nodes, that state)."""
    import dataclasses

    from footfe.contact.nts import NodeToSurface
    from footfe.contact.verification import joint_model

    m = joint_model(gap0=0.2, gap1=0.6, law=Hard(stiffness=50.0))
    inter = Interaction("F", Hard(stiffness=50.0), Coulomb(0.3, stick_slope=20.0, tangent="consistent", rounding=rounding))
    pair = dataclasses.replace(m.contact_pairs[0], interaction=inter, small_sliding=small_sliding, formulation=formulation)
    c = NodeToSurface(m, pair)
    up = m.nodes[:, 2] > 1.0 + 1e-9
    u0 = np.zeros((m.n_nodes, 3))
    u0[up, 2] = -0.25
    u0 = u0.ravel()
    c.begin_increment(u0)
    c.accept_increment(u0)  # closed points anchored here
    c.begin_increment(u0)
    return m, c, up, u0


@pytest.mark.parametrize("formulation,small_sliding", [("NODE TO SURFACE", False), ("NODE TO SURFACE", True),
                                                        ("SURFACE TO SURFACE", False)])
@pytest.mark.parametrize("slide,rounding", [(5e-4, 0.0), (5e-2, 0.0), (3e-2, 0.8)])  # sticking / slipping / rounded
def test_consistent_friction_tangent_equals_central_difference(formulation, small_sliding, slide, rounding):
    """With ``tangent='consistent'`` the frictional pair's tangent is the derivative of its forces,
    the tangent plane's rotation with a tilted, bent master included (without it: 4-8 % off)."""
    m, c, up, u0 = _anchored_frictional_joint(rounding, small_sliding, formulation)
    u = u0.reshape(-1, 3).copy()
    u[up] += [slide, -0.5 * slide, 0.0]
    lo = ~up
    X = m.nodes[lo]
    u[lo, 2] += (0.05 * (X[:, 0] - 0.5) + 0.02 * np.sin(3 * X[:, 1])) * X[:, 2]
    rng = np.random.default_rng(3)
    u = (u + rng.normal(scale=2e-3, size=u.shape)).ravel()
    f, K, sym = c.evaluate(u, True)
    status = c._last["status"]
    if rounding:  # some points on the rounded transition: traction below both the trial and mu p
        tau = np.linalg.norm(c._last["tau"], axis=1)
        L = 0.3 * c._last["p"]
        assert ((tau > (1 - rounding / 2) * L) & (tau < L * (1 - 1e-9)) & (status == STICK)).sum() > 0
    assert not sym and (rounding or (status == (STICK if slide < 1e-3 else SLIP)).sum() >= 0.8 * (status > 0).sum() > 0)
    v = rng.normal(size=u.size)
    e = 1e-7
    fd = (c.evaluate(u + e * v, False)[0] - c.evaluate(u - e * v, False)[0]) / (2 * e)
    err = np.linalg.norm(K @ v - fd) / np.linalg.norm(fd)
    assert err <= 1e-6, err


def test_friction_blocks_merged_onto_the_pressure_block_keep_the_tangent_exact():
    """A point anchored on the facet it is projected on has its friction blocks added to its
    pressure block (one element matrix instead of three); one anchored elsewhere keeps its own.
    With 2 of the 6 closed points slid onto another facet, the tangent is the central difference
    of the forces either way (measured 6.5e-10)."""
    m, c, up, u0 = _anchored_frictional_joint()
    u = u0.reshape(-1, 3).copy()
    u[up] += [5e-2, -2.5e-2, 0.0]
    u = u.ravel()
    f, K, sym = c.evaluate(u, True)
    ci = np.flatnonzero(c._last["closed"])
    moved = c._start_tri[ci] != c._last["proj"].tri[ci]
    assert moved.any() and not moved.all()  # both kinds of point
    v = np.random.default_rng(3).normal(size=u.size)
    e = 1e-7
    fd = (c.evaluate(u + e * v, False)[0] - c.evaluate(u - e * v, False)[0]) / (2 * e)
    err = np.linalg.norm(K @ v - fd) / np.linalg.norm(fd)
    assert err <= 1e-6, err


def test_a_search_at_the_state_just_searched_is_reused_and_gives_the_same_forces_and_tangent(monkeypatch):
    """The line search evaluates its accepted point again for the tangent: the finite-sliding
    search at an unchanged state is not repeated (one search, not two), and the forces and the
    tangent are those of a pair that searched afresh."""
    import dataclasses

    import footfe.contact.nts as nts
    from footfe.contact.verification import joint_model

    m = joint_model(gap0=0.2, gap1=0.6, law=Hard(stiffness=50.0))
    inter = Interaction("F", Hard(stiffness=50.0), Coulomb(0.3, stick_slope=20.0, tangent="consistent"))
    pair = dataclasses.replace(m.contact_pairs[0], interaction=inter, small_sliding=False, formulation="NODE TO SURFACE")
    a, b = nts.NodeToSurface(m, pair), nts.NodeToSurface(m, pair)
    u = np.zeros((m.n_nodes, 3))
    u[m.nodes[:, 2] > 1.0 + 1e-9] = [0.03, -0.01, -0.25]
    u = u.ravel()
    calls = []
    real = nts.project_points
    monkeypatch.setattr(nts, "project_points", lambda *x, **k: calls.append(1) or real(*x, **k))
    a.evaluate(u, False)
    fa, Ka, _ = a.evaluate(u, True)
    assert len(calls) == 1
    fb, Kb, _ = b.evaluate(u, True)
    assert len(calls) == 2
    assert np.array_equal(fa, fb) and abs(Ka.tocsr() - Kb.tocsr()).max() == 0.0
    a.evaluate(u + 1e-3, True)  # another state: searched
    assert len(calls) == 3


def _cylinder_joint(renew: bool):
    """A bone-like sector r 5..8 mm inside a shell r 8.5..11 mm (common axis z, gap 0.5 mm),
    elastic-foundation contact of its outer face (slave) on the shell's inner face (master)."""
    from footfe.contact.verification import face_triangles, two_blocks
    from footfe.materials.elastic import LinearElastic
    from footfe.model.model import Surface
    from footfe.verification.box import box_tets

    def sector(r0, r1, half_deg, cells):
        p, t = box_tets((1.0, 1.0, 1.0), cells)
        r, th = r0 + (r1 - r0) * p[:, 0], np.radians(half_deg) * (2 * p[:, 1] - 1)
        return np.column_stack([r * np.cos(th), r * np.sin(th), 2.0 * p[:, 2]]), t, p

    xi, ti, pi = sector(5.0, 8.0, 30.0, (3, 14, 2))
    xo, to, po = sector(8.5, 11.0, 50.0, (2, 21, 2))
    nodes, to = np.vstack([xi, xo]), to + len(xi)
    pp = np.vstack([pi, po])
    slave, master = face_triangles(pp, ti, 0, 1.0), face_triangles(pp, to, 0, 0.0)
    mat = LinearElastic(7300.0, 0.3)
    pair = ContactPair("joint", "S", "M", Interaction("CARTILAGE", ElasticFoundation(2.16)), small_sliding=True,
                       renew_each_increment=renew)
    return Model(nodes, two_blocks(("IN", ti, mat), ("OUT", to, mat)),
                 surfaces={"S": Surface("S", slave), "M": Surface("M", master)}, contact_pairs=[pair]), len(xi)


@pytest.mark.parametrize("renew", [False, True])
def test_small_sliding_joint_turned_on_a_cylinder_carries_no_moment_once_renewed(renew):
    """A frictionless contact on a cylinder transmits no moment about its axis (closed form: every
    normal passes through it). The inner body, pushed 0.2 mm into the layer, turns 6 deg in 1 deg
    increments. Held on their first facets, the slave points push along normals that no longer
    point at the axis: a moment ~ F r sin(6 deg); renewed at each increment's start, it is gone
    at the converged state and only one increment's turn (1 deg) is seen within an increment."""
    from footfe.contact.nts import NodeToSurface

    m, n_in = _cylinder_joint(renew)
    c = NodeToSurface(m, m.contact_pairs[0])
    X = m.nodes

    def motion(deg):
        a = np.radians(deg)
        R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
        u = np.zeros_like(X)
        u[:n_in] = X[:n_in] @ R.T - X[:n_in] + [0.2 * np.cos(a), 0.2 * np.sin(a), 0.0]
        return u.ravel()

    def moment(u):
        f = c.evaluate(u, False)[0].reshape(-1, 3)[:n_in]
        x = X[:n_in] + u.reshape(-1, 3)[:n_in]
        return float(np.cross(x, f)[:, 2].sum()), float(np.linalg.norm(f[:, :2].sum(0)))

    for k in range(1, 7):
        c.begin_increment(motion(k - 1))
        M_inc, F = moment(motion(k))
        c.accept_increment(motion(k))
    c.begin_increment(motion(6))
    M_conv, F = moment(motion(6))
    assert F > 10.0  # the layer is loaded: ~2.16 MPa x 0.2 / 0.5 over ~ 8 x 0.7 x 2 mm^2
    lag = F * 8.0 * np.sin(np.radians(6.0))
    if renew:
        # what is left is the facets' own scatter: |M| <= 0.9 N mm at 0..6 deg with fresh facets
        # (a line-of-action offset under 0.07 mm on 0.7 mm chords)
        assert abs(M_conv) < 0.1 * lag
        assert abs(M_inc) < 0.35 * lag
    else:
        assert abs(M_conv) == pytest.approx(lag, rel=0.3)


@pytest.mark.parametrize("renew", [False, True])
def test_small_sliding_points_overhanging_the_master_carry_nothing(renew):
    """A slave face (x 0.5..1.5 mm) half past its master (x 0..1 mm), 1 mm apart and closed by
    0.5 mm of a layer the law sees from each point's initial gap: the points over the master press
    with E_c / t_c x closure (closed form), those more than OVERHANG facets past its boundary edge
    press on nothing. Held on the edge facet, they would push against its extended plane."""
    from footfe.contact.nts import OVERHANG, NodeToSurface
    from footfe.contact.verification import face_triangles, two_blocks
    from footfe.materials.elastic import LinearElastic
    from footfe.model.model import Surface
    from footfe.verification.box import box_tets

    lo_n, lo_t = box_tets((1.0, 1.0, 1.0), (4, 4, 1))
    up_n, up_t = box_tets((1.0, 1.0, 1.0), (8, 4, 1), origin=(0.5, 0.0, 2.0))
    nodes, up_t = np.vstack([lo_n, up_n]), up_t + len(lo_n)
    master = face_triangles(nodes, lo_t, 2, 1.0)
    slave = face_triangles(nodes, up_t, 2, 2.0)
    mat = LinearElastic(7300.0, 0.3)
    law = ElasticFoundation(2.16)
    pair = ContactPair("joint", "S", "M", Interaction("CARTILAGE", law), small_sliding=True, renew_each_increment=renew)
    m = Model(nodes, two_blocks(("LO", lo_t, mat), ("UP", up_t, mat)),
              surfaces={"S": Surface("S", slave), "M": Surface("M", master)}, contact_pairs=[pair])
    c = NodeToSurface(m, pair)
    u = np.zeros_like(nodes)
    u[len(lo_n):, 2] = -0.5
    c.begin_increment(np.zeros(nodes.size))
    f = c.evaluate(u.ravel(), False)[0].reshape(-1, 3)
    s_nodes = np.unique(slave)
    x = nodes[s_nodes, 0]
    fz = -f[s_nodes, 2]  # the pair returns internal forces: the push on the slave is their negative
    assert np.all(fz[x > 1.0 + OVERHANG * 0.25 + 1e-9] == 0.0)
    inside = x < 1.0 - 1e-9
    assert np.all(fz[inside] > 0)
    # the layer's closed form over the nodes that press: E_c / t_c x closure x their tributary area,
    # the overlap (0.5 x 1 mm) plus the outer half of the column on the master's edge (x = 1 mm)
    p = law.modulus / 1.0 * 0.5
    assert fz.sum() == pytest.approx(p * (0.5 + 0.125 / 2) * 1.0, rel=1e-9)


def _edge_model():
    """A slave face (x 0.5..1.5 mm, nodes every 0.125 mm) over the edge x = 1 mm of its master
    (facets 0.25 mm wide), 1 mm apart, renewed each increment."""
    from footfe.contact.nts import NodeToSurface
    from footfe.contact.verification import face_triangles, two_blocks
    from footfe.materials.elastic import LinearElastic
    from footfe.model.model import Surface
    from footfe.verification.box import box_tets

    lo_n, lo_t = box_tets((1.0, 1.0, 1.0), (4, 4, 1))
    up_n, up_t = box_tets((1.0, 1.0, 1.0), (8, 4, 1), origin=(0.5, 0.0, 2.0))
    nodes, up_t = np.vstack([lo_n, up_n]), up_t + len(lo_n)
    mat = LinearElastic(7300.0, 0.3)
    pair = ContactPair("joint", "S", "M", Interaction("CARTILAGE", ElasticFoundation(2.16)), small_sliding=True,
                       renew_each_increment=True)
    m = Model(nodes, two_blocks(("LO", lo_t, mat), ("UP", up_t, mat)),
              surfaces={"S": Surface("S", face_triangles(nodes, up_t, 2, 2.0)), "M": Surface("M", face_triangles(nodes, lo_t, 2, 1.0))},
              contact_pairs=[pair])
    return m, NodeToSurface(m, pair), len(lo_n)


def test_a_retried_increment_starts_from_the_facets_of_the_last_converged_one():
    """An increment that did not converge is retried from the same converged state. With
    ``hold_on_retry`` (steps at an unchanged load) the retry does not repeat the renewal (one
    Newton could not follow would fail at every increment size) but takes up the facets and
    points off that the converged increment had; a loading increment's retry renews again."""
    m, c, n_lo = _edge_model()
    c.begin_increment(np.zeros(m.n_dof))
    c.accept_increment(np.zeros(m.n_dof))
    conv = (c.small[0].copy(), c.off.copy())
    u = np.zeros_like(m.nodes)
    u[n_lo:, 0] = 0.2  # the edge column 0.8 facets past: renewed off
    c.begin_increment(u.ravel())
    assert (c.off != conv[1]).any()  # the premise: the renewal changed something
    renewed = (c.small[0].copy(), c.off.copy())
    c.begin_increment(u.ravel())  # no accept_increment: a retry of a loading increment renews again
    assert np.array_equal(c.small[0], renewed[0]) and np.array_equal(c.off, renewed[1])
    c.hold_on_retry = True  # a step at the same load (the push-off's multiplier updates)
    c.begin_increment(u.ravel())
    assert np.array_equal(c.small[0], conv[0]) and np.array_equal(c.off, conv[1])
    c.accept_increment(u.ravel())
    c.begin_increment(u.ravel())  # after a converged increment the renewal happens again
    assert (c.off != conv[1]).any()


def test_an_increment_at_the_converged_load_and_state_keeps_its_facets():
    """``begin_increment(u, renew=False)`` (a step's last increment iterated on at the same load,
    footfe.solver.newton.NewtonSolver.run_step) keeps the facets and points off the converged
    increment had, so its residual is the converged one's; the next renewal is then as usual."""
    m, c, n_lo = _edge_model()
    c.begin_increment(np.zeros(m.n_dof))
    u = np.zeros_like(m.nodes)
    u[n_lo:, 0] = 0.2  # the edge column 0.8 facets past its facets of the unloaded state
    u[n_lo:, 2] = -0.5  # pressed into the layer
    u = u.ravel()
    f_conv = c.evaluate(u, False)[0]
    c.accept_increment(u)
    held = (c.small[0].copy(), c.off.copy())
    c.begin_increment(u, renew=False)
    assert np.array_equal(c.small[0], held[0]) and np.array_equal(c.off, held[1])
    assert np.array_equal(c.evaluate(u, False)[0], f_conv)
    c.accept_increment(u)
    c.begin_increment(u)  # renewed: the edge column is switched off, its force gone
    assert (c.off != held[1]).any()
    assert np.abs(c.evaluate(u, False)[0] - f_conv).max() > 0.01 * np.abs(f_conv).max()


def test_two_pass_contact_keeps_a_master_node_out_of_the_slave():
    """A fine master with one node raised 0.2 mm past bone-on-bone into a coarse slave facet:
    node-to-surface (the slave's four corner nodes, still at their 0.5 mm layer) feels nothing;
    the balanced two-pass pair pushes that node back with the foundation-plus-stop pressure on
    half its tributary area (closed form), in equilibrium, with a tangent equal to the central
    difference of its forces."""
    import dataclasses

    from footfe.contact.nts import NodeToSurface, TwoPass
    from footfe.contact.verification import joint_model

    law = ElasticFoundation(1.01, stop_stiffness=100.0)
    m = joint_model(gap0=0.5, gap1=0.5, law=law, cells_lo=(4, 4, 2), cells_up=(1, 1, 1))
    node = int(np.argmin(np.linalg.norm(m.nodes - [0.5, 0.5, 1.0], axis=1)))
    u = np.zeros((m.n_nodes, 3))
    u[node, 2] = 0.7
    u = u.ravel()
    one = NodeToSurface(m, m.contact_pairs[0])
    assert np.abs(one.evaluate(u, False)[0]).max() == 0.0
    two = TwoPass(m, dataclasses.replace(m.contact_pairs[0], two_pass=True))
    two.begin_increment(u)
    f, K, _ = two.evaluate(u, True)
    p = 1.01 / 0.5 * (0.5 + 0.2) + 100.0 * 0.2          # layer t_c = 0.5 mm, 0.2 mm past it
    # f is internal force (R = f_ext - f): +z on the raised node is the contact pushing it down
    assert f[3 * node + 2] == pytest.approx(p * 0.25 * 0.25 * 0.5, rel=1e-9)  # interior node: 1/16 mm^2, half of it
    assert abs(f.reshape(-1, 3).sum(axis=0)).max() < 1e-12 and np.abs(f).max() > 0
    two.accept_increment(u)
    assert len(two.state.nodes) == len(one.slave) + len(np.unique(m.surfaces["LO_TOP"].triangles))
    # the tangent, off the layer's kink (every node starts on it): the upper block 0.1 mm into the
    # layer, everything perturbed
    rng = np.random.default_rng(0)
    w = u.reshape(-1, 3).copy()
    w[m.nodes[:, 2] > 1.2, 2] -= 0.1
    w = (w + rng.normal(scale=2e-3, size=w.shape)).ravel()
    two.begin_increment(w)
    f, K, _ = two.evaluate(w, True)
    v = rng.normal(size=w.size)
    e = 1e-7
    fd = (two.evaluate(w + e * v, False)[0] - two.evaluate(w - e * v, False)[0]) / (2 * e)
    assert np.linalg.norm(K @ v - fd) <= 1e-5 * np.linalg.norm(fd)


def test_two_pass_joint_carries_the_load_once():
    """Balanced weighting: pressed by 0.3 N across a flat layer, the two passes together carry the
    load exactly once (each surface's nodes half), at the layer law's pressure."""
    import dataclasses

    from footfe.contact.verification import joint_model, solve_with_state

    m = joint_model(gap0=0.5, gap1=0.5, force=0.3, law=ElasticFoundation(1.01))
    m = Model(m.nodes, m.solid_blocks, steps=m.steps, surfaces=m.surfaces,
              contact_pairs=[dataclasses.replace(m.contact_pairs[0], two_pass=True)])
    sol, (st,) = solve_with_state(m, SolverOptions(residual_tol=1e-6, displacement_tol=1e-6))
    assert sol.converged
    assert st.total_normal == pytest.approx(0.3, rel=1e-6)
    up = np.isin(st.nodes, np.unique(m.surfaces["UP_BOTTOM"].triangles))
    assert (st.area[up] @ st.cpress[up]) == pytest.approx(0.15, rel=0.05) and (st.area[~up] @ st.cpress[~up]) == pytest.approx(0.15, rel=0.05)
    # rigid blocks on a uniform layer: p = E_c / t_c x closure = 0.3 N / 1 mm^2 everywhere
    assert np.allclose(st.cpress[st.cpress > 0], 0.3, rtol=0.02)


def test_joint_points_starting_behind_their_master_are_left_out():
    """A joint slave point that starts behind its master facet's plane is a projection artefact
    (bones do not start inside bones): the pair says so and never presses it; a hard (non-joint)
    pair still resolves its overclosure."""
    from footfe.contact.nts import NodeToSurface
    from footfe.contact.verification import joint_model

    m = joint_model(gap0=-0.2, gap1=1.0, law=ElasticFoundation(1.01, stop_stiffness=100.0))
    c = NodeToSurface(m, m.contact_pairs[0])
    assert any("lie behind their master facet's plane initially" in s and "left out" in s for s in c.messages), c.messages
    assert c.behind.any() and c.off[c.behind].all()
    u = np.zeros(m.n_dof)
    c.begin_increment(u)
    f = c.evaluate(u, False)[0].reshape(-1, 3)
    assert np.abs(f[c.slave[c.behind]]).max() == 0.0  # (nodes 0-0.05 mm apart press: t_min)
    hard = NodeToSurface(m, ContactPair("joint", "UP_BOTTOM", "LO_TOP", Interaction("H", Hard(stiffness=50.0))))
    assert not hard.behind.any() and np.abs(hard.evaluate(u, False)[0]).max() > 0


@pytest.mark.parametrize("rounding", [0.0, 0.1])
def test_augmented_bone_stop_meets_its_penetration_tolerance_at_the_same_load(rounding):
    """Two bone blocks pressed by 30 N through a 0.5 mm cartilage layer (1 mm^2): the layer carries
    E_c = 1.01 MPa at bone on bone, the 100 MPa/mm stop the rest. The plain penalty leaves the
    closed-form penetration (30 - 1.01) / (100 + 1.01) = 0.287 mm; the augmented stop (Uzawa
    multipliers) ends within its 0.01 mm tolerance with the same uniform 30 MPa and the load
    carried exactly once."""
    import dataclasses

    from footfe.contact.verification import joint_model, solve_with_state

    opts = SolverOptions(residual_tol=1e-6, displacement_tol=1e-6)
    law = ElasticFoundation(1.01, thickness=0.5, stop_stiffness=100.0, smoothing=rounding)
    out = {}
    for aug in (False, True):
        m = joint_model(gap0=0.5, gap1=0.5, force=30.0, law=dataclasses.replace(law, augmented=aug, penetration_tol=0.01))
        sol, (st,) = solve_with_state(m, opts)
        assert sol.converged
        out[aug] = st
        assert st.total_normal == pytest.approx(30.0, rel=1e-6)
        assert np.allclose(st.cpress[st.cpress > 0], 30.0, rtol=0.02)
    pen = {a: float(np.max(-out[a].copen[np.isfinite(out[a].copen)])) for a in out}
    if rounding == 0.0:
        assert pen[False] == pytest.approx((30.0 - 1.01) / 101.01, rel=0.02)
    else:
        assert pen[False] > 0.25
    assert 0.0 <= pen[True] <= 0.01 + 1e-9, pen


def test_an_update_refusing_a_converged_iterate_is_solved_in_the_next_iteration():
    """After an augmented-Lagrangian update refuses a converged iterate, the next iteration solves
    the updated problem's residual at that iterate: on the linear bone stop each update costs one
    iteration (the plain law's two before it, then 1e-10 N -> update -> 1e-12 N), none a step cut
    to s ~ 0 for the old problem's ~0 residual (before session 33: 5 iterations an update)."""
    import dataclasses

    from footfe.contact.verification import joint_model, solve_with_state

    law = ElasticFoundation(1.01, thickness=0.5, stop_stiffness=100.0, augmented=True, penetration_tol=0.01)
    m = joint_model(gap0=0.5, gap1=0.5, force=30.0, law=law)
    sol, (st,) = solve_with_state(m, SolverOptions(residual_tol=1e-6, displacement_tol=1e-6))
    assert sol.converged
    updated = [h for h in sol.history if h.converged and h.iterations > 3]
    assert len(updated) >= 5
    for h in updated:
        assert h.iterations == 4 and min(h.line_steps) == 1.0, (h.iterations, h.line_steps, h.residuals)
        assert h.residuals[1] < 1e-8 and h.residuals[2] > 1e-3 * h.residuals[0] and h.residuals[3] < 1e-9
    assert float(np.max(-st.copen[np.isfinite(st.copen)])) <= 0.01 + 1e-9


def test_the_force_criterion_may_take_an_iterate_an_update_will_refuse():
    """SolverOptions.force_norm_before_update: an iterate that an augmented-Lagrangian update will
    refuse is only the update's starting point, so the force criterion may take it from that
    iteration on. On the bone-stop block with a lagged spring (Newton converging linearly, about
    20x an iteration) and strict R_n / C_n, each updated increment made its update at iteration 5
    (2e-3 -> 1.7e-8 N first) and 10 iterations in all; with the force criterion (1e-3) from
    iteration 3 on, at iteration 3 and 9 in all. The states each ends on meet the strict criteria
    either way; the multipliers taken from the less converged iterates leave the last state 2.9e-6
    mm from the other's (the penetration tolerance is 0.01 mm)."""
    from footfe.contact import contributions_for
    from footfe.contact.verification import joint_model

    class Lagged:  # a spring whose stiffness Newton is not told
        def __init__(self, c, mask):
            self.c, self.mask = c, mask

        def evaluate(self, u, tangent):
            return self.c * self.mask * u, None, True

    law = ElasticFoundation(1.01, thickness=0.5, stop_stiffness=100.0, augmented=True, penetration_tol=0.01)
    runs = {}
    for after in (None, 2):
        m = joint_model(gap0=0.5, gap1=0.5, force=30.0, law=law)
        mask = np.zeros(m.n_dof)
        mask[3 * np.flatnonzero(m.nodes[:, 2] > 1.2) + 2] = 1.0
        recs = []
        sol = solve(m, SolverOptions(residual_tol=1e-6, displacement_tol=1e-6, force_norm_tol=1e-3,
                                     force_norm_before_update=after, max_iterations=40),
                    contributions=contributions_for(m) + [Lagged(0.1, mask)], on_increment=recs.append)
        assert sol.converged
        # an update shows as a residual that jumps after a fall
        updated = [(r, next(i for i in range(1, len(r.residuals)) if r.residuals[i] > 10 * r.residuals[i - 1]))
                   for r in recs if any(b > 10 * a for a, b in zip(r.residuals, r.residuals[1:]))]
        assert len(updated) >= 5
        assert all("force-norm" not in r.reason for r, _ in updated)  # each ends on the strict criteria
        runs[after] = (sol, [(r.iterations, i) for r, i in updated])
    (plain, n_plain), (early, n_early) = runs[None], runs[2]
    assert all(n == (10, 5) for n in n_plain), n_plain  # the update made at iteration 5 (its residual jumps at 6)
    assert all(n == (9, 3) for n in n_early), n_early
    assert np.abs(early.u - plain.u).max() <= 1e-3 * law.penetration_tol


def test_lagged_multipliers_are_updated_as_an_increment_is_accepted_and_the_next_absorbs_them():
    """NodeToSurface.lagged_augment: no iterate is refused (each increment converges on the plain
    iterations), and the multipliers become the stop's pressure as the increment is accepted,
    taken up as the next begins (the accepted state keeps those it is in equilibrium with). On
    the linear bone stop one Uzawa update is exact: pressed by 30 N in two increments with the
    lag on, the penetration left by the plain penalty (0.287 mm at 30 N) is gone after one more
    increment at the same load, within the solver's tolerance, and the pair carries the load once."""
    from dataclasses import replace

    from footfe.contact.verification import joint_model
    from footfe.model.model import Incrementation
    from footfe.solver.newton import NewtonSolver

    law = ElasticFoundation(1.01, thickness=0.5, stop_stiffness=100.0, augmented=False, penetration_tol=0.01)
    m = joint_model(gap0=0.5, gap1=0.5, force=30.0, law=law)
    recs = []
    solver = NewtonSolver(m, SolverOptions(residual_tol=1e-6, displacement_tol=1e-6), on_increment=recs.append)
    (c,) = solver.system.contributions
    c.lagged_augment = True
    assert solver.run_step(m.steps[0]).converged  # two increments, 15 N and 30 N
    pen = float(np.max(-c.state.copen[np.isfinite(c.state.copen)]))
    # each increment began from the last one's multipliers: under the plain penalty's penetration,
    # over the tolerance (the last increment's load change is the stop's penalty's alone)
    assert 0.01 < pen < 0.5 * (30.0 - 1.01) / 101.01
    closed = c.state.cpress > 0
    # the multiplier is the stop's share of the pressure: the layer, squeezed through, carries
    # E_c (t + h) / t of it
    h = -c.state.copen[closed]
    pending = c.history_state()["lam_pending"]
    assert np.allclose(pending[closed], c.state.cpress[closed] - 1.01 * (0.5 + h) / 0.5, rtol=1e-6)
    # the state the step ended on is still an equilibrium: its multipliers are the ones it
    # converged with, the update waits for an increment to absorb it (made at once, it left
    # 0.34 N of residual at a node here, against 5e-11 N)
    from footfe.solver.newton import _unique_bc

    free = np.setdiff1d(np.arange(m.n_dof), _unique_bc(m.steps[0])[0])

    def residual():
        return float(np.abs((solver.f_prev - solver.system(solver.u, tangent=False)[0])[free]).max())

    r_kept = residual()
    c.lam = pending
    r_updated = residual()
    c.lam = c.lam_conv.copy()
    assert r_kept <= 1e-6 and r_updated > 0.1, (r_kept, r_updated)
    again = replace(m.steps[0], name="again", incrementation=Incrementation(1.0, 1.0, 1.0, 1.0))
    assert solver.run_step(again).converged
    # one Uzawa step on this law leaves (E_c / t) / (k + E_c / t) = 2 % of the penetration (the
    # layer's pressure grows with it too): within the 0.01 mm tolerance
    pen1 = float(np.max(-c.state.copen[np.isfinite(c.state.copen)]))
    assert pen1 <= 1.2 * pen * (1.01 / 0.5) / (100.0 + 1.01 / 0.5) and pen1 <= 0.01
    assert c.state.total_normal == pytest.approx(30.0, rel=1e-6)
    assert all("augmented-Lagrangian" not in r.reason for r in recs)


def test_an_update_step_makes_its_update_as_it_begins_from_the_accepted_state():
    """NodeToSurface.update_at_begin: an increment begun from an accepted one at the same load
    (footfe.model.targeting's multiplier-update steps) makes the update that state asks for as it
    begins, so its first iteration already solves for it (else that iteration is a Newton step
    on the accepted state's ~0 residual, refused for the update at its check). The multipliers
    are the Uzawa update from the accepted state's pressures: on the bone stop the stop's share,
    the pressure less the layer's E_c (t + h) / t. A retry (the last increment begun did not
    converge) and the switch off leave them for the first check, as before. Solved, the 0.287 mm
    the plain stop left is within the 0.01 mm tolerance after one increment of 2 iterations."""
    from dataclasses import replace

    from footfe.contact.verification import joint_model
    from footfe.model.model import Incrementation
    from footfe.solver.newton import NewtonSolver

    law = ElasticFoundation(1.01, thickness=0.5, stop_stiffness=100.0, augmented=False, penetration_tol=0.01)
    m = joint_model(gap0=0.5, gap1=0.5, force=30.0, law=law)
    again = replace(m.steps[0], name="again", incrementation=Incrementation(1.0, 1.0, 1.0, 1.0))

    def pressed():
        recs = []
        solver = NewtonSolver(m, SolverOptions(residual_tol=1e-6, displacement_tol=1e-6), on_increment=recs.append)
        (c,) = solver.system.contributions
        assert solver.run_step(m.steps[0]).converged
        return solver, c, recs

    solver, c, _ = pressed()
    closed = c.state.cpress > 0
    h = -c.state.copen[closed]
    assert h.max() == pytest.approx((30.0 - 1.01) / (100.0 + 1.01), rel=0.02)  # the plain stop's
    stop_share = c.state.cpress[closed] - 1.01 * (0.5 + h) / 0.5
    c.augment = True
    c.begin_increment(solver.u)  # the switch off: nothing at the begin
    assert c._n_aug == 0 and np.array_equal(c.lam, c.lam_conv)
    c.update_at_begin, c._accepted = True, False  # a retry: nothing at its begin either
    c.begin_increment(solver.u)
    assert c._n_aug == 0 and np.array_equal(c.lam, c.lam_conv)
    solver, c, recs = pressed()
    c.augment = c.update_at_begin = True
    c.begin_increment(solver.u)
    assert c._n_aug == 1 and np.allclose(c.lam[closed], stop_share, rtol=1e-6) and np.all(c.lam[~closed] == 0)
    solver, c, recs = pressed()
    c.augment = c.update_at_begin = True
    n = len(recs)
    assert solver.run_step(again).converged
    (rec,) = recs[n:]
    assert rec.iterations <= 2 and rec.residuals[0] > 1e-3, (rec.iterations, rec.residuals)
    pen1 = float(np.max(-c.state.copen[np.isfinite(c.state.copen)]))
    assert pen1 <= 0.01 and c.state.total_normal == pytest.approx(30.0, rel=1e-6)


def test_augmented_stop_needs_a_stop():
    with pytest.raises(ModelError, match="stop_stiffness"):
        ElasticFoundation(1.01, augmented=True)


@pytest.mark.parametrize("law", [ElasticFoundation(1.01), ElasticFoundation(2.16, 0.8),
                                 ElasticFoundation(2.16, stop_stiffness=3000.0, smoothing=0.1, stop_smoothing=0.02,
                                                   augmented=True, penetration_tol=0.15)])
def test_foundation_law_survives_the_deck_round_trip(tmp_path, law):
    """The joint law's stop, roundings and augmentation are written to footfe's FOUNDATION data
    line and read back (a deck that dropped the bone stop would solve another model)."""
    from footfe.contact.verification import joint_model
    from footfe.model.inp import read_inp, write_inp

    write_inp(joint_model(law=law), tmp_path / "j.inp")
    assert read_inp(tmp_path / "j.inp").contact_pairs[0].interaction.normal == law


def test_two_pass_augmentation_switches_reach_both_passes():
    import dataclasses

    from footfe.contact.nts import TwoPass
    from footfe.contact.verification import joint_model

    m = joint_model(law=ElasticFoundation(1.01, stop_stiffness=100.0))
    two = TwoPass(m, dataclasses.replace(m.contact_pairs[0], two_pass=True))
    assert not two.augment and two.relaxation == 1.0
    two.augment, two.force_augment, two.relaxation, two.update_at_begin = True, True, 0.25, True
    assert all(c.augment and c.force_augment and c.relaxation == 0.25 and c.update_at_begin for c in two.passes)


def test_sliding_points_the_full_newton_step_turned_back_get_the_stick_tangent():
    """Within a line search, a point sliding at the shorter step that the full step turned back
    (stuck, or sliding the other way) takes stick's tangent -k_t I there: with every point turned
    back, the tangent is that of a pair whose friction cannot slip at all (mu = 1e6). Before the
    line search and after the iteration, each point's own (sliding) tangent."""
    import dataclasses

    from footfe.contact.nts import NodeToSurface
    from footfe.contact.verification import joint_model

    m = joint_model(gap0=0.2, gap1=0.6, law=Hard(stiffness=50.0))
    up = m.nodes[:, 2] > 1.0 + 1e-9
    u0 = np.zeros((m.n_nodes, 3))
    u0[up, 2] = -0.25
    u0 = u0.ravel()

    def pair_with(mu):
        inter = Interaction("F", Hard(stiffness=50.0), Coulomb(mu, stick_slope=20.0, rounding=0.2))
        c = NodeToSurface(m, dataclasses.replace(m.contact_pairs[0], interaction=inter))
        c.begin_increment(u0)
        c.accept_increment(u0)  # the closed points anchored here
        c.begin_increment(u0)
        return c

    def slid(dx):
        u = u0.reshape(-1, 3).copy()
        u[up] += [dx, 0.3 * dx, 0.0]
        return u.ravel()

    c, stuck = pair_with(0.3), pair_with(1e6)
    f_slide, K_slide, _ = c.evaluate(slid(0.5), True)
    K_slide = K_slide.toarray()
    assert (c._last["status"] == SLIP).sum() == (c._last["status"] > 0).sum() > 0  # mu p / k_t ~ 0.19 mm
    K_stick = stuck.evaluate(slid(0.5), True)[1].toarray()
    assert np.abs(K_slide - K_stick).max() > 0.1 * np.abs(K_stick).max()
    c.begin_line_search()
    c.evaluate(slid(-0.5), True)  # the full step: every point sliding the other way
    c.full_step_evaluated()
    f, K, _ = c.evaluate(slid(0.5), True)
    assert np.allclose(K.toarray(), K_stick, rtol=0, atol=1e-9 * np.abs(K_stick).max())
    assert np.array_equal(f, f_slide)  # the forces stay Coulomb's: only Newton's direction changes
    c.end_iteration()
    assert np.allclose(c.evaluate(slid(0.5), True)[1].toarray(), K_slide, rtol=0, atol=1e-12)
    # a full step that kept them sliding forward changes nothing
    c.begin_line_search()
    c.evaluate(slid(0.8), True)
    c.full_step_evaluated()
    assert np.allclose(c.evaluate(slid(0.5), True)[1].toarray(), K_slide, rtol=0, atol=1e-12)


def _friction_push(scale: float = 0.5):
    """The frictional block of cv.friction_block_model (mu 0.3, pressed, then pushed at 0.6 of its
    friction limit) and that push with its tangential load scaled by ``scale``: (model, press,
    scaled push, push, solver options)."""
    from dataclasses import replace

    from footfe.model.model import NodalLoads

    m = cv.friction_block_model(0.6, 0.3)
    press, push = m.steps
    vals = push.loads.values.copy()
    vals[len(press.loads.dofs):] *= scale
    part = replace(push, name=f"push x{scale:g}", loads=NodalLoads(push.loads.dofs, vals))
    return m, press, part, push, SolverOptions(residual_tol=1e-9, displacement_tol=1e-9, max_iterations=25)


def _solved(solver, *steps):
    """``solver`` after running ``steps`` in turn, each converged."""
    for st in steps:
        assert solver.run_step(st).converged
    return solver


def test_a_solver_resumed_with_the_saved_contact_history_goes_on_as_if_never_stopped():
    """A checkpoint (u, the load, NewtonSolver.contribution_history) taken half way through a
    frictional push lets a fresh solver finish the push exactly where an uninterrupted one ends:
    the block sticks at T = 0.6 mu N, its base displaced by the elastic slip tau / k_t. Resumed
    without the history the stick anchors restart at the half-pushed points with no shear, so the
    block slips another half of that (the failure a loaded push-off resume had: 441 N of residual)."""
    from footfe.solver.newton import NewtonSolver

    m, press, half, push, opt = _friction_push(0.5)
    ref = _solved(NewtonSolver(m, opt), press, half, push)
    first = _solved(NewtonSolver(m, opt), press, half)
    saved = first.saved_state()
    assert any(k.endswith(":anchor_bary") for k in saved) and any(k.endswith(":status") for k in saved)

    def resumed(history: bool):
        s = NewtonSolver(m, opt, u0=saved["u"])
        s.f_prev, s.last_step = first.f_prev.copy(), half
        if history:
            s.restore_contribution_history(saved)
        assert s.run_step(push).converged
        return s.u.reshape(-1, 3)

    base = m.node_sets["BASE"]
    u_ref = ref.u.reshape(-1, 3)[base, 0]
    slip = float(u_ref.mean())
    assert slip > 0
    assert np.abs(resumed(True)[base, 0] - u_ref).max() <= 1e-8 * slip
    # the premise: the history matters. Without it the base slips about half as far again (the
    # half push's elastic slip once more; measured 1.43 x, the nodes' shares of it not uniform)
    assert 1.3 <= float(resumed(False)[base, 0].mean()) / slip <= 1.6


def test_a_solver_gone_back_to_a_saved_state_goes_on_as_if_it_had_never_left():
    """NewtonSolver.saved_state / restore_state (the GRF search going back from an overshoot): a
    frictional block pushed half way, saved, pushed all the way (its base slipping, its anchors
    moved), then restored to the half-way state and pushed again ends where a solve that never
    left does, to 1e-8 of the slip; the restored state's internal forces are the saved ones."""
    from footfe.solver.newton import NewtonSolver

    m, press, half, push, opt = _friction_push(0.5)
    over = _friction_push(1.3)[2]
    ref = _solved(NewtonSolver(m, opt), press, half, push)
    s = _solved(NewtonSolver(m, opt), press, half)
    saved, f_half, f_int_half = s.saved_state(), s.f_prev.copy(), s.f_int.copy()
    assert s.run_step(over).converged
    base = m.node_sets["BASE"]
    slip = float(ref.u.reshape(-1, 3)[base, 0].mean())
    assert float(s.u.reshape(-1, 3)[base, 0].mean()) > 1.2 * slip  # the premise: it went somewhere else
    s.restore_state(saved, f_half)
    assert np.array_equal(s.u, saved["u"]) and np.allclose(s.f_int, f_int_half, rtol=0, atol=1e-9 * np.abs(f_int_half).max())
    assert s.run_step(push).converged
    assert np.abs(s.u.reshape(-1, 3)[base, 0] - ref.u.reshape(-1, 3)[base, 0]).max() <= 1e-8 * slip


def test_a_saved_contact_history_of_another_model_is_refused():
    from footfe.solver.newton import NewtonSolver

    big, small = cv.friction_block_model(0.6, 0.3), cv.friction_block_model(0.6, 0.3, cells=(4, 4, 2))
    saved = NewtonSolver(big, SolverOptions()).contribution_history()
    other = NewtonSolver(small, SolverOptions())
    with pytest.raises(ModelError, match="does not fit this model"):
        other.restore_contribution_history(saved)
    assert other.restore_contribution_history({"u": np.zeros(small.n_dof)}) is False  # an older checkpoint
    part = {k: v for k, v in saved.items() if not k.startswith("0:")}
    part["1:other:status"] = np.zeros(3)
    with pytest.raises(ModelError, match="no contact history"):
        other.restore_contribution_history(part)
