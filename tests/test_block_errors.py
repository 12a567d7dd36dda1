"""cosim.runner.BlockErrors: the paper-reference errors of a block of rows, evaluated once when the
timeseries and the summary ask for the same block, and always the bits a new evaluation gives."""
from __future__ import annotations

import numpy as np

from cosim import runner
from cosim.runner import BlockErrors, reference_errors
from interfaces import contract
from interfaces.controller_params import params_from_scenario
from scenarios.schema import load_scenario


def _params():
    return params_from_scenario(load_scenario("scenarios/paper_disturbed.yaml").controller)


def _block(seed: int, n: int = 50):
    rng = np.random.default_rng(seed)
    return np.arange(n) * 0.005 + rng.random(), rng.standard_normal((n, contract.N_X))


def test_the_same_bits_as_a_new_evaluation(monkeypatch):
    params = _params()
    calls = []
    monkeypatch.setattr(runner, "reference_errors", lambda p, t, x: calls.append(1) or reference_errors(p, t, x))
    errors = BlockErrors(params)
    t, x = _block(1)
    for _ in range(3):
        pe, je = errors(t, x)
        want = reference_errors(params, t, x)
        assert pe.tobytes() == want[0].tobytes() and je.tobytes() == want[1].tobytes()
    assert len(calls) == 1


def test_another_block_is_evaluated_again(monkeypatch):
    params = _params()
    errors = BlockErrors(params)
    t, x = _block(2)
    first = [e.copy() for e in errors(t, x)]
    x2 = x.copy()
    x2[7, contract.STATE_INDEX["delta_2"]] = -0.0 if x2[7, contract.STATE_INDEX["delta_2"]] == 0.0 else 0.0
    second = errors(t, x2)
    assert second[1].tobytes() == reference_errors(params, t, x2)[1].tobytes()
    assert second[1].tobytes() != first[1].tobytes()
    t2 = t + 0.005
    third = errors(t2, x)
    assert third[0].tobytes() == reference_errors(params, t2, x)[0].tobytes()
