"""Scenarios: the closed-loop experiment type, the paper's built-in tasks and scenario files."""

from __future__ import annotations

import dataclasses
import json
import pathlib

import numpy as np

from .. import checks, files, vehicles
from ..control.mppi import REFERENCE_LENGTH, vehicle_state_weights
from ..obstacles import Cylinder, box_surface_points, check_obstacles
from ..obstacles import from_dict as obstacle_from_dict
from ..reference import Path, Trajectory, end_state, path_from_dict, trajectory_from_dict
from ..sim import MAX_PHYSICS_DT
from ..state import make_state, rotation_matrix
from ..structures import MeshObstacle, box_mesh, grid_cell_for, grid_padding_for, merge_meshes, prism_mesh
from ..terrain import Seafloor, check_altitudes, check_seafloor, hull_bottom_depth, seafloor_from_dict, synthetic_seabed
from ..vehicles import Vehicle

# Q of the paper's task files (MT p3.9 config/tasks/*.yaml): no weight on heave velocity.
TASK_WEIGHTS = (10.0, 10.0, 10.0, 100.0, 10.0, 10.0, 0.0, 10.0, 10.0, 10.0)
# terrain-survey: the position and linear-velocity weights x 3, a line and an altitude held in a current
SURVEY_LINE_WEIGHTS = (30.0, 30.0, 30.0, 100.0, 30.0, 30.0, 0.0, 10.0, 10.0, 10.0)
START = (0.0, 0.0, -50.0)
REFERENCE_SIZE = np.array([2.6, 1.5, 1.6])  # m, the RexROV2's hull (length, width, height)
MAX_STEPS = 1_000_000  # control steps in one run: the result arrays stay below ~250 MB
MAX_CONTROL_PERIOD = 10.0  # s


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A closed-loop experiment on the plant simulator.

    Attributes:
        name: label.
        waypoints: goal states (each 13,); the next is taken when the position is within
            ``switch_distance`` (m) of the current one; the last is held. With a ``path`` or a
            ``trajectory`` leave it empty: it becomes their end point at rest.
        path: a :class:`~warp_mppi.reference.Path` to follow, or None.
        trajectory: a :class:`~warp_mppi.reference.Trajectory` to track, or None. A scenario has
            exactly one of waypoints, path and trajectory.
        start: initial plant state (13,).
        vehicle: the vehicle, a built-in name (``warp-mppi list``) or a vehicle YAML file; the plant is its
            "plant" variant, MPPI's prediction model its "controller" variant.
        buoyancy: plant buoyancy variant, one the vehicle file defines (RexROV2: "neutral",
            "negative", "positive", "stock"); None: the file's ``default_buoyancy``, else its first
            variant (the name is filled in), else None (a file without variants, as written).
        obstacles: Cylinder / Sphere obstacles.
        duration: simulated time (s): a whole number of control periods, 1 ... 1e6 of them.
        control_period: seconds between commands (0 < period <= 10 s), a whole number of physics_dt.
        physics_dt: plant sub-step (s, 0 < physics_dt <= min(control_period, 1 s)).
        current: constant world-frame current (3,) m/s (|v| <= 10 m/s), or None.
        state_weights: MPPI stage weights Q (10) for this task.
        switch_distance: waypoint switching radius (m).
        external_forces: schedule of an external load on the plant: ((t, (6,)), ...), from time t (s)
            on a world-frame force (N) then body-frame moment (N m), until the next entry (a push, a
            tether, a step disturbance); empty for none.
        thruster_health: per-thruster health (one value per thruster of the vehicle) in [0, 1], or
            None for all healthy.
        thruster_faults: faults during the run: ((time, thruster, health), ...), from time t (s, in
            [0, duration]) on thruster ``thruster`` (0-based, in the order of the vehicle file's
            ``thrusters`` list) delivers ``health`` (in [0, 1]) of its thrust, until a later entry for
            it; in increasing time order; empty for none. :meth:`health_at` gives the health at a time.
        plant_damping_scale: factors (one, or six per axis) on the plant's linear and quadratic damping
            while MPPI's model keeps the file's (``damping_scale`` of :func:`warp_mppi.vehicles.load`), or None.
        plant_added_mass_scale: factors (one or six) on the plant's added mass, or None.
        seafloor: a :class:`~warp_mppi.terrain.Seafloor` (bathymetry) the vehicle must stay above,
            or None for open water; the start must have the whole hull above it.
        altitude: with a seafloor, the height (m, > 0) of the hull's bottom above it that the
            controller holds instead of the reference's depth (terrain following), or None. The PID
            baselines hold it over the seafloor under them (:class:`~warp_mppi.control.los.LineOfSight`).
        description: one line for ``warp-mppi list``.
    """

    name: str
    waypoints: tuple = ()
    start: np.ndarray = dataclasses.field(default_factory=lambda: make_state(START))
    vehicle: str = "rexrov2"
    buoyancy: str | None = None
    obstacles: tuple = ()
    duration: float = 60.0
    control_period: float = 0.1
    physics_dt: float = 0.01
    current: tuple | None = None
    state_weights: tuple = TASK_WEIGHTS
    switch_distance: float = 0.5
    external_forces: tuple = ()
    thruster_health: tuple | None = None
    thruster_faults: tuple = ()
    path: Path | None = None
    trajectory: Trajectory | None = None
    plant_damping_scale: tuple | None = None
    plant_added_mass_scale: tuple | None = None
    seafloor: Seafloor | None = None
    altitude: float | None = None
    description: str = ""

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        wps = tuple(checks.state(w, name=f"waypoints[{i}]") for i, w in enumerate(self.waypoints))
        reference = self.reference
        if self.path is not None and not isinstance(self.path, Path):
            raise TypeError(f"path must be a warp_mppi.reference.Path, got {type(self.path).__name__}")
        if self.trajectory is not None and not isinstance(self.trajectory, Trajectory):
            raise TypeError(f"trajectory must be a warp_mppi.reference.Trajectory, got {type(self.trajectory).__name__}")
        if self.path is not None and self.trajectory is not None:
            raise ValueError("a scenario holds exactly one of waypoints, path and trajectory; it has both path and trajectory")
        if reference is not None:
            end = end_state(reference)
            if wps and not (len(wps) == 1 and np.allclose(wps[0], end)):
                raise ValueError("a scenario holds exactly one of waypoints, path and trajectory; leave waypoints "
                                 "empty with a path or trajectory (they end at its end point)")  # fmt: skip
            wps = (end,)
        if not wps:
            raise ValueError("waypoints must hold at least one goal state (or give a path or trajectory)")
        set_("waypoints", wps)
        for name in ("plant_damping_scale", "plant_added_mass_scale"):
            value = getattr(self, name)
            if value is not None:
                scale = checks.vector(name, [value] * 6 if np.ndim(value) == 0 else value, 6, low=0.0, strict=True)
                set_(name, tuple(float(v) for v in scale))  # the range is checked by plant_vehicle()
        set_("start", checks.state(self.start, name="start"))
        plant = self.plant_vehicle()  # checks the vehicle and the buoyancy name
        if self.buoyancy is None:  # the file's stated default, else its first variant, else as written
            if plant.buoyancy != "custom":
                set_("buoyancy", plant.buoyancy)
            elif plant.buoyancy_variants:
                set_("buoyancy", next(iter(plant.buoyancy_variants)))
                plant = self.plant_vehicle()
        set_("obstacles", check_obstacles(self.obstacles))
        check_seafloor(self.seafloor)
        if self.altitude is not None:
            set_("altitude", float(check_altitudes(self.altitude, 1, self.seafloor)[0]))
        if self.seafloor is not None:
            hull = plant.hull
            points = box_surface_points(hull.size, hull.center)  # as the min_altitude metric
            low = float(np.min(self.seafloor.altitude(self.start[:3] + points @ rotation_matrix(self.start[3:7]).T)))
            if low <= 0.0:
                raise ValueError(f"start {self.start[:3].tolist()} puts the hull {-low:.3g} m below the seafloor "
                                 f"({self.seafloor.source}); start above it")  # fmt: skip
        meshes = [o for o in self.obstacles if isinstance(o, MeshObstacle)]
        if meshes:
            hull = plant.hull
            points = self.start[:3] + box_surface_points(hull.size, hull.center) @ rotation_matrix(self.start[3:7]).T
            for ob in meshes:
                gap = float(np.min(ob.distance(points)))
                if gap <= 0.0:
                    raise ValueError(f"start {self.start[:3].tolist()} puts the hull inside {ob.source} "
                                     f"({-gap:.3g} m deep); start outside it")  # fmt: skip
        duration = checks.positive("duration", self.duration)
        period = checks.number("control_period (s)", self.control_period, low=0.0, high=MAX_CONTROL_PERIOD, strict=True)
        dt = checks.number("physics_dt (s)", self.physics_dt, low=0.0, high=min(period, MAX_PHYSICS_DT), strict=True)
        if abs(round(period / dt) * dt - period) > 1e-9 * max(1.0, period):
            raise ValueError(f"control_period ({period:g} s) must be a whole number of physics_dt ({dt:g} s)")
        steps = duration / period
        if steps < 1.0 - 1e-9:
            raise ValueError(f"duration ({duration:g} s) must be at least one control period ({period:g} s)")
        if steps > MAX_STEPS:
            raise ValueError(f"duration ({duration:g} s) must be at most {MAX_STEPS} control periods ({MAX_STEPS * period:g} s)")
        if abs(steps - round(steps)) > 1e-6:
            raise ValueError(f"duration ({duration:g} s) must be a whole number of control periods ({period:g} s), "
                             f"e.g. {max(1, round(steps)) * period:g} s")  # fmt: skip
        checks.positive("switch_distance", self.switch_distance)
        set_("state_weights", tuple(checks.vector("state_weights", self.state_weights, 10, low=0.0)))
        if self.current is not None:
            set_("current", tuple(checks.current(self.current)))
        schedule = []
        for i, entry in enumerate(self.external_forces):
            if not isinstance(entry, (tuple, list)) or len(entry) != 2:
                raise ValueError(f"external_forces[{i}] must be (time, wrench of 6 values), got {entry!r}")
            t = checks.number(f"external_forces[{i}] time (s)", entry[0], low=0.0)
            schedule.append((t, tuple(checks.wrench(f"external_forces[{i}] wrench", entry[1]))))
        if [t for t, _ in schedule] != sorted(t for t, _ in schedule):
            raise ValueError("external_forces must be in increasing time order")
        set_("external_forces", tuple(schedule))
        if self.thruster_health is not None:
            n = plant.thrusters.count if plant.thrusters is not None else 0
            h = checks.vector("thruster_health", self.thruster_health, n, low=0.0)
            if np.any(h > 1.0):
                raise ValueError(f"thruster_health must lie in [0, 1], got {h.tolist()}")
            set_("thruster_health", tuple(h))
        set_("thruster_faults", _check_faults(self.thruster_faults, plant, duration))
        set_("_thruster_count", plant.thrusters.count if plant.thrusters is not None else 0)  # for health_at

    def health_at(self, time: float) -> np.ndarray:
        """(n,) the plant's thruster health at ``time`` (s): ``thruster_health`` (or all 1) with the
        ``thruster_faults`` of times <= ``time`` applied in order."""
        n = self._thruster_count
        h = np.array(self.thruster_health if self.thruster_health is not None else (1.0,) * n)
        for t, i, value in self.thruster_faults:
            if t <= time + 1e-9:
                h[i] = value
        return h

    @property
    def reference(self) -> Path | Trajectory | None:
        """The path or trajectory of the scenario, None for waypoints."""
        return self.path if self.path is not None else self.trajectory

    def plant_vehicle(self) -> Vehicle:
        """The plant: the vehicle's "plant" variant with the scenario's buoyancy."""
        return vehicles.load(self.vehicle, variant="plant", buoyancy=self.buoyancy,
                             damping_scale=self.plant_damping_scale, added_mass_scale=self.plant_added_mass_scale)

    def controller_vehicle(self) -> Vehicle:
        """MPPI's prediction model: the vehicle's "controller" variant, whatever the plant's buoyancy."""
        return vehicles.load(self.vehicle, variant="controller")

    def replace(self, **changes) -> Scenario:
        return dataclasses.replace(self, **changes)


def _check_faults(faults, plant: Vehicle, duration: float) -> tuple:
    """``thruster_faults`` as ((time, thruster, health), ...), each checked (ValueError naming the entry)."""
    if isinstance(faults, (str, bytes, dict)) or not hasattr(faults, "__iter__"):
        raise ValueError(f"thruster_faults must be a sequence of (time, thruster, health), got {faults!r}")
    n = plant.thrusters.count if plant.thrusters is not None else 0
    out = []
    for i, entry in enumerate(faults):
        if isinstance(entry, dict):
            missing = sorted({"time", "thruster", "health"} - set(entry))
            extra = sorted(set(entry) - {"time", "thruster", "health"})
            if missing or extra:
                raise ValueError(f"thruster_faults[{i}] must have the keys time, thruster, health"
                                 + (f"; missing {missing}" if missing else "") + (f"; unknown {extra}" if extra else ""))
            entry = (entry["time"], entry["thruster"], entry["health"])
        if not isinstance(entry, (tuple, list)) or len(entry) != 3:
            raise ValueError(f"thruster_faults[{i}] must be (time, thruster, health), got {entry!r}")
        if n == 0:
            raise ValueError(f"thruster_faults needs a vehicle with thrusters; {plant.name} has none")
        t = checks.number(f"thruster_faults[{i}].time (s)", entry[0], low=0.0, high=duration)
        j = checks.integer(f"thruster_faults[{i}].thruster", entry[1], 0, n - 1)
        h = checks.number(f"thruster_faults[{i}].health", entry[2], low=0.0, high=1.0)
        out.append((t, j, h))
    if [t for t, _, _ in out] != sorted(t for t, _, _ in out):
        raise ValueError("thruster_faults must be in increasing time order")
    return tuple(out)


@dataclasses.dataclass(frozen=True)
class _BuiltIn:
    """A built-in scenario drawn for the RexROV2, scaled to other vehicles by s = hull length / 2.6 m:
    offsets from the start, obstacle sizes and the waypoint switching radius by s, the translational
    weights of Q (position, linear velocity) by 1 / s^2, so that the cost counts errors in vehicle
    lengths as it does for the RexROV2. ``scale_by="size"`` (the scenes with structures and a
    seabed) takes s as the largest of the hull's length, width and height ratios to the RexROV2's
    (2.6, 1.5, 1.6 m), so that a vehicle wider or taller for its length than the RexROV2 (the
    BlueROV2 Heavy: s = 0.383 by width, 0.176 by length) fits the scene as the RexROV2 does."""

    description: str
    goal: tuple | None  # offset of the goal from the start (m, at scale 1); None with a mission
    obstacles: tuple = ()  # (kind, offsets..., radius) at scale 1
    fields: tuple = ()  # other Scenario fields, (name, value)
    mission: object = None  # f(at, scale, vehicle) -> Scenario fields of a path or trajectory (duration, current, ...)
    scale_by: str = "length"
    weights: tuple = TASK_WEIGHTS  # the stage weights Q for the RexROV2 (vehicle_state_weights scales them)

    def build(self, name: str, vehicle: str) -> Scenario:
        size = vehicles.load(vehicle).hull.size
        scale = float(size[0] / REFERENCE_LENGTH if self.scale_by == "length" else np.max(size / REFERENCE_SIZE))
        start = np.asarray(START)
        at = lambda offset: start + scale * np.asarray(offset, float)  # noqa: E731
        obstacles = tuple(Cylinder(at(p1), at(p2), scale * r) for p1, p2, r in self.obstacles)
        fields = dict(self.fields)
        if self.mission is not None:
            fields.update(self.mission(at, scale, vehicles.load(vehicle)))
        obstacles += tuple(fields.pop("obstacles", ()))
        if "external_forces" in fields:  # given as fractions of the vehicle's action limits
            limits = vehicles.load(vehicle).action_limits
            fields["external_forces"] = tuple((t, tuple(np.asarray(w) * limits)) for t, w in fields["external_forces"])
        description = self.description + ("" if scale == 1.0 else f" (distances x {scale:.3g} for {vehicle})")
        weights = vehicle_state_weights(vehicles.load(vehicle), self.weights)
        waypoints = () if self.goal is None else (make_state(at(self.goal)),)
        return Scenario(name=name, waypoints=waypoints, vehicle=vehicle, obstacles=obstacles,
                        description=description, switch_distance=0.5 * scale, state_weights=weights,
                        **fields)  # fmt: skip


def _survey(at, scale: float, vehicle: Vehicle) -> dict:
    """A lawnmower of 4 legs of 20 m along x, 4 m apart, at 0.5 m/s (corners rounded by 1 m), with an
    unmodelled 0.2 m/s current across the legs; lengths x s, speed and current x sqrt(s)."""
    corners = [(0, 0), (20, 0), (20, 4), (0, 4), (0, 8), (20, 8), (20, 12), (0, 12)]
    path = Path([at((x, y, 0.0)) for x, y in corners], speed=0.5 * np.sqrt(scale), corner_radius=1.0 * scale)
    return {"path": path, "current": (0.0, 0.2 * np.sqrt(scale), 0.0), "duration": _mission_time(path.duration)}


TERRAIN_SEED = 0


def _terrain_survey(at, scale: float, vehicle: Vehicle) -> dict:
    """The survey's lawnmower (legs along x, 4 m apart) at 2 m altitude over a generated seabed
    (seed :data:`TERRAIN_SEED`): a 2 % slope down along the legs, 0.3 m RMS roughness at about 5 m
    wavelength and a 4 m Gaussian ridge, 6 m wide at half height, across the legs at x = 10 m; the
    unmodelled 0.2 m/s current across the legs. Lengths (altitude, heights, wavelength) x s, speed
    and current x sqrt(s). The altitude is the hull bottom's (:func:`~warp_mppi.terrain.hull_bottom_depth`);
    the start and the path's points are at it."""
    altitude = 2.0 * scale
    bottom = hull_bottom_depth(vehicle.hull)
    start = at((0.0, 0.0, 0.0))
    floor = synthetic_seabed(
        TERRAIN_SEED, start[:2] + scale * np.array([-10.0, -10.0]), start[:2] + scale * np.array([30.0, 22.0]),
        0.25 * scale, depth=0.0, slope=(-0.02, 0.0), roughness=0.3 * scale, wavelength=5.0 * scale,
        ridges=[(4.0 * scale, 6.0 * scale, start[:2] + scale * np.array([10.0, 0.0]), 90.0)],
        source="terrain-survey seabed",
    )  # fmt: skip
    # the seabed lies at the altitude below the start's hull bottom
    floor = Seafloor(floor.heights + (start[2] - bottom - altitude - floor.height(start[0], start[1])), floor.origin,
                     floor.cell, source=floor.source)  # fmt: skip
    corners = [(0, 0), (20, 0), (20, 4), (0, 4), (0, 8), (20, 8), (20, 12), (0, 12)]
    points = [at((x, y, 0.0)) for x, y in corners]
    points = [(p[0], p[1], float(floor.height(p[0], p[1])) + bottom + altitude) for p in points]
    path = Path(points, speed=0.5 * np.sqrt(scale), corner_radius=1.0 * scale)
    return {"path": path, "current": (0.0, 0.2 * np.sqrt(scale), 0.0), "duration": _mission_time(path.duration),
            "seafloor": floor, "altitude": altitude}  # fmt: skip


def _harbour(at, scale: float, vehicle: Vehicle) -> dict:
    """A goal under a pier's deck (x, y, z offsets from the start, m, x s): the pier runs along x from
    8 to 20 m, 6 m wide, its 1 m deck from 1 to 2 m above the start's depth on two rows of four piles
    (r = 0.3 m, at y = +-2.5 m); a 3 m quay wall across its end (x = 20 to 23 m, 30 m long); the
    bottom slopes up towards the wall, from 8 m below the start's depth at x = 0 to 6 m at the wall.
    The goal is at (14.25, 0, -1), between the piles and 2 m under the deck. Each structure is a mesh
    baked into its own distance grid (cell and padding from the vehicle's collision spheres)."""
    o = at((0.0, 0.0, 0.0))
    h = lambda x: -8.0 + 0.1 * x  # noqa: E731 (offset from the start's depth at scale 1)
    n = 81
    xs, ys = np.linspace(-10.0, 30.0, n), np.linspace(-15.0, 15.0, 61)
    heights = o[2] + scale * np.tile(h(xs), (len(ys), 1))
    floor = Seafloor(heights, o[:2] + scale * np.array([-10.0, -15.0]), scale * (xs[1] - xs[0]), source="harbour bottom")
    piles = [prism_mesh((x, y), 0.3, h(x) - 0.5, 1.5) for x in (9.0, 12.5, 16.0, 19.5) for y in (-2.5, 2.5)]
    pier = merge_meshes([box_mesh((8.0, -3.0, 1.0), (20.0, 3.0, 2.0)), *piles])
    wall = box_mesh((20.0, -15.0, h(20.0) - 1.0), (23.0, 15.0, 4.0))
    structures = _baked(tuple(map(float, o)), scale, grid_cell_for(vehicle), grid_padding_for(vehicle), pier, wall)
    return {"obstacles": structures, "seafloor": floor, "duration": 60.0}


_BAKED: dict = {}


def _baked(origin: tuple, scale: float, cell: float, pad: float, pier, wall) -> tuple:
    """The harbour's mesh obstacles, baked once per placement and grid (they are immutable)."""
    key = (origin, scale, cell, pad)
    if key not in _BAKED:
        _BAKED[key] = tuple(MeshObstacle(v, f, position=origin, scale=scale, cell=cell, padding=pad,
                                         source=f"harbour {name}")
                            for name, (v, f) in (("pier", pier), ("quay wall", wall)))  # fmt: skip
    return _BAKED[key]


def _helix(at, scale: float, vehicle: Vehicle) -> dict:
    """A timed spiral descent: radius 5 m, 2 m of depth per turn, two turns of 120 s each, from the
    start (the circle's centre 5 m to its left); lengths x s, times x sqrt(s) (speeds x sqrt(s))."""
    turn = 120.0 * np.sqrt(scale)
    t = np.linspace(0.0, 2.0 * turn, 121)
    phase = 2.0 * np.pi * t / turn
    points = [at((5.0 * np.sin(f), 5.0 * (1.0 - np.cos(f)), -2.0 * f / (2.0 * np.pi))) for f in phase]
    return {"trajectory": Trajectory(t, points), "duration": _mission_time(2.0 * turn)}


def _station_keeping(at, scale: float, vehicle: Vehicle) -> dict:
    """Hold the start 120 s under a periodic push: 8 % of the surge and sway action limits, 8 s period,
    as a sine sampled every 0.5 s (world frame)."""
    times = np.arange(0.0, 120.0, 0.5)
    push = 0.08 * np.sin(2.0 * np.pi * times / 8.0)
    return {"duration": 120.0,
            "external_forces": tuple((float(t), (float(f), float(f), 0.0, 0.0, 0.0, 0.0)) for t, f in zip(times, push))}  # fmt: skip


def _mission_time(nominal: float) -> float:
    """A run's duration for a mission of ``nominal`` seconds: 15 % and 20 s more, whole seconds."""
    return float(np.ceil(1.15 * nominal + 20.0))


_FIRST_CYLINDER = ((5.0, 1.0, -15.0), (5.0, 1.0, 5.0), 1.0)  # vertical, 20 m
SCENARIOS: dict[str, _BuiltIn] = {
    "forward": _BuiltIn("10 m surge to (10, 0, -50)", (10.0, 0.0, 0.0)),
    "back": _BuiltIn("10 m back to (-10, 0, -50)", (-10.0, 0.0, 0.0)),
    "up": _BuiltIn("10 m up to (0, 0, -40)", (0.0, 0.0, 10.0)),
    "down": _BuiltIn("10 m down to (0, 0, -60)", (0.0, 0.0, -10.0)),
    "obstacles": _BuiltIn(
        "to (15, 0, -50) past two vertical 20 m cylinders (r = 1 m), the mppi-tf layout",
        (15.0, 0.0, 0.0),
        (_FIRST_CYLINDER, ((10.0, -0.5, -15.0), (10.0, -0.5, 5.0), 1.0)),
    ),
    "obstacles-over-under": _BuiltIn(
        "to (15, 0, -50): a vertical cylinder, then one lying across the path at depth (over or under)",
        (15.0, 0.0, 0.0),
        (_FIRST_CYLINDER, ((10.0, -6.0, 0.0), (10.0, 6.0, 0.0), 1.0)),
    ),
    "obstacles-low": _BuiltIn(
        "to (15, 0, -50): a vertical cylinder, then one lying across the path 0.6 m below the goal depth",
        (15.0, 0.0, 0.0),
        (_FIRST_CYLINDER, ((10.0, -6.0, -0.6), (10.0, 6.0, -0.6), 1.0)),
    ),
    "step-disturbance": _BuiltIn(
        "hold (0, 0, -50); at t = 20 s a sideways push of 20 % of the y action limit (500 N on the RexROV2)",
        (0.0, 0.0, 0.0),
        fields=(("external_forces", ((20.0, (0.0, 0.2, 0.0, 0.0, 0.0, 0.0)),)),),
    ),
    "survey": _BuiltIn(
        "lawnmower survey: 4 legs of 20 m, 4 m apart, at 0.5 m/s, unmodelled 0.2 m/s current across the legs",
        None,
        mission=_survey,
    ),
    "terrain-survey": _BuiltIn(
        "the survey lawnmower at 2 m altitude over a generated seabed: 2 % slope, 0.3 m roughness, a 4 m ridge "
        "across the legs; unmodelled 0.2 m/s current",
        None,
        mission=_terrain_survey,
        scale_by="size",
        weights=SURVEY_LINE_WEIGHTS,
    ),
    "harbour": _BuiltIn(
        "to a goal 2 m under a pier's deck, between its piles, beside a quay wall, over a sloping bottom (meshes)",
        (14.25, 0.0, -1.0),
        mission=_harbour,
        scale_by="size",
    ),
    "helix": _BuiltIn("timed spiral descent: radius 5 m, 2 m down per turn, two turns of 120 s", None, mission=_helix),
    "station-keeping": _BuiltIn(
        "hold (0, 0, -50) 120 s under a periodic push of 8 % of the surge and sway limits (8 s period)",
        (0.0, 0.0, 0.0),
        mission=_station_keeping,
    ),
}


_FILE_KEYS = {
    "name", "waypoints", "start", "vehicle", "buoyancy", "obstacles", "duration", "control_period", "physics_dt",
    "current", "state_weights", "switch_distance", "thruster_health", "thruster_faults", "external_forces",
    "description", "path",
    "trajectory",
    "plant_damping_scale", "plant_added_mass_scale", "seafloor", "altitude",
}  # fmt: skip
_MISSION_KEYS = ("waypoints", "path", "trajectory")  # a file holds exactly one


_FILE_STRINGS = {"name", "vehicle", "buoyancy", "description", "seafloor.heightmap"}  # every other value is a number or a list of them
_FILE_NULLABLE = {"current", "thruster_health", "plant_damping_scale", "plant_added_mass_scale"}
MAX_FILE_ENTRIES = 1_000_000
MAX_FILE_INT = 10**18  # integers beyond this are refused by magnitude (no float overflow later)


def _check_file_values(data: dict, p: pathlib.Path, label: str = "scenario file") -> None:
    """Every value of a scenario file is of the kind its key takes (ValueError naming the file and the
    key path): strings only for ``name``, ``vehicle``, ``buoyancy``, ``description`` and an obstacle's
    ``type``; finite numbers (never ``true``/``false``) everywhere else; objects only for obstacles;
    null only for ``current`` and ``thruster_health``."""
    todo = [(key, value, key) for key, value in reversed(data.items())]  # a stack: the first entry first
    seen = 0
    while todo:
        where, v, key = todo.pop()
        seen += 1
        if seen > MAX_FILE_ENTRIES:
            raise ValueError(f"{label} {p} has more than {MAX_FILE_ENTRIES} values")
        obstacle = where.startswith("obstacles[") and where.count("[") == 1
        if isinstance(v, str) and where == "path.heading":
            continue
        if isinstance(v, bool):
            kind = "a string" if where in _FILE_STRINGS else "a number"
            raise ValueError(f"{label} {p}: {where} must be {kind}, got {json.dumps(v)}")
        if v is None:
            if where not in _FILE_NULLABLE:
                raise ValueError(f"{label} {p}: {where} must not be null")
        elif isinstance(v, str):
            if where not in _FILE_STRINGS and not (obstacle and where.endswith((".type", ".file", ".grid"))):
                raise ValueError(f"{label} {p}: {where} must be a number, got {v!r}")
        elif where in _FILE_STRINGS:
            raise ValueError(f"{label} {p}: {where} must be a string, got {v!r}")
        elif isinstance(v, (int, float)):
            if isinstance(v, int) and abs(v) > MAX_FILE_INT:
                raise ValueError(f"{label} {p}: {where} must be a finite number, got an integer of "
                                 f"{len(str(abs(v)))} digits")  # fmt: skip
            if not np.isfinite(v):
                raise ValueError(f"{label} {p}: {where} must be a finite number, got {v!r}")
        elif isinstance(v, list):
            todo += reversed([(f"{where}[{i}]", item, key) for i, item in enumerate(v)])
        elif isinstance(v, dict) and key == "obstacles" and where.count("[") == 1 and "." not in where:
            todo += reversed([(f"{where}.{k}", item, key) for k, item in v.items()])
        elif isinstance(v, dict) and key == "thruster_faults" and where.count("[") == 1 and "." not in where:
            todo += reversed([(f"{where}.{k}", item, key) for k, item in v.items()])
        elif isinstance(v, dict) and where in ("path", "trajectory", "seafloor"):
            todo += reversed([(f"{where}.{k}", item, key) for k, item in v.items()])
        else:
            what = "an object" if isinstance(v, dict) else f"a {type(v).__name__}"
            kind = ("a list of obstacle objects" if where == "obstacles" else "a mapping" if where in ("path", "trajectory")
                    else "a list of {time, thruster, health} objects" if where == "thruster_faults"
                    else "a number or a list of numbers")  # fmt: skip
            raise ValueError(f"{label} {p}: {where} must be {kind}, not {what}")


def _file_goal(value, where: str) -> np.ndarray:
    """A waypoint from a file: a position [x, y, z] or a full 13-vector state."""
    numbers = isinstance(value, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    a = np.asarray(value, dtype=float) if numbers else None
    if a is None or a.shape not in ((3,), (13,)):
        raise ValueError(f"{where} must be a list of 3 (position) or 13 (state) numbers, got {value!r}")
    return make_state(a) if a.shape == (3,) else a


def _read_mapping(p: pathlib.Path, kind: str) -> dict:
    """The mapping in the JSON or YAML file ``p`` (ValueError naming the file as ``kind``): a regular
    UTF-8 file of at most 16 MiB (:func:`warp_mppi.files.read_input`: never a device or a FIFO),
    nesting and YAML aliases bounded and no duplicate keys (:func:`~warp_mppi.files.parse_data`),
    holding a mapping with string keys."""
    data = files.parse_data(files.read_input(p, kind), p, kind)
    if not isinstance(data, dict):
        raise ValueError(f"{kind} {p} must hold a mapping (a JSON object)")
    if not all(isinstance(k, str) for k in data):
        raise ValueError(f"{kind} {p}: keys must be strings, got {sorted(map(repr, data))}")
    return data


def load_path(path) -> Path:
    """A :class:`~warp_mppi.reference.Path` from a JSON or YAML file holding a scenario file's ``path``
    mapping (``{points, speed, heading, corner_radius}``), at its top level or under a ``path`` key."""
    p = pathlib.Path(path)
    data = _read_mapping(p, "path file")
    if set(data) == {"path"}:
        data = data["path"]
    if isinstance(data, dict):
        _check_file_values({"path": data}, p, "path file")
    return path_from_dict(data, f"path file {p}")


def with_path(scenario: Scenario, path: Path, *, duration: float | None = None) -> Scenario:
    """``scenario`` following ``path`` instead of its mission, for ``duration`` s (None: the path's
    time at its speed, plus 15 % and 20 s)."""
    return scenario.replace(waypoints=(), path=path, trajectory=None,
                            duration=duration if duration is not None else _mission_time(path.duration))  # fmt: skip


def load_scenario(path) -> Scenario:
    """A :class:`Scenario` from a JSON or YAML file (``.json``, ``.yaml``, ``.yml``).

    Keys: ``name``, exactly one of ``waypoints`` (list of [x, y, z] or 13-vector states), ``path``
    (``{points: [[x, y, z], ...], speed: m/s, heading: along | yaw degrees, corner_radius: m}``) and
    ``trajectory`` (``{times: [s, ...], points: [[x, y, z], ...], yaws: [degrees, ...]}``, yaws
    optional), see :mod:`warp_mppi.reference`; and optionally ``start``
    ([x, y, z] or a state), ``vehicle`` (a built-in name or a vehicle file; a relative path is taken
    from the scenario file's folder), ``buoyancy``, ``obstacles`` (list of ``{"type": "cylinder", "p1", "p2",
    "radius"}``, ``{"type": "sphere", "center", "radius"}`` or ``{"type": "mesh", "file", "position",
    "yaw", "scale", "grid"}``: an STL/OBJ file, or a saved distance grid, relative to the scenario
    file's folder, :class:`warp_mppi.structures.MeshObstacle`), ``duration``, ``control_period``,
    ``physics_dt``, ``current``, ``state_weights``, ``switch_distance``, ``thruster_health``,
    ``thruster_faults`` (``[{time: s, thruster: 0-based index, health: 0..1}, ...]``),
    ``description``, ``seafloor`` (``{heightmap: file, origin: [x, y], cell: m}``, the file relative
    to the scenario file's folder, :func:`warp_mppi.terrain.load_seafloor`) and ``altitude`` (m). Errors name the file and the offending key: values of the wrong kind (``true``
    as a radius, a string for a number), files over 16 MiB or nested too deeply are refused.
    """
    p = pathlib.Path(path)
    data = _read_mapping(p, "scenario file")
    unknown = set(data) - _FILE_KEYS
    if unknown:
        raise ValueError(f"scenario file {p}: unknown keys {sorted(unknown)}; allowed: {sorted(_FILE_KEYS)}")
    _check_file_values(data, p)
    if "name" not in data:
        raise ValueError(f"scenario file {p}: missing key 'name'")
    missions = [k for k in _MISSION_KEYS if k in data]
    if len(missions) != 1:
        raise ValueError(f"scenario file {p} must hold exactly one of waypoints, path and trajectory; "
                         f"it has {', '.join(missions) if missions else 'none'}")  # fmt: skip
    fields = dict(data)
    if "waypoints" in data:
        if not isinstance(data["waypoints"], list):
            raise ValueError(f"scenario file {p}: waypoints must be a list")
        fields["waypoints"] = tuple(_file_goal(w, f"scenario file {p}: waypoints[{i}]") for i, w in enumerate(data["waypoints"]))
    if "path" in data:
        fields["path"] = path_from_dict(data["path"], f"scenario file {p}: path")
    if "trajectory" in data:
        fields["trajectory"] = trajectory_from_dict(data["trajectory"], f"scenario file {p}: trajectory")
    if "start" in data:
        fields["start"] = _file_goal(data["start"], f"scenario file {p}: start")
    if "seafloor" in data:
        fields["seafloor"] = seafloor_from_dict(data["seafloor"], p.parent, f"scenario file {p}: seafloor")
    if not isinstance(data.get("obstacles", []), list):
        raise ValueError(f"scenario file {p}: obstacles must be a list")
    if "thruster_faults" in data:
        faults = data["thruster_faults"]
        if not isinstance(faults, list) or not all(isinstance(f, dict) for f in faults):
            raise ValueError(f"scenario file {p}: thruster_faults must be a list of {{time, thruster, health}} objects")
        fields["thruster_faults"] = tuple(faults)
    vehicle = data.get("vehicle")
    if isinstance(vehicle, str) and not vehicles.is_builtin(vehicle) and not pathlib.Path(vehicle).is_absolute():
        fields["vehicle"] = str(p.parent / vehicle)
    meshes = [o for o in data.get("obstacles", []) if isinstance(o, dict) and o.get("type") == "mesh"]
    body = None
    if meshes:  # the grids' cell and padding come from the vehicle's collision spheres
        try:
            body = vehicles.load(fields.get("vehicle", "rexrov2"))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"scenario file {p}: {exc}") from None

    def obstacle(o, where):
        if isinstance(o, dict) and o.get("type") == "mesh":
            return MeshObstacle.from_dict(o, where, p.parent, cell=grid_cell_for(body), padding=grid_padding_for(body))
        return obstacle_from_dict(o, where)

    fields["obstacles"] = tuple(obstacle(o, f"scenario file {p}: obstacles[{i}]") for i, o in enumerate(data.get("obstacles", [])))
    try:
        return Scenario(**fields)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"scenario file {p}: {exc}") from None


SCENARIO_SUFFIXES = (".json", ".yaml", ".yml")


def get_scenario(name: str, **changes) -> Scenario:
    """A built-in scenario by name (see :data:`SCENARIOS`) or a scenario file (:func:`load_scenario`),
    with optional field changes."""
    if str(name).endswith(SCENARIO_SUFFIXES):
        sc = load_scenario(name)
        return sc.replace(**changes) if changes else sc
    if name not in SCENARIOS:
        raise ValueError(f"scenario must be one of {', '.join(SCENARIOS)}; got {name!r}")
    sc = SCENARIOS[name].build(name, changes.pop("vehicle", "rexrov2"))
    return sc.replace(**changes) if changes else sc
