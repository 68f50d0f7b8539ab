"""Obstacles the controller avoids (world ENU, metres).

Each shape owns everything shape-specific: validation (in its constructor), :meth:`~Shape.from_dict`
for scenario files, :meth:`~Shape.pack` into the kernel struct, :meth:`~Shape.distance` in NumPy,
:meth:`~Shape.side_passed` for the result tables and :meth:`~Shape.draw` for Rerun. Adding a shape
means one class here, one ``kind`` in ``kernels/costs.py`` and its distance there.
"""

from __future__ import annotations

import abc
import dataclasses

import numpy as np
import warp as wp

from . import checks
from .kernels import costs


def _point(name: str, value) -> np.ndarray:
    if isinstance(value, (str, bytes)) or any(isinstance(v, (str, bytes)) for v in np.ravel(np.asarray(value, dtype=object))):
        raise TypeError(f"{name} must be a 3-vector of numbers (not text), got {value!r}")
    try:
        p = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a 3-vector of numbers, got {value!r}") from exc
    if p.shape != (3,) or not np.all(np.isfinite(p)) or any(isinstance(v, bool) for v in np.ravel(value)):
        raise ValueError(f"{name} must be a finite 3-vector (m), got {value!r}")
    return p


def _z_to(axis: np.ndarray) -> np.ndarray:
    """xyzw quaternion rotating +z onto the unit vector ``axis``."""
    z = np.array([0.0, 0.0, 1.0])
    c = np.cross(z, axis)
    d = float(np.dot(z, axis))
    if d < -1.0 + 1e-9:
        return np.array([1.0, 0.0, 0.0, 0.0])
    q = np.array([c[0], c[1], c[2], 1.0 + d])
    return q / np.linalg.norm(q)


OBSTACLE_COLOR = (200, 80, 60, 160)


class Shape(abc.ABC):
    """A solid obstacle."""

    kind: str  # the ``type`` key of scenario files
    keys: tuple[str, ...]  # the other keys of scenario files

    @classmethod
    def from_dict(cls, entry: dict, where: str) -> Shape:
        """The shape from a scenario file entry (``type`` plus :attr:`keys`); ValueError naming ``where``."""
        expected = {"type", *cls.keys}
        if set(entry) != expected:
            raise ValueError(f"{where} ({cls.kind}) needs exactly the keys {sorted(expected)}, got {sorted(entry)}")
        try:
            return cls(**{k: entry[k] for k in cls.keys})
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: {exc}") from None

    @abc.abstractmethod
    def distance(self, points) -> np.ndarray:
        """Distance (m) from points (..., 3) to the solid; negative inside (minus the penetration depth)."""

    @abc.abstractmethod
    def pack(self) -> costs.Obstacle:
        """The kernel struct."""

    @abc.abstractmethod
    def side_passed(self, path: np.ndarray) -> str:
        """How a path (N, 3) passes the obstacle: "left"/"right" (+y/-y) or "above"/"below"."""

    @abc.abstractmethod
    def draw(self, rr):
        """The Rerun archetype that draws it (``rr`` is the imported ``rerun`` module)."""


@dataclasses.dataclass(frozen=True)
class Cylinder(Shape):
    """Solid finite cylinder between end points ``p1`` and ``p2`` (m) with ``radius`` (m)."""

    p1: np.ndarray
    p2: np.ndarray
    radius: float
    kind = "cylinder"
    keys = ("p1", "p2", "radius")

    def __post_init__(self):
        object.__setattr__(self, "p1", _point("p1", self.p1))
        object.__setattr__(self, "p2", _point("p2", self.p2))
        object.__setattr__(self, "radius", checks.positive("radius (m)", self.radius))
        if np.linalg.norm(self.p2 - self.p1) < 1e-9:
            raise ValueError("p1 and p2 of a Cylinder must differ (the axis has zero length)")

    @property
    def axis(self) -> np.ndarray:
        e = self.p2 - self.p1
        return e / np.linalg.norm(e)

    def distance(self, points) -> np.ndarray:
        x = np.asarray(points, dtype=np.float64)
        length = np.linalg.norm(self.p2 - self.p1)
        a = self.axis
        d = x - self.p1
        s = d @ a
        rho = np.linalg.norm(d - s[..., None] * a, axis=-1)
        ds = np.maximum(np.maximum(-s, s - length), 0.0)
        dr = np.maximum(rho - self.radius, 0.0)
        inside = -np.minimum(np.minimum(self.radius - rho, s), length - s)
        return np.where((ds > 0) | (dr > 0), np.hypot(ds, dr), inside)

    def pack(self) -> costs.Obstacle:
        o = costs.Obstacle()
        o.kind, o.p1, o.p2, o.radius = int(costs.CYLINDER), wp.vec3(*self.p1), wp.vec3(*self.p2), self.radius
        return o

    def side_passed(self, path: np.ndarray) -> str:
        a = self.axis
        d = path[int(np.argmin(self.distance(path)))] - self.p1
        offset = d - (d @ a) * a
        if abs(a[2]) > 0.7:  # vertical
            return "left" if offset[1] > 0 else "right"
        return "above" if offset[2] > 0 else "below"

    def draw(self, rr):
        return rr.Cylinders3D(
            lengths=[float(np.linalg.norm(self.p2 - self.p1))], radii=[self.radius],
            centers=[(self.p1 + self.p2) / 2], quaternions=[_z_to(self.axis)], colors=[OBSTACLE_COLOR],
        )  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Sphere(Shape):
    """Solid sphere with ``center`` (m) and ``radius`` (m)."""

    center: np.ndarray
    radius: float
    kind = "sphere"
    keys = ("center", "radius")

    def __post_init__(self):
        object.__setattr__(self, "center", _point("center", self.center))
        object.__setattr__(self, "radius", checks.positive("radius (m)", self.radius))

    def distance(self, points) -> np.ndarray:
        return np.linalg.norm(np.asarray(points, dtype=np.float64) - self.center, axis=-1) - self.radius

    def pack(self) -> costs.Obstacle:
        o = costs.Obstacle()
        o.kind, o.p1, o.p2, o.radius = int(costs.SPHERE), wp.vec3(*self.center), wp.vec3(*self.center), self.radius
        return o

    def side_passed(self, path: np.ndarray) -> str:
        offset = path[int(np.argmin(self.distance(path)))] - self.center
        if abs(offset[2]) < np.hypot(offset[0], offset[1]):
            return "left" if offset[1] > 0 else "right"
        return "above" if offset[2] > 0 else "below"

    def draw(self, rr):
        return rr.Ellipsoids3D(centers=[self.center], half_sizes=[[self.radius] * 3], colors=[OBSTACLE_COLOR])


SHAPES: dict[str, type[Shape]] = {cls.kind: cls for cls in (Cylinder, Sphere)}


def check_obstacles(obstacles) -> tuple[Shape, ...]:
    """``obstacles`` as a tuple of shapes; TypeError naming the bad entry otherwise."""
    if isinstance(obstacles, (Shape, str, bytes, dict)):
        raise TypeError(f"obstacles must be a sequence of {' or '.join(c.__name__ for c in SHAPES.values())}")
    try:
        items = tuple(obstacles)
    except TypeError as exc:
        raise TypeError(f"obstacles must be a sequence of {' or '.join(c.__name__ for c in SHAPES.values())}") from exc
    for i, ob in enumerate(items):
        if not isinstance(ob, Shape):
            names = " or ".join(c.__name__ for c in SHAPES.values())
            raise TypeError(f"obstacles[{i}] must be a {names}, got {type(ob).__name__}")
    return items


def from_dict(entry, where: str) -> Shape:
    """A shape from a scenario file entry ``{"type": <kind>, ...}``."""
    if not isinstance(entry, dict) or entry.get("type") not in SHAPES:
        raise ValueError(f"{where} must be an object with type {' or '.join(map(repr, SHAPES))}, got {entry!r}")
    return SHAPES[entry["type"]].from_dict(entry, where)


def pack(obstacles, capacity: int) -> wp.array:
    """The shapes as a host array of ``capacity`` kernel structs (unused slots zero), to copy into a
    device buffer that the kernels read with a separate count."""
    items = check_obstacles(obstacles)
    if len(items) > capacity:
        raise ValueError(f"{len(items)} obstacles exceed the capacity of {capacity} (MPPIConfig.max_obstacles)")
    rows = [ob.pack() for ob in items] + [costs.Obstacle() for _ in range(capacity - len(items))]
    return wp.array(rows, dtype=costs.Obstacle, device="cpu")


HULL_SAMPLES_PER_EDGE = 9  # grid points along each edge of every hull face


def box_surface_points(size, center, per_edge: int = HULL_SAMPLES_PER_EDGE) -> np.ndarray:
    """(P, 3) points on the surface of a box of ``size`` (length, width, height, m) centred at ``center``
    (body frame): a ``per_edge`` x ``per_edge`` grid on each of its six faces, edges and corners included.

    The largest distance from a surface point to the nearest sample is half a grid cell's diagonal,
    ``0.5 * hypot(a, b) / (per_edge - 1)`` for a face of sides a and b (0.12 m on the RexROV2's largest
    face with 9 points an edge): the hull clearance of :func:`hull_clearance` over-estimates the true
    box-to-obstacle distance by at most that much.
    """
    half = np.asarray(size, float) / 2
    g = np.linspace(-1.0, 1.0, per_edge)
    u, v = (a.ravel() for a in np.meshgrid(g, g))
    faces = []
    for axis in range(3):
        i, j = [a for a in range(3) if a != axis]
        for sign in (-1.0, 1.0):
            f = np.empty((len(u), 3))
            f[:, axis], f[:, i], f[:, j] = sign, u, v
            faces.append(f)
    return np.unique(np.concatenate(faces), axis=0) * half + np.asarray(center, float)


def hull_clearance(obstacles, states, hull_points: np.ndarray) -> np.ndarray:
    """(N,) smallest distance (m) between the vehicle's hull, sampled by ``hull_points`` (P, 3) in the body
    frame (:func:`box_surface_points`), and any obstacle, for states (N, 13); negative when a sample lies
    inside an obstacle; inf without obstacles."""
    x = np.asarray(states, dtype=np.float64)
    if not obstacles:
        return np.full(len(x), np.inf)
    return np.min(clearance(obstacles, hull_points_world(x, hull_points)), axis=1)


def hull_points_world(states, hull_points: np.ndarray) -> np.ndarray:
    """(N, P, 3) world positions (m) of the body points ``hull_points`` (P, 3) for states (N, 13)."""
    x = np.asarray(states, dtype=np.float64)
    q = x[:, 3:7] / np.linalg.norm(x[:, 3:7], axis=1, keepdims=True)
    qv, w = q[:, None, :3], q[:, None, 3:]
    p = np.broadcast_to(hull_points, (len(x), *hull_points.shape))
    t = 2.0 * np.cross(qv, p)  # rotate body points by q: p + w t + qv x t
    return x[:, None, :3] + p + w * t + np.cross(qv, t)


def clearance(obstacles, points) -> np.ndarray:
    """Smallest distance (m) from each point (..., 3) to any obstacle surface; inf without obstacles."""
    pts = np.asarray(points, dtype=np.float64)
    if not obstacles:
        return np.full(pts.shape[:-1], np.inf)
    return np.min([ob.distance(pts) for ob in obstacles], axis=0)
