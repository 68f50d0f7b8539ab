"""What the loader derives from a vehicle file, as text (``warp-mppi check-vehicle``), and a minimal
vehicle file to start from (``warp-mppi new-vehicle``).

NumPy and the standard library only, like the rest of :mod:`warp_mppi.vehicles`.
"""

from __future__ import annotations

import warnings

import numpy as np

from .core import AXES, Vehicle
from .loader import load

UNITS = ("N", "N", "N", "N m", "N m", "N m")


def axis_capacity(vehicle: Vehicle) -> np.ndarray:
    """(6, 2): per axis the largest pure wrench the thrusters give in the + and in the - sense (N, N m),
    with the pinv allocation and every thruster within its limits; 0 on an axis the thrusters cannot
    produce as a pure wrench. :meth:`~warp_mppi.vehicles.Thrusters.capacity` is the smaller of the two."""
    thr = vehicle.thrusters
    out = np.zeros((6, 2))
    if thr is None or thr.count == 0:
        return out
    pure = thr.pure_axes()
    for a, ax in enumerate(AXES):
        p = thr.allocation_pinv[:, a]
        nz = np.abs(p) > 0.0
        if ax not in pure or not np.any(nz):
            continue
        p, hi, lo = p[nz], thr.max_thrust[nz], thr.min_thrust[nz]
        out[a, 0] = max(0.0, float(np.min(np.where(p > 0, hi / p, lo / p))))
        out[a, 1] = max(0.0, float(np.min(np.where(p > 0, -lo / p, -hi / p))))
    return out


def _box_surface(size: np.ndarray, center: np.ndarray, per_edge: int = 21) -> np.ndarray:
    """(P, 3) points on the six faces of a box (a grid, edges and corners included)."""
    half = size / 2
    g = np.linspace(-1.0, 1.0, per_edge)
    u, v = (a.ravel() for a in np.meshgrid(g, g))
    faces = []
    for axis in range(3):
        others = [i for i in range(3) if i != axis]
        for sign in (-1.0, 1.0):
            pts = np.empty((len(u), 3))
            pts[:, axis] = sign
            pts[:, others[0]], pts[:, others[1]] = u, v
            faces.append(pts)
    return center + np.vstack(faces) * half


def _sphere_points(n: int = 2000) -> np.ndarray:
    """(n, 3) nearly uniform unit vectors (a Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (1.0 + 5**0.5) * i
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def sphere_coverage(vehicle: Vehicle) -> tuple[float, float, str]:
    """(gap, reach, axis): the largest distance (m) from a point of the hull box's surface (a 21 x 21
    grid a face) to the nearest collision sphere (0 when the spheres cover the surface), and the
    largest distance a sphere's surface reaches beyond the box, with the body axis (x, y or z) it
    reaches furthest along."""
    centres = np.array([s.center for s in vehicle.collision_spheres])
    radii = np.array([s.radius for s in vehicle.collision_spheres])
    surface = _box_surface(vehicle.hull.size, vehicle.hull.center)
    dist = np.linalg.norm(surface[:, None, :] - centres[None], axis=2) - radii[None]
    gap = max(0.0, float(np.max(np.min(dist, axis=1))))
    lo, hi = vehicle.hull.center - vehicle.hull.size / 2, vehicle.hull.center + vehicle.hull.size / 2
    pts = (centres[:, None, :] + radii[:, None, None] * _sphere_points()[None]).reshape(-1, 3)
    outside = np.maximum(lo - pts, 0.0) + np.maximum(pts - hi, 0.0)
    reach = np.linalg.norm(outside, axis=1)
    k = int(np.argmax(reach))
    return gap, float(reach[k]), "xyz"[int(np.argmax(outside[k]))]


def _vec(v) -> str:
    return "(" + ", ".join(f"{x:.5g}" if abs(x) > 1e-12 else "0" for x in v) + ")"  # no 6e-17 from rotations


def report(source, default_noise_std: float | None = None) -> str:
    """What :func:`~warp_mppi.vehicles.load` derives from ``source`` (a built-in name or a vehicle
    file), as the text ``warp-mppi check-vehicle`` prints: mass, weight and buoyancy, the net
    buoyancy of each buoyancy variant and of the controller model, the thrusters' allocation rank
    and unactuated axes, the capacity of each axis in both senses against the action limits, the
    collision spheres against the hull box and the MPPI noise the file recommends
    (``default_noise_std``: MPPI's default, named when the file gives none). The warnings the loader
    raises are listed; a bad file raises its :class:`~warp_mppi.vehicles.VehicleFileError`."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        v = load(source)
        variants = {name: load(source, buoyancy=name) for name in v.buoyancy_variants}
        model = load(source, variant="controller")
    lines = [f"{v.name}: {v.source if v.source.startswith('builtin:') else 'file ' + v.source} loads"]
    lines += [f"  warning: {w.message}" for w in caught]
    which = f" (buoyancy variant {v.buoyancy}, the file's default)" if v.buoyancy in variants else ""
    lines.append(f"mass {v.mass:g} kg, weight {v.weight:.1f} N; volume {v.volume:g} m^3, buoyancy {v.buoyancy_force:.1f} N"
                 f"{which}; water {v.density:g} kg/m^3, g {v.gravity:g} m/s^2")  # fmt: skip
    lines.append(f"centre of gravity {_vec(v.r_g)} m, of buoyancy {_vec(v.r_b)} m (body FLU)")
    lines.append("net buoyancy (buoyancy - weight; + rises):")
    if not variants:
        lines.append(f"  {'as written':12s} {v.net_buoyancy:+10.3f} N   (the file defines no buoyancy_variants)")
    for name, var in variants.items():
        mark = "  <- default" if name == v.buoyancy else ""
        lines.append(f"  {name:12s} {var.net_buoyancy:+10.3f} N   mass {var.mass:g} kg{mark}")
    lines.append(f"  {'controller':12s} {model.net_buoyancy:+10.3f} N   the prediction model (variant='controller'"
                 f"{', diagonal' if model.mass_is_diagonal and model.damping_is_diagonal else ''})")  # fmt: skip
    thr = v.thrusters
    n = thr.count if thr is not None else 0
    unact = ", ".join(v.unactuated_axes) or "none"
    lines.append(f"thrusters: {n}; allocation matrix rank {thr.rank if thr is not None else 0} of 6; "
                 f"unactuated axes: {unact}")  # fmt: skip
    if thr is not None:
        for i in range(n):
            lines.append(f"  [{i}] at {_vec(thr.positions[i])} m, direction {_vec(thr.directions[i])}, "
                         f"thrust {thr.min_thrust[i]:g} ... {thr.max_thrust[i]:g} N, lag {thr.time_constant[i]:g} s")  # fmt: skip
    cap = axis_capacity(v)
    lines.append("per axis: capacity of a pure wrench (pinv allocation, thrusters within limits), + and -, "
                 "and the action limit the controllers use:")  # fmt: skip
    lines.append(f"  {'axis':6s} {'+ capacity':>12s} {'- capacity':>12s} {'action limit':>13s}")
    notes = []
    for a, ax in enumerate(AXES):
        lim = v.action_limits[a]
        lines.append(f"  {ax:6s} {cap[a, 0]:10.2f} {UNITS[a]:3s}{cap[a, 1]:9.2f} {UNITS[a]:3s}{lim:10.2f} {UNITS[a]}")
        if lim > min(cap[a]) * (1 + 1e-9) and lim > 0:
            notes.append(f"  note: the {ax} action limit {lim:g} {UNITS[a]} exceeds the capacity {min(cap[a]):.2f} "
                         f"{UNITS[a]}: commands beyond it saturate the thrusters")  # fmt: skip
    lines += notes
    gap, reach, axis = sphere_coverage(v)
    size, centre = v.hull.size, v.hull.center
    lines.append(f"collision spheres: {len(v.collision_spheres)} against the hull box {size[0]:g} x {size[1]:g} x "
                 f"{size[2]:g} m centred at {_vec(centre)} m")  # fmt: skip
    for i, s in enumerate(v.collision_spheres):
        lines.append(f"  [{i}] centre {_vec(s.center)} m, radius {s.radius:g} m")
    if gap > 1e-6:
        lines.append(f"  the spheres leave parts of the hull surface uncovered, up to {gap:.3f} m from the "
                     "nearest sphere: collisions there are missed")  # fmt: skip
    else:
        lines.append("  the spheres cover the whole hull surface")
    lines.append(f"  they reach beyond the box by up to {reach:.3f} m (along {axis}): how conservative the body is")
    if v.noise_std is not None:
        lines.append(f"MPPI action noise (fraction of the action limits): {_vec(v.noise_std)}, the file's mppi.noise_std")
    elif default_noise_std is not None:
        lines.append(f"MPPI action noise (fraction of the action limits): {default_noise_std:g}, MPPI's default "
                     "(the file gives no mppi.noise_std)")  # fmt: skip
    return "\n".join(lines)


TEMPLATE = """\
# {name}: a minimal warp_mppi vehicle file (written by `warp-mppi new-vehicle`).
# Every key is described in docs/vehicles.md. Units are SI; the body frame is FLU (x forward, y left,
# z up) with the origin at the centre of gravity. Replace the numbers with your vehicle's, then run
#   warp-mppi check-vehicle {file}
name: {name}
mass: 12.0                          # kg
inertia: [0.3, 0.3, 0.4]            # kg m^2 about the CoG: 3 numbers (diagonal) or a 3x3 matrix
center_of_gravity: [0.0, 0.0, 0.0]  # m
center_of_buoyancy: [0.0, 0.0, 0.02]  # m; above the CoG gives a righting moment
volume: 0.0117                      # m^3 (or buoyancy: N); rho V = 12.03 kg: about 0.3 N buoyant
added_mass: [6.0, 7.0, 18.0, 0.2, 0.15, 0.2]  # kg, kg m^2: 6 numbers (diagonal) or 6x6
linear_damping: [13.0, 15.0, 33.0, 0.5, 0.8, 0.5]  # N/(m/s), N m/(rad/s); positive = dissipation
quadratic_damping: [140.0, 210.0, 190.0, 1.2, 0.5, 1.5]  # N/(m/s)^2, N m/(rad/s)^2
thrusters:                          # 1 to 16; a positive thrust pushes the vehicle along direction
  - {{position: [0.0, 0.15, 0.0], direction: [1.0, 0.0, 0.0], max_thrust: 40.0, min_thrust: -40.0, time_constant: 0.05}}
  - {{position: [0.0, -0.15, 0.0], direction: [1.0, 0.0, 0.0], max_thrust: 40.0, min_thrust: -40.0, time_constant: 0.05}}
  - {{position: [0.0, 0.0, 0.0], direction: [0.0, 1.0, 0.0], max_thrust: 40.0, min_thrust: -40.0, time_constant: 0.05}}
  - {{position: [0.15, 0.15, 0.0], direction: [0.0, 0.0, 1.0], max_thrust: 40.0, min_thrust: -40.0, time_constant: 0.05}}
  - {{position: [0.15, -0.15, 0.0], direction: [0.0, 0.0, 1.0], max_thrust: 40.0, min_thrust: -40.0, time_constant: 0.05}}
  - {{position: [-0.15, 0.0, 0.0], direction: [0.0, 0.0, 1.0], max_thrust: 40.0, min_thrust: -40.0, time_constant: 0.05}}
hull: {{size: [0.45, 0.35, 0.25], center: [0.0, 0.0, 0.0]}}  # m: length, width, height of the outer box
collision_spheres:                  # 1 to 16; together they should cover the hull box
  - {{center: [0.1125, 0.0, 0.0], radius: 0.243}}
  - {{center: [-0.1125, 0.0, 0.0], radius: 0.243}}
# Optional keys (docs/vehicles.md): action_limits, unactuated_axes, buoyancy_variants, default_buoyancy,
# controller_model, mppi, water_density, gravity, description.
controller_model: {{diagonal: true, neutral: true}}  # MPPI's prediction model: diagonal and neutrally buoyant
mppi: {{noise_std: 0.1}}              # action noise, fraction of the action limits (a small, agile vehicle)
"""


def template(name: str, file: str | None = None) -> str:
    """A minimal vehicle file named ``name`` that loads (six thrusters, every axis actuated), with a
    comment per key; ``file`` is the path the comment tells to check (default ``<name>.yaml``)."""
    return TEMPLATE.format(name=name, file=file or f"{name}.yaml")


__all__ = ["axis_capacity", "report", "sphere_coverage", "template"]
