"""The main job: a case file (or the defaults) -> geometry -> mesh -> posed push-off model -> each
loading case solved to the target ground reaction force -> a results folder.

Folder layout (DIR):
  config.yaml            the resolved configuration
  mesh/foot.npz, pad.npz the meshes (re-used by ``--resume``), mesh/quality.json
  <case>/results.vtu     all fields (U, RF, S, MISES, LE, truss force/strain, CPRESS, CSHEAR, ...)
  <case>/contact.csv     per slave node contact output; <case>/state.npz the last converged state
  <case>/summary.json    GRF, TMF, muscle forces, regional plantar metrics, von Mises per metatarsal,
                         joint motion per bone, soft-tissue strains under each MTH, solver statistics, ...
  <case>/plantar.csv, sensor_grid.csv, pressure.png, shear_ap.png, shear_ml.png   plantar maps
  <case>/joint_motion.csv       rigid motion per bone, absolute and relative to its proximal neighbour
  <case>/soft_tissue_strain.csv principal log strains / max shear of the tissue under each MTH
  <case>/results.pvd     ParaView collection of the final state (time = TMF, N)
  <case>/history.pvd, history/trial_KK.vtu  one frame per converged stage of the TMF search (trial, landing, settling; time = its number)
  <case>/measured_*      comparison with a measured pressure recording (results.measured_pressure)
  results.pvd            every case's final state as one ParaView collection (one part per case)
  summary.json           all cases, wall time, provenance (versions, hashes of config / inputs /
                         meshes, solver statistics)
A case that does not converge writes INCOMPLETE_* files and ``converged: false``.
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import shutil
import time
from pathlib import Path
from typing import Callable

import numpy as np
import yaml

from footfe import __version__
from footfe.config import Config
from footfe.errors import FootFEError
from footfe.geometry import labels as L


class RunError(FootFEError, RuntimeError):
    """The run cannot start or continue (output folder in use, missing mesh on resume, ...)."""


#: first increment of a TMF trial (fraction of the step to its guess) when the config leaves it null:
#: the standard model's stabilised first increment failed at 0.2 (session 20: 33 iterations, ~8 min);
#: at 0.1 (119 N) it reaches 238 N in 2 increments, 20 iterations, where 0.05 took 3, 31 (session
#: 36, two runs at 0.05 alike); the coarse one converges at 0.2 in 24-29 (and saves 15 % of a
#: case's iterations against 0.05)
INITIAL_INCREMENT = {"coarse": 0.2, "standard": 0.1}
#: largest increment of a TMF trial (N of TMF) when the config leaves it null; see SolverConfig.max_increment
MAX_INCREMENT = {"coarse": 550.0, "standard": 550.0}


def joint_contacts(solver) -> list:
    """The solver's articular contact contributions (cartilage law with a bone stop)."""
    from footfe.contact.normal import ElasticFoundation

    return [c for c in solver.system.contributions
            if getattr(c, "pair", None) is not None and isinstance(c.pair.interaction.normal, ElasticFoundation)
            and c.pair.interaction.normal.stop_stiffness]


def phantom_params(cfg: Config):
    from footfe.geometry.phantom import PhantomParams

    ph = cfg.phantom
    # the push-off phantom starts from a standing foot with a 25 deg 1st metatarsal declination
    # (published range 20-25 deg), so the heel-rise pose to MT2 = 25 deg needs only a few degrees
    return PhantomParams(foot_length=ph.foot_length, side=ph.side,
                         heel_pad=17.0 * ph.plantar_tissue_scale, forefoot_pad=15.0 * ph.plantar_tissue_scale,
                         calcaneal_pitch=float(np.clip(20.0 * ph.arch_scale, 5, 35)),
                         mt1_declination=float(np.clip(25.0 * ph.arch_scale, 10, 35)), plafond_rim=ph.plafond_rim)


def sha256_of(path: str | Path | None) -> str | None:
    """SHA-256 (hex) of a file, or of a folder's files (relative names and contents, sorted); None for None."""
    if path is None:
        return None
    path = Path(path)
    if not path.exists():
        return None
    h = hashlib.sha256()
    if path.is_dir():
        for p in sorted(q for q in path.rglob("*") if q.is_file()):
            h.update(str(p.relative_to(path)).encode() + b"\0")
            with p.open("rb") as fh:
                for block in iter(lambda: fh.read(1 << 20), b""):
                    h.update(block)
    else:
        with path.open("rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def _git_commit() -> dict:
    """The footfe source checkout's commit and whether tracked files differ from it (None outside git)."""
    import subprocess

    src = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "-C", str(src), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return {"commit": None, "modified": None}
        st = subprocess.run(["git", "-C", str(src), "status", "--porcelain", "--untracked-files=no", "--", str(src)],
                            capture_output=True, text=True, timeout=20)
        return {"commit": head.stdout.strip(), "modified": bool(st.stdout.strip()) if st.returncode == 0 else None}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "modified": None}


def provenance(cfg: Config, out: Path, config_text: str, summaries: dict) -> dict:
    """What produced this results folder: versions, hashes of the resolved config, the inputs and the meshes,
    and the solver statistics of each case."""
    import importlib.metadata as md
    import platform
    import sys
    from datetime import datetime, timezone

    packages = {}
    for pkg in ("numpy", "scipy", "meshio", "pydantic", "matplotlib", "PyYAML", "scikit-sparse", "pygalmesh", "typer"):
        try:
            packages[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            packages[pkg] = None
    mp = cfg.results.measured_pressure
    return {
        "footfe_version": __version__,
        "footfe_git": _git_commit(),
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "config_sha256": hashlib.sha256(config_text.encode()).hexdigest(),
        "inputs": {
            "scan": str(cfg.scan) if cfg.scan else "built-in phantom", "scan_sha256": sha256_of(cfg.scan),
            "label_map": str(cfg.label_map) if cfg.label_map else None, "label_map_sha256": sha256_of(cfg.label_map),
            "measured_pressure": str(mp.path) if mp else None, "measured_pressure_sha256": sha256_of(mp.path) if mp else None,
        },
        "mesh_sha256": {f"mesh/{n}": sha256_of(out / "mesh" / n) for n in ("foot.npz", "pad.npz") if (out / "mesh" / n).exists()},
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "packages": packages,
        "solver": {name: s.get("solver_statistics") for name, s in summaries.items()},
    }


def prepare_meshes(cfg: Config, out: Path, log: Callable[[str], None]):
    """Foot and pad meshes, posed; cached in out/mesh so a resume re-uses exactly the same mesh."""
    from footfe.anatomy.landmarks import find_landmarks
    from footfe.mesh.pipeline import load_labelled_volume
    from footfe.mesh.quality import quality_report, report_json
    from footfe.mesh.tetmesh import PRESETS, TetMesh, mesh_volume
    from footfe.model.build import forefoot_pad, pose_foot

    mdir = out / "mesh"
    if (mdir / "foot.npz").exists() and (mdir / "pad.npz").exists():
        log(f"mesh: re-using {mdir}")
        return TetMesh.load_npz(mdir / "foot.npz"), TetMesh.load_npz(mdir / "pad.npz")
    t0 = time.perf_counter()
    src = "phantom" if cfg.scan is None else str(cfg.scan)
    log(f"geometry: {src} ...")
    labels, affine, _, notes = load_labelled_volume(cfg.scan, phantom_params(cfg) if cfg.scan is None else None,
                                                    cfg.label_map, side=cfg.phantom.side)
    log(f"geometry: {labels.shape} voxels in {time.perf_counter() - t0:.1f} s; meshing at '{cfg.resolution}' ...")
    foot = mesh_volume(labels, affine, cfg.resolution)
    log(f"mesh: {foot.n_nodes} nodes, {foot.n_tets} tets in {time.perf_counter() - t0:.1f} s; posing ...")
    pose = pose_foot(foot, cfg.loading.metatarsal2_angle, cfg.loading.mtp_extension)
    log(f"pose: heel raised by {pose['rotation_deg']:.2f} deg about the MTP axis: metatarsal 2 "
        f"{pose['mt2_before_deg']:.1f} -> {pose['mt2_after_deg']:.1f} deg; toes turned {pose['toe_rotation_deg']:.2f} deg "
        f"about their heads: MTP 2 extended {pose['mtp2_extension_before_deg']:.1f} -> {pose['mtp2_extension_deg']:.1f} deg")
    pad = (forefoot_pad(foot, find_landmarks(foot), cfg.pad.thickness, PRESETS[cfg.resolution].pad, behind=cfg.pad.behind_mth)
           if cfg.pad.enabled else None)
    mdir.mkdir(parents=True, exist_ok=True)
    foot.info.update({"pose": pose, "source": notes})
    foot.save_npz(mdir / "foot.npz")
    if pad is not None:
        pad.save_npz(mdir / "pad.npz")
    (mdir / "quality.json").write_text(report_json(quality_report(foot)))
    return foot, pad


def _moment_split(fm, u, tmf, muscle_scale) -> dict:
    """The muscles' moment about the ankle axis and the share each part carries to each support
    (N m; results.load_path): how much reaches the ground rather than the fixed leg."""
    from footfe.results.load_path import ankle_moment_split

    sp = ankle_moment_split(fm, u, tmf, muscle_scale)
    g = sp["ground"]
    return {"muscles": sp["muscles_Nmm"] / 1e3, "closure": sp["closure"],
            "parts": {k: {g: v / 1e3 for g, v in d.items()} for k, d in sp["parts"].items()},
            "ground": {"vertical_grf": g["vertical_Nmm"] / 1e3, "shear": g["horizontal_Nmm"] / 1e3,
                       "centre_of_pressure_lever_mm": g["lever_mm"]},
            "grf_per_tmf_bound": sp["grf_per_tmf_bound"]}


def _bone_overlap(model, u) -> dict:
    """Per articulation, how far its two bones overlap (either one's surface nodes inside the
    other; footfe.results.contact.bone_overlap), mm."""
    from footfe.model.build import bone_tets
    from footfe.results.contact import bone_overlap

    pairs = [(a.name.upper(), a.master, a.slave) for a in L.ARTICULATIONS]
    return bone_overlap(model.nodes + u, bone_tets(model), pairs)


def case_summary(fm, solver, result, case, cfg: Config, wall: float) -> dict:
    """The numbers a user reads first, for one solved case."""
    from footfe.anatomy.landmarks import shaft_angle
    from footfe.results.contact import contact_states, contact_totals
    from footfe.results.fields import element_fields
    from footfe.results.motion import joint_motion
    from footfe.results.plantar import region_masks, regional_metrics, regional_sensor_peaks
    from footfe.results.tissue import mth_soft_tissue_strains

    model = fm.model
    u = solver.u.reshape(-1, 3)
    states = {s.pair: s for s in contact_states(model)}
    regions = {}
    pad_state = states.get("FOOT_PAD")
    totals = {}
    if pad_state is not None:
        masks = region_masks(model.nodes, pad_state.nodes, fm.landmarks, u=u)
        regions = regional_metrics(pad_state, masks, fm.landmarks.frame)
        # whole-foot plantar totals, in the ground frame (x anterior from the heel, y lateral)
        fz = pad_state.cpress * pad_state.area
        xy = fm.landmarks.frame.local(model.nodes[pad_state.nodes] + u[pad_state.nodes])[:, :2]
        # the peak a 5 mm pressure platform would read, beside the nodal one (regional_sensor_peaks)
        for r, v in regional_sensor_peaks(xy, fz, masks, area=pad_state.area).items():
            regions[r]["peak_pressure_sensor_kPa"] = v * 1e3
        touching = pad_state.cpress > 0
        totals = {"contact_area_mm2": float(pad_state.area[touching].sum()),
                  "normal_force_N": float(fz.sum()),
                  "peak_pressure_kPa": float(pad_state.cpress.max() * 1e3) if len(fz) else 0.0,
                  "centre_of_pressure_mm": (fz @ xy / fz.sum()).tolist() if fz.sum() > 0 else None}
    fields = {f.name: f for f in element_fields(model, u)}
    bone = fields["BONE"]
    # von Mises per bone: peak and 99th percentile (robust to single-element spikes at contact)
    mises_bones = {}
    for name in L.BONES:
        rows = model.element_sets[name][0][1]
        if len(rows):
            vm = bone.mises[rows]
            mises_bones[name] = {"peak_MPa": float(vm.max()), "p99_MPa": float(np.percentile(vm, 99))}
    mises = {f"metatarsal{k}": mises_bones[f"metatarsal{k}"] for k in range(1, 6) if f"metatarsal{k}" in mises_bones}
    trusses = {}
    for name, f in fields.items():
        if f.force is not None:
            trusses[name] = {"max_force_N": float(f.force.max()), "max_strain": float(f.strain.max()),
                             "compressed_members": int((f.strain < 0).sum())}
    # every named ligament (its truss elements, fm.cables): the bundle's largest force and strain
    ligaments = {}
    lig_f = fields.get("LIGAMENTS")
    if lig_f is not None:
        for name, rows in fm.cables.items():
            ligaments[name] = {"elements": len(rows), "max_force_N": float(lig_f.force[rows].max()),
                               "max_strain": float(lig_f.strain[rows].max()), "total_force_N": float(lig_f.force[rows].sum())}
    grf = result.grf
    frame = fm.landmarks.frame
    mt2 = fm.landmarks.bone_nodes["metatarsal2"]
    # where the muscle pull goes: reactions of the supports by group (N, world frame)
    rf = solver.reactions()
    bone_block = next(b for b in model.solid_blocks if b.name == "BONE")
    leg = np.unique(np.concatenate([bone_block.elements[model.element_sets[n][0][1]].ravel() for n in ("tibia", "fibula")]))
    leg_fixed = np.intersect1d(fm.fixed_nodes, leg)
    soft = next((b for b in model.solid_blocks if b.name == "SOFT_TISSUE"), None)
    strains = mth_soft_tissue_strains(model.nodes, soft.elements, fields["SOFT_TISSUE"].log_strain, fm.landmarks)[0] if soft else {}
    steps = solver.summaries
    support = {"tibia_fibula": rf[leg_fixed].sum(0).tolist(),
               "soft_tissue_cut": rf[np.setdiff1d(fm.fixed_nodes, leg_fixed)].sum(0).tolist(),
               "ground": rf[fm.ground_nodes].sum(0).tolist()}
    overlap = _bone_overlap(model, u)
    message = result.message
    tol = cfg.materials.bone_penetration_tol
    worst = max(((v["max_overlap_mm"], k) for k, v in overlap.items()), default=(0.0, ""))
    if tol is not None and worst[0] > tol:
        # the final state's, whatever the search said on the way (a later trial moves the joints)
        message += f"; at the end the bones overlap {worst[0]:.2f} mm at {worst[1].lower()} (tolerance {tol:g} mm)"
    return {
        "case": case.name,
        "converged": bool(result.converged),
        "message": message,
        "tmf_N": result.tmf,
        "tmf_history": [{"tmf_N": t, "grf_z_N": g} for t, g in result.history],
        "muscle_forces_N": fm.muscle_forces(result.tmf, case.muscle_scale),
        "grf_N": {"vertical": float(grf[2]), "anterior": float(grf @ frame.anterior), "lateral": float(grf @ frame.lateral)},
        "target_grf_N": cfg.loading.target_grf,
        "plantar_regions": regions,
        "plantar_totals": totals,
        "von_mises_metatarsals": mises,
        "von_mises_bones": mises_bones,
        "ligaments": ligaments,
        "metatarsal2_angle_deg": {"initial": shaft_angle(model.nodes[mt2], frame.anterior),
                                  "loaded": shaft_angle((model.nodes + u)[mt2], frame.anterior)},
        "trusses": trusses,
        "tendons": fm.tendon_table(u),
        "contact_pairs": contact_totals(model),
        "bone_overlap": overlap,
        "support_reactions_N": support,
        "ankle_moment_split_Nm": _moment_split(fm, solver.u, result.tmf, case.muscle_scale),
        "joint_motion": joint_motion(model.nodes, u, fm.landmarks.bone_nodes, frame),
        "soft_tissue_strain_under_mth": strains,
        "increments": sum(s.increments for s in steps),
        "iterations": sum(s.iterations for s in steps),
        "wall_time_s": round(wall, 2),
        "solver_statistics": {"steps": len(steps), "converged_steps": sum(bool(s.converged) for s in steps),
                              "superseded_steps": sum(bool(s.superseded) for s in steps),
                              "increments": sum(s.increments for s in steps), "iterations": sum(s.iterations for s in steps),
                              "cutbacks": sum(s.cutbacks for s in steps), "solve_wall_time_s": round(sum(s.wall_time for s in steps), 2),
                              "case_wall_time_s": round(wall, 2), "linear_solver": cfg.solver.backend,
                              # what 'auto' chose at the last solve (pardiso-mixed, pardiso, pardiso-lu, cholmod, cholmod+gmres, superlu)
                              "linear_solver_used": getattr(getattr(solver, "lin", None), "last_backend", ""),
                              "linear_solver_precision": cfg.solver.precision,
                              # single-precision factorisations that fell back to double (footfe.solver.linalg)
                              "mixed_precision_fallbacks": getattr(getattr(solver, "lin", None), "mixed_failures", 0)},
    }


def save_checkpoint(path: Path, u: np.ndarray, tmf: float, solver) -> None:
    """Write a converged state (displacements, TMF, the contacts' history) for ``--resume``. Written
    to a temporary file first and then renamed: a run killed while writing keeps the last whole
    checkpoint."""
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "wb") as fh:
        np.savez(fh, u=u, tmf=tmf, **solver.contribution_history())
    os.replace(tmp, path)


def solver_options(cfg: Config):
    """The Newton options a case file asks for (``solver:`` section)."""
    from footfe.solver.newton import SolverOptions

    c = cfg.solver
    return SolverOptions(residual_tol=c.residual_tol, displacement_tol=c.displacement_tol,
                         force_norm_tol=c.force_norm_tol, force_norm_after=c.force_norm_after, force_norm_before_update=0 if c.force_norm_after is not None else None, max_iterations=c.max_iterations,
                         linear_rtol_max=c.linear_rtol_max,
                         status_refusals=c.status_refusals, stall_step=c.stall_step,
                         divergence_checks=c.divergence_checks, easy_iterations=c.easy_iterations, growth=c.growth, growth_after=c.growth_after,
                         max_correction=c.max_correction,
                         backend=c.backend, precision=c.precision, technique=c.technique, reform_kernel=c.reform_kernel,
                         n_threads=c.threads, stabilize=c.stabilize,
                         stall_increments=c.stall_increments,
                         line_search=(c.technique == "quasi-newton") if c.line_search is None else c.line_search)


def run(cfg: Config, out: Path | None = None, resume: bool = False, overwrite: bool = False,
        log: Callable[[str], None] = print, cases: list[str] | None = None) -> dict:
    """Run every loading case of ``cfg`` and write the results folder. Returns the summary."""
    from footfe.model.build import bone_tets, build_foot_model
    from footfe.model.targeting import find_tmf
    from footfe.results.contact import point_fields, write_contact_results
    from footfe.results.fields import INCOMPLETE, result_prefix, write_pvd, write_results
    from footfe.solver.newton import NewtonSolver

    t_start = time.perf_counter()
    unknown = sorted(set(cases or ()) - {c.name for c in cfg.loading.cases})
    if unknown:  # checked before anything is built or written
        raise RunError(f"--case {', '.join(unknown)}: not a loading case of this config (it has "
                       f"{', '.join(c.name for c in cfg.loading.cases)}); define it under loading.cases, as "
                       "examples/thesis_cases.yaml does for toe_flexors_off")
    out = Path(out or cfg.output)
    if out.exists() and any(out.iterdir()) and not (resume or overwrite):
        raise RunError(f"results folder {str(out)!r} exists and is not empty; use --resume {out} to continue it, "
                       "--overwrite to replace it, or choose another --out")
    if overwrite and out.exists() and not resume:
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    config_text = yaml.safe_dump(json.loads(cfg.model_dump_json()), sort_keys=False)
    (out / "config.yaml").write_text(config_text)
    measured = None
    mp = cfg.results.measured_pressure
    if mp is not None:  # read it now: a bad file should stop the run before the solve, not after
        from footfe.results.measured import read_measured

        measured = read_measured(mp.path, mp.format, mp.pitch, mp.units, mp.frame)
        log(f"measured pressure: {mp.path} ({mp.format}, {measured.pressure_kPa.shape[0]} x {measured.pressure_kPa.shape[1]} "
            f"sensors of {measured.row_pitch_mm:g} x {measured.col_pitch_mm:g} mm, {measured.force_N:.1f} N"
            + (f", frame {measured.frame} of {measured.n_frames})" if measured.frame is not None else ")"))
    foot, pad = prepare_meshes(cfg, out, log)
    fm = build_foot_model(foot, pad, cfg)
    log(f"model: {fm.model.n_nodes} nodes, " + ", ".join(f"{k} {v}" for k, v in fm.info["tets"].items())
        + f" tets, {fm.info['ligament_elements']} ligament trusses, {fm.info['contact_pairs']} contact pairs")
    opts = solver_options(cfg)
    summaries = {}
    for case in cfg.loading.cases:
        if cases and case.name not in cases:
            continue
        cdir = out / case.name
        done = cdir / "summary.json"
        if resume and done.exists() and json.loads(done.read_text()).get("converged"):
            log(f"case {case.name}: already solved, skipped")
            summaries[case.name] = json.loads(done.read_text())
            continue
        cdir.mkdir(exist_ok=True)
        u0, tmf0 = None, None
        state_file = cdir / "state.npz"
        saved = None
        if resume and state_file.exists():
            saved = dict(np.load(state_file))
            u0, tmf0 = saved["u"], float(saved["tmf"])
            log(f"case {case.name}: resuming from the converged state at TMF = {tmf0:.1f} N")
        t0 = time.perf_counter()

        def progress(rec, tmf=None, grf_z=None, name=case.name):
            # a converged increment is reported by the targeting, with its TMF and GRF (its monitor's
            # call, or after the step for a last state iterated on, dt 0)
            if rec.converged and tmf is None:
                return
            r = f"{rec.residuals[-1]:.2e} N" if rec.residuals else "-"
            if rec.force_ratios and np.isfinite(rec.force_ratios[-1]):
                r += f", ||R||/||F|| {rec.force_ratios[-1]:.1e}"
            load = f"TMF {tmf:.1f} N, GRF {grf_z:.1f} N" if tmf is not None else f"step time {rec.time:.3f}"
            log(f"  [{name}] {rec.step}: inc {rec.increment} {load} (dt {rec.dt:.3g}) "
                f"iter {rec.iterations} |R|max {r}" + (f"  ({rec.reason[:120]})" if rec.converged and rec.reason else "")
                + ("" if rec.converged else f"  cutback: {rec.reason}"))

        solver = NewtonSolver(fm.model, opts, contributions=fm.contributions(), u0=u0, on_increment=progress,
                              stiff_bodies=[np.unique(t) for t in bone_tets(fm.model).values()] if cfg.solver.finite_rotations else None)
        if u0 is not None:
            solver.f_prev = fm.loads(tmf0, case.muscle_scale).vector(fm.model.n_dof)
            if not solver.restore_contribution_history(saved):
                log(f"case {case.name}: the saved state holds no contact history (an older checkpoint): "
                    "the friction anchors restart at the saved positions, so the first increment starts off equilibrium")

        trials: list[dict] = []  # the converged load history, for history.pvd

        def record_trial(tmf, grf, solver=solver, trials=trials):
            # (state.npz is the checkpoint's, written after every converged increment)
            if cfg.results.history_vtu != "none":
                trials.append({"tmf": float(tmf), "grf_z": float(grf[2]), "u": solver.u.copy(),
                               "rf": solver.reactions().copy(), "contact": point_fields(fm.model)})

        fm.initial_increment = cfg.solver.initial_increment or INITIAL_INCREMENT[cfg.resolution]
        result = find_tmf(fm, solver, cfg.loading.target_grf, cfg.loading.grf_tolerance, case.muscle_scale,
                          tmf0=tmf0 if tmf0 is not None else cfg.loading.initial_tmf, max_trials=cfg.loading.max_trials,
                          log=lambda m, name=case.name: log(f"  [{name}] {m}"), on_trial=record_trial, progress=progress,
                          checkpoint=lambda u, tmf, f=state_file, solver=solver: save_checkpoint(f, u, tmf, solver),
                          max_increment=cfg.solver.max_increment or MAX_INCREMENT[cfg.resolution],
                          augment=joint_contacts(solver) if cfg.materials.bone_penetration_tol is not None else None,
                          overlap_excess=(lambda u: max(v["max_overlap_mm"] for v in _bone_overlap(fm.model, u.reshape(-1, 3)).values())
                                          / cfg.materials.bone_penetration_tol) if cfg.materials.bone_penetration_tol is not None else None)
        wall = time.perf_counter() - t0
        sol = solver.solution()
        sol.converged = sol.converged and result.converged
        if not result.converged:
            sol.message = result.message
        summary = case_summary(fm, solver, result, case, cfg, wall)
        summary["convergence"] = [{"step": r.step, "increment": r.increment, "time": r.time, "dt": r.dt,
                                   "converged": r.converged, "residuals_N": r.residuals,
                                   "force_ratios": r.force_ratios, "corrections_mm": r.corrections,
                                   "line_steps": r.line_steps, "correction_scales": r.correction_scales}
                                  for r in solver.history]
        prefix = result_prefix(sol.converged)
        write_plantar_outputs(fm, solver, cdir, cfg, prefix)
        if measured is not None:
            summary["measured_comparison"] = measured_comparison(cdir, measured, mp, log, prefix)
        summary["paraview"] = write_history(fm, cdir, trials, cfg.results.history_vtu)
        summary["paraview"]["final"] = f"{prefix}results.vtu"
        summary["paraview"]["collection"] = "results.pvd"
        write_results(fm.model, sol, cdir, extra=summary, extra_cell_data={"UNDER_MTH": {"SOFT_TISSUE": soft_tissue_regions(fm)}},
                      field_data={"TMF_N": result.tmf, "GRF_Z_N": float(result.grf[2])}, extra_point_data=point_fields(fm.model))
        write_contact_results(fm.model, cdir, prefix=prefix)
        write_pvd(cdir / "results.pvd", [{"file": cdir / f"{prefix}results.vtu", "timestep": result.tmf, "name": case.name}])
        write_case_tables(summary, cdir, prefix)
        summaries[case.name] = summary
        log(format_case_table(summary))
    parts = []
    for name in summaries:
        vtu = next((out / name / f for f in ("results.vtu", f"{INCOMPLETE}results.vtu") if (out / name / f).exists()), None)
        if vtu is not None:
            parts.append({"file": vtu, "timestep": 0.0, "part": len(parts), "name": name})
    if parts:
        write_pvd(out / "results.pvd", parts)
    prov = provenance(cfg, out, config_text, summaries)
    total = {
        "footfe_version": __version__,
        "resolution": cfg.resolution,
        "input": {"scan": prov["inputs"]["scan"], "scan_sha256": prov["inputs"]["scan_sha256"]},
        "provenance": prov,
        "paraview": "results.pvd" if parts else None,
        "cases": summaries,
        "wall_time_s": round(time.perf_counter() - t_start, 1),
        "peak_memory_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024,
        "converged": all(s.get("converged") for s in summaries.values()),
    }
    (out / "summary.json").write_text(json.dumps(total, indent=2))
    log(f"done in {total['wall_time_s']} s, peak memory {total['peak_memory_MB']} MB; results in {out}/")
    return total


def soft_tissue_regions(fm) -> np.ndarray:
    """Per soft-tissue tet: k when it lies under MTHk (footfe.results.tissue), else 0."""
    from footfe.results.tissue import mth_masks

    soft = next((b for b in fm.model.solid_blocks if b.name == "SOFT_TISSUE"), None)
    if soft is None:
        return np.zeros(0, np.int64)
    region = np.zeros(len(soft.elements), np.int64)
    for k, m in enumerate(mth_masks(fm.model.nodes, soft.elements, fm.landmarks).values(), start=1):
        region[m & (region == 0)] = k
    return region


def write_history(fm, cdir: Path, trials: list[dict], mode: str) -> dict:
    """history/trial_KK.vtu per converged stage of the TMF search (a load trial, the controlled
    landing, the settling's updates) and history.pvd (time = the stage's number, the load
    history's step time; field data TMF_N and GRF_Z_N). ``mode``: none, point (U, RF, contact point
    data) or full (also the element fields). Returns the file names for the summary."""
    from footfe.results.fields import write_pvd, write_vtu

    hdir = cdir / "history"
    if hdir.exists():
        shutil.rmtree(hdir)  # a previous attempt's frames (resume): the history restarts with this solve
    if mode == "none" or not trials:
        if (cdir / "history.pvd").exists():
            (cdir / "history.pvd").unlink()
        return {"history": None, "history_frames": []}
    hdir.mkdir()
    region = soft_tissue_regions(fm) if mode == "full" else None
    frames = []
    for k, t in enumerate(trials, start=1):
        path = hdir / f"trial_{k:02d}.vtu"
        write_vtu(fm.model, t["u"], t["rf"], path, cell_fields=mode == "full", extra_point_data=t["contact"],
                  extra_cell_data={"UNDER_MTH": {"SOFT_TISSUE": region}} if region is not None else None,
                  field_data={"TMF_N": t["tmf"], "GRF_Z_N": t["grf_z"], "TRIAL": k})
        frames.append({"trial": k, "tmf_N": t["tmf"], "grf_z_N": t["grf_z"], "file": f"history/{path.name}"})
    write_pvd(cdir / "history.pvd", [{"file": hdir / Path(f["file"]).name, "timestep": f["trial"],
                                      "name": f"trial {f['trial']}: TMF {f['tmf_N']:.1f} N"} for f in frames])
    return {"history": "history.pvd", "history_frames": frames}


def measured_comparison(cdir: Path, measured, mp, log, prefix: str = "") -> dict | None:
    """Compare the case's sensor grid with the measured recording (footfe.results.measured); the summary part."""
    from footfe.results.measured import compare_with_measured

    if not (cdir / f"{prefix}sensor_grid.csv").exists():
        log(f"  measured pressure: {cdir.name} has no sensor grid (no foot-pad contact): not compared")
        return None
    res = compare_with_measured(cdir, measured, mirror=mp.mirror, threshold_kPa=mp.threshold_kPa, prefix=prefix)
    a, t = res["alignment"], res["totals"]
    log(f"  measured pressure: rotation {a['angle_deg']:.1f} deg{' (mirrored)' if a['mirrored'] else ''}, RMSE "
        f"{t['rmse_kPa']:.1f} kPa, peak {t['simulated_peak_kPa']:.0f} (model) / {t['measured_peak_kPa']:.0f} (measured) kPa")
    return {"file": f"{prefix}measured_comparison.json", "measured": res["measured"],
            "alignment": {k: v for k, v in a.items() if k != "candidates"}, "totals": t, "regions": res["regions"]}


def write_case_tables(summary: dict, cdir: Path, prefix: str = "") -> None:
    """joint_motion.csv and soft_tissue_strain.csv from a case summary (``prefix``: result_prefix)."""
    from footfe.results.motion import write_joint_motion_csv
    from footfe.results.tissue import write_strain_csv

    if summary.get("joint_motion"):
        write_joint_motion_csv(summary["joint_motion"], cdir / f"{prefix}joint_motion.csv")
    if summary.get("soft_tissue_strain_under_mth"):
        write_strain_csv(summary["soft_tissue_strain_under_mth"], cdir / f"{prefix}soft_tissue_strain.csv")


def write_plantar_outputs(fm, solver, cdir: Path, cfg: Config, prefix: str = "") -> None:
    """plantar.csv (per skin node: ground-frame position, CPRESS, AP / ML shear, region), the
    simulated pressure-platform grid (sensor_grid.csv, 5 mm) and PNG maps, each name led by
    ``prefix`` (result_prefix: INCOMPLETE_ for a case that did not converge)."""
    from footfe.results.contact import contact_states
    from footfe.results.plantar import ground_frame_shear, plot_plantar_map, region_masks, sensor_grid, write_sensor_grid_csv

    st = {s.pair: s for s in contact_states(fm.model)}.get("FOOT_PAD")
    if st is None:
        return
    frame = fm.landmarks.frame
    x = fm.model.nodes[st.nodes] + solver.u.reshape(-1, 3)[st.nodes]
    loc = frame.local(x)
    xy = loc[:, :2]
    ap, ml = ground_frame_shear(st, frame)
    masks = region_masks(fm.model.nodes, st.nodes, fm.landmarks, u=solver.u)
    region = np.full(len(st.nodes), "", dtype=object)
    for name, m in masks.items():
        region[m] = name
    with open(cdir / f"{prefix}plantar.csv", "w") as fh:
        fh.write("node,x_anterior_mm,y_lateral_mm,cpress_kPa,shear_ap_kPa,shear_ml_kPa,area_mm2,region\n")
        for i in range(len(st.nodes)):
            fh.write(f"{int(fm.model.node_labels[st.nodes[i]])},{xy[i, 0]:.3f},{xy[i, 1]:.3f},{st.cpress[i] * 1e3:.4f},"
                     f"{ap[i] * 1e3:.4f},{ml[i] * 1e3:.4f},{st.area[i]:.4f},{region[i]}\n")
    grid, xe, ye = sensor_grid(xy, st.cpress * st.area, pitch=5.0, area=st.area)
    write_sensor_grid_csv(cdir / f"{prefix}sensor_grid.csv", grid, xe, ye)
    plot_plantar_map(cdir / f"{prefix}pressure.png", xy, st.cpress * 1e3, masks, "plantar pressure")
    plot_plantar_map(cdir / f"{prefix}shear_ap.png", xy, np.abs(ap) * 1e3, masks, "|AP shear|")
    plot_plantar_map(cdir / f"{prefix}shear_ml.png", xy, np.abs(ml) * 1e3, masks, "|ML shear|")


def format_case_table(s: dict) -> str:
    g = s["grf_N"]
    # a converged case's message is "GRF within ...", then what it did not meet ("; ..."), which the table says too
    caveats = s["message"].split("; ", 1)[1] if s["converged"] and "; " in s["message"] else ""
    lines = [f"case {s['case']}: {'converged' if s['converged'] else 'NOT CONVERGED: ' + s['message']}"
             + (f", but {caveats}" if caveats else ""),
             f"  GRF vertical {g['vertical']:.1f} N (target {s['target_grf_N']:.1f}), AP shear {g['anterior']:.1f} N, "
             f"ML shear {g['lateral']:.1f} N;  TMF {s['tmf_N']:.1f} N",
             "  muscles: " + ", ".join(f"{k} {v:.0f} N" for k, v in s["muscle_forces_N"].items()),
             f"  {'region':12s} {'peak p kPa':>10s} {'5 mm sensor':>11s} {'peak shear kPa':>14s} {'force N':>8s} {'area mm2':>9s}"]
    for r, m in s["plantar_regions"].items():
        lines.append(f"  {r:12s} {m['peak_pressure_kPa']:10.1f} {m.get('peak_pressure_sensor_kPa', float('nan')):11.1f} "
                     f"{m['peak_shear_kPa']:14.1f} {m['force_N']:8.1f} {m['contact_area_mm2']:9.1f}")
    pt = s.get("plantar_totals") or {}
    if pt.get("centre_of_pressure_mm"):
        cop = pt["centre_of_pressure_mm"]
        lines.append(f"  plantar contact area {pt['contact_area_mm2']:.0f} mm2, centre of pressure ({cop[0]:.1f}, {cop[1]:.1f}) mm "
                     "(anterior from the heel, lateral)")
    sr = s.get("support_reactions_N", {})
    if sr:
        lines.append("  support reactions Fz (N): " + ", ".join(f"{k} {v[2]:.1f}" for k, v in sr.items()))
    ms = s.get("ankle_moment_split_Nm")
    if ms and ms["muscles"]:
        top = sorted(((sum(v.values()), k) for k, v in ms["parts"].items()), reverse=True)[:4]
        lines.append(f"  ankle moment {ms['muscles']:.1f} N m carried by: "
                     + ", ".join(f"{k} {100 * v / ms['muscles']:.0f} %" for v, k in top))
        if "ground" in ms:  # older summaries lack it
            gm = ms["ground"]
            lines.append(f"  ground's moment: vertical GRF {gm['vertical_grf']:.1f} N m at a {gm['centre_of_pressure_lever_mm']:.0f} mm "
                         f"lever, shear {gm['shear']:.1f} N m; GRF / TMF bound (all of the moment to vertical GRF there) "
                         f"{ms['grf_per_tmf_bound']:.3f}")
    lines.append("  von Mises (peak / 99th pct, MPa): " + ", ".join(
        f"MT{k[-1]} {v['peak_MPa']:.2f}/{v['p99_MPa']:.2f}" for k, v in s["von_mises_metatarsals"].items()))
    st = s.get("soft_tissue_strain_under_mth") or {}
    if st:
        lines.append("  soft tissue under MTH1-5, max shear log strain p95 / peak: " + ", ".join(
            f"{v['max_shear_p95']:.3f}/{v['max_shear_peak']:.3f}" for v in st.values()))
    ov = s.get("bone_overlap") or {}
    worst = sorted(((v["max_overlap_mm"], k) for k, v in ov.items() if v["max_overlap_mm"] > 0), reverse=True)[:4]
    if worst:
        lines.append("  bones overlapping at their joints (mm, either bone into the other): "
                     + ", ".join(f"{k.lower()} {d:.2f}" for d, k in worst))
    jm = s.get("joint_motion") or {}
    if jm:
        lines.append("  MTP1-5 relative dorsiflexion (deg): " + ", ".join(
            f"{jm[f'proximal_phalanx{k}']['relative']['rotation_deg']['dorsiflexion']:.2f}" for k in range(1, 6)
            if jm.get(f"proximal_phalanx{k}", {}).get("relative")))
    a = s["metatarsal2_angle_deg"]
    lines.append(f"  metatarsal 2 angle: {a['initial']:.1f} -> {a['loaded']:.1f} deg (thesis 25 -> 26.8);  wall {s['wall_time_s']} s")
    return "\n".join(lines)
