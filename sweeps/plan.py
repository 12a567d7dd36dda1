"""Planning a sweep: the sweep file (or a plain scenario) to the list of runs, each with its overrides and fingerprint."""
from __future__ import annotations
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Union

from .files import RUNS_SUBDIR


@dataclass
class PlannedRun:
    """One run as planned by the client."""

    index: int
    name: str
    label: str
    overrides: dict                  # every override applied to the base (incl. name, duration_s)
    varied: dict                     # the grid keys of this run
    run_dir: Path
    fingerprint: Optional[str] = None
    problems: Optional[str] = None   # validation problems (status "invalid"), else None
    notes: list = field(default_factory=list)


@dataclass
class SweepPlan:
    name: str
    description: str
    source: Path                     # the sweep (or scenario) file
    base: Path                       # the base scenario file
    kind: str                        # "sweep" | "scenario"
    varied_keys: list
    runs: list
    out_dir: Path
    in_process: bool


def _is_sweep_file(path: Path) -> bool:
    from scenarios.schema import read_text_file, read_yaml

    data, _ = read_yaml(read_text_file(path), str(path))
    # a scenario has neither key: one of them makes a sweep file (so a `gird:` typo is reported
    # against the sweep schema, not as three unrelated scenario errors)
    return isinstance(data, dict) and ("base" in data or "grid" in data)


def _refuse_unknown_keys(path: Path) -> None:
    """Raise ScenarioError, at the sweep file's lines, when a grid or override key is not a scenario
    key (a typo would make every run of it invalid). Other per-run problems (a value out of range
    for one combination) leave the sweep to run its valid runs."""
    from scenarios.schema import ScenarioError
    from sweeps.schema import load_sweep

    try:
        load_sweep(path, check_runs=True)
    except ScenarioError as exc:
        from scenarios.schema import Problem

        unknown: dict = {}
        for p in exc.problems:   # one problem per key and line (not one per value of the key)
            if "unknown key" in p.message and p.file == str(path):
                key = p.path.rsplit(".", 1)[0] if p.path.rsplit(".", 1)[-1].isdigit() else p.path
                unknown.setdefault((p.line, key), Problem(p.file, p.line, key, p.message.split(" (run ")[0]))
        if unknown:
            raise ScenarioError(list(unknown.values())) from None


def _fingerprint(scn, in_process: bool) -> str:
    blob = json.dumps({"scenario": scn.model_dump(mode="json"), "path": "in-process" if in_process else "hil"},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _problems_text(exc) -> str:
    return "invalid scenario: " + "; ".join(str(p) for p in getattr(exc, "problems", [])) if getattr(
        exc, "problems", None) else f"invalid scenario: {exc}"


def plan_sweep(path: Union[str, Path], out_dir: Union[str, Path], *, in_process: bool = False,
               duration_s: Optional[float] = None, overrides: Optional[dict] = None) -> SweepPlan:
    """Resolve every run of a sweep (or a single scenario) against its base scenario.

    Raises ScenarioError when the sweep file itself or its base scenario is invalid. A run whose
    overrides make its scenario invalid is planned with ``problems`` set (it is reported, not run).
    ``duration_s`` overrides every run's duration; a fixed ``metrics.steady_state_start_s`` that
    would then lie beyond the end is scaled by the same factor as the duration (noted in the run).
    """
    from scenarios.schema import ScenarioError, load_scenario
    from sweeps.schema import load_sweep

    path = Path(path)
    out_dir = Path(out_dir)
    extra = dict(overrides or {})
    if not path.is_file():
        from scenarios.schema import Problem
        raise ScenarioError([Problem(str(path), None, "", "no such file")])
    if _is_sweep_file(path):
        sweep = load_sweep(path, check_runs=False)
        _refuse_unknown_keys(path)
        base = sweep.base_path()
        if not base.is_file():
            from scenarios.schema import Problem
            raise ScenarioError([Problem(str(path), None, "base", f"base scenario {str(base)!r} does not exist")])
        load_scenario(base)  # the base itself must be valid (raises, nothing is run)
        runs = sweep.runs()
        name, description, kind = sweep.name, sweep.description, "sweep"
        varied_keys = [k for k in (list(sweep.grid) if isinstance(sweep.grid, dict) else list(
            dict.fromkeys(k for r in sweep.grid for k in r))) if k != "name"]
        items = [(r.index, r.name, r.label, dict(r.overrides), {k: r.overrides[k] for k in varied_keys
                                                                  if k in r.overrides}) for r in runs]
    else:
        scn = load_scenario(path)  # raises for an invalid scenario
        base = path
        name, description, kind = scn.name, scn.description, "scenario"
        varied_keys = []
        items = [(0, scn.name, "", {}, {})]
    planned: list[PlannedRun] = []
    for index, rname, label, ov, varied in items:
        ov = dict(ov)
        ov.update(extra)
        notes: list[str] = []
        if duration_s is not None:
            try:
                before = load_scenario(base, ov)
                start = before.metrics.steady_state_start_s
                if start is not None and start >= duration_s:
                    scaled = start * float(duration_s) / before.duration_s
                    ov["metrics.steady_state_start_s"] = scaled
                    notes.append(f"--duration {duration_s:g}: metrics.steady_state_start_s {start:g} -> {scaled:g} s "
                                 f"(scaled with the duration {before.duration_s:g} -> {duration_s:g} s)")
            except ScenarioError:
                pass
            ov["duration_s"] = float(duration_s)
        run_name = str(ov.get("name", rname))
        pr = PlannedRun(index, run_name, label, ov, varied, out_dir / RUNS_SUBDIR / run_name, notes=notes)
        try:
            scn = load_scenario(base, ov)
            pr.fingerprint = _fingerprint(scn, in_process)
        except ScenarioError as exc:
            pr.problems = _problems_text(exc)
        planned.append(pr)
    return SweepPlan(name, description, path, base, kind, varied_keys, planned, out_dir, in_process)
