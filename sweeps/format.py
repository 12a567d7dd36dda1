"""Formatting helpers shared by the sweep report and the reproduction report (numbers, Markdown tables, matplotlib)."""
from __future__ import annotations
import json
import math
from pathlib import Path
from typing import Any, Optional
import numpy as np


ROOT = Path(__file__).resolve().parents[1]


def _f(v: Any, nd: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if not math.isfinite(v):
            return "-"
        if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5):
            return f"{v:.{nd}g}"
        return f"{v:.{nd}g}" if abs(v) < 1 else f"{v:.{max(nd, len(str(int(abs(v)))))}g}"
    return str(v)


def _num(v: Any) -> float:
    try:
        f = float(v)
        return f if math.isfinite(f) else math.nan
    except (TypeError, ValueError):
        return math.nan


def _md_table(header: list, rows: list) -> str:
    def esc(s: Any) -> str:
        return str(s).replace("|", "\\|").replace("\n", " ")
    out = ["| " + " | ".join(esc(h) for h in header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _read_json(p: Path) -> Optional[dict]:
    try:
        return json.loads(Path(p).read_text())
    except (OSError, ValueError):
        return None


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _value_label(v: Any) -> str:
    return json.dumps(v) if isinstance(v, (list, dict)) else str(v)


def _pct(vals: list) -> str:
    """The median and the 10-90 % band of the finite values: "p50 [p10, p90]" ("-" when none)."""
    import numpy as np

    v = [x for x in vals if math.isfinite(x)]
    if not v:
        return "-"
    p10, p50, p90 = np.percentile(v, [10, 50, 90])
    return f"{_f(p50)} [{_f(p10)}, {_f(p90)}]"
