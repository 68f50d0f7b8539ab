"""Batched "truth" plant step: thruster allocation, saturation and lag, then sub-stepped integration.

Any number of thrusters up to :data:`MAX_THRUSTERS`; per-thruster limits and time constants.
"""

import warp as wp

from .dynamics import VehicleModel, current_flag, integrate, vec13

wp.set_module_options({"enable_backward": False})

ALLOC_CLIP = wp.constant(0)
ALLOC_SCALE = wp.constant(1)
MAX_THRUSTERS = 16  # size of the per-thruster locals; vehicles with more are rejected by the loader
thrust_vector = wp.types.vector(length=MAX_THRUSTERS, dtype=wp.float32)


@wp.struct
class Actuators:
    """Thruster chain of the plant (``count`` thrusters)."""

    count: int
    allocation: wp.array2d(dtype=float)  # B (6, count): body wrench = B thrusts
    allocation_pinv: wp.array2d(dtype=float)  # pinv(B) (count, 6)
    max_thrust: wp.array(dtype=float)  # N, per thruster
    min_thrust: wp.array(dtype=float)  # N, per thruster (negative: reverse thrust)
    time_constant: wp.array(dtype=float)  # s, first-order thrust lag; 0 means no lag
    mode: int  # ALLOC_CLIP or ALLOC_SCALE
    enabled: int  # 0: the commanded wrench is applied as it is


@wp.func
def allocate(act: Actuators, wrench: wp.spatial_vector):
    """Thrusts f = pinv(B) wrench, clipped per thruster (CLIP) or scaled by one factor (SCALE)."""
    f = thrust_vector()
    for i in range(act.count):
        acc = act.allocation_pinv[i, 0] * wrench[0]
        for j in range(1, 6):
            acc += act.allocation_pinv[i, j] * wrench[j]
        f[i] = acc
    if act.mode == ALLOC_SCALE:
        s = float(1.0)
        for i in range(act.count):
            if f[i] > act.max_thrust[i]:
                s = wp.min(s, act.max_thrust[i] / f[i])
            if f[i] < act.min_thrust[i]:
                s = wp.min(s, act.min_thrust[i] / f[i])
        if s < 1.0:
            for i in range(act.count):
                f[i] = f[i] * s
        return f
    for i in range(act.count):
        f[i] = wp.clamp(f[i], act.min_thrust[i], act.max_thrust[i])
    return f


@wp.func
def delivered_wrench(act: Actuators, f: thrust_vector):
    """B f (6) for thrusts f."""
    tau = wp.spatial_vector()
    for r in range(6):
        acc = act.allocation[r, 0] * f[0]
        for i in range(1, act.count):
            acc += act.allocation[r, i] * f[i]
        tau[r] = acc
    return tau


@wp.kernel
def plant_step_kernel(
    model: VehicleModel,
    act: Actuators,
    commands: wp.array(dtype=wp.spatial_vector),
    health: wp.array2d(dtype=float),
    currents: wp.array(dtype=wp.vec3),
    external: wp.array(dtype=wp.spatial_vector),
    physics_dt: float,
    substeps: int,
    method: int,
    states: wp.array(dtype=vec13),
    thrusts: wp.array2d(dtype=float),
    thrust_commands: wp.array2d(dtype=float),
    direct: int,
):
    """Advance env ``i`` by ``substeps`` steps of ``physics_dt`` under a held wrench command (or, with
    ``direct``, the held per-thruster commands ``thrust_commands[i, j]`` (N), clipped to each
    thruster's limits instead of allocated from the wrench).

    ``health[i, j]`` scales thruster j's delivered thrust (1 healthy, 0 failed); ``currents[i]`` is the
    world current (m/s) and ``external[i]`` an external load (world force N, body moment N m). States
    and thrusts (``thrusts[i, j]``, N) are updated in place.
    """
    i = wp.tid()
    x = states[i]
    c = currents[i]
    has_c = current_flag(c)
    d = external[i]
    if act.enabled == 0:
        for _s in range(substeps):
            x = integrate(model, x, commands[i], c, d, physics_dt, method, has_c)
        states[i] = x
        return
    f_cmd = thrust_vector()
    if direct != 0:
        for j in range(act.count):
            f_cmd[j] = wp.clamp(thrust_commands[i, j], act.min_thrust[j], act.max_thrust[j])
    else:
        f_cmd = allocate(act, commands[i])
    f = thrust_vector()
    decay = thrust_vector()
    for j in range(act.count):
        f_cmd[j] = f_cmd[j] * health[i, j]
        f[j] = thrusts[i, j]
        if act.time_constant[j] > 0.0:
            decay[j] = wp.exp(-physics_dt / act.time_constant[j])
    for _s in range(substeps):
        for j in range(act.count):
            f[j] = decay[j] * f[j] + (1.0 - decay[j]) * f_cmd[j]
        x = integrate(model, x, delivered_wrench(act, f), c, d, physics_dt, method, has_c)
    states[i] = x
    for j in range(act.count):
        thrusts[i, j] = f[j]
