"""The one place where the ROS 2 nodes import the warp_mppi library (no rclpy here): a rename in the
library touches this file only.
"""

from __future__ import annotations

import pathlib

import numpy as np

from warp_mppi import checks, files
from warp_mppi.control import MPPIConfig, MPPIController
from warp_mppi.control.mppi import PRESETS
from warp_mppi.experiments import get_scenario
from warp_mppi.obstacles import Cylinder, Sphere
from warp_mppi.reference import Path as ReferencePath
from warp_mppi.sim import PhysicsError, Simulator
from warp_mppi.state import make_goal
from warp_mppi.structures import MeshObstacle, grid_cell_for, grid_padding_for
from warp_mppi.terrain import load_seafloor
from warp_mppi.vehicles import load as _load

__all__ = [
    "Cylinder",
    "MPPIConfig",
    "MAX_WRENCH",
    "MPPIController",
    "PhysicsError",
    "ReferencePath",
    "Simulator",
    "Sphere",
    "disturbance_of",
    "model_correction_of",
    "current_estimate_of",
    "get_scenario",
    "MeshObstacle",
    "load_obstacles",
    "load_seafloor",
    "load_vehicle",
    "make_config",
    "make_goal",
    "preset_names",
    "state_range_error",
]  # fmt: skip


def state_range_error(x: np.ndarray) -> str | None:
    """What is outside the library's physical ranges in a finite state (13,) (positions, speeds,
    rates), or None."""
    return checks.state_range_error(np.asarray(x, dtype=np.float64).reshape(1, 13))


MAX_POSITION = checks.MAX_POSITION
MAX_WRENCH = checks.MAX_WRENCH


def load_vehicle(name: str, variant: str, buoyancy: str | None = None, *, payload_kg: float = 0.0,
                 extra_buoyancy_n: float = 0.0):  # fmt: skip
    """A vehicle by name or parameter file, ``variant`` "plant" or "controller"."""
    return _load(name, variant=variant, buoyancy=buoyancy, payload_kg=payload_kg, extra_buoyancy_n=extra_buoyancy_n)


def preset_names() -> tuple[str, ...]:
    """The MPPIConfig preset names."""
    return tuple(PRESETS)


def make_config(preset: str, **changes) -> MPPIConfig:
    """An MPPIConfig from a preset name with some fields changed (validated by MPPIConfig). The changes
    are applied at construction, so settings derived from others (the "auto" smoothing window from
    the horizon) follow them."""
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {', '.join(PRESETS)}; got {preset!r}")
    return MPPIConfig.preset(preset, **changes)


def model_correction_of(controller) -> np.ndarray:
    """The controller's damping correction (12,): linear then quadratic diagonal, x ... yaw (the same
    numbers in FLU and FRD: diagonal coefficients), NaN where it has none."""
    c = getattr(controller, "model_correction", None)
    if c is None:
        return np.full(12, np.nan)
    try:
        return np.asarray(c, dtype=np.float64).reshape(12)
    except (TypeError, ValueError):
        return np.full(12, np.nan)


def current_estimate_of(controller) -> np.ndarray:
    """The controller's estimated current (2,): world x, y (m/s), NaN where it has none."""
    c = getattr(controller, "current_estimate", None)
    if c is None:
        return np.full(2, np.nan)
    try:
        return np.asarray(c, dtype=np.float64).reshape(3)[:2]
    except (TypeError, ValueError):
        return np.full(2, np.nan)


def disturbance_of(controller) -> np.ndarray:
    """The controller's disturbance estimate (6,) (world force N, body moment N m), NaN where it has none."""
    d = getattr(controller, "disturbance", None)
    if d is None:
        return np.full(6, np.nan)
    try:
        a = np.asarray(d, dtype=np.float64).reshape(6)
    except (TypeError, ValueError):
        return np.full(6, np.nan)
    return a


MAX_OBSTACLES = 4096  # entries of an obstacles file (MPPIConfig.max_obstacles is at most this)


def _obstacle(entry, where: str, base: pathlib.Path, vehicle):
    if isinstance(entry, dict) and entry.get("type") == "mesh":
        if vehicle is None:
            raise ValueError(f"{where}: a mesh obstacle needs the vehicle (its grid's cell and padding)")
        return MeshObstacle.from_dict(entry, where, base, cell=grid_cell_for(vehicle), padding=grid_padding_for(vehicle))
    if not isinstance(entry, dict) or entry.get("type") not in ("cylinder", "sphere"):
        raise ValueError(f"{where} must be a mapping with type 'cylinder', 'sphere' or 'mesh', got {entry!r}")
    keys = {"cylinder": {"type", "p1", "p2", "radius"}, "sphere": {"type", "center", "radius"}}[entry["type"]]
    if set(entry) != keys:
        raise ValueError(f"{where} ({entry['type']}) needs exactly the keys {sorted(keys)}, got {sorted(entry)}")
    for key in sorted(keys - {"type"}):
        value = entry[key]
        items = value if isinstance(value, list) else [value]
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in items):
            raise ValueError(f"{where}.{key} must be {'a list of 3 numbers' if key != 'radius' else 'a number'} "
                             f"(m), got {value!r}")  # fmt: skip
        if any(abs(v) > MAX_POSITION for v in items):
            raise ValueError(f"{where}.{key} must lie within +-{MAX_POSITION:g} m, got {value!r}")
    try:
        if entry["type"] == "cylinder":
            return Cylinder(entry["p1"], entry["p2"], entry["radius"])
        return Sphere(entry["center"], entry["radius"])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None


def load_obstacles(path, vehicle=None) -> tuple:
    """Obstacles from a JSON or YAML file: a list of ``{type: cylinder, p1, p2, radius}`` /
    ``{type: sphere, center, radius}`` / ``{type: mesh, file, position, yaw, scale, grid}`` entries
    (a mesh's files relative to this file's folder, its distance grid baked for ``vehicle``'s
    collision spheres unless a saved ``grid`` is named), or a mapping (a scenario file) with such a list under
    ``obstacles``. The limits of scenario files apply (a regular file of at most 16 MiB, nesting and
    YAML aliases bounded, no duplicate keys, at most :data:`MAX_OBSTACLES` entries), and coordinates
    are numbers within +-1e5 m (never strings or booleans). Errors name the file and the entry."""
    p = pathlib.Path(path)
    data = files.parse_data(files.read_input(p, "obstacles file"), p, "obstacles file",
                            yaml_format=p.suffix.lower() in (".yaml", ".yml"))  # fmt: skip
    if isinstance(data, dict):
        data = data.get("obstacles", [])
    if not isinstance(data, list):
        raise ValueError(f"obstacles file {p} must hold a list of obstacles or a mapping with 'obstacles'")
    if len(data) > MAX_OBSTACLES:
        raise ValueError(f"obstacles file {p} holds {len(data)} obstacles, more than {MAX_OBSTACLES}")
    return tuple(_obstacle(o, f"obstacles file {p}: obstacles[{i}]", p.parent, vehicle) for i, o in enumerate(data))
