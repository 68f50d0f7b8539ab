"""PID and cascade-PID baselines of the paper (NicolayP/marine-pid), on the same interface as MPPI.

Both act on body-frame errors: e_p = R^T (p_g - p) and e_R = Euler(q^-1 (x) q_g) (roll, pitch, yaw).
The integral is trapezoidal, clipped to +-1 per component (anti-windup); outputs are clipped to the
action limits. Gains are diagonal (6 values: x y z roll pitch yaw).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import _wp
from .controller import check_goal
from .vehicles import ACTION_LIMITS


@dataclasses.dataclass(frozen=True)
class PIDGains:
    """Diagonal PID gains (6 each)."""

    kp: tuple
    ki: tuple
    kd: tuple

    def __post_init__(self):
        for name in ("kp", "ki", "kd"):
            a = np.array(getattr(self, name), dtype=np.float64).ravel()
            if a.shape != (6,) or not np.all(np.isfinite(a)) or np.any(a < 0):
                raise ValueError(f"PID gain {name} must be 6 finite numbers >= 0, got {getattr(self, name)!r}")
            object.__setattr__(self, name, tuple(a.tolist()))


@dataclasses.dataclass(frozen=True)
class CascadeGains:
    """Gains of the cascade: ``pose`` gives a body twist, ``velocity`` gives the wrench."""

    pose: PIDGains
    velocity: PIDGains


def _g(a, b):
    return (a,) * 3 + (b,) * 3


PID_PRESETS = {
    # the paper's text
    "paper": PIDGains(kp=_g(250, 800), ki=_g(100, 300), kd=_g(1950, 1000)),
    # marine-pid static.launch, the repository's final RexROV2 gains
    "repository": PIDGains(kp=_g(200, 800), ki=_g(40, 70), kd=_g(1000, 700)),
}
CASCADE_PRESETS = {
    "paper": CascadeGains(
        pose=PIDGains(kp=_g(10, 35), ki=_g(1.5, 10), kd=_g(35, 25)),
        velocity=PIDGains(kp=_g(30, 50), ki=_g(15, 40), kd=_g(25, 30)),
    ),
    # marine-pid static_cascade.launch
    "repository": CascadeGains(
        pose=PIDGains(kp=_g(1, 1), ki=_g(0.1, 0.1), kd=_g(0.5, 0.5)),
        velocity=PIDGains(kp=_g(100, 500), ki=_g(20, 40), kd=_g(100, 300)),
    ),
}


def _rotation(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def euler_from_rotation(r: np.ndarray, *, paper_pitch_quirk: bool = False) -> np.ndarray:
    """(roll, pitch, yaw) in rad of a rotation matrix (ZYX convention).

    With ``paper_pitch_quirk`` the pitch uses element (2, 1) as uuv_simulator and marine-pid do,
    ``-atan(R21 / max(0.001, sqrt(1 - R21^2)))``; otherwise the standard element (2, 0).
    """
    s = r[2, 1] if paper_pitch_quirk else r[2, 0]
    pitch = -np.arctan(s / max(0.001, np.sqrt(max(0.0, 1.0 - s * s))))
    return np.array([np.arctan2(r[2, 1], r[2, 2]), pitch, np.arctan2(r[1, 0], r[0, 0])])


def pose_error(state: np.ndarray, goal: np.ndarray, *, paper_pitch_quirk: bool = False) -> np.ndarray:
    """Body-frame pose error (6): [R^T (p_g - p); Euler(R^T R_g)]."""
    r = _rotation(state[3:7])
    e_p = r.T @ (goal[:3] - state[:3])
    e_r = euler_from_rotation(r.T @ _rotation(goal[3:7]), paper_pitch_quirk=paper_pitch_quirk)
    return np.concatenate([e_p, e_r])


class _PIDTerm:
    """u = Kp e + Ki I(e) + Kd e_d with a trapezoidal integral clipped to +-1 (the error before the
    first call counts as zero)."""

    def __init__(self, gains: PIDGains, dt: float):
        self.kp, self.ki, self.kd = (np.array(v) for v in (gains.kp, gains.ki, gains.kd))
        self.dt = dt
        self.reset()

    def reset(self):
        self.integral = np.zeros(6)
        self.previous = None

    def __call__(self, error: np.ndarray, error_rate: np.ndarray) -> np.ndarray:
        prev = np.zeros(6) if self.previous is None else self.previous
        self.integral = np.clip(self.integral + 0.5 * (prev + error) * self.dt, -1.0, 1.0)
        self.previous = error
        return self.kp * error + self.ki * self.integral + self.kd * error_rate


def _check_state(state) -> np.ndarray:
    x = _wp.as_states(state, name="state")
    if x.shape[0] != 1:
        raise ValueError(f"state must be a single 13-vector, got {x.shape[0]} rows")
    return x[0]


def _resolve_gains(gains, presets: dict, kind: type):
    if isinstance(gains, str):
        if gains not in presets:
            raise ValueError(f"gains must be a {kind.__name__} or one of {', '.join(presets)}; got {gains!r}")
        return presets[gains]
    if not isinstance(gains, kind):
        raise TypeError(f"gains must be a {kind.__name__} or a preset name, got {type(gains).__name__}")
    return gains


class _Baseline:
    """What PID and CascadePID share: gains, period, limits, goal."""

    def __init__(self, goal, gains, dt, action_limits, paper_pitch_quirk):
        self.gains = gains
        self.dt = _wp.positive("dt", dt)
        self.limits = np.asarray(action_limits, float)
        self.quirk = paper_pitch_quirk
        self.set_goal(goal)

    def set_goal(self, goal) -> None:
        """Change the desired state (13,); only the pose is used."""
        self.goal = check_goal(goal)


class PID(_Baseline):
    """Single-loop 6-DOF PID on the body-frame pose error; the derivative term is -nu (damping).

    Args:
        goal: desired state (13,); only the pose is used.
        gains: a :class:`PIDGains` or a preset name ("paper", "repository").
        dt: control period (s).
        action_limits: symmetric wrench limits (6) in N, N m.
        paper_pitch_quirk: see :func:`euler_from_rotation`.
    """

    def __init__(self, goal, gains="paper", dt=0.1, action_limits=ACTION_LIMITS, *, paper_pitch_quirk=False):
        _Baseline.__init__(self, goal, _resolve_gains(gains, PID_PRESETS, PIDGains), dt, action_limits, paper_pitch_quirk)
        self._term = _PIDTerm(self.gains, self.dt)

    def reset(self) -> None:
        self._term.reset()

    def command(self, state) -> np.ndarray:
        """Body wrench (6,) in N, N m for the measured state (13,)."""
        x = _check_state(state)
        e = pose_error(x, self.goal, paper_pitch_quirk=self.quirk)
        return np.clip(self._term(e, -x[7:]), -self.limits, self.limits)


class CascadePID(_Baseline):
    """Cascade PID: the pose loop (derivative -nu) gives a body twist nu_d, the velocity loop acts on
    e_v = nu_d - nu with a finite-difference derivative and gives the wrench.

    Args: as :class:`PID`, with ``gains`` a :class:`CascadeGains` or a preset name.
    """

    def __init__(self, goal, gains="paper", dt=0.1, action_limits=ACTION_LIMITS, *, paper_pitch_quirk=False):
        _Baseline.__init__(self, goal, _resolve_gains(gains, CASCADE_PRESETS, CascadeGains), dt, action_limits,
                           paper_pitch_quirk)  # fmt: skip
        self._pose = _PIDTerm(self.gains.pose, self.dt)
        self._velocity = _PIDTerm(self.gains.velocity, self.dt)

    def reset(self) -> None:
        self._pose.reset()
        self._velocity.reset()

    def command(self, state) -> np.ndarray:
        x = _check_state(state)
        nu = x[7:]
        nu_d = self._pose(pose_error(x, self.goal, paper_pitch_quirk=self.quirk), -nu)
        e_v = nu_d - nu
        prev = e_v if self._velocity.previous is None else self._velocity.previous
        u = self._velocity(e_v, (e_v - prev) / self.dt)
        return np.clip(u, -self.limits, self.limits)
