"""The on-disk cache: keys, hits and misses, corrupt entries, no cache at all."""

from __future__ import annotations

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
