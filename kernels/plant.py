"""Batched "truth" plant step: thruster allocation, saturation and lag, then sub-stepped integration."""

import warp as wp

from .dynamics import VehicleModel, integrate, vec13

ALLOC_CLIP = wp.constant(0)
ALLOC_SCALE = wp.constant(1)


@wp.struct
class Actuators:
    """Thruster chain of the plant (6 thrusters)."""

    allocation: wp.spatial_matrix  # B (6x6): body wrench = B thrusts
    allocation_pinv: wp.spatial_matrix  # pinv(B) (6x6)
    max_thrust: float  # N, per thruster
    time_constant: float  # s, first-order thrust lag; 0 means no lag
    mode: int  # ALLOC_CLIP or ALLOC_SCALE
    enabled: int  # 0: the commanded wrench is applied as it is


@wp.func
def allocate(act: Actuators, wrench: wp.spatial_vector):
    f = act.allocation_pinv * wrench
    if act.mode == ALLOC_SCALE:
        peak = float(0.0)
        for i in range(6):
            peak = wp.max(peak, wp.abs(f[i]))
        if peak > act.max_thrust:
            f = f * (act.max_thrust / peak)
        return f
    for i in range(6):
        f[i] = wp.clamp(f[i], -act.max_thrust, act.max_thrust)
    return f


@wp.kernel
def plant_step_kernel(
    model: VehicleModel,
    act: Actuators,
    commands: wp.array(dtype=wp.spatial_vector),
    health: wp.array(dtype=wp.spatial_vector),
    physics_dt: float,
    substeps: int,
    method: int,
    states: wp.array(dtype=vec13),
    thrusts: wp.array(dtype=wp.spatial_vector),
):
    """Advance env ``i`` by ``substeps`` steps of ``physics_dt`` under a held wrench command.

    ``health`` scales each thruster's delivered thrust (1 healthy, 0 failed). States and thrusts are
    updated in place.
    """
    i = wp.tid()
    x = states[i]
    f = thrusts[i]
    if act.enabled == 0:
        for _s in range(substeps):
            x = integrate(model, x, commands[i], physics_dt, method)
        states[i] = x
        return
    f_cmd = wp.cw_mul(allocate(act, commands[i]), health[i])
    decay = float(0.0)
    if act.time_constant > 0.0:
        decay = wp.exp(-physics_dt / act.time_constant)
    for _s in range(substeps):
        f = decay * f + (1.0 - decay) * f_cmd
        x = integrate(model, x, act.allocation * f, physics_dt, method)
    states[i] = x
    thrusts[i] = f
