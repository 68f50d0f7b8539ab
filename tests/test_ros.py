"""ROS 2 nodes (warp_mppi.ros): closed loop on loopback, safety, parameters, library equivalence.

Needs the ros2 extra (``pip install ".[ros2]"``) or a sourced ROS 2; skipped where rclpy is absent.
Every node of a test runs in this process on one executor, on simulated time published by the test
or the simulator node, so nothing depends on the machine's speed. DDS discovery is kept on loopback
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and each test has its own context and domain.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

# Read by rclpy.init (here and in the child processes): DDS discovery on the loopback interface only.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry, Path
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, Float64MultiArray

from warp_mppi import frames
from warp_mppi.ros import messages as msgs
from warp_mppi import load
from warp_mppi.control import MPPIConfig, MPPIController
from warp_mppi.obstacles import Cylinder, Sphere
from warp_mppi.reference import Path as ReferencePath
from warp_mppi.sim import Simulator
from warp_mppi.state import make_goal
from warp_mppi.ros.controller_node import ControllerNode
from warp_mppi.ros.params import ParameterError
from warp_mppi.ros.sim_node import SimNode

DOMAIN = 1 + os.getpid() % 100  # a domain of its own for this test process
WALL_LIMIT = 300.0  # s: only a guard against a hang, never a pass criterion
START = make_goal([0.0, 0.0, -50.0])
GOAL = [10.0, 0.0, -50.0]


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    nodes, executor = [], SingleThreadedExecutor(context=ctx)
    ctx.test_nodes, ctx.executor = nodes, executor
    yield ctx
    executor.shutdown()
    for n in reversed(nodes):
        n.destroy_node()
    ctx.try_shutdown()


def add(ctx, node):
    ctx.test_nodes.append(node)
    ctx.executor.add_node(node)
    return node


def spin_until(ctx, cond, what: str) -> None:
    t0 = time.monotonic()
    while not cond():
        ctx.executor.spin_once(timeout_sec=0.05)
        if time.monotonic() - t0 > WALL_LIMIT:
            raise AssertionError(f"timed out waiting for {what}")


def spin_a_little(ctx, n: int = 4, timeout: float = 0.001) -> None:
    """Run what is ready (delivery in one process is immediate; the timeout only bounds idle waits)."""
    for _ in range(n):
        ctx.executor.spin_once(timeout_sec=timeout)


def params(**kw):
    return [Parameter(k, value=v) for k, v in kw.items()]


def controller_node(ctx, **kw):
    base = {"use_sim_time": True, "samples": 300, "horizon": 15, "goal": GOAL}
    base.update(kw)
    return add(ctx, ControllerNode(context=ctx, parameter_overrides=params(**base)))


class Feeder:
    """A test node: publishes /clock and odometry, records wrenches, thrusts, plans and status."""

    def __init__(self, ctx, ctl: ControllerNode):
        self.ctx, self.ctl = ctx, ctl
        self.node = add(ctx, rclpy.create_node("feeder", context=ctx))
        p = ctl.params
        self.clock = self.node.create_publisher(Clock, "/clock", 10)
        self.odom = self.node.create_publisher(Odometry, p.odometry_topic, 10)
        self.goal = self.node.create_publisher(PoseStamped, p.goal_topic, 10)
        self.wrenches: list[tuple[int, np.ndarray]] = []
        self.thrusts: dict[int, list[float]] = {i: [] for i in range(6)}
        self.status: list[list[float]] = []
        self.plans: list[Path] = []
        n = self.node
        n.create_subscription(WrenchStamped, p.wrench_topic,
                              lambda m: self.wrenches.append((msgs.stamp_ns(m.header.stamp), msgs.wrench_from_msg(m))), 10)
        for i in range(6):
            n.create_subscription(Float64, f"{p.thruster_topic_prefix}{i}/input",
                                  lambda m, i=i: self.thrusts[i].append(m.data), 10)
        n.create_subscription(Float64MultiArray, p.status_topic, lambda m: self.status.append(list(m.data)), 10)
        n.create_subscription(Path, p.plan_topic, self.plans.append, 10)  # fmt: skip
        spin_until(ctx, lambda: self.odom.get_subscription_count() > 0 and n.count_publishers(p.wrench_topic) > 0,
                   "discovery")  # fmt: skip

    def tick(self, t_ns: int, state=None, frame="world") -> None:
        """Publish /clock at t (and odometry of ``state`` stamped t) and let the controller handle them."""
        self.clock.publish(Clock(clock=msgs.time_msg(t_ns)))
        spin_until(self.ctx, lambda: self.ctl.get_clock().now().nanoseconds == t_ns, "the clock")
        if state is not None:
            count = self.ctl.odometry_count
            self.odom.publish(msgs.state_to_odometry(state, msgs.time_msg(t_ns), frame, "rexrov/base_link"))
            spin_until(self.ctx, lambda: self.ctl.odometry_count > count, "odometry")
        spin_a_little(self.ctx)

    def flush(self) -> None:
        spin_a_little(self.ctx, 20, 0.005)

    def send_goal(self, position, frame="world") -> None:
        m = PoseStamped()
        m.header.frame_id = frame
        m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in position)
        m.pose.orientation.w = 1.0
        self.goal.publish(m)
        self.flush()


# -- the closed loop ---------------------------------------------------------------------------------


def test_closed_loop_reaches_forward_goal(context):
    """Simulator node + controller node in one process, lockstep on simulated time: (0,0,-50) to
    (10,0,-50) within 0.2 m in 40 s, and the same trajectory as the library's own loop."""
    K, T, seconds = 800, 25, 40.0
    sim = add(context, SimNode(context=context, parameter_overrides=params(
        scenario="forward", rate_factor=0.0, lockstep_period=0.1)))  # fmt: skip
    ctl = add(context, ControllerNode(context=context, parameter_overrides=params(
        use_sim_time=True, samples=K, horizon=T, goal=GOAL, seed=0)))  # fmt: skip
    t0 = time.perf_counter()
    spin_until(context, lambda: sim.time_ns >= int(seconds * 1e9), "40 s of simulated time")
    wall = time.perf_counter() - t0
    dist = float(np.linalg.norm(sim.state[:3] - GOAL))
    print(f"\nROS closed loop K={K} T={T}: {seconds:g} s simulated in {wall:.1f} s wall, final distance {dist:.4f} m")
    assert dist < 0.2
    assert sim.lockstep_timeouts == 0 and not sim.warnings and not ctl.warnings
    assert ctl.commands == int(seconds / 0.1)

    # The library's loop with the same controller and plant: the nodes add no change of their own.
    lib = MPPIController(MPPIConfig(samples=K, horizon=T, seed=0), load("rexrov2", variant="controller"),
                         make_goal(GOAL))  # fmt: skip
    plant = Simulator(load("rexrov2", variant="plant", buoyancy="neutral"))
    plant.reset(START)
    x = START
    for _ in range(int(seconds / 0.1)):
        x = plant.step(lib.command(x), 0.1)[0]
    np.testing.assert_allclose(sim.state, x, atol=1e-5)


def test_demo_command_runs(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN + 100))
    r = subprocess.run(
        [sys.executable, "-m", "warp_mppi.ros.cli", "demo", "--duration", "3", "--rate-factor", "0", "--lockstep",
         "0.1", "--samples", "200", "--horizon", "10"],
        capture_output=True, text=True, timeout=WALL_LIMIT, env=env, cwd=tmp_path, check=False,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "done at t = 3.0 s" in r.stdout


# -- equivalence with the library --------------------------------------------------------------------


def test_node_command_equals_library_command(context):
    ctl = controller_node(context, samples=500, horizon=20, seed=3, odometry_timeout=100.0)
    feed = Feeder(context, ctl)
    lib = MPPIController(MPPIConfig(samples=500, horizon=20, seed=3), load("rexrov2", variant="controller"),
                         make_goal(GOAL))  # fmt: skip
    rng = np.random.default_rng(1)
    for k in range(3):  # three commands: the warm-started plan evolves the same way too
        x = START.copy()
        x[:3] += rng.normal(size=3)
        x[7:] = rng.normal(size=6) * 0.2
        n = len(feed.wrenches)
        feed.tick((k + 1) * 100_000_000, x)
        spin_until(context, lambda n=n, k=k: len(feed.wrenches) > n and min(map(len, feed.thrusts.values())) > k,
                   "commands")  # fmt: skip
        u = lib.command(x)
        np.testing.assert_allclose(feed.wrenches[-1][1], u, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose([feed.thrusts[i][k] for i in range(6)], lib.vehicle.thrusters.allocate(u, "clip"),
                                   rtol=1e-6, atol=1e-6)  # fmt: skip
    spin_until(context, lambda: len(feed.plans) == 3 and len(feed.status) == 3, "plans and status")
    assert len(feed.plans[-1].poses) == 21
    np.testing.assert_allclose([feed.plans[-1].poses[-1].pose.position.x], [lib.predict(x)[-1, 0]], atol=1e-5)
    status = feed.status[-1]
    assert len(status) == len(msgs.STATUS_FIELDS) and status[0] == msgs.MODE_ACTIVE
    assert status[1] == pytest.approx(lib.info.ess, rel=1e-6)
    assert ctl.warnings == []


def test_path_topic_is_followed_and_one_in_another_frame_refused(context):
    ctl = controller_node(context, goal=[], path_speed=0.3, odometry_timeout=100.0)
    feed = Feeder(context, ctl)
    pub = feed.node.create_publisher(Path, ctl.params.path_topic, 10)
    spin_until(context, lambda: pub.get_subscription_count() > 0, "path discovery")
    corners = [[0.0, 0.0, -50.0], [0.0, 0.0, -50.0], [4.0, 0.0, -50.0], [4.0, 3.0, -50.0]]  # a repeated pose
    m = msgs.path_msg(np.array([make_goal(c) for c in corners]), 0, 0.1, "map")
    pub.publish(m)
    feed.flush()
    assert "path refused" in ctl.warnings[-1] and "'map'" in ctl.warnings[-1]
    assert ctl.controller.reference is None
    m.header.frame_id = "world"
    pub.publish(m)
    feed.flush()
    ref = ctl.controller.reference
    assert ref.speed == 0.3 and ref.points.tolist() == corners[1:]  # the repeat dropped
    lib = MPPIController(ctl.config, load("rexrov2", variant="controller"), make_goal(GOAL))
    lib.set_path(ReferencePath(corners[1:], speed=0.3))
    for k in range(2):
        n = len(feed.wrenches)
        feed.tick((k + 1) * 100_000_000, START)
        spin_until(context, lambda n=n: len(feed.wrenches) > n, "commands")
        np.testing.assert_allclose(feed.wrenches[-1][1], lib.command(START), rtol=1e-6, atol=1e-6)
    m.poses = m.poses[:1]
    pub.publish(m)
    feed.flush()
    assert "fewer than 2 distinct points" in ctl.warnings[-1]
    feed.send_goal(corners[-1])  # a goal at the path's end still ends the path
    assert ctl.controller.reference is None


# -- safety ------------------------------------------------------------------------------------------


def _nonzero(w) -> bool:
    return bool(np.any(w != 0.0))


def test_stale_odometry_publishes_zero_then_recovers(context):
    ctl = controller_node(context)
    feed = Feeder(context, ctl)
    ms = 1_000_000
    t = 0
    for episode in (1, 2):
        for _ in range(50):  # 0.5 s of valid odometry at 100 Hz
            t += 10 * ms
            feed.tick(t, START)
        feed.flush()
        assert _nonzero(feed.wrenches[-1][1]) and ctl.mode == msgs.MODE_ACTIVE
        n = len(feed.wrenches)
        for _ in range(100):  # 1 s without odometry; the clock goes on
            t += 10 * ms
            feed.tick(t)
        feed.flush()
        late = feed.wrenches[n:]
        assert late and all(not _nonzero(w) for _, w in late)
        assert len(late) >= 4  # zero at the control rate once odometry_timeout (0.5 s) has passed
        assert ctl.mode == msgs.MODE_STALE
        assert len(ctl.warnings) == episode and "no valid odometry" in ctl.warnings[-1]  # once per episode
        t += 10 * ms
        feed.tick(t, START)  # odometry returns: control resumes on its own
        feed.flush()
        assert _nonzero(feed.wrenches[-1][1]) and ctl.mode == msgs.MODE_ACTIVE


def test_nan_odometry_publishes_zero_then_recovers(context):
    ctl = controller_node(context)
    feed = Feeder(context, ctl)
    bad = START.copy()
    bad[0] = np.nan
    ms = 1_000_000
    t = 0
    for _ in range(30):
        t += 10 * ms
        feed.tick(t, START)
    feed.flush()
    assert _nonzero(feed.wrenches[-1][1])
    n = len(feed.wrenches)
    for _ in range(80):  # 0.8 s of NaN positions
        t += 10 * ms
        feed.tick(t, bad)
    feed.flush()
    late = feed.wrenches[n:]
    assert len(late) >= 7 and all(not _nonzero(w) for _, w in late)
    assert ctl.mode in (msgs.MODE_INVALID, msgs.MODE_STALE)
    assert len(ctl.warnings) == 1 and "non-finite position" in ctl.warnings[0]
    t += 10 * ms
    feed.tick(t, START)
    feed.flush()
    assert _nonzero(feed.wrenches[-1][1]) and ctl.mode == msgs.MODE_ACTIVE
    # odometry in another frame is refused the same way
    for _ in range(20):
        t += 10 * ms
        feed.tick(t, START, frame="odom")
    feed.flush()
    assert not _nonzero(feed.wrenches[-1][1]) and "frame_id 'odom'" in ctl.warnings[-1]


def test_goal_in_another_frame_is_refused(context):
    ctl = controller_node(context, goal=[])
    feed = Feeder(context, ctl)
    feed.tick(10_000_000, START)
    feed.flush()
    assert not _nonzero(feed.wrenches[-1][1]) and ctl.mode == msgs.MODE_IDLE  # no goal yet: zero
    feed.send_goal([5.0, 1.0, -50.0], frame="map")
    assert "goal refused" in ctl.warnings[-1] and "'map'" in ctl.warnings[-1]
    feed.tick(200_000_000, START)
    feed.flush()
    assert not _nonzero(feed.wrenches[-1][1])
    feed.send_goal([5.0, 1.0, -50.0])
    np.testing.assert_allclose(ctl.controller.goal[:3], [5.0, 1.0, -50.0])
    feed.tick(300_000_000, START)
    feed.flush()
    assert _nonzero(feed.wrenches[-1][1]) and ctl.mode == msgs.MODE_ACTIVE


def stops_with_a_last_zero(context, sig, odometry) -> None:
    """Start a controller process, feed it ``odometry(k)`` (state of message k) until it commands a
    non-zero wrench, send ``sig``: it must exit 0 with a zero wrench as its last command."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN))
    proc = subprocess.Popen(
        [sys.executable, "-m", "warp_mppi.ros.cli", "controller", "--ros-args", "-p", "samples:=200",
         "-p", "horizon:=10", "-p", "goal:=[10.0, 0.0, -50.0]", "-p", "odometry_timeout:=1000.0"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        node = add(context, rclpy.create_node(f"probe_{int(sig)}", context=context))
        got = []
        node.create_subscription(WrenchStamped, "/rexrov/thruster_manager/input_stamped",
                                 lambda m: got.append(msgs.wrench_from_msg(m)), 10)  # fmt: skip
        odom = node.create_publisher(Odometry, "/rexrov/pose_gt", 10)
        t0, k = time.monotonic(), 0
        while not (got and _nonzero(got[-1])):
            k += 1
            odom.publish(msgs.state_to_odometry(odometry(k), msgs.time_msg(k * 200_000_000), "world", "rexrov/base_link"))
            spin_a_little(context, 20)
            assert proc.poll() is None, proc.communicate()[1]
            assert time.monotonic() - t0 < WALL_LIMIT
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
        spin_until(context, lambda: not _nonzero(got[-1]), "the last zero wrench")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def test_shutdown_publishes_a_last_zero_wrench(context):
    """A controller process stopped with SIGINT publishes a zero wrench after its commands."""
    stops_with_a_last_zero(context, signal.SIGINT, lambda k: START)


# -- parameters --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, value, words",
    [
        ("samples", 0, ">= 1"),
        ("samples", "many", "integer"),
        ("horizon", 2.5, "integer"),
        ("rate", -10.0, "[0.1, 1000]"),
        ("device", "gpu", "cpu"),
        ("preset", "fastest", "default"),
        ("goal", [1.0, 2.0], "3 or 7"),
        ("frame_convention", "nwu", "ned_frd"),
        ("odometry_timeout", 0.0, "(0, 3600]"),
        ("thruster_topic_prefix", "/rexrov/thrusters/", "invalid topic"),
        ("wrench_topic", "bad topic", "topic"),
        ("obstacles_file", "/nonexistent/obstacles.json", "cannot be read"),
        ("vehicle", "submarine", "vehicle"),
        ("samles", 500, "is not a parameter"),
    ],
)
def test_controller_refuses_bad_parameters(context, name, value, words):
    with pytest.raises(ParameterError) as exc:
        ControllerNode(context=context, parameter_overrides=params(**{name: value}))
    assert name in str(exc.value) and words in str(exc.value)


@pytest.mark.parametrize(
    "name, value, words",
    [
        ("odometry_rate", 30.0, "[50, 10000]"),
        ("odometry_rate", 70.0, "multiple of physics_dt"),
        ("lockstep_period", 0.015, "multiple"),
        ("scenario", "sideways", "scenario"),
        ("buoyancy", "heavy", "buoyancy"),
        ("thruster_health", [1.0, 1.0, 1.0, 1.0, 1.0, 2.0], "[0, 1]"),
        ("input", "joystick", "wrench"),
        ("use_sim_time", True, "publishes the clock"),
    ],
)
def test_sim_refuses_bad_parameters(context, name, value, words):
    with pytest.raises(ParameterError) as exc:
        SimNode(context=context, parameter_overrides=params(**{name: value}))
    assert name in str(exc.value) and words in str(exc.value)


def test_cli_refuses_bad_parameter_with_status_2(tmp_path):
    yaml_file = tmp_path / "params.yaml"
    yaml_file.write_text("warp_mppi_controller:\n  ros__parameters:\n    horizon: 0\n")
    for extra in (["--ros-args", "-p", "samples:=0"], ["--params-file", str(yaml_file)]):
        r = subprocess.run([sys.executable, "-m", "warp_mppi.ros.cli", "controller", *extra],
                           capture_output=True, text=True, timeout=WALL_LIMIT, check=False)  # fmt: skip
        assert r.returncode == 2
        assert ("parameter 'samples'" if "samples:=0" in extra else "parameter 'horizon'") in r.stderr
        assert "Traceback" not in r.stderr


def test_demo_with_a_missing_device_is_one_line():
    """The controller node is made first: no node's start-up line comes before the error."""
    r = subprocess.run([sys.executable, "-m", "warp_mppi.ros.cli", "demo", "--device", "cuda:99", "--duration", "1"],
                       capture_output=True, text=True, timeout=WALL_LIMIT, check=False)  # fmt: skip
    assert r.returncode == 2
    assert len(r.stderr.splitlines()) == 1 and "cuda:99" in r.stderr, r.stderr


# -- conversions -------------------------------------------------------------------------------------


def test_ned_frd_mapping():
    # heading east in NED (yaw +90 deg about down) is heading east in ENU (yaw 0): the same physical pose
    q_ned = np.array([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])
    x = frames.state_from_ned_frd([1.0, 2.0, 3.0], q_ned, [1.0, 0.5, 0.2, 0.1, 0.2, 0.3])
    np.testing.assert_allclose(x[:3], [2.0, 1.0, -3.0])
    np.testing.assert_allclose(np.abs(x[3:7]), [0.0, 0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(x[7:], [1.0, -0.5, -0.2, 0.1, -0.2, -0.3])
    rng = np.random.default_rng(0)
    for _ in range(10):  # a body vector seen in the world is the same physical vector either way
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        v_frd = rng.normal(size=3)
        r_enu = frames.quat_to_matrix(frames.flip_attitude(q))
        np.testing.assert_allclose(r_enu @ frames.flip_body(v_frd), frames.flip_world(frames.quat_to_matrix(q) @ v_frd),
                                   atol=1e-12)  # fmt: skip
        back = frames.flip_attitude(frames.flip_attitude(q))  # the mapping is its own inverse
        np.testing.assert_allclose(back * np.sign(back[3]), q * np.sign(q[3]), atol=1e-12)


def test_world_twist_is_rotated_into_the_body():
    yaw = np.pi / 2  # facing +y (north): a world velocity along +y is a forward (surge) velocity
    m = msgs.state_to_odometry(make_goal([0, 0, -50], [0, 0, np.sin(yaw / 2), np.cos(yaw / 2)],
                                         [0.0, 1.0, 0.0, 0.0, 0.0, 0.5]), msgs.time_msg(0), "world", "b")  # fmt: skip
    x, problem = msgs.odometry_to_state(m, twist_in_world=True)
    assert problem is None
    np.testing.assert_allclose(x[7:], [1.0, 0.0, 0.0, 0.0, 0.0, 0.5], atol=1e-12)


def test_obstacle_markers_round_trip():
    obs = [Cylinder([5.0, 1.0, -65.0], [5.0, 1.0, -45.0], 1.0), Cylinder([10.0, -6.0, -50.0], [10.0, 6.0, -50.0], 1.5),
           Sphere([3.0, 2.0, -40.0], 0.7)]  # fmt: skip
    back, problems = msgs.markers_to_obstacles(msgs.obstacles_to_markers(obs, "world", msgs.time_msg(0)), "world")
    assert problems == []
    for got, want in zip(msgs.obstacle_key(back), msgs.obstacle_key(obs), strict=True):
        assert got[0] == want[0]
        np.testing.assert_allclose(got[1:], want[1:], atol=1e-9)
    _, problems = msgs.markers_to_obstacles(msgs.obstacles_to_markers(obs, "map", msgs.time_msg(0)), "world")
    assert len(problems) == 3


def test_obstacles_from_the_simulator_and_from_a_file(context, tmp_path):
    """The simulator publishes its scenario's obstacles; the controller takes them from the topic, or
    from obstacles_file (JSON or YAML)."""
    sim = add(context, SimNode(context=context, parameter_overrides=params(scenario="obstacles", rate_factor=0.0,
                                                                            lockstep_period=0.1)))  # fmt: skip
    ctl = controller_node(context, goal=[15.0, 0.0, -50.0])
    spin_until(context, lambda: len(ctl.controller.obstacles) == 2, "the obstacles")  # re-sent once a (wall) second
    for got, want in zip(msgs.obstacle_key(ctl.controller.obstacles), msgs.obstacle_key(sim.obstacles), strict=True):
        np.testing.assert_allclose(got[1:], want[1:], atol=1e-9)
    (tmp_path / "obs.json").write_text('[{"type": "sphere", "center": [5, 0, -50], "radius": 1.5}]')
    (tmp_path / "obs.yaml").write_text("obstacles:\n  - {type: cylinder, p1: [5, 1, -65], p2: [5, 1, -45], radius: 1}\n")
    for name, kind in (("obs.json", Sphere), ("obs.yaml", Cylinder)):
        node = add(context, ControllerNode(f"ctl_{kind.__name__}", context=context, parameter_overrides=params(
            samples=100, horizon=10, obstacles_file=str(tmp_path / name), obstacles_topic="")))  # fmt: skip
        assert len(node.controller.obstacles) == 1 and isinstance(node.controller.obstacles[0], kind)
    (tmp_path / "bad.json").write_text('[{"type": "cube", "size": 1}]')
    with pytest.raises(ParameterError, match="obstacles_file.*'cylinder', 'sphere' or 'mesh'"):
        ControllerNode(context=context, parameter_overrides=params(obstacles_file=str(tmp_path / "bad.json")))


def test_the_controller_node_takes_an_mppi_configuration_file(context, tmp_path):
    """config_file (warp-mppi tune's best.yaml) changes the preset; the node's own parameters win over it."""
    f = tmp_path / "best.yaml"
    f.write_text("temperature: 0.05\nsamples: 300\nnoise_correlation: 0.5\nstate_weights: [1, 1, 1, 1, 0, 0, 0, 0, 0, 0]\n")
    node = add(context, ControllerNode("ctl_tuned", context=context, parameter_overrides=params(
        samples=100, horizon=10, config_file=str(f), obstacles_topic="")))  # fmt: skip
    cfg = node.controller.config
    assert (cfg.temperature, cfg.samples, cfg.noise_correlation, cfg.state_weights[:5]) == (0.05, 100, 0.5, (1, 1, 1, 1, 0))
    f.write_text("temperature: cold\n")
    with pytest.raises(ParameterError, match="config_file.*best.yaml: key 'temperature'"):
        ControllerNode(context=context, parameter_overrides=params(config_file=str(f)))


# -- the thruster space and thruster health ------------------------------------------------------------


def test_thruster_space_node_sends_its_planned_thrusts_and_takes_health_on_a_topic(context):
    # the BlueROV2 Heavy (8 thrusters, two six-vector slots); the feeder listens to thrusters 0-5
    ctl = controller_node(context, samples=200, horizon=10, seed=2, odometry_timeout=100.0, action_space="thrusters",
                          vehicle="bluerov2-heavy", goal=[1.0, 0.0, -50.0])  # fmt: skip
    feed = Feeder(context, ctl)
    health = feed.node.create_publisher(Float64MultiArray, ctl.params.thruster_health_topic, 10)
    spin_until(context, lambda: health.get_subscription_count() > 0, "discovery of the health topic")
    told = [1.0, 1.0, 0.0, 1.0, 0.5, 1.0, 1.0, 0.0]
    health.publish(Float64MultiArray(data=told))
    feed.flush()
    np.testing.assert_array_equal(ctl.controller.thruster_health, told)
    refused = ctl.refused_messages
    health.publish(Float64MultiArray(data=[1.0] * 6))  # one per thruster, or refused
    health.publish(Float64MultiArray(data=[1.0] * 7 + [1.5]))
    feed.flush()
    assert ctl.refused_messages == refused + 2 and ctl.controller.thruster_health[2] == 0.0
    x = START.copy()
    x[7] = 0.05
    feed.tick(100_000_000, x)
    spin_until(context, lambda: min(map(len, feed.thrusts.values())) > 0 and feed.status, "thrusts and status")
    np.testing.assert_allclose([feed.thrusts[i][-1] for i in range(6)], ctl.controller.thruster_command[:6], atol=1e-9)
    status = dict(zip(msgs.STATUS_FIELDS, feed.status[-1]))
    assert [status[f"thruster_health_{i}"] for i in range(8)] == told
    assert np.isnan(status["thruster_health_8"])


def test_sim_thruster_input_goes_to_the_thrusters_as_it_is(context):
    """The simulator's thruster input: its body command is the allocation matrix times the thrusts, and
    each thrust reaches its thruster as sent."""
    sim = add(context, SimNode(context=context, parameter_overrides=params(input="thrusters", rate_factor=0.0,
                                                                            lockstep_period=0.1)))  # fmt: skip
    node = add(context, rclpy.create_node("thruster_probe", context=context))
    pubs = [node.create_publisher(Float64, f"/rexrov/thrusters/id_{i}/input", 10) for i in range(6)]
    spin_until(context, lambda: all(p.get_subscription_count() for p in pubs), "discovery")
    f = np.array([100.0, -50.0, 20.0, 0.0, 300.0, -300.0])  # not a wrench that pinv allocation gives back
    for p, v in zip(pubs, f):
        p.publish(Float64(data=float(v)))
    spin_until(context, lambda: sim.time_ns >= 100_000_000, "a lockstep period")  # all six arrived: it went on
    np.testing.assert_allclose(sim.command, sim.vehicle.thrusters.allocation_matrix @ f)
    spin_until(context, lambda: sim.time_ns >= 200_000_000, "two lockstep periods")
    ratio = sim.sim.thrusts[0][f != 0] / f[f != 0]  # delivered as sent, each through the same 0.05 s lag
    assert np.allclose(ratio, ratio[0], rtol=1e-4) and ratio[0] > 0.9, ratio
