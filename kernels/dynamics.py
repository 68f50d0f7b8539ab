"""Fossen 6-DOF hydrodynamic model of an underwater vehicle, as Warp functions.

State layout (13, :data:`vec13`): ``[p (3) world ENU m; q (4) xyzw body->world; nu (6) body FLU
u v w (m/s), p q r (rad/s)]``. Wrenches are :class:`wp.spatial_vector` = body FLU forces (N) then
moments (N m).

Equations (Fossen 2011)::

    p_dot  = R(q) v
    q_dot  = 1/2 q (x) (omega, 0)
    M nu_dot = tau - C_RB(nu) nu - C_A(nu_r) nu_r - D(nu_r) nu_r + g_rest(q) + M_A [-omega x v_c; 0] + tau_d

with ``M = M_RB + M_A``, ``nu_r = nu - [R^T v_c; 0]`` the velocity relative to a constant world-frame
current ``v_c``, C in Fossen's skew form ``C(M, nu) nu = [omega x a1; v x a1 + omega x a2]``,
``a = M nu``, ``D(nu) nu = D_lin nu + D_quad (|nu| * nu)`` (diagonal: ``d_lin * nu + d_quad * |nu| * nu``),
``g_rest`` the gravity (at the CoG) and buoyancy (at the CoB) wrench in the body frame, and
``tau_d = [R^T f_d; m_d]`` a disturbance given as a world-frame force ``f_d`` (N) and a body-frame
moment ``m_d`` (N m). Without current this is
``M nu_dot = tau - C(M, nu) nu - D(nu) nu + g_rest``. The last term accounts for the body-frame current
turning with the vehicle, so that the added mass sees ``d(nu_r)/dt``. The rollouts (kernels/rollout.py)
integrate :func:`integrate_about`, the same model with the current's share of the quadratic damping
linearised about the noise-free plan's twist (:func:`current_drag_about`); the plant, the estimator and
``warp_mppi.model`` integrate the model as written here.

The quaternion is used normalised inside :func:`state_derivative`; every integrator step renormalises it.
RK2 is Heun's method (explicit trapezoid): ``x+ = x + dt/2 (f(x) + f(x + dt f(x)))``.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})  # no adjoints needed; halves compile time

vec13 = wp.types.vector(length=13, dtype=wp.float32)

EULER = wp.constant(0)
RK2 = wp.constant(1)
RK4 = wp.constant(2)


@wp.struct
class VehicleModel:
    """Parameters of :func:`state_derivative` (SI units, body FLU frame)."""

    mass_rb: wp.spatial_matrix  # rigid-body mass matrix M_RB (6x6)
    mass_added: wp.spatial_matrix  # added-mass matrix M_A (6x6)
    mass_inv: wp.spatial_matrix  # (M_RB + M_A)^-1
    damping_linear: wp.spatial_vector  # diagonal of D_lin (positive), N/(m/s) and N m/(rad/s)
    damping_quadratic: wp.spatial_vector  # diagonal of D_quad (positive)
    damping_diagonal: int  # 1: the diagonals above are the damping; 0: the matrices below
    damping_linear_full: wp.spatial_matrix  # D_lin (6x6)
    damping_quadratic_full: wp.spatial_matrix  # D_quad (6x6): force_i = sum_j D_quad[i, j] |nu_j| nu_j
    weight: float  # m g (N), acts at r_g
    buoyancy: float  # rho g V (N), acts at r_b
    net_buoyancy: float  # rho g V - m g (N), computed in float64 so neutral is exactly 0
    r_g: wp.vec3  # centre of gravity in body FLU (m)
    r_b: wp.vec3  # centre of buoyancy in body FLU (m)
    diagonal: int  # 1 when M_RB and M_A are diagonal: the *_diag fields are used instead of matrices
    mass_rb_diag: wp.spatial_vector
    mass_added_diag: wp.spatial_vector
    mass_inv_diag: wp.spatial_vector


@wp.struct
class ModelCorrection:
    """An online correction of a :class:`VehicleModel`: of its damping diagonals (added to them by
    :func:`corrected_model`) and of the water current it assumes (added to the known one by
    :func:`model_current`); see warp_mppi/control/estimator.py."""

    linear: wp.spatial_vector  # added to the linear damping diagonal, N/(m/s) and N m/(rad/s)
    quadratic: wp.spatial_vector  # added to the quadratic damping diagonal, N/(m/s)^2 and N m/(rad/s)^2
    current: wp.vec3  # estimated world-frame current (m/s, horizontal), added to the known current


@wp.func
def corrected_model(model: VehicleModel, c: ModelCorrection):
    """``model`` with ``c`` added to the diagonals of its linear and quadratic damping (of the full
    matrices too, so that it holds whichever ``damping_diagonal`` says is used)."""
    m = model
    m.damping_linear = model.damping_linear + c.linear
    m.damping_quadratic = model.damping_quadratic + c.quadratic
    m.damping_linear_full = model.damping_linear_full + wp.diag(c.linear)
    m.damping_quadratic_full = model.damping_quadratic_full + wp.diag(c.quadratic)
    return m


@wp.func
def model_current(known: wp.vec3, c: ModelCorrection):
    """The world current (m/s) the corrected model assumes: the known one plus the estimated one (the
    known one, bit for bit, while the estimate is zero)."""
    return known + c.current


@wp.func_native(
    """
#if defined(__CUDA_ARCH__)
    return wp::normalize(q);
#else
    const float inv_l = 1.0f / wp::length(q);
    return wp::quat(q.x * inv_l, q.y * inv_l, q.z * inv_l, q.w * inv_l);
#endif
"""
)
def unit_quat(q: wp.quat) -> wp.quat:
    """wp.normalize(q) for |q| > 1e-8 (q times 1 / |q|, the same numbers). On the CPU without
    wp.normalize's branch for smaller |q|, which returns a struct from two places and stops LLVM from
    vectorising a loop over samples (kernels/rollout_lanes.py); on CUDA wp.normalize itself, so the
    CUDA code is unchanged. The states reaching it have |q| near 1 (the controller normalises the
    measured quaternion and every integrator step renormalises)."""
    ...


@wp.func
def state_quat(x: vec13):
    return unit_quat(wp.quat(x[3], x[4], x[5], x[6]))


@wp.func
def current_flag(current: wp.vec3):
    """1 when the world current is non-zero: the ``has_current`` argument of the model functions."""
    if current[0] != 0.0 or current[1] != 0.0 or current[2] != 0.0:
        return 1
    return 0


@wp.func
def state_position(x: vec13):
    return wp.vec3(x[0], x[1], x[2])


@wp.func
def state_twist(x: vec13):
    return wp.spatial_vector(x[7], x[8], x[9], x[10], x[11], x[12])


@wp.func
def spatial_top(a: wp.spatial_vector):
    return wp.vec3(a[0], a[1], a[2])


@wp.func
def spatial_bottom(a: wp.spatial_vector):
    return wp.vec3(a[3], a[4], a[5])


@wp.func
def restoring_wrench(model: VehicleModel, q: wp.quat):
    """Gravity plus buoyancy as a body-frame wrench (N, N m) for body->world rotation ``q``."""
    # R(q)^T e_z: the third row of R(q)
    up_b = wp.vec3(2.0 * (q[0] * q[2] - q[1] * q[3]), 2.0 * (q[1] * q[2] + q[0] * q[3]), 1.0 - 2.0 * (q[0] * q[0] + q[1] * q[1]))
    m = wp.cross(model.r_b * model.buoyancy - model.r_g * model.weight, up_b)
    f = model.net_buoyancy * up_b
    return wp.spatial_vector(f[0], f[1], f[2], m[0], m[1], m[2])


@wp.func
def current_drag_about(model: VehicleModel, nu: wp.spatial_vector, v_c: wp.vec3, about: wp.spatial_vector):
    """The damping D(nu_r) nu_r with the current's share of its quadratic part linearised about the
    twist ``about``: ``D_lin nu_r + D_quad (|nu| nu) + D_quad (h(a) + h'(a) (nu - a))``, with
    ``h(n) = |n_r| n_r - |n| n`` per component (``n_r = n - [v_c; 0]``, ``v_c`` the body-frame current)
    and ``h'(a) = 2 (|a_r| - |a|)``. Exact at ``nu = about``; the vehicle's own quadratic drag (odd in nu)
    and the linear damping stay exact. See :func:`twist_acceleration_about`."""
    vc6 = wp.spatial_vector(v_c[0], v_c[1], v_c[2], 0.0, 0.0, 0.0)
    nu_r = nu - vc6
    a_r = about - vc6
    share = wp.cw_mul(wp.abs(a_r), a_r) - wp.cw_mul(wp.abs(about), about)
    share += wp.cw_mul(2.0 * (wp.abs(a_r) - wp.abs(about)), nu - about)
    quadratic = wp.cw_mul(wp.abs(nu), nu) + share
    if model.damping_diagonal != 0:
        return wp.cw_mul(model.damping_linear, nu_r) + wp.cw_mul(model.damping_quadratic, quadratic)
    return model.damping_linear_full * nu_r + model.damping_quadratic_full * quadratic


@wp.func
def twist_acceleration_about(
    model: VehicleModel, q: wp.quat, nu: wp.spatial_vector, tau: wp.spatial_vector, current: wp.vec3,
    disturbance: wp.spatial_vector, has_current: int, about: wp.spatial_vector, linearised: int,
):
    """:func:`twist_acceleration`; with ``linearised`` 1 (and a current) the current's share of the
    quadratic damping linearised about the twist ``about`` (:func:`current_drag_about`), the rollouts'
    model: there ``about`` is the noise-free plan's twist at the step, so that the sampled noise, which
    spreads the samples' velocities about it, cannot rectify the current's drag into a mean force (the
    drag of a still vehicle in a current is even in its velocity to second order: the samples of a plan
    that holds still would drift downstream on average, and the plan would hold upstream)."""
    v = spatial_top(nu)
    w = spatial_bottom(nu)
    v_c = wp.vec3()
    if has_current != 0:
        v_c = wp.quat_rotate_inv(q, current)
    v_r = v - v_c
    nu_r = wp.spatial_vector(v_r[0], v_r[1], v_r[2], w[0], w[1], w[2])
    a_rb = wp.spatial_vector()
    a_a = wp.spatial_vector()
    if model.diagonal != 0:
        a_rb = wp.cw_mul(model.mass_rb_diag, nu)
        a_a = wp.cw_mul(model.mass_added_diag, nu_r)
    else:
        a_rb = model.mass_rb * nu
        a_a = model.mass_added * nu_r
    a1_rb = spatial_top(a_rb)
    a1_a = spatial_top(a_a)
    a2 = spatial_bottom(a_rb) + spatial_bottom(a_a)
    c_lin = wp.cross(w, a1_rb + a1_a)
    c_ang = wp.cross(v, a1_rb) + wp.cross(v_r, a1_a) + wp.cross(w, a2)
    coriolis = wp.spatial_vector(c_lin[0], c_lin[1], c_lin[2], c_ang[0], c_ang[1], c_ang[2])
    damping = wp.spatial_vector()
    if has_current != 0 and linearised != 0:
        damping = current_drag_about(model, nu, v_c, about)
    elif model.damping_diagonal != 0:
        damping = wp.cw_mul(model.damping_linear + wp.cw_mul(model.damping_quadratic, wp.abs(nu_r)), nu_r)
    else:
        damping = model.damping_linear_full * nu_r + model.damping_quadratic_full * wp.cw_mul(wp.abs(nu_r), nu_r)
    rhs = tau - coriolis - damping + restoring_wrench(model, q)
    f_d = wp.quat_rotate_inv(q, spatial_top(disturbance))
    rhs += wp.spatial_vector(f_d[0], f_d[1], f_d[2], disturbance[3], disturbance[4], disturbance[5])
    if has_current != 0:
        dvc = -wp.cross(w, v_c)  # d/dt of the body-frame current
        rhs += model.mass_added * wp.spatial_vector(dvc[0], dvc[1], dvc[2], 0.0, 0.0, 0.0)
    if model.diagonal != 0:
        return wp.cw_mul(model.mass_inv_diag, rhs)
    return model.mass_inv * rhs


@wp.func
def twist_acceleration(
    model: VehicleModel, q: wp.quat, nu: wp.spatial_vector, tau: wp.spatial_vector, current: wp.vec3,
    disturbance: wp.spatial_vector, has_current: int,
):
    """Body-frame acceleration nu_dot (6) for unit quaternion ``q``, twist ``nu``, wrench ``tau``, world
    current ``current`` (m/s) and disturbance ``disturbance`` (world force N, body moment N m).

    ``has_current`` is :func:`current_flag` of ``current`` (0: the current terms are skipped), passed in
    so that a caller computes it once per current, and the CPU lanes rollout as a constant: a branch on
    data inside its lane loop would keep LLVM from vectorising it."""
    return twist_acceleration_about(model, q, nu, tau, current, disturbance, has_current, wp.spatial_vector(),
                                    0)  # fmt: skip


@wp.func
def state_derivative_about(
    model: VehicleModel, x: vec13, tau: wp.spatial_vector, current: wp.vec3, disturbance: wp.spatial_vector,
    has_current: int, about: wp.spatial_vector, linearised: int,
):
    """:func:`state_derivative` with ``about`` and ``linearised`` as :func:`twist_acceleration_about`."""
    q = state_quat(x)
    nu = state_twist(x)
    v = spatial_top(nu)
    w = spatial_bottom(nu)
    p_dot = wp.quat_rotate(q, v)
    q_dot = 0.5 * (q * wp.quat(w[0], w[1], w[2], 0.0))
    nu_dot = twist_acceleration_about(model, q, nu, tau, current, disturbance, has_current, about, linearised)
    return vec13(
        p_dot[0], p_dot[1], p_dot[2],
        q_dot[0], q_dot[1], q_dot[2], q_dot[3],
        nu_dot[0], nu_dot[1], nu_dot[2], nu_dot[3], nu_dot[4], nu_dot[5],
    )  # fmt: skip


@wp.func
def state_derivative(
    model: VehicleModel, x: vec13, tau: wp.spatial_vector, current: wp.vec3, disturbance: wp.spatial_vector,
    has_current: int,
):
    """x_dot (13) of state ``x`` under body wrench ``tau``, current and disturbance (see module doc);
    ``has_current`` as :func:`twist_acceleration`."""
    return state_derivative_about(model, x, tau, current, disturbance, has_current, wp.spatial_vector(), 0)


@wp.func
def normalize_state_quat(x: vec13):
    q = state_quat(x)
    y = x
    y[3] = q[0]
    y[4] = q[1]
    y[5] = q[2]
    y[6] = q[3]
    return y


@wp.func
def integrate_about(
    model: VehicleModel, x: vec13, tau: wp.spatial_vector, current: wp.vec3, disturbance: wp.spatial_vector,
    dt: float, method: int, has_current: int, about: wp.spatial_vector, linearised: int,
):
    """:func:`integrate` with ``about`` and ``linearised`` as :func:`twist_acceleration_about` (the same
    ``about`` in every stage of the step)."""
    k1 = state_derivative_about(model, x, tau, current, disturbance, has_current, about, linearised)
    if method == EULER:
        return normalize_state_quat(x + dt * k1)
    if method == RK2:
        k2 = state_derivative_about(model, x + dt * k1, tau, current, disturbance, has_current, about, linearised)
        return normalize_state_quat(x + (0.5 * dt) * (k1 + k2))
    k2 = state_derivative_about(model, x + (0.5 * dt) * k1, tau, current, disturbance, has_current, about, linearised)
    k3 = state_derivative_about(model, x + (0.5 * dt) * k2, tau, current, disturbance, has_current, about, linearised)
    k4 = state_derivative_about(model, x + dt * k3, tau, current, disturbance, has_current, about, linearised)
    return normalize_state_quat(x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4))


@wp.func
def integrate(
    model: VehicleModel, x: vec13, tau: wp.spatial_vector, current: wp.vec3, disturbance: wp.spatial_vector,
    dt: float, method: int, has_current: int,
):
    """One step of length ``dt`` (s) with ``method`` EULER, RK2 (Heun) or RK4; renormalises q.
    ``has_current``: :func:`current_flag` of ``current``."""
    return integrate_about(model, x, tau, current, disturbance, dt, method, has_current, wp.spatial_vector(), 0)


@wp.kernel
def derivative_kernel(
    model: VehicleModel,
    states: wp.array(dtype=vec13),
    wrenches: wp.array(dtype=wp.spatial_vector),
    currents: wp.array(dtype=wp.vec3),
    disturbances: wp.array(dtype=wp.spatial_vector),
    out: wp.array(dtype=vec13),
):
    i = wp.tid()
    c = currents[i]
    out[i] = state_derivative(model, states[i], wrenches[i], c, disturbances[i], current_flag(c))


@wp.kernel
def step_kernel(
    model: VehicleModel,
    states: wp.array(dtype=vec13),
    wrenches: wp.array(dtype=wp.spatial_vector),
    currents: wp.array(dtype=wp.vec3),
    disturbances: wp.array(dtype=wp.spatial_vector),
    dt: float,
    method: int,
    out: wp.array(dtype=vec13),
):
    i = wp.tid()
    c = currents[i]
    out[i] = integrate(model, states[i], wrenches[i], c, disturbances[i], dt, method, current_flag(c))
