"""The dependency rules of docs/architecture.md, over the real import graph of the source tree."""
from __future__ import annotations

import re

from mrs import architecture as A


def test_no_import_breaks_the_layer_rules():
    bad = A.violations()
    assert not bad, "imports breaking the rules of mrs/architecture.py:\n" + "\n".join(bad)


def test_no_package_cycles():
    assert A.cycles(A.package_graph()) == []


def test_every_package_is_in_the_rules():
    tops = {p.parent.name for p in A.ROOT.glob("*/__init__.py")}
    assert tops - {"tests", "benchmarks"} <= set(A.PACKAGES), tops - set(A.PACKAGES)


def test_known_crossings_still_exist():
    """An owed crossing that the code no longer has is removed from the list (no stale excuses)."""
    for (rel, mod) in A.KNOWN_CROSSINGS:
        assert any(m == mod for m, _ in A.imports_of(A.ROOT / rel)), (rel, mod)


def test_the_checker_sees_a_forbidden_import(tmp_path, monkeypatch):
    """The rule check itself: a controller module importing the orchestrator is reported."""
    pkg = tmp_path / "controller_service"
    pkg.mkdir()
    (pkg / "bad.py").write_text("def f():\n    from cosim.orchestrator import Orchestrator\n    return true_assembly\n")
    monkeypatch.setattr(A, "ROOT", tmp_path)
    bad = A.violations()
    assert any(re.search(r"bad\.py:2: controller_service may not import cosim\.orchestrator", b) for b in bad), bad
    assert any("truth model (true_assembly)" in b for b in bad), bad


def test_the_dot_graph_matches_the_rules():
    g = A.package_graph()
    for p, deps in g.items():
        assert deps <= A.ALLOWED[p], (p, deps - A.ALLOWED[p])


def test_no_module_or_function_over_the_size_limits():
    big = A.oversized()
    assert not big, ("split at natural steps (conventions: modules < ~500 lines, functions < ~80):\n"
                     + "\n".join(big))


def test_the_size_check_sees_a_long_function_and_a_long_module(tmp_path, monkeypatch):
    pkg = tmp_path / "sweeps"
    pkg.mkdir()
    body = "".join(f"    x{i} = {i}\n" for i in range(A.MAX_FUNCTION_LINES))      # def line + 100 = 101 lines
    (pkg / "long_function.py").write_text("def f():\n" + body + "    return 0\n")
    (pkg / "long_module.py").write_text("x = 0\n" * (A.MAX_MODULE_LINES + 1))
    (pkg / "fine.py").write_text("def g():\n" + "    y = 1\n" * (A.MAX_FUNCTION_LINES - 2) + "    return y\n")
    monkeypatch.setattr(A, "ROOT", tmp_path)
    big = A.oversized()
    assert any(b.startswith("sweeps/long_function.py:1: function f of 102 lines") for b in big), big
    assert any(b.startswith("sweeps/long_module.py:1: module of 601 lines") for b in big), big
    assert not any("fine.py" in b for b in big), big


def test_the_size_check_sees_a_long_c_function_and_a_long_c_file(tmp_path, monkeypatch):
    pkg = tmp_path / "dynamics"
    pkg.mkdir()
    body = "".join(f"    x += {i};\n" for i in range(A.MAX_FUNCTION_LINES))          # from 'static int' to '}': 105 lines
    (pkg / "long.c").write_text("/* a { brace in a comment */\n#define M do { } while (0)\n"
                                "typedef struct { int a; } S;\nstatic const int T[2] = {1, 2};\n"
                                "static int\nf(int x)\n{\n" + body + "    return x;\n}\n"
                                "int g(void) { return '}'; }\n")
    (pkg / "big.h").write_text("int x;\n" * (A.MAX_MODULE_LINES + 1))
    monkeypatch.setattr(A, "ROOT", tmp_path)
    funcs = list(A.c_functions((pkg / "long.c").read_text()))
    assert funcs == [("f", 5, 5 + A.MAX_FUNCTION_LINES + 4), ("g", 5 + A.MAX_FUNCTION_LINES + 5, 5 + A.MAX_FUNCTION_LINES + 5)], funcs
    big = A.oversized()
    assert any(b.startswith("dynamics/long.c:5: C function f of 105 lines") for b in big), big
    assert any(b.startswith("dynamics/big.h:1: C file of 601 lines") for b in big), big
    assert not any(":g " in b or "function g" in b for b in big), big
    monkeypatch.setattr(A, "C_FUNCTION_CEILINGS", {"dynamics/long.c:f": 105})   # held to its length: may not grow
    assert not any("function f" in b for b in A.oversized())
    monkeypatch.setattr(A, "C_FUNCTION_CEILINGS", {"dynamics/long.c:f": 104})
    assert any(b.startswith("dynamics/long.c:5: C function f of 105 lines (limit 104)") for b in A.oversized())
