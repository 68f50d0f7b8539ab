"""The seams: no process-wide Warp changes, layered imports, the Controller protocol, obstacle shapes,
per-step model inputs without allocation."""

import ast
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from allocations import count_warp_arrays
import reference as ref
import warp as wp

import warp_mppi
from warp_mppi import rexrov2
from warp_mppi.control import PID, CascadePID, Controller, MPPIConfig, MPPIController, SamplingController
from warp_mppi.experiments import get_scenario, run
from warp_mppi.obstacles import Sphere, check_obstacles
from warp_mppi.record import Recorder
from warp_mppi.state import make_goal

PACKAGE = pathlib.Path(warp_mppi.__file__).parent
START = make_goal([0.0, 0.0, -50.0])
GOAL = make_goal([10.0, 0.0, -50.0])

# Each module may import only from modules of its own or an earlier layer (the package docstring).
LAYERS = [
    {"checks", "state", "frames", "vehicles", "files"},
    {"kernels"},
    {"devices", "model"},
    {"obstacles", "reference", "terrain", "structures"},
    {"sim"},
    {"control"},
    {"record"},
    {"experiments"},
    {"identify"},
    {"cli"},
    {"ros", "mavlink"},
]


def _layer(name: str) -> int:
    return next(i for i, names in enumerate(LAYERS) if name in names)


def _project_imports(path: pathlib.Path) -> set[str]:
    """Top-level subpackages/modules of warp_mppi that ``path`` imports."""
    rel = path.relative_to(PACKAGE).with_suffix("").parts
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module and node.module.startswith("warp_mppi."):
                found.add(node.module.split(".")[1])
            elif node.level > 0:
                base = rel[: len(rel) - node.level]
                target = list(base) + (node.module.split(".") if node.module else [])
                if target:
                    found.add(target[0])
                else:
                    found.update(a.name for a in node.names)
    return found


def test_imports_run_downward_only():
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE)
        if rel.parts[0] == "kernels" or rel.name == "__init__.py" and len(rel.parts) == 1:
            continue
        own = rel.parts[0].removesuffix(".py")
        for target in _project_imports(path):
            assert _layer(target) <= _layer(own), f"{rel} imports {target}, a higher layer"


def test_importing_the_project_leaves_warp_config_alone():
    modules = sorted(
        "warp_mppi." + ".".join(p.relative_to(PACKAGE).with_suffix("").parts).removesuffix(".__init__")
        for p in PACKAGE.rglob("*.py")
        if not {"ros", "mavlink"} & set(p.relative_to(PACKAGE).parts)
    )
    code = (
        "import importlib, warp as wp\n"
        "snap = lambda: {k: repr(v) for k, v in vars(wp.config).items() if not k.startswith('__')}\n"
        "before = snap()\n"
        f"for m in {modules!r}: importlib.import_module(m.removesuffix('.'))\n"
        "after = snap()\n"
        "changed = sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))\n"
        "print(changed)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_cli_called_from_code_leaves_warp_config_alone():
    code = (
        "import warp as wp\n"
        "from warp_mppi import cli\n"
        "before = wp.config.log_level\n"
        "assert cli.main(['list']) == 0\n"
        "print(wp.config.log_level == before)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "True"


def test_shipped_controllers_implement_the_protocol():
    limits = rexrov2().action_limits
    mppi = MPPIController(MPPIConfig(samples=64, horizon=5), rexrov2("controller"), GOAL)
    for ctl in (mppi, PID(GOAL, limits), CascadePID(GOAL, limits)):
        assert isinstance(ctl, Controller)
        assert np.shape(ctl.action_limits) == (6,)
    assert isinstance(mppi, SamplingController)
    assert not isinstance(PID(GOAL, limits), SamplingController)
    assert PID(GOAL, limits).info is None


class Hover:
    """A user's controller written against the protocol only: holds depth with a P term."""

    info = None

    def __init__(self):
        self.action_limits = np.array([100.0, 100.0, 800.0, 50.0, 50.0, 50.0])
        self.goal = GOAL
        self.calls = 0

    def set_goal(self, goal):
        self.goal = np.asarray(goal)

    def reset(self):
        self.calls = 0

    def command(self, state):
        self.calls += 1
        u = np.zeros(6)
        u[2] = 400.0 * (self.goal[2] - state[2])
        return np.clip(u, -self.action_limits, self.action_limits)


def test_user_controller_runs_and_records(tmp_path):
    import rerun as rr

    sc = get_scenario("up", duration=3.0)
    ctl = Hover()
    with Recorder(tmp_path / "hover.rrd", sc, rollouts=8) as rec:
        result = run(sc, ctl, recorder=rec, controller_name="hover")
    assert ctl.calls == 30
    assert result.metrics["commands_within_limits"]
    assert result.states[-1, 2] > sc.start[2] + 0.05  # it rose towards the goal 10 m up
    assert np.all(np.isnan(result.ess))  # no statistics from a controller without them
    entities = {c.entity_path for c in rr.chunk.RrdReader(str(tmp_path / "hover.rrd")).stream().to_chunks()}
    assert "/plots/wrench" in entities and "/world/rollouts" not in entities


def test_runner_rejects_what_is_not_a_controller():
    with pytest.raises(TypeError, match="Controller"):
        run(get_scenario("forward", duration=1.0), object())


def test_unknown_obstacle_shape_is_rejected_by_name():
    class Box:
        pass

    with pytest.raises(TypeError, match=r"obstacles\[1\].*Box"):
        check_obstacles([Sphere([0, 0, 0], 1.0), Box()])
    with pytest.raises(TypeError, match="sequence"):
        check_obstacles(Sphere([0, 0, 0], 1.0))


def test_per_step_inputs_are_range_checked():
    ctl = MPPIController(MPPIConfig(samples=16, horizon=3), rexrov2("controller"), GOAL)
    with pytest.raises(ValueError, match="current.*10 m/s"):
        ctl.set_current([11.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="disturbance"):
        ctl.set_disturbance([0.0, 0.0, 2e9, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="disturbance"):
        ctl.set_disturbance([np.nan] * 6)


def test_disturbance_and_current_reach_the_next_command_without_allocation(monkeypatch):
    vehicle = rexrov2("controller")
    ctl = MPPIController(MPPIConfig(samples=32, horizon=4, noise_std=0.2), vehicle, GOAL)
    d = np.array([120.0, -40.0, -900.0, 10.0, -20.0, 30.0])
    c = np.array([0.3, -0.1, 0.05])
    ctl.set_obstacles([Sphere([30.0, 0.0, -50.0], 1.0)])  # copied into the fixed-capacity buffer
    calls = count_warp_arrays(monkeypatch)
    ctl.set_disturbance(d)
    ctl.set_current(c)
    ctl.command(START)
    ctl.set_goal(make_goal([5.0, 1.0, -49.0]))
    ctl.command(START)
    assert calls == []
    monkeypatch.undo()
    np.testing.assert_allclose(ctl.disturbance, d)
    np.testing.assert_allclose(ctl.current, c)
    # the prediction model integrated with them: the noise-free plan against the float64 reference
    plan = ctl.plan
    want = [START]
    for u in np.clip(plan / ctl.action_limits, -1, 1) * ctl.action_limits:
        want.append(ref.step(vehicle, want[-1], u, 0.1, "rk2", current=c, disturbance=d))
    np.testing.assert_allclose(ctl.predict(START)[:, 7:], np.array(want)[:, 7:], atol=2e-4)
