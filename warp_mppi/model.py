"""NumPy-facing evaluation of the Warp vehicle model (the same ``@wp.func``s the kernels use)."""

from __future__ import annotations

import numpy as np
import warp as wp

from kernels import dynamics

from . import _wp


def _run(kernel, vehicle, states, wrenches, extra, device, current):
    dev = _wp.resolve_device(device)
    x = _wp.as_states(states)
    u = _wp.as_wrenches(wrenches, len(x))
    model = _wp.vehicle_model(vehicle, current)
    xs = wp.array(x.astype(np.float32), dtype=dynamics.vec13, device=dev)
    us = wp.array(u.astype(np.float32), dtype=wp.spatial_vector, device=dev)
    out = wp.empty(len(x), dtype=dynamics.vec13, device=dev)
    wp.launch(kernel, dim=len(x), inputs=[model, xs, us, *extra], outputs=[out], device=dev)
    return out.numpy().astype(np.float64)


def derivative(vehicle, states, wrenches, device="cpu", *, current=None) -> np.ndarray:
    """State derivative x_dot.

    Args:
        vehicle: a :class:`warp_mppi.vehicles.Vehicle`.
        states: (N, 13) or (13,) states [p world ENU (m); q xyzw; nu body FLU (m/s, rad/s)].
            Non-unit quaternions are normalised; zero ones are rejected.
        wrenches: (N, 6) or (6,) body wrenches (N, N m); one row is broadcast to all states.
        device: Warp device.
        current: optional constant world-frame current (3,) in m/s.

    Returns:
        (N, 13) float64 array of x_dot.
    """
    return _run(dynamics.derivative_kernel, vehicle, states, wrenches, [], device, current)


def step(vehicle, states, wrenches, dt, integrator="rk2", device="cpu", *, current=None) -> np.ndarray:
    """States after one integration step of ``dt`` seconds with a constant wrench.

    Args: as :func:`derivative`, plus ``dt`` (s, > 0) and ``integrator`` ("euler", "rk2" = Heun, "rk4").

    Returns:
        (N, 13) float64 array of next states (unit quaternions).
    """
    dt = _wp.positive("dt", dt)
    method = _wp.integrator_id(integrator)
    return _run(dynamics.step_kernel, vehicle, states, wrenches, [dt, method], device, current)
