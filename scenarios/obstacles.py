"""Obstacle avoidance for the three buoyancy configurations: hull and reference-point clearance, hull
collisions and which way the path goes round each obstacle. Layouts: `obstacles` (two vertical
cylinders, the mppi-tf layout), `obstacles-over-under` (the second cylinder lies across the path at
the goal depth, so it is passed above or below) and `obstacles-low` (the same, 0.6 m below the goal
depth).

    python scenarios/obstacles.py [--layouts obstacles obstacles-over-under obstacles-low] [--controllers mppi]
        [--buoyancies neutral negative positive] [--device cpu] [--seed 0] [--duration S]
        [--out DIR] [--record DIR]
"""

from warp_mppi.experiments.study import emit, main_guard, markdown_table, run_cases, script_parser
from warp_mppi.experiments import CONTROLLERS, get_scenario

LAYOUTS = ("obstacles", "obstacles-over-under", "obstacles-low")


def main(argv=None) -> int:
    p = script_parser(__doc__)
    p.add_argument("--layouts", nargs="+", default=list(LAYOUTS[:2]), choices=LAYOUTS,
                   help="obstacle scenarios (default: obstacles obstacles-over-under)")
    p.add_argument("--buoyancies", nargs="+", default=["neutral", "negative", "positive"],
                   help="plant buoyancy variants of the vehicle (default: neutral negative positive)")
    p.add_argument("--controllers", nargs="+", default=["mppi"], choices=CONTROLLERS,
                   help="controllers to run (default: mppi)")
    args = p.parse_args(argv)
    cases = [
        {"scenario_name": layout, "controller": c, "buoyancy": b}
        for layout in args.layouts
        for b in args.buoyancies
        for c in args.controllers
    ]
    rows = []
    for case, r in run_cases(args, cases, stem=lambda c: f"{c['scenario_name']}_{c['buoyancy']}_{c['controller']}",
                             tables=["obstacles"]):
        obstacles = get_scenario(case["scenario_name"], vehicle=args.vehicle or "rexrov2").obstacles
        sides = ", ".join(ob.side_passed(r.states[:, :3]) for ob in obstacles)
        m = r.metrics
        rows.append(
            [case["scenario_name"], case["buoyancy"], case["controller"], m["min_hull_clearance"],
             m["min_clearance"], m["collisions"], sides, m["final_error"], m["response_time"]["x"]]
        )  # fmt: skip
    header = ["layout", "buoyancy", "controller", "hull clearance (m)", "point clearance (m)",
              "hull collision steps", "passes (1st, 2nd)", "final error (m)", "x response (s)"]  # fmt: skip
    emit(args, "obstacles", markdown_table(header, rows))
    return 0


if __name__ == "__main__":
    main_guard(main)
