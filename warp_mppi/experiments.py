"""Shared harness of the scripts in ``scenarios/``: flags, case loops, tables and result files."""

from __future__ import annotations

import argparse
import pathlib
import sys
from collections.abc import Callable, Iterable

import numpy as np

from .cli import UsageError, add_common_arguments, check_out_dir, run_case
from .obstacles import Cylinder
from .scenario import Result


def script_parser(description: str) -> argparse.ArgumentParser:
    """Parser with the common flags; ``--record`` names a folder for one .rrd per case."""
    p = argparse.ArgumentParser(description=description)
    add_common_arguments(p, record=False)
    p.add_argument("--out", metavar="DIR", default=None, help="write CSV/JSON per case and the table")
    p.add_argument("--record", metavar="DIR", default=None, help="write one Rerun recording per case here")
    p.add_argument("--rollouts", type=int, default=64, help="rollouts logged per step (64)")
    return p


class Progress:
    """One status line on stderr: case i/n and the step within it."""

    def __init__(self, total_cases: int):
        self.total, self.case, self.label = total_cases, 0, ""

    def start(self, label: str) -> Callable[[int, int], None]:
        self.case += 1
        self.label = label

        tty = sys.stderr.isatty()

        def update(step: int, steps: int) -> None:
            if tty and (step == steps or step % max(1, steps // 10) == 0):
                end = "\n" if step == steps and self.case == self.total else ""
                print(f"\r[{self.case}/{self.total}] {self.label}: {100 * step // steps:3d}%   ",
                      end=end, file=sys.stderr, flush=True)  # fmt: skip
            elif not tty and step == steps:
                print(f"[{self.case}/{self.total}] {self.label} done", file=sys.stderr, flush=True)

        return update


def run_cases(args, cases: Iterable[dict], *, stem: Callable[[dict], str]) -> list[tuple[dict, Result]]:
    """Run each case (keyword arguments of :func:`warp_mppi.cli.run_case`, plus an optional ``label``)
    with the common flags; ``stem(case)`` names its files."""
    cases = list(cases)
    out = check_out_dir(args.out) if args.out else None
    rec_dir = check_out_dir(args.record) if args.record else None
    if not args.force:  # refuse before running anything, not after the first case
        for case in cases:
            name = stem(case)
            taken = [out / f"{name}{ext}" for ext in (".csv", ".json")] if out else []
            taken += [rec_dir / f"{name}.rrd"] if rec_dir else []
            for path in taken:
                if path.exists():
                    raise UsageError(f"{path} exists; pass --force to overwrite it")
    progress = Progress(len(cases))
    done = []
    for case in cases:
        name = stem(case)
        record = rec_dir / f"{name}.rrd" if rec_dir else None
        kw = dict(case)
        kw.pop("label", None)
        result = run_case(
            device=args.device,
            samples=kw.pop("samples", args.samples),
            horizon=kw.pop("horizon", args.horizon),
            duration=args.duration,
            seed=kw.pop("seed", args.seed),
            record=record,
            rollouts=args.rollouts,
            force=args.force,
            progress=progress.start(name),
            **kw,
        )
        if out is not None:
            result.save(out, stem=name, overwrite=args.force)
        done.append((case, result))
    return done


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
    """Print ``text``; with --out also write it to ``<out>/<name>.md`` (refusing to overwrite)."""
    print(text)
    if args.out:
        p = pathlib.Path(args.out) / f"{name}.md"
        if p.exists() and not args.force:
            raise UsageError(f"{p} exists; pass --force to overwrite it")
        p.write_text(text + "\n")


def passing_side(path: np.ndarray, obstacle) -> str:
    """How a path (N, 3) passes an obstacle: left/right (+y/-y) of a vertical one, else above/below."""
    if isinstance(obstacle, Cylinder):
        axis = obstacle.p2 - obstacle.p1
        axis = axis / np.linalg.norm(axis)
        i = int(np.argmin(obstacle.distance(path)))
        d = path[i] - obstacle.p1
        offset = d - (d @ axis) * axis
        vertical = abs(axis[2]) > 0.7
    else:
        i = int(np.argmin(obstacle.distance(path)))
        offset = path[i] - obstacle.center
        vertical = abs(offset[2]) < np.hypot(offset[0], offset[1])
    if vertical:
        return "left" if offset[1] > 0 else "right"
    return "above" if offset[2] > 0 else "below"


def main_guard(fn: Callable[[], int]) -> None:
    """Run a script's main: usage and value errors print one line and exit 2."""
    try:
        sys.exit(fn())
    except (UsageError, ValueError, TypeError, FileExistsError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
