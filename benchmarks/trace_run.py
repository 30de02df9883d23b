"""`footfe run` that prints every Newton iteration of every increment: the largest residual, its
node and position, ||R|| / ||F||, the line search's step and the max_correction scale. The trace
behind the README's standard-resolution figures (sessions 21-23).

    python benchmarks/trace_run.py run --resolution standard -o /tmp/std     # a fresh standard run
    python benchmarks/trace_run.py run --resume DIR                          # a copied mesh folder

Arguments are `footfe`'s own. Lines start with ``[trace]``; the run's own output is unchanged.
"""

from __future__ import annotations

import sys

import numpy as np


def _traced(init):
    def wrapped(self, model, options=None, contributions=None, u0=None, on_increment=None, **kw):
        def report(rec, inner=on_increment, x=model.nodes):
            print(f"[trace] inc {rec.increment} dt {rec.dt:.4g} conv {rec.converged} its {rec.iterations}", flush=True)
            for i, (r, nd, fr, ls, cs) in enumerate(zip(rec.residuals, rec.residual_nodes, rec.force_ratios,
                                                        rec.line_steps, rec.correction_scales)):
                p = x[nd] if nd >= 0 else (np.nan,) * 3
                print(f"[trace]   it {i + 1:2d} |R|max {r:9.3e} at {nd:6d} ({p[0]:6.1f},{p[1]:6.1f},{p[2]:6.1f})  "
                      f"ratio {fr:.2e} s {ls:.2f} cap {cs:.2f}", flush=True)
            if inner:
                inner(rec)

        init(self, model, options, contributions, u0, report, **kw)

    return wrapped


def main() -> None:
    import footfe.solver.newton as newton
    from footfe.cli import app

    newton.NewtonSolver.__init__ = _traced(newton.NewtonSolver.__init__)
    sys.argv = ["footfe", *sys.argv[1:]]
    app()


if __name__ == "__main__":
    main()
