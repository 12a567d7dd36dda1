"""The files of a sweep folder (sweep.json, runs/NAME/status.json, results.csv) and how they are written: JSON atomically (temp file, then rename)."""
from __future__ import annotations
import datetime as _dt
import json
import math
import os
import uuid
from pathlib import Path
from typing import Any, Optional
import numpy as np


STATUS_FILE = "status.json"
MANIFEST_FILE = "sweep.json"
RESULTS_FILE = "results.csv"
RUNS_SUBDIR = "runs"
METRICS_VERSION = 1
RESULT_STATUSES = ("ok", "failed")  # statuses that carry a result (outputs written)


#: Scalars of summary.json copied into results.csv (cosim.runner.SUMMARY_KEYS minus the lists).
SUMMARY_SCALARS = ("rms_paper_position_error_m", "rms_paper_joint_error_rad", "rms_track_attitude_error_rad", "max_paper_joint_error_rad",
                   "max_rotor_thrust_N", "min_rotor_thrust_N", "max_joint_torque_Nm", "constraint_residual_max",
                   "deadline_misses", "lost_packets", "sim_s", "wall_s", "rtf", "s_W", "hg_max",
                   "steady_state_start_s", "rate_hz", "steps", "steps_planned")


def _json_default(v: Any) -> Any:
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating,)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, Path):
        return str(v)
    return str(v)


def _clean(v: Any) -> Any:
    """JSON-safe copy: non-finite floats -> None."""
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, np.integer):
        return int(v)
    return v


def _write_json_atomic(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:6]}.tmp")
    tmp.write_text(json.dumps(_clean(data), indent=1, default=_json_default) + "\n")
    os.replace(tmp, path)


def _now() -> str:
    return _dt.datetime.now().astimezone().isoformat(timespec="seconds")


def _read_json(path: Path) -> Optional[dict]:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
