"""Rerun recordings of closed-loop runs: vehicle, obstacles, sampled rollouts, plan, path and plots.

Entity layout (timelines ``step`` and ``sim_time``)::

    world/obstacles/{i}         Cylinders3D / Ellipsoids3D / Mesh3D of a structure (static)
    world/seafloor              Mesh3D of the seafloor coloured by depth (static; with a seafloor)
    world/goals                 Points3D of the waypoints (static)
    world/reference_path        LineStrips3D of the path or trajectory followed (static; with one)
    world/reference             Points3D of the step's reference point (with a path or trajectory)
    world/vehicle               Transform3D; world/vehicle/hull Boxes3D of the vehicle's hull (static)
    world/path                  LineStrips3D of the executed path
    world/plan                  LineStrips3D of the plan rolled out by the prediction model (sampling controllers)
    world/rollouts              LineStrips3D of sampled rollouts coloured by weight (sampling controllers)
    plots/error/position        Scalars x y z (m)
    plots/error/angle           Scalars roll pitch yaw (rad)
    plots/wrench                Scalars X Y Z K M N (N, N m)
    plots/thrust                Scalars per thruster (N)
    plots/thruster_command      Scalars per thruster: the thrust planned (N) (thruster-space MPPI; not
                                in the default blueprint)
    plots/thruster_health       Scalars per thruster: the health MPPI plans with, told or estimated
                                (thruster-space MPPI; not in the default blueprint)
    plots/cost                  Scalars min, mean rollout cost (sampling controllers)
    plots/ess                   Scalars effective sample size (sampling controllers)
    plots/disturbance           Scalars estimated disturbance: world force X Y Z (N), body moment K M N (N m)
    plots/model_correction      Scalars the damping correction learnt online (controllers with a
                                ``model_correction``, e.g. MPPI): linear and quadratic, per axis
    plots/current_estimate      Scalars the water current learnt online (controllers with a
                                ``current_estimate``, e.g. MPPI): world x, y (m/s)
    plots/compute_ms            Scalars time per command (ms)
    plots/cross_track           Scalars cross-track error (m) against the path (with a path or trajectory)
    plots/altitude              Scalars height above the seafloor (m): the altitude (of the hull's bottom,
                                as a DVL there reads it), of the hull's lowest point, and the altitude asked
                                (with a seafloor)

The recorder uses only the controller interfaces of :mod:`warp_mppi.control.protocol`: any
:class:`~warp_mppi.control.Controller` is recorded; a :class:`~warp_mppi.control.SamplingController`
also gets its plan, rollouts, cost and ESS. Rerun is imported only when a :class:`Recorder` is made.

Files: the recording is written into a hidden temporary file beside ``path`` and takes its name only
when it is complete (flushed, footer written): see :mod:`warp_mppi.files`. Every flush waits at most
``flush_timeout`` seconds, and one runs every SERIES_FLUSH_STEPS steps, so that a full disk or a
failing file system ends the run with a :class:`RecordingError` within seconds instead of hanging.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from . import files
from .control.protocol import SamplingController
from .obstacles import Cylinder, Sphere, box_surface_points, hull_points_world
from .state import axis_errors
from .structures import MeshObstacle
from .terrain import hull_bottom_depth

SERIES_FLUSH_STEPS = 50  # plot rows are sent in bulk, and the file flushed, every this many steps, and on close
FLUSH_TIMEOUT = 5.0  # s a flush may take before the recording is declared failed
_FOOTER = b"RRF2FOOT"  # the end of a complete .rrd (rerun-sdk 0.41)


_STALLED: list = []  # streams whose file writer failed or stalled: never dropped, since that can block


class RecordingError(OSError):
    """The recording could not be written (a full disk, a failing file system); the partial file is removed."""


def stalled() -> bool:
    """Whether a recording's file writer failed in this process. rerun-sdk 0.41 can then block the
    interpreter's exit (its shutdown waits for the writer): the command-line programs end with
    ``os._exit`` instead, after flushing their output."""
    return bool(_STALLED)


def _disconnect(rec, timeout: float) -> bool:
    """``rec.disconnect()`` (closes the file, writes the footer), given ``timeout`` seconds; False if it
    did not finish (a stalled writer), in which case the stream is kept in _STALLED."""
    import threading

    done = threading.Event()

    def close():
        try:
            rec.disconnect()
        finally:
            done.set()

    threading.Thread(target=close, name="warp-mppi-recording-close", daemon=True).start()
    if not done.wait(timeout):
        _STALLED.append(rec)
        return False
    return True


# a perceptual dark-to-bright ramp (viridis' anchors): dark purple, blue, teal, green, yellow
_RAMP = np.array([(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)], dtype=float)
WEIGHT_DECADES = 4.0  # rollout weights from best/10^4 (darkest) to the best (yellow) on a log scale


def weight_colors(weights: np.ndarray) -> np.ndarray:
    """RGBA (n, 4) uint8 from weights: on a log scale over WEIGHT_DECADES below the best, dark purple
    (best / 10^4 or less, weight 0 included: a colliding sample, or one whose weight underflows)
    through blue, teal and green to yellow (the best), more opaque the higher."""
    w = np.asarray(weights, dtype=float)
    top = max(float(np.max(w)), 1e-300) if len(w) else 1.0
    with np.errstate(divide="ignore"):
        s = np.clip(1.0 + np.log10(np.maximum(w, 1e-300) / top) / WEIGHT_DECADES, 0.0, 1.0)
    x = s * (len(_RAMP) - 1)
    i = np.minimum(x.astype(int), len(_RAMP) - 2)
    rgb = _RAMP[i] + (x - i)[:, None] * (_RAMP[i + 1] - _RAMP[i])
    alpha = 110 + 145 * s
    return np.concatenate([rgb, alpha[:, None]], axis=1).astype(np.uint8)


# Series colours: x / roll / X / K red, y / pitch / Y / M green, z / yaw / Z / N blue; others from a
# qualitative palette (Tableau 10), so that no two series of one plot share a colour.
_AXIS_COLORS = [(228, 26, 28), (77, 175, 74), (55, 126, 184)]
_PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
            (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]  # fmt: skip


MODEL_CORRECTION_SERIES = [f"{kind} {a}" for kind in ("linear", "quadratic") for a in ("X", "Y", "Z", "K", "M", "N")]


@dataclasses.dataclass(frozen=True)
class Plot:
    """One time-series view of the default blueprint: entity ``plots/<entity>``, its title (with the
    unit), the series names and colours, and which of the entity's series it shows (None: all)."""

    entity: str
    title: str
    names: tuple[str, ...]
    colors: tuple[tuple[int, int, int], ...]
    show: tuple[int, ...] | None = None


def plots_for(vehicle, scenario=None) -> list[Plot]:
    """The plots of a recording of ``vehicle`` in ``scenario`` (the cross-track error with a path or
    trajectory), in the order of the blueprint (two columns, row by row). Add a plot here (and log
    ``plots/<entity>``) to extend the recording."""
    n = vehicle.thrusters.count if vehicle.thrusters else 0
    xyz = tuple(_AXIS_COLORS)
    six = xyz + xyz
    return [
        Plot("error/position", "position error (m)", ("x", "y", "z"), xyz),
        Plot("error/angle", "angle error (rad)", ("roll", "pitch", "yaw"), xyz),
        Plot("wrench", "commanded force (N)", ("X", "Y", "Z", "K", "M", "N"), six, (0, 1, 2)),
        Plot("wrench", "commanded moment (N m)", ("X", "Y", "Z", "K", "M", "N"), six, (3, 4, 5)),
        Plot("disturbance", "disturbance force, world (N)", ("X", "Y", "Z", "K", "M", "N"), six, (0, 1, 2)),
        Plot("disturbance", "disturbance moment, body (N m)", ("X", "Y", "Z", "K", "M", "N"), six, (3, 4, 5)),
        Plot("thrust", "thrust (N), a line per thruster", tuple(f"thruster {i}" for i in range(n)),
             tuple(_PALETTE[i % len(_PALETTE)] for i in range(n))),
        Plot("cost", "rollout cost (dimensionless)", ("min", "mean"), xyz[:2]),
        Plot("ess", "effective sample size (samples)", ("ESS",), (_PALETTE[4],)),
        Plot("compute_ms", "compute time per command (ms)", ("ms",), (_PALETTE[7],)),
    ] + ([Plot("cross_track", "cross-track error (m)", ("cross-track error",), (_PALETTE[6],))]
         if scenario is not None and scenario.reference is not None else []) + (
        [Plot("altitude", "height above the seafloor (m)", ALTITUDE_SERIES, (_PALETTE[0], _PALETTE[1], _PALETTE[2]))]
        if scenario is not None and getattr(scenario, "seafloor", None) is not None else [])  # fmt: skip


ALTITUDE_SERIES = ("altitude (hull bottom)", "hull's lowest point", "asked")
_DEPTH_RAMP = np.array([[40, 40, 110], [40, 110, 150], [90, 160, 120], [190, 170, 110], [230, 210, 170]], float)


def depth_colors(heights: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 colours of seafloor heights: deep blue at the lowest, sand at the highest."""
    h = np.asarray(heights, float)
    span = float(np.ptp(h)) or 1.0
    x = (h - h.min()) / span * (len(_DEPTH_RAMP) - 1)
    i = np.minimum(x.astype(int), len(_DEPTH_RAMP) - 2)
    return (_DEPTH_RAMP[i] + (x - i)[:, None] * (_DEPTH_RAMP[i + 1] - _DEPTH_RAMP[i])).astype(np.uint8)


def scene_bounds(scenario, vehicle) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) corners (3,) of the box a recording's camera frames: the start, the goals and the
    part of each obstacle nearest the straight path through them, with one and a half hull lengths around."""
    path = np.array([scenario.start[:3], *(w[:3] for w in scenario.waypoints)], dtype=float)
    if scenario.reference is not None:  # a path or trajectory: its polyline
        path = np.vstack([path, np.asarray(scenario.reference.polyline, dtype=float)])
    t = np.linspace(0.0, 1.0, 64)[:, None]
    line = np.concatenate([a + t * (b - a) for a, b in zip(path[:-1], path[1:])]) if 1 < len(path) <= 32 else path
    pts = [path]
    for ob in scenario.obstacles:
        if isinstance(ob, Cylinder):  # the point of its axis nearest the path, and its radius
            axis = ob.p1 + np.linspace(0.0, 1.0, 201)[:, None] * (ob.p2 - ob.p1)
            near = axis[np.argmin(np.min(np.linalg.norm(axis[:, None] - line[None], axis=2), axis=1))]
            pts.append(near + ob.radius * np.array([[-1.0, -1, -1], [1, 1, 1]]))
        elif isinstance(ob, Sphere):
            pts.append(ob.center + ob.radius * np.array([[-1.0, -1, -1], [1, 1, 1]]))
        elif isinstance(ob, MeshObstacle):  # its vertex nearest the path
            v = ob.world_vertices
            pts.append(v[np.argmin(np.min(np.linalg.norm(v[:, None] - line[None], axis=2), axis=1))][None])
    allp = np.vstack(pts)
    pad = 1.5 * float(np.max(vehicle.hull.size))
    return allp.min(axis=0) - pad, allp.max(axis=0) + pad


def default_blueprint(scenario, vehicle, plots: list[Plot] | None = None):
    """The blueprint a recording opens with: on the left the 3-D world seen from above and beside the
    path (the camera frames :func:`scene_bounds`), on the right the ``plots`` (default: the
    scenario's :func:`plots_for`) in two columns, each titled with its unit, without legends over
    the data (series are told apart by colour: x red, y green, z blue, in the order of the title;
    hover a line for its name); the time panel on ``sim_time`` (seconds)."""
    import rerun as rr
    import rerun.blueprint as rrb

    low, high = scene_bounds(scenario, vehicle)
    centre = (low + high) / 2
    size = float(np.linalg.norm(high - low))
    eye = centre + 0.8 * size * np.array([-0.15, -0.6, 0.79])  # above and to the right of the path, a little behind
    view3d = rrb.Spatial3DView(
        origin="world", name="3D world (m): vehicle, plan (cyan), rollouts by weight (purple low, yellow best)",
        eye_controls=rrb.EyeControls3D(kind="Orbital", position=eye, look_target=centre, eye_up=[0.0, 0.0, 1.0]),
    )  # fmt: skip
    views = []
    for p in plots if plots is not None else plots_for(vehicle, scenario):
        names = ", ".join(p.names[i] for i in (p.show or range(len(p.names))))
        overrides = None
        if p.show is not None:
            visible = [i in p.show for i in range(len(p.names))]
            overrides = {f"plots/{p.entity}": rr.SeriesLines.from_fields(visible_series=visible)}
        views.append(rrb.TimeSeriesView(
            origin=f"plots/{p.entity}", name=f"{p.title}: {names}" if 2 <= names.count(", ") + 1 <= 3 else p.title,
            plot_legend=rrb.PlotLegend(visible=False), overrides=overrides,
        ))  # fmt: skip
    return rrb.Blueprint(
        rrb.Horizontal(view3d, rrb.Grid(*views, grid_columns=2), column_shares=[1, 1]),
        rrb.TimePanel(timeline="sim_time", state="collapsed"),
        collapse_panels=True,
    )


class Recorder:
    """Writes one run into ``path`` (.rrd) on its own ``rr.RecordingStream``.

    Args:
        path: output file (.rrd); FileExistsError if it exists and not ``force``.
        scenario: the :class:`~warp_mppi.experiments.Scenario` (vehicle hull, obstacles and goals are
            logged static).
        rollouts: sampled rollouts to log per step (the best always included), >= 0.
        force: overwrite an existing file.
        application_id: Rerun application id.
        flush_timeout: seconds one flush of the file may take (> 0) before :class:`RecordingError`.

    Use as a context manager, or call :meth:`close`. ``path`` appears only once the recording is
    complete: at :meth:`close`, or when the ``with`` block ends normally or by KeyboardInterrupt (also
    :class:`~warp_mppi.files.Interrupted`: SIGTERM, SIGHUP), which leaves a valid recording of every
    step logged so far. Any other exception, and :meth:`abort`, remove the partial file instead.
    Without ``force`` an existing ``path`` is never replaced, even one another process wrote meanwhile.
    """

    def __init__(self, path, scenario, *, rollouts: int = 64, force: bool = False, application_id="warp_mppi",
                 flush_timeout: float = FLUSH_TIMEOUT):  # fmt: skip
        import rerun as rr

        self.rec = None
        self._broken = False
        self._temp = None
        self.path = files.check_path(path, "recording")
        if self.path.suffix != ".rrd":
            raise ValueError(f"recording path must end in .rrd, got {str(self.path)!r}")
        if self.path.exists() and not force:
            raise FileExistsError(f"{self.path} exists; use --force (force=True) to overwrite it")
        if isinstance(rollouts, bool) or not isinstance(rollouts, (int, np.integer)) or rollouts < 0:
            raise ValueError(f"rollouts must be an integer >= 0, got {rollouts!r}")
        if isinstance(flush_timeout, bool) or not isinstance(flush_timeout, (int, float)) or not 0 < flush_timeout < 1e6:
            raise ValueError(f"flush_timeout must be a number of seconds in (0, 1e6), got {flush_timeout!r}")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ValueError(f"recording {self.path} cannot be written: {exc.strerror or exc}") from None
        self.rr = rr
        self.rollouts = int(rollouts)
        self.force = bool(force)
        self.flush_timeout = float(flush_timeout)
        self.scenario = scenario
        self.vehicle = scenario.plant_vehicle()
        self._temp = files.temp_path(self.path, ".rrd")
        self.rec = rr.RecordingStream(application_id, recording_id=f"{scenario.name}-{scenario.buoyancy}")
        blueprint = default_blueprint(scenario, self.vehicle)
        self._mission = _tracked_path(scenario)  # (path, window) of the cross-track plot, or None
        self._progress = 0.0
        self._path = np.empty((1024, 3), dtype=np.float32)  # grows by doubling
        self._path_len = 0
        self._hull_points = None  # the hull's surface samples for the altitude plot (with a seafloor)
        self._series: dict[str, tuple[list, list, list]] = {}  # entity -> steps, times, rows
        self._poses: tuple[list, list, list] = ([], [], [])  # vehicle transforms, sent in bulk too
        try:
            try:
                self.rec.save(self._temp, default_blueprint=blueprint)
            except Exception as exc:  # rerun raises RuntimeError when it cannot even start the file
                raise RecordingError(self._describe(str(exc))) from None
            self._log_static()
            self._log_state(0, 0.0, scenario.start)
            self._flush()  # the file can be written at all
        except BaseException:
            self.abort()
            raise

    def _log_static(self) -> None:
        rr, rec = self.rr, self.rec
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for i, ob in enumerate(self.scenario.obstacles):
            rec.log(f"world/obstacles/{i}", ob.draw(rr), static=True)
        floor = getattr(self.scenario, "seafloor", None)
        if floor is not None:
            verts, tris = floor.mesh()
            rec.log("world/seafloor", rr.Mesh3D(vertex_positions=verts.astype(np.float32), triangle_indices=tris.astype(np.uint32),
                                                vertex_colors=depth_colors(verts[:, 2])), static=True)  # fmt: skip
        goals = np.array([w[:3] for w in self.scenario.waypoints])
        rec.log("world/goals", rr.Points3D(goals, radii=0.15, colors=[(60, 200, 90)]), static=True)
        if self.scenario.reference is not None:
            line = self.scenario.reference.polyline
            rec.log("world/reference_path", rr.LineStrips3D([line], colors=[(60, 200, 90)], radii=0.03), static=True)
        hull = self.vehicle.hull
        rec.log(
            "world/vehicle/hull",
            rr.Boxes3D(centers=[hull.center], half_sizes=[np.asarray(hull.size) / 2], colors=[(240, 200, 40, 90)],
                       fill_mode="solid"),  # fmt: skip
            static=True,
        )
        series = {p.entity: p for p in plots_for(self.vehicle, self.scenario)}  # per entity (its views agree)
        for entity, p in series.items():
            rec.log(f"plots/{entity}", rr.SeriesLines(names=list(p.names), colors=list(p.colors)), static=True)
        # the damping correction (controllers with a model_correction): logged, not in the default layout
        rec.log("plots/model_correction", rr.SeriesLines(names=MODEL_CORRECTION_SERIES), static=True)
        rec.log("plots/current_estimate", rr.SeriesLines(names=["x", "y"]), static=True)

    def _set_time(self, step: int, sim_time: float) -> None:
        self.rec.set_time("step", sequence=step)
        self.rec.set_time("sim_time", duration=sim_time)

    def _log_state(self, step: int, sim_time: float, state: np.ndarray) -> None:
        rr, rec = self.rr, self.rec
        self._set_time(step, sim_time)
        steps, times, poses = self._poses
        steps.append(step)
        times.append(sim_time)
        poses.append(np.asarray(state[:7], dtype=np.float64))
        if self._path_len == len(self._path):
            self._path = np.concatenate([self._path, np.empty_like(self._path)])
        self._path[self._path_len] = state[:3]
        self._path_len += 1
        rec.log("world/path", rr.LineStrips3D([self._path[: self._path_len]], colors=[(235, 235, 235)]))

    def _scalars(self, entity: str, step: int, sim_time: float, values) -> None:
        """Buffer one row of a plot; rows (and vehicle poses) go out in bulk with send_columns every
        SERIES_FLUSH_STEPS steps and on :meth:`close`."""
        steps, times, rows = self._series.setdefault(entity, ([], [], []))
        steps.append(step)
        times.append(sim_time)
        rows.append(np.asarray(values, dtype=np.float64))

    def _flush_series(self) -> None:
        rr = self.rr
        steps, times, poses = self._poses
        if steps:
            p = np.array(poses)
            self.rec.send_columns(
                "world/vehicle",
                indexes=[rr.TimeColumn("step", sequence=steps), rr.TimeColumn("sim_time", duration=times)],
                columns=rr.Transform3D.columns(translation=p[:, :3], quaternion=p[:, 3:7]),
            )
            for buf in self._poses:
                buf.clear()
        for entity, (steps, times, rows) in self._series.items():
            if not steps:
                continue
            width = len(rows[0])
            self.rec.send_columns(
                entity,
                indexes=[rr.TimeColumn("step", sequence=steps), rr.TimeColumn("sim_time", duration=times)],
                columns=rr.Scalars.columns(scalars=np.concatenate(rows)).partition([width] * len(rows)),
            )
            steps.clear()
            times.clear()
            rows.clear()

    def _flush(self) -> None:
        """Wait (at most ``flush_timeout`` s) until everything logged is in the file; RecordingError if
        it cannot be written."""
        try:
            self.rec.flush(timeout_sec=self.flush_timeout)
        except Exception as exc:  # rerun raises RuntimeError: a failed file writer, or the timeout
            self._broken = True
            raise RecordingError(self._describe(str(exc))) from None

    def _describe(self, reason: str) -> str:
        full = free_bytes(self._temp.parent) < 1 << 20
        why = f"the file system is full ({reason})" if full else reason
        return f"recording {self.path} could not be written: {why}"

    def log_step(self, step: int, sim_time: float, state, command, thrusts, controller, compute_ms: float) -> None:
        """Log control step ``step`` (0-based), ending at ``sim_time`` (s) in plant ``state`` (13,).
        A signal meanwhile waits until the step is logged whole (:func:`warp_mppi.files.critical`)."""
        with files.critical():
            self._log_step(step, sim_time, state, command, thrusts, controller, compute_ms)

    def _log_step(self, step, sim_time, state, command, thrusts, controller, compute_ms) -> None:
        state = np.asarray(state, float)
        self._log_state(step + 1, sim_time, state)
        err = axis_errors(state[None], controller.goal)[0]
        k = step + 1
        self._scalars("plots/error/position", k, sim_time, err[:3])
        self._scalars("plots/error/angle", k, sim_time, err[3:])
        self._scalars("plots/wrench", k, sim_time, command)
        self._scalars("plots/thrust", k, sim_time, thrusts)
        planned = getattr(controller, "thruster_command", None)
        if planned is not None:  # a thruster-space controller: what it sent
            self._scalars("plots/thruster_command", k, sim_time, planned)
        if planned is not None or getattr(controller, "thruster_health_observed", None) is not None:
            # the health it assumed (thruster space), or estimated (either space)
            self._scalars("plots/thruster_health", k, sim_time, controller.thruster_health)
        self._scalars("plots/compute_ms", k, sim_time, [compute_ms])
        floor = getattr(self.scenario, "seafloor", None)
        if floor is not None:
            hull = self.vehicle.hull
            if self._hull_points is None:
                self._hull_points = box_surface_points(hull.size, hull.center)
            lowest = float(np.min(floor.altitude(hull_points_world(state[None], self._hull_points)[0])))
            asked = self.scenario.altitude if self.scenario.altitude is not None else np.nan
            held = float(floor.altitude(state[:3])) - hull_bottom_depth(hull)
            self._scalars("plots/altitude", k, sim_time, [held, lowest, asked])
        if self._mission is not None:
            path, window = self._mission
            here = state[None, :3] * ([1.0, 1.0, 0.0] if getattr(self.scenario, "altitude", None) is not None else 1.0)
            s, d = path.track(here, window, self._progress)
            self._progress = float(s[0])
            self._scalars("plots/cross_track", k, sim_time, d)
            point = _reference_point(controller)
            if point is not None:
                self.rec.log("world/reference", self.rr.Points3D([point], radii=0.08, colors=[(255, 90, 200)]))
        if k % SERIES_FLUSH_STEPS == 0:
            self._flush_series()
            self._flush()
        if not isinstance(controller, SamplingController) or controller.info is None:
            return
        info = controller.info
        self._scalars("plots/ess", k, sim_time, [info.ess])
        self._scalars("plots/disturbance", k, sim_time, controller.disturbance)
        correction = getattr(controller, "model_correction", None)
        if correction is not None:
            self._scalars("plots/model_correction", k, sim_time, np.ravel(correction))
        current = getattr(controller, "current_estimate", None)
        if current is not None:
            self._scalars("plots/current_estimate", k, sim_time, np.ravel(current)[:2])
        if np.isfinite(info.min_cost):
            self._scalars("plots/cost", k, sim_time, [info.min_cost, info.mean_cost])
        rr, rec = self.rr, self.rec
        rec.log("world/plan", rr.LineStrips3D([controller.predict(state)[:, :3]], colors=[(80, 220, 255)], radii=0.04))
        if self.rollouts and controller.store_rollouts:
            w = controller.weights
            n = min(self.rollouts, len(w))
            best = int(np.argmax(w))
            others = np.linspace(0, len(w) - 1, n, dtype=int)
            idx = np.unique(np.concatenate([[best], others]))[:n]
            if best not in idx:
                idx[-1] = best
            pos = controller.rollout_positions_of(idx)
            rec.log(
                "world/rollouts",
                rr.LineStrips3D(pos.astype(np.float32), colors=weight_colors(w[idx]), radii=rr.Radius.ui_points(2.0)),
            )

    def close(self) -> None:
        """Flush, write the footer and give the file its name ``path`` (idempotent). RecordingError
        (the partial file removed) if it cannot be written; FileExistsError if, without ``force``,
        another process created ``path`` meanwhile. Signals wait until it is done."""
        if self.rec is None:
            return
        with files.critical():
            try:
                self._flush_series()
                self._flush()
                rec, self.rec = self.rec, None
                if not _disconnect(rec, self.flush_timeout):  # writes the footer
                    raise RecordingError(self._describe("closing the file did not finish"))
                if not has_footer(self._temp):
                    raise RecordingError(self._describe("the footer is missing"))
                files.commit(self._temp, self.path, overwrite=self.force)
            except BaseException:
                self.abort()
                raise

    def abort(self) -> None:
        """Stop recording and remove the partial file; ``path`` is left as it was (idempotent)."""
        rec, self.rec = self.rec, None
        if rec is not None:
            if not self._broken:
                try:
                    rec.flush(timeout_sec=self.flush_timeout)
                except Exception:
                    self._broken = True
            if self._broken:  # disconnect() would wait for the failed writer forever
                _STALLED.append(rec)
            else:
                _disconnect(rec, self.flush_timeout)
        if self._temp is not None:
            files.discard(self._temp)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None or issubclass(exc_type, KeyboardInterrupt):
            self.close()
        else:
            self.abort()
        return False


def _tracked_path(scenario):
    """(path, tracker window) for the cross-track plot of a scenario with a path or trajectory, or None;
    with an altitude (the depth follows the seabed) the path in the horizontal plane, as the metrics."""
    ref = scenario.reference
    if ref is None:
        return None
    path = ref.as_path()
    if getattr(scenario, "altitude", None) is not None:
        path = path.flattened()
    return path, path.window(float(scenario.plant_vehicle().hull.size[0]))


def _reference_point(controller):
    """The position the controller is asked to be at next: MPPI's first horizon reference, the
    line-of-sight guidance's aim point, or None."""
    states = getattr(controller, "reference_states", None)
    if states is not None:
        return np.asarray(states)[0, :3]
    aim = getattr(controller, "aim", None)
    return None if aim is None else np.asarray(aim)


def has_footer(path) -> bool:
    """Whether the .rrd file ends with the footer rerun writes when a recording is closed cleanly."""
    try:
        with open(path, "rb") as fh:
            fh.seek(max(0, os.fstat(fh.fileno()).st_size - 32))
            return _FOOTER in fh.read()
    except OSError:
        return False


def free_bytes(folder) -> int:
    """Bytes an unprivileged process can still write on the file system of ``folder`` (a large number if unknown)."""
    try:
        st = os.statvfs(folder)
        return st.f_bavail * st.f_frsize
    except (OSError, AttributeError):
        return 1 << 62

