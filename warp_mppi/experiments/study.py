"""Shared harness of the scripts in ``scenarios/``: flags, case loops, tables and result files.

Outputs are claimed before the first case runs (:func:`claim_output`: the name is valid, the folder
writable, the file absent unless ``--force``, no other process writing it, no input or other output
of the run at the same path) and written atomically (:mod:`warp_mppi.files`). :func:`guarded` runs a
main function with one-line errors and exit statuses: 2 for usage errors (before anything runs), 1
for failures during the run (a write error, a run-away plant), 128 + N for signal N (SIGINT 130,
SIGTERM 143, SIGHUP 129, SIGUSR1 138, SIGUSR2 140, SIGALRM 142), after the files being written were
completed.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import os
import pathlib
import re
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterable, Sequence

import numpy as np
import warp as wp

from .. import files, vehicles
from ..control.mppi import ACTION_SPACES, MAX_HORIZON, MAX_SAMPLES, PRESETS
from ..devices import init_warp, quiet_warp
from ..record import RecordingError, stalled
from ..sim import PhysicsError
from .batch import Case, plan_batches
from .batch import run_cases as run_batched_cases
from .cluster import run_on_ray
from .results import Result
from .runner import prepare_case, run_case
from .scenario import SCENARIO_SUFFIXES

EXIT_FAILURE = 1
EXIT_USAGE = 2
MAX_SEED = 2**31 - 1  # the kernels' RNG seed is a 32-bit int


class UsageError(Exception):
    """A bad argument or path; printed as one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors raise :class:`UsageError` (one line, exit status 2)."""

    def error(self, message):
        raise UsageError(message)


def _number(kind: type, low: float, strict: bool, high: float | None = None):
    """An argparse type: ``kind`` (int or float), finite, > low (strict) or >= low, <= high."""
    what = f"{'an integer' if kind is int else 'a finite number'} {'>' if strict else '>='} {kind(low)}"
    what += f" and <= {kind(high)}" if high is not None else ""

    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not (v > low if strict else v >= low) or v == float("inf") or (high is not None and v > high):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text}")
        return v

    return parse


positive_int = _number(int, 1, strict=False)
non_negative_int = _number(int, 0, strict=False)
positive_float = _number(float, 0.0, strict=True)
seed_int = _number(int, 0, strict=False, high=MAX_SEED)
samples_int = _number(int, 1, strict=False, high=MAX_SAMPLES)
horizon_int = _number(int, 1, strict=False, high=MAX_HORIZON)
rollouts_int = _number(int, 0, strict=False, high=MAX_SAMPLES)


# -- outputs -----------------------------------------------------------------------------------------

_CLAIMS: dict[str, files.Claim] = {}  # real path -> this process's claim, released by release_claims()


def claim_output(path, force: bool, what: str) -> pathlib.Path:
    """Claim ``path`` for this run (:class:`warp_mppi.files.Claim`); UsageError if it exists (and not
    ``force``), cannot be written, or another process is writing it. Claiming a path twice is a no-op."""
    key = os.path.realpath(path)
    if key in _CLAIMS:
        return _CLAIMS[key].path
    try:
        claim = files.Claim(path, overwrite=force, what=what)
    except (ValueError, FileExistsError) as exc:
        raise UsageError(str(exc)) from None
    _CLAIMS[key] = claim
    return claim.path


def release_claims() -> None:
    """Give up every claim of this process (the lock files go)."""
    while _CLAIMS:
        _CLAIMS.popitem()[1].release()


atexit.register(release_claims)


def check_distinct(outputs: dict[str, object], inputs: dict[str, object] = {}) -> None:  # noqa: B006
    """UsageError if two outputs, or an output and an input, are the same file (``{label: path}``,
    None entries skipped)."""
    outs = [(k, v) for k, v in outputs.items() if v is not None]
    ins = [(k, v) for k, v in inputs.items() if v is not None]
    for i, (name, path) in enumerate(outs):
        for other, path2 in outs[i + 1 :]:
            if files.same_file(path, path2):
                raise UsageError(f"{name} and {other} are the same file ({path}); choose different paths")
        for other, path2 in ins:
            if files.same_file(path, path2):
                raise UsageError(f"{name} {path} is also the {other}; writing it would destroy the input")


def input_files(scenario_name=None, vehicle=None, config=None) -> dict[str, object]:
    """The input files a run reads: a scenario file, a vehicle file (built-in names are not files) and
    an MPPI configuration file."""
    found = {} if config is None else {"MPPI configuration file": config}
    if scenario_name is not None and str(scenario_name).endswith(SCENARIO_SUFFIXES):
        found["scenario file"] = scenario_name
    if vehicle is not None and not vehicles.is_builtin(str(vehicle)):
        found["vehicle file"] = vehicle
    return found


def check_writable(path, force: bool, what: str) -> pathlib.Path:
    """``path`` if a file can be written there; UsageError if it exists (and not ``force``) or cannot."""
    try:
        p = files.check_path(path, what)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if p.exists() and not force:
        raise UsageError(f"{what} {p} exists; pass --force to overwrite it")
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


def check_kernel_cache() -> None:
    """UsageError if Warp's kernel cache (``WARP_CACHE_PATH``, else Warp's default folder) cannot be
    created or written: Warp would fail there with a traceback when it compiles the first kernel."""
    env = os.environ.get("WARP_CACHE_PATH")
    where = f"WARP_CACHE_PATH={env}" if env is not None else "the Warp kernel cache"
    try:
        init_warp()
    except OSError as exc:
        raise UsageError(f"{where} cannot be used: {exc.strerror or exc} ({exc.filename}); point WARP_CACHE_PATH "
                         "at a writable folder") from None  # fmt: skip
    folder = wp.config.kernel_cache_dir
    if folder:
        try:
            with tempfile.NamedTemporaryFile(dir=folder, prefix=".warp-mppi-probe-"):
                pass
        except OSError as exc:
            raise UsageError(f"{where} cannot be written ({folder}: {exc.strerror or exc}); point WARP_CACHE_PATH "
                             "at a writable folder") from None  # fmt: skip


def add_common_arguments(p: argparse.ArgumentParser, *, record: bool = True) -> None:
    """Flags every scenario script takes."""
    p.add_argument("--device", default="cpu", help="Warp device: cpu (default) or cuda[:N]")
    p.add_argument("--seed", type=seed_int, default=0, help=f"MPPI seed, 0 ... {MAX_SEED} (default 0)")
    p.add_argument("--duration", type=positive_float, default=None,
                   help="simulated seconds, a whole number of control periods (default: scenario's)")  # fmt: skip
    p.add_argument("--samples", type=samples_int, default=2000, help="MPPI samples K (default 2000)")
    p.add_argument("--horizon", type=horizon_int, default=25, help="MPPI horizon T (default 25)")
    p.add_argument("--preset", default="default", choices=PRESETS,
                   help="MPPI settings: default, paper or adaptive (the online model correction, for a vehicle whose "
                        "drag is not known well)")  # fmt: skip
    p.add_argument("--action-space", default="wrench", choices=ACTION_SPACES,
                   help="what MPPI samples: the body wrench (default) or one command per thruster")  # fmt: skip
    p.add_argument("--vehicle", default=None, help="built-in vehicle name or vehicle YAML file (default: scenario's)")
    p.add_argument("--config", metavar="FILE", default=None,
                   help="MPPI configuration file (YAML/JSON of MPPIConfig fields, e.g. the best.yaml of warp-mppi "
                        "tune): the fields it gives win over --preset, --samples, --horizon and the scenario's "
                        "task weights (its state weights replace them); --seed and --device stay the flags'")  # fmt: skip
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="show Warp's own messages (start-up banner, kernel compilation, CUDA driver notices)")  # fmt: skip
    if record:
        p.add_argument("--record", metavar="PATH", default=None, help="write a Rerun recording (.rrd)")
        p.add_argument("--rollouts", type=rollouts_int, default=64, help="rollouts logged per step (64)")


def add_batch_arguments(p: argparse.ArgumentParser) -> None:
    """``--batch N`` and ``--ray ADDRESS`` of the scripts that run their cases in batches."""
    p.add_argument("--batch", type=positive_int, default=None, metavar="N",
                   help="environments per batch (default: all that fit the device memory; with --ray about "
                        "one batch per GPU or CPU of the cluster)")  # fmt: skip
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run the batches as Ray tasks on a cluster: 'auto' (the cluster this machine is part "
                        "of) or ray://HOST:10001; needs pip install 'warp_mppi[cluster]'")  # fmt: skip


def script_parser(description: str) -> argparse.ArgumentParser:
    """Parser with the common flags; ``--record`` names a folder for one .rrd per case. Its
    description is the first paragraph of ``description`` (a script passes its ``__doc__``)."""
    p = Parser(description=" ".join(description.strip().split("\n\n")[0].split()))
    add_common_arguments(p, record=False)
    p.add_argument("--out", metavar="DIR", default=None, help="write CSV/JSON per case and the table")
    p.add_argument("--record", metavar="DIR", default=None, help="write one Rerun recording per case here")
    p.add_argument("--rollouts", type=rollouts_int, default=64, help="rollouts logged per step (64)")
    return p


def duration_text(seconds: float) -> str:
    """``seconds`` for a person: "8 s", "2 min 05 s", "1 h 12 min"."""
    s = max(0, int(round(seconds)))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


class _Eta:
    """Time left from the fraction of the work done, timed from the first report (so that kernel
    compilation and set-up before the first step do not count)."""

    def __init__(self):
        self.created = time.monotonic()
        self.start: float | None = None
        self.first = 0.0

    def left(self, fraction: float) -> str:
        now = time.monotonic()
        if self.start is None:
            self.start, self.first = now, fraction
            return "time left: measuring"
        if fraction >= 1.0:
            return f"took {duration_text(now - self.created)}"
        rate = (fraction - self.first) / max(now - self.start, 1e-9)
        return f"about {duration_text((1.0 - fraction) / rate)} left" if rate > 0 else "time left: measuring"


class _Line:
    """Progress on stderr: on a terminal one line redrawn at most 4 times a second; otherwise (a log)
    a line each time ``milestone`` changes."""

    def __init__(self):
        self.tty = sys.stderr.isatty()
        self.shown, self.milestone = 0.0, None

    def show(self, text: str, milestone, last: bool = False) -> None:
        if self.tty:
            now = time.monotonic()
            if last or now - self.shown >= 0.25:
                self.shown = now
                print(f"\r{text}\033[K", end="\n" if last else "", file=sys.stderr, flush=True)
        elif milestone != self.milestone or last:
            self.milestone = milestone
            print(text, file=sys.stderr, flush=True)


class Progress:
    """Progress of cases run one at a time, on stderr: case i/n, its step, the time left."""

    def __init__(self, total_cases: int):
        self.total, self.case, self.label = total_cases, 0, ""
        self.eta, self.line = _Eta(), _Line()

    def start(self, label: str) -> Callable[[int, int], None]:
        self.case += 1
        self.label = label

        def update(step: int, steps: int) -> None:
            done = self.case - 1 + step / steps
            last = step == steps and self.case == self.total
            text = (f"[{self.case}/{self.total}] {self.label}: step {step}/{steps}, "
                    f"{self.case - (step < steps)}/{self.total} runs done, {self.eta.left(done / self.total)}")  # fmt: skip
            self.line.show(text, (self.case, 4 * step // steps), last)

        return update


def claim_outputs(args, cases: Iterable[dict], *, stem: Callable[[dict], str], tables: Iterable[str] = ()) -> None:
    """Claim every file the cases and the tables will write (:func:`claim_output`), before any runs:
    ``<out>/<stem>.csv``, ``<out>/<stem>.json``, ``<out>/<table>.md`` and ``<record>/<stem>.rrd``.
    UsageError if one exists (without --force), two cases share a stem, or an output is an input."""
    cases = list(cases)
    out = check_out_dir(args.out) if args.out else None
    rec_dir = check_out_dir(args.record) if args.record else None
    names = [stem(case) for case in cases]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise UsageError(f"several cases would write the same files: {', '.join(twice)}")
    outputs = {}
    for name in names:
        outputs.update({f"{name}{ext}": out / f"{name}{ext}" for ext in (".csv", ".json")} if out else {})
        outputs.update({f"{name}.rrd": rec_dir / f"{name}.rrd"} if rec_dir else {})
    outputs.update({f"{t}.md": out / f"{t}.md" for t in tables} if out else {})
    inputs = input_files(vehicle=args.vehicle, config=getattr(args, "config", None))
    for case in cases:
        inputs.update(input_files(case.get("scenario_name"), case.get("vehicle")))
    for path in outputs.values():
        for what, source in inputs.items():
            if files.same_file(path, source):
                raise UsageError(f"output {path} is also the {what}; writing it would destroy the input")
    for path in outputs.values():
        claim_output(path, args.force, "output file")


def case_arguments(args, case: dict) -> dict:
    """Keyword arguments of :func:`run_case` for ``case`` with the common flags."""
    kw = dict(case)
    kw.pop("label", None)
    own = {k: kw[k] for k in ("samples", "horizon") if k in kw}  # a case's own K and T (a sweep's) win over --config
    if own and getattr(args, "config", None):
        kw["config_changes"] = {**own, **(kw.get("config_changes") or {})}
    return dict(
        device=args.device,
        samples=kw.pop("samples", args.samples),
        horizon=kw.pop("horizon", args.horizon),
        duration=args.duration,
        seed=kw.pop("seed", args.seed),
        vehicle=kw.pop("vehicle", args.vehicle),
        preset=kw.pop("preset", args.preset),
        config_file=kw.pop("config_file", getattr(args, "config", None)),
        action_space=kw.pop("action_space", getattr(args, "action_space", "wrench")),
        **kw,
    )


def run_cases(args, cases: Iterable[dict], *, stem: Callable[[dict], str],
              tables: Iterable[str] = ()) -> list[tuple[dict, Result]]:  # fmt: skip
    """Run each case (keyword arguments of :func:`warp_mppi.experiments.run_case`, plus an optional ``label``)
    with the common flags; ``stem(case)`` names its files, ``tables`` the Markdown tables :func:`emit`
    will write after them. Every output is claimed before the first case runs (:func:`claim_outputs`)."""
    cases = list(cases)
    claim_outputs(args, cases, stem=stem, tables=tables)
    out = pathlib.Path(args.out) if args.out else None
    rec_dir = pathlib.Path(args.record) if args.record else None
    progress = Progress(len(cases))
    done, results = [], []
    with counted_warnings(results):
        for case in cases:
            name = stem(case)
            record = rec_dir / f"{name}.rrd" if rec_dir else None
            result = run_case(**case_arguments(args, case), record=record, rollouts=args.rollouts, force=args.force,
                              progress=progress.start(name))  # fmt: skip
            if out is not None:
                result.save(out, stem=name, overwrite=args.force)
            done.append((case, result))
            results.append(result)
    return done


class BatchProgress:
    """Progress of a study run in batches, on stderr: the batch and its step, the runs done of all
    the study's runs (a run is done when its own duration is reached), the time left.

    ``steps`` holds, per batch (in the order they run), the number of control steps of each of its
    runs; for a Ray study (:meth:`returned`) only the total number of runs is needed."""

    def __init__(self, steps: Sequence[Sequence[int]] = (), runs: int | None = None):
        self.steps = [sorted(int(n) for n in b) for b in steps]
        self.runs = runs if runs is not None else sum(len(b) for b in self.steps)
        self.work = sum(sum(b) for b in self.steps)
        self.back = 0
        self.eta, self.line = _Eta(), _Line()

    def step(self, batch: int, batches: int, step: int, steps: int) -> None:
        ends = self.steps[batch - 1]
        before = self.steps[: batch - 1]
        runs = sum(len(b) for b in before) + sum(1 for n in ends if n <= step)
        work = sum(sum(b) for b in before) + sum(min(n, step) for n in ends)
        last = step == steps and batch == batches
        text = (f"[batch {batch}/{batches}] step {step}/{steps}: {runs}/{self.runs} runs done, "
                f"{self.eta.left(work / max(self.work, 1))}")  # fmt: skip
        self.line.show(text, (batch, 10 * step // steps), last)

    def returned(self, done: int, batches: int, runs: int) -> None:
        if self.back == 0:  # the tasks run at once from their submission: time from then
            self.eta.start, self.eta.first = self.eta.created, 0.0
        self.back += runs
        print(f"[batch {done}/{batches}] {runs} runs back from Ray: {self.back}/{self.runs} runs done, "
              f"{self.eta.left(self.back / max(self.runs, 1))}", file=sys.stderr, flush=True)  # fmt: skip


# -- warnings of many runs, counted -------------------------------------------------------------------

_INFEASIBLE = "no sampled trajectory has a finite cost"  # MPPI's warning; counted from the metrics instead
_ENV_LABEL = re.compile(r"^MPPI( environment \d+)?: ")


@contextlib.contextmanager
def counted_warnings(results: list):
    """Hold back the warnings raised inside (Python's two-line format, once per run) and, at the end,
    print one counted line per kind on stderr (:func:`warning_summary`) for ``results``, the list of
    :class:`Result` the block fills in."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield
    for line in warning_summary(results, caught):
        print(line, file=sys.stderr, flush=True)


def warning_summary(results: Sequence[Result], caught: Iterable[warnings.WarningMessage] = ()) -> list[str]:
    """One line per kind of trouble in ``results`` and the ``caught`` warnings: runs with steps where
    no sample was collision-free (from ``metrics["infeasible_steps"]``), runs with corrupt measurements,
    and every other warning once with its count (environment labels removed)."""
    lines = []
    n = len(results)
    for key, what in (("infeasible_steps", "with no collision-free sample (no sampled trajectory had a finite "
                                           "cost; MPPI steered by those that collided latest and least)"),
                      ("invalid_measurements", "with a non-finite measurement (the last good one was used)")):  # fmt: skip
        counts = [int(r.metrics.get(key) or 0) for r in results]
        hit = [c for c in counts if c > 0]
        if hit:
            steps = f"{min(hit)}-{max(hit)}" if min(hit) != max(hit) else f"{hit[0]}"
            runs = f"{len(hit)} of {n} runs" if n > 1 else "the run"
            lines.append(f"warning: {runs} had {steps} step{'s' if max(hit) > 1 else ''} {what}")
    others: dict[str, int] = {}
    for w in caught:
        text = str(w.message)
        if _INFEASIBLE in text:
            continue
        key = f"{w.category.__name__}: {_ENV_LABEL.sub('', text)}"
        others[key] = others.get(key, 0) + 1
    for text, count in others.items():
        lines.append(f"warning: {text}" + (f" ({count} times)" if count > 1 else ""))
    return lines


def run_study(args, cases: Iterable[dict], *, stem: Callable[[dict], str],
              tables: Iterable[str] = ()) -> list[tuple[dict, Result]]:  # fmt: skip
    """:func:`run_cases` in batches (:func:`warp_mppi.experiments.run_batch`): the cases that can share a
    batch run together, ``--batch`` environments at most (default: all that fit the device), on this
    machine or, with ``--ray``, as Ray tasks on a cluster; the results and files are the same as one
    case at a time (compute times aside). With ``--record`` the cases run one at a time (a recording
    follows one controller). Every output (``tables`` included) is claimed before anything runs."""
    cases = list(cases)
    if args.record:
        if args.ray:
            raise UsageError("--record runs the cases one at a time on this machine; it cannot be combined with --ray")
        return run_cases(args, cases, stem=stem, tables=tables)
    claim_outputs(args, cases, stem=stem, tables=tables)
    out = pathlib.Path(args.out) if args.out else None
    built = []
    for case in cases:
        kw = case_arguments(args, case)
        noise = kw.pop("state_noise", None)
        tell = bool(kw.pop("tell_thruster_health", False))
        scenario, config = prepare_case(**kw)
        built.append(Case(scenario, kw["controller"], config, None if noise is None else tuple(noise), kw["seed"],
                          tell_thruster_health=tell))  # fmt: skip
    results = []
    with counted_warnings(results):
        if args.ray:
            results += run_on_ray(args.ray, built, device=args.device, batch_size=args.batch,
                                  progress=BatchProgress(runs=len(built)).returned)  # fmt: skip  (Ray imported only here)
        else:
            steps = [[_steps(built[i].scenario) for i in rows]
                     for rows in plan_batches(built, args.batch, device=args.device)]  # as run_batched_cases plans them
            results += run_batched_cases(built, device=args.device, batch_size=args.batch,
                                         progress=BatchProgress(steps).step)  # fmt: skip
    done = []
    for case, result in zip(cases, results):
        if out is not None:
            result.save(out, stem=stem(case), overwrite=args.force)
        done.append((case, result))
    return done


def _steps(scenario) -> int:
    """Control steps of a run of ``scenario`` (as :func:`warp_mppi.experiments.run_batch` counts them)."""
    return int(round(scenario.duration / scenario.control_period))


def fmt(v, digits: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{v:.{digits}f}"


def markdown_table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(fmt(c) if not isinstance(c, str) else c for c in r) + " |" for r in rows]
    return "\n".join(lines)


def emit(args, name: str, text: str) -> None:
    """Print ``text``; with --out also write it to ``<out>/<name>.md`` atomically (refusing to
    overwrite without --force; pass ``tables=[name]`` to :func:`run_cases` to have that checked
    before the cases run)."""
    print(text)
    if args.out:
        p = claim_output(pathlib.Path(args.out) / f"{name}.md", args.force, "table")
        files.write_text(p, text + "\n", overwrite=args.force)


def describe(exc: BaseException) -> str:
    """One line for an error: OSError as its reason and file, anything else as its message."""
    if isinstance(exc, OSError) and not isinstance(exc, RecordingError) and exc.strerror:
        return f"{exc.strerror}: {exc.filename}" if exc.filename else exc.strerror
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def guarded(fn: Callable[[], int], prog: str | None = None, interrupted: str = "") -> int:
    """Run ``fn`` with the signals of :data:`warp_mppi.files.SIGNALS` ending it cleanly
    (:func:`~warp_mppi.files.handle_signals`) and return its exit status. Errors print one line (``<prog>: error: <message>``) and return 2
    (usage: bad arguments, values, paths; nothing was run or written) or 1 (a failure while running:
    a write error such as a full disk, a run-away plant, memory); signal N prints ``interrupted by
    <NAME><interrupted>`` and returns 128 + N. Claimed outputs are released in every case."""
    lead = f"{prog}: " if prog else ""
    with files.handle_signals():
        try:
            try:
                return fn()
            finally:
                with files.critical():  # a signal now is raised after the claims are released
                    release_claims()
        except files.Interrupted as exc:
            print(f"{lead}interrupted by {exc.name}{interrupted}", file=sys.stderr)
            return exc.exit_status
        except KeyboardInterrupt:
            print(f"{lead}interrupted{interrupted}", file=sys.stderr)
            return 130
        except (UsageError, ValueError, TypeError, FileExistsError) as exc:
            print(f"{lead}error: {describe(exc)}", file=sys.stderr)
            return EXIT_USAGE
        except (PhysicsError, OSError) as exc:
            print(f"{lead}error: {describe(exc)}", file=sys.stderr)
            return EXIT_FAILURE
        except MemoryError:
            print(f"{lead}error: out of memory", file=sys.stderr)
            return EXIT_FAILURE


def exit_status(code: int, program: bool = True) -> int:
    """``code``; but if this is the program's end (``program``) and a Rerun file writer failed, the
    process ends now with it (``os._exit``, output flushed): rerun-sdk 0.41 would otherwise block the
    interpreter's exit waiting for the failed writer."""
    if program and stalled():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


def main_guard(fn: Callable[[], int]) -> None:
    """Run a script's main and exit with :func:`guarded`'s status: usage and value errors print one
    line and exit 2, failures while running exit 1, signals 128 + N; the kernel cache is checked first.
    Warp stays quiet (:func:`warp_mppi.devices.quiet_warp`) unless the command line has ``-v``."""
    quiet_warp(verbose=any(a in ("-v", "--verbose") for a in sys.argv[1:]))

    def main() -> int:
        check_kernel_cache()
        return fn()

    sys.exit(exit_status(guarded(main, interrupted="; the files of the cases that finished are complete")))
