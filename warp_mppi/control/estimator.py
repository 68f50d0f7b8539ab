"""Offset-free MPPI: an online estimate of the generalised force the prediction model lacks, and of
the error of its damping and of the water current it assumes.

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

**Quiet gain** (``MPPIConfig(disturbance_quiet_time_constant=tau_q)``, off by default). With noisy
measurements the filter's output is mostly the last measurement's noise: the innovation's noise is
that of a velocity difference (``M (n_k - n_k-1) / dt`` for a velocity noise ``n``), whose sum over
the filter's memory telescopes: the estimate keeps about ``alpha M n_k / dt``, noise that only a
smaller alpha (a longer tau) reduces, not averaging, and that the rollouts act on (the suite's noise: 30 N in x and y, 52 N in heave on a still RexROV2). A longer
tau quietens it and slows the answer to a new push. The quiet gain takes both: per axis, the
innovation's running mean ``m`` (exponential, ``QUIET_MEAN_TIME`` = 1 s, rate r) is compared with
the spread it would have were the innovations white with the power ``P`` seen (exponential mean of
``e^2`` over ``QUIET_POWER_TIME`` = 10 s, each sample clipped at 9 P; a velocity difference's noise
averages faster than white noise, so the test errs towards "noise"):

    z = |m| / sqrt(P r / (2 - r)),   w = clip(z - 1, 0, 1),   alpha_i = alpha_q + (alpha - alpha_q) w,

``alpha_q = dt / tau_q``: the full gain on an axis whose innovation has a mean (a push, a payload),
the quiet one where it is noise. The current's filter (below) takes the same alpha_i. Measured in
docs/results.md ("The quiet gain"). Off (or ``tau_q`` = tau), the filter is the one above, bit for bit.

**Damping correction** (``MPPIConfig(adapt_damping=True)``, with the estimate on; off by default). A
constant wrench is right for a payload, a buoyancy error or a current, and wrong for drag: when the
plant's drag differs from the model's, the constant learns a "headwind" during a transit that is
still in the model while braking. So the innovation is split into what depends on the velocity and
what does not. Per body axis i (a diagonal model of the drag error, as the damping itself),

    e_i = -dl_i nu_i - dq_i |nu_i| nu_i + c_i + noise,

with ``nu`` the relative twist ``nu - [R^T v_c; 0]`` averaged over the period (the mean of the two
measurements; ``v_c`` the known current plus the estimated one, below), ``dl``/``dq`` the corrections of the linear/quadratic damping diagonals and ``c`` the
constant. The corrections are found by recursive least squares with exponential forgetting
(Ljung & Soderstrom 1983, *Theory and Practice of Recursive Identification*, ch. 2; Astrom &
Wittenmark, *Adaptive Control*, 2nd ed. 1995, sec. 2.2), per axis, on normalised regressors
``phi = [-s, -|s| s]``, ``s = nu_i / v_c,i``, ``v_c`` the axis's top speed (``d_lin v + d_quad v^2`` =
the action limit), and ``theta = [dl_i v_c, dq_i v_c^2]`` in newtons:

    k = P phi / (lambda + phi^T P phi),   theta += k e_i,   P = (P - k phi^T P) / lambda,

``lambda = 1 - dt / adaptation_time_constant`` (default 5 s). Which part explains the innovation is
decided by the vehicle's own motion over the ground (the measured twist, not the relative one), the only
information that separates the two: an axis moving at ``|nu_i| >= 0.05 v_c,i`` updates its damping and
leaves its constant alone; a slow axis updates its constant (the filter above; on the horizontal
axes the current, below) and leaves its damping alone, but only while its command holds steady
(it changed by at most 0.2 x the limit since the last command: the thrusters' lag, which the model
lacks, makes the innovation of a step in the command look like a missing force). At hold therefore
nothing but the constant moves: the measurement noise never reaches the damping (its regression on
a noisy velocity is biased towards zero damping: ``E[e nu] = -d sigma^2 / 2``), and the estimate is as
quiet as the constant-only filter. The covariance is kept from winding up where the motion excites
one direction only (cruise: ``nu`` and ``|nu| nu`` nearly collinear): each diagonal entry is capped at
its prior, ``P -> D P D`` with D diagonal <= 1 (positive semi-definite stays so). The prior
``P_0 = diag(1, 8) p_c`` (``p_c = alpha / (1 - alpha)``, the constant filter's gain) favours the
quadratic term, as the drag of an ROV at its speeds is mostly quadratic. Bounds that keep the model
physical: a corrected diagonal stays >= 0.1 x the model's (>= 0 where the model has none: the damping
never turns into propulsion, so a rollout can never gain energy from it) and adds at most 3 action
limits of drag at v_c. Every rollout of the command integrates the corrected model
(``kernels/dynamics.py corrected_model``) at its own velocities; the correction lives in device
arrays (E corrections, E x 6 2 x 2 covariances, E last commands), written by this one-thread-per-
environment kernel inside the CUDA graph; nothing is allocated per command.
:attr:`~warp_mppi.control.MPPIController.model_correction` reads it, the recorder logs it
(``plots/model_correction``) and the ROS 2 status carries it.

**The thrusters' lag** (with the damping correction, on a vehicle whose file gives thruster time
constants). Each thrust follows its command with a first-order lag, which the rollouts leave out: a
transient that averages out over a plan, but over one period the innovation of a changing command
is mostly lag (the RexROV2 starting a 10 m transit: 80-125 N of its first 900-2000 N), which a still
vehicle then learnt as a current (0.07 m/s in still water). So the prediction uses the wrench the
lag delivers over the period, applied to the wrench with the longest of the thrusters' time
constants ``t_lag`` (exact when they share one, as in the shipped files):

    tau_k = u_k + m (w_k-1 - u_k),   w_k = u_k + a (w_k-1 - u_k),   a = exp(-dt / t_lag),   m = t_lag / dt (1 - a),

``w`` the lagged wrench at the end of a period, ``m`` the lag's mean over one. What the allocation
cannot deliver (the pseudo-inverse with each thrust clipped to its limits: a full surge command with
yaw moments) is *not* taken out: that shortfall persists while the command saturates and the rollouts,
which plan the wrench within box limits, get it wrong too, so the estimate must keep taking it (with
the clipped wrench in the prediction the planner, left optimistic, grazed cylinders in currents).
Without the damping correction the prediction uses the command, as before.

**Current** (with the damping correction). An unknown water current is, to a vehicle that moves
through it, a force that changes with its velocity: learnt as a constant wrench, it is wrong as soon
as the vehicle moves, and the damping of the moving axes then learns the rest (the estimator before
the current estimate let 2 of 20 runs of the robustness suite's current condition graze a cylinder).
So on the horizontal body axes (surge, sway) the still vehicle's innovation is taken for a current
``b`` (its body components; the estimate is a horizontal world-frame current ``c``, added to the known
one in every rollout and in the prediction above: a current in the water column is horizontal, a
vertical force is buoyancy or a payload, which the constant keeps). It is filtered like the constant,
in the force the current exerts on a still vehicle, ``F_i = g_i(b_i) = d_lin b_i + d_quad |b_i| b_i``
(the corrected model's diagonals):

    r = g_i'(max(|nu_i|, gate_i)) / g_i'(max(|b_i|, gate_i)),   k = p_c r / (1 + p_c r^2),
    F_i += k e_i  (clipped to the bound),   b_i = g_i^-1(F_i) = 2 F_i / (d_lin + sqrt(d_lin^2 + 4 d_quad |F_i|)),
    c = horizontal part of R(q_k) b,

a Gauss-Newton step on the model's own drag, whose slope in F is r (1 for a vehicle still over the
ground: ``nu = -b``); with r = 1 the gain is alpha, the constant filter's. What a still vehicle feels is
thus the current, what changes as it moves is the damping. A horizontal force that is no current (a
tether's pull) is taken for one too: right at hold, wrong by the drag's change with speed in a transit,
which the damping correction then takes in part. :attr:`~warp_mppi.control.MPPIController.current_estimate`
reads it.

**A lost thruster** (the wrench space, with the damping correction). The wrench space's rollouts
plan a body wrench within box limits and know nothing of the thrusters, so the thrust a failed one no
longer gives is, to the estimator, a force that follows the command. Holding still, it is taken for a
current, and a vehicle with as many thrusters as axes (the RexROV2's six) never gets it: the wrench
along the dead thruster's allocation column is allocated wholly to it (``B^+ b_i = e_i``), so the
estimate grows to its bound (a 1.5 m/s current in still water, in the robustness suite) and reshapes
every rollout's drag; in a transit the damping learns it. So while any thruster's health (told with
``set_thruster_health`` or estimated, ``MPPIConfig.estimate_thruster_health``,
:mod:`warp_mppi.control.health`) is below ``FAULT_HEALTH`` = 0.5, the environment learns the constant
alone: at the first such command the current's push on a still vehicle, ``R(q_k) [g_x(b_x), g_y(b_y),
0]``, moves into the constant's force (the rollouts' model at hold is the same before and after) and
the corrections are zeroed; they stay zero while the thruster is lost and learn again once it is
healthy. The constant, which the action limits bound, is what the default preset has always done with
a failed thruster. The thruster space's rollouts model each thruster's health, so there a lost
thruster leaves the adaptation on.

The same kernel writes the holding wrench ``-(g_rest(q_k) + [R^T f; m])``: what keeps the model still
at the measured attitude against its restoring force and the estimated disturbance (with a current,
known or estimated, or with the damping correction: the corrected model's whole load on a still
vehicle, the drag of its current included). With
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
DAMPING_PRIOR = (1.0, 8.0)  # P_0 of the linear and quadratic damping parameters, in units of p_c = alpha / (1 - alpha)
FAULT_HEALTH = 0.5  # wrench space: the adaptation stops while a thruster's health (known or estimated) is below this
QUIET_MEAN_TIME = 1.0  # s, the window of the innovation's running mean (the quiet gain's test)
QUIET_POWER_TIME = 10.0  # s, the window of its running power (the noise it is tested against)
QUIET_THRESHOLDS = (1.0, 2.0)  # the test statistic z: the quiet gain below the first, the full gain above the second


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
             method: int, vehicle: Vehicle, adapt: bool, adaptation_time_constant: float,
             fault_count: int = 0, quiet_time_constant: float | None = None) -> estimate.Observer:  # fmt: skip
    """The kernel constants: alpha = min(1, dt / time_constant), or 0 when not ``enabled``; with
    ``adapt`` (and ``enabled``) the damping correction's: lambda = 1 - dt / adaptation_time_constant,
    v_c, the gates, the bounds and P_0; ``fault_count``: how many thrusters' health gates the
    adaptation (the wrench space's n; 0: none); ``quiet_time_constant`` (None or time_constant: off)
    the filter's time constant while the innovation is noise (the quiet gain)."""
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
    o.prior = wp.vec2(DAMPING_PRIOR[0] * p_constant, DAMPING_PRIOR[1] * p_constant)
    o.current_gain = p_constant
    thr = vehicle.thrusters
    tc = float(np.max(thr.time_constant)) if o.adapt and thr is not None and thr.count else 0.0
    o.lag_decay = float(np.exp(-dt / tc)) if tc > 0.0 else 0.0
    o.lag_mean = tc / dt * (1.0 - o.lag_decay) if tc > 0.0 else 0.0
    o.fault_count = int(fault_count) if o.adapt else 0
    o.fault_health = FAULT_HEALTH
    quiet = enabled and quiet_time_constant is not None and quiet_time_constant > time_constant
    o.quiet = int(quiet)
    o.quiet_gain = min(1.0, dt / quiet_time_constant) if quiet else alpha
    o.mean_rate = min(1.0, dt / QUIET_MEAN_TIME)
    o.power_rate = min(1.0, dt / QUIET_POWER_TIME)
    o.quiet_low, o.quiet_high = QUIET_THRESHOLDS
    return o
