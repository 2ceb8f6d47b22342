"""The prototype disk cache: same arrays from the cache as computed, rebuilt when broken or keyed anew."""

from __future__ import annotations

import numpy as np
import pytest

from anatoface.prototype import _cache


@pytest.fixture
def cache_in(tmp_path, monkeypatch):
    monkeypatch.setattr(_cache, "cache_dir", lambda: tmp_path / "prototype")
    return tmp_path / "prototype"


def _counting(calls):
    def build():
        calls.append(1)
        return {"a": np.arange(6, dtype=np.int64).reshape(2, 3), "m": np.array([True, False]), "e": np.zeros((0, 2))}
    return build


def test_second_call_reads_the_cache(cache_in):
    calls: list[int] = []
    first = _cache.cached_arrays("t", [b"k"], _counting(calls))
    again = _cache.cached_arrays("t", [b"k"], _counting(calls))
    assert len(calls) == 1 and len(list(cache_in.glob("t-*.npz"))) == 1
    for k, v in first.items():
        assert again[k].dtype == v.dtype and again[k].shape == v.shape and np.array_equal(again[k], v)


def test_another_key_computes_again(cache_in):
    calls: list[int] = []
    _cache.cached_arrays("t", [b"k", _cache.array_bytes(np.zeros(3))], _counting(calls))
    _cache.cached_arrays("t", [b"k", _cache.array_bytes(np.zeros(3, dtype=np.float32))], _counting(calls))
    _cache.cached_arrays("t", [b"k", b""], _counting(calls))
    assert len(calls) == 3 and len(list(cache_in.glob("t-*.npz"))) == 3


def test_broken_entry_is_rebuilt(cache_in, caplog):
    calls: list[int] = []
    _cache.cached_arrays("t", [b"k"], _counting(calls))
    (path,) = cache_in.glob("t-*.npz")
    path.write_bytes(b"not an npz")
    out = _cache.cached_arrays("t", [b"k"], _counting(calls))
    assert len(calls) == 2 and np.array_equal(out["m"], [True, False])
    assert "unreadable prototype cache" in caplog.text
    assert np.array_equal(np.load(path)["a"], out["a"])  # and written again


def test_unwritable_cache_still_computes(tmp_path, monkeypatch, caplog):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setattr(_cache, "cache_dir", lambda: blocker / "prototype")  # a folder under a file
    calls: list[int] = []
    out = _cache.cached_arrays("t", [b"k"], _counting(calls))
    out2 = _cache.cached_arrays("t", [b"k"], _counting(calls))
    assert len(calls) == 2 and np.array_equal(out["a"], out2["a"])
    assert "could not write the prototype cache" in caplog.text


def test_code_bytes_reads_package_files():
    assert b"def cached_arrays" in _cache.code_bytes("anatoface.prototype", "_cache.py")
