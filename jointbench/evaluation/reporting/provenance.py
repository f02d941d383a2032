"""Provenance of a study's results: package versions, the git commit, the machine."""

from __future__ import annotations

import datetime
import importlib.metadata
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

#: Distributions whose versions decide the numbers.
PACKAGES = ("jointbench", "numpy", "scipy", "filterpy", "pin", "numba", "matplotlib", "dask")
_REPO = Path(__file__).resolve().parents[3]


def package_versions() -> dict[str, str]:
    """Installed version of each of :data:`PACKAGES` (``"not installed"`` if absent)."""
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def git_commit(repo: Path = _REPO) -> dict[str, Any]:
    """The commit of the source tree jointbench runs from, and whether it has local changes.

    Read-only ``git rev-parse`` and ``git status``; ``{"commit": "unknown"}`` outside a
    git checkout or without git.
    """

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(repo), *args],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()

    try:
        commit = git("rev-parse", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return {"commit": "unknown", "dirty": None}
    return {"commit": commit, "dirty": dirty}


def collect(config_path: str, seeds: tuple[int, ...], argv: list[str] | None = None) -> dict:
    """Everything the report's provenance section prints, as JSON-ready data."""
    return {
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "config_file": config_path,
        "command": " ".join(argv if argv is not None else sys.argv),
        "seeds": list(seeds),
        "versions": package_versions(),
        "git": git_commit(),
        "machine": {"platform": platform.platform(), "processor": platform.machine()},
    }
