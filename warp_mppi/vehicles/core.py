"""Vehicle data types: thrusters, collision spheres, hull box and the rigid-body/hydrodynamic parameters.

NumPy only. Frames: body FLU (x forward, y left, z up), world ENU. SI units. Every array held by these
frozen dataclasses is a read-only float64 copy, so a vehicle cannot be changed after it is built; use
:func:`dataclasses.replace` to make a modified copy.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

GRAVITY = 9.81  # m/s^2
WATER_DENSITY = 1028.0  # kg/m^3
ALLOCATIONS = ("clip", "scale")
VARIANTS = ("plant", "controller")
AXES = ("x", "y", "z", "roll", "pitch", "yaw")  # order of the 6 wrench / twist components
MAX_THRUSTERS = 16  # fixed sizes of the Warp structs that carry a vehicle
MAX_COLLISION_SPHERES = 16

ZERO_ENTRY = 1e-3  # |B_ij| below this is zeroed before the pseudo-inverse (UUV Simulator's thruster manager)
_PURE_AXIS_TOL = 1e-6  # |B pinv(B) e_a - e_a| above this: axis a cannot be produced as a pure wrench


def skew(a) -> np.ndarray:
    """Cross-product matrix S(a), so that S(a) @ b == np.cross(a, b)."""
    a = np.asarray(a, dtype=float)
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _frozen(value, shape: tuple[int, ...], name: str) -> np.ndarray:
    """A read-only float64 copy of ``value`` with the given shape (-1 = any length)."""
    a = np.array(value, dtype=np.float64)
    ok = a.ndim == len(shape) and all(s in (-1, n) for s, n in zip(shape, a.shape, strict=True))
    if not ok:
        want = "(" + ", ".join("n" if s == -1 else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    a.setflags(write=False)
    return a


def _set(obj, name: str, value) -> None:
    object.__setattr__(obj, name, value)


@dataclasses.dataclass(frozen=True, eq=False)
class Thrusters:
    """Fixed thrusters, one row per thruster, body FLU.

    Attributes:
        positions: (n, 3) thruster origins (m).
        directions: (n, 3) unit directions along which a positive thrust pushes the vehicle.
        max_thrust: (n,) largest thrust along ``directions`` (N), > 0.
        min_thrust: (n,) smallest thrust (N), <= 0; negative values are reverse thrust.
        time_constant: (n,) first-order lag of each thruster's thrust (s); 0 means no lag.
    """

    positions: np.ndarray
    directions: np.ndarray
    max_thrust: np.ndarray
    min_thrust: np.ndarray
    time_constant: np.ndarray

    def __post_init__(self):
        pos = _frozen(self.positions, (-1, 3), "positions")
        n = len(pos)
        _set(self, "positions", pos)
        _set(self, "directions", _frozen(self.directions, (n, 3), "directions"))
        for name in ("max_thrust", "min_thrust", "time_constant"):
            value = getattr(self, name)
            _set(self, name, _frozen(np.broadcast_to(np.asarray(value, dtype=float), (n,)), (n,), name))
        b = np.vstack([self.directions.T, np.cross(self.positions, self.directions).T]).reshape(6, n)
        b.setflags(write=False)
        bz = b.copy()
        bz[np.abs(bz) < ZERO_ENTRY] = 0.0
        pinv = np.linalg.pinv(bz) if n else np.zeros((0, 6))
        pinv.setflags(write=False)
        _set(self, "_b", b)
        _set(self, "_b_zeroed", bz)
        _set(self, "_pinv", pinv)

    @property
    def count(self) -> int:
        """Number of thrusters n."""
        return len(self.positions)

    @property
    def allocation_matrix(self) -> np.ndarray:
        """B (6, n): wrench = B @ thrusts; column i = [d_i; r_i x d_i]."""
        return self._b

    @property
    def allocation_pinv(self) -> np.ndarray:
        """(n, 6) pseudo-inverse of B after zeroing entries with |B_ij| < 1e-3 (UUV Simulator's manager)."""
        return self._pinv

    @property
    def rank(self) -> int:
        """Rank of the (zeroed) allocation matrix: how many independent wrench directions it spans."""
        if self.count == 0:
            return 0
        s = np.linalg.svd(self._b_zeroed, compute_uv=False)
        return int(np.sum(s > 1e-9 * s[0])) if s[0] > 0 else 0

    def pure_axes(self) -> tuple[str, ...]:
        """The axes (of :data:`AXES`) on which the pinv allocation produces a pure, uncoupled wrench."""
        produced = self._b_zeroed @ self._pinv  # (6, 6); column a = wrench produced for a unit wrench on a
        return tuple(ax for a, ax in enumerate(AXES) if np.linalg.norm(produced[:, a] - np.eye(6)[a]) < _PURE_AXIS_TOL)

    def allocate(self, wrench, mode: str = "clip") -> np.ndarray:
        """Per-thruster thrusts (..., n) for body wrenches (..., 6), f = pinv(B) @ w, then saturated.

        ``mode="clip"`` clips every thruster on its own to [min_thrust_i, max_thrust_i] (UUV Simulator; a
        saturated wrench changes direction). ``mode="scale"`` multiplies all thrusts of a wrench by one
        factor s in (0, 1], the largest for which every thrust is within its limits, which keeps the
        wrench direction.
        """
        if mode not in ALLOCATIONS:
            raise ValueError(f"allocation mode must be one of {', '.join(ALLOCATIONS)}; got {mode!r}")
        f = np.asarray(wrench, dtype=float) @ self._pinv.T
        if mode == "clip":
            return np.clip(f, self.min_thrust, self.max_thrust)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(f > 0, self.max_thrust / f, np.where(f < 0, self.min_thrust / f, np.inf))
        s = np.minimum(1.0, np.min(ratio, axis=-1, keepdims=True, initial=np.inf))
        return f * s

    def capacity(self) -> np.ndarray:
        """(6,) largest |w_a| of a pure wrench on axis a, in both signs, with pinv allocation and limits.

        For each axis the thrusts are f = pinv(B)[:, a] * w; the capacity is the largest |w| for which every
        f_i is within [min_thrust_i, max_thrust_i] for w > 0 and for w < 0 (the smaller of the two). It is
        0 on an axis the thrusters cannot produce as a pure wrench (see :meth:`pure_axes`).
        """
        out = np.zeros(6)
        pure = self.pure_axes()
        for a, ax in enumerate(AXES):
            if ax not in pure:
                continue
            p = self._pinv[:, a]
            nz = np.abs(p) > 0.0
            if not np.any(nz):
                continue
            p, hi, lo = p[nz], self.max_thrust[nz], self.min_thrust[nz]
            up = np.min(np.where(p > 0, hi / p, lo / p))  # w > 0
            down = np.min(np.where(p > 0, -lo / p, -hi / p))  # w < 0, as |w|
            out[a] = max(0.0, min(up, down))
        return out


@dataclasses.dataclass(frozen=True, eq=False)
class CollisionSphere:
    """A sphere of the vehicle's collision body: centre (3,) in body FLU (m) and radius (m)."""

    center: np.ndarray
    radius: float

    def __post_init__(self):
        _set(self, "center", _frozen(self.center, (3,), "center"))
        _set(self, "radius", float(self.radius))


@dataclasses.dataclass(frozen=True, eq=False)
class Hull:
    """The vehicle's outer box: size (3,) = length, width, height (m), centred at ``center`` (3,) body FLU."""

    size: np.ndarray
    center: np.ndarray

    def __post_init__(self):
        _set(self, "size", _frozen(self.size, (3,), "size"))
        _set(self, "center", _frozen(self.center, (3,), "center"))


@dataclasses.dataclass(frozen=True, eq=False)
class Vehicle:
    """Rigid-body, hydrostatic and hydrodynamic parameters of a vehicle (SI units, body FLU).

    The model these parameters feed is Fossen's:
    ``M nu_dot + C(nu) nu + D(nu) nu + g(R) = tau`` with ``M = M_RB + M_A`` and
    ``D(nu) nu = D_lin nu + d_quad(nu)``, where the quadratic damping force is
    ``d_quad_i = sum_j Dq[i, j] |nu_j| nu_j`` (for a diagonal Dq the usual ``d_i |nu_i| nu_i``).
    Damping coefficients are stored positive (positive = dissipation).

    Attributes:
        name: vehicle name; variant: ``"plant"`` or ``"controller"``; buoyancy: label of the buoyancy
            variant that was applied (e.g. ``"neutral"``), ``"custom"`` when none or extra modifiers.
        mass: rigid-body mass m (kg), payload included.
        inertia: (3, 3) inertia tensor about the CoG (kg m^2).
        added_mass: (6, 6) added-mass matrix M_A.
        damping_linear: (6, 6) linear damping D_lin.
        damping_quadratic: (6, 6) quadratic damping Dq (see above).
        volume: displaced volume V (m^3).
        r_g, r_b: (3,) centres of gravity and buoyancy (m).
        thrusters: :class:`Thrusters`, or None.
        action_limits: (6,) symmetric wrench limits for the controllers (N, N m); 0 on unactuated axes.
        collision_spheres: the collision body, a tuple of :class:`CollisionSphere`.
        hull: the outer :class:`Hull` box.
        unactuated_axes: axes (subset of :data:`AXES`) the thrusters cannot produce.
        buoyancy_variants: the buoyancy variants the vehicle file defines, name -> dict(neutral=bool,
            payload_kg=float, extra_buoyancy_n=float).
        density: water density rho (kg/m^3); gravity: g (m/s^2).
        source: the vehicle file, or ``"builtin:<name>"``.
        noise_std: (6,) MPPI action-noise std the file recommends for this vehicle (normalised units:
            fraction of the action limits), or None for MPPI's default.
        ardusub: the file's ``ardusub`` calibration (frame, pilot_gain, throttle_gain, yaw_scale,
            motor_direction, thrust_to_pwm, thrust_range; docs/ardusub.md), or None.
        thruster_limits: the name of the file's ``thruster_limits`` set whose limits the thrusters
            have, or None (the thruster entries as written); thruster_limit_sets: the names the file
            defines.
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
    collision_spheres: tuple[CollisionSphere, ...]
    hull: Hull
    unactuated_axes: tuple[str, ...] = ()
    buoyancy_variants: Mapping[str, dict] = dataclasses.field(default_factory=dict)
    density: float = WATER_DENSITY
    gravity: float = GRAVITY
    source: str = ""
    noise_std: np.ndarray | None = None
    ardusub: Mapping | None = None
    thruster_limits: str | None = None
    thruster_limit_sets: tuple[str, ...] = ()

    def __post_init__(self):
        for name in ("mass", "volume", "density", "gravity"):
            _set(self, name, float(getattr(self, name)))
        _set(self, "inertia", _frozen(self.inertia, (3, 3), "inertia"))
        for name in ("added_mass", "damping_linear", "damping_quadratic"):
            _set(self, name, _frozen(getattr(self, name), (6, 6), name))
        _set(self, "r_g", _frozen(self.r_g, (3,), "r_g"))
        _set(self, "r_b", _frozen(self.r_b, (3,), "r_b"))
        _set(self, "action_limits", _frozen(self.action_limits, (6,), "action_limits"))
        if self.thrusters is not None and not isinstance(self.thrusters, Thrusters):
            raise TypeError(f"thrusters must be a Thrusters or None, got {type(self.thrusters).__name__}")
        spheres = tuple(self.collision_spheres)
        if not all(isinstance(s, CollisionSphere) for s in spheres):
            raise TypeError("collision_spheres must be CollisionSphere instances")
        _set(self, "collision_spheres", spheres)
        if not isinstance(self.hull, Hull):
            raise TypeError(f"hull must be a Hull, got {type(self.hull).__name__}")
        axes = tuple(self.unactuated_axes)
        bad = [a for a in axes if a not in AXES]
        if bad:
            raise ValueError(f"unactuated_axes must be among {', '.join(AXES)}; got {bad}")
        _set(self, "unactuated_axes", axes)
        _set(self, "buoyancy_variants", {k: dict(v) for k, v in dict(self.buoyancy_variants).items()})
        if self.ardusub is not None:
            _set(self, "ardusub", dict(self.ardusub))
        _set(self, "thruster_limit_sets", tuple(self.thruster_limit_sets))
        if self.noise_std is not None:
            _set(self, "noise_std", _frozen(np.broadcast_to(np.asarray(self.noise_std, float), (6,)), (6,), "noise_std"))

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

    @property
    def damping_is_diagonal(self) -> bool:
        """True when both damping matrices are diagonal."""
        return all(_is_diagonal(d) for d in (self.damping_linear, self.damping_quadratic))

    @property
    def mass_is_diagonal(self) -> bool:
        """True when the total mass matrix M_RB + M_A is diagonal."""
        return _is_diagonal(self.mass_matrix)


def _is_diagonal(a: np.ndarray) -> bool:
    return bool(np.count_nonzero(a - np.diag(np.diag(a))) == 0)
