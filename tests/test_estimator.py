"""Offset-free MPPI: the disturbance observer on the model itself, its safety, the holding tail, presets."""

import numpy as np
import pytest
from scripts import run_script

from warp_mppi import load, rexrov2
from warp_mppi.control import MPPIConfig, MPPIController
from warp_mppi.sim import Simulator
from warp_mppi.state import make_goal

HOLD = make_goal([0.0, 0.0, -50.0])
DT = 0.1


def model_as_plant(vehicle, push=None):
    """The controller's own model as the plant (same integrator and step), optionally pushed."""
    sim = Simulator(vehicle, physics_dt=DT, integrator="rk2", thrusters=False)
    sim.reset(HOLD)
    if push is not None:
        sim.set_external_force(push)
    return sim


def fly(ctl, sim, steps, noise=None, rng=None):
    x = sim.states[0]
    estimates = []
    for _ in range(steps):
        measured = x if noise is None else x + rng.normal(size=13) * noise
        u = ctl.command(measured)
        assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= ctl.action_limits)
        x = sim.step(u, DT)[0]
        estimates.append(ctl.disturbance)
    return x, np.array(estimates)


def test_estimate_converges_to_a_constant_push_on_the_model_itself():
    vehicle = rexrov2("controller")
    push = np.array([300.0, -400.0, -600.0, 0.0, 0.0, 80.0])  # world force (N), body moment (N m)
    ctl = MPPIController(MPPIConfig(samples=256), vehicle, HOLD)  # tau = 2 s
    _, est = fly(ctl, model_as_plant(vehicle, push), 100)  # 10 s = 5 tau
    np.testing.assert_allclose(est[-1], push, rtol=0.05, atol=0.05 * np.linalg.norm(push))
    assert np.linalg.norm(est[19] - push) > 0.2 * np.linalg.norm(push)  # after 1 tau: still on its way


def test_no_drift_without_disturbance():
    vehicle = rexrov2("controller")
    ctl = MPPIController(MPPIConfig(samples=256), vehicle, HOLD)
    x, est = fly(ctl, model_as_plant(vehicle), 100)
    assert np.max(np.abs(est[:, :3])) < 5.0 and np.max(np.abs(est[:, 3:])) < 5.0  # N, N m (limits 2500 / 1500)
    assert np.linalg.norm(x[:3] - HOLD[:3]) < 0.05


def test_estimate_bounded_under_measurement_noise():
    vehicle = rexrov2("controller")
    bound = np.array([200.0, 200.0, 200.0, 100.0, 100.0, 100.0])
    ctl = MPPIController(MPPIConfig(samples=128, disturbance_bound=bound), vehicle, HOLD)
    noise = np.r_[[0.05] * 3, [0.005] * 4, [0.02] * 6]  # the robustness suite's measurement noise
    _, est = fly(ctl, model_as_plant(vehicle, [0.0, 0.0, -150.0, 0.0, 0.0, 0.0]), 80, noise, np.random.default_rng(1))
    assert np.all(np.abs(est) <= bound + 1e-3)
    assert abs(np.mean(est[-30:, 2]) + 150.0) < 60.0  # the mean still tracks the push


def test_quiet_gain_steadies_the_hold_and_still_learns_a_push():
    """disturbance_quiet_time_constant: with the suite's measurement noise on the model itself the
    estimate fluctuates less at hold (the noise never looks like a push), a 500 N push from t = 20 s is
    still learnt within 3 s (63 % after 2.2 s, 1.8 s without), and a quiet constant equal to tau is off,
    bit for bit."""
    vehicle = rexrov2("controller")
    noise = np.r_[[0.05] * 3, [0.005] * 4, [0.02] * 6]
    spread, reach, runs = {}, {}, {}
    for quiet in (None, 2.0, 6.0):
        ctl = MPPIController(MPPIConfig(samples=256, disturbance_quiet_time_constant=quiet), vehicle, HOLD)
        sim = model_as_plant(vehicle)
        _, before = fly(ctl, sim, 200, noise, np.random.default_rng(3))
        sim.set_external_force([0.0, 500.0, 0.0, 0.0, 0.0, 0.0])
        _, after = fly(ctl, sim, 60, noise, np.random.default_rng(4))
        runs[quiet] = np.concatenate([before, after])
        spread[quiet] = before[100:].std(axis=0)
        reach[quiet] = np.argmax(after[:, 1] > 0.63 * 500.0) * DT
    np.testing.assert_array_equal(runs[2.0], runs[None])
    assert np.all(spread[6.0][:3] < 0.7 * spread[None][:3])
    assert 0.0 < reach[6.0] <= 3.0 and 0.0 < reach[None] <= 3.0
    assert abs(np.mean(runs[6.0][-10:, 1]) - 500.0) < 100.0
    with pytest.raises(ValueError, match="disturbance_quiet_time_constant must be >= disturbance_time_constant"):
        MPPIConfig(disturbance_quiet_time_constant=1.0)


def test_hold_script_writes_its_table_and_refuses_to_overwrite_it(tmp_path, monkeypatch):
    """scenarios/hold.py, small: one row per estimate, each against the estimate off; an existing
    table is kept without --force."""
    args = ["--seeds", "2", "--commands", "105", "--samples", "32", "--horizon", "8", "--out", str(tmp_path)]
    assert run_script("hold.py", args, monkeypatch) == 0
    table = (tmp_path / "hold.md").read_text().splitlines()
    assert [line.split(" | ")[0] for line in table[2:]] == ["| off", "| default (constant)", "| default, quiet 6 s",
                                                             "| adaptive", "| adaptive, quiet 6 s"]  # fmt: skip
    assert all("% +-" in line for line in table[3:])
    assert run_script("hold.py", args, monkeypatch) == 2
    assert (tmp_path / "hold.md").read_text().splitlines() == table


def test_reset_clears_and_held_or_bad_measurements_do_not_enter():
    vehicle = rexrov2("controller")
    ctl = MPPIController(MPPIConfig(samples=64), vehicle, HOLD)
    sim = model_as_plant(vehicle, [0.0, 0.0, -500.0, 0.0, 0.0, 0.0])
    x, _ = fly(ctl, sim, 10)
    ctl.command(x)
    before = ctl.disturbance
    assert np.linalg.norm(before) > 10.0
    ctl.command(x)  # the same measurement again (held)
    ctl.command(x)
    np.testing.assert_array_equal(ctl.disturbance, before)
    bad = x.copy()
    bad[2] = np.nan
    with pytest.raises(ValueError, match="state"):
        ctl.command(bad)
    np.testing.assert_array_equal(ctl.disturbance, before)
    ctl.reset()
    np.testing.assert_array_equal(ctl.disturbance, np.zeros(6))


def test_estimator_off_keeps_a_set_disturbance():
    ctl = MPPIController(MPPIConfig.paper(samples=64), rexrov2("controller"), HOLD)
    ctl.set_disturbance([0.0, 0.0, -100.0, 0.0, 0.0, 0.0])
    for _ in range(5):
        ctl.command(HOLD + np.r_[np.zeros(7), [0.1] * 6])
    ctl.reset()
    np.testing.assert_array_equal(ctl.disturbance, [0.0, 0.0, -100.0, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("tail, deep", [("hover", False), ("zeros", True)])
def test_holding_tail_holds_a_heavy_model_still(tail, deep):
    heavy = load("rexrov2", variant="controller", payload_kg=100.0)  # the model knows it is heavy
    cfg = MPPIConfig.paper(samples=256, tail=tail, noise_std=0.25)  # no estimator; only the tail differs
    ctl = MPPIController(cfg, heavy, HOLD)
    x, _ = fly(ctl, model_as_plant(heavy), 300)
    sag = HOLD[2] - x[2]
    assert (sag > 0.3) if deep else (abs(sag) < 0.03)


def test_presets_and_bad_estimator_settings():
    paper, default = MPPIConfig.paper(), MPPIConfig()
    assert paper.noise_std == (0.25, 0.25, 1.25, 0.25, 0.25, 0.25) and not paper.estimate_disturbance
    assert paper.collision_body == "point" and paper.tail == "zeros" and paper.smoothing is None
    assert default.estimate_disturbance and default.tail == "hover" and default.collision_body == "vehicle"
    assert MPPIConfig.preset("paper", samples=8).samples == 8
    adaptive = MPPIConfig.preset("adaptive", samples=8)
    assert adaptive.adapt_damping and adaptive.terminal_braking == 0.2 and adaptive.samples == 8
    assert adaptive.estimate_thruster_health
    assert adaptive.replace(adapt_damping=False, terminal_braking=0.0,
                            estimate_thruster_health=False) == MPPIConfig(samples=8)  # the defaults otherwise
    assert MPPIConfig(horizon=10).smoothing == (11, 5) and MPPIConfig(horizon=1).smoothing is None
    with pytest.raises(ValueError, match="preset"):
        MPPIConfig.preset("fast")
    with pytest.raises(ValueError, match="disturbance_time_constant"):
        MPPIConfig(disturbance_time_constant=0.05)
    with pytest.raises(ValueError, match="disturbance_bound"):
        MPPIConfig(disturbance_bound=[0.0] * 6)
    with pytest.raises(TypeError, match="estimate_disturbance"):
        MPPIConfig(estimate_disturbance="yes")
