"""The ``warp-mppi`` command line, and the argument handling the scripts in ``scenarios/`` share.

    warp-mppi list
    warp-mppi check-vehicle NAME|FILE
    warp-mppi new-vehicle NAME [--out FILE] [--force]
    warp-mppi run SCENARIO [--vehicle NAME|FILE] [--controller mppi|pid|cascade] [--buoyancy ...] [--device ...]
                  [--samples K] [--horizon T] [--duration S] [--seed N] [--record PATH]
                  [--cpu-rollout lanes|scalar] [--path FILE] [--json PATH] [--config FILE] [--force]
    warp-mppi tune SCENARIO... [--vehicle NAME|FILE] [--space FILE] [--trials N] [--seeds N] [--generation B]
                  [--samples K] [--held-out N] [--duration S] [--device ...] [--out DIR] [--force|--resume] [--ray ADDRESS]
    warp-mppi identify [LOG.csv|LOG.mcap] --vehicle NAME|FILE [--output FITTED.yaml] [--manoeuvre SCENARIO.yaml]
                  [--physics-dt S] [--odometry-topic T] [--wrench-topic T] [--force]
    warp-mppi bake-grid MESH --out GRID.npz [--vehicle NAME|FILE] [--position X Y Z] [--yaw DEG] [--scale S]
                  [--cell M] [--padding M] [--force]

Errors (unknown names, bad values, unwritable or clashing paths) print one line and exit with status
2 before anything runs or is written; a failure while running (a full disk, a run-away plant) prints
one line and exits 1; SIGINT, SIGTERM and SIGHUP end the run cleanly (the recording is completed)
with status 130, 143 and 129. Output files appear complete or not at all (docs/reliability.md).
"""

from __future__ import annotations

import re
import sys

from . import files, vehicles
from .vehicles import check as vehicle_check
from .devices import quiet_warp
from .control.mppi import CPU_ROLLOUTS, DEFAULT_NOISE_STD, config_file_fields
from .experiments import SCENARIOS, get_scenario, run_case, summary_line
from .experiments.scenario import SCENARIO_SUFFIXES, load_path, with_path
from .experiments.study import (
    EXIT_USAGE,  # noqa: F401  (the exit status of usage errors, re-exported)
    Parser,
    UsageError,
    non_negative_int,
    positive_float,
    positive_int,
    samples_int,
    add_common_arguments,
    check_distinct,
    check_kernel_cache,
    claim_output,
    counted_warnings,
    exit_status,
    guarded,
    input_files,
)


def _parser() -> Parser:
    p = Parser(prog="warp-mppi", description="MPPI control of underwater vehicles on NVIDIA Warp")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)
    sub.add_parser("list", help="list the vehicles and scenarios")
    c = sub.add_parser("check-vehicle", help="print what the loader derives from a vehicle file, or its one-line error")
    c.add_argument("vehicle", help="built-in vehicle name or vehicle YAML file")
    n = sub.add_parser("new-vehicle", help="write a minimal vehicle file to start from")
    n.add_argument("name", help="vehicle name (letters, digits, - and _)")
    n.add_argument("--out", metavar="FILE", default=None, help="file to write (default: NAME.yaml here)")
    n.add_argument("--force", action="store_true", help="overwrite an existing file")
    r = sub.add_parser("run", help="run a scenario and print its metrics")
    r.add_argument("scenario", help="scenario name (see `warp-mppi list`) or a scenario .json/.yaml file")
    r.add_argument("--controller", default="mppi", help="mppi (default), pid or cascade")
    r.add_argument("--buoyancy", default=None, help="plant buoyancy variant of the vehicle (default: scenario's)")
    add_common_arguments(r)
    r.add_argument("--cpu-rollout", default="lanes", choices=CPU_ROLLOUTS,
                   help="MPPI rollout driver on the CPU: lanes (default, SIMD) or scalar; same results")  # fmt: skip
    r.add_argument("--path", metavar="FILE", default=None,
                   help="follow this path instead of the scenario's mission: a .yaml/.json file holding a scenario "
                        "file's path mapping (points, speed, heading, corner_radius); the run lasts the path's time "
                        "+ 15 %% + 20 s unless --duration")  # fmt: skip
    r.add_argument("--json", metavar="PATH", default=None, help="write the metrics as JSON")
    t = sub.add_parser("tune", help="tune the MPPI parameters for a vehicle: a batched Optuna study (docs/tuning.md)")
    t.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="built-in scenario names or scenario files")
    t.add_argument("--vehicle", default="rexrov2", help="built-in vehicle name or vehicle YAML file (default rexrov2)")
    t.add_argument("--space", metavar="FILE", default=None,
                   help="search space YAML/JSON (space: {name: {low, high, log} | {choices}}, objective: {time, "
                        "error, effort, collision}); default: the built-in space")  # fmt: skip
    t.add_argument("--trials", type=positive_int, default=64, help="budget: finished trials (default 64)")
    t.add_argument("--seeds", type=positive_int, default=2, help="training seeds per trial and scenario (default 2)")
    t.add_argument("--generation", type=positive_int, default=16, metavar="B",
                   help="trials per generation, run as one batch per scenario (default 16)")  # fmt: skip
    t.add_argument("--samples", type=samples_int, default=1000, help="K during the search (default 1000)")
    t.add_argument("--held-out", type=non_negative_int, default=10, metavar="N",
                   help="check the best against the defaults on seeds 1000 ... 1000 + N - 1 at MPPIConfig's "
                        "default K (default 10; 0: no check)")  # fmt: skip
    t.add_argument("--duration", type=positive_float, default=None, help="simulated seconds per run (default: scenario's)")
    t.add_argument("--device", default="cpu", help="Warp device: cpu (default) or cuda[:N]")
    t.add_argument("--out", metavar="DIR", default=None,
                   help="write best.yaml (load it with --config), report.md and study.log (Optuna's journal) here")
    t.add_argument("--force", action="store_true", help="start a new study over the files in --out")
    t.add_argument("--resume", action="store_true", help="continue the study in --out up to --trials")
    t.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run each generation's batches as Ray tasks: 'auto' or ray://HOST:10001 (extra cluster)")
    t.add_argument("-v", "--verbose", action="store_true", help="show Warp's own messages")
    i = sub.add_parser("identify", help="fit damping, added mass and buoyancy to a log (warp_mppi.identify)")
    i.add_argument("log", nargs="?", default=None,
                   help="CSV log (time, x0 ... x12, thruster forces f0 ... or the wrench u0 ... u5; result CSVs qualify) "
                        "or .mcap with Odometry and WrenchStamped topics (extra mcap)")  # fmt: skip
    i.add_argument("--vehicle", required=True, help="built-in vehicle name or vehicle YAML file (the rigid body and the start)")
    i.add_argument("--output", metavar="FITTED.yaml", default=None, help="write the vehicle file with the fitted values")
    i.add_argument("--manoeuvre", metavar="SCENARIO.yaml", default=None,
                   help="write the excitation manoeuvre (a scenario file) to fly for the log")  # fmt: skip
    i.add_argument("--physics-dt", type=float, default=None, metavar="S",
                   help="the log comes from warp_mppi's simulator with this physics_dt (its thruster lag is "
                        "stepped); default: real thrusters (a continuous lag)")  # fmt: skip
    i.add_argument("--odometry-topic", default=None, help="MCAP: the nav_msgs/Odometry topic (default: the only one)")
    i.add_argument("--wrench-topic", default=None, help="MCAP: the geometry_msgs/WrenchStamped topic (default: the only one)")
    i.add_argument("--force", action="store_true", help="overwrite existing output files")
    b = sub.add_parser("bake-grid", help="bake a mesh (STL/OBJ, extra maps) into a distance grid file once, for a "
                                         "scenario's mesh obstacle to load (its grid key) instead of baking it")  # fmt: skip
    b.add_argument("mesh", help="the structure's mesh file (.stl or .obj)")
    b.add_argument("--out", metavar="GRID.npz", required=True, help="the distance grid file to write (.npz)")
    b.add_argument("--vehicle", default="rexrov2",
                   help="built-in vehicle name or vehicle YAML file whose collision spheres give the cell and the "
                        "padding, as a scenario with this vehicle bakes them (default rexrov2)")  # fmt: skip
    b.add_argument("--position", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "Z"),
                   help="where the mesh is placed (m, world ENU), as the scenario's position (default 0 0 0)")
    b.add_argument("--yaw", type=float, default=0.0,
                   help="rotation about z (degrees), as the scenario's yaw (default 0)")
    b.add_argument("--scale", type=positive_float, default=1.0,
                   help="scale factor, as the scenario's scale (default 1)")
    b.add_argument("--cell", type=positive_float, default=None, metavar="M",
                   help="grid spacing (m; default: a quarter of the vehicle's smallest collision sphere)")
    b.add_argument("--padding", type=positive_float, default=None, metavar="M",
                   help="room around the mesh (m; default: the vehicle's largest collision sphere + a quarter "
                        "of its hull length)")  # fmt: skip
    b.add_argument("--force", action="store_true", help="overwrite an existing grid file")
    return p


def _bake_grid(args) -> int:
    import time

    from .structures import MeshObstacle, grid_cell_for, grid_padding_for

    vehicle = vehicles.load(args.vehicle)  # a bad name or file: one line, exit 2
    if not args.out.endswith(".npz"):
        raise UsageError(f"--out must end in .npz, got {args.out!r}")
    _check_folder("distance grid file", args.out)
    check_distinct({"--out": args.out}, {"mesh file": args.mesh, **input_files(vehicle=args.vehicle)})
    out = claim_output(args.out, args.force, "distance grid file")
    cell = args.cell if args.cell is not None else grid_cell_for(vehicle)
    padding = args.padding if args.padding is not None else grid_padding_for(vehicle)
    start = time.perf_counter()
    mesh = MeshObstacle.from_file(args.mesh, position=args.position, yaw=args.yaw, scale=args.scale, cell=cell,
                                  padding=padding)  # fmt: skip
    seconds = time.perf_counter() - start
    g = mesh.grid
    g.save(out, force=args.force)
    nz, ny, nx = g.values.shape
    print(f"baked {args.mesh} ({len(mesh.faces)} triangles{'' if mesh.watertight else ', not watertight'}) into "
          f"{nx} x {ny} x {nz} samples, cell {g.cell:.4g} m, padding {padding:.4g} m, box "
          f"{[round(float(v), 3) for v in g.lower]} .. {[round(float(v), 3) for v in g.upper]} m, in {seconds:.2f} s")
    entry = (f"{{type: mesh, file: {args.mesh}, position: {[float(v) for v in args.position]}, yaw: {args.yaw:g}, "
             f"scale: {args.scale:g}, grid: {out.name}}}")  # fmt: skip
    print(f"distance grid written to {out}; a scenario file beside it loads it with the obstacle {entry} "
          "(the same placement; file names relative to the scenario file)")
    return 0


def _identify(args) -> int:
    from . import identify  # NumPy only; imported when asked for

    vehicle = vehicles.load(args.vehicle)  # a bad name or file: VehicleFileError, exit 2
    if args.log is None and args.manoeuvre is None:
        raise UsageError("identify needs a LOG to fit, --manoeuvre PATH to write the excitation manoeuvre, or both")
    if args.output is not None and args.log is None:
        raise UsageError("--output needs a LOG to fit")
    if args.physics_dt is not None and not 0.0 < args.physics_dt <= 1.0:
        raise UsageError(f"--physics-dt must lie in (0, 1] s, got {args.physics_dt:g}")
    check_distinct({"--output": args.output, "--manoeuvre": args.manoeuvre},
                   {**input_files(vehicle=args.vehicle), **({"log": args.log} if args.log else {})})  # fmt: skip
    out = claim_output(args.output, args.force, "fitted vehicle file") if args.output else None
    man = claim_output(args.manoeuvre, args.force, "excitation scenario") if args.manoeuvre else None
    if man is not None:
        identify.write_excitation(man, args.vehicle, force=args.force)
        print(f"excitation manoeuvre written to {man}; fly it and log time, state and thruster forces")
    if args.log is None:
        return 0
    if str(args.log).endswith(".mcap"):
        log = identify.read_mcap(args.log, odometry_topic=args.odometry_topic, wrench_topic=args.wrench_topic)
    else:
        log = identify.read_csv(args.log, vehicle, thrust_substep=args.physics_dt)
    result = identify.fit(vehicle, log)
    print(result.table(vehicle))
    if out is not None:
        files.write_text(out, identify.fitted_vehicle_text(args.vehicle, result, str(args.log)), overwrite=args.force)
        print(f"fitted vehicle written to {out}")
    return 0


def _tune(args, argv) -> int:
    from .experiments.tuning import load_space, tune

    space, weights = load_space(args.space) if args.space else (None, None)
    check_kernel_cache()
    command = "warp-mppi " + " ".join(sys.argv[1:] if argv is None else argv)
    result = tune(args.scenarios, vehicle=args.vehicle, space=space, weights=weights, trials=args.trials,
                  seeds=args.seeds, samples=args.samples, generation=args.generation, duration=args.duration,
                  device=args.device, out=args.out, force=args.force, resume=args.resume, ray=args.ray,
                  held_out_seeds=range(1000, 1000 + args.held_out), command=command,
                  progress=lambda line: print(line, file=sys.stderr, flush=True))  # fmt: skip
    print(result.report)
    for what, path in result.files.items():
        print(f"{what}: {path}")
    return 0


def _progress(step: int, total: int) -> None:
    if step == total or step % max(1, total // 20) == 0:
        print(f"\r  step {step}/{total}", end="\n" if step == total else "", file=sys.stderr, flush=True)


def _check_folder(what: str, path: str) -> None:
    """UsageError if ``path`` is not a possible file name (:func:`warp_mppi.files.check_path`) or its
    folder does not exist (``what``: "metrics file", "recording", ... for the message)."""
    try:
        folder = files.check_path(path, what).parent
        missing = not folder.is_dir()
    except (ValueError, OSError) as exc:
        raise UsageError(str(exc) if isinstance(exc, ValueError) else f"{what} {path}: {exc.strerror or exc}") from None
    if missing:
        raise UsageError(f"{what} {path}: the folder {folder} does not exist; create it first (mkdir -p {folder})")


def _new_vehicle(args) -> int:
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_-]*", args.name):
        raise UsageError(f"vehicle name must be letters, digits, - and _ (starting with a letter or digit), got {args.name!r}")
    out = args.out or f"{args.name}.yaml"
    if not out.endswith((".yaml", ".yml")):
        raise UsageError(f"--out must end in .yaml or .yml, got {out!r}")
    _check_folder("vehicle file", out)
    path = claim_output(out, args.force, "vehicle file")
    files.write_text(path, vehicle_check.template(args.name, out), overwrite=args.force)
    print(f"wrote {path}: a six-thruster vehicle that loads; put in your vehicle's numbers (docs/vehicles.md), "
          f"then run: warp-mppi check-vehicle {path}")  # fmt: skip
    return 0


def _run(argv, program: bool = False) -> int:
    args = _parser().parse_args(argv)
    if program:
        quiet_warp(verbose=getattr(args, "verbose", False))
    if args.command == "identify":
        return _identify(args)
    if args.command == "tune":
        return _tune(args, argv)
    if args.command == "bake-grid":
        return _bake_grid(args)
    if args.command == "list":
        print("vehicles:")
        for name in vehicles.builtin_vehicles():
            v = vehicles.load(name)
            print(f"  {name:22s} {v.mass:.1f} kg, {v.thrusters.count if v.thrusters else 0} thrusters, "
                  f"buoyancy variants: {', '.join(v.buoyancy_variants) or '-'}")  # fmt: skip
        print("scenarios:")
        for name, built_in in SCENARIOS.items():
            print(f"  {name:22s} {built_in.description}")
        return 0
    if args.command == "check-vehicle":
        print(vehicle_check.report(args.vehicle, default_noise_std=DEFAULT_NOISE_STD))
        return 0
    if args.command == "new-vehicle":
        return _new_vehicle(args)
    if args.scenario not in SCENARIOS and not args.scenario.endswith(SCENARIO_SUFFIXES):
        raise UsageError(f"unknown scenario {args.scenario!r}; choose one of {', '.join(SCENARIOS)}")
    if args.record and not args.record.endswith(".rrd"):
        raise UsageError(f"recording path must end in .rrd, got {args.record!r}")
    # everything is checked before anything is written: the scenario (file), the outputs, the cache
    changes = {k: v for k, v in (("vehicle", args.vehicle), ("buoyancy", args.buoyancy), ("duration", args.duration))
               if v is not None}  # fmt: skip
    scenario = get_scenario(args.scenario, **changes)
    if args.config is not None:
        config_file_fields(args.config)  # a bad file: one line, exit 2, before anything runs
    mission = {}
    if args.path is not None:
        scenario = with_path(scenario, load_path(args.path), duration=args.duration)
        mission = {"waypoints": (), "path": scenario.path, "trajectory": None, "duration": scenario.duration}
    check_distinct({"--json": args.json, "--record": args.record},
                   {**input_files(args.scenario, scenario.vehicle, args.config),
                    **({"path file": args.path} if args.path else {})})  # fmt: skip
    for what, path in (("metrics file", args.json), ("recording", args.record)):
        if path:  # a typo in a folder name should not create folders
            _check_folder(what, path)
    check_kernel_cache()
    json_path = claim_output(args.json, args.force, "metrics file") if args.json else None
    if args.record:
        claim_output(args.record, args.force, "recording")
    results = []
    with counted_warnings(results):  # MPPI's warnings: one counted line each, after the run
        result = run_case(
            args.scenario, args.controller, args.buoyancy, vehicle=args.vehicle, preset=args.preset,
            device=args.device, samples=args.samples, horizon=args.horizon, duration=args.duration, seed=args.seed,
            record=args.record, rollouts=args.rollouts, force=args.force,
            config_changes={"cpu_rollout": args.cpu_rollout}, scenario_changes=mission, config_file=args.config,
            progress=_progress if sys.stderr.isatty() else None, action_space=args.action_space,
        )  # fmt: skip
        results.append(result)
    print(summary_line(result))
    if json_path is not None:
        files.write_text(json_path, result.metrics_json(), overwrite=args.force)
        print(f"metrics written to {json_path}")
    if args.record:
        print(f"recording written to {args.record}; open it with: rerun {args.record}")
    return 0


def main(argv=None) -> int:
    """Run the command line ``argv`` (default: ``sys.argv[1:]``, as the ``warp-mppi`` program) and
    return the exit status. Run as the program, it keeps Warp quiet unless ``-v`` is given
    (:func:`warp_mppi.devices.quiet_warp`); called with ``argv`` from other code it leaves Warp's
    configuration alone."""
    program = argv is None
    code = guarded(lambda: _run(argv, program), "warp-mppi", "; the recording (if any) holds the steps run so far")
    return exit_status(code, program=program)


if __name__ == "__main__":
    sys.exit(main())
