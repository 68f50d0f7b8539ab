"""The one place where the ROS 2 nodes import the warp_mppi library (no rclpy here): a rename in the
library touches this file only.
"""

from __future__ import annotations

import json
import pathlib

import numpy as np
import yaml

from warp_mppi.control import MPPIConfig, MPPIController
from warp_mppi.control.mppi import PRESETS
from warp_mppi.experiments import get_scenario
from warp_mppi.obstacles import Cylinder, Sphere
from warp_mppi.reference import Path as ReferencePath
from warp_mppi.sim import Simulator
from warp_mppi.state import make_goal
from warp_mppi.vehicles import load as _load

__all__ = [
    "Cylinder",
    "MPPIConfig",
    "MPPIController",
    "ReferencePath",
    "Simulator",
    "Sphere",
    "disturbance_of",
    "get_scenario",
    "load_obstacles",
    "load_vehicle",
    "make_config",
    "make_goal",
    "preset_names",
]  # fmt: skip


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


def _obstacle(entry, where: str):
    if not isinstance(entry, dict) or entry.get("type") not in ("cylinder", "sphere"):
        raise ValueError(f"{where} must be a mapping with type 'cylinder' or 'sphere', got {entry!r}")
    keys = {"cylinder": {"type", "p1", "p2", "radius"}, "sphere": {"type", "center", "radius"}}[entry["type"]]
    if set(entry) != keys:
        raise ValueError(f"{where} ({entry['type']}) needs exactly the keys {sorted(keys)}, got {sorted(entry)}")
    try:
        if entry["type"] == "cylinder":
            return Cylinder(entry["p1"], entry["p2"], entry["radius"])
        return Sphere(entry["center"], entry["radius"])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None


def load_obstacles(path) -> tuple:
    """Obstacles from a JSON or YAML file: a list of ``{type: cylinder, p1, p2, radius}`` /
    ``{type: sphere, center, radius}`` entries, or a mapping (a scenario file) with such a list under
    ``obstacles``. Errors name the file and the entry."""
    p = pathlib.Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ValueError(f"obstacles file {p} cannot be read: {exc.strerror}") from None
    try:
        if p.suffix.lower() in (".yaml", ".yml"):
            data = yaml.safe_load(text)
        else:
            data = json.loads(text)
    except (ValueError, yaml.YAMLError) as exc:  # json.JSONDecodeError is a ValueError
        raise ValueError(f"obstacles file {p} cannot be parsed: {exc}") from None
    if isinstance(data, dict):
        data = data.get("obstacles", [])
    if not isinstance(data, list):
        raise ValueError(f"obstacles file {p} must hold a list of obstacles or a mapping with 'obstacles'")
    return tuple(_obstacle(o, f"{p}: obstacles[{i}]") for i, o in enumerate(data))
