"""Where a sweep's numbers come from: the code (commit, and a hash of any uncommitted change) and the package versions.

A tree is *dirty* when ``git status --porcelain`` lists anything: a tracked file that differs from
HEAD or an untracked file that is not ignored (``runs/`` is ignored). The *diff hash* is the sha1 of
``git diff HEAD`` followed by the path and bytes of every untracked file, first 12 hex digits: two
runs with the same commit and diff hash ran the same code.
"""
from __future__ import annotations
import hashlib
import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Optional

#: Packages whose versions a sweep records (the numerical stack, the simulation and the cluster).
VERSIONED_PACKAGES = ("numpy", "scipy", "fmpy", "pythonfmu", "pymavlink", "pydantic", "dask", "distributed",
                      "matplotlib")


def _git(cwd: Path, *a: str) -> str:
    try:
        return subprocess.run(["git", *a], cwd=cwd, capture_output=True, text=True, timeout=20).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def git_info(cwd: Path) -> dict:
    """``{commit, dirty_files, diff_sha1}`` of the work tree at ``cwd``; diff_sha1 is None for a clean tree."""
    head = _git(cwd, "rev-parse", "HEAD")
    dirty = [ln[3:] for ln in _git(cwd, "status", "--porcelain").splitlines() if ln.strip()]
    return {"commit": head, "dirty_files": dirty, "diff_sha1": diff_sha1(cwd) if dirty else None}


def diff_sha1(cwd: Path) -> str:
    """sha1 (12 hex digits) of ``git diff HEAD`` and of the untracked, not ignored files (path and bytes)."""
    h = hashlib.sha1(_git(cwd, "diff", "HEAD").encode())
    for rel in sorted(_git(cwd, "ls-files", "--others", "--exclude-standard").splitlines()):
        h.update(rel.encode() + b"\0")
        try:
            h.update((Path(cwd) / rel).read_bytes())
        except OSError:
            pass
    return h.hexdigest()[:12]


def code_label(commit: Optional[str], diff: Optional[str]) -> str:
    """``COMMIT12`` for a clean tree, ``COMMIT12+DIRTY-DIFFSHA1`` for a run made with uncommitted changes."""
    c = (commit or "?")[:12]
    return f"{c}+DIRTY-{diff}" if diff else c


def versions() -> dict:
    """Python and the versions of :data:`VERSIONED_PACKAGES` (None when not installed)."""
    out = {"python": platform.python_version()}
    for p in VERSIONED_PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = None
    return out
