"""On-disk cache of per-frame work (masks, embeddings, SfM results).

An entry is a ``.npz`` file keyed by a namespace (the stage) and a JSON-able key (the
frame's content hash plus the stage's parameters), so that changing ``k`` or a later
stage's parameter recomputes nothing upstream. Entries are written atomically
(temporary file, then rename) with the list of their arrays; an entry that fails to load or
whose arrays do not match that list is removed and recomputed, never trusted.

A writer killed between the two steps leaves its temporary file behind. Temporary names
carry the writer's host and process id; the first write into a namespace removes the
temporaries of this host's processes that no longer exist, and any temporary not touched
for :data:`STALE_TMP_S` (a writer on another host of a shared cache), never a live writer's.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import socket
import tempfile
import time
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

from conmax3d.errors import InputError

log = logging.getLogger(__name__)

Arrays = dict[str, np.ndarray]

#: Array of an entry listing its other arrays: an entry whose arrays do not match it (or
#: that lacks it, such as an npz from elsewhere) is evicted and recomputed.
_FIELDS = "__conmax3d_fields__"

#: A temporary file untouched this long (seconds) is an abandoned write, whatever its writer.
STALE_TMP_S = 3600.0

_TMP_SUFFIX = ".tmp"


def _host() -> str:
    # Dots would make the name ambiguous: the prefix is ``.<host>.<pid>.``.
    return socket.gethostname().replace(".", "_") or "host"


def _tmp_prefix() -> str:
    return f".{_host()}.{os.getpid()}."


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def remove_stale_temporaries(
    folder: Path, *, max_age_s: float = STALE_TMP_S, now: float | None = None
) -> list[Path]:
    """Remove abandoned ``*.tmp`` files in ``folder``; return those removed.

    A temporary is abandoned when it names this host and a process that no longer exists,
    or when it has not been modified for ``max_age_s`` seconds. A live writer's file is
    never removed: its process exists, and it is being written. Another process cleaning at
    the same time is harmless (a file already gone is skipped).
    """
    now = time.time() if now is None else now
    host = _host()
    removed: list[Path] = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for e in entries:
        if not e.name.endswith(_TMP_SUFFIX) or not e.is_file(follow_symlinks=False):
            continue
        parts = e.name.split(".")  # "", host, pid, random+suffix...
        dead = (
            len(parts) >= 4
            and parts[1] == host
            and parts[2].isdigit()
            and int(parts[2]) != os.getpid()
            and not _pid_alive(int(parts[2]))
        )
        try:
            old = now - e.stat(follow_symlinks=False).st_mtime > max_age_s
            if dead or old:
                os.unlink(e.path)
                removed.append(Path(e.path))
        except FileNotFoundError:
            continue
        except OSError as exc:
            log.debug("could not remove stale temporary %s: %s", e.path, exc)
    if removed:
        log.debug("removed %d abandoned temporary file(s) in %s", len(removed), folder)
    return removed


def default_cache_dir() -> Path:
    """``$CONMAX3D_CACHE``, else ``$XDG_CACHE_HOME/conmax3d``, else ``~/.cache/conmax3d``."""
    env = os.environ.get("CONMAX3D_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache")
    return Path(base) / "conmax3d"


def key_digest(key: Any) -> str:
    """Stable hex digest of a JSON-able key (dict keys sorted)."""
    blob = json.dumps(key, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def write_atomic(path: Path, write: bytes | Callable[[IO[bytes]], object]) -> None:
    """Write ``path`` (``write``: its bytes, or ``write(file)``) via a temporary file renamed
    over it.

    The temporary file is removed when writing fails.

    Raises:
        OSError: The file cannot be written (nothing is left behind).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=_tmp_prefix(), suffix=_TMP_SUFFIX)
    try:
        with os.fdopen(fd, "wb") as f:
            if isinstance(write, bytes):
                f.write(write)
            else:
                write(f)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


class Cache:
    """A folder of ``namespace/<digest>.npz`` entries.

    Args:
        root: Cache folder (created on first write).

    Raises:
        InputError: ``root`` exists and is not a folder.

    Attributes:
        hits: Entries served from disk since creation.
        misses: Entries computed since creation.
    """

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)
        if self.root.exists() and not self.root.is_dir():
            # Otherwise every entry would fail to write, each with its own warning.
            raise InputError(
                f"cache folder {self.root} is not a folder: give a folder as --cache, or --no-cache"
            )
        self.hits = 0
        self.misses = 0
        self._swept: set[str] = set()

    def path(self, namespace: str, key: Any) -> Path:
        return self.root / namespace / f"{key_digest(key)}.npz"

    def load(self, namespace: str, key: Any) -> Arrays | None:
        """The stored arrays, or None when absent or unreadable (a corrupt entry is removed)."""
        p = self.path(namespace, key)
        if not p.exists():
            return None
        try:
            with np.load(p, allow_pickle=False) as z:
                arrays = {name: z[name] for name in z.files}
            fields = arrays.pop(_FIELDS, None)
            if fields is None:
                # Written before entries listed their arrays (conmax3d 0.1): stale, not
                # damaged, so an upgrade does not warn once per cached frame.
                log.debug("cache entry %s predates the current layout; recomputing", p)
                p.unlink(missing_ok=True)
                return None
            if fields.ndim != 1 or fields.dtype.kind != "U":
                raise ValueError("not written by conmax3d (its list of arrays is malformed)")
            missing = sorted(set(fields.tolist()) - set(arrays))
            if missing or len(fields) != len(arrays):
                raise ValueError(f"its arrays do not match its list (missing {missing})")
            return arrays
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
            log.warning("cache entry %s is unusable (%s); recomputing", p, exc)
            p.unlink(missing_ok=True)
            return None

    def store(self, namespace: str, key: Any, arrays: Arrays) -> None:
        """Write an entry atomically; a failure to write only logs a warning."""
        p = self.path(namespace, key)
        listed = {**arrays, _FIELDS: np.array(sorted(arrays), dtype=str)}
        try:
            if namespace not in self._swept:
                self._swept.add(namespace)
                remove_stale_temporaries(p.parent)
            write_atomic(p, lambda f: np.savez(f, **listed))  # type: ignore[arg-type]  # numpy stubs
        except OSError as exc:
            log.warning("could not write cache entry %s: %s", p, exc)

    def get_or_compute(self, namespace: str, key: Any, compute: Callable[[], Arrays]) -> Arrays:
        """The cached arrays for ``key``, computing and storing them on a miss."""
        found = self.load(namespace, key)
        if found is not None:
            self.hits += 1
            return found
        self.misses += 1
        arrays = compute()
        self.store(namespace, key, arrays)
        return arrays


def cached(cache: Cache | None, namespace: str, key: Any, compute: Callable[[], Arrays]) -> Arrays:
    """``cache.get_or_compute`` that also works without a cache."""
    return compute() if cache is None else cache.get_or_compute(namespace, key, compute)
