"""Learning how the real vehicle moves: defaults that fit the controller's vehicle, and the online
model correction (velocity-dependent damping plus a constant wrench)."""

import dataclasses

import numpy as np
import pytest
import warp as wp
from warp_mppi import load
from warp_mppi.control import MPPIBatch, MPPIConfig, MPPIController
from warp_mppi.control.mppi import PAPER_STATE_WEIGHTS
from warp_mppi.sim import Simulator
from warp_mppi.state import make_state

GOAL = make_state([2.0, 0.0, -50.0])

# -- defaults that fit the vehicle -------------------------------------------------------------------


def test_default_weights_resolve_for_the_vehicle():
    assert MPPIConfig().state_weights is None and MPPIConfig().terminal_weights is None
    assert MPPIConfig.paper().state_weights == PAPER_STATE_WEIGHTS
    small = load("bluerov2-heavy", variant="controller")
    s = small.hull.size[0] / 2.6  # the RexROV2's hull length: its weights are the paper's
    want = np.array(PAPER_STATE_WEIGHTS)
    want[[0, 1, 2, 4, 5, 6]] /= s**2
    cfg = MPPIConfig(samples=64, horizon=5)
    ctl = MPPIController(cfg, small, GOAL)
    np.testing.assert_allclose(ctl.state_weights, want, rtol=1e-12)
    np.testing.assert_allclose(ctl.terminal_weights, np.r_[100.0 * want[:4], np.zeros(6)], rtol=1e-12)
    big = MPPIController(cfg, load("rexrov2", variant="controller"), GOAL)
    np.testing.assert_array_equal(big.state_weights, PAPER_STATE_WEIGHTS)
    paper = MPPIController(MPPIConfig.paper(samples=64, horizon=5), small, GOAL)
    np.testing.assert_array_equal(paper.state_weights, PAPER_STATE_WEIGHTS)
    given = MPPIController(cfg.replace(state_weights=[1.0] * 10), small, GOAL)
    np.testing.assert_array_equal(given.state_weights, [1.0] * 10)
    batch = MPPIBatch.from_configs([cfg, cfg.replace(seed=1)], small, np.array([GOAL, GOAL]))
    np.testing.assert_allclose(batch.state_weights, [want, want], rtol=1e-12)


def test_readme_loop_on_the_bluerov2_heavy_with_payload_holds_depth():
    """The README's loop with the BlueROV2 Heavy, 0.5 kg heavier than its model, and MPPIConfig():
    mean |z error| over the last 10 s <= 0.05 m (with the RexROV2's weights it sagged 0.19 m)."""
    ctl = MPPIController(MPPIConfig(), load("bluerov2-heavy", variant="controller"), GOAL)
    plant = Simulator(load("bluerov2-heavy", payload_kg=0.5))
    x = make_state([0.0, 0.0, -50.0])
    plant.reset(x)
    z = []
    for _ in range(600):
        x = plant.step(ctl.command(x), 0.1)[0]
        z.append(x[2])
    assert np.mean(np.abs(np.array(z[-100:]) + 50.0)) <= 0.05


# -- online model correction ---------------------------------------------------------------------------

DT = 0.1


def surge_back_and_forth(ctl, sim, steps, noise=None, rng=None):
    """Goals alternating 6 m ahead and back along x (speed varies, so linear and quadratic drag
    separate); returns the corrections after each command and the last state."""
    x = sim.states[0]
    out = []
    for k in range(steps):
        if k % 80 == 0:
            ctl.set_goal(make_state([6.0 if (k // 80) % 2 == 0 else 0.0, 0.0, -50.0]))
        measured = x if noise is None else x + rng.normal(size=13) * noise
        u = ctl.command(measured)
        assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= ctl.action_limits)
        x = sim.step(u, DT)[0]
        out.append(ctl.model_correction)
    return np.array(out), x


def model_plant(vehicle, current=None):
    """The controller's own model (its integrator, sub-stepped at dt / 10) with its thrusters' lag, and
    thrust limits three times the file's, so that every commanded wrench is delivered (the
    estimator's prediction has the lag, not the allocation's limits: see estimator.py)."""
    thr = dataclasses.replace(vehicle.thrusters, max_thrust=3.0 * vehicle.thrusters.max_thrust,
                              min_thrust=3.0 * vehicle.thrusters.min_thrust)  # fmt: skip
    sim = Simulator(dataclasses.replace(vehicle, thrusters=thr), physics_dt=DT / 10, integrator="rk2", current=current)
    sim.reset(make_state([0.0, 0.0, -50.0]))
    return sim


def test_correction_learns_a_plant_with_twice_the_surge_drag():
    """The controller's own model as the plant, with the surge damping doubled: the learnt correction
    brings the model's surge drag within 15 % of the plant's over the speeds flown, and the constant
    estimate stays near zero (the drag is not taken for a constant force)."""
    model = load("rexrov2", variant="controller")
    plant = load("rexrov2", variant="controller", damping_scale=(2.0, 1, 1, 1, 1, 1))
    ctl = MPPIController(MPPIConfig(samples=256, adapt_damping=True), model, make_state([6.0, 0.0, -50.0]))
    corr, _ = surge_back_and_forth(ctl, model_plant(plant), 320)
    v = np.linspace(0.3, 1.2, 10)
    drag = lambda dl, dq: dl * v + dq * v * v  # noqa: E731
    dl, dq = model.damping_linear[0, 0], model.damping_quadratic[0, 0]
    learnt = drag(dl + corr[-1, 0, 0], dq + corr[-1, 1, 0])
    np.testing.assert_allclose(learnt, drag(2 * dl, 2 * dq), rtol=0.15)
    assert abs(ctl.disturbance[0]) < 0.02 * ctl.action_limits[0]
    assert np.all(np.abs(corr[-1][:, 1:]) < 0.05 * np.abs(corr[-1][:, :1]).max())  # other axes barely touched


def test_still_vehicle_learns_an_unknown_current():
    """Holding station in a 0.32 m/s current the model does not know: with the adaptation the estimate
    takes it for a current (within 10 %), and the constant wrench keeps nothing of it horizontally
    (the model's drag at every relative velocity is then right); without it, the constant wrench
    takes the current's force and the current estimate stays zero."""
    vehicle = load("rexrov2", variant="controller")
    true = np.array([0.2, -0.25, 0.0])
    hold = make_state([0.0, 0.0, -50.0])
    force = {}
    for adapt in (True, False):
        ctl = MPPIController(MPPIConfig(samples=256, adapt_damping=adapt), vehicle, hold)
        sim = model_plant(vehicle, current=true)
        x = sim.states[0]
        for _ in range(300):
            u = ctl.command(x)
            assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= ctl.action_limits)
            x = sim.step(u, DT)[0]
        assert np.linalg.norm(x[:3] - hold[:3]) < 0.05
        force[adapt] = ctl.disturbance[:2]
        if adapt:
            assert np.linalg.norm(ctl.current_estimate - true) < 0.1 * np.linalg.norm(true)
        else:
            np.testing.assert_array_equal(ctl.current_estimate, np.zeros(3))
    assert np.linalg.norm(force[True]) < 0.05 * np.linalg.norm(force[False])


def test_a_lost_thruster_stops_the_adaptation_in_the_wrench_space():
    """The wrench space's rollouts know nothing of the thrusters, so a lost one's missing thrust would
    be learnt as a current or as drag: with a thruster known lost (health below 0.5) the estimated
    current's push on the still vehicle moves into the constant, the corrections are zeroed and stay
    so while it is lost, and learning resumes once it is healthy."""
    vehicle = load("rexrov2", variant="controller")
    hold = make_state([0.0, 0.0, -50.0])
    ctl = MPPIController(MPPIConfig(samples=256, adapt_damping=True), vehicle, hold)
    sim = model_plant(vehicle, current=np.array([0.2, -0.25, 0.0]))
    x = sim.states[0]
    for _ in range(200):
        x = sim.step(ctl.command(x), DT)[0]
    ctl.command(x)  # the estimate of this measurement
    c, d, corr = ctl.current_estimate, ctl.disturbance, ctl.model_correction
    assert np.linalg.norm(c) > 0.25
    # the push of the current on a still vehicle, by the corrected model's diagonal drag, world frame
    qx, qy, qz, qw = x[3:7] / np.linalg.norm(x[3:7])
    rot = np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                    [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                    [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)]])  # fmt: skip
    b = rot.T @ c
    dl, dq = np.diag(vehicle.damping_linear) + corr[0], np.diag(vehicle.damping_quadratic) + corr[1]
    push = np.array([dl[0] * b[0] + dq[0] * abs(b[0]) * b[0], dl[1] * b[1] + dq[1] * abs(b[1]) * b[1], 0.0])
    ctl.set_thruster_health([1.0, 1.0, 0.3, 1.0, 1.0, 1.0])
    ctl.command(x)  # the same measurement: no innovation, only the hand-over
    np.testing.assert_array_equal(ctl.current_estimate, np.zeros(3))
    np.testing.assert_array_equal(ctl.model_correction, np.zeros((2, 6)))
    np.testing.assert_allclose(ctl.disturbance[:3], d[:3] + rot @ push, rtol=1e-4, atol=1e-2)
    np.testing.assert_array_equal(ctl.disturbance[3:], d[3:])
    for _ in range(50):  # still holding, on the constant alone
        x = sim.step(ctl.command(x), DT)[0]
        assert not ctl.current_estimate.any() and not ctl.model_correction.any()
    assert np.linalg.norm(x[:3] - hold[:3]) < 0.05
    ctl.set_thruster_health(np.ones(6))
    for _ in range(50):
        x = sim.step(ctl.command(x), DT)[0]
    assert np.linalg.norm(ctl.current_estimate) > 0.0  # learning again
    # the thruster space's rollouts model the health: there a lost thruster leaves the adaptation on
    ts = MPPIController(MPPIConfig(samples=128, adapt_damping=True, action_space="thrusters"), vehicle, hold)
    ts.set_thruster_health([1.0, 1.0, 0.0, 1.0, 1.0, 1.0])
    sim = model_plant(vehicle, current=np.array([0.2, -0.25, 0.0]))
    x = sim.states[0]
    for _ in range(60):
        x = sim.step(ts.command(x), DT)[0]
    assert np.linalg.norm(ts.current_estimate) > 0.05


def test_correction_stays_in_its_bounds_and_resets():
    """A plant with a tenth of the model's damping: the correction stops where the model keeps 10 % of
    its damping (never propulsive); reset() clears it; adapt_damping=False keeps it at zero."""
    model = load("rexrov2", variant="controller")
    plant = load("rexrov2", variant="controller", damping_scale=0.01)
    ctl = MPPIController(MPPIConfig(samples=128, adapt_damping=True), model, make_state([6.0, 0.0, -50.0]))
    corr, _ = surge_back_and_forth(ctl, model_plant(plant), 160)
    dl, dq = np.diag(model.damping_linear), np.diag(model.damping_quadratic)
    assert np.all(dl + corr[:, 0] >= 0.1 * dl - 1e-3) and np.all(dq + corr[:, 1] >= 0.1 * dq - 1e-3)
    assert corr[-1, 1, 0] < -0.5 * dq[0]  # it did go down
    ctl.reset()
    np.testing.assert_array_equal(ctl.model_correction, np.zeros((2, 6)))
    off = MPPIController(MPPIConfig(samples=128), model, make_state([6.0, 0.0, -50.0]))  # the default: off
    corr, _ = surge_back_and_forth(off, model_plant(plant), 40)
    assert np.all(corr == 0.0)
    with pytest.raises(ValueError, match="adaptation_time_constant"):
        MPPIConfig(adaptation_time_constant=0.01)
    with pytest.raises(TypeError, match="adapt_damping"):
        MPPIConfig(adapt_damping="yes")
    assert not MPPIConfig.paper().adapt_damping and not MPPIConfig().adapt_damping  # opt-in (currents)


def test_rollouts_use_the_corrected_model():
    """After learning, predict() (the noise-free plan through the rollout's model) differs from the
    same plan on the uncorrected model, and matches the model with the correction (damping and
    current) added by hand."""
    from warp_mppi import model as wmodel
    from warp_mppi.vehicles import Vehicle  # noqa: F401 (type only)

    model = load("rexrov2", variant="controller")
    plant = load("rexrov2", variant="controller", damping_scale=(2.0, 1, 1, 1, 1, 1))
    ctl = MPPIController(MPPIConfig(samples=128, adapt_damping=True), model, make_state([6.0, 0.0, -50.0]))
    _, x = surge_back_and_forth(ctl, model_plant(plant), 60)
    x = x.copy()
    x[7] = 1.0
    states = ctl.predict(x)
    c = ctl.model_correction
    import dataclasses

    fixed = dataclasses.replace(model, damping_linear=model.damping_linear + np.diag(c[0]),
                                damping_quadratic=model.damping_quadratic + np.diag(c[1]))  # fmt: skip
    plan = ctl.plan
    y = x.copy()
    for t in range(len(plan)):
        y = wmodel.step(fixed, y, plan[t], DT, "rk2", current=ctl.current + ctl.current_estimate,
                        disturbance=ctl.disturbance)[0]  # fmt: skip
        np.testing.assert_allclose(states[t + 1], y, rtol=1e-4, atol=1e-4)
    assert abs(c[0, 0]) + abs(c[1, 0]) > 1.0


def test_quiet_at_hold_with_measurement_noise():
    """Exact model (the model as the plant), the robustness suite's measurement noise, holding: the
    damping correction stays put (no axis moves fast enough), the current estimate fluctuates about
    zero (a still RexROV2 feels 0.1 m/s as 17 N, within the noise of the force it estimates), and the
    hold error, summed over three noise seeds (one seed's 200 commands measure it to about +-10 %),
    is within 10 % of the estimator off's."""
    noise = np.r_[[0.05] * 3, [0.005] * 4, [0.02] * 6]
    vehicle = load("rexrov2", variant="controller")
    hold = make_state([0.0, 0.0, -50.0])
    errors = {"adapt": 0.0, "off": 0.0}
    largest = max(np.abs(np.diag(vehicle.damping_linear)).max(), np.abs(np.diag(vehicle.damping_quadratic)).max())
    for seed in (4, 5, 6):
        for name, cfg in (("adapt", MPPIConfig(samples=256, adapt_damping=True)),
                          ("off", MPPIConfig(samples=256, estimate_disturbance=False))):  # fmt: skip
            ctl = MPPIController(cfg, vehicle, hold)
            sim = model_plant(vehicle)
            rng = np.random.default_rng(seed)
            x, err, est = sim.states[0], [], []
            for _ in range(300):
                x = sim.step(ctl.command(x + rng.normal(size=13) * noise), DT)[0]
                err.append(np.linalg.norm(x[:3] - hold[:3]))
                est.append(np.r_[ctl.model_correction.ravel(), ctl.current_estimate])
            errors[name] += np.mean(err[100:])
            if name == "adapt":
                est = np.array(est)
                assert np.all(np.abs(est[:, :12]) < 0.02 * largest)
                current = est[100:, 12:14]
                # unbiased: 200 commands hold ~10 independent values (its filter's 2 s), so +-0.1 is 2.5 sigma
                assert np.all(np.abs(current.mean(axis=0)) < 0.1) and np.all(np.sqrt(np.mean(current**2, axis=0)) < 0.2)
    assert errors["adapt"] <= 1.1 * errors["off"]


def test_correction_is_recorded(tmp_path):
    """The recording of an MPPI run holds the damping correction's series and the current estimate's."""
    import rerun as rr

    from warp_mppi.experiments import get_scenario, run
    from warp_mppi.record import Recorder

    sc = get_scenario("forward", duration=3.0, plant_damping_scale=2.0)
    cfg = MPPIConfig(samples=128, horizon=10, adapt_damping=True)
    ctl = MPPIController(cfg, sc.controller_vehicle(), sc.waypoints[0])
    with Recorder(tmp_path / "adapt.rrd", sc, rollouts=0) as rec:
        run(sc, ctl, recorder=rec)
    paths = {c.entity_path for c in rr.chunk.RrdReader(str(tmp_path / "adapt.rrd")).stream().to_chunks()}
    assert {"/plots/model_correction", "/plots/current_estimate"} <= paths
    assert np.abs(ctl.model_correction).max() > 0.0  # 2 s at up to 1 m/s against twice the drag


@pytest.mark.skipif(wp.get_cuda_device_count() == 0, reason="needs a CUDA device")
def test_cuda_correction_inside_the_graph_equals_eager():
    """CUDA: with adapt_damping the estimator's RLS runs inside the captured graph; moving measurements
    give the same commands and correction from the graph as from eager launches. (Not compared with
    the CPU: the innovation depends on the last command, which CUDA's fast-math rollouts round
    differently.)"""
    cfg = MPPIConfig(samples=256, horizon=10, adapt_damping=True, device="cuda:0")
    model = load("rexrov2", variant="controller")
    goal = make_state([10.0, 0.0, -50.0])
    graph, eager = (MPPIController(c, model, goal) for c in (cfg, cfg.replace(cuda_graph=False)))
    corrections = []
    for k in range(12):
        x = make_state([0.08 * k, 0.0, -50.0], twist=(0.8 + 0.03 * k, 0.0, 0.0, 0.0, 0.0, 0.0))
        np.testing.assert_array_equal(graph.command(x), eager.command(x))
        corrections.append(graph.model_correction)
    np.testing.assert_array_equal(graph.model_correction, eager.model_correction)
    np.testing.assert_array_equal(graph.current_estimate, eager.current_estimate)
    assert np.abs(corrections[-1]).max() > 0.0  # the commands did not match the model: it adapted
    assert np.abs(graph.current_estimate).max() > 0.0  # still across: the sway innovation went to the current


def test_prediction_uses_the_wrench_the_thrusters_lag_delivers():
    """The RexROV2 backs 10 m with its own model as the plant, thrusters included: predicted with the
    wrench the thrusters' lag delivers, the start is not learnt as a current (predicted with the
    command: 0.12 m/s) that then lets the approach overshoot (0.07 m)."""
    vehicle = load("rexrov2", variant="controller")
    ctl = MPPIController(MPPIConfig(samples=256, adapt_damping=True), vehicle, make_state([-10.0, 0.0, -50.0]))
    sim = model_plant(vehicle)
    x, current, xs = sim.states[0], [], []
    for _ in range(150):
        x = sim.step(ctl.command(x), DT)[0]
        current.append(np.linalg.norm(ctl.current_estimate))
        xs.append(x[0])
    assert max(current) < 0.05
    assert min(xs) > -10.05
