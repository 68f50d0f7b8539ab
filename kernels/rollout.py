"""The one-launch MPPI rollout: noise, integration and cost of every sampled trajectory."""

import warp as wp

from .costs import CostWeights, Obstacle, collision_depth, stage_cost, terminal_cost
from .dynamics import (
    ModelCorrection, VehicleModel, corrected_model, current_flag, integrate, integrate_about, model_current,
    state_position, state_quat, state_twist, vec13,
)  # fmt: skip
from .terrain import World, altitude_cost, altitude_goal, body_world_depth
from .thrusters import ThrusterSpace, slot_wrench, thruster_columns, thruster_matrix

# CUDA only (Warp ignores it for CPU builds): approximate division, square root and logarithm. The
# rollout of K = 2000 samples is latency-bound on a GPU; this takes a command from 0.131 to 0.097 ms on
# an H100. Infinities (collisions) and the isfinite checks of reduce.py are unaffected.
wp.set_module_options({"fast_math": True, "enable_backward": False})


ESCAPE_STEP = wp.constant(100.0)  # escape cost per step lost to a collision (m of overlap ranks within a step)


@wp.struct
class Sampling:
    """Sampling and action parameters of one environment's rollouts (actions normalised to [-1, 1])."""

    noise_std: wp.spatial_vector  # per-axis std of eps, normalised units
    control_weight: wp.spatial_vector  # lambda * Sigma^-1 = temperature / noise_std^2
    action_scale: wp.spatial_vector  # physical wrench per unit action (N, N m)
    dt: float  # s
    method: int  # integrator id
    noise_correlation: wp.spatial_vector  # a per axis: eps_t = a eps_t-1 + sqrt(1 - a^2) w_t (0: white)
    noise_innovation: wp.spatial_vector  # sqrt(1 - a^2) per axis


@wp.func
def centered_normal_quantile(q: float):
    """Inverse standard-normal CDF at p = 0.5 + q, q in (-0.5, 0.5): Wichura's AS241 PPND7
    (|error| < 1e-6). Taking q keeps the tail argument 0.5 - |q| exact in float32 near p = 1.

    The central 85 % needs one rational polynomial and no transcendental function.
    """
    if wp.abs(q) <= 0.425:
        r = 0.180625 - q * q
        num = ((59.109374720 * r + 159.29113202) * r + 50.434271938) * r + 3.3871327179
        den = ((67.187563600 * r + 78.757757664) * r + 17.895169469) * r + 1.0
        return q * num / den
    r = wp.sqrt(-wp.log(0.5 - wp.abs(q)))
    z = float(0.0)
    if r <= 5.0:
        r -= 1.6
        z = (((0.17023821103 * r + 1.3067284816) * r + 2.7568153900) * r + 1.4234372777) / (
            (0.12021132975 * r + 0.73700164250) * r + 1.0
        )
    else:
        r -= 5.0
        z = (((0.017337203997 * r + 0.42868294337) * r + 3.0812263860) * r + 6.6579051150) / (
            (0.012258202635 * r + 0.24197894225) * r + 1.0
        )
    if q < 0.0:
        z = -z
    return z


@wp.func
def sample_noise(seed: int, sample: int, step: int, horizon: int, std: wp.spatial_vector):
    """eps[sample, step]: six normals keyed by (seed, sample, step) by inversion of uniform draws."""
    rng = wp.rand_init(seed, sample * horizon + step)
    z = wp.spatial_vector()
    for i in range(6):
        # randf is a multiple of 2^-24 in [0, 1 - 2^-24]: q is exact and lies in [-0.5 + 2^-25, 0.5 - 2^-25]
        z[i] = centered_normal_quantile((wp.randf(rng) - 0.5) + 2.9802322e-8)
    return wp.cw_mul(z, std)


@wp.func
def coloured_noise(white: wp.spatial_vector, previous: wp.spatial_vector, sampling: Sampling, step: int):
    """eps_t of the first-order low-pass (AR(1)) noise of ``sampling``: a eps_t-1 + sqrt(1 - a^2) w_t
    per axis (a = ``noise_correlation``), from the white draw w_t = ``white`` (std noise_std) and
    eps_t-1 = ``previous``; eps_0 = w_0, so that every step has the std noise_std. With a = 0 it is
    ``white`` bit for bit."""
    gain = wp.where(step == 0, wp.spatial_vector(1.0, 1.0, 1.0, 1.0, 1.0, 1.0), sampling.noise_innovation)
    return wp.cw_mul(sampling.noise_correlation, previous) + wp.cw_mul(gain, white)


@wp.func
def sample_noise_part(seed: int, sample: int, step: int, horizon: int, std: wp.spatial_vector, count: int):
    """:func:`sample_noise` with only the first ``count`` (<= 6) normals drawn, the others 0 (the
    thruster space's last slot, past the vehicle's thrusters)."""
    rng = wp.rand_init(seed, sample * horizon + step)
    z = wp.spatial_vector()
    for i in range(6):
        if i < count:
            z[i] = centered_normal_quantile((wp.randf(rng) - 0.5) + 2.9802322e-8)
    return wp.cw_mul(z, std)


@wp.kernel
def normal_quantile_kernel(q: wp.array(dtype=float), out: wp.array(dtype=float)):
    i = wp.tid()
    out[i] = centered_normal_quantile(q[i])


@wp.func
def clip_action(a: wp.spatial_vector):
    out = a
    for i in range(6):
        out[i] = wp.clamp(a[i], -1.0, 1.0)
    return out


@wp.func
def sample_step(
    model: VehicleModel,
    weights: CostWeights,
    sampling: Sampling,
    x: vec13,
    goal: vec13,
    u_mean: wp.spatial_vector,
    eps: wp.spatial_vector,
    current: wp.vec3,
    disturbance: wp.spatial_vector,
    method: int,
    has_current: int,
    about: wp.spatial_vector,
):
    """One step of one sample: the action u_mean + eps (clipped, scaled), the state integrated over
    ``sampling.dt`` with integrator ``method`` (the current's drag linearised about the twist
    ``about``, the noise-free plan's at the step: :func:`~kernels.dynamics.twist_acceleration_about`),
    and the stage plus control cost
    q(x_t+1, goal) + lambda u_mean^T Sigma^-1 eps, ``goal`` the reference of the step. Returns
    (x_t+1, cost).

    Shared by :func:`rollout_kernel` and the CPU lanes driver (kernels/rollout_lanes.py), which passes
    ``method`` (``sampling.method``) and ``has_current`` (:func:`~kernels.dynamics.current_flag` of
    ``current``) as constants, so that one integrator and one current branch are inlined into its
    vectorised lane loop. The altitude rule's change of the stage cost is added after it
    (:func:`~kernels.terrain.altitude_cost`)."""
    tau = wp.cw_mul(clip_action(u_mean + eps), sampling.action_scale)
    y = integrate_about(model, x, tau, current, disturbance, sampling.dt, method, has_current, about, 1)
    c = stage_cost(y, goal, weights) + wp.dot(wp.cw_mul(sampling.control_weight, u_mean), eps)
    return y, c


@wp.struct
class RolloutInputs:
    """Everything a rollout launch reads and writes, shared by :func:`rollout_kernel` and the CPU lanes
    driver (kernels/rollout_lanes.py), so that the two cannot drift apart. Per environment (leading
    dimension E): ``weights[e]``, ``sampling[e]``, the state ``x0[e]``, the reference
    ``reference[e, t]`` (the desired state after step t, kernels/reference.py), the plan
    ``plan[e, :]``, the noise seed ``seed[e]``, ``current[e]`` (world, m/s), ``disturbance[e]``
    (world force N, body moment N m), ``correction[e]`` (the damping and current corrections the
    estimator learnt, added to the model's, :func:`~kernels.dynamics.corrected_model` and
    :func:`~kernels.dynamics.model_current`) and the first ``obstacle_count[e]`` obstacles of
    ``obstacles[e, :]``, the ``altitude[e]`` (m above the seafloor, NaN: none) its reference asks
    for; the model, the ``body`` spheres and the ``world`` (seafloor and distance grids,
    kernels/terrain.py) are shared. Outputs: costs[e, k],
    noise[e, :, k], collided[e, k], escape[e, k] and, if ``store_positions``, positions[e, k, 0..T].

    Action space (kernels/thrusters.py): ``slots`` 0 samples the body wrench (six normalised
    components, scaled by ``sampling[e].action_scale``); ``slots`` S >= 1 samples one command per
    thruster of ``thrusters``, S six-vectors per step (the plan and the noise then hold T S entries per
    environment, step t's slot j at t S + j), with noise std ``action_std[e, j]``, control weight
    ``action_weight[e, j]`` and health ``health[e, i]`` of thruster i."""

    model: VehicleModel
    weights: wp.array(dtype=CostWeights)
    sampling: wp.array(dtype=Sampling)
    x0: wp.array(dtype=vec13)
    reference: wp.array2d(dtype=vec13)
    plan: wp.array2d(dtype=wp.spatial_vector)
    seed: wp.array(dtype=int)
    current: wp.array(dtype=wp.vec3)
    disturbance: wp.array(dtype=wp.spatial_vector)
    correction: wp.array(dtype=ModelCorrection)
    obstacles: wp.array2d(dtype=Obstacle)
    obstacle_count: wp.array(dtype=int)
    body: wp.array(dtype=wp.vec4)
    store_positions: int
    costs: wp.array2d(dtype=float)
    noise: wp.array3d(dtype=wp.spatial_vector)
    collided: wp.array2d(dtype=int)
    escape: wp.array2d(dtype=float)
    positions: wp.array3d(dtype=wp.vec3)
    world: World
    altitude: wp.array(dtype=float)
    slots: int
    thrusters: ThrusterSpace
    action_std: wp.array2d(dtype=wp.spatial_vector)
    action_weight: wp.array2d(dtype=wp.spatial_vector)
    health: wp.array2d(dtype=float)
    nominal: wp.array2d(dtype=vec13)  # (E, T + 1) the noise-free plan from x0 (plan_rollout_kernel, launched first)


@wp.func
def thruster_step(
    model: VehicleModel,
    weights: CostWeights,
    sampling: Sampling,
    forward: thruster_matrix,
    reverse: thruster_matrix,
    x: vec13,
    goal: vec13,
    u0: wp.spatial_vector,
    u1: wp.spatial_vector,
    u2: wp.spatial_vector,
    e0: wp.spatial_vector,
    e1: wp.spatial_vector,
    e2: wp.spatial_vector,
    w0: wp.spatial_vector,
    w1: wp.spatial_vector,
    w2: wp.spatial_vector,
    slots: int,
    last: int,
    current: wp.vec3,
    disturbance: wp.spatial_vector,
    method: int,
    has_current: int,
    about: wp.spatial_vector,
):
    """:func:`sample_step` of the thruster space: slots u_j + e_j (j < ``slots``, at most 3) through
    the thruster columns (kernels/thrusters.py) to the wrench, the state integrated over
    ``sampling.dt``, and the stage plus control cost q(x_t+1, goal) + sum_j (w_j u_j) . e_j. Returns
    (x_t+1, cost)."""
    tau = slot_wrench(forward, reverse, u0 + e0, 0, wp.where(slots > 1, 6, last))
    ctrl = wp.dot(wp.cw_mul(w0, u0), e0)
    if slots > 1:
        tau = tau + slot_wrench(forward, reverse, u1 + e1, 1, wp.where(slots > 2, 6, last))
        ctrl = ctrl + wp.dot(wp.cw_mul(w1, u1), e1)
    if slots > 2:
        tau = tau + slot_wrench(forward, reverse, u2 + e2, 2, last)
        ctrl = ctrl + wp.dot(wp.cw_mul(w2, u2), e2)
    y = integrate_about(model, x, tau, current, disturbance, sampling.dt, method, has_current, about, 1)
    return y, stage_cost(y, goal, weights) + ctrl


@wp.kernel
def rollout_kernel(args: RolloutInputs, sample_offset: int):
    """Sample k of environment e: S_ek = sum_t [q_e(x_t+1, r_et) + lambda_e U_et^T Sigma_e^-1 eps_ekt]
    + phi_e(x_T, r_e,T-1), with r_et the reference of step t; +inf on collision, and then escape[e, k]
    = ESCAPE_STEP (T - t_hit) + overlap (m) at the hit, the cost the reduction ranks samples by when
    none of them is collision-free (0 otherwise).

    E environments of K samples each (see :class:`RolloutInputs`): thread i handles the flat sample
    index i + ``sample_offset`` = e K + k (several launches may split the E K samples). A sample stops
    at its first collision of a body sphere with an obstacle, the seafloor or a distance grid; its
    noise is zero after the collision and its positions are held at the collision point.
    The noise eps_ekt is :func:`coloured_noise` of the white draws of :func:`sample_noise` (white
    itself with a zero ``noise_correlation``).
    """
    i = wp.tid() + sample_offset
    n = args.costs.shape[1]
    e = i // n
    k = i - e * n
    slots = args.slots
    per_step = wp.max(slots, 1)
    horizon = args.plan.shape[1] // per_step
    w = args.weights[e]
    sp = args.sampling[e]
    x = args.x0[e]
    s = args.seed[e]
    c = model_current(args.current[e], args.correction[e])
    d = args.disturbance[e]
    model = corrected_model(args.model, args.correction[e])
    has_c = current_flag(c)
    env_obstacles = args.obstacles[e]
    n_obstacles = args.obstacle_count[e]
    altitude = args.altitude[e]
    follow = args.world.has_seafloor
    total = float(0.0)
    hit = int(0)
    esc = float(0.0)
    forward = thruster_matrix()
    reverse = thruster_matrix()
    if slots > 0:
        forward = thruster_columns(args.thrusters, args.health, e, True)
        reverse = thruster_columns(args.thrusters, args.health, e, False)
    if args.store_positions != 0:
        args.positions[e, k, 0] = state_position(x)
    eps = wp.spatial_vector()
    for t in range(horizon):
        g = args.reference[e, t]
        about = state_twist(args.nominal[e, t])
        step_cost = float(0.0)
        if slots == 0:
            eps = coloured_noise(sample_noise(s, k, t, horizon, sp.noise_std), eps, sp, t)
            args.noise[e, t, k] = eps
            x, step_cost = sample_step(model, w, sp, x, g, args.plan[e, t], eps, c, d, sp.method, has_c, about)
        else:
            u = wp.spatial_vector()
            ep = wp.spatial_vector()
            u1 = u
            u2 = u
            e1 = u
            e2 = u
            w1 = u
            w2 = u
            last = args.thrusters.count - 6 * (slots - 1)  # thrusters in the last slot
            ep = sample_noise_part(s, k, t * slots, horizon * slots, args.action_std[e, 0], wp.where(slots > 1, 6, last))
            args.noise[e, t * slots, k] = ep
            u = args.plan[e, t * slots]
            if slots > 1:
                e1 = sample_noise_part(s, k, t * slots + 1, horizon * slots, args.action_std[e, 1],
                                       wp.where(slots > 2, 6, last))  # fmt: skip
                args.noise[e, t * slots + 1, k] = e1
                u1 = args.plan[e, t * slots + 1]
                w1 = args.action_weight[e, 1]
            if slots > 2:
                e2 = sample_noise_part(s, k, t * slots + 2, horizon * slots, args.action_std[e, 2], last)
                args.noise[e, t * slots + 2, k] = e2
                u2 = args.plan[e, t * slots + 2]
                w2 = args.action_weight[e, 2]
            x, step_cost = thruster_step(model, w, sp, forward, reverse, x, g, u, u1, u2, ep, e1, e2,
                                         args.action_weight[e, 0], w1, w2, slots, last, c, d, sp.method, has_c,
                                         about)  # fmt: skip
        p = state_position(x)
        if args.store_positions != 0:
            args.positions[e, k, t + 1] = p
        total += step_cost
        if follow != 0:
            total += altitude_cost(args.world, w.stage_position[2], x, g, altitude)
        depth = wp.max(
            collision_depth(env_obstacles, n_obstacles, args.body, x),
            body_world_depth(args.world, args.body, p, state_quat(x)),
        )
        if depth >= 0.0:
            hit = 1
            esc = ESCAPE_STEP * float(horizon - t) + depth
            for r in range((t + 1) * per_step, horizon * per_step):
                args.noise[e, r, k] = wp.spatial_vector()
            if args.store_positions != 0:
                for r in range(t + 2, horizon + 1):
                    args.positions[e, k, r] = p
            break
    if hit == 0:
        g_end = args.reference[e, horizon - 1]
        if follow != 0:
            g_end = altitude_goal(args.world, g_end, state_position(x), altitude)
        total += terminal_cost(x, g_end, w, model)
        if not wp.isfinite(total):  # overflow: the worst escape cost
            esc = ESCAPE_STEP * float(horizon + 1)
    else:
        total = wp.inf
    args.costs[e, k] = total
    args.collided[e, k] = hit
    args.escape[e, k] = esc


@wp.kernel
def plan_rollout_kernel(
    model: VehicleModel,
    sampling: wp.array(dtype=Sampling),
    x0: wp.array(dtype=vec13),
    plan: wp.array2d(dtype=wp.spatial_vector),
    current: wp.array(dtype=wp.vec3),
    disturbance: wp.array(dtype=wp.spatial_vector),
    correction: wp.array(dtype=ModelCorrection),
    thrusters: ThrusterSpace,
    health: wp.array2d(dtype=float),
    slots: int,
    env_offset: int,
    states: wp.array2d(dtype=vec13),
):
    """The noise-free plan of environment e = thread + ``env_offset`` integrated from x0[e]:
    states[e, 0..T] (launch with dim = E and offset 0 for all, or dim = 1 for environment e). A
    wrench-space plan (``slots`` 0) is one normalised wrench per step; a thruster-space plan is
    ``slots`` six-vectors of thruster commands per step, mapped with ``health`` (kernels/thrusters.py)."""
    e = wp.tid() + env_offset
    sp = sampling[e]
    x = x0[e]
    c = model_current(current[e], correction[e])
    has_c = current_flag(c)
    m = corrected_model(model, correction[e])
    per_step = wp.max(slots, 1)
    forward = thruster_matrix()
    reverse = thruster_matrix()
    if slots > 0:
        forward = thruster_columns(thrusters, health, e, True)
        reverse = thruster_columns(thrusters, health, e, False)
    states[e, 0] = x
    for t in range(plan.shape[1] // per_step):
        tau = wp.spatial_vector()
        if slots == 0:
            tau = wp.cw_mul(clip_action(plan[e, t]), sp.action_scale)
        else:
            for j in range(slots):
                tau = tau + slot_wrench(forward, reverse, plan[e, t * slots + j], j, 6)
        x = integrate(m, x, tau, c, disturbance[e], sp.dt, sp.method, has_c)
        states[e, t + 1] = x
