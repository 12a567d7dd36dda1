"""docs/BENCHMARK.md and its figure from the stress data alone (``mrs bench report``).

Input: ``runs.csv`` and ``manifest.json`` of ``mrs bench stress`` (sweeps/stress.py). Output: the
markdown (:func:`render`, a pure function of the data, so tests/test_benchmark_report.py can check
that the committed file equals it) and ``benchmark/pass_levels.png`` beside it.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from .stress import read_rows

FIGURE = "benchmark/pass_levels.png"
_TITLES = {"payload_mass": "payload mass", "disturbance_scale": "disturbance scale",
           "delay_periods": "one-way link delay", "message_loss": "message loss"}


def _f(v, nd: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{nd}g}"


def _level(v, unit: str) -> str:
    if unit == "1":
        return f"{100 * v:.0f} %"
    if unit == "periods":
        return f"{v:.0f}"
    return f"{v:g}"


def pass_levels(rows: list[dict], manifest: dict) -> dict:
    """(law, stress) -> (last passing level or None, first failing row or None)."""
    out = {}
    for law in manifest["laws"]:
        for s in manifest["stresses"]:
            chain = [r for r in rows if r["law"] == law and r["stress"] == s["name"]]
            passed = [r["level"] for r in chain if r["pass"]]
            failed = next((r for r in chain if not r["pass"]), None)
            out[law, s["name"]] = (max(passed) if passed else None, failed)
    return out


def _pass_table(levels: dict, manifest: dict) -> list[str]:
    heads = [f"{_TITLES.get(s['name'], s['name'])} [{'%' if s['unit'] == '1' else s['unit']}]"
             for s in manifest["stresses"]]
    lines = ["| law | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
    for law in manifest["laws"]:
        cells = []
        for s in manifest["stresses"]:
            best, failed = levels[law, s["name"]]
            top = s["levels"][-1]
            if failed is None and best is not None:
                cells.append(f"**{_level(best, s['unit'])}** (all pass)")
            elif best is None:
                cells.append(f"none (fails at {_level(s['levels'][0], s['unit'])})")
            else:
                cells.append(f"**{_level(best, s['unit'])}** (fails at {_level(failed['level'], s['unit'])})")
            del top
        lines.append(f"| {law} | " + " | ".join(cells) + " |")
    return lines


def _torque_criterion(c: dict) -> str:
    """The joint torque criterion as the data's manifest records it (sweeps/stress.py)."""
    lim = c["joint_torque_limit_Nm"]
    if "torque_limited_share" not in c:     # data recorded before the law clipped its torques
        return (f"a commanded joint torque above {lim:g} N m at any time. The limit is the actuator limit of "
                "the paper's Fig 5, a choice.")
    share = c["torque_limited_share"]
    when = "in any sample" if share == 0 else f"in more than {100 * share:g} % of the samples"
    return (f"joint torques clamped at the {lim:g} N m actuator limit {when} of the metrics window (the law "
            "demanded more than the actuator gives after the start). The limit is the paper's Fig 5 envelope, "
            "a choice; the law clips each joint torque to it and freezes its integrals and estimate while "
            "it does (controller.joint_torque_limit), so the plant never sees more, and the largest applied "
            "torque (the baseline table) is at most the limit.")


def _baseline_table(rows: list[dict], manifest: dict) -> list[str]:
    lines = ["| law | case | position RMS [m] | joint RMS [rad] | attitude RMS [rad] | thrust min / max [N] "
             "| max abs(tau) [N m] | window at the torque limit | passes |", "|---|---|---|---|---|---|---|---|---|"]
    for law in manifest["laws"]:
        for case in manifest["baselines"]:
            r = next((r for r in rows if r["law"] == law and r["stress"] == "baseline" and r["level"] == case), None)
            if r is None:
                continue
            lines.append(f"| {law} | {case} | {_f(r['rms_paper_position_error_m'])} | {_f(r['rms_paper_joint_error_rad'])} | "
                         f"{_f(r['rms_track_attitude_error_rad'])} | {_f(r['min_rotor_thrust_N'])} / "
                         f"{_f(r['max_rotor_thrust_N'])} | {_f(r['max_joint_torque_Nm'])} | {_share(r)} | "
                         f"{'yes' if r['pass'] else 'no: ' + r['why']} |")
    return lines


def _share(r: dict) -> str:
    v = r.get("joint_torque_limited_share")
    return "not recorded" if v is None or v != v else f"{100 * v:.3g} %"


def _cycle_table(rows: list[dict], manifest: dict) -> list[str]:
    first = {law: next((r for r in rows if r["law"] == law and r["stress"] == "delay_periods" and r["level"] == 0), None)
             for law in manifest["laws"]}
    ref = (first.get("rd2") or {}).get("cycle_p50_us")
    runs = manifest.get("runs") or {}
    sweep_of = lambda law: (runs.get(law) or {}).get("started_utc")   # noqa: E731
    lines = ["| law | cycle time p50 [us] | p99 [us] | p50 / rd2's p50 |", "|---|---|---|---|"]
    for law, r in first.items():
        if r is None:
            continue
        ratio = r["cycle_p50_us"] / ref if ref and r["cycle_p50_us"] else None
        other = " (another sweep than rd2's)" if ratio is not None and sweep_of(law) != sweep_of("rd2") else ""
        lines.append(f"| {law} | {_f(r['cycle_p50_us'])} | {_f(r['cycle_p99_us'])} | {_f(ratio, 2)}{other} |")
    return lines


def _failure_table(levels: dict, manifest: dict) -> list[str]:
    lines = ["| law | stress | first failing level | why |", "|---|---|---|---|"]
    for law in manifest["laws"]:
        for s in manifest["stresses"]:
            failed = levels[law, s["name"]][1]
            if failed is not None:
                why = failed["why"].replace("|", "\\|")
                lines.append(f"| {law} | {_TITLES.get(s['name'], s['name'])} | {_level(failed['level'], s['unit'])} | {why} |")
    return lines


def render(data_dir: Path) -> str:
    """The markdown of docs/BENCHMARK.md from ``data_dir`` (runs.csv, manifest.json)."""
    data_dir = Path(data_dir)
    rows = read_rows(data_dir / "runs.csv")
    m = json.loads((data_dir / "manifest.json").read_text())
    o, c, g = m["options"], m["criteria"], m["git"]
    levels = pass_levels(rows, m)
    stress_lines = [f"- **{_TITLES.get(s['name'], s['name'])}** (`{s['key']}`, {s['path']}): "
                    + ", ".join(_level(v, s["unit"]) for v in s["levels"])
                    + (f"; held: {', '.join(f'`{k}` = {v}' for k, v in s['extra'].items())}" if s["extra"] else "")
                    for s in m["stresses"]]
    per_law = m.get("runs") or {}
    if len({r["git"]["commit"] for r in per_law.values()}) > 1:
        stress_lines = [f"- data of `{law}`: commit `{r['git']['commit'][:10]}`, {r['started_utc']}"
                        for law, r in per_law.items()] + [""] + stress_lines
    law_lines = [f"- `{law}`: " + ", ".join(f"`{k}` = {json.dumps(v)}" for k, v in over.items()) for law, over in m["laws"].items()]
    out = [
        "# Controller benchmark: stress to failure",
        "",
        "<!-- generated by `mrs bench report` from docs/benchmark/data (runs.csv, manifest.json); do not edit -->",
        "",
        f"Data: `mrs bench stress --duration {o['duration_s']:g} --window {o['window_s']:g}` at commit "
        f"`{g['commit'][:10]}`{' (with uncommitted changes)' if g['dirty'] else ''}, {m['started_utc']} to "
        f"{m['finished_utc']}, a Dask LocalCluster of {m['dask_workers']} workers on {m['cpus']} shared cores. "
        "Report: `mrs bench report` (this file and the figure, from the data alone).",
        "",
        "## Setup",
        "",
        f"Every run starts from `{m['base_scenario']}`: the true plant with theta_M = 2 kg and the 0.25 kg "
        "payload, under the spec 2.5 harmonic disturbance. Each run lasts "
        f"{o['duration_s']:g} s (the paper's runs last 60 s) and its metrics cover t >= {o['window_s']:g} s. "
        "One stress at a time is raised from its first level. The chain stops at the first run that fails. "
        "The **pass level** is the last level before that failure.",
        "",
        *stress_lines,
        "",
        f"A run **fails** on any of: a non-zero exit; joint-error RMS > {c['joint_rms_rad']:g} rad; "
        f"position-error RMS > {c['position_rms_m']:g} m; " + _torque_criterion(c) + " "
        "In-process runs couple plant and law in one process. HIL runs use the plant FMU, the controller "
        "service over MAVLink and the lockstep orchestrator, with the link fault in both directions: a one-way "
        "delay of N periods is a loop delay of 2N periods.",
        "",
        "Laws (scenario overrides):",
        "",
        *law_lines,
        "",
        "## Pass level per stress (higher is better)",
        "",
        *_pass_table(levels, m),
        "",
        f"![pass level per stress per law]({FIGURE})",
        "",
        "## Baselines (in-process)",
        "",
        *_baseline_table(rows, m),
        "",
        "## Controller cycle time (HIL, the delay-0 run of each law)",
        "",
        "The time from a state to its command inside the service, as the service measures it. The 2 cores are "
        "shared with other work, so compare laws by the ratio to rd2 in the same sweep rather than by absolute values.",
        "",
        *_cycle_table(rows, m),
        "",
        "## Why each chain stopped",
        "",
        *_failure_table(levels, m),
        "",
        "## Versions",
        "",
        ", ".join(f"{k} {v}" for k, v in m["versions"].items() if v),
        "",
    ]
    return "\n".join(out)


def write_figure(data_dir: Path, path: Path) -> Path:
    """Grouped bars: the pass level of each law per stress, as a fraction of the stress's range."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_rows(Path(data_dir) / "runs.csv")
    m = json.loads((Path(data_dir) / "manifest.json").read_text())
    levels = pass_levels(rows, m)
    laws, stresses = list(m["laws"]), m["stresses"]
    fig, ax = plt.subplots(figsize=(9, 4.2))
    w = 0.8 / max(1, len(laws))
    for i, law in enumerate(laws):
        for j, s in enumerate(stresses):
            best = levels[law, s["name"]][0]
            span = s["levels"][-1] - s["levels"][0]
            frac = -0.02 if best is None else (best - s["levels"][0]) / span
            x = j + (i - (len(laws) - 1) / 2) * w
            ax.bar(x, max(frac, 0.01) if best is not None else 0.02, w * 0.9, color=f"C{i}",
                   hatch=None if best is not None else "//", edgecolor="k" if best is None else None)
            ax.text(x, max(frac, 0.02) + 0.02, "none" if best is None else _level(best, s["unit"]),
                    ha="center", va="bottom", fontsize=7, rotation=90)
    ax.set_xticks(range(len(stresses)))
    ax.set_xticklabels([f"{_TITLES.get(s['name'], s['name'])}\n{_level(s['levels'][0], s['unit'])} .. "
                        f"{_level(s['levels'][-1], s['unit'])}" for s in stresses])
    ax.set_ylabel("pass level (fraction of the range)")
    ax.set_ylim(0, 1.25)
    ax.grid(True, axis="y", alpha=0.3)
    from matplotlib.patches import Patch

    ax.legend(handles=[Patch(color=f"C{i}", label=law) for i, law in enumerate(laws)], loc="upper right",
              ncol=len(laws), fontsize=8)
    ax.set_title("Last level that passes, per stress and law (hatched: fails at the first level)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def write_report(data_dir: Path, out: Path) -> Path:
    """Write the markdown to ``out`` and the figure to ``out.parent / FIGURE``."""
    out = Path(out)
    write_figure(data_dir, out.parent / FIGURE)
    out.write_text(render(data_dir))
    return out
