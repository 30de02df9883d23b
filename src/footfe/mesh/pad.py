"""The foam pad: a flat slab under the foot, meshed as its own tet body (mm).

The pad covers the plantar skin's footprint (its x-y bounding box plus ``margin``), its top face at
the lowest plantar point (the foot rests on it), its bottom on the rigid ground plane
``z = ground_z = top - thickness``. Structured: a regular grid of hexahedra, each split into 6 tets
along its main diagonal (Kuhn subdivision, conforming between neighbours), all positively oriented.

Example
-------
>>> from footfe.mesh.pad import make_pad
>>> pad = make_pad((0.0, 0.0, 100.0, 50.0), top_z=0.0, thickness=6.8, size=5.0)
>>> bool((pad.volumes() > 0).all()), sorted(pad.surfaces)
(True, ['pad_bottom', 'pad_top'])
"""

from __future__ import annotations

from itertools import permutations

import numpy as np

from footfe.errors import ModelError
from footfe.geometry import labels as L
from footfe.mesh.tetmesh import TetMesh, tet_volumes


#: elements through the pad's thickness. On one coarse push-off mesh 6 layers instead of 3 moved
#: every region's peak pressure by under 0.4 % (MTH2 193.3 -> 193.7 kPa), its peak shear by under
#: 1.1 %, the TMF found by 0.6 N, with the same 67 iterations (session 23). The standard pad (2 mm
#: in plane) had 6, one 1.13 mm each: 69.5k of the model's 286.5k equations and 30 % of PARDISO's
#: factorisation (6.9 s against 4.9 s without the pad's rows, on a tangent of that model)
PAD_LAYERS = 3


def make_pad(footprint: tuple[float, float, float, float], top_z: float, thickness: float = 6.8,
             size: float = 2.5, layers: int | None = None) -> TetMesh:
    """Mesh a pad over ``footprint = (xmin, ymin, xmax, ymax)`` (mm) with its top at ``top_z``.

    ``size``: in-plane element edge (mm); ``layers``: elements through the thickness (default
    ``PAD_LAYERS``).
    """
    xmin, ymin, xmax, ymax = (float(v) for v in footprint)
    if not (thickness > 0 and size > 0 and xmax > xmin and ymax > ymin):
        raise ModelError(f"pad needs thickness > 0, size > 0 and a non-empty footprint; got "
                         f"thickness={thickness}, size={size}, footprint={footprint}")
    nx = max(1, int(np.ceil((xmax - xmin) / size)))
    ny = max(1, int(np.ceil((ymax - ymin) / size)))
    nz = layers or PAD_LAYERS
    xs = np.linspace(xmin, xmax, nx + 1)
    ys = np.linspace(ymin, ymax, ny + 1)
    zs = np.linspace(top_z - thickness, top_z, nz + 1)
    X, Y, Z = np.meshgrid(xs, ys, zs, indexing="ij")
    nodes = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    nid = np.arange(nodes.shape[0]).reshape(nx + 1, ny + 1, nz + 1)
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    i, j, k = i.ravel(), j.ravel(), k.ravel()
    tets = []
    for perm in permutations(range(3)):
        corner = np.zeros(3, int)
        verts = [nid[i, j, k]]
        for ax in perm:
            corner[ax] = 1
            verts.append(nid[i + corner[0], j + corner[1], k + corner[2]])
        tets.append(np.stack(verts, axis=1))
    tets = np.concatenate(tets)
    v = tet_volumes(nodes, tets)
    tets[v < 0] = tets[v < 0][:, [0, 2, 1, 3]]
    # boundary quads -> triangles, outward
    def quads(k_):
        a = nid[:-1, :-1, k_].ravel()
        b = nid[1:, :-1, k_].ravel()
        c = nid[1:, 1:, k_].ravel()
        d = nid[:-1, 1:, k_].ravel()
        return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    top = quads(nz)                   # counter-clockwise seen from above: normal +z
    bottom = quads(0)[:, [0, 2, 1]]   # normal -z
    mesh = TetMesh(nodes, tets.astype(np.int64), np.full(len(tets), L.PAD, np.int32),
                   surfaces={"pad_top": top.astype(np.int64), "pad_bottom": bottom.astype(np.int64)},
                   info={"ground_z": float(top_z - thickness), "thickness_mm": float(thickness),
                         "footprint_mm": [xmin, ymin, xmax, ymax], "size_mm": float(size), "layers": int(nz)})
    mesh.node_sets = {k_: np.unique(v_) for k_, v_ in mesh.surfaces.items()}
    return mesh


def pad_for_foot(foot: TetMesh, thickness: float = 6.8, margin: float = 10.0, size: float = 2.5) -> TetMesh:
    """A pad under ``foot``: the footprint of its ``plantar_skin`` plus ``margin``, top at the lowest
    plantar point."""
    tri = foot.surfaces.get("plantar_skin")
    if tri is None or len(tri) == 0:
        raise ModelError("the foot mesh has no 'plantar_skin' surface; build it with footfe.mesh.tetmesh")
    p = foot.nodes[np.unique(tri)]
    lo, hi = p.min(axis=0), p.max(axis=0)
    return make_pad((lo[0] - margin, lo[1] - margin, hi[0] + margin, hi[1] + margin), float(lo[2]),
                    thickness, size)
