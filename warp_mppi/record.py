"""Rerun recordings of closed-loop runs: vehicle, obstacles, sampled rollouts, plan, path and plots.

Entity layout (timelines ``step`` and ``sim_time``)::

    world/obstacles/{i}         Cylinders3D / Ellipsoids3D (static)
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
    plots/cost                  Scalars min, mean rollout cost (sampling controllers)
    plots/ess                   Scalars effective sample size (sampling controllers)
    plots/disturbance           Scalars estimated disturbance: world force X Y Z (N), body moment K M N (N m)
    plots/compute_ms            Scalars time per command (ms)
    plots/cross_track           Scalars cross-track error (m) against the path (with a path or trajectory)

The recorder uses only the controller interfaces of :mod:`warp_mppi.control.protocol`: any
:class:`~warp_mppi.control.Controller` is recorded; a :class:`~warp_mppi.control.SamplingController`
also gets its plan, rollouts, cost and ESS. Rerun is imported only when a :class:`Recorder` is made.

Files: the recording is written into a hidden temporary file beside ``path`` and takes its name only
when it is complete (flushed, footer written): see :mod:`warp_mppi.files`. Every flush waits at most
``flush_timeout`` seconds, and one runs every SERIES_FLUSH_STEPS steps, so that a full disk or a
failing file system ends the run with a :class:`RecordingError` within seconds instead of hanging.
"""

from __future__ import annotations

import os

import numpy as np

from . import files
from .control.protocol import SamplingController
from .state import axis_errors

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


def _weight_colors(weights: np.ndarray) -> np.ndarray:
    """RGBA (n, 4) uint8 from weights: dark blue (low) to yellow (best), grey for weight 0."""
    w = weights / max(float(np.max(weights)), 1e-30)
    s = np.sqrt(np.clip(w, 0.0, 1.0))
    rgb = np.stack([40 + 215 * s, 60 + 170 * s, 160 - 130 * s], axis=1)
    alpha = 60 + 195 * s
    out = np.concatenate([rgb, alpha[:, None]], axis=1).astype(np.uint8)
    out[weights <= 0.0] = (120, 120, 120, 50)
    return out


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
        import rerun.blueprint as rrb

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
        blueprint = rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial3DView(origin="world", name="3D"),
                rrb.Vertical(
                    *(
                        rrb.TimeSeriesView(origin=f"plots/{p}", name=p)
                        for p in ("error/position", "error/angle", "wrench", "thrust", "cost", "ess", "disturbance")
                        + (("cross_track",) if scenario.reference is not None else ())
                    )
                ),
                column_shares=[3, 2],
            ),
            collapse_panels=True,
        )
        self._mission = _tracked_path(scenario)  # (path, window) of the cross-track plot, or None
        self._progress = 0.0
        self._path = np.empty((1024, 3), dtype=np.float32)  # grows by doubling
        self._path_len = 0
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
        goals = np.array([w[:3] for w in self.scenario.waypoints])
        rec.log("world/goals", rr.Points3D(goals, radii=0.15, colors=[(60, 200, 90)]), static=True)
        if self.scenario.reference is not None:
            line = self.scenario.reference.polyline
            rec.log("world/reference_path", rr.LineStrips3D([line], colors=[(60, 200, 90)], radii=0.03), static=True)
        hull = self.vehicle.hull
        rec.log(
            "world/vehicle/hull",
            rr.Boxes3D(centers=[hull.center], half_sizes=[np.asarray(hull.size) / 2], colors=[(240, 200, 40)],
                       fill_mode="solid"),  # fmt: skip
            static=True,
        )
        names = {
            "error/position": ["x", "y", "z"],
            "error/angle": ["roll", "pitch", "yaw"],
            "wrench": ["X", "Y", "Z", "K", "M", "N"],
            "thrust": [f"thruster {i}" for i in range(self.vehicle.thrusters.count if self.vehicle.thrusters else 0)],
            "cost": ["min", "mean"],
            "ess": ["ESS"],
            "disturbance": ["X", "Y", "Z", "K", "M", "N"],
            "compute_ms": ["ms"],
            "cross_track": ["cross-track error (m)"],
        }
        for entity, labels in names.items():
            rec.log(f"plots/{entity}", rr.SeriesLines(names=labels), static=True)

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
        rec.log("world/path", rr.LineStrips3D([self._path[: self._path_len]], colors=[(240, 200, 40)]))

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
        self._scalars("plots/compute_ms", k, sim_time, [compute_ms])
        if self._mission is not None:
            path, window = self._mission
            s, d = path.track(state[None, :3], window, self._progress)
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
                rr.LineStrips3D(pos.astype(np.float32), colors=_weight_colors(w[idx]), radii=0.01),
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
    """(path, tracker window) for the cross-track plot of a scenario with a path or trajectory, or None."""
    from .reference import Path

    ref = scenario.reference
    if ref is None:
        return None
    path = ref if isinstance(ref, Path) else ref.as_path()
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

