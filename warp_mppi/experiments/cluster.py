"""Studies on a Ray cluster: the batches of a study as Ray tasks.

Ray is imported here only, and only when :func:`run_on_ray` is called (the scripts' ``--ray``); it
is the optional extra ``pip install "warp_mppi[cluster]"``. Each task runs one batch with
:func:`~warp_mppi.experiments.batch.run_cases` on its worker (one GPU per task for a CUDA device,
one CPU otherwise) and sends the :class:`~warp_mppi.experiments.Result` s back; a task splits its
batch further if it does not fit the worker's device. Every node needs the same ``warp_mppi``
installed (docs/cluster.md).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Sequence

from .batch import Case, run_cases, split_for_workers
from .results import Result


def _on_task_gpu(case: Case) -> Case:
    """``case`` with a CUDA controller device made the task's GPU (cuda:0 inside a Ray task)."""
    if case.config is not None and str(case.config.device).startswith("cuda"):
        return dataclasses.replace(case, config=case.config.replace(device="cuda:0"))
    return case


def _run_task(cases: list[Case], device: str) -> list[Result]:
    """The body of one Ray task: the cases on this worker's device (its GPU is cuda:0 to it)."""
    if device.startswith("cuda"):
        return run_cases([_on_task_gpu(c) for c in cases], device="cuda:0")
    return run_cases(cases, device=device)


def task_error(exc: BaseException) -> str:
    """One line for a failed Ray task: the exception raised inside it (``RayTaskError.cause``), else
    Ray's own (a worker that died after its retries, a lost object)."""
    cause = getattr(exc, "cause", None)
    inner = cause if isinstance(cause, BaseException) else exc
    lines = str(inner).strip().splitlines()
    return f"{type(inner).__name__}: {lines[0]}" if lines else type(inner).__name__


def connect(address: str):
    """The ``ray`` module, connected to ``address`` ("auto": the cluster this machine belongs to;
    "ray://host:10001": a remote cluster through Ray Client) unless Ray is already initialised."""
    try:
        import ray
    except ImportError:
        raise ValueError("--ray needs Ray on this machine: pip install 'warp_mppi[cluster]'") from None
    if not ray.is_initialized():
        try:
            ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)  # no "Connecting ..." lines
        except (ConnectionError, RuntimeError, ValueError) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ValueError(f"--ray {address}: cannot connect to a Ray cluster ({first})") from None
    return ray


def run_on_ray(
    address: str,
    cases: Sequence[Case],
    *,
    device: str = "cpu",
    batch_size: int | None = None,
    progress: Callable[[int, int, int], None] | None = None,
) -> list[Result]:
    """Run ``cases`` as Ray tasks on the cluster at ``address``; one Result per case, in order.

    The cases are split into batches (``batch_size`` environments each; None: about one batch per
    GPU of the cluster for a CUDA ``device``, per CPU otherwise), one task each, with
    ``num_gpus=1`` (CUDA) or ``num_cpus=1``. ``progress(done, batches, runs)`` is called as each
    batch comes back.

    A task that fails (it raises, or its worker dies after Ray's retries) loses no other task's
    results: each of its cases gets a :meth:`Result.failed` whose ``error`` names the case and the
    reason (the exception's own message, such as a ``PhysicsError``'s, not Ray's wrapper).
    """
    ray = connect(address)
    cases = list(cases)
    gpu = str(device).startswith("cuda")
    workers = max(1, int(ray.cluster_resources().get("GPU" if gpu else "CPU", 1)))
    batches = split_for_workers(cases, workers, batch_size)
    task = ray.remote(num_gpus=1, num_cpus=1)(_run_task) if gpu else ray.remote(num_cpus=1)(_run_task)
    pending = {task.remote([cases[i] for i in rows], str(device)): rows for rows in batches}
    results: list[Result | None] = [None] * len(cases)
    done = 0
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        rows = pending.pop(ready[0])
        try:
            got = ray.get(ready[0])
        except Exception as exc:  # noqa: BLE001 - a failed task: its cases are reported, the others kept
            why = task_error(exc)
            got = [Result.failed(cases[i].scenario, cases[i].controller, f"Ray task failed: {why}") for i in rows]
        for i, r in zip(rows, got):
            results[i] = r
        done += 1
        if progress is not None:
            progress(done, len(batches), len(rows))
    return results
