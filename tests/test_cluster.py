"""A study as Ray tasks on a local Ray of 2 CPUs gives the tables and files of the local run (skipped
where Ray is not installed: pip install ".[cluster]")."""

import json

import pytest
from scripts import SHORT, run_script

ray = pytest.importorskip("ray")

ARGS = [*SHORT, "--seeds", "2", "--conditions", "thruster", "noise", "buoyancy"]


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, _node_ip_address="127.0.0.1")  # loopback
    yield
    ray.shutdown()


def _tables(out: str) -> list[str]:
    return [line for line in out.splitlines() if line.startswith("|")]


def _metrics(folder) -> dict:
    runs = {}
    for p in sorted(folder.glob("*.json")):
        data = json.loads(p.read_text())
        data["metrics"].pop("compute_ms")  # timing, not a result
        runs[p.name] = data
    return runs


def test_study_on_ray_gives_the_local_tables(local_ray, tmp_path, monkeypatch, capsys):
    assert run_script("robustness.py", [*ARGS, "--out", str(tmp_path / "local")], monkeypatch) == 0
    local = _tables(capsys.readouterr().out)
    # --batch 7: 18 runs in three tasks (two at a time on the two CPUs)
    assert run_script("robustness.py", [*ARGS, "--out", str(tmp_path / "ray"), "--ray", "auto", "--batch", "7"],
                      monkeypatch) == 0  # fmt: skip
    captured = capsys.readouterr()
    assert _tables(captured.out) == local and len(local) == 2 + 3 * 3
    assert "[batch 3/3]" in captured.err and "back from Ray" in captured.err
    assert (tmp_path / "ray" / "robustness_obstacles.md").read_text() == (tmp_path / "local" / "robustness_obstacles.md").read_text()
    local_runs, ray_runs = _metrics(tmp_path / "local"), _metrics(tmp_path / "ray")
    assert len(local_runs) == 18 and ray_runs == local_runs


def test_a_failed_ray_task_loses_no_other_task(local_ray):
    """A task that raises gives its cases a Result with the reason (the exception raised inside the
    task, not Ray's wrapper); the other tasks' results come back."""
    from warp_mppi.control import MPPIConfig
    from warp_mppi.experiments import Case, get_scenario
    from warp_mppi.experiments.cluster import run_on_ray

    sc = get_scenario("forward", duration=0.5)
    broken = MPPIConfig(samples=16, horizon=4, device="cuda:99", dt=sc.control_period)  # no such device on a worker
    cases = [Case(sc, "pid"), Case(sc, "mppi", broken), Case(sc, "cascade")]
    good, failed, cascade = run_on_ray("auto", cases, batch_size=1)
    assert good.error is None and cascade.error is None and len(good.commands) == len(cascade.commands) == 5
    assert failed.error.startswith("Ray task failed: ValueError: device 'cuda:99'") and "ray::" not in failed.error
    assert len(failed.commands) == 0 and failed.metrics == {}


def test_a_tuning_study_on_ray_finds_what_the_local_one_finds(local_ray):
    pytest.importorskip("optuna")
    from warp_mppi.experiments import tune

    options = dict(vehicle="bluerov2_heavy", samples=16, duration=1.0, seeds=1, generation=2, trials=2, held_out_seeds=())
    local, remote = tune(["forward", "obstacles"], **options), tune(["forward", "obstacles"], ray="auto", **options)
    assert remote.best_params == local.best_params and remote.best_value == local.best_value
