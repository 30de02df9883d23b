"""One push-off increment from a `footfe run` results folder's converged state, iteration by
iteration: the largest residual and its node, the contact points that changed status, the bones
Newton's correction moves most, and (``--fd-at K``) each contribution's tangent against a central
difference of its forces along iteration K's direction; ``--leak``: where the soft tissue passes
the ankle moment into the fixed leg, with the J of the tets there. The diagnostics behind the
README's "Why the push-off's increments take 10-18 iterations" and its mesh dependence.

    footfe run -o /tmp/run --case baseline
    python benchmarks/bench_increment.py /tmp/run --trial 1 --dtmf 300 --fd-at 10

The folder's mesh is reused. A fresh solver carries no friction history, so a 1 N increment
first settles the stick anchors at the state; ``--consistent`` forces the consistent friction tangent whatever the folder's config says.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path, help="a footfe run results folder")
    ap.add_argument("--case", default="baseline")
    ap.add_argument("--trial", type=int, default=None, help="start from this TMF trial's state (history/trial_NN.vtu; default: the final state)")
    ap.add_argument("--dtmf", type=float, default=300.0, help="the increment, N of TMF")
    ap.add_argument("--fd-at", type=int, default=None, help="check every tangent at this iteration of the increment")
    ap.add_argument("--consistent", action="store_true", help="the consistent (unsymmetric) friction tangent")
    ap.add_argument("--timing", action="store_true", help="first time one evaluation (forces and tangent) of each part at the state")
    ap.add_argument("--leak", action="store_true", help="first list where the soft tissue passes the ankle moment into the fixed leg")
    args = ap.parse_args()

    import meshio

    import footfe.model.build as build
    import footfe.solver.newton as newton
    from footfe.config import load_config
    from footfe.model.model import Incrementation
    from footfe.run import prepare_meshes, solver_options

    cfg = load_config(args.run / "config.yaml")
    foot, pad = prepare_meshes(cfg, args.run, print)
    if args.consistent:
        coulomb = build.Coulomb
        build.Coulomb = lambda mu, *a, **k: coulomb(mu, *a, **{**k, "tangent": "consistent"})
    fm = build.build_foot_model(foot, pad, cfg)
    scale = next(c.muscle_scale for c in cfg.loading.cases if c.name == args.case) or None
    cdir = args.run / args.case
    if args.trial is not None:
        u0 = np.asarray(meshio.read(cdir / "history" / f"trial_{args.trial:02d}.vtu").point_data["U"], float).ravel()
        tmf0 = float(json.loads((cdir / "summary.json").read_text())["tmf_history"][args.trial - 1]["tmf_N"])
    else:
        st = np.load(cdir / "state.npz")
        u0, tmf0 = st["u"], float(st["tmf"])
    opts = dataclasses.replace(solver_options(cfg), stabilize=None)
    log: list[str] = []  # per iteration of the increment being solved
    pending: list[str] = []  # this iteration's entries until its status check
    bones = fm.landmarks.bone_nodes

    def report(rec):
        if pending:  # the converged iteration's line search (no status check follows it)
            log.append(" ".join(pending))
            pending.clear()
        print(f"{rec.step}: {rec.iterations} iterations, {'converged' if rec.converged else 'cut back'} {rec.reason[:100]}")
        for k, (r, n) in enumerate(zip(rec.residuals, rec.residual_nodes)):
            print(f"  it {k + 1:2d}  |R|max {r:8.2e} N at node {n:5d} {np.round(fm.model.nodes[n], 1)}  {log[k] if k < len(log) else ''}")
        log.clear()

    solver = newton.NewtonSolver(fm.model, opts, contributions=fm.contributions(), u0=u0, on_increment=report)
    solver.f_prev = fm.loads(tmf0, scale).vector(fm.model.n_dof)
    system = solver.system
    # (name, evaluate(u, tangent) -> (f, K)) of every part of the system, for --fd-at and --timing
    parts = [("solids + trusses", lambda v, t: system.asm._assemble(v, t, False)[:2])]
    parts += [(getattr(getattr(c, "pair", None), "name", type(c).__name__), lambda v, t, c=c: c.evaluate(v, t)[:2])
              for c in system.contributions]
    for c in system.contributions:
        if hasattr(c, "pair") and hasattr(c, "status_changes"):
            def counted(closure_only=False, c=c, orig=c.status_changes):
                n = orig(closure_only)
                if n and not closure_only:
                    pending.append(f"{c.pair.name}:{n} ({orig(True)} opened or closed)")
                return n
            c.status_changes = counted
    hook = system.hook

    def logged_hook(name, *a):
        out = hook(name, *a)
        if name == "status_changes":
            log.append(" ".join(pending))
            pending.clear()
        return out
    system.hook = logged_hook

    def fd_check(u, d):
        eps = 1e-4 / max(float(np.abs(d).max()), 1e-30)
        for name, ev in parts:
            _, K = ev(u, True)
            if K is None:
                continue
            fd = (ev(u + eps * d, False)[0] - ev(u - eps * d, False)[0]) / (2 * eps)
            kd = K @ d
            err = np.linalg.norm((fd - kd).reshape(-1, 3), axis=1)
            n = int(np.argmax(err))
            print(f"    tangent {name:22s} max |K d| {np.abs(kd).max():9.3g}  max |fd - K d| {err[n]:9.3g} at node {n}")
            ev(u, True)  # the contribution's state back at u

    search, iteration = newton._line_search, [0]

    def traced_search(system_, u, delta, free, *a, **k):
        iteration[0] += 1
        if args.fd_at is not None and settle_iterations[0] is not None and iteration[0] == args.fd_at + settle_iterations[0]:
            d = np.zeros_like(u)
            d[free] = delta
            fd_check(u.copy(), d)
        out = search(system_, u, delta, free, *a, **k)
        step = np.zeros_like(u)
        step[free] = out[0] * delta
        d3 = step.reshape(-1, 3)
        moved = sorted(((np.linalg.norm(d3[v].mean(0)), b, d3[v].mean(0)) for b, v in bones.items()), key=lambda t: -t[0])[:3]
        pending.append(f"s={out[0]:.2g} " + " ".join(f"{b} {np.round(m * 1e3, 0)} um" for _, b, m in moved))
        return out
    newton._line_search = traced_search

    if args.leak:
        leak_hot_spots(fm, u0)
    if args.timing:
        system.hook("begin_increment", u0)
        spent = dict.fromkeys([name for name, _ in parts], 0.0)
        for _ in range(3):
            for name, ev in parts:
                t = time.perf_counter()
                ev(u0, True)
                spent[name] += (time.perf_counter() - t) / 3
        joints = sum(v for k, v in spent.items() if k not in ("solids + trusses", "FOOT_PAD", "CableSet"))
        print(f"one evaluation at the state (mean of 3): solids + trusses {spent['solids + trusses']:.3f} s, "
              f"pad {spent.get('FOOT_PAD', 0.0):.3f} s, the other contact pairs {joints:.3f} s, cables {spent.get('CableSet', 0.0):.3f} s")

    settle_iterations = [None]  # the settling increment's iterations, once done (--fd-at counts after them)
    one = Incrementation(1.0, 1.0, 1e-3, 1.0, 3)
    print(solver.run_step(dataclasses.replace(fm.step("settle the friction anchors", tmf0 + 1.0, scale), incrementation=one)).message)
    settle_iterations[0] = iteration[0]
    t0 = time.perf_counter()
    summ = solver.run_step(dataclasses.replace(fm.step(f"+{args.dtmf:g} N", tmf0 + 1.0 + args.dtmf, scale), incrementation=one))
    grf = fm.grf(solver.reactions())
    print(f"{summ.message}; {time.perf_counter() - t0:.1f} s; from TMF {tmf0:.1f} N: GRF {np.round(grf, 1)} N")


def leak_hot_spots(fm, u, top: int = 10) -> None:
    """The SOFT_TISSUE block's moment about the ankle axis on the fixed tibia and fibula nodes
    (results.load_path's "tibia_fibula" share of it), node by node, and the tets at the worst
    nodes with their volume ratio J: tissue crushed between two bones shows as J << 1."""
    from footfe.model.model import Model
    from footfe.solver.assembly import Assembler

    m, lm = fm.model, fm.landmarks
    x = m.nodes + u.reshape(-1, 3)
    leg = np.intersect1d(np.concatenate([lm.bone_nodes["tibia"], lm.bone_nodes["fibula"]]), fm.fixed_nodes)
    soft = next(b for b in m.solid_blocks if b.name == "SOFT_TISSUE")
    f = Assembler(Model(m.nodes, [soft], [], check_unreferenced=False)).assemble(u, tangent=False)[0].reshape(-1, 3)
    r = x[leg] - lm["ankle_centre"]
    mom = np.cross(r, f[leg]) @ lm.frame.lateral
    order = np.argsort(-np.abs(mom))
    print(f"soft tissue -> fixed leg: {mom.sum() / 1e3:.1f} N m over {len(leg)} nodes; the top {top} carry "
          f"{mom[order[:top]].sum() / mom.sum():.0%}")
    owner = np.full(m.n_nodes, "-", dtype=object)
    for b, v in lm.bone_nodes.items():
        owner[v] = b
    e = soft.elements
    def volume6(p):  # six times the tet's signed volume
        return np.linalg.det(p[1:] - p[0])

    for i in order[:3]:
        n = leg[i]
        print(f"  node {n}: {mom[i] / 1e3:.2f} N m, force {np.round(f[n], 1)} N")
        for t in np.flatnonzero((e == n).any(axis=1)):
            J = volume6(x[e[t]]) / volume6(m.nodes[e[t]])
            print(f"    tet {t}: J {J:.3f}, nodes on {list(owner[e[t]])}")


if __name__ == "__main__":
    main()
