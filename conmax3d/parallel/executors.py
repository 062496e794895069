"""Executors: run one function over many items, on this machine's cores or on a cluster.

An executor is the one place that knows *where* per-item work runs; callers (the per-frame
stages, the benchmark's trainings) hand it a module-level function ``fn(shared, item)``,
the ``shared`` state every call needs (a segmenter and an embedder, a backend...) and the
items, and get each result back through ``on_result(position, result)`` as it finishes.
``shared`` reaches each worker once, so a model it loads lazily is loaded once per worker,
not once per item.

Registered executors (``conmax3d.registry.EXECUTORS``):

* ``local`` (default): ``workers`` processes on this machine (``0``: one per core; ``1``:
  in this process, no pool). A worker that dies (killed, out of memory) breaks the pool;
  the items it was running are run again one at a time in a fresh pool, and an item that
  kills its worker ``retries + 1`` times alone fails the stage with a one-line
  :class:`WorkerError` naming it.
* ``ray`` (:mod:`conmax3d.parallel.ray_executor`): Ray tasks on a local or remote Ray
  cluster; Ray itself retries an item whose worker died.

An exception raised by ``fn`` itself (a bad frame, a failed training) is not retried: it
propagates unchanged, as it would in one process.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

from conmax3d.errors import ConMax3DError, check_int
from conmax3d.registry import EXECUTORS

log = logging.getLogger(__name__)

T = TypeVar("T")
R = TypeVar("R")

#: ``fn(shared, item) -> result``; must be a module-level function (it is pickled by name).
TaskFn = Callable[[Any, Any], Any]
#: ``on_result(position, result)``, called in the caller's process as results arrive.
ResultFn = Callable[[int, Any], None]


class WorkerError(ConMax3DError):
    """A worker died (or the cluster lost it) while processing one item, too many times."""


@dataclass(frozen=True)
class Resources:
    """What one task needs (the Ray executor reserves it; ``local`` runs one task a worker).

    Attributes:
        cpus: CPU cores per task.
        gpus: GPUs per task (fractions share one GPU).
    """

    cpus: float = 1.0
    gpus: float = 0.0


class Executor(Protocol):
    """Runs ``fn(shared, item)`` for every item; see the module docstring."""

    name: str

    @property
    def remote(self) -> bool:
        """True when calls may run in another process (a callback cannot reach back)."""
        ...

    def map(
        self,
        fn: TaskFn,
        shared: Any,
        items: Sequence[Any],
        *,
        on_result: ResultFn,
        label: Callable[[Any], str] = str,
        resources: Resources | None = None,
        prepare: Callable[[Any], None] | None = None,
    ) -> None:
        """Call ``on_result(position, fn(shared, items[position]))`` once per item.

        Args:
            fn: Module-level function run in a worker.
            shared: State every call receives (sent to each worker once).
            items: The work items (small and picklable: indices, specs).
            on_result: Receives each result in the caller's process, in completion order.
            label: Names an item in error messages ("frame image004.png").
            resources: What one call needs (default one CPU).
            prepare: Called on ``shared`` in this process before workers are forked from
                it, so that they inherit what it loads (libraries, network weights)
                instead of each loading it; executors whose workers do not share this
                process's memory ignore it.

        Raises:
            WorkerError: An item's worker died more often than the executor retries.
        """
        ...


def available_cores() -> int:
    """Cores this process may run on (the affinity mask, not the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


_SHARED: Any = None
#: fork: workers start at once with this process's imports and loaded weights (importing
#: torch alone took 2-8 s per worker on the loaded test machine). It is safe with torch
#: because each worker sets torch to one thread before any work, as torch's own DataLoader
#: workers do; spawn where fork does not exist.
_START_METHOD = "fork" if sys.platform.startswith("linux") else "spawn"


def limit_worker_threads(threads: int = 1) -> None:
    """Limit this worker process's native thread pools to ``threads`` each (its cores).

    One process per core already uses every core: torch's threads, and the BLAS threads
    numpy loaded in the parent before the fork (a matrix product per frame), would only
    fight over them, and idle BLAS threads spin. OpenMP reads ``OMP_NUM_THREADS`` when a
    library first loads it, after this; ONNX Runtime reads it for its session.
    """
    os.environ["OMP_NUM_THREADS"] = str(threads)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(threads)
    from threadpoolctl import threadpool_limits

    threadpool_limits(threads)


def _init_worker(shared: Any) -> None:
    global _SHARED
    limit_worker_threads(1)
    _SHARED = shared


def _call(fn: TaskFn, item: Any) -> Any:
    return fn(_SHARED, item)


@EXECUTORS.register("local")
@dataclass
class LocalExecutor:
    """Processes on this machine.

    Attributes:
        workers: Worker processes (``0``: one per available core; ``1``: run in this
            process, without a pool).
        retries: Times an item whose worker died is run again alone before the stage fails.
    """

    workers: int = 0
    retries: int = 1
    name: str = "local"

    def __post_init__(self) -> None:
        check_int("workers", self.workers, low=0)
        check_int("retries", self.retries, low=0)

    @property
    def n_workers(self) -> int:
        return self.workers or available_cores()

    @property
    def remote(self) -> bool:
        return self.n_workers > 1

    def map(
        self,
        fn: TaskFn,
        shared: Any,
        items: Sequence[Any],
        *,
        on_result: ResultFn,
        label: Callable[[Any], str] = str,
        resources: Resources | None = None,
        prepare: Callable[[Any], None] | None = None,
    ) -> None:
        n = min(self.n_workers, len(items))
        if n <= 1:
            for pos, item in enumerate(items):
                on_result(pos, fn(shared, item))
            return
        if prepare is not None and _START_METHOD == "fork":
            prepare(shared)
        pending = list(range(len(items)))
        suspects: list[int] = []  # in flight when a worker died: each is rerun alone
        deaths: dict[int, int] = {}
        given_up: list[int] = []
        while pending or suspects:
            if suspects:
                pos = suspects.pop(0)
                lost, _ = self._run_pool(fn, shared, items, [pos], 1, on_result)
                if lost:
                    deaths[pos] = deaths.get(pos, 0) + 1
                    # The other items are still done, so that a rerun resumes with only
                    # this one left.
                    (given_up if deaths[pos] > self.retries else suspects).insert(0, pos)
                continue
            lost, pending = self._run_pool(fn, shared, items, pending, n, on_result)
            if lost:
                log.warning(
                    "a worker process died; running the %d item(s) it may have been "
                    "processing again, one at a time",
                    len(lost),
                )
                suspects.extend(lost)
        if given_up:
            pos = min(given_up)
            more = f" (and {len(given_up) - 1} more)" if len(given_up) > 1 else ""
            raise WorkerError(
                f"{label(items[pos])}{more}: the worker process died while processing it, "
                f"{deaths[pos]} times alone; check free memory, or run with --workers 1 "
                "to see the error"
            )

    def _run_pool(
        self,
        fn: TaskFn,
        shared: Any,
        items: Sequence[Any],
        positions: list[int],
        n: int,
        on_result: ResultFn,
    ) -> tuple[list[int], list[int]]:
        """Run ``positions`` on a fresh pool of ``n`` workers.

        Returns:
            The positions that were in flight when a worker died, and those not started.
        """
        import multiprocessing as mp

        todo = list(positions)
        in_flight: dict[Future[Any], int] = {}
        lost: list[int] = []
        # Bounded in flight: results arrive as they finish and memory stays flat however
        # many items there are.
        limit = 2 * n
        with ProcessPoolExecutor(
            max_workers=n,
            mp_context=mp.get_context(_START_METHOD),
            initializer=_init_worker,
            initargs=(shared,),
        ) as pool:
            try:
                while todo or in_flight:
                    while todo and len(in_flight) < limit:
                        in_flight[pool.submit(_call, fn, items[todo[0]])] = todo[0]
                        todo.pop(0)
                    done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
                    for fut in sorted(done, key=lambda f: in_flight[f]):
                        pos = in_flight.pop(fut)
                        try:
                            result = fut.result()
                        except BrokenProcessPool:
                            lost.append(pos)
                            continue
                        on_result(pos, result)
                    if lost:
                        break
            except BrokenProcessPool:
                pass
        lost = sorted({*lost, *in_flight.values()})
        return lost, todo


def make_executor(executor: str | Executor | None = None, **params: Any) -> Executor:
    """An executor from its registered name (None: ``local``), or the one given."""
    if executor is None or isinstance(executor, str):
        return EXECUTORS.create(executor or "local", **params)  # type: ignore[no-any-return]
    return executor
