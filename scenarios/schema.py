"""Scenario files: the typed schema, the YAML loader with line numbers, dotted overrides (this module is
the facade; the sections live in fields.py, plant_config.py, controller_config.py, sections.py and
the loader in loading.py).

A scenario is one YAML file (``scenarios/*.yaml``) that fixes everything a run needs: the plant
(FMU and true physical parameters, spec 2.1-2.4), the controller (RD2 gains, spec 3 / paper
Table 2), timing, the disturbance (spec 2.5), link faults, the failsafe, metrics and output.
Every key, its default, its unit and whether the value is the paper's or a project choice is
documented in ``docs/scenarios.md``; the JSON Schema is exported to ``docs/scenario.schema.json``.

Errors are collected, then raised once (conventions 8-9): :func:`load_scenario` raises
:class:`ScenarioError` whose message lists every problem, one per line, as
``FILE:LINE: key.path: message``. Every model forbids unknown keys, so a misspelt key is an error.
Validation is strict: ``"0.1"`` (a string) is not a number and ``1`` is not a boolean.

Public API::

    load_scenario(path, overrides=None) -> Scenario
    parse_scenario(text, filename="<string>", overrides=None) -> Scenario
    parse_override("controller.c_w=0.2") -> ("controller.c_w", 0.2)
    export_json_schema(path) / json_schema_text() -> str
    Scenario.warnings() -> list[str]
    ScenarioError(ValueError).problems -> list[Problem]
"""
from __future__ import annotations

__all__ = [
    "Scenario", "PlantConfig", "ControllerConfig", "ReferenceConfig", "TimingConfig",
    "DisturbanceConfig", "HarmonicConfig", "HarmonicAmplitudes", "StepConfig", "NoiseConfig",
    "LinkConfig", "FailsafeConfig", "MetricsConfig", "OutputConfig",
    "Problem", "ScenarioError", "load_scenario", "parse_scenario", "parse_override",
    "apply_overrides", "read_yaml", "validate_with_lines", "json_schema", "json_schema_text",
    "export_json_schema", "DEFAULT_FMU", "SEED_MAX", "MAX_STEPS", "read_text_file",
]
import json
from pathlib import Path
from typing import Optional, Union

from .controller_config import ControllerConfig, ReferenceConfig  # noqa: F401
from .fields import (DEFAULT_FMU, MAX_STEPS, PROJECT_ROOT, SEED_MAX)  # noqa: F401
from .sections import (DisturbanceConfig, FailsafeConfig, HarmonicAmplitudes, HarmonicConfig, LinkConfig,  # noqa: F401
                       MetricsConfig, NoiseConfig, OutputConfig, Scenario, StepConfig, TimingConfig)
from .plant_config import PlantConfig  # noqa: F401
from .loading import (Problem, ScenarioError, apply_overrides, load_scenario, parse_override,  # noqa: F401
                      parse_scenario, read_text_file, read_yaml, validate_with_lines)


def json_schema() -> dict:
    """The JSON Schema of a scenario file (draft 2020-12)."""
    schema = Scenario.model_json_schema()
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "$id": "https://mrs-cosim/docs/scenario.schema.json", **schema}


def json_schema_text() -> str:
    """The exact text :func:`export_json_schema` writes."""
    return json.dumps(json_schema(), indent=2, ensure_ascii=False) + "\n"


def export_json_schema(path: Union[str, Path]) -> Path:
    """Write the scenario JSON Schema to ``path`` (committed as docs/scenario.schema.json)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json_schema_text(), encoding="utf-8")
    return p


def _main(argv: Optional[list[str]] = None) -> int:
    """``python -m scenarios.schema [--export PATH] [FILE ...]``: validate files / export the schema."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m scenarios.schema", description=_main.__doc__)
    ap.add_argument("files", nargs="*", help="scenario files to validate")
    ap.add_argument("--export", metavar="PATH", help="write the JSON Schema to PATH")
    args = ap.parse_args(argv)
    if args.export:
        export_json_schema(args.export)
    status = 0
    for f in args.files:
        try:
            scn = load_scenario(f)
        except ScenarioError as e:
            print(e, file=sys.stderr)
            status = 1
            continue
        for w in scn.warnings():
            print(f"{f}: warning: {w}", file=sys.stderr)
        print(f"{f}: ok ({scn.name})")
    return status


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(_main())
