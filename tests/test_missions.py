"""Missions: paths and trajectories in scenario files and built-ins, the ILOS baseline, the path
metrics, batched runs, the CLI and the recording."""

import json
import math

import numpy as np
import pytest
from test_scripts_cli import column_rows, read_entities

from warp_mppi import cli, rexrov2
from warp_mppi.control import PID, MPPIConfig
from warp_mppi.control.los import LineOfSight
from warp_mppi.experiments import Scenario, get_scenario, load_scenario, make_controller, run, run_batch
from warp_mppi.experiments.metrics import reference_metrics
from warp_mppi.reference import Path, Trajectory
from warp_mppi.record import Recorder
from warp_mppi.state import make_goal

FAST = MPPIConfig(samples=128, horizon=15)


def write(tmp_path, text, name="s.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_scenario_file_with_a_path_and_one_with_a_trajectory(tmp_path):
    sc = load_scenario(write(tmp_path, """
name: line
path:
  points: [[0, 0, -50], [20, 0, -50], [20, 4, -50], [0, 4, -50]]
  speed: 0.5
  heading: along
"""))
    assert isinstance(sc.path, Path) and sc.path.speed == 0.5 and sc.trajectory is None
    np.testing.assert_allclose(sc.waypoints[-1][:3], [0, 4, -50])  # the end: final_error is measured there
    np.testing.assert_allclose(sc.waypoints[-1][3:7], [0, 0, 1, 0], atol=1e-12)  # the last leg heads -x
    tr = load_scenario(write(tmp_path, """
name: dive
trajectory: {times: [0, 10, 20], points: [[0, 0, -50], [1, 0, -51], [2, 0, -52]], yaws: [0, 0, 45]}
""", "t.yaml"))
    assert isinstance(tr.trajectory, Trajectory) and tr.trajectory.duration == 20.0
    assert tr.reference is tr.trajectory


@pytest.mark.parametrize(
    "text, word",
    [
        ("name: a\nwaypoints: [[1, 0, -50]]\npath: {points: [[0, 0, 0], [1, 0, 0]]}\n", "exactly one of"),
        ("name: a\n", "exactly one of"),
        ("name: a\npath: {points: [[0, 0, 0]]}\n", "path: path points must hold at least 2"),
        ("name: a\npath: {points: [[0, 0, 0], [1, 0, 0]], speed: 0}\n", "path speed"),
        ("name: a\npath: {points: [[0, 0, 0], [1, 0, 0]], speed: true}\n", "path.speed must be a number"),
        ("name: a\npath: {points: [[0, 0, 0], [1, 0, 0]], heading: up}\n", "heading"),
        ("name: a\npath: [[0, 0, 0], [1, 0, 0]]\n", "path must be a mapping"),
        ("name: a\ntrajectory: {times: [0, 2, 1], points: [[0, 0, 0], [1, 0, 0], [2, 0, 0]]}\n", "increasing"),
        ("name: a\ntrajectory: {times: [0, 1], points: [[0, 0, 0], [1, 0, 0]], yaws: ['n', 0]}\n", "yaws[0]"),
    ],
)
def test_bad_missions_in_files_name_file_and_key(tmp_path, text, word):
    p = write(tmp_path, text)
    with pytest.raises(ValueError, match=r"scenario file .*s\.yaml") as exc:
        load_scenario(p)
    assert word in str(exc.value)


def test_builtins_scale_with_the_vehicle():
    big, small = get_scenario("survey"), get_scenario("survey", vehicle="bluerov2-heavy")
    s = small.plant_vehicle().hull.size[0] / big.plant_vehicle().hull.size[0]
    assert big.path.speed == 0.5 and small.path.speed == pytest.approx(0.5 * math.sqrt(s))
    assert small.current[1] == pytest.approx(0.2 * math.sqrt(s))
    np.testing.assert_allclose(small.path.points[2] - small.path.points[0], s * np.array([20.0, 4.0, 0.0]))
    helix = get_scenario("helix")
    assert helix.trajectory.duration == 240.0
    np.testing.assert_allclose(helix.trajectory.position_at(120.0), [0.0, 0.0, -52.0], atol=1e-9)  # one turn
    np.testing.assert_allclose(helix.trajectory.position_at(60.0), [0.0, 10.0, -51.0], atol=1e-9)  # half: across
    keep = get_scenario("station-keeping")
    pushes = np.array([w for _, w in keep.external_forces])
    assert np.max(pushes[:, 0]) == pytest.approx(0.08 * keep.plant_vehicle().action_limits[0])  # 200 N
    assert keep.duration == 120.0 and keep.reference is None


def test_reference_metrics_on_known_tracks():
    sc = Scenario(name="m", path=Path([[0, 0, -50], [10, 0, -50]], speed=1.0), duration=12.0)
    t = np.arange(121) * 0.1
    states = np.tile(make_goal([0.0, 0.0, -50.0]), (121, 1))
    states[:, 0] = np.minimum(t, 10.0)  # along the line at 1 m/s, 0.2 m beside it, then at the end
    states[:, 1] = np.where(t < 10.0, 0.2, 0.0)
    m = reference_metrics(sc, 1.0, t, states)
    assert m["cross_track_rms_error"] == pytest.approx(np.sqrt(np.mean(np.where(t[t >= 0.5] < 10.0, 0.04, 0.0))))
    assert m["cross_track_max_error"] == pytest.approx(0.2)
    assert m["completed"] and m["time_to_complete"] == pytest.approx(9.6)  # within 0.5 m of the end: x > 9.5, y 0.2
    assert m["along_track_speed_mean"] == pytest.approx(1.0, abs=1e-9)
    assert m["reference_rms_error"] is None
    short = reference_metrics(sc, 1.0, t[:50], states[:50])  # stopped at 4.9 m: not completed
    assert not short["completed"] and short["time_to_complete"] is None


def test_ilos_cancels_a_constant_drift():
    """The integral state makes the aim point lean against a sideways offset held by a current:
    it grows while the error persists, as in Borhaug et al. (2008)."""
    path = Path([[0, 0, -50], [100, 0, -50]], speed=0.5)
    inner = PID(make_goal([0, 0, -50]), rexrov2().action_limits)
    los = LineOfSight(inner, hull_length=2.6, dt=0.1)
    los.set_path(path)
    x = make_goal([5.0, 0.3, -50.0])  # 0.3 m to the left of the line
    los.command(x)
    first = los.aim.copy()
    for _ in range(200):
        los.command(x)
    assert first[1] < 0.3 and los.aim[1] < first[1]  # aims back at the line, then further across
    delta = los.lookahead
    direction = (first - x[:3]) / np.linalg.norm(first - x[:3])
    assert math.atan2(-direction[1], direction[0]) == pytest.approx(math.atan2(0.3, delta), abs=1e-3)


@pytest.mark.parametrize("name", ["pid", "cascade"])
def test_pid_baselines_follow_a_path_with_ilos(name):
    sc = get_scenario("survey").replace(current=None, duration=60.0)
    ctl = make_controller(name, sc)
    assert isinstance(ctl, LineOfSight)
    m = run(sc, ctl).metrics
    assert m["cross_track_max_error"] < 1.5 and m["along_track_speed_mean"] > 0.3


def test_mppi_follows_a_short_survey_leg():
    sc = get_scenario("survey").replace(duration=40.0)
    m = run(sc, make_controller("mppi", sc, config=FAST.replace(state_weights=sc.state_weights))).metrics
    assert m["cross_track_rms_error"] < 0.15
    assert m["along_track_speed_mean"] == pytest.approx(0.5, rel=0.1)


def test_batch_runs_paths_as_single_runs_do():
    scs = [get_scenario("survey", duration=5.0), get_scenario("helix", duration=5.0), get_scenario("forward", duration=5.0)]
    cfgs = [FAST.replace(state_weights=s.state_weights) for s in scs]
    batch = run_batch(scs, controllers=["mppi", "mppi", "cascade"], configs=[cfgs[0], cfgs[1], None])
    for sc, cfg, name, r in zip(scs, cfgs, ["mppi", "mppi", "cascade"], batch):
        alone = run(sc, make_controller(name, sc, config=cfg if name == "mppi" else None))
        np.testing.assert_array_equal(r.states, alone.states)


def test_cli_path_file_and_recording(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write(tmp_path, "path:\n  points: [[0, 0, -50], [3, 0, -50], [3, 1, -50]]\n  speed: 0.4\n", "line.yaml")
    code = cli.main(["run", "forward", "--path", "line.yaml", "--samples", "64", "--horizon", "10", "--duration", "3",
                     "--json", "m.json", "--record", "r.rrd"])  # fmt: skip
    assert code == 0
    out = capsys.readouterr().out
    assert "cross-track rms" in out
    metrics = json.loads((tmp_path / "m.json").read_text())["metrics"]
    assert metrics["completed"] is False and metrics["cross_track_rms_error"] is not None
    _, chunks = read_entities(tmp_path / "r.rrd")
    entities = {ch.entity_path for ch in chunks}
    assert {"/world/reference_path", "/world/reference", "/plots/cross_track"} <= entities
    cross = column_rows(chunks, "/plots/cross_track", "Scalars:scalars")
    assert len(cross) == 30 and all(np.isfinite(c[0]) for c in cross)
    assert cli.main(["run", "forward", "--path", "missing.yaml"]) == 2
    assert "missing.yaml" in capsys.readouterr().err


def test_recording_of_a_pid_on_a_trajectory_shows_its_aim(tmp_path):
    sc = get_scenario("helix", duration=1.0)
    with Recorder(tmp_path / "h.rrd", sc) as rec:
        run(sc, make_controller("pid", sc), recorder=rec)
    _, chunks = read_entities(tmp_path / "h.rrd")
    assert len(column_rows(chunks, "/world/reference", "Points3D:positions")) == 10


def test_missions_script_reports_a_failed_run_and_keeps_the_others(monkeypatch, capsys):
    from scripts import SHORT, run_script

    from warp_mppi.experiments.scenario import SCENARIOS, _BuiltIn

    runaway = _BuiltIn("a push no vehicle survives", (0.0, 0.0, 0.0),
                       fields=(("external_forces", ((0.5, (4e4, 0.0, 0.0, 0.0, 0.0, 0.0)),)),))  # fmt: skip
    monkeypatch.setitem(SCENARIOS, "station-keeping", runaway)
    args = [*SHORT, "--tasks", "survey", "station-keeping", "--controllers", "pid"]
    assert run_script("missions.py", args, monkeypatch) == 0
    out = capsys.readouterr()
    rows = [line for line in out.out.splitlines() if line.startswith("| survey") or line.startswith("| station")]
    assert len(rows) == 2 and "failed:" in rows[1] and "failed" not in rows[0]
    assert "station-keeping pid failed:" in out.err
