"""MPPI reduction on the device: softmin weights, effective sample size, weighted plan update,
Savitzky-Golay smoothing, shift and the command output, for E environments at once (a leading
environment dimension on every per-environment array)."""

import warp as wp

from .thrusters import ThrusterSpace, emit_thrusts

wp.set_module_options({"enable_backward": False})

# Layout of a row of the controller's `out` array (E, OUT_SIZE) (one copy to the host per command).
OUT_COMMAND = wp.constant(0)  # 6 entries: physical wrench (N, N m)
OUT_ESS = wp.constant(6)
OUT_ETA = wp.constant(7)  # sum of the unnormalised weights
OUT_MIN_COST = wp.constant(8)  # beta
OUT_MEAN_COST = wp.constant(9)  # mean of the finite costs
OUT_MAX_COST = wp.constant(10)  # max of the finite costs
OUT_INFEASIBLE = wp.constant(11)  # samples with a non-finite cost
OUT_COLLIDED = wp.constant(12)  # samples that hit an obstacle
OUT_STATUS = wp.constant(13)  # 0 ok, 1 no finite cost: the plan is steered by the escape costs
OUT_THRUST = wp.constant(14)  # thruster space: the commanded thrust of each thruster (N), up to 18
OUT_SIZE = 32

TAIL_ZEROS = wp.constant(0)
TAIL_HOLD = wp.constant(1)  # repeat the last step of the plan
TAIL_HOVER = wp.constant(2)  # the wrench that holds the model still (kernels/estimate.py)


@wp.func
def write_stats(
    out: wp.array(dtype=float), n: int, finite: int, hits: int, beta: float, top: float, total: float,
    eta: float, sq: float,
):
    out[OUT_INFEASIBLE] = float(n - finite)
    out[OUT_COLLIDED] = float(hits)
    if finite == 0:  # weights from the escape costs: eta and ESS are theirs
        out[OUT_STATUS] = 1.0
        out[OUT_ESS] = eta * eta / sq
        out[OUT_ETA] = eta
        out[OUT_MIN_COST] = wp.inf
        out[OUT_MEAN_COST] = wp.inf
        out[OUT_MAX_COST] = wp.inf
        return
    out[OUT_STATUS] = 0.0
    out[OUT_ESS] = eta * eta / sq
    out[OUT_ETA] = eta
    out[OUT_MIN_COST] = beta
    out[OUT_MEAN_COST] = total / float(finite)
    out[OUT_MAX_COST] = top


@wp.func
def softmin_scale(beta: float, top: float, temperature: float, normalize: int):
    """1 / lambda, divided by the finite cost range when normalising."""
    scale = 1.0 / temperature
    if normalize != 0 and top > beta:
        scale = scale / (top - beta)
    return scale


@wp.func
def unnormalised_weight(c: float, beta: float, scale: float):
    w = float(0.0)
    if wp.isfinite(c):
        w = wp.exp(-(c - beta) * scale)
    return w


REDUCE_BLOCK = 1024  # threads per block of the GPU reductions
ESS_BLOCK = 256  # ... of ess_temperature_kernel: with 1024 an H100 refused its launch (CUDA error 701, too many resources)


@wp.kernel
def weights_kernel(
    costs: wp.array2d(dtype=float),
    collided: wp.array2d(dtype=int),
    escape: wp.array2d(dtype=float),
    temperature: wp.array(dtype=float),
    normalize: int,
    stride: int,
    weights: wp.array2d(dtype=float),
    out: wp.array2d(dtype=float),
):
    """Softmin over the K costs of each environment e by one block of ``stride`` threads: strided
    loops, then tile reductions.

    Launch with dim = E * stride, block_dim = stride: REDUCE_BLOCK on CUDA, 1 on the CPU (where a
    block is one thread). s_k = (S_ek - beta) / (max finite S_e - beta) when ``normalize`` (else
    S_ek - beta); stores the unnormalised weights exp(-s_k / lambda_e) (in (0, 1], 0 for non-finite
    costs) in weights[e] and eta = their sum in out[e]; w_k = weights[e, k] / eta,
    ESS = eta^2 / sum(weights[e]^2). When no cost of environment e is finite (every sample collides)
    the same softmin runs over the escape costs instead (``kernels/rollout.py``: samples that collide
    later, and less deeply, weigh more), so that the plan turns away from the obstacle rather than
    being kept; the statistics still report no finite cost.
    """
    i = wp.tid()
    e = i // stride
    lane = i - e * stride
    n = costs.shape[1]
    lo = float(wp.inf)
    hi = float(-wp.inf)
    part = float(0.0)
    fin = int(0)
    hits = int(0)
    for k in range(lane, n, stride):
        c = costs[e, k]
        hits += collided[e, k]
        if wp.isfinite(c):
            lo = wp.min(lo, c)
            hi = wp.max(hi, c)
            part += c
            fin += 1
    beta = wp.tile_min(wp.tile(lo))[0]
    top = wp.tile_max(wp.tile(hi))[0]
    total = wp.tile_sum(wp.tile(part))[0]
    finite = wp.tile_sum(wp.tile(fin))[0]
    hit_count = wp.tile_sum(wp.tile(hits))[0]
    scale = softmin_scale(beta, top, temperature[e], normalize)
    esc_lo = float(0.0)
    if finite == 0:  # rank by the escape costs (all finite)
        lo = float(wp.inf)
        hi = float(-wp.inf)
        for k in range(lane, n, stride):
            lo = wp.min(lo, escape[e, k])
            hi = wp.max(hi, escape[e, k])
        esc_lo = wp.tile_min(wp.tile(lo))[0]
        scale = softmin_scale(esc_lo, wp.tile_max(wp.tile(hi))[0], temperature[e], 1)
    part_eta = float(0.0)
    part_sq = float(0.0)
    for k in range(lane, n, stride):
        w = float(0.0)
        if finite > 0:
            w = unnormalised_weight(costs[e, k], beta, scale)
        else:
            w = unnormalised_weight(escape[e, k], esc_lo, scale)
        weights[e, k] = w
        part_eta += w
        part_sq += w * w
    eta = wp.tile_sum(wp.tile(part_eta))[0]
    sq = wp.tile_sum(wp.tile(part_sq))[0]
    if lane == 0:
        write_stats(out[e], n, finite, hit_count, beta, top, total, eta, sq)


@wp.kernel
def update_kernel(
    weights: wp.array2d(dtype=float),
    noise: wp.array3d(dtype=wp.spatial_vector),
    out: wp.array2d(dtype=float),
    stride: int,
    plan: wp.array2d(dtype=wp.spatial_vector),
):
    """U_et += sum_k (weights_ek / eta_e) eps_etk, block (e, t) of ``stride`` threads summing step t
    of environment e over K.

    Launch with dim = E * T * stride, block_dim = stride (REDUCE_BLOCK on CUDA, 1 on the CPU).
    Skipped for an environment whose weights are all zero (eta = 0).
    """
    i = wp.tid()
    row = i // stride
    lane = i - row * stride
    horizon = plan.shape[1]
    e = row // horizon
    t = row - e * horizon
    if out[e, OUT_ETA] <= 0.0:
        return
    acc = wp.spatial_vector()
    for k in range(lane, weights.shape[1], stride):
        acc += weights[e, k] * noise[e, t, k]
    total = wp.tile_sum(wp.tile(acc), axis=1)
    if lane == 0:
        inv_eta = 1.0 / out[e, OUT_ETA]
        u = plan[e, t]
        for j in range(6):
            u[j] = u[j] + total[j] * inv_eta
        plan[e, t] = u


@wp.func
def smoothed_row(
    plan: wp.array(dtype=wp.spatial_vector), filter_matrix: wp.array2d(dtype=float), tail: int,
    hold: wp.spatial_vector, r: int, per_step: int, slot: int,
):
    """clip(sum_j A[r, j] X_j) for X = [U_0..U_{T-1}, tail] of one environment and one ``slot`` of the
    ``per_step`` six-vectors of each step (the plan's step j, slot s at j per_step + s); the tail is
    zero, U_{T-1} or ``hold``."""
    horizon = plan.shape[0] // per_step
    last = wp.spatial_vector()
    if tail == TAIL_HOLD:
        last = plan[(horizon - 1) * per_step + slot]
    elif tail == TAIL_HOVER:
        last = hold
    acc = filter_matrix[r, horizon] * last
    for j in range(horizon):
        acc += filter_matrix[r, j] * plan[j * per_step + slot]
    for i in range(6):
        acc[i] = wp.clamp(acc[i], -1.0, 1.0)
    return acc


@wp.func
def emit_command(row0: wp.spatial_vector, action_scale: wp.spatial_vector, out: wp.array(dtype=float),
                 seed: wp.array(dtype=int), e: int):  # fmt: skip
    """out (environment e's row) <- the physical command; environment e's next seed."""
    u = wp.cw_mul(row0, action_scale)
    for i in range(6):
        out[OUT_COMMAND + i] = u[i]
    seed[e] = seed[e] + 1


@wp.kernel
def smooth_commit_block_kernel(
    filters: wp.array3d(dtype=float),
    filter_index: wp.array(dtype=int),
    tail: int,
    hold: wp.array(dtype=wp.spatial_vector),
    action_scale: wp.spatial_vector,
    plan: wp.array2d(dtype=wp.spatial_vector),
    out: wp.array2d(dtype=float),
    seed: wp.array(dtype=int),
):
    """GPU: :func:`smooth_shift_kernel` and :func:`commit_kernel` in one block of T+1 threads per
    environment (launch with dim = E * (T+1), block_dim = T+1); the tile round trip is the barrier
    between reading the plan and overwriting it. Environment e uses the filter
    ``filters[filter_index[e]]``."""
    i = wp.tid()
    rows = plan.shape[1] + 1
    e = i // rows
    r = i - e * rows
    a = filters[filter_index[e]]
    row = wp.untile(wp.tile(smoothed_row(plan[e], a, tail, hold[e], r, 1, 0), preserve_type=True))
    if r == 0:
        emit_command(row, action_scale, out[e], seed, e)
    else:
        plan[e, r - 1] = row


@wp.kernel
def smooth_shift_kernel(
    plan: wp.array2d(dtype=wp.spatial_vector),
    filters: wp.array3d(dtype=float),
    filter_index: wp.array(dtype=int),
    tail: int,
    hold: wp.array(dtype=wp.spatial_vector),
    slots: int,
    hold_thrusts: wp.array2d(dtype=wp.spatial_vector),
    smoothed: wp.array2d(dtype=wp.spatial_vector),
):
    """smoothed[e, r] = clip(sum_j A_e[r, j] X_ej) for X_e = [U_e0..U_e,T-1, tail] (launch with
    dim = E * (T+1) * max(slots, 1), one thread per environment, row r and slot).

    Row 0 is the command, rows 1..T the next plan; A_e = ``filters[filter_index[e]]`` is
    Savitzky-Golay or the identity. In the thruster space (``slots`` >= 1, kernels/thrusters.py) each
    slot is smoothed on its own, row r's slot s at r slots + s, with the tail "hover" from
    ``hold_thrusts[e, s]``.
    """
    i = wp.tid()
    per_step = wp.max(slots, 1)
    rows = plan.shape[1] + per_step
    e = i // rows
    q = i - e * rows
    r = q // per_step
    sl = q - r * per_step
    held = hold[e]
    if slots > 0:
        held = hold_thrusts[e, sl]
    smoothed[e, q] = smoothed_row(plan[e], filters[filter_index[e]], tail, held, r, per_step, sl)


@wp.kernel
def commit_kernel(
    smoothed: wp.array2d(dtype=wp.spatial_vector),
    action_scale: wp.spatial_vector,
    slots: int,
    thrusters: ThrusterSpace,
    health: wp.array2d(dtype=float),
    plan: wp.array2d(dtype=wp.spatial_vector),
    out: wp.array2d(dtype=float),
    seed: wp.array(dtype=int),
):
    """plan[e] <- smoothed[e, 1..T]; out[e, command] <- smoothed[e, 0] in physical units; environment
    e's next seed (launch with dim = E * T * max(slots, 1), one thread per environment and plan
    entry). In the thruster space (``slots`` >= 1) row 0 is ``slots`` entries: their thrusts go to
    out[e, OUT_THRUST + i] and the wrench the model expects from them with ``health[e]`` to the
    command (kernels/thrusters.py)."""
    i = wp.tid()
    per_step = wp.max(slots, 1)
    n = plan.shape[1]
    e = i // n
    t = i - e * n
    plan[e, t] = smoothed[e, t + per_step]
    if t == 0:
        if slots == 0:
            emit_command(smoothed[e, 0], action_scale, out[e], seed, e)
        else:
            emit_thrusts(smoothed[e], slots, thrusters, health, e, action_scale, out[e], OUT_THRUST)
            seed[e] = seed[e] + 1


ESS_ITERATIONS = wp.constant(16)  # bisection steps of ess_temperature_kernel: lambda to a factor of 1e9^(2^-16) = 1.0003
ESS_LOG_LOW = wp.constant(-13.815511)  # ln 1e-6: the bracket of the normalised temperature
ESS_LOG_HIGH = wp.constant(6.9077553)  # ln 1e3


@wp.func
def ess_of(costs: wp.array(dtype=float), lane: int, stride: int, beta: float, scale: float):
    """This thread's part of (sum w, sum w^2) for w_k = exp(-(S_k - beta) scale) over its strided k."""
    part_eta = float(0.0)
    part_sq = float(0.0)
    for k in range(lane, costs.shape[0], stride):
        w = unnormalised_weight(costs[k], beta, scale)
        part_eta += w
        part_sq += w * w
    return wp.vec2(part_eta, part_sq)


@wp.kernel
def ess_temperature_kernel(
    costs: wp.array2d(dtype=float),
    target: wp.array(dtype=float),
    normalize: int,
    stride: int,
    temperature: wp.array(dtype=float),
):
    """Adaptive temperature: for each environment e with ``target[e]`` > 0 (a fraction of K), the
    lambda_e whose softmin weights over this command's finite costs have ESS = target[e] K, written
    to ``temperature[e]`` for :func:`weights_kernel`, which runs next (environments with target 0
    keep their fixed lambda).

    With s_k = (S_k - beta) / (max finite S - beta) in [0, 1] and w_k(l) = exp(-s_k / l), the ESS
    (sum w)^2 / sum w^2 rises monotonically from the number of minima (l -> 0) to the number of
    finite costs (l -> inf); ``ESS_ITERATIONS`` bisection steps on ln l over [ln 1e-6, ln 1e3] find
    l*, and lambda_e = l* (``normalize``) or l* (max S - beta) (raw costs), so that weights_kernel
    sees the same weights. A target above the finite count gives the bracket's top; an environment
    with fewer than two distinct finite costs keeps its lambda. Launch with dim = E * stride,
    block_dim = stride (ESS_BLOCK on CUDA, 1 on the CPU). No allocation: it only writes
    ``temperature``.
    """
    i = wp.tid()
    e = i // stride
    lane = i - e * stride
    if target[e] <= 0.0:
        return
    n = costs.shape[1]
    lo = float(wp.inf)
    hi = float(-wp.inf)
    for k in range(lane, n, stride):
        c = costs[e, k]
        if wp.isfinite(c):
            lo = wp.min(lo, c)
            hi = wp.max(hi, c)
    beta = wp.tile_min(wp.tile(lo))[0]
    top = wp.tile_max(wp.tile(hi))[0]
    if not (top > beta):  # no finite cost, or all equal: any lambda gives the same weights
        return
    wanted = target[e] * float(n)
    left = float(ESS_LOG_LOW)
    right = float(ESS_LOG_HIGH)
    row = costs[e]
    for it in range(ESS_ITERATIONS):
        mid = 0.5 * (left + right)
        part = ess_of(row, lane, stride, beta, 1.0 / (wp.exp(mid) * (top - beta)))
        eta = wp.tile_sum(wp.tile(part[0]))[0]
        sq = wp.tile_sum(wp.tile(part[1]))[0]
        if eta * eta < wanted * sq:  # ESS < target: a flatter softmin (a larger lambda)
            left = mid
        else:
            right = mid
    if lane == 0:
        lam = wp.exp(0.5 * (left + right))
        if normalize == 0:
            lam = lam * (top - beta)
        temperature[e] = lam
