"""Vectorised signed-distance primitives (mm) used to build the phantom.

Each primitive evaluates on broadcastable coordinate arrays ``x, y, z`` (e.g. an open grid of shapes
``(nx,1,1), (1,ny,1), (1,1,nz)``) and returns a float32 array: negative inside, positive outside, in
mm. Sphere, round cone, rounded box and capped cylinder are exact distances; the ellipsoid is the
usual first-order approximation (exact on the surface, good within a few mm of it). Intersection and
difference (``max(a, b)``, ``max(a, -b)``) are exact on the surface and bounds elsewhere; they make
congruent joints, e.g. a tibial mortise cut by the talar trochlea's own cylinder.

Example
-------
>>> import numpy as np
>>> from footfe.geometry.sdf import Sphere
>>> float(Sphere((0, 0, 0), 2.0).sdf(np.array(3.0), np.array(0.0), np.array(0.0)))
1.0
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def frame(axis, roll_deg: float = 0.0) -> np.ndarray:
    """Orthonormal 3x3 frame whose first column is ``axis``; columns are the local x, y, z axes.

    The local y axis is horizontal (perpendicular to world z) before ``roll_deg`` turns it about
    ``axis``.
    """
    ex = np.asarray(axis, float)
    ex = ex / np.linalg.norm(ex)
    ref = np.array([0.0, 0.0, 1.0]) if abs(ex[2]) < 0.95 else np.array([1.0, 0.0, 0.0])
    ey = np.cross(ref, ex)
    ey /= np.linalg.norm(ey)
    ez = np.cross(ex, ey)
    if roll_deg:
        c, s = np.cos(np.radians(roll_deg)), np.sin(np.radians(roll_deg))
        ey, ez = c * ey + s * ez, -s * ey + c * ez
    return np.stack([ex, ey, ez], axis=1)


def direction(pitch_deg: float, yaw_deg: float = 0.0) -> np.ndarray:
    """Unit vector pointing anteriorly (+x), raised by ``pitch_deg`` (+ = up) and turned by
    ``yaw_deg`` towards +y (medial for a right foot)."""
    p, w = np.radians(pitch_deg), np.radians(yaw_deg)
    return np.array([np.cos(p) * np.cos(w), np.cos(p) * np.sin(w), np.sin(p)])


class Primitive:
    """Base class: ``sdf(x, y, z)`` and an axis-aligned bounding box ``bounds()`` (mm)."""

    def sdf(self, x, y, z) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - interface
        raise NotImplementedError


@dataclass
class Sphere(Primitive):
    centre: tuple
    radius: float

    def sdf(self, x, y, z):
        c = [float(v) for v in self.centre]
        return (np.sqrt((x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2) - float(self.radius)).astype(np.float32)

    def bounds(self):
        c = np.asarray(self.centre, float)
        return c - self.radius, c + self.radius


@dataclass
class RoundCone(Primitive):
    """Capsule with radius ``ra`` at ``a`` and ``rb`` at ``b`` (exact distance, I. Quilez's form)."""

    a: tuple
    b: tuple
    ra: float
    rb: float

    def sdf(self, x, y, z):
        a, b = np.asarray(self.a, float), np.asarray(self.b, float)
        ba = (b - a).tolist()
        a = a.tolist()
        l2 = float(sum(v * v for v in ba))
        rr = float(self.ra - self.rb)
        a2 = l2 - rr * rr
        il2 = 1.0 / l2
        px, py, pz = x - a[0], y - a[1], z - a[2]
        yy = px * ba[0] + py * ba[1] + pz * ba[2]
        zz = yy - l2
        x2 = np.maximum(l2 * (l2 * (px * px + py * py + pz * pz) - yy * yy), 0.0)
        y2 = yy * yy * l2
        z2 = zz * zz * l2
        k = float(np.sign(rr) * rr * rr) * x2
        ra, rb = float(self.ra), float(self.rb)
        d_b = np.sqrt(x2 + z2) * il2 - rb
        d_a = np.sqrt(x2 + y2) * il2 - ra
        d_m = (np.sqrt(x2 * (a2 * il2)) + yy * rr) * il2 - ra
        out = np.where(np.sign(zz) * a2 * z2 > k, d_b, np.where(np.sign(yy) * a2 * y2 < k, d_a, d_m))
        return out.astype(np.float32)

    def bounds(self):
        a, b = np.asarray(self.a, float), np.asarray(self.b, float)
        r = max(self.ra, self.rb)
        return np.minimum(a, b) - r, np.maximum(a, b) + r


def _local(x, y, z, centre, rot):
    c = [float(v) for v in centre]
    dx, dy, dz = x - c[0], y - c[1], z - c[2]
    r = np.asarray(rot, float).tolist()
    return (dx * r[0][0] + dy * r[1][0] + dz * r[2][0],
            dx * r[0][1] + dy * r[1][1] + dz * r[2][1],
            dx * r[0][2] + dy * r[1][2] + dz * r[2][2])


@dataclass
class Ellipsoid(Primitive):
    """Ellipsoid with semi-axes ``radii`` along the columns of ``rot`` (see :func:`frame`)."""

    centre: tuple
    radii: tuple
    rot: np.ndarray = field(default_factory=lambda: np.eye(3))

    def sdf(self, x, y, z):
        u, v, w = _local(x, y, z, self.centre, self.rot)
        r = [float(v) for v in self.radii]
        k0 = np.sqrt((u / r[0]) ** 2 + (v / r[1]) ** 2 + (w / r[2]) ** 2)
        k1 = np.sqrt((u / r[0] ** 2) ** 2 + (v / r[1] ** 2) ** 2 + (w / r[2] ** 2) ** 2)
        d = np.where(k1 > 1e-9, k0 * (k0 - 1.0) / np.maximum(k1, 1e-9), -min(r))
        return d.astype(np.float32)

    def bounds(self):
        c = np.asarray(self.centre, float)
        ext = np.abs(np.asarray(self.rot, float)) @ np.asarray(self.radii, float)
        return c - ext, c + ext


@dataclass
class RoundBox(Primitive):
    """Box of half-sizes ``half`` (edges rounded by ``rounding``) along the columns of ``rot``."""

    centre: tuple
    half: tuple
    rounding: float
    rot: np.ndarray = field(default_factory=lambda: np.eye(3))

    def sdf(self, x, y, z):
        u, v, w = _local(x, y, z, self.centre, self.rot)
        h = [float(v) - float(self.rounding) for v in self.half]
        qu, qv, qw = np.abs(u) - h[0], np.abs(v) - h[1], np.abs(w) - h[2]
        outside = np.sqrt(np.maximum(qu, 0) ** 2 + np.maximum(qv, 0) ** 2 + np.maximum(qw, 0) ** 2)
        inside = np.minimum(np.maximum(qu, np.maximum(qv, qw)), 0.0)
        return (outside + inside - float(self.rounding)).astype(np.float32)

    def bounds(self):
        c = np.asarray(self.centre, float)
        ext = np.abs(np.asarray(self.rot, float)) @ np.asarray(self.half, float)
        return c - ext, c + ext


@dataclass
class Cylinder(Primitive):
    """Cylinder of ``radius`` about the first column of ``rot`` through ``centre``, flat ends at
    +/- ``half_length`` along it, edges rounded by ``rounding`` (exact distance)."""

    centre: tuple
    radius: float
    half_length: float
    rounding: float = 0.0
    rot: np.ndarray = field(default_factory=lambda: np.eye(3))

    def sdf(self, x, y, z):
        u, v, w = _local(x, y, z, self.centre, self.rot)
        rr = float(self.rounding)
        qr = np.sqrt(v * v + w * w) - (float(self.radius) - rr)
        qa = np.abs(u) - (float(self.half_length) - rr)
        outside = np.sqrt(np.maximum(qr, 0) ** 2 + np.maximum(qa, 0) ** 2)
        return (outside + np.minimum(np.maximum(qr, qa), 0.0) - rr).astype(np.float32)

    def bounds(self):
        c = np.asarray(self.centre, float)
        rot = np.abs(np.asarray(self.rot, float))
        ext = rot[:, 0] * self.half_length + (rot[:, 1] + rot[:, 2]) * self.radius
        return c - ext, c + ext


@dataclass
class Intersection(Primitive):
    """Where all ``parts`` are inside: ``max`` of their distances."""

    parts: list

    def sdf(self, x, y, z):
        d = self.parts[0].sdf(x, y, z)
        for p in self.parts[1:]:
            d = np.maximum(d, p.sdf(x, y, z))
        return d

    def bounds(self):
        los, his = zip(*(p.bounds() for p in self.parts))
        return np.max(los, axis=0), np.min(his, axis=0)


@dataclass
class Difference(Primitive):
    """``base`` with ``cut`` removed: ``max(base, -cut)``; with ``k`` > 0 the smooth maximum,
    which rounds the rims where the cut meets the base's surface (radius ~``k`` mm)."""

    base: Primitive
    cut: Primitive
    k: float = 0.0

    def sdf(self, x, y, z):
        if self.k > 0:
            return -smooth_union(-self.base.sdf(x, y, z), self.cut.sdf(x, y, z), self.k)
        return np.maximum(self.base.sdf(x, y, z), -self.cut.sdf(x, y, z))

    def bounds(self):
        return self.base.bounds()


def smooth_union(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum of two distance fields (blend radius ``k`` mm; ``k=0``: plain min)."""
    if k <= 0:
        return np.minimum(a, b)
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return (b * (1 - h) + a * h - k * h * (1 - h)).astype(np.float32)


@dataclass
class Union(Primitive):
    """Smooth union of several primitives (blend radius ``k`` mm)."""

    parts: list
    k: float = 2.0

    def sdf(self, x, y, z):
        d = self.parts[0].sdf(x, y, z)
        for p in self.parts[1:]:
            d = smooth_union(d, p.sdf(x, y, z), self.k)
        return d

    def bounds(self):
        los, his = zip(*(p.bounds() for p in self.parts))
        return np.min(los, axis=0), np.max(his, axis=0)
