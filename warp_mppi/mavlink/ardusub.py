"""ArduSub's command path in NumPy: MANUAL_CONTROL -> RC channels -> motor mix -> PWM -> thrust, and
the bridge's inverse of it (a body wrench -> MANUAL_CONTROL), plus the T200 thrust <-> PWM curve.

No pymavlink here: the test emulator and the bridge share these functions. Every step follows an
ArduPilot source file (docs/ardusub.md gives the lines):

* ``ArduSub/joystick.cpp`` ``transform_manual_control_to_rc_override``: x, y, r in -1000..1000 are
  scaled by ``0.4 gain`` about 1500 us, z in 0..1000 by ``0.8 gain JS_THR_GAIN`` about
  ``1500 - 500 (0.8 gain JS_THR_GAIN)``; every channel is constrained to 1100..1900 us (integer
  truncation, as the C++ conversion to int16);
* ``libraries/RC_Channel/RC_Channel.cpp`` ``norm_input``: (pwm - trim) / (max - trim) above the trim,
  (pwm - trim) / (trim - min) below, within -1..1 (trim 1500, min 1100, max 1900 by default);
* ``ArduSub/mode_manual.cpp``: MANUAL hands the normalised inputs to the mixer without any
  stabilisation (throttle as (n + 1) / 2, which ``get_throttle_bidirectional`` maps back to n; yaw
  times ``ACRO_YAW_P / 4.5``, 1 by default);
* ``libraries/AP_Motors/AP_Motors6DOF.cpp`` ``setup_motors`` (``SUB_FRAME_VECTORED_6DOF`` factors) and
  ``output_armed_stabilizing_vectored_6dof``: roll, pitch and throttle mix into the vertical
  thrusters, yaw, forward and lateral into the horizontal ones, each group divided by its largest
  magnitude when that exceeds 1; ``calc_thrust_to_pwm``: 1500 + 400 out us.

Axes here are ArduSub's: forward, lateral (right), throttle (up) and yaw (clockwise seen from above),
i.e. body FRD forces x, y and -z and moment z.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .. import frames

NEUTRAL_PWM = 1500
PWM_MIN, PWM_MAX = 1100, 1900  # RCn_MIN / RCn_MAX defaults, and ArduSub's joystick constraint
UINT16_MAX = 65535  # RC_CHANNELS_OVERRIDE: "ignore this field"

# SUB_FRAME_VECTORED_6DOF motor factors (AP_Motors6DOF.cpp setup_motors), motors 1..8:
# roll, pitch, yaw, throttle, forward, lateral
VECTORED_6DOF = np.array([
    [0.0, 0.0, 1.0, 0.0, -1.0, 1.0],
    [0.0, 0.0, -1.0, 0.0, -1.0, -1.0],
    [0.0, 0.0, -1.0, 0.0, 1.0, 1.0],
    [0.0, 0.0, 1.0, 0.0, 1.0, -1.0],
    [1.0, -1.0, 0.0, -1.0, 0.0, 0.0],
    [-1.0, -1.0, 0.0, -1.0, 0.0, 0.0],
    [1.0, 1.0, 0.0, -1.0, 0.0, 0.0],
    [-1.0, 1.0, 0.0, -1.0, 0.0, 0.0],
])  # fmt: skip

# T200 thrust (N, forward positive) -> PWM (us) fit, stated for F in [-40, 60] N: Robotic-Decision-Making-Lab
# auv_controllers (thruster_controllers, polynomial thrust curve). The fit turns back just above -40 N
# (its slope is zero at -39.95 N, 1133.8 us), so it is used from there: below 1133.8 us the thrust is flat.
T200_PWM_COEFFS = (1498.0, 12.01, -0.04731, -0.002098, 2.251e-5)  # c0 + c1 F + c2 F^2 + c3 F^3 + c4 F^4
T200_FIT_RANGE = (-39.95, 60.0)


class ThrustCurve:
    """Thrust (N) <-> PWM (us) of a polynomial fit PWM = c0 + c1 F + ..., rising over ``thrust_range``."""

    def __init__(self, coeffs=T200_PWM_COEFFS, thrust_range=T200_FIT_RANGE):
        self.coeffs = tuple(float(c) for c in coeffs)
        self.thrust_range = (float(thrust_range[0]), float(thrust_range[1]))
        lo, hi = self.thrust_range
        if len(self.coeffs) < 2 or not np.isfinite(self.coeffs).all() or not lo < 0.0 < hi:
            raise ValueError(f"thrust curve: need >= 2 finite coefficients and a range around 0 N, got "
                             f"{list(coeffs)}, {list(thrust_range)}")  # fmt: skip
        self._grid = np.linspace(lo, hi, 20001)
        self._grid_pwm = self.to_pwm(self._grid)
        if not np.all(np.diff(self._grid_pwm) > 0):
            raise ValueError(f"thrust curve {list(self.coeffs)} must rise over its range {list(self.thrust_range)} N")
        self._slope = np.gradient(self._grid, self._grid_pwm)

    def to_pwm(self, thrust) -> np.ndarray:
        """PWM (us, float) of a thrust (N), the thrust clipped to the curve's range first."""
        f = np.clip(np.asarray(thrust, dtype=float), *self.thrust_range)
        return np.polynomial.polynomial.polyval(f, self.coeffs)

    def to_thrust(self, pwm) -> np.ndarray:
        """Thrust (N) of a PWM (us): the fit inverted, flat beyond its range."""
        return np.interp(np.asarray(pwm, dtype=float), self._grid_pwm, self._grid)

    def slope(self, pwm) -> np.ndarray:
        """d thrust / d PWM (N/us) at a PWM."""
        return np.interp(np.asarray(pwm, dtype=float), self._grid_pwm, self._slope)


T200 = ThrustCurve()


def thrust_to_pwm(thrust) -> np.ndarray:
    """PWM (us, float) of a T200 thrust (N), the thrust clipped to the fit's range [-39.95, 60] N first."""
    return T200.to_pwm(thrust)


def pwm_to_thrust(pwm) -> np.ndarray:
    """T200 thrust (N) of a PWM (us): the fit inverted (monotonic over its range), flat beyond it."""
    return T200.to_thrust(pwm)


FRAMES = {"vectored_6dof": VECTORED_6DOF}


@dataclasses.dataclass(frozen=True)
class Calibration:
    """What ArduSub does with a MANUAL_CONTROL message, as parameters (defaults: ArduSub's).

    Attributes:
        gain: pilot gain (``JS_GAIN_DEFAULT``, 0.5 by default, constrained to 0.1..1 by ArduSub).
        throttle_gain: ``JS_THR_GAIN`` (1.0 by default).
        yaw_scale: ``ACRO_YAW_P / 4.5`` (1 by default).
        motor_factors: (n, 6) roll, pitch, yaw, throttle, forward, lateral factor per motor.
        motor_direction: (n,) ``MOT_n_DIRECTION`` (+1 or -1).
        curve: the thrusters' :class:`ThrustCurve` (the T200 fit by default).
    """

    gain: float = 0.5
    throttle_gain: float = 1.0
    yaw_scale: float = 1.0
    motor_factors: np.ndarray = dataclasses.field(default_factory=lambda: VECTORED_6DOF.copy())
    motor_direction: np.ndarray = dataclasses.field(default_factory=lambda: np.ones(8))
    curve: ThrustCurve = T200

    def __post_init__(self):
        for name, low, high in (("gain", 0.1, 1.0), ("throttle_gain", 0.01, 10.0), ("yaw_scale", 0.01, 10.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and np.isfinite(v) and low <= v <= high):
                raise ValueError(f"{name} must lie in [{low:g}, {high:g}], got {v!r}")
        f = np.asarray(self.motor_factors, dtype=float)
        if f.ndim != 2 or f.shape[1] != 6 or not np.isfinite(f).all():
            raise ValueError(f"motor_factors must be (n, 6) finite, got shape {f.shape}")
        d = np.asarray(self.motor_direction, dtype=float)
        if d.shape != (f.shape[0],) or not np.all(np.abs(d) == 1.0):
            raise ValueError(f"motor_direction must hold {f.shape[0]} values of +1 or -1")
        if not isinstance(self.curve, ThrustCurve):
            raise TypeError(f"curve must be a ThrustCurve, got {type(self.curve).__name__}")
        object.__setattr__(self, "motor_factors", f)
        object.__setattr__(self, "motor_direction", d)

    @classmethod
    def from_vehicle(cls, vehicle, **overrides) -> Calibration:
        """The vehicle file's ``ardusub`` section (ArduSub's defaults where it is silent), with the
        ``overrides`` (gain, throttle_gain, yaw_scale) that are not None on top."""
        a = dict(vehicle.ardusub or {})
        kw = {"motor_factors": FRAMES[a.get("frame", "vectored_6dof")].copy()}
        for key, field in (("pilot_gain", "gain"), ("throttle_gain", "throttle_gain"), ("yaw_scale", "yaw_scale")):
            if key in a:
                kw[field] = a[key]
        if "motor_direction" in a:
            kw["motor_direction"] = np.asarray(a["motor_direction"], float)
        if "thrust_to_pwm" in a or "thrust_range" in a:
            kw["curve"] = ThrustCurve(a.get("thrust_to_pwm", T200_PWM_COEFFS), a.get("thrust_range", T200_FIT_RANGE))
        kw.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**kw)


# -- ArduSub's forward path (what the emulator runs) ---------------------------------------------------

def _trunc16(v: float) -> int:
    return int(np.trunc(v))


def manual_to_rc(x: int, y: int, z: int, r: int, cal: Calibration) -> dict[str, int]:
    """RC override PWM (us) of channels pitch, roll, throttle, yaw, forward, lateral (joystick.cpp)."""
    rpy = 0.4 * cal.gain
    thr = 0.8 * cal.gain * cal.throttle_gain
    base = _trunc16(1500 - 500 * thr)
    c = lambda v: int(np.clip(_trunc16(v), PWM_MIN, PWM_MAX))  # noqa: E731
    return {"pitch": 1500, "roll": 1500, "throttle": c(z * thr + base), "yaw": c(r * rpy + 1500),
            "forward": c(x * rpy + 1500), "lateral": c(y * rpy + 1500)}  # fmt: skip


def norm_input(pwm: float, trim: float = 1500, low: float = PWM_MIN, high: float = PWM_MAX) -> float:
    """RC_Channel::norm_input: -1..1 about the trim."""
    v = (pwm - trim) / (trim - low) if pwm < trim else (pwm - trim) / (high - trim)
    return float(np.clip(v, -1.0, 1.0))


def mix(inputs, cal: Calibration) -> np.ndarray:
    """Motor outputs (-1..1) of roll, pitch, yaw, throttle (bidirectional), forward, lateral in -1..1
    (AP_Motors6DOF output_armed_stabilizing_vectored_6dof)."""
    roll, pitch, yaw, throttle, forward, lateral = (float(v) for v in inputs)
    f = cal.motor_factors
    rpt = roll * f[:, 0] + pitch * f[:, 1] + throttle * f[:, 3]
    yfl = yaw * f[:, 2] + forward * f[:, 4] + lateral * f[:, 5]
    rpt_max = max(1.0, float(np.max(np.abs(rpt))))
    yfl_max = max(1.0, float(np.max(np.abs(yfl))))
    return np.clip(cal.motor_direction * (rpt / rpt_max + yfl / yfl_max), -1.0, 1.0)


def motor_pwm(outputs) -> np.ndarray:
    """calc_thrust_to_pwm: 1500 + 400 out, constrained to 1100..1900 (integer us)."""
    return np.clip(np.trunc(1500 + 400 * np.asarray(outputs, float)), PWM_MIN, PWM_MAX).astype(int)


def manual_control_to_pwm(x: int, y: int, z: int, r: int, cal: Calibration) -> np.ndarray:
    """The motor PWM ArduSub's MANUAL mode outputs for one MANUAL_CONTROL (x, y, r -1000..1000, z 0..1000)."""
    rc = manual_to_rc(x, y, z, r, cal)
    inputs = (norm_input(rc["roll"]), norm_input(rc["pitch"]), norm_input(rc["yaw"]) * cal.yaw_scale,
              2.0 * (float(np.clip((norm_input(rc["throttle"]) + 1.0) / 2.0, 0.0, 1.0)) - 0.5),
              norm_input(rc["forward"]), norm_input(rc["lateral"]))  # fmt: skip
    return motor_pwm(mix(inputs, cal))


# -- the bridge's inverse: a wrench -> MANUAL_CONTROL --------------------------------------------------

NEUTRAL_MANUAL = (0, 0, 500, 0)


class ManualMapper:
    """A body wrench (FLU, N and N m) -> MANUAL_CONTROL (x, y, z, r) through ArduSub's scaling, mix and
    the thrust curve, for a vehicle whose thrusters are numbered as ArduSub's motors.

    Surge, sway and yaw are solved together (Gauss-Newton on the horizontal thrusters' curve); heave by
    bisection on the vertical thrusters. Roll and pitch are not commanded (the pilot's roll/pitch
    channels stay at 1500 in ArduSub's manual joystick mode). Thrusts beyond what the pilot gain
    allows are cut at the stick limits.
    """

    def __init__(self, allocation: np.ndarray, cal: Calibration, min_thrust=None, max_thrust=None):
        b = np.asarray(allocation, dtype=float)
        if b.shape != (6, cal.motor_factors.shape[0]):
            raise ValueError(f"the vehicle has {b.shape[1]} thrusters; the ArduSub frame has "
                             f"{cal.motor_factors.shape[0]} motors")
        self.cal = cal
        self.b_frd = frames.flip_body(b.T).T  # FRD wrench per unit thrust of each motor
        n = b.shape[1]
        self.min_thrust = np.full(n, -np.inf) if min_thrust is None else np.asarray(min_thrust, float)
        self.max_thrust = np.full(n, np.inf) if max_thrust is None else np.asarray(max_thrust, float)
        f = cal.motor_factors * cal.motor_direction[:, None]
        self._h = f[:, [4, 5, 2]]  # forward, lateral, yaw -> motor outputs
        self._v = f[:, 3]  # throttle -> motor outputs

    def thrust(self, outputs) -> np.ndarray:
        t = self.cal.curve.to_thrust(1500 + 400 * np.asarray(outputs, float))
        return np.clip(t, self.min_thrust, self.max_thrust)

    def wrench_of_inputs(self, forward, lateral, yaw, throttle) -> np.ndarray:
        """FRD wrench the thrusters give for normalised inputs (no truncation, no normalisation)."""
        out = np.clip(self._h @ [forward, lateral, yaw] + self._v * throttle, -1.0, 1.0)
        return self.b_frd @ self.thrust(out)

    def inputs(self, wrench_flu) -> tuple[float, float, float, float]:
        """Normalised (forward, lateral, yaw, throttle), each within +-gain (+-gain*throttle_gain)."""
        w = frames.flip_body(np.asarray(wrench_flu, dtype=float))
        lim = self.cal.gain
        target = w[[0, 1, 5]]
        rows = self.b_frd[[0, 1, 5]]
        u = np.zeros(3)
        for _ in range(6):  # Gauss-Newton on the horizontal thrusters
            out = np.clip(self._h @ u, -1.0, 1.0)
            pwm = 1500 + 400 * out
            j = rows @ (self._dthrust(pwm)[:, None] * 400.0 * self._h)
            err = target - rows @ self.thrust(out)
            step = np.linalg.lstsq(j, err, rcond=None)[0]
            u = np.clip(u + step, -lim, lim)
            if np.max(np.abs(step)) < 1e-6:
                break
        vlim = min(1.0, self.cal.gain * self.cal.throttle_gain)
        fz = lambda t: float(self.b_frd[2] @ self.thrust(np.clip(self._v * t, -1.0, 1.0)))  # noqa: E731
        lo, hi = -vlim, vlim  # fz falls as the throttle (up) rises
        if fz(lo) <= w[2]:
            t = lo
        elif fz(hi) >= w[2]:
            t = hi
        else:
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if fz(mid) > w[2] else (lo, mid)
            t = 0.5 * (lo + hi)
        return float(u[0]), float(u[1]), float(u[2]), float(t)

    def _dthrust(self, pwm):
        t = self.cal.curve.to_thrust(pwm)
        inside = (t > self.min_thrust) & (t < self.max_thrust)
        return np.where(inside, self.cal.curve.slope(pwm), 1e-6)

    def manual_control(self, wrench_flu, *, horizontal: bool = True) -> tuple[int, int, int, int]:
        """(x, y, z, r) of MANUAL_CONTROL for a body FLU wrench; ``horizontal=False`` keeps x = y = 0."""
        fwd, lat, yaw, thr = self.inputs(wrench_flu)
        g, tg = self.cal.gain, self.cal.throttle_gain
        x = int(np.clip(round(fwd * 1000.0 / g), -1000, 1000)) if horizontal else 0
        y = int(np.clip(round(lat * 1000.0 / g), -1000, 1000)) if horizontal else 0
        r = int(np.clip(round(yaw * 1000.0 / (g * self.cal.yaw_scale)), -1000, 1000))
        z = int(np.clip(round(500 + thr * 500.0 / (g * tg)), 0, 1000))
        return x, y, z, r


def thruster_pwm(thrusts, min_thrust=None, max_thrust=None, curve: ThrustCurve | None = None) -> np.ndarray:
    """Per-thruster PWM (integer us, 1100..1900) of thrusts (N) through the thrust curve (T200 by default)."""
    t = np.asarray(thrusts, dtype=float)
    if min_thrust is not None or max_thrust is not None:
        t = np.clip(t, min_thrust, max_thrust)
    return np.clip(np.rint((curve or T200).to_pwm(t)), PWM_MIN, PWM_MAX).astype(int)
