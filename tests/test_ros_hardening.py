"""Hardening, round 2 (issue 28), the ROS 2 nodes: no message ends a node; bad input is refused with a
throttled warning and answered by a zero wrench until it is good again; an exception in a callback is
caught at its boundary; the controller ends only on a signal, with a last zero wrench. Needs rclpy (the
ros2 extra); skipped where it is absent. DDS stays on loopback (see tests/test_ros.py)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from test_ros import (  # noqa: E402
    GOAL, START, WALL_LIMIT, Feeder, _nonzero, add, context, controller_node, params, spin_a_little,
    spin_until, stops_with_a_last_zero,
)  # fmt: skip
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from warp_mppi.ros import messages as msgs  # noqa: E402
from warp_mppi.ros.controller_node import ControllerNode  # noqa: E402
from warp_mppi.ros.guard import RECENT, WarningLog  # noqa: E402
from warp_mppi.ros.params import ParameterError  # noqa: E402
from warp_mppi.ros.sim_node import SimNode  # noqa: E402

__all__ = ["context"]  # the fixture, imported from test_ros
MS = 1_000_000
ERRORS = msgs.STATUS_FIELDS.index("callback_errors")
REFUSED = msgs.STATUS_FIELDS.index("refused_messages")


def _bad(kind: str) -> np.ndarray:
    x = START.copy()
    if kind == "speed":
        x[7] = 150.0  # m/s: finite, beyond the physical range
    elif kind == "position":
        x[0] = 2e5  # m
    elif kind == "quaternion":
        x[3:7] = [0.0, 0.0, 0.0, 1e200]  # its square overflows
    return x


# -- class 1: the controller and bad messages ---------------------------------------------------------


@pytest.mark.parametrize("kind", ["speed", "position", "quaternion"])
def test_bad_odometry_is_refused_with_a_zero_wrench_and_control_recovers(context, kind):
    """End to end over DDS: the node survives finite but absurd odometry, publishes zero meanwhile."""
    ctl = controller_node(context)
    feed = Feeder(context, ctl)
    t = 0
    for _ in range(20):
        t += 10 * MS
        feed.tick(t, START)
    feed.flush()
    assert _nonzero(feed.wrenches[-1][1]) and ctl.mode == msgs.MODE_ACTIVE
    n = len(feed.wrenches)
    for _ in range(40):  # 0.4 s of bad odometry
        t += 10 * MS
        feed.tick(t, _bad(kind))
    feed.flush()
    late = feed.wrenches[n:]
    assert len(late) >= 3 and all(not _nonzero(w) for _, w in late)
    assert ctl.mode == msgs.MODE_INVALID and ctl.refused_messages == 40 and ctl.callback_errors == 0
    assert 30 <= feed.status[-1][REFUSED] <= 40 and feed.status[-1][ERRORS] == 0  # as of the last zero published
    assert len(ctl.warnings) == 1 and ("out of range" in ctl.warnings[0] or "quaternion norm" in ctl.warnings[0])
    t += 10 * MS
    feed.tick(t, START)
    feed.flush()
    assert _nonzero(feed.wrenches[-1][1]) and ctl.mode == msgs.MODE_ACTIVE


def test_a_goal_beyond_range_is_refused_and_the_previous_goal_kept(context):
    ctl = controller_node(context)
    feed = Feeder(context, ctl)
    for far in ([3e5, 0.0, -50.0], [0.0, -1e300, -50.0]):
        feed.send_goal(far)
        assert "goal refused" in ctl.warnings[-1] and "outside +-100000 m" in ctl.warnings[-1]
    np.testing.assert_allclose(ctl.controller.goal[:3], GOAL)
    feed.tick(100 * MS, START)
    feed.flush()
    assert _nonzero(feed.wrenches[-1][1]) and ctl.refused_messages == 2


def _markers(n: int) -> MarkerArray:
    out = MarkerArray()
    for i in range(n):
        m = Marker()
        m.header.frame_id, m.ns, m.id, m.type, m.action = "world", "t", i, Marker.SPHERE, Marker.ADD
        m.pose.position.x, m.pose.position.y, m.pose.position.z = 30.0 + 3.0 * i, 0.0, -50.0
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = 1.0
        out.markers.append(m)
    return out


def test_too_many_obstacles_hold_a_zero_wrench_until_a_valid_list(context):
    ctl = controller_node(context)
    feed = Feeder(context, ctl)
    pub = feed.node.create_publisher(MarkerArray, ctl.params.obstacles_topic, 10)
    spin_until(context, lambda: pub.get_subscription_count() > 0, "discovery")
    feed.tick(100 * MS, START)
    feed.flush()
    assert _nonzero(feed.wrenches[-1][1])
    pub.publish(_markers(ctl.config.max_obstacles + 1))  # more than the node keeps
    feed.flush()
    assert "obstacles refused" in ctl.warnings[-1] and ctl.mode == msgs.MODE_INVALID
    assert not _nonzero(feed.wrenches[-1][1])
    feed.tick(200 * MS, START)  # valid odometry, but the world is not known: still zero
    feed.flush()
    assert not _nonzero(feed.wrenches[-1][1])
    pub.publish(_markers(2))
    feed.flush()
    feed.tick(300 * MS, START)
    feed.flush()
    assert len(ctl.controller.obstacles) == 2 and _nonzero(feed.wrenches[-1][1]) and ctl.mode == msgs.MODE_ACTIVE


def test_an_exception_in_a_callback_is_caught_counted_and_answered_by_zero(context, monkeypatch):
    ctl = controller_node(context)
    feed = Feeder(context, ctl)
    feed.tick(100 * MS, START)
    feed.flush()
    assert _nonzero(feed.wrenches[-1][1])

    def broken(state):
        raise RuntimeError("a bug in the command")

    monkeypatch.setattr(ctl.controller, "command", broken)
    for k in range(2, 12):
        feed.tick(k * 100 * MS, START)
    feed.flush()
    assert ctl.callback_errors == 10 and feed.status[-1][ERRORS] == 10
    assert not _nonzero(feed.wrenches[-1][1]) and ctl.mode == msgs.MODE_INVALID
    logged = [w for w in ctl.warnings if "RuntimeError in the odometry callback" in w]
    assert len(logged) == 10 and ctl.warning_counts["error:odometry"] == 10
    monkeypatch.undo()
    feed.tick(1300 * MS, START)
    feed.flush()
    assert _nonzero(feed.wrenches[-1][1]) and ctl.mode == msgs.MODE_ACTIVE


# -- class 14: warnings are bounded -------------------------------------------------------------------


def test_warnings_are_counted_per_kind_and_logged_at_most_once_per_period():
    lines, now = [], [0.0]

    class Logger:
        def warning(self, text):
            lines.append(text)

    log = WarningLog(Logger(), throttle_s=5.0, clock=lambda: now[0])
    for i in range(10_000):
        now[0] = i * 1e-3  # 10 s of a 1 kHz flood
        log.warn("odometry", f"bad odometry {i}")
    log.warn("goal", "bad goal")
    assert log.counts == {"odometry": 10_000, "goal": 1} and log.total == 10_001
    assert len(log.recent) == RECENT and log.recent[-1] == "bad goal"
    assert len(lines) == 3  # t = 0, 5 s and the goal
    assert lines[1].startswith("bad odometry 5000") and "(4999 more like it in the last 5 s)" in lines[1]


# -- class 2: the simulator node ---------------------------------------------------------------------


def test_the_sim_node_clips_an_absurd_wrench_and_survives_a_runaway(context):
    """End to end over DDS: a 1e12 N wrench is clipped (thrusters saturate it); without the thruster
    model the plant runs away, the node stops stepping and stays up."""
    sims = [add(context, SimNode("sim_thr", context=context, parameter_overrides=params(rate_factor=0.0))),
            add(context, SimNode("sim_bare", context=context, parameter_overrides=params(
                rate_factor=0.0, thrusters=False, odometry_topic="/bare/odom", wrench_topic="/bare/wrench",
                obstacles_topic="", publish_clock=False)))]  # fmt: skip
    node = add(context, rclpy.create_node("wrench_probe", context=context))
    pubs = [node.create_publisher(WrenchStamped, s.params.wrench_topic, 10) for s in sims]
    spin_until(context, lambda: all(p.get_subscription_count() for p in pubs), "discovery")
    w = WrenchStamped()
    w.wrench.force.x = 1e12
    for p in pubs:
        p.publish(w)
    spin_until(context, lambda: sims[0].time_ns >= 200 * MS and sims[1].failure is not None, "steps")
    assert np.isfinite(sims[0].state).all() and sims[0].failure is None
    assert any("clipped to +-1e+09" in text for text in sims[0].warnings)
    assert "the model ran away" in sims[1].failure and sims[1].callback_errors == 0
    stopped = sims[1].time_ns
    spin_a_little(context, 20, 0.005)
    assert sims[1].time_ns == stopped and sims[0].time_ns > 200 * MS  # the other node steps on


def test_the_sim_node_refuses_an_absurd_payload_at_start_up(context):
    with pytest.raises(ParameterError, match=r"parameter 'payload_kg' must be <= the vehicle's own mass"):
        SimNode(context=context, parameter_overrides=params(payload_kg=1e9))
    with pytest.raises(ParameterError, match=r"parameter 'extra_buoyancy_n' must lie within"):
        SimNode(context=context, parameter_overrides=params(extra_buoyancy_n=1e12))


# -- class 3, 5 and 12: start-up -----------------------------------------------------------------------


def test_a_goal_inside_an_obstacle_of_the_obstacles_file_starts_with_the_warning(context, tmp_path):
    f = tmp_path / "obs.json"
    f.write_text('[{"type": "sphere", "center": [10.0, 0.0, -50.0], "radius": 2.0}]')
    ctl = controller_node(context, obstacles_file=str(f), obstacles_topic="")
    assert len(ctl.controller.obstacles) == 1 and ctl.controller.goal_in_obstacle
    assert any("inside an obstacle" in w for w in ctl.warnings)


def test_the_obstacles_file_has_the_limits_of_scenario_files(context, tmp_path):
    sphere = '{"type": "sphere", "center": [5, 0, -50], "radius": 1}'
    bomb = "a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(
        f"b{i}: &b{i} [{', '.join(['*a' if i == 0 else f'*b{i - 1}'] * 9)}]\n" for i in range(300))
    big = tmp_path / "big.json"
    with open(big, "wb") as fh:
        fh.truncate(17 << 20)
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    texts = {
        "strings.json": ('[{"type": "sphere", "center": ["5", "0", "-50"], "radius": 1}]',
                         "must be a list of 3 numbers"),
        "bool.json": ('[{"type": "sphere", "center": [5, 0, -50], "radius": true}]', "must be a number"),
        "far.json": ('[{"type": "sphere", "center": [5, 0, -5e5], "radius": 1}]', "within +-100000 m"),
        "deep.json": ("[" * 100 + "]" * 100, "nested too deeply"),
        "dup.json": ('[{"type": "sphere", "type": "sphere", "center": [5, 0, -50], "radius": 1}]', "duplicate key"),
        "many.json": ("[" + ", ".join([sphere] * 5000) + "]", "more than 4096"),
        "bomb.yaml": (bomb, "aliases"),
    }
    cases = {tmp_path / name: words for name, (text, words) in texts.items()}
    for name, (text, _) in texts.items():
        (tmp_path / name).write_text(text)
    cases.update({big: "more than the 16 MiB", fifo: "not a regular file", "/dev/zero": "not a regular file"})
    for path, words in cases.items():
        with pytest.raises(ParameterError) as info:
            ControllerNode(context=context, parameter_overrides=params(obstacles_file=str(path)))
        assert "obstacles_file" in str(info.value) and words in str(info.value) and str(path) in str(info.value)


@pytest.mark.parametrize("name, value, words", [
    ("rate", 1e12, "[0.1, 1000]"), ("rate", 0.01, "[0.1, 1000]"), ("odometry_timeout", 1e9, "(0, 3600]"),
])  # fmt: skip
def test_rates_and_durations_have_ranges(context, name, value, words):
    with pytest.raises(ParameterError, match=f"parameter '{name}'") as info:
        ControllerNode(context=context, parameter_overrides=params(**{name: value}))
    assert words in str(info.value)


# -- class 11 and 12: the command line ---------------------------------------------------------------


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "warp_mppi.ros.cli", *args], capture_output=True, text=True,
                          timeout=WALL_LIMIT, check=False, **kw)  # fmt: skip


def test_cli_flags_are_checked_before_anything_runs(tmp_path):
    existing = tmp_path / "latency.json"
    existing.write_text("{}")
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    for args, words in ((["latency", "--count", "0"], "--count"), (["latency", "--count", "-5"], "--count"),
                        (["latency", "--json", str(existing)], "exists; pass --force"),
                        (["latency", "--json", str(fifo), "--force"], "FIFO, not a regular file"),
                        (["demo", "--duration", "nan"], "--duration"), (["demo", "--duration", "-1"], "--duration"),
                        (["sim", "--rate-factor", "inf"], "--rate-factor"),
                        (["controller", "--params-file", str(fifo)], "configuration file"),
                        (["controller", "--ros-args", "--params-file", "/dev/zero"], "character device")):  # fmt: skip
        r = _cli(*args)
        assert r.returncode == 2 and "Traceback" not in r.stderr, (args, r.stderr)
        assert words in r.stderr.strip().splitlines()[-1]  # the error is one line (after argparse's usage)
    assert existing.read_text() == "{}"


def test_controller_stops_on_sigusr1_with_a_last_zero_wrench(context):
    """SIGUSR1 (as SIGINT, SIGTERM, SIGHUP) ends the controller process with a last zero wrench; bad
    odometry in between does not end it."""
    stops_with_a_last_zero(context, signal.SIGUSR1, lambda k: START if k % 2 else _bad("speed"))
