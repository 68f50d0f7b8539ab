"""The paper's four static tasks (forward, back, up, down) for MPPI, PID and cascade PID.

    python scenarios/paper_tasks.py [--tasks forward back up down] [--controllers mppi pid cascade]
        [--buoyancy neutral] [--device cpu] [--seed 0] [--duration S] [--out DIR] [--record DIR]
"""

from warp_mppi.experiments.study import emit, main_guard, markdown_table, run_cases, script_parser
from warp_mppi.experiments import CONTROLLERS

TASK_AXIS = {"forward": "x", "back": "x", "up": "z", "down": "z"}


def main(argv=None) -> int:
    p = script_parser(__doc__)
    p.add_argument("--tasks", nargs="+", default=list(TASK_AXIS), choices=list(TASK_AXIS),
                   help="tasks to run (default: all four)")
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS,
                   help="controllers to run (default: all)")
    p.add_argument("--buoyancy", default="neutral", help="plant buoyancy variant of the vehicle (default neutral)")
    args = p.parse_args(argv)
    cases = [
        {"scenario_name": t, "controller": c, "buoyancy": args.buoyancy} for t in args.tasks for c in args.controllers
    ]
    rows = []
    for case, r in run_cases(args, cases, stem=lambda c: f"{c['scenario_name']}_{c['buoyancy']}_{c['controller']}",
                             tables=[f"paper_tasks_{args.buoyancy}"]):
        m, axis = r.metrics, TASK_AXIS[case["scenario_name"]]
        rows.append(
            [case["scenario_name"], case["controller"], m["response_time"][axis], m["approach_overshoot"][axis],
             m["overshoot"][axis], m["steady_error"][axis], m["final_error"], m["energy"] / 1e3,
             m["compute_ms"]["p50"]]
        )  # fmt: skip
    header = ["task", "controller", "response (s)", "approach overshoot (m)", "overshoot, whole run (m)",
              "steady error (m)", "final error (m)", "energy (kN s)", "compute p50 (ms)"]  # fmt: skip
    emit(args, f"paper_tasks_{args.buoyancy}", markdown_table(header, rows))
    return 0


if __name__ == "__main__":
    main_guard(main)
