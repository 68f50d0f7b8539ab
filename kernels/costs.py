"""MPPI costs: pose/velocity error, geodesic quaternion angle, terminal cost, obstacle distances and
the collision test of the vehicle's body (a set of spheres in the body frame)."""

import warp as wp

from .dynamics import VehicleModel, state_position, state_quat, state_twist, vec13

wp.set_module_options({"enable_backward": False})

CYLINDER = wp.constant(0)
SPHERE = wp.constant(1)


@wp.struct
class Obstacle:
    """A solid obstacle: CYLINDER from p1 to p2, or SPHERE centred at p1; radius in m."""

    kind: int
    p1: wp.vec3
    p2: wp.vec3
    radius: float


@wp.struct
class CostWeights:
    """Diagonal weights of e = [p - p_g (3); theta (1); nu - nu_g (6)] for stage and terminal costs."""

    stage_position: wp.vec3
    stage_angle: float
    stage_twist: wp.spatial_vector
    terminal_position: wp.vec3
    terminal_angle: float
    terminal_twist: wp.spatial_vector
    stage_tilt: float  # weight of |up(q) - up(q_goal)|^2, the tilt from the goal's, in the stage cost
    braking_force: wp.vec3  # per body axis (N): the force :func:`stopping_point` brakes with
    braking: float  # b in [0, 1]: the terminal position error is taken at :func:`stopping_point`; 0: at the state


@wp.func
def quat_angle(q: wp.quat, q_goal: wp.quat):
    """Geodesic angle (rad, in [0, pi]) between two unit quaternions, invariant to their sign.

    2 atan2(|vec(q_g^-1 q)|, |w(q_g^-1 q)|) equals arccos(2 <q, q_g>^2 - 1) but cannot produce NaN.
    """
    d = wp.mul(wp.quat_inverse(q_goal), q)
    s = wp.length(wp.vec3(d[0], d[1], d[2]))
    return 2.0 * wp.atan2(s, wp.abs(d[3]))


@wp.func
def weighted_error(x: vec13, goal: vec13, w_pos: wp.vec3, w_ang: float, w_twist: wp.spatial_vector):
    ep = state_position(x) - state_position(goal)
    th = quat_angle(state_quat(x), state_quat(goal))
    ev = state_twist(x) - state_twist(goal)
    return wp.dot(wp.cw_mul(w_pos, ep), ep) + w_ang * th * th + wp.dot(wp.cw_mul(w_twist, ev), ev)


@wp.func
def body_up(q: wp.quat):
    """The body's z axis in the world frame, R(q) e_z, of a unit quaternion."""
    return wp.vec3(2.0 * (q[0] * q[2] + q[1] * q[3]), 2.0 * (q[1] * q[2] - q[0] * q[3]), 1.0 - 2.0 * (q[0] * q[0] + q[1] * q[1]))


@wp.func
def stage_cost(x: vec13, goal: vec13, w: CostWeights):
    """The weighted stage error plus ``w.stage_tilt`` |up(q) - up(q_g)|^2 = (2 sin(tilt / 2))^2, the
    tilt (roll and pitch) away from the goal's, whatever the heading: the geodesic angle alone hardly
    sees a roll while a large yaw error remains."""
    d = body_up(state_quat(x)) - body_up(state_quat(goal))
    return weighted_error(x, goal, w.stage_position, w.stage_angle, w.stage_twist) + w.stage_tilt * wp.dot(d, d)


@wp.func
def braking_distance(v: float, mass: float, force: float, d_lin: float, d_quad: float):
    """Distance (m, signed like ``v``) that one body axis moving at ``v`` (m/s) covers while it brakes
    with ``force`` (N) against its mass (kg, rigid body plus added) and its drag d_lin |u| + d_quad u^2:

        s(v) = int_0^|v| mass u du / (force + d_lin u + d_quad u^2),

    by Simpson's rule on [0, |v|] (exact without drag; within 1 % of the integral for the shipped
    vehicles up to their top speeds)."""
    a = wp.abs(v)
    h = 0.5 * a
    mid = mass * h / (force + d_lin * h + d_quad * h * h)
    end = mass * a / (force + d_lin * a + d_quad * a * a)
    return wp.where(v < 0.0, -1.0, 1.0) * a * (4.0 * mid + end) / 6.0


@wp.func
def stopping_point(model: VehicleModel, x: vec13, w: CostWeights):
    """The position of state ``x`` plus ``w.braking`` (b in [0, 1]) times the distance it covers if each
    linear body axis brakes at once with ``w.braking_force`` against the model's drag
    (:func:`braking_distance`, axes decoupled, attitude held; b = 1: where it comes to rest): the
    position :func:`terminal_cost` scores with b > 0, so that a horizon which ends short of the goal,
    or at it, at a speed the vehicle cannot shed in time costs (that fraction of) what it would
    overshoot by (a cost-to-go the plain terminal position misses when the horizon is shorter than the
    time to stop)."""
    nu = state_twist(x)
    m = model.mass_rb_diag + model.mass_added_diag
    f = w.braking_force
    dl = model.damping_linear
    dq = model.damping_quadratic
    s = wp.vec3(
        braking_distance(nu[0], m[0], f[0], dl[0], dq[0]),
        braking_distance(nu[1], m[1], f[1], dl[1], dq[1]),
        braking_distance(nu[2], m[2], f[2], dl[2], dq[2]),
    )
    return state_position(x) + wp.quat_rotate(state_quat(x), w.braking * s)


@wp.func
def terminal_cost(x: vec13, goal: vec13, w: CostWeights, model: VehicleModel):
    """phi(x_T): the weighted terminal error, its position term taken at :func:`stopping_point` when
    ``w.braking`` > 0 (``model``: the rollout's, corrected, model)."""
    y = x
    if w.braking != 0.0:
        p = stopping_point(model, x, w)
        y[0] = p[0]
        y[1] = p[1]
        y[2] = p[2]
    return weighted_error(y, goal, w.terminal_position, w.terminal_angle, w.terminal_twist)


@wp.func
def obstacle_distance(ob: Obstacle, p: wp.vec3):
    """Distance (m) from point p to the solid obstacle; negative inside (minus the penetration depth)."""
    if ob.kind == SPHERE:
        return wp.length(p - ob.p1) - ob.radius
    e = ob.p2 - ob.p1
    length = wp.length(e)
    a = e / length
    d = p - ob.p1
    s = wp.dot(d, a)
    rho = wp.length(d - s * a)
    ds = wp.max(wp.max(-s, s - length), 0.0)
    dr = wp.max(rho - ob.radius, 0.0)
    if ds > 0.0 or dr > 0.0:
        return wp.sqrt(ds * ds + dr * dr)
    return -wp.min(wp.min(ob.radius - rho, s), length - s)


@wp.func
def sphere_center(p: wp.vec3, q: wp.quat, sphere: wp.vec4):
    """World position (m) of the centre of a body sphere (centre xyz in body FLU, radius w) of the
    vehicle at position ``p`` with attitude ``q`` (``state_position`` and ``state_quat`` of its state);
    shared by :func:`collision_depth` and the CPU lanes rollout."""
    return p + wp.quat_rotate(q, wp.vec3(sphere[0], sphere[1], sphere[2]))


@wp.func
def collision_depth(obstacles: wp.array(dtype=Obstacle), count: int, body: wp.array(dtype=wp.vec4), x: vec13):
    """Largest overlap (m) of a body sphere (centre xyz in body FLU, radius w; m) of the vehicle in state
    ``x`` with one of the first ``count`` obstacles: radius minus distance, >= 0 when they touch (a
    collision), -inf without obstacles."""
    depth = float(-wp.inf)
    if count == 0:
        return depth
    p = state_position(x)
    q = state_quat(x)
    for i in range(body.shape[0]):
        s = body[i]
        c = sphere_center(p, q, s)
        for j in range(count):
            depth = wp.max(depth, s[3] - obstacle_distance(obstacles[j], c))
    return depth


@wp.kernel
def obstacle_distance_kernel(
    obstacles: wp.array(dtype=Obstacle), points: wp.array(dtype=wp.vec3), out: wp.array2d(dtype=float)
):
    i, j = wp.tid()
    out[i, j] = obstacle_distance(obstacles[j], points[i])
