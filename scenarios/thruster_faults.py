"""Each thruster of the BlueROV2 Heavy failed in turn: its scaled forward task plus 90 degrees of yaw,
thruster i dead from --fault-time (default 5 s), MPPI in thruster space estimating the health online
(``estimate_thruster_health``), 30 s runs. Per thruster: the final position error, when the failed
thruster was first commanded above 20 % of its range after the failure, when its estimate first fell
below 0.5, the delay between the two (the issue-23 target: <= 3 s), its estimate at the end and the
lowest estimate of the healthy thrusters.

    python scenarios/thruster_faults.py [--fault-time 5.0] [--duration 30] [--vehicle bluerov2-heavy] [--seed 0] [--out DIR]
"""

import numpy as np

from warp_mppi import vehicles
from warp_mppi.experiments import get_scenario
from warp_mppi.experiments.runner import make_controller, prepare_case, run
from warp_mppi.experiments.study import claim_outputs, emit, main_guard, markdown_table, script_parser
from warp_mppi.state import make_state

EXCITATION = 0.2  # the fraction of a thruster's range from which the detection clock runs


class HealthLog:
    """A recorder for :func:`warp_mppi.experiments.run`: the planned thrusts and the health estimate
    at every step."""

    def __init__(self):
        self.thrusts, self.health = [], []

    def log_step(self, step, time, state, command, thrusts, controller, compute_ms):
        self.thrusts.append(np.array(controller.thruster_command))
        self.health.append(np.array(controller.thruster_health))


def main(argv=None) -> int:
    p = script_parser(__doc__)
    p.add_argument("--fault-time", type=float, default=5.0, help="time (s) at which the thruster fails (5)")
    args = p.parse_args(argv)
    if args.record:
        p.error("--record: this script writes no recordings (run one fault with warp-mppi run --record)")
    claim_outputs(args, [], stem=str, tables=["thruster_faults"])  # the table is refused before any run
    vehicle = args.vehicle or "bluerov2-heavy"
    duration = args.duration if args.duration is not None else 30.0
    yaw = np.pi / 2
    goal = get_scenario("forward", vehicle=vehicle).waypoints[0]
    rows = []
    for i in range(vehicles.load(vehicle).thrusters.count):
        changes = {"waypoints": (make_state(goal[:3], (0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2))),),
                   "thruster_faults": ((args.fault_time, i, 0.0),)}  # fmt: skip
        scenario, config = prepare_case("forward", "mppi", vehicle=vehicle, preset=args.preset, device=args.device,
                                        samples=args.samples, horizon=args.horizon, duration=duration, seed=args.seed,
                                        scenario_changes=changes, config_file=args.config, action_space="thrusters",
                                        config_changes={"estimate_thruster_health": True})  # fmt: skip
        ctl = make_controller("mppi", scenario, config=config)
        thr = ctl.vehicle.thrusters
        log = HealthLog()
        r = run(scenario, ctl, controller_name="mppi", device=args.device, recorder=log,
                rng=np.random.default_rng(args.seed))  # fmt: skip
        f, h = np.array(log.thrusts), np.array(log.health)  # step k: commanded at k dt, estimate before it
        t = np.arange(len(f)) * scenario.control_period
        after = t >= args.fault_time - 1e-9
        range_ = np.where(f[:, i] >= 0.0, thr.max_thrust[i], -thr.min_thrust[i])
        big = np.flatnonzero(after & (np.abs(f[:, i]) >= EXCITATION * range_))
        low = np.flatnonzero(after & (h[:, i] < 0.5))
        first = t[big[0]] if len(big) else None
        found = t[low[0]] if len(low) else None
        delay = found - first if first is not None and found is not None else None
        others = np.delete(h, i, axis=1).min()
        rows.append([f"{i}", r.metrics["final_error"], "never" if first is None else first,
                     "not found" if found is None else found, delay, float(h[-1, i]), float(others)])  # fmt: skip
    header = ["failed thruster", "final error (m)", f"first commanded > 20 % after {args.fault_time:g} s (s)",
              "estimate < 0.5 at (s)", "delay (s)", f"its estimate at {duration:g} s", "lowest estimate of another"]
    emit(args, "thruster_faults", markdown_table(header, rows))
    return 0


if __name__ == "__main__":
    main_guard(main)
