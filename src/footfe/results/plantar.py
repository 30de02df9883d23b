"""Plantar regions derived from the subject's own bones, and regional contact metrics.

Each plantar skin node is assigned to the bone nearest to it (distances measured with the vertical
component down-weighted, so the bone *above* a skin point wins): calcaneus -> heel (medial/lateral
of the calcaneus centre), phalanges of ray 1 -> hallux, phalanges of rays 2-5 -> lesser toes, anything
else -> midfoot; except that skin inside a metatarsal head's ground-plane footprint (the head from
12 mm behind its centre forwards, with the sesamoids for MTH1) is that head's region, MTHk, and the
heads tile the forefoot: skin between and beside the footprints, no further back than 12 mm behind
its nearest head and under no toe or heel bone, is the nearest head's. The regions are drawn on the
loaded foot (``u``) in the results.
Pressures in MPa (reported in kPa in tables), forces N, areas mm^2.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from footfe.geometry import labels as L

REGIONS = ("heel_medial", "heel_lateral", "midfoot", "MTH1", "MTH2", "MTH3", "MTH4", "MTH5", "hallux", "lesser_toes")


def region_masks(nodes: np.ndarray, skin_nodes: np.ndarray, landmarks, z_weight: float = 0.3,
                 head_length: float = 12.0, u: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Boolean masks over ``skin_nodes`` for each of :data:`REGIONS` (``head_length``: mm of skin
    behind each metatarsal head centre that still counts as that head's region).

    ``u`` (displacement, n_nodes x 3): the regions are drawn on the loaded foot, bones and skin
    where they are at that state, as a pressure platform's masks are drawn on the loaded footprint.
    On the push-off model the metatarsals slide 4-5 mm back over the skin the pad's friction holds,
    and in the reference configuration the pressure peak under MTH5 fell behind its footprint
    (coarse phantom at the target: 408 kPa counted as midfoot, 39 % of the GRF there; drawn on the
    loaded foot 25 %, and the peak is MTH5's). None: the reference configuration."""
    f = landmarks.frame
    x = np.asarray(nodes, float) if u is None else np.asarray(nodes, float) + np.asarray(u, float).reshape(-1, 3)
    centres = head_centres(nodes, landmarks, u)
    names, pts = [], []
    for b in L.BONES:
        if b in ("tibia", "fibula", "talus"):
            continue
        idx = landmarks.bone_nodes[b]
        names += [b] * len(idx)
        pts.append(x[idx])
    names = np.array(names)
    scale = np.array([1.0, 1.0, z_weight])
    tree = cKDTree(f.local(np.vstack(pts)) * scale)
    _, near = tree.query(f.local(x[skin_nodes]) * scale)
    bone = names[near]
    loc = f.local(x[skin_nodes])
    masks = {r: np.zeros(len(skin_nodes), bool) for r in REGIONS}
    calc_c = f.local(x[landmarks.bone_nodes["calcaneus"]].mean(0))
    heel = bone == "calcaneus"
    masks["heel_medial"] = heel & (loc[:, 1] < calc_c[1])
    masks["heel_lateral"] = heel & (loc[:, 1] >= calc_c[1])
    # each head's footprint: skin inside the ground-plane outline of the head (and, for MTH1, the
    # sesamoids), whichever bone is nearest in 3-D (with the toes extended, the phalanx bases sit
    # close in front of and below the heads and would otherwise take the skin under them)
    inside = np.stack([inside_outline(loc[:, :2], head_footprint(x, landmarks, k, head_length, centres[k - 1]))
                       for k in range(1, 6)])
    heads = f.local(centres)[:, :2]
    d = np.linalg.norm(loc[None, :, :2] - heads[:, None, :], axis=2)
    owner = np.where(inside.any(axis=0), np.argmin(np.where(inside, d, np.inf), axis=0), -1)
    # the heads tile the forefoot, as platform masks do: skin between and beside the footprints,
    # no further back than head_length behind its nearest head and under no toe or heel bone, is
    # that head's (on the coarse phantom, drawn on the loaded foot: 65 N of the push-off's 640 N
    # lay between the footprints and up to 12 mm behind the heads' centres, counted as midfoot)
    nearest = d.argmin(axis=0)
    toe_or_heel = np.array([("phalanx" in b) or b == "calcaneus" for b in bone])
    band = (owner < 0) & ~toe_or_heel & (loc[:, 0] >= heads[nearest, 0] - head_length)
    owner = np.where(band, nearest, owner)
    for k in range(1, 6):
        masks[f"MTH{k}"] = owner == k - 1
    under_head = owner >= 0
    masks["hallux"] = np.isin(bone, ["proximal_phalanx1", "distal_phalanx1"]) & ~under_head
    masks["lesser_toes"] = np.array([b.endswith(("phalanx2", "phalanx3", "phalanx4", "phalanx5")) for b in bone]) & ~under_head
    masks["heel_medial"] &= ~under_head
    masks["heel_lateral"] &= ~under_head
    assigned = np.zeros(len(skin_nodes), bool)
    for r in REGIONS:
        if r != "midfoot":
            assigned |= masks[r]
    masks["midfoot"] = ~assigned
    return masks


def head_centres(nodes: np.ndarray, landmarks, u: np.ndarray | None = None) -> np.ndarray:
    """(5, 3) centres of MTH1-5 (mm): the landmarks, moved with the nearest node of their
    metatarsal when a displacement ``u`` is given."""
    c = np.array([landmarks[f"MTH{k}"] for k in range(1, 6)], float)
    if u is None:
        return c
    u = np.asarray(u, float).reshape(-1, 3)
    for k in range(1, 6):
        mt = landmarks.bone_nodes[f"metatarsal{k}"]
        c[k - 1] += u[mt[cKDTree(np.asarray(nodes, float)[mt]).query(c[k - 1])[1]]]
    return c


def head_footprint(nodes: np.ndarray, landmarks, k: int, head_length: float = 12.0,
                   centre: np.ndarray | None = None) -> np.ndarray:
    """Ground-plane (anterior, lateral) points of metatarsal head k: the metatarsal's nodes no
    further back than ``head_length`` mm behind the head centre (``centre``, default the
    landmark), plus the sesamoids for k = 1."""
    f = landmarks.frame
    c = f.local(landmarks[f"MTH{k}"] if centre is None else centre)
    mt = f.local(np.asarray(nodes, float)[landmarks.bone_nodes[f"metatarsal{k}"]])
    head = mt[mt[:, 0] >= c[0] - head_length]
    if k == 1:
        ses = [landmarks.bone_nodes[s] for s in ("sesamoid_medial", "sesamoid_lateral") if s in landmarks.bone_nodes]
        if ses:
            head = np.vstack([head, f.local(np.asarray(nodes, float)[np.concatenate(ses)])])
    return head[:, :2]


def inside_outline(points2: np.ndarray, outline_pts: np.ndarray) -> np.ndarray:
    """Which 2-D ``points2`` lie inside the convex hull of ``outline_pts`` (boundary included)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(outline_pts)
    except QhullError:
        return np.zeros(len(points2), bool)
    eq = hull.equations  # a x + b y + c <= 0 inside
    return np.all(points2 @ eq[:, :2].T + eq[:, 2] <= 1e-9, axis=1)


def regional_metrics(state, masks: dict[str, np.ndarray], frame) -> dict[str, dict[str, float]]:
    """Peak / mean pressure (kPa), force (N), contact area (mm^2) and peak shear (kPa) per region.

    ``state`` is the foot-pad contact state (CPRESS, friction traction, tributary areas per node)."""
    p = state.cpress
    tau = state.tau
    shear = np.linalg.norm(tau - (tau * state.normal).sum(1, keepdims=True) * state.normal, axis=1)
    out = {}
    for r, m in masks.items():
        contact = m & (p > 0)
        area = float(state.area[contact].sum())
        force = float((state.area[m] * p[m]).sum())
        out[r] = {
            "peak_pressure_kPa": float(p[m].max() * 1e3) if m.any() else 0.0,
            "mean_pressure_kPa": force / area * 1e3 if area > 0 else 0.0,
            "force_N": force,
            "contact_area_mm2": area,
            "peak_shear_kPa": float(shear[m].max() * 1e3) if m.any() else 0.0,
        }
    return out


def ground_frame_shear(state, frame) -> tuple[np.ndarray, np.ndarray]:
    """Friction traction components (MPa) along the foot's anterior and lateral ground directions."""
    return state.tau @ frame.anterior, state.tau @ frame.lateral


def sensor_grid(xy: np.ndarray, force: np.ndarray, pitch: float = 5.0, origin: tuple[float, float] | None = None,
                area: np.ndarray | None = None):
    """Integrate nodal contact forces onto a pressure-platform grid (emed-style sensors).

    ``xy`` (n, 2): node positions in the ground plane (mm, e.g. anterior / lateral of the foot
    frame, deformed); ``force`` (n,): normal force per node (N) = CPRESS x tributary area. Each
    node's force is shared bilinearly (cloud-in-cell) among the four sensors around it, so the
    grid's total force equals the nodes' total exactly. ``area`` (n,), the nodes' tributary
    areas (mm^2): each node's force is first spread evenly over a square of its area (k x k
    points at most pitch / 2 apart), so a node wider than a sensor (the coarse foot's plantar
    skin: up to 80 mm^2 against 25) does not pile its force into one. Returns (pressure (ny, nx)
    MPa, x_edges (nx + 1,), y_edges (ny + 1,)); sensor (j, i) spans x_edges[i:i+2], y_edges[j:j+2].

    >>> p, xe, ye = sensor_grid(np.array([[2.5, 2.5]]), np.array([10.0]), pitch=5.0, origin=(0.0, 0.0))
    >>> float(p.sum() * 25.0), p.shape
    (10.0, (4, 4))
    >>> p, _, _ = sensor_grid(np.array([[2.5, 2.5]]), np.array([10.0]), pitch=5.0, area=np.array([100.0]))
    >>> round(float(p.max()), 4), round(float(p.sum() * 25.0), 10)   # 10 N on 100 mm^2: 0.1 MPa
    (0.1, 10.0)
    """
    xy = np.asarray(xy, float)
    force = np.asarray(force, float)
    if pitch <= 0:
        raise ValueError(f"sensor pitch must be > 0 mm, got {pitch}")
    if area is not None:
        side = np.sqrt(np.maximum(np.asarray(area, float), 0.0))
        k = int(min(8, max(1, np.ceil(2.0 * side.max() / pitch)))) if len(side) else 1
        off = (np.arange(k) + 0.5) / k - 0.5  # (k,) fractions of the side
        d = np.stack(np.meshgrid(off, off, indexing="ij"), -1).reshape(-1, 2)  # (k^2, 2)
        xy = (xy[:, None, :] + side[:, None, None] * d[None]).reshape(-1, 2)
        force = np.repeat(force / k**2, k**2)
    lo = np.floor((xy.min(axis=0) if origin is None else np.asarray(origin)) / pitch) * pitch - pitch
    hi = xy.max(axis=0) + 2 * pitch
    nx, ny = (np.ceil((hi - lo) / pitch)).astype(int)
    # sensor centres at lo + (i + 1/2) pitch: bilinear weights to the 4 nearest centres
    s = (xy - lo) / pitch - 0.5
    i0 = np.floor(s).astype(int)
    f = s - i0
    grid = np.zeros((ny, nx))
    for di in (0, 1):
        for dj in (0, 1):
            w = (f[:, 0] if di else 1 - f[:, 0]) * (f[:, 1] if dj else 1 - f[:, 1])
            np.add.at(grid, (np.clip(i0[:, 1] + dj, 0, ny - 1), np.clip(i0[:, 0] + di, 0, nx - 1)), w * force)
    x_edges = lo[0] + pitch * np.arange(nx + 1)
    y_edges = lo[1] + pitch * np.arange(ny + 1)
    return grid / pitch**2, x_edges, y_edges


def regional_sensor_peaks(xy: np.ndarray, force: np.ndarray, masks: dict[str, np.ndarray],
                          pitch: float = 5.0, area: np.ndarray | None = None) -> dict[str, float]:
    """Each region's peak pressure on a simulated pressure platform (MPa): the whole foot's
    :func:`sensor_grid` (``area``: the nodes' tributary areas, as there), each loaded sensor given to
    the region whose nodes put the largest share of its force there. A nodal peak (CPRESS at one
    skin node) is the field's value at a point; a platform's is the mean over a sensor (emed: 5 mm; in vivo sub-MTH values come from these), and
    is not raised by a node of tiny tributary area pressed at a rim (the standard foot's lateral
    border: 977 kPa on 0.06 mm^2, 0.06 N).

    >>> xy = np.array([[2.5, 2.5], [2.5, 7.5], [12.5, 2.5]])
    >>> masks = {"a": np.array([True, True, False]), "b": np.array([False, False, True])}
    >>> {k: round(v, 3) for k, v in regional_sensor_peaks(xy, np.array([5.0, 2.5, 1.0]), masks).items()}
    {'a': 0.2, 'b': 0.04}
    """
    names = list(masks)
    if not names:
        return {}
    xy = np.asarray(xy, float)
    force = np.asarray(force, float)
    grid, _, _ = sensor_grid(xy, force, pitch, area=area)
    # the same grid for each region's own nodes (the same xy: the same sensors)
    shares = np.stack([sensor_grid(xy, np.where(masks[r], force, 0.0), pitch, area=area)[0] for r in names])
    owner = np.argmax(shares, axis=0)
    loaded = grid > 0
    out = {}
    for k, r in enumerate(names):
        mine = loaded & (owner == k) & (shares[k] > 0)
        out[r] = float(grid[mine].max()) if mine.any() else 0.0
    return out


def write_sensor_grid_csv(path, pressure: np.ndarray, x_edges: np.ndarray, y_edges: np.ndarray) -> None:
    """CSV layout: a header comment with the pitch and origin, then one row per sensor row (posterior
    -> anterior along x in columns, medial -> lateral along y in rows), values in kPa."""
    pitch = float(x_edges[1] - x_edges[0])
    with open(path, "w") as fh:
        fh.write(f"# footfe sensor grid: pitch_mm={pitch:g}, x0_mm={x_edges[0]:g} (anterior), y0_mm={y_edges[0]:g} (lateral), "
                 f"rows={pressure.shape[0]} (y), cols={pressure.shape[1]} (x), unit=kPa\n")
        for row in pressure * 1e3:
            fh.write(",".join(f"{v:.3f}" for v in row) + "\n")


_GRID_HEADER = re.compile(r"#\s*footfe sensor grid:\s*pitch_mm=([-+0-9.eE]+),\s*x0_mm=([-+0-9.eE]+)\s*\(anterior\),\s*"
                          r"y0_mm=([-+0-9.eE]+)\s*\(lateral\),\s*rows=(\d+)\s*\(y\),\s*cols=(\d+)\s*\(x\),\s*unit=kPa")


def read_sensor_grid_csv(path):
    """Read a grid written by :func:`write_sensor_grid_csv`: (pressure (ny, nx) MPa, x_edges, y_edges)."""
    from footfe.errors import FootFEError

    path = Path(path)
    with open(path) as fh:
        first = fh.readline()
    m = _GRID_HEADER.match(first.strip())
    if m is None:
        raise FootFEError(f"{path}: line 1 is not a footfe sensor-grid header ('# footfe sensor grid: pitch_mm=..., "
                          f"x0_mm=..., y0_mm=..., rows=..., cols=..., unit=kPa'), got {first.strip()[:100]!r}")
    pitch, x0, y0 = (float(v) for v in m.groups()[:3])
    ny, nx = int(m.group(4)), int(m.group(5))
    grid = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
    if grid.shape != (ny, nx):
        raise FootFEError(f"{path}: the header says {ny} x {nx} sensors, the file holds {grid.shape[0]} x {grid.shape[1]}")
    return grid * 1e-3, x0 + pitch * np.arange(nx + 1), y0 + pitch * np.arange(ny + 1)


def plot_plantar_map(path, xy: np.ndarray, value: np.ndarray, masks: dict[str, np.ndarray] | None = None,
                     title: str = "plantar pressure", unit: str = "kPa") -> None:
    """A PNG map of a nodal plantar field (already in ``unit``) on the foot's plantar outline,
    regions outlined by their convex hulls and each region's peak marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.tri import Triangulation
    from scipy.spatial import ConvexHull, QhullError

    fig, ax = plt.subplots(figsize=(4.2, 7.5), dpi=110)
    tri = Triangulation(xy[:, 1], xy[:, 0])
    vmax = max(float(np.nanmax(value)), 1e-9)
    tc = ax.tripcolor(tri, value, shading="gouraud", cmap="jet", vmin=0.0, vmax=vmax)
    fig.colorbar(tc, ax=ax, label=unit, shrink=0.7)
    for name, m in (masks or {}).items():
        if m.sum() >= 3:
            try:
                hull = ConvexHull(xy[m][:, [1, 0]])
                pts = xy[m][hull.vertices][:, [1, 0]]
                ax.fill(pts[:, 0], pts[:, 1], fill=False, ec="white", lw=0.8)
            except QhullError:
                pass
            k = np.flatnonzero(m)[np.argmax(value[m])]
            ax.plot(xy[k, 1], xy[k, 0], "k+", ms=6)
            ax.annotate(f"{name}\n{value[k]:.0f}", (xy[k, 1], xy[k, 0]), fontsize=6, color="k", ha="left")
    ax.set_aspect("equal")
    ax.set_xlabel("medial - lateral (mm)")
    ax.set_ylabel("posterior - anterior (mm)")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
