"""Quiet at hold: what the online estimate costs a station hold under measurement noise. The plant is
the RexROV2's own prediction model (its RK2, sub-stepped at 0.01 s, with its thrusters' lag and
thrust limits three times the file's, so that every command is delivered), holding (0, 0, -50) from
rest with the robustness suite's measurement noise; the mean position error over the commands after
the first 10 s, per noise seed, against the estimate off (paired by seed, +- its standard error).
Rows: the estimate off, the default (constant wrench), the default with the quiet gain
(``disturbance_quiet_time_constant``), ``adaptive``, ``adaptive`` with the quiet gain, and ``--config
FILE`` if given. All seeds of a row run in one batched controller (MPPI seeds 1 ... N).

    python scenarios/hold.py [--seeds 24] [--commands 400] [--quiet 6] [--samples 2000] [--horizon 25]
        [--config FILE] [--device cpu] [--out DIR]

docs/results.md ("The quiet gain") gives the figures of 2026-12-17.
"""

import dataclasses

import numpy as np

from warp_mppi import load
from warp_mppi.control import MPPIBatch, MPPIConfig
from warp_mppi.experiments.study import emit, main_guard, markdown_table, positive_float, positive_int, script_parser
from warp_mppi.sim import Simulator
from warp_mppi.state import make_state

DT = 0.1
NOISE = np.r_[[0.05] * 3, [0.005] * 4, [0.02] * 6]  # the robustness suite's measurement noise
SETTLE = 100  # commands left out of the mean (10 s)


def hold_errors(config: MPPIConfig, seeds: int, commands: int) -> np.ndarray:
    """(seeds,) mean position error (m) over commands SETTLE ... commands of each noise seed."""
    vehicle = load("rexrov2", variant="controller")
    thr = vehicle.thrusters
    plant = dataclasses.replace(vehicle, thrusters=dataclasses.replace(thr, max_thrust=3.0 * thr.max_thrust,
                                                                       min_thrust=3.0 * thr.min_thrust))  # fmt: skip
    hold = np.tile(make_state([0.0, 0.0, -50.0]), (seeds, 1))
    ctl = MPPIBatch(config, vehicle, hold, seeds=np.arange(seeds) + 1)
    sim = Simulator(plant, n_envs=seeds, physics_dt=DT / 10, integrator="rk2", device=config.device)
    sim.reset(hold)
    rngs = [np.random.default_rng(s) for s in range(seeds)]
    x, err = sim.states, []
    for _ in range(commands):
        measured = x + np.stack([r.normal(size=13) for r in rngs]) * NOISE
        x = sim.step(ctl.command(measured), DT)
        err.append(np.linalg.norm(x[:, :3] - hold[:, :3], axis=1))
    return np.mean(err[SETTLE:], axis=0)


def main(argv=None) -> int:
    p = script_parser(__doc__)
    p.add_argument("--seeds", type=positive_int, default=24, help="noise seeds 0 ... N-1 (24)")
    p.add_argument("--commands", type=positive_int, default=400, help=f"commands per run, > {SETTLE} (400)")
    p.add_argument("--quiet", type=positive_float, default=6.0, help="the quiet gain's time constant (s) of its rows (6)")
    args = p.parse_args(argv)
    if args.commands <= SETTLE:
        p.error(f"--commands must be > {SETTLE} (the first {SETTLE} are left out), got {args.commands}")
    base = dict(samples=args.samples, horizon=args.horizon, device=args.device)
    rows_cfg = [("off", MPPIConfig(estimate_disturbance=False, **base)), ("default (constant)", MPPIConfig(**base)),
                (f"default, quiet {args.quiet:g} s", MPPIConfig(disturbance_quiet_time_constant=args.quiet, **base)),
                ("adaptive", MPPIConfig.adaptive(**base)),
                (f"adaptive, quiet {args.quiet:g} s", MPPIConfig.adaptive(disturbance_quiet_time_constant=args.quiet, **base))]  # fmt: skip
    if args.config:
        rows_cfg.append((args.config, MPPIConfig.from_file(args.config, **base)))
    errors = {name: hold_errors(cfg, args.seeds, args.commands) for name, cfg in rows_cfg}
    off = errors["off"]
    rows = []
    for name, e in errors.items():
        rel = e / off - 1.0
        paired = "" if name == "off" else f"{100 * rel.mean():+.1f} % +- {100 * rel.std() / np.sqrt(len(rel)):.1f}"
        rows.append([name, f"{e.mean():.4f}", paired])
    emit(args, "hold", markdown_table(["estimate", "mean hold error (m)", "against the estimate off"], rows))
    return 0


if __name__ == "__main__":
    main_guard(main)
