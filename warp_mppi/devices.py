"""Warp device selection, and keeping Warp quiet in programs."""

from __future__ import annotations

import os
import sys
import tempfile

import warp as wp

_init_notes: list[str] = []  # what Warp's native code printed while quiet_warp() initialised it


def resolve_device(device) -> wp.Device:
    """A Warp device for ``device`` ("cpu", "cuda", "cuda:N" or a Warp device); ValueError if absent."""
    init_warp()
    if isinstance(device, wp.Device):
        return device
    if not isinstance(device, str):
        raise TypeError(f"device must be a string such as 'cpu' or 'cuda:0', got {type(device).__name__}")
    if device.startswith("cuda") and wp.get_cuda_device_count() == 0:
        why = f" (Warp: {_init_notes[0].split('. ')[0].rstrip('.')})" if _init_notes else ""
        raise ValueError(f"device {device!r} requested but no CUDA device is available{why}; use device='cpu'")
    try:
        return wp.get_device(device)
    except (RuntimeError, ValueError) as exc:
        available = ", ".join(str(d) for d in wp.get_devices())
        raise ValueError(f"device {device!r} is not available (available: {available})") from exc


_quiet = {"native": False}  # quiet_warp() was called: init_warp() keeps Warp's native notices off the terminal


def quiet_warp(verbose: bool = False) -> None:
    """For programs: keep Warp's output off the terminal, unless ``verbose``.

    It sets ``warp.config.log_level`` to ``warp.LOG_ERROR`` (no start-up banner, no "Module ... load"
    line per compiled module) and makes :func:`init_warp` initialise Warp with the process's standard
    error (file descriptor 2) sent to a temporary file, so that the notice Warp's native code prints
    on a machine without a CUDA driver does not appear either; that text is kept and quoted by
    :func:`resolve_device` if a CUDA device is then asked for. Both change the whole process, so only
    programs call it (``warp-mppi``, the scripts, the ROS 2 nodes), never the library or an import.
    With ``verbose`` (their ``-v``) it changes nothing."""
    if verbose:
        return
    wp.config.log_level = wp.LOG_ERROR
    _quiet["native"] = True


def _initialised() -> bool:
    from warp._src import context

    return context.runtime is not None


def init_warp() -> None:
    """``warp.init()``; after :func:`quiet_warp`, with Warp's native output on standard error kept in
    a temporary file (a failing init raises its error all the same)."""
    if not _quiet["native"] or _initialised():
        wp.init()
        return
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no standard error to redirect
        wp.init()
        return
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            notes = sink.read().decode(errors="replace").splitlines()
            _init_notes[:] = [n.removeprefix("Warp CUDA warning: ").strip() for n in notes if n.strip()]


def free_memory(device: wp.Device) -> int:
    """Free memory (bytes) of ``device``: the GPU's free memory on CUDA, the available system memory
    (Linux ``MemAvailable``, else the free physical pages) on the CPU."""
    if device.is_cuda:
        return int(device.free_memory)
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 1 << 30
