"""Compare an FMU's variables with the variable contract (``mrs fmu describe``).

Reads ``modelDescription.xml`` only (no binary is loaded). For every contract variable the row
shows what the FMU declares: value reference, causality, variability, type, unit (the standard
``Real unit`` attribute), frame and state index (from the per-variable
``<Annotations><Tool name="mrs-cosim"><Variable frame=.. index=../>`` that our slave writes).

Problems (the FMU cannot stand in for the plant; exit status 1): a contract variable missing, or
present with another type or causality, or a declared unit or state index that differs from the
contract. Notes (reported, not failing): variables the contract does not have, a differing
variability, an undeclared unit/frame/index.
"""
from __future__ import annotations

import json
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Optional
from xml.etree import ElementTree

from interfaces import contract

TOOL = "mrs-cosim"
_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")


@dataclass
class FmuVariable:
    name: str
    value_reference: int
    causality: str
    variability: str
    type: str
    unit: Optional[str]
    frame: Optional[str]
    index: Optional[int]
    description: str = ""


@dataclass
class Row:
    name: str
    status: str                 # "ok" | "missing" | "mismatch" | "extra"
    fmu: Optional[FmuVariable]
    expected: Optional[dict]    # the contract's entry (None for extras)
    issues: list = field(default_factory=list)


@dataclass
class Description:
    fmu: str
    model_name: str
    rows: list
    missing: list
    extra: list
    problems: list
    notes: list

    @property
    def ok(self) -> bool:
        return not self.problems

    def to_json(self) -> str:
        return json.dumps({"fmu": self.fmu, "model_name": self.model_name, "ok": self.ok,
                           "missing": self.missing, "extra": self.extra, "problems": self.problems,
                           "notes": self.notes,
                           "variables": [{"name": r.name, "status": r.status, "issues": r.issues,
                                          "fmu": asdict(r.fmu) if r.fmu else None, "contract": r.expected}
                                         for r in self.rows]}, indent=2)


def read_variables(fmu: str | Path) -> tuple[str, list[FmuVariable]]:
    """(modelName, variables) of an FMU file or an extracted FMU folder."""
    fmu = Path(fmu)
    if fmu.is_dir():
        xml = (fmu / "modelDescription.xml").read_bytes()
    elif fmu.is_file():
        try:
            with zipfile.ZipFile(fmu) as z:
                xml = z.read("modelDescription.xml")
        except (zipfile.BadZipFile, KeyError) as exc:
            raise ValueError(f"{fmu} is not an FMU (no modelDescription.xml in a zip): {exc}") from None
    else:
        raise FileNotFoundError(f"no FMU at {fmu}")
    root = ElementTree.fromstring(xml)
    out = []
    mv = root.find("ModelVariables")
    for sv in ([] if mv is None else mv.findall("ScalarVariable")):
        tnode = next((c for c in sv if c.tag in _TYPES), None)
        ann = sv.find(f"Annotations/Tool[@name='{TOOL}']/Variable")
        idx = ann.get("index") if ann is not None else None
        out.append(FmuVariable(
            name=sv.get("name"), value_reference=int(sv.get("valueReference")),
            causality=sv.get("causality", "local"), variability=sv.get("variability", "continuous"),
            type=tnode.tag if tnode is not None else "?", unit=tnode.get("unit") if tnode is not None else None,
            frame=ann.get("frame") if ann is not None else None, index=int(idx) if idx is not None else None,
            description=sv.get("description", "")))
    return root.get("modelName", "?"), out


def describe(fmu: str | Path) -> Description:
    """The FMU's variables against ``interfaces.contract`` (see the module docstring)."""
    model_name, fvars = read_variables(fmu)
    by_name = {v.name: v for v in fvars}
    rows, missing, problems, notes = [], [], [], []
    for cv in contract.ALL:
        exp = {"causality": cv.causality, "variability": cv.variability, "type": cv.type, "unit": cv.unit,
               "frame": cv.frame, "index": cv.index}
        fv = by_name.get(cv.name)
        if fv is None:
            rows.append(Row(cv.name, "missing", None, exp))
            missing.append(cv.name)
            continue
        bad, soft = [], []
        if fv.type != cv.type:
            bad.append(f"type {fv.type}, contract {cv.type}")
        if fv.causality != cv.causality:
            bad.append(f"causality {fv.causality}, contract {cv.causality}")
        if fv.unit is not None and fv.unit != cv.unit:
            bad.append(f"unit {fv.unit}, contract {cv.unit}")
        if fv.index is not None and fv.index != cv.index:
            bad.append(f"x index {fv.index}, contract {cv.index}")
        if fv.variability != cv.variability:
            soft.append(f"variability {fv.variability}, contract {cv.variability}")
        if fv.unit is None and cv.type == "Real":
            soft.append("no unit declared")
        if fv.frame is not None and fv.frame != cv.frame:
            soft.append(f"frame {fv.frame!r}, contract {cv.frame!r}")
        if cv.index is not None and fv.index is None:
            soft.append("no state index declared")
        rows.append(Row(cv.name, "mismatch" if bad else "ok", fv, exp, bad + soft))
        problems += [f"{cv.name}: {b}" for b in bad]
        notes += [f"{cv.name}: {s}" for s in soft]
    extra = [v.name for v in fvars if v.name not in contract.BY_NAME]
    for name in extra:
        rows.append(Row(name, "extra", by_name[name], None, ["not in the contract"]))
    if missing:
        problems.insert(0, f"missing from the FMU ({len(missing)}): {', '.join(missing)}")
    if extra:
        notes.insert(0, f"not in the contract ({len(extra)}): {', '.join(extra)}")
    vrs: dict[int, str] = {}
    for v in fvars:
        if v.value_reference in vrs and v.type == by_name[vrs[v.value_reference]].type:
            problems.append(f"valueReference {v.value_reference} shared by {vrs[v.value_reference]} and {v.name}")
        vrs.setdefault(v.value_reference, v.name)
    return Description(str(fmu), model_name, rows, missing, extra, problems, notes)


def format_text(d: Description) -> str:
    head = ("name", "vr", "causality", "variability", "type", "unit", "frame", "x", "status")
    table = [head]
    for r in d.rows:
        f = r.fmu
        if f is None:
            e = r.expected
            table.append((r.name, "-", e["causality"], e["variability"], e["type"], e["unit"], e["frame"],
                          "" if e["index"] is None else str(e["index"]), "MISSING"))
            continue
        status = {"ok": "ok", "mismatch": "MISMATCH: ", "extra": "extra"}[r.status]
        if r.status == "mismatch":
            status += "; ".join(r.issues)
        elif r.status == "ok" and r.issues:
            status += " (" + "; ".join(r.issues) + ")"
        table.append((f.name, str(f.value_reference), f.causality, f.variability, f.type, f.unit or "?",
                      f.frame or "?", "" if f.index is None else str(f.index), status))
    widths = [max(len(row[i]) for row in table) for i in range(len(head) - 1)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row[:-1], widths)) + "  " + row[-1] for row in table]
    n_ok = sum(r.status == "ok" for r in d.rows)
    lines.append("")
    lines.append(f"{d.fmu} (model {d.model_name}): {n_ok} of {len(contract.ALL)} contract variables match, "
                 f"{len(d.missing)} missing, {len(d.extra)} not in the contract")
    lines += [f"problem: {p}" for p in d.problems]
    lines += [f"note: {n}" for n in d.notes[:1]] + ([f"note: {len(d.notes) - 1} more notes (see --json)"]
                                                    if len(d.notes) > 1 else [])
    return "\n".join(lines)
