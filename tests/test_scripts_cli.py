"""Scenario scripts in shortened form, the Rerun recording read back, and the CLI."""

import sys

import numpy as np
import pytest
from scripts import SHORT, run_script

from warp_mppi import cli
from warp_mppi.control import MPPIConfig
from warp_mppi.record import Recorder
from warp_mppi.experiments import get_scenario, make_controller, run


@pytest.mark.parametrize(
    "script, extra, rows",
    [
        ("paper_tasks.py", ["--tasks", "forward", "down"], 6),
        ("buoyancy.py", [], 9),
        ("obstacles.py", ["--buoyancies", "neutral", "negative"], 4),
        ("sweeps.py", ["--sweep", "smoothing", "samples", "--values", "32", "64"], None),
        ("timing.py", ["--samples-list", "32", "64", "--horizons", "5"], 2),
        ("missions.py", ["--tasks", "survey", "helix", "--controllers", "mppi", "pid"], 4),
        ("robustness.py", ["--layout", "survey", "--seeds", "1", "--conditions", "current", "noise",
                           "--controllers", "mppi"], 2),
    ],
)
def test_scripts_run_short(script, extra, rows, tmp_path, monkeypatch, capsys):
    if script == "sweeps.py":
        extra = ["--sweep", "samples", "--values", "32", "64", "--scenario", "survey"]
        rows = 2
    code = run_script(script, [*SHORT, "--out", str(tmp_path), *extra], monkeypatch)
    out = capsys.readouterr().out
    assert code == 0
    table = [line for line in out.splitlines() if line.startswith("| ") and "---" not in line]
    assert len(table) == rows + 1  # header + rows
    assert len(list(tmp_path.glob("*.json"))) == rows
    assert len(list(tmp_path.glob("*.md"))) == 1
    # a second run into the same folder refuses to overwrite
    assert run_script(script, [*SHORT, "--out", str(tmp_path), *extra], monkeypatch) == 2
    assert "exists" in capsys.readouterr().err


def test_script_records_one_file_per_case(tmp_path, monkeypatch):
    assert run_script("paper_tasks.py", [*SHORT, "--tasks", "up", "--controllers", "pid", "--record", str(tmp_path)],
                      monkeypatch) == 0  # fmt: skip
    assert [p.name for p in tmp_path.glob("*.rrd")] == ["up_neutral_pid.rrd"]


def test_script_bad_values_exit_2(monkeypatch, capsys):
    assert run_script("buoyancy.py", [*SHORT, "--buoyancies", "floaty"], monkeypatch) == 2
    assert "buoyancy" in capsys.readouterr().err


# -- recording -------------------------------------------------------------------------------------


def read_entities(path):
    import rerun.chunk as rc

    reader = rc.RrdReader(str(path))
    chunks = list(reader.stream().to_chunks())
    return reader, chunks


def column_rows(chunks, entity, column):
    rows = []
    for ch in chunks:
        if ch.entity_path != entity or ch.is_static:
            continue
        rb = ch.to_record_batch()
        steps = rb.column(rb.schema.names.index("step")).to_pylist()
        values = rb.column(rb.schema.names.index(column)).to_pylist()
        rows += list(zip(steps, values))
    return [v for _, v in sorted(rows, key=lambda r: r[0])]


def test_recording_reads_back(tmp_path):
    sc = get_scenario("obstacles", duration=2.0)
    cfg = MPPIConfig(samples=128, horizon=10, state_weights=sc.state_weights, store_rollouts=True)
    ctl = make_controller("mppi", sc, config=cfg)
    path = tmp_path / "run.rrd"
    with Recorder(path, sc, rollouts=16) as rec:
        result = run(sc, ctl, recorder=rec)
    reader, chunks = read_entities(path)
    entities = {ch.entity_path for ch in chunks}
    for e in ["/world/obstacles/0", "/world/obstacles/1", "/world/goals", "/world/vehicle", "/world/vehicle/hull",
              "/world/path", "/world/plan", "/world/rollouts", "/plots/error/position", "/plots/error/angle",
              "/plots/wrench", "/plots/thrust", "/plots/cost", "/plots/ess", "/plots/compute_ms"]:  # fmt: skip
        assert e in entities, e
    translations = column_rows(chunks, "/world/vehicle", "Transform3D:translation")
    assert len(translations) == len(result.states) == 21
    np.testing.assert_allclose(np.array(translations).reshape(-1, 3), result.states[:, :3], atol=1e-5)
    strips = column_rows(chunks, "/world/rollouts", "LineStrips3D:strips")
    assert len(strips) == 20 and len(strips[0]) == 16
    assert any(b.kind == "blueprint" for b in reader.blueprints())


def test_recording_refuses_to_overwrite(tmp_path):
    path = tmp_path / "a.rrd"
    path.write_bytes(b"mine")
    with pytest.raises(FileExistsError, match="force"):
        Recorder(path, get_scenario("forward"))
    assert path.read_bytes() == b"mine"


def test_interrupted_run_leaves_valid_recording(tmp_path):
    sc = get_scenario("forward", duration=5.0)
    path = tmp_path / "cut.rrd"

    def interrupt(step, total):
        if step == 7:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        with Recorder(path, sc) as rec:
            run(sc, make_controller("pid", sc), recorder=rec, progress=interrupt)
    _, chunks = read_entities(path)
    assert len(column_rows(chunks, "/world/vehicle", "Transform3D:translation")) == 8


# -- CLI -------------------------------------------------------------------------------------------


def test_cli_list(capsys):
    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    assert "obstacles-over-under" in out and "forward" in out


def test_cli_run_json_and_record(tmp_path, capsys):
    js, rrd = tmp_path / "m.json", tmp_path / "r.rrd"
    args = ["run", "forward", "--controller", "cascade", "--duration", "1", "--json", str(js), "--record", str(rrd)]
    assert cli.main(args) == 0
    assert "final error" in capsys.readouterr().out
    assert js.exists() and rrd.exists()
    assert cli.main(args) == 2
    assert "exists" in capsys.readouterr().err
    assert cli.main([*args, "--force"]) == 0


@pytest.mark.parametrize(
    "args, word",
    [
        (["run", "sideways"], "scenario"),
        (["run", "forward", "--controller", "lqr"], "controller"),
        (["run", "forward", "--buoyancy", "heavy"], "buoyancy"),
        (["run", "forward", "--samples", "0"], "samples"),
        (["run", "forward", "--horizon", "-3"], "horizon"),
        (["run", "forward", "--duration", "-1"], "duration"),
        (["run", "forward", "--seed", "x"], "seed"),
        (["run", "forward", "--json", "/proc/m.json"], "cannot be written"),
        (["run", "forward", "--json", "nope/m.json"], "does not exist"),
        (["run", "forward", "--record", "nope/r.rrd"], "does not exist"),
        (["run", "forward", "--record", "out.txt"], ".rrd"),
        (["fly"], "invalid choice"),
    ],
)
def test_cli_bad_input_exit_2(args, word, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and word in err


@pytest.mark.parametrize(
    "args, word",
    [
        (["--out", "/proc/warp-mppi-out"], "cannot be"),
        (["--duration", "-2"], "duration"),
        (["--task", "sideways"], "scenario"),
    ],
)
def test_script_bad_input_exit_2_without_traceback(args, word, monkeypatch, capsys):
    assert run_script("buoyancy.py", [*SHORT, *args], monkeypatch) == 2
    err = capsys.readouterr().err
    assert word in err and "Traceback" not in err


def test_no_rerun_without_recording():
    import subprocess

    code = (
        "import sys\n"
        "from warp_mppi import cli\n"
        "assert cli.main(['run', 'forward', '--controller', 'pid', '--duration', '1']) == 0\n"
        "print('rerun' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "False"
