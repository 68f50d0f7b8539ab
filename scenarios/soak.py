"""Soak test: 10 000 closed-loop MPPI steps around a waypoint circuit, checking every command and the
process memory.

    python scenarios/soak.py [--steps 10000] [--device cpu] [--seed 0] [--samples 2000] [--out DIR]

Prints compute-time percentiles, resident memory after warm-up and at the end, and whether every
command was finite and within the action limits; exits 1 if not, or if memory grew by more than
--max-growth-mb.
"""

import pathlib

import numpy as np

from warp_mppi import files
from warp_mppi.experiments.study import check_out_dir, claim_output
from warp_mppi.control import MPPIConfig
from warp_mppi.control.mppi import config_file_fields
from warp_mppi.state import make_goal
from warp_mppi.experiments.study import Progress, counted_warnings, main_guard, script_parser
from warp_mppi.experiments import Scenario, make_controller, run


def resident_mb() -> float:
    """Current resident set size of this process (MB), from /proc/self/statm."""
    import os

    try:
        pages = int(pathlib.Path("/proc/self/statm").read_text().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError):
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def circuit(laps: int) -> tuple:
    corners = [(8.0, 0.0, -50.0), (8.0, 6.0, -46.0), (0.0, 6.0, -50.0), (0.0, 0.0, -54.0)]
    return tuple(make_goal(c) for _ in range(laps) for c in corners)


def main(argv=None) -> int:
    p = script_parser(__doc__)
    p.add_argument("--steps", type=int, default=10_000, help="closed-loop steps (10000)")
    p.add_argument("--max-growth-mb", type=float, default=50.0,
                   help="fail if the process memory grows by more than this after warm-up (MB, 50)")
    args = p.parse_args(argv)
    if args.steps < 100:
        p.error("--steps must be >= 100")
    out = claim_output(check_out_dir(args.out) / "soak.json", args.force, "report") if args.out else None
    scenario = Scenario(
        name="soak", waypoints=circuit(max(1, args.steps // 150)), duration=args.steps * 0.1, switch_distance=1.0
    )
    tuned = config_file_fields(args.config) if args.config else {}  # --config: its fields over the flags
    if abs(float(tuned.get("dt", scenario.control_period)) - scenario.control_period) > 1e-9:
        raise ValueError(f"MPPI configuration file {args.config}: dt must be the soak's control period, "
                         f"{scenario.control_period:g} s")  # fmt: skip
    cfg = MPPIConfig(**{"samples": args.samples, "horizon": args.horizon, "state_weights": scenario.state_weights,
                        **tuned, "seed": args.seed, "device": args.device})  # fmt: skip
    ctl = make_controller("mppi", scenario, config=cfg)
    memory = {}
    warm = min(100, args.steps)
    progress = Progress(1).start("soak")

    def watch(step, total):
        if step == warm:
            memory["after_warmup_mb"] = resident_mb()
        if step == total:
            memory["end_mb"] = resident_mb()
        progress(step, total)

    memory["start_mb"] = resident_mb()
    results = []
    with counted_warnings(results):
        r = run(scenario, ctl, controller_name="mppi", device=args.device, progress=watch)
        results.append(r)
    u = r.commands
    finite = bool(np.all(np.isfinite(u)))
    within = bool(np.all(np.abs(u) <= ctl.action_limits + 1e-9))
    growth = memory["end_mb"] - memory["after_warmup_mb"]
    pct = np.percentile(r.compute_ms, [50, 95, 99, 100])
    report = {
        "steps": len(u),
        "compute_ms": {"p50": pct[0], "p95": pct[1], "p99": pct[2], "max": pct[3]},
        "memory_mb": memory,
        "memory_growth_mb": growth,
        "all_finite": finite,
        "all_within_limits": within,
        "waypoints_reached": int(r.goal_index[-1]),
        "infeasible_steps": r.metrics["infeasible_steps"],
    }
    print(f"steps {len(u)}; compute ms p50 {pct[0]:.2f} p95 {pct[1]:.2f} p99 {pct[2]:.2f} max {pct[3]:.2f}")
    print(f"resident memory: start {memory['start_mb']:.1f} MB, after {warm} steps {memory['after_warmup_mb']:.1f} MB, "
          f"end {memory['end_mb']:.1f} MB (growth {growth:+.1f} MB)")  # fmt: skip
    print(f"commands finite: {finite}; within limits: {within}; waypoints reached: {int(r.goal_index[-1])}")
    if out is not None:
        files.write_text(out, files.strict_json(report), overwrite=args.force)
    return 0 if finite and within and growth <= args.max_growth_mb else 1


if __name__ == "__main__":
    main_guard(main)
