"""Closed-loop scenarios: definition, the paper's tasks, the runner, metrics and result files."""

from __future__ import annotations

import csv
import dataclasses
import json
import pathlib
import time
from collections.abc import Callable, Sequence

import numpy as np

from . import _wp
from .controller import MPPIConfig, MPPIController, check_goal, make_goal
from .obstacles import Cylinder, Sphere, check_obstacles, clearance
from .pid import PID, CascadePID, _rotation, euler_from_rotation
from .sim import Simulator
from .vehicles import BUOYANCIES, rexrov2

CONTROLLERS = ("mppi", "pid", "cascade")
# Q of the paper's task files (MT p3.9 config/tasks/*.yaml): no weight on heave velocity.
TASK_WEIGHTS = (10.0, 10.0, 10.0, 100.0, 10.0, 10.0, 0.0, 10.0, 10.0, 10.0)
START = (0.0, 0.0, -50.0)
AXES = ("x", "y", "z", "roll", "pitch", "yaw")


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A closed-loop experiment on the plant simulator.

    Attributes:
        name: label.
        waypoints: goal states (each 13,); the next is taken when the position is within
            ``switch_distance`` (m) of the current one; the last is held.
        start: initial plant state (13,).
        buoyancy: plant buoyancy variant ("neutral", "negative", "positive", "stock").
        obstacles: Cylinder / Sphere obstacles.
        duration: simulated time (s, > 0).
        control_period: seconds between commands (> 0).
        physics_dt: plant sub-step (s).
        current: constant world-frame current (3,) m/s, or None.
        state_weights: MPPI stage weights Q (10) for this task.
        switch_distance: waypoint switching radius (m).
        thruster_health: per-thruster health (6,) in [0, 1] of the plant.
        description: one line for ``warp-mppi list``.
    """

    name: str
    waypoints: tuple
    start: np.ndarray = dataclasses.field(default_factory=lambda: make_goal(START))
    buoyancy: str = "neutral"
    obstacles: tuple = ()
    duration: float = 60.0
    control_period: float = 0.1
    physics_dt: float = 0.01
    current: tuple | None = None
    state_weights: tuple = TASK_WEIGHTS
    switch_distance: float = 0.5
    thruster_health: tuple = (1.0,) * 6
    description: str = ""

    def __post_init__(self):
        wps = tuple(check_goal(w) for w in self.waypoints) if len(self.waypoints) else ()
        if not wps:
            raise ValueError("waypoints must hold at least one goal state")
        object.__setattr__(self, "waypoints", wps)
        object.__setattr__(self, "start", _wp.as_states(self.start, name="start")[0])
        if self.buoyancy not in BUOYANCIES:
            raise ValueError(f"buoyancy must be one of {', '.join(BUOYANCIES)}; got {self.buoyancy!r}")
        object.__setattr__(self, "obstacles", check_obstacles(self.obstacles))
        _wp.positive("duration", self.duration)
        _wp.positive("control_period", self.control_period)
        _wp.positive("physics_dt", self.physics_dt)
        _wp.positive("switch_distance", self.switch_distance)

    def replace(self, **changes) -> Scenario:
        return dataclasses.replace(self, **changes)


def _task(name, goal, description, **kw) -> Scenario:
    return Scenario(name=name, waypoints=(make_goal(goal),), description=description, **kw)


def _obstacle_pair(second: Cylinder) -> tuple:
    return (Cylinder([5.0, 1.0, -65.0], [5.0, 1.0, -45.0], 1.0), second)


SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "forward": lambda: _task("forward", (10.0, 0.0, -50.0), "10 m surge to (10, 0, -50)"),
    "back": lambda: _task("back", (-10.0, 0.0, -50.0), "10 m back to (-10, 0, -50)"),
    "up": lambda: _task("up", (0.0, 0.0, -40.0), "10 m up to (0, 0, -40)"),
    "down": lambda: _task("down", (0.0, 0.0, -60.0), "10 m down to (0, 0, -60)"),
    "obstacles": lambda: _task(
        "obstacles",
        (15.0, 0.0, -50.0),
        "to (15, 0, -50) past two vertical 20 m cylinders (r = 1 m), the mppi-tf layout",
        obstacles=_obstacle_pair(Cylinder([10.0, -0.5, -65.0], [10.0, -0.5, -45.0], 1.0)),
    ),
    "obstacles-over-under": lambda: _task(
        "obstacles-over-under",
        (15.0, 0.0, -50.0),
        "to (15, 0, -50): a vertical cylinder, then one lying across the path at depth (over or under)",
        obstacles=_obstacle_pair(Cylinder([10.0, -6.0, -50.0], [10.0, 6.0, -50.0], 1.0)),
    ),
}


_FILE_KEYS = {
    "name", "waypoints", "start", "buoyancy", "obstacles", "duration", "control_period", "physics_dt",
    "current", "state_weights", "switch_distance", "thruster_health", "description",
}  # fmt: skip


def _file_goal(value, where: str) -> np.ndarray:
    """A waypoint from a file: a position [x, y, z] or a full 13-vector state."""
    a = np.asarray(value, dtype=float) if isinstance(value, list) else None
    if a is None or a.shape not in ((3,), (13,)):
        raise ValueError(f"{where} must be a list of 3 (position) or 13 (state) numbers, got {value!r}")
    return make_goal(a) if a.shape == (3,) else a


def _file_obstacle(entry, where: str):
    if not isinstance(entry, dict) or entry.get("type") not in ("cylinder", "sphere"):
        raise ValueError(f"{where} must be an object with type 'cylinder' or 'sphere', got {entry!r}")
    keys = {"cylinder": {"type", "p1", "p2", "radius"}, "sphere": {"type", "center", "radius"}}[entry["type"]]
    if set(entry) != keys:
        raise ValueError(f"{where} ({entry['type']}) needs exactly the keys {sorted(keys)}, got {sorted(entry)}")
    try:
        if entry["type"] == "cylinder":
            return Cylinder(entry["p1"], entry["p2"], entry["radius"])
        return Sphere(entry["center"], entry["radius"])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None


def load_scenario(path) -> Scenario:
    """A :class:`Scenario` from a JSON file.

    Keys: ``name``, ``waypoints`` (list of [x, y, z] or 13-vector states), and optionally ``start``
    ([x, y, z] or a state), ``buoyancy``, ``obstacles`` (list of ``{"type": "cylinder", "p1", "p2",
    "radius"}`` or ``{"type": "sphere", "center", "radius"}``), ``duration``, ``control_period``,
    ``physics_dt``, ``current``, ``state_weights``, ``switch_distance``, ``thruster_health``,
    ``description``. Errors name the file and the offending key.
    """
    p = pathlib.Path(path)
    try:
        data = json.loads(p.read_text())
    except OSError as exc:
        raise ValueError(f"scenario file {p} cannot be read: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"scenario file {p} is not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"scenario file {p} must hold a JSON object")
    unknown = set(data) - _FILE_KEYS
    if unknown:
        raise ValueError(f"scenario file {p}: unknown keys {sorted(unknown)}; allowed: {sorted(_FILE_KEYS)}")
    for key in ("name", "waypoints"):
        if key not in data:
            raise ValueError(f"scenario file {p}: missing key {key!r}")
    if not isinstance(data["waypoints"], list):
        raise ValueError(f"scenario file {p}: waypoints must be a list")
    fields = dict(data)
    fields["waypoints"] = tuple(_file_goal(w, f"{p}: waypoints[{i}]") for i, w in enumerate(data["waypoints"]))
    if "start" in data:
        fields["start"] = _file_goal(data["start"], f"{p}: start")
    fields["obstacles"] = tuple(
        _file_obstacle(o, f"{p}: obstacles[{i}]") for i, o in enumerate(data.get("obstacles", []))
    )
    for key in ("state_weights", "thruster_health", "current"):
        if fields.get(key) is not None:
            fields[key] = tuple(fields[key])
    try:
        return Scenario(**fields)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"scenario file {p}: {exc}") from None


def get_scenario(name: str, **changes) -> Scenario:
    """A built-in scenario by name (see :data:`SCENARIOS`) or a ``.json`` scenario file
    (:func:`load_scenario`), with optional field changes."""
    if str(name).endswith(".json"):
        sc = load_scenario(name)
        return sc.replace(**changes) if changes else sc
    if name not in SCENARIOS:
        raise ValueError(f"scenario must be one of {', '.join(SCENARIOS)}; got {name!r}")
    return SCENARIOS[name]().replace(**changes) if changes else SCENARIOS[name]()


def make_controller(
    name: str, scenario: Scenario, *, config: MPPIConfig | None = None, gains: str = "paper"
):
    """The controller ``name`` ("mppi", "pid", "cascade") for ``scenario``, aimed at its first waypoint.

    MPPI uses the paper's neutral diagonal prediction model whatever the plant's buoyancy, and the
    scenario's task weights unless ``config`` sets them.
    """
    goal = scenario.waypoints[0]
    if name == "mppi":
        cfg = config or MPPIConfig(state_weights=scenario.state_weights, dt=scenario.control_period)
        return MPPIController(cfg, rexrov2("controller", "neutral"), goal, scenario.obstacles)
    if name == "pid":
        return PID(goal, gains=gains, dt=scenario.control_period)
    if name == "cascade":
        return CascadePID(goal, gains=gains, dt=scenario.control_period)
    raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}; got {name!r}")


@dataclasses.dataclass
class Result:
    """Time series of a closed-loop run (N control steps) and its metrics.

    Attributes:
        time: (N+1,) s; states: (N+1, 13) plant states at those times; commands: (N, 6) wrenches;
        thrusts: (N, 6) thrust at the end of each step (N); cost: (N,) min rollout cost (NaN for
        PIDs); ess: (N,) effective sample size (NaN for PIDs); compute_ms: (N,) time per command;
        goal_index: (N,) active waypoint; metrics: dict (see :func:`compute_metrics`).
    """

    scenario: str
    controller: str
    buoyancy: str
    time: np.ndarray
    states: np.ndarray
    commands: np.ndarray
    thrusts: np.ndarray
    cost: np.ndarray
    ess: np.ndarray
    compute_ms: np.ndarray
    goal_index: np.ndarray
    metrics: dict

    def metrics_json(self) -> str:
        """The labels and metrics as JSON text."""
        meta = {"scenario": self.scenario, "controller": self.controller, "buoyancy": self.buoyancy}
        return json.dumps({**meta, "metrics": self.metrics}, indent=2, default=float)

    def save(self, directory, *, stem: str | None = None, overwrite: bool = False) -> list[pathlib.Path]:
        """Write ``<stem>.csv`` (time series) and ``<stem>.json`` (metrics) into ``directory``.

        Raises FileExistsError rather than overwrite, unless ``overwrite``.
        """
        d = pathlib.Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        stem = stem or f"{self.scenario}_{self.buoyancy}_{self.controller}"
        paths = [d / f"{stem}.csv", d / f"{stem}.json"]
        for p in paths:
            if p.exists() and not overwrite:
                raise FileExistsError(f"{p} exists; pass overwrite=True (--force) to replace it")
        header = ["time"] + [f"x{i}" for i in range(13)] + [f"u{i}" for i in range(6)]
        header += [f"f{i}" for i in range(6)] + ["cost", "ess", "compute_ms", "goal_index"]
        with open(paths[0], "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            for i in range(len(self.commands)):
                w.writerow(
                    [f"{self.time[i]:.3f}", *self.states[i], *self.commands[i], *self.thrusts[i],
                     self.cost[i], self.ess[i], self.compute_ms[i], int(self.goal_index[i])]
                )  # fmt: skip
        paths[1].write_text(self.metrics_json())
        return paths


def axis_errors(states: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """(N, 6) world position error p - p_g and attitude error Euler(R_g^T R) (roll, pitch, yaw)."""
    rg = _rotation(goal[3:7])
    ang = np.array([euler_from_rotation(rg.T @ _rotation(q)) for q in states[:, 3:7]])
    return np.hstack([states[:, :3] - goal[:3], ang])


def compute_metrics(
    t: np.ndarray,
    errors: np.ndarray,
    thrusts: np.ndarray,
    dt: float,
    clearances: np.ndarray,
    compute_ms: np.ndarray,
    *,
    threshold: float = 0.1,
    steady_window: float = 10.0,
) -> dict:
    """Metrics of a run.

    Args:
        t: (N+1,) times (s); errors: (N+1, 6) per-axis errors (m, rad) against the final goal;
        thrusts: (N, 6) (N); dt: control period (s); clearances: (N+1,) distance to the nearest
        obstacle (m, inf without obstacles); compute_ms: (N,) command times.
        threshold: response-time threshold on |error| (m or rad); steady_window: seconds at the end
        over which the steady error is averaged.

    Returns:
        ``response_time`` (first t with |e| < threshold, per axis; None if never), ``overshoot`` (largest excursion past the goal on axes that start more than
        ``threshold`` away, else 0), ``steady_error`` (mean |e| over the last ``steady_window`` s),
        ``rms_error``, ``final_error`` (position norm), ``energy`` (sum |f| dt, N s),
        ``min_clearance`` (m), ``collisions`` (steps inside an obstacle) and compute-time percentiles.
    """
    response, overshoot, steady, rms = {}, {}, {}, {}
    tail = t >= t[-1] - steady_window
    for i, axis in enumerate(AXES):
        e = errors[:, i]
        inside = np.nonzero(np.abs(e) < threshold)[0]
        response[axis] = float(t[inside[0]]) if len(inside) else None
        e0 = e[0]
        overshoot[axis] = float(max(0.0, np.max(-np.sign(e0) * e))) if abs(e0) > threshold else 0.0
        steady[axis] = float(np.mean(np.abs(e[tail])))
        rms[axis] = float(np.sqrt(np.mean(e**2)))
    pct = np.percentile(compute_ms, [50, 95, 99]) if len(compute_ms) else [np.nan] * 3
    return {
        "response_time": response,
        "overshoot": overshoot,
        "steady_error": steady,
        "rms_error": rms,
        "final_error": float(np.linalg.norm(errors[-1, :3])),
        "energy": float(np.sum(np.abs(thrusts)) * dt),
        "min_clearance": float(np.min(clearances)),
        "collisions": int(np.sum(clearances <= 0.0)),
        "compute_ms": {"p50": float(pct[0]), "p95": float(pct[1]), "p99": float(pct[2])},
    }


def controller_limits(controller) -> np.ndarray:
    """The symmetric wrench limits (6,) of any of the three controllers."""
    if isinstance(controller, MPPIController):
        return np.asarray(controller.config.action_limits)
    return np.asarray(controller.limits)


def run(
    scenario: Scenario,
    controller,
    *,
    controller_name: str | None = None,
    device="cpu",
    recorder=None,
    progress: Callable[[int, int], None] | None = None,
    state_noise: Sequence[float] | None = None,
    rng: np.random.Generator | None = None,
    measurement_fault: Callable[[int, np.ndarray], np.ndarray] | None = None,
) -> Result:
    """Run ``controller`` (anything with set_goal/reset/command) on the scenario's plant.

    Args:
        scenario: the :class:`Scenario`.
        controller: MPPIController, PID or CascadePID.
        controller_name: label for the result (defaults to the class name).
        device: Warp device of the plant simulator.
        recorder: optional :class:`warp_mppi.record.Recorder`, logged every step.
        progress: optional ``callback(step, total)``.
        state_noise: optional std (13,) of Gaussian noise added to the measured state.
        rng: generator for ``state_noise``.
        measurement_fault: optional ``f(step, measured) -> measured`` to corrupt measurements; a
            non-finite measurement is replaced by the last good one and counted in
            ``metrics["invalid_measurements"]``.
    """
    sim = Simulator(
        rexrov2("plant", scenario.buoyancy), physics_dt=scenario.physics_dt, current=scenario.current, device=device
    )
    sim.set_thruster_health(scenario.thruster_health)
    sim.reset(scenario.start)
    controller.reset()
    controller.set_goal(scenario.waypoints[0])
    steps = int(round(scenario.duration / scenario.control_period))
    n = len(scenario.waypoints)
    states = np.empty((steps + 1, 13))
    commands, thrusts = np.empty((steps, 6)), np.empty((steps, 6))
    cost, ess, compute = np.full(steps, np.nan), np.full(steps, np.nan), np.empty(steps)
    goal_index = np.empty(steps, dtype=int)
    x = scenario.start.copy()
    states[0] = x
    last_good = x
    invalid = infeasible = 0
    wp_i = 0
    noise = None if state_noise is None else np.asarray(state_noise, float)
    rng = rng or np.random.default_rng(0)
    is_mppi = isinstance(controller, MPPIController)
    for k in range(steps):
        if wp_i < n - 1 and np.linalg.norm(x[:3] - scenario.waypoints[wp_i][:3]) < scenario.switch_distance:
            wp_i += 1
            controller.set_goal(scenario.waypoints[wp_i])
        measured = x if noise is None else x + rng.normal(size=13) * noise
        if measurement_fault is not None:
            measured = measurement_fault(k, measured)
        if np.all(np.isfinite(measured)):
            last_good = measured
        else:  # a corrupt measurement: the controller sees the last good one, the run reports it
            invalid += 1
            measured = last_good
        t0 = time.perf_counter()
        u = controller.command(measured)
        compute[k] = (time.perf_counter() - t0) * 1e3
        x = sim.step(u, scenario.control_period)[0]
        f = sim.thrusts[0]
        commands[k], thrusts[k], states[k + 1], goal_index[k] = u, f, x, wp_i
        info = controller.info if is_mppi else None
        if info is not None:
            cost[k], ess[k] = info.min_cost, info.ess
            infeasible += int(info.all_infeasible)
        if recorder is not None:
            recorder.log_step(k, (k + 1) * scenario.control_period, x, u, f, controller, compute[k])
        if progress is not None:
            progress(k + 1, steps)
    t = np.arange(steps + 1) * scenario.control_period
    errors = axis_errors(states, scenario.waypoints[-1])
    clear = clearance(scenario.obstacles, states[:, :3])
    metrics = compute_metrics(t, errors, thrusts, scenario.control_period, clear, compute)
    metrics["invalid_measurements"] = invalid
    metrics["infeasible_steps"] = infeasible
    metrics["commands_within_limits"] = bool(
        np.all(np.isfinite(commands)) and np.all(np.abs(commands) <= np.asarray(controller_limits(controller)) + 1e-9)
    )
    return Result(
        scenario=scenario.name,
        controller=controller_name or type(controller).__name__,
        buoyancy=scenario.buoyancy,
        time=t,
        states=states,
        commands=commands,
        thrusts=thrusts,
        cost=cost,
        ess=ess,
        compute_ms=compute,
        goal_index=goal_index,
        metrics=metrics,
    )


def summary_line(result: Result) -> str:
    """One line of the main metrics."""
    m = result.metrics
    rt = {a: v for a, v in m["response_time"].items() if a in ("x", "y", "z")}
    rts = ", ".join(f"{a} {'-' if v is None else f'{v:.1f} s'}" for a, v in rt.items())
    ov = max(m["overshoot"][a] for a in ("x", "y", "z"))
    return (
        f"{result.scenario} [{result.buoyancy}] {result.controller}: final error {m['final_error']:.3f} m, "
        f"response ({rts}), overshoot {ov:.3f} m, steady z {m['steady_error']['z']:.3f} m, "
        f"energy {m['energy']:.0f} N s, clearance {m['min_clearance']:.2f} m, collisions {m['collisions']}, "
        f"compute p50 {m['compute_ms']['p50']:.2f} ms"
    )
