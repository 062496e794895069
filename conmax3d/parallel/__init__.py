"""Where per-item work runs: this machine's cores (``local``) or a Ray cluster (``ray``).

Importing this package registers both executors; Ray itself is imported only when the
``ray`` executor runs.
"""

from conmax3d.parallel.executors import (
    Executor,
    LocalExecutor,
    Resources,
    WorkerError,
    available_cores,
    make_executor,
)
from conmax3d.parallel.ray_executor import RayExecutor

__all__ = [
    "Executor",
    "LocalExecutor",
    "RayExecutor",
    "Resources",
    "WorkerError",
    "available_cores",
    "make_executor",
]
