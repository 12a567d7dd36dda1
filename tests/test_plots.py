"""cosim/plots.py: the run plots are written for both variants and draw what they say."""
from __future__ import annotations

import math

import numpy as np
import pytest

from test_hil_support import SCENARIOS

PNG = b"\x89PNG\r\n\x1a\n"
FILES = ("tracking.png", "tracking_errors.png", "inputs.png", "theta_hat.png", "trajectory.png", "disturbance.png")


@pytest.mark.parametrize("scenario", ["paper_disturbed.yaml", "fully_actuated.yaml"])
def test_every_plot_is_written(tmp_path, scenario):
    from cosim.runner import run_scenario

    out = run_scenario(SCENARIOS / scenario, tmp_path, duration_s=1.0, in_process=True)
    assert out.exit_code == 0, out.reason
    assert not [w for w in out.summary["warnings"] if w.startswith("plots failed")]
    for f in FILES:
        assert (tmp_path / f).read_bytes()[:8] == PNG, f


def test_signals_use_the_papers_reference(tmp_path):
    """At t = 0 the paper's reference is r_rho = (a1, 0, 0) = (2, 0, 0) m and r_delta = 0 (Sec. 4.1):
    the hover start at the origin is 2 m behind in x; the tracked reference starts at the state."""
    from cosim.plots import signals
    from cosim.runner import run_in_process
    from scenarios.schema import load_scenario

    scn = load_scenario(SCENARIOS / "paper_disturbed.yaml", {"duration_s": 0.5})
    s = signals(scn, run_in_process(scn))
    np.testing.assert_allclose(s.r_rho[0], [2.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(s.e_paper_rho[0], s.rho[0] - [2.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(s.e_track_rho[0], 0.0, atol=1e-6)   # smooth start: r_b(t0) = x(t0)
    assert s.window_s == pytest.approx(0.25)                       # default: the second half


def test_wrap_angle_breaks_the_line_at_each_wrap():
    from interfaces.signals import wrap_angle

    a = np.linspace(0.0, 20.0, 2001)           # a ramp through three wraps
    w = wrap_angle(a)
    fin = w[np.isfinite(w)]
    assert fin.min() > -math.pi - 1e-12 and fin.max() <= math.pi + 1e-12
    assert np.count_nonzero(np.isnan(w)) == 3  # 20 rad crosses pi, 3 pi, 5 pi
    np.testing.assert_allclose(np.cos(fin), np.cos(a[np.isfinite(w)]), atol=1e-12)


def test_identical_disturbance_components_are_drawn_once():
    from cosim.plots import _distinct_columns

    w = np.column_stack([np.sin(np.arange(5.0))] * 2 + [np.cos(np.arange(5.0))])
    groups = _distinct_columns(w, [0, 1, 2], ("a", "b", "c"))
    assert groups == [("a = b", [0, 1]), ("c", [2])]


def test_a_long_line_is_drawn_from_its_m4_envelope():
    """_m4_rows keeps, in every pixel column (equal time spans), the first and last row and a row of
    the column's minimum and of its maximum, and both sides of every NaN gap: the chart of the rows
    kept is the chart of all rows (M4); a short line keeps every row; ties keep one row."""
    from cosim.plots import _m4_rows

    rng = np.random.default_rng(3)
    cols = 50
    t = np.sort(rng.uniform(0.0, 7.0, 5000))
    y = np.sin(3 * t) + 0.3 * rng.standard_normal(len(t))
    y[1200:1260] = np.nan
    y[4000:] = 1.5                                        # a flat stretch: ties
    rows = _m4_rows(t, y, columns=cols)
    assert len(rows) <= 4 * cols + 4
    col = np.minimum(((t - t[0]) * (cols / (t[-1] - t[0]))).astype(int), cols - 1)
    kept = np.zeros(len(t), bool)
    kept[rows] = True
    for c in range(cols):
        i = np.flatnonzero(col == c)
        fin = i[np.isfinite(y[i])]
        assert kept[i[0]] and kept[i[-1]]
        if len(fin):
            assert np.nanmin(y[i][kept[i]]) == y[fin].min() and np.nanmax(y[i][kept[i]]) == y[fin].max()
    assert kept[1199] and kept[1200] and kept[1259] and kept[1260]
    assert np.count_nonzero(kept[4000:]) < 4 * cols
    assert _m4_rows(t[:100], y[:100], columns=cols) == slice(None)
