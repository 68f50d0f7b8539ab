"""Integral line-of-sight (ILOS) guidance in front of a pose controller: the PID baselines on paths.

The standard marine baseline for path following (Fossen, *Handbook of Marine Craft Hydrodynamics and
Motion Control*, 2nd ed., Wiley 2021, ch. 12, integral LOS; Borhaug, Pavlov and Pettersen, "Integral
LOS control for path following of underactuated marine surface vessels in the presence of constant
ocean currents", IEEE CDC 2008). At the vehicle's progress s on the path (the tracker of
:meth:`warp_mppi.reference.Path.track`), with the path's unit tangent t, its horizontal normal n
(t rotated +90 degrees about z) and b = t x n, the cross-track errors are y_e = n . (p - p_path(s))
and z_e = b . (p - p_path(s)). The desired direction of travel is

    d = Delta t - (y_e + sigma y_int) n - (z_e + sigma z_int) b,   normalised

(course chi_d = chi_path - atan((y_e + sigma y_int) / Delta), and the same in the vertical), with the
integral states

    y_int' = Delta y_e / (Delta^2 + (y_e + sigma y_int)^2)      (z_int likewise)

that cancel a constant current's drift (Borhaug et al. 2008, eq. 7-8). The pose controller is given
an aim point ``lead`` metres along d from the vehicle (on the last segment no further than the end,
and the end point itself within Delta of it) and the
heading rule's yaw at s. A position controller's push depends on the distance to its aim, not on a
speed; so the lead is adapted to hold the path's speed, by the relative speed error over a time
constant tau_lead: lead' = lead (speed - u_along) / (speed tau_lead), u_along the velocity along t,
within [0.1 Delta, 20 Delta] (a relative rule: the same on a 0.5 m and a 5 m vehicle).

On a :class:`~warp_mppi.reference.Trajectory` the aim point is the trajectory's position at the
clock plus ``lead`` metres along its direction of travel, the lead adapted by the along-track
position error (lead' = k_lead e_along) so that the controller keeps pace without a feed-forward.
Goals pass straight to the pose controller.

With a seafloor and an ``altitude`` (terrain following) the guidance is horizontal (the path, the
trajectory and the vehicle's position flattened onto z = 0, as the path metrics are) and the aim's
depth, a goal's too, is an altitude hold's: the hull's bottom ``altitude`` above the seafloor under
the vehicle's present position (z_aim = h(x, y) + bottom_depth + altitude), what a DVL or altimeter
under the hull measures; a pose controller behind it has no map of the terrain ahead.
"""

from __future__ import annotations

import numpy as np

from .. import checks
from ..reference import Path, Trajectory, end_state
from ..state import make_state, rotation_matrix
from ..terrain import check_altitudes, check_seafloor


class LineOfSight:
    """ILOS guidance (see the module docstring) around ``inner``, a pose controller with
    ``set_goal``, ``reset`` and ``command`` (e.g. :class:`~warp_mppi.control.PID`).

    Args:
        inner: the pose controller.
        hull_length: vehicle length (m): the default lookahead and the tracker's window.
        dt: control period (s).
        lookahead: Delta (m, > 0); None = ``hull_length``.
        integral_gain: sigma (>= 0).
        lead_time: tau_lead (s, > 0) of the speed-holding lead.
        lead_gain: k_lead (1/s, >= 0) of a trajectory's lead.
        seafloor: a :class:`~warp_mppi.terrain.Seafloor` for the altitude hold, or None.
        altitude: with a seafloor, the height (m, > 0) of the hull's bottom above it to hold instead
            of the reference's depth, or None (:meth:`set_altitude`).
        bottom_depth: depth (m) of the hull's bottom below the reference point
            (:func:`~warp_mppi.terrain.hull_bottom_depth`).
    """

    def __init__(self, inner, *, hull_length: float, dt: float, lookahead: float | None = None,
                 integral_gain: float = 0.2, lead_time: float = 5.0, lead_gain: float = 1.0, seafloor=None,
                 altitude=None, bottom_depth: float = 0.0):  # fmt: skip
        self.inner = inner
        self.hull_length = checks.positive("hull_length (m)", hull_length)
        self.dt = checks.positive("dt (s)", dt)
        self.lookahead = checks.positive("lookahead (m)", hull_length if lookahead is None else lookahead)
        self.integral_gain = checks.number("integral_gain", integral_gain, low=0.0)
        self.lead_time = checks.positive("lead_time (s)", lead_time)
        self.lead_gain = checks.number("lead_gain (1/s)", lead_gain, low=0.0)
        self.action_limits = inner.action_limits
        self.seafloor = check_seafloor(seafloor)
        self.bottom_depth = checks.number("bottom_depth (m)", bottom_depth, low=-1e3, high=1e3)
        self.reference: Path | Trajectory | None = None
        self._flat_path: Path | None = None
        self._goal = np.asarray(inner.goal, dtype=float)
        self.set_altitude(altitude)
        self.reset()

    def set_altitude(self, altitude) -> None:
        """Hold the hull's bottom ``altitude`` (m above the seafloor, > 0) from the next command, or
        the reference's depth (None); needs a seafloor."""
        a = float(check_altitudes(altitude, 1, self.seafloor)[0])
        self._altitude = a if np.isfinite(a) else None
        if self.reference is None:  # a goal: its own depth until the next command says otherwise
            self.inner.set_goal(self._goal)

    @property
    def altitude(self) -> float | None:
        """The altitude (m, of the hull's bottom) held above the seafloor, None for the reference's depth."""
        return self._altitude

    @property
    def info(self):
        return self.inner.info

    @property
    def goal(self) -> np.ndarray:
        """(13,) the goal: the end of the path or trajectory at rest (its last yaw), else the one set."""
        return self._goal.copy() if self.reference is None else end_state(self.reference)

    def reset(self) -> None:
        """Restart the progress, the integral states, the lead and the inner controller."""
        self.inner.reset()
        self.progress = 0.0
        self.clock = 0.0
        self.integral = np.zeros(2)
        self.lead = self.lookahead
        self.aim = None

    def set_goal(self, goal) -> None:
        """Go to a goal state: the inner controller's own task."""
        self.reference = None
        self.inner.set_goal(goal)
        self._goal = np.asarray(self.inner.goal, dtype=float)

    def set_path(self, path: Path) -> None:
        if not isinstance(path, Path):
            raise TypeError(f"path must be a warp_mppi.reference.Path, got {type(path).__name__}")
        self.reference = path
        self._flat_path = path.flattened()
        self.reset()

    def set_trajectory(self, trajectory: Trajectory) -> None:
        if not isinstance(trajectory, Trajectory):
            raise TypeError(f"trajectory must be a warp_mppi.reference.Trajectory, got {type(trajectory).__name__}")
        self.reference = trajectory
        self.reset()

    def command(self, state) -> np.ndarray:
        """The inner controller's wrench (6,) towards this command's aim point."""
        x = checks.state(state)
        ref = self.reference
        follow = self._altitude is not None
        view = x.copy()
        if follow:  # horizontal guidance: the vehicle flattened as the path is
            view[2] = 0.0
        goal = None
        if isinstance(ref, Path):
            goal = self._path_aim(self._flat_path if follow else ref, view)
        elif isinstance(ref, Trajectory):
            goal = self._trajectory_aim(ref, view, flat=follow)
        elif follow:
            goal = self._goal.copy()
        if follow:
            goal[2] = float(self.seafloor.height(x[0], x[1])) + self.bottom_depth + self._altitude
            self.aim = goal[:3].copy()
        if goal is not None:
            self.inner.set_goal(goal)
        return self.inner.command(x)

    def _path_aim(self, path: Path, x: np.ndarray) -> np.ndarray:
        p = x[:3]
        s, _ = path.track(p[None], path.window(self.hull_length), self.progress)
        self.progress = s = float(s[0])
        t = path.tangent_at(s)
        n = np.array([-t[1], t[0], 0.0])
        n = n / np.linalg.norm(n) if np.linalg.norm(n) > 1e-9 else np.array([0.0, 1.0, 0.0])
        b = np.cross(t, n)
        e = p - path.point_at(s)
        errors = np.array([n @ e, b @ e])
        delta, sigma = self.lookahead, self.integral_gain
        shifted = errors + sigma * self.integral
        self.integral += self.dt * delta * errors / (delta**2 + shifted**2)
        direction = delta * t - shifted[0] * n - shifted[1] * b
        direction /= np.linalg.norm(direction)
        u_along = (rotation_matrix(x[3:7]) @ x[7:10]) @ t
        growth = np.exp(np.clip(self.dt * (path.speed - u_along) / (path.speed * self.lead_time), -0.5, 0.5))
        self.lead = float(np.clip(self.lead * growth, 0.1 * delta, 20.0 * delta))
        # on the last segment the lead stops at the end, and within the lookahead the aim is the end point
        remaining = path.length - s
        lead = min(self.lead, remaining) if np.allclose(t, path.tangent_at(path.length)) else self.lead
        aim = path.polyline[-1] if remaining < delta else p + lead * direction
        self.aim = aim
        yaw = path.yaw_at(s)
        return make_state(aim, (0.0, 0.0, np.sin(0.5 * yaw), np.cos(0.5 * yaw)))

    def _trajectory_aim(self, traj: Trajectory, x: np.ndarray, flat: bool = False) -> np.ndarray:
        c = self.clock
        here, ahead = traj.position_at(c), traj.position_at(c + self.dt)
        if flat:
            here, ahead = here * [1.0, 1.0, 0.0], ahead * [1.0, 1.0, 0.0]
        velocity = (ahead - here) / self.dt
        speed = float(np.linalg.norm(velocity))
        aim = here
        if speed > 1e-9:
            v_hat = velocity / speed
            self.lead = float(np.clip(self.lead + self.dt * self.lead_gain * ((here - x[:3]) @ v_hat),
                                      0.0, 20.0 * self.lookahead))  # fmt: skip
            aim = here + self.lead * v_hat
        self.clock = c + self.dt
        self.aim = aim
        yaw = traj.yaw_at(c)
        return make_state(aim, (0.0, 0.0, np.sin(0.5 * yaw), np.cos(0.5 * yaw)))
