"""The ``ray`` executor: each item is a Ray task, on a local Ray instance or a cluster.

``shared`` is put in Ray's object store once and deserialised once per Ray worker process
(a per-process memo keyed by a token), so a model it loads lazily is loaded once per
worker. Ray retries a task whose worker process died (``retries`` times, on any node);
when it gives up, the stage fails with a one-line :class:`WorkerError` naming the item.

On a cluster, every node must see the input files and the cache folder at the same paths
(a shared file system): tasks read frames and write cache entries themselves, with the
same atomic writes as a local run, so the cache layout is the same.

Ray is imported only when this executor runs (``pip install conmax3d[ray]``).
"""

from __future__ import annotations

import logging
import math
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from conmax3d.errors import ConMax3DError, UsageError, check_int
from conmax3d.parallel.executors import (
    Resources,
    ResultFn,
    TaskFn,
    WorkerError,
    limit_worker_threads,
)
from conmax3d.registry import EXECUTORS

log = logging.getLogger(__name__)

_MEMO: dict[str, Any] = {}


def _run_in_worker(fn: TaskFn, token: str, boxed: list[Any], item: Any, threads: int) -> Any:
    # The ObjectRef travels inside a list so that Ray does not resolve it for every task.
    if token not in _MEMO:
        import ray

        limit_worker_threads(threads)  # the CPUs the task reserved
        _MEMO.clear()  # one stage's state at a time per worker
        _MEMO[token] = ray.get(boxed[0])
    return fn(_MEMO[token], item)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise UsageError(
            "--executor ray needs Ray: pip install 'conmax3d[ray]' (or pip install ray)"
        ) from None
    return ray


@EXECUTORS.register("ray")
@dataclass
class RayExecutor:
    """Ray tasks.

    Attributes:
        address: Ray cluster address (``"auto"``, ``"ray://head:10001"``...); None starts
            (or reuses) a local Ray instance.
        workers: CPUs of the local instance it starts (0: all); ignored with ``address``.
        retries: Times Ray reruns a task whose worker died.
        in_flight: Tasks submitted at once per CPU of the cluster (bounds the memory of
            results waiting to be collected).
    """

    address: str | None = None
    workers: int = 0
    retries: int = 2
    in_flight: int = 2
    name: str = "ray"

    def __post_init__(self) -> None:
        check_int("workers", self.workers, low=0)
        check_int("retries", self.retries, low=0)
        check_int("in_flight", self.in_flight, low=1)

    @property
    def remote(self) -> bool:
        return True

    def _ensure_ray(self) -> Any:
        ray = _import_ray()
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {
                "include_dashboard": False,
                "log_to_driver": False,
                "configure_logging": False,
            }
            if self.address:
                kwargs["address"] = self.address
            elif self.workers:
                kwargs["num_cpus"] = self.workers
            try:
                ray.init(**kwargs)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                where = self.address or "a local instance"
                raise ConMax3DError(f"could not start Ray on {where}: {exc}") from None
        return ray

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
        if not items:
            return
        ray = self._ensure_ray()
        res = resources or Resources()
        task = ray.remote(_run_in_worker).options(
            num_cpus=res.cpus,
            num_gpus=res.gpus,
            max_retries=self.retries,
            retry_exceptions=False,
        )
        threads = max(1, math.ceil(res.cpus))
        token = uuid.uuid4().hex
        boxed = [ray.put(shared)]
        cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        limit = self.in_flight * cpus
        todo = list(range(len(items)))
        refs: dict[Any, int] = {}
        while todo or refs:
            while todo and len(refs) < limit:
                pos = todo.pop(0)
                refs[task.remote(fn, token, boxed, items[pos], threads)] = pos
            ready, _ = ray.wait(list(refs), num_returns=1)
            for ref in ready:
                pos = refs.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:
                    cause = exc.cause if isinstance(exc.cause, BaseException) else None
                    for r in refs:
                        ray.cancel(r)
                    if cause is not None:
                        raise cause from None
                    raise
                except (ray.exceptions.WorkerCrashedError, ray.exceptions.RayError) as exc:
                    for r in refs:
                        ray.cancel(r)
                    first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
                    raise WorkerError(
                        f"{label(items[pos])}: the Ray worker died while processing it "
                        f"(retried {self.retries} times): {type(exc).__name__} {first}"
                    ) from None
                on_result(pos, result)
