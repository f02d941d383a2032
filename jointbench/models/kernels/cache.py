"""numba's on-disk cache kept consistent with the sources the kernels are compiled from.

numba keys a cached kernel on its own file's contents only. A kernel inlines the scalar
functions of :mod:`.scalar` and calls kernels of other files, and it freezes the
skeleton's constants (:mod:`jointbench.models.skeleton`) into its code. So after a change
to one of those files (a ``git pull`` on an editable install, say) a kernel whose own
file did not change would load its old compiled code: the old arithmetic, silently. Here
a digest of every such source is kept beside each compiled file's cache entries; when
the sources differ from the digest, that file's entries are dropped (numba compiles them
again on first use) and the digest rewritten.

The cache directory is numba's own choice (``NUMBA_CACHE_DIR``, else the file's
``__pycache__``, else the user-wide cache), found through numba's cache locators; where
that fails (another numba's internals), the file's ``__pycache__`` is the one checked.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

#: The files every compiled kernel may depend on: this package and the skeleton's constants.
_PACKAGE = Path(__file__).resolve().parent
_SHARED_SOURCES = (*sorted(_PACKAGE.glob("*.py")), _PACKAGE.parent / "skeleton.py")


@functools.cache
def _digest(extra: tuple[Path, ...]) -> str:
    """SHA-256 of the shared sources and ``extra``, each by name and contents."""
    digest = hashlib.sha256()
    for path in sorted({*_SHARED_SOURCES, *extra}):
        digest.update(path.name.encode() + b"\0" + _file_digest(path) + b"\0")
    return digest.hexdigest()


@functools.cache
def _file_digest(path: Path) -> bytes:
    """SHA-256 of one file's contents (read once a process; empty if unreadable)."""
    try:
        return hashlib.sha256(path.read_bytes()).digest()
    except OSError:
        return b""


def _cache_dir(source: Path) -> Path:
    """The directory numba caches ``source``'s kernels in."""
    try:
        from numba.core import caching

        impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl
        for locator_class in impl._locator_classes:
            locator = locator_class.from_function(_cache_dir, str(source))
            if locator is not None:
                return Path(locator.get_cache_path())
    except Exception:  # noqa: BLE001 - numba's internals differ: fall back on the default
        pass
    return source.parent / "__pycache__"


def drop_stale(*sources: str | Path) -> None:
    """Drop the cached kernels of ``sources`` if the sources they compile from changed.

    Parameters
    ----------
    sources : paths
        Python files defining ``cache=True`` kernels (a module passes its ``__file__``).
        Their digest covers this package's files, the skeleton's and ``sources``.
    """
    files = tuple(Path(s).resolve() for s in sources)
    digest = _digest(files)
    folders: dict[Path, Path] = {}  # numba's cache directory depends on the folder alone
    for source in files:
        if source.parent not in folders:
            folders[source.parent] = _cache_dir(source)
        folder = folders[source.parent]
        stamp = folder / f"{source.stem}.jointbench-sources"
        try:
            if stamp.read_text() == digest:
                continue
        except OSError:
            pass
        try:  # unwritable or racing another process: numba's own stamps still apply
            for suffix in ("nbi", "nbc"):
                for entry in folder.glob(f"{source.stem}.*.{suffix}"):
                    entry.unlink(missing_ok=True)
            folder.mkdir(parents=True, exist_ok=True)
            stamp.write_text(digest)
        except OSError:
            pass


def drop_stale_package() -> None:
    """:func:`drop_stale` for every file of this package."""
    drop_stale(*(p for p in _SHARED_SOURCES if p.parent == _PACKAGE))
