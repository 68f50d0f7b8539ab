"""Results of closed-loop runs: time series, metrics and the files they are written to."""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import pathlib

import numpy as np

from .. import files


@dataclasses.dataclass
class Result:
    """Time series of a closed-loop run (N control steps) and its metrics.

    Attributes:
        time: (N+1,) s; states: (N+1, 13) plant states at those times; commands: (N, 6) wrenches;
        thrusts: (N, n_thrusters) thrust at the end of each step (N); cost: (N,) min rollout cost (NaN for
        PIDs); ess: (N,) effective sample size (NaN for PIDs); compute_ms: (N,) time per command;
        goal_index: (N,) active waypoint; metrics: dict (see :func:`compute_metrics`).
        error: None, or one line saying why the run stopped early (a batched run whose plant ran
            away or whose measurement fault raised; :func:`~warp_mppi.experiments.run_batch`): the
            time series and metrics then cover the steps before the failure.
    """

    scenario: str
    controller: str
    vehicle: str
    buoyancy: str | None
    time: np.ndarray
    states: np.ndarray
    commands: np.ndarray
    thrusts: np.ndarray
    cost: np.ndarray
    ess: np.ndarray
    compute_ms: np.ndarray
    goal_index: np.ndarray
    metrics: dict
    error: str | None = None

    @classmethod
    def failed(cls, scenario, controller: str, error: str, thrusters: int = 0) -> Result:
        """The result of a run that produced nothing (its task failed): empty time series, no
        metrics, ``error`` set; ``scenario`` is the :class:`~warp_mppi.experiments.Scenario`."""
        empty = lambda *shape: np.zeros((0, *shape))  # noqa: E731
        return cls(scenario=scenario.name, controller=controller, vehicle=str(scenario.vehicle),
                   buoyancy=scenario.buoyancy, time=empty(), states=empty(13), commands=empty(6),
                   thrusts=empty(thrusters), cost=empty(), ess=empty(), compute_ms=empty(),
                   goal_index=np.zeros(0, dtype=int), metrics={}, error=error)  # fmt: skip

    def metrics_json(self) -> str:
        """The labels and metrics as standard JSON text (no NaN or Infinity: a value that does not
        exist, such as the clearance without obstacles, is null)."""
        meta = {"scenario": self.scenario, "controller": self.controller, "vehicle": self.vehicle,
                "buoyancy": self.buoyancy, **({"error": self.error} if self.error is not None else {})}  # fmt: skip
        return files.strict_json({**meta, "metrics": self.metrics})

    def csv_text(self) -> str:
        """The time series as CSV: one row per control step (time, state, command, thrusts, cost, ESS,
        compute time, waypoint); an empty field where a value does not exist (cost and ESS of a PID, a
        cost of +inf when every sample collided)."""
        header = ["time"] + [f"x{i}" for i in range(13)] + [f"u{i}" for i in range(6)]
        header += [f"f{i}" for i in range(self.thrusts.shape[1])] + ["cost", "ess", "compute_ms", "goal_index"]
        out = io.StringIO()
        w = csv.writer(out, lineterminator="\n")
        w.writerow(header)
        cell = lambda v: repr(float(v)) if np.isfinite(v) else ""  # noqa: E731
        for i in range(len(self.commands)):
            w.writerow(
                [f"{self.time[i]:.3f}", *map(cell, self.states[i]), *map(cell, self.commands[i]),
                 *map(cell, self.thrusts[i]), cell(self.cost[i]), cell(self.ess[i]), cell(self.compute_ms[i]),
                 int(self.goal_index[i])]
            )  # fmt: skip
        return out.getvalue()

    def save(self, directory, *, stem: str | None = None, overwrite: bool = False) -> list[pathlib.Path]:
        """Write ``<stem>.csv`` (time series) and ``<stem>.json`` (metrics) into ``directory``.

        Each file is written atomically (:mod:`warp_mppi.files`): a reader never sees a partial file,
        and a write error (a full disk) leaves neither file behind. Raises FileExistsError rather than
        overwrite, unless ``overwrite``, also when another process creates one of them meanwhile.
        """
        d = pathlib.Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        stem = stem or f"{self.scenario}_{self.buoyancy or 'as-written'}_{self.controller}"
        paths = [files.check_path(d / f"{stem}.csv"), files.check_path(d / f"{stem}.json")]
        for p in paths:
            if p.exists() and not overwrite:
                raise FileExistsError(f"{p} exists; pass overwrite=True (--force) to replace it")
        texts = [self.csv_text(), self.metrics_json()]
        with files.critical():
            files.write_text(paths[0], texts[0], overwrite=overwrite)
            try:
                files.write_text(paths[1], texts[1], overwrite=overwrite)
            except BaseException:
                if not overwrite:  # the pair is all or nothing
                    with contextlib.suppress(OSError):
                        paths[0].unlink()
                raise
        return paths
