"""References beyond a goal: a path followed at a speed, and a timed trajectory.

A controller turns either into a desired state for every step of its horizon, on the device, each
command (``kernels/reference.py``); this module holds their validation, the polyline the kernel
reads, and the NumPy evaluation the metrics, the baselines and the recording use.

**Path** (:class:`Path`): a 3-D polyline (world ENU, m), optionally with its corners rounded by
circular arcs of ``corner_radius`` (m), followed at ``speed`` (m/s) with a heading rule: ``"along"``
(the yaw of the direction of travel) or a fixed yaw (degrees). The reference is advanced from the
vehicle's *progress*, not from the clock: each command the progress s (arc length, m) moves to the
point of the path nearest to the measured position among the next :meth:`Path.window` metres of
the path (never backwards, so the vehicle cannot skip to a neighbouring survey line), and horizon
step t (after t + 1 prediction steps of dt) asks for the point at s + speed (t + 1) dt, moving
along the path at ``speed``. A vehicle that falls behind is asked for the speed again from where it
is, not dragged to catch up. Past the end the reference is the end point at rest. At a sharp corner
with ``heading="along"`` the desired yaw turns at the corner; with ``corner_radius`` the position
and the yaw turn along the arc.

**Trajectory** (:class:`Trajectory`): positions (and optionally yaws) against time; horizon step t
of the command at clock c (0 at the first command after :meth:`set_trajectory`, + dt per command)
asks for the linear interpolation at c + (t + 1) dt, at its velocity; before the first and after
the last time the end point at rest. Without yaws the heading follows the horizontal direction of
travel (the chord through a point's neighbours).

The desired state is level (roll = pitch = 0) and carries the body twist of the reference's
velocity, ``[R_z(yaw)^T v; 0]``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from . import checks
from .state import make_state

HEADINGS = ("along",)
ARC_STEP = math.radians(10.0)  # largest angle between the points of a rounded corner
MAX_POINTS = 1 << 16


def _points(name: str, value, minimum: int = 2) -> np.ndarray:
    a = checks.finite_array(name, value, 3)
    if len(a) < minimum:
        raise ValueError(f"{name} must hold at least {minimum} points [x, y, z], got {len(a)}")
    if len(a) > MAX_POINTS:
        raise ValueError(f"{name} must hold at most {MAX_POINTS} points, got {len(a)}")
    if np.any(np.abs(a) > checks.MAX_POSITION):
        raise ValueError(f"{name} must lie within +-{checks.MAX_POSITION:g} m")
    return a


def _heading_yaw(d: np.ndarray, previous: float | None) -> float | None:
    """Yaw (rad) of a direction; None (hold) when it is (nearly) vertical."""
    if math.hypot(d[0], d[1]) < 1e-9 * max(1.0, float(np.linalg.norm(d))):
        return previous
    return math.atan2(d[1], d[0])


def _fill_yaws(yaws: list) -> np.ndarray:
    """Yaws with None (vertical travel) held from the neighbour before, else after, else 0; unwrapped."""
    out = list(yaws)
    last = next((y for y in out if y is not None), 0.0)
    for i, y in enumerate(out):
        out[i] = last = y if y is not None else last
    return np.unwrap(np.array(out, dtype=float))


@dataclasses.dataclass(frozen=True, eq=False)
class Path:
    """A path to follow (see the module docstring).

    Attributes:
        points: (N, 3) waypoints (m, world ENU), N >= 2, no two consecutive ones equal.
        speed: m/s along the path (> 0, <= 10).
        heading: "along" (yaw of the direction of travel) or a fixed yaw in degrees.
        corner_radius: m (>= 0): each corner is rounded by a circular arc of this radius (cut to
            fit half of the shorter of its two segments); 0 keeps sharp corners.
    """

    points: np.ndarray
    speed: float = 0.5
    heading: str | float = "along"
    corner_radius: float = 0.0

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        p = _points("path points", self.points)
        steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
        if np.any(steps < 1e-6):
            i = int(np.argmax(steps < 1e-6))
            raise ValueError(f"path points[{i}] and points[{i + 1}] repeat the same point {p[i].tolist()}")
        p.setflags(write=False)
        set_("points", p)
        set_("speed", checks.number("path speed (m/s)", self.speed, low=0.0, high=10.0, strict=True))
        if isinstance(self.heading, str):
            if self.heading not in HEADINGS:
                raise ValueError(f"path heading must be 'along' or a yaw in degrees, got {self.heading!r}")
        else:
            set_("heading", checks.number("path heading (degrees)", self.heading, low=-360.0, high=360.0))
        set_("corner_radius", checks.number("path corner_radius (m)", self.corner_radius, low=0.0, high=1e4))
        pts, yaw = self._polyline()
        station = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        for name, v in (("polyline", pts), ("station", station), ("yaws", yaw)):
            v.setflags(write=False)
            set_(name, v)

    @property
    def length(self) -> float:
        """Arc length (m) of the path followed (with rounded corners)."""
        return float(self.station[-1])

    @property
    def duration(self) -> float:
        """Time (s) to follow the whole path at ``speed``."""
        return self.length / self.speed

    def window(self, hull_length: float) -> float:
        """Arc length (m) ahead of the progress searched for the vehicle each command:
        max(5 s x speed, 2 hull lengths)."""
        return max(5.0 * self.speed, 2.0 * float(hull_length))

    def _polyline(self) -> tuple[np.ndarray, np.ndarray]:
        """The polyline the kernel follows and the desired yaw at each of its points (rad, unwrapped):
        the yaw of the direction of travel there (a sharp corner is its point twice, arriving and
        leaving: a zero-length segment, the turn in place), or the fixed heading."""
        p = self.points
        unit = lambda d: d / np.linalg.norm(d)  # noqa: E731
        pts, dirs = [p[0]], [unit(p[1] - p[0])]
        for i in range(1, len(p)):
            arrive = unit(p[i] - p[i - 1])
            corner = self._corner(p[i - 1], p[i], p[i + 1]) if i < len(p) - 1 else None
            if corner is not None:
                for q, d in corner:
                    pts.append(q)
                    dirs.append(d)
                continue
            pts.append(p[i])
            dirs.append(arrive)
            if i < len(p) - 1:
                pts.append(p[i])
                dirs.append(unit(p[i + 1] - p[i]))
        pts = np.array(pts)
        if self.heading != "along":
            return pts, np.full(len(pts), math.radians(float(self.heading)))
        yaws, last = [], None
        for d in dirs:
            last = _heading_yaw(d, last)
            yaws.append(last)
        return pts, _fill_yaws(yaws)

    def _corner(self, a: np.ndarray, b: np.ndarray, c: np.ndarray):
        """(point, direction of travel) along the arc that rounds the corner at b, from its tangent
        point on ab to the one on bc, or None for a sharp (or straight) corner."""
        if self.corner_radius <= 0.0:
            return None
        u1 = (b - a) / np.linalg.norm(b - a)
        u2 = (c - b) / np.linalg.norm(c - b)
        cos_t = float(np.clip(u1 @ u2, -1.0, 1.0))
        theta = math.acos(cos_t)
        n = u2 - cos_t * u1
        if theta < 1e-6 or np.linalg.norm(n) < 1e-9:  # straight on, or a reversal: no arc
            return None
        n /= np.linalg.norm(n)
        half = 0.5 * min(np.linalg.norm(b - a), np.linalg.norm(c - b))
        tangent = min(self.corner_radius * math.tan(0.5 * theta), half)
        r = tangent / math.tan(0.5 * theta)
        centre = b - tangent * u1 + r * n
        phis = np.linspace(0.0, theta, max(2, math.ceil(theta / ARC_STEP)) + 1)
        return [(centre - r * n * math.cos(f) + r * u1 * math.sin(f), n * math.sin(f) + u1 * math.cos(f)) for f in phis]

    # -- NumPy evaluation --------------------------------------------------------------------------

    def point_at(self, s) -> np.ndarray:
        """(..., 3) points at arc lengths ``s`` (m, clamped to the path)."""
        s = np.clip(np.asarray(s, float), 0.0, self.length)
        return np.stack([np.interp(s, self.station, self.polyline[:, i]) for i in range(3)], axis=-1)

    def tangent_at(self, s) -> np.ndarray:
        """(3,) unit direction of travel at arc length ``s`` (of the segment holding it)."""
        j = _segment(self.station, float(s))
        d = self.polyline[j + 1] - self.polyline[j]
        return d / max(np.linalg.norm(d), 1e-12)

    def yaw_at(self, s) -> float:
        """Desired yaw (rad) at arc length ``s``."""
        return float(np.interp(np.clip(s, 0.0, self.length), self.station, self.yaws))

    def as_path(self) -> Path:
        """Itself: what its cross-track error is measured against (as :meth:`Trajectory.as_path`)."""
        return self

    def flattened(self) -> Path:
        """The path projected onto z = 0 (its points' depth zeroed): what horizontal guidance and the
        horizontal path metrics of terrain following measure against."""
        return dataclasses.replace(self, points=self.points * [1.0, 1.0, 0.0])

    def track(self, positions, window: float, progress: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """The controller's progress rule on a sequence of ``positions`` (N, 3): the progress (N,) (m)
        after each and the distance (N,) (m) from each to the path at that progress (the
        cross-track error). ``window`` as :meth:`window`."""
        pos = np.asarray(positions, float).reshape(-1, 3)
        a, b = self.polyline[:-1], self.polyline[1:]
        s0, lengths = self.station[:-1], np.diff(self.station)
        live = lengths > 0.0
        seg = int(np.clip(np.searchsorted(self.station, progress, side="right") - 1, 0, len(a) - 1))  # holds progress
        out_s, out_d = np.empty(len(pos)), np.empty(len(pos))
        for k, p in enumerate(pos):
            hi = seg
            while hi < len(a) and s0[hi] <= progress + window:
                hi += 1
            j = np.arange(seg, max(hi, seg + 1))
            j = j[live[j]]
            if len(j) == 0:
                out_s[k], out_d[k] = progress, float(np.linalg.norm(p - self.point_at(progress)))
                continue
            ab = b[j] - a[j]
            low = np.clip((progress - s0[j]) / lengths[j], 0.0, 1.0)
            f = np.clip(np.einsum("ij,ij->i", p - a[j], ab) / lengths[j] ** 2, low, 1.0)
            d = np.linalg.norm(p - (a[j] + f[:, None] * ab), axis=1)
            best = int(np.argmin(d))
            seg, progress = int(j[best]), float(s0[j[best]] + f[best] * lengths[j[best]])
            out_s[k], out_d[k] = progress, d[best]
        return out_s, out_d


@dataclasses.dataclass(frozen=True, eq=False)
class Trajectory:
    """A timed trajectory (see the module docstring).

    Attributes:
        times: (N,) s, strictly increasing, >= 0.
        points: (N, 3) positions (m, world ENU).
        yaws: (N,) desired yaws in degrees, or None (heading along the horizontal travel).
    """

    times: np.ndarray
    points: np.ndarray
    yaws: np.ndarray | None = None

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        p = _points("trajectory points", self.points)
        t = checks.finite_array("trajectory times", np.asarray(self.times, dtype=object).reshape(-1, 1), 1)[:, 0]
        if len(t) != len(p):
            raise ValueError(f"trajectory times must have one entry per point ({len(p)}), got {len(t)}")
        if t[0] < 0.0:
            raise ValueError(f"trajectory times must be >= 0 s, got {t[0]:g}")
        if np.any(np.diff(t) <= 0.0):
            i = int(np.argmax(np.diff(t) <= 0.0))
            raise ValueError(f"trajectory times must be increasing: times[{i + 1}] = {t[i + 1]:g} s after {t[i]:g} s")
        for name, v in (("times", t), ("points", p)):
            v.setflags(write=False)
            set_(name, v)
        if self.yaws is None:
            chords = [p[min(i + 1, len(p) - 1)] - p[max(i - 1, 0)] for i in range(len(p))]
            yaw = _fill_yaws([_heading_yaw(d, None) for d in chords])
        else:
            y = checks.finite_array("trajectory yaws", np.asarray(self.yaws, dtype=object).reshape(-1, 1), 1)[:, 0]
            if len(y) != len(p):
                raise ValueError(f"trajectory yaws must have one entry per point ({len(p)}), got {len(y)}")
            yaw = np.unwrap(np.radians(y))
            y.setflags(write=False)
            set_("yaws", y)
        yaw.setflags(write=False)
        set_("polyline", p)
        set_("station", t)
        set_("yaws_rad", yaw)

    @property
    def duration(self) -> float:
        """The last time (s)."""
        return float(self.times[-1])

    @property
    def length(self) -> float:
        """Length (m) of the polyline."""
        return float(np.sum(np.linalg.norm(np.diff(self.points, axis=0), axis=1)))

    def position_at(self, t) -> np.ndarray:
        """(..., 3) positions at times ``t`` (s), the ends held outside the times."""
        t = np.asarray(t, float)
        return np.stack([np.interp(t, self.times, self.points[:, i]) for i in range(3)], axis=-1)

    def yaw_at(self, t) -> float:
        """Desired yaw (rad) at time ``t``."""
        return float(np.interp(t, self.times, self.yaws_rad))

    def as_path(self) -> Path:
        """Its polyline as a :class:`Path` at its mean speed (the points where it stands still dropped):
        what its cross-track error is measured against."""
        keep = np.r_[True, np.linalg.norm(np.diff(self.points, axis=0), axis=1) > 1e-6]
        points = self.points[keep]
        if len(points) < 2:
            points = np.array([self.points[0], self.points[0] + [1e-3, 0.0, 0.0]])
        return Path(points, speed=min(max(self.length / max(self.duration, 1e-9), 1e-3), 10.0))


def end_state(reference: Path | Trajectory) -> np.ndarray:
    """(13,) the end state of a path or trajectory: its last point at rest, level, at its last desired yaw."""
    yaw = float((reference.yaws if isinstance(reference, Path) else reference.yaws_rad)[-1])
    return make_state(reference.polyline[-1], (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)))


def _segment(station: np.ndarray, s: float) -> int:
    """The segment i with station[i] <= s < station[i + 1] of positive length (the last one past the end)."""
    j = int(np.clip(np.searchsorted(station, s, side="right") - 1, 0, len(station) - 2))
    while j > 0 and station[j + 1] - station[j] <= 0.0:
        j -= 1
    return j


def path_from_dict(data, where: str = "path") -> Path:
    """A :class:`Path` from its mapping ``{points, speed, heading, corner_radius}`` (ValueError naming ``where``)."""
    if not isinstance(data, dict):
        raise ValueError(f"{where} must be a mapping with keys points, speed, heading, corner_radius")
    unknown = set(data) - {"points", "speed", "heading", "corner_radius"}
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)}; allowed: corner_radius, heading, points, speed")
    if "points" not in data:
        raise ValueError(f"{where}: missing key 'points'")
    try:
        return Path(np.asarray(data["points"], dtype=object), **{k: v for k, v in data.items() if k != "points"})
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None


def trajectory_from_dict(data, where: str = "trajectory") -> Trajectory:
    """A :class:`Trajectory` from its mapping ``{times, points, yaws}`` (ValueError naming ``where``)."""
    if not isinstance(data, dict):
        raise ValueError(f"{where} must be a mapping with keys times, points and optionally yaws")
    unknown = set(data) - {"times", "points", "yaws"}
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)}; allowed: points, times, yaws")
    for key in ("times", "points"):
        if key not in data:
            raise ValueError(f"{where}: missing key {key!r}")
    try:
        return Trajectory(data["times"], np.asarray(data["points"], dtype=object), data.get("yaws"))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None
