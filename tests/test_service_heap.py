"""Heap trimming (``service/heap.py``): freed C-heap memory goes back to the OS."""

from __future__ import annotations

import resource
from pathlib import Path

import pytest

from inswind.service.config import ConfigError, load_config
from inswind.service.heap import heap_trimmer


def _rss_mib() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * resource.getpagesize() / 2**20


def test_trim_returns_freed_fragmented_memory() -> None:
    trim = heap_trimmer()
    if trim is None:
        pytest.skip("no glibc malloc_trim on this platform")
    trim()
    # 2 kB buffers come from malloc (not pymalloc); keeping every 64th pins the heap top
    # so plain free() cannot shrink it: only malloc_trim can hand the holes back.
    blocks = [bytearray(2048) for _ in range(100_000)]  # ~200 MiB
    for b in blocks:
        b[0] = 1  # touch: resident
    kept = blocks[::64]
    del blocks
    before = _rss_mib()
    assert trim() is True
    after = _rss_mib()
    assert before - after > 100.0, (before, after)
    assert len(kept) == 1563


def test_heap_trim_interval_validated(tmp_path: Path) -> None:
    f = tmp_path / "s.toml"
    f.write_text("[service]\nheap_trim_interval_s = 0\n")
    assert load_config(f, env={}).service.heap_trim_interval_s == 0.0
    f.write_text("[service]\nheap_trim_interval_s = -1\n")
    with pytest.raises(ConfigError):
        load_config(f, env={})
