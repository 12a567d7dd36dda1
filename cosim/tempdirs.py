"""Temp folders of a run (the extracted plant FMU) that do not outlive it.

A folder is made as ``<tempdir>/mrs-<kind>-<pid>-<random>`` (mode 0700, :func:`make_tempdir`).
The run removes it when it ends, SIGTERM included (``mrs run`` turns SIGTERM into a clean stop);
a run killed with SIGKILL cannot, so :func:`sweep_stale` -- called when the next run starts --
removes every such folder of ours whose pid is no longer alive.
"""
from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Optional

_NAME = re.compile(r"^mrs-(?P<kind>[a-z]+)-(?P<pid>\d+)-")


def make_tempdir(kind: str) -> Path:
    """A fresh private folder ``mrs-<kind>-<our pid>-XXXX`` in the system temp folder."""
    return Path(tempfile.mkdtemp(prefix=f"mrs-{kind}-{os.getpid()}-"))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_stale(kind: str, root: Optional[Path] = None) -> list[Path]:
    """Remove ``mrs-<kind>-<pid>-*`` folders in ``root`` (default: the temp folder) that we own and
    whose process is gone; returns what was removed. Never raises."""
    root = Path(root or tempfile.gettempdir())
    removed = []
    try:
        entries = list(root.iterdir())
    except OSError:
        return removed
    uid = os.getuid()
    for p in entries:
        m = _NAME.match(p.name)
        if not m or m.group("kind") != kind:
            continue
        try:
            st = p.lstat()
            if st.st_uid != uid or not p.is_dir() or p.is_symlink() or _alive(int(m.group("pid"))):
                continue
            shutil.rmtree(p)
            removed.append(p)
        except OSError:
            continue
    return removed


__all__ = ["make_tempdir", "sweep_stale"]
