"""What following a path or a trajectory costs per command against reaching a goal: one controller
of each, their commands timed in turn (round robin) in one run, so the ratios hold on a shared machine.

Usage: python benchmarks/reference_cost.py [--device cpu|cuda:0] [--cpu-rollout lanes|scalar]
       [--samples 2000] [--horizon 25] [--repeats 200]

Each command is fed a state moving along the survey line, so the path's progress search and the
trajectory's clock do their work every time. The path is the built-in ``survey`` (62 polyline points
with its rounded corners), the trajectory the built-in ``helix`` (121 points); the goal is the survey's
end. The target (issue 21): a path command costs at most 1.15 x a goal command.
"""

import platform

import numpy as np
from vs_pytorch_mppi import command_cost_parser, no_sync, time_round_robin  # same directory

from warp_mppi import rexrov2
from warp_mppi.control import MPPIConfig, MPPIController
from warp_mppi.devices import quiet_warp
from warp_mppi.experiments import get_scenario
from warp_mppi.state import make_goal


def main():
    ap = command_cost_parser(__doc__.splitlines()[0], 200, cpu_rollout=True)
    args = ap.parse_args()
    quiet_warp()
    import warp as wp

    survey, helix = get_scenario("survey"), get_scenario("helix")
    cfg = MPPIConfig(samples=args.samples, horizon=args.horizon, device=args.device, cpu_rollout=args.cpu_rollout,
                     state_weights=survey.state_weights)  # fmt: skip
    vehicle = rexrov2("controller")
    controllers = {}
    for label in ("goal", "path", "trajectory"):
        ctl = MPPIController(cfg, vehicle, survey.waypoints[-1])
        if label == "path":
            ctl.set_path(survey.path)
        elif label == "trajectory":
            ctl.set_trajectory(helix.trajectory)
        controllers[label] = ctl
    steps = {label: 0 for label in controllers}

    def command(label):
        def call():
            k = steps[label]
            steps[label] = k + 1
            x = make_goal(survey.path.point_at(0.05 * k % survey.path.length))
            x[7] = 0.5
            controllers[label].command(x)

        return call

    sync = (lambda: wp.synchronize_device(args.device)) if wp.get_device(args.device).is_cuda else no_sync
    times = time_round_robin([(command(label), sync) for label in controllers], args.repeats)
    device = wp.get_device(args.device)
    where = device.name if device.is_cuda else f"{platform.processor() or platform.machine()}, {args.cpu_rollout}"
    print(f"device: {args.device} ({where}), K = {args.samples}, T = {args.horizon}, {args.repeats} commands each")
    print("| reference | median ms | p95 ms | vs goal |")
    print("|---|---:|---:|---:|")
    base = float(np.median(times[0]))
    for label, ms in zip(controllers, times):
        med = float(np.median(ms))
        print(f"| {label} | {med:.3f} | {np.percentile(ms, 95):.3f} | {med / base:.3f} |")


if __name__ == "__main__":
    main()
