"""Benchmark: an Ogden block (plantar tissue) pressed with friction onto a hyperfoam (Plastazote)
pad, footfe vs CalculiX 2.20 on the identical deck, in one run.

    python benchmarks/bench_contact.py [--scale 1.0] [--no-ccx] [--press 1.5] [--slide 0.5] [--small-sliding]
                                       [--technique "full newton" | quasi-newton]

scale 1.0 gives 37,824 C3D4 tets (block 20 x 20 x 10 mm in 20 x 20 x 10 cells, pad 40 x 40 x 6.8 mm
in 24 x 24 x 4 cells), scale 1.3 48,168. Node-to-surface LINEAR contact, mu = 0.5,
stick slope = footfe's automatic one (written to the deck). With finite sliding CalculiX stops on
the hyperfoam pad (the block's corner node's correction cycles between two master facets while the
residual is 1e-5 N, and its cutbacks only shrink the increment it compares against); with
``--small-sliding`` (master facets found once, valid while the slide stays under a pad cell) it
finishes. Prints wall time, increments and Newton iterations of both, and the total normal /
tangential contact forces.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from footfe.contact import ContactPair, Coulomb, Interaction, Linear
from footfe.contact.verification import face_triangles, two_blocks
from footfe.materials.elastic import LinearElastic
from footfe.materials.hyperfoam import plastazote
from footfe.materials.ogden import plantar_tissue
from footfe.model.inp import write_inp
from footfe.model.model import Boundary, Incrementation, Model, Step, Surface
from footfe.solver.newton import SolverOptions, solve
from footfe.verification.box import box_tets, faces
from footfe.verification.calculix import ccx_path, read_dat


def build(scale: float = 1.0, press: float = 1.5, slide: float = 0.5, mu: float = 0.5, k: float = 1.0,
          pad: str = "hyperfoam", small_sliding: bool = False) -> Model:
    c = lambda n: max(2, int(round(n * scale ** (1 / 3))))  # noqa: E731
    pn, pt = box_tets((40.0, 40.0, 6.8), (c(24), c(24), c(4)), origin=(-20.0, -20.0, -6.8))
    bn, bt = box_tets((20.0, 20.0, 10.0), (c(20), c(20), c(10)), origin=(-10.0, -10.0, 0.0))
    nodes = np.vstack([pn, bn])
    bt = bt + len(pn)
    blk = np.arange(len(pn), len(nodes))
    sl = face_triangles(nodes, bt, 2, 0.0)
    sl = sl[np.isin(sl, blk).all(axis=1)]
    ms = face_triangles(nodes, pt, 2, 0.0)
    ms = ms[~np.isin(ms, blk).any(axis=1)]
    bottom = faces(nodes, 2, -6.8)
    top = np.flatnonzero(np.abs(nodes[:, 2] - 10.0) < 1e-9)

    def bc(dx, dz):
        return Boundary(np.concatenate([np.repeat(bottom, 3), np.repeat(top, 3)]),
                        np.concatenate([np.tile([0, 1, 2], len(bottom)), np.tile([0, 1, 2], len(top))]),
                        np.concatenate([np.zeros(3 * len(bottom)), np.tile([dx, 0.0, -dz], len(top))]))

    steps = [Step("press", bc(0.0, press), incrementation=Incrementation(0.25, 1.0, 1e-3, 0.25)),
             Step("slide", bc(slide, press), incrementation=Incrementation(0.25, 1.0, 1e-3, 0.25))]
    pair = ContactPair("SOLE-PAD", "SOLE", "PAD_TOP", Interaction("SI", Linear(k), Coulomb(mu)),
                       small_sliding=small_sliding)
    # 'elastic': a St Venant-Kirchhoff pad with Plastazote's initial modulus (E = 2 mu0 (1 + nu0)),
    # for a comparison CalculiX can finish with finite sliding (on the hyperfoam pad it needs small sliding)
    pad_mat = plastazote() if pad == "hyperfoam" else LinearElastic(2 * plastazote().mu0 * (1 + 0.02), 0.3)
    return Model(nodes, two_blocks(("PAD", pt, pad_mat), ("TISSUE", bt, plantar_tissue())), steps=steps,
                 surfaces={"SOLE": Surface("SOLE", sl), "PAD_TOP": Surface("PAD_TOP", ms)}, contact_pairs=[pair],
                 node_sets={"TOP": top})


def run_ccx(model: Model, workdir: Path, timeout: float) -> dict:
    write_inp(model, workdir / "job.inp", dialect="calculix")
    env = {**os.environ, "OMP_NUM_THREADS": "2", "CCX_NPROC_EQUATION_SOLVER": "2"}
    t0 = time.perf_counter()
    try:
        p = subprocess.run([ccx_path(), "-i", "job"], cwd=workdir, env=env, capture_output=True, text=True, timeout=timeout)
        log = p.stdout + p.stderr
    except subprocess.TimeoutExpired as exc:
        log = (exc.stdout or b"").decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        log += f"\nTIMEOUT after {timeout} s"
    wall = time.perf_counter() - t0
    (workdir / "job.log").write_text(log)
    its = len(re.findall(r"iteration \d+", log))
    incs = len(re.findall(r"increment \d+ attempt", log))
    ok = "Job finished" in log and "*ERROR" not in log
    out = {"wall": wall, "iterations": its, "increments": incs, "ok": ok}
    if ok:
        r = read_dat(workdir / "job.dat", model)
        top = model.node_sets["TOP"]
        out["Fz"], out["Fx"] = -float(r["rf"][top, 2].sum()), -float(r["rf"][top, 0].sum())
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--press", type=float, default=1.5)
    ap.add_argument("--slide", type=float, default=0.5)
    ap.add_argument("--no-ccx", action="store_true")
    ap.add_argument("--pad", choices=["hyperfoam", "elastic"], default="hyperfoam",
                    help="pad material: the thesis hyperfoam, or an elastic pad CalculiX can solve")
    ap.add_argument("--ccx-timeout", type=float, default=1800)
    ap.add_argument("--small-sliding", action="store_true",
                    help="SMALL SLIDING pair (master facets found once; the slide is under a pad cell): the "
                         "option with which CalculiX finishes the hyperfoam deck")
    ap.add_argument("--technique", choices=["full newton", "quasi-newton"], default="full newton",
                    help="footfe's Newton technique (SolverOptions.technique)")
    a = ap.parse_args()
    model = build(a.scale, a.press, a.slide, pad=a.pad, small_sliding=a.small_sliding)
    n_tets = sum(len(b.elements) for b in model.solid_blocks)
    print(f"model: {n_tets} C3D4 tets, {model.n_dof} DOF, {len(model.surfaces['SOLE'].triangles)} slave facets")
    t0 = time.perf_counter()
    recs = []
    sol = solve(model, SolverOptions(technique=a.technique), on_increment=recs.append)
    wall = time.perf_counter() - t0
    top = model.node_sets["TOP"]
    Fz, Fx = -float(sol.reactions[top, 2].sum()), -float(sol.reactions[top, 0].sum())
    print(f"footfe : {'converged' if sol.converged else 'NOT converged'} in {wall:.1f} s, {sum(s.increments for s in sol.steps)} increments, "
          f"{sum(r.iterations for r in recs)} Newton iterations ({len(recs)} attempts); Fz = {Fz:.4g} N, Fx = {Fx:.4g} N")
    if not sol.converged:
        print("        ", sol.message)
    if a.no_ccx or ccx_path() is None:
        return
    with tempfile.TemporaryDirectory() as tmp:
        r = run_ccx(model, Path(tmp), a.ccx_timeout)
    msg = f"; Fz = {r['Fz']:.4g} N, Fx = {r['Fx']:.4g} N" if r["ok"] else " (failed or did not finish)"
    print(f"CalculiX: {r['wall']:.1f} s, {r['increments']} increment attempts, {r['iterations']} iterations{msg}")
    if r["ok"] and sol.converged:
        print(f"speed-up {r['wall'] / wall:.1f}x; Fz differs by {abs(Fz - r['Fz']) / abs(r['Fz']):.2%}, Fx by {abs(Fx - r['Fx']) / max(abs(r['Fx']), 1e-300):.2%}")


if __name__ == "__main__":
    main()
