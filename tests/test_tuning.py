"""Tuning: MPPI configuration files (MPPIConfig.from_file, --config), the adaptive temperature
(temperature_mode="ess"), coloured sampling noise, and warp-mppi tune."""

import json
import subprocess
import sys

import numpy as np
import pytest
from allocations import count_warp_arrays
from scripts import SHORT, run_script

from warp_mppi import cli
from warp_mppi.control import MPPIBatch, MPPIConfig, MPPIController
from warp_mppi.experiments import Result, get_scenario, prepare_case
from warp_mppi.obstacles import Sphere
from warp_mppi.state import make_goal

VEHICLE = "bluerov2_heavy"
START = make_goal([0.0, 0.0, -50.0])
GOAL = make_goal([2.0, 0.0, -50.0])


@pytest.fixture(scope="module")
def vehicle():
    return get_scenario("forward", vehicle=VEHICLE).controller_vehicle()


# -- configuration files ---------------------------------------------------------------------------


def test_a_configuration_file_gives_the_config_it_names(tmp_path):
    f = tmp_path / "best.yaml"
    f.write_text("temperature: 0.05\nnoise_std: [0.1, 0.2, 0.3, 0.1, 0.1, 0.1]\nsmoothing: [9, 3]\n"
                 "state_weights: [1, 1, 1, 2, 0, 0, 0, 0, 0, 0]\ntemperature_mode: ess\ntarget_ess: 0.2\n"
                 "noise_correlation: 0.5\n")  # fmt: skip
    got = MPPIConfig.from_file(f, samples=64)
    want = MPPIConfig(temperature=0.05, noise_std=(0.1, 0.2, 0.3, 0.1, 0.1, 0.1), smoothing=(9, 3),
                      state_weights=(1, 1, 1, 2, 0, 0, 0, 0, 0, 0), temperature_mode="ess", target_ess=0.2,
                      noise_correlation=0.5, samples=64)  # fmt: skip
    assert got == want
    assert got.terminal_weights == (100.0, 100.0, 100.0, 200.0) + (0.0,) * 6  # derived from the file's Q
    f.write_text("dt: 5\ndisturbance_time_constant: 10\nadaptation_time_constant: 10\nhealth_time_constant: 10\n")  # valid together only
    assert MPPIConfig.from_file(f).dt == 5.0
    j = tmp_path / "best.json"
    j.write_text(json.dumps({"smoothing": None, "horizon": 12}))
    assert MPPIConfig.from_file(j) == MPPIConfig(smoothing=None, horizon=12)


@pytest.mark.parametrize(("text", "match"), [
    ("temprature: 0.1\n", "best.yaml: unknown key 'temprature'"),
    ("device: cuda\n", "unknown key 'device'"),
    ("temperature: -1\n", "key 'temperature': temperature must be"),
    ("smoothing: [8, 3]\n", "key 'smoothing': smoothing window must be odd"),
    ("target_ess: 1.5\n", "key 'target_ess'"),
    ("noise_correlation: 1.0\n", "key 'noise_correlation'"),
    ("temperature_mode: adaptive\n", "key 'temperature_mode'"),
    ("- 1\n- 2\n", "must be a mapping"),
    ("temperature: 0.1\ntemperature: 0.2\n", "duplicate key"),
    ("dt: 0.5\ndisturbance_time_constant: 0.2\n", "best.yaml: disturbance_time_constant must be >= dt = 0.5 s"),
])  # fmt: skip
def test_a_bad_configuration_file_names_the_file_and_the_key(tmp_path, text, match):
    f = tmp_path / "best.yaml"
    f.write_text(text)
    with pytest.raises((ValueError, TypeError), match=match):
        MPPIConfig.from_file(f)


def test_a_configuration_file_is_read_with_the_input_limits(tmp_path):
    with pytest.raises(ValueError, match="MPPI configuration file /dev/zero cannot be read: it is a character device"):
        MPPIConfig.from_file("/dev/zero")
    big = tmp_path / "big.yaml"
    big.write_text("# " + "x" * (1 << 20) + "\n")
    with pytest.raises(ValueError, match="more than the 1 MiB allowed"):
        MPPIConfig.from_file(big)


def test_the_file_state_weights_win_over_the_task_weights_and_the_seed_stays_the_runs(tmp_path):
    f = tmp_path / "best.yaml"
    f.write_text("state_weights: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\nsamples: 300\nseed: 9\ntemperature: 0.07\n")
    scenario, cfg = prepare_case("forward", "mppi", vehicle=VEHICLE, samples=100, seed=3, config_file=f,
                                 config_changes={"temperature": 0.03})  # fmt: skip
    assert cfg.state_weights == tuple(float(v) for v in range(1, 11))
    assert cfg.state_weights != scenario.state_weights
    assert (cfg.samples, cfg.seed, cfg.temperature) == (300, 3, 0.03)  # file over flags; a case's own changes win
    _, plain = prepare_case("forward", "mppi", vehicle=VEHICLE, samples=100)
    assert plain.state_weights == scenario.state_weights
    f.write_text("dt: 0.2\n")
    with pytest.raises(ValueError, match="dt = 0.2 s differs from the scenario's control period"):
        prepare_case("forward", "mppi", vehicle=VEHICLE, config_file=f)


def test_warp_mppi_run_takes_config_and_refuses_a_bad_one_in_one_line(tmp_path, capsys):
    f = tmp_path / "best.yaml"
    f.write_text("temperature: 0.05\nsmoothing: null\n")
    out = tmp_path / "m.json"
    assert cli.main(["run", "forward", "--vehicle", VEHICLE, "--samples", "64", "--duration", "1", "--config", str(f),
                     "--json", str(out)]) == 0  # fmt: skip
    assert json.loads(out.read_text())["metrics"]["final_error"] > 0.0
    f.write_text("temperature: hot\n")
    assert cli.main(["run", "forward", "--config", str(f), "--json", str(tmp_path / "n.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "best.yaml: key 'temperature'" in err[0]
    assert not (tmp_path / "n.json").exists()
    assert "--config FILE" in subprocess.run([sys.executable, "-m", "warp_mppi.cli", "run", "--help"],
                                             capture_output=True, text=True).stdout  # fmt: skip


# -- adaptive temperature ----------------------------------------------------------------------------


def _ess(costs: np.ndarray, lam: float, normalize: bool = True) -> float:
    c = costs[np.isfinite(costs)].astype(np.float64)
    s = (c - c.min()) / (c.max() - c.min()) if normalize else c - c.min()
    w = np.exp(-s / lam)
    return float(w.sum() ** 2 / np.sum(w**2))


@pytest.mark.parametrize("rollout", ["lanes", "scalar"])
@pytest.mark.parametrize(("target", "normalize"), [(0.05, True), (0.3, True), (0.1, False)])
def test_ess_mode_holds_the_effective_sample_size_at_its_target(vehicle, rollout, target, normalize):
    cfg = MPPIConfig(samples=512, horizon=15, temperature_mode="ess", target_ess=target, normalize_costs=normalize,
                     cpu_rollout=rollout)  # fmt: skip
    ctl = MPPIController(cfg, vehicle, GOAL, [Sphere((1.0, 0.3, -50.0), 0.3)])
    for _ in range(4):
        ctl.command(START)
        lam = ctl.applied_temperature
        assert abs(ctl.info.ess / (target * 512) - 1.0) < 0.01  # the device's ESS of the command
        assert abs(_ess(ctl.costs, lam, normalize) / (target * 512) - 1.0) < 0.01  # float64 from its costs and lambda
        want = np.exp(-(ctl.costs - ctl.info.min_cost) / lam / ((ctl.info.max_cost - ctl.info.min_cost) if normalize else 1.0))
        np.testing.assert_allclose(ctl.weights, np.where(np.isfinite(ctl.costs), want, 0.0) / np.sum(want[np.isfinite(want)]),
                                   rtol=2e-3, atol=1e-8)  # fmt: skip
    fixed = MPPIController(cfg.replace(temperature_mode="fixed"), vehicle, GOAL)
    fixed.command(START)
    assert fixed.applied_temperature == pytest.approx(cfg.temperature)


def test_ess_mode_allocates_nothing_per_command(vehicle, monkeypatch):
    ctl = MPPIController(MPPIConfig(samples=256, horizon=10, temperature_mode="ess", noise_correlation=0.7), vehicle, GOAL)
    ctl.command(START)
    created = count_warp_arrays(monkeypatch)
    for _ in range(3):
        ctl.command(START)
    assert created == []


# -- coloured noise -----------------------------------------------------------------------------------


@pytest.mark.parametrize("rollout", ["lanes", "scalar"])
def test_coloured_noise_is_the_low_pass_of_the_white_draws(vehicle, rollout):
    a = np.array([0.0, 0.5, 0.9, 0.3, 0.95, 0.7])
    white = MPPIController(MPPIConfig(samples=200, horizon=12, cpu_rollout=rollout), vehicle, GOAL)
    coloured = MPPIController(MPPIConfig(samples=200, horizon=12, cpu_rollout=rollout, noise_correlation=tuple(a)),
                              vehicle, GOAL)  # fmt: skip
    white.command(START)
    coloured.command(START)
    w, got = white.noise, coloured.noise  # (K, T, 6), the same white draws (same seed, no obstacles)
    want = np.empty_like(w)
    want[:, 0] = w[:, 0]
    for t in range(1, w.shape[1]):
        want[:, t] = a * want[:, t - 1] + np.sqrt(1.0 - a**2) * w[:, t]
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(got[:, :, 0], w[:, :, 0])  # a = 0: white, bit for bit
    flat = coloured.noise.reshape(-1, 6)
    np.testing.assert_allclose(flat.std(axis=0), w.reshape(-1, 6).std(axis=0), rtol=0.15)  # the std per step stays


def test_a_batch_mixes_adaptive_and_fixed_temperatures_and_noise_colours(vehicle):
    cfgs = [MPPIConfig(samples=128, horizon=10, seed=1),
            MPPIConfig(samples=128, horizon=10, seed=1, temperature_mode="ess", target_ess=0.2, noise_correlation=0.8)]
    batch = MPPIBatch.from_configs(cfgs, vehicle, np.array([GOAL, GOAL]))
    singles = [MPPIController(c, vehicle, GOAL) for c in cfgs]
    for _ in range(3):
        u = batch.command(np.array([START, START]))
        for e, ctl in enumerate(singles):
            np.testing.assert_array_equal(u[e], ctl.command(START))
    np.testing.assert_array_equal(batch.target_ess, [0.0, 0.2])
    assert batch.applied_temperature[0] == pytest.approx(0.02)
    assert batch.applied_temperature[1] == pytest.approx(singles[1].applied_temperature)


# -- warp-mppi tune --------------------------------------------------------------------------------------

SMALL = ["--vehicle", VEHICLE, "--samples", "16", "--duration", "1", "--seeds", "1", "--generation", "2"]


def _trial_states(folder):
    optuna = pytest.importorskip("optuna")
    from optuna.storages.journal import JournalFileBackend, JournalStorage

    study = optuna.load_study(study_name="warp-mppi-tune",
                              storage=JournalStorage(JournalFileBackend(str(folder / "study.log"))))  # fmt: skip
    return [t.state.name for t in study.trials]


def _result(scenario, metrics, states) -> Result:
    n = len(states) - 1
    limits = scenario.controller_vehicle().action_limits
    return Result(scenario=scenario.name, controller="mppi", vehicle=VEHICLE, buoyancy=None,
                  time=np.linspace(0.0, scenario.duration, n + 1), states=states,
                  commands=np.tile(0.5 * np.asarray(limits), (n, 1)), thrusts=np.zeros((n, 8)), cost=np.zeros(n),
                  ess=np.zeros(n), compute_ms=np.zeros(n), goal_index=np.zeros(n, dtype=int), metrics=metrics)  # fmt: skip


def test_the_objective_counts_a_paths_delay_past_its_schedule_and_a_goals_time():
    from warp_mppi.experiments.tuning import objective_terms, run_figures

    survey = get_scenario("survey", vehicle=VEHICLE)
    limits = survey.controller_vehicle().action_limits
    hull = survey.plant_vehicle().hull.size[0]
    schedule = survey.path.length / survey.path.speed  # the path at its speed: no configuration completes sooner
    span = survey.duration - schedule
    states = np.tile(np.asarray(survey.start, dtype=float), (11, 1))
    for done, tau in ((schedule - 0.3, 0.0), (schedule + 0.25 * span, 0.25), (None, 1.0)):
        metrics = {"time_to_complete": done, "cross_track_rms_error": 0.02, "collisions": 0}
        terms = objective_terms(_result(survey, metrics, states), survey, limits)
        assert terms == pytest.approx({"time": tau, "error": 0.02 / hull, "effort": 0.5, "collision": 0.0})
    figures = run_figures(_result(survey, {"time_to_complete": None, "collisions": 1}, states), survey, limits)
    assert figures == {"time": survey.duration, "scheduled": pytest.approx(schedule), "error": None,
                       "effort": pytest.approx(0.5), "collided": True}  # fmt: skip
    forward = get_scenario("forward", vehicle=VEHICLE)
    goal = np.asarray(forward.waypoints[-1], dtype=float)
    states = np.array([forward.start] * 8 + [goal] * 3, dtype=float)  # at the goal from the 9th of 11 samples
    terms = objective_terms(_result(forward, {"final_error": 0.01, "collisions": 0}, states), forward, limits)
    assert terms == pytest.approx({"time": 0.8, "error": 0.01 / hull, "effort": 0.5, "collision": 0.0})


def test_tune_writes_the_best_configuration_a_report_and_a_study_that_resumes(tmp_path, capsys):
    pytest.importorskip("optuna")
    out = tmp_path / "study"
    assert cli.main(["tune", "forward", "obstacles", *SMALL, "--trials", "3", "--held-out", "2", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "generation 2: 3/3 trials done, best objective" in err and "left" in err
    best = MPPIConfig.from_file(out / "best.yaml")
    report = (out / "report.md").read_text()
    assert "held-out seeds (1000 ... 1001)" in report and "## Parameter importances (Optuna)" in report
    assert best.samples == MPPIConfig().samples  # K is the run's, not the search's
    assert _trial_states(out) == ["COMPLETE"] * 3
    assert cli.main(["tune", "forward", "obstacles", *SMALL, "--trials", "3", "--out", str(out)]) == 2  # no overwrite
    assert "pass --resume to continue the study or --force" in capsys.readouterr().err
    assert cli.main(["tune", "forward", "obstacles", *SMALL, "--trials", "5", "--held-out", "0", "--out", str(out),
                     "--resume"]) == 0  # fmt: skip
    assert _trial_states(out) == ["COMPLETE"] * 5
    assert cli.main(["run", "forward", "--vehicle", VEHICLE, "--samples", "16", "--duration", "1",
                     "--config", str(out / "best.yaml")]) == 0  # fmt: skip


@pytest.mark.parametrize(("space", "args", "match"), [
    ("space: {temprature: {low: 0.01, high: 0.1}}", [], "unknown parameter 'temprature'; the parameters are temperature"),
    ("space: {temperature: {low: 0.1, high: 0.1}}", [], "temperature has an empty range"),
    ("space: {smoothing_window: {choices: []}}", [], "smoothing_window must be {choices: [a non-empty list]}"),
    ("objective: {speed: 1}", [], "unknown objective term 'speed'"),
    (None, ["--trials", "0"], "--trials: expected an integer >= 1, got 0"),
    (None, ["--vehicle", "nautilus"], "nautilus"),
])  # fmt: skip
def test_bad_tune_input_is_one_line_and_exit_2_before_any_trial(tmp_path, capsys, monkeypatch, space, args, match):
    pytest.importorskip("optuna")
    from warp_mppi.experiments import tuning

    monkeypatch.setattr(tuning, "run_batch", lambda *a, **k: pytest.fail("a trial ran"))
    extra = []
    if space is not None:
        (tmp_path / "space.yaml").write_text(space + "\n")
        extra = ["--space", str(tmp_path / "space.yaml")]
    assert cli.main(["tune", "forward", *SMALL, *extra, *args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0], err
    assert not (tmp_path / "o" / "best.yaml").exists()


def test_a_scenario_that_cannot_run_with_the_vehicle_stops_the_study_before_any_trial(tmp_path, capsys, monkeypatch):
    pytest.importorskip("optuna")
    from warp_mppi.experiments import tuning

    monkeypatch.setattr(tuning, "run_batch", lambda *a, **k: pytest.fail("a trial ran"))
    f = tmp_path / "six.yaml"
    f.write_text("name: six\nwaypoints: [[5, 0, -50]]\nthruster_health: [1, 1, 1, 1, 1, 0.5]\nduration: 5\n")  # 8 thrusters
    assert cli.main(["tune", "forward", str(f), *SMALL, "--trials", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"scenario '{f}' cannot run with vehicle '{VEHICLE}'" in err[0], err


def test_an_interrupted_study_keeps_every_finished_trial(tmp_path, monkeypatch):
    pytest.importorskip("optuna")
    from warp_mppi.experiments import tuning

    calls = []
    real = tuning.run_batch

    def interrupted_second_generation(*a, **k):
        calls.append(1)
        if len(calls) == 2:  # one batch per scenario: the second generation's first
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(tuning, "run_batch", interrupted_second_generation)
    options = dict(vehicle=VEHICLE, samples=16, duration=1.0, seeds=1, generation=2, held_out_seeds=(), out=tmp_path)
    with pytest.raises(KeyboardInterrupt):
        tuning.tune(["forward"], trials=4, **options)
    assert _trial_states(tmp_path) == ["COMPLETE", "COMPLETE", "FAIL", "FAIL"]
    monkeypatch.setattr(tuning, "run_batch", real)
    result = tuning.tune(["forward"], trials=4, resume=True, **options)
    assert result.trials == 4
    assert _trial_states(tmp_path).count("COMPLETE") == 4


def test_a_generation_runs_the_scenarios_of_one_run_length_in_one_batch(monkeypatch):
    pytest.importorskip("optuna")
    from warp_mppi.experiments import tuning

    batches, real = [], tuning.run_batch

    def recorded(scenarios, **kw):
        batches.append(sorted({sc.name for sc in scenarios}) + [len(scenarios)])
        return real(scenarios, **kw)

    monkeypatch.setattr(tuning, "run_batch", recorded)
    short = [get_scenario(n, vehicle=VEHICLE).replace(duration=1.0) for n in ("forward", "obstacles")]
    survey = get_scenario("survey", vehicle=VEHICLE).replace(duration=1.5)
    result = tuning.tune([short[0], survey, short[1]], vehicle=VEHICLE, samples=16, seeds=1, generation=2, trials=2,
                         held_out_seeds=(1000,))  # fmt: skip
    # 2 trials x 1 seed per scenario; the held-out check: the best and the defaults
    assert batches == [["forward", "obstacles", 4], ["survey", 2]] * 2
    assert list(result.held_out_by_scenario) == ["forward", "survey", "obstacles"]


def test_each_scenario_keeps_its_own_task_weights_under_the_factors(monkeypatch, tmp_path):
    pytest.importorskip("optuna")
    from warp_mppi.experiments import tuning

    seen, real = {}, tuning.run_batch

    def recorded(scenarios, configs, **kw):
        for sc, c in zip(scenarios, configs):
            seen.setdefault(sc.name, set()).add(tuple(c.state_weights))
        return real(scenarios, configs=configs, **kw)

    monkeypatch.setattr(tuning, "run_batch", recorded)
    forward = get_scenario("forward", vehicle=VEHICLE).replace(duration=1.0)
    back = get_scenario("back", vehicle=VEHICLE).replace(duration=1.0)
    back = back.replace(state_weights=tuple(3.0 * np.asarray(back.state_weights)))  # as terrain-survey's own
    tuning.tune([forward, back], vehicle=VEHICLE, samples=16, seeds=1, generation=1, trials=1, held_out_seeds=(),
                out=tmp_path)  # the one trial: the defaults  # fmt: skip
    assert seen == {"forward": {tuple(forward.state_weights)}, "back": {tuple(back.state_weights)}}
    assert "the scenarios' task weights differ" in (tmp_path / "best.yaml").read_text()


def test_shared_parameters_are_drawn_once_per_generation_and_target_ess_switches_the_mode(tmp_path):
    pytest.importorskip("optuna")
    from warp_mppi.experiments import tuning

    space = {"temperature": {"low": 0.01, "high": 0.1, "log": True}, "target_ess": {"low": 0.05, "high": 0.5},
             "horizon": {"low": 6, "high": 12}, "integrator": {"choices": ["euler", "rk2"]}}  # fmt: skip
    result = tuning.tune(["forward"], vehicle=VEHICLE, space=space, samples=16, duration=1.0, seeds=1, generation=3,
                         trials=6, held_out_seeds=(), out=tmp_path)  # fmt: skip
    assert result.best_config.temperature_mode == "ess" and 0.05 <= result.best_config.target_ess <= 0.5
    optuna = pytest.importorskip("optuna")
    from optuna.storages.journal import JournalFileBackend, JournalStorage

    trials = optuna.load_study(study_name="warp-mppi-tune",
                               storage=JournalStorage(JournalFileBackend(str(tmp_path / "study.log")))).trials  # fmt: skip
    for g in (trials[:3], trials[3:]):  # one batch per generation: the shared fields agree inside it
        assert len({(t.params["horizon"], t.params["integrator"]) for t in g}) == 1
    assert MPPIConfig.from_file(tmp_path / "best.yaml").temperature_mode == "ess"


def test_the_sampling_script_compares_the_variants_and_takes_a_config(tmp_path, monkeypatch, capsys):
    f = tmp_path / "best.yaml"
    f.write_text("temperature: 0.05\n")
    args = [*SHORT, "--tasks", "forward", "survey", "--seeds", "1", "--config", str(f), "--out", str(tmp_path / "o")]
    assert run_script("sampling.py", args, monkeypatch) == 0
    out = capsys.readouterr().out
    for row in ("| forward | default |", "| forward | ess |", "| survey | coloured |", "| default |", "tasks won"):
        assert row in out
    assert (tmp_path / "o" / "sampling_rexrov2.md").is_file() and len(list((tmp_path / "o").glob("*.json"))) == 6


def test_a_sweep_keeps_its_own_samples_under_a_config_file_and_the_soak_takes_one(tmp_path, monkeypatch, capsys):
    from warp_mppi.experiments.study import case_arguments, script_parser

    f = tmp_path / "best.yaml"
    f.write_text("samples: 300\nhorizon: 12\ntemperature: 0.05\n")
    args = script_parser("x").parse_args(["--config", str(f)])
    kw = case_arguments(args, {"scenario_name": "forward", "controller": "mppi", "samples": 64})
    _, cfg = prepare_case(**kw)
    assert (cfg.samples, cfg.horizon, cfg.temperature) == (64, 12, 0.05)
    assert run_script("soak.py", ["--steps", "100", "--samples", "32", "--config", str(f)], monkeypatch) == 0
