"""Control-step time of MPPI in the closed loop (forward task) against samples K and horizon T.

    python scenarios/timing.py [--samples-list 500 1000 2000 4000 8000] [--horizons 10 25 50]
        [--device cpu] [--seed 0] [--duration 10] [--out DIR]
"""

from warp_mppi.experiments.study import emit, main_guard, markdown_table, run_cases, script_parser


def main(argv=None) -> int:
    p = script_parser(__doc__)
    p.add_argument("--samples-list", type=int, nargs="+", default=[500, 1000, 2000, 4000, 8000],
                   help="values of K (default: 500 1000 2000 4000 8000)")
    p.add_argument("--horizons", type=int, nargs="+", default=[10, 25, 50], help="values of T (default: 10 25 50)")
    args = p.parse_args(argv)
    if args.duration is None:
        args.duration = 10.0
    cases = [
        {"scenario_name": "forward", "controller": "mppi", "buoyancy": None, "samples": k, "horizon": t}
        for t in args.horizons
        for k in args.samples_list
    ]
    rows = []
    for case, r in run_cases(args, cases, stem=lambda c: f"timing_K{c['samples']}_T{c['horizon']}",
                             tables=[f"timing_{args.device.replace(':', '')}"]):
        c = r.metrics["compute_ms"]
        rows.append([case["samples"], case["horizon"], c["p50"], c["p95"], c["p99"], 1e3 / c["p50"]])
    header = ["K", "T", "p50 (ms)", "p95 (ms)", "p99 (ms)", "Hz at p50"]
    emit(args, f"timing_{args.device.replace(':', '')}", markdown_table(header, rows))
    return 0


if __name__ == "__main__":
    main_guard(main)
