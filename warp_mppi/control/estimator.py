"""Offset-free MPPI: an online estimate of the generalised force the prediction model lacks.

Every command first runs ``observe_kernel`` (``kernels/estimate.py``), one thread on the device, inside
the CUDA graph on GPUs. With the measured state ``x_k``, the previous measured state ``x_{k-1}``, the
command sent after it ``u_{k-1}`` and the current estimate ``d`` (a world-frame force ``f`` in N, then a
body-frame moment ``m`` in N m):

1. predict with the controller's own model and integrator over one period ``dt``:
   ``x_pred = integrate(model, x_{k-1}, u_{k-1}, current, d, dt)``;
2. the innovation is the generalised force that would have explained the difference, in the body
   frame, ``e = M (nu_k - nu_pred) / dt`` with ``M = M_RB + M_A`` of the prediction model;
3. the estimate moves a fraction ``alpha`` towards it, the force part rotated into the world frame at
   the measured attitude: ``f += alpha R(q_k) e[:3]``, ``m += alpha e[3:]``;
4. each component is clipped to ``|d_i| <= bound_i`` (default: the action limits; a larger
   disturbance cannot be countered anyway, and the bound keeps a wild measurement from throwing the
   model far off).

This is a discrete first-order filter of the innovation with time constant ``tau = dt / alpha``
(``MPPIConfig.disturbance_time_constant``, default 2 s; alpha = dt / tau, at most 1). A constant
disturbance on the model itself is recovered to within 5 % after about 3 tau. The update is skipped on
the first command after :meth:`~warp_mppi.control.MPPIController.reset` (no previous state) and when
the measurement equals the previous one exactly (a held measurement carries no information); a
non-finite state never reaches it (``command`` rejects it). Every rollout of the same command then
uses ``d`` in the model: ``M nu_dot = ... + [R^T f; m]``.

The same kernel writes the holding wrench ``-(g_rest(q_k) + [R^T f; m])``: what keeps the model still
at the measured attitude against its restoring force and the estimated disturbance. With
``MPPIConfig(tail="hover")`` the step appended to the plan after the shift starts there instead of at
zero: without it a heavy model's appended steps mean "sink", and the few updates each step gets
before it is applied leave a steady offset.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..kernels import estimate
from ..vehicles import Vehicle


GATE_FRACTION = 0.05  # the damping of an axis adapts while |nu_i| >= this fraction of its top speed v_c
LOWEST_DAMPING = 0.1  # a corrected damping diagonal stays >= this fraction of the model's
HIGHEST_DRAG = 3.0  # ... and adds at most this many action limits of drag at the top speed
STEADY_COMMAND = 0.2  # the constant of an axis is updated while its command changed by at most this x the limit
DAMPING_PRIOR = (1.0, 8.0)  # P_0 of the linear and quadratic damping parameters, in units of the constant's


def top_speeds(vehicle: Vehicle, action_limits: np.ndarray) -> np.ndarray:
    """(6,) v_c: the speed (m/s, rad/s) at which the model's diagonal damping equals the action limit,
    d_lin v + d_quad v^2 = limit (1 on an axis without damping or actuation)."""
    dl, dq = np.diag(vehicle.damping_linear), np.diag(vehicle.damping_quadratic)
    lim = np.asarray(action_limits, dtype=float)
    v = np.ones(6)
    for i in range(6):
        if lim[i] > 0.0 and dq[i] > 0.0:
            v[i] = (-dl[i] + np.sqrt(dl[i] ** 2 + 4.0 * dq[i] * lim[i])) / (2.0 * dq[i])
        elif lim[i] > 0.0 and dl[i] > 0.0:
            v[i] = lim[i] / dl[i]
    return v


def correction_bounds(vehicle: Vehicle, action_limits: np.ndarray) -> tuple[np.ndarray, ...]:
    """(linear_low, linear_high, quadratic_low, quadratic_high), each (6,): the range of the damping
    corrections. A corrected diagonal stays >= LOWEST_DAMPING x the model's (>= 0 where the model
    has none: damping never turns into propulsion) and adds at most HIGHEST_DRAG x the action limit
    of drag at the top speed v_c (``F / v_c`` linear, ``F / v_c^2`` quadratic; F = the limit, or the
    model's drag at 1 m/s or rad/s on an unactuated axis)."""
    dl, dq = np.diag(vehicle.damping_linear), np.diag(vehicle.damping_quadratic)
    v = top_speeds(vehicle, action_limits)
    force = np.where(np.asarray(action_limits) > 0.0, action_limits, np.maximum(dl + dq, 1.0))
    return (-(1.0 - LOWEST_DAMPING) * dl, HIGHEST_DRAG * force / v, -(1.0 - LOWEST_DAMPING) * dq,
            HIGHEST_DRAG * force / v**2)  # fmt: skip


def observer(*, enabled: bool, time_constant: float, bound: np.ndarray, action_scale: np.ndarray, dt: float,
             method: int, vehicle: Vehicle, adapt: bool, adaptation_time_constant: float) -> estimate.Observer:  # fmt: skip
    """The kernel constants: alpha = min(1, dt / time_constant), or 0 when not ``enabled``; with
    ``adapt`` (and ``enabled``) the damping correction's: lambda = 1 - dt / adaptation_time_constant,
    v_c, the gates, the bounds and P_0."""
    o = estimate.Observer()
    alpha = min(1.0, dt / time_constant) if enabled else 0.0
    o.gain = alpha
    o.bound = wp.spatial_vector(*np.asarray(bound, dtype=np.float32))
    o.action_scale = wp.spatial_vector(*np.asarray(action_scale, dtype=np.float32))
    o.dt = dt
    o.method = method
    o.adapt = int(bool(adapt) and enabled)
    o.forget = max(0.5, 1.0 - dt / adaptation_time_constant)
    speed = top_speeds(vehicle, action_scale)
    o.speed = wp.spatial_vector(*speed.astype(np.float32))
    o.gate = wp.spatial_vector(*(GATE_FRACTION * speed).astype(np.float32))
    lo_l, hi_l, lo_q, hi_q = correction_bounds(vehicle, action_scale)
    o.linear_low, o.linear_high = wp.spatial_vector(*lo_l.astype(np.float32)), wp.spatial_vector(*hi_l.astype(np.float32))
    o.quadratic_low = wp.spatial_vector(*lo_q.astype(np.float32))
    o.quadratic_high = wp.spatial_vector(*hi_q.astype(np.float32))
    p_constant = alpha / (1.0 - alpha) if 0.0 < alpha < 1.0 else 1.0
    o.steady = STEADY_COMMAND
    o.prior = wp.vec3(DAMPING_PRIOR[0] * p_constant, DAMPING_PRIOR[1] * p_constant, p_constant)
    return o
