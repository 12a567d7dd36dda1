"""The plant slave against the dynamics library (conventions 11-12).

Unit layer: the slave class in-process, without building (registration from the contract, the
fast paths against the public dynamics API bit for bit, get/set, error behaviour). Integration
layer: the built FMU stepped through fmpy (in a worker process) against ``Assembly.step``.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fmu_helpers as H  # noqa: E402

from dynamics.aerial_manipulator import hover_thrust, set_plant_loads, true_assembly  # noqa: E402
from dynamics.modules import PlantParams  # noqa: E402
from fmu_plant.aerial_manipulator_slave import AerialManipulator  # noqa: E402
from interfaces import contract  # noqa: E402

IN = list(range(len(contract.INPUTS)))
N_OUT_REAL = sum(v.type == "Real" for v in contract.OUTPUTS)
OUT = list(range(len(contract.INPUTS), len(contract.INPUTS) + N_OUT_REAL))


@pytest.fixture(scope="session")
def fmu(tmp_path_factory):
    return H.built_fmu(tmp_path_factory)


def _slave(**params) -> AerialManipulator:
    s = AerialManipulator(instance_name="unit")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    for name, value in params.items():
        vr = s._vr(name)
        (s.set_real if s._is_real[vr] else s.set_integer)([vr], [value])
    return s


def _messages(s) -> list[str]:
    return [m.msg for m in s.log_queue]


# ------------------------------------------------------------------------------------ unit layer
def test_variables_registered_from_the_contract_in_order():
    s = AerialManipulator(instance_name="unit")
    vars_ = list(s.vars.values())
    assert [v.name for v in vars_] == [v.name for v in contract.ALL]
    assert [v.value_reference for v in vars_] == list(range(len(contract.ALL)))
    for v, c in zip(vars_, contract.ALL):
        assert v.causality.name == c.causality and v.variability.name == c.variability, c.name
        assert type(v).__name__ == c.type
        if c.causality != "output":
            assert v.start == c.start
    assert not hasattr(s, "_asm"), "__init__ must not build the plant (it runs at build time)"


def test_hover_constant_matches_dynamics():
    assert H.HOVER == pytest.approx(hover_thrust(PlantParams()), rel=1e-15)


def test_apply_inputs_is_set_plant_loads_bit_for_bit():
    """The compiled input mapping (comm_step.c am_set_inputs) gives set_plant_loads' loads bit for
    bit (both sum B u_f column by column in the same order), and that rotor wrench is the matrix
    product at round-off."""
    p = PlantParams()
    s = _slave()
    s.exit_initialization_mode()
    asm = true_assembly(p)
    ref = asm.loads()
    B = asm.modules[0].rotor_wrench_map()
    uf = contract.input_slice("u_f")
    rng = np.random.default_rng(1)
    worst = 0.0
    for k in range(200):
        z = rng.normal(0.0, 30.0, 16)
        z[uf] = rng.uniform(-10.0, 60.0, 4)   # below, inside and above [0, 40]
        nsat = s._apply_inputs(z.tolist())
        nref = set_plant_loads(ref, asm, p, z[:7], z[7:])
        assert nsat == nref
        for f in ("base_wrench_body", "base_force_world", "gen_force", "damping"):
            np.testing.assert_array_equal(getattr(s._loads, f), getattr(ref, f), err_msg=f)
        c = np.clip(z[uf], p.thrust_min, p.thrust_max)
        wt = z[contract.input_slice("w_1tau")]
        want = B @ c + np.concatenate([wt, np.zeros(3)])
        worst = max(worst, float(np.max(np.abs(s._loads.base_wrench_body[0] - want)) / np.max(np.abs(want))))
    print(f"rotor wrench summed in column order vs the matrix product: {worst:.2g} relative")
    assert worst <= 4 * np.finfo(float).eps


def test_kernel_fast_path_is_the_public_api_bit_for_bit():
    p = PlantParams()
    s = _slave()
    s.exit_initialization_mode()
    asm = true_assembly(p)
    L = asm.loads()
    rng = np.random.default_rng(2)
    for k in range(5):
        z = H.inputs_at(0.1 * k)
        s._apply_inputs(z)
        set_plant_loads(L, asm, p, np.array(z[:7]), np.array(z[7:]))
        x = s._x.copy()
        lam = asm.step(x, L, 5e-4, 3)
        assert s._k.step(5e-4, 3)
        np.testing.assert_array_equal(s._x, x)
        np.testing.assert_array_equal(s._lam, lam)
        s._k.residual()
        np.testing.assert_array_equal(s._r, asm.terms(x)[4])
        assert s._k.energy() == asm.energy(x)
        s._x[6:9] += rng.normal(0, 1e-3, 3)  # off the manifold: non-trivial residuals next time


def test_lambda_computed_when_read_is_the_step_s():
    """The multipliers are computed when an output list that holds them is read (the orchestrator
    reads the state, residual and energy only): read after any number of steps, or after a
    discarded step, they are the multipliers of the last good step, bit for bit those of
    Assembly.step under the same loads."""
    p = PlantParams()
    s = _slave()
    s.exit_initialization_mode()
    asm = true_assembly(p)
    L = asm.loads()
    lam_vr = [s._vr(v.name) for v in contract.OUTPUTS if v.group == "lambda"]
    state_vr = [s._vr(n) for n in contract.STATE_NAMES]
    x = s._x.copy()
    for k in range(6):
        z = H.inputs_at(0.1 * k)
        s.set_real(IN, z)
        assert s.do_step(0.005 * k, 0.005)
        set_plant_loads(L, asm, p, np.array(z[:7]), np.array(z[7:]))
        lam = asm.step(x, L, 5e-4, 10)
        assert s.get_real(state_vr) == x.tolist()
        if k in (0, 3):   # the other steps leave lambda unread
            assert s.get_real(lam_vr) == lam.tolist()
    z = H.inputs_at(0.6)
    z[0] = math.nan
    s.set_real(IN, z)
    assert s.do_step(0.03, 0.005) is False              # discarded: the state and lambda are step 6's
    z[0] = 0.0
    s.set_real(IN, z)                                   # new loads, and a step that diverges
    s._limit = 1e-3
    assert s.do_step(0.03, 0.005) is False
    assert s.get_real(lam_vr) == lam.tolist()
    assert s.get_real(state_vr) == x.tolist()


def test_get_set_paths():
    s = _slave()
    vr = {n: i for i, n in enumerate(s._names)}
    s.set_real([vr["u_tau2"], vr["u_f1"]], [1.5, 2.5])           # not contiguous, not sorted
    assert s.get_real([vr["u_f1"], vr["u_tau2"], vr["u_f1"]]) == [2.5, 1.5, 2.5]
    s.set_real(IN[2:5], [7, 8, 9])                                 # ints become floats
    assert s.get_real(IN[2:5]) == [7.0, 8.0, 9.0] and all(type(x) is float for x in s.get_real(IN[2:5]))
    assert s.get_integer([vr["projection"]]) == [1]
    assert s.get_real([]) == []
    with pytest.raises(TypeError, match="rotor_saturated"):
        s.get_real([vr["rotor_saturated"]])
    with pytest.raises(TypeError, match="rho1_x.*output"):
        s.set_real([vr["rho1_x"]], [1.0])
    with pytest.raises(KeyError):
        s.get_real([10_000])
    assert any("get_real failed" in m and "Traceback" in m for m in _messages(s))
    s.exit_initialization_mode()
    with pytest.raises(ValueError, match="parameter m_uav is fixed"):
        s.set_real([vr["m_uav"]], [4.0])
    s.set_real(IN, H.inputs_at(0.0))                               # inputs stay settable
    # the start values pythonfmu reads at build time come through the same getters
    assert s.vars[vr["m_uav"]].getter() == 5.0


def test_outputs_after_initialisation_are_consistent():
    s = _slave(x0_rho1_z=1.0, x0_rho2_z=1.0)
    s.set_real(IN, H.inputs_at(0.0))
    s.exit_initialization_mode()
    y = s.get_real(OUT)
    names = [v.name for v in contract.OUTPUTS if v.type == "Real"]
    assert y[names.index("rho1_z")] == 1.0 and y[names.index("xi1_w")] == 1.0
    asm = true_assembly(PlantParams())
    x = np.array(y[:contract.N_X])
    assert y[names.index("energy_J")] == asm.energy(x)
    assert y[names.index("constraint_residual_norm")] == 0.0
    assert abs(y[names.index("lambda_f_z")]) > 1.0  # lambda at t0 from the inputs already set


def test_x0_off_the_manifold_warns_and_is_projected():
    s = _slave(x0_rho1_z=0.01)                          # rho2_z stays 0: r_lambda_rho_z = 0.01
    s.exit_initialization_mode()
    assert any("x0 violates the fixture constraint" in m and "0.01" in m for m in _messages(s))
    names = [v.name for v in contract.OUTPUTS if v.type == "Real"]
    assert s.get_real(OUT)[names.index("constraint_residual_norm")] == pytest.approx(0.01)
    s.set_real(IN, H.inputs_at(0.0))
    assert s.do_step(0.0, 0.005)
    assert s.get_real(OUT)[names.index("constraint_residual_norm")] < 1e-9


@pytest.mark.parametrize("name, value, match", [
    ("m_uav", -1.0, "parameter m_uav = -1.0 must be > 0"),
    ("I_uav_zz", 5.0, "I_uav_xx/yy/zz"),
    ("step_size", 0.0, "parameter step_size"),
    ("baumgarte_alpha", float("nan"), "parameter baumgarte_alpha"),
    ("divergence_limit", -1.0, "parameter divergence_limit"),
    ("projection", 2, "parameter projection"),
    ("x0_delta_1", float("inf"), "parameter x0_delta_1"),
    ("x0_xi2_w", 0.5, "x0_xi2"),
])
def test_bad_parameter_fails_initialisation_naming_it(name, value, match):
    s = _slave(**{name: value})
    with pytest.raises(ValueError, match=match.replace("[", r"\[")):
        s.exit_initialization_mode()
    assert any(m.startswith("initialisation failed") and name.split("_")[0] in m for m in _messages(s)), _messages(s)


def test_do_step_discards_non_finite_input_and_bad_step():
    s = _slave()
    s.exit_initialization_mode()
    z = H.inputs_at(0.0)
    z[12] = math.inf                                   # w_1tau_z
    s.set_real(IN, z)
    before = s.get_real(OUT)
    assert s.do_step(0.0, 0.005) is False
    assert "input w_1tau_z = inf is not finite" in _messages(s)[-1]
    assert s.get_real(OUT) == before
    s.set_real(IN, H.inputs_at(0.0))
    assert s.do_step(0.0, 0.00525) is False            # 10.5 steps of 0.5 ms
    assert "step_size" in _messages(s)[-1] and "0.00525" in _messages(s)[-1]
    assert s.do_step(0.0, 0.005) is True
    assert s.do_step(0.005, 0.001) is True             # a variable step that is a multiple is fine
    assert s.do_step(0.006, 0.005 * (1 + 1e-12)) is True  # within the 1e-9 relative tolerance


def test_exceptions_are_logged_with_traceback():
    s = _slave()
    s.exit_initialization_mode()
    s._k = None  # break the plant
    with pytest.raises(AttributeError):
        s.do_step(0.0, 0.005)
    assert "do_step failed" in _messages(s)[-1] and "Traceback" in _messages(s)[-1]


# ----------------------------------------------------------------------------- FMU through fmpy
def _reference(steps: int, dt: float, h: float = 5e-4):
    """The same run in-process with the public dynamics API."""
    p = PlantParams()
    asm = true_assembly(p, alpha=20.0, beta=20.0, projection=True)
    L = asm.loads()
    x = asm.initial_state()
    nsub = round(dt / h)
    xs, lams, rs, es, nsats = [], [], [], [], []
    for k in range(steps):
        z = np.array(H.inputs_at(k * dt))
        nsats.append(set_plant_loads(L, asm, p, z[:7], z[7:]))
        lam = asm.step(x, L, h, nsub)
        assert lam is not None
        xs.append(x.copy())
        lams.append(lam)
        rs.append(asm.terms(x)[4])
        es.append(asm.energy(x))
    return np.array(xs), np.array(lams), np.array(rs), np.array(es), nsats


def test_fmpy_matches_in_process_assembly_step(fmu):
    steps, dt = 200, 0.005  # 1 s
    rep = H.run_worker("fmpy_run", fmu=str(fmu), steps=steps, dt=dt)
    assert all(rep["ok"])
    y = np.array(rep["y"])
    names = rep["names"]
    col = {n: i for i, n in enumerate(names)}
    xs, lams, rs, es, nsats = _reference(steps, dt)
    x_fmu = y[:, [col[n] for n in contract.STATE_NAMES]]
    err = np.max(np.abs(x_fmu - xs))
    print(f"fmpy vs in-process: max |x error| over 1 s = {err:.3g}")
    assert err <= 1e-12
    assert np.max(np.abs(xs)) > 0.01, "the run must move the plant"
    lam_names = [v.name for v in contract.OUTPUTS if v.group == "lambda"]
    r_names = [v.name for v in contract.OUTPUTS if v.group == "residual" and v.name != "constraint_residual_norm"]
    np.testing.assert_allclose(y[:, [col[n] for n in lam_names]], lams, rtol=0, atol=1e-12)
    np.testing.assert_allclose(y[:, [col[n] for n in r_names]], rs, rtol=0, atol=1e-15)
    np.testing.assert_allclose(y[:, col["constraint_residual_norm"]], np.max(np.abs(rs), axis=1), rtol=0, atol=1e-15)
    np.testing.assert_allclose(y[:, col["energy_J"]], es, rtol=1e-12, atol=1e-12)
    assert rep["rotor_saturated"] == nsats and max(nsats) == 1 and sum(nsats) == 10
    assert np.max(y[:, col["constraint_residual_norm"]]) < 1e-9  # spec 2.3


def test_fmpy_error_behaviour(fmu):
    rep = H.run_worker("fmpy_errors", fmu=str(fmu))
    # NaN input -> fmi2Discard and a message naming the input; the state is kept; the FMU goes on
    assert rep["nan_ok"] is False and rep["nan_state_kept"] is True
    assert any(m[0] == 2 and "input w_1f_y = nan is not finite" in m[2] for m in rep["nan_messages"]), rep["nan_messages"]
    assert rep["after_nan_ok"] is True
    assert rep["get"] == [5.0, 1, 0]
    # step not dividing the communication step -> discard naming step_size
    assert rep["bad_dt_ok"] is False
    assert any("step_size" in m[2] and "0.0051" in m[2] for m in rep["bad_dt_messages"]), rep["bad_dt_messages"]
    # negative mass -> initialisation fails naming the parameter
    assert rep["neg_mass_error"] and "exitInitializationMode" in rep["neg_mass_error"]
    assert "parameter m_uav = -1.0 must be > 0" in rep["neg_mass_error"]
    assert rep["x0_error"] and "x0_xi1" in rep["x0_error"]
    # divergence -> discard, state kept at the last good point
    assert rep["diverge_ok"] is False and rep["diverge_state_kept"] is True and rep["diverge_step"] > 1
    assert any("diverged" in m[2] and "divergence_limit" in m[2] for m in rep["diverge_messages"])
