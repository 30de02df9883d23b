"""`footfe run` with PARDISO's phases timed: how many symbolic analyses (phase 11), factorisations
(22) and solves (33) a run makes and what each costs, printed when the run ends. The figures
behind the README's "where an iteration's time goes" and session 13's LU settings.

    cp -r RUN/mesh RUN/config.yaml /tmp/r/      # re-use a run's mesh
    python benchmarks/bench_pardiso_phases.py run --resume /tmp/r --case baseline

Arguments are `footfe`'s own. Output, one line: per phase (calls, mean s, total s).
"""

from __future__ import annotations

import atexit
import collections
import sys
import time

import numpy as np


def main() -> None:
    import footfe.solver.linalg as linalg
    from footfe.cli import app

    if linalg._PyPardisoSolver is None:
        sys.exit("PARDISO (pypardiso) is not installed: nothing to time")
    spent = collections.defaultdict(list)
    call = linalg._PyPardisoSolver._call_pardiso

    def timed(self, A, b):
        t = time.perf_counter()
        out = call(self, A, b)
        spent[self.phase].append(time.perf_counter() - t)
        return out

    linalg._PyPardisoSolver._call_pardiso = timed
    names = {11: "analysis", 22: "factorisation", 33: "solve", -1: "release"}
    atexit.register(lambda: print("PARDISO phases: " + ", ".join(
        f"{names.get(k, k)} {len(v)} x {np.mean(v):.3f} s = {np.sum(v):.1f} s" for k, v in sorted(spent.items()))))
    sys.argv = ["footfe", *sys.argv[1:]]
    app()


if __name__ == "__main__":
    main()
