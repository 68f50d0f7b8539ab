"""CPU rollout driver: LANES samples per thread, so that LLVM's loop vectoriser runs them in SIMD lanes.

Warp's CPU backend runs one thread per iteration of a loop of scalar code, which leaves the vector units
idle. Here one thread holds the states of LANES samples of one environment as structure-of-arrays
locals (``X[c, l]``: component c of lane l) and calls the scalar per-sample functions that the CUDA
kernel (:func:`kernels.rollout.rollout_kernel`) calls, :func:`~kernels.rollout.sample_noise`,
:func:`~kernels.rollout.coloured_noise`, :func:`~kernels.rollout.sample_step`, :func:`~kernels.costs.sphere_center`,
:func:`~kernels.costs.obstacle_distance` (the overlap of :func:`~kernels.costs.collision_depth`) and
:func:`~kernels.costs.terminal_cost`, once per lane in a
plain ``for l in range(LANES)`` loop. LLVM turns those loops into 8-wide (AVX2, AVX-512 on Intel) or
16-wide (AVX-512 on Zen 4) vector code. The results are the scalar kernel's, bit for bit.

What keeps the lane loops vectorised (the vectoriser gives up silently otherwise; tests/test_lanes.py
fails instead):

* every branch that is the same for all samples is a compile-time constant: the integrator and
  ``has_current`` (passed to sample_step as literals, so that LLVM inlines one integrator and one
  current branch) and the model's ``diagonal`` and ``damping_diagonal`` flags (written over the
  launch's struct) are constants of the kernel, one kernel per combination, each its own Warp
  module, built on first use. ``has_current`` is a property of an environment's current (data): a
  kernel skips the groups of environments whose current does not match its own, and the controller
  launches the kernel of each flag that its environments' currents have;
* one call of sample_step per kernel: LLVM inlines a static function with one call site whatever
  its size, but two calls of the RK4 step (a lane loop per has_current in one kernel) were left out
  of line, which leaves the loop scalar;
* no inner loop of unknown trip count inside a lane loop: body spheres and obstacles are looped
  outside the lane loops;
* no branch in the model that returns a struct from two places (dynamics.unit_quat, not wp.normalize);
* ``max_unroll`` below LANES, so that Warp emits the lane loops as loops, not LANES copies;
* optimization level 2 (at 3, sample_step is not inlined and its lane loop stays scalar).

Library calls (atan2 in the cost's angle, log in the noise's tail) do not stop it: LLVM calls them once
per lane from the vector loop.
"""

import warp as wp

from .costs import obstacle_distance, sphere_center, terminal_cost
from .dynamics import corrected_model, current_flag, model_current, state_position, state_quat, state_twist, vec13
from .rollout import (
    ESCAPE_STEP, RolloutInputs, coloured_noise, sample_noise, sample_noise_part, sample_step, thruster_step,
)
from .terrain import altitude_cost, altitude_goal, grid_distance, in_grid, seafloor_distance
from .thrusters import thruster_columns

LANES = 16  # samples per thread: a multiple of the vector width (8 floats in ymm, 16 in zmm)

LIVE = wp.constant(0)
COLLIDED = wp.constant(1)
INACTIVE = wp.constant(2)  # a lane past the environment's K samples

MODULE_OPTIONS = {"optimization_level": 2, "enable_backward": False}

_kernels = {}


def groups(samples: int, lanes: int = LANES) -> int:
    """Threads (groups of ``lanes`` samples) per environment of ``samples`` samples."""
    return (samples + lanes - 1) // lanes


def rollout_lanes_kernel(method: int, diagonal: int, damping_diagonal: int, has_current: int, follow: int = 0,
                         thrusters: int = 0) -> wp.Kernel:  # fmt: skip
    """The lanes rollout kernel for integrator ``method``, a model with these ``diagonal`` and
    ``damping_diagonal`` flags and the environments whose current_flag is ``has_current``, with
    ``follow``: the altitude rule of the reference (the world has a seafloor), and the action space
    (``thrusters`` 0: the wrench; n: one command per thruster of n, kernels/thrusters.py); built on
    first use."""
    key = (int(method), int(diagonal != 0), int(damping_diagonal != 0), int(has_current != 0), int(follow != 0),
           int(thrusters))  # fmt: skip
    if key not in _kernels:
        _kernels[key] = make_kernel(*key[:5], thrusters=key[5])
    return _kernels[key]


def make_kernel(
    method: int, diagonal: int, damping_diagonal: int, has_current: int, follow: int = 0, lanes: int = LANES,
    extra_cpu_flags: str = "", thrusters: int = 0,
):
    """A new lanes kernel in a Warp module of its own; ``extra_cpu_flags`` are appended to Warp's CPU
    compiler flags (tests/test_lanes.py asks for LLVM's vectoriser remarks).

    Launch with rollout_kernel's arguments (a :class:`~kernels.rollout.RolloutInputs`), ``group_offset``
    in place of ``sample_offset``: thread i
    handles group g = i + group_offset of the E ceil(K / lanes) groups, environment e = g // ceil(K / lanes),
    samples k = lanes (g - e ceil(K / lanes)) + l, l < lanes, k < K, if current_flag(current[e]) is
    ``has_current`` (nothing otherwise). ``model`` and the samplings must have the flags and integrator
    the kernel was made for; ``follow`` only with a world that has a seafloor (the altitude rule,
    :func:`~kernels.terrain.altitude_goal`, with each environment's ``altitude``).
    In the thruster space (``thrusters`` n > 0) ``args.thrusters`` must have n thrusters and
    ``args.slots`` be ceil(n / 6) (its lanes call :func:`~kernels.rollout.thruster_step` in place of
    sample_step).
    """
    LANES = lanes  # noqa: N806 (a constant of the kernel)
    SLOTS = -(-int(thrusters) // 6)  # noqa: N806
    PER_STEP = max(SLOTS, 1)  # noqa: N806
    LAST = int(thrusters) - 6 * (SLOTS - 1)  # noqa: N806 (thrusters in the last slot)
    COUNTS = [6 if j < SLOTS - 1 else LAST for j in range(3)]  # noqa: N806 (normals drawn per slot)
    lane_states = wp.types.matrix(shape=(13, LANES), dtype=float)
    lane_actions = wp.types.matrix(shape=(6, LANES), dtype=float)
    lane_points = wp.types.matrix(shape=(3, LANES), dtype=float)
    lane_floats = wp.types.vector(length=LANES, dtype=float)
    lane_ints = wp.types.vector(length=LANES, dtype=int)
    options = {**MODULE_OPTIONS, "max_unroll": min(LANES - 1, 16)}
    if extra_cpu_flags:
        flags = wp.config.cpu_compiler_flags if wp.config.cpu_compiler_flags is not None else "-march=native"
        options["cpu_compiler_flags"] = f"{flags} {extra_cpu_flags}"

    @wp.kernel(module="unique", module_options=options)
    def rollout_lanes_kernel(args: RolloutInputs, group_offset: int):
        """rollout_kernel for the samples of group wp.tid() + group_offset (see make_kernel)."""
        n = args.costs.shape[1]
        per_env = (n + LANES - 1) // LANES
        grp = wp.tid() + group_offset
        e = grp // per_env
        base = (grp - e * per_env) * LANES
        c = model_current(args.current[e], args.correction[e])  # the known current and the estimate
        if current_flag(c) != has_current:
            return  # the other kernel's environment
        model = corrected_model(args.model, args.correction[e])  # the environment's damping correction
        # constants of this kernel: the branches on them fold away inside the lane loops
        model.diagonal = diagonal
        model.damping_diagonal = damping_diagonal
        horizon = args.plan.shape[1] // PER_STEP
        w = args.weights[e]
        sp = args.sampling[e]
        x = args.x0[e]
        s = args.seed[e]
        d = args.disturbance[e]
        env_obstacles = args.obstacles[e]
        n_obstacles = args.obstacle_count[e]
        world = args.world
        altitude = args.altitude[e]
        check_world = world.has_seafloor != 0 or world.grid_count > 0
        body = args.body
        store_positions = args.store_positions
        positions = args.positions
        noise = args.noise
        X = lane_states()  # state component i of lane l
        E = lane_actions()  # noise of the step (of the previous step until it is drawn; slot 0 in the thruster space)
        E1 = lane_actions()  # the thruster space's slots 1 and 2
        E2 = lane_actions()
        C = lane_points()  # a body sphere's centre
        total = lane_floats()
        depth = lane_floats()  # the step's largest overlap of a body sphere with an obstacle
        esc = lane_floats()  # escape cost, 0 without a collision
        hit = lane_ints()
        for l in range(LANES):
            for i in range(13):
                X[i, l] = x[i]
            if base + l >= n:
                hit[l] = INACTIVE
            elif store_positions != 0:
                positions[e, base + l, 0] = wp.vec3(x[0], x[1], x[2])
        forward = thruster_columns(args.thrusters, args.health, e, True)  # thruster space only
        reverse = thruster_columns(args.thrusters, args.health, e, False)
        for t in range(horizon):
            g = args.reference[e, t]
            about = state_twist(args.nominal[e, t])  # the noise-free plan's twist: the current's drag's linearisation
            if wp.static(SLOTS == 0):
                u_mean = args.plan[e, t]
                # the step of every lane: noise, action, integration, stage cost (vectorised)
                for l in range(LANES):
                    previous = wp.spatial_vector(E[0, l], E[1, l], E[2, l], E[3, l], E[4, l], E[5, l])
                    eps = coloured_noise(sample_noise(s, base + l, t, horizon, sp.noise_std), previous, sp, t)
                    xl = vec13(
                        X[0, l], X[1, l], X[2, l], X[3, l], X[4, l], X[5, l], X[6, l],
                        X[7, l], X[8, l], X[9, l], X[10, l], X[11, l], X[12, l],
                    )  # fmt: skip
                    y, cost = sample_step(model, w, sp, xl, g, u_mean, eps, c, d, method, has_current, about)
                    live = hit[l] == LIVE
                    for i in range(13):
                        X[i, l] = wp.where(live, y[i], xl[i])  # a collided lane holds its state
                    for i in range(6):
                        E[i, l] = eps[i]
                    total[l] = wp.where(live, total[l] + cost, total[l])
            else:
                # the thruster space: SLOTS six-vectors of thruster commands per step
                zero = wp.spatial_vector()
                u0 = args.plan[e, t * PER_STEP]
                u1 = zero
                u2 = zero
                w0 = args.action_weight[e, 0]
                w1 = zero
                w2 = zero
                std0 = args.action_std[e, 0]
                std1 = zero
                std2 = zero
                if wp.static(SLOTS > 1):
                    u1 = args.plan[e, t * PER_STEP + 1]
                    w1 = args.action_weight[e, 1]
                    std1 = args.action_std[e, 1]
                if wp.static(SLOTS > 2):
                    u2 = args.plan[e, t * PER_STEP + 2]
                    w2 = args.action_weight[e, 2]
                    std2 = args.action_std[e, 2]
                for l in range(LANES):
                    ep0 = sample_noise_part(s, base + l, t * PER_STEP, horizon * PER_STEP, std0, wp.static(COUNTS[0]))
                    ep1 = zero
                    ep2 = zero
                    if wp.static(SLOTS > 1):
                        ep1 = sample_noise_part(s, base + l, t * PER_STEP + 1, horizon * PER_STEP, std1,
                                                wp.static(COUNTS[1]))  # fmt: skip
                    if wp.static(SLOTS > 2):
                        ep2 = sample_noise_part(s, base + l, t * PER_STEP + 2, horizon * PER_STEP, std2,
                                                wp.static(COUNTS[2]))  # fmt: skip
                    xl = vec13(
                        X[0, l], X[1, l], X[2, l], X[3, l], X[4, l], X[5, l], X[6, l],
                        X[7, l], X[8, l], X[9, l], X[10, l], X[11, l], X[12, l],
                    )  # fmt: skip
                    y, cost = thruster_step(model, w, sp, forward, reverse, xl, g, u0, u1, u2, ep0, ep1, ep2,
                                            w0, w1, w2, SLOTS, LAST, c, d, method, has_current, about)  # fmt: skip
                    live = hit[l] == LIVE
                    for i in range(13):
                        X[i, l] = wp.where(live, y[i], xl[i])  # a collided lane holds its state
                    for i in range(6):
                        E[i, l] = ep0[i]
                        E1[i, l] = ep1[i]
                        E2[i, l] = ep2[i]
                    total[l] = wp.where(live, total[l] + cost, total[l])
            if follow != 0:  # the altitude rule's change of the stage cost (its own loop: the step's stays vectorised)
                for l in range(LANES):
                    xl = vec13(
                        X[0, l], X[1, l], X[2, l], X[3, l], X[4, l], X[5, l], X[6, l],
                        X[7, l], X[8, l], X[9, l], X[10, l], X[11, l], X[12, l],
                    )  # fmt: skip
                    extra = altitude_cost(world, w.stage_position[2], xl, g, altitude)
                    total[l] = wp.where(hit[l] == LIVE, total[l] + extra, total[l])
            # outputs: the noise of lanes live at the step's start (zero after a collision), positions
            # (held after a collision)
            for l in range(LANES):
                if hit[l] == LIVE:
                    noise[e, t * PER_STEP, base + l] = wp.spatial_vector(E[0, l], E[1, l], E[2, l], E[3, l], E[4, l],
                                                                         E[5, l])  # fmt: skip
                    if wp.static(SLOTS > 1):
                        noise[e, t * PER_STEP + 1, base + l] = wp.spatial_vector(
                            E1[0, l], E1[1, l], E1[2, l], E1[3, l], E1[4, l], E1[5, l])  # fmt: skip
                    if wp.static(SLOTS > 2):
                        noise[e, t * PER_STEP + 2, base + l] = wp.spatial_vector(
                            E2[0, l], E2[1, l], E2[2, l], E2[3, l], E2[4, l], E2[5, l])  # fmt: skip
                elif hit[l] == COLLIDED:
                    for j in range(PER_STEP):
                        noise[e, t * PER_STEP + j, base + l] = wp.spatial_vector()
                if store_positions != 0 and hit[l] != INACTIVE:
                    positions[e, base + l, t + 1] = wp.vec3(X[0, l], X[1, l], X[2, l])
            # collisions: collision_depth's overlap, sphere by sphere, then obstacle by obstacle
            # (vectorised over lanes), then the world (kernels/terrain.py world_depth): the seafloor
            # unless every lane's sphere is above its highest point, each distance grid only if a lane's
            # sphere centre is inside its box; a hit at step t costs escape = ESCAPE_STEP (T - t) + overlap
            if n_obstacles > 0 or check_world:
                for l in range(LANES):
                    depth[l] = -wp.inf
                for b in range(body.shape[0]):
                    sphere = body[b]
                    for l in range(LANES):
                        xl = vec13(
                            X[0, l], X[1, l], X[2, l], X[3, l], X[4, l], X[5, l], X[6, l],
                            X[7, l], X[8, l], X[9, l], X[10, l], X[11, l], X[12, l],
                        )  # fmt: skip
                        p = sphere_center(state_position(xl), state_quat(xl), sphere)
                        C[0, l] = p[0]
                        C[1, l] = p[1]
                        C[2, l] = p[2]
                    for j in range(n_obstacles):
                        ob = env_obstacles[j]
                        for l in range(LANES):
                            dist = obstacle_distance(ob, wp.vec3(C[0, l], C[1, l], C[2, l]))
                            depth[l] = wp.max(depth[l], sphere[3] - dist)
                    if world.has_seafloor != 0:
                        low = float(wp.inf)
                        for l in range(LANES):
                            low = wp.min(low, C[2, l])
                        if low - sphere[3] <= world.top:
                            for l in range(LANES):
                                dist = seafloor_distance(world, wp.vec3(C[0, l], C[1, l], C[2, l]))
                                depth[l] = wp.max(depth[l], sphere[3] - dist)
                    for j in range(world.grid_count):
                        grid = world.grids[j]
                        inside = int(0)
                        for l in range(LANES):
                            inside = wp.max(inside, int(in_grid(grid, wp.vec3(C[0, l], C[1, l], C[2, l]))))
                        if inside != 0:
                            for l in range(LANES):
                                p = wp.vec3(C[0, l], C[1, l], C[2, l])
                                dist = grid_distance(world, grid, p)
                                depth[l] = wp.where(in_grid(grid, p), wp.max(depth[l], sphere[3] - dist), depth[l])
                step_escape = ESCAPE_STEP * float(horizon - t)
                for l in range(LANES):
                    now = hit[l] == LIVE and depth[l] >= 0.0
                    esc[l] = wp.where(now, step_escape + depth[l], esc[l])
                    hit[l] = wp.where(now, COLLIDED, hit[l])
        for l in range(LANES):
            if hit[l] != INACTIVE:
                k = base + l
                xl = vec13(
                    X[0, l], X[1, l], X[2, l], X[3, l], X[4, l], X[5, l], X[6, l],
                    X[7, l], X[8, l], X[9, l], X[10, l], X[11, l], X[12, l],
                )  # fmt: skip
                cost = wp.inf
                if hit[l] == LIVE:
                    g_end = args.reference[e, horizon - 1]
                    if follow != 0:
                        g_end = altitude_goal(world, g_end, wp.vec3(xl[0], xl[1], xl[2]), altitude)
                    cost = total[l] + terminal_cost(xl, g_end, w, model)
                    if not wp.isfinite(cost):  # overflow: the worst escape cost
                        esc[l] = ESCAPE_STEP * float(horizon + 1)
                args.costs[e, k] = cost
                args.collided[e, k] = hit[l]
                args.escape[e, k] = esc[l]

    return rollout_lanes_kernel
