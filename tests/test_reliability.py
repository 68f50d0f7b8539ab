"""Degenerate cases, scenario files, soak and robustness scripts, cross-process reproducibility."""

import json
import subprocess
import sys

import numpy as np
import pytest
from scripts import SHORT, run_script

from warp_mppi import cli, rexrov2
from warp_mppi.control import MPPIConfig, MPPIController
from warp_mppi.state import make_goal
from warp_mppi.obstacles import Cylinder, Sphere
from warp_mppi.experiments import Scenario, get_scenario, load_scenario, make_controller, run

START = make_goal([0.0, 0.0, -50.0])
GOAL = make_goal([10.0, 0.0, -50.0])
LIMITS = rexrov2("controller").action_limits


def mppi(**kw):
    obstacles = kw.pop("obstacles", ())
    goal = kw.pop("goal", GOAL)
    return MPPIController(MPPIConfig(samples=kw.pop("samples", 256), **kw), rexrov2("controller"), goal, obstacles)


def assert_sane(u):
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= LIMITS)


def test_start_inside_obstacle_reports_and_stays_sane():
    ctl = mppi(obstacles=[Cylinder([0, 0, -60], [0, 0, -40], 2.0)])
    with pytest.warns(RuntimeWarning, match="finite cost"):
        for _ in range(3):
            assert_sane(ctl.command(START))
    assert ctl.info.all_infeasible and ctl.info.collided == 256


def test_goal_inside_obstacle_is_reported():
    with pytest.warns(RuntimeWarning, match="inside an obstacle"):
        ctl = mppi(obstacles=[Sphere([10.0, 0.0, -50.0], 1.0)])
    assert ctl.goal_in_obstacle
    x = START.copy()
    x[:3] = [7.5, 0, -50]
    for _ in range(5):
        assert_sane(ctl.command(x))
    ctl.set_goal(make_goal([0, 5, -50]))
    assert not ctl.goal_in_obstacle


@pytest.mark.filterwarnings("ignore:MPPI. no sampled trajectory")
def test_collision_margin_keeps_the_hull_clear_under_an_unknown_current():
    """Seed 8 of the robustness suite's current condition (0.3 m/s across the path, unknown to MPPI):
    with the bare spheres the current carries the hull into the second cylinder, with the default
    collision margin it passes clear and still reaches the goal."""
    sc = get_scenario("obstacles", current=(0.0541, 0.2951, 0.0))
    metrics = {}
    for margin in (0.0, None):
        cfg = MPPIConfig(state_weights=sc.state_weights, seed=8, collision_margin=margin)
        metrics[margin] = run(sc, MPPIController(cfg, rexrov2("controller"), sc.waypoints[0], sc.obstacles)).metrics
    assert metrics[0.0]["min_hull_clearance"] < 0.0 < metrics[None]["min_hull_clearance"]
    assert metrics[None]["collisions"] == 0 and metrics[None]["final_error"] < 0.05


def test_corrupt_measurements_are_held_and_counted():
    sc = get_scenario("forward", duration=3.0)

    def fault(step, x):
        if step in (5, 6, 12):
            x = x.copy()
            x[2 if step != 12 else 8] = np.nan if step != 6 else np.inf
        return x

    r = run(sc, make_controller("mppi", sc, config=MPPIConfig(samples=128)), measurement_fault=fault)
    assert r.metrics["invalid_measurements"] == 3
    assert r.metrics["commands_within_limits"]
    assert np.all(np.isfinite(r.states))


def test_cost_overflow_is_reported_not_propagated():
    ctl = mppi(state_weights=[3e38] * 10)
    with pytest.warns(RuntimeWarning, match="finite cost"):
        u = ctl.command(START)
    assert_sane(u)
    assert ctl.info.all_infeasible and ctl.info.infeasible == 256 and ctl.info.collided == 0


@pytest.mark.parametrize("temperature, low, high", [(1e-9, 1.0, 1.5), (1e9, 250.0, 256.0)])
def test_extreme_temperature_collapses_or_spreads_weights(temperature, low, high):
    ctl = mppi(temperature=temperature)
    for _ in range(3):
        assert_sane(ctl.command(START))
        assert low <= ctl.info.ess <= high
    assert np.isclose(ctl.weights.sum(), 1.0)


def test_same_seed_bit_identical_across_processes():
    code = (
        "import hashlib, numpy as np\n"
        "from warp_mppi.experiments import get_scenario, make_controller, run\n"
        "from warp_mppi.control import MPPIConfig\n"
        "sc = get_scenario('obstacles', duration=2.0)\n"
        "r = run(sc, make_controller('mppi', sc, config=MPPIConfig(samples=300, seed=5)))\n"
        "print(hashlib.sha256(r.states.tobytes() + r.commands.tobytes()).hexdigest())\n"
    )
    digests = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
               .stdout.splitlines()[-1] for _ in range(2)}  # fmt: skip
    assert len(digests) == 1 and len(digests.pop().strip()) == 64


def test_soak_short(monkeypatch, capsys):
    assert run_script("soak.py", ["--steps", "200", "--samples", "128", "--horizon", "10"], monkeypatch) == 0
    out = capsys.readouterr().out
    assert "commands finite: True; within limits: True" in out


def test_robustness_short(tmp_path, monkeypatch, capsys):
    args = [*SHORT, "--seeds", "2", "--out", str(tmp_path)]
    assert run_script("robustness.py", args, monkeypatch) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| ") and "---" not in line]
    assert len(rows) == 1 + 6 * 3  # 6 conditions (mismatch and thruster-midrun among them) x 3 controllers
    assert len(list(tmp_path.glob("robust_*.json"))) == 6 * 3 * 2


# -- scenario files --------------------------------------------------------------------------------


def write(tmp_path, data, name="s.json"):
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else json.dumps(data))
    return p


def test_scenario_file_round_trip(tmp_path, capsys):
    p = write(tmp_path, {
        "name": "gate", "waypoints": [[4, 0, -50], [4, 0, -50, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0]],
        "obstacles": [{"type": "cylinder", "p1": [2, -3, -50], "p2": [2, 3, -50], "radius": 0.5},
                      {"type": "sphere", "center": [3, 2, -50], "radius": 0.4}],
        "duration": 1.0, "buoyancy": "stock",
    })  # fmt: skip
    sc = load_scenario(p)
    assert isinstance(sc, Scenario) and len(sc.waypoints) == 2 and len(sc.obstacles) == 2
    assert cli.main(["run", str(p), "--controller", "pid"]) == 0
    assert "gate [rexrov2, stock] pid" in capsys.readouterr().out


@pytest.mark.parametrize(
    "content, word",
    [
        ("{not json", "not valid JSON"),
        ({"waypoints": [[1, 2, 3]]}, "missing key 'name'"),
        ({"name": "a", "waypoints": []}, "waypoints"),
        ({"name": "a", "waypoints": [[1, 2]]}, "waypoints\\[0\\]"),
        ({"name": "a", "waypoints": [[1, 2, 3]], "speed": 3}, "unknown keys"),
        ({"name": "a", "waypoints": [[1, 2, 3]], "obstacles": [{"type": "cube"}]}, "obstacles\\[0\\]"),
        ({"name": "a", "waypoints": [[1, 2, 3]], "obstacles": [{"type": "sphere", "center": [0, 0, 0],
                                                                "radius": -1}]}, "radius"),  # fmt: skip
        ({"name": "a", "waypoints": [[1, 2, 3]], "duration": 0}, "duration"),
        ({"name": "a", "waypoints": [[1, 2, 3]], "buoyancy": "light"}, "buoyancy"),
        ({"name": "a", "waypoints": [[1, 2, 3]], "start": [0, 0]}, "start"),
    ],
)
def test_bad_scenario_files(tmp_path, content, word, capsys):
    p = write(tmp_path, content)
    with pytest.raises(ValueError, match=word):
        load_scenario(p)
    assert cli.main(["run", str(p)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_missing_scenario_file(tmp_path):
    with pytest.raises(ValueError, match="cannot be read"):
        load_scenario(tmp_path / "none.json")
