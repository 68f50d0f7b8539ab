"""Adaptive temperature and coloured sampling noise against the default MPPI on the built-in tasks.

    python scenarios/sampling.py [--tasks forward ...] [--seeds 2] [--target-ess 0.1] [--correlation 0.7]
        [--vehicle NAME|FILE] [--samples K] [--device cpu] [--duration S] [--out DIR] [--batch N] [--ray ADDRESS]

Three variants of the default configuration, on the same tasks and MPPI seeds (0 ... seeds - 1):
"default" (fixed temperature, white noise), "ess" (temperature_mode="ess", target_ess) and "coloured"
(noise_correlation). One row per task and variant, means over the seeds: the objective J of
``warp-mppi tune`` (default weights, docs/tuning.md), the time to the goal or to complete the
mission (s), the final error (goals) or the cross-track RMS error (paths, trajectories; "-" if the
vehicle never got past the first 5 % of the path; the mean over the seeds that have one) (m), the
energy (kN s) and the runs that touched an obstacle; then J over all tasks and the tasks each
variant won. The runs go in batches (warp_mppi.experiments.run_batch), --ray runs them as Ray tasks.
"""

import numpy as np

from warp_mppi.experiments import SCENARIOS, get_scenario
from warp_mppi.experiments.study import (
    add_batch_arguments, emit, main_guard, markdown_table, positive_int, positive_float, run_study, script_parser,
)  # fmt: skip
from warp_mppi.experiments.tuning import OBJECTIVE_WEIGHTS, objective, objective_terms, run_figures

VARIANTS = ("default", "ess", "coloured")


def _mean(rows) -> np.ndarray:
    """Column means of ``rows`` over their finite entries (NaN where a column has none)."""
    a = np.asarray(rows, dtype=float)
    ok = np.isfinite(a)
    return np.array([a[ok[:, j], j].mean() if ok[:, j].any() else np.nan for j in range(a.shape[1])])


def main(argv=None) -> int:
    p = script_parser(__doc__)
    add_batch_arguments(p)
    p.add_argument("--tasks", nargs="+", default=list(SCENARIOS), choices=list(SCENARIOS), help="tasks (default all)")
    p.add_argument("--seeds", type=positive_int, default=2, help="MPPI seeds per task and variant (default 2)")
    p.add_argument("--target-ess", type=positive_float, default=0.1, help="ess variant: target ESS / K (default 0.1)")
    p.add_argument("--correlation", type=positive_float, default=0.7,
                   help="coloured variant: noise_correlation, in (0, 0.999] (default 0.7)")  # fmt: skip
    args = p.parse_args(argv)
    vehicle = args.vehicle or "rexrov2"
    changes = {"default": {}, "ess": {"temperature_mode": "ess", "target_ess": args.target_ess},
               "coloured": {"noise_correlation": args.correlation}}  # fmt: skip
    cases = [{"scenario_name": t, "controller": "mppi", "seed": s, "config_changes": changes[v], "label": v}
             for t in args.tasks for v in VARIANTS for s in range(args.seeds)]  # fmt: skip
    table = f"sampling_{vehicle.replace('/', '_')}"
    done = run_study(args, cases, stem=lambda c: f"{c['scenario_name']}_{c['label']}_s{c['seed']}", tables=[table])
    scenarios = {t: get_scenario(t, vehicle=vehicle, **({"duration": args.duration} if args.duration else {}))
                 for t in args.tasks}  # fmt: skip
    limits = next(iter(scenarios.values())).controller_vehicle().action_limits
    rows, per = [], {}
    for case, r in done:
        sc = scenarios[case["scenario_name"]]
        terms = objective_terms(r, sc, limits)
        f = run_figures(r, sc, limits)
        error = f["error"]  # None: never measured
        per.setdefault((case["scenario_name"], case["label"]), []).append(
            [objective(terms, OBJECTIVE_WEIGHTS), f["time"], np.nan if error is None else error,
             r.metrics["energy"] / 1e3, float(f["collided"])])  # fmt: skip
    wins = dict.fromkeys(VARIANTS, 0)
    for t in args.tasks:
        means = {v: _mean(per[(t, v)]) for v in VARIANTS}
        wins[min(VARIANTS, key=lambda v: means[v][0])] += 1
        for v in VARIANTS:
            j, tt, e, energy, hits = means[v]
            rows.append([t, v, float(j), float(tt), float(e) if np.isfinite(e) else "-", float(energy),
                         f"{int(round(hits * args.seeds))}/{args.seeds}"])
    total = {v: float(np.mean([_mean(per[(t, v)])[0] for t in args.tasks])) for v in VARIANTS}
    header = ["task", "variant", "J", "time to goal / complete (s)", "final / cross-track error (m)", "energy (kN s)",
              "runs that collided"]  # fmt: skip
    summary = markdown_table(["variant", "mean J over the tasks", "tasks won"],
                             [[v, total[v], str(wins[v])] for v in VARIANTS])  # fmt: skip
    text = (f"{vehicle}, K = {args.samples}, seeds 0-{args.seeds - 1}; ess: target_ess {args.target_ess:g}, coloured: "
            f"noise_correlation {args.correlation:g}\n\n" + markdown_table(header, rows) + "\n\n" + summary)  # fmt: skip
    emit(args, table, text)
    return 0


if __name__ == "__main__":
    main_guard(main)
