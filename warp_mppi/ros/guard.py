"""What keeps a node alive on a vehicle's bus: bounded, throttled warnings and a callback boundary.

* :class:`WarningLog` counts warnings per kind (a bounded dict, never an ever-growing list), keeps the
  last :data:`RECENT` texts for inspection, and sends at most one line per kind every
  :data:`THROTTLE_S` seconds (wall clock) to the ROS logger, with the count of those held back.
* :func:`boundary` wraps a callback: any exception inside it is caught there, counted, logged (once
  per kind and throttle period) and answered by the node's ``_on_callback_error`` (the controller
  publishes a zero wrench), so that a message can never end the node. Only a signal ends it.
"""

from __future__ import annotations

import collections
import functools
import time

RECENT = 64  # texts kept in WarningLog.recent
THROTTLE_S = 5.0  # s between two log lines of one kind


class WarningLog:
    """Per-kind warning counts; ``logger``: the node's ROS logger (``.warning(text)``)."""

    def __init__(self, logger, throttle_s: float = THROTTLE_S, clock=time.monotonic):
        self.logger, self.throttle_s, self.clock = logger, float(throttle_s), clock
        self.counts: dict[str, int] = {}
        self.recent: collections.deque[str] = collections.deque(maxlen=RECENT)
        self._last: dict[str, float] = {}
        self._held: dict[str, int] = {}

    def warn(self, kind: str, text: str) -> bool:
        """Count a warning of ``kind``; log it unless one of that kind was logged within the throttle
        period. Returns whether it was logged."""
        self.counts[kind] = self.counts.get(kind, 0) + 1
        self.recent.append(text)
        now = self.clock()
        last = self._last.get(kind)
        if last is not None and now - last < self.throttle_s:
            self._held[kind] = self._held.get(kind, 0) + 1
            return False
        held = self._held.pop(kind, 0)
        self._last[kind] = now
        suffix = f" ({held} more like it in the last {now - last:.0f} s)" if held and last is not None else ""
        self.logger.warning(text + suffix)
        return True

    @property
    def total(self) -> int:
        return sum(self.counts.values())


class Warnings:
    """Mixin of a node with a :class:`WarningLog` in ``self._log``: ``warnings`` (the last
    :data:`RECENT` texts, oldest first) and ``warning_counts`` (per kind)."""

    @property
    def warnings(self) -> list[str]:
        return list(self._log.recent)

    @property
    def warning_counts(self) -> dict[str, int]:
        return dict(self._log.counts)


def boundary(kind: str):
    """Decorator of a node's callback method: exceptions are caught here and passed to
    ``self._on_callback_error(kind, exc)``; a failure there too is only counted."""

    def wrap(method):
        @functools.wraps(method)
        def guarded(self, *args, **kwargs):
            try:
                return method(self, *args, **kwargs)
            except Exception as exc:  # noqa: BLE001 - the boundary: nothing may escape into the executor
                try:
                    self._on_callback_error(kind, exc)
                except Exception:  # noqa: BLE001
                    self.callback_errors = getattr(self, "callback_errors", 0) + 1
                return None

        return guarded

    return wrap
