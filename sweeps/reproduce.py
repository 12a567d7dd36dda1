"""``make reproduce`` (= ``mrs report reproduction --run``): every sweep of the report, its committed data, the report.

1. Refuses a dirty work tree (:mod:`sweeps.provenance`) unless ``allow_dirty``; then every run and
   the report carry ``COMMIT+DIRTY-DIFFSHA1``.
2. Runs, or resumes, every sweep of :data:`PAPER_SWEEPS` on Dask (one progress line per finished run)
   into ``runs/reproduce/CODE`` (CODE = commit, or commit+DIRTY-diff hash): a resumed run is always one
   of the same code.
3. Exports each sweep's compact results to ``docs/reproduction/data`` (:mod:`sweeps.evidence`).
4. Writes docs/REPRODUCTION.md and its figures from that data alone (as ``--from-data`` does).
"""
from __future__ import annotations
import datetime as _dt
import os
import time
from pathlib import Path
from typing import Callable, Optional

from .evidence import DATA_DIR, REPRODUCE_FILE, export_data
from .format import ROOT, _read_json
from .provenance import code_label, git_info, versions
from .sweepdata import PAPER_SWEEPS, QUICK_DURATIONS, find_sweeps

#: Durations of the full runs of the generated Monte Carlo sweeps (s); the sweep files carry their own.
MONTECARLO_DURATION_S = 20.0


class DirtyTree(Exception):
    """The work tree has uncommitted changes and ``--allow-dirty`` was not given."""


class UnknownSweep(ValueError):
    """``only`` names a sweep that is not in PAPER_SWEEPS."""


def check_tree(allow_dirty: bool) -> dict:
    """The tree's git info; raises DirtyTree for a dirty tree unless ``allow_dirty``."""
    g = git_info(ROOT)
    if g["dirty_files"] and not allow_dirty:
        files = ", ".join(g["dirty_files"][:5]) + (" ..." if len(g["dirty_files"]) > 5 else "")
        raise DirtyTree(f"the work tree has {len(g['dirty_files'])} uncommitted change(s) ({files}): commit them, "
                        "or pass --allow-dirty (make reproduce REPRODUCE=--allow-dirty) to stamp the runs and the report "
                        "DIRTY with the diff's hash")
    return g


def _sweep_file(ps, runs_root: Path, quick: bool, seeds: int) -> tuple[Path, Optional[float]]:
    """(sweep file, --duration) of one PaperSweep; a generated Monte Carlo file is written into runs_root."""
    from sweeps.montecarlo import montecarlo_sweep_text

    if ps.file is not None:
        return ROOT / ps.file, (QUICK_DURATIONS.get(ps.name, QUICK_DURATIONS["default"]) if quick else None)
    path = runs_root / f"{ps.name}.yaml"
    base = os.path.relpath(ROOT / "scenarios" / "paper_disturbed.yaml", runs_root.resolve())
    dur = QUICK_DURATIONS["montecarlo"] if quick else MONTECARLO_DURATION_S
    path.write_text(montecarlo_sweep_text(seeds, base=base, duration_s=dur, name=ps.name, laws=ps.laws))
    return path, None


def _file_duration(path: Path) -> Optional[float]:
    """The duration (s) of the first run of a sweep file, as the file sets it (no --duration)."""
    from scenarios.schema import ScenarioError
    from sweeps.plan import plan_sweep

    from scenarios.schema import load_scenario

    try:
        plan = plan_sweep(path, ROOT / "runs")
        return load_scenario(plan.base, plan.runs[0].overrides).duration_s
    except (ScenarioError, IndexError, OSError):
        return None


def run_paper_sweeps(runs_root: Path, *, in_process: bool, workers: Optional[int], quick: bool,
                     seeds: int = 20, log: Callable[[str], None] = print, durations: Optional[dict] = None,
                     only: Optional[list] = None) -> dict:
    """Run (or resume) every sweep of PAPER_SWEEPS (or the names in ``only``) into ``runs_root/FOLDER``;
    name -> exit code. ``durations`` (if given) receives name -> {"run": s, "full": s} (the run's duration
    and the file's)."""
    durations = {} if durations is None else durations
    from sweeps.sweep import run_sweep

    codes = {}
    runs_root.mkdir(parents=True, exist_ok=True)
    for ps in PAPER_SWEEPS:
        if only is not None and ps.name not in only:
            continue
        path, duration = _sweep_file(ps, runs_root, quick, seeds)
        full = MONTECARLO_DURATION_S if ps.file is None else _file_duration(path)
        durations[ps.name] = {"run": duration or _file_duration(path), "full": full}
        log(f"== {ps.name}: {os.path.relpath(path, ROOT)} -> {runs_root / ps.folder}")
        out = run_sweep(path, runs_root / ps.folder, workers=workers, in_process=in_process, resume=True,
                        duration_s=duration, overrides=ps.overrides, log=log, name=ps.name,
                        command=["make", "reproduce"])
        codes[ps.name] = out.exit_code
        log(f"== {ps.name}: " + ", ".join(f"{v} {k}" for k, v in sorted(out.counts.items())))
    return codes


def reproduce(*, runs_root: Optional[Path] = None, data_dir: Path = DATA_DIR, out: Path = ROOT / "docs" / "REPRODUCTION.md",
              figures: Path = ROOT / "docs" / "reproduction", in_process: bool = False, workers: Optional[int] = None,
              quick: bool = False, seeds: int = 20, allow_dirty: bool = False,
              log: Callable[[str], None] = print, only: Optional[list] = None) -> dict:
    """Steps 1-4 of the module docstring; returns sweep name -> exit code. Raises DirtyTree.

    ``only`` (sweep names of PAPER_SWEEPS): run and export just those, keep the other sweeps' committed
    data, and record the run in reproduce.json under ``additions`` (its own code, command and wall time),
    so a report from data of several code versions says so (:func:`add_to_meta`)."""
    from .reproduction import write_reproduction

    g = check_tree(allow_dirty)
    code = code_label(g["commit"], g["diff_sha1"])
    runs_root = Path(runs_root) if runs_root else ROOT / "runs" / "reproduce" / code
    t0, started = time.monotonic(), _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    durations: dict = {}
    unknown = sorted(set(only or ()) - {ps.name for ps in PAPER_SWEEPS})
    if unknown:
        raise UnknownSweep(f"--sweeps: not a sweep of PAPER_SWEEPS (sweeps/sweepdata.py): {', '.join(unknown)}")
    codes = run_paper_sweeps(runs_root, in_process=in_process, workers=workers, quick=quick, seeds=seeds, log=log,
                             durations=durations, only=only)
    wall = time.monotonic() - t0
    opts = " ".join(o for o, on in (("--quick", quick), ("--in-process", in_process),
                                     (f"--workers {workers}", workers), (f"--seeds {seeds}", seeds != 20),
                                     ("--allow-dirty", bool(g["dirty_files"])),
                                     (f"--sweeps {' '.join(only or ())}", only)) if on)
    meta = {"command": "make reproduce" + (f" REPRODUCE='{opts}'" if opts else ""), "code": code, "quick": quick, "durations_s": durations, "in_process": in_process, "seeds": seeds, "workers": workers, "cpu_count": os.cpu_count(),
            "started": started, "sweeps_wall_s": round(wall, 1),
            "runs_resumed": sum(d.manifest.get("runs") and sum(1 for r in d.rows if r.get("resumed")) or 0
                                for d in find_sweeps(runs_root).values()), "exit_codes": codes, "versions": versions()}
    if only:
        meta = add_to_meta(_read_json(Path(data_dir) / REPRODUCE_FILE) or {}, meta)
    export_data(find_sweeps(runs_root), data_dir, reproduce=meta)
    log(f"make reproduce: exported the data of {len(codes)} sweep(s) to {os.path.relpath(data_dir, ROOT)}")
    write_reproduction(data_dir, out, figures=figures)
    log(f"make reproduce: wrote {os.path.relpath(out, ROOT)}; the sweeps took {wall:.0f} s wall "
        f"({os.cpu_count()} cores)")
    return codes


def add_to_meta(meta: dict, added: dict) -> dict:
    """reproduce.json after a run of some sweeps only (``added``: that run's record): the earlier record
    stays as it was, the run is appended to ``additions`` (an earlier addition loses the sweeps it redid)
    and its sweeps' durations join ``durations_s``."""
    out = dict(meta)
    out["durations_s"] = {**(meta.get("durations_s") or {}), **(added.get("durations_s") or {})}
    keep = ("command", "code", "started", "sweeps_wall_s", "exit_codes", "in_process", "quick", "cpu_count",
            "workers", "versions", "runs_resumed")
    new = set(added.get("exit_codes") or {})
    earlier = []
    for a in meta.get("additions") or []:  # an earlier addition keeps only the sweeps this run did not redo
        a = dict(a, exit_codes={k: v for k, v in (a.get("exit_codes") or {}).items() if k not in new})
        if a["exit_codes"]:
            earlier.append(a)
    out["additions"] = [*earlier, {k: added.get(k) for k in keep}]
    return out
