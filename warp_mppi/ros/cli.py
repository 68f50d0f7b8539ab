"""``warp-mppi-ros``: the controller node, the simulator node, a one-command demo and a latency probe.

    warp-mppi-ros controller [--params-file FILE] [--ros-args ...]
    warp-mppi-ros sim [--params-file FILE] [--scenario NAME|FILE] [--rate-factor X] [--lockstep S] [--ros-args ...]
    warp-mppi-ros demo [--scenario forward] [--duration S] [--rate-factor X] [--lockstep S] [--samples K] ...
    warp-mppi-ros latency [--samples 2000] [--count 300] [--device cpu]

Bad parameters print one line naming the parameter and exit with status 2. Only a signal stops a
node: SIGINT, SIGTERM, SIGHUP, SIGUSR1, SIGUSR2 or SIGALRM (the signals of
:data:`warp_mppi.files.SIGNALS`); the controller then publishes a last zero wrench. An exception out
of the executor (rclpy's own, as the callbacks catch theirs) is logged and the node spins on.
Warp's own messages (start-up banner, kernel compilation, CUDA driver notices) are hidden
unless ``-v`` is given.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading


def _split(argv: list[str]) -> tuple[list[str], list[str]]:
    """(our options, everything from the first --ros-args on)."""
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        return argv[:i], argv[i:]
    return argv, []


def _number(kind: type, low: float, high: float, *, strict: bool = False):
    """An argparse type: ``kind`` (int or float), finite, in [low, high] ((low, high] with ``strict``)."""
    what = f"{'an integer' if kind is int else 'a finite number'} {'>' if strict else '>='} {kind(low)} and <= {kind(high)}"

    def parse(text: str):
        try:
            v = kind(text)
        except (ValueError, OverflowError):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not math.isfinite(v) or not (v > low if strict else v >= low) or v > high:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text}")
        return v

    return parse


_DURATION = _number(float, 0.0, 1e6, strict=True)  # s
_RATE_FACTOR = _number(float, 0.0, 1e3)  # 0 = as fast as possible
_LOCKSTEP = _number(float, 0.0, 1e3)  # s, 0 = off
_SAMPLES = _number(int, 1, 1 << 22)
_HORIZON = _number(int, 1, 4096)
_COUNT = _number(int, 1, 1_000_000)


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line (``warp-mppi-ros: error: ...``), exit status 2."""

    def error(self, message):
        print(f"warp-mppi-ros: error: {message}", file=sys.stderr)
        sys.exit(2)


def _parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="warp-mppi-ros", description="warp_mppi ROS 2 nodes")
    ap.add_argument("-v", "--verbose", action="store_true",
                    help="show Warp's own messages (start-up banner, kernel compilation, CUDA driver notices)")  # fmt: skip
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)
    c = sub.add_parser("controller", help="the MPPI controller node (parameters: --params-file, --ros-args -p)")
    c.add_argument("--params-file", help="ROS parameter YAML file")
    s = sub.add_parser("sim", help="the plant simulator node, publishing /clock and odometry")
    s.add_argument("--params-file", help="ROS parameter YAML file")
    s.add_argument("--scenario", help="scenario name or JSON file (parameter scenario)")
    s.add_argument("--rate-factor", type=_RATE_FACTOR, help="simulated seconds per wall second, 0 = as fast as possible")
    s.add_argument("--lockstep", type=_LOCKSTEP, metavar="S", help="wait for the command every S simulated seconds")
    d = sub.add_parser("demo", help="simulator + controller in one process, sending the scenario's goals")
    d.add_argument("--params-file", help="ROS parameter YAML file (sections warp_mppi_controller, warp_mppi_sim)")
    d.add_argument("--scenario", default="forward", help="scenario name or JSON file (default forward)")
    d.add_argument("--duration", type=_DURATION, help="simulated seconds (default: the scenario's)")
    d.add_argument("--rate-factor", type=_RATE_FACTOR, default=1.0, help="simulated seconds per wall second (0 = max)")
    d.add_argument("--lockstep", type=_LOCKSTEP, default=0.0, metavar="S", help="deterministic lockstep period (s)")
    d.add_argument("--samples", type=_SAMPLES, help="MPPI samples K")
    d.add_argument("--horizon", type=_HORIZON, help="MPPI horizon T")
    d.add_argument("--device", default="cpu", help="Warp device of the controller")
    lt = sub.add_parser("latency", help="odometry-in to wrench-out latency of a controller process")
    lt.add_argument("--samples", type=_SAMPLES, default=2000)
    lt.add_argument("--horizon", type=_HORIZON, default=25)
    lt.add_argument("--device", default="cpu")
    lt.add_argument("--count", type=_COUNT, default=300, help="odometry messages to time (1 ... 1e6)")
    lt.add_argument("--json", help="write the numbers to this file (checked and claimed before measuring)")
    lt.add_argument("--force", action="store_true", help="replace an existing --json file")
    return ap


def _fail(command: str, exc: Exception) -> int:
    print(f"warp-mppi-ros {command}: error: {exc}", file=sys.stderr)
    return 2


class _Stop:
    """The signals of :data:`warp_mppi.files.SIGNALS` set a flag that the spin loop checks (the
    context stays up for the last publish)."""

    def __init__(self):
        self.event = threading.Event()
        self._old = {}

    def __enter__(self):
        from warp_mppi.files import SIGNALS

        if threading.current_thread() is threading.main_thread():
            for sig in SIGNALS:
                self._old[sig] = signal.signal(sig, lambda *_: self.event.set())
        return self

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)


def _init(rcl_args: list[str], command: str):
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    rclpy.init(args=["warp-mppi-ros", *rcl_args], context=context, signal_handler_options=SignalHandlerOptions.NO)
    return context


def _check_params_files(args, rest: list[str]) -> None:
    """Every ROS parameter file (``--params-file``, ours or after ``--ros-args``) is a regular YAML file
    of at most 16 MiB with bounded nesting and aliases and no duplicate keys, before rcl parses it
    (:func:`warp_mppi.files.read_input`); ValueError in one line otherwise."""
    from warp_mppi import files

    paths = [args.params_file] if getattr(args, "params_file", None) else []
    paths += [rest[i + 1] for i, a in enumerate(rest[:-1]) if a == "--params-file"]
    for path in paths:
        files.parse_data(files.read_input(path, "configuration file"), path, "configuration file", yaml_format=True)


def _ros_args(args, rest: list[str], extra: list[str]) -> list[str]:
    out = list(rest)
    if getattr(args, "params_file", None):
        out += ["--ros-args", "--params-file", args.params_file]
    if extra:
        out += ["--ros-args", *extra]
    return out


def _run_node(command: str, args, rest: list[str]) -> int:
    from rclpy.executors import SingleThreadedExecutor

    from .params import ParameterError

    extra = []
    if command == "sim":
        if args.scenario is not None:
            extra += ["-p", f"scenario:={args.scenario}"]
        if args.rate_factor is not None:
            extra += ["-p", f"rate_factor:={float(args.rate_factor)!r}"]
        if args.lockstep is not None:
            extra += ["-p", f"lockstep_period:={float(args.lockstep)!r}"]
    try:
        _check_params_files(args, rest)
        context = _init(_ros_args(args, rest, extra), command)
    except Exception as exc:  # noqa: BLE001 - rcl's argument parser raises several types
        return _fail(command, exc)
    node = None
    try:
        try:
            if command == "controller":
                from .controller_node import ControllerNode

                node = ControllerNode(context=context)
            else:
                from .sim_node import SimNode

                node = SimNode(context=context)
        except ParameterError as exc:
            return _fail(command, exc)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        try:
            with _Stop() as stop:
                while not stop.event.is_set() and context.ok():
                    _spin_once(executor, node)
        finally:
            if command == "controller" and context.ok():
                node.publish_zero_and_flush()
                node.get_logger().info("stopped: last zero wrench published")
        executor.shutdown()
        return 0
    finally:
        if node is not None:
            node.destroy_node()
        context.try_shutdown()


def _spin_once(executor, node, timeout_sec: float = 0.1) -> None:
    """One spin; an exception out of rclpy is logged (throttled) and the loop goes on."""
    try:
        executor.spin_once(timeout_sec=timeout_sec)
    except Exception as exc:  # noqa: BLE001 - only a signal ends a node
        node.get_logger().error(f"{type(exc).__name__} in the executor: {exc}", throttle_duration_sec=5.0)


def _demo(args, rest: list[str]) -> int:
    import numpy as np
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from ..devices import init_warp
    from . import messages as msgs
    from ._lib import get_scenario
    from .controller_node import ControllerNode
    from .params import ParameterError
    from .sim_node import SimNode

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # both nodes are on this machine
    try:
        scenario = get_scenario(args.scenario)
    except (ValueError, TypeError, OSError) as exc:
        return _fail("demo", exc)
    duration = args.duration if args.duration is not None else scenario.duration
    try:
        _check_params_files(args, rest)
        context = _init(_ros_args(args, rest, []), "demo")
    except Exception as exc:  # noqa: BLE001 - as above
        return _fail("demo", exc)
    nodes = []
    try:
        sim_over = [Parameter("scenario", value=args.scenario), Parameter("rate_factor", value=float(args.rate_factor)),
                    Parameter("lockstep_period", value=float(args.lockstep))]  # fmt: skip
        ctl_over = [Parameter("use_sim_time", value=True), Parameter("device", value=args.device),
                    Parameter("rate", value=1.0 / scenario.control_period)]  # fmt: skip
        for name in ("samples", "horizon"):
            if getattr(args, name) is not None:
                ctl_over.append(Parameter(name, value=int(getattr(args, name))))
        init_warp()  # before any node touches Warp: its start-up notices stay quiet (see main)
        try:  # the controller first: a bad controller parameter is then the only line printed
            nodes.append(ControllerNode(context=context, parameter_overrides=ctl_over, strict_parameters=False))
            nodes.append(SimNode(context=context, parameter_overrides=sim_over, strict_parameters=False))
        except ParameterError as exc:
            return _fail("demo", exc)
        ctl, sim = nodes
        sender = Node("warp_mppi_goal_sender", context=context, parameter_overrides=[Parameter("use_sim_time", value=True)])
        nodes.append(sender)
        goal_pub = sender.create_publisher(PoseStamped, ctl.params.goal_topic, 10)
        state = {"i": 0, "x": None, "last_print": -1}

        def on_odom(msg):
            x, problem = msgs.odometry_to_state(msg)
            if problem is None:
                state["x"] = x

        def send_goal():
            i, x = state["i"], state["x"]
            wps = scenario.waypoints
            if x is not None and i < len(wps) - 1 and np.linalg.norm(x[:3] - wps[i][:3]) < scenario.switch_distance:
                state["i"] = i = i + 1
            g = wps[i]
            m = PoseStamped()
            m.header.frame_id = ctl.params.world_frame
            m.header.stamp = sender.get_clock().now().to_msg()
            m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in g[:3])
            o = m.pose.orientation
            o.x, o.y, o.z, o.w = (float(v) for v in g[3:7])
            goal_pub.publish(m)
            t = sim.time_ns / 1e9
            if x is not None and int(t) != state["last_print"]:
                state["last_print"] = int(t)
                info = ctl.controller.info
                print(f"t = {t:6.1f} s  p = ({x[0]:7.3f}, {x[1]:7.3f}, {x[2]:8.3f})  goal {i}: "
                      f"{np.linalg.norm(x[:3] - g[:3]):6.3f} m  ESS {info.ess if info else float('nan'):7.1f}  "
                      f"command {ctl.last_compute_ms:5.1f} ms", flush=True)  # fmt: skip

        sender.create_subscription(Odometry, sim.params.odometry_topic, on_odom, 1)
        sender.create_timer(0.5, send_goal)
        executor = SingleThreadedExecutor(context=context)  # Warp's CPU rollouts use the cores already
        for n in nodes:
            executor.add_node(n)
        with _Stop() as stop:
            while not stop.event.is_set() and context.ok() and sim.time_ns < duration * 1e9 and sim.failure is None:
                _spin_once(executor, ctl)
        ctl.publish_zero_and_flush()
        x, g = sim.state, scenario.waypoints[-1]
        print(f"done at t = {sim.time_ns / 1e9:.1f} s: distance to the last goal {np.linalg.norm(x[:3] - g[:3]):.3f} m, "
              f"{ctl.commands} commands, {len(ctl.warnings)} controller warnings")  # fmt: skip
        executor.shutdown()
        return 0
    finally:
        for n in reversed(nodes):
            n.destroy_node()
        context.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    """Run ``argv`` (default ``sys.argv[1:]``, as the program; then Warp is kept quiet unless ``-v``:
    :func:`warp_mppi.devices.quiet_warp`) and return the exit status."""
    program = argv is None
    argv = list(sys.argv[1:] if argv is None else argv)
    ours, rest = _split(argv)
    args = _parser().parse_args(ours)
    if program:
        from ..devices import quiet_warp

        quiet_warp(verbose=args.verbose)
    try:
        import rclpy  # noqa: F401
    except ImportError:
        return _fail(args.command, RuntimeError(
            "rclpy is not installed: pip install 'warp_mppi[ros2]', or source a ROS 2 installation"))  # fmt: skip
    if args.command in ("controller", "sim"):
        return _run_node(args.command, args, rest)
    if args.command == "demo":
        return _demo(args, rest)
    from .latency import main as latency_main

    return latency_main(args)


if __name__ == "__main__":
    sys.exit(main())
