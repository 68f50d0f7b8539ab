"""Thrusters: the BlueROV2 Heavy's thrust model against von Benzon et al. 2022 and its named limit sets."""

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from warp_mppi.sim import Simulator
from warp_mppi.vehicles import VehicleFileError, load

A = np.sqrt(0.5)
# The paper's simulator's thrust configuration matrix, Bebel19/BlueROV2_IOC_matlab Parameters/TAM.mat
# (variable T; NED/FRD, rows X Y Z K M N, columns T1..T8). It leaves out the roll and pitch moments of the
# horizontal thrusters, which sit 8.5 cm below the CoG (the vehicle file includes them).
PAPER_TAM = np.array([
    [A, A, -A, -A, 0, 0, 0, 0],
    [-A, A, -A, A, 0, 0, 0, 0],
    [0, 0, 0, 0, -1, 1, 1, -1],
    [0, 0, 0, 0, 0.218, 0.218, -0.218, -0.218],
    [0, 0, 0, 0, 0.12, -0.12, 0.12, -0.12],
    [-0.1888, 0.1888, 0.1888, -0.1888, 0, 0, 0, 0],
])  # fmt: skip
FRD_TO_FLU = np.diag([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])
PAPER_LIMIT = 30.0  # N, Parameters/thrusterLimit.mat (thrustUpperLimit 30, thrustLowerLimit -30)
TABLE4_SPEED = (0.72, 0.63, 0.71)  # m/s, surge, sway, heave (the paper's Table 4)
TABLE4_FORCE = (85.0, 85.0, 120.0, 26.0, 14.0, 22.0)  # N, N m, the same table


def test_bluerov2_allocation_is_the_papers_tam_up_to_each_thrusters_sign():
    """Every column of B is the paper's TAM column (in FLU) up to its sign (the paper's thrust model is
    symmetric). The paper's simulator numbers the vertical thrusters mirrored left-right against
    ArduSub's motor numbering that the file follows: its T5, T6, T7, T8 are the file's T6, T5, T8, T7."""
    b = load("bluerov2-heavy").thrusters.allocation_matrix
    paper = FRD_TO_FLU @ PAPER_TAM
    for i, j in enumerate((0, 1, 2, 3, 5, 4, 7, 6)):
        rows = [0, 1, 2, 5] if i < 4 else list(range(6))  # the paper's TAM omits the horizontals' K, M
        col, ref = b[rows, i], paper[rows, j]
        sign = np.sign(col @ ref)
        assert np.allclose(col, sign * ref, atol=5e-4), (i, col, ref)
    assert not any(np.allclose(b[:, 4], s * paper[:, 4], atol=5e-4) for s in (1, -1))  # the numbering does differ


def test_bluerov2_default_thrust_is_the_papers_and_t200_16v_is_a_named_option():
    v = load("bluerov2-heavy")
    assert v.thruster_limits is None and v.thruster_limit_sets == ("paper", "t200-16v")
    assert np.all(v.thrusters.max_thrust == PAPER_LIMIT) and np.all(v.thrusters.min_thrust == -PAPER_LIMIT)
    assert np.allclose(v.action_limits, TABLE4_FORCE, rtol=0.05)  # the capacity is the paper's Table 4 force
    paper = load("bluerov2-heavy", thruster_limits="paper")
    assert np.array_equal(paper.thrusters.max_thrust, v.thrusters.max_thrust)
    t200 = load("bluerov2-heavy", thruster_limits="t200-16v", variant="controller")
    assert np.allclose(t200.thrusters.max_thrust, 5.25 * 9.80665) and np.allclose(t200.thrusters.min_thrust, -4.07 * 9.80665)
    assert np.allclose(t200.action_limits[:3], [112.89, 112.89, 159.65], atol=0.01)  # re-derived from the limits
    assert "thruster limits t200-16v" in t200.source and t200.thruster_limits == "t200-16v"
    with pytest.raises(VehicleFileError, match=r"thruster_limits: unknown thruster limit set 'x'; allowed: paper, t200-16v"):
        load("bluerov2-heavy", thruster_limits="x")
    with pytest.raises(VehicleFileError, match="the file defines no thruster_limits"):
        load("rexrov2", thruster_limits="paper")


def test_bad_thruster_limit_sets_are_refused_naming_the_key(tmp_path):
    from warp_mppi.vehicles import DATA_DIR

    text = (DATA_DIR / "bluerov2_heavy.yaml").read_text()
    for bad, key in (("t200-16v: {max_thrust: -1.0, min_thrust: -39.9}", "thruster_limits.t200-16v.max_thrust"),
                     ("t200-16v: {max_thrust: 50.0, min_thrust: 2.0}", "thruster_limits.t200-16v.min_thrust"),
                     ("t200-16v: {max_thrust: [1, 2], min_thrust: -2.0}", "thruster_limits.t200-16v.max_thrust"),
                     ("t200-16v: {max_thrust: 50.0}", "thruster_limits.t200-16v.min_thrust")):  # fmt: skip
        p = tmp_path / "rov.yaml"
        p.write_text(text.replace("t200-16v: {max_thrust: 51.4849125, min_thrust: -39.9130655}", bad))
        with pytest.raises(VehicleFileError) as err:
            load(p)
        assert err.value.key == key, (bad, err.value)


@pytest.mark.parametrize("limits", [None, "t200-16v"])
def test_bluerov2_top_speeds_are_the_papers_table_4_with_its_thrust(limits):
    """Full pure-axis thrust held for 30 s from rest: the steady speeds of the paper's Table 4 with its
    thrust; the T200-16-V limits give about 1.1-1.17x those speeds."""
    v = load("bluerov2-heavy", thruster_limits=limits)
    speeds = []
    for axis in range(3):
        sim = Simulator(v, physics_dt=0.01)
        x0 = np.zeros(13)
        x0[2], x0[6] = -50.0, 1.0
        sim.reset(x0)
        w = np.zeros(6)
        w[axis] = v.action_limits[axis]
        speeds.append(sim.step(w, 30.0)[0, 7 + axis])
    if limits is None:
        assert np.allclose(speeds, TABLE4_SPEED, atol=0.01), speeds
    else:
        assert np.all(np.array(speeds) > np.array(TABLE4_SPEED) * 1.09), speeds


# -- thruster faults during a run ---------------------------------------------------------------------


def test_thruster_faults_are_validated_naming_the_entry():
    from warp_mppi.experiments import get_scenario

    sc = get_scenario("forward", duration=10.0, thruster_faults=[{"time": 5.0, "thruster": 2, "health": 0.0}])
    assert sc.thruster_faults == ((5.0, 2, 0.0),)
    assert np.array_equal(sc.health_at(4.9), np.ones(6)) and sc.health_at(5.0)[2] == 0.0
    for faults, match in (
        ([(5.0, 6, 0.0)], r"thruster_faults\[0\]\.thruster must be .*5"),  # the RexROV2 has 6: 0 ... 5
        ([(5.0, 1, 1.5)], r"thruster_faults\[0\]\.health"),
        ([(11.0, 1, 0.0)], r"thruster_faults\[0\]\.time"),
        ([(-1.0, 1, 0.0)], r"thruster_faults\[0\]\.time"),
        ([(5.0, 1, 0.0), (2.0, 0, 0.0)], "increasing time order"),
        ([{"time": 1.0, "thruster": 0}], r"thruster_faults\[0\] must have the keys time, thruster, health; missing \['health'\]"),
        ([(1.0, 0)], r"thruster_faults\[0\] must be \(time, thruster, health\)"),
        ([(1.0, 0.5, 0.0)], r"thruster_faults\[0\]\.thruster must be an integer"),
    ):
        with pytest.raises((ValueError, TypeError), match=match):
            get_scenario("forward", duration=10.0, thruster_faults=faults)


def test_scenario_file_takes_thruster_faults(tmp_path):
    from warp_mppi.experiments import load_scenario

    p = tmp_path / "s.yaml"
    p.write_text("name: s\nwaypoints: [[1.0, 0.0, -50.0]]\nduration: 10.0\nvehicle: bluerov2-heavy\n"
                 "thruster_faults: [{time: 5.0, thruster: 7, health: 0.0}, {time: 6.0, thruster: 7, health: 0.5}]\n")
    sc = load_scenario(p)
    assert sc.thruster_faults == ((5.0, 7, 0.0), (6.0, 7, 0.5)) and sc.health_at(7.0)[7] == 0.5
    p.write_text("name: s\nwaypoints: [[1.0, 0.0, -50.0]]\nthruster_faults: [{time: 5.0, thruster: 8, health: 0.0}]\n"
                 "vehicle: bluerov2-heavy\n")
    with pytest.raises(ValueError, match=r"s\.yaml: thruster_faults\[0\]\.thruster"):
        load_scenario(p)
    p.write_text("name: s\nwaypoints: [[1.0, 0.0, -50.0]]\nthruster_faults: [{time: true, thruster: 1, health: 0.0}]\n")
    with pytest.raises(ValueError, match=r"thruster_faults\[0\]\.time must be a number"):
        load_scenario(p)
    p.write_text("name: s\nwaypoints: [[1.0, 0.0, -50.0]]\nthruster_faults: [[5.0, 1, 0.0]]\n")
    with pytest.raises(ValueError, match="thruster_faults must be a list of"):
        load_scenario(p)


def test_a_thruster_fault_stops_its_thrust_from_its_time_in_run_and_run_batch():
    from warp_mppi.experiments import get_scenario, make_controller, run, run_batch

    sc = get_scenario("forward", duration=3.0, thruster_faults=((1.5, 4, 0.0),))
    single = run(sc, make_controller("pid", sc))
    before, after = single.thrusts[:15, 4], single.thrusts[15:, 4]  # step k ends at (k + 1) 0.1 s
    # commanded thrust zero from the fault on: what it delivers decays with the thruster's 0.05 s lag
    assert np.abs(before).max() > 500.0 and np.all(np.abs(after[2:]) < 0.01 * np.abs(before).max())
    assert np.all(np.diff(np.abs(after)) < 0.0)
    healthy = run(sc.replace(thruster_faults=()), make_controller("pid", sc))
    assert np.array_equal(healthy.thrusts[:15], single.thrusts[:15]) and not np.allclose(healthy.states, single.states)
    batch = run_batch([sc, sc.replace(thruster_faults=())], controllers="pid")
    np.testing.assert_allclose(batch[0].states, single.states, atol=1e-9)
    np.testing.assert_allclose(batch[1].states, healthy.states, atol=1e-9)


def test_robustness_thruster_midrun_fails_a_random_thruster_in_the_first_half(monkeypatch, capsys, tmp_path):
    import runpy

    from scripts import ROOT, run_script

    condition_case = runpy.run_path(str(ROOT / "scenarios" / "robustness.py"))["condition_case"]
    faults = [condition_case("thruster-midrun", seed, 8, 60.0)["scenario_changes"]["thruster_faults"] for seed in range(40)]
    assert all(len(f) == 1 and 0.0 <= f[0][0] <= 30.0 and f[0][2] == 0.0 for f in faults)
    assert len({f[0][1] for f in faults}) == 8 and len({f[0][0] for f in faults}) > 30  # every thruster, many times
    assert faults[3] == condition_case("thruster-midrun", 3, 8, 60.0)["scenario_changes"]["thruster_faults"]
    args = ["--duration", "1.0", "--seeds", "2", "--conditions", "thruster-midrun", "--controllers", "pid",
            "--out", str(tmp_path)]  # fmt: skip
    assert run_script("robustness.py", args, monkeypatch) == 0
    assert "| thruster-midrun | pid | " in capsys.readouterr().out
    (time, thruster, _), = condition_case("thruster-midrun", 1, 6, 1.0)["scenario_changes"]["thruster_faults"]
    rows = np.loadtxt(tmp_path / "robust_thruster-midrun_pid_seed1.csv", delimiter=",", skiprows=1, usecols=range(26))
    f = rows[:, 20 + thruster]  # its thrust: pushing before the fault, decaying after it
    assert np.abs(f[rows[:, 0] < time]).max() > 50.0 and abs(f[-1]) < 0.2 * np.abs(f[rows[:, 0] < time]).max()


# -- the thruster action space ------------------------------------------------------------------------


def thruster_controller(health=None, **kw):
    from warp_mppi.control import MPPIConfig, MPPIController
    from warp_mppi.state import make_goal

    ctl = MPPIController(MPPIConfig(action_space="thrusters", **kw), load("bluerov2-heavy", variant="controller"),
                         make_goal([1.0, 0.3, -50.0]))  # fmt: skip
    if health is not None:
        ctl.set_thruster_health(health)
    return ctl


def thrust(a, thr):
    """Thrusts (N) of normalised commands a: each thruster's own forward and reverse range."""
    a = np.clip(a, -1.0, 1.0)
    return np.where(a > 0.0, a * thr.max_thrust, -a * thr.min_thrust)


@pytest.mark.parametrize("cpu_rollout", ["scalar", "lanes"])
def test_thruster_space_rollout_costs_match_a_float64_reference(cpu_rollout):
    import reference as ref
    from test_controller import quat_angle

    health = [1.0, 0.0, 1.0, 1.0, 0.5, 1.0, 1.0, 1.0]
    ctl = thruster_controller(health, samples=40, horizon=6, cpu_rollout=cpu_rollout)
    v, cfg, thr = ctl.vehicle, ctl.config, ctl.vehicle.thrusters
    x0 = np.r_[0.0, 0.0, -50.0, 0.0, 0.0, 0.0, 1.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.05]
    ctl.command(x0)  # the plan becomes non-zero: the control cost is exercised
    a = np.where(ctl.plan > 0, ctl.plan / thr.max_thrust, -ctl.plan / thr.min_thrust)  # back to normalised
    ctl.command(x0)
    noise, got = ctl.noise, ctl.costs
    assert noise.shape == (40, 6, 8) and ctl.noise_std.shape == (8,)
    q, qt, std = ctl.state_weights, ctl.terminal_weights, ctl.noise_std
    d = ctl.disturbance
    want = []
    for k in range(16):
        x, total = x0.copy(), 0.0
        for t in range(cfg.horizon):
            tau = thr.allocation_matrix @ (np.array(health) * thrust(a[t] + noise[k, t], thr))
            # the disturbance estimate the rollouts add (world force, body moment)
            x = ref.step(v, x, tau, cfg.dt, cfg.integrator, disturbance=d)
            g = ctl.goal
            e = np.concatenate([x[:3] - g[:3], [quat_angle(x[3:7], g[3:7])], x[7:] - g[7:]])
            total += e @ (q * e) + cfg.temperature * a[t] @ (noise[k, t] / std**2)
        total += e @ (qt * e)
        want.append(total)
    np.testing.assert_allclose(got[:16], want, rtol=2e-3)
    assert np.allclose(noise[:, :, 1].std(), 0.2, rtol=0.1)  # every thruster explores, failed or not (std 0.2)


def test_thruster_command_is_within_each_thrusters_limits_and_gives_the_wrench():
    ctl = thruster_controller([1.0] * 7 + [0.0], samples=200, horizon=8)
    thr = ctl.vehicle.thrusters
    x0 = np.r_[0.0, 0.0, -50.0, 0.0, 0.0, 0.0, 1.0, np.zeros(6)]
    for _ in range(3):
        u = ctl.command(x0)
        f = ctl.thruster_command
        assert f.shape == (8,) and np.all(f <= thr.max_thrust) and np.all(f >= thr.min_thrust) and np.any(f != 0.0)
        want = np.clip(thr.allocation_matrix @ (ctl.thruster_health * f), -ctl.action_limits, ctl.action_limits)
        np.testing.assert_allclose(u, want, rtol=1e-4, atol=1e-4)
    assert np.array_equal(ctl.thruster_health, [1.0] * 7 + [0.0])
    assert ctl.plan.shape == (8, 8) and ctl.action_space == "thrusters"
    # every thruster's plan is updated, those of the second six-vector slot (6, 7) too
    w, eps = ctl.weights, ctl.noise  # (K,), (K, T, 8) of the last command
    assert np.all(np.abs(np.einsum("k,ktn->tn", w, eps)).max(axis=0) > 1e-4) and np.all(np.abs(ctl.plan).max(axis=0) > 0.0)
    with pytest.raises(ValueError, match=r"health must lie in \[0, 1\].*thruster 3 is 2"):
        ctl.set_thruster_health([1, 1, 1, 2, 1, 1, 1, 1])
    with pytest.raises(ValueError, match="health"):
        ctl.set_thruster_health([1.0] * 6)


def test_thruster_space_config_errors_name_the_parameter():
    from warp_mppi.control import MPPIConfig, MPPIController
    from warp_mppi.state import make_goal

    with pytest.raises(ValueError, match="action_space"):
        MPPIConfig(action_space="forces")
    with pytest.raises(ValueError, match=r"noise_std must have one value or one per thruster \(8 for bluerov2-heavy\)"):
        MPPIController(MPPIConfig(action_space="thrusters", noise_std=[0.1] * 6), load("bluerov2-heavy", variant="controller"),
                       make_goal([1.0, 0.0, -50.0]))  # fmt: skip
    ctl = thruster_controller(noise_std=[0.1] * 4 + [0.2] * 4, samples=16, horizon=4)
    assert np.array_equal(ctl.noise_std, [0.1] * 4 + [0.2] * 4)
    wrench = MPPIController(MPPIConfig(samples=16, horizon=4), load("bluerov2-heavy", variant="controller"),
                            make_goal([1.0, 0.0, -50.0]))  # fmt: skip
    assert wrench.thruster_command is None and wrench.action_space == "wrench"


def test_step_thrusters_applies_each_thrust_clipped_with_health():

    import reference as ref

    v = load("bluerov2-heavy")
    v = dataclasses.replace(v, thrusters=dataclasses.replace(v.thrusters, time_constant=np.zeros(8)))  # no lag
    sim = Simulator(v, physics_dt=0.01)
    x0 = np.r_[0.0, 0.0, -50.0, 0.0, 0.0, 0.0, 1.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0]
    sim.reset(x0)
    health = np.array([1.0, 1.0, 0.0, 1.0, 1.0, 0.5, 1.0, 1.0])
    sim.set_thruster_health(health)
    f = np.array([10.0, -45.0, 20.0, 5.0, -3.0, 40.0, 0.0, 1.0])  # two beyond the +-30 N limits
    x = sim.step_thrusters(f, 0.01)[0]
    applied = health * np.clip(f, -30.0, 30.0)
    want = ref.step(v, x0, v.thrusters.allocation_matrix @ applied, 0.01, "rk4")
    np.testing.assert_allclose(x, want, atol=2e-6)
    np.testing.assert_allclose(sim.thrusts[0], applied, atol=1e-6)
    with pytest.raises(ValueError, match="thrust_commands"):
        sim.step_thrusters(np.ones(6), 0.01)


# -- thruster health estimated online -------------------------------------------------------------------


def health_rig(seed: int):
    """(rng, plant, estimator): a BlueROV2 Heavy plant at rest 50 m down and a health estimator of
    one environment at 0.1 s (RK2)."""
    from warp_mppi.control.health import ThrusterHealthEstimator

    plant = Simulator(load("bluerov2-heavy"), physics_dt=0.01)
    x0 = np.zeros(13)
    x0[2], x0[6] = -50.0, 1.0
    plant.reset(x0)
    est = ThrusterHealthEstimator(load("bluerov2-heavy", variant="controller"), 1, 0.1, "rk2")
    return np.random.default_rng(seed), plant, est


def excite(sim, est, steps, rng, *, noise=None, idle=(), scale=30.0, steady=None, push=None):
    """Drive the plant with varying thrusts (20-60 % of ``scale`` N, random signs; ``idle`` thrusters at
    0, ``steady`` {thruster: N} held; ``push`` a body-frame wrench (6,) on the vehicle, held in the
    body frame) and feed the estimator the measurements; returns the estimates after each step."""
    n = sim.thruster_count
    out, f = [], None
    x = sim.states[0]
    for k in range(steps):
        measured = x if noise is None else x + rng.normal(size=13) * noise
        out.append(est.update([0], measured[None], None if f is None else f[None])[0])
        f = rng.choice([-1.0, 1.0], n) * rng.uniform(0.2, 0.6, n) * scale
        f[list(idle)] = 0.0
        for i, thrust in (steady or {}).items():
            f[i] = thrust
        if push is not None:  # the simulator's external force is world-frame, its moment body-frame
            sim.set_external_force(np.r_[Rotation.from_quat(x[3:7]).apply(push[:3]), push[3:]])
        x = sim.step_thrusters(f, 0.1)[0]
    return np.array(out)


@pytest.mark.parametrize("noise", [None, (0.05,) * 3 + (0.005,) * 4 + (0.02,) * 6])  # the robustness suite's
def test_health_estimate_finds_a_failed_thruster_and_clears_the_healthy_ones(noise):
    rng, plant, est = health_rig(3)
    healthy = excite(plant, est, 30, rng, noise=noise)  # 3 s healthy
    assert healthy.min() > 0.8, healthy.min()
    h = np.ones(8)
    h[5] = 0.0
    plant.set_thruster_health(h)
    after = excite(plant, est, 30, rng, noise=noise)  # 3 s with thruster 5 dead
    below = np.flatnonzero(after[:, 5] < 0.5)
    assert len(below) and below[0] <= 30 and after[-1, 5] < 0.3, after[:, 5].round(2)
    assert np.delete(after, 5, axis=1).min() > 0.8 if noise is None else np.delete(after[-1], 5).min() > 0.6
    assert est.observed[0].all()


@pytest.mark.parametrize("seed", [4, 5])
def test_a_constant_push_along_a_steady_thrusters_direction_is_no_failure(seed):
    """Thruster 5 held at 18 N while the others vary, with the robustness suite's measurement noise: a
    constant push of -18 N along its own direction, held in the body frame (what its loss looks like
    while its command holds), leaves every estimate above 0.8 (the jump test alone took it for the loss:
    0.2). Its real loss under varying commands is found by the test above."""
    noise = (0.05,) * 3 + (0.005,) * 4 + (0.02,) * 6
    rng, plant, est = health_rig(seed)
    thrusters = load("bluerov2-heavy").thrusters
    excite(plant, est, 30, rng, steady={5: 18.0}, noise=noise)
    pushed = excite(plant, est, 40, rng, steady={5: 18.0}, noise=noise,
                    push=-18.0 * thrusters.allocation_matrix[:, 5])  # fmt: skip
    assert pushed.min() > 0.8, pushed.min(axis=0).round(2)


def test_health_estimate_takes_model_error_for_no_lost_health_and_still_finds_a_failure():
    """RexROV2 model (diagonal added mass) against a plant with the robustness suite's mismatch (its
    damping x 0.74-1.78 and added mass x 0.72-1.43 per axis, seed 9) and a 0.2 m/s current: no healthy
    thruster below 0.8; then thruster 4 fails and is estimated below 0.5 within 3 s."""
    from warp_mppi.control.health import ThrusterHealthEstimator

    damping = (1.67, 0.74, 1.15, 1.47, 1.35, 1.78)
    added = (1.39, 1.43, 0.72, 1.05, 1.09, 0.75)
    plant = Simulator(load("rexrov2", variant="plant", damping_scale=damping, added_mass_scale=added),
                      physics_dt=0.01, current=(0.0, 0.2, 0.0))
    x0 = np.zeros(13)
    x0[2], x0[6] = -50.0, 1.0
    plant.reset(x0)
    est = ThrusterHealthEstimator(load("rexrov2", variant="controller"), 1, 0.1, "rk2")
    rng = np.random.default_rng(5)
    range_ = 1540.0
    healthy = excite(plant, est, 150, rng, scale=range_)  # 15 s
    assert healthy.min() > 0.8, healthy.min(axis=0).round(2)
    h = np.ones(6)
    h[4] = 0.0
    plant.set_thruster_health(h)
    after = excite(plant, est, 30, rng, scale=range_)
    assert after[:, 4].min() < 0.5, after[:, 4].round(2)


def test_model_stepper_is_model_step():
    from warp_mppi import model

    rng = np.random.default_rng(0)
    for name in ("rexrov2", "bluerov2-heavy"):
        v = load(name, variant="controller")
        stepper = model.Stepper(v, 0.1, "rk4")
        for n in (1, 7, 7):  # a new size, then its arrays again
            x = np.zeros((n, 13))
            x[:, 3:7] = rng.normal(size=(n, 4))
            x[:, 7:] = rng.normal(size=(n, 6)) * 0.3
            u = rng.normal(size=(n, 6)) * 50.0
            np.testing.assert_array_equal(stepper(x, u), model.step(v, x, u, 0.1, "rk4"))


def test_a_thruster_not_commanded_since_it_failed_keeps_its_estimate():
    rng, plant, est = health_rig(4)
    excite(plant, est, 20, rng)
    h = np.ones(8)
    h[2] = 0.0
    plant.set_thruster_health(h)
    held = excite(plant, est, 60, rng, idle=(2,))  # 6 s: thruster 2 never commanded
    assert np.all(np.abs(held[:, 2] - held[0, 2]) < 0.05) and held[-1, 2] > 0.9  # cannot be seen: kept
    assert not est.observed[0, 2] and est.observed[0, [0, 1, 3]].all()
    after = excite(plant, est, 30, rng)  # commanded again: found
    assert after[-1, 2] < 0.3


def test_mppi_estimates_health_in_closed_loop_and_config_checks():
    from warp_mppi.control import MPPIConfig
    from warp_mppi.experiments import get_scenario, make_controller, run

    with pytest.raises(ValueError, match="health_time_constant"):
        MPPIConfig(action_space="thrusters", estimate_thruster_health=True, health_time_constant=0.05)
    sc = get_scenario("forward", vehicle="bluerov2-heavy", duration=6.0, thruster_faults=((1.0, 3, 0.0),))
    cfg = MPPIConfig(state_weights=sc.state_weights, samples=256, horizon=15, action_space="thrusters",
                     estimate_thruster_health=True)  # fmt: skip
    ctl = make_controller("mppi", sc, config=cfg)
    r = run(sc, ctl)
    assert ctl.thruster_health[3] < 0.5 and r.metrics["health_detection_time"] is not None
    assert r.metrics["failed_thruster_health"] < 0.5 and r.metrics["min_healthy_thruster_health"] > 0.3
    assert ctl.thruster_health_observed is not None
    ctl.reset()
    assert np.array_equal(ctl.thruster_health, np.ones(8))


def test_wrench_space_estimates_health_from_its_allocation_and_stops_adapting():
    """In the wrench space the health is estimated from the thrusts the clipped pseudo-inverse
    allocation gives the command (the plant's own); the rollouts plan the wrench without it, and with
    adapt_damping a detected loss stops the current and damping correction."""
    from warp_mppi.control import MPPIConfig, MPPIController
    from warp_mppi.experiments import get_scenario, make_controller, run

    sc = get_scenario("forward", duration=6.0, thruster_faults=((1.0, 2, 0.0),))  # the RexROV2
    cfg = MPPIConfig(state_weights=sc.state_weights, samples=256, horizon=15, estimate_thruster_health=True,
                     adapt_damping=True)  # fmt: skip
    ctl = make_controller("mppi", sc, config=cfg)
    r = run(sc, ctl)
    assert ctl.action_space == "wrench" and ctl.thruster_command is None
    assert ctl.thruster_health[2] < 0.5 and 1.0 < r.metrics["health_detection_time"] < 3.0
    assert r.metrics["min_healthy_thruster_health"] > 0.3
    assert not ctl.current_estimate.any() and not ctl.model_correction.any()
    none = dataclasses.replace(load("bluerov2-heavy"), thrusters=None)
    with pytest.raises(ValueError, match="estimate_thruster_health=True needs a vehicle with thrusters"):
        MPPIController(MPPIConfig(estimate_thruster_health=True), none, sc.start)


def test_thruster_space_run_sends_its_thrusts_and_records_them(tmp_path):
    import rerun as rr

    from warp_mppi.control import MPPIConfig
    from warp_mppi.experiments import get_scenario, make_controller, run, run_batch
    from warp_mppi.record import Recorder

    sc = get_scenario("forward", vehicle="bluerov2-heavy", duration=2.0)
    cfg = MPPIConfig(state_weights=sc.state_weights, samples=128, horizon=10, action_space="thrusters")
    sent = []
    ctl = make_controller("mppi", sc, config=cfg)
    with Recorder(tmp_path / "t.rrd", sc, rollouts=4) as rec:
        single = run(sc, ctl, recorder=rec, progress=lambda k, n: sent.append(ctl.thruster_command))
    # the plant got the planned thrusts as they are (its thrusts follow them through the 0.02 s lag)
    np.testing.assert_allclose(single.thrusts[-1], sent[-1], rtol=0.02, atol=0.05)
    assert single.metrics["commands_within_limits"] and single.states[-1, 0] > sc.start[0] + 0.3
    entities = {c.entity_path for c in rr.chunk.RrdReader(str(tmp_path / "t.rrd")).stream().to_chunks()}
    assert {"/plots/thruster_command", "/plots/thruster_health", "/plots/thrust"} <= entities
    batch = run_batch([sc, sc.replace(thruster_faults=((1.0, 0, 0.0),))], configs=cfg)
    np.testing.assert_allclose(batch[0].states, single.states, atol=1e-5)  # the batch is the single run
    assert not np.allclose(batch[1].states, single.states, atol=1e-5)


def test_thruster_space_hover_tail_leans_on_the_healthy_thrusters():
    """The step appended after the shift (tail "hover") is the holding wrench allocated over the
    thrusters by the pseudo-inverse of B diag(h): a dead thruster gets nothing, the others hold."""
    health = np.ones(8)
    health[1] = 0.0
    ctl = thruster_controller(health, samples=16, horizon=4, smoothing=None, control_cost=False)
    ctl.set_disturbance([0.0, 10.0, 4.0, 0.0, 0.0, 0.0])  # world force (N); the hold pushes against it
    x0 = np.r_[0.0, 0.0, -50.0, 0.0, 0.0, 0.0, 1.0, np.zeros(6)]
    ctl.command(x0)
    tail = ctl.plan[-1]  # thrusts (N) of the appended step
    thr = ctl.vehicle.thrusters
    assert abs(tail[1]) < 1e-6
    np.testing.assert_allclose(thr.allocation_matrix @ (health * tail), [0.0, -10.0, -4.0, 0.0, 0.0, 0.0], atol=1e-3)


def test_attitude_weights_give_way_when_a_lost_thruster_leaves_the_rexrov2_underactuated():
    """RexROV2 (six thrusters for six axes), aft thruster 4 out, told: holding the heading as firmly as
    when healthy it stops short of the 10 m goal; with the attitude weights scaled down it arrives."""
    from warp_mppi.control import MPPIConfig
    from warp_mppi.experiments import run_case

    with pytest.raises(ValueError, match="underactuated_attitude_scale"):
        MPPIConfig(action_space="thrusters", underactuated_attitude_scale=1.5)
    health = (1.0, 1.0, 1.0, 1.0, 0.0, 1.0)
    final = {}
    for scale in (0.1, 1.0):
        r = run_case("forward", "mppi", duration=20.0, scenario_changes={"thruster_health": health},
                     action_space="thrusters", tell_thruster_health=True,
                     config_changes={"underactuated_attitude_scale": scale})  # fmt: skip
        final[scale] = r.metrics["final_error"]
    assert final[0.1] < 0.1 and final[1.0] > 0.3, final


def test_thruster_faults_script_times_each_thruster_and_refuses_a_fault_after_the_run(monkeypatch, tmp_path, capsys):
    from scripts import SHORT, run_script

    assert run_script("thruster_faults.py", [*SHORT, "--fault-time", "0.5", "--out", str(tmp_path)], monkeypatch) == 0
    table = (tmp_path / "thruster_faults.md").read_text().splitlines()
    assert len(table) == 2 + 8 and table[2].startswith("| 0 |")  # the BlueROV2 Heavy's eight, in order
    capsys.readouterr()
    assert run_script("thruster_faults.py", [*SHORT, "--fault-time", "5"], monkeypatch) == 2
    assert "thruster_faults[0].time" in capsys.readouterr().err
    assert run_script("thruster_faults.py", [*SHORT, "--out", str(tmp_path)], monkeypatch) == 2  # the table exists
    assert "thruster_faults.md" in capsys.readouterr().err
