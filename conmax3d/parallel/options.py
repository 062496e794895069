"""The command line's compute options: where per-item work runs, and on how many workers."""

from __future__ import annotations

import argparse
from typing import Any

from conmax3d.errors import UsageError


def add_executor_flags(p: argparse.ArgumentParser) -> None:
    """The ``compute`` group: ``--executor``, ``--workers``, ``--ray-address``."""
    x = p.add_argument_group("compute")
    x.add_argument(
        "--executor",
        default="local",
        choices=["local", "ray"],
        help="where per-item work runs: local processes (default) or a Ray cluster",
    )
    x.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local: worker processes (select: one per core by default; bench: 1, since "
        "each training uses every core; 1: this process only); ray: CPUs of the local Ray "
        "instance it starts",
    )
    x.add_argument(
        "--ray-address",
        default=None,
        help="--executor ray: cluster address (auto, ray://HEAD:10001); default a local Ray",
    )


def executor_from_flags(a: argparse.Namespace, *, default_workers: int = 0) -> Any:
    """The executor the flags name (``default_workers`` where ``--workers`` is not given)."""
    from conmax3d.parallel import make_executor

    if a.ray_address and a.executor != "ray":
        raise UsageError("--ray-address needs --executor ray")
    params: dict[str, Any] = {"workers": default_workers if a.workers is None else a.workers}
    if a.executor == "ray":
        params["address"] = a.ray_address
    return make_executor(a.executor, **params)
