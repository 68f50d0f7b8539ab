"""The project's plant simulator as a ROS 2 node, on simulated time (public rclpy API only).

It steps :class:`warp_mppi.sim.Simulator` by 1/odometry_rate at a time under the latest command, and after
each step publishes /clock (rosgraph_msgs/Clock) and the odometry (nav_msgs/Odometry: pose of base_frame
in world_frame, twist in base_frame, ENU/FLU), so controllers run with ``use_sim_time``. A wall-clock
timer paces the steps at ``rate_factor`` simulated seconds per wall second (0: as fast as possible).

Commands: the body wrench (geometry_msgs/WrenchStamped, N and N m) or, with ``input: thrusters``, one
std_msgs/Float64 thrust (N) per thruster on ``<prefix><i>/input``. The plant's thruster model acts on a
wrench as UUV Simulator's thruster manager and thrusters do (allocation, saturation, lag, thruster
health); thrusts go to the thrusters as they are (each clipped to its limits, then health and lag:
:meth:`~warp_mppi.sim.Simulator.step_thrusters`), and :attr:`SimNode.command` reports their wrench
``vehicle.thrusters.allocation_matrix @ f``.

Lockstep (``lockstep_period`` > 0): after every such period of simulated time the simulator waits until a
command stamped at or after that instant arrives (re-publishing the odometry meanwhile), which makes the
closed loop deterministic whatever the machine's speed.
"""

from __future__ import annotations

import time

import numpy as np
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock as WallClock
from rclpy.clock import ClockType
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64
from visualization_msgs.msg import MarkerArray

from . import guard
from . import messages as msgs
from . import params as prm
from ._lib import MAX_WRENCH, PhysicsError, Simulator, get_scenario, load_vehicle, make_goal

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
MAX_CATCH_UP = 10  # plant steps one timer callback may take to catch up with the wall clock


def _start_state(values) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64)
    if v.size == 3:
        return make_goal(v)
    if v.size == 7:
        return make_goal(v[:3], v[3:7])
    return v


class SimNode(guard.Warnings, prm.ParameterNode):
    """Plant simulator node. Keyword arguments go to ``rclpy.node.Node``. Raises
    :class:`~warp_mppi.ros.params.ParameterError` for a bad parameter.

    Attributes: ``state`` (13,), ``time_ns`` (simulated), ``sim`` (the :class:`Simulator`), ``warnings``
    (the last ones; ``warning_counts`` per kind), ``lockstep_timeouts`` (lockstep waits that ran out),
    ``callback_errors``, ``failure`` (None, or why the plant stopped: a state that ran away).

    No message ends the node: a command component beyond +-1e9 N (N m) is clipped to it (the thruster
    model then saturates it), a non-finite one ignored, each with a throttled warning; a plant that
    runs away stops stepping (``failure``), and the node runs on until a signal.
    """

    def __init__(self, node_name: str = "warp_mppi_sim", **kwargs):
        super().__init__(node_name, **kwargs)

    def _setup(self) -> None:
        p = self.params = prm.read(self, prm.SIM, strict=self._strict)
        if self.get_parameter("use_sim_time").value:
            raise prm.ParameterError("use_sim_time", "must be false for the simulator: it publishes the clock")
        scenario = None
        if p.scenario:
            try:
                scenario = get_scenario(p.scenario)
            except (ValueError, TypeError, OSError) as exc:
                raise prm.ParameterError("scenario", str(exc)) from None
        buoyancy = p.buoyancy or (scenario.buoyancy if scenario is not None else None)
        try:
            vehicle = load_vehicle(p.vehicle, "plant", buoyancy, payload_kg=p.payload_kg,
                                   extra_buoyancy_n=p.extra_buoyancy_n)  # fmt: skip
        except (ValueError, TypeError, OSError) as exc:
            raise prm.ParameterError(None, f"invalid vehicle parameters (vehicle, buoyancy): {exc}") from None
        own = vehicle.mass - p.payload_kg  # a payload or buoyancy beyond the vehicle's own is outside the model
        if p.payload_kg > own:
            raise prm.ParameterError("payload_kg", f"must be <= the vehicle's own mass ({own:g} kg), got {p.payload_kg:g}")
        if abs(p.extra_buoyancy_n) > own * vehicle.gravity:
            raise prm.ParameterError("extra_buoyancy_n", f"must lie within +-the vehicle's own weight "
                                     f"({own * vehicle.gravity:g} N), got {p.extra_buoyancy_n:g}")  # fmt: skip
        if p.input == "thrusters" and vehicle.thrusters is None:
            raise prm.ParameterError("input", f"is 'thrusters' but vehicle {p.vehicle!r} has none")
        start = _start_state(p.start) if p.start else (scenario.start if scenario is not None else make_goal([0, 0, -50]))
        current = p.current or (scenario.current if scenario is not None else None)
        health = p.thruster_health or (scenario.thruster_health if scenario is not None else None)
        if not health:  # None or empty: all healthy
            health = (1.0,) * (vehicle.thrusters.count if vehicle.thrusters is not None else 6)
        physics_dt = p.physics_dt or (scenario.physics_dt if scenario is not None else 0.01)
        tick_s = 1.0 / p.odometry_rate
        steps = tick_s / physics_dt
        if abs(steps - round(steps)) > 1e-6 or round(steps) < 1:
            raise prm.ParameterError(
                "odometry_rate", f"gives a step of {tick_s:g} s, which must be a multiple of physics_dt ({physics_dt:g} s)"
            )
        self._tick_s = round(steps) * physics_dt
        self._tick_ns = round(self._tick_s * 1e9)
        self._lock_ticks = 0
        if p.lockstep_period > 0:
            n = p.lockstep_period / self._tick_s
            if abs(n - round(n)) > 1e-6 or round(n) < 1:
                raise prm.ParameterError(
                    "lockstep_period", f"({p.lockstep_period:g} s) must be a multiple of 1/odometry_rate ({self._tick_s:g} s)"
                )
            self._lock_ticks = round(n)
        try:
            self.sim = Simulator(vehicle, physics_dt=physics_dt, integrator=p.integrator, thrusters=p.thrusters,
                                 current=current)  # fmt: skip
            self.sim.set_thruster_health(health)
            self.sim.reset(start)
        except (ValueError, TypeError) as exc:
            raise prm.ParameterError(None, f"invalid simulator parameters: {exc}") from None
        self.sim.step(np.zeros(6), self._tick_s)  # loads (or compiles) the plant kernel now
        self.sim.reset(start)
        self.vehicle = vehicle
        self.obstacles = tuple(scenario.obstacles) if scenario is not None else ()
        self.state = self.sim.states[0]
        self.time_ns = 0
        self._log = guard.WarningLog(self.get_logger())
        self.callback_errors = 0
        self.failure: str | None = None
        self.lockstep_timeouts = 0
        self._ticks = 0
        self._command = np.zeros(6)
        self._command_ns: int | None = None
        self._timed_out = False
        self._waiting = False
        self._wait_ns = 0
        self._wait_wall = 0.0
        n_thr = vehicle.thrusters.count if vehicle.thrusters is not None else 0
        self._thrust = np.zeros(n_thr)
        self._applied_thrust = np.zeros(n_thr)  # the last finite thrusts, applied to the thrusters directly
        self._thrust_input = p.input == "thrusters" and p.thrusters
        self._thrust_got: set[int] = set()

        self._clock_pub = self.create_publisher(Clock, "/clock", RELIABLE) if p.publish_clock else None
        self._odom_pub = self.create_publisher(Odometry, p.odometry_topic, RELIABLE)
        self._obstacle_pub = (
            self.create_publisher(MarkerArray, p.obstacles_topic, RELIABLE) if (p.obstacles_topic and self.obstacles) else None
        )
        if p.input == "wrench":
            self.create_subscription(WrenchStamped, p.wrench_topic, self._on_wrench, RELIABLE)
        else:
            for i in range(n_thr):
                self.create_subscription(
                    Float64, f"{p.thruster_topic_prefix}{i}/input", lambda m, i=i: self._on_thrust(i, m), RELIABLE
                )
        wall = WallClock(clock_type=ClockType.STEADY_TIME)
        period = self._tick_s / p.rate_factor if p.rate_factor > 0 else 0.0
        self._step_timer = self.create_timer(period, self._step, clock=wall)
        self._beat = 0
        self._wall_origin = time.monotonic()
        self.create_timer(0.1, self._heartbeat, clock=wall)
        self._publish_state()
        self._publish_obstacles()
        if self._lock_ticks:
            self._begin_wait()
        self.get_logger().info(
            f"{vehicle.name} plant ({vehicle.buoyancy}), scenario {p.scenario or '-'}, odometry {p.odometry_topic} at "
            f"{p.odometry_rate:g} Hz, input {p.input}, rate factor {p.rate_factor:g}"
            + (f", lockstep every {p.lockstep_period:g} s" if self._lock_ticks else "")
        )

    # -- stepping --------------------------------------------------------------------------------

    def _warn(self, text: str, kind: str = "node") -> None:
        self._log.warn(kind, text)

    def _on_callback_error(self, kind: str, exc: Exception) -> None:
        self.callback_errors += 1
        self._warn(f"{type(exc).__name__} in the {kind} callback: {exc}", f"error:{kind}")

    def _current_command(self) -> np.ndarray:
        if self._command_ns is None:
            return np.zeros(6)
        if self.time_ns - self._command_ns > self.params.command_timeout * 1e9:
            if not self._timed_out:
                self._timed_out = True
                self._warn(f"no command for {self.params.command_timeout:g} s: the plant gets a zero wrench")
            return np.zeros(6)
        return self._command

    @guard.boundary("step")
    def _step(self) -> None:
        """One or more plant steps: as many as the wall clock asks for at ``rate_factor`` (at most
        ``MAX_CATCH_UP``; beyond that simulated time falls behind), one when as fast as possible."""
        if self._waiting or self.failure is not None:
            return
        n = 1
        rf = self.params.rate_factor
        if rf > 0:
            wall = time.monotonic()
            due = int((wall - self._wall_origin) * rf / self._tick_s) - self._ticks
            if due < 1:
                return
            n = min(due, MAX_CATCH_UP)
            if due > MAX_CATCH_UP:  # too slow for this rate factor: let simulated time fall behind
                self._rebase(wall, MAX_CATCH_UP)
        for _ in range(n):
            try:
                u = self._current_command()
                if self._thrust_input and self._command_ns is not None and u is self._command:
                    self.state = self.sim.step_thrusters(self._applied_thrust, self._tick_s)[0]  # as they came
                else:
                    self.state = self.sim.step(u, self._tick_s)[0]
            except PhysicsError as exc:
                self.failure = str(exc)
                self._warn(f"{exc}; the simulation stops here (restart the node)", "physics")
                self._step_timer.cancel()
                return
            self._ticks += 1
            self.time_ns = self._ticks * self._tick_ns
            self._publish_state()
            if self._lock_ticks and self._ticks % self._lock_ticks == 0:
                self._begin_wait()
                return

    def _rebase(self, wall: float, ahead: int = 0) -> None:
        """Restart the wall-clock schedule so that ``ahead`` steps are due at ``wall``."""
        rf = self.params.rate_factor
        if rf > 0:
            self._wall_origin = wall - (self._ticks + ahead) * self._tick_s / rf

    def _publish_state(self) -> None:
        stamp = msgs.time_msg(self.time_ns)
        if self._clock_pub is not None:
            self._clock_pub.publish(Clock(clock=stamp))
        p = self.params
        self._odom_pub.publish(msgs.state_to_odometry(self.state, stamp, p.world_frame, p.base_frame))

    def _publish_obstacles(self) -> None:
        if self._obstacle_pub is not None:
            self._obstacle_pub.publish(
                msgs.obstacles_to_markers(self.obstacles, self.params.world_frame, msgs.time_msg(self.time_ns))
            )

    def _begin_wait(self) -> None:
        self._waiting = True
        self._wait_ns = self.time_ns
        self._wait_wall = time.monotonic()
        self._thrust_got.clear()
        self._step_timer.cancel()

    def _end_wait(self) -> None:
        self._waiting = False
        self._rebase(time.monotonic())
        self._step_timer.reset()

    @guard.boundary("heartbeat")
    def _heartbeat(self) -> None:
        self._beat += 1
        if self._beat % 10 == 0:
            self._publish_obstacles()
        if not self._waiting:
            return
        if time.monotonic() - self._wait_wall > self.params.lockstep_timeout:
            self.lockstep_timeouts += 1
            self._warn(f"lockstep: no command at t = {self.time_ns / 1e9:.3f} s within "
                       f"{self.params.lockstep_timeout:g} s (wall); going on")  # fmt: skip
            self._end_wait()
            return
        self._publish_state()  # a subscriber that matched late, or a lost command, gets another chance

    # -- commands --------------------------------------------------------------------------------

    @property
    def command(self) -> np.ndarray:
        """The body wrench (6,) the plant gets now (zero before the first command and after a timeout)."""
        return self._current_command().copy()

    def _accept(self, u: np.ndarray) -> bool:
        if not np.isfinite(u).all():
            self._warn("non-finite command ignored", "command")
            return False
        if np.any(np.abs(u) > MAX_WRENCH):
            self._warn(f"command {u.tolist()} clipped to +-{MAX_WRENCH:g} N (N m)", "command")
            u = np.clip(u, -MAX_WRENCH, MAX_WRENCH)
        self._command, self._command_ns, self._timed_out = u, self.time_ns, False
        return True

    @guard.boundary("wrench")
    def _on_wrench(self, msg: WrenchStamped) -> None:
        if self._accept(msgs.wrench_from_msg(msg)) and self._waiting and msgs.stamp_ns(msg.header.stamp) >= self._wait_ns:
            self._end_wait()

    @guard.boundary("thrust")
    def _on_thrust(self, i: int, msg: Float64) -> None:
        self._thrust[i] = np.clip(msg.data, -MAX_WRENCH, MAX_WRENCH) if np.isfinite(msg.data) else msg.data
        if not np.isfinite(self._thrust).all():
            self._accept(self._thrust.copy())
            return
        if self._accept(self.vehicle.thrusters.allocation_matrix @ self._thrust):
            self._applied_thrust = self._thrust.copy()
        self._thrust_got.add(i)
        if self._waiting and len(self._thrust_got) == len(self._thrust):
            self._end_wait()
