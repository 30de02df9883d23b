"""The ``footfe`` command line: run, mesh, solve, verify, config."""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import typer

from footfe import __version__
from footfe.errors import FootFEError

app = typer.Typer(add_completion=False, no_args_is_help=True, help="footfe: finite element model of the human foot (mm, N, MPa, s).")


def _fail(msg: str, code: int = 2) -> None:
    typer.secho(f"error: {msg}", err=True, fg=typer.colors.RED)
    raise typer.Exit(code)


@app.command()
def version() -> None:
    """Print the footfe version."""
    typer.echo(__version__)


@app.command()
def verify(
    calculix: bool = typer.Option(True, help="also cross-check against CalculiX (ccx) when it is installed"),
) -> None:
    """Run the verification set (closed forms, independent solves, CalculiX) and print the table."""
    from footfe.verification.cases import format_table, run_all

    t0 = time.perf_counter()
    rows = run_all(include_calculix=calculix)
    typer.echo(format_table(rows))
    checks = [r for r in rows if r.tolerance is not None]
    failed = [r for r in checks if not r.passed]
    typer.echo(f"\nverification: {len(checks) - len(failed)} passed, {len(failed)} failed  ({time.perf_counter() - t0:.1f} s)")
    if failed:
        raise typer.Exit(1)


@app.command()
def solve(
    deck: Path = typer.Argument(..., help="ABAQUS/CalculiX input deck (.inp) of the supported subset"),
    out: Path = typer.Option(None, "-o", "--out", help="results folder (default: DECK name without .inp)"),
    backend: str = typer.Option("auto", help="linear solver: auto, pardiso, cholmod or superlu"),
    technique: str = typer.Option("full newton", help="'full newton' or 'quasi-newton' (BFGS, FEBio's default); "
                                  "a step's *SOLUTION TECHNIQUE overrides it"),
    overwrite: bool = typer.Option(False, help="replace an existing results folder"),
) -> None:
    """Solve DECK.inp and write results.vtu, nodal.csv, elements.csv and summary.json into DIR
    (with contact: contact.csv, contact.json and contact point data in results.vtu)."""
    from footfe.model.inp import read_inp
    from footfe.results.fields import result_prefix, write_results
    from footfe.solver.newton import TECHNIQUES, SolverOptions
    from footfe.solver.newton import solve as run_solve

    if technique not in TECHNIQUES:
        _fail(f"--technique {technique!r} is not one of {', '.join(repr(t) for t in TECHNIQUES)}")
    out = out or deck.with_suffix("")
    if out.exists() and any(out.iterdir()) and not overwrite:
        _fail(f"results folder {str(out)!r} exists and is not empty; pass --overwrite or choose -o DIR")
    try:
        model = read_inp(deck)
        typer.echo(f"{deck}: {model.n_nodes} nodes, " + ", ".join(f"{b.name} {len(b.elements)} {b.element_type}" for b in model.blocks)
                   + f", {len(model.steps)} step(s)")

        def progress(rec):
            r = f"{rec.residuals[-1]:.3e}" if rec.residuals else "-"
            state = "ok" if rec.converged else f"cutback ({rec.reason})"
            typer.echo(f"  {rec.step}  inc {rec.increment:3d}  t={rec.time:.4g}  dt={rec.dt:.3g}  iter {rec.iterations:2d}  |R|max={r}  {state}")

        t0 = time.perf_counter()
        sol = run_solve(model, SolverOptions(backend=backend, technique=technique), on_increment=progress)
        wall = time.perf_counter() - t0
    except FootFEError as exc:
        _fail(str(exc))
    # write into a temporary folder first so a crash never leaves a half-written results folder
    tmp = Path(tempfile.mkdtemp(prefix=".footfe-", dir=out.parent if out.parent.exists() else None))
    from footfe.results.contact import point_fields, write_contact_results

    write_results(model, sol, tmp, extra={"deck": str(deck), "wall_time_s": round(wall, 3), "footfe_version": __version__},
                  extra_point_data=point_fields(model) if model.contact_pairs else None)
    if model.contact_pairs:
        write_contact_results(model, tmp, prefix=result_prefix(sol.converged))
    if out.exists():
        shutil.rmtree(out)
    tmp.rename(out)
    typer.echo(f"{'converged' if sol.converged else 'NOT CONVERGED'}: {sol.message}; results in {out}/ ({wall:.2f} s)")
    if not sol.converged:
        raise typer.Exit(1)


@app.command()
def run(
    case: Path = typer.Argument(None, help="case file (YAML); none = the thesis model on the built-in phantom"),
    resolution: str = typer.Option(None, help="coarse (minutes) or standard (thesis size); overrides the case file"),
    out: Path = typer.Option(None, "-o", "--out", help="results folder (default: the case's 'output')"),
    resume: Path = typer.Option(None, help="continue an interrupted run in this results folder"),
    overwrite: bool = typer.Option(False, help="replace an existing results folder"),
    only: list[str] = typer.Option(None, "--case", help="run only these loading cases (repeatable)"),
) -> None:
    """Build the push-off model (phantom or scan), solve each loading case to the target ground
    reaction force, and write the results folder."""
    from footfe.config import Config, load_config
    from footfe.run import run as run_job

    try:
        if resume is not None:
            cfg = load_config(resume / "config.yaml")
            out = resume
        else:
            cfg = load_config(case) if case is not None else Config()
        if resolution is not None:
            cfg.resolution = resolution
        summary = run_job(cfg, out, resume=resume is not None, overwrite=overwrite, log=typer.echo, cases=only or None)
    except FootFEError as exc:
        _fail(str(exc))
    except ValueError as exc:  # pydantic assignment validation of --resolution
        _fail(str(exc).splitlines()[0] if "resolution" not in str(exc) else "--resolution must be 'coarse' or 'standard'")
    if not summary["converged"]:
        raise typer.Exit(1)


@app.command()
def config(default: bool = typer.Option(False, "--default", help="print the full default case file with comments")) -> None:
    """Print the default case configuration (YAML, commented)."""
    from footfe.config import default_config_yaml

    if not default:
        _fail("use 'footfe config --default' to print the default case file")
    typer.echo(default_config_yaml(), nl=False)


@app.command()
def mesh(
    scan: Path = typer.Argument(None, help="CT (DICOM folder, NIfTI, NRRD), label map, or a folder of STLs; none = the phantom"),
    resolution: str = typer.Option("coarse", help="coarse or standard"),
    out: Path = typer.Option(Path("footfe-mesh"), "-o", "--out", help="output folder"),
    label_map: Path = typer.Option(None, help="label map to separate the bones of a CT"),
    label_table: Path = typer.Option(None, help="label table (3D Slicer .ctbl/.txt or JSON) naming the label map's values"),
    side: str = typer.Option("right", help="right or left (left feet are mirrored to the right-foot convention)"),
    bone_hu: float = typer.Option(500.0, help="bone threshold, HU"),
    soft_hu: float = typer.Option(-300.0, help="soft-tissue threshold, HU"),
    anterior: str = typer.Option("+x", help="scan axis pointing from heel to toes (+x, -y, ...)"),
    superior: str = typer.Option("+z", help="scan axis pointing up the leg"),
    pad_thickness: float = typer.Option(6.8, help="foam pad thickness, mm"),
    pictures: bool = typer.Option(True, help="write slices.png and views.png"),
    save_ct: bool = typer.Option(False, help="also write the (synthetic) CT as NIfTI"),
    seed: int = typer.Option(0, help="mesher seed"),
    overwrite: bool = typer.Option(False, help="replace a non-empty output folder"),
) -> None:
    """Mesh a scan or the phantom: VTU + footfe mesh, quality report and pictures."""
    from footfe.mesh.pipeline import mesh_command

    try:
        summary = mesh_command(scan, resolution, out, overwrite=overwrite, label_map=label_map, label_table=label_table,
                               side=side, bone_hu=bone_hu, soft_hu=soft_hu, anterior=anterior, superior=superior,
                               pad_thickness=pad_thickness, pictures=pictures, save_ct=save_ct, seed=seed)
    except FootFEError as exc:
        _fail(str(exc))
    typer.echo(json.dumps(summary, indent=1, default=str))


@app.command()
def report(results: Path = typer.Argument(..., help="a results folder written by 'footfe run'")) -> None:
    """(Re)generate DIR/report.html (self-contained) from a results folder."""
    from footfe.results.report import build_report

    try:
        typer.echo(str(build_report(results)))
    except FootFEError as exc:
        _fail(str(exc))


@app.command()
def compare(a: Path = typer.Argument(..., help="results folder A"), b: Path = typer.Argument(..., help="results folder B")) -> None:
    """Tabulate the differences between the cases of two runs (GRF, TMF, regional peaks, von Mises)."""
    from footfe.results.compare import compare_runs

    try:
        typer.echo(compare_runs(a, b))
    except FootFEError as exc:
        _fail(str(exc))


@app.command()
def measured(
    case_dir: Path = typer.Argument(..., help="a case folder of a run (holds sensor_grid.csv and plantar.csv), e.g. DIR/baseline"),
    file: Path = typer.Argument(..., help="measured plantar pressure export"),
    format: str = typer.Option("matrix", "--format", help="matrix (plain ASCII matrix) or tekscan (Tekscan ASCII / CSV export)"),
    pitch: str = typer.Option(None, help="sensor pitch, mm: '5' or row,column '5.08,7.62' (required for matrix; tekscan reads it)"),
    units: str = typer.Option("kPa", help="pressure unit of a matrix file (kPa, MPa, N/cm2, psi, mmHg, ...)"),
    frame: str = typer.Option("max_force", help="tekscan frame: a frame number, max_force or peak"),
    mirror: str = typer.Option("auto", help="mirror the recording (left foot vs the right-foot model): auto, yes or no"),
    threshold: float = typer.Option(10.0, help="loaded-cell / contact threshold, kPa"),
) -> None:
    """Compare a measured plantar pressure recording with a case's simulated sensor grid: align it (rotation,
    translation, mirror), resample it conserving force, and write measured_comparison.json / .csv,
    measured_aligned.csv, measured_difference.csv and measured_error.png into the case folder."""
    from footfe.results.fields import INCOMPLETE
    from footfe.results.measured import compare_with_measured

    try:
        p = None if pitch is None else [float(v) for v in pitch.replace("x", ",").split(",") if v.strip()]
    except ValueError:
        _fail(f"--pitch must be one or two numbers in mm (e.g. 5 or 5.08,7.62), got {pitch!r}")
    if mirror not in ("auto", "yes", "no"):
        _fail(f"--mirror must be auto, yes or no, got {mirror!r}")
    fr = int(frame) if frame.lstrip("-").isdigit() else frame
    if fr not in ("max_force", "peak") and not isinstance(fr, int):
        _fail(f"--frame must be a frame number, max_force or peak, got {frame!r}")
    if format == "matrix" and p is None:
        _fail("a plain matrix holds no sensor pitch: pass --pitch (mm), e.g. --pitch 5")
    try:
        res = compare_with_measured(case_dir, file, format, p, units, fr, {"auto": "auto", "yes": True, "no": False}[mirror], threshold)
    except FootFEError as exc:
        _fail(str(exc))
    a, t = res["alignment"], res["totals"]
    if res["files"][0].startswith(INCOMPLETE):
        typer.echo(f"warning: {case_dir} did not converge; compared its last converged state, written as {INCOMPLETE}measured_*", err=True)
    typer.echo(f"{file} -> {case_dir}: rotation {a['angle_deg']:.2f} deg, translation ({a['translation_mm'][0]:.1f}, "
               f"{a['translation_mm'][1]:.1f}) mm{', mirrored' if a['mirrored'] else ''}; force measured {t['measured_force_N']:.1f} N, "
               f"model {t['simulated_force_N']:.1f} N; RMSE {t['rmse_kPa']:.1f} kPa over loaded cells")
    typer.echo(f"{'region':12s} {'model peak':>10s} {'meas. peak':>10s} {'model F N':>9s} {'meas. F N':>9s} {'RMSE kPa':>9s}")
    for r, m in [("total", t), *res["regions"].items()]:
        typer.echo(f"{r:12s} {m['simulated_peak_kPa']:10.1f} {m['measured_peak_kPa']:10.1f} {m['simulated_force_N']:9.2f} "
                   f"{m['measured_force_N']:9.2f} {m['rmse_kPa']:9.1f}")
    typer.echo(f"written: {', '.join(res['files'])}")


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
