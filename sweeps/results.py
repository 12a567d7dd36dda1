"""Aggregation: every run's status and metrics into results.csv (rewritten after every finished run)."""
from __future__ import annotations
import csv
import json
import math
import os
import sys
import traceback
from pathlib import Path
from typing import Any, Optional, Union

from .files import MANIFEST_FILE, RESULTS_FILE, RUNS_SUBDIR, STATUS_FILE, SUMMARY_SCALARS, _read_json
from .metrics import METRIC_KEYS
from .provenance import code_label


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return format(v, ".10g") if math.isfinite(v) else ""
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return str(v)


def _results_rows(manifest: dict, out_dir: Path, queued: frozenset = frozenset()) -> tuple[list, list]:
    """(columns, rows as dicts) of results.csv from the manifest and each run's status.json."""
    runs = manifest.get("runs", [])
    override_keys: list[str] = []
    varied = list(manifest.get("varied_keys", []))
    for k in varied:
        if k not in override_keys:
            override_keys.append(k)
    for r in runs:
        for k in r.get("overrides", {}):
            if k not in override_keys and k != "name":
                override_keys.append(k)
    rows = []
    for r in runs:
        st = _read_json(out_dir / RUNS_SUBDIR / r["name"] / STATUS_FILE) or {}
        if r.get("problems") and st.get("fingerprint") != r.get("fingerprint"):
            st = {}
        row: dict[str, Any] = {"run": r["name"], "index": r["index"], "label": r.get("label", "")}
        if r.get("problems"):
            row.update(status="invalid", exit_code="", reason=r["problems"])
        elif r["name"] in queued:
            st = {}
            row.update(status="queued", exit_code="", reason="queued or running in this sweep")
        elif not st:
            row.update(status="pending", exit_code="", reason="not run (yet)")
        elif st.get("fingerprint") != r.get("fingerprint"):
            row.update(status="stale", exit_code=st.get("exit_code"),
                       reason="outputs are of a different configuration (run the sweep again)")
        else:
            row.update(status=st.get("status"), exit_code=st.get("exit_code"), reason=st.get("reason", ""))
        for k in override_keys:
            row[k] = r.get("overrides", {}).get(k)
        summ = st.get("summary") or {}
        for k in SUMMARY_SCALARS:
            row[k] = summ.get(k)
        mets = st.get("metrics") or {}
        for k in METRIC_KEYS:
            row[k] = mets.get(k)
        code = st.get("code") or {}
        row["code"] = code_label(code.get("commit"), code.get("diff_sha1")) if code.get("commit") else None
        row["path"] = st.get("path", manifest.get("path"))
        row["run_wall_s"] = st.get("wall_s")
        row["resumed"] = bool(r.get("resumed"))
        row["fingerprint"] = r.get("fingerprint")
        row["run_dir"] = f"{RUNS_SUBDIR}/{r['name']}"
        rows.append(row)
    cols = ["run", "index", "label", "status", "exit_code", "reason", *override_keys, *SUMMARY_SCALARS,
            *METRIC_KEYS, "path", "code", "run_wall_s", "resumed", "fingerprint", "run_dir"]
    return cols, rows


def read_results(path: Union[str, Path]) -> list[dict]:
    """results.csv as a list of dicts (numbers parsed; empty cells None)."""
    out = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            out.append({k: _parse_cell(v) for k, v in row.items()})
    return out


def _parse_cell(v: Optional[str]) -> Any:
    if v is None or v == "":
        return None
    if v in ("true", "false"):
        return v == "true"
    try:
        if v.lstrip("-").isdigit():
            return int(v)
        return float(v)
    except ValueError:
        pass
    if v[:1] in "[{":
        try:
            return json.loads(v)
        except ValueError:
            return v
    return v


def aggregate(out_dir: Union[str, Path], *, report: bool = True, queued=()) -> Path:
    """Write ``DIR/results.csv`` (and ``DIR/report.md`` with plots) from the manifest and run statuses.

    ``queued``: names of runs submitted but not finished (shown as ``queued``)."""
    out_dir = Path(out_dir)
    manifest = _read_json(out_dir / MANIFEST_FILE)
    if manifest is None:
        raise FileNotFoundError(f"{out_dir / MANIFEST_FILE}: no sweep manifest (not a sweep output folder?)")
    cols, rows = _results_rows(manifest, out_dir, frozenset(queued))
    tmp = out_dir / f".{RESULTS_FILE}.tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in cols])
    os.replace(tmp, out_dir / RESULTS_FILE)
    if report:
        from sweeps.report import write_sweep_report

        try:
            write_sweep_report(out_dir)
        except Exception as exc:  # noqa: BLE001 - the CSV is the result; a report bug must not lose it
            (out_dir / "report_error.txt").write_text(traceback.format_exc())
            print(f"mrs sweep: warning: report.md failed: {type(exc).__name__}: {exc}", file=sys.stderr)
    return out_dir / RESULTS_FILE
