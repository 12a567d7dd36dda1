"""The sweeps the reproduction needs (PAPER_SWEEPS), the rules its verdicts follow (RULES), the paper's claims, and the data of one finished sweep (SweepData)."""
from __future__ import annotations
import math
from pathlib import Path
from typing import Any, NamedTuple, Optional, Union
from sweeps.files import MANIFEST_FILE, RESULTS_FILE, RUNS_SUBDIR
from sweeps.results import read_results

from .evidence import DATA_MANIFEST, TRACES_SUBDIR, read_run_trace, read_trace
from .format import _f, _num, _read_json
from .report import _is_num


class PaperSweep(NamedTuple):
    """One sweep the reproduction needs. A variant of a sweep file (e.g. another adaptive law beside the
    paper's) is one more line: the same ``file`` with its own ``name``, ``folder`` and ``overrides``."""
    name: str                        # the sweep's name in sweep.json and in the report
    folder: str                      # its folder under the runs root and under docs/reproduction/data
    file: Optional[str]              # the sweep file; None: generated (mrs sweep --write-montecarlo)
    overrides: Optional[dict] = None  # applied to every run (mrs sweep --set)
    traces: bool = True              # export the down-sampled traces of every run (the figures need them)
    laws: Optional[tuple] = None     # generated Monte Carlo only: the laws (sweeps.montecarlo; default its three)


#: Sweeps the reproduction needs.
PAPER_SWEEPS = (
    PaperSweep("sweep_fig4", "fig4", "scenarios/sweep_fig4.yaml"),
    PaperSweep("sweep_cw", "cw", "scenarios/sweep_cw.yaml"),
    PaperSweep("sweep_cr", "cr", "scenarios/sweep_cr.yaml"),
    PaperSweep("fully_actuated", "fig8", "scenarios/fully_actuated.yaml"),
    PaperSweep("montecarlo", "montecarlo", None, traces=False),  # generated: mrs sweep --write-montecarlo
    PaperSweep("montecarlo_nominal", "montecarlo_nominal", None, {"disturbance.harmonic.enabled": False},
               traces=False),
    PaperSweep("sweep_attref", "attref", "scenarios/sweep_attref.yaml"),
    PaperSweep("sweep_attref_nominal", "attref_nominal", "scenarios/sweep_attref_nominal.yaml"),
    # beside the paper's update: composite adaptation (docs/controller.md, "Composite adaptation")
    PaperSweep("sweep_fig4_composite", "fig4_composite", "scenarios/sweep_fig4.yaml",
               {"controller.adaptation": "composite"}),
    PaperSweep("montecarlo_composite", "montecarlo_composite", None, traces=False, laws=("rd2_composite",)),
)
#: --quick durations (s): the under-actuated sweeps, the fully actuated run, the Monte Carlo runs. The
#: under-actuated runs keep a steady-state window (the second half) of at least 1.2 common periods of the
#: reference and the disturbance (T = 4 pi s: 40 s -> a 20 s window >= 15.1 s), so Fig 4's periodicity is measured.
QUICK_DURATIONS = {"default": 40.0, "fully_actuated": 60.0, "montecarlo": 10.0}

#: Thresholds of the verdicts (stated in the report).
RULES = {
    "bounded_growth": 1.5,         # max |e| over the last third of the window / first third
    "periodic_residual": 0.5,      # RMS(e(t) - e(t - T)) / RMS(e)
    "disturbed_larger": 1.5,       # disturbed / nominal position oscillation
    "thrust_max_N": 40.0,
    "torque_max_Nm": 2.0,
    "cw0_joint_peak_rad": 0.5,
    "cw_double_reduction": 0.8,    # joint RMS(c_w = 0.2) <= 0.8 x joint RMS(c_w = 0.1): "greatly reduces"
    "theta_near": 0.5,             # per parameter, abs(window mean - true) / scale: "near the true theta"
    "theta_converged": 0.1,        # ... below this and not decaying slower than theta_trend: converged
    "theta_trend": 0.7,            # RMS error, second half of the window / first half
    "fa_small": 0.1,               # Fig 8: per parameter, abs(window mean - true) / scale over [300, 600] s: "small"
}

CLAIMS = {
    "fig4": ("Fig 4", "position errors stay bounded and oscillate periodically in steady state; larger under "
                      "disturbance; the joint angles are the most disturbed outputs."),
    "fig5": ("Fig 5", "rotor inputs never exceed 40 N; joint torques oscillate below 2 N m."),
    "fig6": ("Fig 6", "c_w = 0 lets the joint-angle error norm peak above 0.5 rad; doubling c_w (0.2) greatly "
                      "reduces joint errors; raising C_R reduces position and quaternion error oscillation."),
    "fig7": ("Fig 7", "under-actuated, the estimate oscillates near the true theta without converging."),
    "fig8": ("Fig 8", "fully actuated, undisturbed, 2000 Hz: the estimate error becomes small over t in "
                      "[300, 600] s."),
}
PAPER_QUOTES = {
    "fig4": "\"both sets of error did not converge to zero, as the steady state tracking errors oscillated "
            "periodically in both simulations ... The disturbance had a significant effect on the control "
            "performance as the amplitudes of the error oscillations were significantly larger. The result also "
            "showed that the joint angles delta_2 were greatly affected by the disturbances ... under both "
            "conditions the controller managed to contain the system in the vicinity of the error equilibrium\"",
    "fig5": "\"it is apparent that the rotor input never exceeded 40 N. The joint motor input oscillates with "
            "magnitudes less than 2 N-m.\"",
    "fig6": "\"doubling c_w greatly alleviates these errors ... by decreasing c_w to 0 ... the norm of the joint "
            "angle error had peaked over 0.5 rad ... When C_R was increased, the error oscillation amplitudes "
            "recognisably decreased in position and quaternion tracking.\"",
    "fig7": "\"the uncertainty parameters in the two simulations did not converge to the true value ... have "
            "caused the uncertainty parameter to oscillate in the vicinity of the true value ... the disturbance "
            "can worsen the convergence of the parameters.\"",
    "fig8": "\"the errors between the true value and estimated uncertainty parameters of the fully actuated "
            "system at steady state ... t in [300, 600] ... had a much better convergence\"",
}


class SweepData:
    """One sweep: a sweep output folder (sweep.json, results.csv, runs/) or its committed compact data
    (manifest.json, results.csv, traces/; :mod:`sweeps.evidence`)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.is_data = not (self.path / MANIFEST_FILE).is_file() and (self.path / DATA_MANIFEST).is_file()
        self.manifest = _read_json(self.path / (DATA_MANIFEST if self.is_data else MANIFEST_FILE)) or {}
        self.rows = read_results(self.path / RESULTS_FILE) if (self.path / RESULTS_FILE).is_file() else []
        self.name = self.manifest.get("sweep")
        self._series: dict = {}

    def select(self, **match) -> Optional[dict]:
        for r in self.rows:
            if all(_same(r.get(k), v) for k, v in match.items()):
                return r
        return None

    @property
    def path_kind(self) -> str:
        return self.manifest.get("path", "?")

    def series(self, row: Optional[dict]) -> Optional[dict]:
        """The down-sampled trace of a run (:func:`sweeps.evidence.read_trace`), or None."""
        if row is None:
            return None
        if row["run"] not in self._series:
            self._series[row["run"]] = self._read_series(row)
        return self._series[row["run"]]

    def _read_series(self, row: dict) -> Optional[dict]:
        if self.is_data:
            return read_trace(self.path / TRACES_SUBDIR / f"{row['run']}.csv.gz")
        run = next((m for m in self.manifest.get("runs", []) if m["name"] == row.get("run")), None)
        if run is None or not self.manifest.get("base"):
            return None
        return read_run_trace(self.path / RUNS_SUBDIR / str(row["run"]), self.manifest["base"], run["overrides"])

    def scenario(self, row: Optional[dict]) -> Optional[dict]:
        """The resolved scenario of a run (a dict, as recorded in the data or loaded from base + overrides)."""
        if row is None:
            return None
        run = next((r for r in self.manifest.get("runs", []) if r["name"] == row.get("run")), None)
        if run is None:
            return None
        if self.is_data:
            return run.get("scenario")
        try:
            from scenarios.schema import load_scenario

            return load_scenario(self.manifest["base"], run["overrides"]).model_dump(mode="json")
        except Exception:  # noqa: BLE001 - provenance only; the report must not fail on it
            return None

    def controller(self, row: Optional[dict]) -> dict:
        return (self.scenario(row) or {}).get("controller") or {}


def _leakage_note(d: Optional[SweepData], r: Optional[dict]) -> Optional[str]:
    """Why an estimate cannot converge exactly, if the controller leaks it toward theta_hat0."""
    ctl = d.controller(r) if d is not None else {}
    sigma = ctl.get("leakage_sigma") or 0
    if sigma > 0:
        th0 = list(ctl.get("theta_hat0") or [])
        return (f"these runs' update has sigma-modification (controller.leakage_sigma = {sigma:g} 1/s toward "
                f"theta_hat0 = {th0}), a leak of the estimate toward theta_hat0")
    return None


def _same(a: Any, b: Any) -> bool:
    if _is_num(a) and _is_num(b):
        return abs(float(a) - float(b)) < 1e-12
    return a == b


def find_sweeps(root: Union[str, Path]) -> dict:
    """Sweep name -> SweepData for every ``sweep.json`` (or committed ``manifest.json``) under ``root``
    (two levels; the newest wins)."""
    root = Path(root)
    found: dict[str, SweepData] = {}
    mans = [m for f in (MANIFEST_FILE, DATA_MANIFEST) for m in
            (list(root.glob(f)) + list(root.glob(f"*/{f}")) + list(root.glob(f"*/*/{f}")))]
    for man in sorted(mans):
        d = SweepData(man.parent)
        if not d.name or not d.rows:
            continue
        prev = found.get(d.name)
        if prev is None or (d.manifest.get("started") or "") > (prev.manifest.get("started") or ""):
            found[d.name] = d
    return found


def _ok(r: Optional[dict]) -> bool:
    return bool(r) and r.get("status") == "ok"


def _complete(r: Optional[dict]) -> bool:
    return _ok(r) and (r.get("steps") is None or r.get("steps_planned") is None or r["steps"] >= r["steps_planned"])


def _run_state(r: Optional[dict], what: str) -> str:
    if r is None:
        return f"{what}: not run"
    if r.get("status") == "ok":
        return f"{what}: finished ({_f(r.get('sim_s'), 4)} s simulated)"
    return f"{what}: **{r.get('status')}** after {_f(r.get('sim_s'), 4)} s: {_short(r.get('reason'))}"


def _hl(r: Optional[dict], text: str) -> str:
    """Headline fragment: the text for a finished run, else how it ended."""
    if r is None:
        return "not run"
    if r.get("status") not in ("ok", "failed"):
        return str(r.get("status"))
    if not _complete(r):
        return f"{r.get('status')} at t = {_f(r.get('sim_s'), 4)} s"
    return text


def _verdict(parts: list) -> str:
    """Combine the parts' verdicts (True agree, False disagree, None not measured), strictly: *agree* only when
    every part agrees, *disagree* when none does, *partly* otherwise; unmeasured parts are counted."""
    det = [p for p in parts if p is not None]
    if not det:
        return "not measured"
    miss = len(parts) - len(det)
    tail = f" ({miss} of {len(parts)} parts not measured)" if miss else ""
    if all(det) and not miss:
        return "agree"
    if not any(det):
        return "disagree" + tail
    return "partly" + tail


def _sw_note(r: Optional[dict]) -> str:
    s = _num((r or {}).get("s_W"))
    return f"s_W = {s:.3g}" if math.isfinite(s) else "s_W"


def _short(reason: Any, n: int = 150) -> str:
    """A run's reason without the CLI wrapping, at most ``n`` characters."""
    t = str(reason or "")
    for pre in ("mrs run: error: ", "mrs run: "):
        if t.startswith(pre):
            t = t[len(pre):]
    if " (outputs in " in t:
        t = t[:t.index(" (outputs in ")]
    return t if len(t) <= n else t[:n - 3].rstrip() + "..."


def _failure_reason(r: dict) -> str:
    why = _short(r.get("reason")) or r.get("status")
    at = _num(r.get("failed_at_s"))
    return (f"the run stopped early ({why})" + (f" at t = {at:.2f} s" if math.isfinite(at) and "t =" not in str(why)
                                               else "")
            + "; docs/controller.md (\"Measured\") records the state of the controller on this case")
