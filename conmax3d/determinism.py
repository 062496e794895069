"""The same output on every CPU: stable sorts inside the libraries that sort ties.

numpy's default sort (``np.argsort`` without ``kind``) is not stable, and its SIMD versions
order equal keys differently: the AVX-512 and the AVX2 builds inside one numpy wheel gave
two orders of the same array. scikit-image's Felzenszwalb sorts its graph's edges that way
and scikit-learn's HDBSCAN its spanning tree's edges, and both outputs depend on the order
of tied edges, so the same frames gave other segments, other concepts and other picks on an
AMD (AVX2) machine than on an Intel (AVX-512) one (docs/design.md, "Speed without changing
the picks"). Inside :func:`stable_argsort`, those modules sort with ``kind="stable"``, which
keeps tied keys in their input order, and that order does not depend on the CPU.
"""

from __future__ import annotations

import logging
import threading
import types
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

#: One lock for every patched module: a module's ``np`` is swapped for the duration of a
#: call, and two threads must not restore each other's swap halfway.
_LOCK = threading.RLock()


def stable_order(a: np.ndarray) -> np.ndarray:
    """``np.argsort(a, kind="stable")`` of a 1-D array, at about the unstable sort's cost.

    numpy's stable sort of floats is a merge sort, 4x slower here than its SIMD quicksort
    on a frame's 760,000 graph edges (0.09 against 0.02 s), so the quicksort runs and only
    the runs of equal keys it leaves (rare in real images) are put in index order.
    """
    order = np.argsort(a)
    keys = a[order]
    tied = keys[1:] == keys[:-1]
    if keys.dtype.kind in "fc":
        tied |= np.isnan(keys[1:]) & np.isnan(keys[:-1])  # NaNs sort last, all as equals
    if not tied.any():
        return order
    # Each tied position and the one before it belong to one run; a run's id is the number
    # of untied steps before it, so a sort by (run, index) orders every run by index.
    in_run = np.zeros(order.size, dtype=bool)
    in_run[1:] |= tied
    in_run[:-1] |= tied
    run = np.concatenate(([0], np.cumsum(~tied)))[in_run]
    pos = np.flatnonzero(in_run)
    order[pos] = order[pos][np.lexsort((order[pos], run))]
    return order


def _stable(a: Any, axis: int = -1, kind: Any = None, order: Any = None, **kw: Any) -> Any:
    if kind is not None or order is not None or kw:
        return np.argsort(a, axis=axis, kind=kind, order=order, **kw)
    a = np.asarray(a)
    if a.ndim == 1 and a.dtype.kind in "biufc":
        return stable_order(a)
    return np.argsort(a, axis=axis, kind="stable")


class _StableNumpy(types.ModuleType):
    """numpy as a module sees it, except that an argsort without ``kind`` is stable."""

    argsort = staticmethod(_stable)

    def __getattr__(self, name: str) -> Any:
        return getattr(np, name)


_STABLE_NUMPY = _StableNumpy("numpy")


@contextmanager
def stable_argsort(module_name: str) -> Iterator[bool]:
    """Inside it, ``module_name``'s calls of ``np.argsort`` without ``kind`` are stable.

    The module must refer to numpy as the global ``np`` (true of the scikit-image and
    scikit-learn modules this is used on, Cython ones included, which look their globals
    up at each call).

    Args:
        module_name: The importable name of the module whose sorts to make stable.

    Yields:
        Whether the sort was replaced: False (and a debug line) when the module does not
        exist or does not hold numpy as ``np``; the call then runs as the library ships it.
    """
    import importlib

    try:
        module = importlib.import_module(module_name)
    except ImportError:
        module = None
    if module is None or getattr(module, "np", None) not in (np, _STABLE_NUMPY):
        log.debug("%s does not sort through np.argsort: its ties keep numpy's order", module_name)
        yield False
        return
    with _LOCK:
        previous = module.np  # type: ignore[attr-defined]
        module.np = _STABLE_NUMPY  # type: ignore[attr-defined]
        try:
            yield True
        finally:
            module.np = previous  # type: ignore[attr-defined]
