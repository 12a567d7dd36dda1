"""The shared parameter descriptor: one entry per option, for the schema, the MAVLink parameter
protocol and ``--set`` (the dataclass agreed for the whole project; see docs/laws.md for how a law
declares its parameters with it)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional


@dataclass(frozen=True)
class ParamSpec:
    id: str                 # MAVLink param id (<= 16 chars), e.g. "C_W", "K1_0"
    field: str              # option name (ControllerParams field, or a law's option)
    index: Optional[tuple] = None   # element of a tuple-valued option
    kind: str = "real"      # "real" | "int" | "enum" | "bool"
    lo: Optional[float] = None      # inclusive finite range for real/int
    hi: Optional[float] = None
    unit: str = ""
    choices: tuple = ()     # enum strings
    structural: bool = False  # refused while armed (variant, law, adaptation)
    read_only: bool = False
    doc: str = ""
