"""What the online model estimate costs per command: no estimate, the constant wrench alone (the
default), the damping and current corrections beside it (``adapt_damping=True``), and those with the
braking terminal cost and the tilt term (``terminal_braking=True, tilt_weight=2000``), and the
damping correction with the thruster health estimated from the wrench's allocation
(``estimate_thruster_health=True``, on the host), with the CPU lanes and scalar rollouts (or CUDA). The measured states move at 0.5 m/s, so that the damping update runs on
every command. The configurations are timed round robin in one run: compare the rows as ratios.

Usage: python benchmarks/adaptation_cost.py [--device cpu|cuda:0] [--samples 2000] [--horizon 25]
       [--repeats 200]
"""


import numpy as np
import warp as wp
from vs_pytorch_mppi import command_cost_parser, time_round_robin  # same directory

from warp_mppi import rexrov2
from warp_mppi.control import MPPIConfig, MPPIController
from warp_mppi.state import make_goal


def main():
    ap = command_cost_parser(__doc__.splitlines()[0], 200)
    args = ap.parse_args()
    base = MPPIConfig(samples=args.samples, horizon=args.horizon, device=args.device)
    rollouts = ("lanes", "scalar") if args.device == "cpu" else ("cuda",)
    cases = []
    for r in rollouts:
        cfg = base if r == "cuda" else base.replace(cpu_rollout=r)
        cases += [(f"{r}: no estimate", cfg.replace(estimate_disturbance=False)),
                  (f"{r}: constant wrench only (default)", cfg),
                  (f"{r}: damping + current + constant (adapt_damping)", cfg.replace(adapt_damping=True)),
                  (f"{r}: adapt_damping, terminal_braking, tilt_weight",
                   cfg.replace(adapt_damping=True, terminal_braking=True, tilt_weight=2000.0)),
                  (f"{r}: adapt_damping, estimate_thruster_health", cfg.replace(adapt_damping=True, estimate_thruster_health=True))]  # fmt: skip
    goal = make_goal([10.0, 0.0, -50.0])
    calls = []
    for _, cfg in cases:
        ctl = MPPIController(cfg, rexrov2("controller"), goal)
        k = [0]

        def step(ctl=ctl, k=k):
            k[0] += 1
            x = make_goal([0.05 * k[0], 0.0, -50.0], twist=(0.5, 0.0, 0.0, 0.0, 0.0, 0.0))
            ctl.command(x)

        sync = (lambda d=ctl.device: wp.synchronize_device(d)) if args.device != "cpu" else (lambda: None)
        calls.append((step, sync))
    times = time_round_robin(calls, args.repeats)
    print(f"device: {args.device}, K = {args.samples}, T = {args.horizon}, {args.repeats} commands each, round robin")
    print("| configuration | median ms | p95 ms | vs no estimate |")
    print("|---|---:|---:|---:|")
    group = len(cases) // len(rollouts)
    for i, ((label, _), ms) in enumerate(zip(cases, times)):
        ref = float(np.median(times[group * (i // group)]))
        print(f"| {label} | {np.median(ms):.3f} | {np.percentile(ms, 95):.3f} | {np.median(ms) / ref:.3f} |")


if __name__ == "__main__":
    main()
