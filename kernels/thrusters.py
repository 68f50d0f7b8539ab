"""Thruster action space: the map from normalised per-thruster commands to the model's body wrench.

An action of the thruster space is one command a_i in [-1, 1] per thruster i < n (n <= 18), stored
as S = ceil(n / 6) six-vectors per plan step ("slots": thruster i is entry i mod 6 of slot i // 6).
The thrust of a_i is f_i = a_i max_thrust_i for a_i >= 0 and a_i |min_thrust_i| below (each
thruster's own forward and reverse range), and the model's wrench is sum_i B[:, i] h_i f_i with
B the allocation matrix and h_i in [0, 1] the thruster's health. :func:`thruster_columns` folds
B, the ranges and the health into two (6, 18) matrices once per environment and sample, so that a
step costs one multiply-add per thruster and wrench component.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

MAX_SLOTS = 3  # six-vectors per plan step: 18 thrusters, above the vehicles' MAX_THRUSTERS = 16
thruster_matrix = wp.types.matrix(shape=(6, 6 * MAX_SLOTS), dtype=wp.float32)


@wp.struct
class ThrusterSpace:
    """The thrusters of the prediction model (``count`` <= 6 MAX_SLOTS of them)."""

    count: int
    allocation: wp.array2d(dtype=float)  # B (6, count): body wrench (N, N m) = B thrusts (N)
    max_thrust: wp.array(dtype=float)  # N, > 0
    min_thrust: wp.array(dtype=float)  # N, <= 0


@wp.func
def thruster_columns(thr: ThrusterSpace, health: wp.array2d(dtype=float), e: int, forward: bool):
    """(6, 18) columns B[:, i] h_ei max_thrust_i (``forward``) or B[:, i] h_ei |min_thrust_i|; zero past n."""
    cols = thruster_matrix()
    for i in range(thr.count):
        scale = health[e, i] * wp.where(forward, thr.max_thrust[i], -thr.min_thrust[i])
        for r in range(6):
            cols[r, i] = thr.allocation[r, i] * scale
    return cols


@wp.func
def slot_wrench(forward: thruster_matrix, reverse: thruster_matrix, a: wp.spatial_vector, slot: int, count: int):
    """The body wrench of the first ``count`` (<= 6) thrusters of ``slot`` commanded a (clipped to [-1, 1])."""
    tau = wp.spatial_vector()
    for j in range(6):
        if j < count:
            v = wp.clamp(a[j], -1.0, 1.0)
            c = slot * 6 + j
            for r in range(6):
                tau[r] = tau[r] + wp.where(v > 0.0, forward[r, c], reverse[r, c]) * v
    return tau


@wp.func
def thrust_of(thr: ThrusterSpace, a: float, i: int):
    """Thrust (N) of thruster i commanded a (clipped to [-1, 1])."""
    v = wp.clamp(a, -1.0, 1.0)
    return v * wp.where(v > 0.0, thr.max_thrust[i], -thr.min_thrust[i])


@wp.func
def emit_thrusts(
    row: wp.array(dtype=wp.spatial_vector),
    slots: int,
    thr: ThrusterSpace,
    health: wp.array2d(dtype=float),
    e: int,
    action_scale: wp.spatial_vector,
    out: wp.array(dtype=float),
    first: int,
):
    """out[first + i] <- thrust f_i (N) of the command ``row[0..slots-1]``; out[0..5] <- the wrench
    sum_i B[:, i] h_ei f_i the model expects from it, within +-action_scale."""
    tau = wp.spatial_vector()
    for s in range(slots):
        a = row[s]
        for j in range(6):
            i = s * 6 + j
            if i < thr.count:
                f = thrust_of(thr, a[j], i)
                out[first + i] = f
                hf = health[e, i] * f
                for r in range(6):
                    tau[r] = tau[r] + thr.allocation[r, i] * hf
    for r in range(6):
        out[r] = wp.clamp(tau[r], -action_scale[r], action_scale[r])


@wp.kernel
def thruster_hold_kernel(
    thr: ThrusterSpace,
    hold: wp.array(dtype=wp.spatial_vector),
    hold_pinv: wp.array3d(dtype=float),
    action_scale: wp.spatial_vector,
    slots: int,
    hold_thrusts: wp.array2d(dtype=wp.spatial_vector),
):
    """hold_thrusts[e, s]: the normalised thruster commands P_e w of the holding wrench
    w = hold[e] * action_scale (kernels/estimate.py), each clipped to [-1, 1], with P_e =
    ``hold_pinv[e]`` (n, 6) the pseudo-inverse of B diag(h_e), so that the hold leans on the healthy
    thrusters (launch with dim = E)."""
    e = wp.tid()
    w = wp.cw_mul(hold[e], action_scale)
    for s in range(slots):
        a = wp.spatial_vector()
        for j in range(6):
            i = s * 6 + j
            if i < thr.count:
                f = float(0.0)
                for r in range(6):
                    f += hold_pinv[e, i, r] * w[r]
                a[j] = wp.clamp(f / wp.where(f > 0.0, thr.max_thrust[i], -thr.min_thrust[i]), -1.0, 1.0)
        hold_thrusts[e, s] = a
