"""The rules of the house: which package may import which (docs/architecture.md).

Layers, lowest first; a package imports only packages listed for it in :data:`ALLOWED`:

    dynamics            rigid-body modules, assembly, kernels (the ground floor)
    interfaces          the contract: variables, controller options, protocol ids, dialect, codec, link, tlog
    scenarios           scenario schema and files, disturbances, link faults (descriptions, no running)
    controller_service  the control laws and the MAVLink service (no plant, no truth model, no orchestration)
    fmu_plant           the plant as an FMU
    cosim               the orchestrator (HIL) and the in-process loops
    sweeps, inspection  sweeps and reports on Dask; MAVLink log inspection
    mrs                 the command line

Orchestration reaches the controller only through the link, or through a law's public step in the
in-process loops (:data:`LAW_USERS`). The controller never touches the truth model
(:data:`TRUTH_NAMES`). ``python -m mrs.architecture`` prints the package graph as Graphviz DOT.
"""
from __future__ import annotations

import ast
import re
import sys
from pathlib import Path
from typing import Iterator

ROOT = Path(__file__).resolve().parents[1]

#: package -> the project packages it may import
ALLOWED: dict[str, frozenset] = {
    "dynamics": frozenset(),
    "interfaces": frozenset({"dynamics"}),  # dynamics.native_build, _native: the wire library's build table and loader
    "scenarios": frozenset({"interfaces"}),
    "controller_service": frozenset({"dynamics", "interfaces", "scenarios"}),
    "fmu_plant": frozenset({"dynamics", "interfaces"}),
    "cosim": frozenset({"dynamics", "interfaces", "scenarios", "fmu_plant", "controller_service"}),
    "sweeps": frozenset({"dynamics", "interfaces", "scenarios", "fmu_plant", "cosim"}),
    "inspection": frozenset({"interfaces"}),
    "mrs": frozenset({"dynamics", "interfaces", "scenarios", "controller_service", "fmu_plant", "cosim", "sweeps",
                      "inspection"}),
}
PACKAGES = tuple(ALLOWED)

#: The orchestration modules that may import the controller, and what: the in-process loops step a
#: law directly (its public step, and the service's mapping of its flags onto the status bits).
LAW_USERS: dict[str, frozenset] = {
    "cosim/closed_loop.py": frozenset({"controller_service.aerial", "controller_service.laws"}),
    "cosim/arm_loop.py": frozenset({"controller_service.arm"}),
    "cosim/runner.py": frozenset({"controller_service.service", "controller_service.reference"}),
}
#: Crossings that are known and owed (module -> imported module), each with its reason. Empty is the goal.
KNOWN_CROSSINGS: dict[tuple[str, str], str] = {}
#: Names of the truth model that the controller package must not use.
TRUTH_NAMES = frozenset({"true_assembly", "theta_true"})


def module_files(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def imports_of(path: Path) -> Iterator[tuple[str, int]]:
    """Every project module ``path`` imports (module level or inside functions): (dotted name, line)."""
    tree = ast.parse(path.read_text(), str(path))
    pkg = path.relative_to(ROOT).parts[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-node.level])
                mod = f"{base}.{node.module}" if node.module else base
            else:
                mod = node.module or ""
            if mod == pkg or (node.level and not node.module):
                for a in node.names:        # from . import x / from pkg import module
                    yield f"{mod}.{a.name}", node.lineno
            else:
                yield mod, node.lineno


def violations() -> list[str]:
    """Every import that breaks a rule, as 'file:line: what' (empty when the house is in order)."""
    out: list[str] = []
    for pkg in PACKAGES:
        for f in module_files(pkg):
            rel = f.relative_to(ROOT).as_posix()
            for mod, line in imports_of(f):
                top = mod.split(".")[0]
                if top not in ALLOWED or top == pkg:
                    continue
                if top not in ALLOWED[pkg]:
                    out.append(f"{rel}:{line}: {pkg} may not import {mod}")
                elif top == "controller_service" and pkg in ("cosim", "sweeps") and \
                        mod not in LAW_USERS.get(rel, ()) and (rel, mod) not in KNOWN_CROSSINGS:
                    out.append(f"{rel}:{line}: orchestration reaches the controller only through the link or a "
                               f"law's public step in the in-process loops, not {mod}")
    out += _truth_uses()
    return out


def _truth_uses() -> list[str]:
    out = []
    for f in module_files("controller_service"):
        tree = ast.parse(f.read_text(), str(f))
        for node in ast.walk(tree):
            name = node.id if isinstance(node, ast.Name) else node.attr if isinstance(node, ast.Attribute) else \
                node.name if isinstance(node, ast.alias) else None
            if name in TRUTH_NAMES:
                out.append(f"{f.relative_to(ROOT).as_posix()}:{node.lineno}: the controller uses the truth model ({name})")
            if isinstance(node, ast.keyword) and node.arg == "truth" and \
                    isinstance(node.value, ast.Constant) and node.value.value is True:
                out.append(f"{f.relative_to(ROOT).as_posix()}:{node.lineno}: the controller builds the truth model (truth=True)")
    return out


#: Size limits checked by :func:`oversized` (tests/test_architecture.py): the conventions ask for modules
#: under ~500 lines and functions under ~80, split at natural steps; these are those with headroom, so
#: that the test fails only on real growth, not on an ordinary edit.
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 100
#: Folders of Python outside the packages that the size limits also cover (tests are exempt).
SIZED_EXTRA = ("benchmarks",)


#: C functions allowed over the function limit, with their length: each may not grow, and leaves
#: this table when it is split (empty: the compiled law's step_ua, loop_law and composite_term were
#: split at their steps).
C_FUNCTION_CEILINGS: dict[str, int] = {}


def c_functions(text: str) -> Iterator[tuple[str, int, int]]:
    """Function definitions of C source ``text``: (name, first line, last line), the first line being
    the line where the definition's declaration starts (as Python's ``def``). A brace-depth scan with
    comments, strings and preprocessor lines blanked; a top-level brace after ``)`` opens a function
    (struct bodies, initialisers and ``do { } while`` macros do not)."""
    code = re.sub(r"/\*.*?\*/|//[^\n]*|\"(?:\\.|[^\"\\\n])*\"|'(?:\\.|[^'\\\n])*'",
                  lambda m: re.sub(r"[^\n]", " ", m.group(0)), text, flags=re.S)
    code = re.sub(r"^[ \t]*#(?:[^\n]*\\\n)*[^\n]*", lambda m: re.sub(r"[^\n]", " ", m.group(0)), code, flags=re.M)
    depth, start, head, name, line = 0, None, "", None, 1
    for ch in code:
        if ch == "\n":
            line += 1
        if depth == 0:
            if ch in ";}":
                start, head = None, ""
                continue
            if ch == "{":
                m = re.search(r"(\w+)\s*\(.*\)\s*$", head, re.S)
                name = m.group(1) if m else None
                depth = 1
                continue
            if not ch.isspace() and start is None:
                start = line
            head += ch
        elif ch == "{":
            depth += 1
        elif ch == "}":
            depth -= 1
            if depth == 0:
                if name is not None and start is not None:
                    yield name, start, line
                start, head, name = None, "", None


def c_sources(package: str) -> list[Path]:
    return sorted(p for ext in ("*.c", "*.h") for p in (ROOT / package).rglob(ext))


def oversized(max_module: int = MAX_MODULE_LINES, max_function: int = MAX_FUNCTION_LINES) -> list[str]:
    """Every module over ``max_module`` lines and every function (or method) over ``max_function``
    lines (``def`` to its last line, decorators excluded), as 'file:line: what', in the packages and
    :data:`SIZED_EXTRA`; the same for the packages' C sources (:func:`c_functions`; the functions of
    :data:`C_FUNCTION_CEILINGS` are held to their length there instead)."""
    c_files = [f for top in PACKAGES for f in c_sources(top)]
    py_files = [f for top in PACKAGES + SIZED_EXTRA for f in module_files(top)]
    return (_oversized_in(c_files, "C file", "C function", lambda text, rel: c_functions(text),
                          max_module, max_function)
            + _oversized_in(py_files, "module", "function", _py_functions, max_module, max_function))


def _py_functions(text: str, rel: str) -> Iterator[tuple[str, int, int]]:
    """Functions and methods of Python source ``text``: (name, ``def`` line, last line)."""
    for node in ast.walk(ast.parse(text, rel)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node.name, node.lineno, node.end_lineno


def _oversized_in(files, file_kind: str, function_kind: str, functions, max_module: int,
                  max_function: int) -> list[str]:
    """The size report of :func:`oversized` for ``files``; ``functions(text, rel)`` yields a file's
    (name, first line, last line)."""
    out: list[str] = []
    for f in files:
        rel = f.relative_to(ROOT).as_posix()
        text = f.read_text()
        n = text.count("\n")
        if n > max_module:
            out.append(f"{rel}:1: {file_kind} of {n} lines (limit {max_module})")
        for name, first, last in functions(text, rel):
            limit = C_FUNCTION_CEILINGS.get(f"{rel}:{name}", max_function)
            if last - first + 1 > limit:
                out.append(f"{rel}:{first}: {function_kind} {name} of {last - first + 1} lines (limit {limit})")
    return out


def package_graph() -> dict[str, set]:
    """package -> the project packages it imports (as the code is)."""
    g: dict[str, set] = {p: set() for p in PACKAGES}
    for pkg in PACKAGES:
        for f in module_files(pkg):
            for mod, _ in imports_of(f):
                top = mod.split(".")[0]
                if top in g and top != pkg:
                    g[pkg].add(top)
    return g


def cycles(g: dict[str, set]) -> list[list[str]]:
    """Elementary cycles found by a depth-first search (each reported once by its smallest node)."""
    found = []

    def dfs(start, node, path):
        for nxt in sorted(g[node]):
            if nxt == start:
                found.append(path + [start])
            elif nxt > start and nxt not in path:
                dfs(start, nxt, path + [nxt])
    for s in sorted(g):
        dfs(s, s, [s])
    return found


def dot() -> str:
    g = package_graph()
    lines = ["digraph mrs_cosim {", "  rankdir=BT; node [shape=box, fontname=Helvetica];"]
    for p in PACKAGES:
        for q in sorted(g[p]):
            lines.append(f'  "{p}" -> "{q}";')
    return "\n".join(lines + ["}"]) + "\n"


#: Drawing rows of :func:`plot`, lowest layer first.
LAYERS = (("dynamics",), ("interfaces",), ("scenarios", "fmu_plant"), ("controller_service",), ("cosim",),
          ("sweeps", "inspection"))
_X = {"dynamics": 0.5, "interfaces": 0.5, "scenarios": 0.2, "fmu_plant": 0.8, "controller_service": 0.35, "cosim": 0.6,
      "sweeps": 0.45, "inspection": 0.85}


def plot(path: Path) -> Path:
    """The package graph as the code is, drawn in :data:`LAYERS` (docs/figures/architecture.png)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pos = {p: (_X[p], i) for i, row in enumerate(LAYERS) for p in row}
    g = package_graph()
    g.pop("mrs", None)     # the command line imports every package's subcommand (by name)
    fig, ax = plt.subplots(figsize=(8, 7))
    for p, deps in g.items():
        for q in deps:
            (x0, y0), (x1, y1) = pos[p], pos[q]
            bend = 0.0 if abs(x1 - x0) > 0.05 else 0.4   # a straight drop would run through the boxes between
            ax.annotate("", xy=(x1, y1 + 0.18), xytext=(x0, y0 - 0.18),
                        arrowprops=dict(arrowstyle="->", color="0.55", lw=0.8, shrinkA=2, shrinkB=2,
                                        connectionstyle=f"arc3,rad={bend}"))
    for p, (x, y) in pos.items():
        ax.text(x, y, p, ha="center", va="center", fontsize=11,
                bbox=dict(boxstyle="round,pad=0.4", fc="#e8eef7", ec="#3b5b8c"))
    ax.set_xlim(-0.05, 1.05)
    ax.set_ylim(-0.6, len(LAYERS) - 0.4)
    ax.axis("off")
    ax.set_title("mrs-cosim packages: an arrow is 'imports' (from the code: python -m mrs.architecture --png);\n"
                 "mrs, the command line, sits above and imports each package's subcommand",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


if __name__ == "__main__":   # pragma: no cover
    if sys.argv[1:2] == ["--png"]:
        print(plot(Path(sys.argv[2])))
    else:
        sys.stdout.write(dot())
