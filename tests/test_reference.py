"""Paths and trajectories: validation, the per-step reference of the rollout, progress tracking."""

import math

import numpy as np
import pytest
from test_controller import reference_costs

from warp_mppi import rexrov2
from warp_mppi.control import MPPIBatch, MPPIConfig, MPPIController
from warp_mppi.reference import Path, Trajectory, path_from_dict, trajectory_from_dict
from warp_mppi.state import make_goal

START = make_goal([0.0, 0.0, -50.0])
L_PATH = [[0.0, 0.0, -50.0], [10.0, 0.0, -50.0], [10.0, 6.0, -50.0]]


def controller(**kw):
    return MPPIController(MPPIConfig(samples=64, horizon=kw.pop("horizon", 10), **kw), rexrov2("controller"), START)


def desired(p, yaw, v_world):
    """The desired state written from its definition: level, at yaw, body twist R_z(yaw)^T v."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.r_[p, 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2), c * v_world[0] + s * v_world[1],
                 -s * v_world[0] + c * v_world[1], v_world[2], 0.0, 0.0, 0.0]  # fmt: skip


def test_path_reference_advances_from_the_vehicle_progress():
    ctl = controller()
    speed, dt, T = 0.5, ctl.config.dt, ctl.config.horizon
    ctl.set_path(Path(L_PATH, speed=speed))
    x = START.copy()
    x[:3] = [3.0, 0.4, -50.2]  # beside the first leg, 3 m along it
    ctl.command(x)
    assert ctl.reference_progress == pytest.approx(3.0, abs=1e-5)
    want = np.array([desired([3.0 + speed * dt * (t + 1), 0.0, -50.0], 0.0, [speed, 0, 0]) for t in range(T)])
    np.testing.assert_allclose(ctl.reference_states, want, atol=1e-5)
    # the vehicle falls behind (back at 1 m): the progress is kept, the reference is not dragged back
    x[:3] = [1.0, 0.0, -50.0]
    ctl.command(x)
    assert ctl.reference_progress == pytest.approx(3.0, abs=1e-5)
    # ahead of the path's pace (3 m in one command): the reference starts one step's travel on, not at the vehicle
    x[:3] = [6.0, 0.0, -50.0]
    ctl.command(x)
    assert ctl.reference_progress == pytest.approx(6.0, abs=1e-5)
    np.testing.assert_allclose(ctl.reference_states[0, :3], [3.0 + 2 * speed * dt, 0.0, -50.0], atol=1e-5)
    # a first command near the corner: the reference turns at it, to the yaw of the second leg, then climbs it in y
    ctl.reset()
    x[:3] = [9.8, 0.1, -50.0]
    ctl.command(x)
    s0 = 9.8
    for t, r in enumerate(ctl.reference_states):
        s = s0 + speed * dt * (t + 1)
        if s < 10.0:
            np.testing.assert_allclose(r, desired([s, 0, -50], 0.0, [speed, 0, 0]), atol=1e-5)
        elif s > 10.0 + 1e-6:
            np.testing.assert_allclose(r, desired([10.0, s - 10.0, -50], math.pi / 2, [0, speed, 0]), atol=1e-5)


def test_path_end_is_held_at_rest_and_is_the_goal():
    short = [[0.0, 0.0, -50.0], [2.0, 0.0, -50.0], [2.0, 1.0, -50.0]]  # all within the tracker's window
    ctl = controller()
    ctl.set_path(Path(short, speed=0.5, heading=30.0))
    assert ctl.goal[:3].tolist() == short[-1]
    x = START.copy()
    x[:3] = [2.0, 0.9, -50.0]
    ctl.command(x)
    assert ctl.reference_progress == pytest.approx(2.9, abs=1e-5)
    last = ctl.reference_states[-1]
    np.testing.assert_allclose(last, desired(short[-1], math.radians(30.0), [0, 0, 0]), atol=1e-5)


def test_the_window_keeps_the_progress_on_its_line():
    """A lawnmower whose next line passes within 1 m: the vehicle beside line 1 is not taken to be on line 2."""
    path = Path([[0, 0, -50], [20, 0, -50], [20, 1, -50], [0, 1, -50]], speed=0.5)
    ctl = controller()
    ctl.set_path(path)
    x = START.copy()
    for px in np.arange(0.0, 6.0, 0.5):
        x[:3] = [px, 0.8, -50.0]  # closer to the second line than to the first
        ctl.command(x)
    assert ctl.reference_progress == pytest.approx(5.5, abs=1e-4)


def test_kernel_progress_matches_the_numpy_tracker():
    path = Path([[0, 0, -50], [8, 0, -50], [8, 4, -48], [0, 4, -48]], speed=0.4, corner_radius=1.5)
    ctl = controller()
    ctl.set_path(path)
    rng = np.random.default_rng(3)
    s_true = np.linspace(0.0, path.length + 1.0, 60)
    positions = path.point_at(s_true) + rng.normal(scale=0.3, size=(60, 3))
    got = []
    x = START.copy()
    for p in positions:
        x[:3] = p
        ctl.command(x)
        got.append(ctl.reference_progress)
    want, _ = path.track(positions, path.window(rexrov2("controller").hull.size[0]))
    np.testing.assert_allclose(got, want, atol=2e-3)
    assert want[-1] == pytest.approx(path.length, abs=1e-6)


def test_rounded_corners_are_tangent_arcs():
    path = Path([[0, 0, 0], [10, 0, 0], [10, 10, 0]], corner_radius=2.0)
    arc = path.polyline[1:-1]
    np.testing.assert_allclose(np.linalg.norm(arc - [8.0, 2.0, 0.0], axis=1), 2.0, atol=1e-9)  # centre (8, 2)
    assert path.length == pytest.approx(8.0 + math.pi + 8.0, rel=2e-3)  # chords of 10-degree steps
    np.testing.assert_allclose(np.degrees(path.yaws[[0, -1]]), [0.0, 90.0])
    assert np.all(np.diff(path.yaws) >= 0.0)


def test_trajectory_reference_follows_the_clock():
    traj = Trajectory([0.0, 10.0, 20.0], [[0, 0, -50], [2, 0, -50], [2, 2, -50]], yaws=[0.0, 0.0, 90.0])
    ctl = controller()
    dt = ctl.config.dt
    ctl.set_trajectory(traj)
    for _ in range(3):
        ctl.command(START)
    assert ctl.reference_progress == pytest.approx(3 * dt, abs=1e-6)  # the next command's time
    c = 2 * dt  # the time of the last command's state
    for t, r in enumerate(ctl.reference_states):
        tt = c + (t + 1) * dt
        np.testing.assert_allclose(r, desired([0.2 * tt, 0, -50], 0.0, [0.2, 0, 0]), atol=1e-5)
    ctl.reset()  # restarts the clock
    ctl.command(START)
    np.testing.assert_allclose(ctl.reference_states[0, :3], [0.2 * dt, 0, -50], atol=1e-6)


def test_rollout_costs_are_taken_against_the_reference_of_each_step():
    ctl = controller(noise_std=0.3, collision_margin=0.1)
    ctl.set_trajectory(Trajectory([0.0, 5.0], [[0, 0, -50], [3, 1, -49]]))
    x0 = START.copy()
    x0[7] = 0.3
    ctl.command(x0)
    plan = ctl.plan / ctl.action_limits
    ctl.command(x0)
    want = reference_costs(ctl, x0, plan, ctl.noise, range(12), goals=ctl.reference_states)
    np.testing.assert_allclose(ctl.costs[:12], want, rtol=1e-3)
    other = reference_costs(ctl, x0, plan, ctl.noise, range(12))  # against the end point only: different
    assert np.max(np.abs(other - want) / want) > 0.05


def test_a_stationary_trajectory_costs_exactly_what_its_goal_costs():
    goal = make_goal([2.0, 1.0, -50.0])
    a, b = controller(), controller()
    a.set_goal(goal)
    b.set_trajectory(Trajectory([0.0, 1.0], [[2.0, 1.0, -50.0], [2.0, 1.0, -50.0 + 1e-9]], yaws=[0.0, 0.0]))
    for _ in range(3):
        np.testing.assert_array_equal(a.command(START), b.command(START))


def test_batch_environments_follow_their_own_paths():
    cfg = MPPIConfig(samples=64, horizon=8)
    batch = MPPIBatch(cfg, rexrov2("controller"), np.array([START, START]))
    batch.set_path([Path(L_PATH, speed=0.5), Path([[0, 0, -50], [0, -5, -50]], speed=0.2)])
    batch.command(np.array([START, START]))
    r = batch.reference_states
    assert r[0, 0, 0] > 0.0 and r[0, 0, 1] == 0.0
    assert r[1, 0, 0] == 0.0 and r[1, 0, 1] < 0.0
    batch.set_goal(START[None], envs=[1])
    assert batch.references[0] is not None and batch.references[1] is None
    batch.command(np.array([START, START]))
    np.testing.assert_allclose(batch.reference_states[1], np.tile(START, (8, 1)), atol=1e-6)


def test_too_many_polyline_points_are_refused_before_anything_runs():
    ctl = controller(max_reference_points=4)
    with pytest.raises(ValueError, match="max_reference_points = 4"):
        ctl.set_path(Path(L_PATH, corner_radius=1.0))


@pytest.mark.parametrize(
    "data, word",
    [
        ({"points": [[0, 0, 0]]}, "at least 2 points"),
        ({"points": [[0, 0, 0], [0, 0, 0], [1, 0, 0]]}, "repeat the same point"),
        ({"points": [[0, 0, 0], [1, 0, 0]], "speed": 0.0}, "speed"),
        ({"points": [[0, 0, 0], [1, 0, 0]], "speed": -1}, "speed"),
        ({"points": [[0, 0, 0], [1, 0, 0]], "heading": "north"}, "heading"),
        ({"points": [[0, 0, 0], [1, 0, 0]], "corner_radius": -1}, "corner_radius"),
        ({"points": [[0, 0], [1, 0]]}, "shape"),
        ({"points": [[0, 0, 0], [1, 0, 0]], "sped": 1}, "unknown keys"),
        ({"speed": 1}, "missing key 'points'"),
    ],
)
def test_bad_paths_are_refused_naming_the_key(data, word):
    with pytest.raises((ValueError, TypeError), match=word):
        path_from_dict(data, "scenario file s.yaml: path")


@pytest.mark.parametrize(
    "data, word",
    [
        ({"times": [0, 1, 1], "points": [[0, 0, 0], [1, 0, 0], [2, 0, 0]]}, "increasing"),
        ({"times": [0, 1], "points": [[0, 0, 0], [1, 0, 0], [2, 0, 0]]}, "one entry per point"),
        ({"times": [-1, 1], "points": [[0, 0, 0], [1, 0, 0]]}, ">= 0"),
        ({"times": [0, 1], "points": [[0, 0, 0], [1, 0, 0]], "yaws": [0]}, "yaws"),
        ({"points": [[0, 0, 0], [1, 0, 0]]}, "missing key 'times'"),
    ],
)
def test_bad_trajectories_are_refused_naming_the_key(data, word):
    with pytest.raises((ValueError, TypeError), match=word):
        trajectory_from_dict(data)
