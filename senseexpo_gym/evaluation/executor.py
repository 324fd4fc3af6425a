"""Where the evaluation's episodes run: one small interface, two backends (local processes, Ray).

An :class:`EpisodeExecutor` takes a list of :class:`~senseexpo_gym.evaluation.runner.EpisodeJob`
and yields each finished :class:`~senseexpo_gym.evaluation.results.EpisodeRecord` as it
completes (in completion order, not job order); it is used as a context manager, which releases
its workers (process pool, Ray connection) on exit. Every backend runs the same
:func:`~senseexpo_gym.evaluation.runner.run_episode`, so an episode's result does not depend on
where it ran; the caller (:func:`~senseexpo_gym.evaluation.runner.evaluate`) stores the records.

* :class:`LocalProcessExecutor`: in this process with one worker, else a spawn-context
  ``ProcessPoolExecutor`` on this machine whose workers share the CPUs
  (:func:`threads_per_worker`): torch's default of one thread per core in every worker
  oversubscribes the cores, and measured 3-4x slower per episode on a 2-core machine.
* :class:`RayExecutor`: Ray remote tasks, one CPU each, on a local Ray instance
  (``address=None``, ``num_cpus=workers``) or an existing cluster (``address="HOST:PORT"``).
  Ray is optional (``pip install 'senseexpo_gym[ray]'``) and imported only here, when used.

A job whose worker fails outside ``run_episode`` (a worker process that died, a job that cannot
be sent to the worker) is yielded as that episode's ``termination="error"`` record, like an
exception inside the episode, so one bad job never ends the run.
"""

from __future__ import annotations

import abc
import concurrent.futures
import importlib.util
import logging
import multiprocessing
import os
import re
import socket
from typing import TYPE_CHECKING, Any, Iterator, Sequence

from senseexpo_gym.errors import ConfigError

if TYPE_CHECKING:
    from senseexpo_gym.evaluation.results import EpisodeRecord
    from senseexpo_gym.evaluation.runner import EpisodeJob

#: The backend names :func:`make_executor` knows.
BACKENDS = ("local", "ray")
#: How to get the optional Ray backend.
RAY_INSTALL_HINT = "pip install 'senseexpo_gym[ray]'"
_HOST_PORT = re.compile(r"^([^\s:/]+):(\d{1,5})$")
#: Seconds to wait for a Ray head to accept a connection before refusing its address (Ray itself would retry for minutes).
HEAD_PROBE_TIMEOUT_S = 10.0


class EpisodeExecutor(abc.ABC):
    """Runs episode jobs and yields their records as they finish; a context manager that frees its workers on exit."""

    def __enter__(self) -> "EpisodeExecutor":
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self.close()

    @abc.abstractmethod
    def run(self, jobs: Sequence["EpisodeJob"]) -> Iterator["EpisodeRecord"]:
        """Yield one record per job, in completion order; a job whose worker fails yields an ``"error"`` record."""

    def close(self) -> None:
        """Release the workers (idempotent); the default holds none."""


class LocalProcessExecutor(EpisodeExecutor):
    """Episodes on this machine: in this process with ``workers == 1`` (or one job), else a spawn-context process pool.

    The pool is started on the first parallel :meth:`run` and kept until :meth:`close`, so its
    workers' env caches (one env per map) serve every later run too. Each worker runs torch (and
    OpenMP) with :func:`threads_per_worker` threads; the in-process path keeps this process's setting.
    """

    def __init__(self, workers: int = 1) -> None:
        if not (isinstance(workers, int) and workers >= 1):
            raise ConfigError(f"LocalProcessExecutor workers = {workers!r}: must be an integer >= 1")
        self.workers = workers
        self._pool: concurrent.futures.ProcessPoolExecutor | None = None

    def run(self, jobs: Sequence["EpisodeJob"]) -> Iterator["EpisodeRecord"]:
        from senseexpo_gym.evaluation.runner import run_episode

        if self.workers == 1 or len(jobs) <= 1:
            for job in jobs:
                yield run_episode(job)
            return
        if self._pool is None:
            self._pool = concurrent.futures.ProcessPoolExecutor(
                max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                initializer=limit_worker_threads, initargs=(threads_per_worker(self.workers),))
        futures = {self._pool.submit(run_episode, job): job for job in jobs}
        try:
            for future in concurrent.futures.as_completed(futures):
                try:
                    yield future.result()
                except Exception as exc:  # noqa: BLE001 - a dead worker or an unpicklable job fails its episode only
                    yield failed_record(futures[future], exc)
        finally:
            for future in futures:  # a caller that stops early (an error, Ctrl-C) leaves nothing queued behind it
                future.cancel()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class RayExecutor(EpisodeExecutor):
    """Episodes as Ray remote tasks (one CPU each) calling :func:`~senseexpo_gym.evaluation.runner.run_episode`.

    ``address=None``: a local Ray instance with ``num_cpus=workers`` (no dashboard, warnings
    only), started on enter and shut down on exit; an already initialised Ray (e.g. one a test
    or a notebook started) is used as it is and left running. ``address="HOST:PORT"``: connect
    to the running cluster whose head listens there (``ray start --head --port=PORT``); every
    CPU of the cluster runs episodes and ``workers`` is not used. Each node needs this package
    installed (same version: the fingerprint is computed on the head) and the map files at the
    same paths.
    """

    def __init__(self, workers: int = 1, address: str | None = None) -> None:
        if not (isinstance(workers, int) and workers >= 1):
            raise ConfigError(f"RayExecutor workers = {workers!r}: must be an integer >= 1")
        check_address(address)
        self.ray = import_ray()
        self.workers = workers
        self.address = address
        self._started = False
        self._remote = None

    def __enter__(self) -> "RayExecutor":
        self._connect()
        return self

    def _connect(self) -> None:
        """Start or join Ray once (idempotent)."""
        ray = self.ray
        if not ray.is_initialized():
            options: dict[str, Any] = {"logging_level": logging.WARNING}
            if self.address is None:  # a new local instance: never one named by RAY_ADDRESS or left by an earlier `ray start`
                options.update(address="local", num_cpus=self.workers, include_dashboard=False)
            else:  # joining a cluster: its head decides the CPUs and the dashboard
                probe_head(self.address)
                options["address"] = self.address
            try:
                ray.init(**options)
            except ConnectionError as exc:
                raise ConfigError(f"Ray: cannot connect to the cluster at {self.address} ({exc}); start it with "
                                  f"'ray start --head --port=PORT' on the head machine") from exc
            self._started = True
        if self._remote is None:
            from senseexpo_gym.evaluation.runner import run_episode

            self._remote = ray.remote(num_cpus=1)(run_episode)

    def run(self, jobs: Sequence["EpisodeJob"]) -> Iterator["EpisodeRecord"]:
        self._connect()
        ray = self.ray
        pending = {self._remote.remote(job): job for job in jobs}
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    job = pending.pop(ref)
                    try:
                        record = ray.get(ref)
                    except Exception as exc:  # noqa: BLE001 - a task Ray could not run (dead worker, bad job) fails its episode only
                        record = failed_record(job, exc)
                    yield record
        finally:
            for ref in pending:  # a caller that stops early leaves no task running on the cluster
                ray.cancel(ref, force=True)

    def close(self) -> None:
        if self._started and self.ray.is_initialized():
            self.ray.shutdown()
        self._started = False
        self._remote = None


# ---------------------------------------------------------------------- worker threads
def threads_per_worker(workers: int, cpus: int | None = None) -> int:
    """Intra-op threads for each of ``workers`` processes sharing ``cpus`` cores (default: this machine's): at least 1."""
    cpus = cpus or os.cpu_count() or 1
    return max(1, cpus // workers)


def limit_worker_threads(threads: int) -> None:
    """Pool-worker initializer: ``threads`` OpenMP / torch intra-op threads in this process (ONNX Runtime sessions built
    later follow torch's count, see :mod:`senseexpo_gym.predictors.torch_predictor`)."""
    os.environ["OMP_NUM_THREADS"] = str(threads)
    import torch

    torch.set_num_threads(threads)


# ---------------------------------------------------------------------- choosing a backend
def make_executor(backend: str = "local", workers: int = 1, address: str | None = None) -> EpisodeExecutor:
    """The executor for ``backend`` (:data:`BACKENDS`); a :class:`ConfigError` naming the problem and the fix otherwise."""
    check_backend(backend, address)
    if backend == "ray":
        return RayExecutor(workers, address)
    return LocalProcessExecutor(workers)


def check_backend(backend: str, address: str | None = None) -> None:
    """Refuse an unknown backend, an address for a backend that connects to none, a malformed address, or Ray not installed.

    Cheap (Ray is found, not imported), so a run is refused before any work.
    """
    if backend not in BACKENDS:
        raise ConfigError(f"unknown executor backend {backend!r}; known backends: {', '.join(BACKENDS)}")
    if address is not None and backend != "ray":
        raise ConfigError(f"executor address {address!r} given for backend {backend!r}: only the ray backend connects to a cluster address")
    check_address(address)
    if backend == "ray" and importlib.util.find_spec("ray") is None:
        raise ConfigError(f"the ray backend needs the ray package, which is not installed; install it with {RAY_INSTALL_HINT}")


def check_address(address: str | None) -> None:
    """Refuse a Ray address that is not ``HOST:PORT``, ``ray://HOST:PORT`` (Ray Client) or ``auto``."""
    if address is None or address == "auto":
        return
    text = address[len("ray://"):] if isinstance(address, str) and address.startswith("ray://") else address
    match = _HOST_PORT.match(text) if isinstance(text, str) else None
    if match is None or not 1 <= int(match.group(2)) <= 65535:
        raise ConfigError(f"executor address {address!r}: must be HOST:PORT of a Ray head node, e.g. 10.0.0.5:6379 (or ray://HOST:PORT, auto)")


def probe_head(address: str, timeout_s: float = HEAD_PROBE_TIMEOUT_S) -> None:
    """Refuse at once a ``HOST:PORT`` where nothing accepts a connection (``ray.init`` would hang retrying); ``auto`` is not probed."""
    text = address[len("ray://"):] if address.startswith("ray://") else address
    match = _HOST_PORT.match(text)
    if match is None:
        return
    host, port = match.group(1), int(match.group(2))
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        raise ConfigError(f"no Ray head answers at {address} ({exc.strerror or exc}); start one there with "
                          f"'ray start --head --port={port}', or leave out the address for a local Ray instance") from exc


def import_ray() -> Any:
    """The ``ray`` module, or a :class:`ConfigError` saying how to install it."""
    try:
        import ray
    except ImportError as exc:
        raise ConfigError(f"the ray backend needs the ray package, which cannot be imported ({exc}); "
                          f"install it with {RAY_INSTALL_HINT}") from exc
    return ray


def failed_record(job: "EpisodeJob", exc: BaseException) -> "EpisodeRecord":
    """The ``termination="error"`` record of a job whose worker failed before it could return one (no steps done)."""
    from senseexpo_gym.evaluation.results import TRACE_COLUMNS, EpisodeRecord

    cause = getattr(exc, "cause", None)  # a RayTaskError carries the exception raised in the worker
    error = cause if isinstance(cause, BaseException) else exc
    message = " ".join(str(error).split()) or "(no message)"
    return EpisodeRecord(job.key, job.fingerprint, "error", job.max_steps, {c: [] for c in TRACE_COLUMNS},
                         f"{type(error).__name__}: {message}", provenance=dict(job.provenance), predictors=job.predictors)


__all__ = [
    "BACKENDS", "RAY_INSTALL_HINT", "EpisodeExecutor", "LocalProcessExecutor", "RayExecutor", "make_executor", "check_backend",
    "check_address", "probe_head", "import_ray", "failed_record", "threads_per_worker", "limit_worker_threads",
]
