"""Vehicle parameter sets: the RexROV2 as simulated by UUV Simulator ("plant") and as modelled by the
paper's controller ("controller"), with its buoyancy variants and thrusters.

All values come from ``shared/reference/rexrov2-and-paper-facts.md`` (sections 1 and 3.3). Frames: body
FLU (x forward, y left, z up), world ENU. Damping coefficients are stored positive.
"""

from __future__ import annotations

import dataclasses

import numpy as np

GRAVITY = 9.81  # m/s^2
WATER_DENSITY = 1028.0  # kg/m^3

VARIANTS = ("plant", "controller")
BUOYANCIES = ("neutral", "negative", "positive", "stock")
ALLOCATIONS = ("clip", "scale")

_MASS = 1862.87
_INERTIA_FULL = np.array([[525.39, 1.44, 33.41], [1.44, 794.20, 2.6], [33.41, 2.6, 691.23]])
# Added mass as given (Berg2012), in the body FRD frame Gazebo applies it in.
_ADDED_MASS_FRD = np.array(
    [
        [779.79, -6.8773, -103.32, 8.5426, -165.54, -7.8033],
        [-6.8773, 1222.0, 51.29, 409.44, -5.8488, 62.726],
        [-103.32, 51.29, 3659.9, 6.1112, -386.42, 10.774],
        [8.5426, 409.44, 6.1112, 534.9, -10.027, 21.019],
        [-165.54, -5.8488, -386.42, -10.027, 842.69, -1.1162],
        [-7.8033, 62.726, 10.775, 21.019, -1.1162, 224.32],
    ]
)
_FRD_TO_FLU = np.diag([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])
_DAMPING_LINEAR = np.array([74.82, 69.48, 728.4, 268.8, 309.77, 105.0])
_DAMPING_QUADRATIC = np.array([748.22, 992.53, 1821.01, 672.0, 774.44, 523.27])
_COB = np.array([0.0, 0.0, 0.3])
_STOCK_VOLUME = 1.83826
_BALLAST = 100.0  # kg added at the CoG for the "negative" variant
_POSITIVE_NET = 250.0  # N of net buoyancy for the "positive" variant
ACTION_LIMITS = np.array([2500.0, 2500.0, 2500.0, 1500.0, 1500.0, 1500.0])

# Thruster frames relative to base_link: position (m), roll-pitch-yaw (deg); thrust along local +x.
_THRUSTER_POSES = (
    ((0.4878, 0.0, 0.2373), (0.0, 0.0, 90.0)),
    ((-0.8217, 0.0, 0.589), (0.0, -75.0, 0.0)),
    ((0.8654, -0.5322, 0.5332), (0.0, -67.5, 90.0)),
    ((0.8654, 0.5322, 0.5332), (0.0, 67.5, 90.0)),
    ((-0.7076, 0.5129, 0.2404), (0.0, 0.0, 25.0)),
    ((-0.7076, -0.5129, 0.2404), (0.0, 0.0, -25.0)),
)


def _rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def skew(a: np.ndarray) -> np.ndarray:
    """Cross-product matrix S(a), S(a) b = a x b."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


@dataclasses.dataclass(frozen=True)
class Thrusters:
    """Thruster layout and actuator chain.

    Attributes:
        positions: (n, 3) thruster origins in body FLU (m).
        directions: (n, 3) unit thrust directions in body FLU.
        max_thrust: per-thruster thrust limit (N), symmetric.
        time_constant: first-order lag of the thrust (s).
    """

    positions: np.ndarray
    directions: np.ndarray
    max_thrust: float = 1540.0
    time_constant: float = 0.05

    @property
    def count(self) -> int:
        return len(self.positions)

    @property
    def allocation_matrix(self) -> np.ndarray:
        """Thruster allocation matrix B (6, n): wrench = B @ thrusts, column i = [d_i; r_i x d_i]."""
        return np.vstack([self.directions.T, np.cross(self.positions, self.directions).T])

    @property
    def allocation_pinv(self) -> np.ndarray:
        """(n, 6) pseudo-inverse of B after zeroing entries below 1e-3, as UUV Simulator's manager does."""
        b = self.allocation_matrix.copy()
        b[np.abs(b) < 1e-3] = 0.0
        return np.linalg.pinv(b)

    def allocate(self, wrench: np.ndarray, mode: str = "clip") -> np.ndarray:
        """Per-thruster thrusts (..., n) for body wrenches (..., 6).

        ``mode="clip"`` clips every thruster on its own to +-max_thrust (UUV Simulator; a saturated
        wrench changes direction); ``mode="scale"`` scales all thrusts by one factor so the largest
        fits, which keeps the wrench direction.
        """
        if mode not in ALLOCATIONS:
            raise ValueError(f"allocation mode must be one of {ALLOCATIONS}, got {mode!r}")
        f = np.asarray(wrench, dtype=float) @ self.allocation_pinv.T
        if mode == "clip":
            return np.clip(f, -self.max_thrust, self.max_thrust)
        peak = np.max(np.abs(f), axis=-1, keepdims=True)
        return f * np.minimum(1.0, self.max_thrust / np.maximum(peak, 1e-12))


def rexrov2_thrusters() -> Thrusters:
    """The six RexROV2 thrusters (fact sheet section 1.5)."""
    positions = np.array([p for p, _ in _THRUSTER_POSES])
    directions = np.array([_rpy_matrix(*np.radians(rpy)) @ np.array([1.0, 0.0, 0.0]) for _, rpy in _THRUSTER_POSES])
    return Thrusters(positions=positions, directions=directions)


@dataclasses.dataclass(frozen=True)
class Vehicle:
    """Rigid-body and hydrodynamic parameters of a vehicle (SI units, body FLU).

    Attributes:
        name, variant, buoyancy: labels.
        mass: rigid-body mass m (kg), ballast included.
        inertia: (3, 3) inertia tensor about the CoG (kg m^2).
        added_mass: (6, 6) added-mass matrix M_A in body FLU.
        damping_linear, damping_quadratic: (6,) positive damping coefficients.
        volume: displaced volume V (m^3).
        r_g, r_b: centres of gravity and buoyancy in body FLU (m).
        thrusters: thruster layout, or None.
        action_limits: (6,) symmetric wrench limits of the controllers (N, N m).
        density, gravity: rho (kg/m^3) and g (m/s^2).
    """

    name: str
    variant: str
    buoyancy: str
    mass: float
    inertia: np.ndarray
    added_mass: np.ndarray
    damping_linear: np.ndarray
    damping_quadratic: np.ndarray
    volume: float
    r_g: np.ndarray
    r_b: np.ndarray
    thrusters: Thrusters | None
    action_limits: np.ndarray
    density: float = WATER_DENSITY
    gravity: float = GRAVITY

    @property
    def mass_rigid_body(self) -> np.ndarray:
        """M_RB (6, 6) = [[m I, -m S(r_g)], [m S(r_g), I_b]]."""
        m = self.mass
        s = skew(self.r_g)
        return np.block([[m * np.eye(3), -m * s], [m * s, self.inertia]])

    @property
    def mass_matrix(self) -> np.ndarray:
        """Total mass matrix M = M_RB + M_A (6, 6)."""
        return self.mass_rigid_body + self.added_mass

    @property
    def weight(self) -> float:
        """m g (N)."""
        return self.mass * self.gravity

    @property
    def buoyancy_force(self) -> float:
        """rho g V (N)."""
        return self.density * self.gravity * self.volume

    @property
    def net_buoyancy(self) -> float:
        """rho g V - m g (N); positive means the vehicle rises."""
        return self.buoyancy_force - self.weight


def _check_choice(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(allowed)}; got {value!r}")


def rexrov2(variant: str = "plant", buoyancy: str = "neutral") -> Vehicle:
    """The RexROV2 ROV.

    Args:
        variant: ``"plant"``: full added-mass matrix (converted from FRD to FLU with
            T = diag(1,-1,-1,1,-1,-1)) and full inertia tensor, as UUV Simulator's Gazebo model;
            ``"controller"``: diagonal added mass and inertia, as the paper's MPPI model.
        buoyancy: ``"neutral"`` (V = m / rho), ``"negative"`` (+100 kg ballast at the CoG, neutral V,
            net -981 N), ``"positive"`` (net +250 N), ``"stock"`` (V = 1.83826 m^3, net +263.5 N).

    Returns:
        The :class:`Vehicle`.
    """
    _check_choice("variant", variant, VARIANTS)
    _check_choice("buoyancy", buoyancy, BUOYANCIES)
    if variant == "plant":
        added = _FRD_TO_FLU @ _ADDED_MASS_FRD @ _FRD_TO_FLU
        inertia = _INERTIA_FULL.copy()
    else:
        added = np.diag(np.diag(_ADDED_MASS_FRD))
        inertia = np.diag(np.diag(_INERTIA_FULL))
    mass = _MASS + (_BALLAST if buoyancy == "negative" else 0.0)
    volume = {
        "neutral": _MASS / WATER_DENSITY,
        "negative": _MASS / WATER_DENSITY,
        "positive": (_MASS * GRAVITY + _POSITIVE_NET) / (WATER_DENSITY * GRAVITY),
        "stock": _STOCK_VOLUME,
    }[buoyancy]
    return Vehicle(
        name="rexrov2",
        variant=variant,
        buoyancy=buoyancy,
        mass=mass,
        inertia=inertia,
        added_mass=added,
        damping_linear=_DAMPING_LINEAR.copy(),
        damping_quadratic=_DAMPING_QUADRATIC.copy(),
        volume=volume,
        r_g=np.zeros(3),
        r_b=_COB.copy(),
        thrusters=rexrov2_thrusters(),
        action_limits=ACTION_LIMITS.copy(),
    )
