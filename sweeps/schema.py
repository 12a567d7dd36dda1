"""Sweep files: a base scenario and a grid of dotted-key overrides.

A sweep (``scenarios/sweep_*.yaml``)::

    name: sweep_cw
    base: paper_disturbed.yaml        # relative to the sweep file
    grid:                             # mapping: the cartesian product of the value lists
      controller.c_w: [0, 0.1, 0.2]
    # or a list of explicit runs:
    # grid:
    #   - {controller.c_w: 0}
    #   - {controller.c_w: 0.2, controller.C_R_scale: 2}
    overrides: {}                     # applied to every run (optional)
    duration_s: 20                    # optional: overrides the base duration

:func:`load_sweep` validates the sweep file and then every run (the base scenario with that
run's overrides) and raises one :class:`~scenarios.schema.ScenarioError` listing every problem:
problems of the sweep file or caused by its overrides as ``SWEEP:LINE: ...`` (the line of the
offending grid entry), problems of the base file as ``BASE:LINE: ...``.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Optional, Union

from pydantic import Discriminator, Field, PrivateAttr, Tag, field_validator
from pydantic_core import PydanticCustomError

from scenarios.schema import (
    Problem,
    Scenario,
    ScenarioError,
    _check,
    _Strict,
    _split_key,
    load_scenario,
    read_yaml,
    validate_with_lines,
)

__all__ = ["Sweep", "SweepRun", "load_sweep", "parse_sweep"]


def _grid_kind(v: Any) -> Optional[str]:
    if isinstance(v, dict):
        return "<mapping>"
    if isinstance(v, list):
        return "<list>"
    return None


def _check_keys(keys: Any) -> None:
    for k in keys:
        if _split_key(k) is None:
            raise _check("malformed override key {k!r} (use dotted keys, e.g. 'controller.c_w')", at=(k,), k=k)


def _grid_mapping(v: dict[str, list[Any]]) -> dict[str, list[Any]]:
    _check_keys(v)
    for k, values in v.items():
        if not values:
            raise _check("grid entry {k!r} has no values", at=(k,), k=k)
    return v


def _grid_list(v: list[dict[str, Any]]) -> list[dict[str, Any]]:
    for i, run in enumerate(v):
        for k in run:
            if _split_key(k) is None:
                raise _check("malformed override key {k!r}", at=(i, k), k=k)
    return v


GridMapping = Annotated[dict[str, list[Any]], Field(min_length=1)]
GridList = Annotated[list[Annotated[dict[str, Any], Field(min_length=1)]], Field(min_length=1)]
Grid = Annotated[
    Union[Annotated[GridMapping, Tag("<mapping>")], Annotated[GridList, Tag("<list>")]],
    Discriminator(_grid_kind, custom_error_type="grid_type",
                  custom_error_message="grid must be a mapping {key: [values]} or a list of {key: value} runs"),
]


@dataclass(frozen=True)
class SweepRun:
    """One run of a sweep: its scenario name, a label and its overrides."""

    index: int
    name: str
    label: str  # e.g. "controller.c_w=0.1"
    overrides: dict[str, Any]
    origin: dict[str, tuple] = field(default_factory=dict, compare=False)  # override key -> sweep-file path


#: Most runs one sweep may plan.
MAX_SWEEP_RUNS = 10_000


class Sweep(_Strict):
    """A set of runs of one base scenario (docs/scenarios.md, "Sweeps")."""

    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.+=,-]*$", max_length=100, description="Sweep identifier.")
    description: str = Field("", description="Free text.")
    base: str = Field(min_length=1, description="Base scenario file, relative to the sweep file.")
    grid: Grid = Field(description="Mapping key -> values (cartesian product) or a list of override mappings.")
    overrides: dict[str, Any] = Field({}, description="Overrides applied to every run.")
    duration_s: Optional[Annotated[float, Field(gt=0)]] = Field(None, description="Overrides the base duration_s.")

    _source: Optional[Path] = PrivateAttr(None)

    @field_validator("grid")
    @classmethod
    def _grid_keys(cls, v: Any) -> Any:
        v = _grid_mapping(v) if isinstance(v, dict) else _grid_list(v)
        n = math.prod(len(vals) for vals in v.values()) if isinstance(v, dict) else len(v)
        if n > MAX_SWEEP_RUNS:   # checked before the runs are planned (the product grows fast)
            raise PydanticCustomError("mrs_check", f"the grid has {n} runs; a sweep may have at most "
                                                   f"{MAX_SWEEP_RUNS} (split it)", {"at": ()})
        return v

    @field_validator("overrides")
    @classmethod
    def _override_keys(cls, v: dict[str, Any]) -> dict[str, Any]:
        _check_keys(v)
        return v

    @property
    def source(self) -> Optional[Path]:
        """The sweep file it was loaded from (None when built in code)."""
        return self._source

    def base_path(self) -> Path:
        """The base scenario path, resolved against the sweep file's folder."""
        p = Path(self.base)
        if not p.is_absolute() and self._source is not None:
            p = self._source.parent / p
        return p

    def runs(self) -> list[SweepRun]:
        """The runs, in grid order (the last grid key varies fastest)."""
        combos: list[tuple[dict[str, Any], dict[str, tuple]]] = []
        if isinstance(self.grid, dict):
            keys = list(self.grid)
            for idx in itertools.product(*(range(len(self.grid[k])) for k in keys)):
                combos.append(({k: self.grid[k][j] for k, j in zip(keys, idx)},
                               {k: ("grid", k, j) for k, j in zip(keys, idx)}))
        else:
            for i, run in enumerate(self.grid):
                combos.append((dict(run), {k: ("grid", i, k) for k in run}))
        out = []
        width = max(2, len(str(len(combos) - 1)))
        for i, (varied, origin) in enumerate(combos):
            ov: dict[str, Any] = {}
            org: dict[str, tuple] = {}
            for k, v in self.overrides.items():
                ov[k], org[k] = v, ("overrides", k)
            if self.duration_s is not None:
                ov["duration_s"], org["duration_s"] = self.duration_s, ("duration_s",)
            ov.update(varied)
            org.update(origin)
            name = f"{self.name}_{i:0{width}d}"
            ov.setdefault("name", name)
            org.setdefault("name", ("name",))
            label = ", ".join(f"{k}={v}" for k, v in varied.items())
            out.append(SweepRun(i, str(ov["name"]), label, ov, org))
        return out

    def scenarios(self) -> list[tuple[SweepRun, Scenario]]:
        """Every run's validated scenario (raises ScenarioError like :func:`load_sweep`)."""
        return [(run, load_scenario(self.base_path(), run.overrides)) for run in self.runs()]


def _check_runs(sweep: Sweep, filename: str, lines: dict[tuple, int]) -> list[Problem]:
    """Validate every run; map each problem onto the sweep line that caused it."""
    base = sweep.base_path()
    if not base.is_file():
        return [Problem(filename, lines.get(("base",)), "base", f"base scenario {str(base)!r} does not exist")]
    problems: list[Problem] = []
    try:
        load_scenario(base)
    except ScenarioError as e:  # the base file's own problems, reported once at its own lines
        problems.extend(e.problems)
    seen: set = {str(p) for p in problems}
    names: dict[str, int] = {}
    for run in sweep.runs():
        if run.name in names:
            problems.append(Problem(filename, _line(run.origin.get("name", ("name",)), lines), "name",
                                    f"runs {names[run.name]} and {run.index} have the same name {run.name!r}"))
        names.setdefault(run.name, run.index)
        try:
            load_scenario(base, run.overrides)
        except ScenarioError as e:
            for p in e.problems:
                if p.override is None:
                    if str(p) in seen:
                        continue
                    seen.add(str(p))
                    problems.append(p)
                    continue
                keys = [k for k in p.override.split(", ") if k in run.origin] or list(run.origin)
                keys.sort(key=lambda k: run.origin[k][0] != "grid")  # blame a varied key first
                origin = run.origin[keys[0]]
                where = f"{p.file}:{p.line}: " if p.line is not None else ""
                key = (origin, p.path, p.message)
                if key in seen:
                    continue
                seen.add(key)
                problems.append(Problem(filename, _line(origin, lines), ".".join(str(s) for s in origin),
                                        f"{where}{p.path}: {p.message} (run {run.name}: {run.label or 'base'})"))
    return problems


def _line(loc: tuple, lines: dict[tuple, int]) -> Optional[int]:
    for n in range(len(loc), -1, -1):
        if loc[:n] in lines:
            return lines[loc[:n]]
    return None


def parse_sweep(text: str, filename: str = "<string>", *, source: Optional[Path] = None,
                check_runs: bool = True) -> Sweep:
    """Validate sweep YAML text; see :func:`load_sweep`."""
    data, lines = read_yaml(text, filename)
    sweep = validate_with_lines(Sweep, data, filename, lines)
    assert isinstance(sweep, Sweep)
    sweep._source = source
    if check_runs:
        problems = _check_runs(sweep, filename, lines)
        if problems:
            raise ScenarioError(problems)
    return sweep


def load_sweep(path: Union[str, Path], *, check_runs: bool = True) -> Sweep:
    """Load a sweep file; with ``check_runs`` also validate every run's scenario.

    Raises ScenarioError listing every problem (``FILE:LINE: key.path: message``).
    """
    from scenarios.schema import read_text_file

    filename = str(path)
    text = read_text_file(path)
    return parse_sweep(text, filename, source=Path(path), check_runs=check_runs)
