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


def ground_moment(x: np.ndarray, f: np.ndarray, point: np.ndarray, axis: np.ndarray, up: np.ndarray) -> dict:
    """The ground's moment about the axis through ``point`` (sign as in this module: positive resists
    the muscles), split into the vertical force's part and the horizontal (friction) part.

    ``x`` (n, 3) are the ground nodes' positions and ``f`` (n, 3) the forces the ground applies
    there. The vertical part is the vertical GRF times ``lever_mm``, the horizontal distance from
    the axis to its centre of pressure; the horizontal part is the shear force times its height
    below the axis. A push-off foot pushed forwards by the ground (propulsive shear, as when the
    forefoot slides back on the pad) resists the muscles through the shear too, so less of their
    moment is left for the vertical GRF.

    >>> import numpy as np
    >>> x = np.array([[120.0, 0.0, -70.0]])        # 120 mm in front of the ankle, 70 mm below it
    >>> g = ground_moment(x, np.array([[10.0, 0.0, 100.0]]), np.zeros(3), np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, 1.0]))
    >>> round(g["vertical_Nmm"]), round(g["horizontal_Nmm"]), round(g["lever_mm"], 6)
    (12000, 700, 120.0)
    """
    up = np.asarray(up, float) / np.linalg.norm(up)
    f = np.asarray(f, float)
    fv = np.outer(f @ up, up)
    r = np.asarray(x, float) - point
    mv = float((np.cross(r, fv) @ axis).sum())
    mh = float((np.cross(r, f - fv) @ axis).sum())
    vertical = float((f @ up).sum())
    return {"vertical_N": vertical, "horizontal_N": (f - fv).sum(axis=0).tolist(), "vertical_Nmm": mv,
            "horizontal_Nmm": mh, "lever_mm": mv / vertical if abs(vertical) > 1e-12 else float("nan")}


def ankle_moment_split(fm, u: np.ndarray, tmf: float, muscle_scale: dict | None = None,
                       point: np.ndarray | None = None, axis: np.ndarray | None = None) -> dict:
    """Muscle moment and each part's share of it, per support group, at displacement ``u`` under
    total muscle force ``tmf``. Returns {"muscles_Nmm": M, "parts": {name: {support: Nmm}},
    "closure": relative imbalance (0 at equilibrium), "ground": ground_moment(...) of the forces at
    the ground nodes, "grf_per_tmf_bound": M / (tmf lever)}. The bound is the GRF / TMF the model
    would reach if the whole muscle moment went into vertical GRF at the centre of pressure it has
    (no ligament, tissue, joint or friction share): a ratio of the geometry, moment arm over lever,
    that no stiffening of the foot can raise."""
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
    f_ground = np.zeros((len(fm.ground_nodes), 3))
    for name, f in forces.items():
        f3 = f.reshape(-1, 3)
        f_ground += f3[fm.ground_nodes]
        share = {k: _moment(x, f3, nd, point, axis) for k, nd in supports.items()}
        total += sum(share.values())
        if any(abs(v) > 1e-9 * max(abs(muscles), 1.0) for v in share.values()):
            parts[name] = share
    ground = ground_moment(x[fm.ground_nodes], f_ground, point, axis, lm.frame.superior)
    lever = ground["lever_mm"]
    return {"muscles_Nmm": muscles, "parts": parts, "closure": abs(total - muscles) / max(abs(muscles), 1e-300),
            "ground": ground,
            "grf_per_tmf_bound": muscles / (tmf * lever) if tmf > 0 and np.isfinite(lever) and lever > 0 else float("nan")}
