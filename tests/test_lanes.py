"""The CPU lanes rollout (kernels/rollout_lanes.py): same results as the scalar kernel, and vectorised."""

import dataclasses
import os
import platform
import re
import shutil
import subprocess

import numpy as np
import pytest
import warp as wp

from warp_mppi import rexrov2
from warp_mppi.control import MPPIBatch, MPPIConfig, MPPIController
from warp_mppi.kernels import dynamics, rollout_lanes
from warp_mppi.model import pack_vehicle
from warp_mppi.obstacles import Cylinder, Sphere
from warp_mppi.state import make_goal

START = make_goal([0.0, 0.0, -50.0])
FORWARD = make_goal([10.0, 0.0, -50.0])
# some of the samples hit them (none at the start), with the point body and with the vehicle's spheres
OBSTACLES = [Cylinder([3.2, -5.0, -50.0], [3.2, 5.0, -50.0], 0.4), Sphere([2.4, 0.0, -51.2], 0.3)]
HULL_OBSTACLES = [Cylinder([5.3, -5.0, -50.0], [5.3, 5.0, -50.0], 0.3), Sphere([2.0, 1.9, -50.0], 0.3)]
DISTURBANCE = [40.0, -25.0, -300.0, 5.0, -8.0, 12.0]


def coupled_vehicle():
    """The RexROV2 with an offset centre of gravity (non-diagonal M_RB) and coupled linear damping."""
    v = rexrov2("controller")
    d_lin = np.array(v.damping_linear)
    d_lin[0, 4] = d_lin[4, 0] = 0.1 * d_lin[0, 0]
    return dataclasses.replace(v, r_g=np.array([0.02, 0.0, 0.01]), damping_linear=d_lin)


def controller(cpu_rollout, obstacles=None, current=None, vehicle=None, disturbance=None, **kw):
    cfg = MPPIConfig(cpu_rollout=cpu_rollout, **kw)
    if obstacles is None:
        obstacles = OBSTACLES if cfg.collision_body == "point" else HULL_OBSTACLES
    ctl = MPPIController(cfg, vehicle or rexrov2("controller"), FORWARD, obstacles, current=current)
    if disturbance is not None:
        ctl.set_disturbance(disturbance)
    return ctl


def moving_start(step=0):
    x = START.copy()
    x[0] += 0.1 * step  # a new measurement per command: the disturbance estimate updates
    x[7:10] = [1.2, 0.1, -0.1]  # towards the obstacles: some samples collide
    return x


def assert_same(a, b, steps=3):
    for step in range(steps):
        np.testing.assert_array_equal(b.command(moving_start(step)), a.command(moving_start(step)))
        np.testing.assert_array_equal(b.noise, a.noise)
        np.testing.assert_array_equal(b.costs, a.costs)
        np.testing.assert_array_equal(b.disturbance, a.disturbance)
        np.testing.assert_array_equal(b.escape_costs, a.escape_costs)  # > 0 for the samples that collide (or overflow)
        if a.store_rollouts:
            np.testing.assert_array_equal(b.rollout_positions, a.rollout_positions)
        assert b.info == a.info


@pytest.mark.parametrize("integrator", ["euler", "rk2", "rk4"])
@pytest.mark.parametrize("current", [None, (0.2, -0.1, 0.05)])
@pytest.mark.parametrize("body", ["point", "vehicle"])
def test_lanes_match_scalar_bit_for_bit(integrator, current, body):
    """Noise, sampled positions, collisions, costs, estimates and commands equal to the scalar kernel's
    over three commands, with a disturbance, its estimate and the point or the vehicle's spheres;
    K = 999 leaves a partly filled group of lanes."""
    kw = dict(samples=999, threads=3, noise_std=0.3, integrator=integrator, store_rollouts=True, current=current,
              collision_body=body, vehicle_radius=0.2, estimate_disturbance=True, tail="hover",
              disturbance=DISTURBANCE)  # fmt: skip
    a, b = controller("scalar", **kw), controller("lanes", **kw)
    assert_same(a, b)
    assert 0 < a.info.collided < 999


def test_lanes_match_scalar_with_the_estimated_current():
    """adapt_damping: the current the estimator learns on the device is in every rollout (the lanes
    driver runs the kernels of both current flags); commands, costs and estimates equal the scalar's,
    with the braking terminal cost (on the corrected model) and the tilt term on too."""
    kw = dict(samples=999, threads=3, noise_std=0.3, collision_body="vehicle", vehicle_radius=0.2, adapt_damping=True,
              terminal_braking=True, tilt_weight=300.0)
    a, b = controller("scalar", **kw), controller("lanes", **kw)
    for step in range(4):
        x = moving_start(step)
        x[8] = 0.0  # still across: the sway innovation is taken for a current
        np.testing.assert_array_equal(b.command(x), a.command(x))
        np.testing.assert_array_equal(b.costs, a.costs)
        np.testing.assert_array_equal(b.current_estimate, a.current_estimate)
        np.testing.assert_array_equal(b.model_correction, a.model_correction)
    assert np.abs(a.current_estimate).max() > 0.0


@pytest.mark.filterwarnings("ignore:MPPI. no sampled trajectory")
def test_lanes_match_scalar_when_every_sample_collides():
    """The vehicle's spheres against OBSTACLES: every sample collides, the plan follows the escape
    costs (steps lost to the collision, overlap at the hit)."""
    kw = dict(samples=999, threads=3, noise_std=0.3, collision_body="vehicle", obstacles=OBSTACLES, store_rollouts=True)
    a, b = controller("scalar", **kw), controller("lanes", **kw)
    assert_same(a, b)
    assert a.info.collided == 999 and a.info.all_infeasible and a.info.eta > 0.0
    assert len(np.unique(a.escape_costs)) > 100  # samples rank by their escape costs


def test_lanes_match_scalar_for_a_coupled_model():
    """A non-diagonal mass matrix and coupled damping: the kernel for diagonal = damping_diagonal = 0."""
    vehicle = coupled_vehicle()
    packed = pack_vehicle(vehicle)
    assert packed.diagonal == 0 and packed.damping_diagonal == 0
    kw = dict(samples=333, threads=2, noise_std=0.3, vehicle=vehicle, current=(0.1, 0.2, 0.0), collision_body="vehicle")
    assert_same(controller("scalar", **kw), controller("lanes", **kw), steps=2)


@pytest.mark.parametrize("samples", [5, 16, 37])
def test_lanes_small_and_partial_groups(samples):
    a, b = controller("scalar", samples=samples, threads=2), controller("lanes", samples=samples, threads=2)
    assert_same(a, b, steps=2)


def test_lanes_thread_count_does_not_change_results():
    ctls = [controller("lanes", samples=999, threads=n) for n in (1, 2, 3)]
    for step in range(3):
        us = [c.command(moving_start(step)) for c in ctls]
        for u in us[1:]:
            np.testing.assert_array_equal(u, us[0])
    for c in ctls[1:]:
        np.testing.assert_array_equal(c.costs, ctls[0].costs)


def test_lanes_batch_matches_scalar_batch():
    """E = 3 environments with their own currents (one zero: both current branches in one launch),
    obstacles and disturbances; K = 40 puts a partly filled group at the end of each environment,
    and 5 threads split the 9 groups across environments."""
    goals = np.array([FORWARD, make_goal([0.0, 8.0, -46.0]), make_goal([-6.0, 2.0, -52.0])])
    obstacles = [HULL_OBSTACLES, [], [Sphere([0.3, 2.4, -50.0], 0.37)]]
    currents = np.array([[0.0, 0.0, 0.0], [0.3, -0.1, 0.0], [0.0, 0.2, 0.05]])
    kw = dict(samples=40, horizon=12, threads=5, noise_std=0.4, collision_body="vehicle", estimate_disturbance=True,
              store_rollouts=True)  # fmt: skip
    a, b = (MPPIBatch(MPPIConfig(cpu_rollout=r, **kw), rexrov2("controller"), goals, obstacles, current=currents,
                      seeds=[0, 7, 3]) for r in ("scalar", "lanes"))  # fmt: skip
    for batch in (a, b):
        batch.set_disturbance([DISTURBANCE], envs=[2])
    for step in range(3):
        x = np.array([moving_start(step)] * 3)
        np.testing.assert_array_equal(b.command(x), a.command(x))
        np.testing.assert_array_equal(b.costs, a.costs)
        np.testing.assert_array_equal(b.noise, a.noise)
        for env in range(3):
            np.testing.assert_array_equal(b.rollout_positions_of(slice(None), env), a.rollout_positions_of(slice(None), env))
        np.testing.assert_array_equal(b.escape_costs, a.escape_costs)
    assert a.info.collided[0] > 0 and a.info.collided[1] == 0


def test_bad_cpu_rollout_is_rejected():
    with pytest.raises(ValueError, match="cpu_rollout"):
        MPPIConfig(cpu_rollout="simd")


# -- vectorisation: the loop vectoriser gives up silently, these tests do not --------------------

X86 = platform.machine().lower() in ("x86_64", "amd64")
TOOLS = shutil.which("objdump") is not None and shutil.which("nm") is not None
PACKED = re.compile(r"\sv(add|sub|mul|div|sqrt|min|max|fn?m(add|sub)\d+)ps\s.*%[yz]mm")
SCALAR = re.compile(r"\sv(add|sub|mul|div|sqrt|min|max|fn?m(add|sub)\d+)ss\s")


def _kernel(method=dynamics.RK2, diagonal=1, damping_diagonal=1, has_current=0, flags="", follow=0):
    return rollout_lanes.make_kernel(int(method), diagonal, damping_diagonal, has_current, follow,
                                     lanes=rollout_lanes.LANES, extra_cpu_flags=flags)  # fmt: skip


def _compile(kernel, out_dir):
    os.makedirs(out_dir, exist_ok=True)
    wp.compile_aot_module(kernel.module, device="cpu", module_dir=str(out_dir))
    objects = [os.path.join(out_dir, f) for f in os.listdir(out_dir) if f.endswith(".o")]
    assert len(objects) == 1, os.listdir(out_dir)
    return objects[0]


def _packed_and_scalar(obj):
    asm = subprocess.run(["objdump", "-d", "--no-show-raw-insn", obj], capture_output=True, text=True, check=True).stdout
    lines = asm.splitlines()
    return sum(1 for ln in lines if PACKED.search(ln)), sum(1 for ln in lines if SCALAR.search(ln))


@pytest.mark.skipif(not (X86 and TOOLS), reason="needs x86-64 and binutils (objdump, nm)")
def test_lanes_object_is_packed_simd(tmp_path):
    """The compiled lanes module: the per-sample functions are inlined into the lane loops, packed
    (ymm/zmm) float arithmetic outnumbers scalar by far, and only the kernel's integrator is compiled.

    Measured on AVX-512 with 8-wide loops (packed, scalar instructions; diagonal model,
    has_current = 0): Euler (797, 117), RK2 (1077, 118), RK4 (1663, 119); with the current terms
    (has_current = 1) (896, 135), (1275, 136), (2059, 137); coupled model with current (1202, 135),
    (1887, 136), (3283, 137). The RK4 step left out of line by a second call site: 178 packed.
    """
    obj = _compile(_kernel(), tmp_path / "rk2")
    symbols = subprocess.run(["nm", "-C", "--defined-only", obj], capture_output=True, text=True, check=True).stdout
    functions = [ln.split(maxsplit=2)[2] for ln in symbols.splitlines() if ln.split()[1] in ("T", "t")]
    # Warp names a user function f as f_0 (1.19) or f_0_callable_<hash> (1.20)
    outlined = [f for f in functions if re.match(r"\w+_\d+(_callable_[0-9a-f]+)?\(", f)]
    assert any("rollout_lanes_kernel" in f for f in functions) and not outlined, f"left out of line: {outlined}"
    packed, scalar = _packed_and_scalar(obj)
    assert packed >= 3 * scalar and packed >= 400, (packed, scalar)
    euler = _packed_and_scalar(_compile(_kernel(dynamics.EULER), tmp_path / "euler"))[0]
    rk4 = _packed_and_scalar(_compile(_kernel(dynamics.RK4), tmp_path / "rk4"))[0]
    assert euler < packed < rk4, (euler, packed, rk4)


def test_lanes_module_is_built_at_o2():
    """At -O3 the lanes kernel compiled to much the same vector code (the tests above pass) but ran at
    the scalar kernel's speed (measured on the old single-environment driver: 11.8 ms against 2.9 ms
    at -O2, K = 2000, T = 25)."""
    assert rollout_lanes.MODULE_OPTIONS["optimization_level"] == 2


@pytest.mark.parametrize("method, diagonal, has_current, follow",
                         [(dynamics.RK2, 1, 0, 0), (dynamics.RK4, 1, 1, 0), (dynamics.RK2, 0, 1, 0), (dynamics.RK2, 1, 1, 1)])
def test_lanes_loops_are_vectorised(tmp_path, capfd, method, diagonal, has_current, follow):
    """LLVM's remarks (-Rpass=loop-vectorize, -Rpass-missed=loop-vectorize) name the loops it did and did
    not vectorise: the step (noise, action, integration, cost), sphere-centre and collision lane loops
    (obstacles, seafloor, distance grids) must be among the first and not among the second: for the
    default kernel, the largest (RK4 with the current terms), the coupled model with a current, and
    the altitude rule (the seafloor under every sample in the step's loop)."""
    flags = "-Rpass=loop-vectorize -Rpass-missed=loop-vectorize"
    kernel = _kernel(method, diagonal, diagonal, has_current, flags, follow)
    capfd.readouterr()
    _compile(kernel, tmp_path)
    remarks = capfd.readouterr().err
    vectorised = {int(m.group(1)) for m in re.finditer(r"\.cpp:(\d+):\d+: remark: vectorized loop", remarks)}
    missed = {int(m.group(1)) for m in re.finditer(r"\.cpp:(\d+):\d+: remark: loop not vectorized", remarks)}
    assert vectorised, remarks[-2000:]
    cpp = next(f for f in os.listdir(tmp_path) if f.endswith(".cpp"))
    lines = open(os.path.join(tmp_path, cpp)).read().splitlines()
    kernel_start = next(i for i, ln in enumerate(lines) if "def rollout_lanes_kernel(" in ln)

    def loops_of(call):  # 1-based line spans of the innermost Warp loops holding a call in the kernel
        spans = []
        for at in (i for i in range(kernel_start, len(lines)) if f"{call}(" in lines[i] and "//" in lines[i]):
            label = next(i for i in range(at, kernel_start, -1) if re.match(r"\s*start_for_\d+:;", lines[i]))
            name = lines[label].strip()[:-2]
            end = next(i for i in range(at, len(lines)) if f"goto {name};" in lines[i])
            spans.append((label + 1, end + 1))
        return sorted(set(spans))

    calls = [("sample_step", 1), ("sphere_center", 1), ("obstacle_distance", 1), ("seafloor_distance", 1),
             ("grid_distance", 1)] + ([("altitude_cost", 1)] if follow else [])  # fmt: skip
    for call, count in calls:
        spans = loops_of(call)
        assert len(spans) == count, (call, spans)
        for lo, hi in spans:
            # every version of the loop (-O3 unswitches into several) is vectorised
            assert any(lo <= n <= hi for n in vectorised), f"a lane loop calling {call} was not vectorised"
            assert not any(lo <= n <= hi for n in missed), f"a version of the lane loop calling {call} was not vectorised"
