"""``mrs sweep SWEEP.yaml --out DIR``: scenario sweeps on Dask distributed.

A sweep (``scenarios/sweep_*.yaml``, :mod:`sweeps.schema`) is a base scenario and the
overrides of each run. A plain scenario file is accepted too (a sweep of one run). Each run is
one task on a Dask cluster:

* a ``LocalCluster`` of ``--workers N`` worker processes (one thread each) by default, or an
  existing cluster with ``--scheduler tcp://HOST:PORT`` (its workers must see the same
  filesystem and have this project installed);
* HIL (default): the task starts ``python -m mrs.cli run BASE --out RUN_DIR --set ...`` as
  a child process of the worker, so every run has its own process, its own plant FMU instance
  and its own controller service on its own loopback port (the orchestrator binds port 0);
* ``--in-process``: the task calls :func:`cosim.runner.run_scenario` with
  ``in_process=True`` inside the worker process (no FMU, no socket; faster).

Layout of ``DIR``::

    sweep.json            manifest: the sweep, every run's overrides and fingerprint, options, git
    SWEEP.yaml BASE.yaml  copies of the files the sweep was started from
    runs/NAME/            one run: summary.json, timeseries.csv, plots (cosim.runner) and
                          status.json (status, exit code, reason, metrics; written last)
    results.csv           one row per run: status, reason, the overrides, summary + derived metrics
    report.md, *.png      tables and plots (sweeps.report.write_sweep_report)

Failures never sink the sweep. A run is ``ok`` (exit 0), ``failed`` (the run finished early with
its outputs written: plant diverged, controller lost), ``error`` (no result: an exception, a
timeout, a dead worker, the FMU missing) or ``invalid`` (its scenario does not validate; nothing
is run). Every status carries its reason; ``results.csv`` is rewritten after every finished run and
``report.md`` at the end (also after an interrupt), so an interrupted sweep keeps what it has.

``--resume`` skips a run whose ``status.json`` says ``ok`` or ``failed`` (a result), whose
``summary.json`` exists and whose fingerprint (a hash of the fully resolved scenario and the
path, HIL or in-process) equals the planned one; ``--rerun-failed`` re-runs ``failed`` ones too.
``error`` and ``invalid`` runs are always retried.

Exit status: 0 every run ok, 1 some run did not succeed (the others are complete), 2 bad input
(the sweep or its base scenario is invalid: nothing is run), 130 interrupted.

Python API::

    outcome = run_sweep("scenarios/sweep_cw.yaml", "runs/cw", workers=2, in_process=True)
    outcome.exit_code, outcome.counts, outcome.results_csv
"""
from __future__ import annotations
import math
import os
import platform
import shutil
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional, Union

from .files import MANIFEST_FILE, RESULT_STATUSES, RUNS_SUBDIR, STATUS_FILE, _now, _read_json, _write_json_atomic
from .plan import PlannedRun, plan_sweep
from .provenance import git_info as _git_info, versions as _versions
from .execute import ClusterError, _status_skeleton, execute_run
from .results import aggregate


@dataclass
class SweepOutcome:
    exit_code: int
    out_dir: Path
    counts: dict
    statuses: dict          # run name -> status dict
    results_csv: Optional[Path] = None
    report_md: Optional[Path] = None
    elapsed_s: float = 0.0
    runs_elapsed_s: float = 0.0   # first submission to last result (no cluster start-up, no aggregation)
    startup_s: float = 0.0        # cluster start-up


def _resumable(pr: PlannedRun, rerun_failed: bool) -> Optional[dict]:
    st = _read_json(pr.run_dir / STATUS_FILE)
    if not st or st.get("fingerprint") != pr.fingerprint:
        return None
    ok = ("ok",) if rerun_failed else RESULT_STATUSES
    if st.get("status") not in ok or not (pr.run_dir / "summary.json").is_file():
        return None
    return st


def default_workers(in_process: bool) -> int:
    """Cores for in-process runs; half the cores for HIL (plant and controller are two processes)."""
    n = os.cpu_count() or 1
    return max(1, n if in_process else n // 2)


#: Where a LocalCluster's dashboard listens unless ``--dashboard`` says otherwise: loopback only
#: (the dashboard shows every task and lets its viewer inspect the workers).
DEFAULT_DASHBOARD = "127.0.0.1:0"


def _open_client(workers: int, scheduler: Optional[str], dashboard: Optional[str] = None):
    import logging

    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout="30s"), None
    # a run that kills its worker (a crash in compiled code) fails at once instead of killing 3 more;
    # no statistical profiler in the workers: its thread takes the GIL every 10 ms to sample the
    # stacks, beside a run's 5 ms lockstep loop in a warm or in-process worker
    with dask.config.set({"distributed.scheduler.allowed-failures": 0, "distributed.worker.profile.enabled": False}):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=dashboard or DEFAULT_DASHBOARD,
                               silence_logs=logging.ERROR, memory_limit=0)
        return Client(cluster), cluster


def run_sweep(path: Union[str, Path], out_dir: Union[str, Path], *, workers: Optional[int] = None,
              scheduler: Optional[str] = None, in_process: bool = False, resume: bool = False,
              rerun_failed: bool = False, duration_s: Optional[float] = None, overrides: Optional[dict] = None,
              timeout_s: Optional[float] = None, only: Optional[list] = None, report: bool = True,
              log: Optional[Callable[[str], None]] = None, command: Optional[list] = None,
              dashboard: Optional[str] = None, name: Optional[str] = None, warm: bool = False) -> SweepOutcome:
    """Plan, run (Dask) and aggregate a sweep; see the module docstring.

    Raises ScenarioError for an invalid sweep or base scenario (nothing is run).
    ``only``: run names to (re-)run; the other runs are left as they are. ``name``: the sweep's name in
    the manifest instead of the file's (a variant of a sweep file, e.g. with ``overrides``). ``warm``:
    HIL runs in the worker process itself (sweeps.warm: start-up paid once per worker), not as
    ``mrs run`` children.
    """
    log = log or (lambda s: None)
    t_start = time.monotonic()
    out_dir = Path(out_dir).resolve()
    plan = plan_sweep(path, out_dir, in_process=in_process, duration_s=duration_s, overrides=overrides)
    _prepare_out_dir(plan, out_dir)
    workers = workers or default_workers(in_process)
    options = {"workers": workers, "scheduler": scheduler, "in_process": in_process, "resume": resume,
               "rerun_failed": rerun_failed, "duration_s": duration_s, "overrides": overrides or {},
               "timeout_s": timeout_s, "only": only, "warm": warm}
    git_info = _git_info(Path.cwd())
    manifest = _manifest(plan, name, options, command, git_info)
    statuses, todo = _select_runs(plan, manifest, only, resume, rerun_failed, log)
    for note in sorted({nt for pr in plan.runs for nt in pr.notes}):
        log(f"note: {note}")
    _write_json_atomic(out_dir / MANIFEST_FILE, manifest)
    interrupted, startup_s, runs_elapsed_s = _run_todo(plan, todo, statuses, out_dir, options, _code_version(git_info),
                                                       dashboard, log)
    manifest["finished"] = _now()
    manifest["elapsed_s"] = time.monotonic() - t_start
    manifest["loadavg_end"] = _loadavg()
    manifest["startup_s"], manifest["runs_elapsed_s"] = startup_s, runs_elapsed_s
    _write_json_atomic(out_dir / MANIFEST_FILE, manifest)
    results = aggregate(out_dir, report=report)
    counts, code = _counts(plan, statuses, interrupted)
    rep = out_dir / "report.md"
    return SweepOutcome(code, out_dir, counts, statuses, results, rep if rep.exists() else None,
                        time.monotonic() - t_start, runs_elapsed_s, startup_s)


def _prepare_out_dir(plan, out_dir: Path) -> None:
    """``out_dir`` and its runs/ folder, with copies of the sweep and base files (best effort)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / RUNS_SUBDIR).mkdir(exist_ok=True)
    for src in {plan.source, plan.base}:
        try:
            shutil.copyfile(src, out_dir / Path(src).name)
        except OSError:
            pass


def _code_version(git_info: dict) -> dict:
    """The short code identity every run's status carries."""
    return {"commit": git_info["commit"][:12], "dirty_files": len(git_info["dirty_files"]),
            "diff_sha1": git_info["diff_sha1"], "dirty": bool(git_info["dirty_files"])}


def _manifest(plan, name: Optional[str], options: dict, command: Optional[list], git_info: dict) -> dict:
    """sweep.json at the start: the sweep, its options, where and with what it runs, every planned run."""
    return {
        "sweep": name or plan.name, "description": plan.description, "kind": plan.kind,
        "source": str(Path(plan.source).resolve()), "base": str(Path(plan.base).resolve()),
        "varied_keys": plan.varied_keys, "path": "in-process" if options["in_process"] else "hil",
        "options": options,
        "command": command, "cwd": os.getcwd(), "git": git_info, "versions": _versions(), "host": platform.node(),
        "cpu_count": os.cpu_count(), "loadavg_start": _loadavg(), "started": _now(), "finished": None,
        "runs": [{"index": r.index, "name": r.name, "label": r.label, "overrides": r.overrides, "varied": r.varied,
                  "fingerprint": r.fingerprint, "problems": r.problems, "notes": r.notes} for r in plan.runs],
    }


def _select_runs(plan, manifest: dict, only: Optional[list], resume: bool, rerun_failed: bool,
                 log: Callable[[str], None]) -> tuple[dict, list]:
    """(statuses known without running: invalid, not selected by ``only``, kept by ``--resume``;
    the runs to do)."""
    statuses: dict[str, dict] = {}
    todo: list[PlannedRun] = []
    for pr in plan.runs:
        if pr.problems:
            statuses[pr.name] = {"name": pr.name, "status": "invalid", "reason": pr.problems}
            log(f"[{pr.name}] invalid, not run: {pr.problems}")
            continue
        if only is not None and pr.name not in only:
            st = _read_json(pr.run_dir / STATUS_FILE)
            if st:
                statuses[pr.name] = st
            continue
        st = _resumable(pr, rerun_failed) if resume else None
        if st is not None:
            st["_resumed"] = True
            next(m for m in manifest["runs"] if m["name"] == pr.name)["resumed"] = True
            statuses[pr.name] = st
            log(f"[{pr.name}] skipped (--resume): {st['status']} before"
                + (f": {st.get('reason')}" if st.get("reason") else ""))
            continue
        todo.append(pr)
    return statuses, todo


def _run_todo(plan, todo: list, statuses: dict, out_dir: Path, options: dict, code_version: dict,
              dashboard: Optional[str], log: Callable[[str], None]) -> tuple[bool, float, float]:
    """Run ``todo`` on the cluster, one task a run, filling ``statuses`` and rewriting results.csv as
    each finishes. Returns (interrupted, cluster start-up s, first submission to last result s)."""
    n, workers, scheduler, in_process = len(plan.runs), options["workers"], options["scheduler"], options["in_process"]
    done = n - len(todo)
    pending = {pr.name for pr in todo}
    aggregate(out_dir, report=False, queued=pending)
    if not todo:
        return False, 0.0, 0.0
    log(f"{plan.name}: {len(todo)} run(s) to do of {n} on "
        + (f"the cluster at {scheduler}" if scheduler else f"a LocalCluster of {workers} worker process(es)")
        + f" ({'in-process' if in_process else 'HIL'})")
    t_up = time.monotonic()
    try:
        client, cluster = _open_client(workers, scheduler, dashboard)
    except (OSError, TimeoutError) as exc:
        where = f"the Dask scheduler at {scheduler}" if scheduler else f"a LocalCluster of {workers} workers"
        raise ClusterError(f"cannot use {where}: {type(exc).__name__}: {exc}") from exc
    startup_s = time.monotonic() - t_up
    t_submit = time.monotonic()
    runs_elapsed_s = 0.0
    futures = {}
    try:
        from distributed import as_completed

        for pr in todo:
            task = {"name": pr.name, "index": pr.index, "label": pr.label, "base": str(Path(plan.base).resolve()),
                    "overrides": pr.overrides, "varied": pr.varied, "run_dir": str(pr.run_dir),
                    "in_process": in_process, "fingerprint": pr.fingerprint, "timeout_s": options["timeout_s"],
                    "cwd": os.getcwd(), "notes": pr.notes, "code": code_version, "warm": options["warm"]}
            fut = client.submit(execute_run, task, key=f"mrs-run-{pr.name}-{uuid.uuid4().hex[:8]}", pure=False)
            futures[fut] = pr
        for fut in as_completed(list(futures)):
            pr = futures[fut]
            st = statuses[pr.name] = _result_of(fut, pr, in_process)
            done += 1
            pending.discard(pr.name)
            runs_elapsed_s = time.monotonic() - t_submit
            log(_progress_line(done, n, st))
            aggregate(out_dir, report=False, queued=pending)
    except KeyboardInterrupt:
        log("interrupted: cancelling the remaining runs; finished runs are kept")
        for fut in futures:
            fut.cancel()
        return True, startup_s, runs_elapsed_s
    finally:
        _close_client(client, cluster)
    return False, startup_s, runs_elapsed_s


def _result_of(fut, pr: PlannedRun, in_process: bool) -> dict:
    """The status a finished task returned, or an ``error`` status (written) when the task itself failed."""
    try:
        return fut.result()
    except Exception as exc:  # noqa: BLE001 - KilledWorker, CancelledError, ...
        why = f"{type(exc).__name__}: {exc}"
        if type(exc).__name__ == "KilledWorker":
            why = f"the worker process died while running this run ({why})"
        st = _status_skeleton({"name": pr.name, "index": pr.index, "label": pr.label,
                               "overrides": pr.overrides, "varied": pr.varied,
                               "fingerprint": pr.fingerprint, "in_process": in_process})
        st.update(status="error", reason=why, finished=_now())
        _write_json_atomic(pr.run_dir / STATUS_FILE, st)
        return st


def _close_client(client, cluster) -> None:
    try:
        client.close(timeout=10)
    except Exception:  # noqa: BLE001
        pass
    if cluster is not None:
        try:
            cluster.close(timeout=10)
        except Exception:  # noqa: BLE001
            pass


def _counts(plan, statuses: dict, interrupted: bool) -> tuple[dict, int]:
    """({status: runs} (+ ``resumed``), the sweep's exit code)."""
    counts: dict[str, int] = {}
    for pr in plan.runs:
        s = statuses.get(pr.name, {}).get("status") or ("interrupted" if interrupted else "pending")
        counts[s] = counts.get(s, 0) + 1
    resumed = sum(1 for s in statuses.values() if s.get("_resumed"))
    bad = sum(v for k, v in counts.items() if k != "ok")
    if resumed:
        counts["resumed"] = resumed  # of the above, kept from an earlier sweep (--resume)
    code = 130 if interrupted else (1 if bad else 0)
    return counts, code


def _loadavg() -> Optional[list]:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def _fmt(v: Any, nd: int = 3) -> str:
    if isinstance(v, float) and math.isfinite(v):
        return f"{v:.{nd}g}"
    return "-" if v is None else str(v)


def _progress_line(done: int, n: int, st: dict) -> str:
    s = st.get("summary") or {}
    head = f"[{done}/{n}] {st.get('name')}: {st.get('status')}"
    if st.get("status") == "ok":
        return (f"{head} in {_fmt(st.get('wall_s'))} s; position RMS {_fmt(s.get('rms_paper_position_error_m'))} m, "
                f"joint RMS {_fmt(s.get('rms_paper_joint_error_rad'))} rad")
    return f"{head}: {st.get('reason')}"
