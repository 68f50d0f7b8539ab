"""Obstacles the controller avoids: finite cylinders of any axis and spheres (world ENU, metres)."""

from __future__ import annotations

import dataclasses

import numpy as np


def _point(name: str, value) -> np.ndarray:
    try:
        p = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a 3-vector of numbers, got {value!r}") from exc
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be a finite 3-vector (m), got {value!r}")
    return p


def _radius(value) -> float:
    try:
        r = float(value)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"radius must be a number > 0 (m), got {value!r}") from exc
    if not np.isfinite(r) or r <= 0.0:
        raise ValueError(f"radius must be a finite number > 0 (m), got {value!r}")
    return r


@dataclasses.dataclass(frozen=True)
class Cylinder:
    """Solid finite cylinder between end points ``p1`` and ``p2`` (m) with ``radius`` (m)."""

    p1: np.ndarray
    p2: np.ndarray
    radius: float

    def __post_init__(self):
        object.__setattr__(self, "p1", _point("p1", self.p1))
        object.__setattr__(self, "p2", _point("p2", self.p2))
        object.__setattr__(self, "radius", _radius(self.radius))
        if np.linalg.norm(self.p2 - self.p1) < 1e-9:
            raise ValueError("p1 and p2 of a Cylinder must differ (the axis has zero length)")

    def distance(self, points) -> np.ndarray:
        """Distance (m) from points (..., 3) to the solid cylinder; negative inside (penetration)."""
        x = np.asarray(points, dtype=np.float64)
        e = self.p2 - self.p1
        length = np.linalg.norm(e)
        a = e / length
        d = x - self.p1
        s = d @ a
        rho = np.linalg.norm(d - s[..., None] * a, axis=-1)
        ds = np.maximum(np.maximum(-s, s - length), 0.0)
        dr = np.maximum(rho - self.radius, 0.0)
        inside = -np.minimum(np.minimum(self.radius - rho, s), length - s)
        return np.where((ds > 0) | (dr > 0), np.hypot(ds, dr), inside)


@dataclasses.dataclass(frozen=True)
class Sphere:
    """Solid sphere with ``center`` (m) and ``radius`` (m)."""

    center: np.ndarray
    radius: float

    def __post_init__(self):
        object.__setattr__(self, "center", _point("center", self.center))
        object.__setattr__(self, "radius", _radius(self.radius))

    def distance(self, points) -> np.ndarray:
        """Distance (m) from points (..., 3) to the sphere surface; negative inside."""
        return np.linalg.norm(np.asarray(points, dtype=np.float64) - self.center, axis=-1) - self.radius


Obstacle = Cylinder | Sphere


def check_obstacles(obstacles) -> tuple:
    """``obstacles`` as a tuple of Cylinder/Sphere; TypeError naming the bad entry otherwise."""
    try:
        items = tuple(obstacles)
    except TypeError as exc:
        raise TypeError("obstacles must be a sequence of Cylinder or Sphere") from exc
    for i, ob in enumerate(items):
        if not isinstance(ob, (Cylinder, Sphere)):
            raise TypeError(f"obstacles[{i}] must be a Cylinder or Sphere, got {type(ob).__name__}")
    return items


def clearance(obstacles, points, vehicle_radius: float = 0.0) -> np.ndarray:
    """Smallest distance (m) from each point (..., 3) to any obstacle, minus ``vehicle_radius``."""
    pts = np.asarray(points, dtype=np.float64)
    if not obstacles:
        return np.full(pts.shape[:-1], np.inf)
    return np.min([ob.distance(pts) for ob in obstacles], axis=0) - vehicle_radius
