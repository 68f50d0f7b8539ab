"""The seafloor and structures: terrain-survey (a lawnmower at 2 m altitude over a generated seabed
with a ridge, across a current) and harbour (a goal under a pier's deck, between its piles, beside a
quay wall) for MPPI, against the targets scaled with the vehicle (and the PID baselines, on request).

    python scenarios/terrain.py [--tasks terrain-survey harbour] [--controllers mppi pid cascade]
        [--vehicle NAME|FILE] [--device cpu] [--seed 0] [--duration S] [--out DIR] [--record DIR]

One row per task and controller (default MPPI only; the PIDs get line-of-sight guidance and, with
an altitude, an altitude hold over the seafloor under them): seafloor contacts and collisions, the
lowest point of the hull above the bottom (m), the altitude RMS error (m, of the hull's bottom, past
the first 5 % of the path), the horizontal cross-track RMS error (m), completion, the final error
(m), the hull's clearance from the structures (exact mesh distances, m) and the median command
time; then each target of issue 22 scaled by the scene's scale s (the built-ins' docstrings) and
whether the run meets it, and for MPPI's terrain-survey how much of the asked altitude the
collision body (with the default margin) allows along the flown track
(warp_mppi.terrain.Seafloor.least_altitude, less the hull bottom's depth below the reference point):
the RMS of the shortfall bounds the altitude error from below for any controller that keeps the body
clear at the run's attitudes.
"""

import sys

import numpy as np

from warp_mppi import vehicles
from warp_mppi.control.mppi import COLLISION_MARGIN_FRACTION
from warp_mppi.experiments import CONTROLLERS, get_scenario
from warp_mppi.experiments.scenario import REFERENCE_SIZE
from warp_mppi.experiments.study import emit, main_guard, markdown_table, run_cases, script_parser
from warp_mppi.terrain import hull_bottom_depth

TASKS = ("terrain-survey", "harbour")


def targets(task: str, m: dict, s: float) -> list[str]:
    """The issue's targets (RexROV2 figures times s) and whether ``m`` meets each."""
    ok = lambda b: "yes" if b else "NO"  # noqa: E731
    le = lambda v, bound: ok(v is not None and v <= bound)  # noqa: E731 (None: not measured, e.g. a short run)
    if task == "terrain-survey":
        return [f"no seafloor contact: {ok(m['seafloor_contacts'] == 0)}",
                f"altitude rms <= {0.3 * s:.3g} m: {le(m['altitude_rms_error'], 0.3 * s)}",
                f"cross-track rms <= {0.15 * s:.3g} m: {le(m['cross_track_rms_error'], 0.15 * s)}",
                f"completed: {ok(m['completed'])}"]  # fmt: skip
    return [f"final error <= {0.05 * s:.3g} m: {le(m['final_error'], 0.05 * s)}",
            f"hull clear of structures and bottom: {ok(m['collisions'] == 0)}"]  # fmt: skip


def main(argv=None) -> int:
    p = script_parser(__doc__)
    p.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS, help="scenes to run (default both)")
    p.add_argument("--controllers", nargs="+", default=["mppi"], choices=CONTROLLERS,
                   help="controllers to run (default mppi; the PIDs for comparison)")  # fmt: skip
    args = p.parse_args(argv)
    vehicle = args.vehicle or "rexrov2"
    s = float(max(vehicles.load(vehicle).hull.size / REFERENCE_SIZE))
    cases = [{"scenario_name": t, "controller": c, "buoyancy": "neutral"} for t in args.tasks for c in args.controllers]
    table = f"terrain_{vehicle.replace('/', '_')}"
    rows, checks = [], []
    stem = lambda c: c["scenario_name"] + ("" if c["controller"] == "mppi" else f"_{c['controller']}")  # noqa: E731
    for case, r in run_cases(args, cases, stem=stem, tables=[table]):
        task, name = case["scenario_name"], case["controller"]
        if r.error is not None:
            print(f"terrain: {task} {name} failed: {r.error}", file=sys.stderr)
            rows.append([task, name, f"failed: {r.error}", *["-"] * 8])
            continue
        m = r.metrics
        done = "-" if m["completed"] is None else ("yes" if m["completed"] else "no")
        rows.append([task, name, m["seafloor_contacts"], m["collisions"], m["min_altitude"], m["altitude_rms_error"],
                     m["cross_track_rms_error"], done, m["final_error"], m["min_hull_clearance"],
                     m["compute_ms"]["p50"]])  # fmt: skip
        line = f"- {task} ({name}): " + "; ".join(targets(task, m, s))
        sc = get_scenario(task, vehicle=vehicle)
        if sc.altitude is not None and name == "mppi":
            v = sc.controller_vehicle()
            margin = COLLISION_MARGIN_FRACTION * float(v.hull.size[0])
            body = np.array([[*b.center, b.radius + margin] for b in v.collision_spheres])
            least = sc.seafloor.least_altitude(r.states, body) - hull_bottom_depth(v.hull)
            short = np.maximum(0.0, least - sc.altitude)
            rms = float(np.sqrt(np.mean(short**2)))
            line += (f"; the collision body with its margin needs more than {sc.altitude:.3g} m at "
                     f"{100 * np.mean(short > 0):.0f} % of the states, RMS shortfall {rms:.3f} m")  # fmt: skip
        checks.append(line)
    header = ["task", "controller", "seafloor contacts", "collisions", "min altitude (m)", "altitude rms (m)",
              "cross-track rms (m)", "completed", "final error (m)", "min hull clearance (m)", "command p50 (ms)"]  # fmt: skip
    sc = get_scenario(args.tasks[0], vehicle=vehicle)
    emit(args, table, f"{sc.vehicle}, scene scale s = {s:.3g}\n\n" + markdown_table(header, rows) + "\n\n"
         + "\n".join(checks))  # fmt: skip
    return 0


if __name__ == "__main__":
    main_guard(main)
