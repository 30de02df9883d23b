"""Run CalculiX (ccx, Debian package calculix-ccx) on a footfe model and read its .dat results.

CalculiX is an independent referee: the same deck (written by ``write_inp(..., dialect='calculix')``)
is solved by both programs and the displacements are compared.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np

from footfe.errors import FootFEError
from footfe.model.inp import write_inp
from footfe.model.model import Model


def ccx_path() -> str | None:
    return shutil.which("ccx") or shutil.which("ccx_2.20")


def run_ccx(model: Model, workdir: str | Path, name: str = "job", timeout: float = 600) -> dict[str, np.ndarray]:
    """Solve ``model`` with CalculiX; returns {'u': (n, 3), 'rf': (n, 3)} at the end of the last step,
    rows in the order of ``model.nodes``."""
    exe = ccx_path()
    if exe is None:
        raise FootFEError("CalculiX is not installed: apt-get install calculix-ccx")
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    write_inp(model, workdir / f"{name}.inp", dialect="calculix")
    env = {**os.environ, "OMP_NUM_THREADS": "2", "CCX_NPROC_EQUATION_SOLVER": "2"}
    proc = subprocess.run([exe, "-i", name], cwd=workdir, env=env, capture_output=True, text=True, timeout=timeout)
    log = proc.stdout + proc.stderr
    (workdir / f"{name}.log").write_text(log)
    if proc.returncode != 0 or "*ERROR" in log:
        raise FootFEError(f"CalculiX failed on {workdir / name}.inp:\n{log[-2000:]}")
    return read_dat(workdir / f"{name}.dat", model)


def dat_block(text: str, header: str, ncols: int = 4) -> np.ndarray | None:
    r"""The numbers of the last block of a CalculiX .dat whose title line matches regex ``header``
    (e.g. r"displacements \(", r"contact stress"): (rows, ncols), first column the node label."""
    starts = [m.end() for m in re.finditer(rf"^\s*{header}.*$", text, re.M)]
    if not starts:
        return None
    rows = []
    for line in text[starts[-1]:].splitlines()[1:]:
        parts = line.split()
        if not parts:
            if rows:
                break
            continue
        try:
            rows.append([float(p) for p in parts[:ncols]])
        except ValueError:
            break
    return np.asarray(rows).reshape(-1, ncols)


def read_dat(path: Path, model: Model) -> dict[str, np.ndarray]:
    """Last 'displacements' and 'forces' blocks of a CalculiX .dat file."""
    text = path.read_text()
    out = {}
    for key, header in (("u", r"displacements \("), ("rf", r"forces \(")):
        arr = dat_block(text, header)
        if arr is None:
            continue
        res = np.zeros((model.n_nodes, 3))
        res[model.node_index(arr[:, 0].astype(np.int64))] = arr[:, 1:4]
        out[key] = res
    if "u" not in out:
        raise FootFEError(f"no displacement output found in {path}")
    return out
