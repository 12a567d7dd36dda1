"""Disturbance w(t) against spec 2.5, reproducible noise, seeded link faults."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from interfaces.contract import DISTURBANCE_NAMES
from scenarios.disturbances import Disturbance, counter_normal, counter_uniforms
from scenarios.linkfaults import LinkFaults, LinkPlan
from scenarios.schema import DisturbanceConfig, LinkConfig, load_scenario, parse_scenario

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "scenarios"


def spec_w(t: float) -> np.ndarray:
    """Spec 2.5, written out independently: s = sin 5t + sin 7.5t + sin 10t;
    w = [s, s, s, 0.5 s, 0.5 s, 0.5 s, 0.05 s, 0.05 s, 0.05 s]."""
    s = np.sin(5.0 * t) + np.sin(7.5 * t) + np.sin(10.0 * t)
    return np.array([1.0, 1.0, 1.0, 0.5, 0.5, 0.5, 0.05, 0.05, 0.05]) * s


def test_order_is_the_contract_order():
    assert DISTURBANCE_NAMES == ("w_1f_x", "w_1f_y", "w_1f_z", "w_1tau_x", "w_1tau_y", "w_1tau_z",
                                 "w_2tau_1", "w_2tau_2", "w_2tau_3")


def test_harmonic_equals_the_spec_formula_at_random_times():
    rng = np.random.default_rng(20261213)
    d = Disturbance(DisturbanceConfig())  # schema defaults = spec 2.5
    for t in rng.uniform(0.0, 600.0, size=500):
        w = d.at(t)
        assert w.shape == (9,)
        np.testing.assert_allclose(w, spec_w(t), rtol=0, atol=1e-12)
    scn = load_scenario(SCENARIO_DIR / "paper_disturbed.yaml")
    d = Disturbance.from_scenario(scn)
    for t in rng.uniform(0.0, 60.0, size=100):
        np.testing.assert_allclose(d.at(t), spec_w(t), rtol=0, atol=1e-12)
    times = rng.uniform(0, 10, size=7)
    np.testing.assert_allclose(d.sample(times), np.array([spec_w(t) for t in times]), atol=1e-12)


def test_nominal_and_fully_actuated_have_no_disturbance():
    for name in ("paper_nominal.yaml", "fully_actuated.yaml"):
        d = Disturbance.from_scenario(load_scenario(SCENARIO_DIR / name))
        assert d.is_zero
        assert not d.at(1.234).any()
    assert not Disturbance.from_scenario(load_scenario(SCENARIO_DIR / "adaptive_pid.yaml")).is_zero


def test_scale_amplitudes_frequencies():
    scn = parse_scenario("""\
name: x
duration_s: 5
disturbance:
  harmonic:
    scale: 2
    amplitudes: {w_1f: 0.1, w_1tau: 0.2, w_2tau: 0.3}
    frequencies_rad_s: [3]
""")
    d = Disturbance.from_scenario(scn)
    t = 0.37
    s = math.sin(3 * t)
    np.testing.assert_allclose(d.at(t), 2 * s * np.repeat([0.1, 0.2, 0.3], 3), atol=1e-15)


def test_steps_and_pulses():
    scn = parse_scenario("""\
name: x
duration_s: 5
disturbance:
  harmonic: {enabled: false}
  steps:
    - {channel: w_1f_z, t_s: 1.0, value: -3.0}
    - {channel: w_1f_z, t_s: 2.0, value: 1.0, duration_s: 0.5}
    - {channel: w_2tau_3, t_s: 0.0, value: 0.2}
""")
    d = Disturbance.from_scenario(scn)
    iz, i3 = DISTURBANCE_NAMES.index("w_1f_z"), DISTURBANCE_NAMES.index("w_2tau_3")
    assert d.at(0.999)[iz] == 0.0 and d.at(1.0)[iz] == -3.0
    assert d.at(2.25)[iz] == -2.0 and d.at(2.5)[iz] == -3.0
    assert all(d.at(t)[i3] == 0.2 for t in (0.0, 1.0, 4.0))
    others = [i for i in range(9) if i not in (iz, i3)]
    assert not d.at(2.2)[others].any()


NOISY = """\
name: noisy
duration_s: 100
seed: 42
disturbance:
  harmonic: {enabled: false}
  noise:
    - {channel: w_1f_x, std: 0.5}
    - {channel: w_2tau_2, std: 0.01, seed: 7}
"""


def test_noise_is_reproducible_regardless_of_call_order():
    scn = parse_scenario(NOISY)
    a, b = Disturbance.from_scenario(scn), Disturbance.from_scenario(scn)
    times = np.arange(0, 200) * 0.005 + 0.001
    forward = np.array([a.at(t) for t in times])
    order = np.random.default_rng(3).permutation(len(times))
    shuffled = np.empty_like(forward)
    for i in order:
        shuffled[i] = b.at(times[i])
    np.testing.assert_array_equal(forward, shuffled)
    for i in order[:20]:  # and again, on the same object
        np.testing.assert_array_equal(a.at(times[i]), forward[i])
    # held over the control period: same sample anywhere in step k, by time or by index
    k = 17
    for t in (k * 0.005, k * 0.005 + 0.002, (k + 1) * 0.005 - 1e-5):
        np.testing.assert_array_equal(a.at(t), a.at(k * 0.005, step=k))
    assert a.at(k * 0.005)[0] != a.at((k + 1) * 0.005)[0]
    # only the configured channels are noisy
    quiet = [i for i, n in enumerate(DISTURBANCE_NAMES) if n not in ("w_1f_x", "w_2tau_2")]
    assert not forward[:, quiet].any()


def test_noise_seeds():
    base = Disturbance.from_scenario(parse_scenario(NOISY))
    other = Disturbance.from_scenario(parse_scenario(NOISY.replace("seed: 42", "seed: 43")))
    ix, i2 = DISTURBANCE_NAMES.index("w_1f_x"), DISTURBANCE_NAMES.index("w_2tau_2")
    t = 0.5
    assert base.at(t)[ix] != other.at(t)[ix]  # follows the scenario seed
    assert base.at(t)[i2] == other.at(t)[i2]  # has its own seed
    # the sample is a pure function of (seed, channel, step)
    same = Disturbance(DisturbanceConfig.model_validate(
        {"harmonic": {"enabled": False}, "noise": [{"channel": "w_1f_x", "std": 0.5}]}), seed=42)
    assert same.at(t)[ix] == base.at(t)[ix]


def test_noise_statistics():
    d = Disturbance(DisturbanceConfig.model_validate(
        {"harmonic": {"enabled": False}, "noise": [{"channel": "w_1tau_y", "std": 0.3, "seed": 5}]}))
    i = DISTURBANCE_NAMES.index("w_1tau_y")
    n = 20000
    x = np.array([d.at(0.0, step=k)[i] for k in range(n)])
    # mean: 5 standard errors; std: 5 standard errors of the sample std (~std / sqrt(2n))
    assert abs(x.mean()) < 5 * 0.3 / math.sqrt(n)
    assert abs(x.std() - 0.3) < 5 * 0.3 / math.sqrt(2 * n)
    assert abs(np.mean(x[1:] * x[:-1])) / 0.09 < 5 / math.sqrt(n)  # uncorrelated steps


def test_counter_random_numbers():
    u = counter_uniforms(1, 2, 3, n=8)
    assert u == counter_uniforms(1, 2, 3, n=8) and len(set(u)) == 8
    assert all(0.0 < v <= 1.0 for v in u)
    assert counter_uniforms(1, 2, 4) != counter_uniforms(1, 2, 3)
    assert counter_normal(9, 9) == counter_normal(9, 9)
    with pytest.raises(ValueError):
        counter_uniforms(1, n=9)


def test_disturbance_arguments_are_checked():
    with pytest.raises(ValueError, match="rate_hz"):
        Disturbance(rate_hz=0)
    with pytest.raises(ValueError, match="rate_hz"):
        LinkFaults(rate_hz=-1)


# ----------------------------------------------------------------------------------------------
# link faults
# ----------------------------------------------------------------------------------------------
def binomial_bounds(n: int, p: float, z: float = 5.0) -> tuple[float, float]:
    """Count bounds mean +- z sigma of Binomial(n, p) (z = 5: false alarm ~6e-7)."""
    sigma = math.sqrt(n * p * (1 - p))
    return n * p - z * sigma, n * p + z * sigma


def test_loss_and_duplicate_rates_within_binomial_bounds():
    faults = LinkFaults(LinkConfig(loss=0.1, duplicate=0.2, seed=1234))
    n = 20000
    plans = [faults.plan(k, "outgoing") for k in range(n)]
    drops = sum(p.drop for p in plans)
    lo, hi = binomial_bounds(n, 0.1)
    assert lo <= drops <= hi, drops
    delivered = [p for p in plans if not p.drop]
    dups = sum(p.copies == 2 for p in delivered)
    lo, hi = binomial_bounds(len(delivered), 0.2)
    assert lo <= dups <= hi, dups
    assert all(p.copies == 0 for p in plans if p.drop)
    assert {p.copies for p in delivered} == {1, 2}
    incoming = sum(faults.plan(k, "incoming").drop for k in range(n))
    lo, hi = binomial_bounds(n, 0.1)
    assert lo <= incoming <= hi
    # the two directions draw independently
    both = sum(faults.plan(k, "incoming").drop and plans[k].drop for k in range(n))
    lo, hi = binomial_bounds(n, 0.01)
    assert lo <= both <= hi


def test_link_faults_are_deterministic_and_order_free():
    cfg = LinkConfig(loss=0.3, duplicate=0.3, jitter_s=0.004, seed=9)
    a, b = LinkFaults(cfg), LinkFaults(cfg)
    ks = list(range(500))
    forward = [a.plan(k, "incoming") for k in ks]
    backward = [b.plan(k, "incoming") for k in reversed(ks)][::-1]
    assert forward == backward
    other = LinkFaults(cfg.model_copy(update={"seed": 10}))
    assert [other.plan(k, "incoming") for k in ks] != forward
    # a re-send of the same step draws again
    assert [a.plan(k, "incoming", attempt=1) for k in ks] != forward


def test_link_delay_and_directions():
    f = LinkFaults(LinkConfig(delay_s=0.001, delay_periods=2, directions=["incoming"]), rate_hz=200)
    assert f.plan(5, "incoming") == LinkPlan(False, pytest.approx(0.011), 1)
    assert f.plan(5, "incoming").delay_periods(0.005) == 3
    assert f.plan(5, "outgoing") == LinkPlan(False, 0.0, 1)
    j = LinkFaults(LinkConfig(jitter_s=0.01, seed=3))
    d = [j.plan(k, "outgoing").delay_s for k in range(2000)]
    assert min(d) >= 0 and max(d) < 0.01 and 0.004 < np.mean(d) < 0.006
    assert not LinkFaults().active and LinkFaults().plan(1, "outgoing") == LinkPlan(False, 0.0, 1)
    assert all(LinkFaults(LinkConfig(loss=1.0)).plan(k, "outgoing").drop for k in range(100))
    with pytest.raises(ValueError, match="direction"):
        LinkFaults(LinkConfig(loss=0.5)).plan(0, "sideways")  # type: ignore[arg-type]


def test_link_seed_defaults_to_the_scenario_seed():
    text = "name: x\nduration_s: 5\nseed: {seed}\nlink: {{loss: 0.5}}\n"
    a = LinkFaults.from_scenario(parse_scenario(text.format(seed=1)))
    b = LinkFaults.from_scenario(parse_scenario(text.format(seed=2)))
    assert a.seed == 1 and b.seed == 2
    assert [a.plan(k, "outgoing") for k in range(64)] != [b.plan(k, "outgoing") for k in range(64)]
