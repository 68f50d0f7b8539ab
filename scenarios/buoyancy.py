"""Forward task under neutral, negative (+100 kg) and positive (+250 N) buoyancy for MPPI, PID and
cascade PID; the controllers are the same in every configuration.

    python scenarios/buoyancy.py [--buoyancies neutral negative positive] [--controllers ...]
        [--device cpu] [--seed 0] [--duration S] [--out DIR] [--record DIR]
"""

from warp_mppi.experiments.study import emit, main_guard, markdown_table, run_cases, script_parser
from warp_mppi.experiments import CONTROLLERS


def main(argv=None) -> int:
    p = script_parser(__doc__)
    p.add_argument("--buoyancies", nargs="+", default=["neutral", "negative", "positive"],
                   help="plant buoyancy variants of the vehicle (default: neutral negative positive)")
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS,
                   help="controllers to run (default: all)")
    p.add_argument("--task", default="forward", help="scenario to run (default forward; see warp-mppi list)")
    args = p.parse_args(argv)
    cases = [
        {"scenario_name": args.task, "controller": c, "buoyancy": b}
        for b in args.buoyancies
        for c in args.controllers
    ]
    rows = []
    for case, r in run_cases(args, cases, stem=lambda c: f"{c['scenario_name']}_{c['buoyancy']}_{c['controller']}",
                             tables=[f"buoyancy_{args.task}"]):
        m = r.metrics
        rows.append(
            [case["buoyancy"], case["controller"], m["response_time"]["x"], m["approach_overshoot"]["x"],
             m["steady_error"]["x"], m["steady_error"]["z"], m["rms_error"]["z"], m["final_error"],
             m["energy"] / 1e3]
        )  # fmt: skip
    header = ["buoyancy", "controller", "x response (s)", "x approach overshoot (m)", "x steady (m)", "z steady (m)",
              "z rms (m)", "final error (m)", "energy (kN s)"]  # fmt: skip
    emit(args, f"buoyancy_{args.task}", markdown_table(header, rows))
    return 0


if __name__ == "__main__":
    main_guard(main)
