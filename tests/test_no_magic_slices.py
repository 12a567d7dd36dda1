"""No magic slices outside interfaces/contract.py (conventions.md 4): the controller, the
co-simulation and the FMU index the state, velocity, input and command vectors through the
contract by name (``state_slice``, ``velocity_slice``, ``input_slice``, ``command_slice``,
``named_slices``), never by position.

An ast scan of controller_service/, cosim/ and fmu_plant/ flags
* ``np.arange(...)`` with literal bounds and ``np.r_[...]`` with a literal slice (index sets);
* an integer literal or a literal slice subscripting a layout vector (a name or attribute from
  ``LAYOUT_VECTORS``, the names these packages give x, q, q_dot, u and the FMU inputs z), in any
  position of a tuple index (``X[:, 30:34]``);
* the literal state size 38 (``np.zeros((n, 38))``, ``x.shape != (38,)``).
Component indices of 3-vectors and quaternions (``qe[1:]``, ``f[2]``) are math, not layout, and
are not layout vectors here.
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("controller_service", "cosim", "fmu_plant")

#: names (bare or as an attribute) that hold a state / velocity / input / command vector or a
#: stack of them, or a loop's error stack [e_I, e_P, e_D] (de, dde in aerial._attitude_reference)
LAYOUT_VECTORS = frozenset({"x", "_x", "x0", "xd", "x_prev", "q", "qd", "q_dot", "qd_prev", "X", "z", "u", "u_prev",
                            "_last_u", "de", "dde", "damping", "gen_force", "e1"})
N_X_LITERAL = 38

#: (file, source line fragment) -> why it is not layout. Keep it short.
ALLOWLIST: dict = {}


def _is_int(node) -> bool:
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        node = node.operand
    return isinstance(node, ast.Constant) and type(node.value) is int


def _literal_slice(node) -> bool:
    """A slice whose given bounds are all integer literals (at least one given)."""
    if not isinstance(node, ast.Slice):
        return False
    bounds = [b for b in (node.lower, node.upper) if b is not None]
    return bool(bounds) and all(_is_int(b) for b in bounds)


def _name_of(node) -> str:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return node.attr
    return ""


def _is_np(node, attr: str) -> bool:
    return isinstance(node, ast.Attribute) and node.attr == attr and _name_of(node.value) in ("np", "numpy")


def scan(source: str, filename: str = "<src>") -> list:
    """[(line, message)] of the magic slices in ``source``."""
    found = []
    for node in ast.walk(ast.parse(source, filename)):
        if isinstance(node, ast.Call) and _is_np(node.func, "arange") and node.args \
                and all(_is_int(a) for a in node.args):
            found.append((node.lineno, "np.arange with literal bounds"))
        elif isinstance(node, ast.Subscript):
            idx = node.slice.elts if isinstance(node.slice, ast.Tuple) else [node.slice]
            if _is_np(node.value, "r_"):
                if any(_literal_slice(e) for e in idx):
                    found.append((node.lineno, "np.r_ with a literal slice"))
            elif _name_of(node.value) in LAYOUT_VECTORS and any(_literal_slice(e) or _is_int(e) for e in idx):
                found.append((node.lineno, f"literal index into {_name_of(node.value)}"))
        elif isinstance(node, ast.Constant) and type(node.value) is int and node.value == N_X_LITERAL:
            found.append((node.lineno, f"the literal state size {N_X_LITERAL}"))
    return found


def test_scanner_catches_the_patterns_of_the_issue():
    for src in ("I_DELTA = np.arange(12, 15)", "xi1 = x[30:34]", "de[12:15] = acc", "X = np.zeros((n, 38))",
                "I_FREE = np.r_[0:6, 12:15]", "uf = z[0:4]", "self._c_bfw0[:] = z[7:10]", "a = tr.x[:, 30:34]",
                "u[2] = weight", "loads.damping[0:3] = d", "T = st.u_prev[0:4]"):
        assert scan(src), src
    for src in ("w = 2 * qmul(qconj(xp), xi_r)[1:]", "x[XI1]", "u[U_F]", "np.arange(m)", "f_cmd[0:2]", "qe[1:]"):
        assert not scan(src), src


def test_no_magic_slices_outside_the_contract():
    bad = []
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            rel = f.relative_to(ROOT).as_posix()
            lines = f.read_text().splitlines()
            for line, msg in scan(f.read_text(), rel):
                text = lines[line - 1].strip()
                if not any(rel == af and frag in text for af, frag in ALLOWLIST):
                    bad.append(f"{rel}:{line}: {msg}: {text}")
    assert not bad, "index through interfaces.contract by name:\n" + "\n".join(bad)
