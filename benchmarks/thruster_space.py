"""What planning in thruster space costs per command against the wrench space: each built-in vehicle,
MPPI's default preset, the two spaces interleaved call by call in one run (compare the ratios: the
machines are shared), and the thruster space with the health estimate.

Usage: python benchmarks/thruster_space.py [--device cpu|cuda:0] [--samples 2000] [--horizon 25]
       [--repeats 40]
"""

import time

import numpy as np
from vs_pytorch_mppi import command_cost_parser  # same directory

from warp_mppi import load
from warp_mppi.control import MPPIConfig, MPPIController
from warp_mppi.devices import quiet_warp
from warp_mppi.state import make_goal


def main():
    ap = command_cost_parser(__doc__.splitlines()[0], 40, verbose=True)
    args = ap.parse_args()
    quiet_warp(verbose=args.verbose)
    print(f"device: {args.device}, K = {args.samples}, T = {args.horizon}, default preset, {args.repeats} calls each")
    print("| vehicle (thrusters) | space | median ms | p95 ms | vs wrench |")
    print("|---|---|---:|---:|---:|")
    for name in ("rexrov2", "bluerov2-heavy"):
        vehicle = load(name, variant="controller")
        scale = vehicle.hull.size[0]
        start = make_goal([0.0, 0.0, -50.0])
        start[7] = 0.1 * scale  # moving: the model's terms are all in play
        goal = make_goal([2.0 * scale, 0.0, -50.0])
        base = MPPIConfig(samples=args.samples, horizon=args.horizon, device=args.device)
        cases = {"wrench": base, "thrusters": base.replace(action_space="thrusters"),
                 "thrusters + health estimate": base.replace(action_space="thrusters", estimate_thruster_health=True)}
        ctls = {label: MPPIController(cfg, vehicle, goal) for label, cfg in cases.items()}
        times = {label: [] for label in ctls}
        for label, ctl in ctls.items():  # warm up
            for _ in range(3):
                ctl.command(start)
        for _ in range(args.repeats):  # interleaved, so that other load on the machine hits all alike
            for label, ctl in ctls.items():
                t0 = time.perf_counter()
                ctl.command(start)
                times[label].append((time.perf_counter() - t0) * 1e3)
        ref = float(np.median(times["wrench"]))
        for label, ms in times.items():
            med = float(np.median(ms))
            print(f"| {name} ({vehicle.thrusters.count}) | {label} | {med:.3f} | {np.percentile(ms, 95):.3f} | "
                  f"{med / ref:.2f} |", flush=True)


if __name__ == "__main__":
    main()
