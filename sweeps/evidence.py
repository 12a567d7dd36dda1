"""The committed evidence of the reproduction: each sweep's compact results under ``docs/reproduction/data/``.

    docs/reproduction/data/reproduce.json      how the sweeps were made (make reproduce: options, code, wall time)
    docs/reproduction/data/FOLDER/manifest.json  the sweep: commit (+ diff hash if the tree was dirty), package
                                                  versions, options, and per run its overrides, seed,
                                                  fingerprint and resolved scenario
    docs/reproduction/data/FOLDER/results.csv   per-run status, reason and metrics (the sweep's results.csv)
    docs/reproduction/data/FOLDER/traces/RUN.csv.gz  the signals the figures draw, down-sampled by a fixed
                                                  stride to at most TRACE_POINTS samples (gzip, no time stamp)

Every number of docs/REPRODUCTION.md comes from these files (the metrics of results.csv are computed
from the full-rate timeseries in the worker; the traces only feed the figures), so
``mrs report reproduction --from-data`` rebuilds the report and its figures without the run folders.
"""
from __future__ import annotations
import gzip
import io
import json
import os
import shutil
from pathlib import Path
from typing import Optional, Union

import numpy as np

from .format import ROOT
from .metrics import THETA_NAMES, read_timeseries

DATA_DIR = ROOT / "docs" / "reproduction" / "data"
DATA_MANIFEST = "manifest.json"
REPRODUCE_FILE = "reproduce.json"
TRACES_SUBDIR = "traces"
TRACE_POINTS = 1500

#: Exported trace signals: group -> column names in the trace file.
TRACE_GROUPS = {
    "pos": ("e_paper_rho1_x", "e_paper_rho1_y", "e_paper_rho1_z"),
    "joint": ("e_paper_delta_1", "e_paper_delta_2", "e_paper_delta_3"),
    "att": ("e_track_att_x", "e_track_att_y", "e_track_att_z"),
    "theta": tuple(f"{n}_hat" for n in THETA_NAMES),
    "uf": ("u_f1", "u_f2", "u_f3", "u_f4"),
    "tau": ("u_tau1", "u_tau2", "u_tau3"),
}
#: What the error signals of a trace measure (stated in each trace file and under the figures).
ERROR_REFERENCE = ("position and joint errors against the paper's reference r; attitude error the controller's "
                   "(against its attitude reference)")
#: Manifest keys that describe the machine, not the sweep (left out of the committed manifest).
_MACHINE_KEYS = ("cwd", "host")


def _rel(p: Optional[str]) -> Optional[str]:
    """A path relative to the repository when it lies inside it (committed files name no machine path)."""
    if not p:
        return p
    try:
        return os.path.relpath(Path(p).resolve(), ROOT) if Path(p).resolve().is_relative_to(ROOT) else Path(p).name
    except (OSError, ValueError):
        return Path(p).name


def read_run_trace(run_dir: Path, base: str, overrides: dict, n: int = TRACE_POINTS) -> Optional[dict]:
    """The trace signals of one run folder's timeseries.csv, down-sampled (:func:`decimate_index`):
    {"t", group: (m, k) array, "error_reference": text}; None without a readable timeseries.

    Position and joint errors are recomputed from the state against the paper's reference r
    (:func:`cosim.runner.reference_errors`, as the metrics and summary.json do), not taken from the
    e_* columns (the blended reference the controller tracks); the attitude error is the controller's."""
    from interfaces.controller_params import params_from_scenario
    from cosim.runner import reference_errors
    from interfaces import contract
    from scenarios.schema import load_scenario

    p = Path(run_dir) / "timeseries.csv"
    if not p.is_file():
        return None
    state = list(contract.STATE_NAMES)
    direct = {g: cs for g, cs in TRACE_GROUPS.items() if g not in ("pos", "joint")}
    try:
        ts = read_timeseries(p, ["t", *state, *(c for cs in direct.values() for c in cs)])
        params = params_from_scenario(load_scenario(base, overrides).controller)
    except Exception:  # noqa: BLE001 - a run without a usable trace has no figure line, the report goes on
        return None
    idx = decimate_index(len(ts["t"]), n)
    t = ts["t"][idx]
    pe, je = reference_errors(params, t, np.column_stack([ts[c][idx] for c in state]))
    out = {"t": t, "pos": pe, "joint": je, **{g: np.column_stack([ts[c][idx] for c in cs]) for g, cs in direct.items()}}
    out["error_reference"] = ERROR_REFERENCE
    return out


def decimate_index(m: int, n: int = TRACE_POINTS) -> np.ndarray:
    """Every k-th sample index (k = ceil(m / n)) and the last one: at most n + 1 of m samples."""
    k = max(1, -(-m // n))
    idx = np.arange(0, m, k)
    if m and idx[-1] != m - 1:
        idx = np.append(idx, m - 1)
    return idx


def write_trace(tr: dict, path: Path) -> None:
    """The down-sampled trace as gzip'd CSV (6 significant digits; gzip without a time stamp)."""
    names = ["t", *(c for cs in TRACE_GROUPS.values() for c in cs)]
    data = np.column_stack([tr["t"], *(tr[g] for g in TRACE_GROUPS)])
    buf = io.StringIO()
    buf.write(f"# error columns measured against {tr['error_reference']}\n")
    buf.write(",".join(names) + "\n")
    for row in data:
        buf.write(",".join(format(float(v), ".6g") for v in row) + "\n")
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0, filename="") as gz:
        gz.write(buf.getvalue().encode())


def read_trace(path: Path) -> Optional[dict]:
    """A trace written by :func:`write_trace`, in the form of :func:`read_run_trace`."""
    try:
        text = gzip.decompress(Path(path).read_bytes()).decode()
    except OSError:
        return None
    first, header, *lines = text.splitlines()
    names = header.split(",")
    data = np.array([[float(x) for x in ln.split(",")] for ln in lines]).reshape(-1, len(names))
    col = {n: data[:, i] for i, n in enumerate(names)}
    out = {"t": col["t"], **{g: np.column_stack([col[c] for c in cs]) for g, cs in TRACE_GROUPS.items()}}
    out["error_reference"] = first.split("measured against ", 1)[-1]
    return out


def _compact_manifest(d) -> dict:
    """The sweep's manifest without machine paths, plus each run's seed and resolved scenario."""
    from scenarios.schema import ScenarioError, load_scenario

    m = {k: v for k, v in d.manifest.items() if k not in _MACHINE_KEYS}
    m["source"], m["base"] = _rel(m.get("source")), _rel(m.get("base"))
    g = dict(m.get("git") or {})
    g["dirty_files"] = len(g.get("dirty_files") or []) if isinstance(g.get("dirty_files"), list) else g.get("dirty_files")
    m["git"] = g
    runs = []
    for r in m.get("runs", []):
        r = dict(r)
        try:
            scn = load_scenario(d.manifest["base"], r.get("overrides") or {})
            r["seed"], r["scenario"] = scn.seed, scn.model_dump(mode="json")
        except (ScenarioError, KeyError, OSError):
            r["seed"], r["scenario"] = None, None
        runs.append(r)
    m["runs"] = runs
    return m


def export_sweep(d, dest: Path, *, traces: bool = True) -> list:
    """Write one sweep's compact data into ``dest`` (replacing what was there); the files written."""
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    (dest / DATA_MANIFEST).write_text(json.dumps(_compact_manifest(d), indent=1, sort_keys=True) + "\n")
    written = [dest / DATA_MANIFEST]
    shutil.copyfile(d.path / "results.csv", dest / "results.csv")
    written.append(dest / "results.csv")
    if traces:
        for r in d.rows:
            tr = d.series(r)
            if tr is not None and len(tr["t"]):
                p = dest / TRACES_SUBDIR / f"{r['run']}.csv.gz"
                write_trace(tr, p)
                written.append(p)
    return written


def export_data(sweeps: dict, data_dir: Union[str, Path], *, reproduce: Optional[dict] = None) -> list:
    """Export every sweep of PAPER_SWEEPS found in ``sweeps`` (name -> SweepData) into ``data_dir``."""
    from .sweepdata import PAPER_SWEEPS

    data_dir = Path(data_dir)
    data_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for ps in PAPER_SWEEPS:
        if ps.name in sweeps:
            written += export_sweep(sweeps[ps.name], data_dir / ps.folder, traces=ps.traces)
    if reproduce is not None:
        (data_dir / REPRODUCE_FILE).write_text(json.dumps(reproduce, indent=1, sort_keys=True) + "\n")
        written.append(data_dir / REPRODUCE_FILE)
    return written
