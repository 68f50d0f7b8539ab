"""Batched autotuning of the MPPI parameters for a vehicle: an Optuna study whose trials run as
closed-loop batches (``warp-mppi tune``, :func:`tune`; docs/tuning.md).

Each generation asks Optuna for B trials and runs them as :func:`~warp_mppi.experiments.run_batch`
batches of B x seeds environments per scenario, the scenarios of one run length together (on a Ray
cluster with ``ray``: one task per scenario), then tells Optuna every trial's objective. The
parameters of the default space (:data:`DEFAULT_SPACE`) are per-environment fields of a batch (:data:`~warp_mppi.control.mppi.PER_ENV_FIELDS`);
``horizon`` and ``integrator``, which the environments of a batch share, may be added: they are
drawn once per generation (the other trials of the generation are enqueued with the same values).

Objective of a trial (minimised): the mean over its scenarios and seeds of

    J = w_time tau + w_error e / L + w_effort mean_t,i |u_i| / u_max,i + w_collision [hull touched or run failed]

with tau = t / t_run for a goal, t the time to it (the first time within the scenario's
``switch_distance`` of the last waypoint) and t_run the run's duration (t = t_run if never); for a
path or trajectory, whose reference keeps its own schedule t_s (length / speed, the last time),
tau = (t - t_s) / (t_run - t_s) in [0, 1], t the time to complete it: the delay, since no
configuration completes it before its schedule; e
the final position error (goals) or the cross-track RMS error (paths, trajectories), L the hull
length, u the commanded wrench and u_max the action limits; weights :data:`OBJECTIVE_WEIGHTS`.

Optuna (the optional extra ``tune``) is imported only when a study runs. The study lives in a
journal file (``study.log``) that every finished trial is appended to, so that an interrupted study
keeps its finished trials and ``resume`` continues it.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
import platform
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np

from .. import checks, files, vehicles
from ..control import MPPIConfig
from ..control.mppi import FILE_FIELDS, check_smoothing, default_noise_std, terminal_weights_for
from ..vehicles.reading import parse_data, read_input
from .batch import Case, run_batch
from .results import Result
from .scenario import SCENARIOS, Scenario, get_scenario

SPACE_FILE = "search space file"
OBJECTIVE_WEIGHTS = {"time": 1.0, "error": 1.0, "effort": 0.2, "collision": 10.0}
HELD_OUT_SEEDS = tuple(range(1000, 1010))
STUDY_NAME = "warp-mppi-tune"
MAX_TRIALS = 100_000

# name -> (kind, default value, what it changes). "float"/"int": a range {low, high[, log]}; "choice": {choices}.
PARAMETERS = {
    "temperature": ("float", 0.02, "lambda (MPPIConfig.temperature)"),
    "noise_scale": ("float", 1.0, "factor on the vehicle's noise std, every axis"),
    "noise_scale_linear": ("float", 1.0, "factor on the noise std of surge, sway, heave"),
    "noise_scale_angular": ("float", 1.0, "factor on the noise std of roll, pitch, yaw"),
    "position_weight": ("float", 1.0, "factor on the position weights of Q"),
    "angle_weight": ("float", 1.0, "factor on the attitude weight of Q"),
    "velocity_weight": ("float", 1.0, "factor on the velocity weights of Q"),
    "terminal_scale": ("float", 1.0, "factor on the terminal weights (100 x the pose part of Q)"),
    "smoothing_window": ("choice", 25, "Savitzky-Golay window (0: none; cut to the horizon), order min(5, window - 2)"),
    "noise_correlation": ("float", 0.0, "AR(1) correlation of the sampled noise (MPPIConfig.noise_correlation)"),
    "target_ess": ("float", 0.1, "temperature_mode='ess' with this target (fraction of K); temperature then "
                                 "only weighs the control cost"),
    "horizon": ("int", 25, "T (shared by a batch: drawn once per generation)"),
    "integrator": ("choice", "rk2", "prediction integrator (shared: drawn once per generation)"),
}  # fmt: skip
SHARED = ("horizon", "integrator")
DEFAULT_SPACE = {
    "temperature": {"low": 0.002, "high": 0.2, "log": True},
    "noise_scale": {"low": 0.3, "high": 3.0, "log": True},
    "position_weight": {"low": 0.1, "high": 10.0, "log": True},
    "angle_weight": {"low": 0.1, "high": 10.0, "log": True},
    "velocity_weight": {"low": 0.1, "high": 10.0, "log": True},
    "terminal_scale": {"low": 0.1, "high": 10.0, "log": True},
    "smoothing_window": {"choices": [0, 5, 9, 15, 25]},
    "noise_correlation": {"low": 0.0, "high": 0.95},
}


class TuneError(ValueError):
    """Bad input to a study (a parameter, a range, a budget, a scenario), found before any trial runs."""


# -- the search space ----------------------------------------------------------------------------------


def check_space(space: dict, where: str = "search space") -> dict:
    """``space`` ({name: {low, high[, log]} or {choices: [...]}}) validated: known names, non-empty
    ranges (low < high, low > 0 with log), non-empty choices of the parameter's kind. TuneError
    naming the parameter and the allowed values otherwise."""
    if not isinstance(space, dict) or not space:
        raise TuneError(f"{where} must be a non-empty mapping of parameter names to ranges")
    out = {}
    for name, spec in space.items():
        if name not in PARAMETERS:
            raise TuneError(f"{where}: unknown parameter {name!r}; the parameters are {', '.join(PARAMETERS)}")
        kind = PARAMETERS[name][0]
        if not isinstance(spec, dict):
            raise TuneError(f"{where}: {name} must be a mapping ({{low, high[, log]}} or {{choices: [...]}}), got {spec!r}")
        if kind == "choice" or "choices" in spec:
            extra = set(spec) - {"choices"}
            choices = spec.get("choices")
            if extra or not isinstance(choices, list) or not choices:
                raise TuneError(f"{where}: {name} must be {{choices: [a non-empty list]}}, got {spec!r}")
            for c in choices:
                _check_value(name, c, where)
            out[name] = {"choices": list(dict.fromkeys(choices))}
            continue
        extra = set(spec) - {"low", "high", "log"}
        if extra or "low" not in spec or "high" not in spec:
            raise TuneError(f"{where}: {name} must be {{low, high[, log]}}, got {spec!r}")
        low, high = spec["low"], spec["high"]
        log = spec.get("log", False)
        if not isinstance(log, bool):
            raise TuneError(f"{where}: {name}.log must be true or false, got {log!r}")
        for v in (low, high):
            _check_value(name, v, where)
        if not low < high:
            raise TuneError(f"{where}: {name} has an empty range: low = {low!r} must be < high = {high!r}")
        if log and low <= 0:
            raise TuneError(f"{where}: {name} with log: true needs low > 0, got {low!r}")
        out[name] = {"low": low, "high": high, "log": log}
    return out


_LIMITS = {"temperature": (1e-6, 1e3), "noise_scale": (1e-3, 1e3), "noise_scale_linear": (1e-3, 1e3),
           "noise_scale_angular": (1e-3, 1e3), "position_weight": (0.0, 1e6), "angle_weight": (0.0, 1e6),
           "velocity_weight": (0.0, 1e6), "terminal_scale": (0.0, 1e6), "noise_correlation": (0.0, 0.95),
           "target_ess": (1e-3, 1.0), "horizon": (2, 1023)}  # fmt: skip


def _check_value(name: str, value, where: str) -> None:
    kind = PARAMETERS[name][0]
    if name == "integrator":
        if value not in ("euler", "rk2", "rk4"):
            raise TuneError(f"{where}: integrator choices must be euler, rk2 or rk4, got {value!r}")
        return
    if name == "smoothing_window":
        if isinstance(value, bool) or not isinstance(value, int) or not (value == 0 or (value >= 3 and value % 2 == 1)):
            raise TuneError(f"{where}: smoothing_window choices must be 0 (none) or odd integers >= 3, got {value!r}")
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise TuneError(f"{where}: {name} bounds must be finite numbers, got {value!r}")
    if kind == "int" and not isinstance(value, int):
        raise TuneError(f"{where}: {name} bounds must be integers, got {value!r}")
    lo, hi = _LIMITS[name]
    if not lo <= value <= hi:
        raise TuneError(f"{where}: {name} must lie in [{lo:g}, {hi:g}], got {value!r}")


def load_space(path) -> tuple[dict, dict]:
    """(space, objective weights) of a search space file: a YAML/JSON mapping ``space:`` (as
    :data:`DEFAULT_SPACE`; parameters it leaves out are not searched) and optionally ``objective:``
    (weights over :data:`OBJECTIVE_WEIGHTS`); or the space mapping itself."""
    data = parse_data(read_input(path, SPACE_FILE), path, SPACE_FILE)
    where = f"{SPACE_FILE} {path}"
    if not isinstance(data, dict):
        raise TuneError(f"{where} must be a mapping (space: ..., objective: ...)")
    weights = None
    if "space" in data or "objective" in data:
        extra = set(data) - {"space", "objective"}
        if extra:
            raise TuneError(f"{where}: unknown key {sorted(extra)[0]!r}; the keys are space and objective")
        weights = data.get("objective")
        data = data.get("space", DEFAULT_SPACE)
    return check_space(data, where), check_weights(weights, where)


def check_weights(weights, where: str = "objective") -> dict:
    """Objective weights: :data:`OBJECTIVE_WEIGHTS` with the given ones (finite, >= 0) replacing them."""
    if weights is None:
        return dict(OBJECTIVE_WEIGHTS)
    if not isinstance(weights, dict):
        raise TuneError(f"{where}: objective must be a mapping of {', '.join(OBJECTIVE_WEIGHTS)} to weights")
    out = dict(OBJECTIVE_WEIGHTS)
    for k, v in weights.items():
        if k not in OBJECTIVE_WEIGHTS:
            raise TuneError(f"{where}: unknown objective term {k!r}; the terms are {', '.join(OBJECTIVE_WEIGHTS)}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise TuneError(f"{where}: objective weight {k} must be a finite number >= 0, got {v!r}")
        out[k] = float(v)
    return out


# -- trials -> configurations ----------------------------------------------------------------------------


def config_of(params: dict, vehicle, base_weights, samples: int, *, seed: int = 0, device: str = "cpu",
              dt: float = 0.1) -> MPPIConfig:  # fmt: skip
    """The MPPIConfig of a trial's parameters (the others at their defaults): factors on the
    vehicle's noise std and on the stage weights ``base_weights`` (10, the scenario's task weights)."""
    p = {name: params.get(name, PARAMETERS[name][1]) for name in PARAMETERS}
    horizon = int(p["horizon"])
    std = default_noise_std(MPPIConfig(), vehicle) * p["noise_scale"]
    std[:3] *= p["noise_scale_linear"]
    std[3:] *= p["noise_scale_angular"]
    q = np.array(base_weights, dtype=float)
    q[:3] *= p["position_weight"]
    q[3] *= p["angle_weight"]
    q[4:] *= p["velocity_weight"]
    terminal = np.array(terminal_weights_for(q)) * p["terminal_scale"]
    window = int(p["smoothing_window"])
    window = min(window, horizon + 1 - (horizon % 2))  # odd, <= horizon + 1
    smoothing = check_smoothing("smoothing", (window, min(5, window - 2)), horizon) if window >= 3 else None
    ess = "target_ess" in params
    return MPPIConfig(
        samples=samples, horizon=horizon, dt=dt, temperature=float(p["temperature"]),
        noise_std=tuple(float(v) for v in std), state_weights=tuple(float(v) for v in q),
        terminal_weights=tuple(float(v) for v in terminal), smoothing=smoothing, integrator=p["integrator"],
        noise_correlation=float(p["noise_correlation"]), temperature_mode="ess" if ess else "fixed",
        target_ess=float(p["target_ess"]), seed=seed, device=device,
    )  # fmt: skip


def config_fields(config: MPPIConfig) -> dict:
    """The fields of ``config`` that differ from :class:`MPPIConfig`'s defaults (for a configuration file),
    less samples and seed (the run's own)."""
    default = MPPIConfig()
    out = {}
    for name in FILE_FIELDS:
        v = getattr(config, name)
        if name in ("samples", "seed") or v == getattr(default, name):
            continue
        out[name] = files.strict(v)  # Python numbers and lists, for YAML
    return out


# -- objective ---------------------------------------------------------------------------------------------


def run_figures(result: Result, scenario: Scenario, action_limits) -> dict:
    """What J is made of, in the run's own units: ``time`` (s) to the goal or to complete the path or
    trajectory (the run's duration if never), ``scheduled`` (s) the reference's own time (a path's
    length over its speed, a trajectory's last time; None for a goal), ``error`` (m) the final
    position error or the cross-track RMS error (None when never measured), ``effort`` the mean over
    steps and axes of |u| / u_max and ``collided`` (the hull touched an obstacle or the run failed)."""
    m = result.metrics
    duration = scenario.duration
    failed = result.error is not None or len(result.commands) == 0
    ref = scenario.reference
    if ref is None:
        dist = np.linalg.norm(result.states[:, :3] - scenario.waypoints[-1][:3], axis=1)
        inside = np.flatnonzero(dist < scenario.switch_distance)
        t = float(result.time[inside[0]]) if len(inside) else duration
        error = m.get("final_error")
    else:
        t = m.get("time_to_complete")
        t = duration if t is None else float(t)
        error = m.get("cross_track_rms_error")
    error = None if error is None or not np.isfinite(error) else float(error)
    effort = (float(np.mean(np.abs(result.commands) / np.asarray(action_limits))) if len(result.commands) else 1.0)
    return {"time": min(t, duration), "scheduled": None if ref is None else float(ref.duration), "error": error,
            "effort": effort, "collided": failed or int(m.get("collisions") or 0) > 0}


def objective_terms(result: Result, scenario: Scenario, action_limits) -> dict:
    """The terms of J (see the module docstring) of one run. The time term of a goal is t / t_run; that
    of a path or trajectory, whose reference moves at its own schedule (no configuration completes it
    sooner), the delay past the schedule t_s over the time the run leaves after it:
    (t - t_s) / (t_run - t_s), clipped to [0, 1] (1 when the run is no longer than the schedule and
    does not complete)."""
    f = run_figures(result, scenario, action_limits)
    duration = scenario.duration
    hull = float(scenario.plant_vehicle().hull.size[0])
    if f["scheduled"] is None:
        time_term = f["time"] / duration
    elif duration > f["scheduled"]:
        time_term = float(np.clip((f["time"] - f["scheduled"]) / (duration - f["scheduled"]), 0.0, 1.0))
    else:
        time_term = 1.0 if f["time"] >= duration else 0.0
    error = 10.0 if f["error"] is None else f["error"] / hull  # never measured: 10 lengths
    return {"time": time_term, "error": error, "effort": f["effort"], "collision": float(f["collided"])}


def objective(terms: dict, weights: dict) -> float:
    """J = sum_i weights[i] terms[i]."""
    return float(sum(weights[k] * terms[k] for k in OBJECTIVE_WEIGHTS))


# -- the study -----------------------------------------------------------------------------------------------


@dataclasses.dataclass
class TuneResult:
    """What a study found.

    Attributes:
        best_params: the best trial's parameters; best_value: its objective (training seeds).
        best_config: its MPPIConfig (at the search's K); default_config: the defaults' (same K).
        trials: finished trials of the study; wall_s: seconds of this call (the held-out check included).
        held_out: {"default": [J per run], "best": [...]} on the held-out seeds, per scenario
            ({scenario: {"default": mean J, "best": mean J}}) in ``held_out_by_scenario``, and what
            they are made of in ``held_out_figures`` ({scenario: {"default": {...}, "best": {...}}}: the
            means of :func:`run_figures` over the seeds, ``error`` over the runs that measured one,
            ``collided`` the count).
        importances: Optuna's parameter importances ({name: share}), {} when it cannot tell.
        files: the paths written (best, report, storage).
    """

    best_params: dict
    best_value: float
    best_config: MPPIConfig
    default_config: MPPIConfig
    trials: int
    wall_s: float
    held_out: dict
    held_out_by_scenario: dict
    held_out_figures: dict
    importances: dict
    report: str
    files: dict


def _optuna():
    try:
        import optuna
    except ImportError:
        raise TuneError("tuning needs Optuna: pip install 'warp_mppi[tune]'") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def _scenarios(names: Sequence, vehicle: str, duration) -> list[Scenario]:
    if isinstance(names, (str, Scenario)):
        names = [names]
    names = list(names)
    if not names:
        raise TuneError("tune needs at least one scenario")
    out = []
    for name in names:
        try:
            sc = name if isinstance(name, Scenario) else get_scenario(str(name), vehicle=vehicle)
            if isinstance(name, Scenario) and sc.vehicle != vehicle:
                sc = sc.replace(vehicle=vehicle)
            if duration is not None:
                sc = sc.replace(duration=duration)
        except (ValueError, TypeError) as exc:
            known = isinstance(name, Scenario) or str(name) in SCENARIOS or pathlib.Path(str(name)).is_file()
            if not known:  # an unknown name or a missing file: the loader's own message
                raise TuneError(str(exc)) from None
            raise TuneError(f"scenario {getattr(name, 'name', name)!r} cannot run with vehicle {vehicle!r}: {exc}") from None
        out.append(sc)
    periods = {sc.control_period for sc in out}
    if len(periods) > 1:
        raise TuneError(f"the scenarios must share one control period (their plants step together); got {sorted(periods)} s")
    return out


def _run_generation(configs: list[list[MPPIConfig]], scenarios: list[Scenario], seeds: Sequence[int], device: str,
                    ray: str | None) -> list[list[Result]]:  # fmt: skip
    """Results [trial][scenario * len(seeds) + seed index] of configs[scenario][trial]: one run_batch per
    run length (the scenarios of as many control steps run together: a batch steps until its longest
    run ends), or one Ray task per scenario."""
    cases = [Case(sc, "mppi", cfg.replace(seed=int(s))) for sc, cfgs in zip(scenarios, configs) for cfg in cfgs
             for s in seeds]  # fmt: skip
    trials = len(configs[0])
    per = trials * len(seeds)
    if ray is not None:
        from .cluster import run_on_ray  # Ray imported only here

        results = run_on_ray(ray, cases, device=device, batch_size=per)
    else:
        results = [None] * len(cases)
        lengths = [round(sc.duration / sc.control_period) for sc in scenarios]
        for n in dict.fromkeys(lengths):
            rows = [i for j, m in enumerate(lengths) if m == n for i in range(j * per, (j + 1) * per)]
            done = run_batch([cases[i].scenario for i in rows], configs=[cases[i].config for i in rows], device=device)
            for i, r in zip(rows, done):
                results[i] = r
    n = len(seeds)
    out = [[] for _ in range(trials)]
    for j in range(len(scenarios)):
        for i in range(trials):
            out[i] += results[(j * trials + i) * n : (j * trials + i + 1) * n]
    return out


def _score(results: list[Result], scenarios: list[Scenario], seeds: int, limits, weights: dict) -> float:
    js = [objective(objective_terms(r, scenarios[k // seeds], limits), weights) for k, r in enumerate(results)]
    return float(np.mean(js))


def tune(
    scenarios: Sequence,
    *,
    vehicle: str = "rexrov2",
    space: dict | None = None,
    weights: dict | None = None,
    trials: int = 64,
    seeds: int = 2,
    samples: int = 1000,
    generation: int = 16,
    duration: float | None = None,
    device: str = "cpu",
    out=None,
    force: bool = False,
    resume: bool = False,
    ray: str | None = None,
    held_out_seeds: Sequence[int] = HELD_OUT_SEEDS,
    held_out_samples: int | None = None,
    study_seed: int = 0,
    command: str = "",
    progress: Callable[[str], None] | None = None,
) -> TuneResult:
    """Tune the MPPI parameters of ``vehicle`` on ``scenarios`` (names, files or :class:`Scenario` s).

    Args:
        space: {parameter: {low, high[, log]} or {choices}} (:data:`PARAMETERS`); None: :data:`DEFAULT_SPACE`.
        weights: objective weights over :data:`OBJECTIVE_WEIGHTS` (see the module docstring).
        trials: the study's budget of finished trials (with ``resume``: in all, the earlier included).
        seeds: training seeds (MPPI noise seeds 0 ... seeds - 1) per trial and scenario.
        samples: K during the search.
        generation: B, trials per generation (per batch).
        duration: run length (s) for every scenario; None: each scenario's.
        out: folder for ``best.yaml``, ``report.md`` and ``study.log`` (Optuna's journal); None: nothing written
            (the study lives in memory).
        force: overwrite earlier files in ``out`` (and start a new study); resume: continue the study of
            ``out/study.log``.
        ray: a Ray address: each generation's batches run as Ray tasks (:func:`~warp_mppi.experiments.cluster.run_on_ray`).
        held_out_seeds: seeds of the check of the best against the defaults (at ``held_out_samples``,
            None: MPPIConfig's default K); empty: no check.
        progress: called with one line per generation (trials done, best so far, time left).

    Bad input raises :class:`TuneError` (a ValueError, one line) before any trial runs. An interrupted
    study (an exception or a signal) keeps every finished trial in ``out/study.log``; its unfinished
    trials are marked failed, and ``resume`` continues from there.
    """
    t_start = time.monotonic()
    trials = checks.integer("trials (the budget)", trials, 1, MAX_TRIALS)
    seeds = checks.integer("seeds (training seeds per trial)", seeds, 1, 1000)
    samples = checks.integer("samples (K during the search)", samples, 1)
    generation = checks.integer("generation (trials per batch)", generation, 1, 4096)
    space = check_space(DEFAULT_SPACE if space is None else space)
    weights = check_weights(weights)
    try:
        veh = vehicles.load(vehicle)
    except (ValueError, TypeError, OSError) as exc:
        raise TuneError(str(exc)) from None
    built = _scenarios(scenarios, vehicle, duration)
    held = [checks.integer("held_out_seeds", s, 0, 2**31 - 1) for s in held_out_seeds]
    controller = built[0].controller_vehicle()
    base_q = built[0].state_weights
    dt = built[0].control_period
    defaults = {name: PARAMETERS[name][1] for name in space}
    for corner in ("low", "high"):  # every corner of the space builds a valid configuration
        params = {n: (s["choices"][0] if "choices" in s else s[corner]) for n, s in space.items()}
        try:
            config_of(params, controller, base_q, samples, device=device, dt=dt)
        except (ValueError, TypeError) as exc:
            raise TuneError(f"search space: {exc}") from None
    optuna = _optuna()
    paths = _claim(out, force, resume)
    storage = None
    if paths:
        from optuna.storages.journal import JournalFileBackend, JournalStorage

        storage = JournalStorage(JournalFileBackend(str(paths["storage"])))
    sampler = optuna.samplers.TPESampler(seed=study_seed, multivariate=True, constant_liar=True,
                                         n_startup_trials=min(16, max(1, trials // 4)))  # fmt: skip
    study = optuna.create_study(study_name=STUDY_NAME, storage=storage, sampler=sampler, direction="minimize",
                                load_if_exists=resume)  # fmt: skip
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study.tell(t.number, state=optuna.trial.TrialState.FAIL)  # an interrupted earlier run's
    distributions = {n: _distribution(optuna, s) for n, s in space.items()}
    if not study.trials:  # the defaults first, where the space holds them: the study shows how they fare
        start = {n: v for n, v in defaults.items() if _holds(space[n], v)}
        if start:
            study.enqueue_trial(start, skip_if_exists=True)
    done = lambda: len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))  # noqa: E731
    limits = controller.action_limits
    train_seeds = list(range(seeds))
    search_start = time.monotonic()
    first_done = done()
    gen = 0
    while done() < trials:
        gen += 1
        b = min(generation, trials - done())
        asked = []
        try:
            asked.append(study.ask(distributions))
            shared = {n: asked[0].params[n] for n in SHARED if n in asked[0].params}
            for _ in range(b - 1):
                if shared:
                    study.enqueue_trial(shared)
                asked.append(study.ask(distributions))
            configs = [[config_of(t.params, controller, sc.state_weights, samples, device=device, dt=dt) for t in asked]
                       for sc in built]  # the factors on each scenario's own task weights
            results = _run_generation(configs, built, train_seeds, device, ray)
            values = [_score(r, built, seeds, limits, weights) for r in results]
        except BaseException:
            for t in asked:  # the finished trials stay; these are marked failed (resume asks again)
                study.tell(t, state=optuna.trial.TrialState.FAIL)
            raise
        for t, v in zip(asked, values):
            study.tell(t, v)
        if progress is not None:
            n = done()
            rate = (n - first_done) / max(time.monotonic() - search_start, 1e-9)
            left = (trials - n) / rate if rate > 0 else float("nan")
            progress(f"generation {gen}: {n}/{trials} trials done, best objective {study.best_value:.4f}, "
                     f"about {_duration(left)} left")  # fmt: skip
    search_wall = time.monotonic() - search_start  # the trials of this call
    best = study.best_trial
    best_config = config_of(best.params, controller, base_q, samples, device=device, dt=dt)
    default_config = config_of({}, controller, base_q, samples, device=device, dt=dt)
    held_out, by_scenario, figures = {}, {}, {}
    if held:
        k = held_out_samples if held_out_samples is not None else MPPIConfig().samples
        pair = [[config_of(p, controller, sc.state_weights, k, device=device, dt=dt) for p in (best.params, {})]
                for sc in built]  # fmt: skip
        res = _run_generation(pair, built, held, device, ray)
        for name, rs in (("best", res[0]), ("default", res[1])):
            js = [objective(objective_terms(r, built[i // len(held)], limits), weights) for i, r in enumerate(rs)]
            held_out[name] = js
            for j, sc in enumerate(built):
                runs = slice(j * len(held), (j + 1) * len(held))
                by_scenario.setdefault(sc.name, {})[name] = float(np.mean(js[runs]))
                figures.setdefault(sc.name, {})[name] = _mean_figures([run_figures(r, sc, limits) for r in rs[runs]])
    importances = _importances(optuna, study)
    wall = time.monotonic() - t_start  # with the checks before the trials and the held-out runs
    result = TuneResult(best_params=dict(best.params), best_value=float(best.value), best_config=best_config,
                        default_config=default_config, trials=done(), wall_s=wall, held_out=held_out,
                        held_out_by_scenario=by_scenario, held_out_figures=figures, importances=importances, report="",
                        files={k: str(v) for k, v in paths.items()})  # fmt: skip
    result.report = report(result, study, vehicle=vehicle, scenarios=built, space=space, weights=weights,
                           seeds=seeds, samples=samples, generation=generation, device=device, held=held,
                           held_k=held_out_samples or MPPIConfig().samples, command=command,
                           search_wall_s=search_wall)  # fmt: skip
    if paths:
        files.write_text(paths["best"], best_file_text(result, vehicle, built, command), overwrite=True)
        files.write_text(paths["report"], result.report, overwrite=True)
    return result


def _mean_figures(figures: list[dict]) -> dict:
    errors = [f["error"] for f in figures if f["error"] is not None]
    return {"time": float(np.mean([f["time"] for f in figures])), "scheduled": figures[0]["scheduled"],
            "error": float(np.mean(errors)) if errors else None, "effort": float(np.mean([f["effort"] for f in figures])),
            "collided": sum(bool(f["collided"]) for f in figures), "runs": len(figures)}  # fmt: skip


def _distribution(optuna, spec: dict):
    if "choices" in spec:
        return optuna.distributions.CategoricalDistribution(spec["choices"])
    if isinstance(spec["low"], int) and isinstance(spec["high"], int):
        return optuna.distributions.IntDistribution(spec["low"], spec["high"], log=spec["log"])
    return optuna.distributions.FloatDistribution(float(spec["low"]), float(spec["high"]), log=spec["log"])


def _holds(spec: dict, value) -> bool:
    if "choices" in spec:
        return value in spec["choices"]
    return spec["low"] <= value <= spec["high"]


def _importances(optuna, study) -> dict:
    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    if len(complete) < 2:
        return {}
    try:
        return {k: float(v) for k, v in optuna.importance.get_param_importances(study).items()}
    except (RuntimeError, ValueError, ZeroDivisionError):
        return {}


def _claim(out, force: bool, resume: bool) -> dict:
    """The output paths in ``out`` (None: none): refused if they exist, unless ``force`` (a new study)
    or ``resume`` (the study continues)."""
    if out is None:
        if resume:
            raise TuneError("resume needs the study's folder (out)")
        return {}
    from .study import UsageError, check_out_dir, claim_output

    if force and resume:
        raise TuneError("choose one of force (a new study) and resume (continue the study)")
    try:
        folder = check_out_dir(out)
        paths = {"best": folder / "best.yaml", "report": folder / "report.md", "storage": folder / "study.log"}
        if resume and not paths["storage"].is_file():
            raise TuneError(f"nothing to resume: {paths['storage']} does not exist")
        if not resume and not force:
            for p in paths.values():
                if p.exists():
                    raise TuneError(f"{p} exists; pass --resume to continue the study or --force to start a new one")
        for what, p in (("best configuration", paths["best"]), ("study report", paths["report"]),
                        ("study storage", paths["storage"])):  # fmt: skip
            claim_output(p, True, what)
    except UsageError as exc:
        raise TuneError(str(exc)) from None
    if force and paths["storage"].exists():
        paths["storage"].unlink()
    return paths


def _duration(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "?"
    from .study import duration_text

    return duration_text(seconds)


def best_file_text(result: TuneResult, vehicle: str, scenarios: list[Scenario], command: str) -> str:
    """The best configuration as an MPPI configuration file (:meth:`MPPIConfig.from_file`)."""
    import yaml

    head = [f"# MPPI configuration tuned by warp-mppi tune for {vehicle} on {', '.join(s.name for s in scenarios)}",
            f"# {result.trials} trials, objective {result.best_value:.4f} (training seeds); see report.md"]  # fmt: skip
    if command:
        head.append(f"# command: {command}")
    if len({tuple(s.state_weights) for s in scenarios}) > 1:
        head.append(f"# the scenarios' task weights differ: the study scaled each scenario's own; the weights here "
                    f"are {scenarios[0].name}'s scaled (report.md gives the factors)")  # fmt: skip
    body = yaml.safe_dump(config_fields(result.best_config), sort_keys=False, default_flow_style=None)
    return "\n".join(head) + "\n" + body


def _load() -> tuple:
    try:
        return os.getloadavg()
    except OSError:
        return ()


def _cpu() -> str:
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def report(result: TuneResult, study, *, vehicle, scenarios, space, weights, seeds, samples, generation, device,
           held, held_k, command, search_wall_s) -> str:  # fmt: skip
    """The Markdown report of a study."""
    from .study import duration_text, markdown_table

    lines = [f"# MPPI tuning: {vehicle} on {', '.join(s.name for s in scenarios)}", ""]
    if command:
        lines += [f"Command: `{command}`", ""]
    lines += [f"{result.trials} trials ({seeds} training seeds each, K = {samples} during the search, {generation} "
              f"trials per generation), device {device} ({_cpu()}, {sys.platform}), {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
              f"trials {duration_text(search_wall_s)}, in all (with the held-out check) {duration_text(result.wall_s)} (load average at the end "
              f"{', '.join(f'{v:.2f}' for v in _load())}).", "",
              "Objective (lower is better), the mean over scenarios and seeds of "
              "J = " + " + ".join(f"{w:g} {k}" for k, w in weights.items()) +
              " (time to goal / run time, or a path's delay past its schedule / the time the run leaves after it; final "
              "or cross-track error / hull length; mean |u| / limit; "
              "collision or failure); docs/tuning.md.", ""]  # fmt: skip
    if held:
        d, b = np.mean(result.held_out["default"]), np.mean(result.held_out["best"])
        rows = [[name, v["default"], v["best"], f"{100 * (v['default'] - v['best']) / v['default']:+.1f} %"]
                for name, v in result.held_out_by_scenario.items()]
        rows.append(["all", float(d), float(b), f"{100 * (d - b) / d:+.1f} %"])
        lines += [f"## Best against the defaults on {len(held)} held-out seeds ({held[0]} ... {held[-1]})", "",
                  f"At K = {held_k}; improvement = (default - best) / default.", "",
                  markdown_table(["scenario", "default J", "best J", "improvement"], rows), "",
                  "What J is made of (means over the held-out seeds): the time to the goal or to complete the "
                  "path (its schedule in brackets), the final or cross-track RMS error, the mean |u| / limit and "
                  "the runs that collided or failed.", "",
                  markdown_table(["scenario", "configuration", "time (s)", "error (m)", "effort", "collided"],
                                 [[sc, name, _time_text(f), "-" if f["error"] is None else f"{f['error']:.4f}",
                                   f["effort"], f"{f['collided']}/{f['runs']}"]
                                  for sc, v in result.held_out_figures.items()
                                  for name, f in (("default", v["default"]), ("best", v["best"]))]), ""]  # fmt: skip
    default = result.default_config
    changed = [[f.name, _show(getattr(default, f.name)), _show(getattr(result.best_config, f.name))]
               for f in dataclasses.fields(MPPIConfig) if getattr(default, f.name) != getattr(result.best_config, f.name)]
    lines += ["## Best trial", "", f"Objective {result.best_value:.4f} on the training seeds (trial "
              f"{study.best_trial.number}).", "",
              markdown_table(["parameter", "default", "best"],
                             [[n, _show(PARAMETERS[n][1]), _show(result.best_params.get(n, PARAMETERS[n][1]))]
                              for n in space]), "",
              "MPPIConfig fields the best trial changed (best.yaml holds them with the weights and noise):", "",
              markdown_table(["field", "default", "best"], changed) if changed else "(none)", ""]  # fmt: skip
    if result.importances:
        lines += ["## Parameter importances (Optuna)", "",
                  markdown_table(["parameter", "importance"], [[k, v] for k, v in result.importances.items()]), ""]
    complete = sorted((t for t in study.trials if t.value is not None), key=lambda t: t.value)[:5]
    lines += ["## Five best trials", "",
              markdown_table(["trial", "J"] + list(space), [[str(t.number), t.value] + [_show(t.params.get(n)) for n in space]
                                                           for t in complete]), ""]  # fmt: skip
    return "\n".join(lines)


def _time_text(f: dict) -> str:
    return f"{f['time']:.2f}" + ("" if f["scheduled"] is None else f" ({f['scheduled']:.2f})")


def _show(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_show(x) for x in v) + "]"
    return str(v)
