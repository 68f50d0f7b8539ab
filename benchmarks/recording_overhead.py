"""Cost of logging one control step to Rerun (64 rollouts by default) against the control step itself.

Usage: python benchmarks/recording_overhead.py [--samples 2000] [--rollouts 64] [--duration 20]
Runs the obstacle scenario once with a recording (to a temporary file) and prints the median time of
MPPIController.command() and of Recorder.log_step(), and their ratio.
"""

import argparse
import pathlib
import tempfile
import time

import numpy as np

from warp_mppi.devices import quiet_warp
from warp_mppi.control import MPPIConfig
from warp_mppi.record import Recorder
from warp_mppi.experiments import get_scenario, make_controller, run


class TimedRecorder(Recorder):
    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.times = []

    def log_step(self, *a, **kw):
        t0 = time.perf_counter()
        super().log_step(*a, **kw)
        self.times.append(time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--rollouts", type=int, default=64)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("-v", "--verbose", action="store_true", help="show Warp's own messages (banner, compilation)")
    args = ap.parse_args()
    quiet_warp(verbose=args.verbose)
    sc = get_scenario("obstacles", duration=args.duration)
    cfg = MPPIConfig(samples=args.samples, state_weights=sc.state_weights, store_rollouts=True)
    with tempfile.TemporaryDirectory() as tmp:
        path = pathlib.Path(tmp) / "bench.rrd"
        with TimedRecorder(path, sc, rollouts=args.rollouts) as rec:
            result = run(sc, make_controller("mppi", sc, config=cfg), recorder=rec)
        size = path.stat().st_size
    cmd = float(np.median(result.compute_ms[5:]))
    log = float(np.median(rec.times[5:])) * 1e3
    print("| K | rollouts logged | command() median ms | log_step() median ms | log / command | file MB/min |")
    print("|---:|---:|---:|---:|---:|---:|")
    print(f"| {args.samples} | {args.rollouts} | {cmd:.2f} | {log:.2f} | {100 * log / cmd:.1f} % "
          f"| {size / 2**20 / (args.duration / 60):.1f} |")  # fmt: skip


if __name__ == "__main__":
    main()
