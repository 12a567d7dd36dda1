"""Citations of the model page resolve, and its tables agree with the code's defaults.

docs/model.md describes the plant, the controller and their numbers in numbered sections (1, 2,
2.1 ... 2.5, 3, 3.0, 3.1, 3.2, 4). Code and docs cite them as ``docs/model.md §2.5``, ``model §2.5``,
``§2.5`` or the short ``spec 2.5`` / ``spec section 4`` / ``spec 3.0 rule 1`` (the forms are listed
in the page's introduction). These tests check, over ``docs/*.md``, ``docs/*.json`` (the
exported scenario schema), ``README.md`` and the repository's ``*/*.py``, ``*/*.yaml`` and
``*/*.c`` files:

* every such citation names a section heading of docs/model.md (and, for "rule N" / "item N",
  a numbered rule of that section);
* no file names the former design-notes file or a path outside the repository, nor mentions
  "the spec" without a section;
* every table row of docs/model.md that names a code field (``PlantParams.m_uav``, ...) states
  the field's current default.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "docs" / "model.md"
THIS = Path(__file__).resolve()

_SEC = r"(\d+(?:\.\d+)?)"
# "spec 2.5", "spec's section 4", "Spec 3", "spec 2.1-2.4", "spec 2.1 / 2.5", "spec 3.0 rule 1"
SPEC_RE = re.compile(r"\bspec(?:'s\s+section|\s+section)?\s+" + _SEC
                     + r"((?:\s*[-\u2013/]\s*\d+(?:\.\d+)?)*)"
                     + r"(?:'s)?(?:\s+(?:rule|item)\s+(\d+))?", re.IGNORECASE)
# "docs/model.md §2.5", "model §2.5", "§2.5", "§3.0 rule 1"
SECT_RE = re.compile(r"(\S+\s+)?\u00a7\s*" + _SEC + r"((?:\s*[-\u2013/]\s*\d+(?:\.\d+)?)*)"
                     + r"(?:\s+(?:rule|item)\s+(\d+))?")
# the former design-notes file (assembled so that this file does not match itself) and
# paths outside the repository
FORBIDDEN_RE = re.compile(r"model[-_ ]?spec" + "|" + r"/work/" + "shared" + "|" + r"\.\./" + "shared",
                          re.IGNORECASE)


def _scanned_files() -> list[Path]:
    files = sorted((ROOT / "docs").glob("*.md")) + sorted((ROOT / "docs").glob("*.json")) + [ROOT / "README.md"]
    for pattern in ("*/*.py", "*/*.yaml", "*/*.c"):
        files += sorted(p for p in ROOT.glob(pattern)
                        if not any(part.startswith(".") for part in p.relative_to(ROOT).parts))
    return [p for p in files if p.is_file() and p.resolve() != THIS]


def _around(line: str, m: re.Match, width: int = 40) -> str:
    return line[max(0, m.start() - width):m.end() + width].strip()


def _model_sections() -> dict[str, set[int]]:
    """Section number -> numbers of the rules (numbered list items) in its body."""
    sections: dict[str, set[int]] = {}
    current = None
    for line in MODEL.read_text(encoding="utf-8").splitlines():
        m = re.match(r"^#{2,4}\s+(\d+(?:\.\d+)?)\s", line)
        if m:
            current = m.group(1)
            sections[current] = set()
        elif line.startswith("#"):
            current = None
        elif current is not None:
            r = re.match(r"^(\d+)\.\s", line)
            if r:
                sections[current].add(int(r.group(1)))
    return sections


def _citations(text: str):
    """(line number, cited text, [section numbers], rule or None) for each citation in text."""
    for lineno, line in enumerate(text.splitlines(), 1):
        for m in SPEC_RE.finditer(line):
            secs = [m.group(1)] + re.findall(r"\d+(?:\.\d+)?", m.group(2) or "")
            yield lineno, m.group(0), secs, (int(m.group(3)) if m.group(3) else None)
        for m in SECT_RE.finditer(line):
            before = (m.group(1) or "").strip().lower()
            if before.endswith(".md") and not before.endswith("model.md"):
                continue  # a section of another document
            if before.startswith("paper"):
                continue  # the paper's own sections
            secs = [m.group(2)] + re.findall(r"\d+(?:\.\d+)?", m.group(3) or "")
            yield lineno, m.group(0).strip(), secs, (int(m.group(4)) if m.group(4) else None)


def test_model_page_has_the_numbered_sections():
    sections = _model_sections()
    expected = ["1", "2", "2.1", "2.2", "2.3", "2.4", "2.5", "3", "3.0", "3.1", "3.2", "4"]
    missing = [s for s in expected if s not in sections]
    assert not missing, f"docs/model.md lacks the section heading(s) {missing} (e.g. '## 2.5 Disturbances')"
    assert sections["3.0"] >= {1, 2, 3}, "docs/model.md §3.0 must keep its numbered rules 1-3"


def test_every_citation_resolves_to_a_section_of_the_model_page():
    sections = _model_sections()
    bad = []
    n = 0
    for path in _scanned_files():
        text = path.read_text(encoding="utf-8", errors="replace")
        for lineno, cited, secs, rule in _citations(text):
            n += 1
            rel = path.relative_to(ROOT)
            unknown = [s for s in secs if s not in sections]
            if unknown:
                bad.append(f"{rel}:{lineno}: '{cited}' names section(s) {unknown}, not in docs/model.md")
            elif rule is not None and rule not in sections[secs[-1]]:
                bad.append(f"{rel}:{lineno}: '{cited}' names rule {rule}, but docs/model.md "
                           f"§{secs[-1]} has rules {sorted(sections[secs[-1]]) or 'none'}")
    assert n > 0, "no citation found at all: the patterns no longer match the docs"
    assert not bad, ("citations that do not resolve to docs/model.md (sections: "
                     + ", ".join(sorted(sections)) + "):\n" + "\n".join(bad))


def test_no_file_names_the_old_design_notes_or_paths_outside_the_repository():
    bad = []
    for path in _scanned_files():
        for lineno, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            m = FORBIDDEN_RE.search(line)
            if m:
                bad.append(f"{path.relative_to(ROOT)}:{lineno}: '{m.group(0)}' in '...{_around(line, m)}...'")
    assert not bad, ("these lines name a file outside the repository; cite docs/model.md instead:\n"
                     + "\n".join(bad))


# "the spec's 0.95", "the spec values": a mention of the specification without a section to look up
BARE_RE = re.compile(r"\bspec's\b(?!\s+section\s+\d)|\bthe\s+spec\b(?!'s|\s+section\s+\d|\s+\d)", re.IGNORECASE)


def test_no_mention_of_the_spec_without_a_section():
    """"the spec" alone names no place to read; say what is meant: "docs/model.md §3.0 rule 1",
    "the prototype of docs/model.md §3.0", "the defaults of docs/model.md §2"."""
    bad = []
    for path in _scanned_files():
        for lineno, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            m = BARE_RE.search(line)
            if m:
                bad.append(f"{path.relative_to(ROOT)}:{lineno}: '{m.group(0)}' in '...{_around(line, m)}...'")
    assert not bad, ("these lines mention the spec without a section of docs/model.md (generated files: "
                     "fix their generator):\n" + "\n".join(bad))


# ----------------------------------------------------------------------------- the numbers
_FIELD_RE = re.compile(r"`(PlantParams|ControllerParams|HarmonicAmplitudes|HarmonicConfig)\.(\w+)(\(\))?`")
_NUM_RE = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?:e-?\d+)?(?![\w.])")


def _defaults():
    from controller_service.aerial import ControllerParams
    from dynamics.modules import PlantParams
    from scenarios.schema import HarmonicAmplitudes, HarmonicConfig
    return {"PlantParams": PlantParams(), "ControllerParams": ControllerParams(),
            "HarmonicAmplitudes": HarmonicAmplitudes(), "HarmonicConfig": HarmonicConfig()}


def _flatten(v) -> list:
    if isinstance(v, (list, tuple, np.ndarray)):
        return [e for x in v for e in _flatten(x)]
    return [v]


def _table_rows():
    """(line number, value cells text, [(class, field, call)]) of model-page rows naming code fields."""
    for lineno, line in enumerate(MODEL.read_text(encoding="utf-8").splitlines(), 1):
        if not line.startswith("|"):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        fields = _FIELD_RE.findall(cells[-1])
        if fields:
            yield lineno, " ".join(cells[1:-1]), fields


def test_model_page_tables_state_the_code_defaults():
    defaults = _defaults()
    bad = []
    rows = 0
    for lineno, value_text, fields in _table_rows():
        rows += 1
        code = []
        for cls, name, call in fields:
            v = getattr(defaults[cls], name)
            code += _flatten(v() if call else v)
        spans = re.findall(r"`([^`]*)`", value_text)
        where = f"docs/model.md:{lineno}: " + ", ".join(f"{c}.{f}{p}" for c, f, p in fields)
        if all(isinstance(v, str) for v in code):
            if [s.strip() for s in spans[:len(code)]] != code:
                bad.append(f"{where}: the page says {spans[:len(code)]}, the code {code}")
            continue
        doc = [float(x) for s in spans for x in _NUM_RE.findall(s)]
        num = [float(v) for v in code]
        if len(doc) != len(num) or not np.allclose(doc, num, rtol=1e-9, atol=0.0):
            bad.append(f"{where}: the page says {doc}, the code's default is {num}")
    assert rows >= 30, f"only {rows} table rows of docs/model.md name a code field"
    assert not bad, "docs/model.md disagrees with the code's defaults:\n" + "\n".join(bad)


@pytest.mark.parametrize("text, expected", [
    ("see spec 2.5 and the spec's section 4", [["2.5"], ["4"]]),
    ("the spec's 20 ms filter; spec 3's gains", [["3"]]),
    ("(spec 2.1-2.4), spec 3.0 rule 1", [["2.1", "2.4"], ["3.0"]]),
    ("docs/model.md §3.0 rule 2; controller.md §4", [["3.0"]]),
])
def test_citation_patterns(text, expected):
    assert [secs for _, _, secs, _ in _citations(text)] == expected
