"""The ``warp-mppi`` command line, and the argument handling the scripts in ``scenarios/`` share.

    warp-mppi list
    warp-mppi run SCENARIO [--controller mppi|pid|cascade] [--buoyancy ...] [--device ...]
                  [--samples K] [--horizon T] [--duration S] [--seed N] [--record PATH]
                  [--json PATH] [--force]

Errors (unknown names, bad values, unwritable paths) print one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import tempfile

import numpy as np

from .controller import MPPIConfig
from .scenario import CONTROLLERS, SCENARIOS, get_scenario, make_controller, run, summary_line
from .vehicles import BUOYANCIES

EXIT_USAGE = 2


class UsageError(Exception):
    """A bad argument or path; printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, status 2
        raise UsageError(message)


def _number(kind: type, low: float, strict: bool):
    """An argparse type: ``kind`` (int or float), finite, > low (strict) or >= low."""
    what = f"{'an integer' if kind is int else 'a finite number'} {'>' if strict else '>='} {low:g}"

    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not (v > low if strict else v >= low) or v == float("inf"):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text}")
        return v

    return parse


positive_int = _number(int, 1, strict=False)
non_negative_int = _number(int, 0, strict=False)
positive_float = _number(float, 0.0, strict=True)


def check_writable(path, force: bool, what: str) -> pathlib.Path:
    """``path`` if a file can be written there; UsageError if it exists (and not ``force``) or cannot."""
    p = pathlib.Path(path)
    if p.exists() and not force:
        raise UsageError(f"{what} {p} exists; pass --force to overwrite it")
    if p.is_dir():
        raise UsageError(f"{what} {p} is a directory")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=p.parent, prefix=".warp-mppi-probe-"):
            pass
    except OSError as exc:
        raise UsageError(f"{what} {p} cannot be written: {exc.strerror or exc}") from None
    return p


def check_out_dir(path) -> pathlib.Path:
    """``path`` as a directory that exists or can be made and written; UsageError otherwise."""
    p = pathlib.Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=p, prefix=".warp-mppi-probe-"):
            pass
    except OSError as exc:
        raise UsageError(f"output folder {p} cannot be written: {exc.strerror or exc}") from None
    return p


def add_common_arguments(p: argparse.ArgumentParser, *, record: bool = True) -> None:
    """Flags every scenario script takes."""
    p.add_argument("--device", default="cpu", help="Warp device: cpu (default) or cuda[:N]")
    p.add_argument("--seed", type=non_negative_int, default=0, help="MPPI seed (default 0)")
    p.add_argument("--duration", type=positive_float, default=None, help="simulated seconds (default: scenario's)")
    p.add_argument("--samples", type=positive_int, default=2000, help="MPPI samples K (default 2000)")
    p.add_argument("--horizon", type=positive_int, default=25, help="MPPI horizon T (default 25)")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    if record:
        p.add_argument("--record", metavar="PATH", default=None, help="write a Rerun recording (.rrd)")
        p.add_argument("--rollouts", type=non_negative_int, default=64, help="rollouts logged per step (64)")


def run_case(
    scenario_name: str,
    controller: str,
    buoyancy: str | None = None,
    *,
    device: str = "cpu",
    samples: int = 2000,
    horizon: int = 25,
    duration: float | None = None,
    seed: int = 0,
    record=None,
    rollouts: int = 64,
    force: bool = False,
    config_changes: dict | None = None,
    scenario_changes: dict | None = None,
    state_noise=None,
    progress=None,
):
    """Build and run one scenario x controller x buoyancy case (None: the scenario's); returns the Result.

    ``state_noise`` (13,) adds Gaussian noise to the measured state, drawn from a generator seeded
    with ``seed``.
    """
    if buoyancy is not None and buoyancy not in BUOYANCIES:
        raise UsageError(f"buoyancy must be one of {', '.join(BUOYANCIES)}; got {buoyancy!r}")
    if controller not in CONTROLLERS:
        raise UsageError(f"controller must be one of {', '.join(CONTROLLERS)}; got {controller!r}")
    changes = dict(scenario_changes or {})
    if buoyancy is not None:
        changes["buoyancy"] = buoyancy
    if duration is not None:
        changes["duration"] = duration
    scenario = get_scenario(scenario_name, **changes)
    config = None
    if controller == "mppi":
        config = MPPIConfig(
            samples=samples,
            horizon=horizon,
            seed=seed,
            device=device,
            dt=scenario.control_period,
            state_weights=scenario.state_weights,
            store_rollouts=record is not None and rollouts > 0,
            **(config_changes or {}),
        )
    ctl = make_controller(controller, scenario, config=config)
    options = dict(controller_name=controller, device=device, progress=progress, state_noise=state_noise,
                   rng=np.random.default_rng(seed))  # fmt: skip
    if record is None:
        return run(scenario, ctl, **options)
    from .record import Recorder

    with Recorder(check_writable(record, force, "recording"), scenario, rollouts=rollouts, force=force) as rec:
        return run(scenario, ctl, recorder=rec, **options)


def _parser() -> _Parser:
    p = _Parser(prog="warp-mppi", description="MPPI control of underwater vehicles on NVIDIA Warp")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sub.add_parser("list", help="list the scenarios")
    r = sub.add_parser("run", help="run a scenario and print its metrics")
    r.add_argument("scenario", help="scenario name (see `warp-mppi list`) or a scenario .json file")
    r.add_argument("--controller", default="mppi", help="mppi (default), pid or cascade")
    r.add_argument("--buoyancy", default=None, help=f"plant buoyancy: {', '.join(BUOYANCIES)} (default: scenario's)")
    add_common_arguments(r)
    r.add_argument("--json", metavar="PATH", default=None, help="write the metrics as JSON")
    return p


def _progress(step: int, total: int) -> None:
    if step == total or step % max(1, total // 20) == 0:
        print(f"\r  step {step}/{total}", end="\n" if step == total else "", file=sys.stderr, flush=True)


def main(argv=None) -> int:
    try:
        args = _parser().parse_args(argv)
        if args.command == "list":
            for name, make in SCENARIOS.items():
                print(f"{name:22s} {make().description}")
            return 0
        if args.scenario not in SCENARIOS and not args.scenario.endswith(".json"):
            raise UsageError(f"unknown scenario {args.scenario!r}; choose one of {', '.join(SCENARIOS)}")
        json_path = check_writable(args.json, args.force, "metrics file") if args.json else None
        if args.record:
            check_writable(args.record, args.force, "recording")
        result = run_case(
            args.scenario,
            args.controller,
            args.buoyancy,
            device=args.device,
            samples=args.samples,
            horizon=args.horizon,
            duration=args.duration,
            seed=args.seed,
            record=args.record,
            rollouts=args.rollouts,
            force=args.force,
            progress=_progress if sys.stderr.isatty() else None,
        )
    except UsageError as exc:
        print(f"warp-mppi: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (ValueError, TypeError, FileExistsError) as exc:
        print(f"warp-mppi: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("warp-mppi: interrupted; the recording (if any) holds the steps run so far", file=sys.stderr)
        return 130
    print(summary_line(result))
    if json_path is not None:
        json_path.write_text(result.metrics_json())
        print(f"metrics written to {json_path}")
    if args.record:
        print(f"recording written to {args.record}; open it with: rerun {args.record}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
