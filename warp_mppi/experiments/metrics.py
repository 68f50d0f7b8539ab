"""Metrics of a closed-loop run: response, overshoot, steady and final errors, energy, clearance, and
the path and trajectory metrics (cross-track and reference errors, completion)."""

from __future__ import annotations

import numpy as np

from .. import files
from ..reference import Trajectory
from ..state import AXES
from ..terrain import hull_bottom_depth

ACQUISITION = 0.05  # fraction of a path's length not counted in the cross-track metrics (acquiring the first line)


def _first_peak(past: np.ndarray) -> float:
    """Largest excursion beyond the goal from the first crossing until the error first comes back
    (the approach; the hold's jitter afterwards does not count)."""
    beyond = np.nonzero(past > 0.0)[0]
    if len(beyond) == 0:
        return 0.0
    start = beyond[0]
    back = np.nonzero(past[start:] <= 0.0)[0]
    end = start + back[0] if len(back) else len(past)
    return float(np.max(past[start:end]))


def compute_metrics(
    t: np.ndarray,
    errors: np.ndarray,
    thrusts: np.ndarray,
    dt: float,
    clearances: np.ndarray,
    compute_ms: np.ndarray,
    *,
    hull_clearances: np.ndarray | None = None,
    seafloor_altitudes: np.ndarray | None = None,
    threshold: float = 0.1,
    steady_window: float = 10.0,
) -> dict:
    """Metrics of a run.

    Args:
        t: (N+1,) times (s); errors: (N+1, 6) per-axis errors (m, rad) against the final goal;
        thrusts: (N, 6) (N); dt: control period (s); clearances: (N+1,) distance to the nearest
        obstacle from the reference point (m, inf without obstacles); compute_ms: (N,) command times.
        hull_clearances: (N+1,) distance between the hull and the nearest obstacle (m); None: the
            vehicle is the reference point.
        seafloor_altitudes: (N+1,) height (m) of the hull's lowest point above the seafloor under
            it, or None without a seafloor.
        threshold: response-time threshold on |error| (m or rad); steady_window: seconds at the end
        over which the steady error is averaged.

    Returns:
        ``response_time`` (first t with |e| < threshold, per axis; None if never), ``overshoot`` (largest excursion past the goal over the whole run, on axes that start more than
        ``threshold`` away, else 0), ``approach_overshoot`` (the same, from the first crossing of the
        goal until the error first comes back: the approach, not the hold), ``steady_error`` (mean |e| over the last ``steady_window`` s),
        ``rms_error``, ``final_error`` (position norm), ``energy`` (sum |f| dt, N s),
        ``min_clearance`` (reference point, m), ``min_hull_clearance`` (m), ``collisions`` (states in
        which the hull touches an obstacle or the seafloor), ``min_altitude`` (m, the hull's lowest
        point above the seafloor), ``seafloor_contacts`` (states in which the hull touches the
        bottom; they count in ``collisions`` too), ``point_collisions`` (the reference point inside one) and
        compute-time percentiles. Values that do not exist (no obstacles, no commands) are None.
        Strict JSON (:func:`warp_mppi.files.strict`): every value is a finite float, an int, a bool
        or None, never NaN or infinity.
    """
    response, overshoot, approach, steady, rms = {}, {}, {}, {}, {}
    tail = t >= t[-1] - steady_window
    for i, axis in enumerate(AXES):
        e = errors[:, i]
        inside = np.nonzero(np.abs(e) < threshold)[0]
        response[axis] = float(t[inside[0]]) if len(inside) else None
        e0 = e[0]
        past = -np.sign(e0) * e  # > 0 beyond the goal
        overshoot[axis] = float(max(0.0, np.max(past))) if abs(e0) > threshold else 0.0
        approach[axis] = _first_peak(past) if abs(e0) > threshold else 0.0
        steady[axis] = float(np.mean(np.abs(e[tail])))
        rms[axis] = float(np.sqrt(np.mean(e**2)))
    pct = np.percentile(compute_ms, [50, 95, 99]) if len(compute_ms) else [None] * 3
    hull = clearances if hull_clearances is None else hull_clearances
    bottom = np.full(len(t), np.inf) if seafloor_altitudes is None else np.asarray(seafloor_altitudes, float)
    finite_or_none = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731
    return files.strict({
        "response_time": response,
        "overshoot": overshoot,
        "approach_overshoot": approach,
        "steady_error": steady,
        "rms_error": rms,
        "final_error": float(np.linalg.norm(errors[-1, :3])),
        "energy": float(np.sum(np.abs(thrusts)) * dt),
        "min_clearance": finite_or_none(np.min(clearances)),
        "min_hull_clearance": finite_or_none(np.min(hull)),
        "collisions": int(np.sum((hull <= 0.0) | (bottom <= 0.0))),
        "min_altitude": None if seafloor_altitudes is None else float(np.min(bottom)),
        "seafloor_contacts": None if seafloor_altitudes is None else int(np.sum(bottom <= 0.0)),
        "point_collisions": int(np.sum(clearances <= 0.0)),
        "compute_ms": {k: None if v is None else float(v) for k, v in zip(("p50", "p95", "p99"), pct)},
    })  # fmt: skip


def summary_line(result) -> str:
    """One line of the main metrics."""
    m = result.metrics
    rt = {a: v for a, v in m["response_time"].items() if a in ("x", "y", "z")}
    rts = ", ".join(f"{a} {'-' if v is None else f'{v:.1f} s'}" for a, v in rt.items())
    ov = max((m["overshoot"][a] for a in ("x", "y", "z") if m["overshoot"][a] is not None), default=None)
    num = lambda v, spec, unit: "-" if v is None else f"{v:{spec}}{unit}"  # noqa: E731
    clear = lambda v: num(v, ".2f", " m")  # noqa: E731
    p50 = m["compute_ms"]["p50"]
    mission = ""
    if m.get("cross_track_rms_error") is not None:
        done = "not completed" if m["time_to_complete"] is None else f"completed in {m['time_to_complete']:.1f} s"
        mission = (f"cross-track rms {m['cross_track_rms_error']:.3f} m / max {m['cross_track_max_error']:.3f} m, "
                   f"speed {num(m['along_track_speed_mean'], '.3f', ' m/s')}, {done}, ")  # fmt: skip
    if m.get("reference_rms_error") is not None:
        mission += f"reference rms {m['reference_rms_error']:.3f} m, "
    if m.get("min_altitude") is not None:
        rms = m.get("altitude_rms_error")
        mission += (f"hull above the seafloor {m['min_altitude']:.2f} m at least, {m['seafloor_contacts']} contacts, "
                    + ("" if rms is None else f"altitude rms {rms:.3f} m, "))  # fmt: skip
    return (
        f"{result.scenario} [{result.vehicle}, {result.buoyancy}] {result.controller}: {mission}final error "
        f"{num(m['final_error'], '.3f', ' m')}, response ({rts}), overshoot {num(ov, '.3f', ' m')}, steady z "
        f"{num(m['steady_error']['z'], '.3f', ' m')}, "
        f"energy {num(m['energy'], '.0f', ' N s')}, clearance hull {clear(m['min_hull_clearance'])} / point "
        f"{clear(m['min_clearance'])}, collisions {m['collisions']}, compute p50 "
        f"{'-' if p50 is None else f'{p50:.2f} ms'}"
    )


def reference_metrics(scenario, hull_length: float, t: np.ndarray, states: np.ndarray, touched=None) -> dict:
    """Metrics of the scenario's path or trajectory (all None without one) and the position RMS error.

    ``cross_track_rms_error`` and ``cross_track_max_error`` (m): distance from the reference point to
    the path followed (with its rounded corners; for a trajectory, its polyline) at the progress of
    the controllers' tracker (:meth:`~warp_mppi.reference.Path.track`), over the states past the
    first 5 % of the path's length. ``along_track_speed_mean`` (m/s): progress over time from there to
    completion (or the end of the run). ``completed``: the progress reached the end (within the
    scenario's ``switch_distance``) while the position was within ``switch_distance`` of the end point,
    so every segment was traversed in order (the tracker never skips ahead), and the hull touched
    nothing on the way (``touched``: (N+1,) bools, the states in which it touched an obstacle or the
    seafloor, or None): a vehicle that flew through the bottom has not flown the path;
    ``time_to_complete`` (s, None if not). ``reference_rms_error`` (m, trajectories): position
    against the timed reference. ``position_rms_error`` (m): position against the final goal over
    the whole run, for goals (station keeping); None with a path or trajectory. With an ``altitude``
    (terrain following) the depth is the seabed's business: the path metrics are measured in the
    horizontal plane.
    """
    ref = scenario.reference
    goal = scenario.waypoints[-1][:3]
    rms = float(np.sqrt(np.mean(np.sum((states[:, :3] - goal) ** 2, axis=1))))
    out = {"position_rms_error": rms if ref is None else None}
    keys = ("cross_track_rms_error", "cross_track_max_error", "along_track_speed_mean", "completed",
            "time_to_complete", "reference_rms_error")  # fmt: skip
    out.update(dict.fromkeys(keys))
    if ref is None:
        return out
    path = ref.as_path()
    positions = states[:, :3]
    if scenario.altitude is not None:  # the depth follows the seabed: the cross-track error is horizontal
        path = path.flattened()
        positions = positions * [1.0, 1.0, 0.0]
    progress, cross = path.track(positions, path.window(hull_length))
    counted = progress >= ACQUISITION * path.length
    end_reached = (progress >= path.length - scenario.switch_distance) & (
        np.linalg.norm(positions - path.polyline[-1], axis=1) < scenario.switch_distance
    )
    if touched is not None:
        end_reached &= np.cumsum(np.asarray(touched, dtype=bool)) == 0
    if isinstance(ref, Trajectory):
        end_reached &= t >= ref.duration
        out["reference_rms_error"] = float(np.sqrt(np.mean(np.sum((states[:, :3] - ref.position_at(t)) ** 2, axis=1))))
    done = np.flatnonzero(end_reached)
    out["completed"] = bool(len(done))
    out["time_to_complete"] = float(t[done[0]]) if len(done) else None
    if counted.any():
        first = int(np.argmax(counted))
        last = int(done[0]) if len(done) else len(t) - 1
        out["cross_track_rms_error"] = float(np.sqrt(np.mean(cross[counted] ** 2)))
        out["cross_track_max_error"] = float(np.max(cross[counted]))
        if last > first:
            out["along_track_speed_mean"] = float((progress[last] - progress[first]) / (t[last] - t[first]))
    return files.strict(out)



def altitude_metrics(scenario, hull, states: np.ndarray) -> dict:
    """``altitude_rms_error`` (m): the altitude held (the height of the bottom of the ``hull`` box
    above the seafloor straight under the reference point, :func:`~warp_mppi.terrain.hull_bottom_depth`)
    against the scenario's ``altitude``, over the states past the first 5 % of a path's length (all
    states for a goal or a trajectory); None without an altitude."""
    if scenario.altitude is None or scenario.seafloor is None:
        return {"altitude_rms_error": None}
    error = scenario.seafloor.altitude(states[:, :3]) - hull_bottom_depth(hull) - scenario.altitude
    ref = scenario.reference
    if ref is not None and not isinstance(ref, Trajectory):
        path = ref.as_path()
        path = path.flattened()
        flat = states[:, :3] * [1.0, 1.0, 0.0]
        counted = path.track(flat, path.window(float(hull.size[0])))[0] >= ACQUISITION * path.length
        if counted.any():
            error = error[counted]
    return files.strict({"altitude_rms_error": float(np.sqrt(np.mean(error**2)))})
