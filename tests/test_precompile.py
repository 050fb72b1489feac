"""The launcher's look at numba's cache: every kernel module needs this Python's index, newer than its source."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

import app
from app.precompile import KERNEL_SOURCES, kernels_cached

TAG = f"py{sys.version_info.major}{sys.version_info.minor}"


def _index(cache: Path, relative: str, kernel: str = "f-10") -> Path:
    path = cache / Path(relative).parent / f"{Path(relative).stem}.{kernel}.{TAG}.nbi"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"")
    return path


def test_kernels_are_cached_only_when_every_module_has_a_fresh_index(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert not kernels_cached()  # an empty cache: a fresh checkout
    indices = [_index(tmp_path, relative) for relative in KERNEL_SOURCES[:-1]]
    assert not kernels_cached()  # one module has none
    indices.append(_index(tmp_path, KERNEL_SOURCES[-1]))
    assert kernels_cached()
    other = tmp_path / "control" / f"safety.f-10.py{sys.version_info.major}{sys.version_info.minor + 1}.nbi"
    other.write_bytes(b"")  # another Python's build does not count
    source = Path(app.__file__).resolve().parent / KERNEL_SOURCES[0]
    before = source.stat().st_mtime - 10.0
    os.utime(indices[0], (before, before))  # written before the source last changed: numba recompiles
    assert not kernels_cached()
