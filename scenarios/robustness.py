"""Robustness suite on the obstacle layout: constant 0.3 m/s current across the path, one failed
thruster (from the start: thruster; at a random time in the first half of the run: thruster-midrun,
a random thruster), Gaussian noise on the measured state, a plant whose buoyancy differs from the MPPI model
(negative or positive while the model is neutral), and a plant whose hydrodynamics differ from it
(mismatch: per-axis damping scales drawn log-uniformly in [0.5, 2], added-mass scales uniformly in
[0.7, 1.5], per seed). Success = final position error < 0.2 m with no hull collision (on a path or
trajectory also: completed); every condition runs over --seeds seeds for MPPI, PID and cascade PID.
--layout runs the suite on another task (e.g. ``survey``).

    python scenarios/robustness.py [--seeds 20] [--conditions current thruster thruster-midrun noise buoyancy mismatch]
        [--controllers mppi pid cascade] [--layout obstacles] [--device cpu] [--duration S] [--out DIR]
        [--batch N] [--ray ADDRESS] [--action-space thrusters [--thruster-health told|estimated]]

The runs go in batches (warp_mppi.experiments.run_batch: the MPPI runs in one batched controller, the
PIDs beside them, the plants stepped together), --batch N runs at most N at a time (default: all that fit
the device), with a progress line per batch; --ray auto|ray://HOST:10001 runs the batches as Ray tasks.
The tables and files are those of one run at a time. With ``--action-space thrusters`` MPPI plans one
command per thruster; ``--thruster-health told`` tells it the plant's thruster health (from the start,
and at a mid-run fault), ``estimated`` has it estimate the health online
(``MPPIConfig.estimate_thruster_health``); the table then adds the lowest estimate of a healthy
thruster over all runs and steps, and the median final estimate of the failed thruster.
"""

import sys

import numpy as np

from warp_mppi import vehicles
from warp_mppi.experiments.study import (
    add_batch_arguments, emit, main_guard, markdown_table, positive_int, run_study, script_parser,
)
from warp_mppi.experiments import CONTROLLERS, get_scenario

CONDITIONS = ("current", "thruster", "thruster-midrun", "noise", "buoyancy", "mismatch")
STATE_NOISE = (0.05,) * 3 + (0.005,) * 4 + (0.02,) * 6  # m, quaternion units, m/s and rad/s


def condition_case(condition: str, seed: int, thrusters: int, duration: float) -> dict:
    """Scenario changes for ``condition`` and ``seed`` (the seed varies the disturbance too) on a
    vehicle with ``thrusters`` thrusters, in a run of ``duration`` s."""
    rng = np.random.default_rng(seed)
    if condition == "current":
        angle = np.pi / 2 + rng.uniform(-np.pi / 6, np.pi / 6)  # across the path, +-30 deg
        sign = 1.0 if seed % 2 == 0 else -1.0
        return {"scenario_changes": {"current": (0.3 * np.cos(angle), sign * 0.3 * np.sin(angle), 0.0)}}
    if condition == "thruster":
        health = [1.0] * thrusters
        health[seed % thrusters] = 0.0
        return {"scenario_changes": {"thruster_health": tuple(health)}}
    if condition == "thruster-midrun":  # a random thruster fails at a random time (0.1 s steps) in the first half
        thruster = int(rng.integers(thrusters))
        time = round(float(rng.uniform(0.0, 0.5 * duration)), 1)
        return {"scenario_changes": {"thruster_faults": ((time, thruster, 0.0),)}}
    if condition == "noise":
        return {"state_noise": STATE_NOISE}
    if condition == "mismatch":  # damping (linear and quadratic together) and added mass, per axis
        damping = tuple(float(v) for v in np.exp(rng.uniform(np.log(0.5), np.log(2.0), 6)))
        added = tuple(float(v) for v in rng.uniform(0.7, 1.5, 6))
        return {"scenario_changes": {"plant_damping_scale": damping, "plant_added_mass_scale": added}}
    return {"buoyancy": "negative" if seed % 2 == 0 else "positive"}


def main(argv=None) -> int:
    p = script_parser(__doc__)
    add_batch_arguments(p)
    p.add_argument("--seeds", type=positive_int, default=20, help="runs per condition and controller, seeds 0 ... N-1 (20)")
    p.add_argument("--conditions", nargs="+", default=list(CONDITIONS), choices=CONDITIONS,
                   help="conditions to run (default: all)")
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS,
                   help="controllers to run (default: all)")
    p.add_argument("--thruster-health", default="unknown", choices=("unknown", "told", "estimated"),
                   help="what MPPI knows of the thrusters' health (default unknown); in the wrench space it plans "
                        "without it, and with adapt_damping a lost thruster stops the model adaptation")
    p.add_argument("--layout", default="obstacles", help="the task: a built-in name or a scenario file (default obstacles)")
    args = p.parse_args(argv)
    health = {"told": {"tell_thruster_health": True},
              "estimated": {"config_changes": {"estimate_thruster_health": True}}}.get(args.thruster_health, {})
    thrusters = vehicles.load(args.vehicle or "rexrov2").thrusters.count
    layout = get_scenario(args.layout, **({"vehicle": args.vehicle} if args.vehicle else {}))
    duration = args.duration if args.duration is not None else layout.duration
    cases = []
    for cond in args.conditions:
        for ctl in args.controllers:
            for seed in range(args.seeds):
                case = {"scenario_name": args.layout, "controller": ctl, "buoyancy": None, "seed": seed}
                case.update(condition_case(cond, seed, thrusters, duration))
                if ctl == "mppi":
                    case.update(health)
                case["label"] = cond
                cases.append(case)
    results = run_study(args, cases, stem=lambda c: f"robust_{c['label']}_{c['controller']}_seed{c['seed']}",
                        tables=[f"robustness_{args.layout}"])
    mission = layout.reference is not None
    rows = []
    for cond in args.conditions:
        for ctl in args.controllers:
            runs = [r for c, r in results if c["label"] == cond and c["controller"] == ctl]
            for c, r in results:
                if r.error is not None and c["label"] == cond and c["controller"] == ctl:
                    print(f"robustness: {cond} {ctl} seed {c['seed']} failed: {r.error}", file=sys.stderr)
            done = [r for r in runs if r.error is None]  # a failed run counts as no success
            final = np.array([r.metrics["final_error"] for r in done])
            coll = np.array([r.metrics["collisions"] for r in done])
            ok = (final < 0.2) & (coll == 0)
            row = [cond, ctl, f"{ok.sum()}/{len(runs)}", float(np.median(final)) if done else None,
                   float(final.max()) if done else None, f"{int((coll > 0).sum())}/{len(runs)}",
                   f"{len(runs) - len(done)}/{len(runs)}"]  # fmt: skip
            if args.thruster_health == "estimated":
                low = [r.metrics["min_healthy_thruster_health"] for r in done if r.metrics.get("min_healthy_thruster_health") is not None]
                failed = [r.metrics["failed_thruster_health"] for r in done if r.metrics.get("failed_thruster_health") is not None]
                row += [min(low) if low else None, float(np.median(failed)) if failed else None]
            if mission:
                ok &= np.array([bool(r.metrics["completed"]) for r in done], dtype=bool)
                row[2] = f"{ok.sum()}/{len(runs)}"
                cross = [r.metrics["cross_track_rms_error"] for r in done if r.metrics["cross_track_rms_error"] is not None]
                row.append(float(np.median(cross)) if cross else None)  # None: no run got past 5 % of the path
            rows.append(row)
    header = ["condition", "controller", "success", "median final error (m)", "worst final error (m)",
              "runs with collisions", "failed runs"]  # fmt: skip
    if args.thruster_health == "estimated":
        header += ["lowest estimate of a healthy thruster", "median final estimate of the failed thruster"]
    header += ["median cross-track rms (m)"] if mission else []
    emit(args, f"robustness_{args.layout}", markdown_table(header, rows))
    return 0


if __name__ == "__main__":
    main_guard(main)
