"""Linear solve of 3-D linear-tet elasticity tangents, each backend footfe offers.

    python benchmarks/bench_linear.py [--cells 16 24 32] [--superlu-max-dof 40000]

Box with the face z = 0 clamped, K assembled by footfe at u = 0 (St Venant-Kirchhoff = Hooke at
small strain), nu = 0.3 and 0.475. Times: factorisation + solve (symbolic analysis included on the
first call, and a refactorisation with the analysis reused, as in Newton). PARDISO runs in both
precisions: 'pardiso' in double, 'mixed' its single-precision LDL^T refined in double (footfe's
default, footfe.solver.linalg.LinearSolver).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    from footfe.materials.elastic import LinearElastic
    from footfe.model.model import Model, SolidBlock
    from footfe.solver.assembly import Assembler
    from footfe.solver.linalg import LinearSolver, available_backends
    from footfe.verification.box import box_tets, faces

    ap = argparse.ArgumentParser()
    ap.add_argument("--cells", type=int, nargs="*", default=[16, 24, 32])
    ap.add_argument("--superlu-max-dof", type=int, default=40_000)
    a = ap.parse_args()
    print(f"backends available: {available_backends()}")
    print(f"{'DOF':>8s} {'nu':>6s} {'backend':>9s} {'first s':>8s} {'refactor s':>10s} {'rel.res':>9s}")
    for n in a.cells:
        nodes, tets = box_tets((1.0, 1.0, 1.0), (n, n, n))
        fixed = faces(nodes, 2, 0.0)
        mask = np.ones(3 * len(nodes), bool)
        mask[(3 * fixed[:, None] + np.arange(3)).ravel()] = False
        for nu in (0.3, 0.475):
            model = Model(nodes, [SolidBlock("box", tets, LinearElastic(1000.0, nu))])
            _, K, _ = Assembler(model).assemble(np.zeros(model.n_dof))
            Kff = K[mask][:, mask].tocsc()
            b = np.ones(Kff.shape[0])
            runs = [(b, "double") for b in available_backends()]
            if "pardiso" in available_backends():
                runs.insert(1, ("pardiso", "mixed"))
            for backend, precision in runs:
                if backend == "superlu" and Kff.shape[0] > a.superlu_max_dof:
                    continue
                ls = LinearSolver(backend, precision)
                t0 = time.perf_counter()
                x = ls.solve(Kff, b)
                t1 = time.perf_counter() - t0
                t0 = time.perf_counter()
                x = ls.solve(Kff, b)
                t2 = time.perf_counter() - t0
                res = np.linalg.norm(Kff @ x - b) / np.linalg.norm(b)
                name = "mixed" if precision == "mixed" else backend
                print(f"{Kff.shape[0]:8d} {nu:6.3f} {name:>9s} {t1:8.2f} {t2:10.2f} {res:9.1e}")


if __name__ == "__main__":
    main()
