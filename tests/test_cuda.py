"""CUDA paths (skipped without a CUDA device): model, simulator and controller against the float64
reference and against their own invariants; graph replay; steady-state memory; batches against single
controllers and runs."""

import numpy as np
import pytest
import reference as ref
import warp as wp

from warp_mppi import model, rexrov2
from warp_mppi.control import MPPIBatch, MPPIConfig, MPPIController
from warp_mppi.experiments import get_scenario, make_controller, run, run_batch
from warp_mppi.state import make_goal
from warp_mppi.obstacles import Sphere
from warp_mppi.sim import Simulator

wp.init()
pytestmark = pytest.mark.skipif(wp.get_cuda_device_count() == 0, reason="needs a CUDA device")
CUDA = "cuda:0"
START = make_goal([0.0, 0.0, -50.0])
GOAL = make_goal([10.0, 0.0, -50.0])


def test_cuda_derivative_matches_reference():
    rng = np.random.default_rng(0)
    for variant in ("plant", "controller"):
        v = rexrov2(variant, "stock")
        x, u = ref.random_states(rng, 500), ref.random_wrenches(rng, 500)
        got = model.derivative(v, x, u, device=CUDA)
        want = np.array([ref.derivative(v, a, b) for a, b in zip(x, u)])
        np.testing.assert_allclose(got[:, 7:], want[:, 7:], rtol=1e-4, atol=1e-5)


def test_cuda_simulator_matches_reference_rk4():
    v = rexrov2("plant", "stock")
    x = START.copy()
    x[7:] = [0.5, -0.2, 0.1, 0.05, -0.1, 0.2]
    u = np.array([800.0, -300, 200, 50, -80, 120])
    sim = Simulator(v, n_envs=3, thrusters=False, device=CUDA)
    sim.reset(x)
    sim.step(u, 0.5)
    y = x
    for _ in range(50):
        y = ref.step(v, y, u, 0.01, "rk4")
    np.testing.assert_allclose(sim.states, np.tile(y, (3, 1)), atol=5e-5)


def test_cuda_graph_equals_eager_launches():
    cfg = MPPIConfig(samples=2048, device=CUDA)
    graph = MPPIController(cfg, rexrov2("controller"), GOAL)
    eager = MPPIController(cfg.replace(cuda_graph=False), rexrov2("controller"), GOAL)
    for _ in range(5):
        np.testing.assert_array_equal(graph.command(START), eager.command(START))
    for ctl in (graph, eager):  # per-step model inputs reach the captured graph without a new capture
        ctl.set_disturbance([0.0, 0.0, -900.0, 0.0, 0.0, 0.0])
        ctl.set_current([0.3, 0.0, 0.0])
    for _ in range(3):
        np.testing.assert_array_equal(graph.command(START), eager.command(START))
    np.testing.assert_array_equal(graph.costs, eager.costs)
    for step in range(4):  # measurements that move: the disturbance observer updates inside the graph
        x = START.copy()
        x[0], x[7] = 0.05 * step, 0.1 * step
        np.testing.assert_array_equal(graph.command(x), eager.command(x))
    np.testing.assert_array_equal(graph.disturbance, eager.disturbance)
    assert not np.allclose(graph.disturbance, [0.0, 0.0, -900.0, 0.0, 0.0, 0.0])
    plain = MPPIController(cfg, rexrov2("controller"), GOAL)
    for _ in range(8):
        plain.command(START)
    assert not np.allclose(plain.costs, graph.costs)


def test_cuda_controller_graph_replay_is_reproducible():
    ctl = MPPIController(MPPIConfig(samples=2048, device=CUDA), rexrov2("controller"), GOAL)
    first = [ctl.command(START) for _ in range(6)]
    ctl.reset()
    again = [ctl.command(START) for _ in range(6)]
    np.testing.assert_allclose(first, again, rtol=1e-5, atol=1e-3)
    lim = ctl.action_limits
    assert np.all(np.isfinite(first)) and np.all(np.abs(first) <= lim)
    w = ctl.weights
    assert w.sum() == pytest.approx(1.0, rel=1e-4) and ctl.info.ess == pytest.approx(1 / np.sum(w**2), rel=1e-3)


def test_cuda_weights_and_update_match_numpy():
    """Softmin weights of the normalised costs and the plan update, then the shift with a zero tail
    (no smoothing, so that the update can be checked by hand)."""
    cfg = MPPIConfig(samples=3000, horizon=12, device=CUDA, temperature=0.06, smoothing=None, tail="zeros")
    ctl = MPPIController(cfg, rexrov2("controller"), GOAL)
    ctl.command(START)
    plan_before = ctl.plan / ctl.action_limits
    ctl.command(START)
    c, w, eps = ctl.costs, ctl.weights, ctl.noise
    s = (c - c.min()) / (c.max() - c.min())
    want = np.exp(-s / 0.06)
    np.testing.assert_allclose(w, want / want.sum(), rtol=2e-3, atol=1e-9)
    updated = plan_before + np.einsum("k,ktj->tj", w, eps)
    shifted = np.clip(np.vstack([updated[1:], np.zeros((1, 6))]), -1, 1)
    np.testing.assert_allclose(ctl.plan / ctl.action_limits, shifted, atol=1e-5)


def test_cuda_all_colliding_is_reported():
    ctl = MPPIController(MPPIConfig(samples=512, device=CUDA), rexrov2("controller"), GOAL, [Sphere(START[:3], 5.0)])
    with pytest.warns(RuntimeWarning):
        u = ctl.command(START)
    assert ctl.info.all_infeasible and np.all(np.isfinite(u)) and np.all(np.abs(u) <= ctl.action_limits)
    assert ctl.weights.sum() == pytest.approx(1.0, rel=1e-4)  # steered by the escape costs


def test_cuda_closed_loop_forward():
    ctl = MPPIController(MPPIConfig(device=CUDA), rexrov2("controller"), GOAL)
    sim = Simulator(rexrov2("plant"), device=CUDA)
    sim.reset(START)
    x = START
    for _ in range(400):
        x = sim.step(ctl.command(x), 0.1)[0]
    assert np.linalg.norm(x[:3] - GOAL[:3]) < 0.2


def test_cuda_no_allocation_in_steady_state():
    dev = wp.get_device(CUDA)
    if not wp.is_mempool_supported(dev):
        pytest.skip("the device has no stream-ordered memory pool to measure")
    wp.set_mempool_enabled(dev, True)
    ctl = MPPIController(MPPIConfig(samples=4096, device=CUDA), rexrov2("controller"), GOAL)
    ctl.command(START)
    wp.synchronize_device(dev)
    before = wp.get_mempool_used_mem_current(dev)
    for i in range(200):
        ctl.set_disturbance([0.0, 0.0, float(i), 0.0, 0.0, 0.0])
        ctl.set_current([0.01 * i, 0.0, 0.0])
        ctl.set_goal(make_goal([10.0, 0.01 * i, -50.0]))
        ctl.command(START)
    ctl.set_path(get_scenario("survey").path)  # a path: its buffers exist already
    for _ in range(50):
        ctl.command(START)
    wp.synchronize_device(dev)
    assert wp.get_mempool_used_mem_current(dev) == before


def test_cuda_path_and_trajectory_match_the_cpu_and_replay_in_the_graph():
    """The reference kernel inside the captured graph: a path and a trajectory set after the capture give
    the CPU's references and progress (float32 rounding) and the graph equals eager launches."""
    survey, helix = get_scenario("survey"), get_scenario("helix")
    cfg = MPPIConfig(samples=512, device=CUDA, state_weights=survey.state_weights)
    graph, eager = (MPPIController(c, rexrov2("controller"), GOAL) for c in (cfg, cfg.replace(cuda_graph=False)))
    cpu = MPPIController(cfg.replace(device="cpu"), rexrov2("controller"), GOAL)
    for mission in (survey.path, helix.trajectory):
        for ctl in (graph, eager, cpu):
            ctl.set_path(mission) if mission is survey.path else ctl.set_trajectory(mission)
        for k in range(6):
            x = make_goal(survey.path.point_at(0.3 * k) + [0.0, 0.1, 0.0])
            np.testing.assert_array_equal(graph.command(x), eager.command(x))
            cpu.command(x)
            np.testing.assert_allclose(graph.reference_states, cpu.reference_states, atol=2e-5)
            assert graph.reference_progress == pytest.approx(cpu.reference_progress, abs=1e-4)


def test_cuda_closed_loop_survey_leg():
    sc = get_scenario("survey", duration=30.0)
    ctl = make_controller("mppi", sc, config=MPPIConfig(device=CUDA, state_weights=sc.state_weights))
    m = run(sc, ctl, device=CUDA).metrics
    assert m["cross_track_rms_error"] < 0.1 and m["along_track_speed_mean"] == pytest.approx(0.5, rel=0.05)


# -- batches ---------------------------------------------------------------------------------------


def _batch_inputs():
    goals = np.array([GOAL, make_goal([0.0, 8.0, -46.0]), make_goal([-6.0, 2.0, -52.0])])
    obstacles = [[Sphere([2.1, 0.3, -50.0], 0.4)], [], [Sphere([-2.1, 0.0, -50.0], 0.5)]]
    per_env = dict(seeds=[0, 7, 3], temperature=[0.06, 0.2, 0.06], noise_std=[0.25, 0.1, 0.4],
                   smoothing=[None, (5, 2), None])  # fmt: skip
    return goals, obstacles, per_env


def test_cuda_batch_equals_single_controllers():
    """Each environment of a CUDA batch (one graph) against its own single CUDA controller."""
    goals, obstacles, per_env = _batch_inputs()
    cfg = MPPIConfig(samples=2048, horizon=12, device=CUDA, estimate_disturbance=True, tail="hover")
    batch = MPPIBatch(cfg, rexrov2("controller"), goals, obstacles, **per_env)
    singles = [
        MPPIController(cfg.replace(seed=s, temperature=t, noise_std=n, smoothing=sm), rexrov2("controller"), g, o)
        for s, t, n, sm, g, o in zip(per_env["seeds"], per_env["temperature"], per_env["noise_std"],
                                     per_env["smoothing"], goals, obstacles)
    ]  # fmt: skip
    x = np.tile(START, (3, 1))
    for step in range(5):
        x[:, 7] = 0.1 * step
        u = batch.command(x)
        for e, ctl in enumerate(singles):
            # the same per-environment arithmetic and block reductions: equal up to float32 rounding
            np.testing.assert_allclose(u[e], ctl.command(x[e]), rtol=1e-5, atol=1e-3)
            np.testing.assert_allclose(batch.costs[e], ctl.costs, rtol=1e-5)
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= batch.action_limits)


def test_cuda_batch_no_allocation_in_steady_state():
    dev = wp.get_device(CUDA)
    if not wp.is_mempool_supported(dev):
        pytest.skip("the device has no stream-ordered memory pool to measure")
    wp.set_mempool_enabled(dev, True)
    goals, obstacles, per_env = _batch_inputs()
    batch = MPPIBatch(MPPIConfig(samples=4096, device=CUDA), rexrov2("controller"), goals, obstacles, **per_env)
    x = np.tile(START, (3, 1))
    batch.command(x)
    wp.synchronize_device(dev)
    before = wp.get_mempool_used_mem_current(dev)
    for i in range(100):
        batch.set_goal(goals[::-1])
        batch.set_current(np.full((3, 3), 0.01 * i))
        batch.set_disturbance([[0.0, 0.0, float(i), 0.0, 0.0, 0.0]], envs=[1])
        batch.command(x)
    wp.synchronize_device(dev)
    assert wp.get_mempool_used_mem_current(dev) == before


def test_cuda_run_batch_matches_runs_alone():
    """Closed-loop runs on CUDA (controller and plants) in one batch against the same runs alone."""
    scenarios = [get_scenario("obstacles", duration=3.0), get_scenario("forward", duration=2.0, buoyancy="negative"),
                 get_scenario("forward", duration=2.0)]  # fmt: skip
    configs = [MPPIConfig(samples=1024, device=CUDA, seed=s, state_weights=sc.state_weights)
               for s, sc in zip((1, 2), scenarios)] + [None]  # fmt: skip
    names = ["mppi", "mppi", "pid"]
    batch = run_batch(scenarios, controllers=names, configs=configs, device=CUDA)
    for sc, name, cfg, got in zip(scenarios, names, configs, batch):
        alone = run(sc, make_controller(name, sc, config=cfg), controller_name=name, device=CUDA)
        np.testing.assert_allclose(got.states, alone.states, atol=1e-4)
        assert got.metrics["collisions"] == alone.metrics["collisions"]


def test_cuda_seafloor_altitude_and_mesh_grid_match_the_cpu():
    """The world on CUDA (kernels/terrain.py in the scalar kernel): a seabed, the altitude rule and the
    harbour's two baked mesh grids, some samples colliding with the piles or the deck, give the CPU
    lanes' costs and collisions at the first command (float32 rounding and CUDA's fast math apart);
    then the captured graph replays with finite commands within the limits."""
    sc = get_scenario("harbour")
    cfg = MPPIConfig(samples=1024, state_weights=sc.state_weights)
    x = sc.start.copy()
    x[:3] = [11.0, 0.0, -51.0]  # under the deck, between the piles
    x[7:10] = [0.4, 0.3, -0.2]
    gpu, cpu = (MPPIController(cfg.replace(device=d), rexrov2("controller"), sc.waypoints[0], sc.obstacles,
                               seafloor=sc.seafloor, altitude=4.0) for d in (CUDA, "cpu"))  # fmt: skip
    gpu.command(x)
    cpu.command(x)
    a, b = gpu.costs, cpu.costs
    assert 0 < np.sum(~np.isfinite(b)) < len(b)
    assert np.mean(np.isfinite(a) == np.isfinite(b)) > 0.99
    both = np.isfinite(a) & np.isfinite(b)
    np.testing.assert_allclose(a[both], b[both], rtol=1e-3)
    for _ in range(3):
        u = gpu.command(x)
        assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= gpu.action_limits)


def test_cuda_braking_terminal_cost_and_tilt_match_the_cpu():
    """terminal_braking and tilt_weight (kernels/costs.py) with the damping correction on CUDA: the
    first command's costs are the CPU lanes' (float32 rounding and fast math apart); the graph then
    replays with finite commands within the limits."""
    cfg = MPPIConfig(samples=1024, adapt_damping=True, terminal_braking=True, tilt_weight=300.0)
    goal = make_goal([4.0, 1.0, -50.0], (0.0, 0.0, np.sin(0.6), np.cos(0.6)))
    x = make_goal([0.0, 0.0, -50.0], (np.sin(0.1), 0.0, 0.0, np.cos(0.1)))
    x[7:13] = [1.2, -0.4, 0.3, 0.05, -0.1, 0.2]
    gpu, cpu = (MPPIController(cfg.replace(device=d), rexrov2("controller"), goal) for d in (CUDA, "cpu"))
    gpu.command(x)
    cpu.command(x)
    np.testing.assert_allclose(gpu.costs, cpu.costs, rtol=1e-3)
    for _ in range(3):
        u = gpu.command(x)
        assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= gpu.action_limits)


def test_cuda_ess_temperature_holds_its_target_inside_the_graph():
    v = rexrov2("controller")
    for target in (0.05, 0.3):
        cfg = MPPIConfig(samples=4096, temperature_mode="ess", target_ess=target, device=CUDA)
        graph = MPPIController(cfg, v, GOAL, [Sphere((4.0, 0.5, -50.0), 1.0)])
        eager = MPPIController(cfg.replace(cuda_graph=False), v, GOAL, [Sphere((4.0, 0.5, -50.0), 1.0)])
        for _ in range(4):
            np.testing.assert_array_equal(graph.command(START), eager.command(START))
            assert abs(graph.info.ess / (target * 4096) - 1.0) < 0.01
        assert graph.applied_temperature == eager.applied_temperature


def test_cuda_coloured_noise_is_the_low_pass_of_the_white_draws():
    a = np.array([0.0, 0.5, 0.9, 0.3, 0.95, 0.7])
    white = MPPIController(MPPIConfig(samples=512, device=CUDA), rexrov2("controller"), GOAL)
    coloured = MPPIController(MPPIConfig(samples=512, device=CUDA, noise_correlation=tuple(a)), rexrov2("controller"), GOAL)
    white.command(START)
    coloured.command(START)
    w, got = white.noise, coloured.noise
    want = np.empty_like(w)
    want[:, 0] = w[:, 0]
    for t in range(1, w.shape[1]):
        want[:, t] = a * want[:, t - 1] + np.sqrt(1.0 - a**2) * w[:, t]
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


def test_cuda_tune_runs_generations_on_the_device(tmp_path):
    """warp-mppi tune's path on CUDA (the H100 study's shape, tiny): two generations of batched trials with
    per-environment temperature, noise, weights, smoothing and noise correlation, and the held-out check."""
    pytest.importorskip("optuna")
    from warp_mppi.experiments import tune

    result = tune(["forward", "obstacles", "survey"], vehicle="bluerov2_heavy", samples=256, duration=2.0, seeds=2,
                  generation=8, trials=16, held_out_seeds=(1000,), device=CUDA, out=tmp_path)  # fmt: skip
    assert result.trials == 16 and np.isfinite(result.best_value)
    assert np.all(np.isfinite(result.held_out["best"])) and np.all(np.isfinite(result.held_out["default"]))
    assert MPPIConfig.from_file(tmp_path / "best.yaml").samples == MPPIConfig().samples


# -- the thruster action space ---------------------------------------------------------------------------


def test_cuda_thruster_space_matches_the_cpu_and_takes_health_in_the_graph():
    """The BlueROV2 Heavy's 8 thrusters (two six-vector slots) on CUDA: the same noise and costs as the
    CPU lanes kernel (fast math: to 1e-3), a told health reaching the captured graph (no new capture),
    and the thrust command within each thruster's limits."""
    from warp_mppi import load

    v = load("bluerov2-heavy", variant="controller")
    goal = make_goal([1.0, 0.3, -50.0])
    x = START.copy()
    x[7] = 0.1
    cfg = MPPIConfig(samples=1024, horizon=15, action_space="thrusters")
    gpu, cpu = MPPIController(cfg.replace(device=CUDA), v, goal), MPPIController(cfg, v, goal)
    for ctl in (gpu, cpu):
        ctl.command(x)
    np.testing.assert_allclose(gpu.noise, cpu.noise, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(gpu.costs, cpu.costs, rtol=1e-3)
    before = gpu.costs.copy()
    health = np.ones(8)
    health[[1, 6]] = 0.0
    for ctl in (gpu, cpu):
        ctl.set_thruster_health(health)
        ctl.command(x)
    np.testing.assert_allclose(gpu.costs, cpu.costs, rtol=1e-3)
    assert not np.allclose(gpu.costs, before, rtol=1e-3)
    f = gpu.thruster_command
    assert np.all(f <= v.thrusters.max_thrust) and np.all(f >= v.thrusters.min_thrust)
    np.testing.assert_array_equal(gpu.thruster_health, health)


def test_cuda_underactuated_attitude_weights_reach_the_graph():
    """RexROV2, thruster 4 told lost (underactuated: the attitude weights scale down): the CUDA
    graph's costs follow the CPU lanes kernel's, and differ from those of the healthy weights."""
    from warp_mppi import load

    v = load("rexrov2", variant="controller")
    goal = make_goal([1.0, 0.3, -50.0])
    x = START.copy()
    x[7] = 0.1
    cfg = MPPIConfig(samples=1024, horizon=15, action_space="thrusters")
    health = np.ones(6)
    health[4] = 0.0
    costs = {}
    for scale in (0.1, 1.0):
        c = cfg.replace(underactuated_attitude_scale=scale)
        gpu, cpu = MPPIController(c.replace(device=CUDA), v, goal), MPPIController(c, v, goal)
        for ctl in (gpu, cpu):
            ctl.command(x)  # captures the graph with the healthy weights
            ctl.set_thruster_health(health)
            ctl.command(x)
        np.testing.assert_allclose(gpu.costs, cpu.costs, rtol=1e-3)
        costs[scale] = gpu.costs
    assert not np.allclose(costs[0.1], costs[1.0], rtol=1e-3)


def test_cuda_thruster_space_run_batch_matches_runs_alone():
    sc = get_scenario("forward", vehicle="bluerov2-heavy", duration=3.0, thruster_faults=((1.0, 2, 0.0),))
    cfg = MPPIConfig(samples=512, horizon=15, action_space="thrusters", estimate_thruster_health=True, device=CUDA)
    alone = run(sc, make_controller("mppi", sc, config=cfg), device=CUDA)
    both = run_batch([sc, sc], configs=cfg, device=CUDA)
    for r in both:
        np.testing.assert_allclose(r.states, alone.states, atol=1e-4)
