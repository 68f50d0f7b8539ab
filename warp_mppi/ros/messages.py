"""Conversions between ROS messages and the library's NumPy arrays.

State (13,): [p world ENU (m); q xyzw body->world; nu body FLU (u v w m/s, p q r rad/s)]; wrench (6,):
body FLU forces (N) then moments (N m). ``ned`` arguments select the NED/FRD convention on the ROS side.
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry, Path
from visualization_msgs.msg import Marker, MarkerArray

from .. import frames
from ._lib import MAX_POSITION, Cylinder, Sphere, state_range_error

MAX_MARKERS = 4096  # markers in one MarkerArray the controller reads at all
QUATERNION_NORM = (0.5, 2.0)  # norms of an incoming quaternion that are normalised; others are refused

# status (std_msgs/Float64MultiArray) layout; the label of its one dimension lists the names.
STATUS_FIELDS = (
    "mode", "ess", "min_cost", "mean_cost", "compute_ms", "latency_ms", "odometry_age_s",
    "disturbance_fx", "disturbance_fy", "disturbance_fz", "disturbance_mx", "disturbance_my", "disturbance_mz",
    "goal_distance_m", "callback_errors", "refused_messages",
    *(f"damping_{kind}_{axis}" for kind in ("linear", "quadratic") for axis in ("x", "y", "z", "roll", "pitch", "yaw")),
    "current_x", "current_y",
    *(f"thruster_health_{i}" for i in range(16)),  # the health MPPI plans with (thruster space) or estimates, NaN past n
)  # fmt: skip
MODE_IDLE, MODE_ACTIVE, MODE_STALE, MODE_INVALID = 0.0, 1.0, 2.0, 3.0


def time_msg(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def stamp_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def quaternion_problem(q: np.ndarray) -> tuple[float, str | None]:
    """(norm, problem) of a finite quaternion: None, or why it is refused (zero, or a norm outside
    :data:`QUATERNION_NORM`: not a rotation written with rounding errors but a broken message)."""
    big = float(np.max(np.abs(q)))
    if big < 1e-6:
        return 0.0, "zero quaternion"
    n = big * float(np.linalg.norm(q / big))  # no overflow for a norm of 1e200
    lo, hi = QUATERNION_NORM
    if not lo <= n <= hi:
        return n, f"quaternion norm {n:.3g} outside [{lo:g}, {hi:g}]"
    return n, None


def odometry_to_state(msg: Odometry, *, ned: bool = False, twist_in_world: bool = False):
    """(state (13,), problem) from an Odometry; ``problem`` is None or says why the state is unusable
    (non-finite, a broken quaternion, or positions, speeds or rates outside the library's physical
    ranges: docs/reliability.md)."""
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    v, w = msg.twist.twist.linear, msg.twist.twist.angular
    x = np.array([p.x, p.y, p.z, o.x, o.y, o.z, o.w, v.x, v.y, v.z, w.x, w.y, w.z], dtype=np.float64)
    if not np.isfinite(x).all():
        bad = [name for name, ok in zip(("position", "orientation", "twist"), (
            np.isfinite(x[:3]).all(), np.isfinite(x[3:7]).all(), np.isfinite(x[7:]).all())) if not ok]  # fmt: skip
        return x, f"non-finite {' and '.join(bad)}"
    qn, problem = quaternion_problem(x[3:7])
    if problem:
        return x, problem
    x[3:7] /= qn
    if twist_in_world:  # world-frame twist (in the source's world convention) -> body
        x[7:] = frames.twist_world_to_body(x[3:7], x[7:10], x[10:13])
    if ned:
        x = frames.state_from_ned_frd(x[:3], x[3:7], x[7:])
    problem = state_range_error(x)
    return x, (f"out of range: {problem}" if problem else None)


def state_to_odometry(x, stamp: Time, frame: str, child: str) -> Odometry:
    """Odometry of an ENU/FLU state: pose in ``frame``, twist in the body (``child``)."""
    m = Odometry()
    m.header.stamp, m.header.frame_id, m.child_frame_id = stamp, frame, child
    pp, o = m.pose.pose.position, m.pose.pose.orientation
    pp.x, pp.y, pp.z = float(x[0]), float(x[1]), float(x[2])
    o.x, o.y, o.z, o.w = float(x[3]), float(x[4]), float(x[5]), float(x[6])
    tw = m.twist.twist
    tw.linear.x, tw.linear.y, tw.linear.z = float(x[7]), float(x[8]), float(x[9])
    tw.angular.x, tw.angular.y, tw.angular.z = float(x[10]), float(x[11]), float(x[12])
    return m


def pose_to_goal(msg: PoseStamped, *, ned: bool = False):
    """(goal (13,), problem): a goal state at rest from a pose; problem None or a reason to refuse it."""
    p, o = msg.pose.position, msg.pose.orientation
    pos = np.array([p.x, p.y, p.z], dtype=np.float64)
    q = np.array([o.x, o.y, o.z, o.w], dtype=np.float64)
    if not (np.isfinite(pos).all() and np.isfinite(q).all()):
        return None, "non-finite pose"
    if np.any(np.abs(pos) > MAX_POSITION):
        return None, f"position {pos.tolist()} outside +-{MAX_POSITION:g} m"
    n, problem = quaternion_problem(q)
    if problem:
        return None, problem
    q /= n
    if ned:
        pos, q = frames.flip_world(pos), frames.flip_attitude(q)
    return np.concatenate([pos, q, np.zeros(6)]), None


def path_to_points(msg: Path, *, ned: bool = False):
    """(points (N, 3) ENU, problem): the positions of a nav_msgs/Path, consecutive repeats dropped (a
    planner's path may hold the same pose twice); problem None or a reason to refuse it."""
    pos = np.array([[ps.pose.position.x, ps.pose.position.y, ps.pose.position.z] for ps in msg.poses], dtype=np.float64)
    if len(pos) == 0:
        return None, "no poses"
    if not np.isfinite(pos).all():
        return None, "non-finite position"
    if ned:
        pos = np.array([frames.flip_world(p) for p in pos])
    keep = np.r_[True, np.linalg.norm(np.diff(pos, axis=0), axis=1) > 1e-6]
    pos = pos[keep]
    if len(pos) < 2:
        return None, "fewer than 2 distinct points"
    return pos, None


def goal_from_list(values, *, ned: bool = False) -> np.ndarray:
    """A goal state from [x, y, z] or [x, y, z, qx, qy, qz, qw] (ValueError for a zero quaternion)."""
    v = np.asarray(values, dtype=np.float64)
    pos, q = v[:3], (v[3:7] if v.size == 7 else np.array([0.0, 0.0, 0.0, 1.0]))
    if np.any(np.abs(pos) > MAX_POSITION):
        raise ValueError(f"position must lie within +-{MAX_POSITION:g} m per axis, got {pos.tolist()}")
    n, problem = quaternion_problem(q)
    if problem == "zero quaternion":
        raise ValueError("quaternion must be non-zero")
    if problem:
        raise ValueError(f"quaternion must have a norm in [{QUATERNION_NORM[0]:g}, {QUATERNION_NORM[1]:g}], got {n:.3g}")
    q = q / n
    if ned:
        pos, q = frames.flip_world(pos), frames.flip_attitude(q)
    return np.concatenate([pos, q, np.zeros(6)])


def wrench_msg(u, stamp: Time, frame: str, *, ned: bool = False) -> WrenchStamped:
    """WrenchStamped of a body FLU wrench (converted to FRD when ``ned``)."""
    u = frames.flip_body(u) if ned else u
    m = WrenchStamped()
    m.header.stamp, m.header.frame_id = stamp, frame
    f, t = m.wrench.force, m.wrench.torque
    f.x, f.y, f.z, t.x, t.y, t.z = (float(a) for a in u)
    return m


def wrench_from_msg(msg: WrenchStamped) -> np.ndarray:
    f, t = msg.wrench.force, msg.wrench.torque
    return np.array([f.x, f.y, f.z, t.x, t.y, t.z], dtype=np.float64)


def path_msg(states, stamp_ns0: int, dt: float, frame: str, *, ned: bool = False) -> Path:
    """Path of predicted ENU/FLU states (T+1, 13), one pose per prediction step ``dt`` apart."""
    m = Path()
    m.header.stamp, m.header.frame_id = time_msg(stamp_ns0), frame
    step = round(dt * 1e9)
    for i, x in enumerate(states):
        pos, q = x[:3], x[3:7]
        if ned:
            pos, q = frames.flip_world(pos), frames.flip_attitude(q)
        ps = PoseStamped()
        ps.header.stamp, ps.header.frame_id = time_msg(stamp_ns0 + i * step), frame
        ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = (float(a) for a in pos)
        o = ps.pose.orientation
        o.x, o.y, o.z, o.w = (float(a) for a in q)
        m.poses.append(ps)
    return m


def _axis_quat(axis) -> np.ndarray:
    """xyzw quaternion turning +z onto the unit ``axis``."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ a)
    if c < -1.0 + 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    q = np.concatenate([np.cross(z, a), [1.0 + c]])
    return q / np.linalg.norm(q)


def obstacles_to_markers(obstacles, frame: str, stamp: Time, ns: str = "warp_mppi_obstacles") -> MarkerArray:
    """MarkerArray (CYLINDER / SPHERE, semi-transparent red) of world-frame ENU obstacles; a DELETEALL first."""
    out = MarkerArray()
    clear = Marker()
    clear.header.frame_id, clear.header.stamp, clear.ns, clear.action = frame, stamp, ns, Marker.DELETEALL
    out.markers.append(clear)
    for i, ob in enumerate(obstacles):
        m = Marker()
        m.header.frame_id, m.header.stamp, m.ns, m.id, m.action = frame, stamp, ns, i, Marker.ADD
        m.color.r, m.color.g, m.color.b, m.color.a = 0.9, 0.2, 0.2, 0.6
        o = m.pose.orientation
        if isinstance(ob, Cylinder):
            m.type = Marker.CYLINDER
            c, e = (ob.p1 + ob.p2) / 2.0, ob.p2 - ob.p1
            o.x, o.y, o.z, o.w = (float(a) for a in _axis_quat(e))
            m.scale.x = m.scale.y = 2.0 * ob.radius
            m.scale.z = float(np.linalg.norm(e))
        else:
            m.type = Marker.SPHERE
            c = ob.center
            o.w = 1.0
            m.scale.x = m.scale.y = m.scale.z = 2.0 * ob.radius
        m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(a) for a in c)
        out.markers.append(m)
    return out


def markers_to_obstacles(msg: MarkerArray, frame: str, *, ned: bool = False, limit: int | None = None):
    """(obstacles, problems): Cylinder / Sphere from the ADD markers of type CYLINDER and SPHERE in ``frame``
    (a cylinder's axis is the marker's z, its diameter scale.x; a sphere's diameter the largest scale);
    ``problems`` lists the markers skipped and why. More than ``limit`` obstacles, or more than
    :data:`MAX_MARKERS` markers (refused before any is read): (None, [the reason]), the whole message
    refused."""
    obstacles, problems = [], []
    if len(msg.markers) > MAX_MARKERS:
        return None, [f"{len(msg.markers)} markers, more than {MAX_MARKERS}"]
    for m in msg.markers:
        if m.action != Marker.ADD:
            continue
        where = f"marker {m.ns}/{m.id}"
        if m.type not in (Marker.CYLINDER, Marker.SPHERE):
            problems.append(f"{where}: type {m.type} is neither CYLINDER nor SPHERE")
            continue
        if m.header.frame_id != frame:
            problems.append(f"{where}: frame_id {m.header.frame_id!r} is not {frame!r}")
            continue
        p, o, s = m.pose.position, m.pose.orientation, m.scale
        c = np.array([p.x, p.y, p.z])
        q = np.array([o.x, o.y, o.z, o.w])
        if np.linalg.norm(q) < 1e-6:
            q = np.array([0.0, 0.0, 0.0, 1.0])
        vals = np.concatenate([c, q, [s.x, s.y, s.z]])
        if not np.isfinite(vals).all():
            problems.append(f"{where}: non-finite pose or scale")
            continue
        if np.any(np.abs(c) > MAX_POSITION) or max(s.x, s.y, s.z) > MAX_POSITION or min(s.x, s.y, s.z) < 0.0:
            problems.append(f"{where}: position beyond +-{MAX_POSITION:g} m or scale outside [0, {MAX_POSITION:g}] m")
            continue
        try:
            if m.type == Marker.CYLINDER:
                axis = frames.quat_to_matrix(q / np.linalg.norm(q))[:, 2] * (s.z / 2.0)
                p1, p2 = c - axis, c + axis
                if ned:
                    p1, p2 = frames.flip_world(p1), frames.flip_world(p2)
                obstacles.append(Cylinder(p1, p2, max(s.x, s.y) / 2.0))
            else:
                obstacles.append(Sphere(frames.flip_world(c) if ned else c, max(s.x, s.y, s.z) / 2.0))
        except ValueError as exc:
            problems.append(f"{where}: {exc}")
    if limit is not None and len(obstacles) > limit:
        return None, [f"{len(obstacles)} obstacles, more than this node keeps ({limit}, MPPIConfig.max_obstacles)"]
    return obstacles, problems


def obstacle_key(obstacles) -> tuple:
    """A hashable summary of obstacles, to tell whether a new list differs from the current one."""
    key = []
    for ob in obstacles:
        if isinstance(ob, Cylinder):
            key.append(("c", *np.round(ob.p1, 6), *np.round(ob.p2, 6), round(ob.radius, 6)))
        else:
            key.append(("s", *np.round(ob.center, 6), round(ob.radius, 6)))
    return tuple(key)


def finite(v) -> bool:
    return all(math.isfinite(a) for a in v)
