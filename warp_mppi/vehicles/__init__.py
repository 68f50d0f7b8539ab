"""Vehicles: the :class:`Vehicle` type, YAML vehicle files and the built-in RexROV2 and BlueROV2 Heavy.

The bottom layer of warp_mppi: NumPy, PyYAML and the standard library only. The file format is in
``docs/vehicles.md``.

    >>> from warp_mppi.vehicles import load
    >>> plant = load("bluerov2-heavy", buoyancy="negative")
    >>> model = load("bluerov2-heavy", variant="controller")
"""

from .core import (
    ALLOCATIONS,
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
    skew,
)
from .loader import BUOYANCIES, DATA_DIR, VehicleFileError, builtin_vehicles, is_builtin, load, rexrov2

__all__ = [
    "ALLOCATIONS",
    "AXES",
    "BUOYANCIES",
    "DATA_DIR",
    "GRAVITY",
    "MAX_COLLISION_SPHERES",
    "MAX_THRUSTERS",
    "VARIANTS",
    "WATER_DENSITY",
    "CollisionSphere",
    "Hull",
    "Thrusters",
    "Vehicle",
    "VehicleFileError",
    "builtin_vehicles",
    "is_builtin",
    "load",
    "rexrov2",
    "skew",
]
