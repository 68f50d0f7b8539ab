"""``warp-mppi-mavlink``: fly an ArduSub vehicle (a BlueROV2) with the MPPI controller over MAVLink.

    warp-mppi-mavlink --connect udpin:0.0.0.0:14550 --goal-ned 2 0 1 0 [--vehicle bluerov2-heavy]
                      [--mode manual|thrusters --passthrough] [--rate 10] [--arm] ...

Bad arguments, an unreadable file or no HEARTBEAT within --connect-timeout print one line and exit
with status 2. SIGINT / SIGTERM send neutral commands (and a disarm if the bridge armed), then exit
with 130 / 143. docs/ardusub.md has the ArduSub parameters, frames and calibration.
"""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import threading

import numpy as np


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="warp-mppi-mavlink", description="MPPI control of an ArduSub vehicle over MAVLink")
    ap.add_argument("--connect", required=True, help="pymavlink connection string: udpin:0.0.0.0:14550, "
                    "udpout:192.168.2.2:14550, tcp:HOST:PORT or a serial device (/dev/ttyACM0[,BAUD])")
    ap.add_argument("--vehicle", default="bluerov2-heavy", help="built-in vehicle name or vehicle YAML file")
    target = ap.add_mutually_exclusive_group(required=True)
    target.add_argument("--goal-ned", nargs=4, type=float, metavar=("N", "E", "D", "YAW_DEG"),
                        help="goal in ArduSub's local NED frame (m) and heading (deg from north, clockwise)")
    target.add_argument("--path-ned", metavar="FILE", help="a scenario file's path mapping with points in N, E, D "
                        "(heading: 'along' or degrees from north, clockwise)")
    ap.add_argument("--obstacles", metavar="FILE", help="obstacles file (spheres and cylinders, points in world NED)")
    ap.add_argument("--mode", choices=("manual", "thrusters"), default="manual",
                    help="manual: MANUAL_CONTROL in ArduSub's MANUAL mode (default); thrusters: "
                         "RC_CHANNELS_OVERRIDE PWM per thruster (needs --passthrough)")
    ap.add_argument("--passthrough", action="store_true",
                    help="confirm the motor outputs are set to RC pass-through (bypasses ArduSub's arming checks)")
    ap.add_argument("--channels", type=int, nargs="+", default=[1, 2, 3, 4, 5, 6, 7, 8], metavar="CH",
                    help="RC channel of each thruster, in the vehicle file's order (default 1..8)")
    ap.add_argument("--depth-only", action="store_true",
                    help="no horizontal position source: hold depth (VFR_HUD) and heading; x/y are not controlled")
    ap.add_argument("--rate", type=float, default=10.0, help="control rate (Hz, default 10; also the MPPI step)")
    ap.add_argument("--samples", type=int, help="MPPI samples K")
    ap.add_argument("--horizon", type=int, help="MPPI horizon T")
    ap.add_argument("--device", default="cpu", help="Warp device (cpu, cuda, cuda:N)")
    ap.add_argument("--preset", choices=("default", "paper"), default="default")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--config", metavar="FILE", default=None,
                    help="MPPI configuration file (warp-mppi tune's best.yaml): its fields change --preset's; "
                         "--samples, --horizon, --seed, --device and --rate win over it")  # fmt: skip
    ap.add_argument("--arm", action="store_true", help="arm the vehicle (otherwise the bridge never arms)")
    ap.add_argument("--sysid", type=int, default=255, help="our system id; must match ArduSub's SYSID_MYGCS (255)")
    ap.add_argument("--target-system", type=int, default=1, help="the vehicle's system id (SYSID_THISMAV, 1)")
    ap.add_argument("--pilot-gain", type=float,
                    help="ArduSub's JS_GAIN_DEFAULT (default: the vehicle file's ardusub.pilot_gain, else 0.5)")
    ap.add_argument("--throttle-gain", type=float,
                    help="ArduSub's JS_THR_GAIN (default: the vehicle file's ardusub.throttle_gain, else 1.0)")
    ap.add_argument("--stale-after", type=float, default=0.4,
                    help="state older than this (s) sends neutral (default 0.4: neutral within 0.5 s of the last "
                         "state; raise it for a position source slower than 5 Hz)")  # fmt: skip
    ap.add_argument("--connect-timeout", type=float, default=10.0, help="seconds to wait for the vehicle's HEARTBEAT")
    ap.add_argument("--duration", type=float, help="stop after this many seconds (default: until Ctrl-C)")
    return ap


def _ned_path(file: str):
    from ..experiments.scenario import load_path
    from ..frames import flip_world, yaw_ned_to_enu
    from ..reference import Path

    p = load_path(file)
    heading = p.heading if isinstance(p.heading, str) else math.degrees(yaw_ned_to_enu(math.radians(p.heading)))
    return Path(flip_world(p.points), speed=p.speed, heading=heading, corner_radius=p.corner_radius)


def _ned_obstacles(file: str) -> tuple:
    import json
    import pathlib

    import yaml

    from .. import obstacles
    from ..frames import flip_world

    p = pathlib.Path(file)
    if not p.is_file():
        raise ValueError(f"obstacles file {file} cannot be read: {'not a regular file' if p.exists() else 'no such file'}")
    if p.stat().st_size > 16 << 20:
        raise ValueError(f"obstacles file {file} is larger than 16 MiB")
    try:
        text = p.read_text(encoding="utf-8")
        data = json.loads(text) if p.suffix == ".json" else yaml.safe_load(text)
    except (OSError, UnicodeDecodeError, ValueError, yaml.YAMLError) as exc:
        raise ValueError(f"obstacles file {file} cannot be read: {exc}".splitlines()[0]) from None
    if isinstance(data, dict):
        data = data.get("obstacles", [])
    if not isinstance(data, list):
        raise ValueError(f"obstacles file {file} must hold a list of obstacles or a mapping with 'obstacles'")
    out = []
    for i, entry in enumerate(data):
        where = f"obstacles file {file}: obstacles[{i}]"
        if isinstance(entry, dict):
            entry = dict(entry)
            for key in ("center", "p1", "p2"):
                if key in entry:
                    try:
                        entry[key] = flip_world(np.asarray(entry[key], dtype=float)).tolist()
                    except (TypeError, ValueError, IndexError):
                        raise ValueError(f"{where}.{key} must be 3 numbers (N, E, D)") from None
        out.append(obstacles.from_dict(entry, where))
    return tuple(out)


def build(args):
    """(Bridge, config) from parsed arguments; ValueError (one line) for any bad one."""
    from ..vehicles import load
    from ..control import MPPIConfig
    from ..control.mppi import config_file_fields
    from . import ardusub
    from .bridge import Bridge, BridgeConfig

    vehicle = load(args.vehicle)
    model = load(args.vehicle, variant="controller")
    cal = ardusub.Calibration.from_vehicle(vehicle, gain=args.pilot_gain, throttle_gain=args.throttle_gain)
    cfg = BridgeConfig(connect=args.connect, rate=args.rate, mode=args.mode, passthrough=args.passthrough,
                       channels=tuple(args.channels), arm=args.arm, source_system=args.sysid,
                       target_system=args.target_system, stale_after=args.stale_after,
                       connect_timeout=args.connect_timeout, depth_only=args.depth_only, calibration=cal)  # fmt: skip
    if args.depth_only and args.path_ned:
        raise ValueError("--depth-only holds a depth and heading: give --goal-ned (N and E are ignored), not --path-ned")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f"--duration must be > 0 s, got {args.duration}")
    changes = {k: v for k, v in (("samples", args.samples), ("horizon", args.horizon)) if v is not None}
    tuned = config_file_fields(args.config) if args.config else {}
    tuned.pop("dt", None)  # the command period is --rate's
    mppi = MPPIConfig.preset(args.preset, **{**tuned, **changes, "device": args.device, "seed": args.seed})
    path = _ned_path(args.path_ned) if args.path_ned else None
    obs = _ned_obstacles(args.obstacles) if args.obstacles else ()
    return Bridge(cfg, vehicle, model, goal_ned=args.goal_ned, path=path, obstacles_enu=obs, mppi=mppi)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)  # argparse: one usage line and status 2 on bad syntax
    logging.basicConfig(level=logging.INFO, format="warp-mppi-mavlink: %(message)s", stream=sys.stderr)
    if argv is None:
        from ..devices import quiet_warp

        quiet_warp()
    try:
        bridge = build(args)
    except (ValueError, TypeError, OSError) as exc:
        print(f"warp-mppi-mavlink: error: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    got = []

    def on_signal(signum, _frame):
        got.append(signum)
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)} \
        if threading.current_thread() is threading.main_thread() else {}  # fmt: skip
    try:
        try:
            bridge.connect(stop)
        except ConnectionError as exc:
            print(f"warp-mppi-mavlink: error: {exc}", file=sys.stderr)
            return 2
        if not stop.is_set():
            bridge.run(stop, duration=args.duration)
        else:
            bridge.finish()
        lat = np.array(bridge.stats["latency_s"]) * 1e3
        s = bridge.stats
        logging.getLogger("warp_mppi.mavlink").info(
            "stopped: %d commands, %d neutral, %d foreign and %d bad messages dropped%s", s["commands"], s["neutral"],
            s["foreign"], s["bad"], f"; state-to-wire median {np.median(lat):.1f} ms" if lat.size else "")  # fmt: skip
    finally:
        bridge.close()
        for s_, h in old.items():
            signal.signal(s_, h)
    return 128 + got[0] if got else 0


if __name__ == "__main__":
    sys.exit(main())
