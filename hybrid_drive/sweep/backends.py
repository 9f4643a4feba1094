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

import os
import signal
import socket
import tempfile
from collections import Counter
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_context

from ..runs import single_threaded

#: Tries of a run whose worker died before it is left for ``--resume``.
MAX_ATTEMPTS = 3

#: Seconds to wait for a Ray address to accept a connection before giving up.
CONNECT_TIMEOUT_S = 3.0

BACKENDS = ("local", "ray")

#: Ray's setting of how many one-second tries a join of a cluster makes (default 20).
_RAY_JOIN_TRIES = "RAY_gcs_server_port_wait_time_s"


class BackendError(RuntimeError):
    """The backend cannot run (Ray missing, address unreachable); the message says why."""


@dataclass
class Lost:
    """Runs that did not finish because their worker died, by task index, and the worker
    pools replaced on the way."""

    indices: list
    restarts: int = 0


def _init_local_worker() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    single_threaded()


def _terminate(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now, running runs included (Ctrl-C must not wait for them).

    ``ProcessPoolExecutor`` has no public way to kill its workers; ``_processes`` is it. Its
    call queue's feeder thread may be blocked writing tasks to workers that are now dead; the
    pool's manager thread joins that thread when it cleans up, and the interpreter joins the
    manager thread at exit, so an interrupted sweep could hang there. ``cancel_join_thread``
    (``_call_queue``) lets both go: the tasks still queued are dropped, as cancelled."""
    call_queue = getattr(pool, "_call_queue", None)
    if call_queue is not None:
        call_queue.cancel_join_thread()
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


def run_local(tasks: list, jobs: int, run_fn, on_row) -> Lost:
    """Run ``tasks`` on ``jobs`` spawned worker processes (module docstring)."""
    context = get_context("spawn")
    attempts: Counter = Counter()
    lost = []
    restarts = -1
    queue = list(tasks)
    while queue:
        restarts += 1
        pool = ProcessPoolExecutor(max(1, jobs), mp_context=context,
                                   initializer=_init_local_worker)
        try:
            futures = {pool.submit(run_fn, t): t for t in queue}
            queue = []
            waiting = set(futures)
            while waiting:
                done, waiting = wait(waiting, return_when=FIRST_COMPLETED)
                if any(f.exception() is not None for f in done):
                    # a worker died and broke the pool: every future resolves now, the runs
                    # that finished are kept and the others go to a new pool
                    done, waiting = done | wait(waiting).done, set()
                for fut in sorted(done, key=lambda f: futures[f].index):
                    try:
                        row = fut.result()
                    except BrokenProcessPool:
                        task = futures[fut]
                        attempts[task.index] += 1
                        (lost if attempts[task.index] >= MAX_ATTEMPTS else queue).append(task)
                        continue
                    on_row(row)
        except BaseException:
            _terminate(pool)
            raise
        pool.shutdown(wait=True)
    return Lost(sorted(t.index for t in lost), max(0, restarts))


#: The HTTP/2 client preface and an empty SETTINGS frame: a gRPC server (Ray's GCS, the
#: Ray Client server) answers with a SETTINGS frame of its own.
_HTTP2_HELLO = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])


def _check_reachable(address: str) -> None:
    """Fail within about :data:`CONNECT_TIMEOUT_S` when nothing at ``address`` answers as a
    gRPC server: ``ray.init`` itself tries for 20 s, and hangs for minutes on a port that
    accepts and stays silent."""
    if address == "auto":
        return
    hostport = address.split("://", 1)[-1].rstrip("/")
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise BackendError(f"--address must be HOST:PORT, ray://HOST:PORT or auto, "
                           f"got {address!r}")
    try:
        conn = socket.create_connection((host.strip("[]"), int(port)),
                                        timeout=CONNECT_TIMEOUT_S)
    except OSError as exc:
        raise BackendError(f"cannot reach the Ray cluster at {address}: {exc}") from None
    try:
        conn.sendall(_HTTP2_HELLO)
        reply = b""
        while len(reply) < 9:
            chunk = conn.recv(9 - len(reply))
            if not chunk:
                break
            reply += chunk
    except OSError:  # a timeout included
        reply = b""
    finally:
        conn.close()
    if len(reply) < 9 or reply[3] != 4:
        raise BackendError(f"cannot join the Ray cluster at {address}: it accepts connections "
                           f"but gives no gRPC answer within {CONNECT_TIMEOUT_S:g} s")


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
        # Ray tries to join for about 20 s, one try a second, and its C++ core logs every
        # failed try on stderr: a few tries (the user's own setting wins), and the log is
        # shown only if the join succeeds (a failure is the one line of the error)
        saved = os.environ.get(_RAY_JOIN_TRIES)
        os.environ.setdefault(_RAY_JOIN_TRIES, str(int(CONNECT_TIMEOUT_S)))
        log = tempfile.TemporaryFile()
        stderr = os.dup(2)
        os.dup2(log.fileno(), 2)
        try:
            ray.init(address=address, **kwargs)
        except Exception as exc:  # ConnectionError, RuntimeError, ... by Ray version
            raise BackendError(f"cannot join the Ray cluster at {address}: {exc}") from None
        else:
            log.seek(0)
            os.write(stderr, log.read())
        finally:
            os.dup2(stderr, 2)
            os.close(stderr)
            log.close()
            if saved is None:
                os.environ.pop(_RAY_JOIN_TRIES, None)
        return ray, jobs or int(ray.cluster_resources().get("CPU", 1)), True
    ray.init(num_cpus=max(1, jobs), include_dashboard=False, **kwargs)
    return ray, max(1, jobs), True


def run_ray(tasks: list, session, run_fn, on_row) -> Lost:
    """Run ``tasks`` as Ray tasks (module docstring) in ``session``, what
    :func:`start_ray` returned."""
    ray, workers, _ = session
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
    return Lost(sorted(lost))
