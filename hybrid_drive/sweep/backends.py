"""Where a sweep's runs execute: a process pool on this machine, or Ray tasks on a cluster.

Both take the pending tasks, a worker count and a function that turns a task into a row, and
call ``on_row`` in the main process for every finished run, as it finishes. Neither records
a run that never finished: a worker that dies (killed, out of memory, its node lost) costs the
run it held, which is retried, and after :data:`MAX_ATTEMPTS` tries is left for ``--resume``
and counted in the outcome.

- ``local``: :class:`concurrent.futures.ProcessPoolExecutor` with spawned workers (torch and
  CasADi start clean) that ignore Ctrl-C, so that the main process alone stops the sweep; a
  broken pool (a worker killed) is replaced and the unfinished runs go to the new one.
- ``ray``: one Ray task per run (``num_cpus=1``, Ray's own retries on a dead worker or
  node), at most twice as many in flight as there are workers, so that results stream back
  as they finish. ``ray.init(address=...)`` joins a cluster; without an address the command
  starts a local Ray with ``jobs`` CPUs and stops it at the end. Ray is imported only here.
"""

from __future__ import annotations

import signal
import socket
from collections import Counter
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_context

from .execute import single_threaded

#: Tries of a run whose worker died before it is left for ``--resume``.
MAX_ATTEMPTS = 3

#: Seconds to wait for a Ray address to accept a connection before giving up.
CONNECT_TIMEOUT_S = 3.0

BACKENDS = ("local", "ray")


class BackendError(RuntimeError):
    """The backend cannot run (Ray missing, address unreachable); the message says why."""


@dataclass
class Lost:
    """Runs that did not finish because their worker died, by task index."""

    indices: list


def _init_local_worker() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    single_threaded()


def _terminate(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now, running runs included (Ctrl-C must not wait for them).
    ``ProcessPoolExecutor`` has no public way to kill its workers; ``_processes`` is it."""
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


def run_local(tasks: list, jobs: int, run_fn, on_row) -> Lost:
    """Run ``tasks`` on ``jobs`` spawned worker processes (module docstring)."""
    context = get_context("spawn")
    attempts: Counter = Counter()
    lost = []
    queue = list(tasks)
    while queue:
        pool = ProcessPoolExecutor(max(1, jobs), mp_context=context,
                                   initializer=_init_local_worker)
        try:
            futures = {pool.submit(run_fn, t): t for t in queue}
            queue = []
            waiting = set(futures)
            while waiting:
                done, waiting = wait(waiting, return_when=FIRST_COMPLETED)
                broken = False
                for fut in sorted(done, key=lambda f: futures[f].index):
                    try:
                        row = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    on_row(row)
                if broken:  # every run not finished goes to a new pool
                    for fut in waiting | {f for f in done if f.exception() is not None}:
                        task = futures[fut]
                        attempts[task.index] += 1
                        (lost if attempts[task.index] >= MAX_ATTEMPTS else queue).append(task)
                    waiting = set()
                    queue.sort(key=lambda t: t.index)
        except BaseException:
            _terminate(pool)
            raise
        pool.shutdown(wait=True)
    return Lost(sorted(t.index for t in lost))


def _check_reachable(address: str) -> None:
    """Fail within :data:`CONNECT_TIMEOUT_S` when nothing listens at ``address``
    (``ray.init`` itself retries for about 20 s)."""
    if address == "auto":
        return
    hostport = address.split("://", 1)[-1].rstrip("/")
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise BackendError(f"--address must be HOST:PORT, ray://HOST:PORT or auto, "
                           f"got {address!r}")
    try:
        socket.create_connection((host.strip("[]"), int(port)),
                                 timeout=CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        raise BackendError(f"cannot reach the Ray cluster at {address}: {exc}") from None


def import_ray():
    """``ray``, or BackendError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise BackendError("the ray backend needs Ray: pip install -e \".[ray]\"") from None
    return ray


def start_ray(jobs: int, address: str | None):
    """Join the cluster at ``address``, or start a local Ray with ``jobs`` CPUs.

    Returns
    -------
    (ray module, int, bool)
        Ray, the workers to keep busy, and whether this call started Ray (and must stop it).
    """
    ray = import_ray()
    if ray.is_initialized():
        return ray, jobs or int(ray.cluster_resources().get("CPU", 1)), False
    kwargs = {"log_to_driver": False, "configure_logging": False}
    if address:
        _check_reachable(address)
        try:
            ray.init(address=address, **kwargs)
        except Exception as exc:  # ConnectionError, RuntimeError, ... by Ray version
            raise BackendError(f"cannot join the Ray cluster at {address}: {exc}") from None
        return ray, jobs or int(ray.cluster_resources().get("CPU", 1)), True
    ray.init(num_cpus=max(1, jobs), include_dashboard=False, **kwargs)
    return ray, max(1, jobs), True


def run_ray(tasks: list, jobs: int, run_fn, on_row, address: str | None = None) -> Lost:
    """Run ``tasks`` as Ray tasks (module docstring)."""
    ray, workers, started = start_ray(jobs, address)
    remote = ray.remote(num_cpus=1, max_retries=MAX_ATTEMPTS - 1)(run_fn)
    lost = []
    queue = list(reversed(tasks))
    inflight: dict = {}
    try:
        while queue or inflight:
            while queue and len(inflight) < 2 * workers:
                task = queue.pop()
                inflight[remote.remote(task)] = task
            ready, _ = ray.wait(list(inflight), num_returns=1)
            for ref in ready:
                task = inflight.pop(ref)
                try:
                    row = ray.get(ref)
                except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                        ray.exceptions.ObjectLostError, ray.exceptions.OutOfMemoryError,
                        ray.exceptions.TaskUnschedulableError):
                    lost.append(task.index)
                    continue
                on_row(row)
    except BaseException:
        for ref in inflight:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()
    return Lost(sorted(lost))
