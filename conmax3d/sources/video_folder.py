"""The cache folder of one video extraction: its marker, its journal, its lock.

A complete extraction is ``<base>/<name>/`` with a ``done.json`` marker listing its frames
and their SHA-256. Until then frames go to ``<base>/.<name>.partial/``, with one journal
line per frame appended once its file is complete, so that an interrupted extraction
resumes from the frames that still match their hash (:func:`load_journal`); a lock file
keeps it to one extractor at a time (:func:`partial_folder`). The decoding itself is in
:mod:`conmax3d.sources.video`.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from conmax3d.cache import STALE_TMP_S
from conmax3d.errors import InputError
from conmax3d.sources.base import file_sha256

log = logging.getLogger(__name__)

#: Bump when the extraction rules change, so that old cache folders are not reused.
EXTRACT_VERSION = 3
DONE = "done.json"
JOURNAL = "journal.jsonl"


def load_done(folder: Path) -> dict[str, Any] | None:
    """The marker of a complete extraction folder, or None when absent, stale or damaged."""
    try:
        done = json.loads((folder / DONE).read_text())
        if done.get("version") != EXTRACT_VERSION:
            return None
        # Every frame is checked against the hash recorded when it was written (a decoded,
        # re-encoded frame): a truncated or altered file makes the folder stale.
        for r in done["records"]:
            if file_sha256(folder / r["name"]) != r["sha256"]:
                log.warning(
                    "%s: extracted frame %s is damaged; extracting again", folder, r["name"]
                )
                return None
        return done
    except (OSError, ValueError, KeyError, TypeError):
        return None


def load_journal(folder: Path) -> dict[int, dict[str, Any]]:
    """Frames of an interrupted extraction whose files still match their journalled hash.

    A line cut short by the interruption, and every frame whose file is missing or differs,
    are left out (they are extracted again).
    """
    found: dict[int, dict[str, Any]] = {}
    try:
        lines = (folder / JOURNAL).read_text().splitlines()
    except OSError:
        return found
    for line in lines:
        try:
            r = json.loads(line)
            if r.get("version") != EXTRACT_VERSION:
                continue
            if file_sha256(folder / r["name"]) == r["sha256"]:
                found[int(r["frame_number"])] = r
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            continue
    return found


@contextmanager
def partial_folder(base: Path, name: str) -> Iterator[tuple[Path, bool]]:
    """``(folder, resumable)``: the shared partial folder of ``name`` under a lock, or, when
    another process holds the lock (or locks are unavailable), a private temporary folder."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no resuming
        fcntl = None  # type: ignore[assignment]
    if fcntl is not None:
        lock_path = base / f".{name}.lock"
        for _ in range(3):
            lock = open(lock_path, "a")  # held for the whole block
            try:
                try:
                    fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    break  # another process is extracting it: use a private folder
                try:
                    if os.stat(lock_path).st_ino != os.fstat(lock.fileno()).st_ino:
                        continue  # its holder removed it once done: lock the new one
                except FileNotFoundError:
                    continue
                partial = base / f".{name}.partial"
                partial.mkdir(exist_ok=True)
                try:
                    yield partial, True
                finally:
                    if not partial.exists():  # published: nothing left to resume
                        lock_path.unlink(missing_ok=True)
                return
            finally:
                lock.close()  # releases the lock
    yield Path(tempfile.mkdtemp(dir=base, prefix=f".{name}.tmp-")), False


def remove_abandoned(base: Path, name: str, now: float | None = None) -> None:
    """Remove private extraction folders of ``name`` that nobody has written to for
    :data:`~conmax3d.cache.STALE_TMP_S` (their process was killed; a live one adds a frame
    far more often)."""
    now = time.time() if now is None else now
    for d in base.glob(f".{name}.tmp-*"):
        try:
            if now - d.stat().st_mtime > STALE_TMP_S:
                shutil.rmtree(d, ignore_errors=True)
        except OSError:
            continue


def publish(
    folder: Path,
    tmp: Path,
    resumable: bool,
    extract: Callable[[], dict[str, Any]],
) -> dict[str, Any]:
    """Run ``extract()`` into ``tmp``, then publish ``tmp`` as ``folder`` with its marker.

    An interruption keeps a resumable ``tmp`` (that is what resuming starts from); a private
    one, or one whose video turned out unusable, is removed.
    """
    try:
        done: dict[str, Any] = extract()
        (tmp / JOURNAL).unlink(missing_ok=True)
        (tmp / DONE).write_text(json.dumps(done, indent=1))
        if folder.exists():  # stale or incomplete (a complete one was reused above)
            if load_done(folder) is None:
                shutil.rmtree(folder, ignore_errors=True)
        try:
            os.rename(tmp, folder)
        except OSError:  # another process finished the same extraction first
            shutil.rmtree(tmp, ignore_errors=True)
            other = load_done(folder)
            if other is None:
                raise
            done = other
    except InputError:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    except BaseException:
        if not resumable:
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    return done
