"""The reference of every horizon step: a goal, a path followed at a speed, or a timed trajectory,
evaluated per environment into ``reference[e, t]`` (the desired state after step t) before the
rollout (see :mod:`warp_mppi.reference` for the host side and the equations).

A path or trajectory of environment e is a polyline of ``count[e]`` points ``points[e, i]`` with, per
point, ``station[e, i]``: the arc length (m) along a path or the time (s) of a trajectory, and the
desired yaw ``yaw[e, i]`` (rad, unwrapped). Between points everything is linear in the station; a
segment of zero length is an instantaneous turn. The desired state has roll = pitch = 0, the yaw of
the reference, and the body twist of moving along the polyline at the reference speed.
"""

import warp as wp

from .dynamics import vec13

wp.set_module_options({"enable_backward": False})

GOAL = wp.constant(0)
PATH = wp.constant(1)
TRAJECTORY = wp.constant(2)


@wp.struct
class ReferenceTrack:
    """Per-environment reference parameters (arrays with a leading environment dimension E)."""

    kind: wp.array(dtype=int)  # GOAL, PATH or TRAJECTORY
    goal: wp.array(dtype=vec13)  # GOAL: the desired state
    points: wp.array2d(dtype=wp.vec3)  # (E, P) polyline (m, world ENU)
    station: wp.array2d(dtype=float)  # (E, P) arc length (m, path) or time (s, trajectory), non-decreasing
    yaw: wp.array2d(dtype=float)  # (E, P) desired yaw (rad, unwrapped)
    count: wp.array(dtype=int)  # points in use
    speed: wp.array(dtype=float)  # PATH: m/s along the path
    window: wp.array(dtype=float)  # PATH: arc length (m) ahead of the progress searched for the vehicle
    progress: wp.array(dtype=float)  # PATH: arc length (m) the vehicle has reached; TRAJECTORY: clock (s)
    segment: wp.array(dtype=int)  # PATH/TRAJECTORY: the segment of ``progress``
    anchor: wp.array(dtype=float)  # PATH: arc length (m) the reference starts from; < 0: not yet set
    anchor_segment: wp.array(dtype=int)  # PATH: the segment of ``anchor``
    dt: float  # s, the prediction step


@wp.func
def yaw_state(p: wp.vec3, yaw: float, v_world: wp.vec3):
    """The desired state at p with this yaw, level, moving at v_world (m/s): body twist R_z(yaw)^T v."""
    c = wp.cos(yaw)
    s = wp.sin(yaw)
    h = 0.5 * yaw
    u = c * v_world[0] + s * v_world[1]
    v = -s * v_world[0] + c * v_world[1]
    return vec13(p[0], p[1], p[2], 0.0, 0.0, wp.sin(h), wp.cos(h), u, v, v_world[2], 0.0, 0.0, 0.0)


@wp.func
def locate(station: wp.array(dtype=float), count: int, start: int, at: float):
    """The segment i >= start with station[i] <= at < station[i + 1] (the last one past the end)."""
    i = start
    while i < count - 2 and station[i + 1] <= at:
        i += 1
    return i


@wp.func
def polyline_state(
    points: wp.array(dtype=wp.vec3),
    station: wp.array(dtype=float),
    yaw: wp.array(dtype=float),
    count: int,
    seg: int,
    at: float,
    rate: float,
):
    """The desired state at station ``at`` (clamped to the polyline) on segment ``seg``. Its velocity
    is (p_i+1 - p_i) rate / (station_i+1 - station_i), zero outside the polyline's stations: ``rate``
    is the station's rate of change, the speed (m/s) along a path, 1 for a trajectory's time."""
    s0 = station[seg]
    s1 = station[seg + 1]
    a = points[seg]
    b = points[seg + 1]
    length = s1 - s0
    f = float(0.0)
    if length > 0.0:
        f = wp.clamp((at - s0) / length, 0.0, 1.0)
    p = a + f * (b - a)
    y = yaw[seg] + f * (yaw[seg + 1] - yaw[seg])
    vel = wp.vec3()
    if length > 0.0 and at >= station[0] and at < station[count - 1]:
        vel = (b - a) * (rate / length)
    return yaw_state(p, y, vel)


@wp.func
def closest_progress(
    points: wp.array(dtype=wp.vec3),
    station: wp.array(dtype=float),
    count: int,
    seg: int,
    s_prev: float,
    window: float,
    p: wp.vec3,
    out_seg: wp.array(dtype=int),
    e: int,
):
    """The arc length of the point of the path nearest to p among the segments from ``seg`` that
    start within ``window`` of ``s_prev``, never below s_prev; writes its segment to out_seg[e]."""
    best = float(wp.inf)
    best_s = s_prev
    best_seg = seg
    j = seg
    while j < count - 1 and station[j] <= s_prev + window:
        a = points[j]
        b = points[j + 1]
        length = station[j + 1] - station[j]
        if length > 0.0:
            low = wp.clamp((s_prev - station[j]) / length, 0.0, 1.0)  # never behind the progress
            f = wp.clamp(wp.dot(p - a, b - a) / (length * length), low, 1.0)
            d = wp.length(p - (a + f * (b - a)))
            s = station[j] + f * length
            if d < best:
                best = d
                best_s = s
                best_seg = j
        j += 1
    out_seg[e] = best_seg
    return best_s


@wp.kernel
def reference_kernel(track: ReferenceTrack, x0: wp.array(dtype=vec13), reference: wp.array2d(dtype=vec13)):
    """Environment e (a thread each): reference[e, t] for t = 0 ... T-1, the desired state after
    step t of the command from x0[e].

    GOAL: the goal at every step. PATH: the progress s (arc length) advances to the point of the path
    nearest to the measured position among the next ``window`` metres (never back); the anchor a
    follows it at most at the path's speed, a = min(a + speed dt, s) (a = s at the first command),
    and step t asks for the point at a + speed (t + 1) dt (the end point, at rest, past it): a vehicle
    that falls behind is asked for the speed from where it is, one that runs ahead is held back to
    the speed. TRAJECTORY: the clock c is the time of x0 (0 at the first command, + dt per command);
    step t asks for the trajectory at c + (t + 1) dt (its ends held at rest outside its times).
    """
    e = wp.tid()
    horizon = reference.shape[1]
    kind = track.kind[e]
    if kind == GOAL:
        g = track.goal[e]
        for t in range(horizon):
            reference[e, t] = g
        return
    pts = track.points[e]
    st = track.station[e]
    yw = track.yaw[e]
    n = track.count[e]
    seg = track.segment[e]
    now = track.progress[e]
    rate = float(1.0)
    step = track.dt
    if kind == PATH:
        x = x0[e]
        now = closest_progress(pts, st, n, seg, now, track.window[e], wp.vec3(x[0], x[1], x[2]), track.segment, e)
        track.progress[e] = now
        rate = track.speed[e]
        step = track.dt * rate
        a = track.anchor[e]
        seg = track.anchor_segment[e]
        if a < 0.0:
            a = now
            seg = track.segment[e]
        else:
            a = wp.min(a + step, now)
        seg = locate(st, n, seg, a)
        track.anchor[e] = a
        track.anchor_segment[e] = seg
        now = a
    for t in range(horizon):
        at = now + float(t + 1) * step
        seg = locate(st, n, seg, at)
        reference[e, t] = polyline_state(pts, st, yw, n, seg, at, rate)
    if kind == TRAJECTORY:
        track.progress[e] = now + track.dt
        track.segment[e] = locate(st, n, track.segment[e], now + track.dt)
