"""The on-disk cache: keys, hits and misses, corrupt entries, no cache at all."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from conmax3d.cache import Cache, cached, default_cache_dir, key_digest


def test_key_digest_ignores_dict_order_and_tells_keys_apart():
    assert key_digest({"a": 1, "b": [1, 2]}) == key_digest({"b": [1, 2], "a": 1})
    assert key_digest({"a": 1}) != key_digest({"a": 2})
    assert len(key_digest("x")) == 32


def test_get_or_compute_counts_and_reuses(tmp_path):
    cache = Cache(tmp_path / "c")
    calls = []

    def compute():
        calls.append(1)
        return {"x": np.arange(3)}

    first = cache.get_or_compute("ns", {"k": 1}, compute)
    again = cache.get_or_compute("ns", {"k": 1}, compute)
    np.testing.assert_array_equal(first["x"], again["x"])
    assert len(calls) == 1 and (cache.hits, cache.misses) == (1, 1)
    assert cache.path("ns", {"k": 1}).is_file()


def test_a_corrupt_entry_is_removed_and_recomputed(tmp_path):
    cache = Cache(tmp_path)
    cache.store("ns", "key", {"x": np.ones(2)})
    cache.path("ns", "key").write_bytes(b"not a zip")
    assert cache.load("ns", "key") is None and not cache.path("ns", "key").exists()
    out = cached(cache, "ns", "key", lambda: {"x": np.zeros(2)})
    np.testing.assert_array_equal(out["x"], np.zeros(2))


def test_without_a_cache_it_computes(monkeypatch, tmp_path):
    assert cached(None, "ns", 1, lambda: {"y": np.ones(1)})["y"][0] == 1
    monkeypatch.setenv("CONMAX3D_CACHE", str(tmp_path / "env"))
    assert default_cache_dir() == tmp_path / "env"
    monkeypatch.delenv("CONMAX3D_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "xdg" / "conmax3d"


_KILLED_MID_WRITE = """
import os, signal, sys
from pathlib import Path

import numpy as np
from conmax3d import cache as c

def dying_savez(f, **arrays):
    f.write(b"PK partial entry")
    f.flush()
    os.kill(os.getpid(), signal.SIGKILL)

c.np.savez = dying_savez
c.Cache(sys.argv[1]).store("ns", "key", {"x": np.ones(3)})
"""

_LIVE_WRITER = """
import sys, tempfile, time
from conmax3d import cache as c
fd, tmp = tempfile.mkstemp(dir=sys.argv[1], prefix=c._tmp_prefix(), suffix=".tmp")
print(tmp, flush=True)
time.sleep(60)
"""


def test_a_writer_killed_mid_write_leaves_a_temporary_the_next_write_removes(tmp_path):
    import signal
    import subprocess
    import sys

    root = tmp_path / "c"
    child = subprocess.run([sys.executable, "-c", _KILLED_MID_WRITE, str(root)], check=False)
    assert child.returncode == -signal.SIGKILL
    left = list((root / "ns").glob("*.tmp"))
    assert len(left) == 1 and not Cache(root).path("ns", "key").exists()
    # A live writer's temporary, in the same folder, must survive the cleaning.
    live = subprocess.Popen(
        [sys.executable, "-c", _LIVE_WRITER, str(root / "ns")], stdout=subprocess.PIPE, text=True
    )
    try:
        assert live.stdout is not None
        live_tmp = Path(live.stdout.readline().strip())
        cache = Cache(root)
        cache.store("ns", "other", {"y": np.zeros(2)})
        assert not left[0].exists()
        assert live_tmp.exists()
        assert cache.load("ns", "other") is not None
    finally:
        live.kill()
        live.wait()


def test_stale_temporaries_by_age_and_by_process(tmp_path):
    import os
    import time

    from conmax3d.cache import STALE_TMP_S, _tmp_prefix, remove_stale_temporaries

    mine = tmp_path / f"{_tmp_prefix()}abc.tmp"  # this (live) process: kept while fresh
    elsewhere = tmp_path / ".otherhost.123.abc.tmp"  # another host: judged by age only
    dead = tmp_path / f".{_tmp_prefix().split('.')[1]}.999999999.abc.tmp"  # no such pid
    entry = tmp_path / "entry.npz"  # not a temporary: never touched
    for f in (mine, elsewhere, dead, entry):
        f.write_bytes(b"x")
    assert remove_stale_temporaries(tmp_path) == [dead]
    assert mine.exists() and elsewhere.exists()
    later = time.time() + STALE_TMP_S + 10
    assert sorted(remove_stale_temporaries(tmp_path, now=later)) == sorted([mine, elsewhere])
    assert entry.exists()
    os.utime(entry, (0, 0))  # an old entry is still an entry
    assert remove_stale_temporaries(tmp_path) == [] and entry.exists()


def test_a_failed_write_leaves_no_temporary(monkeypatch, tmp_path):
    from conmax3d import cache as c

    def full_disk(f, **arrays):
        f.write(b"half")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(c.np, "savez", full_disk)
    Cache(tmp_path).store("ns", "key", {"x": np.ones(2)})
    assert list((tmp_path / "ns").iterdir()) == []
