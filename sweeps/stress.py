"""Stress to failure: per law, raise one stress at a time from the paper scenario until a run fails.

    mrs bench stress            # all laws, all stresses, Dask LocalCluster of 2 workers; then the report
    mrs bench report            # docs/BENCHMARK.md from docs/benchmark/data alone (sweeps.benchmark_report)

The base is the paper's disturbed scenario (scenarios/paper_disturbed.yaml: the true plant with
theta_M = 2 kg and the 0.25 kg payload, the spec 2.5 harmonic disturbance). Each stress starts at its
first level and stops at the first level whose run fails (:func:`judge`). The pass level is the last
level before that. Payload and disturbance runs are in-process (plant and law in one process). Delay
and loss need the MAVLink link, so they run over HIL: the plant FMU, the controller service and the
lockstep orchestrator with ``link.delay_periods`` / ``link.loss`` in both directions. Every run is
``mrs run`` in a child process of a Dask worker, so each run has its own process, FMU and port.

Results: ``runs.csv`` (one row per run: law, stress, level, the metrics, pass and why) and
``manifest.json`` (commit, versions, options, criteria) in the data folder (default
docs/benchmark/data). Adding a law is one line in :data:`LAWS`.
"""
from __future__ import annotations

import csv
import datetime as _dt
import json
import math
import os
import platform
import subprocess
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Optional

ROOT = Path(__file__).resolve().parents[1]
BASE_SCENARIO = "scenarios/paper_disturbed.yaml"
DATA_DIR = ROOT / "docs" / "benchmark" / "data"

#: law name -> scenario overrides (one line per law; then `mrs bench stress --add --laws NAME`).
LAWS: dict[str, dict] = {
    "rd2": {"controller.law": "rd2", "controller.c_w": 0.1},
    "adaptive_pid": {"controller.law": "adaptive_pid", "controller.c_w": 0},
    "pd": {"controller.law": "pd", "controller.c_w": 0, "controller.adaptation": "off"},
    "geometric": {"controller.law": "geometric"},
    "rd2_composite": {"controller.law": "rd2", "controller.c_w": 0.1, "controller.adaptation": "composite"},
    # composite as scenarios/paper_disturbed_composite.yaml flies it (docs/controller.md, "Disturbance observer")
    "rd2_composite_observer": {"controller.law": "rd2", "controller.c_w": 0.1, "controller.adaptation": "composite",
                               "controller.attitude_reference_acceleration": "uav_model",
                               "controller.disturbance_observer": "matched"},
    # the same with the estimate kept in the stabilizable model set at a gain margin of 2, moved along
    # composite's information (docs/controller.md, "A payload of 0 kg")
    "rd2_composite_observer_set": {"controller.law": "rd2", "controller.c_w": 0.1, "controller.adaptation": "composite",
                                   "controller.attitude_reference_acceleration": "uav_model",
                                   "controller.disturbance_observer": "matched", "controller.stabilizable_models": True,
                                   "controller.stabilizable_gain_margin": 2.0,
                                   "controller.stabilizable_path": "information"},
}

#: Fail criteria (issue 15). The actuator limit is the 2 N m of the paper's Fig 5 (spec 4), a choice;
#: the law clips each joint torque to it (controller.joint_torque_limit), so the plant never sees more.
#: A run fails when the law demanded more than the actuator gives after the start: its applied command
#: was clamped (status bit JOINT_TORQUE_LIMITED) in more than this share of the metrics window's
#: samples. 0: in any of them, the successor of "a commanded joint torque above 2 N m", which the
#: clamp made impossible to fail (the integrals and the estimate are frozen while clamped: not the
#: designed law).
JOINT_RMS_LIMIT_RAD = 0.5
POSITION_RMS_LIMIT_M = 0.2
JOINT_TORQUE_LIMIT_NM = 2.0
TORQUE_LIMITED_SHARE = 0.0


#: the criteria as the manifest records them
CRITERIA = {"joint_rms_rad": JOINT_RMS_LIMIT_RAD, "position_rms_m": POSITION_RMS_LIMIT_M,
            "joint_torque_limit_Nm": JOINT_TORQUE_LIMIT_NM, "torque_limited_share": TORQUE_LIMITED_SHARE, "exit_code": 0}


@dataclass(frozen=True)
class Stress:
    """One stress: the scenario key raised through ``levels`` (with ``extra`` overrides held fixed)."""

    name: str
    key: str
    levels: tuple
    unit: str
    hil: bool
    extra: dict = field(default_factory=dict)


def _steps(lo: float, hi: float, step: float) -> tuple:
    n = int(round((hi - lo) / step))
    return tuple(round(lo + i * step, 10) for i in range(n + 1))


STRESSES: tuple[Stress, ...] = (
    Stress("payload_mass", "plant.parameters.payload_mass", _steps(0.0, 1.0, 0.1), "kg", False,
           {"plant.parameters.payload_offset": 0.025}),
    Stress("disturbance_scale", "disturbance.harmonic.scale", _steps(0.0, 3.0, 0.25), "x", False),
    Stress("delay_periods", "link.delay_periods", (0, 1, 2, 3, 4), "periods", True),
    # the watchdog (timing.silence_periods, default 10) would declare the controller dead on a run of
    # lost replies; 50 periods (0.25 s) here, so that the loss levels measure the law, not the watchdog
    Stress("message_loss", "link.loss", _steps(0.0, 0.30, 0.05), "1", True, {"timing.silence_periods": 50}),
)
#: the two reference runs of every law (in-process): the paper scenario without and with the disturbance
BASELINES = {"undisturbed": {"disturbance.harmonic.enabled": False}, "disturbed": {}}

METRICS = ("exit_code", "rms_paper_position_error_m", "rms_paper_joint_error_rad", "rms_track_attitude_error_rad",
           "max_rotor_thrust_N", "min_rotor_thrust_N", "max_joint_torque_Nm", "joint_torque_limited_share",
           "cycle_p50_us", "cycle_p99_us",
           "lost_packets", "steps", "steps_planned")
COLUMNS = ("law", "stress", "level", "path") + METRICS + ("pass", "why")


@dataclass(frozen=True)
class StressOptions:
    duration_s: float = 30.0
    window_s: float = 10.0            # metrics over t >= window_s
    runs_dir: str = str(ROOT / "runs" / "stress")
    timeout_s: float = 900.0


def judge(row: dict) -> tuple[bool, str]:
    """(passes, why not) of one run: exit 0, joint RMS <= 0.5 rad, position RMS <= 0.2 m and the
    joint torques not clamped at the actuator limit in the metrics window (share <= TORQUE_LIMITED_SHARE)."""
    if row.get("exit_code") != 0:
        return False, f"exit {row.get('exit_code')}: {row.get('reason') or 'no summary'}"
    torque = (("joint_torque_limited_share", TORQUE_LIMITED_SHARE,
               "joint torques at the {tau:g} N m limit in {pct:.3g} % of the window's samples")
              if "joint_torque_limited_share" in row else   # rows recorded before the share: the old criterion
              ("max_joint_torque_Nm", JOINT_TORQUE_LIMIT_NM, "|tau| {v:.3g} N m > {lim}"))
    checks = (("rms_paper_joint_error_rad", JOINT_RMS_LIMIT_RAD, "joint RMS {v:.3g} rad > {lim}"),
              ("rms_paper_position_error_m", POSITION_RMS_LIMIT_M, "position RMS {v:.3g} m > {lim}"), torque)
    for key, lim, msg in checks:
        v = row.get(key)
        if v is None or not math.isfinite(v) or v > lim:
            v = math.nan if v is None else v
            return False, msg.format(v=v, lim=lim, tau=JOINT_TORQUE_LIMIT_NM, pct=100 * v)
    return True, ""


def run_one(law: str, stress: str, level, overrides: dict, hil: bool, opts: StressOptions) -> dict:
    """``mrs run BASE --set ...`` in a child process; the row of :data:`COLUMNS`. The run's folder is
    the benchmark's scratch, replaced on every run (``--force``): a previous benchmark's outputs
    there are neither read nor refused."""
    out = Path(opts.runs_dir) / law / stress / str(level)
    sets = {**LAWS[law], **overrides, "metrics.steady_state_start_s": opts.window_s, "output.plots": False}
    cmd = [sys.executable, "-m", "mrs.cli", "run", str(ROOT / BASE_SCENARIO), "--out", str(out),
           "--duration", str(opts.duration_s), "--quiet", "--force"] + ([] if hil else ["--in-process"])
    for k, v in sets.items():
        cmd += ["--set", f"{k}={json.dumps(v)}"]
    row = {"law": law, "stress": stress, "level": level, "path": "hil" if hil else "in-process"}
    try:
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=opts.timeout_s)
        code, err = proc.returncode, proc.stderr.strip().splitlines()[-1:] or [""]
    except subprocess.TimeoutExpired:
        code, err = -1, [f"timeout after {opts.timeout_s:g} s"]
    s = {}
    if (out / "summary.json").is_file():
        s = json.loads((out / "summary.json").read_text())
    cyc = s.get("controller_cycle_time_us") or {}
    row.update({k: s.get(k) for k in METRICS if k in s})
    row.update(exit_code=code, cycle_p50_us=cyc.get("p50"), cycle_p99_us=cyc.get("p99"),
               reason=s.get("reason") or err[0])
    ok, why = judge(row)
    row["pass"], row["why"] = ok, why
    row.pop("reason")
    return row


def run_chain(law: str, stress: Stress, opts: StressOptions) -> list[dict]:
    """Raise ``stress`` level by level until a run fails (that run included)."""
    rows = []
    for level in stress.levels:
        rows.append(run_one(law, stress.name, level, {**stress.extra, stress.key: level}, stress.hil, opts))
        if not rows[-1]["pass"]:
            break
    return rows


def run_baselines(law: str, opts: StressOptions) -> list[dict]:
    return [run_one(law, "baseline", name, over, False, opts) for name, over in BASELINES.items()]


def _versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for pkg in ("mrs-cosim", "numpy", "scipy", "fmpy", "pythonfmu", "pymavlink", "dask", "distributed"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    return out


def _git() -> dict:
    def git(*a):
        try:
            return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True, timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""
    return {"commit": git("rev-parse", "HEAD"), "dirty": bool(git("status", "--porcelain", "--untracked-files=no"))}


def run_stress(data_dir: Path = DATA_DIR, laws: Optional[list] = None, opts: StressOptions = StressOptions(),
               workers: int = 2, log=print, add: bool = False) -> Path:
    """Every chain and baseline of ``laws`` on a Dask LocalCluster of ``workers`` (<= 2) processes;
    writes ``runs.csv`` and ``manifest.json`` into ``data_dir``. Returns the runs.csv path.

    ``add``: keep the other laws' rows of the existing data (same options, stresses and criteria,
    else ValueError), so a new law is one line in LAWS and one ``mrs bench stress --add --laws NEW``."""
    from distributed import Client, LocalCluster, as_completed

    laws = list(laws or LAWS)
    new_laws = list(laws)
    bad = [law for law in laws if law not in LAWS]
    if bad:
        raise ValueError(f"unknown law(s) {', '.join(bad)} (known: {', '.join(LAWS)})")
    workers = max(1, min(2, int(workers)))
    started = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    git = _git()                     # the code the runs start from
    rows: list[dict] = []
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        futs = [client.submit(run_chain, law, s, opts, pure=False) for s in STRESSES if s.hil for law in laws]
        futs += [client.submit(run_chain, law, s, opts, pure=False) for s in STRESSES if not s.hil for law in laws]
        futs += [client.submit(run_baselines, law, opts, pure=False) for law in laws]
        for fut in as_completed(futs):
            got = fut.result()
            rows += got
            last = got[-1]
            log(f"{last['law']:>12} {last['stress']:<18} {len(got)} run(s), last level {last['level']}: "
                f"{'pass' if last['pass'] else 'FAIL ' + last['why']}")
    previous = _previous(Path(data_dir), laws, opts) if add else None
    if previous is not None:
        rows += previous[0]
        laws = [law for law in LAWS if law in set(laws) | set(previous[1]["laws"])]
    order = {n: i for i, n in enumerate(laws)}
    sorder = {s.name: i for i, s in enumerate(STRESSES)} | {"baseline": -1}
    blist = list(BASELINES)
    rows.sort(key=lambda r: (order[r["law"]], sorder[r["stress"]],
                             blist.index(r["level"]) if r["stress"] == "baseline" else float(r["level"])))
    data_dir = Path(data_dir)
    data_dir.mkdir(parents=True, exist_ok=True)
    write_rows(data_dir / "runs.csv", rows)
    manifest = {
        "generator": "mrs bench stress (sweeps/stress.py)",
        "started_utc": started,
        "finished_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "git": git, "versions": _versions(), "cpus": os.cpu_count(), "dask_workers": workers,
        "base_scenario": BASE_SCENARIO, "options": {k: v for k, v in asdict(opts).items() if k != "runs_dir"},
        "laws": {law: LAWS[law] for law in laws},
        "stresses": [{"name": s.name, "key": s.key, "levels": list(s.levels), "unit": s.unit,
                      "path": "hil" if s.hil else "in-process", "extra": s.extra} for s in STRESSES],
        "baselines": BASELINES,
        "criteria": CRITERIA,
    }
    runs = dict((previous[1].get("runs") or {}) if previous else {})
    if previous and not runs:        # data written before per-law records: its laws share one record
        old = previous[1]
        runs = {law: {k: old[k] for k in ("git", "started_utc", "finished_utc")} for law in old["laws"]}
    for law in new_laws:
        runs[law] = {"git": git, "started_utc": started, "finished_utc": manifest["finished_utc"]}
    if previous:
        manifest["runs"] = {law: runs[law] for law in laws}
    (data_dir / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    return data_dir / "runs.csv"


def _previous(data_dir: Path, laws: list, opts: StressOptions):
    """(rows of the other laws, manifest) of the existing data, checked to be comparable."""
    if not (data_dir / "manifest.json").is_file():
        return None
    old = json.loads((data_dir / "manifest.json").read_text())
    same = {"options": {k: v for k, v in asdict(opts).items() if k != "runs_dir"},
            "criteria": CRITERIA,
            "stresses": [s.name for s in STRESSES]}
    got = {"options": old["options"], "criteria": old["criteria"], "stresses": [s["name"] for s in old["stresses"]]}
    for k in same:
        if same[k] != got[k]:
            raise ValueError(f"--add: the existing data in {data_dir} has other {k} ({got[k]}; now {same[k]}): "
                             "run every law again instead")
    return [r for r in read_rows(data_dir / "runs.csv") if r["law"] not in laws], old


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else f"{v:.6g}"
    return str(v)


def write_rows(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in COLUMNS])


def read_rows(path: Path) -> list[dict]:
    """runs.csv as dicts: numbers as floats (None where empty), ``pass`` as bool."""
    out = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            d: dict = {}
            for k, v in r.items():
                if k in ("law", "stress", "path", "why") or (k == "level" and r["stress"] == "baseline"):
                    d[k] = v
                elif k == "pass":
                    d[k] = v == "1"
                else:
                    d[k] = float(v) if v not in ("", None) else None
            out.append(d)
    return out
