"""Internal glue between NumPy-facing API and Warp: device resolution, input checks, struct packing."""

from __future__ import annotations

import numpy as np
import warp as wp

wp.config.log_level = wp.LOG_ERROR  # no banner or CUDA-driver notice on CPU-only machines
wp.config.enable_backward = False  # the controller needs no adjoints; halves compile time

from kernels import dynamics  # noqa: E402

INTEGRATORS = {"euler": dynamics.EULER, "rk2": dynamics.RK2, "rk4": dynamics.RK4}


def resolve_device(device) -> wp.Device:
    """A Warp device for ``device`` ("cpu", "cuda", "cuda:N" or a Warp device); ValueError if absent."""
    wp.init()
    if isinstance(device, wp.Device):
        return device
    if not isinstance(device, str):
        raise TypeError(f"device must be a string such as 'cpu' or 'cuda:0', got {type(device).__name__}")
    if device.startswith("cuda") and wp.get_cuda_device_count() == 0:
        raise ValueError(f"device {device!r} requested but no CUDA device is available; use device='cpu'")
    try:
        return wp.get_device(device)
    except (RuntimeError, ValueError) as exc:
        available = ", ".join(str(d) for d in wp.get_devices())
        raise ValueError(f"device {device!r} is not available (available: {available})") from exc


def integrator_id(integrator: str) -> int:
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}; got {integrator!r}")
    return int(INTEGRATORS[integrator])


def positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a number > 0, got {value!r}") from exc
    if not np.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def finite_array(name: str, value, width: int) -> np.ndarray:
    """``value`` as a float64 (N, width) array; a single row is accepted. Rejects NaN/inf."""
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be an array of numbers with shape (N, {width}) or ({width},)") from exc
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != width or a.shape[0] < 1:
        raise ValueError(f"{name} must have shape (N, {width}) or ({width},) with N >= 1, got {np.shape(value)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return a


def as_states(states, name: str = "states") -> np.ndarray:
    """Validated (N, 13) states with unit quaternions; zero quaternions are rejected."""
    x = finite_array(name, states, 13)
    norm = np.linalg.norm(x[:, 3:7], axis=1)
    if np.any(norm < 1e-9):
        raise ValueError(f"{name}: quaternion (columns 3:7, xyzw) must be non-zero")
    x[:, 3:7] /= norm[:, None]
    return x


def as_wrenches(wrenches, n: int, name: str = "wrenches") -> np.ndarray:
    w = finite_array(name, wrenches, 6)
    if w.shape[0] == 1 and n > 1:
        w = np.repeat(w, n, axis=0)
    if w.shape[0] != n:
        raise ValueError(f"{name} must have {n} rows to match the states, got {w.shape[0]}")
    return w


def vehicle_model(vehicle, current=None) -> dynamics.VehicleModel:
    """Pack a :class:`warp_mppi.vehicles.Vehicle` (and a world-frame current, m/s) into the Warp struct."""
    from .vehicles import Vehicle

    if not isinstance(vehicle, Vehicle):
        raise TypeError(f"vehicle must be a warp_mppi.vehicles.Vehicle, got {type(vehicle).__name__}")
    cur = np.zeros(3) if current is None else finite_array("current", current, 3)[0]
    m = dynamics.VehicleModel()
    m.mass_rb = wp.spatial_matrix(*vehicle.mass_rigid_body.astype(np.float32).ravel())
    m.mass_added = wp.spatial_matrix(*vehicle.added_mass.astype(np.float32).ravel())
    m.mass_inv = wp.spatial_matrix(*np.linalg.inv(vehicle.mass_matrix).astype(np.float32).ravel())
    m.damping_linear = wp.spatial_vector(*vehicle.damping_linear.astype(np.float32))
    m.damping_quadratic = wp.spatial_vector(*vehicle.damping_quadratic.astype(np.float32))
    m.weight = float(vehicle.weight)
    m.buoyancy = float(vehicle.buoyancy_force)
    m.net_buoyancy = float(vehicle.net_buoyancy)
    m.r_g = wp.vec3(*vehicle.r_g.astype(np.float32))
    m.r_b = wp.vec3(*vehicle.r_b.astype(np.float32))
    m.current = wp.vec3(*cur.astype(np.float32))
    m.has_current = int(np.any(cur != 0.0))
    mrb, ma = vehicle.mass_rigid_body, vehicle.added_mass
    m.diagonal = int(np.count_nonzero(mrb - np.diag(np.diag(mrb))) == 0 and np.count_nonzero(ma - np.diag(np.diag(ma))) == 0)
    m.mass_rb_diag = wp.spatial_vector(*np.diag(mrb).astype(np.float32))
    m.mass_added_diag = wp.spatial_vector(*np.diag(ma).astype(np.float32))
    m.mass_inv_diag = wp.spatial_vector(*(1.0 / np.diag(mrb + ma)).astype(np.float32))
    return m


def obstacle_array(obstacles, device) -> wp.array:
    """Cylinder / Sphere obstacles as a device array of :class:`kernels.costs.Obstacle`."""
    from kernels import costs

    from .obstacles import Cylinder

    rows = []
    for ob in obstacles:
        o = costs.Obstacle()
        if isinstance(ob, Cylinder):
            o.kind, o.p1, o.p2 = int(costs.CYLINDER), wp.vec3(*ob.p1), wp.vec3(*ob.p2)
        else:
            o.kind, o.p1, o.p2 = int(costs.SPHERE), wp.vec3(*ob.center), wp.vec3(*ob.center)
        o.radius = ob.radius
        rows.append(o)
    return wp.array(rows, dtype=costs.Obstacle, device=device)
