"""Reading input files safely: vehicle, scenario, path, obstacles and configuration (ROS parameter) files.

Every reader of the package goes through :func:`read_input` (a regular file under its kind's size
limit, never a device or a FIFO, read without blocking) and :func:`parse_data` (JSON or YAML with
bounded nesting and aliases and no duplicate keys). Here, in the bottom layer (NumPy, PyYAML and the
standard library only), so that :mod:`warp_mppi.vehicles` can use it; :mod:`warp_mppi.files`
re-exports it.
"""

from __future__ import annotations

import json
import os
import pathlib
import stat

import yaml

_KINDS = ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"),
          (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a directory"))  # fmt: skip


def not_regular(path) -> str | None:
    """What ``path`` is if it exists and is not a regular file (a link is followed), else None."""
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return None
    if stat.S_ISREG(mode):
        return None
    return next((what for test, what in _KINDS if test(mode)), "not a regular file")


MiB = 1 << 20
INPUT_LIMITS = {"vehicle file": 16 * MiB, "scenario file": 16 * MiB, "path file": 16 * MiB,
                "obstacles file": 16 * MiB, "configuration file": 16 * MiB,
                # maps (binary or text): a 256 MiB heightmap holds 64 M float32 heights (8000 x 8000)
                "seafloor file": 256 * MiB, "mesh file": 256 * MiB, "distance grid file": 256 * MiB}  # fmt: skip
MAX_DEPTH = 64  # nesting of lists and mappings in an input file
MAX_ALIASES = 1000  # YAML aliases (*name) in an input file: no alias bombs


class InputError(ValueError):
    """An input file cannot be read or parsed; ``problem``: what is wrong, without the file's name."""

    def __init__(self, what: str, path, problem: str, *, reading: bool = True):
        self.what, self.path, self.problem = what, pathlib.Path(path), problem
        super().__init__(f"{what} {path} cannot be read: {problem}" if reading else f"{what} {path} {problem}")


def read_input(path, what: str) -> str:
    """The UTF-8 text of the input file ``path``; ``what`` ("vehicle file", ...) names it and picks its
    size limit from :data:`INPUT_LIMITS`. :class:`InputError` (a ValueError, one line) for a missing
    file, anything but a regular file (a device such as /dev/zero, a FIFO: refused without reading
    it), a file over the limit, an unreadable or non-UTF-8 file."""
    p = pathlib.Path(path)
    data = read_bytes(p, what)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(what, p, f"not UTF-8 text: {exc.reason} at byte {exc.start}") from None


def read_bytes(path, what: str) -> bytes:
    """The bytes of the input file ``path`` under the same rules as :func:`read_input` (a regular
    file under its kind's size limit, read without blocking), for binary files (maps)."""
    limit = INPUT_LIMITS[what]
    p = pathlib.Path(path)
    try:
        st = os.stat(p)
    except OSError as exc:
        raise InputError(what, p, exc.strerror or str(exc)) from None
    if not stat.S_ISREG(st.st_mode):
        raise InputError(what, p, f"it is {not_regular(p) or 'not a regular file'}, not a regular file")
    if st.st_size > limit:
        raise InputError(what, p, f"it is {st.st_size / MiB:.1f} MiB, more than the {limit // MiB} MiB allowed")
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))  # swapped for a FIFO since the stat: no hang
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise InputError(what, p, "it is not a regular file")
            with os.fdopen(fd, "rb", closefd=False) as fh:
                data = fh.read(limit + 1)
        finally:
            os.close(fd)
    except OSError as exc:
        raise InputError(what, p, exc.strerror or str(exc)) from None
    if len(data) > limit:
        raise InputError(what, p, f"it is more than the {limit // MiB} MiB allowed")
    return data


class _TooDeep(yaml.YAMLError):
    pass


class _BoundedLoader(yaml.SafeLoader):
    """SafeLoader with bounded nesting and aliases that refuses duplicate keys."""

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0
        self._aliases = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                raise yaml.YAMLError(f"more than {MAX_ALIASES} aliases (*name)")
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise _TooDeep()
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = set()
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    duplicate = key in seen
                except TypeError:
                    continue
                if duplicate:
                    raise yaml.YAMLError(f"duplicate key {key!r} (line {key_node.start_mark.line + 1})")
                seen.add(key)
        return super().construct_mapping(node, deep)


def _unique_pairs(pairs):
    out = {}
    for k, v in pairs:
        if k in out:
            raise ValueError(f"duplicate key {k!r}")
        out[k] = v
    return out


def _too_deep(data) -> bool:
    """Whether lists and mappings nest more than MAX_DEPTH levels (an iterative walk; shared YAML
    nodes are visited once)."""
    todo, seen = [(data, 1)], set()
    while todo:
        v, depth = todo.pop()
        if isinstance(v, (list, dict)):
            if depth > MAX_DEPTH:
                return True
            if id(v) in seen:
                continue
            seen.add(id(v))
            todo += [(item, depth + 1) for item in (v.values() if isinstance(v, dict) else v)]
    return False


def parse_data(text: str, path, what: str, *, yaml_format: bool | None = None):
    """JSON (``.json``) or YAML (otherwise, or as ``yaml_format`` says) data of an input file: nesting
    at most :data:`MAX_DEPTH` levels, at most :data:`MAX_ALIASES` YAML aliases, no duplicate keys.
    :class:`InputError` naming the file and the problem (with the line for YAML)."""
    p = pathlib.Path(path)
    is_yaml = p.suffix.lower() != ".json" if yaml_format is None else yaml_format
    kind = "YAML" if is_yaml else "JSON"
    deep = f"is nested too deeply (more than {MAX_DEPTH} levels)"
    try:
        if is_yaml:
            data = yaml.load(text, Loader=_BoundedLoader)  # noqa: S506 (a SafeLoader subclass)
        else:
            data = json.loads(text, object_pairs_hook=_unique_pairs)
    except (_TooDeep, RecursionError):
        raise InputError(what, p, deep, reading=False) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise InputError(what, p, f"is not valid {kind}: {problem}{where}", reading=False) from None
    except ValueError as exc:  # json.JSONDecodeError too
        raise InputError(what, p, f"is not valid {kind}: {exc}", reading=False) from None
    if _too_deep(data):
        raise InputError(what, p, deep, reading=False)
    return data
