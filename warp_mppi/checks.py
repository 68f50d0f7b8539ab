"""Input checks every module shares: numbers, integers, vectors, choices, states and goals.

Each check returns the value in canonical form or raises ``TypeError`` (wrong kind) / ``ValueError``
(wrong value) with a message that names the parameter and the allowed range. Booleans are never
accepted where numbers belong.

Physical ranges (docs/reliability.md), chosen so that every value stays meaningful for an underwater
vehicle and exact enough in the float32 of the kernels: positions within +-MAX_POSITION m per axis,
body speeds within MAX_SPEED m/s and MAX_RATE rad/s per axis, currents up to MAX_CURRENT m/s,
wrenches and limits up to MAX_WRENCH N (N m). :func:`memory` refuses allocations the device cannot hold.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Sequence

import numpy as np

MAX_POSITION = 1e5  # m per axis: float32 still resolves 1 cm at 100 km
MAX_SPEED = 100.0  # m/s per body axis
MAX_RATE = 100.0  # rad/s per body axis
MAX_CURRENT = 10.0  # m/s; faster water is outside the model's validity
MAX_WRENCH = 1e9  # N or N m per axis: commands, external loads, limits


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def number(name: str, value, *, low: float | None = None, high: float | None = None, strict: bool = False) -> float:
    """``value`` as a finite float in [low, high] ((low, high] with ``strict``)."""
    if not _is_number(value):
        raise TypeError(f"{name} must be a number, got {value!r}")
    try:
        v = float(value)
    except OverflowError:  # an integer of absurd size
        raise ValueError(f"{name} must be a finite number, got an integer of {len(str(abs(value)))} digits") from None
    below = low is not None and (v <= low if strict else v < low)
    if not np.isfinite(v) or below or (high is not None and v > high):
        lo = "" if low is None else f"{'>' if strict else '>='} {low:g}"
        hi = "" if high is None else f"<= {high:g}"
        what = " and ".join(s for s in (lo, hi) if s)
        raise ValueError(f"{name} must be a finite number{' ' + what if what else ''}, got {value!r}")
    return v


def positive(name: str, value) -> float:
    """A finite number > 0."""
    return number(name, value, low=0.0, strict=True)


def integer(name: str, value, low: int, high: int | None = None) -> int:
    """An integer in [low, high]."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer >= {low}, got {value!r}")
    if value < low or (high is not None and value > high):
        rng = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ValueError(f"{name} must be an integer {rng}, got {value}")
    return int(value)


def choice(name: str, value, allowed: Sequence[str]) -> str:
    """One of ``allowed``."""
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(allowed)}; got {value!r}")
    return value


def flag(name: str, value) -> bool:
    """A real boolean (not a string or a number)."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def vector(name: str, value, n: int, *, low: float | None = None, strict: bool = False) -> np.ndarray:
    """A scalar (broadcast) or ``n`` finite numbers, each >= low (> low with ``strict``), as float64."""
    if _is_number(value):
        a = np.full(n, float(value))
    else:
        try:
            a = np.array(value, dtype=np.float64).ravel() if not isinstance(value, (str, bytes)) else None
        except (TypeError, ValueError):
            a = None
        if a is None or any(isinstance(v, (bool, np.bool_)) for v in np.ravel(np.asarray(value, dtype=object))):
            raise TypeError(f"{name} must be a number or a sequence of {n} numbers, got {value!r}")
    if a.shape != (n,):
        raise ValueError(f"{name} must be a scalar or a sequence of {n} numbers, got shape {np.shape(value)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    if low is not None and np.any(a <= low if strict else a < low):
        raise ValueError(f"{name} must be {'>' if strict else '>='} {low:g}, got {a.tolist()}")
    return a


def no_text_or_bools(name: str, value) -> None:
    """TypeError naming ``name`` if ``value`` (a number, a nested sequence or an array) holds text or
    booleans, which NumPy would otherwise turn into numbers ("1.5" -> 1.5, True -> 1.0)."""
    todo = [value]
    while todo:
        v = todo.pop()
        if isinstance(v, np.ndarray):
            if v.dtype.kind in "bUS":
                raise TypeError(f"{name} must hold numbers, got an array of {v.dtype}")
            if v.dtype.kind == "O":
                todo.extend(reversed(v.ravel().tolist()))  # a stack: the first item is checked first
        elif isinstance(v, (bool, np.bool_, str, bytes)):
            raise TypeError(f"{name} must hold numbers, not {v!r}")
        elif isinstance(v, (list, tuple)):
            todo.extend(reversed(v))


def finite_array(name: str, value, width: int) -> np.ndarray:
    """``value`` as a float64 (N, width) array; a single row is accepted. Rejects NaN/inf, text and
    booleans; errors name the first bad row."""
    no_text_or_bools(name, value)
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be an array of numbers with shape (N, {width}) or ({width},)") from exc
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != width or a.shape[0] < 1:
        raise ValueError(f"{name} must have shape (N, {width}) or ({width},) with N >= 1, got {np.shape(value)}")
    if not np.all(np.isfinite(a)):
        row = int(np.nonzero(~np.isfinite(a).all(axis=1))[0][0])
        raise ValueError(f"{name}[{row}] must be finite (no NaN or inf), got {a[row].tolist()}")
    return a


def state_range_error(x: np.ndarray) -> str | None:
    """What is outside the physical range in finite (N, 13) states, or None (see the module docstring)."""
    for cols, bound, what in (((0, 3), MAX_POSITION, "positions (columns 0:3) must lie within +-%g m"),
                              ((7, 10), MAX_SPEED, "linear velocities (columns 7:10) must lie within +-%g m/s"),
                              ((10, 13), MAX_RATE, "angular velocities (columns 10:13) must lie within +-%g rad/s")):  # fmt: skip
        part = x[:, cols[0] : cols[1]]
        if np.any(np.abs(part) > bound):
            row = int(np.nonzero(np.any(np.abs(part) > bound, axis=1))[0][0])
            return f"{what % bound}, got {part[row].tolist()}"
    return None


def states(value, name: str = "states") -> np.ndarray:
    """Validated (N, 13) states with unit quaternions, within the physical ranges; zero quaternions
    are rejected."""
    x = finite_array(name, value, 13)
    problem = state_range_error(x)
    if problem:
        raise ValueError(f"{name}: {problem}")
    norm = np.linalg.norm(x[:, 3:7], axis=1)
    if np.any(norm < 1e-9):
        raise ValueError(f"{name}: quaternion (columns 3:7, xyzw) must be non-zero")
    x[:, 3:7] /= norm[:, None]
    return x


def state(value, name: str = "state") -> np.ndarray:
    """One (13,) state with a unit quaternion."""
    x = states(value, name=name)
    if x.shape[0] != 1:
        raise ValueError(f"{name} must be a single 13-vector state, got {x.shape[0]} rows")
    return x[0]


def goal(value) -> np.ndarray:
    """A goal state (13,) with a unit quaternion; errors name ``goal``."""
    return state(value, name="goal")


def wrenches(value, n: int, name: str = "wrenches") -> np.ndarray:
    """(n, 6) body wrenches, each component within +-MAX_WRENCH; one row is broadcast to ``n``."""
    w = finite_array(name, value, 6)
    if np.any(np.abs(w) > MAX_WRENCH):
        bad = w[np.any(np.abs(w) > MAX_WRENCH, axis=1)][0]
        raise ValueError(f"{name} must lie within +-{MAX_WRENCH:g} (N, N m), got {bad.tolist()}")
    if w.shape[0] == 1 and n > 1:
        w = np.repeat(w, n, axis=0)
    if w.shape[0] != n:
        raise ValueError(f"{name} must have {n} rows to match the states, got {w.shape[0]}")
    return w


def current(value, name: str = "current") -> np.ndarray:
    """A world-frame water current (3,) in m/s with magnitude <= MAX_CURRENT."""
    c = vector(name, value, 3)
    if np.linalg.norm(c) > MAX_CURRENT:
        raise ValueError(f"{name} must have a magnitude <= {MAX_CURRENT:g} m/s, got {c.tolist()}")
    return c


def wrench(name: str, value) -> np.ndarray:
    """One wrench (6,), each component within +-MAX_WRENCH (N, N m)."""
    w = vector(name, value, 6)
    if np.any(np.abs(w) > MAX_WRENCH):
        raise ValueError(f"{name} must lie within +-{MAX_WRENCH:g} (N, N m), got {w.tolist()}")
    return w


# -- memory ----------------------------------------------------------------------------------------


def _host_available() -> int | None:
    """Bytes of host memory a new allocation can take: MemAvailable, capped by a cgroup limit."""
    available = None
    try:
        for line in pathlib.Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                available = int(line.split()[1]) * 1024
                break
    except (OSError, ValueError, IndexError):
        pass
    if available is None:
        try:
            available = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (OSError, ValueError, AttributeError):
            return None
    try:  # a container's memory limit (cgroup v2)
        limit = pathlib.Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if limit != "max":
            used = int(pathlib.Path("/sys/fs/cgroup/memory.current").read_text())
            available = min(available, max(0, int(limit) - used))
    except (OSError, ValueError):
        pass
    return available


def available_memory(device="cpu") -> int | None:
    """Free bytes on ``device`` ("cpu", "cuda[:N]" or a Warp device): host MemAvailable (and the
    cgroup limit), or the CUDA device's free memory; None if it cannot be told."""
    cuda = getattr(device, "is_cuda", None)
    if cuda is None:
        cuda = isinstance(device, str) and device.startswith("cuda")
    if not cuda:
        return _host_available()
    try:
        import warp as wp

        return int(wp.get_device(device).free_memory)
    except Exception:  # an absent device is reported where it is used
        return None


def _size(n: float) -> str:
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{n / 2**20:.1f} MiB"


def memory(what: str, nbytes: int, device="cpu") -> None:
    """ValueError if allocating ``nbytes`` for ``what`` would exceed the free memory of ``device``."""
    free = available_memory(device)
    if free is not None and nbytes > free:
        raise ValueError(f"{what} needs {_size(nbytes)} of memory on {device}, but only {_size(free)} is available")
