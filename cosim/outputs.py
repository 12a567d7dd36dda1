"""A run's output folder that never lies: refused when it holds something unless forced, marked
while the run is in progress, summary written last and atomically.

* :func:`prepare_out_dir` (before anything runs): a folder that exists and is not empty is
  refused (:class:`OutputDirError`) unless ``force``; with ``force`` the run's own known outputs
  (:data:`KNOWN_OUTPUTS`) are removed first, so no file of an earlier run can sit next to this
  run's. Then the in-progress marker :data:`IN_PROGRESS` is written (pid, start time, scenario).
* :func:`write_atomic` writes a file through a temp file in the same folder and ``os.replace``:
  a reader sees the old file or the new one, never half of one. ``summary.json`` is written this
  way, last; :func:`finish_out_dir` then removes the marker. A run killed before the end leaves
  the marker and no summary.json: nothing claims the run finished.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Union

#: Present while a run is writing into the folder; removed after summary.json is in place.
IN_PROGRESS = "run.in_progress"
#: Every file a run writes (and removes with ``--force``); nothing else in the folder is touched.
KNOWN_OUTPUTS = ("summary.json", "timeseries.csv", "timing.csv", "telemetry.tlog", "controller.log",
                 "controller_params.json", "fmu.log", "error.txt", "tracking_errors.png", "inputs.png",
                 "theta_hat.png", "signing.key", IN_PROGRESS)
_TMP_SUFFIX = ".tmp"


class OutputDirError(ValueError):
    """The output folder cannot be used (not empty without --force, not a folder); says why."""


def prepare_out_dir(out: Union[str, Path], force: bool, scenario: str = "") -> Path:
    """Make ``out`` ready for a new run (see the module docstring); returns it."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputDirError(f"--out {out}: exists and is not a folder")
    if out.exists():
        entries = sorted(p.name for p in out.iterdir())
        if entries and not force:
            shown = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
            raise OutputDirError(f"--out {out} is not empty ({len(entries)} entries: {shown}); pass --force to "
                                 f"replace a previous run's outputs there, or choose another folder")
        for name in KNOWN_OUTPUTS:
            for p in (out / name, out / (name + _TMP_SUFFIX)):
                if p.is_file() or p.is_symlink():
                    p.unlink()
    out.mkdir(parents=True, exist_ok=True)
    marker = {"pid": os.getpid(), "started_unix_s": time.time(), "scenario": scenario}
    write_atomic(out / IN_PROGRESS, json.dumps(marker) + "\n")
    return out


def write_atomic(path: Union[str, Path], text: str) -> Path:
    """Write ``text`` to ``path`` through ``path.tmp`` + fsync + ``os.replace``."""
    path = Path(path)
    tmp = path.with_name(path.name + _TMP_SUFFIX)
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def finish_out_dir(out: Union[str, Path]) -> None:
    """The run is complete (summary.json in place): remove the in-progress marker."""
    (Path(out) / IN_PROGRESS).unlink(missing_ok=True)


__all__ = ["IN_PROGRESS", "KNOWN_OUTPUTS", "OutputDirError", "finish_out_dir", "prepare_out_dir", "write_atomic"]
