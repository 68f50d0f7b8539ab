"""Hardening, round 2 (issue 28): outputs that are not regular files, input files of every kind, vehicle
files without a neutral variant, physical vehicle files, MPPIBatch's per-environment ranges, one failed
run of a batch, bounded warnings, signals and the smaller classes. The ROS nodes' classes are in
tests/test_ros_hardening.py. docs/reliability.md says what is guaranteed."""

from __future__ import annotations

import json
import os
import signal
import stat
import threading
import warnings

import numpy as np
import pytest
import yaml

from warp_mppi import files
from warp_mppi.control import MPPIBatch, MPPIConfig
from warp_mppi.experiments import Case, Result, get_scenario, run_batch
from warp_mppi.experiments.batch import fit_batch_size
from warp_mppi.experiments.cluster import task_error
from warp_mppi.experiments.scenario import load_scenario
from warp_mppi.vehicles import DATA_DIR, VehicleFileError, load
from warp_mppi.state import make_goal


def _fifo(tmp_path, name="fifo.json"):
    p = tmp_path / name
    os.mkfifo(p)
    return p


def _char_device(tmp_path):
    """A character device node of our own (a copy of /dev/null's numbers) where we may make one (root)."""
    p = tmp_path / "null-device.json"
    try:
        os.mknod(p, 0o600 | stat.S_IFCHR, os.makedev(1, 3))
    except (PermissionError, OSError):
        return None
    return p


def _finishes(fn, seconds=20.0):
    """fn()'s exception or result, asserting it returns within ``seconds`` (a FIFO must not block a read)."""
    out = {}

    def target():
        try:
            out["value"] = fn()
        except BaseException as exc:  # noqa: BLE001
            out["error"] = exc

    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), "blocked (the file was read as if it were a regular file)"
    return out


# -- class 4: outputs replace only regular files ------------------------------------------------------


def test_outputs_never_replace_a_fifo_or_a_device(tmp_path):
    targets = [_fifo(tmp_path)]
    dev = _char_device(tmp_path)
    if dev is not None:
        targets.append(dev)
    for p in targets:
        before = os.stat(p)
        for write in (lambda: files.write_text(p, "{}", overwrite=True),
                      lambda: files.Claim(p, overwrite=True, what="--json file")):  # fmt: skip
            with pytest.raises(ValueError, match="not a regular file"):
                write()
        with pytest.raises(ValueError, match="not a regular file"):
            with files.atomic_path(p, overwrite=True) as temp:
                temp.write_text("x")
        after = os.stat(p)
        assert (after.st_mode, after.st_ino, after.st_rdev) == (before.st_mode, before.st_ino, before.st_rdev)
    # a FIFO that appears after the checks, just before the rename, is not replaced either
    late = tmp_path / "late.json"
    temp = files.temp_path(late)
    temp.write_text("{}")
    os.mkfifo(late)
    with pytest.raises(FileExistsError, match="FIFO"):
        files.commit(temp, late, overwrite=True)
    assert stat.S_ISFIFO(os.stat(late).st_mode) and not temp.exists()


def test_result_files_are_not_written_over_a_fifo(tmp_path):
    r = Result.failed(get_scenario("forward"), "pid", "for the test")
    _fifo(tmp_path, "forward_neutral_pid.json")
    with pytest.raises(ValueError, match="FIFO"):
        r.save(tmp_path, overwrite=True)
    assert not (tmp_path / "forward_neutral_pid.csv").exists()


# -- class 6: input files of every kind ---------------------------------------------------------------


@pytest.mark.parametrize("kind", ["fifo", "device", "big", "zero"])
def test_vehicle_and_scenario_files_must_be_regular_and_small(tmp_path, kind):
    if kind == "fifo":
        bad = _fifo(tmp_path, "v.yaml")
    elif kind == "device":
        bad = _char_device(tmp_path)
        if bad is None:
            pytest.skip("cannot make a device node here (not root)")
    elif kind == "zero":
        bad = "/dev/zero"
    else:
        bad = tmp_path / "big.yaml"
        with open(bad, "wb") as fh:
            fh.truncate(40 << 20)  # 40 MB (sparse)
    words = "more than the 16 MiB" if kind == "big" else "not a regular file"
    got = _finishes(lambda: load(bad))
    assert isinstance(got.get("error"), VehicleFileError) and words in str(got["error"])
    assert str(bad) in str(got["error"]) and "\n" not in str(got["error"])
    # the same from a scenario file that names it, and as the scenario file itself
    sc = tmp_path / "s.json"
    sc.write_text(json.dumps({"name": "s", "waypoints": [[1, 0, -50]], "vehicle": str(bad)}))
    got = _finishes(lambda: load_scenario(sc))
    assert isinstance(got.get("error"), ValueError) and words in str(got["error"])
    if kind in ("fifo", "zero"):
        got = _finishes(lambda: load_scenario(bad))
        assert isinstance(got.get("error"), ValueError) and "not a regular file" in str(got["error"])


def test_input_files_bound_nesting_and_aliases_and_refuse_duplicate_keys(tmp_path):
    bomb = "a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(
        f"b{i}: &b{i} [{', '.join(['*a' if i == 0 else f'*b{i - 1}'] * 9)}]\n" for i in range(300))
    cases = {
        "deep.yaml": ("name: x\nwaypoints: " + "[" * 200 + "]" * 200 + "\n", "nested too deeply"),
        "bomb.yaml": (bomb, "aliases"),
        "dup.json": ('{"name": "a", "name": "b", "waypoints": [[1, 0, -50]]}', "duplicate key 'name'"),
        "dup.yaml": ("name: a\nwaypoints: [[1, 0, -50]]\nname: b\n", "duplicate key 'name'"),
        "huge.json": ('{"name": "a", "waypoints": [[1' + "0" * 400 + ', 0, -50]]}', "integer of 401 digits"),
    }
    for name, (text, words) in cases.items():
        p = tmp_path / name
        p.write_text(text)
        with pytest.raises(ValueError, match=words) as info:
            load_scenario(p)
        assert str(p) in str(info.value)
    v = tmp_path / "v.yaml"
    v.write_text((DATA_DIR / "bluerov2_heavy.yaml").read_text().replace("mass: ", "mass: 1" + "0" * 400 + " #", 1))
    with pytest.raises(VehicleFileError, match="mass.*401 digits"):
        load(v)


# -- class 7: vehicle files without a neutral variant --------------------------------------------------


def _vehicle_file(tmp_path, edit, name="v.yaml"):
    data = yaml.safe_load((DATA_DIR / "bluerov2_heavy.yaml").read_text())
    edit(data)
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.mark.parametrize("variants, default, expected", [
    ({"heavy": {"payload_kg": 1.0}, "light": {"extra_buoyancy_n": 5.0}}, None, "heavy"),
    ({"heavy": {"payload_kg": 1.0}, "light": {"extra_buoyancy_n": 5.0}}, "light", "light"),
    (None, None, None),
])  # fmt: skip
def test_a_vehicle_without_a_neutral_variant_runs(tmp_path, variants, default, expected):
    def edit(d):
        d.pop("default_buoyancy", None)
        d.pop("buoyancy_variants", None)
        if variants is not None:
            d["buoyancy_variants"] = variants
        if default is not None:
            d["default_buoyancy"] = default

    v = _vehicle_file(tmp_path, edit)
    sc_file = tmp_path / "s.json"
    sc_file.write_text(json.dumps({"name": "s", "waypoints": [[1.0, 0.0, -50.0]], "vehicle": str(v), "duration": 0.5}))
    sc = load_scenario(sc_file)  # no buoyancy key
    assert sc.buoyancy == expected
    assert load(v, buoyancy=expected).buoyancy == (expected or "custom")
    (r,) = run_batch([sc], controllers="pid")
    assert r.error is None and len(r.commands) == 5 and np.isfinite(r.states).all()
    r.save(tmp_path / "out")  # its files are named after the variant (or "as-written")
    assert (tmp_path / "out" / f"s_{expected or 'as-written'}_pid.json").exists()


# -- class 8 and 15: MPPIBatch per-environment parameters ----------------------------------------------


@pytest.mark.parametrize("kw, error, words", [
    ({"temperature": [0.02, 1e-40]}, ValueError, "temperature[1] must be >= 1e-30"),
    ({"temperature": [0.02, 1e31]}, ValueError, "temperature[1] must be <= 1e+30"),
    ({"noise_std": [0.2, 1e39]}, ValueError, "noise_std[1] must be <= 3.40282e+38"),
    ({"noise_std": [0.2, 0.0]}, ValueError, "noise_std[1] must be > 0"),
    ({"state_weights": [[1.0] * 10, [1.0] * 9 + [-1.0]]}, ValueError, "state_weights[1] must be >= 0"),
    ({"seeds": [0, True]}, TypeError, "seeds must hold numbers, not True"),
    ({"seeds": [0, 2**31]}, ValueError, "seeds[1] must be <= 2.14748e+09"),
    ({"temperature": ["0.02", "0.03"]}, TypeError, "temperature must hold numbers, not '0.02'"),
])  # fmt: skip
def test_batch_parameters_have_the_config_ranges(kw, error, words):
    cfg = MPPIConfig(samples=16, horizon=4)
    goals = np.array([make_goal([1.0, 0.0, -50.0])] * 2)
    with pytest.raises(error) as info:
        MPPIBatch(cfg, load("rexrov2", variant="controller"), goals, **kw)
    assert words in str(info.value)


def test_batch_refuses_text_states_and_names_the_row():
    batch = MPPIBatch(MPPIConfig(samples=16, horizon=4), load("rexrov2", variant="controller"),
                      np.array([make_goal([1.0, 0.0, -50.0])] * 2))  # fmt: skip
    x = np.array([make_goal([0.0, 0.0, -50.0])] * 2)
    with pytest.raises(TypeError, match="states must hold numbers"):
        batch.command(x.astype(str))
    with pytest.raises(TypeError, match="states must hold numbers"):
        batch.command([list(x[0]), [str(v) for v in x[1]]])
    bad = x.copy()
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"states\[1\] must be finite"):
        batch.command(bad)
    assert np.isfinite(batch.command(x)).all()


# -- class 9: physical vehicle files -------------------------------------------------------------------


def _coupled(diagonal, i, j, value):
    """A damping matrix: the diagonal with entry [i][j] set (a one-way coupling)."""
    m = np.diag(diagonal)
    m[i, j] = value
    return m.tolist()


def _thruster_direction(value):
    def edit(d):
        d["thrusters"][0]["direction"] = value

    return edit


@pytest.mark.parametrize("edit, key, words", [
    (_thruster_direction([1e300, 0.0, 0.0]), "thrusters[0].direction", "length in [0.5, 2]"),
    (_thruster_direction([1e300, 1e300, 1e300]), "thrusters[0].direction", "length in [0.5, 2]"),
    (_thruster_direction([0.3, 0.0, 0.0]), "thrusters[0].direction", "length in [0.5, 2]"),
    (lambda d: d.__setitem__("linear_damping", _coupled([13.7, 0.0, 33.0, 0.0, 0.8, 0.0], 0, 2, 60.0)),
     "linear_damping", "injects energy"),
    (lambda d: d.__setitem__("quadratic_damping", _coupled([141.0, 217.0, 190.0, 1.19, 0.47, 1.5], 0, 1, 900.0)),
     "quadratic_damping", "injects energy"),
    (lambda d: d.__setitem__("inertia", [[1e300, 0, 0], [0, 1e300, 0], [0, 0, 1e300]]), "inertia", "below 1e150"),
    (lambda d: d["added_mass"].__setitem__(0, -20.0), "added_mass", "positive definite"),
    (lambda d: [t.update(max_thrust=1e9, min_thrust=-1e9) for t in d["thrusters"]], "action_limits",
     "outside [1e-06, 1e+09]"),
    (lambda d: d["collision_spheres"][0].__setitem__("radius", 1e4), "collision_spheres[0].radius", "<= 1000"),
])  # fmt: skip
def test_vehicle_files_must_be_physical(tmp_path, edit, key, words):
    p = _vehicle_file(tmp_path, edit)
    with pytest.raises(VehicleFileError) as info:
        load(p)
    assert info.value.key == key and words in str(info.value) and str(p) in str(info.value)


def test_thruster_directions_are_normalised_and_warned_about_beyond_one_percent(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        close = load(_vehicle_file(tmp_path, _thruster_direction([-0.7071, 0.7071, 0.0005]), "close.yaml"))
    np.testing.assert_allclose(np.linalg.norm(close.thrusters.directions, axis=1), 1.0, rtol=1e-12)
    with pytest.warns(UserWarning, match=r"thrusters\[0\].direction .* has length 1.5"):
        far = load(_vehicle_file(tmp_path, _thruster_direction([1.5, 0.0, 0.0]), "far.yaml"))
    np.testing.assert_allclose(far.thrusters.directions[0], [1.0, 0.0, 0.0])


# -- class 13: one failed run loses no others -----------------------------------------------------------


def test_a_failed_run_of_a_batch_loses_no_others():
    sc = get_scenario("forward", duration=2.0)
    runaway = sc.replace(external_forces=((1.0, (1e9, 0.0, 0.0, 0.0, 0.0, 0.0)),))

    def broken(k, measured):
        if k == 7:
            raise RuntimeError("sensor driver crashed")
        return measured

    cfg = MPPIConfig(samples=32, horizon=6, state_weights=sc.state_weights, dt=sc.control_period)
    alone = run_batch([sc], controllers="mppi", configs=cfg)[0]
    got = run_batch([sc, runaway, sc, sc], controllers=["mppi", "mppi", "mppi", "pid"], configs=cfg,
                    measurement_faults=[None, None, broken, None])  # fmt: skip
    ok, away, faulty, pid = got
    assert ok.error is None and pid.error is None and len(ok.commands) == len(pid.commands) == 20
    np.testing.assert_array_equal(ok.states, alone.states)  # the failures did not touch it
    assert "the model ran away" in away.error and "\n" not in away.error and len(away.commands) == 10
    assert np.isfinite(away.states).all() and "final_error" in away.metrics
    assert faulty.error == "measurement fault at step 7 raised RuntimeError: sensor driver crashed"
    assert len(faulty.commands) == 7
    assert json.loads(away.metrics_json())["error"] == away.error


def test_batch_sizing_counts_the_result_arrays_and_a_name_is_not_a_scenario():
    with pytest.raises(TypeError, match="got the string 'forward'"):
        run_batch("forward")
    long = get_scenario("forward", duration=20000.0)
    with pytest.raises(ValueError, match=r"result arrays \(4096 environments x 200000 steps\) needs .* GiB"):
        run_batch([long] * 4096, controllers="pid")
    short = fit_batch_size([Case(get_scenario("forward"), "pid")])
    assert fit_batch_size([Case(long, "pid")]) < short


def test_a_failed_ray_task_reports_the_reason_not_the_wrapper():
    class Cause(Exception):
        pass

    class Wrapper(Exception):  # what ray.exceptions.RayTaskError carries: the exception raised inside
        cause = Cause("the plant state is not finite (NaN or inf) at t = 1 s: the model ran away\nmore")

    assert task_error(Wrapper("ray::_run_task() (pid=1)\n  File ...")) == (
        "Cause: the plant state is not finite (NaN or inf) at t = 1 s: the model ran away")
    assert task_error(RuntimeError("The worker died unexpectedly")) == "RuntimeError: The worker died unexpectedly"


# -- class 15: the smaller ones -------------------------------------------------------------------------


def test_bluerov2_heavy_works_wherever_bluerov2_dash_heavy_does(tmp_path):
    p = tmp_path / "s.json"
    p.write_text(json.dumps({"name": "s", "waypoints": [[1.0, 0.0, -50.0]], "vehicle": "bluerov2_heavy"}))
    assert load_scenario(p).plant_vehicle().name == load("bluerov2-heavy").name
    assert get_scenario("forward", vehicle="bluerov2_heavy").plant_vehicle().name == load("bluerov2-heavy").name


@pytest.mark.parametrize("sig", ["SIGUSR1", "SIGUSR2", "SIGALRM"])
def test_more_signals_leave_no_temporary_file(tmp_path, sig):
    target = tmp_path / "r.json"
    with pytest.raises(files.Interrupted) as info:
        with files.handle_signals():
            with files.atomic_path(target) as temp:
                temp.write_text("partial")
                os.kill(os.getpid(), getattr(signal, sig))
                for _ in range(1000):  # the handler runs between bytecodes
                    pass
    assert info.value.exit_status == 128 + getattr(signal, sig)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_study_reports_its_failed_runs_in_the_table(tmp_path, monkeypatch, capsys):
    from scripts import SHORT, run_script

    layout = tmp_path / "runaway.json"  # a push no vehicle survives: the plant runs away at t = 0.5 s
    layout.write_text(json.dumps({"name": "runaway", "waypoints": [[5.0, 0.0, -50.0]],
                                  "external_forces": [[0.5, [1e9, 0, 0, 0, 0, 0]]]}))  # fmt: skip
    args = [*SHORT, "--seeds", "2", "--conditions", "noise", "--controllers", "pid", "--layout", str(layout),
            "--out", str(tmp_path / "out")]  # fmt: skip
    assert run_script("robustness.py", args, monkeypatch) == 0
    out = capsys.readouterr()
    row = next(line for line in out.out.splitlines() if line.startswith("| noise"))
    assert row.split("|")[3].strip() == "0/2" and row.split("|")[7].strip() == "2/2"  # success, failed runs
    assert out.err.count("failed: the plant state") == 2
    saved = json.loads((tmp_path / "out" / "robust_noise_pid_seed0.json").read_text())
    assert "the model ran away" in saved["error"]
