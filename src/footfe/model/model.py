"""The model: plain data, validated on construction, knowing nothing of how it is solved.

Units: mm, N, MPa, s. Degrees of freedom are numbered ``3 * node_index + dof`` with dof 0, 1, 2
for the x, y, z displacement (ABAQUS DOF 1, 2, 3). Indices are 0-based positions in ``Model.nodes``;
the deck's own labels are kept in ``node_labels`` / ``element_labels`` for output.

Example
-------
>>> import numpy as np
>>> from footfe.materials.elastic import LinearElastic
>>> nodes = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
>>> block = SolidBlock("cube", np.array([[0, 1, 2, 3]]), LinearElastic(1000.0, 0.3))
>>> step = Step("load", boundary=Boundary.fixed([0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]),
...             loads=NodalLoads(np.array([9]), np.array([1.0])))
>>> model = Model(nodes, solid_blocks=[block], steps=[step])
>>> model.n_dof
12
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from footfe.errors import ModelError

#: ABAQUS C3D4 faces S1..S4 as local node triples in ABAQUS's order (1-2-3, 1-4-2, 2-4-3, 3-4-1); for
#: a positively oriented tet their right-hand normals point into the element (contact orients
#: master facets outward itself, footfe.contact.nts.orient_outward).
C3D4_FACES = np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [2, 3, 0]])


def _int_array(a: Any, ndim: int, name: str) -> np.ndarray:
    arr = np.asarray(a)
    if arr.size == 0:
        return np.zeros((0,) * ndim, np.int64) if ndim == 1 or arr.ndim != ndim else arr.astype(np.int64)
    if arr.ndim != ndim or (arr.size and not np.issubdtype(arr.dtype, np.integer)):
        raise ModelError(f"{name} must be a {ndim}-D integer array, got shape {arr.shape} dtype {arr.dtype}")
    return arr.astype(np.int64, copy=False)


def _set_connectivity(block, kind: str, n_nodes: int) -> None:
    """Validate and store a block's (m, n_nodes) connectivity and optional labels (frozen dataclass)."""
    el = _int_array(block.elements, 2, f"{kind} block {block.name!r} elements")
    if el.shape[1] != n_nodes:
        raise ModelError(f"{kind} block {block.name!r}: {block.element_type} elements need {n_nodes} nodes, got {el.shape[1]}")
    object.__setattr__(block, "elements", el)
    if block.labels is not None:  # None: the Model numbers the elements after the previous blocks
        labels = _int_array(block.labels, 1, "labels")
        if len(labels) != len(el):
            raise ModelError(f"{kind} block {block.name!r}: {len(labels)} labels for {len(el)} elements")
        object.__setattr__(block, "labels", labels)


def tet_volumes(nodes: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Signed volumes (mm^3) of 4-node tetrahedra, positive for ABAQUS C3D4 node order."""
    x = nodes[tets]
    return np.einsum("ij,ij->i", np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), x[:, 3] - x[:, 0]) / 6.0


@dataclass(frozen=True, eq=False)
class SolidBlock:
    """4-node linear tetrahedra (ABAQUS C3D4) of one material.

    ``elements``: (m, 4) node indices; ``labels``: (m,) element labels (default: numbered by the
    Model after the labels of the blocks before it).
    """

    name: str
    elements: np.ndarray
    material: Any
    labels: np.ndarray | None = None
    element_type: str = "C3D4"

    def __post_init__(self) -> None:
        _set_connectivity(self, "solid", 4)
        for attr in ("stress_tangent", "energy"):
            if not hasattr(self.material, attr):
                raise ModelError(f"solid block {self.name!r}: material {self.material!r} is not a solid material")


@dataclass(frozen=True, eq=False)
class TrussBlock:
    """Trusses of one material and cross-section ``area`` (mm^2): 2-node (ABAQUS T3D2), or with
    each end spread over a patch of nodes (a T3D2 between two reference nodes, each tied to its
    patch by ABAQUS's *COUPLING, *DISTRIBUTING, WEIGHTING METHOD=UNIFORM).

    ``weights`` (m, k), with ``elements`` (m, k): the element's chord is
    x_b - x_a = sum_i weights_i x_i, negative weights (summing to -1) on its first end's nodes and
    positive ones (summing to 1) on its second's; a weight of 0 pads a shorter patch. Its axial
    force N then pulls node i by -weights_i N n: each end's share of the force spread over its patch
    with the same resultant and no moment about the patch's centroid. None: the 2-node truss, (-1, 1).

    >>> import numpy as np
    >>> from footfe.materials.truss import TrussElastic
    >>> b = TrussBlock("lig", [[0, 1, 2]], TrussElastic(100.0), 1.0, weights=[[-0.5, -0.5, 1.0]])
    >>> b.chord(np.array([[0.0, 0, 0], [0, 2, 0], [0, 1, 3]])).tolist()
    [[0.0, 0.0, 3.0]]
    """

    name: str
    elements: np.ndarray
    material: Any
    area: float
    labels: np.ndarray | None = None
    element_type: str = "T3D2"
    weights: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.weights is None:
            _set_connectivity(self, "truss", 2)
        else:
            el = _int_array(self.elements, 2, f"truss block {self.name!r} elements")
            _set_connectivity(self, "truss", el.shape[1])
            w = np.asarray(self.weights, float)
            if w.shape != self.elements.shape or not np.isfinite(w).all():
                raise ModelError(f"truss block {self.name!r}: weights need the elements' shape {self.elements.shape} "
                                 f"and finite values, got {w.shape}")
            ends = np.stack([np.where(w < 0, w, 0.0).sum(axis=1), np.where(w > 0, w, 0.0).sum(axis=1)], axis=1)
            if not np.allclose(ends, [-1.0, 1.0], atol=1e-9):
                bad = int(np.flatnonzero(~np.isclose(ends, [-1.0, 1.0], atol=1e-9).all(axis=1))[0])
                raise ModelError(f"truss block {self.name!r}: element {bad}'s end weights sum to {ends[bad].tolist()}; "
                                 "each end's must sum to 1 (negative on the first end, positive on the second)")
            object.__setattr__(self, "weights", w)
        if not (np.isfinite(self.area) and self.area > 0):
            raise ModelError(f"truss block {self.name!r}: cross-section area must be > 0 mm^2, got {self.area}")
        if not hasattr(self.material, "axial_force"):
            raise ModelError(f"truss block {self.name!r}: material {self.material!r} is not a truss material")

    @property
    def signed_weights(self) -> np.ndarray:
        """(m, k) weights of the chord x_b - x_a = sum_i w_i x_i ((-1, 1) for 2-node trusses)."""
        if self.weights is not None:
            return self.weights
        return np.broadcast_to(np.array([-1.0, 1.0]), self.elements.shape)

    def chord(self, x: np.ndarray) -> np.ndarray:
        """(m, 3) end-to-end vectors x_b - x_a of the elements at node positions ``x`` (n, 3)."""
        return np.einsum("mk,mki->mi", self.signed_weights, np.asarray(x)[self.elements])

    @property
    def end_nodes(self) -> np.ndarray:
        """(m, 2) one node of each end, its patch's first (a 2-node truss's own nodes): the line
        drawn for the element in VTU output."""
        if self.weights is None:
            return self.elements
        rows = np.arange(len(self.elements))
        return np.stack([self.elements[rows, np.argmax(self.weights < 0, axis=1)],
                         self.elements[rows, np.argmax(self.weights > 0, axis=1)]], axis=1)


@dataclass(frozen=True, eq=False)
class Boundary:
    """Prescribed displacements (mm) reached at the end of a step: node indices, dofs (0-2), values."""

    nodes: np.ndarray
    dofs: np.ndarray
    values: np.ndarray

    @classmethod
    def fixed(cls, nodes, dofs) -> "Boundary":
        nodes = np.asarray(nodes, dtype=np.int64)
        return cls(nodes, np.asarray(dofs, dtype=np.int64), np.zeros(len(nodes)))

    @classmethod
    def empty(cls) -> "Boundary":
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))

    def __post_init__(self) -> None:
        n = _int_array(self.nodes, 1, "boundary nodes")
        d = _int_array(self.dofs, 1, "boundary dofs")
        v = np.asarray(self.values, dtype=float).reshape(-1)
        if not (len(n) == len(d) == len(v)):
            raise ModelError(f"boundary: {len(n)} nodes, {len(d)} dofs, {len(v)} values must have equal length")
        if np.any((d < 0) | (d > 2)):
            raise ModelError("boundary: displacement DOFs must be 1, 2 or 3 (0-2 internally); rotations do not exist on C3D4/T3D2")
        if not np.all(np.isfinite(v)):
            raise ModelError("boundary: prescribed values must be finite numbers")
        object.__setattr__(self, "nodes", n)
        object.__setattr__(self, "dofs", d)
        object.__setattr__(self, "values", v)

    @property
    def global_dofs(self) -> np.ndarray:
        return 3 * self.nodes + self.dofs


@dataclass(frozen=True, eq=False)
class NodalLoads:
    """Concentrated forces (N) on global DOFs (3*node + dof), reached at the end of the step."""

    dofs: np.ndarray
    values: np.ndarray

    @classmethod
    def empty(cls) -> "NodalLoads":
        return cls(np.zeros(0, np.int64), np.zeros(0))

    def __post_init__(self) -> None:
        d = _int_array(self.dofs, 1, "load dofs")
        v = np.asarray(self.values, dtype=float).reshape(-1)
        if len(d) != len(v):
            raise ModelError(f"loads: {len(d)} dofs but {len(v)} values")
        if not np.all(np.isfinite(v)):
            raise ModelError("loads: force values must be finite numbers")
        object.__setattr__(self, "dofs", d)
        object.__setattr__(self, "values", v)

    def vector(self, n_dof: int) -> np.ndarray:
        f = np.zeros(n_dof)
        np.add.at(f, self.dofs, self.values)
        return f


@dataclass(frozen=True)
class Incrementation:
    """ABAQUS *STATIC data line: initial increment, step time, minimum and maximum increment."""

    initial: float = 1.0
    period: float = 1.0
    minimum: float = 1e-5
    maximum: float = 1.0
    max_increments: int = 100  # *STEP, INC=

    def __post_init__(self) -> None:
        if not (0 < self.minimum <= self.initial <= self.period) or self.maximum < self.minimum:
            raise ModelError(
                f"step incrementation must satisfy 0 < minimum ({self.minimum}) <= initial ({self.initial}) "
                f"<= period ({self.period}) and maximum ({self.maximum}) >= minimum"
            )


@dataclass(frozen=True, eq=False)
class Step:
    """A quasi-static step. ``boundary`` and ``loads`` are the complete set active at the end of the
    step (carry-over from earlier steps already resolved); values ramp linearly over the step from
    their values at the end of the previous step (ABAQUS *STATIC default, AMPLITUDE=RAMP)."""

    name: str
    boundary: Boundary = field(default_factory=Boundary.empty)
    loads: NodalLoads = field(default_factory=NodalLoads.empty)
    incrementation: Incrementation = field(default_factory=Incrementation)
    nlgeom: bool = True
    #: ABAQUS's *SOLUTION TECHNIQUE for this step ("full newton" / "quasi-newton", REFORM KERNEL);
    #: None: the solver's options decide
    technique: str | None = None
    reform_kernel: int | None = None


@dataclass(frozen=True, eq=False)
class Surface:
    """A surface as triangle facets (k, 3) of node indices, outward normals by right-hand rule."""

    name: str
    triangles: np.ndarray

    def __post_init__(self) -> None:
        tri = _int_array(self.triangles, 2, f"surface {self.name!r}")
        if tri.size and tri.shape[1] != 3:
            raise ModelError(f"surface {self.name!r}: facets must be triangles (k, 3)")
        object.__setattr__(self, "triangles", tri.reshape(-1, 3))


@dataclass(frozen=True, eq=False)
class Model:
    """Nodes, element blocks, named sets and surfaces, and steps. Validated on construction."""

    nodes: np.ndarray
    solid_blocks: list[SolidBlock] = field(default_factory=list)
    truss_blocks: list[TrussBlock] = field(default_factory=list)
    steps: list[Step] = field(default_factory=list)
    node_labels: np.ndarray | None = None
    node_sets: dict[str, np.ndarray] = field(default_factory=dict)
    element_sets: dict[str, list[tuple[str, np.ndarray]]] = field(default_factory=dict)
    surfaces: dict[str, Surface] = field(default_factory=dict)
    contact_pairs: list = field(default_factory=list)  # footfe.contact pair definitions
    heading: str = ""
    check_unreferenced: bool = True

    def __post_init__(self) -> None:
        x = np.asarray(self.nodes, dtype=float)
        if x.ndim != 2 or x.shape[1] != 3:
            raise ModelError(f"nodes must be an (n, 3) array of coordinates in mm, got shape {x.shape}")
        if not np.all(np.isfinite(x)):
            bad = np.flatnonzero(~np.all(np.isfinite(x), axis=1))[:5]
            raise ModelError(f"node coordinates must be finite; nodes at positions {bad.tolist()} are not")
        object.__setattr__(self, "nodes", x)
        n = len(x)
        labels = np.arange(1, n + 1) if self.node_labels is None else _int_array(self.node_labels, 1, "node labels")
        if len(labels) != n:
            raise ModelError(f"{len(labels)} node labels for {n} nodes")
        if len(np.unique(labels)) != n:
            raise ModelError("node labels must be unique; a label is used twice")
        object.__setattr__(self, "node_labels", labels)
        if not self.solid_blocks and not self.truss_blocks:
            raise ModelError("the model has no elements; add at least one C3D4 or T3D2 block")
        names = [b.name for b in self.blocks]
        if len(set(names)) != len(names):
            raise ModelError(f"element block names must be unique, got {names}")
        for b in self.blocks:
            if b.elements.size and (b.elements.min() < 0 or b.elements.max() >= n):
                raise ModelError(f"block {b.name!r} references nodes that do not exist (index outside 0..{n - 1})")
        next_label = 1 + max((int(b.labels.max()) for b in self.blocks if b.labels is not None and len(b.labels)), default=0)
        for b in self.blocks:
            if b.labels is None:
                object.__setattr__(b, "labels", np.arange(next_label, next_label + len(b.elements)))
                next_label += len(b.elements)
        all_labels = np.concatenate([b.labels for b in self.blocks])
        if len(np.unique(all_labels)) != len(all_labels):
            raise ModelError("element labels must be unique across all blocks; a label is used twice")
        for b in self.solid_blocks:
            vol = tet_volumes(x, b.elements)
            scale = np.maximum(np.ptp(x[b.elements], axis=1).max(axis=1), 1e-300) ** 3
            bad = vol <= 1e-12 * scale
            if np.any(bad):
                which = b.labels[bad][:10].tolist()
                kind = "inverted (negative volume)" if np.any(vol[bad] < 0) else "zero-volume"
                raise ModelError(
                    f"block {b.name!r}: {int(bad.sum())} {kind} C3D4 element(s), labels {which}...; "
                    "C3D4 nodes must be ordered so that (x2-x1)x(x3-x1).(x4-x1) > 0 — swap two nodes of "
                    "inverted elements, and remove or re-mesh degenerate ones"
                )
        for name, idx in self.node_sets.items():
            idx = _int_array(idx, 1, f"node set {name!r}")
            if idx.size and (idx.min() < 0 or idx.max() >= n):
                raise ModelError(f"node set {name!r} references nodes that do not exist")
            self.node_sets[name] = idx
        for s in self.surfaces.values():
            if s.triangles.size and (s.triangles.min() < 0 or s.triangles.max() >= n):
                raise ModelError(f"surface {s.name!r} references nodes that do not exist")
        if self.check_unreferenced:
            used = np.zeros(n, bool)
            for b in self.blocks:
                used[b.elements.ravel()] = True
            if not used.all():
                bad = self.node_labels[~used]
                raise ModelError(
                    f"{len(bad)} node(s) belong to no element (labels {bad[:10].tolist()}...): their stiffness "
                    "is zero and the system would be singular; delete them or attach them to elements"
                )
        for st in self.steps:
            self._check_step(st)

    def _check_step(self, step: Step) -> None:
        n = len(self.nodes)
        b = step.boundary
        if b.nodes.size and (b.nodes.min() < 0 or b.nodes.max() >= n):
            raise ModelError(f"step {step.name!r}: a boundary condition names a node that does not exist")
        g = b.global_dofs
        order = np.argsort(g, kind="stable")
        gs, vs = g[order], b.values[order]
        dup = np.flatnonzero(gs[1:] == gs[:-1])
        clash = dup[np.abs(vs[dup + 1] - vs[dup]) > 1e-12 * (1 + np.abs(vs[dup]))]
        if clash.size:
            node = self.node_labels[gs[clash[0]] // 3]
            raise ModelError(
                f"step {step.name!r}: node {node} DOF {gs[clash[0]] % 3 + 1} is prescribed twice with different "
                f"values ({vs[clash[0]]} and {vs[clash[0] + 1]}): over-constrained; keep one *BOUNDARY line"
            )
        if step.loads.dofs.size and (step.loads.dofs.min() < 0 or step.loads.dofs.max() >= 3 * n):
            raise ModelError(f"step {step.name!r}: a load names a DOF that does not exist")

    @property
    def blocks(self) -> list:
        return [*self.solid_blocks, *self.truss_blocks]

    @property
    def n_nodes(self) -> int:
        return len(self.nodes)

    @property
    def n_dof(self) -> int:
        return 3 * len(self.nodes)

    def node_index(self, labels) -> np.ndarray:
        """Positions of node labels; unknown labels raise ModelError naming them."""
        labels = np.asarray(labels, dtype=np.int64)
        order = np.argsort(self.node_labels)
        pos = np.searchsorted(self.node_labels, labels, sorter=order)
        pos = np.clip(pos, 0, len(order) - 1)
        idx = order[pos]
        bad = self.node_labels[idx] != labels
        if np.any(bad):
            raise ModelError(f"unknown node label(s) {labels[bad][:10].tolist()}")
        return idx
