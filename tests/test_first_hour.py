"""What a new user meets first: quiet programs with one-line errors, progress and counted warnings in
the studies, ``warp-mppi check-vehicle`` and ``new-vehicle``, the key table of docs/vehicles.md."""

import io
import os
import pathlib
import re
import subprocess
import sys
import warnings

import numpy as np
import pytest
import yaml
from scripts import ROOT

from warp_mppi import cli, vehicles
from warp_mppi.experiments import study
from warp_mppi.vehicles import check


def _program(*args, cwd=None):
    """Run a program of the project (``warp-mppi ...``: ``-m warp_mppi.cli``, or a script path) in a
    fresh interpreter, as a user does; (exit status, stdout, stderr)."""
    cmd = [sys.executable, *args] if args[0].endswith(".py") else [sys.executable, "-m", "warp_mppi.cli", *args]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd or ROOT, timeout=300,
                       env={**os.environ, "PYTHONWARNINGS": ""})  # fmt: skip
    return p.returncode, p.stdout, p.stderr


# -- quiet programs ---------------------------------------------------------------------------------


@pytest.mark.parametrize("program", [["run", "forward"], ["scenarios/robustness.py", "--seeds", "1"]])
def test_bad_device_is_one_line_and_nothing_of_warps(program):
    code, out, err = _program(*program, "--device", "cuda:99")
    assert code == 2
    assert len(err.splitlines()) == 1 and "error:" in err and "cuda:99" in err, err
    assert "Warp" not in out and "Warp CUDA" not in err  # no banner, no native driver notice as its own line


def test_verbose_shows_warps_messages():
    code, out, err = _program("run", "forward", "--device", "cuda:99", "-v")
    assert code == 2
    assert "Warp " in out + err.splitlines()[0]  # the start-up banner (and, without a GPU, the driver notice)


def test_short_run_prints_only_ours():
    code, out, err = _program("run", "forward", "--duration", "0.5", "--samples", "32", "--horizon", "5")
    assert code == 0, err
    assert err == ""  # not a terminal: no progress line, and no Warp output
    assert out.startswith("forward [rexrov2, neutral] mppi: final error") and len(out.splitlines()) == 1


# -- progress and counted warnings ----------------------------------------------------------------------


def test_batch_progress_counts_runs_and_time_left(monkeypatch):
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    progress = study.BatchProgress([[10, 10, 5], [10]])  # runs per batch, with their control steps
    for batch, steps in ((1, 10), (2, 10)):
        for k in range(1, steps + 1):
            progress.step(batch, 2, k, steps)
    lines = err.getvalue().splitlines()
    assert lines[0] == "[batch 1/2] step 1/10: 0/4 runs done, time left: measuring"
    assert "[batch 1/2] step 5/10: 1/4 runs done, about" in "\n".join(lines)  # the 5-step run ends at step 5
    assert re.fullmatch(r"\[batch 1/2\] step 6/10: 1/4 runs done, about \d+ s left", lines[1 + lines.index(
        next(x for x in lines if x.startswith("[batch 1/2] step 5/10")))])  # fmt: skip
    assert re.fullmatch(r"\[batch 2/2\] step 10/10: 4/4 runs done, took \d+ s", lines[-1])
    assert all("%" not in x for x in lines)


class _Result:
    def __init__(self, infeasible, invalid=0):
        self.metrics = {"infeasible_steps": infeasible, "invalid_measurements": invalid}


def test_warning_summary_counts_runs_and_kinds():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for e in (0, 3):
            warnings.warn(f"MPPI environment {e}: no sampled trajectory has a finite cost (all collide)", RuntimeWarning)
            warnings.warn(f"MPPI environment {e}: the goal position [1.0] puts the collision body inside", RuntimeWarning)
    lines = study.warning_summary([_Result(0), _Result(27), _Result(1, invalid=2), _Result(4)], caught)
    assert lines[0].startswith("warning: 3 of 4 runs had 1-27 steps with no collision-free sample")
    assert lines[1].startswith("warning: 1 of 4 runs had 2 steps with a non-finite measurement")
    assert lines[2] == "warning: RuntimeWarning: the goal position [1.0] puts the collision body inside (2 times)"
    assert len(lines) == 3


def test_robustness_script_progress_and_one_summary_line():
    code, out, err = _program("scenarios/robustness.py", "--seeds", "2", "--conditions", "thruster", "--controllers",
                              "mppi", "--duration", "4", "--samples", "32", "--horizon", "8")  # fmt: skip
    assert code == 0, err
    lines = err.splitlines()
    assert lines[0] == "[batch 1/1] step 1/40: 0/2 runs done, time left: measuring"
    assert re.fullmatch(r"\[batch 1/1\] step 40/40: 2/2 runs done, took \d+ s", lines[-1] if "warning" not in
                        lines[-1] else lines[-2])  # fmt: skip
    assert "Traceback" not in err and "RuntimeWarning" not in err
    assert "| thruster | mppi |" in out


# -- check-vehicle, new-vehicle ---------------------------------------------------------------------


def test_check_vehicle_rexrov2(capsys):
    assert cli.main(["check-vehicle", "rexrov2"]) == 0
    out = capsys.readouterr().out
    rho, g, m = 1028.0, 9.81, 1862.87
    assert re.search(rf"stock +\{rho * g * 1.83826 - m * g:+.3f} N", out)  # the file's own volume
    assert re.search(rf"negative +{-100 * g:.3f} N +mass {m + 100:g} kg", out)
    assert "allocation matrix rank 6 of 6; unactuated axes: none" in out
    assert "note: the y action limit 2500 N exceeds the capacity" in out  # the paper's bound, above the thrusters'
    assert "the spheres cover the whole hull surface" in out
    # octant spheres of a 2.6 x 1.5 x 1.6 m box: centre 0.375 m off the side, radius half an octant's diagonal
    reach = 0.375 + 0.5 * np.sqrt(1.3**2 + 0.75**2 + 0.8**2) - 0.75
    assert f"beyond the box by up to {reach:.3f} m (along y)" in out
    assert "0.25, MPPI's default" in out


def test_check_vehicle_bluerov2_capacity_both_ways(capsys):
    assert cli.main(["check-vehicle", "bluerov2-heavy"]) == 0
    out = capsys.readouterr().out
    # four vertical T200s pointing down: +z is their reverse thrust, -z their forward thrust
    z = next(line.split() for line in out.splitlines() if line.split()[:1] == ["z"])
    assert float(z[1]) == pytest.approx(4 * 30.0, abs=0.01)  # the paper's symmetric +-30 N
    assert float(z[3]) == pytest.approx(4 * 30.0, abs=0.01)
    assert "thrusters: 8; allocation matrix rank 6 of 6" in out
    assert "the file's mppi.noise_std" in out


def test_check_vehicle_reports_uncovered_hull(tmp_path, capsys):
    data = yaml.safe_load(check.template("small"))
    data["collision_spheres"] = [{"center": [0.0, 0.0, 0.0], "radius": 0.1}]
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(data))
    assert cli.main(["check-vehicle", str(path)]) == 0
    out = capsys.readouterr().out
    corner = 0.5 * np.sqrt(0.45**2 + 0.35**2 + 0.25**2) - 0.1
    assert f"uncovered, up to {corner:.3f} m from the nearest sphere" in out


def test_check_vehicle_bad_file_one_line_exit_2(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(check.template("bad").replace("mass: 12.0 ", "mass: -1 "))
    code, out, err = _program("check-vehicle", str(path))
    assert code == 2 and out == ""
    assert err.strip() == f"warp-mppi: error: {path}: mass: must be > 0 (kg), got -1"


def test_new_vehicle_writes_a_file_that_loads(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["new-vehicle", "my_rov"]) == 0
    assert "check-vehicle my_rov.yaml" in capsys.readouterr().out
    v = vehicles.load(tmp_path / "my_rov.yaml")
    assert v.name == "my_rov" and v.thrusters.rank == 6 and v.unactuated_axes == ()
    assert cli.main(["check-vehicle", "my_rov.yaml"]) == 0
    assert "the spheres cover the whole hull surface" in capsys.readouterr().out
    assert cli.main(["new-vehicle", "my_rov"]) == 2  # never overwritten without --force
    assert "exists" in capsys.readouterr().err
    assert cli.main(["new-vehicle", "../x"]) == 2
    assert cli.main(["new-vehicle", "x", "--out", "missing/x.yaml"]) == 2
    assert not (tmp_path / "missing").exists()


def test_vehicle_key_table_lists_every_key_in_use():
    text = (ROOT / "docs" / "vehicles.md").read_text()
    table = set(re.findall(r"^\| `([a-z_]+)` \|", text, flags=re.M))
    files = [vehicles.DATA_DIR / "rexrov2.yaml", vehicles.DATA_DIR / "bluerov2_heavy.yaml"]
    used = set(yaml.safe_load(check.template("t")))
    for f in files:
        used |= set(yaml.safe_load(pathlib.Path(f).read_text()))
    assert used <= table, used - table
    assert {"mppi", "volume", "buoyancy", "water_density", "gravity", "action_limits", "unactuated_axes"} <= table


# -- the recording's default layout ---------------------------------------------------------------------


def test_recording_plots_have_units_and_distinct_colours():
    from warp_mppi.record import plots_for

    for name in ("rexrov2", "bluerov2-heavy"):
        plots = plots_for(vehicles.load(name))
        for p in plots:
            assert re.search(r"\((m|rad|N|N m|ms|samples|dimensionless)\)", p.title), p.title
            shown = [p.colors[i] for i in (p.show or range(len(p.names)))]
            assert len(set(shown)) == len(shown), p.title  # no two series of a view share a colour
        entities = {p.entity for p in plots}
        assert {"error/position", "wrench", "thrust", "cost", "ess", "disturbance", "compute_ms"} <= entities


def test_recording_camera_frames_start_goal_and_obstacles():
    from warp_mppi.experiments import get_scenario
    from warp_mppi.record import scene_bounds

    sc = get_scenario("obstacles")
    low, high = scene_bounds(sc, sc.plant_vehicle())
    for p in (sc.start[:3], *(w[:3] for w in sc.waypoints)):
        assert np.all(low < p) and np.all(p < high)
    for ob in sc.obstacles:  # vertical cylinders: their cross-section at the path's depth is inside
        assert low[0] < ob.p1[0] - ob.radius and ob.p1[0] + ob.radius < high[0]
        assert low[1] < ob.p1[1] - ob.radius and ob.p1[1] + ob.radius < high[1]
    assert high[2] - low[2] < 10.0  # not the cylinders' whole 20 m: the path's depth band


def test_rollout_weight_colours_spread_over_four_decades():
    from warp_mppi.record import weight_colors

    w = np.array([1.0, 0.3, 1e-1, 1e-2, 1e-3, 1e-4, 1e-6, 0.0])
    c = weight_colors(w).astype(int)
    brightness = c[:, :3].sum(axis=1)
    assert np.all(np.diff(brightness[:6]) < 0)  # brighter the heavier, over four decades
    assert len({tuple(x) for x in c[:6]}) == 6
    assert tuple(c[0, :3]) == (253, 231, 37)  # the best is yellow
    assert tuple(c[6]) == tuple(c[7]) == tuple(c[5])  # at or below 1e-4 of the best (weight 0 too): the darkest
