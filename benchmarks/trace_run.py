"""`footfe run` that prints every Newton iteration of every increment: the largest residual, its
node and position, ||R|| / ||F||, the line search's step and the max_correction scale. The trace
behind the README's standard-resolution figures (sessions 21-23).

    python benchmarks/trace_run.py run --resolution standard -o /tmp/std     # a fresh standard run
    python benchmarks/trace_run.py run --resume DIR                          # a copied mesh folder
    python benchmarks/trace_run.py --timers run --resume DIR                 # + where the time goes

Arguments are `footfe`'s own. Lines start with ``[trace]``; the run's own output is unchanged.
``--timers`` (first) adds, after every increment, a ``[time]`` line of cumulative wall seconds and
calls: the linear solves (``linsolve``; of which PARDISO's single- and double-precision factorise +
solve, ``pardiso-s`` / ``pardiso-d``, and the conjugate gradients, ``cg``), the solves on a
factorisation kept (``resolve``: a controlled step's load pattern; its CG counts in ``cg`` too), the tangent assemblies
inside the line search and outside it (``ls-system-K``, ``system-K``; of which the solids,
``asm-K``, the foot-pad contact, ``contact-FOOT_PAD-K``, and the articular pairs together,
``contact-joints-K``), the residual-only ones (``-f``) and the free-free block's extraction
(``K_ff``); once the solve ends, a ``[time] results`` line for each part of writing the results.
"""

from __future__ import annotations

import collections
import functools
import sys
import time

import numpy as np


def _traced(init):
    def wrapped(self, model, options=None, contributions=None, u0=None, on_increment=None, **kw):
        def report(rec, inner=on_increment, x=model.nodes):
            print(f"[trace] inc {rec.increment} dt {rec.dt:.4g} conv {rec.converged} its {rec.iterations}", flush=True)
            for i, (r, nd, fr, ls, cs, cn) in enumerate(zip(rec.residuals, rec.residual_nodes, rec.force_ratios,
                                                            rec.line_steps, rec.correction_scales, rec.correction_nodes)):
                p = x[nd] if nd >= 0 else (np.nan,) * 3
                q = x[cn] if cn >= 0 else (np.nan,) * 3
                print(f"[trace]   it {i + 1:2d} |R|max {r:9.3e} at {nd:6d} ({p[0]:6.1f},{p[1]:6.1f},{p[2]:6.1f})  "
                      f"ratio {fr:.2e} s {ls:.2f} cap {cs:.2f} |du|max at {cn:6d} ({q[0]:6.1f},{q[1]:6.1f},{q[2]:6.1f})",
                      flush=True)
            if inner:
                inner(rec)

        init(self, model, options, contributions, u0, report, **kw)

    return wrapped


def _install_timers() -> None:
    """Wraps the solver's stages with cumulative wall-clock counters, printed after each increment."""
    import footfe.contact.nts as nts
    import footfe.solver.assembly as assembly
    import footfe.solver.linalg as linalg
    import footfe.solver.newton as newton

    seconds, calls = collections.defaultdict(float), collections.Counter()
    where = [""]  # "ls-" while the line search runs

    def timed(fn, key):
        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            t = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                k = key(*args, **kwargs)
                seconds[k] += time.perf_counter() - t
                calls[k] += 1
        return wrapper

    def kind(tangent):
        return "K" if tangent else "f"

    linalg.LinearSolver.solve = timed(linalg.LinearSolver.solve, lambda *a, **k: "linsolve")
    linalg.LinearSolver.resolve = timed(linalg.LinearSolver.resolve, lambda *a, **k: "resolve")
    linalg._Pardiso.__call__ = timed(linalg._Pardiso.__call__, lambda self, *a, **k: "pardiso-" + ("s" if self.single else "d"))
    linalg.preconditioned_cg = timed(linalg.preconditioned_cg, lambda *a, **k: "cg")
    assembly.Assembler.assemble = timed(assembly.Assembler.assemble, lambda self, u, tangent=True, **k: f"asm-{kind(tangent)}")
    newton._System.__call__ = timed(newton._System.__call__, lambda self, u, tangent=True: f"{where[0]}system-{kind(tangent)}")
    newton._Partition.K_ff = timed(newton._Partition.K_ff, lambda *a, **k: "K_ff")
    nts.NodeToSurface.evaluate = timed(nts.NodeToSurface.evaluate,
                                       lambda self, u, tangent=True: f"contact-{self.pair.name}-{kind(tangent)}")
    line_search = newton._line_search

    def searched(*args, **kwargs):
        where[0] = "ls-"
        try:
            return line_search(*args, **kwargs)
        finally:
            where[0] = ""

    newton._line_search = searched
    increment, t0 = newton._increment, time.perf_counter()

    def reported(*args, **kwargs):
        out = increment(*args, **kwargs)
        joints = [k for k in seconds if k.startswith("contact-") and "FOOT_PAD" not in k]
        shown = {k: (seconds[k], calls[k]) for k in sorted(seconds) if k not in joints}
        for tail in ("K", "f"):  # the articular pairs summed, the pad on its own
            ks = [k for k in joints if k.endswith(tail)]
            if ks:
                shown[f"contact-joints-{tail}"] = (sum(seconds[k] for k in ks), sum(calls[k] for k in ks))
        print(f"[time] wall {time.perf_counter() - t0:.1f} " + " ".join(f"{k} {s:.1f}/{n}" for k, (s, n) in shown.items()),
              flush=True)
        return out

    newton._increment = reported

    # the results stage, once the solve has ended: one [time] line per part (run() imports the
    # writers of footfe.results when it is called, so their modules' attributes are the ones to wrap)
    import footfe.results.contact as contact
    import footfe.results.fields as fields
    import footfe.run as run

    def post(module, name):
        fn = getattr(module, name)

        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            t = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                print(f"[time] results {name} {time.perf_counter() - t:.1f} s", flush=True)
        setattr(module, name, wrapper)

    for name in ("case_summary", "write_plantar_outputs", "write_history", "write_case_tables"):
        post(run, name)
    post(fields, "write_results")
    post(contact, "write_contact_results")


def main() -> None:
    import footfe.solver.newton as newton
    from footfe.cli import app

    if sys.argv[1:2] == ["--timers"]:
        del sys.argv[1]
        _install_timers()
    newton.NewtonSolver.__init__ = _traced(newton.NewtonSolver.__init__)
    sys.argv = ["footfe", *sys.argv[1:]]
    app()


if __name__ == "__main__":
    main()
