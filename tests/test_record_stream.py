"""The record streamed to disk (cosim.record spool, cosim.record_io blocks) against the whole arrays.

A spooled record and an in-memory one hold the same random rows (NaN gaps, an integer column with
a NaN, infinities); the CSVs written block by block must equal, byte for byte, the CSV written the
direct way (every column stacked, one ``np.savetxt``), and the summary's reductions must equal
those computed on the whole arrays with numpy directly.
"""
from __future__ import annotations

import io
import math

import numpy as np
import pytest

from cosim import record_io
from cosim.record import _FIELDS, RunRecord


def _fill(rec, rng, m):
    for name, dt, _, _ in _FIELDS:
        a = getattr(rec, name)
        if dt == "?":
            a[:m] = rng.random(a[:m].shape) < 0.2
        elif dt == "i8":
            a[:m] = rng.integers(-1, 300, a[:m].shape)
        else:
            a[:m] = rng.normal(size=a[:m].shape) * 10.0
    rec.t[:m] = np.arange(m) * 0.005
    rec.tel_theta[3:9] = np.nan                 # lost telemetry
    rec.tel_attitude[m - 4:m, 1] = np.nan
    rec.cmd_step[0] = -1
    rec.rotor_saturated[:m] = rng.integers(0, 4, m)
    rec.rotor_saturated[11] = np.nan           # an integer column with a NaN: written as floats
    rec.tel_hg[:m] = np.nan
    rec.tel_hg[17] = np.inf
    rec.tel_hg[40] = 2.5
    rec.m = m


def _pair(tmp_path, m=53, n_u=7):
    recs = []
    for spool in (None, tmp_path):
        rec = RunRecord(m + 5, n_u, spool=spool)
        _fill(rec, np.random.default_rng(7), m)
        recs.append(rec)
    return recs


def _direct_csv(rec, decimation):
    """The whole-array writer: every column stacked, integer format unless a column has a NaN."""
    cols = record_io.columns(rec)
    m = rec.m
    data = np.column_stack([np.arange(m, dtype=float) if v is None else np.asarray(v[:m], dtype=float)
                            for _, _, v in cols])[::decimation]
    fmt = ["%d" if n in record_io.INT_COLUMNS and np.all(np.isfinite(data[:, i])) else "%.17g"
           for i, (n, _, _) in enumerate(cols)]
    f = io.StringIO()
    f.write(",".join(f"{n} [{u}]" for n, u, _ in cols) + "\n")
    np.savetxt(f, data, fmt=fmt, delimiter=",")
    return f.getvalue()


@pytest.mark.parametrize("decimation", [1, 3])
def test_timeseries_by_blocks_equals_the_whole_array_csv(tmp_path, monkeypatch, decimation):
    monkeypatch.setattr(record_io, "BLOCK_ROWS", 7)
    mem, spooled = _pair(tmp_path)
    want = _direct_csv(mem, decimation)
    for i, rec in enumerate((mem, spooled)):
        path = record_io.write_timeseries(tmp_path / f"ts{i}.csv", rec, None, decimation)
        assert path.read_text() == want
    assert "nan" in want and ",-1," in want


def test_timing_by_blocks_equals_the_whole_array_csv(tmp_path, monkeypatch):
    monkeypatch.setattr(record_io, "BLOCK_ROWS", 5)
    mem, spooled = _pair(tmp_path)
    m = mem.m
    f = io.StringIO()
    f.write("step [1],state_to_command_latency [us],controller_cycle_time [us],period_start_error [us]\n")
    np.savetxt(f, np.column_stack([np.arange(m), mem.latency_us[:m], mem.cycle_time_us[:m],
                                   mem.period_start_err_us[:m]]), fmt=["%d", "%.3f", "%.3f", "%.3f"], delimiter=",")
    assert record_io.write_timing(tmp_path / "timing.csv", spooled).read_text() == f.getvalue()


def _errors(t, x):
    return x[:, 0:3] - np.sin(t)[:, None], x[:, 3:6] * 0.5


def test_reductions_by_blocks_equal_numpy_on_the_whole_arrays(tmp_path, monkeypatch):
    monkeypatch.setattr(record_io, "BLOCK_ROWS", 6)
    _, rec = _pair(tmp_path)
    m, start = rec.m, 0.1
    got = record_io.reduce_record(rec, m, start, _errors)
    t, x = rec.t[:m], rec.x[:m]
    pe, je = _errors(t, x)
    sel = t >= start

    def rms(a):
        a = a[sel]
        a = a[np.all(np.isfinite(a), axis=1)]
        return float(np.sqrt(np.mean(np.sum(a ** 2, axis=1))))
    assert got["rms_pe"] == rms(pe) and got["rms_je"] == rms(je) and got["rms_att"] == rms(rec.tel_attitude[:m])
    assert got["max_je"] == float(np.max(np.linalg.norm(je[sel], axis=1)))
    assert got["thrust_max"] == rec.act[:m, 0:4].max() and got["thrust_min"] == rec.act[:m, 0:4].min()
    assert got["torque_max"] == np.abs(rec.act[:m, 4:7]).max()
    theta = rec.tel_theta[:m]
    assert got["theta_final"] == theta[np.all(np.isfinite(theta), axis=1)][-1].tolist()
    assert got["residual_max"] == float(np.nanmax(rec.residual[:m]))
    assert got["hg_max"] == math.inf                      # as np.nanmax over the whole column
    assert got["s_w"] == float(rec.tel_s_w[0])
    lat = rec.latency_us[:m]
    assert np.array_equal(got["latency"], lat[np.isfinite(lat)])
    assert np.percentile(got["latency"], 99) == np.percentile(lat, 99)
    # no row in the window: every row counts
    everything = record_io.reduce_record(rec, m, 1e9, _errors)
    sel = np.ones(m, dtype=bool)
    assert everything["rms_pe"] == rms(pe)


def test_released_rows_keep_their_values(tmp_path):
    rec = RunRecord(20000, 7, spool=tmp_path)
    rng = np.random.default_rng(1)
    x = rng.normal(size=(20000, rec.x.shape[1]))
    rec.x[:] = x
    rec.release(0, 20000)
    assert np.array_equal(rec.x, x)
    assert np.isnan(rec.u).all() and (rec.tel_flags == -1).all() and not rec.lost.any()
    assert list(tmp_path.iterdir()) == []             # the spool file is unlinked


def test_plot_rows_keep_each_pixel_columns_extremes(tmp_path, monkeypatch):
    monkeypatch.setattr(record_io, "PLOT_ALL_ROWS", 100)
    rec = RunRecord(5000, 7)
    rec.m = 5000
    rng = np.random.default_rng(3)
    v = np.cumsum(rng.normal(size=(5000, 2)), axis=0)
    v[1000:1010, 1] = np.nan
    rows = record_io.plot_rows(rec, 5000, lambda a, b: v[a:b], columns_px=50)
    assert rows[0] == 0 and rows[-1] == 4999 and len(rows) <= 50 * 6 + 2
    for j in range(50):
        a, b = j * 100, (j + 1) * 100
        for c in range(2):
            seg = v[a:b, c]
            mine = v[rows[(rows >= a) & (rows < b)], c]
            assert np.nanmax(mine) == np.nanmax(seg) and np.nanmin(mine) == np.nanmin(seg)
    assert 1000 in rows and 1010 in rows                  # the NaN gap's edges
    assert record_io.CompactRecord(rec, rows).m == len(rows)
