"""Vehicle files: YAML parsing, validation, buoyancy variants and modifiers, controller models.

The format is described field by field in ``docs/vehicles.md``. Every problem in a file raises one
:class:`VehicleFileError` (a :class:`ValueError`) whose message names the file, the key path (for
example ``thrusters[3].direction``) and what is wrong or the allowed range.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
import warnings
from pathlib import Path

import numpy as np

from . import reading
from .core import (
    AXES,
    GRAVITY,
    MAX_COLLISION_SPHERES,
    MAX_THRUSTERS,
    VARIANTS,
    WATER_DENSITY,
    CollisionSphere,
    Hull,
    Thrusters,
    Vehicle,
)

DATA_DIR = Path(__file__).resolve().parent / "data"
_BUILTIN_FILES = {"rexrov2": "rexrov2.yaml", "bluerov2-heavy": "bluerov2_heavy.yaml"}
_ALIASES = {"bluerov2_heavy": "bluerov2-heavy"}

SYMMETRY_RTOL = 1e-4  # allowed |A - A^T| relative to max |A| (transcribed matrices, e.g. RexROV2 M_A 10.774/10.775)
_UNIT_TOL = 4 * np.finfo(float).eps  # directions this close to unit length are used as written
DIRECTION_LENGTH = (0.5, 2.0)  # thruster direction lengths accepted (then normalised); others are refused
DIRECTION_WARN = 0.01  # relative length error above which the normalisation is warned about
MAX_THRUST = 1e9  # N per thruster, and the action limits (N, N m): warp_mppi.checks.MAX_WRENCH
MIN_ACTION_LIMIT = 1e-6  # N or N m on an actuated axis (MPPIConfig.action_limits' range)
MAX_BODY_SIZE = 1e3  # m: collision-sphere radii and centres, hull sizes

_TOP_REQUIRED = (
    "name",
    "mass",
    "inertia",
    "center_of_gravity",
    "center_of_buoyancy",
    "added_mass",
    "linear_damping",
    "quadratic_damping",
    "thrusters",
    "collision_spheres",
    "hull",
)
_TOP_OPTIONAL = (
    "volume",
    "buoyancy",
    "water_density",
    "gravity",
    "action_limits",
    "unactuated_axes",
    "buoyancy_variants",
    "default_buoyancy",
    "controller_model",
    "mppi",
    "ardusub",
    "description",
    "thruster_limits",
)
_THRUSTER_KEYS = ("position", "direction", "max_thrust", "min_thrust", "time_constant")
_VARIANT_KEYS = ("neutral", "payload_kg", "extra_buoyancy_n")
_CONTROLLER_KEYS = ("diagonal", "neutral")
_MPPI_KEYS = ("noise_std",)
_LIMIT_KEYS = ("max_thrust", "min_thrust")
_ARDUSUB_KEYS = ("frame", "pilot_gain", "throttle_gain", "yaw_scale", "motor_direction", "thrust_to_pwm", "thrust_range")
ARDUSUB_FRAMES = {"vectored_6dof": 8}  # AP_Motors6DOF frame -> its motor count (warp_mppi.mavlink.ardusub)


class VehicleFileError(ValueError):
    """A vehicle file (or a load argument) is invalid.

    Attributes:
        source: the file (or built-in name) being loaded.
        key: the key path of the offending value, e.g. ``thrusters[3].direction`` ("" for the whole file).
        problem: what is wrong, with the allowed values or range.
    """

    def __init__(self, source: str, key: str, problem: str):
        self.source, self.key, self.problem = str(source), key, problem
        super().__init__(f"{self.source}: {key}: {problem}" if key else f"{self.source}: {problem}")


@dataclasses.dataclass(frozen=True)
class _Variant:
    neutral: bool = False
    payload_kg: float = 0.0
    extra_buoyancy_n: float = 0.0


@dataclasses.dataclass(frozen=True)
class _Spec:
    """A parsed, validated vehicle file (the "as written" vehicle, before variants and modifiers)."""

    name: str
    mass: float
    inertia: np.ndarray
    r_g: np.ndarray
    r_b: np.ndarray
    volume: float
    added_mass: np.ndarray
    damping_linear: np.ndarray
    damping_quadratic: np.ndarray
    thrusters: Thrusters
    spheres: tuple[CollisionSphere, ...]
    hull: Hull
    density: float
    gravity: float
    action_limits: np.ndarray
    unactuated: tuple[str, ...]
    variants: dict[str, _Variant]
    default_buoyancy: str | None
    diagonal: bool
    neutral: bool
    noise_std: np.ndarray | None
    ardusub: dict | None
    limit_sets: dict[str, tuple[np.ndarray, np.ndarray]] = dataclasses.field(default_factory=dict)
    action_limits_given: bool = True


# ---------------------------------------------------------------------------------------------------
# YAML reading


def _resolve(source) -> tuple[Path, str]:
    """(file path, label for Vehicle.source) of a built-in name or a path."""
    if not isinstance(source, (str, os.PathLike)):
        raise TypeError(f"vehicle source must be a built-in name or a path, got {type(source).__name__}")
    text = os.fspath(source)
    name = _ALIASES.get(text, text)
    if name in _BUILTIN_FILES:
        return DATA_DIR / _BUILTIN_FILES[name], f"builtin:{name}"
    path = Path(text)
    if not path.exists() and path.suffix.lower() not in (".yaml", ".yml"):
        raise VehicleFileError(text, "", f"not a built-in vehicle ({', '.join(builtin_vehicles())}) and no such file")
    return path, str(path)


def _read(path: Path) -> dict:
    """The file's YAML mapping: a regular file of at most 16 MiB, nesting and aliases bounded and no
    duplicate keys (:func:`warp_mppi.files.read_input`, :func:`~warp_mppi.files.parse_data`)."""
    ctx = str(path)
    if not path.exists() and not path.is_symlink():
        raise VehicleFileError(ctx, "", "no such vehicle file")
    try:
        text = reading.read_input(path, "vehicle file")
    except reading.InputError as exc:
        raise VehicleFileError(ctx, "", f"cannot read the vehicle file: {exc.problem}") from None
    try:
        data = reading.parse_data(text, path, "vehicle file", yaml_format=True)
    except reading.InputError as exc:
        raise VehicleFileError(ctx, "", exc.problem.removeprefix("is ")) from None
    if not isinstance(data, dict):
        raise VehicleFileError(ctx, "", f"must be a YAML mapping of keys to values, got {_kind(data)}")
    return data


# ---------------------------------------------------------------------------------------------------
# value checks (ctx = file, key = key path)


def _kind(value) -> str:
    if value is None:
        return "nothing (null)"
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    return f"{value!r} ({type(value).__name__})"


def _mapping(ctx: str, key: str, value, required=(), optional=()) -> dict:
    if not isinstance(value, dict):
        raise VehicleFileError(ctx, key, f"must be a mapping, got {_kind(value)}")
    where = f"{key}." if key else ""
    for k in value:
        if not isinstance(k, str):
            raise VehicleFileError(ctx, f"{where}{k!r}", "keys must be strings")
    allowed = tuple(required) + tuple(optional)
    unknown = [k for k in value if k not in allowed]
    if unknown:
        raise VehicleFileError(ctx, where + unknown[0], f"unknown key; allowed keys here: {', '.join(allowed)}")
    missing = [k for k in required if k not in value]
    if missing:
        raise VehicleFileError(ctx, where + missing[0], "missing (required)")
    return value


def _number(ctx: str, key: str, value, low=None, high=None, low_open=False, what="") -> float:
    """A finite float from an int/float (not bool); low/high bounds (low exclusive when low_open)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        hint = ""
        if isinstance(value, str):
            try:
                float(value)
                hint = " (YAML reads a number like 1e3 as text: write 1.0e3)"
            except ValueError:
                pass
        raise VehicleFileError(ctx, key, f"must be a number{what}, got {_kind(value)}{hint}")
    try:
        v = float(value)
    except OverflowError:  # an integer of absurd size
        raise VehicleFileError(ctx, key, f"must be a finite number{what}, got an integer of {len(str(abs(value)))} digits") from None
    if not math.isfinite(v):
        raise VehicleFileError(ctx, key, f"must be finite, got {v}")
    if low is not None and (v <= low if low_open else v < low):
        rng = f"> {low:g}" if low_open else f">= {low:g}"
        raise VehicleFileError(ctx, key, f"must be {rng}{what}, got {v:g}")
    if high is not None and v > high:
        raise VehicleFileError(ctx, key, f"must be <= {high:g}{what}, got {v:g}")
    return v


def _vector(ctx: str, key: str, value, n: int) -> np.ndarray:
    if not isinstance(value, list) or len(value) != n:
        raise VehicleFileError(ctx, key, f"must be a list of {n} numbers, got {_kind(value)}")
    return np.array([_number(ctx, f"{key}[{i}]", x) for i, x in enumerate(value)])


def _square(ctx: str, key: str, value, n: int) -> np.ndarray:
    """An (n, n) matrix from n numbers (the diagonal) or n rows of n numbers."""
    if isinstance(value, list) and len(value) == n and all(isinstance(r, list) for r in value):
        return np.array([_vector(ctx, f"{key}[{i}]", r, n) for i, r in enumerate(value)])
    if isinstance(value, list) and len(value) == n and not any(isinstance(r, list) for r in value):
        return np.diag(_vector(ctx, key, value, n))
    raise VehicleFileError(ctx, key, f"must be {n} numbers (a diagonal) or {n} rows of {n} numbers, got {_kind(value)}")


def _bool(ctx: str, key: str, value) -> bool:
    if not isinstance(value, bool):
        raise VehicleFileError(ctx, key, f"must be true or false, got {_kind(value)}")
    return value


def _string(ctx: str, key: str, value) -> str:
    if not isinstance(value, str) or not value.strip():
        raise VehicleFileError(ctx, key, f"must be a non-empty string, got {_kind(value)}")
    return value


def _list(ctx: str, key: str, value, low: int, high: int, what: str) -> list:
    if not isinstance(value, list):
        raise VehicleFileError(ctx, key, f"must be a list of {what}, got {_kind(value)}")
    if not low <= len(value) <= high:
        raise VehicleFileError(ctx, key, f"must have {low} to {high} {what}, got {len(value)}")
    return value


def _check_spd(ctx: str, key: str, a: np.ndarray, what: str) -> None:
    scale = np.max(np.abs(a))
    if not np.isfinite(scale) or scale > 1e150:  # squares overflow: no eigenvalues to speak of
        raise VehicleFileError(ctx, key, f"{what} has entries of {scale:g}; they must stay below 1e150")
    asym = np.max(np.abs(a - a.T))
    if asym > SYMMETRY_RTOL * scale:
        i, j = np.unravel_index(np.argmax(np.abs(a - a.T)), a.shape)
        raise VehicleFileError(
            ctx, key, f"{what} must be symmetric (to {SYMMETRY_RTOL:g} of its largest entry); "
            f"entry [{i}][{j}] = {a[i, j]:g} but [{j}][{i}] = {a[j, i]:g}",
        )  # fmt: skip
    try:
        eig = np.linalg.eigvalsh(0.5 * (a + a.T))
    except np.linalg.LinAlgError as exc:
        raise VehicleFileError(ctx, key, f"{what}: its eigenvalues cannot be computed ({exc})") from None
    if eig[0] <= 0.0:
        raise VehicleFileError(ctx, key, f"{what} must be positive definite; smallest eigenvalue {eig[0]:g}")


def _check_dissipative(ctx: str, key: str, d_lin: np.ndarray, d_quad: np.ndarray) -> None:
    """Damping takes energy out at every velocity: the symmetric part of D_lin is positive
    semi-definite, and nu . d_quad(nu) >= 0 on the axes, their pairs and 4096 fixed directions."""
    for name, d in ((key[0], d_lin), (key[1], d_quad)):
        scale = np.max(np.abs(d))
        if scale > 1e150:
            raise VehicleFileError(ctx, name, f"has entries of {scale:g}; they must stay below 1e150")
    sym = 0.5 * (d_lin + d_lin.T)
    scale = max(np.max(np.abs(sym)), 1e-300)
    try:
        low = float(np.linalg.eigvalsh(sym / scale)[0]) * scale
    except np.linalg.LinAlgError as exc:
        raise VehicleFileError(ctx, key[0], f"its eigenvalues cannot be computed ({exc})") from None
    if low < -1e-9 * scale:
        raise VehicleFileError(ctx, key[0], f"must dissipate energy (its symmetric part positive semi-definite); "
                               f"smallest eigenvalue {low:g}: this damping injects energy")  # fmt: skip
    if np.any(d_quad != np.diag(np.diag(d_quad))):
        rng = np.random.default_rng(0)
        nu = np.vstack([np.eye(6), rng.normal(size=(4096, 6))])
        pairs = [np.eye(6)[i] + s * np.eye(6)[j] for i in range(6) for j in range(i + 1, 6) for s in (1.0, -1.0)]
        nu = np.vstack([nu, pairs])
        power = np.einsum("ni,ij,nj->n", nu, d_quad, np.abs(nu) * nu)
        if np.min(power) < -1e-9 * np.max(np.abs(d_quad)) * np.max(np.abs(nu)) ** 3:
            raise VehicleFileError(ctx, key[1], "must dissipate energy: nu . d_quad(nu) < 0 for some velocity "
                                   f"{np.round(nu[int(np.argmin(power))], 3).tolist()} (this damping injects energy)")


# ---------------------------------------------------------------------------------------------------
# parsing


def _parse(data: dict, ctx: str) -> _Spec:
    _mapping(ctx, "", data, _TOP_REQUIRED, _TOP_OPTIONAL)
    name = _string(ctx, "name", data["name"])
    if "description" in data and not isinstance(data["description"], str):
        raise VehicleFileError(ctx, "description", f"must be a string, got {_kind(data['description'])}")
    density = _number(ctx, "water_density", data.get("water_density", WATER_DENSITY), low=0.0, low_open=True,
                      what=" (kg/m^3)")  # fmt: skip
    gravity = _number(ctx, "gravity", data.get("gravity", GRAVITY), low=0.0, low_open=True, what=" (m/s^2)")
    mass = _number(ctx, "mass", data["mass"], low=0.0, low_open=True, what=" (kg)")
    inertia = _square(ctx, "inertia", data["inertia"], 3)
    _check_spd(ctx, "inertia", inertia, "the inertia tensor")
    r_g = _vector(ctx, "center_of_gravity", data["center_of_gravity"], 3)
    r_b = _vector(ctx, "center_of_buoyancy", data["center_of_buoyancy"], 3)

    if "volume" in data and "buoyancy" in data:
        raise VehicleFileError(ctx, "buoyancy", "give only one of volume (m^3) and buoyancy (N), not both")
    if "volume" in data:
        volume = _number(ctx, "volume", data["volume"], low=0.0, low_open=True, what=" (m^3)")
    elif "buoyancy" in data:
        volume = _number(ctx, "buoyancy", data["buoyancy"], low=0.0, low_open=True, what=" (N)") / (density * gravity)
    else:
        raise VehicleFileError(ctx, "volume", "missing; give volume (m^3) or buoyancy (N)")

    added = _square(ctx, "added_mass", data["added_mass"], 6)
    d_lin = _square(ctx, "linear_damping", data["linear_damping"], 6)
    d_quad = _square(ctx, "quadratic_damping", data["quadratic_damping"], 6)
    for key, d in (("linear_damping", d_lin), ("quadratic_damping", d_quad)):
        neg = np.flatnonzero(np.diag(d) < 0.0)
        if neg.size:
            i = int(neg[0])
            raise VehicleFileError(
                ctx, key, f"diagonal entry {i} ({AXES[i]}) is {d[i, i]:g}; damping must be >= 0 (positive = "
                "dissipation; files that store Fossen's negative derivatives need the sign flipped)",
            )  # fmt: skip
    _check_dissipative(ctx, ("linear_damping", "quadratic_damping"), d_lin, d_quad)
    m_rb = np.block([[mass * np.eye(3), -mass * _skew(r_g)], [mass * _skew(r_g), inertia]])
    _check_spd(ctx, "added_mass", m_rb + added, "the total mass matrix M_RB + M_A")
    # the controller variant may reduce the matrices to their diagonals: that model must be physical too
    m_diag = np.block([[mass * np.eye(3), -mass * _skew(r_g)], [mass * _skew(r_g), np.diag(np.diag(inertia))]])
    _check_spd(ctx, "added_mass", m_diag + np.diag(np.diag(added)),
               "the total mass matrix with diagonal inertia and added mass (the controller_model.diagonal model)")

    thrusters = _parse_thrusters(ctx, data["thrusters"])
    spheres = _parse_spheres(ctx, data["collision_spheres"])
    h = _mapping(ctx, "hull", data["hull"], ("size", "center"))
    size = _vector(ctx, "hull.size", h["size"], 3)
    for i, s in enumerate(size):
        if not 0 < s <= MAX_BODY_SIZE:
            raise VehicleFileError(ctx, f"hull.size[{i}]", f"must lie in (0, {MAX_BODY_SIZE:g}] (m), got {s:g}")
    hull = Hull(size=size, center=_vector(ctx, "hull.center", h["center"], 3))

    unactuated = _parse_axes(ctx, data.get("unactuated_axes", []))
    _check_allocation(ctx, thrusters, unactuated)
    action_limits = _parse_action_limits(ctx, data.get("action_limits"), thrusters, unactuated)

    variants = _parse_variants(ctx, data.get("buoyancy_variants", {}), mass, volume, density, gravity)
    default = data.get("default_buoyancy")
    if default is not None:
        default = _string(ctx, "default_buoyancy", default)
        if default not in variants:
            allowed = ", ".join(variants) if variants else "none: the file defines no buoyancy_variants"
            raise VehicleFileError(ctx, "default_buoyancy", f"unknown buoyancy variant {default!r}; allowed: {allowed}")
    cm = _mapping(ctx, "controller_model", data.get("controller_model", {}), (), _CONTROLLER_KEYS)
    diagonal = _bool(ctx, "controller_model.diagonal", cm.get("diagonal", False))
    neutral = _bool(ctx, "controller_model.neutral", cm.get("neutral", False))
    tuning = _mapping(ctx, "mppi", data.get("mppi", {}), (), _MPPI_KEYS)
    noise = None
    if "noise_std" in tuning:
        raw = tuning["noise_std"]
        noise = (np.full(6, _number(ctx, "mppi.noise_std", raw, low=0.0, low_open=True)) if not isinstance(raw, list)
                 else _vector(ctx, "mppi.noise_std", raw, 6))  # fmt: skip
        if np.any(noise <= 0.0) or np.any(noise > 2.0):
            raise VehicleFileError(ctx, "mppi.noise_std", f"must lie in (0, 2] (fraction of the action limits), got {noise.tolist()}")
    ardusub = _parse_ardusub(ctx, data["ardusub"], thrusters) if "ardusub" in data else None
    limit_sets = _parse_limit_sets(ctx, data.get("thruster_limits", {}), thrusters, unactuated,
                                   data.get("action_limits"))  # fmt: skip
    return _Spec(
        name=name, mass=mass, inertia=inertia, r_g=r_g, r_b=r_b, volume=volume, added_mass=added,
        damping_linear=d_lin, damping_quadratic=d_quad, thrusters=thrusters, spheres=spheres, hull=hull,
        density=density, gravity=gravity, action_limits=action_limits, unactuated=unactuated,
        variants=variants, default_buoyancy=default, diagonal=diagonal, neutral=neutral, noise_std=noise,
        ardusub=ardusub, limit_sets=limit_sets, action_limits_given=data.get("action_limits") is not None,
    )  # fmt: skip


def _parse_limit_sets(ctx: str, value, thrusters: Thrusters, unactuated: tuple[str, ...],
                      action_limits) -> dict[str, tuple[np.ndarray, np.ndarray]]:  # fmt: skip
    """The ``thruster_limits`` section: named sets {name: {max_thrust, min_thrust}} that
    :func:`load` puts in place of the thruster entries' limits (each one number for every thruster or
    one per thruster); each set is checked as the entries are, and so are the action limits derived
    from it."""
    sets = _mapping(ctx, "thruster_limits", value, (), tuple(value) if isinstance(value, dict) else ())
    n = thrusters.count
    out = {}
    for name, item in sets.items():
        key = f"thruster_limits.{name}"
        _string(ctx, key, name)
        item = _mapping(ctx, key, item, _LIMIT_KEYS)
        cols = []
        for k in _LIMIT_KEYS:
            raw = item[k]
            vals = (_vector(ctx, f"{key}.{k}", raw, n) if isinstance(raw, list)
                    else np.full(n, _number(ctx, f"{key}.{k}", raw, what=" (N)")))  # fmt: skip
            cols.append(vals)
        hi, lo = cols
        for i in range(n):
            if not 0.0 < hi[i] <= MAX_THRUST:
                raise VehicleFileError(ctx, f"{key}.max_thrust", f"must lie in (0, {MAX_THRUST:g}] (N), got {hi[i]:g} "
                                       f"for thruster {i}")  # fmt: skip
            if not -MAX_THRUST <= lo[i] <= 0.0:
                raise VehicleFileError(ctx, f"{key}.min_thrust", f"must lie in [-{MAX_THRUST:g}, 0] (N; negative = "
                                       f"reverse thrust), got {lo[i]:g} for thruster {i}")  # fmt: skip
        thr = dataclasses.replace(thrusters, max_thrust=hi, min_thrust=lo)
        _parse_action_limits(f"{ctx} (thruster_limits {name})", action_limits, thr, unactuated)
        out[name] = (hi, lo)
    return out


def _parse_ardusub(ctx: str, value, thrusters: Thrusters) -> dict:
    """The ``ardusub`` section: what ArduSub does with a MANUAL_CONTROL (docs/ardusub.md)."""
    a = _mapping(ctx, "ardusub", value, (), _ARDUSUB_KEYS)
    out = {}
    frame = _string(ctx, "ardusub.frame", a.get("frame", "vectored_6dof"))
    if frame not in ARDUSUB_FRAMES:
        raise VehicleFileError(ctx, "ardusub.frame", f"unknown frame {frame!r}; allowed: {', '.join(ARDUSUB_FRAMES)}")
    if thrusters.count != ARDUSUB_FRAMES[frame]:
        raise VehicleFileError(ctx, "ardusub.frame", f"{frame} has {ARDUSUB_FRAMES[frame]} motors; the file has "
                               f"{thrusters.count} thrusters")  # fmt: skip
    out["frame"] = frame
    for key, low, high in (("pilot_gain", 0.1, 1.0), ("throttle_gain", 0.01, 10.0), ("yaw_scale", 0.01, 10.0)):
        if key in a:
            out[key] = _number(ctx, f"ardusub.{key}", a[key], low=low, high=high)
    if "motor_direction" in a:
        d = _vector(ctx, "ardusub.motor_direction", a["motor_direction"], thrusters.count)
        if not np.all(np.abs(d) == 1.0):
            raise VehicleFileError(ctx, "ardusub.motor_direction", f"each must be 1 or -1, got {d.tolist()}")
        out["motor_direction"] = tuple(d.tolist())
    if "thrust_to_pwm" in a:
        raw = a["thrust_to_pwm"]
        if not isinstance(raw, list) or not 2 <= len(raw) <= 8:
            raise VehicleFileError(ctx, "ardusub.thrust_to_pwm", "must be a list of 2 to 8 polynomial coefficients "
                                   "(c0 + c1 F + ...: thrust in N -> PWM in us)")  # fmt: skip
        out["thrust_to_pwm"] = tuple(_vector(ctx, "ardusub.thrust_to_pwm", raw, len(raw)).tolist())
    if "thrust_range" in a:
        lo, hi = _vector(ctx, "ardusub.thrust_range", a["thrust_range"], 2)
        if not -MAX_THRUST <= lo < 0.0 < hi <= MAX_THRUST:
            raise VehicleFileError(ctx, "ardusub.thrust_range", f"must be [low < 0, high > 0] (N), got {[lo, hi]}")
        out["thrust_range"] = (float(lo), float(hi))
    return out


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _parse_thrusters(ctx: str, value) -> Thrusters:
    items = _list(ctx, "thrusters", value, 1, MAX_THRUSTERS, "thrusters")
    cols = {k: [] for k in _THRUSTER_KEYS}
    for i, item in enumerate(items):
        key = f"thrusters[{i}]"
        t = _mapping(ctx, key, item, _THRUSTER_KEYS)
        cols["position"].append(_vector(ctx, f"{key}.position", t["position"], 3))
        d = _vector(ctx, f"{key}.direction", t["direction"], 3)
        big = float(np.max(np.abs(d)))
        norm = big * float(np.linalg.norm(d / big)) if big > 0.0 else 0.0  # no overflow at 1e300
        lo, hi = DIRECTION_LENGTH
        if not lo <= norm <= hi:
            raise VehicleFileError(ctx, f"{key}.direction", f"must have a length in [{lo:g}, {hi:g}] (a unit vector, "
                                   f"normalised), got {norm:g} for {d.tolist()}")  # fmt: skip
        if abs(norm - 1.0) > DIRECTION_WARN:
            warnings.warn(f"{ctx}: {key}.direction {d.tolist()} has length {norm:g}, more than "
                          f"{DIRECTION_WARN:.0%} off 1; normalised", stacklevel=4)  # fmt: skip
        cols["direction"].append(d if abs(norm - 1.0) <= _UNIT_TOL else d / norm)
        hi = _number(ctx, f"{key}.max_thrust", t["max_thrust"], high=MAX_THRUST, what=" (N)")
        lo = _number(ctx, f"{key}.min_thrust", t["min_thrust"], low=-MAX_THRUST, what=" (N)")
        if lo > hi:
            raise VehicleFileError(ctx, f"{key}.min_thrust", f"min_thrust {lo:g} N is greater than max_thrust {hi:g} N")
        if hi <= 0.0:
            raise VehicleFileError(ctx, f"{key}.max_thrust", f"must be > 0 (N), got {hi:g}")
        if lo > 0.0:
            raise VehicleFileError(ctx, f"{key}.min_thrust", f"must be <= 0 (N; negative = reverse thrust), got {lo:g}")
        cols["max_thrust"].append(hi)
        cols["min_thrust"].append(lo)
        cols["time_constant"].append(
            _number(ctx, f"{key}.time_constant", t["time_constant"], low=0.0, what=" (s; 0 = no lag)")
        )
    return Thrusters(
        positions=np.array(cols["position"]), directions=np.array(cols["direction"]),
        max_thrust=np.array(cols["max_thrust"]), min_thrust=np.array(cols["min_thrust"]),
        time_constant=np.array(cols["time_constant"]),
    )  # fmt: skip


def _parse_spheres(ctx: str, value) -> tuple[CollisionSphere, ...]:
    items = _list(ctx, "collision_spheres", value, 1, MAX_COLLISION_SPHERES, "collision spheres")
    out = []
    for i, item in enumerate(items):
        key = f"collision_spheres[{i}]"
        s = _mapping(ctx, key, item, ("center", "radius"))
        center = _vector(ctx, f"{key}.center", s["center"], 3)
        if np.any(np.abs(center) > MAX_BODY_SIZE):
            raise VehicleFileError(ctx, f"{key}.center", f"must lie within +-{MAX_BODY_SIZE:g} m of the origin, "
                                   f"got {center.tolist()}")  # fmt: skip
        radius = _number(ctx, f"{key}.radius", s["radius"], low=0.0, high=MAX_BODY_SIZE, low_open=True, what=" (m)")
        out.append(CollisionSphere(center=center, radius=radius))
    return tuple(out)


def _parse_axes(ctx: str, value) -> tuple[str, ...]:
    items = _list(ctx, "unactuated_axes", value, 0, 5, "axis names")
    for i, a in enumerate(items):
        if a not in AXES:
            raise VehicleFileError(ctx, f"unactuated_axes[{i}]", f"must be one of {', '.join(AXES)}; got {_kind(a)}")
        if a in items[:i]:
            raise VehicleFileError(ctx, f"unactuated_axes[{i}]", f"{a!r} is listed twice")
    return tuple(a for a in AXES if a in items)


def _check_allocation(ctx: str, thr: Thrusters, unactuated: tuple[str, ...]) -> None:
    rank = thr.rank
    missing = [a for a in AXES if a not in thr.pure_axes()]
    want = 6 - len(unactuated)
    if rank != want or any(a not in unactuated for a in missing):
        if not unactuated:
            problem = f"the allocation matrix has rank {rank} < 6"
        elif rank != want:
            problem = (f"the allocation matrix has rank {rank}, but unactuated_axes lists {len(unactuated)} axes "
                       f"({', '.join(unactuated)}) so it must be {want}")  # fmt: skip
        else:
            problem = f"unactuated_axes ({', '.join(unactuated)}) does not match the thrusters"
        if missing:
            problem += f"; the thrusters cannot produce a pure wrench on {', '.join(missing)}"
            if not unactuated:
                problem += ": list those axes in unactuated_axes or fix the thruster geometry"
        raise VehicleFileError(ctx, "unactuated_axes" if unactuated else "thrusters", problem)


def _parse_action_limits(ctx: str, value, thr: Thrusters, unactuated: tuple[str, ...]) -> np.ndarray:
    if value is None:
        limits = thr.capacity()
        for a, ax in enumerate(AXES):
            if ax not in unactuated and limits[a] <= 0.0:
                raise VehicleFileError(
                    ctx, "action_limits", f"not given, and the thrusters' capacity on {ax} is 0 (a thruster that "
                    "cannot reverse blocks a pure wrench in one sign); give action_limits",
                )  # fmt: skip
            if ax not in unactuated and not MIN_ACTION_LIMIT <= limits[a] <= MAX_THRUST:
                raise VehicleFileError(
                    ctx, "action_limits", f"not given, and the thrusters' capacity on {ax} ({limits[a]:g}) is outside "
                    f"[{MIN_ACTION_LIMIT:g}, {MAX_THRUST:g}] (N, N m); check the thrusters or give action_limits",
                )  # fmt: skip
        return limits
    limits = _vector(ctx, "action_limits", value, 6)
    for a, ax in enumerate(AXES):
        key = f"action_limits[{a}]"
        if ax in unactuated:
            if limits[a] != 0.0:
                raise VehicleFileError(ctx, key, f"must be 0 on the unactuated axis {ax}, got {limits[a]:g}")
        elif not MIN_ACTION_LIMIT <= limits[a] <= MAX_THRUST:
            raise VehicleFileError(ctx, key, f"must lie in [{MIN_ACTION_LIMIT:g}, {MAX_THRUST:g}] ({ax}: N or N m), "
                                   f"got {limits[a]:g}")  # fmt: skip
    return limits


def _parse_variants(ctx: str, value, mass: float, volume: float, rho: float, g: float) -> dict[str, _Variant]:
    vs = _mapping(ctx, "buoyancy_variants", value, (), tuple(value) if isinstance(value, dict) else ())
    out = {}
    for name, v in vs.items():
        key = f"buoyancy_variants.{name}"
        _string(ctx, key, name)
        v = _mapping(ctx, key, v, (), _VARIANT_KEYS)
        var = _Variant(
            neutral=_bool(ctx, f"{key}.neutral", v.get("neutral", False)),
            payload_kg=_number(ctx, f"{key}.payload_kg", v.get("payload_kg", 0.0), what=" (kg)"),
            extra_buoyancy_n=_number(ctx, f"{key}.extra_buoyancy_n", v.get("extra_buoyancy_n", 0.0), what=" (N)"),
        )
        m, vol = _apply_variant(var, mass, volume, rho, g)
        if m <= 0.0:
            raise VehicleFileError(ctx, f"{key}.payload_kg", f"makes the mass {m:g} kg; it must stay > 0")
        if vol <= 0.0:
            raise VehicleFileError(ctx, f"{key}.extra_buoyancy_n", f"makes the volume {vol:g} m^3; it must stay > 0")
        out[name] = var
    return out


def _apply_variant(v: _Variant, mass: float, volume: float, rho: float, g: float) -> tuple[float, float]:
    if v.neutral:
        volume = mass / rho
    return mass + v.payload_kg, _add_buoyancy(volume, v.extra_buoyancy_n, rho, g)


def _add_buoyancy(volume: float, extra_n: float, rho: float, g: float) -> float:
    """The volume whose buoyancy is that of ``volume`` plus ``extra_n`` newtons."""
    if extra_n == 0.0:
        return volume
    rg = rho * g
    return (rg * volume + extra_n) / rg


# ---------------------------------------------------------------------------------------------------
# public API


def builtin_vehicles() -> tuple[str, ...]:
    """Names of the built-in vehicles (``"bluerov2_heavy"`` is also accepted for ``"bluerov2-heavy"``)."""
    return tuple(_BUILTIN_FILES)


def is_builtin(name) -> bool:
    """Whether ``name`` is a built-in vehicle's name or alias (``"bluerov2_heavy"``), not a file."""
    return isinstance(name, str) and _ALIASES.get(name, name) in _BUILTIN_FILES


MAX_SCALE = 100.0  # damping_scale / added_mass_scale factors lie in [1 / MAX_SCALE, MAX_SCALE]


def _scales(ctx: str, key: str, value) -> np.ndarray | None:
    """A modifier's per-axis factors: None (no change), one number for all six axes or six numbers, each
    finite and in [1 / MAX_SCALE, MAX_SCALE]."""
    if value is None:
        return None
    what = f"a number or 6 numbers (one per axis: {', '.join(AXES)})"
    if isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)):
        return np.full(6, _number(ctx, key, value, low=1.0 / MAX_SCALE, high=MAX_SCALE, what=" (a factor)"))
    if isinstance(value, (str, bytes, dict, bool, np.bool_)) or not hasattr(value, "__len__"):
        raise VehicleFileError(ctx, key, f"must be {what}, got {_kind(value)}")
    items = list(value)
    if len(items) != 6:
        raise VehicleFileError(ctx, key, f"must be {what}, got {len(items)} values")
    return np.array([_number(ctx, f"{key}[{i}]", x, low=1.0 / MAX_SCALE, high=MAX_SCALE, what=" (a factor)")
                     for i, x in enumerate(items)])  # fmt: skip


def _scaled(a: np.ndarray, s: np.ndarray | None) -> np.ndarray:
    """S^1/2 A S^1/2 with S = diag(s): the diagonal entry i times s_i, an off-diagonal ij times
    sqrt(s_i s_j), so that a symmetric (positive definite) matrix stays so."""
    if s is None:
        return a
    r = np.sqrt(s)
    out = a * np.outer(r, r)
    np.fill_diagonal(out, np.diag(a) * s)  # exactly s_i times the file's value
    return out


def load(source, *, variant: str = "plant", buoyancy: str | None = None, payload_kg: float = 0.0,
         extra_buoyancy_n: float = 0.0, damping_scale=None, linear_damping_scale=None, quadratic_damping_scale=None,
         added_mass_scale=None, thruster_limits: str | None = None) -> Vehicle:  # fmt: skip
    """Load a vehicle from a built-in name or a YAML vehicle file.

    Args:
        source: a built-in name (see :func:`builtin_vehicles`) or a path to a ``.yaml`` file.
        variant: ``"plant"``: the vehicle as written; ``"controller"``: the prediction model the file's
            ``controller_model`` section describes (``diagonal``: added mass, inertia and damping reduced
            to their diagonals; ``neutral``: the volume is set so buoyancy equals weight, after all
            modifiers). Both variants take the same buoyancy arguments; callers decide what to pass.
        buoyancy: name of one of the file's ``buoyancy_variants`` (default: the file's
            ``default_buoyancy``, else none: the file as written). A variant with ``neutral: true`` first sets the volume so
            buoyancy equals weight, then adds its ``payload_kg`` and ``extra_buoyancy_n``.
        payload_kg: mass (kg) added at the CoG on top of the variant, volume unchanged, so the net
            buoyancy drops by payload_kg * g. May be negative as long as the mass stays > 0.
        extra_buoyancy_n: buoyancy (N) added on top (the volume grows by extra / (rho g)).
        damping_scale: factors on the file's damping, linear and quadratic: one number for every axis or
            six (x, y, z, roll, pitch, yaw), each in [0.01, 100]; None for none. Diagonal entry i is
            multiplied by s_i, an off-diagonal entry ij by sqrt(s_i s_j) (``S^1/2 D S^1/2``, which keeps
            a symmetric positive definite matrix so). A model-mismatch study scales the plant's and
            leaves the controller's as written.
        linear_damping_scale, quadratic_damping_scale: the same for the linear or the quadratic
            damping alone, on top of ``damping_scale``.
        added_mass_scale: the same for the added mass M_A (one number or six, in [0.01, 100]);
            M_RB + M_A must stay positive definite.
        thruster_limits: name of one of the file's ``thruster_limits`` sets, whose ``max_thrust`` and
            ``min_thrust`` replace every thruster entry's (and, where the file gives no
            ``action_limits``, the action limits derived from them); None: the entries as written. The
            BlueROV2 Heavy's are ``"paper"`` (the default: +-30 N, the thrust von Benzon et al. 2022
            identified its damping with) and ``"t200-16v"`` (Blue Robotics' T200 at 16 V, +51.5 / -39.9 N).

    Returns:
        The :class:`Vehicle`; its ``buoyancy`` label is the variant name, or ``"custom"`` when no variant
        applies or ``payload_kg``/``extra_buoyancy_n`` are non-zero. Its ``source`` ends with
        `` (damping x ..., added mass x ...)`` when a scale modifier applies, and its
        ``thruster_limits`` the set's name (None: as written).

    Raises:
        VehicleFileError: (a ValueError) naming the file, the key path and the problem.
    """
    path, label = _resolve(source)
    ctx = str(path)
    if variant not in VARIANTS:
        raise VehicleFileError(ctx, "variant", f"must be one of {', '.join(VARIANTS)}; got {variant!r}")
    spec = _parse(_read(path), ctx)
    payload = _number(ctx, "payload_kg", payload_kg, what=" (kg)")
    extra = _number(ctx, "extra_buoyancy_n", extra_buoyancy_n, what=" (N)")
    name = buoyancy if buoyancy is not None else spec.default_buoyancy
    if name is not None and name not in spec.variants:
        allowed = ", ".join(spec.variants) if spec.variants else "none: the file defines no buoyancy_variants"
        raise VehicleFileError(ctx, "buoyancy", f"unknown buoyancy variant {name!r}; allowed: {allowed}")
    mass, volume = spec.mass, spec.volume
    if name is not None:
        mass, volume = _apply_variant(spec.variants[name], mass, volume, spec.density, spec.gravity)
    mass += payload
    if mass <= 0.0:
        raise VehicleFileError(ctx, "payload_kg", f"{payload:g} kg makes the mass {mass:g} kg; it must stay > 0")
    volume = _add_buoyancy(volume, extra, spec.density, spec.gravity)
    if volume <= 0.0:
        raise VehicleFileError(ctx, "extra_buoyancy_n",
                               f"{extra:g} N makes the volume {volume:g} m^3; it must stay > 0")
    tag = name if name is not None and payload == 0.0 and extra == 0.0 else "custom"

    inertia, added, d_lin, d_quad = spec.inertia, spec.added_mass, spec.damping_linear, spec.damping_quadratic
    both = _scales(ctx, "damping_scale", damping_scale)
    lin = _scales(ctx, "linear_damping_scale", linear_damping_scale)
    quad = _scales(ctx, "quadratic_damping_scale", quadratic_damping_scale)
    mass_scale = _scales(ctx, "added_mass_scale", added_mass_scale)
    combine = lambda a, b: a if b is None else b if a is None else a * b  # noqa: E731
    lin, quad = combine(both, lin), combine(both, quad)
    d_lin, d_quad, added = _scaled(d_lin, lin), _scaled(d_quad, quad), _scaled(added, mass_scale)
    if mass_scale is not None:
        m_rb = np.block([[mass * np.eye(3), -mass * _skew(spec.r_g)], [mass * _skew(spec.r_g), inertia]])
        _check_spd(ctx, "added_mass_scale", m_rb + added, "the total mass matrix M_RB + M_A with the scaled added mass")
    if lin is not None and quad is not None and np.array_equal(lin, quad):
        modifiers = [f"damping x {_fmt_scale(lin)}"]
    else:
        modifiers = [f"{what} x {_fmt_scale(s)}" for what, s in (("linear damping", lin), ("quadratic damping", quad))
                     if s is not None]  # fmt: skip
    if mass_scale is not None:
        modifiers.append(f"added mass x {_fmt_scale(mass_scale)}")
    thr, limits = spec.thrusters, spec.action_limits
    if thruster_limits is not None:
        if not isinstance(thruster_limits, str) or thruster_limits not in spec.limit_sets:
            allowed = ", ".join(spec.limit_sets) if spec.limit_sets else "none: the file defines no thruster_limits"
            raise VehicleFileError(ctx, "thruster_limits", f"unknown thruster limit set {thruster_limits!r}; allowed: {allowed}")
        hi, lo = spec.limit_sets[thruster_limits]
        thr = dataclasses.replace(thr, max_thrust=hi, min_thrust=lo)
        if not spec.action_limits_given:
            limits = _parse_action_limits(ctx, None, thr, spec.unactuated)
        modifiers.append(f"thruster limits {thruster_limits}")
    if modifiers:
        label = f"{label} ({', '.join(modifiers)})"
    if variant == "controller":
        if spec.diagonal:
            inertia, added, d_lin, d_quad = (np.diag(np.diag(a)) for a in (inertia, added, d_lin, d_quad))
        if spec.neutral:
            volume = mass / spec.density
    return Vehicle(
        name=spec.name, variant=variant, buoyancy=tag, mass=mass, inertia=inertia, added_mass=added,
        damping_linear=d_lin, damping_quadratic=d_quad, volume=volume, r_g=spec.r_g, r_b=spec.r_b,
        thrusters=thr, action_limits=limits, collision_spheres=spec.spheres,
        hull=spec.hull, unactuated_axes=spec.unactuated,
        buoyancy_variants={k: dataclasses.asdict(v) for k, v in spec.variants.items()},
        density=spec.density, gravity=spec.gravity, source=label, noise_std=spec.noise_std,
        ardusub=spec.ardusub, thruster_limits=thruster_limits, thruster_limit_sets=tuple(spec.limit_sets),
    )  # fmt: skip


def _fmt_scale(s: np.ndarray) -> str:
    return f"{s[0]:g}" if np.all(s == s[0]) else "(" + ", ".join(f"{v:g}" for v in s) + ")"


BUOYANCIES = ("neutral", "negative", "positive", "stock")  # the RexROV2 file's buoyancy variants


def rexrov2(variant: str = "plant", buoyancy: str = "neutral") -> Vehicle:
    """The RexROV2 ROV (built-in ``rexrov2.yaml``).

    Args:
        variant: ``"plant"``: full added-mass matrix (UUV Simulator's, converted from FRD to FLU with
            T = diag(1,-1,-1,1,-1,-1)) and full inertia tensor; ``"controller"``: diagonal added mass,
            inertia and damping, as the paper's MPPI model.
        buoyancy: ``"neutral"`` (V = m / rho), ``"negative"`` (+100 kg at the CoG, neutral V, net -981 N),
            ``"positive"`` (net +250 N), ``"stock"`` (V = 1.83826 m^3, net +263.5 N).
    """
    return load("rexrov2", variant=variant, buoyancy=buoyancy)
