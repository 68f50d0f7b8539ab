"""Batched MPPI: E environments in one set of launches equal E single controllers; per-environment
parameters, obstacles and inputs; bad batch input; no allocation per command; run_batch against run;
batch planning; the scripts' --batch."""

import subprocess
import sys

import numpy as np
import pytest
from allocations import count_warp_arrays
from scripts import ROOT, SHORT, run_script

from warp_mppi import rexrov2
from warp_mppi.control import MPPIBatch, MPPIConfig, MPPIController, SamplingController
from warp_mppi.control.mppi import bytes_per_env
from warp_mppi.experiments import Case, get_scenario, make_controller, plan_batches, run, run_batch
from warp_mppi.obstacles import Cylinder, Sphere
from warp_mppi.state import make_goal

START = make_goal([0.0, 0.0, -50.0])
GOALS = np.array([make_goal([10.0, 0.0, -50.0]), make_goal([0.0, 8.0, -46.0]), make_goal([-6.0, 2.0, -52.0])])
OBSTACLES = [
    [Cylinder([2.0, -5.0, -50.0], [2.0, 5.0, -50.0], 0.35)],
    [],
    [Sphere([0.3, 1.9, -50.0], 0.5), Cylinder([-2.0, 0.0, -60.0], [-2.0, 0.0, -40.0], 0.3)],
]
BASE = MPPIConfig(samples=96, horizon=8, estimate_disturbance=True, tail="hover")
# per-environment parameters: temperature, noise, weights, smoothing, seed
PER_ENV = [
    dict(seed=0),
    dict(seed=7, temperature=0.2, noise_std=(0.1, 0.2, 0.3, 0.1, 0.2, 0.3), smoothing=(5, 2)),
    dict(seed=3, state_weights=(5.0, 5.0, 20.0, 50.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0), terminal_weights=(1.0,) * 10),
]
CURRENTS = np.array([[0.0, 0.0, 0.0], [0.3, -0.1, 0.0], [0.0, 0.2, 0.05]])


def moving_states(step):
    """Three measured states that change from command to command (so the estimate updates)."""
    x = np.tile(START, (3, 1))
    x[:, 0] += 0.05 * step * np.arange(1, 4)
    x[:, 7] = 0.1 * step
    return x


def test_batch_environments_equal_single_controllers():
    vehicle = rexrov2("controller")
    configs = [BASE.replace(**p) for p in PER_ENV]
    batch = MPPIBatch.from_configs(configs, vehicle, GOALS, OBSTACLES, current=CURRENTS)
    singles = [MPPIController(c, vehicle, g, o, current=cur) for c, g, o, cur in zip(configs, GOALS, OBSTACLES, CURRENTS)]
    batch.set_disturbance([[0.0, 0.0, -300.0, 0.0, 0.0, 0.0]], envs=[2])
    singles[2].set_disturbance([0.0, 0.0, -300.0, 0.0, 0.0, 0.0])
    collided = np.zeros(3, dtype=int)
    for step in range(4):
        x = moving_states(step)
        if step == 2:  # a new goal and new obstacles for one environment, mid-run
            batch.set_goal(GOALS[:1], envs=[1])
            singles[1].set_goal(GOALS[0])
            batch.set_obstacles([Sphere([9.0, 3.0, -50.0], 0.5)], envs=[0])
            singles[0].set_obstacles([Sphere([9.0, 3.0, -50.0], 0.5)])
        u = batch.command(x)
        collided += batch.info.collided
        for e, ctl in enumerate(singles):  # bit-identical on the CPU
            np.testing.assert_array_equal(u[e], ctl.command(x[e]))
            np.testing.assert_array_equal(batch.costs[e], ctl.costs)
            np.testing.assert_array_equal(batch.plan[e], ctl.plan)
            np.testing.assert_array_equal(batch.disturbance[e], ctl.disturbance)
            assert batch.info[e] == ctl.info
    assert collided[0] > 0 and collided[1] == 0  # obstacles per environment
    np.testing.assert_array_equal(batch.predict(x)[2], singles[2].predict(x[2]))
    np.testing.assert_array_equal(batch.weights[1], singles[1].weights)
    np.testing.assert_array_equal(batch.noise[0], singles[0].noise)
    np.testing.assert_allclose(batch.noise_std[1], PER_ENV[1]["noise_std"])
    assert batch.smoothing == [(9, 5), (5, 2), (9, 5)] and batch.seeds.tolist() == [0, 7, 3]


def test_environment_view_and_partial_reset():
    vehicle = rexrov2("controller")
    batch = MPPIBatch(BASE.replace(store_rollouts=True), vehicle, GOALS[:2], seeds=[1, 2])
    single = MPPIController(BASE.replace(store_rollouts=True, seed=2), vehicle, GOALS[1])
    view = batch.env(1)
    assert isinstance(view, SamplingController)
    x = moving_states(0)[:2]
    batch.command(x)
    single.command(x[1])
    np.testing.assert_array_equal(view.rollout_positions_of([0, 5]), single.rollout_positions_of([0, 5]))
    np.testing.assert_array_equal(batch.rollout_positions_of(slice(0, 3), env=1), single.rollout_positions_of(slice(0, 3)))
    assert view.info == single.info and np.array_equal(view.goal, single.goal)
    batch.reset(envs=[1])  # environment 1 starts over, environment 0 keeps its plan
    single.reset()
    assert np.all(view.plan == 0.0) and np.any(batch.plan[0] != 0.0)
    np.testing.assert_array_equal(batch.command(x)[1], single.command(x[1]))


def test_bad_batch_input_names_the_parameter():
    vehicle = rexrov2("controller")
    cfg = MPPIConfig(samples=16, horizon=4)
    with pytest.raises(ValueError, match=r"goals.*E = 0"):
        MPPIBatch(cfg, vehicle, np.zeros((0, 13)))
    with pytest.raises(ValueError, match=r"goals must have shape \(E, 13\)"):
        MPPIBatch(cfg, vehicle, GOALS[0])
    with pytest.raises(ValueError, match=r"temperature must have shape \(3,\)"):
        MPPIBatch(cfg, vehicle, GOALS, temperature=[0.1, 0.2])
    with pytest.raises(ValueError, match=r"noise_std\[1\] must be > 0"):
        MPPIBatch(cfg, vehicle, GOALS, noise_std=[0.1, 0.0, 0.2])
    with pytest.raises(ValueError, match=r"state_weights must have shape \(3,\) or \(3, 10\)"):
        MPPIBatch(cfg, vehicle, GOALS, state_weights=np.ones((3, 9)))
    with pytest.raises(ValueError, match=r"obstacles must hold one sequence per environment \(3\)"):
        MPPIBatch(cfg, vehicle, GOALS, OBSTACLES[:2])
    with pytest.raises(ValueError, match=r"smoothing\[0\] window"):
        MPPIBatch(cfg, vehicle, GOALS, smoothing=[(7, 2), None, None])
    with pytest.raises(ValueError, match=r"configs\[1\]\.samples = 32 differs"):
        MPPIBatch.from_configs([cfg, cfg.replace(samples=32)], vehicle, GOALS[:2])
    with pytest.raises(ValueError, match=r"configs\[1\]\.dt"):
        MPPIBatch.from_configs([cfg, cfg.replace(dt=0.05)], vehicle, GOALS[:2])
    with pytest.raises(ValueError, match="configs must hold at least one"):
        MPPIBatch.from_configs([], vehicle, GOALS)
    batch = MPPIBatch(cfg, vehicle, GOALS)
    with pytest.raises(ValueError, match=r"states must have shape \(3, 13\)"):
        batch.command(np.tile(START, (2, 1)))
    bad = np.tile(START, (3, 1))
    bad[1, 3:7] = 0.0
    with pytest.raises(ValueError, match=r"states\[1\]: quaternion"):
        batch.command(bad)
    bad[1, 3:7], bad[2, 0] = START[3:7], np.nan
    with pytest.raises(ValueError, match=r"states\[2\] must be finite"):
        batch.command(bad)
    with pytest.raises(ValueError, match=r"current must have shape \(2, 3\)"):
        batch.set_current(np.zeros((3, 3)), envs=[0, 2])
    with pytest.raises(ValueError, match=r"envs\[\] must be an integer in \[0, 2\]"):
        batch.set_goal(GOALS[:1], envs=[5])
    assert batch.info is None  # nothing launched


@pytest.mark.filterwarnings("ignore:MPPI environment 2")  # its sphere holds the start: all samples collide
def test_batched_command_allocates_nothing(monkeypatch):
    """After the first command, command(), set_goal() and set_current() create no Warp array on the CPU."""
    batch = MPPIBatch(MPPIConfig(samples=64, horizon=6), rexrov2("controller"), GOALS, OBSTACLES)
    x = moving_states(1)
    batch.command(x)
    created = count_warp_arrays(monkeypatch)
    for i in range(10):
        batch.set_goal(GOALS[::-1], envs=None)
        batch.set_current(CURRENTS * i)
        batch.set_disturbance([[0.0, 0.0, float(i), 0.0, 0.0, 0.0]], envs=[1])
        batch.command(x)
    monkeypatch.undo()
    assert created == []


def test_bytes_per_env_counts_the_noise_and_rollouts():
    cfg = MPPIConfig(samples=2000, horizon=25)
    assert 2000 * 25 * 24 < bytes_per_env(cfg) < 1.05 * 2000 * 25 * 24 + 4096
    assert bytes_per_env(cfg.replace(store_rollouts=True)) > bytes_per_env(cfg) + 2000 * 26 * 12 - 1


# -- closed loop -----------------------------------------------------------------------------------

STATE_NOISE = (0.05,) * 3 + (0.005,) * 4 + (0.02,) * 6


def _short(sc, **kw):
    return MPPIConfig(samples=48, horizon=8, state_weights=sc.state_weights, dt=sc.control_period, **kw)


def mixed_batch():
    """Scenarios that differ in everything a batch lets differ, and their controllers."""
    two_waypoints = get_scenario("forward", duration=1.5).replace(
        waypoints=(make_goal([0.2, 0.0, -50.0]), make_goal([3.0, 1.0, -50.0])), switch_distance=0.15)
    scenarios = [
        get_scenario("obstacles", duration=1.5),
        get_scenario("forward", duration=1.0, buoyancy="negative", current=(0.1, 0.3, 0.0)),
        get_scenario("step-disturbance", duration=1.5,
                     external_forces=((0.3, (0.0, 300.0, 0.0, 0.0, 0.0, 0.0)), (0.9, (0.0, -100.0, 50.0, 0.0, 0.0, 0.0)))),
        get_scenario("obstacles-over-under", duration=1.5, thruster_health=(1.0, 1.0, 0.0, 1.0, 1.0, 1.0)),
        two_waypoints,
        get_scenario("forward", duration=1.2),
        get_scenario("down", duration=1.5, buoyancy="positive"),
    ]  # fmt: skip
    names = ["mppi", "mppi", "mppi", "mppi", "mppi", "pid", "cascade"]
    configs = [_short(scenarios[0], seed=1), _short(scenarios[1], seed=2, temperature=0.1),
               _short(scenarios[2], seed=3, smoothing=(5, 2), noise_std=0.4), _short(scenarios[3], seed=4),
               _short(scenarios[4], seed=5), None, None]  # fmt: skip
    noise = [None, STATE_NOISE, None, STATE_NOISE, None, STATE_NOISE, None]
    seeds = [0, 5, 0, 7, 0, 9, 0]
    return scenarios, names, configs, noise, seeds


def test_run_in_a_batch_equals_the_run_alone():
    """Same time series and metrics (compute times aside), bit for bit on the CPU, for every
    environment of a batch that mixes obstacles, goals, waypoints, durations, currents, buoyancy,
    thruster faults, pushes, state noise and controllers."""
    scenarios, names, configs, noise, seeds = mixed_batch()
    steps = []
    batch = run_batch(scenarios, controllers=names, configs=configs, state_noise=noise, noise_seeds=seeds,
                      progress=lambda s, n: steps.append((s, n)))  # fmt: skip
    assert steps[-1] == (15, 15) and len(steps) == 15
    assert max(batch[4].goal_index) == 1  # the waypoint switched
    for i, sc in enumerate(scenarios):
        ctl = make_controller(names[i], sc, config=configs[i])
        alone = run(sc, ctl, controller_name=names[i], state_noise=noise[i], rng=np.random.default_rng(seeds[i]))
        got = batch[i]
        assert (got.scenario, got.controller, got.buoyancy) == (alone.scenario, alone.controller, alone.buoyancy)
        for field in ("time", "states", "commands", "thrusts", "cost", "ess", "goal_index"):
            np.testing.assert_array_equal(getattr(got, field), getattr(alone, field), err_msg=f"{i} {field}")
        want = {k: v for k, v in alone.metrics.items() if k != "compute_ms"}
        assert {k: v for k, v in got.metrics.items() if k != "compute_ms"} == want
        assert len(got.compute_ms) == len(alone.compute_ms)


@pytest.mark.filterwarnings("ignore:MPPI environment")  # 48 samples of 0.8 s do not always find a way
def test_run_batch_allocates_nothing_per_step(monkeypatch):
    """A batch of 3 s creates as many Warp arrays as one of 1 s: all of them at the start."""
    scenarios, names, configs, noise, _ = mixed_batch()
    keep = [0, 1, 3, 4, 5]  # no external force schedule (a new force is copied in when it starts)
    created = count_warp_arrays(monkeypatch)
    counts = []
    for duration in (1.0, 3.0):
        created.clear()
        run_batch([scenarios[i].replace(duration=duration) for i in keep], controllers=[names[i] for i in keep],
                  configs=[configs[i] for i in keep], state_noise=[noise[i] for i in keep])  # fmt: skip
        counts.append(len(created))
    assert counts[0] == counts[1]


def test_run_batch_rejects_bad_input_before_running():
    sc = get_scenario("forward", duration=1.0)
    cfg = _short(sc)
    with pytest.raises(ValueError, match=r"scenarios must hold at least one Scenario \(E = 0"):
        run_batch([])
    with pytest.raises(ValueError, match=r"configs\[1\]\.samples \(K\) = 32 differs from configs\[0\]\.samples"):
        run_batch([sc, sc], configs=[cfg, cfg.replace(samples=32)])
    with pytest.raises(ValueError, match=r"configs\[2\]\.horizon \(T\) = 4"):
        run_batch([sc, sc, sc], controllers=["mppi", "pid", "mppi"], configs=[cfg, None, cfg.replace(horizon=4, smoothing=None)])
    with pytest.raises(ValueError, match=r"configs\[1\]\.dt \(s\) = 0.05"):
        run_batch([sc, sc], configs=[cfg, cfg.replace(dt=0.05)])
    with pytest.raises(ValueError, match=r"scenarios\[1\]\.control_period = 0.05 s differs"):
        run_batch([sc, sc.replace(control_period=0.05)], controllers="pid")
    with pytest.raises(ValueError, match=r"scenarios\[1\]\.vehicle = 'bluerov2_heavy' differs"):
        run_batch([sc, get_scenario("forward", vehicle="bluerov2_heavy")])
    with pytest.raises(ValueError, match="state_noise has 3 entries for 2 scenarios"):
        run_batch([sc, sc], state_noise=[STATE_NOISE, None, None])
    with pytest.raises(ValueError, match="controllers has 1 entries for 2 scenarios"):
        run_batch([sc, sc], controllers=["pid"])
    with pytest.raises(ValueError, match=r"controllers\[1\] must be one of"):
        run_batch([sc, sc], controllers=["pid", "lqr"])
    with pytest.raises(ValueError, match=r"state_noise\[0\] must be a scalar or a sequence of 13"):
        run_batch([sc, sc], state_noise=[(0.1, 0.1), None])


def test_plan_batches_groups_compatible_cases():
    sc = get_scenario("forward", duration=1.0)
    cfg = _short(sc)
    cases = [Case(sc, "mppi", cfg.replace(seed=s)) for s in range(5)]
    cases += [Case(sc, "pid"), Case(sc, "mppi", cfg.replace(samples=32)), Case(sc, "cascade")]
    cases += [Case(sc.replace(control_period=0.05), "pid")]
    assert plan_batches(cases) == [[0, 1, 2, 3, 4, 5, 7], [6], [8]]
    assert plan_batches(cases, 3) == [[0, 1, 2], [3, 4, 5], [6, 7], [8]]
    with pytest.raises(ValueError, match="batch_size"):
        plan_batches(cases, 0)


def test_script_batch_size_does_not_change_the_tables(monkeypatch, capsys):
    args = [*SHORT, "--seeds", "2", "--conditions", "thruster", "buoyancy"]
    tables = []
    for extra in ([], ["--batch", "5"]):
        assert run_script("robustness.py", [*args, *extra], monkeypatch) == 0
        captured = capsys.readouterr()
        tables.append([line for line in captured.out.splitlines() if line.startswith("|")])
        assert "[batch 1/" in captured.err
    assert len(tables[0]) == 2 + 2 * 3 and tables[0] == tables[1]


def test_scripts_never_import_ray_without_the_flag(tmp_path):
    code = (
        "import runpy, sys\n"
        f"sys.argv = ['robustness.py', '--duration', '0.5', '--seeds', '1', '--conditions', 'thruster', "
        f"'--controllers', 'pid', 'cascade', '--out', {str(tmp_path)!r}]\n"
        "try:\n"
        f"    runpy.run_path({str(ROOT / 'scenarios' / 'robustness.py')!r}, run_name='__main__')\n"
        "except SystemExit as exc:\n"
        "    assert exc.code == 0, exc.code\n"
        "print('ray imported:', 'ray' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "ray imported: False" in out and len(list(tmp_path.glob("*.json"))) == 2


def test_record_and_ray_together_are_refused(tmp_path, monkeypatch, capsys):
    args = [*SHORT, "--seeds", "1", "--record", str(tmp_path), "--ray", "auto"]
    assert run_script("robustness.py", args, monkeypatch) == 2
    assert "--record" in capsys.readouterr().err
