"""Time a full MPPIController.command() (rollouts, reduction, update, smoothing, command to host).

Usage: python benchmarks/control_step.py [--device cpu|cuda:0] [--samples 500 1000 ...]
       [--horizons 10 25 50] [--repeats 30]
Prints a Markdown table of median and p95 milliseconds per command.
"""

import argparse
import time

import numpy as np

from warp_mppi import rexrov2
from warp_mppi.controller import MPPIConfig, MPPIController, make_goal


def time_commands(cfg: MPPIConfig, repeats: int) -> np.ndarray:
    ctl = MPPIController(cfg, rexrov2("controller"), make_goal([10.0, 0.0, -50.0]))
    state = make_goal([0.0, 0.0, -50.0])
    state[7] = 0.3
    for _ in range(3):  # load modules, capture the CUDA graph
        ctl.command(state)
    times = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter()
        ctl.command(state)
        times[i] = time.perf_counter() - t0
    return times * 1e3


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--samples", type=int, nargs="+", default=[500, 1000, 2000, 4000, 8000])
    ap.add_argument("--horizons", type=int, nargs="+", default=[10, 25, 50])
    ap.add_argument("--repeats", type=int, default=30)
    args = ap.parse_args()
    print(f"device: {args.device}")
    print("| K | T | median ms | p95 ms | Hz | rollout-steps/s |")
    print("|---:|---:|---:|---:|---:|---:|")
    for horizon in args.horizons:
        for k in args.samples:
            cfg = MPPIConfig(samples=k, horizon=horizon, device=args.device)
            ms = time_commands(cfg, args.repeats)
            med = float(np.median(ms))
            print(
                f"| {k} | {horizon} | {med:.3f} | {np.percentile(ms, 95):.3f} | {1e3 / med:.0f} "
                f"| {k * horizon / med * 1e3:.3e} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
