"""What the seafloor and mesh structures cost per command against two analytic cylinders: one
controller of each world, their commands timed in turn (round robin) in one run, so the ratios hold
on a shared machine; then the seafloor's cost against its grid size.

Usage: python benchmarks/terrain_cost.py [--device cpu|cuda:0] [--cpu-rollout lanes|scalar]
       [--samples 2000] [--horizon 25] [--repeats 200]

Every world is the built-in ``harbour`` scene (RexROV2), the state moving along the approach under
the pier's deck, so that the rollouts run beside the piles and the quay wall: "two cylinders" are
two vertical cylinders at the first piles (no seafloor), "seafloor" the sloping bottom, "seafloor +
altitude" with the altitude rule (4 m), "seafloor + 2 mesh grids" the bottom with the pier and the
wall baked into distance grids (the built-in). The targets (issue 22): seafloor <= 1.5 x and
seafloor + 2 mesh grids <= 2.5 x the two cylinders' command. The grid-size table times a seafloor
of the same slope sampled on 64^2 ... 4096^2 cells.
"""

import platform

import numpy as np
from vs_pytorch_mppi import command_cost_parser, no_sync, time_round_robin  # same directory

from warp_mppi import rexrov2
from warp_mppi.control import MPPIConfig, MPPIController
from warp_mppi.devices import quiet_warp
from warp_mppi.experiments import get_scenario
from warp_mppi.obstacles import Cylinder
from warp_mppi.state import make_goal
from warp_mppi.terrain import Seafloor


def main():
    ap = command_cost_parser(__doc__.splitlines()[0], 200, cpu_rollout=True)
    args = ap.parse_args()
    quiet_warp()
    import warp as wp

    harbour = get_scenario("harbour")
    goal = harbour.waypoints[0]
    cfg = MPPIConfig(samples=args.samples, horizon=args.horizon, device=args.device, cpu_rollout=args.cpu_rollout,
                     state_weights=harbour.state_weights)  # fmt: skip
    vehicle = rexrov2("controller")
    cylinders = [Cylinder([9.0, y, -58.0], [9.0, y, -48.5], 0.3) for y in (-2.5, 2.5)]
    worlds = {
        "two cylinders": {"obstacles": cylinders},
        "seafloor": {"seafloor": harbour.seafloor},
        "seafloor + altitude": {"seafloor": harbour.seafloor, "altitude": 4.0},
        "seafloor + 2 mesh grids": {"obstacles": harbour.obstacles, "seafloor": harbour.seafloor},
    }
    controllers = {label: MPPIController(cfg, vehicle, goal, w.get("obstacles", ()), seafloor=w.get("seafloor"),
                                         altitude=w.get("altitude")) for label, w in worlds.items()}  # fmt: skip

    def commands(ctls):
        steps = dict.fromkeys(ctls, 0)

        def command(label):
            def call():
                k = steps[label]
                steps[label] = k + 1
                x = make_goal([(0.05 * k) % 14.0, 0.0, -51.0])
                x[7] = 0.5
                ctls[label].command(x)

            return call

        return [command(label) for label in ctls]

    sync = (lambda: wp.synchronize_device(args.device)) if wp.get_device(args.device).is_cuda else no_sync
    times = time_round_robin([(c, sync) for c in commands(controllers)], args.repeats)
    device = wp.get_device(args.device)
    where = device.name if device.is_cuda else f"{platform.processor() or platform.machine()}, {args.cpu_rollout}"
    print(f"device: {args.device} ({where}), K = {args.samples}, T = {args.horizon}, {args.repeats} commands each")
    print("| world | median ms | p95 ms | vs two cylinders |")
    print("|---|---:|---:|---:|")
    base = float(np.median(times[0]))
    for label, ms in zip(controllers, times):
        med = float(np.median(ms))
        print(f"| {label} | {med:.3f} | {np.percentile(ms, 95):.3f} | {med / base:.3f} |")

    # the seafloor's cost against its size: the same slope on finer grids (one bilinear lookup per
    # sphere and step whatever the size; larger maps only miss the cache more)
    lo, hi = harbour.seafloor.extent
    sized = {}
    for n in (64, 512, 4096):
        x = np.linspace(lo[0], hi[0], n)
        heights = np.tile(np.interp(x, x[[0, -1]], harbour.seafloor.height(x[[0, -1]], [0.0, 0.0])), (n, 1))
        floor = Seafloor(heights, lo, (hi[0] - lo[0]) / (n - 1), source=f"{n}^2 seafloor")
        sized[f"{n} x {n}"] = MPPIController(cfg, vehicle, goal, seafloor=floor)
    times = time_round_robin([(c, sync) for c in commands(sized)], args.repeats)
    print()
    print("| seafloor grid | MiB | median ms | vs 64 x 64 |")
    print("|---|---:|---:|---:|")
    base = float(np.median(times[0]))
    for (label, ctl), ms in zip(sized.items(), times):
        med = float(np.median(ms))
        print(f"| {label} | {ctl.seafloor.nbytes() / 2**20:.2f} | {med:.3f} | {med / base:.3f} |")


if __name__ == "__main__":
    main()
