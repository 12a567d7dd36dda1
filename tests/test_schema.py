"""Scenario and sweep schema: shipped files validate, errors are collected with file:line."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from interfaces.contract import PHYSICAL_PARAMETER_NAMES
from scenarios.schema import (
    Problem,
    Scenario,
    ScenarioError,
    apply_overrides,
    export_json_schema,
    json_schema_text,
    load_scenario,
    parse_override,
    parse_scenario,
)
from sweeps.schema import Sweep, load_sweep, parse_sweep

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_DIR = ROOT / "scenarios"
SCENARIOS = sorted(p for p in SCENARIO_DIR.glob("*.yaml") if not p.name.startswith("sweep_"))
SWEEPS = sorted(SCENARIO_DIR.glob("sweep_*.yaml"))


def line_of(text: str, needle: str, nth: int = 0) -> int:
    """1-based line of the nth line containing ``needle`` (computed from the text, not the code)."""
    hits = [i + 1 for i, line in enumerate(text.splitlines()) if needle in line]
    assert len(hits) > nth, f"{needle!r} not in the test text"
    return hits[nth]


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# ----------------------------------------------------------------------------------------------
# shipped files
# ----------------------------------------------------------------------------------------------
def test_the_shipped_files_exist():
    names = {p.name for p in SCENARIOS}
    assert {"paper_nominal.yaml", "paper_disturbed.yaml", "adaptive_pid.yaml", "fully_actuated.yaml"} <= names
    assert {p.name for p in SWEEPS} >= {"sweep_cw.yaml", "sweep_cr.yaml"}


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.name)
def test_every_shipped_scenario_validates_without_warnings(path):
    scn = load_scenario(path)
    assert scn.name == path.stem
    assert scn.warnings() == []
    text = path.read_text()
    assert text.startswith("#") and "Fig" in text.split("\nname:")[0], "header comment must cite the figure"


@pytest.mark.parametrize("path", SWEEPS, ids=lambda p: p.name)
def test_every_shipped_sweep_validates(path):
    sweep = load_sweep(path)
    runs = sweep.runs()
    assert len(runs) == 3
    assert sweep.base_path().resolve() == (SCENARIO_DIR / "paper_disturbed.yaml").resolve()
    scenarios = [s for _, s in sweep.scenarios()]
    assert len({s.name for s in scenarios}) == 3


def test_sweeps_vary_what_the_paper_varies():
    cw = [s.controller.c_w for _, s in load_sweep(SCENARIO_DIR / "sweep_cw.yaml").scenarios()]
    assert cw == [0.0, 0.1, 0.2]
    cr = [(s.controller.C_R_scale, s.controller.C_R1(), s.controller.C_R2())
          for _, s in load_sweep(SCENARIO_DIR / "sweep_cr.yaml").scenarios()]
    assert cr == [(0.5, 0.75, 0.75), (1.0, 1.5, 1.5), (2.0, 3.0, 3.0)]


def test_shipped_scenarios_say_what_they_reproduce():
    nominal = load_scenario(SCENARIO_DIR / "paper_nominal.yaml")
    disturbed = load_scenario(SCENARIO_DIR / "paper_disturbed.yaml")
    pid = load_scenario(SCENARIO_DIR / "adaptive_pid.yaml")
    fa = load_scenario(SCENARIO_DIR / "fully_actuated.yaml")
    assert nominal.duration_s == disturbed.duration_s == pid.duration_s == 60
    assert not nominal.disturbance.harmonic.enabled and disturbed.disturbance.harmonic.enabled
    assert pid.disturbance.harmonic.enabled and pid.controller.c_w == 0
    assert fa.controller.variant == "fully_actuated" and fa.controller.rate_hz == 2000
    assert fa.duration_s == 600 and not fa.disturbance.harmonic.enabled
    assert fa.steady_state_start_s == 300 and disturbed.steady_state_start_s == 30


def test_defaults_are_the_paper_values():
    """Spec 3 / paper Table 2 and spec 2.5, typed in here independently of the schema."""
    c = parse_scenario("name: d\nduration_s: 1\n").controller
    assert c.rate_hz == 200 and c.c_w == 0.1 and c.c1 == 2
    assert c.k == [0.1, 0.75, 0.05, 0.05, 0.25]
    assert c.K1_diag == [2] * 6 and c.K2_diag == [2, 2, 2, 2, 3, 3, 3]
    assert c.C_R1() == 1.5 and c.C_R2() == 1.5
    assert c.Gamma_diag == [0.5 * 1e1, 0.5 * 1e2, 0.5 * 1e2, 0.5 * 1e5]
    assert c.theta_hat0 == [0, 0, 0, 0]
    assert c.reference.a_A == [2, 0.5, 1] and c.reference.omega_c == [0.5, 1, 1.5]
    assert c.theta_bounds == [[0, 5], [-0.2, 0.2], [0, 1], [0, 0.01]]
    h = parse_scenario("name: d\nduration_s: 1\n").disturbance.harmonic
    assert h.enabled and h.frequencies_rad_s == [5, 7.5, 10]
    assert (h.amplitudes.w_1f, h.amplitudes.w_1tau, h.amplitudes.w_2tau) == (1.0, 0.5, 0.05)
    plant = parse_scenario("name: d\nduration_s: 1\n").plant
    assert plant.fmu == "build/AerialManipulator.fmu"
    x0 = plant.initial_state_vector()
    assert x0 == [0.0] * 30 + [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    assert plant.parameter_values()["theta_M"] == 2.0 and plant.parameter_values()["payload_mass"] == 0.25


# ----------------------------------------------------------------------------------------------
# error reporting
# ----------------------------------------------------------------------------------------------
THREE_MISTAKES = """\
# three mistakes: a misspelt key, a wrong type, an out-of-range value
name: three_mistakes
duration_s: 10
controler:
  c_w: 0.1
timing:
  mode: lockstep
  silence_periods: ten
link:
  loss: 1.5
"""


def test_three_mistakes_are_all_reported_with_their_lines(tmp_path):
    path = write(tmp_path, "bad.yaml", THREE_MISTAKES)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    assert isinstance(err, ValueError)
    lines = str(err).splitlines()
    assert len(lines) == 3 == len(err.problems)
    misspelt = line_of(THREE_MISTAKES, "controler:")
    wrong_type = line_of(THREE_MISTAKES, "silence_periods: ten")
    out_of_range = line_of(THREE_MISTAKES, "loss: 1.5")
    assert (misspelt, wrong_type, out_of_range) == (4, 8, 10)  # the test text itself, checked by eye
    assert lines[0].startswith(f"{path}:{misspelt}: controler: unknown key")
    assert "did you mean 'controller'" in lines[0]
    assert lines[1].startswith(f"{path}:{wrong_type}: timing.silence_periods: ")
    assert "integer" in lines[1] and "'ten'" in lines[1]
    assert lines[2].startswith(f"{path}:{out_of_range}: link.loss: ")
    assert "less than or equal to 1" in lines[2]
    assert [p.line for p in err.problems] == [misspelt, wrong_type, out_of_range]
    assert [p.path for p in err.problems] == ["controler", "timing.silence_periods", "link.loss"]


def test_nested_and_contract_name_errors_point_at_the_key():
    text = """\
name: x
duration_s: 5
plant:
  parameters:
    m_uav: 5.5
    theta_m: 2.0
    payload_mass: -1
  initial_state:
    rho1_x: 0.1
    delta_4: 0
disturbance:
  steps:
    - {channel: w_1f_x, t_s: 1, value: 2}
    - {channel: w_3f_x, t_s: 1, value: 2}
  noise:
    - channel: w_2tau_1
      std: "0.1"
"""
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, "n.yaml")
    got = {p.path: p for p in info.value.problems}
    assert set(got) == {"plant.parameters.theta_m", "plant.parameters.payload_mass",
                        "plant.initial_state.delta_4", "disturbance.steps.1.channel",
                        "disturbance.noise.0.std"}
    assert got["plant.parameters.theta_m"].line == line_of(text, "theta_m:")
    assert "did you mean 'theta_M'" in got["plant.parameters.theta_m"].message
    # the range error is reported together with the unknown name in the same mapping
    assert "must be >= 0" in got["plant.parameters.payload_mass"].message
    assert got["plant.parameters.payload_mass"].line == line_of(text, "payload_mass:")
    assert got["plant.initial_state.delta_4"].line == line_of(text, "delta_4:")
    assert got["disturbance.steps.1.channel"].line == line_of(text, "w_3f_x")
    assert got["disturbance.noise.0.std"].line == line_of(text, "std:")


def test_unknown_physical_parameter_names_the_key(tmp_path):
    bad = "name: x\nduration_s: 5\nplant:\n  parameters:\n    mass_uav: 5\n"
    with pytest.raises(ScenarioError, match=r"bad.yaml:5: plant.parameters.mass_uav: unknown name 'mass_uav'"):
        load_scenario(write(tmp_path, "bad.yaml", bad))
    for name in PHYSICAL_PARAMETER_NAMES:  # every contract parameter is accepted
        parse_scenario(f"name: x\nduration_s: 5\nplant:\n  parameters:\n    {name}: 1.0\n")


def test_variables_map_takes_contract_names_only():
    ok = parse_scenario("name: x\nduration_s: 5\nplant:\n  fmu: other.fmu\n  variables:\n    u_f1: thrust[1]\n    rho1_x: pos.x\n")
    assert ok.plant.variables == {"u_f1": "thrust[1]", "rho1_x": "pos.x"}
    text = "name: x\nduration_s: 5\nplant:\n  variables:\n    u_f1: a\n    u_f9: b\n    u_f2: a\n"
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, "v.yaml")
    assert [p.line for p in info.value.problems] == [line_of(text, "u_f9")]
    text = "name: x\nduration_s: 5\nplant:\n  variables:\n    u_f1: a\n    u_f2: a\n"
    with pytest.raises(ScenarioError, match="mapped twice") as info:
        parse_scenario(text, "v.yaml")
    assert info.value.problems[0].line == line_of(text, "u_f2")


def test_cross_field_checks():
    with pytest.raises(ScenarioError, match=r"controller.c_w: law 'adaptive_pid'"):
        parse_scenario("name: x\nduration_s: 5\ncontroller: {law: adaptive_pid}\n")
    with pytest.raises(ScenarioError, match=r":4: metrics.steady_state_start_s: .* below duration_s"):
        parse_scenario("name: x\nduration_s: 5\nmetrics:\n  steady_state_start_s: 5\n")
    with pytest.raises(ScenarioError, match=r"controller.theta_hat0.3: .* outside theta_bounds"):
        parse_scenario("name: x\nduration_s: 5\ncontroller:\n  theta_hat0: [0, 0, 0, 1]\n")
    parse_scenario("name: x\nduration_s: 5\ncontroller:\n  adaptation: literal\n  theta_hat0: [0, 0, 0, 1]\n")
    with pytest.raises(ScenarioError, match=r"controller.theta_bounds.0: .*lower < upper"):
        parse_scenario("name: x\nduration_s: 5\ncontroller:\n  theta_bounds: [[5, 0], [-0.2, 0.2], [0, 1], [0, 0.01]]\n")
    with pytest.raises(ScenarioError, match=r"plant.initial_state.xi1_w: quaternion xi1 must have unit norm"):
        parse_scenario("name: x\nduration_s: 5\nplant:\n  initial_state: {xi1_w: 0.5}\n")
    with pytest.raises(ScenarioError, match=r"thrust_min .* below thrust_max"):
        parse_scenario("name: x\nduration_s: 5\nplant:\n  parameters: {thrust_max: 0}\n")
    with pytest.raises(ScenarioError, match=r"disturbance.noise.1.channel: .*more than one"):
        parse_scenario("name: x\nduration_s: 5\ndisturbance:\n  noise:\n    - {channel: w_1f_x, std: 1}\n    - {channel: w_1f_x, std: 2}\n")
    with pytest.raises(ScenarioError, match=r"controller.address: port must be in 1..65535"):
        parse_scenario("name: x\nduration_s: 5\ncontroller: {address: 'udp:127.0.0.1:70000'}\n")
    assert parse_scenario("name: x\nduration_s: 5\ncontroller: {address: 'udp:127.0.0.1:14560'}\n").controller.address


def test_strict_types():
    for bad in ("duration_s: '5'", "duration_s: .inf", "seed: 1.5", "output: {plots: 1}",
                "output: {plots: yes}", "controller: {k: [1, 2, 3, 4]}", "controller: {K1_diag: [2, 2, 2, 2, 2, 0]}"):
        text = "name: x\nduration_s: 5\n" + bad + "\n"
        with pytest.raises(ScenarioError):
            parse_scenario(text)


def test_missing_required_keys_and_wrong_documents():
    with pytest.raises(ScenarioError) as info:
        parse_scenario("description: no name, no duration\n", "m.yaml")
    assert sorted(p.path for p in info.value.problems) == ["duration_s", "name"]
    assert all("required" in p.message for p in info.value.problems)
    with pytest.raises(ScenarioError, match=r"^e.yaml:1: the file is empty"):
        parse_scenario("# nothing\n", "e.yaml")
    with pytest.raises(ScenarioError, match=r"^l.yaml:1: the file must be a mapping"):
        parse_scenario("- a\n- b\n", "l.yaml")
    with pytest.raises(ScenarioError, match="cannot read the file"):
        load_scenario("/nonexistent/scenario.yaml")


def test_yaml_syntax_error_gives_file_and_line(tmp_path):
    text = "name: x\nduration_s: 5\ncontroller:\n  c_w: 0.1\n   c1: 2\n"
    path = write(tmp_path, "syntax.yaml", text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value).startswith(f"{path}:{line_of(text, 'c1: 2')}: YAML syntax error")
    text = "name: x\nduration_s: 5\nseed: 1\nseed: 2\n"
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, "dup.yaml", text))
    assert f"dup.yaml:{line_of(text, 'seed: 2')}: YAML syntax error" in str(info.value)
    assert "duplicate key" in str(info.value)
    text = "name: x\nduration_s: [5\nseed: 1\n"
    with pytest.raises(ScenarioError, match=r"unclosed.yaml:\d+: YAML syntax error"):
        load_scenario(write(tmp_path, "unclosed.yaml", text))


# ----------------------------------------------------------------------------------------------
# overrides
# ----------------------------------------------------------------------------------------------
def test_overrides_are_applied_and_validated():
    base = SCENARIO_DIR / "paper_disturbed.yaml"
    scn = load_scenario(base, {"controller.c_w": 0.2, "duration_s": 2, "controller.k.1": 0.5,
                               "controller.reference.a_A": (1, 0.25, 0.5), "plant.parameters.theta_M": 3})
    assert scn.controller.c_w == 0.2 and scn.duration_s == 2
    assert scn.controller.k == [0.1, 0.5, 0.05, 0.05, 0.25]
    assert scn.controller.reference.a_A == [1, 0.25, 0.5]
    assert scn.plant.parameter_values()["theta_M"] == 3
    assert load_scenario(base).controller.c_w == 0.1  # the file is untouched

    with pytest.raises(ScenarioError) as info:
        load_scenario(base, {"controller.c_w": -1, "controller.cw": 0.2, "seed.x": 1,
                             "controller.k.9": 1, "a..b": 1})
    by_key = {p.override: p for p in info.value.problems}
    assert set(by_key) == {"controller.c_w", "controller.cw", "seed.x", "controller.k.9", "a..b"}
    assert all(p.line is None for p in by_key.values())
    assert str(by_key["controller.c_w"]).startswith(f"{base}: override controller.c_w: controller.c_w: ")
    assert "greater than or equal to 0" in by_key["controller.c_w"].message
    assert "did you mean 'c_w'" in by_key["controller.cw"].message
    assert "not a mapping" in by_key["seed.x"].message
    assert "out of range" in by_key["controller.k.9"].message
    assert "malformed" in by_key["a..b"].message


def test_an_override_that_breaks_a_cross_check_is_named():
    with pytest.raises(ScenarioError) as info:
        load_scenario(SCENARIO_DIR / "paper_disturbed.yaml", {"controller.law": "adaptive_pid"})
    (p,) = info.value.problems
    assert p.path == "controller.c_w" and p.override == "controller.law"
    assert p.line == line_of((SCENARIO_DIR / "paper_disturbed.yaml").read_text(), "c_w: 0.1")


def test_apply_overrides_does_not_mutate_and_parse_override():
    data = {"controller": {"c_w": 0.1}}
    new, applied, problems = apply_overrides(data, {"controller.c_w": 0.3, "link.loss": 0.5})
    assert data == {"controller": {"c_w": 0.1}}
    assert new == {"controller": {"c_w": 0.3}, "link": {"loss": 0.5}} and not problems
    assert applied == {("controller", "c_w"): "controller.c_w", ("link", "loss"): "link.loss"}
    assert parse_override("controller.c_w=0.2") == ("controller.c_w", 0.2)
    assert parse_override("controller.k=[1, 2, 3, 4, 5]") == ("controller.k", [1, 2, 3, 4, 5])
    assert parse_override("timing.mode = realtime") == ("timing.mode", "realtime")
    with pytest.raises(ValueError):
        parse_override("controller.c_w")


# ----------------------------------------------------------------------------------------------
# sweeps
# ----------------------------------------------------------------------------------------------
def test_sweep_errors_point_at_the_grid_entry(tmp_path):
    (tmp_path / "base.yaml").write_text((SCENARIO_DIR / "paper_disturbed.yaml").read_text())
    text = """\
name: bad_sweep
base: base.yaml
grid:
  controller.c_w: [0, -1]
  controller.cw: [1]
duration_s: 5
"""
    path = write(tmp_path, "sweep.yaml", text)
    with pytest.raises(ScenarioError) as info:
        load_sweep(path)
    got = {(p.line, p.path) for p in info.value.problems}
    assert got == {(line_of(text, "controller.c_w:"), "grid.controller.c_w.1"),
                   (line_of(text, "controller.cw:"), "grid.controller.cw.0")}
    assert all(p.file == str(path) for p in info.value.problems)

    text = "name: s\nbase: base.yaml\ngrid:\n  - {controller.c_w: 0}\n  - {controller.law: adaptive_pid}\n"
    with pytest.raises(ScenarioError) as info:
        load_sweep(write(tmp_path, "s2.yaml", text))
    (p,) = info.value.problems
    assert p.line == line_of(text, "adaptive_pid") and "run s_01" in p.message

    text = "name: s\nbase: missing.yaml\ngrid: {controller.c_w: [0]}\nfoo: 1\n"
    with pytest.raises(ScenarioError) as info:
        load_sweep(write(tmp_path, "s3.yaml", text))
    assert [(p.line, p.path) for p in info.value.problems] == [(4, "foo")]
    text = "name: s\nbase: missing.yaml\ngrid: {controller.c_w: [0]}\n"
    with pytest.raises(ScenarioError, match=r"s4.yaml:2: base: base scenario .* does not exist"):
        load_sweep(write(tmp_path, "s4.yaml", text))


def test_sweep_runs_expand_in_order(tmp_path):
    (tmp_path / "base.yaml").write_text((SCENARIO_DIR / "paper_disturbed.yaml").read_text())
    text = "name: g\nbase: base.yaml\ngrid:\n  controller.c_w: [0, 0.2]\n  controller.C_R_scale: [1, 2]\noverrides: {seed: 7}\nduration_s: 3\n"
    sweep = load_sweep(write(tmp_path, "g.yaml", text))
    runs = sweep.runs()
    assert [r.name for r in runs] == ["g_00", "g_01", "g_02", "g_03"]
    assert [(r.overrides["controller.c_w"], r.overrides["controller.C_R_scale"]) for r in runs] == \
        [(0, 1), (0, 2), (0.2, 1), (0.2, 2)]
    for _, scn in sweep.scenarios():
        assert scn.seed == 7 and scn.duration_s == 3
    explicit = parse_sweep("name: e\nbase: base.yaml\ngrid:\n  - {controller.c_w: 0}\n  - {controller.c_w: 0.2, seed: 3}\n",
                           source=tmp_path / "e.yaml")
    assert [r.overrides for r in explicit.runs()] == [{"controller.c_w": 0, "name": "e_00"},
                                                     {"controller.c_w": 0.2, "seed": 3, "name": "e_01"}]
    assert isinstance(explicit, Sweep)


# ----------------------------------------------------------------------------------------------
# JSON Schema and docs
# ----------------------------------------------------------------------------------------------
def test_committed_json_schema_matches_a_fresh_export(tmp_path):
    committed = (ROOT / "docs" / "scenario.schema.json").read_text(encoding="utf-8")
    assert committed == json_schema_text(), "run: python -m scenarios.schema --export docs/scenario.schema.json"
    fresh = export_json_schema(tmp_path / "s.json").read_text(encoding="utf-8")
    assert fresh == committed
    schema = json.loads(committed)
    assert schema["additionalProperties"] is False and set(schema["required"]) == {"name", "duration_s"}


def _field_paths(model, prefix=""):
    from typing import get_args, get_origin

    from pydantic import BaseModel

    for name, field in model.model_fields.items():
        path = f"{prefix}{name}"
        yield path
        tp = field.annotation
        while get_origin(tp) is not None and not (isinstance(tp, type) and issubclass(tp, BaseModel)):
            args = [a for a in get_args(tp) if isinstance(a, type) and issubclass(a, BaseModel)]
            if not args:
                break
            tp = args[0]
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            yield from _field_paths(tp, path + ".")


def test_docs_describe_every_key():
    doc = (ROOT / "docs" / "scenarios.md").read_text(encoding="utf-8")
    missing = [p for p in _field_paths(Scenario) if f"`{p}`" not in doc]
    assert not missing, f"docs/scenarios.md lacks {missing}"
    missing = [p for p in _field_paths(Sweep) if f"`{p}`" not in doc]
    assert not missing, f"docs/scenarios.md lacks sweep keys {missing}"


def test_problem_formatting():
    assert str(Problem("f.yaml", 3, "a.b", "bad")) == "f.yaml:3: a.b: bad"
    assert str(Problem("f.yaml", None, "a.b", "bad", override="a.b")) == "f.yaml: override a.b: a.b: bad"
    assert str(Problem("f.yaml", 2, "", "YAML syntax error: x")) == "f.yaml:2: YAML syntax error: x"


def test_relative_fmu_is_found_beside_the_scenario_or_in_the_project_root(tmp_path, monkeypatch):
    """plant.fmu: beside the scenario file when a file is there, else the project root; never the
    working directory (a run from a subfolder must not look for, or build, a second FMU)."""
    from scenarios.schema import PROJECT_ROOT, load_scenario

    monkeypatch.chdir(tmp_path)
    shipped = load_scenario(PROJECT_ROOT / "scenarios" / "paper_disturbed.yaml")
    assert shipped.fmu_path() == PROJECT_ROOT / "build" / "AerialManipulator.fmu"
    (tmp_path / "mine.fmu").write_bytes(b"PK")
    text = (PROJECT_ROOT / "scenarios" / "paper_disturbed.yaml").read_text().replace(
        "fmu: build/AerialManipulator.fmu", "fmu: mine.fmu")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "s.yaml").write_text(text)
    assert load_scenario(tmp_path / "sub" / "s.yaml").fmu_path() == PROJECT_ROOT / "mine.fmu"   # not beside it
    (tmp_path / "sub" / "s2.yaml").write_text(text)
    (tmp_path / "sub" / "mine.fmu").write_bytes(b"PK")
    assert load_scenario(tmp_path / "sub" / "s2.yaml").fmu_path() == tmp_path / "sub" / "mine.fmu"
    assert load_scenario(tmp_path / "sub" / "s.yaml", {"plant.fmu": "/abs/x.fmu"}).fmu_path() == Path("/abs/x.fmu")
