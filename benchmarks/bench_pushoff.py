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
    ap.add_argument("--increment", type=float, default=0.1, help="first increment, fraction of each level's step")
    ap.add_argument("--levels", type=int, default=1, help="load levels (steps) up to --tmf, GRF printed after each")
    ap.add_argument("--case", default="baseline", help="a case of the config (its muscle_scale), e.g. toe_flexors_off")
    args = ap.parse_args()

    from footfe.config import Config, load_config
    from footfe.model.build import build_foot_model
    from footfe.model.model import Incrementation
    from footfe.results.load_path import ankle_moment_split
    from footfe.results.motion import joint_motion
    from footfe.run import prepare_meshes, solver_options
    from footfe.solver.newton import NewtonSolver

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
              f"{'ok ' if r.converged else 'cut'}  |R|max: {res}  {r.reason}", flush=True)

    cases = {c.name: c for c in cfg.loading.cases}
    if args.case not in cases:
        raise SystemExit(f"--case {args.case!r}: the config's cases are {sorted(cases)}")
    scale = cases[args.case].muscle_scale or None
    solver = NewtonSolver(fm.model, solver_options(cfg), contributions=fm.contributions(), on_increment=report)
    # the load in --levels steps, each ramped from the last: GRF / TMF along the way shows whether
    # the ground's share grows with load (stiffening plantar tissue) or stays where it starts
    tmf, summ, iters, incs = 0.0, None, 0, 0
    for k in range(1, args.levels + 1):
        level = args.tmf * k / args.levels
        step = dataclasses.replace(fm.step(f"push-off {k}", level, scale),
                                   incrementation=Incrementation(args.increment, 1.0, 1e-3, 0.5, 100))
        summ = solver.run_step(step)
        iters, incs = iters + summ.iterations, incs + summ.increments
        tmf = tmf + (level - tmf) * summ.time_reached
        grf = fm.grf(solver.reactions())
        print(f"== TMF {tmf:.0f} N: GRF vertical {grf[2]:.1f} N (GRF / TMF {grf[2] / max(tmf, 1e-9):.3f}), "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
        np.savez(args.out / "state.npz", u=solver.u, tmf=tmf)  # the last converged level, for diagnostics
        if not summ.converged:
            break
    wall = time.perf_counter() - t0
    print(f"\n{summ.message}\nwall {wall:.0f} s, {incs} increments, {iters} iterations "
          f"({wall / max(iters, 1):.1f} s each)")
    print(f"reached TMF {tmf:.0f} N: GRF vertical {grf[2]:.1f} N, AP {grf @ fm.landmarks.frame.anterior:.1f} N "
          f"(GRF / TMF {grf[2] / max(tmf, 1e-9):.3f}; thesis 623.1 / 2382 = 0.262)")
    # where the vertical GRF lands (the regions of results.plantar)
    from footfe.results.contact import contact_states
    from footfe.results.plantar import region_masks, regional_metrics

    pad = {s.pair: s for s in contact_states(fm.model)}.get("FOOT_PAD")
    if pad is not None:
        reg = regional_metrics(pad, region_masks(fm.model.nodes, pad.nodes, fm.landmarks, u=solver.u), fm.landmarks.frame)
        total = sum(r["force_N"] for r in reg.values())
        print("plantar force by region (N, % of the regions' sum; peak kPa): " + ", ".join(
            f"{k} {r['force_N']:.1f} ({100 * r['force_N'] / max(total, 1e-9):.0f} %; {r['peak_pressure_kPa']:.0f})"
            for k, r in reg.items() if r["force_N"] > 0.05))
    sp = ankle_moment_split(fm, solver.u, tmf, scale)
    print(f"muscle moment about the ankle: {sp['muscles_Nmm'] / 1e3:.2f} N m (closure {sp['closure']:.1e}); carried by")
    for name, d in sorted(sp["parts"].items(), key=lambda kv: -sum(kv[1].values())):
        tot = sum(d.values())
        print(f"  {name:28s} {tot / 1e3:7.2f} N m  {100 * tot / sp['muscles_Nmm']:5.1f} %   "
              + ", ".join(f"{k} {v / 1e3:.2f}" for k, v in d.items() if abs(v) > 1.0))
    g = sp["ground"]
    print(f"the ground's {(g['vertical_Nmm'] + g['horizontal_Nmm']) / 1e3:.2f} N m: vertical GRF {g['vertical_N']:.1f} N at "
          f"{g['lever_mm']:.1f} mm in front of the ankle {g['vertical_Nmm'] / 1e3:.2f} N m, shear "
          f"{np.linalg.norm(g['horizontal_N']):.1f} N {g['horizontal_Nmm'] / 1e3:.2f} N m")
    print(f"GRF / TMF bound (the whole muscle moment, {sp['muscles_Nmm'] / max(tmf, 1e-9):.1f} mm per N of TMF, into "
          f"vertical GRF at that lever): {sp['grf_per_tmf_bound']:.3f}")
    # how the foot gives: each column bone's rotation on its proximal neighbour and how far it moved
    # (the forefoot sliding back while every joint closes is column compression, not arch bending)
    column = ["talus", "calcaneus", "navicular", "cuboid", "medial_cuneiform", "metatarsal1", "metatarsal2",
              "metatarsal4", "proximal_phalanx2"]
    jm = joint_motion(fm.model.nodes, solver.u, fm.landmarks.bone_nodes, fm.landmarks.frame)
    print("bone                 dorsiflexion on its proximal neighbour (deg)   moved (mm: anterior, superior)")
    for b in column:
        d = jm[b]
        rel = (d["relative"] or d)["rotation_deg"]["dorsiflexion"]
        print(f"  {b:22s} {rel:6.2f} on {str(d['proximal'] or '-'):12s}  {d['translation_mm']['anterior']:6.2f} "
              f"{d['translation_mm']['superior']:6.2f}")
    x = fm.model.nodes + solver.u.reshape(-1, 3)
    fascia = [b for b in fm.model.truss_blocks if b.name.startswith("FASCIA")]
    strain = [float(np.linalg.norm(np.diff(x[b.elements[0]], axis=0)) / np.linalg.norm(np.diff(fm.model.nodes[b.elements[0]], axis=0)) - 1)
              for b in fascia]
    print("plantar fascia band strains (%): " + " ".join(f"{100 * e:.2f}" for e in strain))
    # bone on bone: slave points past the master surface, i.e. through the whole cartilage layer
    from footfe.results.contact import contact_totals

    deep = [(t["pair"], t["max_penetration_mm"], t["max_cpress_MPa"]) for t in contact_totals(fm.model)
            if t["pair"] != "FOOT_PAD" and t["max_penetration_mm"] > 0.05]
    print("joints squeezed through their layer (max penetration mm, max CPRESS MPa): "
          + (", ".join(f"{n} {d:.2f} ({p:.0f})" for n, d, p in sorted(deep, key=lambda r: -r[1])) or "none"))


if __name__ == "__main__":
    main()
