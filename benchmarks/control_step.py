"""Time a full MPPIController.command() (rollouts, reduction, update, smoothing, command to host).

Usage: python benchmarks/control_step.py [--device cpu|cuda:0] [--samples 500 1000 ...]
       [--horizons 10 25 50] [--repeats 30]
Prints a Markdown table of median and p95 milliseconds per command.
"""

import argparse

import numpy as np
from vs_pytorch_mppi import warp_times  # same directory

from warp_mppi.devices import quiet_warp


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--samples", type=int, nargs="+", default=[500, 1000, 2000, 4000, 8000])
    ap.add_argument("--horizons", type=int, nargs="+", default=[10, 25, 50])
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("-v", "--verbose", action="store_true", help="show Warp's own messages (banner, compilation)")
    args = ap.parse_args()
    quiet_warp(verbose=args.verbose)
    print(f"device: {args.device}")
    print("| K | T | median ms | p95 ms | Hz | rollout-steps/s |")
    print("|---:|---:|---:|---:|---:|---:|")
    for horizon in args.horizons:
        for k in args.samples:
            ms = warp_times(args.device, k, horizon, args.repeats)
            med = float(np.median(ms))
            print(
                f"| {k} | {horizon} | {med:.3f} | {np.percentile(ms, 95):.3f} | {1e3 / med:.0f} "
                f"| {k * horizon / med * 1e3:.3e} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
