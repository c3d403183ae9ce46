"""Executors that run many ``PatchTask``s: a spawned local process pool, or a Ray cluster.

The planner sends one task per unique 16^3 patch (ARCHITECTURE.md, Scale-out). Both executors
have the same small interface::

    map(tasks, on_done=None, spares=()) -> list[PatchPlan | PatchFailure]   # in task order
    close()

``on_done`` is called in the caller's thread with each result as it finishes (in finishing
order), so a service can publish job progress. ``spares`` is work the caller may need later
(``Spare``): an executor may start one on a worker that ``tasks`` leave idle, and stops it as
soon as the tasks it stands behind have all completed; a spare still needed once the tasks are
done runs then, and ``map`` returns when it has finished too. An executor that runs tasks one
by one may ignore spares (the caller then solves what it still needs itself).

A task that raises, or whose worker dies (a killed worker breaks the local pool, which is
replaced), is run once more and logged as
``patch_retry``; if it raises again its slot holds a ``PatchFailure`` (the patch id, the error
text, the attempts), not an exception: one broken patch does not lose the others' plans, and
the caller decides (the plan procedure reports the patch as failed). ``PatchFailure`` has
``complete = False``, ``coverage = 0.0`` and ``stop = "failed"`` so summaries read both kinds
alike.

``LocalExecutor`` uses a ``concurrent.futures.ProcessPoolExecutor`` over the **spawn** context,
never fork: a process forked after a Zenoh session was opened hangs on its own ``zenoh.open``
(field notes, §2g). ``RayExecutor`` runs ``solve_patch`` as ``@ray.remote(num_cpus=1)`` tasks
on the cluster at ``address`` (``ray.init(address=...)``), or on a private single-node Ray
started for the purpose with ``address="local"`` (tests; see ``local_ray_options``); it
starts a spare while its own tasks leave one of the cluster's CPUs unused, and kills it
(``ray.cancel``) once not needed.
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


@dataclass(eq=False)
class Spare:
    """Work that ``map``'s tasks may make necessary, started early on an idle worker.

    task: what to solve. watch: patch ids of ``map``'s tasks the spare stands behind; it is
    needed while any of them has no result yet or a result short of complete. The executor
    writes back: ``result``, the spare's result when it ran (None when it never started or was
    killed), and ``stopped``, True when it was stopped because it was no longer needed (a
    stopped local spare returns what it had, stop "cancelled", so its cost can be counted).
    """

    task: PatchTask
    watch: frozenset[int]
    result: PatchResult | None = None
    stopped: bool = False

    def needed(self, results: dict[int, PatchResult]) -> bool:
        return not all(pid in results and results[pid].complete for pid in self.watch)


class Executor(Protocol):
    """What the planner needs of an executor."""

    def map(
        self,
        tasks: Sequence[PatchTask],
        on_done: OnDone | None = None,
        spares: Sequence[Spare] = (),
    ) -> list[PatchResult]:
        """Solve every task; results in task order (spares: module doc)."""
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
    """A daemon thread that ends this pool worker once its parent is gone (reparented:
    ``os.getppid()`` is no longer ``parent_pid``)."""

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


SPARE_SLOTS: Final[int] = 64
"""Stop flags a local pool shares with its workers: spares that may run at once."""

_stop_flags: Any = None
"""In a pool worker: the pool's shared stop flags (``_init_worker``)."""


def _init_worker(parent_pid: int, stop_flags: Any) -> None:
    """A pool worker's initializer: exit with the parent, keep the pool's stop flags."""
    global _stop_flags
    _stop_flags = stop_flags
    _exit_with_parent(parent_pid)


def _solve_spare(task: PatchTask, slot: int) -> PatchPlan:
    """``solve_patch`` that ends early (stop "cancelled") once flag ``slot`` is raised."""
    flags = _stop_flags
    return solve_patch(task, should_stop=lambda: flags[slot] != 0)


class LocalExecutor:
    """Tasks on a pool of ``max_workers`` spawned processes (created on first use).

    ``map`` may be called from several threads at once (plans of several targets sharing one
    pool); their tasks queue on the same workers. A spare starts only while fewer calls are
    outstanding on the whole pool than it has workers, and is stopped through a flag in shared
    memory that its worker reads at every environment step (``solve_patch``'s
    ``should_stop``): the worker returns within a step and stays in the pool."""

    def __init__(self, max_workers: int = 1) -> None:
        if max_workers < 1:
            raise ValueError("max_workers must be at least 1")
        self.max_workers = max_workers
        self._pool: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()
        self._context = multiprocessing.get_context("spawn")
        self._stop_flags: Any = None
        self._free_slots = list(range(SPARE_SLOTS))
        self._outstanding = 0
        """Calls submitted to the pool and not yet finished, every ``map`` together."""

    def _ensure_pool(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._pool is None:
                if self._stop_flags is None:
                    self._stop_flags = self._context.Array("b", SPARE_SLOTS, lock=False)
                self._pool = ProcessPoolExecutor(
                    self.max_workers,
                    mp_context=self._context,
                    initializer=_init_worker,
                    initargs=(os.getpid(), self._stop_flags),
                )
            return self._pool

    def _submit(self, fn: Callable[..., PatchPlan], *args: Any) -> Future[PatchPlan]:
        try:
            fut = self._ensure_pool().submit(fn, *args)
        except RuntimeError:  # a broken pool (a worker died hard): start a fresh one
            self._reset()
            fut = self._ensure_pool().submit(fn, *args)
        with self._lock:
            self._outstanding += 1
        fut.add_done_callback(self._finished)
        return fut

    def _finished(self, _fut: Future[PatchPlan]) -> None:
        with self._lock:
            self._outstanding -= 1

    def _idle(self) -> bool:
        with self._lock:
            return self._outstanding < self.max_workers

    def _take_slot(self) -> int | None:
        """A free stop flag for a spare (None when every one is in use)."""
        with self._lock:
            return self._free_slots.pop() if self._free_slots else None

    def map(
        self,
        tasks: Sequence[PatchTask],
        on_done: OnDone | None = None,
        spares: Sequence[Spare] = (),
    ) -> list[PatchResult]:
        results: list[PatchResult | None] = [None] * len(tasks)
        by_patch: dict[int, PatchResult] = {}
        attempts = [0] * len(tasks)
        running: dict[Future[PatchPlan], int] = {}
        waiting = [s for s in spares if s.needed(by_patch)]
        spare_running: dict[Future[PatchPlan], tuple[Spare, int]] = {}

        def submit(i: int) -> None:
            attempts[i] += 1
            running[self._submit(solve_patch, tasks[i])] = i

        def start_spares() -> None:
            for s in list(waiting):
                if not s.needed(by_patch):
                    waiting.remove(s)
                elif (self._idle() or not running) and (slot := self._take_slot()) is not None:
                    self._stop_flags[slot] = 0
                    spare_running[self._submit(_solve_spare, s.task, slot)] = (s, slot)
                    waiting.remove(s)

        def stop_spares() -> None:
            for s, slot in spare_running.values():
                if not s.stopped and not s.needed(by_patch):
                    s.stopped = True
                    self._stop_flags[slot] = 1

        for i in range(len(tasks)):
            submit(i)
        while True:
            start_spares()
            stop_spares()
            if not running and not spare_running:
                break
            done, _ = wait([*running, *spare_running], return_when=FIRST_COMPLETED)
            for fut in done:
                if fut in spare_running:
                    s, slot = spare_running.pop(fut)
                    with self._lock:
                        self._free_slots.append(slot)
                    try:
                        s.result = fut.result()
                    except Exception as exc:  # a spare is not retried: it was only a head start
                        s.result = PatchFailure(s.task.patch_id, _error_text(exc), 1)
                    continue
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
                by_patch[result.patch_id] = result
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

    def _cpus(self) -> float:
        """The cluster's CPUs (its size, not what is free now: Ray's view of free resources
        lags the tasks just submitted, so a spare's start would depend on timing)."""
        size: dict[str, float] = self._ray.cluster_resources()  # type: ignore[no-untyped-call]
        return size.get("CPU", 0.0)

    def map(
        self,
        tasks: Sequence[PatchTask],
        on_done: OnDone | None = None,
        spares: Sequence[Spare] = (),
    ) -> list[PatchResult]:
        ray = self._ray
        results: list[PatchResult | None] = [None] * len(tasks)
        by_patch: dict[int, PatchResult] = {}
        attempts = [0] * len(tasks)
        running: dict[Any, int] = {}
        waiting = [s for s in spares if s.needed(by_patch)]
        spare_running: dict[Any, Spare] = {}

        def submit(i: int) -> None:
            attempts[i] += 1
            running[self._remote.remote(tasks[i])] = i

        for i in range(len(tasks)):
            submit(i)
        while True:
            for s in list(waiting):  # a spare starts while this call leaves a CPU unused
                if not s.needed(by_patch):
                    waiting.remove(s)
                elif len(running) + len(spare_running) < self._cpus() or not running:
                    spare_running[self._remote.remote(s.task)] = s
                    waiting.remove(s)
            for ref, s in list(spare_running.items()):  # and is killed once not needed
                if not s.needed(by_patch):
                    s.stopped = True
                    ray.cancel(ref, force=True)
                    del spare_running[ref]
            if not running and not spare_running:
                break
            done, _ = ray.wait([*running, *spare_running], num_returns=1)
            for ref in done:
                if ref in spare_running:
                    s = spare_running.pop(ref)
                    try:
                        s.result = ray.get(ref)
                    except Exception as exc:  # not retried: a spare is only a head start
                        s.result = PatchFailure(s.task.patch_id, _error_text(exc), 1)
                    continue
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
                by_patch[result.patch_id] = result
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
