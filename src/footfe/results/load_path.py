"""Where the muscles' moment about the ankle goes: split among the model's parts that carry it to
the supports (ground, fixed tibia/fibula, fixed soft-tissue cut).

Each part's internal forces (a solid block, a truss block, a contact pair) are self-equilibrated,
so the moment the muscles apply to the free foot, M = sum r x F_muscle, equals minus the sum of
every part's moment at the supported nodes: ``-sum_c sum_{fixed} r x f_c``. A part's share says how
much of the plantarflexion moment it takes to a support; in the thesis model the ground takes
most of it (GRF 623 N at 2382 N of muscle force), so a large share through the soft tissue or
the ligaments to the fixed leg is what keeps a model's GRF low.

Moments in N mm about the axis through ``point`` along unit ``axis`` (the ankle's medio-lateral
axis by default), sign: positive resists the muscles (same sign convention for every part).
"""

from __future__ import annotations

import numpy as np


def _moment(x: np.ndarray, f: np.ndarray, nodes: np.ndarray, point: np.ndarray, axis: np.ndarray) -> float:
    return float((np.cross(x[nodes] - point, f[nodes]) @ axis).sum())


def ankle_moment_split(fm, u: np.ndarray, tmf: float, muscle_scale: dict | None = None,
                       point: np.ndarray | None = None, axis: np.ndarray | None = None) -> dict:
    """Muscle moment and each part's share of it, per support group, at displacement ``u`` under
    total muscle force ``tmf``. Returns {"muscles_Nmm": M, "parts": {name: {support: Nmm}},
    "closure": relative imbalance (0 at equilibrium)}."""
    from footfe.contact import contributions_for, last_contributions
    from footfe.model.model import Model
    from footfe.solver.assembly import Assembler

    m, lm = fm.model, fm.landmarks
    point = lm["ankle_centre"] if point is None else np.asarray(point, float)
    axis = lm.frame.lateral if axis is None else np.asarray(axis, float) / np.linalg.norm(axis)
    x = m.nodes + np.asarray(u).reshape(-1, 3)
    every = np.arange(m.n_nodes)
    muscles = -_moment(x, fm.loads(tmf, muscle_scale).vector(m.n_dof).reshape(-1, 3), every, point, axis)
    leg = np.intersect1d(np.concatenate([lm.bone_nodes["tibia"], lm.bone_nodes["fibula"]]), fm.fixed_nodes)
    supports = {"tibia_fibula": leg, "soft_tissue_cut": np.setdiff1d(fm.fixed_nodes, leg), "ground": fm.ground_nodes}
    forces = {}
    for b in m.solid_blocks:
        forces[b.name] = Assembler(Model(m.nodes, [b], [], check_unreferenced=False)).assemble(u, tangent=False)[0]
    for t in m.truss_blocks:
        forces[t.name] = Assembler(Model(m.nodes, [], [t], check_unreferenced=False)).assemble(u, tangent=False)[0]
    # the solve's own contact objects (their friction anchors, and results read their state);
    # new ones only for a model that was never solved
    for c in last_contributions(m) or contributions_for(m):
        forces[f"contact {c.pair.name}"] = c.evaluate(u, False)[0]
    parts, total = {}, 0.0
    for name, f in forces.items():
        f3 = f.reshape(-1, 3)
        share = {k: _moment(x, f3, nd, point, axis) for k, nd in supports.items()}
        total += sum(share.values())
        if any(abs(v) > 1e-9 * max(abs(muscles), 1.0) for v in share.values()):
            parts[name] = share
    return {"muscles_Nmm": muscles, "parts": parts,
            "closure": abs(total - muscles) / max(abs(muscles), 1e-300)}
