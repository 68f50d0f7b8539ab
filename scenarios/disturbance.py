"""Step disturbance during a hold: at t = 20 s a sideways push (20 % of the vehicle's y action limit,
500 N on the RexROV2) starts and stays; peak position error after it and the time to get back within
0.05 m (and stay), for MPPI and both PIDs.

    python scenarios/disturbance.py [--controllers mppi pid cascade] [--preset default|paper]
        [--vehicle NAME|FILE] [--device cpu] [--seed 0] [--duration 60] [--out DIR] [--record DIR]
"""

import numpy as np

from warp_mppi.experiments import CONTROLLERS, get_scenario
from warp_mppi.experiments.study import emit, main_guard, markdown_table, run_cases, script_parser

TOLERANCE = 0.05  # m


def recovery(t: np.ndarray, error: np.ndarray, start: float) -> tuple[float, float | None]:
    """Peak error after ``start`` and the time after it from which the error stays below TOLERANCE."""
    after = t >= start
    peak = float(np.max(error[after]))
    outside = np.nonzero(after & (error >= TOLERANCE))[0]
    if len(outside) == 0:
        return peak, 0.0
    if outside[-1] == len(t) - 1:
        return peak, None  # not recovered by the end
    return peak, float(t[outside[-1] + 1] - start)


def main(argv=None) -> int:
    p = script_parser(__doc__)
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS,
                   help="controllers to run (default: all)")
    args = p.parse_args(argv)
    cases = [{"scenario_name": "step-disturbance", "controller": c} for c in args.controllers]
    push = get_scenario("step-disturbance", vehicle=args.vehicle or "rexrov2").external_forces[0]
    rows = []
    for case, r in run_cases(args, cases, stem=lambda c: f"step-disturbance_{c['controller']}", tables=["step_disturbance"]):
        error = np.linalg.norm(r.states[:, :3] - r.states[0, :3], axis=1)
        peak, back = recovery(r.time, error, push[0])
        rows.append([case["controller"], float(np.linalg.norm(push[1][:3])), peak, back,
                     r.metrics["steady_error"]["y"]])  # fmt: skip
    header = ["controller", "push (N)", "peak error (m)", f"recovery to < {TOLERANCE} m (s)", "y steady (m)"]
    emit(args, "step_disturbance", markdown_table(header, rows))
    return 0


if __name__ == "__main__":
    main_guard(main)
