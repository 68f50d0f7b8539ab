"""Obstacle avoidance for the three buoyancy configurations: clearance, collisions and which way the
path goes round each obstacle. Layouts: `obstacles` (two vertical cylinders, the mppi-tf layout) and
`obstacles-over-under` (the second cylinder lies across the path, so it is passed above or below).

    python scenarios/obstacles.py [--layouts obstacles obstacles-over-under] [--controllers mppi]
        [--buoyancies neutral negative positive] [--device cpu] [--seed 0] [--duration S]
        [--out DIR] [--record DIR]
"""

from warp_mppi.experiments import emit, main_guard, markdown_table, passing_side, run_cases, script_parser
from warp_mppi.scenario import CONTROLLERS, get_scenario

LAYOUTS = ("obstacles", "obstacles-over-under")


def main(argv=None) -> int:
    p = script_parser(__doc__.splitlines()[0])
    p.add_argument("--layouts", nargs="+", default=list(LAYOUTS), choices=LAYOUTS)
    p.add_argument("--buoyancies", nargs="+", default=["neutral", "negative", "positive"])
    p.add_argument("--controllers", nargs="+", default=["mppi"], choices=CONTROLLERS)
    args = p.parse_args(argv)
    cases = [
        {"scenario_name": layout, "controller": c, "buoyancy": b}
        for layout in args.layouts
        for b in args.buoyancies
        for c in args.controllers
    ]
    rows = []
    for case, r in run_cases(args, cases, stem=lambda c: f"{c['scenario_name']}_{c['buoyancy']}_{c['controller']}"):
        obstacles = get_scenario(case["scenario_name"]).obstacles
        sides = ", ".join(passing_side(r.states[:, :3], ob) for ob in obstacles)
        m = r.metrics
        rows.append(
            [case["scenario_name"], case["buoyancy"], case["controller"], m["min_clearance"], m["collisions"],
             sides, m["final_error"], m["response_time"]["x"]]
        )  # fmt: skip
    header = ["layout", "buoyancy", "controller", "min clearance (m)", "collision steps", "passes (1st, 2nd)",
              "final error (m)", "x response (s)"]  # fmt: skip
    emit(args, "obstacles", markdown_table(header, rows))
    return 0


if __name__ == "__main__":
    main_guard(main)
