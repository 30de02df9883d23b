"""Push-off model at a fixed total muscle force: Newton per increment, GRF, and where the muscles'
ankle moment goes (results.load_path). The diagnostic behind the README's push-off status.

    python benchmarks/bench_pushoff.py --tmf 2382 --out /tmp/pushoff   # coarse phantom, meshed once

The mesh is cached in OUT/mesh (as `footfe run` does), so a rerun measures only the solve.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import yaml


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tmf", type=float, default=2382.0, help="total muscle force, N")
    ap.add_argument("--out", type=Path, default=Path("bench-pushoff"))
    ap.add_argument("--config", type=Path, default=None, help="case file (defaults: the thesis model, coarse)")
    ap.add_argument("--increment", type=float, default=0.1, help="first increment, fraction of the load")
    args = ap.parse_args()

    from footfe.config import Config, load_config
    from footfe.model.build import build_foot_model
    from footfe.model.model import Incrementation
    from footfe.results.load_path import ankle_moment_split
    from footfe.run import prepare_meshes
    from footfe.solver.newton import NewtonSolver, SolverOptions

    cfg = load_config(args.config) if args.config else Config()
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "config.yaml").write_text(yaml.safe_dump(json.loads(cfg.model_dump_json()), sort_keys=False))
    foot, pad = prepare_meshes(cfg, args.out, print)
    fm = build_foot_model(foot, pad, cfg)
    print(f"model: {fm.model.n_nodes} nodes ({3 * fm.model.n_nodes} DOF), {fm.info['tets']}")
    t0 = time.perf_counter()

    def report(r):
        res = " ".join(f"{x:.2g}" for x in r.residuals)
        print(f"{time.perf_counter() - t0:6.0f} s  load {r.time:.3f} (dt {r.dt:.3g})  {r.iterations:2d} it  "
              f"{'ok ' if r.converged else 'cut'}  |R|max: {res}  {r.reason[:100]}", flush=True)

    opts = SolverOptions(residual_tol=cfg.solver.residual_tol, displacement_tol=cfg.solver.displacement_tol,
                         max_iterations=cfg.solver.max_iterations, divergence_checks=cfg.solver.divergence_checks,
                         easy_iterations=cfg.solver.easy_iterations)
    solver = NewtonSolver(fm.model, opts, on_increment=report)
    step = dataclasses.replace(fm.step("push-off", args.tmf),
                               incrementation=Incrementation(args.increment, 1.0, 1e-3, 0.5, 100))
    summ = solver.run_step(step)
    wall = time.perf_counter() - t0
    tmf = args.tmf * summ.time_reached
    grf = fm.grf(solver.reactions())
    print(f"\n{summ.message}\nwall {wall:.0f} s, {summ.increments} increments, {summ.iterations} iterations "
          f"({wall / max(summ.iterations, 1):.1f} s each)")
    print(f"reached TMF {tmf:.0f} N: GRF vertical {grf[2]:.1f} N, AP {grf @ fm.landmarks.frame.anterior:.1f} N "
          f"(GRF / TMF {grf[2] / max(tmf, 1e-9):.3f}; thesis 623.1 / 2382 = 0.262)")
    sp = ankle_moment_split(fm, solver.u, tmf)
    print(f"muscle moment about the ankle: {sp['muscles_Nmm'] / 1e3:.2f} N m (closure {sp['closure']:.1e}); carried by")
    for name, d in sorted(sp["parts"].items(), key=lambda kv: -sum(kv[1].values())):
        tot = sum(d.values())
        print(f"  {name:28s} {tot / 1e3:7.2f} N m  {100 * tot / sp['muscles_Nmm']:5.1f} %   "
              + ", ".join(f"{k} {v / 1e3:.2f}" for k, v in d.items() if abs(v) > 1.0))
    np.savez(args.out / "state.npz", u=solver.u, tmf=tmf)


if __name__ == "__main__":
    main()
