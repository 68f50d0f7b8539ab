"""An ArduSub stand-in for the bridge's tests: MAVLink over UDP on 127.0.0.1, the project's BlueROV2
Heavy plant, and ArduSub's MANUAL-mode command path (warp_mppi.mavlink.ardusub: joystick.cpp scaling,
RC_Channel norm_input, mode_manual.cpp, AP_Motors6DOF vectored_6dof mixing, calc_thrust_to_pwm) with
the T200 curve from PWM to thrust and a first-order thruster lag.

What it does as ArduSub does (ArduSub/GCS_MAVLink_Sub.cpp): MANUAL_CONTROL and RC_CHANNELS_OVERRIDE
only from the ground station's system id (SYSID_MYGCS, 255) and addressed to system 1; MANUAL_CONTROL
moves the motors only while armed in MANUAL; with ``passthrough`` the motor outputs follow RC channels
1..8 (SERVOn_FUNCTION = RCINn) armed or not; COMMAND_LONG ARM_DISARM arms and disarms; without pilot
input for FS_PILOT_TIMEOUT (3 s) the inputs go neutral. It sends HEARTBEAT (1 Hz, type SUBMARINE,
custom mode MANUAL = 19) and, at 20 Hz, the streams asked for (ATTITUDE, LOCAL_POSITION_NED,
VFR_HUD, ODOMETRY), in real time.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from warp_mppi import frames, load
from warp_mppi.mavlink import ardusub
from warp_mppi.mavlink.bridge import mavutil
from warp_mppi.sim import Simulator

mavlink = mavutil.mavlink
PERIOD = 0.05  # 20 Hz: plant step and state messages
FS_PILOT_TIMEOUT = 3.0


class Emulator(threading.Thread):
    def __init__(self, port: int, *, start_ned=(0.0, 0.0, 1.0), yaw_ned=0.0, armed=True, mode=19,
                 passthrough=False, gcs_sysid=255, cal=None, streams=("ATTITUDE", "LOCAL_POSITION_NED", "VFR_HUD")):  # fmt: skip
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        self.vehicle = load("bluerov2-heavy")
        thr = self.vehicle.thrusters
        self.b, self.tmin, self.tmax, self.tau = thr.allocation_matrix, thr.min_thrust, thr.max_thrust, thr.time_constant
        self.sim = Simulator(self.vehicle, thrusters=False, physics_dt=0.01)
        q = frames.flip_attitude(frames.quat_from_euler(0.0, 0.0, yaw_ned))
        self.sim.reset(np.concatenate([frames.flip_world(start_ned), q, np.zeros(6)]))
        self.cal = cal or ardusub.Calibration()
        self.armed, self.mode, self.passthrough, self.gcs = armed, mode, passthrough, gcs_sysid
        self.streams = set(streams)  # of ATTITUDE, LOCAL_POSITION_NED, VFR_HUD, ODOMETRY
        self.sending_state = True
        self.stop_event = threading.Event()
        self.lock = threading.Lock()
        self.manual = ardusub.NEUTRAL_MANUAL
        self.rc = [ardusub.NEUTRAL_PWM] * 8
        self.last_pilot = -np.inf
        self.thrust = np.zeros(thr.count)
        self.received: list[tuple[float, str, dict]] = []  # (time, type, fields) from the ground station
        self.refused = 0  # commands from other system ids or to other targets
        self.gcs_heartbeats = 0
        self.injections: list = []

    # -- test hooks ------------------------------------------------------------------------------------
    @property
    def state_enu(self) -> np.ndarray:
        with self.lock:
            return self.sim.states[0].copy()

    def inject(self, fn) -> None:
        """Run ``fn(conn)`` on the emulator's thread (to send malformed or foreign messages)."""
        with self.lock:
            self.injections.append(fn)

    def stop(self) -> None:
        self.stop_event.set()
        self.join(5.0)
        self.conn.close()

    # -- the loop --------------------------------------------------------------------------------------
    def _receive(self, now: float) -> None:
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                return
            kind = msg.get_type()
            if kind == "BAD_DATA":
                continue
            if msg.get_srcSystem() != self.gcs:
                if kind in ("MANUAL_CONTROL", "RC_CHANNELS_OVERRIDE", "COMMAND_LONG"):
                    self.refused += 1
                continue
            fields = msg.to_dict()
            self.received.append((now, kind, fields))
            if kind == "HEARTBEAT":
                self.gcs_heartbeats += 1
            elif kind == "MANUAL_CONTROL":
                if msg.target != 1:
                    self.refused += 1
                    continue
                self.manual = (msg.x, msg.y, msg.z, msg.r)
                self.last_pilot = now
            elif kind == "RC_CHANNELS_OVERRIDE":
                if msg.target_system != 1:
                    self.refused += 1
                    continue
                raw = [msg.chan1_raw, msg.chan2_raw, msg.chan3_raw, msg.chan4_raw, msg.chan5_raw, msg.chan6_raw,
                       msg.chan7_raw, msg.chan8_raw]  # fmt: skip
                self.rc = [self.rc[i] if v in (0, ardusub.UINT16_MAX) else v for i, v in enumerate(raw)]
                self.last_pilot = now
            elif kind == "COMMAND_LONG" and msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed = msg.param1 == 1.0
                self.conn.mav.command_ack_send(msg.command, mavlink.MAV_RESULT_ACCEPTED)

    def motor_pwm(self, now: float) -> np.ndarray:
        if self.passthrough:
            pwm = np.array(self.rc, dtype=float)
            if now - self.last_pilot > FS_PILOT_TIMEOUT:
                pwm[:] = ardusub.NEUTRAL_PWM
            return pwm
        if not self.armed or self.mode != 19:
            return np.full(8, ardusub.NEUTRAL_PWM, dtype=float)
        manual = self.manual if now - self.last_pilot <= FS_PILOT_TIMEOUT else ardusub.NEUTRAL_MANUAL
        return ardusub.manual_control_to_pwm(*manual, self.cal).astype(float)

    def _send_state(self, t_ms: int) -> None:
        x = self.sim.states[0]
        p_ned = frames.flip_world(x[:3])
        q_ned = frames.flip_attitude(x[3:7])
        nu = frames.flip_body(x[7:])
        r = frames.quat_to_matrix(q_ned)
        roll, pitch, yaw = _euler_zyx(r)
        v_ned = r @ nu[:3]
        m = self.conn.mav
        if "ATTITUDE" in self.streams:
            m.attitude_send(t_ms, roll, pitch, yaw, *nu[3:])
        if "LOCAL_POSITION_NED" in self.streams:
            m.local_position_ned_send(t_ms, *p_ned, *v_ned)
        if "VFR_HUD" in self.streams:  # ArduSub: alt = -depth (m), climb = up speed (m/s)
            m.vfr_hud_send(0.0, 0.0, int(np.degrees(yaw)) % 360, 0, -p_ned[2], -v_ned[2])
        if "ODOMETRY" in self.streams:
            m.odometry_send(t_ms * 1000, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, *p_ned,
                            [q_ned[3], *q_ned[:3]], *nu, [float("nan")] * 21, [float("nan")] * 21)  # fmt: skip

    def run(self) -> None:
        start = next_t = time.monotonic()
        last_hb = -np.inf
        while not self.stop_event.is_set():
            now = time.monotonic()
            with self.lock:
                injections, self.injections = self.injections, []
            for fn in injections:
                fn(self.conn)
            self._receive(now)
            if now - last_hb >= 1.0:
                base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
                self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                             self.mode, mavlink.MAV_STATE_ACTIVE)  # fmt: skip
                last_hb = now
            target = np.clip(ardusub.pwm_to_thrust(self.motor_pwm(now)), self.tmin, self.tmax)
            self.thrust = target + (self.thrust - target) * np.exp(-PERIOD / self.tau)
            with self.lock:
                self.sim.step(self.b @ self.thrust, PERIOD)
            if self.sending_state:
                self._send_state(int((now - start) * 1000))
            next_t += PERIOD
            self.stop_event.wait(max(0.0, next_t - time.monotonic()))


def _euler_zyx(r: np.ndarray) -> tuple[float, float, float]:
    """roll, pitch, yaw of a rotation matrix R = Rz(yaw) Ry(pitch) Rx(roll)."""
    pitch = float(np.arcsin(np.clip(-r[2, 0], -1.0, 1.0)))
    return float(np.arctan2(r[2, 1], r[2, 2])), pitch, float(np.arctan2(r[1, 0], r[0, 0]))
