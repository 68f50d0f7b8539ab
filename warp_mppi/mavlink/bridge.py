"""The bridge: ArduSub's MAVLink state in, the controller's wrench out as MANUAL_CONTROL (manual mode)
or RC_CHANNELS_OVERRIDE per thruster (thrusters mode, motor outputs in RC pass-through).

Safety rules (docs/ardusub.md): a HEARTBEAT as a ground station at 1 Hz; never arms unless asked;
neutral commands whenever the state is stale (older than ``stale_after``, 0.4 s: between commands
the link is read every WATCH_PERIOD and neutral goes out as soon as the state turns stale, so it
reaches the vehicle within 0.5 s of its last state), non-finite or out of range, the vehicle is not
in MANUAL (manual mode) or is disarmed, or the controller fails; neutral before it returns. A bad or foreign message is dropped and counted, never raised; each kind of
warning is logged a bounded number of times.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import threading
import time

import numpy as np

# ArduSub speaks MAVLink 2 (ODOMETRY has no MAVLink 1 form); pymavlink picks its wire protocol from
# this variable when it loads a dialect. Its MAVLink 2 parser reads MAVLink 1 frames too.
os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # pymavlink was loaded before, for MAVLink 1
    mavutil.set_dialect("ardupilotmega")

from .. import checks, frames
from ..control import MPPIConfig, MPPIController
from ..experiments.scenario import REFERENCE_LENGTH, TASK_WEIGHTS
from ..obstacles import check_obstacles
from ..reference import Path
from ..state import make_goal
from ..vehicles import Vehicle
from . import ardusub

log = logging.getLogger("warp_mppi.mavlink")
mavlink = mavutil.mavlink

SUB_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 7: "CIRCLE", 9: "SURFACE",
             16: "POSHOLD", 19: "MANUAL", 20: "MOTOR_DETECT", 21: "SURFTRAK"}  # ArduSub/mode.h
MANUAL_MODE = 19
MODES = ("manual", "thrusters")
MAX_WARNINGS = 5  # per kind of warning; then one line saying that further ones are counted only


WATCH_PERIOD = 0.02  # s between reads of the link while waiting for the next command

@dataclasses.dataclass
class BridgeConfig:
    """What the bridge connects to and how it commands (see ``warp-mppi-mavlink --help``)."""

    connect: str
    rate: float = 10.0
    mode: str = "manual"
    passthrough: bool = False
    channels: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7, 8)
    arm: bool = False
    source_system: int = 255
    source_component: int = 190  # MAV_COMP_ID_MISSIONPLANNER, as QGroundControl
    target_system: int = 1
    target_component: int = 1
    stale_after: float = 0.4
    connect_timeout: float = 10.0
    depth_only: bool = False
    calibration: ardusub.Calibration | None = None  # None: the vehicle file's (Calibration.from_vehicle)

    def __post_init__(self):
        self.rate = checks.number("rate (Hz)", self.rate, low=0.5, high=100.0)
        checks.choice("mode", self.mode, MODES)
        if self.mode == "thrusters" and not self.passthrough:
            raise ValueError("mode thrusters needs --passthrough (RC pass-through bypasses ArduSub's arming checks)")
        for name in ("source_system", "target_system"):
            checks.integer(name, getattr(self, name), 1, 255)
        for name in ("source_component", "target_component"):
            checks.integer(name, getattr(self, name), 0, 255)
        self.stale_after = checks.number("stale_after (s)", self.stale_after, low=0.0, high=10.0, strict=True)
        self.connect_timeout = checks.number("connect_timeout (s)", self.connect_timeout, low=0.0, high=3600.0,
                                             strict=True)  # fmt: skip
        chans = tuple(self.channels)
        if not all(isinstance(c, int) and 1 <= c <= 8 for c in chans) or len(set(chans)) != len(chans):
            raise ValueError(f"channels must be distinct RC channels 1..8, got {list(chans)}")
        self.channels = chans


class _Warnings:
    """Each kind logged at most MAX_WARNINGS times, then counted."""

    def __init__(self):
        self.counts: dict[str, int] = {}

    def __call__(self, kind: str, message: str, *args) -> None:
        n = self.counts[kind] = self.counts.get(kind, 0) + 1
        if n <= MAX_WARNINGS:
            log.warning(message + (" (further ones are counted, not logged)" if n == MAX_WARNINGS else ""), *args)


def controller_limits(mapper: ardusub.ManualMapper) -> np.ndarray:
    """Body wrench limits (FLU, 6) that MANUAL_CONTROL can deliver at the pilot gain, per axis the weaker
    direction; roll and pitch get the smallest limit MPPI takes (1e-6), as they are not commanded."""
    g, tg = mapper.cal.gain, min(1.0, mapper.cal.gain * mapper.cal.throttle_gain)
    ax = lambda i, v: min(abs(mapper.wrench_of_inputs(*(np.eye(4)[i] * s * v))[[0, 1, 5, 2][i]])  # noqa: E731
                          for s in (1, -1))
    lim = np.array([ax(0, g), ax(1, g), ax(3, tg), 1e-6, 1e-6, ax(2, g)])
    return np.maximum(lim, 1e-6)


def vehicle_weights(vehicle: Vehicle) -> np.ndarray:
    """The built-in tasks' stage weights Q for this vehicle (warp_mppi.experiments.scenario): the
    translational ones divided by (hull length / 2.6 m)^2, so that errors count in vehicle lengths."""
    w = np.array(TASK_WEIGHTS, dtype=float)
    w[[0, 1, 2, 4, 5, 6]] /= (vehicle.hull.size[0] / REFERENCE_LENGTH) ** 2
    return w


class Bridge:
    """One vehicle link: call :meth:`connect`, then :meth:`run` until ``stop`` is set (or ``duration``)."""

    def __init__(self, config: BridgeConfig, vehicle: Vehicle, model: Vehicle, goal_ned=None, path: Path | None = None,
                 obstacles_enu=(), *, mppi: MPPIConfig | None = None, state_weights=None):  # fmt: skip
        self.cfg = cfg = config
        if vehicle.thrusters is None:
            raise ValueError(f"vehicle {vehicle.name} has no thrusters")
        self.vehicle = vehicle
        thr = vehicle.thrusters
        self.calibration = cal = cfg.calibration or ardusub.Calibration.from_vehicle(vehicle)
        self.mapper = ardusub.ManualMapper(thr.allocation_matrix, cal, thr.min_thrust, thr.max_thrust) \
            if cfg.mode == "manual" else None  # fmt: skip
        if cfg.mode == "thrusters" and thr.count > len(cfg.channels):
            raise ValueError(f"channels: {len(cfg.channels)} given for {thr.count} thrusters")
        if (goal_ned is None) == (path is None):
            raise ValueError("give exactly one of a goal (--goal-ned) and a path (--path-ned)")
        if goal_ned is not None:
            n, e, d, yaw_deg = checks.vector("goal-ned", goal_ned, 4)
            yaw = frames.yaw_ned_to_enu(math.radians(yaw_deg))
            goal = make_goal(frames.flip_world([n, e, d]), [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])
        else:
            goal = make_goal(path.points[0])
        self.goal = goal
        base = mppi or MPPIConfig()
        changes = dict(dt=1.0 / cfg.rate)
        if self.mapper is not None and base.action_limits is None:
            changes["action_limits"] = tuple(controller_limits(self.mapper))
        # Q: the caller's, else mppi's (a configuration file's) with its terminal weights, else the built-in
        # tasks' weights for this vehicle's size; terminal: 100 x its pose part
        terminal = None
        if state_weights is None and base.state_weights is not None:
            state_weights, terminal = base.state_weights, np.array(base.terminal_weights, dtype=float)
        sw = vehicle_weights(vehicle) if state_weights is None else checks.vector("state_weights", state_weights, 10)
        if terminal is None:
            terminal = np.concatenate([100.0 * sw[:4], np.zeros(6)])
        if cfg.depth_only:
            sw[[0, 1, 4, 5]] = 0.0  # x, y, u, v: not measured
            terminal[[0, 1, 4, 5]] = 0.0
        changes["state_weights"] = tuple(sw)
        changes["terminal_weights"] = tuple(terminal)
        self.mppi_config = base.replace(**changes)
        self.controller = MPPIController(self.mppi_config, model, goal, check_obstacles(obstacles_enu))
        if path is not None:
            self.controller.set_path(path)
        self.conn = None
        self.warn = _Warnings()
        self.stats = dict(commands=0, neutral=0, foreign=0, bad=0, messages=0, latency_s=[])
        self.vehicle_mode: int | None = None
        self.armed: bool | None = None
        self.we_armed = False
        self.reason: str | None = "no state yet"
        self.last_command: tuple | None = None
        self._att = self._pos = self._odom = self._depth = None  # (monotonic time, values)
        self._last_heartbeat = -math.inf
        self._last_arm_request = -math.inf
        self._active = False

    # -- connection ------------------------------------------------------------------------------------

    def connect(self, stop: threading.Event | None = None) -> None:
        """Open the link and wait for the vehicle's HEARTBEAT (ConnectionError after connect_timeout;
        returns early, unconnected, once ``stop`` is set)."""
        cfg = self.cfg
        try:
            self.conn = mavutil.mavlink_connection(cfg.connect, source_system=cfg.source_system,
                                                   source_component=cfg.source_component, autoreconnect=True)  # fmt: skip
        except Exception as exc:  # pymavlink raises OSError, ValueError, serial errors ...
            raise ConnectionError(f"cannot open {cfg.connect!r}: {exc}") from None
        deadline = time.monotonic() + cfg.connect_timeout
        while time.monotonic() < deadline:
            if stop is not None and stop.is_set():
                return
            self._heartbeat(time.monotonic())
            self._drain(time.monotonic())
            if self.vehicle_mode is not None:
                log.info("connected to system %d (mode %s, %s)", cfg.target_system, self._mode_name(),
                         "armed" if self.armed else "disarmed")
                if cfg.depth_only:
                    log.warning("depth-only: depth and heading are held; x and y are NOT controlled")
                return
            time.sleep(0.05)
        self.close()
        raise ConnectionError(f"no HEARTBEAT from system {cfg.target_system} on {cfg.connect!r} "
                              f"within {cfg.connect_timeout:g} s")

    def close(self) -> None:
        if self.conn is not None:
            try:
                self.conn.close()
            except Exception:  # closing a broken link is best effort
                pass
            self.conn = None

    def _mode_name(self, mode=None) -> str:
        mode = self.vehicle_mode if mode is None else mode
        return SUB_MODES.get(mode, f"custom mode {mode}")

    # -- messages in -----------------------------------------------------------------------------------

    def _drain(self, now: float) -> None:
        while True:
            try:
                msg = self.conn.recv_match(blocking=False)
            except Exception as exc:  # a malformed packet pymavlink cannot parse
                self.stats["bad"] += 1
                self.warn("parse", "dropped an unreadable packet: %s", exc)
                continue
            if msg is None:
                return
            try:
                self._handle(msg, now)
            except Exception as exc:  # never let one message end the bridge
                self.stats["bad"] += 1
                self.warn("handle", "dropped a %s message: %s", msg.get_type(), exc)

    def _handle(self, msg, now: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.stats["bad"] += 1
            return
        if msg.get_srcSystem() != self.cfg.target_system or msg.get_srcComponent() != self.cfg.target_component:
            self.stats["foreign"] += 1
            return
        self.stats["messages"] += 1
        if kind == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS:
                return
            armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if msg.custom_mode != self.vehicle_mode:
                if self.vehicle_mode is not None:
                    log.info("vehicle mode %s -> %s", self._mode_name(), self._mode_name(msg.custom_mode))
                self.vehicle_mode = int(msg.custom_mode)
            if self.armed is not None and armed != self.armed:
                log.info("vehicle %s", "armed" if armed else "disarmed")
            self.armed = armed
        elif kind == "STATUSTEXT":
            log.info("vehicle says [%d]: %s", msg.severity, str(msg.text).rstrip("\x00"))
        elif kind == "ATTITUDE":
            v = np.array([msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed, msg.yawspeed], float)
            self._att = (now, v)
        elif kind == "LOCAL_POSITION_NED":
            self._pos = (now, np.array([msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz], float))
        elif kind == "ODOMETRY":
            if msg.frame_id not in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_FRD) or \
                    msg.child_frame_id not in (mavlink.MAV_FRAME_BODY_FRD, mavlink.MAV_FRAME_LOCAL_NED):  # fmt: skip
                self.warn("odom-frame", "ODOMETRY in frame %d / child %d ignored (LOCAL_NED/BODY_FRD expected)",
                          msg.frame_id, msg.child_frame_id)  # fmt: skip
                return
            q = np.array([msg.q[1], msg.q[2], msg.q[3], msg.q[0]], float)  # MAVLink w, x, y, z -> xyzw
            v = np.array([msg.vx, msg.vy, msg.vz], float)
            body = msg.child_frame_id == mavlink.MAV_FRAME_BODY_FRD
            w = np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed], float)
            self._odom = (now, np.array([msg.x, msg.y, msg.z]), q, v, body, w)
        elif kind == "VFR_HUD":
            self._depth = (now, np.array([msg.alt, msg.climb], float))

    # -- state -----------------------------------------------------------------------------------------

    def state(self, now: float) -> tuple[np.ndarray | None, str | None]:
        """(ENU/FLU state, None) from the freshest messages, or (None, why it is unusable)."""
        fresh = lambda rec: rec is not None and now - rec[0] <= self.cfg.stale_after  # noqa: E731
        if fresh(self._odom) and not self.cfg.depth_only:
            _, p, q, v, body, w = self._odom
            vals = np.concatenate([p, q, v, w])
            if not np.isfinite(vals).all():
                return None, "non-finite ODOMETRY"
            qn = float(np.linalg.norm(q))
            if qn < 1e-6:
                return None, "zero quaternion in ODOMETRY"
            q = q / qn
            v_body = v if body else frames.quat_to_matrix(q).T @ v
            x = frames.state_from_ned_frd(p, q, np.concatenate([v_body, w]))
        else:
            if not fresh(self._att):
                return None, "stale ATTITUDE" if self._att else "no ATTITUDE yet"
            att = self._att[1]
            if not np.isfinite(att).all():
                return None, "non-finite ATTITUDE"
            q = frames.quat_from_euler(*att[:3])
            if self.cfg.depth_only:
                if not fresh(self._depth):
                    return None, "stale VFR_HUD (depth)" if self._depth else "no VFR_HUD (depth) yet"
                alt, climb = self._depth[1]
                if not np.isfinite([alt, climb]).all():
                    return None, "non-finite VFR_HUD"
                g = frames.flip_world(self.goal[:3])  # x, y held at the goal's: no horizontal error
                p = np.array([g[0], g[1], -alt])
                v_world = np.array([0.0, 0.0, -climb])
                v_body = frames.quat_to_matrix(q).T @ v_world
                v_body[:2] = 0.0
            else:
                if not fresh(self._pos):
                    return None, "stale LOCAL_POSITION_NED" if self._pos else "no LOCAL_POSITION_NED yet"
                pos = self._pos[1]
                if not np.isfinite(pos).all():
                    return None, "non-finite LOCAL_POSITION_NED"
                p = pos[:3]
                v_body = frames.quat_to_matrix(q).T @ pos[3:]
            x = frames.state_from_ned_frd(p, q, np.concatenate([v_body, att[3:]]))
        problem = checks.state_range_error(x[None])
        if problem:
            return None, f"state out of range: {problem}"
        return x, None

    # -- commands out ----------------------------------------------------------------------------------

    def _heartbeat(self, now: float) -> None:
        if now - self._last_heartbeat >= 1.0:
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                         mavlink.MAV_STATE_ACTIVE)  # fmt: skip
            self._last_heartbeat = now

    def _send_manual(self, x: int, y: int, z: int, r: int) -> None:
        x, y, r = (int(np.clip(v, -1000, 1000)) for v in (x, y, r))
        z = int(np.clip(z, 0, 1000))
        self.conn.mav.manual_control_send(self.cfg.target_system, x, y, z, r, 0)
        self.last_command = (x, y, z, r)

    def _send_pwm(self, pwm) -> None:
        chans = [ardusub.UINT16_MAX] * 8
        for c, v in zip(self.cfg.channels, pwm):
            chans[c - 1] = int(np.clip(v, ardusub.PWM_MIN, ardusub.PWM_MAX))
        self.conn.mav.rc_channels_override_send(self.cfg.target_system, self.cfg.target_component, *chans)
        self.last_command = tuple(chans)

    def send_neutral(self) -> None:
        """x = y = r = 0, z = 500 (manual), or 1500 us on every thruster channel (thrusters)."""
        if self.cfg.mode == "manual":
            self._send_manual(*ardusub.NEUTRAL_MANUAL)
        else:
            self._send_pwm([ardusub.NEUTRAL_PWM] * self.vehicle.thrusters.count)

    def _set_reason(self, reason: str | None) -> None:
        if reason != self.reason:
            if reason is None:
                log.info("commanding (%s)", self.cfg.mode)
            else:
                log.warning("sending neutral: %s", reason)
            self.reason = reason

    def _arm(self, arm: bool) -> None:
        self.conn.mav.command_long_send(self.cfg.target_system, self.cfg.target_component,
                                        mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1.0 if arm else 0.0,
                                        0, 0, 0, 0, 0, 0)  # fmt: skip

    def step(self, now: float) -> None:
        """One control period: read what arrived, send one command (or neutral)."""
        t0 = time.perf_counter()
        self._drain(now)
        self._heartbeat(now)
        x, reason = self.state(now)
        if reason is None and self.cfg.mode == "manual" and self.vehicle_mode != MANUAL_MODE:
            reason = f"vehicle in {self._mode_name()} mode, not MANUAL"
        if reason is None and self.cfg.mode == "manual" and not self.armed:
            if self.cfg.arm and now - self._last_arm_request >= 1.0:
                log.info("arming the vehicle (--arm)")
                self._arm(True)
                self._last_arm_request = now
                self.we_armed = True
            reason = "vehicle disarmed" + ("" if self.cfg.arm else " (arm it, or pass --arm)")
        u = None
        if reason is None:
            try:
                u = self.controller.command(x)
                if not np.isfinite(u).all():
                    reason, u = "controller returned a non-finite wrench", None
            except Exception as exc:  # a controller failure sends neutral, it does not end the link
                reason = f"controller failed: {exc}"
        self._set_reason(reason)
        if u is None:
            self._active = False
            self.send_neutral()
            self.stats["neutral"] += 1
        else:
            if not self._active:
                self.controller.reset()  # a stale plan is not resumed
                self._active = True
            if self.cfg.mode == "manual":
                self._send_manual(*self.mapper.manual_control(u, horizontal=not self.cfg.depth_only))
            else:
                thr = self.vehicle.thrusters
                self._send_pwm(ardusub.thruster_pwm(thr.allocate(u, "clip"), thr.min_thrust, thr.max_thrust,
                                                    self.calibration.curve))  # fmt: skip
            self.stats["commands"] += 1
            self.stats["latency_s"].append(time.perf_counter() - t0)

    def watch(self, now: float) -> None:
        """Between commands: read what arrived and, if the state has just turned unusable (stale,
        non-finite, out of range) while commanding, send neutral at once instead of at the next step."""
        self._drain(now)
        if not self._active:
            return
        _, reason = self.state(now)
        if reason is not None:
            self._set_reason(reason)
            self._active = False
            self.send_neutral()
            self.stats["neutral"] += 1

    def run(self, stop: threading.Event | None = None, duration: float | None = None) -> None:
        """Command at ``rate`` until ``stop`` is set or ``duration`` s passed, watching the state every
        WATCH_PERIOD in between (:meth:`watch`); neutral (and a disarm if this bridge armed) before
        returning."""
        stop = stop or threading.Event()
        period = 1.0 / self.cfg.rate
        start = next_t = time.monotonic()
        try:
            while not stop.is_set() and (duration is None or time.monotonic() - start < duration):
                self.step(time.monotonic())
                next_t += period
                if next_t - time.monotonic() < -period:  # fell behind (a slow command): skip, do not burst
                    next_t = time.monotonic()
                while not stop.is_set() and (delay := next_t - time.monotonic()) > 0:
                    stop.wait(min(delay, WATCH_PERIOD))
                    if next_t - time.monotonic() > 0:
                        self.watch(time.monotonic())
        finally:
            self.finish()

    def finish(self) -> None:
        """Neutral a few times (UDP may drop one), then disarm if this bridge armed the vehicle."""
        if self.conn is None:
            return
        try:
            for _ in range(3):
                self.send_neutral()
                time.sleep(0.02)
            if self.we_armed:
                log.info("disarming (this bridge armed the vehicle)")
                self._arm(False)
        except OSError as exc:
            log.warning("could not send the last neutral command: %s", exc)
