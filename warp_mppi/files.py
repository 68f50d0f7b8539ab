"""Writing output files safely: atomic and exclusive results, output claims, strict JSON, signals.

Guarantees (docs/reliability.md):

* :func:`write_text`, :func:`write_bytes` and :func:`atomic_path` write into a temporary file in
  the target's folder, flush it to disk (fsync), then give it the target's name in one step:
  ``os.link`` (fails if the name exists, so an existing file is never replaced) or, with
  ``overwrite``, ``os.replace``. A reader never sees a partial file; on any error the temporary file
  is removed and the target is left as it was.
* :class:`Claim` holds an advisory lock (``fcntl.flock``) on a hidden lock file beside an output
  while a run is going, so that a second run writing the same path stops at its start, not at its
  end. The operating system releases the lock when the process dies, however it dies.
* :func:`check_path` refuses names the file system cannot hold (too long, a folder, a parent that is
  a file) and existing files that are not regular files (a device node, a FIFO, a socket) before
  anything runs; :func:`commit` checks the latter again just before it renames.
* :func:`read_input` reads an input file (vehicle, scenario, obstacles, configuration) only if it
  is a regular file under its kind's size limit (:data:`INPUT_LIMITS`), and :func:`parse_data`
  parses JSON or YAML with bounded nesting and aliases and no duplicate keys, each problem one
  ``ValueError`` naming the file.
* :func:`strict_json` is standard JSON: ``null`` where a number has no value (NaN, infinity).
* :func:`handle_signals` turns the signals of :data:`SIGNALS` (SIGINT, SIGTERM, SIGHUP, SIGUSR1,
  SIGUSR2, SIGALRM) into :class:`Interrupted` in the main
  thread; :func:`critical` defers them while a file is being closed or committed, so that an
  interrupted run still ends with complete files.

Temporary and lock files are named ``.warp-mppi-<hash>-...`` in the target's folder; only a process
killed with SIGKILL (or a power cut) can leave one behind, and it never blocks a later run.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import math
import os
import pathlib
import secrets
import signal
import threading

import numpy as np

from .vehicles.reading import (  # noqa: F401 - input files: re-exported here, the package's file module
    INPUT_LIMITS, MAX_ALIASES, MAX_DEPTH, InputError, not_regular, parse_data, read_bytes, read_input,
)  # fmt: skip

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: claims fall back to exclusive creation
    fcntl = None

PREFIX = ".warp-mppi-"
_NO_HARD_LINKS = {errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EXDEV, errno.EMLINK, errno.ENOSYS}


# -- names ---------------------------------------------------------------------------------------


def _existing_ancestor(p: pathlib.Path) -> pathlib.Path:
    for parent in [p, *p.parents]:
        try:
            if parent.exists():
                return parent
        except OSError:  # a name too long for the file system, say
            continue
    return pathlib.Path(".")


def _limit(folder: pathlib.Path, name: str, default: int) -> int:
    try:
        return os.pathconf(folder if folder.is_dir() else folder.parent, name)
    except (OSError, ValueError, AttributeError):
        return default


def check_path(path, what: str = "output file") -> pathlib.Path:
    """``path`` as a Path if a file of that name can exist; ValueError naming ``what`` otherwise
    (empty name, a folder, a parent that is not a folder, a name or path too long)."""
    if not isinstance(path, (str, os.PathLike)) or not str(path):
        raise ValueError(f"{what} must be a file path, got {path!r}")
    p = pathlib.Path(path)
    if p.name in ("", ".", "..") or str(path).endswith(os.sep):
        raise ValueError(f"{what} {str(path)!r} names a folder, not a file")
    longest = max(p.parts, key=lambda part: len(os.fsencode(part)))
    if len(os.fsencode(longest)) > 255 or len(os.fsencode(os.path.abspath(p))) >= 4096:  # before any stat fails on it
        base = _existing_ancestor(pathlib.Path(os.path.abspath(p)).parent)
        name_max, path_max = _limit(base, "PC_NAME_MAX", 255), _limit(base, "PC_PATH_MAX", 4096)
        if len(os.fsencode(longest)) > name_max:
            raise ValueError(f"{what} {str(p)[:40]}...: a name in it is {len(os.fsencode(longest))} bytes long, "
                             f"more than the file system allows ({name_max})")  # fmt: skip
        if len(os.fsencode(os.path.abspath(p))) >= path_max:
            raise ValueError(f"{what} {str(p)[:40]}...: the path is longer than the file system allows ({path_max} bytes)")
    if p.is_dir():
        raise ValueError(f"{what} {p} is a directory")
    problem = not_regular(p)
    if problem:
        raise ValueError(f"{what} {p} is {problem}, not a regular file: it is never replaced")
    base = _existing_ancestor(p.parent)
    if not base.is_dir():
        raise ValueError(f"{what} {p}: {base} is not a directory")
    return p


def same_file(a, b) -> bool:
    """Whether two paths name the same file (resolved links, or the same inode if both exist)."""
    a, b = pathlib.Path(a), pathlib.Path(b)
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _tag(path: pathlib.Path) -> str:
    return hashlib.sha1(os.fsencode(path.name)).hexdigest()[:16]


def temp_path(path, suffix: str = ".tmp") -> pathlib.Path:
    """A fresh hidden name in the folder of ``path`` for writing it before :func:`commit`."""
    p = pathlib.Path(path)
    return p.parent / f"{PREFIX}{_tag(p)}-{secrets.token_hex(4)}{suffix}"


# -- atomic, exclusive writes --------------------------------------------------------------------


def _fsync_dir(folder: pathlib.Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _fsync(path: pathlib.Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def commit(temp, path, *, overwrite: bool = False) -> None:
    """Give the finished file ``temp`` the name ``path`` in one step (``temp`` is gone afterwards).

    Without ``overwrite`` the name is taken only if it is free (``os.link``): FileExistsError if
    another process created ``path`` meanwhile, and ``temp`` is removed. On file systems without
    hard links an empty ``path`` is created exclusively first and then replaced.
    """
    temp, path = pathlib.Path(temp), pathlib.Path(path)
    try:
        _fsync(temp)
        problem = not_regular(path)
        if problem:  # appeared (or was swapped) after the run's checks
            raise FileExistsError(f"{path} is {problem}, not a regular file; it was not replaced")
        if overwrite:
            os.replace(temp, path)
        else:
            try:
                os.link(temp, path)
            except FileExistsError:
                raise FileExistsError(
                    f"{path} was created by another process while this one was writing it; it was not replaced "
                    "(pass --force to overwrite it)"
                ) from None
            except OSError as exc:
                if exc.errno not in _NO_HARD_LINKS:
                    raise
                os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
                os.replace(temp, path)
            else:
                os.unlink(temp)
        _fsync_dir(path.parent)
    finally:
        discard(temp)


def discard(temp) -> None:
    """Remove a temporary file if it is there."""
    with contextlib.suppress(OSError):
        os.unlink(temp)


@contextlib.contextmanager
def atomic_path(path, *, overwrite: bool = False, suffix: str | None = None):
    """A temporary path to write ``path`` through: when the block ends without an exception the file
    written there becomes ``path`` (:func:`commit`, signals deferred), otherwise it is removed.
    ``suffix`` (default: that of ``path``) ends the temporary name, for writers that read it."""
    p = check_path(path)
    temp = temp_path(p, p.suffix if suffix is None else suffix)
    try:
        yield temp
        with critical():
            commit(temp, p, overwrite=overwrite)
    finally:
        discard(temp)


def write_bytes(path, data: bytes, *, overwrite: bool = False) -> pathlib.Path:
    """Write ``data`` to ``path`` atomically; FileExistsError if it exists and not ``overwrite``.
    Write errors (a full disk) raise OSError and leave ``path`` untouched."""
    p = check_path(path)
    if p.exists() and not overwrite:
        raise FileExistsError(f"{p} exists; pass --force (overwrite=True) to replace it")
    try:
        with atomic_path(p, overwrite=overwrite) as temp:
            with open(temp, "xb") as fh:
                fh.write(data)
    except OSError as exc:
        if exc.filename is not None or isinstance(exc, FileExistsError):
            raise
        raise OSError(exc.errno, exc.strerror, str(p)) from None  # name the file, not the temporary one
    return p


def write_text(path, text: str, *, overwrite: bool = False) -> pathlib.Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; see :func:`write_bytes`."""
    return write_bytes(path, text.encode("utf-8"), overwrite=overwrite)


# -- strict JSON ---------------------------------------------------------------------------------


def strict(value):
    """``value`` with NumPy scalars and arrays as Python values and non-finite floats as None."""
    if isinstance(value, dict):
        return {str(k): strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [strict(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def strict_json(value, indent: int | None = 2) -> str:
    """Standard JSON text (RFC 8259: no NaN or Infinity) of ``value``; non-finite numbers become null."""
    return json.dumps(strict(value), indent=indent, allow_nan=False)


# -- claims --------------------------------------------------------------------------------------


class Claim:
    """An exclusive claim on an output path for the length of a run (a context manager).

    Checks the name (:func:`check_path`), creates the folder, refuses an existing file unless
    ``overwrite``, and locks ``.warp-mppi-<hash>.lock`` beside it: FileExistsError if another
    process holds the claim. :meth:`release` (or leaving the ``with`` block) removes the lock file.
    """

    def __init__(self, path, *, overwrite: bool = False, what: str = "output file"):
        self.path = p = check_path(path, what)
        self.what = what
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ValueError(f"{what} {p} cannot be written: {exc.strerror or exc}") from None
        self._lock = p.parent / f"{PREFIX}{_tag(p)}.lock"
        self._fd = self._acquire()
        if p.exists() and not overwrite:
            self.release()
            raise FileExistsError(f"{what} {p} exists; pass --force to overwrite it")

    def _busy(self, owner: str) -> FileExistsError:
        return FileExistsError(
            f"{self.what} {self.path} is being written by another process{f' (pid {owner})' if owner else ''}; "
            "wait for it to finish or choose another path"
        )

    def _acquire(self) -> int | None:
        for _ in range(100):
            try:
                if fcntl is None:
                    fd = os.open(self._lock, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
                else:
                    fd = os.open(self._lock, os.O_RDWR | os.O_CREAT, 0o644)
            except FileExistsError:
                raise self._busy("") from None
            except OSError as exc:
                raise ValueError(f"{self.what} {self.path} cannot be written: {exc.strerror or exc}") from None
            if fcntl is not None:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    try:
                        owner = os.pread(fd, 32, 0).decode(errors="replace").strip()
                    finally:
                        os.close(fd)
                    raise self._busy(owner) from None
                except OSError:  # no locks on this file system: exclusive commits still protect the result
                    os.close(fd)
                    return None
                try:  # the lock file may have been removed (and re-created) between open and flock
                    same = os.path.samestat(os.fstat(fd), os.stat(self._lock))
                except FileNotFoundError:
                    same = False
                if not same:
                    os.close(fd)
                    continue
            with contextlib.suppress(OSError):  # the owner's pid, for the message of a refused claim
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            return fd
        raise self._busy("")

    def release(self) -> None:
        """Give the claim up (idempotent)."""
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(self._lock)
            os.close(self._fd)
            self._fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()
        return False

    def __del__(self):
        with contextlib.suppress(Exception):
            self.release()


# -- signals -------------------------------------------------------------------------------------

# the signals that end a run cleanly: every catchable one whose default action ends the process and
# that a user or a scheduler sends (SIGUSR1/SIGUSR2 by batch systems, SIGALRM by timeouts)
_SIGNAL_NAMES = ("SIGINT", "SIGTERM", "SIGHUP", "SIGUSR1", "SIGUSR2", "SIGALRM")
SIGNALS = tuple(getattr(signal, name) for name in _SIGNAL_NAMES if hasattr(signal, name))


class Interrupted(KeyboardInterrupt):
    """A run ended by one of :data:`SIGNALS` (see :func:`handle_signals`); ``exit_status`` is
    128 + the signal number (130, 143, 129, 138, 140, 142), as a shell reports a process the signal killed."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        self.name = signal.Signals(self.signum).name
        super().__init__(self.name)

    @property
    def exit_status(self) -> int:
        return 128 + self.signum


class _SignalState:
    installed = 0
    defer = 0
    pending: int | None = None
    stopping = False


def _handler(signum, frame):
    state = _SignalState
    if state.stopping:  # already ending: let the clean-up finish
        return
    if state.defer:
        state.pending = signum
        return
    state.stopping = True
    raise Interrupted(signum)


@contextlib.contextmanager
def handle_signals():
    """Within the block, the signals of :data:`SIGNALS` raise :class:`Interrupted` in the main thread
    (once; later signals are ignored while the run cleans up), deferred inside :func:`critical`.
    The previous handlers come back afterwards. Outside the main thread it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, _handler) for s in SIGNALS}
    _SignalState.installed += 1
    try:
        yield
    finally:
        _SignalState.installed -= 1
        for s, h in previous.items():
            signal.signal(s, h)
        if not _SignalState.installed:
            _SignalState.stopping, _SignalState.pending, _SignalState.defer = False, None, 0


@contextlib.contextmanager
def critical():
    """Defer the signals of :func:`handle_signals` until the block ends (closing or committing a
    file); a signal that came meanwhile is raised as :class:`Interrupted` right after it."""
    state = _SignalState
    state.defer += 1
    try:
        yield
    finally:
        state.defer -= 1
    if not state.defer and state.pending is not None and not state.stopping:
        signum, state.pending = state.pending, None
        state.stopping = True
        raise Interrupted(signum)
