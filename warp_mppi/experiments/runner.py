"""The closed-loop runner: a controller for a scenario, the plant stepped under its commands, metrics."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

from .. import checks
from ..control import PID, CascadePID, Controller, MPPIConfig, MPPIController, StepInfo
from ..control.los import LineOfSight
from ..control.mppi import config_file_fields
from ..control.pid import gains_for
from ..obstacles import box_surface_points, clearance, hull_clearance, hull_points_world
from ..record import Recorder
from ..reference import Path
from ..sim import Simulator
from ..state import axis_errors
from ..terrain import hull_bottom_depth
from .metrics import altitude_metrics, compute_metrics, reference_metrics
from .results import Result
from .scenario import Scenario, get_scenario

CONTROLLERS = ("mppi", "pid", "cascade")


def make_controller(name: str, scenario: Scenario, *, config: MPPIConfig | None = None, gains: str = "paper"):
    """The controller ``name`` ("mppi", "pid", "cascade") for ``scenario``, given its mission
    (:func:`set_mission`: its first waypoint, its path or its trajectory).

    MPPI predicts with the vehicle's "controller" variant whatever the plant's buoyancy, and uses the
    scenario's task weights and period unless ``config`` is given. All take the vehicle's action limits;
    the PIDs take the ``gains`` preset for the vehicle (:func:`~warp_mppi.control.pid.gains_for`) and,
    on a path or trajectory, integral line-of-sight guidance in front
    (:class:`~warp_mppi.control.los.LineOfSight`), which with the scenario's ``altitude`` guides
    horizontally and holds the altitude over the seafloor under the vehicle.
    """
    goal = scenario.waypoints[0]
    if name == "mppi":
        cfg = config or MPPIConfig(state_weights=scenario.state_weights, dt=scenario.control_period)
        ctl = MPPIController(cfg, scenario.controller_vehicle(), goal, scenario.obstacles, seafloor=scenario.seafloor,
                             altitude=scenario.altitude)  # fmt: skip
    else:
        plant = scenario.plant_vehicle()
        if name == "pid":
            ctl = PID(goal, plant.action_limits, gains=gains_for(plant, gains), dt=scenario.control_period)
        elif name == "cascade":
            cascade = gains_for(plant, gains, cascade=True)
            ctl = CascadePID(goal, plant.action_limits, gains=cascade, dt=scenario.control_period)
        else:
            raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}; got {name!r}")
        if scenario.altitude is not None:  # terrain following: horizontal guidance and an altitude hold
            ctl = LineOfSight(ctl, hull_length=float(plant.hull.size[0]), dt=scenario.control_period,
                              seafloor=scenario.seafloor, altitude=scenario.altitude,
                              bottom_depth=hull_bottom_depth(plant.hull))  # fmt: skip
        elif scenario.reference is not None:
            ctl = LineOfSight(ctl, hull_length=float(plant.hull.size[0]), dt=scenario.control_period)
    set_mission(ctl, scenario)
    return ctl


def set_mission(controller, scenario: Scenario) -> None:
    """Give ``controller`` the scenario's first waypoint, its path (``set_path``) or its trajectory
    (``set_trajectory``); TypeError if the controller cannot follow that kind of reference."""
    ref = scenario.reference
    if ref is None:
        controller.set_goal(scenario.waypoints[0])
        return
    method = "set_path" if isinstance(ref, Path) else "set_trajectory"
    if not callable(getattr(controller, method, None)):
        raise TypeError(f"scenario {scenario.name!r} has a {type(ref).__name__.lower()}, and "
                        f"{type(controller).__name__} has no {method}(); wrap a pose controller in "
                        "warp_mppi.control.los.LineOfSight")  # fmt: skip
    getattr(controller, method)(ref)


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
    tell_thruster_health: bool = False,
) -> Result:
    """Run ``controller`` on the scenario's plant.

    Args:
        scenario: the :class:`Scenario`.
        controller: any :class:`~warp_mppi.control.Controller` (MPPIController, PID, CascadePID or
            your own class with the same members).
        controller_name: label for the result (defaults to the class name).
        device: Warp device of the plant simulator.
        recorder: optional :class:`warp_mppi.record.Recorder`, logged every step.
        progress: optional ``callback(step, total)``.
        state_noise: optional std (13,) of Gaussian noise added to the measured state.
        rng: generator for ``state_noise``.
        measurement_fault: optional ``f(step, measured) -> measured`` to corrupt measurements; a
            non-finite measurement is replaced by the last good one and counted in
            ``metrics["invalid_measurements"]``.
        tell_thruster_health: tell the controller (one with ``set_thruster_health``, a thruster-space
            MPPI) the plant's thruster health (``scenario.health_at``) before the first step and at the
            step at which each ``thruster_faults`` entry takes effect.
    """
    if not isinstance(controller, Controller):
        raise TypeError(
            f"controller must implement warp_mppi.control.Controller (set_goal, reset, command, action_limits, "
            f"info); {type(controller).__name__} does not"
        )
    plant = scenario.plant_vehicle()
    sim = Simulator(plant, physics_dt=scenario.physics_dt, current=scenario.current, device=device)
    if scenario.thruster_health is not None:
        sim.set_thruster_health(scenario.thruster_health)
    sim.reset(scenario.start)
    controller.reset()
    set_mission(controller, scenario)
    steps = int(round(scenario.duration / scenario.control_period))
    n = len(scenario.waypoints)
    states = np.empty((steps + 1, 13))
    commands, thrusts = np.empty((steps, 6)), np.empty((steps, sim.thruster_count))
    cost, ess, compute = np.full(steps, np.nan), np.full(steps, np.nan), np.empty(steps)
    goal_index = np.empty(steps, dtype=int)
    x = scenario.start.copy()
    states[0] = x
    last_good = x
    invalid = infeasible = 0
    estimates = [] if getattr(controller, "thruster_health_observed", None) is not None else None
    wp_i = 0
    noise = None if state_noise is None else np.asarray(state_noise, float)
    rng = rng or np.random.default_rng(0)
    pushes = list(scenario.external_forces)
    faults = list(scenario.thruster_faults)
    tell = tell_thruster_health and callable(getattr(controller, "set_thruster_health", None))
    if tell:
        controller.set_thruster_health(scenario.health_at(0.0))
    for k in range(steps):
        while pushes and pushes[0][0] <= k * scenario.control_period + 1e-9:
            sim.set_external_force(pushes.pop(0)[1])
        if faults and faults[0][0] <= k * scenario.control_period + 1e-9:
            while faults and faults[0][0] <= k * scenario.control_period + 1e-9:
                faults.pop(0)
            sim.set_thruster_health(scenario.health_at(k * scenario.control_period))
            if tell:
                controller.set_thruster_health(scenario.health_at(k * scenario.control_period))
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
        if estimates is not None:
            estimates.append(controller.thruster_health)
        f_cmd = thruster_command_of(controller, sim.thruster_count)
        if f_cmd is None:
            x = sim.step(u, scenario.control_period)[0]
        else:  # a thruster-space controller: its thrusts go to the thrusters as they are
            x = sim.step_thrusters(f_cmd, scenario.control_period)[0]
        f = sim.thrusts[0]
        commands[k], thrusts[k], states[k + 1], goal_index[k] = u, f, x, wp_i
        info = controller.info
        if isinstance(info, StepInfo):
            cost[k], ess[k] = info.min_cost, info.ess
            infeasible += int(info.all_infeasible)
        if recorder is not None:
            recorder.log_step(k, (k + 1) * scenario.control_period, x, u, f, controller, compute[k])
        if progress is not None:
            progress(k + 1, steps)
    return make_result(scenario, plant, controller_name or type(controller).__name__, controller.action_limits,
                       states=states, commands=commands, thrusts=thrusts, cost=cost, ess=ess, compute_ms=compute,
                       goal_index=goal_index, invalid=invalid, infeasible=infeasible,
                       health_estimates=None if estimates is None else np.array(estimates))  # fmt: skip


def _health_metrics(scenario: Scenario, estimates: np.ndarray) -> dict:
    """The metrics of the thruster health estimates (steps, n) (see :func:`make_result`)."""
    period = scenario.control_period
    truth = np.array([scenario.health_at(k * period) for k in range(len(estimates))])  # during step k
    healthy = truth >= 1.0
    failed = truth[-1] < 1.0
    out = {"min_healthy_thruster_health": float(estimates[healthy].min()) if healthy.any() else None,
           "failed_thruster_health": float(estimates[-1, failed].mean()) if failed.any() else None,
           "health_detection_time": None}  # fmt: skip
    if failed.any():
        start = max([t for t, _, _ in scenario.thruster_faults] + [0.0])
        for k in range(len(estimates)):
            if k * period >= start - 1e-9 and np.all(estimates[k, failed] < 0.5):
                out["health_detection_time"] = float(k * period)
                break
    return out


def thruster_command_of(controller, count: int):
    """The per-thruster command (``count``,) a controller planned (``controller.thruster_command``, the
    thruster space of :class:`~warp_mppi.control.MPPIConfig`), or None: send its wrench."""
    f = getattr(controller, "thruster_command", None)
    if f is None:
        return None
    f = np.asarray(f, dtype=float)
    if f.shape[-1] != count:
        raise ValueError(f"the controller commands {f.shape[-1]} thrusters; the plant has {count}")
    return f


def make_result(scenario: Scenario, plant, controller_name: str, action_limits, *, states, commands, thrusts, cost,
                ess, compute_ms, goal_index, invalid: int, infeasible: int, health_estimates=None) -> Result:  # fmt: skip
    """The :class:`Result` and metrics of a finished run of N steps (the arrays of :class:`Result`;
    ``invalid`` corrupt measurements, ``infeasible`` steps without a finite-cost sample;
    ``health_estimates`` (N, n) the controller's thruster health estimate at each step, or None).

    With health estimates the metrics add ``min_healthy_thruster_health`` (the lowest estimate of a
    thruster the plant had healthy at that step), ``failed_thruster_health`` (the final estimate of
    the thrusters failed at the end, their mean; None if none) and ``health_detection_time`` (s,
    the first time after the last failure that every failed thruster was estimated below 0.5)."""
    steps = len(commands)
    t = np.arange(steps + 1) * scenario.control_period
    errors = axis_errors(states, scenario.waypoints[-1])
    clear = clearance(scenario.obstacles, states[:, :3])
    hull_points = box_surface_points(plant.hull.size, plant.hull.center)
    hull = hull_clearance(scenario.obstacles, states, hull_points)
    bottom = None
    if scenario.seafloor is not None:
        bottom = np.min(scenario.seafloor.altitude(hull_points_world(states, hull_points)), axis=1)
    metrics = compute_metrics(t, errors, thrusts, scenario.control_period, clear, compute_ms, hull_clearances=hull,
                              seafloor_altitudes=bottom)  # fmt: skip
    touched = (hull <= 0.0) | (np.zeros(len(t), bool) if bottom is None else bottom <= 0.0)
    metrics.update(reference_metrics(scenario, float(plant.hull.size[0]), t, states, touched))
    metrics.update(altitude_metrics(scenario, plant.hull, states))
    metrics["invalid_measurements"] = invalid
    metrics["infeasible_steps"] = infeasible
    if health_estimates is not None and len(health_estimates):
        metrics.update(_health_metrics(scenario, health_estimates))
    metrics["commands_within_limits"] = bool(
        np.all(np.isfinite(commands)) and np.all(np.abs(commands) <= np.asarray(action_limits) + 1e-9)
    )
    return Result(
        scenario=scenario.name,
        controller=controller_name,
        vehicle=plant.name,
        buoyancy=scenario.buoyancy,
        time=t,
        states=states,
        commands=commands,
        thrusts=thrusts,
        cost=cost,
        ess=ess,
        compute_ms=compute_ms,
        goal_index=goal_index,
        metrics=metrics,
    )


def prepare_case(
    scenario_name: str,
    controller: str,
    buoyancy: str | None = None,
    *,
    vehicle: str | None = None,
    preset: str = "default",
    device: str = "cpu",
    samples: int = 2000,
    horizon: int = 25,
    duration: float | None = None,
    seed: int = 0,
    store_rollouts: bool = False,
    config_changes: dict | None = None,
    scenario_changes: dict | None = None,
    config_file=None,
    action_space: str = "wrench",
) -> tuple[Scenario, MPPIConfig | None]:
    """The scenario and (for MPPI) the configuration of one case of :func:`run_case` (same
    arguments), without building the controller."""
    checks.choice("controller", controller, CONTROLLERS)
    changes = dict(scenario_changes or {})
    if vehicle is not None:
        changes["vehicle"] = vehicle
    if buoyancy is not None:
        changes["buoyancy"] = buoyancy
    if duration is not None:
        changes["duration"] = duration
    scenario = get_scenario(scenario_name, **changes)
    config = None
    if controller == "mppi":
        # the file's fields over the flags and the scenario's task weights; a case's own changes and seed win
        tuned = config_file_fields(config_file) if config_file is not None else {}
        if "dt" in tuned and abs(float(tuned["dt"]) - scenario.control_period) > 1e-9:
            raise ValueError(f"MPPI configuration file {config_file}: dt = {tuned['dt']:g} s differs from the scenario's "
                             f"control period ({scenario.control_period:g} s); leave dt out of the file")  # fmt: skip
        base = dict(samples=samples, horizon=horizon, dt=scenario.control_period, state_weights=scenario.state_weights,
                    action_space=action_space)
        fields = {**base, **{k: v for k, v in tuned.items() if k != "seed"}, **(config_changes or {})}
        config = MPPIConfig.preset(preset, **{**fields, "seed": seed, "device": device, "store_rollouts": store_rollouts})
    return scenario, config


def run_case(
    scenario_name: str,
    controller: str,
    buoyancy: str | None = None,
    *,
    vehicle: str | None = None,
    preset: str = "default",
    device: str = "cpu",
    samples: int = 2000,
    horizon: int = 25,
    duration: float | None = None,
    seed: int = 0,
    record=None,
    rollouts: int = 64,
    force: bool = False,
    config_changes: dict | None = None,
    scenario_changes: dict | None = None,
    state_noise=None,
    progress=None,
    config_file=None,
    action_space: str = "wrench",
    tell_thruster_health: bool = False,
):
    """Build and run one scenario x controller x buoyancy case (``vehicle`` and ``buoyancy`` None: the
    scenario's); returns the Result.

    MPPI uses :meth:`MPPIConfig.preset` ``preset`` ("default", "paper" or "adaptive"), then the fields of the MPPI
    configuration file ``config_file`` (:meth:`MPPIConfig.from_file`; its state weights win over the
    scenario's task weights, its samples and horizon over ``samples`` and ``horizon``), then
    ``config_changes``; ``seed`` and ``device`` are always the arguments'.
    ``state_noise`` (13,) adds Gaussian noise to the measured state, drawn from a generator seeded
    with ``seed``.
    """
    scenario, config = prepare_case(
        scenario_name, controller, buoyancy, vehicle=vehicle, preset=preset, device=device, samples=samples,
        horizon=horizon, duration=duration, seed=seed, store_rollouts=record is not None and rollouts > 0,
        config_changes=config_changes, scenario_changes=scenario_changes, config_file=config_file,
        action_space=action_space,
    )  # fmt: skip
    ctl = make_controller(controller, scenario, config=config)
    options = dict(controller_name=controller, device=device, progress=progress, state_noise=state_noise,
                   rng=np.random.default_rng(seed), tell_thruster_health=tell_thruster_health)  # fmt: skip
    if record is None:
        return run(scenario, ctl, **options)
    with Recorder(record, scenario, rollouts=rollouts, force=force) as rec:
        return run(scenario, ctl, recorder=rec, **options)
