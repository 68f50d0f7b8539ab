"""Path following, trajectory tracking and station keeping (survey, helix, station-keeping) for MPPI and
the PIDs behind integral line-of-sight guidance.

    python scenarios/missions.py [--tasks survey helix station-keeping] [--controllers mppi pid cascade]
        [--vehicle NAME|FILE] [--device cpu] [--seed 0] [--duration S] [--out DIR] [--record DIR]
        [--batch N] [--ray ADDRESS]

One row per task and controller: the cross-track RMS and maximum (m, past the first 5 % of the path),
the mean speed along the path (m/s), whether and when the mission was completed, the position error
against the timed reference (trajectories), the RMS position error (station keeping), the final error
and the energy. The runs go in batches (warp_mppi.experiments.run_batch), --ray runs them as Ray tasks.
"""

import sys

from warp_mppi.experiments import CONTROLLERS
from warp_mppi.experiments.study import add_batch_arguments, emit, main_guard, markdown_table, run_study, script_parser

TASKS = ("survey", "helix", "station-keeping")


def main(argv=None) -> int:
    p = script_parser(__doc__)
    add_batch_arguments(p)
    p.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS, help="missions to run (default all)")
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS,
                   help="controllers to run (default all; the PIDs get ILOS guidance on paths)")  # fmt: skip
    args = p.parse_args(argv)
    vehicle = args.vehicle or "rexrov2"
    cases = [{"scenario_name": t, "controller": c, "buoyancy": "neutral"} for t in args.tasks for c in args.controllers]
    table = f"missions_{vehicle.replace('/', '_')}"
    rows = []
    for case, r in run_study(args, cases, stem=lambda c: f"{c['scenario_name']}_{c['controller']}", tables=[table]):
        if r.error is not None:  # a run of the batch that failed: the others are in the table
            print(f"missions: {case['scenario_name']} {case['controller']} failed: {r.error}", file=sys.stderr)
            rows.append([case["scenario_name"], case["controller"], *["-"] * 3, f"failed: {r.error}", *["-"] * 5])
            continue
        m = r.metrics
        done = "-" if m["completed"] is None else ("yes" if m["completed"] else "no")
        rows.append([case["scenario_name"], case["controller"], m["cross_track_rms_error"], m["cross_track_max_error"],
                     m["along_track_speed_mean"], done, m["time_to_complete"], m["reference_rms_error"],
                     m["position_rms_error"], m["final_error"], m["energy"] / 1e3])  # fmt: skip
    header = ["task", "controller", "cross-track rms (m)", "cross-track max (m)", "mean speed (m/s)", "completed",
              "time to complete (s)", "reference rms (m)", "position rms (m)", "final error (m)", "energy (kN s)"]  # fmt: skip
    emit(args, table, f"{vehicle}\n\n" + markdown_table(header, rows))
    return 0


if __name__ == "__main__":
    main_guard(main)
