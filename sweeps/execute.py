"""One run of a sweep, executed on a Dask worker: HIL as a child process (``mrs run``) or in-process; writes the run's status.json last."""
from __future__ import annotations
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import time
import traceback
from pathlib import Path

from .files import METRICS_VERSION, STATUS_FILE, SUMMARY_SCALARS, _now, _read_json, _write_json_atomic
from .metrics import run_metrics


class RunTimeout(RuntimeError):
    pass


class ClusterError(RuntimeError):
    """The Dask cluster could not be started or reached (nothing was run)."""


def _summary_scalars(summary: dict) -> dict:
    out = {k: summary.get(k) for k in SUMMARY_SCALARS}
    out["path"] = summary.get("path")
    out["variant"] = summary.get("variant")
    out["warnings"] = summary.get("warnings", [])
    return out


def _tail(text: str, n: int = 3) -> str:
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    return " | ".join(lines[-n:])


def _run_hil_subprocess(task: dict, run_dir: Path) -> tuple[int, str]:
    """``mrs run`` in a child process (own FMU, own controller service); (exit code, reason)."""
    # --force: the run folder holds the sweep's own run.log (and a retried run's old outputs)
    cmd = [sys.executable, "-m", "mrs.cli", "run", task["base"], "--out", str(run_dir), "--quiet", "--force"]
    for k, v in task["overrides"].items():
        cmd += ["--set", f"{k}={json.dumps(v)}"]
    log_path = run_dir / "run.log"
    timeout = task.get("timeout_s")
    with open(log_path, "w") as log:
        log.write("$ " + " ".join(cmd) + "\n")
        log.flush()
        proc = subprocess.Popen(cmd, cwd=task.get("cwd") or None, stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True,
                                preexec_fn=_set_pdeathsig if sys.platform.startswith("linux") else None)
        try:
            code = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            _kill_group(proc)
            raise RunTimeout(f"timeout: the run exceeded --timeout {timeout:g} s of wall time and was killed")
        except BaseException:
            _kill_group(proc)
            raise
    text = log_path.read_text(errors="replace")
    reason = ""
    if code != 0:
        mrs_lines = [ln for ln in text.splitlines() if ln.startswith("mrs run") or ln.startswith("mrs:")]
        reason = _tail("\n".join(mrs_lines), 4) if mrs_lines else _tail(text, 3) or f"exit status {code}"
        if code < 0:
            reason = f"killed by signal {-code}" + (f": {reason}" if reason else "")
    return code, reason


def _set_pdeathsig() -> None:  # pragma: no cover - runs in the child
    """Linux: the run gets SIGTERM when its worker dies (no orphaned ``mrs run`` after a cancelled sweep)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001
        pass


def _kill_group(proc: subprocess.Popen) -> None:
    """Stop the run's process group (the ``mrs run`` child and the controller service it spawned)."""
    for sig, wait in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            return
        try:
            proc.wait(timeout=wait)
            return
        except subprocess.TimeoutExpired:
            continue


def progress_watch(task: dict, run_dir: Path):
    """The ``progress(k, n)`` callback of a run on a worker: raises RunTimeout past the task's
    ``timeout_s`` of wall time, and every 10 s writes runs/NAME/progress.json (how far it is)."""
    timeout = task.get("timeout_s")
    t0 = time.monotonic()
    last = [t0]

    def progress(k: int, n: int) -> None:
        now = time.monotonic()
        if timeout is not None and now - t0 > timeout:
            raise RunTimeout(f"timeout: the run exceeded --timeout {timeout:g} s of wall time at step {k} of {n}")
        if now - last[0] > 10.0:
            last[0] = now
            try:
                _write_json_atomic(run_dir / "progress.json", {"step": k, "steps": n, "wall_s": now - t0})
            except OSError:
                pass
    return progress


def _run_in_worker(task: dict, run_dir: Path) -> tuple[int, str]:
    from cosim.runner import run_scenario

    progress = progress_watch(task, run_dir)
    try:
        outcome = run_scenario(task["base"], run_dir, in_process=True, overrides=task["overrides"], progress=progress)
    finally:
        (run_dir / "progress.json").unlink(missing_ok=True)
    return outcome.exit_code, outcome.reason


def execute_run(task: dict) -> dict:
    """Run one planned run (on a Dask worker); write ``status.json`` last; return the status.

    ``task``: name, index, label, base (absolute path), overrides, run_dir (absolute), in_process,
    fingerprint, timeout_s, cwd. Never raises for a failing run: the reason is in the status.
    """
    run_dir = Path(task["run_dir"])
    if run_dir.exists():  # a re-run starts clean: no stale summary can be mistaken for this run's
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    status = _status_skeleton(task)
    status.update(started=_now(), host=platform.node(), pid=os.getpid())
    t0 = time.monotonic()
    try:
        if task["in_process"]:
            code, reason = _run_in_worker(task, run_dir)
        elif task.get("warm"):
            from .warm import run_hil_warm

            code, reason = run_hil_warm(task, run_dir)
        else:
            code, reason = _run_hil_subprocess(task, run_dir)
        status["exit_code"] = code
        status["reason"] = reason
        summary = _read_json(run_dir / "summary.json")
        if summary is not None:
            status["summary"] = _summary_scalars(summary)
            if code != 0 and summary.get("reason"):
                status["reason"] = summary["reason"]  # the run's own one-line reason
        ran = summary is not None and (summary.get("steps") or 0) > 0
        # "failed" is a result (the run stopped early, outputs written); a run that never took a
        # step (e.g. the controller service refused its parameters) is an "error" like an exception
        status["status"] = "ok" if code == 0 and summary is not None else ("failed" if ran else "error")
        if status["status"] != "ok" and not status["reason"]:
            status["reason"] = f"exit status {code}" + ("" if summary is not None else ", no summary.json written")
        if summary is not None:
            try:
                status["metrics"] = run_metrics(run_dir, task["base"], task["overrides"], summary)
                status["metrics_version"] = METRICS_VERSION
            except Exception as exc:  # noqa: BLE001 - a metric must never lose the run
                status["metrics_error"] = f"{type(exc).__name__}: {exc}"
    except RunTimeout as exc:
        status.update(status="error", exit_code=None, reason=str(exc))
    except Exception as exc:  # noqa: BLE001 - the reason goes into the status, the sweep goes on
        status.update(status="error", exit_code=None, reason=f"{type(exc).__name__}: {exc}")
        (run_dir / "error.txt").write_text(traceback.format_exc())
    status["wall_s"] = time.monotonic() - t0
    status["finished"] = _now()
    _write_json_atomic(run_dir / STATUS_FILE, status)
    return status


def _status_skeleton(task: dict) -> dict:
    return {"name": task["name"], "index": task["index"], "label": task.get("label", ""),
            "status": None, "exit_code": None, "reason": "", "overrides": task["overrides"],
            "varied": task.get("varied", {}), "fingerprint": task.get("fingerprint"),
            "path": "in-process" if task["in_process"] else "hil", "notes": task.get("notes", []),
            "code": task.get("code")}
