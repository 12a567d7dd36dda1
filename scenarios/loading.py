"""Reading scenario files: YAML with line numbers and limits (no aliases, size), dotted overrides, every problem collected and raised once as ScenarioError (conventions 8-9)."""
from __future__ import annotations
import copy
import difflib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Iterable, Optional, Union, get_args, get_origin
from pydantic import BaseModel, ValidationError

from .fields import Loc
from .sections import Scenario


@dataclass(frozen=True)
class Problem:
    """One validation problem: where (file, 1-based line, dotted key path) and what."""

    file: str
    line: Optional[int]
    path: str
    message: str
    override: Optional[str] = None  # the override key that caused it, if any

    def __str__(self) -> str:
        where = self.file if self.line is None else f"{self.file}:{self.line}"
        if self.override is not None:
            where += f": override {self.override}"
        return f"{where}: {self.path}: {self.message}" if self.path else f"{where}: {self.message}"


class ScenarioError(ValueError):
    """A scenario (or sweep) file is invalid. ``problems`` holds every problem found."""

    def __init__(self, problems: Iterable[Problem]):
        self.problems: list[Problem] = list(problems)
        super().__init__("\n".join(str(p) for p in self.problems))


# ----------------------------------------------------------------------------------------------
# YAML with line numbers
# ----------------------------------------------------------------------------------------------
def _plain(node: Any, path: Loc, lines: dict[Loc, int]) -> Any:
    """Convert a ruamel round-trip tree to plain Python, recording each node's 1-based line."""
    from ruamel.yaml.comments import CommentedMap, CommentedSeq

    if isinstance(node, CommentedMap):
        out = {}
        for k in node:
            try:
                lines[path + (k,)] = node.lc.key(k)[0] + 1
            except (KeyError, TypeError, AttributeError):  # merged keys have no own position
                lines[path + (k,)] = lines.get(path, 1)
            out[_scalar(k)] = _plain(node[k], path + (k,), lines)
        return out
    if isinstance(node, CommentedSeq):
        out_l = []
        for i, item in enumerate(node):
            try:
                lines[path + (i,)] = node.lc.item(i)[0] + 1
            except (KeyError, TypeError, AttributeError):
                lines[path + (i,)] = lines.get(path, 1)
            out_l.append(_plain(item, path + (i,), lines))
        return out_l
    return _scalar(node)


def _scalar(x: Any) -> Any:
    """Plain Python scalar (ruamel's ScalarFloat etc. and numpy scalars unwrapped)."""
    if isinstance(x, bool):
        return bool(x)
    if type(x).__name__ == "ScalarBoolean":
        return bool(x)
    if isinstance(x, int):
        return int(x)
    if isinstance(x, float):
        return float(x)
    if isinstance(x, str):
        return str(x)
    if hasattr(x, "item") and type(x).__module__ == "numpy":
        return x.item()
    return x


def _plain_value(x: Any) -> Any:
    """Plain copy of an override value (tuples become lists, numpy scalars Python scalars)."""
    if isinstance(x, dict):
        return {_scalar(k): _plain_value(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain_value(v) for v in x]
    if hasattr(x, "tolist") and type(x).__module__ == "numpy":
        return _plain_value(x.tolist())
    return copy.deepcopy(_scalar(x))


def read_yaml(text: str, filename: str) -> tuple[Any, dict[Loc, int]]:
    """Parse YAML (ruamel round-trip) into plain data and a {key path: line} map.

    Raises ScenarioError ``FILE:LINE: YAML syntax error: ...`` for malformed YAML (including
    duplicate keys).
    """
    from ruamel.yaml import YAML
    from ruamel.yaml.error import MarkedYAMLError, YAMLError

    _refuse_aliases(text, filename)
    yaml = YAML(typ="rt")
    try:
        tree = yaml.load(text)
    except MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        line = mark.line + 1 if mark is not None else None
        what = " ".join(s for s in (e.context, e.problem) if s)
        raise ScenarioError([Problem(filename, line, "", f"YAML syntax error: {what}")]) from None
    except YAMLError as e:
        raise ScenarioError([Problem(filename, None, "", f"YAML error: {e}")]) from None
    lines: dict[Loc, int] = {}
    root_line = getattr(getattr(tree, "lc", None), "line", None)
    lines[()] = (root_line + 1) if isinstance(root_line, int) else 1
    return _plain(tree, (), lines), lines


#: Largest scenario (or sweep) text read (bytes): a scenario is a page of keys.
MAX_TEXT_BYTES = 1 << 20


def _refuse_aliases(text: str, filename: str) -> None:
    """Refuse YAML aliases (``*name``) before anything is built: a few lines of nested aliases
    (a "billion laughs" file) expand to gigabytes. Scenario files have no use for them. The event
    stream is read without building nodes, so this costs time linear in the text."""
    from ruamel.yaml import YAML
    from ruamel.yaml.error import YAMLError
    from ruamel.yaml.events import AliasEvent

    if len(text) > MAX_TEXT_BYTES:
        raise ScenarioError([Problem(filename, None, "", f"the file has {len(text)} characters; a scenario "
                                                           f"file may have at most {MAX_TEXT_BYTES}")])
    try:
        for ev in YAML(typ="rt").parse(text):
            if isinstance(ev, AliasEvent):
                line = ev.start_mark.line + 1 if ev.start_mark is not None else None
                raise ScenarioError([Problem(filename, line, "", f"YAML alias *{ev.anchor} is not allowed in "
                                                                 f"scenario files (write the value out)")])
    except YAMLError:
        return   # a syntax error: the loader reports it with its line


# ----------------------------------------------------------------------------------------------
# overrides
# ----------------------------------------------------------------------------------------------
def _split_key(key: str) -> Optional[Loc]:
    if not isinstance(key, str) or not key or any(p == "" for p in key.split(".")):
        return None
    return tuple(int(p) if p.isdigit() else p for p in key.split("."))


def _default_at(model: Optional[type[BaseModel]], path: Loc) -> Any:
    """The model's default value (plain data) at a key path, or None."""
    value: Any = None
    tp: Any = model
    for seg in path:
        tp = _strip_type(tp)
        if isinstance(value, BaseModel):
            value = value.model_dump()
        if isinstance(tp, type) and issubclass(tp, BaseModel) and isinstance(seg, str) and seg in tp.model_fields:
            f = tp.model_fields[seg]
            value = f.get_default(call_default_factory=True) if value is None else value.get(seg)
            tp = f.annotation
        elif isinstance(value, list) and isinstance(seg, int) and seg < len(value):
            value, tp = value[seg], None
        else:
            return None
    if isinstance(value, BaseModel):
        value = value.model_dump()
    return copy.deepcopy(value) if isinstance(value, (dict, list)) else None


def apply_overrides(data: Any, overrides: Optional[dict[str, Any]],
                    model: Optional[type[BaseModel]] = None) -> tuple[Any, dict[Loc, str], list[tuple[str, str]]]:
    """Apply dotted-key overrides to a (copied) plain data tree.

    Returns (new data, {key path: override key}, [(override key, problem)]) where a problem is a
    key that cannot be applied (malformed, or it walks through a scalar / off a list).
    Missing intermediate nodes are created: a list from ``model``'s default (so
    ``controller.k.1`` edits the default k), anything else as an empty mapping. Integer segments index
    lists (``controller.k.0``).
    """
    data = copy.deepcopy(data)
    applied: dict[Loc, str] = {}
    problems: list[tuple[str, str]] = []
    for key, value in (overrides or {}).items():
        path = _split_key(key)
        if path is None:
            problems.append((str(key), "malformed override key (use dotted keys, e.g. 'controller.c_w')"))
            continue
        if not isinstance(data, dict):
            problems.append((key, "the document is not a mapping"))
            continue
        cur: Any = data
        ok = True
        for i, seg in enumerate(path):
            last = i == len(path) - 1
            where = ".".join(str(s) for s in path[:i]) or "the scenario"
            if isinstance(cur, dict):
                if isinstance(seg, int) and seg not in cur:
                    seg = str(seg)
                if last:
                    cur[seg] = _plain_value(value)
                else:
                    if seg not in cur:
                        default = _default_at(model, path[:i + 1])
                        cur[seg] = default if isinstance(default, list) else {}
                    cur = cur[seg]
            elif isinstance(cur, list) and isinstance(seg, int):
                if seg >= len(cur):
                    problems.append((key, f"index {seg} is out of range: {where} has {len(cur)} items"))
                    ok = False
                    break
                if last:
                    cur[seg] = _plain_value(value)
                else:
                    cur = cur[seg]
            else:
                problems.append((key, f"cannot set this key: {where} is a {type(cur).__name__}, not a mapping"))
                ok = False
                break
        if ok:
            applied[path] = key
    return data, applied, problems


def parse_override(text: str) -> tuple[str, Any]:
    """``"controller.c_w=0.2"`` -> ``("controller.c_w", 0.2)``; the value is parsed as YAML."""
    from ruamel.yaml import YAML

    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ValueError(f"override {text!r} must look like KEY=VALUE, e.g. controller.c_w=0.2")
    try:
        _refuse_aliases(raw, f"override {key.strip()}")
    except ScenarioError as exc:
        raise ValueError(str(exc)) from None
    value = YAML(typ="safe", pure=True).load(raw) if raw.strip() else ""
    return key.strip(), _plain_value(value)


# ----------------------------------------------------------------------------------------------
# pydantic errors -> problems
# ----------------------------------------------------------------------------------------------
def _strip_type(tp: Any) -> Any:
    while True:
        origin = get_origin(tp)
        if origin is Annotated:
            tp = get_args(tp)[0]
        elif origin is Union:
            args = [a for a in get_args(tp) if a is not type(None)]
            if len(args) != 1:
                return tp
            tp = args[0]
        else:
            return tp


def _type_at(root: type[BaseModel], loc: Loc) -> Any:
    tp: Any = root
    for seg in loc:
        tp = _strip_type(tp)
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            field = tp.model_fields.get(seg) if isinstance(seg, str) else None
            if field is None:
                return None
            tp = field.annotation
        elif get_origin(tp) in (list, tuple):
            tp = get_args(tp)[0]
        elif get_origin(tp) is dict:
            tp = get_args(tp)[1]
        else:
            return None
    return _strip_type(tp)


def _hint(word: Any, options: list[str]) -> str:
    close = difflib.get_close_matches(str(word), options, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _message(err: dict, loc: Loc, root: type[BaseModel]) -> str:
    kind = err["type"]
    inp = err.get("input")
    if kind == "extra_forbidden":
        model = _type_at(root, loc[:-1])
        fields = list(model.model_fields) if isinstance(model, type) and issubclass(model, BaseModel) else []
        hint = _hint(loc[-1], fields)
        return f"unknown key{hint}" if hint else f"unknown key; allowed: {', '.join(fields)}"
    if kind == "missing":
        return "required key is missing"
    if kind == "literal_error":
        options = re.findall(r"'([^']*)'", err.get("ctx", {}).get("expected", ""))
        hint = _hint(inp, options)
        if err["loc"] and err["loc"][-1] == "[key]":
            listing = f"; expected one of: {', '.join(options)}" if len(options) <= 8 else \
                " (see interfaces/contract.py for the valid names)"
            return f"unknown name {inp!r}{hint}{listing if not hint else ''}"
        return f"{err['msg']}, got {inp!r}{hint}"
    msg = err["msg"]
    if kind == "mrs_check":
        return msg
    if not isinstance(inp, (dict, list)) and kind not in ("union_tag_not_found",):
        msg += f", got {inp!r}"
    return msg


def _normalise_loc(err: dict) -> Loc:
    loc = tuple(s for s in err["loc"] if not (isinstance(s, str) and (s == "[key]" or (s.startswith("<") and s.endswith(">")))))
    at = (err.get("ctx") or {}).get("at")
    return loc + tuple(at) if at else loc


def _line_for(loc: Loc, lines: dict[Loc, int]) -> Optional[int]:
    for n in range(len(loc), -1, -1):
        if loc[:n] in lines:
            return lines[loc[:n]]
    return None


def _dotted(loc: Loc) -> str:
    return ".".join(str(s) for s in loc)


def _file_problem_keys(model: type[BaseModel], data: Any, filename: str, lines: dict[Loc, int]) -> set[tuple[str, str]]:
    """(path, message) of the problems the file has without any override."""
    try:
        validate_with_lines(model, data, filename, lines)
    except ScenarioError as e:
        return {(p.path, p.message) for p in e.problems}
    return set()


def validate_with_lines(model: type[BaseModel], data: Any, filename: str, lines: dict[Loc, int],
                        overrides: Optional[dict[str, Any]] = None) -> BaseModel:
    """Apply ``overrides`` to ``data``, validate with ``model`` and raise one ScenarioError
    listing every problem (file line, or the override key that caused it)."""
    if data is None:
        raise ScenarioError([Problem(filename, 1, "", "the file is empty (expected a mapping of keys)")])
    if not isinstance(data, dict):
        raise ScenarioError([Problem(filename, lines.get((), 1), "",
                                     f"the file must be a mapping of keys, not a {type(data).__name__}")])
    original = data
    data, applied, override_problems = apply_overrides(data, overrides, model)
    problems = [Problem(filename, None, key, msg, override=key) for key, msg in override_problems]
    try:
        result = model.model_validate(data)
    except ValidationError as e:
        found: list[tuple[int, int, Problem]] = []
        for order, err in enumerate(e.errors()):
            loc = _normalise_loc(err)
            message = _message(err, loc, model)
            over = None
            for opath, okey in sorted(applied.items(), key=lambda kv: -len(kv[0])):
                # the error is inside the overridden value, or at a node the override created
                if loc[:len(opath)] == opath or (opath[:len(loc)] == loc and loc not in lines):
                    over = okey
                    break
            line = None if over is not None else _line_for(loc, lines)
            found.append((line or 0, order, Problem(filename, line, _dotted(loc), message, override=over)))
        if applied and any(p.override is None for *_, p in found):
            # A cross-field check can fail at a file location because of an override (e.g.
            # law: adaptive_pid overridden while the file sets c_w): blame all the overrides.
            in_file = _file_problem_keys(model, original, filename, lines)
            blame = ", ".join(applied.values())
            found = [(ln, o, p if p.override is not None or (p.path, p.message) in in_file
                      else Problem(p.file, p.line, p.path, p.message, override=blame))
                     for ln, o, p in found]
        found.sort(key=lambda t: (t[2].override is not None, t[0], t[1]))
        problems.extend(p for *_, p in found)
        raise ScenarioError(problems) from None
    if problems:
        raise ScenarioError(problems)
    return result


def parse_scenario(text: str, filename: str = "<string>", overrides: Optional[dict[str, Any]] = None) -> Scenario:
    """Validate scenario YAML text; see :func:`load_scenario`."""
    data, lines = read_yaml(text, filename)
    return validate_with_lines(Scenario, data, filename, lines, overrides)  # type: ignore[return-value]


def read_text_file(path: Union[str, Path]) -> str:
    """The text of a scenario or sweep file, or ScenarioError naming the file: unreadable, larger
    than MAX_TEXT_BYTES, not UTF-8, or binary (NUL bytes)."""
    filename = str(path)
    try:
        size = Path(path).stat().st_size
        if size > MAX_TEXT_BYTES:
            raise ScenarioError([Problem(filename, None, "", f"the file has {size} bytes; a scenario file may have "
                                                               f"at most {MAX_TEXT_BYTES}")])
        text = Path(path).read_bytes().decode("utf-8")
    except OSError as e:
        raise ScenarioError([Problem(filename, None, "", f"cannot read the file: {e.strerror or e}")]) from None
    except UnicodeDecodeError as e:
        raise ScenarioError([Problem(filename, None, "", f"not a UTF-8 text file (byte {e.start}: "
                                                           f"0x{e.object[e.start]:02x}); is it a scenario YAML?")]) from None
    if "\x00" in text:
        raise ScenarioError([Problem(filename, None, "", "not a text file (it holds NUL bytes); is it a scenario YAML?")])
    return text


def load_scenario(path: Union[str, Path], overrides: Optional[dict[str, Any]] = None) -> Scenario:
    """Load and validate a scenario file.

    ``overrides`` maps dotted keys to values, e.g. ``{"controller.c_w": 0.2, "duration_s": 2}``,
    applied before validation (so they are validated exactly like the file; a problem names the
    override key). Raises ScenarioError listing every problem as ``FILE:LINE: key.path: message``.
    """
    filename = str(path)
    text = read_text_file(path)
    scn = parse_scenario(text, filename, overrides)
    scn._source_dir = str(Path(path).resolve().parent)
    return scn
