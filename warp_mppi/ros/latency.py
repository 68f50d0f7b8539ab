"""``warp-mppi-ros latency``: time from an odometry message in to the wrench out, across processes.

A controller node runs in a child process (``warp-mppi-ros controller``, system time); this process
publishes odometry of a vehicle moving along x, one message every 0.12 s (each is a control instant at
the default 10 Hz), waits for the wrench, and reports:

* end to end: from just before ``publish(odometry)`` here to the wrench's arrival here, through DDS
  on loopback both ways (what a vehicle's bus adds on top is not included);
* in the node: from the odometry callback's entry to the wrench published (the status' latency_ms);
* the MPPI command alone (the status' compute_ms).

``--json`` is checked and claimed (:class:`warp_mppi.files.Claim`) before anything is measured, and
written atomically at the end, never over an existing file without ``--force`` (exit 2 otherwise).
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import time

import numpy as np

WARM_UP = 10


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _pct(a) -> dict:
    a = np.asarray(a, dtype=float)
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)), "max": float(np.max(a))}


def main(args) -> int:
    from warp_mppi import files

    claim = None
    if args.json:
        try:
            claim = files.Claim(args.json, overwrite=args.force, what="--json file")
        except (ValueError, FileExistsError) as exc:
            print(f"warp-mppi-ros latency: error: {exc}", file=sys.stderr)
            return 2
    try:
        return _measure(args, claim)
    finally:
        if claim is not None:
            claim.release()


def _measure(args, claim) -> int:
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64MultiArray

    from warp_mppi import files

    from . import messages as msgs
    from ._lib import make_goal

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    cmd = [sys.executable, "-m", "warp_mppi.ros.cli", "controller", "--ros-args",
           "-p", f"samples:={args.samples}", "-p", f"horizon:={args.horizon}", "-p", f"device:={args.device}",
           "-p", "goal:=[10.0, 0.0, -50.0]", "-p", "odometry_timeout:=1000.0"]  # fmt: skip
    child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("warp_mppi_latency_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    arrivals: list[float] = []
    status: list[list[float]] = []
    node.create_subscription(WrenchStamped, "/rexrov/thruster_manager/input_stamped",
                             lambda m: arrivals.append(time.perf_counter()), 10)  # fmt: skip
    node.create_subscription(Float64MultiArray, "/rexrov/mppi/status", lambda m: status.append(list(m.data)), 10)
    odom = node.create_publisher(Odometry, "/rexrov/pose_gt", 10)
    try:
        t0 = time.monotonic()
        while odom.get_subscription_count() == 0 or node.count_publishers("/rexrov/thruster_manager/input_stamped") == 0:
            executor.spin_once(timeout_sec=0.1)
            if child.poll() is not None or time.monotonic() - t0 > 300:
                print(f"warp-mppi-ros latency: the controller did not come up: {child.stderr.read()}", file=sys.stderr)
                return 1
        time.sleep(1.0)  # let the node finish its start-up (it warms the kernels before subscribing)
        end_to_end = []
        for k in range(args.count + WARM_UP):
            x = make_goal([0.05 * k, 0.0, -50.0], twist=(0.5, 0, 0, 0, 0, 0))
            n = len(arrivals)
            stamp = node.get_clock().now().nanoseconds
            msg = msgs.state_to_odometry(x, msgs.time_msg(stamp), "world", "rexrov/base_link")
            t_pub = time.perf_counter()
            odom.publish(msg)
            deadline = time.monotonic() + 10.0
            while len(arrivals) == n and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.01)
            if len(arrivals) == n:
                print(f"warp-mppi-ros latency: no wrench for odometry {k}", file=sys.stderr)
                return 1
            if k >= WARM_UP:
                end_to_end.append((arrivals[n] - t_pub) * 1e3)
            while time.perf_counter() - t_pub < 0.12:
                executor.spin_once(timeout_sec=0.01)
        rows = [s for s in status[WARM_UP:] if s[0] == msgs.MODE_ACTIVE]
        i_lat, i_cmp = msgs.STATUS_FIELDS.index("latency_ms"), msgs.STATUS_FIELDS.index("compute_ms")
        result = {
            "machine": _cpu_model(), "cores": os.cpu_count(), "device": args.device, "samples": args.samples,
            "horizon": args.horizon, "count": len(end_to_end), "end_to_end_ms": _pct(end_to_end),
            "in_node_ms": _pct([r[i_lat] for r in rows]), "command_ms": _pct([r[i_cmp] for r in rows]),
        }  # fmt: skip
        print(f"{result['machine']} ({result['cores']} cores), {args.device}, K = {args.samples}, T = {args.horizon}, "
              f"{len(end_to_end)} odometry messages")  # fmt: skip
        for key, label in (("end_to_end_ms", "odometry published -> wrench received (two processes, loopback)"),
                           ("in_node_ms", "odometry callback -> wrench published (in the node)"),
                           ("command_ms", "MPPIController.command alone")):  # fmt: skip
            r = result[key]
            print(f"  {label}: median {r['median']:.2f} ms, p99 {r['p99']:.2f} ms, max {r['max']:.2f} ms")
        if claim is not None:
            files.write_text(claim.path, files.strict_json(result) + "\n", overwrite=args.force)
        return 0
    finally:
        child.send_signal(2)  # SIGINT: the node publishes its zero wrench and exits
        try:
            child.wait(timeout=30)
        except subprocess.TimeoutExpired:
            child.kill()
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
