"""Batched closed-loop runs: many scenarios stepped together, and studies split into batches.

:func:`run_batch` runs E scenarios at once. Its MPPI environments share one
:class:`~warp_mppi.control.MPPIBatch` (one launch of each kernel per control step covers all of them;
on CUDA one graph); PID and cascade-PID environments run per environment in Python (they are cheap).
The plants step batched: one :class:`~warp_mppi.sim.Simulator` per distinct plant (vehicle,
buoyancy, plant damping and added-mass scales, physics step) in the batch, each advancing all of its
environments in one launch per step.
Environment i of a batch gives the same time series and metrics as :func:`~warp_mppi.experiments.run`
of the same scenario, controller, configuration and noise seed alone (bit-identical on the CPU); only
the compute times differ: an MPPI environment's ``compute_ms`` is the time of the batched command
that served all MPPI environments of its batch.

:func:`plan_batches` groups the cases of a study into batches that can run together and fit the
device; :func:`run_cases` runs a list of cases batch after batch (locally, or inside one Ray task,
see :mod:`warp_mppi.experiments.cluster`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from .. import checks
from ..control import MPPIBatch, MPPIConfig
from ..control.mppi import PER_ENV_FIELDS, bytes_per_env
from ..devices import free_memory, resolve_device
from ..sim import Simulator
from .results import Result
from .runner import CONTROLLERS, make_controller, make_result, set_mission
from .scenario import Scenario

MAX_BATCH = 4096  # environments per batch, whatever the memory
MEMORY_FRACTION = 0.5  # of the free device memory a batch may take
PLANT_BYTES = 1024  # device memory of one plant environment (state, thrusts, health, ...), rounded up


@dataclasses.dataclass(frozen=True)
class Case:
    """One closed-loop run of a study, built but not yet run (what one environment of a batch runs).

    Attributes:
        scenario: the :class:`Scenario`.
        controller: "mppi", "pid" or "cascade".
        config: the :class:`~warp_mppi.control.MPPIConfig` of an MPPI case (None: the scenario's
            default, as :func:`~warp_mppi.experiments.make_controller`); None for PIDs.
        state_noise: std (13,) of Gaussian noise on the measured state, or None.
        noise_seed: seed of the generator of that noise.
        tell_thruster_health: tell a thruster-space MPPI the plant's thruster health at the start and
            at each ``thruster_faults`` entry (see :func:`~warp_mppi.experiments.run`).
    """

    scenario: Scenario
    controller: str = "mppi"
    config: MPPIConfig | None = None
    state_noise: tuple | None = None
    noise_seed: int = 0
    tell_thruster_health: bool = False


def _per_env(name: str, value, n: int, single: Callable[[object], bool]) -> list:
    """``value`` for each of ``n`` scenarios: one value for all, or a sequence of n."""
    if single(value):
        return [value] * n
    try:
        items = list(value)
    except TypeError:
        raise TypeError(f"{name} must be one value or a sequence with one per scenario, got {value!r}") from None
    if len(items) != n:
        raise ValueError(f"{name} has {len(items)} entries for {n} scenarios; give one value or one per scenario")
    return items


def _is_vector(value) -> bool:
    """A flat sequence of numbers (one noise std vector), not a sequence of them."""
    if value is None:
        return True
    try:
        a = np.asarray(value, dtype=object)
    except (TypeError, ValueError):
        return False
    return a.ndim == 1 and all(v is not None and np.ndim(v) == 0 for v in a)


def _default_config(scenario: Scenario) -> MPPIConfig:
    return MPPIConfig(state_weights=scenario.state_weights, dt=scenario.control_period)


def _check_batch(scenarios: list, names: list, configs: list) -> None:
    """ValueError naming the parameter if the scenarios cannot share a batch."""
    for i, sc in enumerate(scenarios):
        if not isinstance(sc, Scenario):
            raise TypeError(f"scenarios[{i}] must be a Scenario, got {type(sc).__name__}")
        if sc.control_period != scenarios[0].control_period:
            raise ValueError(
                f"scenarios[{i}].control_period = {sc.control_period:g} s differs from scenarios[0].control_period = "
                f"{scenarios[0].control_period:g} s; the plants of a batch step together"
            )
    for i, name in enumerate(names):
        checks.choice(f"controllers[{i}]", name, CONTROLLERS)
    mppi = [i for i, name in enumerate(names) if name == "mppi"]
    for i in mppi:
        if not isinstance(configs[i], MPPIConfig):
            raise TypeError(f"configs[{i}] must be an MPPIConfig or None, got {type(configs[i]).__name__}")
    if not mppi:
        return
    first = mppi[0]
    for i in mppi[1:]:
        if scenarios[i].vehicle != scenarios[first].vehicle:
            raise ValueError(
                f"scenarios[{i}].vehicle = {scenarios[i].vehicle!r} differs from scenarios[{first}].vehicle = "
                f"{scenarios[first].vehicle!r}; the MPPI environments of a batch share the prediction model"
            )
        a, b = scenarios[i].seafloor, scenarios[first].seafloor
        if a is not b and not (a is not None and b is not None and a.same_map(b)):
            raise ValueError(f"scenarios[{i}].seafloor differs from scenarios[{first}].seafloor; the MPPI environments "
                             "of a batch share one seafloor (run the others in another batch)")  # fmt: skip
        for f in dataclasses.fields(MPPIConfig):
            a, b = getattr(configs[i], f.name), getattr(configs[first], f.name)
            if f.name not in PER_ENV_FIELDS and a != b:
                what = {"samples": " (K)", "horizon": " (T)", "dt": " (s)"}.get(f.name, "")
                raise ValueError(
                    f"configs[{i}].{f.name}{what} = {a!r} differs from configs[{first}].{f.name} = {b!r}; the MPPI "
                    f"environments of a batch share every MPPIConfig field but {', '.join(PER_ENV_FIELDS)}"
                )


def run_batch(
    scenarios: Sequence[Scenario],
    *,
    controllers: str | Sequence[str] = "mppi",
    configs: MPPIConfig | Sequence[MPPIConfig | None] | None = None,
    state_noise=None,
    noise_seeds: int | Sequence[int] = 0,
    device="cpu",
    gains: str = "paper",
    measurement_faults=None,
    progress: Callable[[int, int], None] | None = None,
    tell_thruster_health: bool | Sequence[bool] = False,
) -> list[Result]:
    """Run E scenarios together; one :class:`Result` per scenario, in order, with the metrics of
    :func:`~warp_mppi.experiments.run`.

    Each keyword takes one value for every scenario or a sequence with one per scenario.

    Args:
        scenarios: E >= 1 scenarios with the same control period. Obstacles, goals, waypoints,
            durations (the batch runs until the longest ends), currents, thruster health, external
            force schedules and buoyancy may differ.
        controllers: "mppi", "pid" or "cascade".
        configs: the :class:`~warp_mppi.control.MPPIConfig` of MPPI environments (None: the
            scenario's default, as :func:`~warp_mppi.experiments.make_controller`); ignored for PIDs.
            The MPPI environments must agree in every field but
            :data:`~warp_mppi.control.mppi.PER_ENV_FIELDS` (seed, temperature, noise_std, state
            and terminal weights, smoothing) and share the scenario's vehicle.
        state_noise: std (13,) of Gaussian noise added to the measured state, or None.
        noise_seeds: seeds of the per-environment generators of ``state_noise`` (as ``rng`` of
            :func:`~warp_mppi.experiments.run`, ``default_rng(seed)``).
        device: Warp device of the plants.
        gains: PID gain preset (:func:`~warp_mppi.control.pid.gains_for`).
        measurement_faults: ``f(step, measured) -> measured`` per environment, or None (see
            :func:`~warp_mppi.experiments.run`).
        progress: optional ``callback(step, total)``, once per control step of the batch.
        tell_thruster_health: per scenario, whether a thruster-space MPPI is told the plant's thruster
            health (see :func:`~warp_mppi.experiments.run`).

    Bad input (no scenarios, sequences of the wrong length, MPPI environments of different K, T or
    dt, different control periods, result arrays larger than the free memory) raises
    ValueError/TypeError naming the parameter before anything is allocated or launched.

    One failed run loses no others: an environment whose plant runs away (the
    :class:`~warp_mppi.sim.PhysicsError` text) or whose measurement fault (or PID) raises stops
    there, and its :class:`Result` has ``error`` set (one line) and the time series and metrics of
    the steps before the failure; the other environments run to their end.
    """
    if isinstance(scenarios, (str, bytes)):
        raise TypeError(f"scenarios must be a Scenario or a sequence of them, got the string {scenarios!r} "
                        "(build one with warp_mppi.experiments.get_scenario)")  # fmt: skip
    try:
        scenarios = list(scenarios) if not isinstance(scenarios, Scenario) else [scenarios]
    except TypeError:
        raise TypeError(f"scenarios must be a Scenario or a sequence of them, got {type(scenarios).__name__}") from None
    E = len(scenarios)
    if E == 0:
        raise ValueError("scenarios must hold at least one Scenario (E = 0 environments)")
    for i, sc in enumerate(scenarios):
        if not isinstance(sc, Scenario):
            raise TypeError(f"scenarios[{i}] must be a Scenario, got {type(sc).__name__}")
    names = _per_env("controllers", controllers, E, lambda v: isinstance(v, str))
    configs = _per_env("configs", configs, E, lambda v: v is None or isinstance(v, MPPIConfig))
    noise = _per_env("state_noise", state_noise, E, _is_vector)
    seeds = _per_env("noise_seeds", noise_seeds, E, lambda v: not isinstance(v, (list, tuple, np.ndarray)))
    faults = _per_env("measurement_faults", measurement_faults, E, lambda v: v is None or callable(v))
    tell = [bool(checks.flag(f"tell_thruster_health[{i}]", v)) for i, v in
            enumerate(_per_env("tell_thruster_health", tell_thruster_health, E, lambda v: isinstance(v, bool)))]
    configs = [(c if c is not None else _default_config(sc)) if n == "mppi" else None
               for sc, n, c in zip(scenarios, names, configs)]  # fmt: skip
    _check_batch(scenarios, names, configs)
    noise = [None if v is None else checks.vector(f"state_noise[{i}]", v, 13, low=0.0) for i, v in enumerate(noise)]
    seeds = [checks.integer(f"noise_seeds[{i}]", s, 0) for i, s in enumerate(seeds)]
    for i, f in enumerate(faults):
        if f is not None and not callable(f):
            raise TypeError(f"measurement_faults[{i}] must be callable or None")
    steps = max(int(round(sc.duration / sc.control_period)) for sc in scenarios)
    checks.memory(f"run_batch result arrays ({E} environments x {steps} steps)", E * result_bytes(steps), "cpu")
    run = _BatchRun(scenarios, names, configs, noise, seeds, faults, device, gains)
    run.tell = [i for i in run.mppi if tell[i] and configs[i].action_space == "thrusters"]
    return run.run(progress)


class _BatchRun:
    """The controllers, plants and time series of one batch (see :func:`run_batch`)."""

    def __init__(self, scenarios, names, configs, noise, seeds, faults, device, gains):
        self.scenarios, self.names, self.noise, self.faults = scenarios, names, noise, faults
        E = self.n = len(scenarios)
        self.period = scenarios[0].control_period
        self.mppi = [i for i in range(E) if names[i] == "mppi"]
        self.pids = {i: make_controller(names[i], scenarios[i], gains=gains) for i in range(E) if names[i] != "mppi"}
        self.batch = None
        self.slot = {i: j for j, i in enumerate(self.mppi)}  # environment -> row of the MPPI batch
        if self.mppi:
            first = scenarios[self.mppi[0]]
            self.batch = MPPIBatch.from_configs(
                [configs[i] for i in self.mppi], first.controller_vehicle(),
                np.array([scenarios[i].waypoints[0] for i in self.mppi]), [scenarios[i].obstacles for i in self.mppi],
                seafloor=first.seafloor, altitude=[scenarios[i].altitude for i in self.mppi],
            )  # fmt: skip
            for i in self.mppi:
                set_mission(self.batch.env(self.slot[i]), scenarios[i])
        # plants: one batched simulator per (vehicle, buoyancy, plant scales, physics step)
        groups: dict[tuple, list[int]] = {}
        for i, sc in enumerate(scenarios):
            key = (sc.vehicle, sc.buoyancy, sc.plant_damping_scale, sc.plant_added_mass_scale, sc.physics_dt)
            groups.setdefault(key, []).append(i)
        self.groups = []
        for rows in groups.values():
            sc = scenarios[rows[0]]
            plant = sc.plant_vehicle()
            sim = Simulator(plant, n_envs=len(rows), physics_dt=sc.physics_dt, device=device)
            if any(scenarios[i].current is not None for i in rows):
                sim.set_current([scenarios[i].current or (0.0, 0.0, 0.0) for i in rows])
            if any(scenarios[i].thruster_health is not None for i in rows):
                ones = (1.0,) * sim.thruster_count
                sim.set_thruster_health([scenarios[i].thruster_health or ones for i in rows])
            sim.reset(np.array([scenarios[i].start for i in rows]))
            self.groups.append((rows, plant, sim))
        self.rngs = {i: np.random.default_rng(seeds[i]) for i in range(E) if noise[i] is not None}

    def _set_goal(self, i: int, goal) -> None:
        if i in self.pids:
            self.pids[i].set_goal(goal)
        else:
            self.batch.set_goal(goal[None], envs=[self.slot[i]])

    def run(self, progress) -> list[Result]:
        scenarios, E, period = self.scenarios, self.n, self.period
        steps = np.array([int(round(sc.duration / period)) for sc in scenarios])
        total = int(steps.max())
        if self.batch is not None:
            self.batch.reset()
        for i, pid in self.pids.items():
            pid.reset()
            set_mission(pid, scenarios[i])
        x = np.array([sc.start for sc in scenarios])
        states = np.empty((E, total + 1, 13))
        states[:, 0] = x
        commands, compute = np.empty((E, total, 6)), np.empty((E, total))
        cost, ess = np.full((E, total), np.nan), np.full((E, total), np.nan)
        estimating = self.batch is not None and self.batch.config.estimate_thruster_health
        estimates = np.ones((E, total, self.batch.thruster_count)) if estimating else None
        goal_index = np.empty((E, total), dtype=int)
        thrusts = [np.empty((len(rows), total, sim.thruster_count)) for rows, _, sim in self.groups]
        external = [np.zeros((len(rows), 6)) for rows, _, _ in self.groups]
        where = {i: (g, r) for g, (rows, _, _) in enumerate(self.groups) for r, i in enumerate(rows)}
        last_good = x.copy()
        invalid, infeasible = np.zeros(E, dtype=int), np.zeros(E, dtype=int)
        wp_i = np.zeros(E, dtype=int)
        multi = [i for i, sc in enumerate(scenarios) if len(sc.waypoints) > 1]
        pushes = {i: list(sc.external_forces) for i, sc in enumerate(scenarios) if sc.external_forces}
        faults = {i: list(sc.thruster_faults) for i, sc in enumerate(scenarios) if sc.thruster_faults}
        faulty = [i for i in range(E) if self.faults[i] is not None]
        mppi = np.array(self.mppi, dtype=int)
        u = np.zeros((E, 6))
        failed: dict[int, tuple[int, str]] = {}  # environment -> (steps it completed, why it stopped)
        alive = np.ones(E, dtype=bool)

        def fail(i: int, k: int, why: str) -> None:
            if i not in failed:
                failed[i] = (k, why.splitlines()[0] if why else "failed")
                alive[i] = False

        for k in range(total):
            if not alive.any():
                break
            active = (k < steps) & alive
            dirty = set()
            for i, schedule in pushes.items():
                while schedule and schedule[0][0] <= k * period + 1e-9:
                    g, r = where[i]
                    external[g][r] = schedule.pop(0)[1]
                    dirty.add(g)
            for g in dirty:
                self.groups[g][2].set_external_force(external[g])
            dirty = set()
            for i, schedule in faults.items():
                if schedule and schedule[0][0] <= k * period + 1e-9:
                    while schedule and schedule[0][0] <= k * period + 1e-9:
                        schedule.pop(0)
                    dirty.add(where[i][0])
            for g in dirty:  # the health of every environment of the group, from its scenario at this time
                rows = self.groups[g][0]
                self.groups[g][2].set_thruster_health([scenarios[i].health_at(k * period) for i in rows])
            told = [i for i in self.tell if k == 0 or any((k - 1) * period + 1e-9 < t <= k * period + 1e-9
                                                            for t, _, _ in scenarios[i].thruster_faults)]  # fmt: skip
            if told:  # a thruster-space MPPI told the health the plant has from this step on
                self.batch.set_thruster_health([scenarios[i].health_at(k * period) for i in told],
                                               envs=[self.slot[i] for i in told])  # fmt: skip
            for i in multi:
                sc = scenarios[i]
                if wp_i[i] < len(sc.waypoints) - 1 and np.linalg.norm(x[i, :3] - sc.waypoints[wp_i[i]][:3]) < sc.switch_distance:
                    wp_i[i] += 1
                    self._set_goal(i, sc.waypoints[wp_i[i]])
            measured = x.copy()
            for i, rng in self.rngs.items():
                measured[i] = x[i] + rng.normal(size=13) * self.noise[i]
            for i in faulty:
                if alive[i]:
                    try:
                        measured[i] = self.faults[i](k, measured[i])
                    except Exception as exc:  # noqa: BLE001 - one broken fault ends its own run only
                        fail(i, k, f"measurement fault at step {k} raised {type(exc).__name__}: {exc}")
            measured[~alive] = last_good[~alive]
            good = np.isfinite(measured).all(axis=1)
            last_good[good] = measured[good]
            invalid += ~good & active
            measured[~good] = last_good[~good]  # a corrupt measurement: the controller sees the last good one
            if self.batch is not None and alive[mppi].any():
                t0 = time.perf_counter()
                try:
                    u[mppi] = self.batch.command(measured[mppi])
                except Exception as exc:  # noqa: BLE001 - the MPPI runs end, the others go on
                    for i in mppi[alive[mppi]]:
                        fail(int(i), k, f"MPPI command at step {k} raised {type(exc).__name__}: {exc}")
                compute[mppi, k] = (time.perf_counter() - t0) * 1e3
                if estimates is not None:
                    estimates[mppi, k] = self.batch.thruster_health
            for i, pid in self.pids.items():
                if alive[i]:
                    t0 = time.perf_counter()
                    try:
                        u[i] = pid.command(measured[i])
                    except Exception as exc:  # noqa: BLE001
                        fail(i, k, f"{self.names[i]} command at step {k} raised {type(exc).__name__}: {exc}")
                    compute[i, k] = (time.perf_counter() - t0) * 1e3
            u[~alive] = 0.0
            f_cmd = None  # a thruster-space MPPI: its thrusts go to the thrusters as they are
            if self.batch is not None and self.batch.thruster_command is not None:
                f_cmd = np.zeros((E, self.batch.thruster_count))
                f_cmd[mppi] = self.batch.thruster_command
                f_cmd[~alive] = 0.0
            for g, (rows, _, sim) in enumerate(self.groups):
                direct = f_cmd is not None and any(i in self.slot for i in rows)
                if direct:
                    pid_rows = [r for r, i in enumerate(rows) if i in self.pids]
                    if pid_rows:  # a PID beside them: its wrench allocated as the plant does
                        f_cmd[[rows[r] for r in pid_rows]] = sim.vehicle.thrusters.allocate(u[[rows[r] for r in pid_rows]])
                    x[rows] = sim.step_thrusters(f_cmd[rows], period, check=False)
                else:
                    x[rows] = sim.step(u[rows], period, check=False)  # each environment is checked below
                thrusts[g][:, k] = sim.thrusts
                live = [r for r, i in enumerate(rows) if alive[i]]
                for r, why in sim.state_problems(live).items():
                    fail(rows[r], k, why)
            states[:, k + 1], commands[:, k], goal_index[:, k] = x, u, wp_i
            if self.batch is not None:
                info = self.batch.info
                cost[mppi, k], ess[mppi, k] = info.min_cost, info.ess
                infeasible[mppi] += info.all_infeasible & active[mppi]
            if progress is not None:
                progress(k + 1, total)
        results = []
        for i, sc in enumerate(scenarios):
            n, error = failed.get(i, (int(steps[i]), None))
            g, r = where[i]
            limits = self.batch.action_limits if i in self.slot else self.pids[i].action_limits
            result = make_result(
                sc, self.groups[g][1], self.names[i], limits, states=states[i, : n + 1].copy(),
                commands=commands[i, :n].copy(), thrusts=thrusts[g][r, :n].copy(), cost=cost[i, :n].copy(),
                ess=ess[i, :n].copy(), compute_ms=compute[i, :n].copy(), goal_index=goal_index[i, :n].copy(),
                invalid=int(invalid[i]), infeasible=int(infeasible[i]),
                health_estimates=estimates[i, :n].copy() if estimates is not None and i in self.slot else None,
            )  # fmt: skip
            result.error = error
            results.append(result)
        return results


# -- studies ---------------------------------------------------------------------------------------


def result_bytes(steps: int, thrusters: int = 16) -> int:
    """Host memory (bytes) of the time series of one environment of ``steps`` control steps: states,
    commands, thrusts (up to 16 thrusters), cost, ESS, compute time and waypoint, in float64."""
    return 8 * (13 * (steps + 1) + (6 + thrusters + 4) * steps)


def case_bytes(case: Case) -> int:
    """Device memory (bytes) of one environment of ``case`` in a batch (plant and controller)."""
    if case.controller != "mppi":
        return PLANT_BYTES
    return PLANT_BYTES + bytes_per_env(case.config or _default_config(case.scenario))


def case_result_bytes(case: Case) -> int:
    """Host memory (bytes) of the result arrays of one environment of ``case`` (:func:`result_bytes`)."""
    sc = case.scenario
    return result_bytes(int(round(sc.duration / sc.control_period)))


def fit_batch_size(cases: Sequence[Case], device="cpu", *, fraction: float = MEMORY_FRACTION) -> int:
    """How many environments like the largest of ``cases`` fit in ``fraction`` of the free memory:
    of ``device`` for the plants and controllers, of the host for the result arrays (both on the
    CPU); at least 1, at most :data:`MAX_BATCH`."""
    per_env = max((case_bytes(c) for c in cases), default=PLANT_BYTES)
    per_result = max((case_result_bytes(c) for c in cases), default=0)
    dev = resolve_device(device)
    free = free_memory(dev)
    if dev.is_cuda:
        host = free_memory(resolve_device("cpu"))
        size = min(fraction * free // per_env, fraction * host // max(per_result, 1))
    else:
        size = fraction * free // (per_env + per_result)
    return int(max(1, min(MAX_BATCH, size)))


def _shared_key(case: Case) -> tuple:
    """Cases with equal keys may share a batch (their MPPI parts too)."""
    sc = case.scenario
    if case.controller != "mppi":
        return (sc.control_period,)
    cfg = case.config or _default_config(sc)
    shared = tuple((f.name, getattr(cfg, f.name)) for f in dataclasses.fields(MPPIConfig) if f.name not in PER_ENV_FIELDS)
    return (sc.control_period, sc.vehicle, shared)


def plan_batches(cases: Sequence[Case], batch_size: int | None = None, *, device="cpu") -> list[list[int]]:
    """Indices of ``cases`` grouped into batches that :func:`run_batch` accepts, in order of the first case
    of each: MPPI cases of one shared configuration and vehicle together, PID cases filling the
    batches of their control period. ``batch_size`` caps the environments per batch; None: as many
    as fit the device (:func:`fit_batch_size`)."""
    if batch_size is not None:
        batch_size = checks.integer("batch_size", batch_size, 1)
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(cases):
        groups.setdefault(_shared_key(c), []).append(i)
    batches: list[list[int]] = []
    pid_groups = {k: v for k, v in groups.items() if len(k) == 1}
    for key, rows in groups.items():
        if len(key) == 1:
            continue
        size = batch_size or fit_batch_size([cases[i] for i in rows], device)
        batches += [rows[j : j + size] for j in range(0, len(rows), size)]
    for (period,), rows in pid_groups.items():
        size = batch_size or MAX_BATCH
        rows = list(rows)
        for b in batches:  # fill the room left in the MPPI batches of the same period
            if rows and cases[b[0]].scenario.control_period == period and len(b) < size:
                take = size - len(b)
                b += rows[:take]
                rows = rows[take:]
        batches += [rows[j : j + size] for j in range(0, len(rows), size)]
    return sorted((sorted(b) for b in batches), key=lambda b: b[0])


def run_cases(cases: Sequence[Case], *, device="cpu", batch_size: int | None = None,
              progress: Callable[[int, int, int, int], None] | None = None) -> list[Result]:  # fmt: skip
    """Run ``cases`` in the batches of :func:`plan_batches`; one Result per case, in order.
    ``progress(batch, batches, step, steps)`` is called once per control step."""
    cases = list(cases)
    batches = plan_batches(cases, batch_size, device=device)
    results: list[Result | None] = [None] * len(cases)
    for b, rows in enumerate(batches):
        chosen = [cases[i] for i in rows]
        callback = None if progress is None else (lambda s, n, _b=b: progress(_b + 1, len(batches), s, n))
        done = run_batch(
            [c.scenario for c in chosen], controllers=[c.controller for c in chosen], configs=[c.config for c in chosen],
            state_noise=[c.state_noise for c in chosen], noise_seeds=[c.noise_seed for c in chosen], device=device,
            tell_thruster_health=[c.tell_thruster_health for c in chosen],
            progress=callback,
        )  # fmt: skip
        for i, r in zip(rows, done):
            results[i] = r
    return results


def split_for_workers(cases: Sequence[Case], workers: int, batch_size: int | None = None) -> list[list[int]]:
    """Indices of ``cases`` in batches for ``workers`` parallel workers: :func:`plan_batches` with
    ``batch_size``, or (None) with a size that gives each worker about one batch; every batch is
    split further by the worker if it does not fit its device."""
    workers = checks.integer("workers", workers, 1)
    size = batch_size or max(1, math.ceil(len(cases) / workers))
    return plan_batches(cases, size)
