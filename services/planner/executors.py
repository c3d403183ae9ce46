"""Executors that run many ``PatchTask``s: a spawned local process pool, or a Ray cluster.

The planner sends one task per unique 16^3 patch (ARCHITECTURE.md, Scale-out). Both executors
have the same small interface::

    map(tasks, on_done=None) -> list[PatchPlan | PatchFailure]   # in task order
    close()

``on_done`` is called in the caller's thread with each result as it finishes (in finishing
order), so a service can publish job progress. A task that raises, or whose worker dies (a
killed worker breaks the local pool, which is replaced), is run once more and logged as
``patch_retry``; if it raises again its slot holds a ``PatchFailure`` (the patch id, the error
text, the attempts), not an exception: one broken patch does not lose the others' plans, and
the caller decides (the plan procedure reports the patch as failed). ``PatchFailure`` has
``complete = False``, ``coverage = 0.0`` and ``stop = "failed"`` so summaries read both kinds
alike.

``LocalExecutor`` uses a ``concurrent.futures.ProcessPoolExecutor`` over the **spawn** context,
never fork: a process forked after a Zenoh session was opened hangs on its own ``zenoh.open``
(field notes, §2g). ``RayExecutor`` runs ``solve_patch`` as ``@ray.remote(num_cpus=1)`` tasks
on the cluster at ``address`` (``ray.init(address=...)``), or on a private single-node Ray
started for the purpose with ``address="local"`` (tests; see ``local_ray_options``).
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any, Final, Protocol

from proto.observe import logger
from services.planner.tasks import PatchPlan, PatchTask, solve_patch

PARENT_POLL_S: Final[float] = 0.5
"""How often a pool worker checks that the process that spawned it is still there. A spawned
worker does not die with a killed service (it waits on a queue whose write end its siblings
hold); without this it would idle for ever, holding its memory."""

ATTEMPTS: Final[int] = 2
"""Runs of a task before it is reported failed: the first, and one retry (a crashed worker or
a transient error gets a second chance; a deterministic bug fails twice and is reported)."""

LOOPBACK: Final[str] = "127.0.0.1"
"""The address a private local Ray binds to."""

LOCAL_OBJECT_STORE_BYTES: Final[int] = 80 * 2**20
"""Object store of a private local Ray: patch tasks and plans are kilobytes, and Ray's default
(30 % of memory on /dev/shm) is what a test machine cannot spare."""


@dataclass(frozen=True)
class PatchFailure:
    """A task that raised on every attempt: its patch, the last error (with traceback)."""

    patch_id: int
    error: str
    attempts: int

    @property
    def complete(self) -> bool:
        return False

    @property
    def coverage(self) -> float:
        return 0.0

    @property
    def stop(self) -> str:
        return "failed"


PatchResult = PatchPlan | PatchFailure
OnDone = Callable[[PatchResult], None]


class Executor(Protocol):
    """What the planner needs of an executor."""

    def map(self, tasks: Sequence[PatchTask], on_done: OnDone | None = None) -> list[PatchResult]:
        """Solve every task; results in task order."""
        ...

    def close(self) -> None: ...


def _error_text(exc: BaseException) -> str:
    return "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)).strip()


def _log_retry(executor: str, task: PatchTask, attempt: int, exc: BaseException) -> None:
    """One ``patch_retry`` line per rerun: how often a worker dies shows in the service log."""
    logger().warning(
        "patch_retry",
        executor=executor,
        patch_id=task.patch_id,
        attempt=attempt,
        attempts=ATTEMPTS,
        reason=f"{type(exc).__name__}: {exc}",
    )


def _exit_with_parent(parent_pid: int) -> None:
    """A pool worker's initializer: a daemon thread that ends the worker once its parent is
    gone (reparented: ``os.getppid()`` is no longer ``parent_pid``)."""

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


class LocalExecutor:
    """Tasks on a pool of ``max_workers`` spawned processes (created on first use).

    ``map`` may be called from several threads at once (plans of several targets sharing one
    pool); their tasks queue on the same workers."""

    def __init__(self, max_workers: int = 1) -> None:
        if max_workers < 1:
            raise ValueError("max_workers must be at least 1")
        self.max_workers = max_workers
        self._pool: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()

    def _ensure_pool(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._pool is None:
                self._pool = ProcessPoolExecutor(
                    self.max_workers,
                    mp_context=multiprocessing.get_context("spawn"),
                    initializer=_exit_with_parent,
                    initargs=(os.getpid(),),
                )
            return self._pool

    def map(self, tasks: Sequence[PatchTask], on_done: OnDone | None = None) -> list[PatchResult]:
        results: list[PatchResult | None] = [None] * len(tasks)
        attempts = [0] * len(tasks)
        running: dict[Future[PatchPlan], int] = {}

        def submit(i: int) -> None:
            attempts[i] += 1
            try:
                running[self._ensure_pool().submit(solve_patch, tasks[i])] = i
            except RuntimeError:  # a broken pool (a worker died hard): start a fresh one
                self._reset()
                running[self._ensure_pool().submit(solve_patch, tasks[i])] = i

        for i in range(len(tasks)):
            submit(i)
        while running:
            done, _ = wait(list(running), return_when=FIRST_COMPLETED)
            for fut in done:
                i = running.pop(fut)
                try:
                    result: PatchResult = fut.result()
                except Exception as exc:  # the task's own error, or a lost worker
                    if attempts[i] < ATTEMPTS:
                        _log_retry("local", tasks[i], attempts[i] + 1, exc)
                        submit(i)
                        continue
                    result = PatchFailure(tasks[i].patch_id, _error_text(exc), attempts[i])
                results[i] = result
                if on_done is not None:
                    on_done(result)
        return [r for r in results if r is not None]

    def _reset(self) -> None:
        with self._lock:
            if self._pool is not None:
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = None

    def close(self) -> None:
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True)

    def __enter__(self) -> LocalExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def local_ray_options(num_cpus: int = 2) -> dict[str, Any]:
    """``ray.init`` keywords for a private single-node Ray that stays on this machine: bound
    to 127.0.0.1, no dashboard, a small object store, no log forwarding.

    The caller must also set, before the call: ``RAY_USAGE_STATS_ENABLED=0``; a HOME holding
    ``ray_bootstrap_config.yaml`` (``{}``), or the dashboard head probes cloud metadata
    addresses (field notes, §3); and, for more than one Ray in a process under different
    HOMEs, ``RAY_AUTH_MODE=disabled``. ``RayExecutor("local")`` itself turns off the flag
    without which Ray rewrites 127.0.0.1 to the LAN address (``_force_loopback``)."""
    return {
        "_node_ip_address": LOOPBACK,
        "num_cpus": num_cpus,
        "include_dashboard": False,
        "object_store_memory": LOCAL_OBJECT_STORE_BYTES,
        "log_to_driver": False,
    }


def _force_loopback() -> None:
    """Make a private Ray bind to 127.0.0.1. On Linux Ray replaces 127.0.0.1 by the address of
    the interface it would route through unless ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER`` is off;
    the flag is read once when ``ray`` is imported, so it is set for the workers Ray spawns
    and, in this process, on the constant Ray reads (``ray._private.ray_constants``)."""
    os.environ[_CLUSTER_FLAG] = "0"
    from ray._private import ray_constants

    ray_constants.ENABLE_RAY_CLUSTER = False


_CLUSTER_FLAG: Final[str] = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


class RayExecutor:
    """Tasks as ``@ray.remote(num_cpus=1)`` calls of ``solve_patch``.

    address: a cluster's ``host:port`` (or ``"auto"`` on a cluster node), or ``"local"`` for a
    private single-node Ray (started with ``local_ray_options(num_cpus)`` plus ``init_options``).
    If Ray is already initialised in this process it is used as it is and left running.
    """

    def __init__(
        self,
        address: str = "local",
        num_cpus: int = 2,
        init_options: dict[str, Any] | None = None,
    ) -> None:
        import ray

        self._ray = ray
        self._owns = False
        if not ray.is_initialized():
            options: dict[str, Any] = {"log_to_driver": False}
            if address == "local":
                options = local_ray_options(num_cpus)
                _force_loopback()
            options.update(init_options or {})
            ray.init(address=address, **options)
            self._owns = True
        self._remote = ray.remote(num_cpus=1, max_retries=0)(solve_patch)

    def map(self, tasks: Sequence[PatchTask], on_done: OnDone | None = None) -> list[PatchResult]:
        ray = self._ray
        results: list[PatchResult | None] = [None] * len(tasks)
        attempts = [0] * len(tasks)
        running: dict[Any, int] = {}

        def submit(i: int) -> None:
            attempts[i] += 1
            running[self._remote.remote(tasks[i])] = i

        for i in range(len(tasks)):
            submit(i)
        while running:
            done, _ = ray.wait(list(running), num_returns=1)
            for ref in done:
                i = running.pop(ref)
                try:
                    result: PatchResult = ray.get(ref)
                except Exception as exc:  # RayTaskError wraps the task's error; or a lost worker
                    if attempts[i] < ATTEMPTS:
                        _log_retry("ray", tasks[i], attempts[i] + 1, exc)
                        submit(i)
                        continue
                    result = PatchFailure(tasks[i].patch_id, _error_text(exc), attempts[i])
                results[i] = result
                if on_done is not None:
                    on_done(result)
        return [r for r in results if r is not None]

    def close(self) -> None:
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()
        self._owns = False

    def __enter__(self) -> RayExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
