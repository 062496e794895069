"""Shared fixtures: where the real data is, and a small generated scene."""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


def data_dir() -> Path:
    return Path(os.environ.get("CONMAX3D_DATA", REPO.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    d = data_dir()
    if not (d / "README.md").exists():
        pytest.skip(f"real data not found at {d} (set CONMAX3D_DATA)")
    return d


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    # Never touch the user's ~/.cache from tests; one cache per session keeps reruns fast.
    monkeypatch.setenv("CONMAX3D_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))


@pytest.fixture(scope="session")
def synthetic_scene(tmp_path_factory) -> Path:
    from conmax3d.sources.synthetic import make_synthetic_scene

    return make_synthetic_scene(tmp_path_factory.mktemp("synthetic"), n_frames=12, seed=0)


@pytest.fixture
def ties_reversed():
    """``np.argsort`` as another CPU's SIMD sort might order ties: equal keys last first."""
    real = np.argsort

    def argsort(a, axis=-1, kind=None, order=None, **kw):
        a = np.asarray(a)
        if kind is None and a.ndim == 1 and order is None and not kw:
            return a.size - 1 - real(a[::-1], kind="stable")
        return real(a, axis=axis, kind=kind, order=order, **kw)

    return argsort


@pytest.fixture
def tree_digest():
    """A function hashing every file's relative path, bytes and mode under a folder."""
    return _tree_digest


def _tree_digest(path: Path) -> str:
    """Hash of the relative paths, bytes, modes and mtimes of a file or of a folder's files."""
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    h = hashlib.sha256()
    for p in files:
        h.update(p.name.encode() if p == path else p.relative_to(path).as_posix().encode())
        st = p.stat()
        h.update(p.read_bytes() + f"{st.st_mode}:{st.st_mtime_ns}".encode())
    return h.hexdigest()


_CHILD_PEAK: dict[str, object] = {"mib": 0.0, "test": None}
_OWN_PEAK: dict[str, object] = {"mib": 0.0, "test": None}


@functools.cache
def _libc() -> Any:
    """glibc, or None (looked up once: ``find_library`` runs a subprocess)."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    try:
        lib = ctypes.CDLL(name) if name else None
        return lib if lib is not None and hasattr(lib, "malloc_trim") else None
    except OSError:
        return None


def _trim_heap() -> None:
    """Give the heap's free pages back to the system after each test (glibc keeps them).

    Meant to keep later tests, and the worker pools they fork, from carrying them; on a
    subset run no effect was measurable (the crop embedder's batch size is what took the
    largest child under 2 GB), and it costs nothing measurable.
    """
    lib = _libc()
    if lib is not None:
        lib.malloc_trim(0)


def pytest_runtest_teardown(item) -> None:  # type: ignore[no-untyped-def]
    """Remember the tests after which this process's and the largest child's peaks rose."""
    import resource

    _trim_heap()

    for peak, who in ((_OWN_PEAK, resource.RUSAGE_SELF), (_CHILD_PEAK, resource.RUSAGE_CHILDREN)):
        mib = resource.getrusage(who).ru_maxrss / 1024
        if mib > float(peak["mib"]):  # type: ignore[arg-type]
            peak.update(mib=mib, test=item.nodeid)


def pytest_terminal_summary(terminalreporter) -> None:  # type: ignore[no-untyped-def]
    """State the suite's peak memory in every run's summary (the suite must stay < 2 GB).

    ``ru_maxrss`` is the peak resident set of this process, and for children the peak of
    the largest finished child (worker pools, the nerfstudio parser's interpreter, the
    rasterizer's compiler), with the test it ran in.
    """
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024

    def where(peak: dict[str, object]) -> str:
        return f" (in {peak['test']})" if peak["test"] else ""

    terminalreporter.write_line(
        f"peak memory: test process {own:.0f} MiB{where(_OWN_PEAK)}, "
        f"largest child process {child:.0f} MiB{where(_CHILD_PEAK)}"
    )
