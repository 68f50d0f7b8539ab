"""MPPI ablations on the forward task (neutral): samples K, horizon T, noise std and smoothing on/off.

    python scenarios/sweeps.py [--sweep samples horizon noise smoothing] [--values ...] [--scenario NAME|FILE]
        [--device cpu] [--seed 0] [--duration S] [--out DIR] [--record DIR] [--batch N] [--ray ADDRESS]

--scenario runs the sweeps on another task (a built-in or a scenario file, e.g. ``survey``); on a path or
trajectory the table adds its cross-track and reference errors.

Each sweep runs its cases in batches, with a progress line per batch: those of equal K and T together
(noise std and smoothing are per-environment parameters of a batch), so the samples and horizon sweeps
run one case per batch and the noise and smoothing sweeps one batch each; --ray runs the batches as Ray
tasks. The compute column is the time of the batched command, which in the noise and smoothing sweeps
serves all cases of the sweep at once.
"""

import sys

import numpy as np

from warp_mppi.experiments.study import (
    add_batch_arguments, claim_outputs, emit, main_guard, markdown_table, run_study, script_parser,
)

DEFAULTS = {
    "samples": [250, 500, 1000, 2000, 4000],
    "horizon": [10, 15, 25, 35, 50],
    "noise": [0.01, 0.05, 0.1, 0.25, 0.5],
    "smoothing": ["off", "on"],
}


def case_for(sweep: str, value, scenario: str = "forward") -> dict:
    case = {"scenario_name": scenario, "controller": "mppi", "buoyancy": None}
    if sweep == "samples":
        case["samples"] = int(value)
    elif sweep == "horizon":
        case["horizon"] = int(value)
    elif sweep == "noise":
        case["config_changes"] = {"noise_std": float(value)}
    else:
        case["config_changes"] = {"smoothing": (25, 5) if value == "on" else None}
    return case


def main(argv=None) -> int:
    p = script_parser(__doc__)
    add_batch_arguments(p)
    p.add_argument("--sweep", nargs="+", default=list(DEFAULTS), choices=list(DEFAULTS),
                   help="ablations to run (default: all four)")
    p.add_argument("--values", nargs="+", default=None, help="values for a single --sweep")
    p.add_argument("--scenario", default="forward", help="the task swept: a built-in name or a scenario file (default forward)")
    args = p.parse_args(argv)
    if args.values and len(args.sweep) != 1:
        p.error("--values needs exactly one --sweep")
    sweeps = {s: [{**case_for(s, v, args.scenario), "label": f"sweep_{s}_{v}"} for v in args.values or DEFAULTS[s]]
              for s in args.sweep}  # fmt: skip
    claim_outputs(args, [c for cases in sweeps.values() for c in cases], stem=lambda c: c["label"],
                  tables=[f"sweep_{s}" for s in sweeps])  # every sweep's files, before the first runs
    for sweep, cases in sweeps.items():  # one study per sweep: its cases of equal K and T share a batch
        values = args.values or DEFAULTS[sweep]
        runs = [r for _, r in run_study(args, cases, stem=lambda c: c["label"])]
        mission = bool(runs) and runs[0].metrics["cross_track_rms_error"] is not None
        rows = []
        for value, r in zip(values, runs):
            if r.error is not None:  # the run stopped early: its row says why instead of partial figures
                print(f"sweeps: {sweep} = {value} failed: {r.error}", file=sys.stderr)
                rows.append([str(value), f"failed: {r.error}", *["-"] * 7])
                continue
            m = r.metrics
            jitter = float(np.mean(np.abs(np.diff(r.commands, axis=0)))) if len(r.commands) > 1 else 0.0
            rows.append(
                [str(value), m["response_time"]["x"], m["overshoot"]["x"], m["steady_error"]["x"], m["rms_error"]["x"],
                 m["final_error"], jitter, m["energy"] / 1e3, m["compute_ms"]["p50"]]
                + ([m["cross_track_rms_error"], m["cross_track_max_error"], m["reference_rms_error"] or "-"]
                   if mission else [])
            )  # fmt: skip
        header = [sweep, "x response (s)", "x overshoot (m)", "x steady (m)", "x rms (m)", "final error (m)",
                  "jitter (N/step)", "energy (kN s)", "compute p50 (ms)"]  # fmt: skip
        if mission:
            header += ["cross-track rms (m)", "cross-track max (m)", "reference rms (m)"]
        emit(args, f"sweep_{sweep}", f"### {sweep}\n\n" + markdown_table(header, rows))
    return 0


if __name__ == "__main__":
    main_guard(main)
