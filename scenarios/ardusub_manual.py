"""What ArduSub's MANUAL mode costs on the built-in goal tasks (BlueROV2 Heavy): the MPPI wrench sent
through MANUAL_CONTROL (ArduSub's joystick scaling and vectored-6DOF mix, no roll or pitch command,
warp_mppi.mavlink.ardusub) against the full 6-DOF wrench through the plant's thruster allocation.
Lockstep, control period 0.1 s, the plant of the vehicle file (RK4 at 0.01 s); needs the mavlink extra.

    python scenarios/ardusub_manual.py [--tasks forward back up down] [--samples 2000] [--gains 0.5 1.0]
"""

import argparse

import numpy as np

from warp_mppi import load
from warp_mppi.control import MPPIConfig, MPPIController
from warp_mppi.experiments import get_scenario
from warp_mppi.experiments.study import main_guard
from warp_mppi.sim import Simulator
from warp_mppi.state import euler_from_rotation, rotation_matrix


def fly(task: str, samples: int, gain: float | None, seed: int) -> tuple:
    """(time to 0.1 m or None, final error m, max |roll| or |pitch| deg) of one run; gain None: 6-DOF."""
    from warp_mppi.mavlink import ardusub, bridge

    plant, model = load("bluerov2-heavy"), load("bluerov2-heavy", variant="controller")
    thr = plant.thrusters
    sc = get_scenario(task, vehicle="bluerov2-heavy")
    goal = sc.waypoints[-1]
    cal = mapper = None
    limits = None
    if gain is not None:
        cal = ardusub.Calibration.from_vehicle(plant, gain=gain)
        mapper = ardusub.ManualMapper(thr.allocation_matrix, cal, thr.min_thrust, thr.max_thrust)
        limits = tuple(bridge.controller_limits(mapper))
    ctl = MPPIController(MPPIConfig(samples=samples, action_limits=limits, state_weights=sc.state_weights, seed=seed),
                         model, goal)  # fmt: skip
    sim = Simulator(plant, thrusters=gain is None, physics_dt=sc.physics_dt)
    sim.reset(sc.start)
    x, reach, tilt = sim.states[0], None, 0.0
    for k in range(int(round(sc.duration / sc.control_period))):
        u = ctl.command(x)
        if mapper is not None:  # what ArduSub makes of the MANUAL_CONTROL message
            pwm = ardusub.manual_control_to_pwm(*mapper.manual_control(u), cal)
            u = thr.allocation_matrix @ np.clip(cal.curve.to_thrust(pwm), thr.min_thrust, thr.max_thrust)
        x = sim.step(u, sc.control_period)[0]
        err = float(np.linalg.norm(x[:3] - goal[:3]))
        if reach is None and err < 0.1:
            reach = (k + 1) * sc.control_period
        tilt = max(tilt, float(np.degrees(np.max(np.abs(euler_from_rotation(rotation_matrix(x[3:7]))[:2])))))
    return reach, err, tilt


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", nargs="+", default=["forward", "back", "up", "down"])
    p.add_argument("--samples", type=int, default=2000)
    p.add_argument("--gains", nargs="+", type=float, default=[0.5, 1.0], help="ArduSub pilot gains to try")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    print("| task | command path | time to 0.1 m (s) | final error (m) | max roll or pitch (deg) |")
    print("|---|---|---:|---:|---:|")
    for task in args.tasks:
        for gain in [None, *args.gains]:
            name = "6-DOF wrench, thruster allocation" if gain is None else f"MANUAL_CONTROL, pilot gain {gain:g}"
            reach, err, tilt = fly(task, args.samples, gain, args.seed)
            print(f"| {task} | {name} | {'-' if reach is None else f'{reach:.1f}'} | {err:.3f} | {tilt:.1f} |",
                  flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    main_guard(main)
