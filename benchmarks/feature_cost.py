"""What each feature of the default MPPI costs per command: the collision body (the paper's point,
1, 3 and 8 spheres), the disturbance estimate, smoothing, and the default against the paper preset;
two cylinders in the scene, all in one run (compare rows as ratios: the machines are shared).

Usage: python benchmarks/feature_cost.py [--device cpu|cuda:0] [--samples 2000] [--horizon 25]
       [--repeats 40]
"""

import dataclasses

import numpy as np
from vs_pytorch_mppi import command_cost_parser, time_calls  # same directory

from warp_mppi import rexrov2
from warp_mppi.devices import quiet_warp
from warp_mppi.control import MPPIConfig, MPPIController
from warp_mppi.obstacles import Cylinder
from warp_mppi.state import make_goal
from warp_mppi.vehicles import CollisionSphere

START = make_goal([0.0, 0.0, -50.0])
GOAL = make_goal([15.0, 0.0, -50.0])
OBSTACLES = [Cylinder([5.0, 1.0, -65.0], [5.0, 1.0, -45.0], 1.0), Cylinder([10.0, -0.5, -65.0], [10.0, -0.5, -45.0], 1.0)]


def spheres(n: int) -> tuple:
    """n spheres along the RexROV2's length, each of its half-height."""
    return tuple(CollisionSphere([x, 0.0, 0.0], 0.8) for x in np.linspace(-0.9, 0.9, n))


def main():
    ap = command_cost_parser(__doc__.splitlines()[0], 40, verbose=True)
    args = ap.parse_args()
    quiet_warp(verbose=args.verbose)
    base = rexrov2("controller")
    paper = MPPIConfig.paper(samples=args.samples, horizon=args.horizon, device=args.device)
    body = {n: dataclasses.replace(base, collision_spheres=spheres(n)) for n in (1, 3, 8)}
    cases = [
        ("paper preset (point body)", paper, base),
        ("paper + 1 sphere", paper.replace(collision_body="vehicle"), body[1]),
        ("paper + 3 spheres", paper.replace(collision_body="vehicle"), body[3]),
        ("paper + 8 spheres", paper.replace(collision_body="vehicle"), body[8]),
        ("paper + disturbance estimate", paper.replace(estimate_disturbance=True), base),
        ("paper + hover tail", paper.replace(tail="hover"), base),
        ("paper + smoothing (25, 5)", paper.replace(smoothing=(25, 5)), base),
        ("default (RexROV2's 8 spheres, estimate, hover, smoothing)", paper.preset(
            "default", samples=args.samples, horizon=args.horizon, device=args.device), base),
    ]
    print(f"device: {args.device}, K = {args.samples}, T = {args.horizon}, 2 cylinders")
    print("| configuration | median ms | p95 ms | vs paper preset |")
    print("|---|---:|---:|---:|")
    ref = None
    for label, cfg, vehicle in cases:
        ctl = MPPIController(cfg, vehicle, GOAL, OBSTACLES)
        ms = time_calls(lambda: ctl.command(START), args.repeats, lambda: None)
        med = float(np.median(ms))
        ref = med if ref is None else ref
        print(f"| {label} | {med:.3f} | {np.percentile(ms, 95):.3f} | {med / ref:.2f} |", flush=True)


if __name__ == "__main__":
    main()
