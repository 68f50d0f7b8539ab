"""Model estimator and holding wrench of the MPPI prediction model (one thread per environment, first
launch of a command; see :mod:`warp_mppi.control.estimator` for the equations and constants)."""

import warp as wp

from .dynamics import (
    ModelCorrection,
    VehicleModel,
    corrected_model,
    current_flag,
    integrate,
    model_current,
    restoring_wrench,
    spatial_bottom,
    spatial_top,
    state_quat,
    state_twist,
    twist_acceleration,
    vec13,
)

wp.set_module_options({"enable_backward": False})


@wp.struct
class Observer:
    """Constants of the estimator."""

    gain: float  # alpha in (0, 1]: the constant wrench's fraction of the innovation per command (0: off)
    bound: wp.spatial_vector  # |d_i| <= bound_i (world force N, body moment N m)
    action_scale: wp.spatial_vector  # physical wrench per unit action (N, N m)
    dt: float  # s, command period
    method: int  # integrator id of the prediction model
    adapt: int  # 1: estimate the damping correction as well (recursive least squares)
    forget: float  # lambda in (0, 1]: RLS forgetting factor per excited command
    speed: wp.spatial_vector  # v_c per axis (m/s, rad/s): the regressors are nu / v_c and |nu| nu / v_c^2
    gate: wp.spatial_vector  # the damping of axis i is updated only while |nu_i| >= gate_i (m/s, rad/s)
    linear_low: wp.spatial_vector  # bounds of the linear damping correction (N/(m/s), N m/(rad/s))
    linear_high: wp.spatial_vector
    quadratic_low: wp.spatial_vector  # bounds of the quadratic damping correction
    quadratic_high: wp.spatial_vector
    steady: float  # with adapt: the constant of axis i is updated only while |u_k-1 - u_k-2|_i <= steady x limit_i
    prior: wp.vec2  # P_0 (and the cap of P's diagonal): variances of the normalised linear and quadratic parameters
    current_gain: float  # with adapt: p = alpha / (1 - alpha), the current filter's gain k = p r / (1 + p r^2)
    lag_decay: float  # with adapt: exp(-dt / t_lag), the thrusters' first-order lag over a period (0: no lag)
    lag_mean: float  # with adapt: the lag's mean distance to its command over a period, as a fraction of it at the start
    fault_count: int  # with adapt: the thrusters whose health gates the adaptation (wrench space; 0: none)
    fault_health: float  # ... which stops while one of them is below this health
    quiet: int  # 1: the constant's and the current's gain falls to quiet_gain while the innovation is noise
    quiet_gain: float  # alpha_q = dt / quiet time constant (<= gain)
    mean_rate: float  # the innovation's running mean: exponential, this fraction per command
    quiet_low: float  # the test statistic z of :func:`quiet_fraction` below which the gain is quiet_gain ...
    quiet_high: float  # ... and above which it is gain (linear between)
    power_rate: float  # the innovation's running power (its noise): exponential, at least 1 / count


@wp.struct
class InnovationStats:
    """Running statistics of an environment's innovation (body frame), for the quiet gain."""

    mean: wp.spatial_vector  # exponential mean of the innovation
    power: wp.spatial_vector  # exponential mean of its square, each sample clipped at 9 x it
    count: float  # innovations seen since the reset


@wp.func
def quiet_fraction(obs: Observer, s: InnovationStats, i: int):
    """w in [0, 1] from z = |mean_i| / sqrt(power_i r / (2 - r)) (r = mean_rate: the running mean's
    standard deviation were the innovations white with the power seen): 0 below quiet_low, 1 above
    quiet_high, linear between."""
    r = obs.mean_rate
    sd = wp.sqrt(wp.max(s.power[i] * r / (2.0 - r), 1.0e-30))
    return wp.clamp((wp.abs(s.mean[i]) / sd - obs.quiet_low) / (obs.quiet_high - obs.quiet_low), 0.0, 1.0)


@wp.func
def mass_times(model: VehicleModel, a: wp.spatial_vector):
    """(M_RB + M_A) a."""
    if model.diagonal != 0:
        return wp.cw_mul(model.mass_rb_diag + model.mass_added_diag, a)
    return model.mass_rb * a + model.mass_added * a


@wp.func
def relative_twist(x: vec13, current: wp.vec3, has_current: int):
    """nu_r = nu - [R^T v_c; 0]: the twist the damping acts on."""
    nu = state_twist(x)
    if has_current != 0:
        v_c = wp.quat_rotate_inv(state_quat(x), current)
        nu = nu - wp.spatial_vector(v_c[0], v_c[1], v_c[2], 0.0, 0.0, 0.0)
    return nu


@wp.func
def capped(P: wp.mat22, j: int, cap: float):
    """P with row and column j scaled so that P[j, j] <= cap (D P D, D diagonal <= 1: stays PSD)."""
    if P[j, j] > cap:
        r = wp.sqrt(cap / P[j, j])
        for i in range(2):
            P[i, j] = P[i, j] * r
            P[j, i] = P[j, i] * r
    return P


@wp.func
def still_drag(d_lin: float, d_quad: float, b: float):
    """g(b) = d_lin b + d_quad |b| b: the force of a current b on a still vehicle along an axis whose
    damping diagonals are d_lin and d_quad."""
    return d_lin * b + d_quad * wp.abs(b) * b


@wp.func
def dropped_correction(model: VehicleModel, q: wp.quat, d: wp.spatial_vector, corr: ModelCorrection,
                       bound: wp.spatial_vector):  # fmt: skip
    """The disturbance ``d`` with the estimated current's push on a still vehicle at attitude q added
    to its (world-frame) force: F_i = g_i(b_i) = dl_i b_i + dq_i |b_i| b_i on the horizontal body axes
    (the corrected model's diagonals, b = R(q)^T c), each component clipped to its bound."""
    m = corrected_model(model, corr)
    b = wp.quat_rotate_inv(q, corr.current)
    push = wp.vec3()
    for i in range(2):
        push[i] = still_drag(m.damping_linear[i], m.damping_quadratic[i], b[i])
    f = wp.quat_rotate(q, push)
    out = d
    for i in range(3):
        out[i] = wp.clamp(d[i] + f[i], -bound[i], bound[i])
    return out


@wp.kernel
def reset_estimate_kernel(
    obs: Observer,
    env: int,
    correction: wp.array(dtype=ModelCorrection),
    covariance: wp.array2d(dtype=wp.mat22),
    last_command: wp.array(dtype=wp.spatial_vector),
    delivered: wp.array(dtype=wp.spatial_vector),
    stats: wp.array(dtype=InnovationStats),
):
    """Zero the damping and current corrections, the last command and the innovation's statistics,
    restart the covariance at P_0 of environment ``env`` + thread (launch with dim = 1 for one
    environment, or env = 0 and dim = E for all)."""
    e = env + wp.tid()
    correction[e] = ModelCorrection()
    stats[e] = InnovationStats()
    last_command[e] = wp.spatial_vector()
    delivered[e] = wp.spatial_vector()
    for i in range(6):
        covariance[e, i] = wp.diag(obs.prior)


@wp.kernel
def observe_kernel(
    model: VehicleModel,
    obs: Observer,
    x0: wp.array(dtype=vec13),
    current: wp.array(dtype=wp.vec3),
    out: wp.array2d(dtype=float),
    previous: wp.array(dtype=vec13),
    valid: wp.array(dtype=int),
    disturbance: wp.array(dtype=wp.spatial_vector),
    correction: wp.array(dtype=ModelCorrection),
    covariance: wp.array2d(dtype=wp.mat22),
    last_command: wp.array(dtype=wp.spatial_vector),
    delivered: wp.array(dtype=wp.spatial_vector),
    health: wp.array2d(dtype=float),
    stats: wp.array(dtype=InnovationStats),
    hold: wp.array(dtype=wp.spatial_vector),
):
    """Environment e: update ``disturbance[e]`` (and, with ``obs.adapt``, ``correction[e]`` and
    ``covariance[e, :]``) from the measured ``x0[e]`` and its last command (``out[e, 0:6]``), then write
    the normalised wrench that holds the model still at x0[e]'s attitude into ``hold[e]``.

    With ``obs.quiet`` the constant's gain on axis i is ``alpha_q + (alpha - alpha_q) w_i``
    (:func:`quiet_fraction`, from ``stats[e]``), the current's likewise.

    With ``obs.adapt`` and one of the first ``obs.fault_count`` thrusters of ``health[e]`` below
    ``obs.fault_health`` (a lost thruster, in the wrench space), environment e learns the constant
    only: the current's push on a still vehicle moves into the constant and the corrections are zeroed.

    The update is skipped on the first command after a reset (``valid[e]`` 0) and when the
    measurement equals the previous one exactly (a held measurement carries no information). Launch
    with dim = E, one thread per environment.
    """
    env = wp.tid()
    x = x0[env]
    d = disturbance[env]
    u = wp.spatial_vector(out[env, 0], out[env, 1], out[env, 2], out[env, 3], out[env, 4], out[env, 5])
    du = u - last_command[env]  # the command's change: thruster lag makes the innovation unreliable
    # the wrench the thrusters' lag delivers: its mean over the period and its value at the end
    tau = u + obs.lag_mean * (delivered[env] - u)
    tau_end = u + obs.lag_decay * (delivered[env] - u)
    adapt = obs.adapt
    if adapt != 0:
        for j in range(obs.fault_count):
            if health[env, j] < obs.fault_health:
                adapt = 0
        if adapt == 0:
            d = dropped_correction(model, state_quat(x), d, correction[env], obs.bound)
            correction[env] = ModelCorrection()
            disturbance[env] = d
    if obs.gain > 0.0 and valid[env] != 0:
        held = int(1)
        p = previous[env]
        for i in range(13):
            if p[i] != x[i]:
                held = 0
        if held == 0:
            corr = correction[env]
            c = model_current(current[env], corr)
            has_c = current_flag(c)
            m = corrected_model(model, corr)
            predicted = integrate(m, p, tau, c, d, obs.dt, obs.method, has_c)
            # generalised force the model lacked, in the body frame at the measured attitude
            e = mass_times(model, state_twist(x) - state_twist(predicted)) / obs.dt
            # the twist the damping acted on over the period (mean of the two measurements)
            nu = 0.5 * (relative_twist(p, c, has_c) + relative_twist(x, c, has_c))
            # the vehicle's own motion (over the ground) decides which part learns: without adaptation the
            # relative twist, as before the current estimate existed
            motion = nu
            if adapt != 0:
                motion = 0.5 * (state_twist(p) + state_twist(x))
            q = state_quat(x)
            b = wp.quat_rotate_inv(q, corr.current)  # the estimated current's body components (m/s)
            step = wp.spatial_vector()  # the innovation the constant wrench takes (alpha times it), body frame
            # quiet: each axis's gain as a fraction of alpha (1 without: bit for bit the filter before)
            ratio = wp.spatial_vector(1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
            if obs.quiet != 0:
                st = stats[env]
                count = st.count + 1.0
                rp = wp.max(obs.power_rate, 1.0 / count)
                mean = st.mean
                power = st.power
                for i in range(6):
                    sample = e[i] * e[i]
                    if count > 1.0:
                        sample = wp.min(sample, 9.0 * power[i])
                    power[i] = power[i] + rp * (sample - power[i])
                    mean[i] = mean[i] + obs.mean_rate * (e[i] - mean[i])
                st.mean = mean
                st.power = power
                st.count = count
                stats[env] = st
                for i in range(6):
                    ratio[i] = (obs.quiet_gain + (obs.gain - obs.quiet_gain) * quiet_fraction(obs, st, i)) / obs.gain
            for i in range(6):
                if adapt != 0 and wp.abs(motion[i]) >= obs.gate[i]:
                    # moving: the damping alone, RLS with forgetting on y = e_i, phi = [-s, -|s| s],
                    # s = nu_i / v_c, theta = [dl_i v_c, dq_i v_c^2]
                    s = nu[i] / obs.speed[i]
                    phi = wp.vec2(-s, -wp.abs(s) * s)
                    P = covariance[env, i]
                    Pphi = P * phi
                    k = Pphi / (obs.forget + wp.dot(phi, Pphi))
                    theta = k * e[i]
                    P = (P - wp.outer(k, Pphi)) / obs.forget
                    P = 0.5 * (P + wp.transpose(P))
                    for j in range(2):  # no wind-up of a direction the motion does not excite
                        P = capped(P, j, obs.prior[j])
                    covariance[env, i] = P
                    v = obs.speed[i]
                    corr.linear[i] = wp.clamp(corr.linear[i] + theta[0] / v, obs.linear_low[i], obs.linear_high[i])
                    corr.quadratic[i] = wp.clamp(corr.quadratic[i] + theta[1] / (v * v), obs.quadratic_low[i],
                                                 obs.quadratic_high[i])  # fmt: skip
                elif adapt == 0 or wp.abs(du[i]) <= obs.steady * obs.action_scale[i]:
                    if adapt != 0 and i < 2:
                        # still over the ground, horizontal axis: the current b (body components), filtered
                        # in its force on a still vehicle F = g(b) = dl b + dq |b| b; r = g'(nu_r) / g'(b) is
                        # the slope of the model's drag in F (1 for a still vehicle: nu_r = -b)
                        dlc = m.damping_linear[i]
                        dqc = m.damping_quadratic[i]
                        if dlc + dqc > 0.0:  # (an axis without drag feels no current)
                            lo = obs.gate[i]
                            rc = (dlc + 2.0 * dqc * wp.max(wp.abs(nu[i]), lo)) / (dlc + 2.0 * dqc * wp.max(wp.abs(b[i]), lo))
                            pc = obs.current_gain
                            if obs.quiet != 0:
                                ai = obs.gain * ratio[i]
                                pc = 1.0
                                if ai < 1.0:
                                    pc = ai / (1.0 - ai)
                            kc = pc * rc / (1.0 + pc * rc * rc)
                            force = wp.clamp(still_drag(dlc, dqc, b[i]) + kc * e[i], -obs.bound[i],
                                             obs.bound[i])  # fmt: skip
                            b[i] = 2.0 * force / (dlc + wp.sqrt(dlc * dlc + 4.0 * dqc * wp.abs(force)))  # g^-1
                    else:
                        # slow (or no adaptation): the constant alone, the first-order filter of the
                        # innovation, with adaptation only while the command holds steady
                        step[i] = e[i] * ratio[i]
            if adapt != 0:
                cw = wp.quat_rotate(q, b)
                corr.current = wp.vec3(cw[0], cw[1], 0.0)  # a current in the water column is horizontal
            correction[env] = corr
            f = wp.quat_rotate(state_quat(x), spatial_top(step))
            mo = spatial_bottom(step)
            # alpha after the rotation, as before the damping correction existed: without adaptation the
            # estimate is the same, bit for bit
            d = d + obs.gain * wp.spatial_vector(f[0], f[1], f[2], mo[0], mo[1], mo[2])
            for i in range(6):
                d[i] = wp.clamp(d[i], -obs.bound[i], obs.bound[i])
            disturbance[env] = d
    previous[env] = x
    last_command[env] = u
    delivered[env] = tau_end
    valid[env] = 1
    q = state_quat(x)
    f_b = wp.quat_rotate_inv(q, spatial_top(d))
    load = restoring_wrench(model, q) + wp.spatial_vector(f_b[0], f_b[1], f_b[2], d[3], d[4], d[5])
    corr = correction[env]
    c = model_current(current[env], corr)
    if obs.adapt != 0 or current_flag(c) != 0:
        # the (corrected) model's whole load on a still vehicle, the drag of its current (known or
        # estimated) included; without a current and adaptation the sum above, bit for bit
        m = corrected_model(model, corr)
        load = mass_times(model, twist_acceleration(m, q, wp.spatial_vector(), wp.spatial_vector(), c, d,
                                                    current_flag(c)))  # fmt: skip
    h = wp.spatial_vector()
    for i in range(6):
        if obs.action_scale[i] > 0.0:  # 0 on an axis the vehicle cannot actuate
            h[i] = wp.clamp(-load[i] / obs.action_scale[i], -1.0, 1.0)
    hold[env] = h
