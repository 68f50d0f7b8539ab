"""The MPPI controller as a ROS 2 node (public rclpy API only).

Inputs: odometry (nav_msgs/Odometry), goal (geometry_msgs/PoseStamped), a path to follow (nav_msgs/Path
on ``path_topic`` at ``path_speed``, heading along it), obstacles (visualization_msgs/MarkerArray), thruster
health (std_msgs/Float64MultiArray on ``thruster_health_topic``, one value in [0, 1] per thruster; planned
with in ``action_space: thrusters``; in the wrench space a lost one stops ``adapt_damping``'s correction). Outputs at the control rate: the body wrench
(geometry_msgs/WrenchStamped), one std_msgs/Float64 per thruster (the planned thrusts with
``action_space: thrusters``, else the wrench allocated by pinv and clipping), the plan (nav_msgs/Path)
and a status (std_msgs/Float64MultiArray, layout in :data:`~warp_mppi.ros.messages.STATUS_FIELDS`, the
health MPPI plans with, told or estimated, among it).

Timing: a command is computed in the odometry callback, on the first odometry whose stamp reaches the
next control instant (a grid of 1/rate from the first command), so the latency from odometry to wrench
is one MPPI command. A watchdog timer at the control rate on the node's clock (simulated time with
``use_sim_time``) publishes the zero wrench when no valid odometry came for ``odometry_timeout``.
"""

from __future__ import annotations

import collections
import time
import warnings

import numpy as np
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry, Path
from rclpy.duration import Duration
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension
from visualization_msgs.msg import MarkerArray

from . import guard
from . import messages as msgs
from . import params as prm
from ._lib import (
    MeshObstacle, MPPIController, ReferencePath, config_file_fields, current_estimate_of, disturbance_of, load_obstacles,
    load_seafloor, load_vehicle, make_config, make_goal, model_correction_of, preset_names,
)

ODOMETRY_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)  # matches reliable and best effort
COMMAND_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


class ControllerNode(guard.Warnings, prm.ParameterNode):
    """MPPI on the vehicle's bus. Keyword arguments go to ``rclpy.node.Node`` (``context``,
    ``parameter_overrides``, ``cli_args``, ...). Raises :class:`~warp_mppi.ros.params.ParameterError`
    for a bad parameter, before any Warp buffer is allocated.

    Attributes for inspection: ``controller`` (the :class:`MPPIController`), ``mode`` (a status code),
    ``warnings`` (the last safety and refusal messages, at most :data:`~warp_mppi.ros.guard.RECENT`),
    ``warning_counts`` (per kind), ``callback_errors`` (exceptions caught at a callback boundary, each
    answered by a zero wrench), ``commands`` (count).

    No message ends the node: a bad one is refused with a throttled warning (at most one log line per
    kind every few seconds) and answered by a zero wrench while the input stays bad; an exception
    inside a callback is caught at its boundary (:func:`~warp_mppi.ros.guard.boundary`).
    """

    def __init__(self, node_name: str = "warp_mppi_controller", **kwargs):
        super().__init__(node_name, **kwargs)

    # -- start-up --------------------------------------------------------------------------------

    def _setup(self) -> None:
        p = self.params = prm.read(self, prm.CONTROLLER, strict=self._strict)
        self._log = guard.WarningLog(self.get_logger())  # first: start-up warnings (a goal in an obstacle) use it
        if p.preset not in preset_names():
            raise prm.ParameterError("preset", f"must be one of {', '.join(preset_names())}; got {p.preset!r}")
        self._ned = p.frame_convention == "ned_frd"
        self._twist_in_world = p.twist_frame == "world"
        goal = None
        if p.goal:
            try:
                goal = msgs.goal_from_list(p.goal, ned=self._ned)
            except ValueError as exc:
                raise prm.ParameterError("goal", str(exc)) from None
        try:
            vehicle = load_vehicle(p.vehicle, "controller")
        except (ValueError, TypeError, OSError) as exc:
            raise prm.ParameterError("vehicle", str(exc)) from None
        obstacles = ()
        if p.obstacles_file:
            try:
                with warnings.catch_warnings(record=True) as caught:  # a mesh that is not watertight
                    warnings.simplefilter("always")
                    obstacles = load_obstacles(p.obstacles_file, vehicle)
            except ValueError as exc:
                raise prm.ParameterError("obstacles_file", str(exc)) from None
            self._forward(caught)
        self._meshes = tuple(o for o in obstacles if isinstance(o, MeshObstacle))  # kept when the topic's list changes
        seafloor = None
        if p.seafloor_file:
            try:
                seafloor = load_seafloor(p.seafloor_file, origin=p.seafloor_origin or None, cell=p.seafloor_cell,
                                         device=p.device)  # fmt: skip
            except (ValueError, TypeError) as exc:
                raise prm.ParameterError("seafloor_file", str(exc)) from None
        elif p.altitude is not None:
            raise prm.ParameterError("altitude", "needs a seafloor_file (the altitude is held above it)")
        changes = {k: getattr(p, k) for k in ("samples", "horizon", "seed", "collision_margin") if getattr(p, k) is not None}
        changes["device"] = p.device
        changes["action_space"] = p.action_space
        if p.estimate_thruster_health is not None:
            changes["estimate_thruster_health"] = p.estimate_thruster_health
        if p.rate is not None:
            changes["dt"] = 1.0 / p.rate
        tuned = {}
        if p.config_file:
            try:
                tuned = config_file_fields(p.config_file)
            except (ValueError, TypeError) as exc:
                raise prm.ParameterError("config_file", str(exc)) from None
        try:
            cfg = make_config(p.preset, **{**tuned, **changes})
        except (ValueError, TypeError) as exc:
            raise prm.ParameterError(None, f"invalid MPPI parameters: {exc}") from None
        placeholder = make_goal([0.0, 0.0, 0.0])
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                self.controller = MPPIController(cfg, vehicle, goal if goal is not None else placeholder, obstacles,
                                                 seafloor=seafloor, altitude=p.altitude)  # fmt: skip
        except (ValueError, TypeError) as exc:
            raise prm.ParameterError(None, f"invalid controller parameters: {exc}") from None
        self._forward(caught)
        self.vehicle = vehicle
        self.config = cfg
        self._period_ns = round(cfg.dt * 1e9)
        # The first command loads (or compiles) the Warp kernels: do it now, not on the first odometry.
        self.controller.command(placeholder)
        self.controller.predict(placeholder)
        self.controller.reset()

        self._has_goal = goal is not None
        self._obstacle_key = msgs.obstacle_key(o for o in obstacles if not isinstance(o, MeshObstacle))
        self.mode = msgs.MODE_IDLE
        self.callback_errors = 0
        self.refused_messages = 0  # odometry, goals and obstacle lists refused
        self._obstacle_fault: str | None = None  # an obstacle list refused: zero until a valid one
        self.commands = 0
        self.odometry_count = 0
        self._fault: str | None = None
        self._start_ns = self.get_clock().now().nanoseconds
        self._last_valid_ns: int | None = None
        self._last_output_ns: int | None = None
        self._next_due: int | None = None
        self._last_stamp: int | None = None
        self._intervals: collections.deque[int] = collections.deque(maxlen=16)  # odometry stamp spacing
        self._last_cmd_stamp: int | None = None
        self._last_wrench: WrenchStamped | None = None
        self._last_state: np.ndarray | None = None
        self.last_command: np.ndarray | None = None
        self.last_latency_ms = self.last_compute_ms = float("nan")

        self._wrench_pub = self.create_publisher(WrenchStamped, p.wrench_topic, COMMAND_QOS)
        n_thr = vehicle.thrusters.count if vehicle.thrusters is not None else 0
        self._thruster_pubs = (
            [self.create_publisher(Float64, f"{p.thruster_topic_prefix}{i}/input", COMMAND_QOS) for i in range(n_thr)]
            if p.thruster_topic_prefix
            else []
        )
        self._path_pub = self.create_publisher(Path, p.plan_topic, 1) if p.plan_topic else None
        self._status_pub = self.create_publisher(Float64MultiArray, p.status_topic, 10) if p.status_topic else None
        self.create_subscription(Odometry, p.odometry_topic, self._on_odometry, ODOMETRY_QOS)
        self.create_subscription(PoseStamped, p.goal_topic, self._on_goal, 10)
        if p.path_topic:
            self.create_subscription(Path, p.path_topic, self._on_path, 10)
        if p.obstacles_topic:
            self.create_subscription(MarkerArray, p.obstacles_topic, self._on_obstacles, 10)
        if p.thruster_health_topic and n_thr:
            self.create_subscription(Float64MultiArray, p.thruster_health_topic, self._on_health, 10)
        self._watchdog_timer = self.create_timer(cfg.dt, self._watchdog)
        self.get_logger().info(
            f"MPPI K={cfg.samples} T={cfg.horizon} dt={cfg.dt:g} s on {cfg.device}; odometry {p.odometry_topic}, "
            f"wrench {p.wrench_topic}, goal {p.goal_topic} ({p.world_frame}, {p.frame_convention})"
        )

    # -- helpers ---------------------------------------------------------------------------------

    def _warn(self, text: str, kind: str = "node") -> None:
        self._log.warn(kind, text)

    def _forward(self, caught) -> None:
        for w in caught:
            self._warn(str(w.message), "library")

    def _on_callback_error(self, kind: str, exc: Exception) -> None:
        """An exception escaped a callback: count it, warn (throttled), zero wrench until valid odometry."""
        self.callback_errors += 1
        self._warn(f"{type(exc).__name__} in the {kind} callback: {exc}; publishing a zero wrench", f"error:{kind}")
        self._fault = "error"
        self._publish_zero(self._now(), msgs.MODE_INVALID)

    def _now(self) -> int:
        return self.get_clock().now().nanoseconds

    def _enter_fault(self, kind: str, why: str) -> None:
        if self._fault is None:
            self._fault = kind
            self._warn(f"{why}: publishing a zero wrench until valid odometry returns", kind)
        self.mode = msgs.MODE_STALE if kind == "stale" else msgs.MODE_INVALID

    def _recover(self) -> None:
        self._fault = None
        self._next_due = None
        self.controller.reset()  # the plan was made for a vehicle that has drifted since
        self.get_logger().info("valid odometry again: control resumes")

    def _due(self, stamp: int) -> bool:
        """Whether an odometry stamped ``stamp`` (ns) is the one to act on (the control-instant grid)."""
        last = self._last_stamp
        if last is not None and stamp > last:
            self._intervals.append(stamp - last)
        self._last_stamp = stamp
        if self._next_due is None or (last is not None and stamp < last):  # first, or time went backwards
            self._next_due = stamp + self._period_ns
            return True
        # An odometry within half an odometry interval of the control instant counts as at it (jitter);
        # the smallest recent spacing, as messages the node had no time to read widen the others.
        tol = min(self._period_ns // 2, min(self._intervals, default=0) // 2)
        if stamp < self._next_due - tol:
            return False
        self._next_due += self._period_ns
        if stamp >= self._next_due - tol:  # fell behind by a period or more: restart the grid here
            self._next_due = stamp + self._period_ns
        return True

    # -- callbacks -------------------------------------------------------------------------------

    @guard.boundary("odometry")
    def _on_odometry(self, msg: Odometry) -> None:
        t_in = time.perf_counter()
        now = self._now()
        self.odometry_count += 1
        p = self.params
        if msg.header.frame_id != p.world_frame:
            x, problem = None, f"odometry frame_id {msg.header.frame_id!r} is not world_frame {p.world_frame!r}"
        else:
            x, problem = msgs.odometry_to_state(msg, ned=self._ned, twist_in_world=self._twist_in_world)
            problem = problem and f"invalid odometry on {p.odometry_topic} ({problem})"
        if problem is None:
            self._last_valid_ns = now
            if self._fault is not None:
                self._recover()
        else:
            self.refused_messages += 1
            self._enter_fault("invalid", problem)
        stamp = msgs.stamp_ns(msg.header.stamp) or now
        if stamp == self._last_cmd_stamp and self._last_wrench is not None and problem is None:
            self._wrench_pub.publish(self._last_wrench)  # the same odometry again: the same answer
            return
        if not self._due(stamp):
            return
        if problem is not None or self._obstacle_fault is not None:
            self._publish_zero(now, msgs.MODE_INVALID)
            return
        if not self._has_goal:
            self._publish_zero(now, msgs.MODE_IDLE, stamp)
            return
        self._command(x, now, stamp, t_in)

    def _command(self, x: np.ndarray, now: int, stamp: int, t_in: float) -> None:
        p, ctl = self.params, self.controller
        t0 = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            u = ctl.command(x)
        compute_ms = (time.perf_counter() - t0) * 1e3
        self._forward(caught)
        # stamp: the node's clock, never earlier than the odometry answered (callbacks may see /clock late)
        w = msgs.wrench_msg(u, msgs.time_msg(max(now, stamp)), p.base_frame, ned=self._ned)
        self._wrench_pub.publish(w)
        if self._thruster_pubs:
            planned = ctl.thruster_command  # the thruster space: the thrusts MPPI planned, sent as they are
            for pub, f in zip(self._thruster_pubs, planned if planned is not None else self.vehicle.thrusters.allocate(u, "clip")):
                pub.publish(Float64(data=float(f)))
        latency_ms = (time.perf_counter() - t_in) * 1e3
        self.mode = msgs.MODE_ACTIVE
        self.commands += 1
        self._last_output_ns, self._last_cmd_stamp, self._last_wrench, self._last_state = now, stamp, w, x
        self.last_command = u
        self.last_latency_ms, self.last_compute_ms = latency_ms, compute_ms
        info = ctl.info
        self._publish_status(
            now, info.ess if info else np.nan, info.min_cost if info else np.nan, info.mean_cost if info else np.nan,
            compute_ms, latency_ms, x,
        )  # fmt: skip
        if self._path_pub is not None:
            self._path_pub.publish(msgs.path_msg(ctl.predict(x), now, self.config.dt, p.world_frame, ned=self._ned))

    def _publish_status(self, now, ess, min_cost, mean_cost, compute_ms, latency_ms, x) -> None:
        if self._status_pub is None:
            return
        age = (now - self._last_valid_ns) / 1e9 if self._last_valid_ns is not None else np.inf
        dist = float(np.linalg.norm(x[:3] - self.controller.goal[:3])) if (x is not None and self._has_goal) else np.nan
        values = [self.mode, ess, min_cost, mean_cost, compute_ms, latency_ms, age, *disturbance_of(self.controller),
                  dist, self.callback_errors, self.refused_messages, *model_correction_of(self.controller),
                  *current_estimate_of(self.controller), *self._health_status()]  # fmt: skip
        m = Float64MultiArray()
        m.layout.dim.append(MultiArrayDimension(label=",".join(msgs.STATUS_FIELDS), size=len(values), stride=len(values)))
        m.data = [float(v) for v in values]
        self._status_pub.publish(m)

    def _health_status(self) -> np.ndarray:
        """(16,) the thruster health MPPI plans with (thruster space) or estimates (either space), NaN past
        the vehicle's thrusters."""
        out = np.full(16, np.nan)
        if self.config.action_space == "thrusters" or self.config.estimate_thruster_health:
            h = self.controller.thruster_health
            out[: len(h)] = h
        return out

    @guard.boundary("health")
    def _on_health(self, msg: Float64MultiArray) -> None:
        n = self.vehicle.thrusters.count
        h = np.asarray(msg.data, dtype=float)
        problem = None
        if h.shape != (n,):
            problem = f"{len(h)} values; the vehicle has {n} thrusters"
        elif not np.all(np.isfinite(h)) or np.any((h < 0.0) | (h > 1.0)):
            problem = f"values must lie in [0, 1], got {h.tolist()}"
        elif self.config.action_space != "thrusters" and not self.config.adapt_damping:
            problem = "it is used only with action_space thrusters or adapt_damping"
        if problem is not None:
            self.refused_messages += 1
            self._warn(f"thruster health refused on {self.params.thruster_health_topic}: {problem}", "health")
            return
        self.controller.set_thruster_health(h)

    def _publish_zero(self, now: int, mode: float, stamp: int | None = None) -> None:
        """The zero wrench; ``stamp``: of the (valid) odometry it answers, if any."""
        self.mode = mode
        w = msgs.wrench_msg(np.zeros(6), msgs.time_msg(max(now, stamp or 0)), self.params.base_frame)
        self._wrench_pub.publish(w)
        for pub in self._thruster_pubs:
            pub.publish(Float64(data=0.0))
        self._last_output_ns = now
        self._last_cmd_stamp, self._last_wrench = (stamp, w) if stamp is not None else (None, None)
        self._publish_status(now, np.nan, np.nan, np.nan, np.nan, np.nan, None)

    @guard.boundary("watchdog")
    def _watchdog(self) -> None:
        now = self._now()
        since = self._last_valid_ns if self._last_valid_ns is not None else self._start_ns
        timeout = self.params.odometry_timeout
        if now - since <= timeout * 1e9:
            return
        what = "no odometry" if self._last_valid_ns is None else "no valid odometry"
        self._enter_fault("stale", f"{what} on {self.params.odometry_topic} for {(now - since) / 1e9:.2f} s "
                                   f"(odometry_timeout {timeout:g} s)")  # fmt: skip
        if self._last_output_ns is None or now - self._last_output_ns >= self._period_ns * 0.9:
            self._publish_zero(now, msgs.MODE_STALE)
            self._next_due = None

    @guard.boundary("goal")
    def _on_goal(self, msg: PoseStamped) -> None:
        p = self.params
        if msg.header.frame_id != p.world_frame:
            self.refused_messages += 1
            self._warn(f"goal refused: frame_id {msg.header.frame_id!r} is not world_frame {p.world_frame!r}", "goal")
            return
        goal, problem = msgs.pose_to_goal(msg, ned=self._ned)
        if problem is not None:
            self.refused_messages += 1
            self._warn(f"goal refused: {problem}; the previous goal is kept", "goal")
            return
        ctl = self.controller
        if self._has_goal and ctl.reference is None and np.allclose(goal, ctl.goal, rtol=0.0, atol=1e-9):
            return  # the same goal again (a goal sender that repeats it); a goal ends a path even at its end
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            self.controller.set_goal(goal)
        self._forward(caught)
        self._has_goal = True
        self.get_logger().info(f"goal {np.round(goal[:3], 3).tolist()} q {np.round(goal[3:7], 4).tolist()}")

    @guard.boundary("path")
    def _on_path(self, msg: Path) -> None:
        p = self.params
        if msg.header.frame_id != p.world_frame:
            self.refused_messages += 1
            self._warn(f"path refused: frame_id {msg.header.frame_id!r} is not world_frame {p.world_frame!r}", "path")
            return
        points, problem = msgs.path_to_points(msg, ned=self._ned)
        if problem is None:
            try:
                path = ReferencePath(points, speed=p.path_speed)
            except ValueError as exc:
                problem = str(exc)
        if problem is not None:
            self.refused_messages += 1
            self._warn(f"path refused: {problem}", "path")
            return
        current = self.controller.reference
        if isinstance(current, ReferencePath) and np.array_equal(current.points, path.points):
            return  # the same path again (a sender that repeats it)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                self.controller.set_path(path)
            except ValueError as exc:  # more points than the buffer holds
                self.refused_messages += 1
                self._warn(f"path refused: {exc}", "path")
                return
        self._forward(caught)
        self._has_goal = True
        self.get_logger().info(f"path of {len(points)} points, {path.length:.1f} m at {p.path_speed:g} m/s")

    @guard.boundary("obstacles")
    def _on_obstacles(self, msg: MarkerArray) -> None:
        obstacles, problems = msgs.markers_to_obstacles(msg, self.params.world_frame, ned=self._ned,
                                                        limit=self.config.max_obstacles)  # fmt: skip
        if obstacles is None:  # the world is not known: no command until a usable list comes
            self.refused_messages += 1
            self._obstacle_fault = problems[0]
            self._warn(f"obstacles refused on {self.params.obstacles_topic}: {problems[0]}; publishing a zero "
                       "wrench until a valid obstacle list arrives", "obstacles")  # fmt: skip
            self._publish_zero(self._now(), msgs.MODE_INVALID)
            return
        for text in problems:
            self._warn(f"obstacle ignored: {text}", "obstacle")
        if self._obstacle_fault is not None:
            self._obstacle_fault = None
            self._next_due = None
            self.get_logger().info("a valid obstacle list again: control resumes")
        key = msgs.obstacle_key(obstacles)
        if key == self._obstacle_key:
            return
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            self.controller.set_obstacles(self._meshes + tuple(obstacles))
        self._forward(caught)
        self._obstacle_key = key
        self.get_logger().info(f"{len(obstacles)} obstacles from {self.params.obstacles_topic}")

    # -- shutdown --------------------------------------------------------------------------------

    def publish_zero_and_flush(self, timeout_s: float = 1.0) -> None:
        """Publish a last zero wrench (and zero thrusts) and wait until subscribers acknowledged them."""
        self._publish_zero(self._now(), self.mode)
        for pub in [self._wrench_pub, *self._thruster_pubs]:
            pub.wait_for_all_acked(Duration(seconds=timeout_s))
