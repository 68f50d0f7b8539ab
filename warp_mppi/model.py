"""The vehicle model on Warp: packing a :class:`~warp_mppi.vehicles.Vehicle` into the kernel struct, and
NumPy-facing evaluation of the same ``@wp.func`` s the kernels use."""

from __future__ import annotations

import numpy as np
import warp as wp

from . import checks
from .devices import resolve_device
from .kernels import dynamics
from .vehicles import Vehicle

INTEGRATORS = {"euler": dynamics.EULER, "rk2": dynamics.RK2, "rk4": dynamics.RK4}


def integrator_id(integrator: str) -> int:
    """The kernel id of ``integrator`` ("euler", "rk2" = Heun, "rk4")."""
    return int(INTEGRATORS[checks.choice("integrator", integrator, tuple(INTEGRATORS))])


def _is_diagonal(a: np.ndarray) -> bool:
    return np.count_nonzero(a - np.diag(np.diag(a))) == 0


def _spatial_matrix(a: np.ndarray):
    return wp.spatial_matrix(*a.astype(np.float32).ravel())


def _spatial_vector(a: np.ndarray):
    return wp.spatial_vector(*np.asarray(a).astype(np.float32))


def pack_vehicle(vehicle: Vehicle) -> dynamics.VehicleModel:
    """The :class:`~warp_mppi.kernels.dynamics.VehicleModel` struct of ``vehicle`` (float32)."""
    if not isinstance(vehicle, Vehicle):
        raise TypeError(f"vehicle must be a warp_mppi.vehicles.Vehicle, got {type(vehicle).__name__}")
    m = dynamics.VehicleModel()
    mrb, ma = vehicle.mass_rigid_body, vehicle.added_mass
    m.mass_rb = _spatial_matrix(mrb)
    m.mass_added = _spatial_matrix(ma)
    m.mass_inv = _spatial_matrix(np.linalg.inv(vehicle.mass_matrix))
    d_lin, d_quad = vehicle.damping_linear, vehicle.damping_quadratic
    m.damping_linear = _spatial_vector(np.diag(d_lin))
    m.damping_quadratic = _spatial_vector(np.diag(d_quad))
    m.damping_diagonal = int(vehicle.damping_is_diagonal)
    m.damping_linear_full = _spatial_matrix(d_lin)
    m.damping_quadratic_full = _spatial_matrix(d_quad)
    m.weight = float(vehicle.weight)
    m.buoyancy = float(vehicle.buoyancy_force)
    m.net_buoyancy = float(vehicle.net_buoyancy)
    m.r_g = wp.vec3(*vehicle.r_g.astype(np.float32))
    m.r_b = wp.vec3(*vehicle.r_b.astype(np.float32))
    m.diagonal = int(_is_diagonal(mrb) and _is_diagonal(ma))
    m.mass_rb_diag = _spatial_vector(np.diag(mrb))
    m.mass_added_diag = _spatial_vector(np.diag(ma))
    m.mass_inv_diag = _spatial_vector(1.0 / np.diag(mrb + ma))
    return m


def _run(kernel, vehicle, states, wrenches, extra, device, current, disturbance):
    dev = resolve_device(device)
    x = checks.states(states)
    n = len(x)
    u = checks.wrenches(wrenches, n)
    c = np.zeros((n, 3)) if current is None else np.repeat(checks.finite_array("current", current, 3)[:1], n, 0)
    d = np.zeros((n, 6)) if disturbance is None else checks.wrenches(disturbance, n, name="disturbance")
    model = pack_vehicle(vehicle)
    arrays = [
        wp.array(x.astype(np.float32), dtype=dynamics.vec13, device=dev),
        wp.array(u.astype(np.float32), dtype=wp.spatial_vector, device=dev),
        wp.array(c.astype(np.float32), dtype=wp.vec3, device=dev),
        wp.array(d.astype(np.float32), dtype=wp.spatial_vector, device=dev),
    ]
    out = wp.empty(n, dtype=dynamics.vec13, device=dev)
    wp.launch(kernel, dim=n, inputs=[model, *arrays, *extra], outputs=[out], device=dev)
    return out.numpy().astype(np.float64)


def derivative(vehicle, states, wrenches, device="cpu", *, current=None, disturbance=None) -> np.ndarray:
    """State derivative x_dot.

    Args:
        vehicle: a :class:`warp_mppi.vehicles.Vehicle`.
        states: (N, 13) or (13,) states [p world ENU (m); q xyzw; nu body FLU (m/s, rad/s)].
            Non-unit quaternions are normalised; zero ones are rejected.
        wrenches: (N, 6) or (6,) body wrenches (N, N m); one row is broadcast to all states.
        device: Warp device.
        current: optional constant world-frame current (3,) in m/s.
        disturbance: optional (N, 6) or (6,) generalised force added to the model: a world-frame
            force (N) then a body-frame moment (N m).

    Returns:
        (N, 13) float64 array of x_dot.
    """
    return _run(dynamics.derivative_kernel, vehicle, states, wrenches, [], device, current, disturbance)


def step(vehicle, states, wrenches, dt, integrator="rk2", device="cpu", *, current=None, disturbance=None):
    """States after one integration step of ``dt`` seconds with a constant wrench.

    Args: as :func:`derivative`, plus ``dt`` (s, > 0) and ``integrator`` ("euler", "rk2" = Heun, "rk4").

    Returns:
        (N, 13) float64 array of next states (unit quaternions).
    """
    extra = [checks.positive("dt", dt), integrator_id(integrator)]
    return _run(dynamics.step_kernel, vehicle, states, wrenches, extra, device, current, disturbance)


class Stepper:
    """:func:`step` for repeated calls with the same vehicle, ``dt`` and integrator (no current, no
    disturbance): the vehicle is packed once and the device arrays are kept per number of states, so a
    call costs one copy in, one launch and one copy out (the thruster health estimator calls it at every
    command). ``stepper(states, wrenches)`` returns what ``step(vehicle, states, wrenches, dt,
    integrator, device)`` does; the vehicle is read when the stepper is made."""

    def __init__(self, vehicle: Vehicle, dt: float, integrator: str = "rk2", device="cpu"):
        self._model = pack_vehicle(vehicle)
        self._extra = [checks.positive("dt", dt), integrator_id(integrator)]
        self._device = resolve_device(device)
        self._arrays: dict[int, list] = {}

    def __call__(self, states, wrenches) -> np.ndarray:
        x = checks.states(states)
        n = len(x)
        u = checks.wrenches(wrenches, n)
        if n not in self._arrays:
            dev = self._device
            self._arrays[n] = [wp.zeros(n, dtype=dynamics.vec13, device=dev),
                               wp.zeros(n, dtype=wp.spatial_vector, device=dev),
                               wp.zeros(n, dtype=wp.vec3, device=dev), wp.zeros(n, dtype=wp.spatial_vector, device=dev),
                               wp.empty(n, dtype=dynamics.vec13, device=dev)]  # fmt: skip
        xs, us, cs, ds, out = self._arrays[n]
        xs.assign(x.astype(np.float32))
        us.assign(u.astype(np.float32))
        wp.launch(dynamics.step_kernel, dim=n, inputs=[self._model, xs, us, cs, ds, *self._extra], outputs=[out],
                  device=self._device)  # fmt: skip
        return out.numpy().astype(np.float64)
