"""numba's cache dropped when a kernel's sources change (:mod:`jointbench.models.kernels.cache`).

numba checks a cached kernel against its own file only; a kernel inlines the scalar
math of other files, so their changes must drop it too. Here on a scratch module: the
first check writes the digest and drops what no digest vouches for, an unchanged source
keeps the entries, a changed one (the module's or a shared source's) drops them, and
another module's entries are never touched.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import jointbench.models.kernels  # noqa: F401 - runs the package's own check
from jointbench.models.kernels import cache


def _forget() -> None:
    """Read the sources again (the digests are kept for the process)."""
    cache._digest.cache_clear()
    cache._file_digest.cache_clear()


def _entries(folder: Path, stem: str) -> set[str]:
    return {p.name for p in folder.glob(f"{stem}.*.nb?")}


def _write_entries(folder: Path, stem: str) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name in (f"{stem}.kernel-12.py311.nbi", f"{stem}.kernel-12.py311.1.nbc"):
        (folder / name).write_bytes(b"compiled")


@pytest.fixture
def module(tmp_path: Path):
    source = tmp_path / "scratch_kernels.py"
    source.write_text("X = 1\n")
    _forget()
    yield source
    _forget()


def test_entries_without_a_digest_are_dropped_and_the_digest_written(module: Path) -> None:
    folder = cache._cache_dir(module)
    _write_entries(folder, module.stem)
    _write_entries(folder, "other_module")
    cache.drop_stale(module)
    assert _entries(folder, module.stem) == set()
    assert len(_entries(folder, "other_module")) == 2  # another module's: untouched
    stamp = folder / f"{module.stem}.jointbench-sources"
    assert stamp.read_text() == cache._digest((module.resolve(),))


def test_unchanged_sources_keep_the_entries(module: Path) -> None:
    cache.drop_stale(module)
    folder = cache._cache_dir(module)
    _write_entries(folder, module.stem)
    _forget()
    cache.drop_stale(module)
    assert len(_entries(folder, module.stem)) == 2


def test_a_changed_module_drops_its_entries(module: Path) -> None:
    cache.drop_stale(module)
    folder = cache._cache_dir(module)
    _write_entries(folder, module.stem)
    module.write_text("X = 2\n")
    _forget()
    cache.drop_stale(module)
    assert _entries(folder, module.stem) == set()


def test_a_changed_shared_source_drops_the_entries(
    module: Path, tmp_path: Path, monkeypatch
) -> None:
    shared = tmp_path / "shared_scalar.py"
    shared.write_text("Y = 1\n")
    monkeypatch.setattr(cache, "_SHARED_SOURCES", (*cache._SHARED_SOURCES, shared))
    cache.drop_stale(module)
    folder = cache._cache_dir(module)
    _write_entries(folder, module.stem)
    shared.write_text("Y = 2\n")  # the module itself unchanged: numba alone would keep them
    _forget()
    cache.drop_stale(module)
    assert _entries(folder, module.stem) == set()


def test_the_package_checked_its_own_kernels_on_import() -> None:
    _forget()
    kernels = [p for p in cache._SHARED_SOURCES if p.parent == cache._PACKAGE]
    digest = cache._digest(tuple(kernels))
    assert kernels and any(p.name == "scalar.py" for p in kernels)
    for source in kernels:
        stamp = cache._cache_dir(source) / f"{source.stem}.jointbench-sources"
        assert stamp.read_text() == digest
