"""Scenario files: the format, and one clear message for each kind of bad input."""

from __future__ import annotations

from pathlib import Path

import pytest

from uvms_cosim.cosim.scenario import (
    ModelInfo,
    ScenarioError,
    VariableInfo,
    builtin_model_info,
    load_scenario,
    resolve,
)

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"

PD_WIRING = """connections = [
    ["plant.q", "ctrl.q"], ["plant.dq", "ctrl.dq"],
    ["traj.q_d", "ctrl.q_d"], ["traj.dq_d", "ctrl.dq_d"],
    ["ctrl.u_e", "plant.u_e"],
]
"""
EXPERIMENT = """
[experiment]
start = 0.0
stop = 0.2
step = 1e-3
"""
COMPONENTS = """
[components.plant]
fmu = "UvmsArm"

[components.traj]
fmu = "JointTrajectory"

[components.ctrl]
fmu = "PDController"
"""


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _resolve(path: Path, overrides=()):
    scenario = load_scenario(path)
    models = {inst: builtin_model_info(spec.builtin)
              for inst, spec in scenario.components.items()}
    return resolve(scenario, models, overrides)


def _error(tmp_path: Path, text: str, overrides=()) -> str:
    path = _write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        _resolve(path, overrides)
    prefix = f"{path}: "
    message = str(info.value)
    assert message.startswith(prefix)
    return message[len(prefix):]


# --------------------------------------------------------------------------- good files
@pytest.mark.parametrize("name", ["paper-nn", "paper-pd", "paper-nn-saturated",
                                  "paper-pd-saturated", "paper-nn-aw-saturated",
                                  "paper-nn-aw-saturated-300v", "mismatch-nn"])
def test_shipped_scenarios_resolve(name):
    system = _resolve(SCENARIOS / f"{name}.toml")
    exp = system.experiment
    assert (exp.start, exp.stop, exp.step, exp.steps) == (0.0, 5.0, 1e-3, 5000)
    assert system.scenario.name == name
    assert set(system.roles) >= {"q", "q_d", "ee", "ee_d", "u", "i"}
    # Every input of every component is fed, but the moving base's on the fixed base.
    fed = {(c.dst, c.dst_var) for c in system.connections}
    for inst, model in system.models.items():
        used = [n for n in model.names("input") if n not in model.enabled_by]
        assert {(inst, n) for n in used} <= fed
    plant = system.models["plant"]
    assert set(plant.enabled_by) == {
        *(v for v in plant.names("input") if v.startswith("base_")),
        *(v for v in plant.names("output")
          if v.startswith(("mount_", "ee_world", "external_impulse")))}
    # On the fixed base the mount's outputs carry nothing: no default record of them.
    assert not [v for i, v in system.record if i == "plant" and v in plant.enabled_by]
    assert system.unconnected == {}


def test_saturated_and_mismatch_values():
    assert _resolve(SCENARIOS / "paper-nn-saturated.toml").values["ctrl"] == {"u_max": 400.0}
    assert _resolve(SCENARIOS / "paper-pd-saturated.toml").values["ctrl"] == {"u_max": 400.0}
    for name, volts in (("paper-nn-aw-saturated", 400.0), ("paper-nn-aw-saturated-300v", 300.0)):
        values = _resolve(SCENARIOS / f"{name}.toml").values["ctrl"]
        assert values == {"u_max": volts, "antiwindup": True}
    mismatch = _resolve(SCENARIOS / "mismatch-nn.toml")
    assert mismatch.values["plant"] == {"m[3]": 3.0}
    assert mismatch.values["ctrl"] == {"model.m[3]": 2.0}


def test_vectors_expand_and_lists_set_elements(tmp_path):
    text = PD_WIRING + EXPERIMENT + COMPONENTS.replace(
        'fmu = "UvmsArm"', 'fmu = "UvmsArm"\nparameters = { l = [1, 1.5, 2], seed = 3, '
        '"m[3]" = 2.5, hydrodynamics = false }')
    system = _resolve(_write(tmp_path, text), ["plant.seed=4", "ctrl.lambda1=250",
                                               "plant.hydrodynamics=true"])
    assert system.values["plant"] == {"l[1]": 1.0, "l[2]": 1.5, "l[3]": 2.0, "seed": 4,
                                      "m[3]": 2.5, "hydrodynamics": True}
    assert system.values["ctrl"] == {"lambda1": 250.0}
    assert len(system.connections) == 15
    assert system.connections[0].src_var == "q[1]"
    # Default record: every output, in component and declaration order.
    assert system.columns()[:3] == ["plant.q[1]", "plant.q[2]", "plant.q[3]"]
    assert system.columns()[-3:] == ["ctrl.u_e[1]", "ctrl.u_e[2]", "ctrl.u_e[3]"]


def test_record_and_arrow_connections(tmp_path):
    text = ('connections = ["plant.q -> ctrl.q", "plant.dq -> ctrl.dq", "traj.q_d -> ctrl.q_d",'
            ' "traj.dq_d -> ctrl.dq_d", "ctrl.u_e -> plant.u_e"]\n'
            'record = ["ctrl", "plant.w[1]"]\n' + EXPERIMENT + COMPONENTS)
    system = _resolve(_write(tmp_path, text))
    # The metric signals are always recorded, after the requested ones.
    assert system.columns()[:4] == ["ctrl.u_e[1]", "ctrl.u_e[2]", "ctrl.u_e[3]", "plant.w[1]"]
    assert "plant.q[1]" in system.columns() and "traj.ee_d[3]" in system.columns()


# --------------------------------------------------------------------------- bad files
def test_toml_syntax_error_names_the_line(tmp_path):
    assert _error(tmp_path, "[experiment]\nstop = 5.0\nstep = \n") == (
        "invalid TOML: Invalid value (at line 3, column 8)")


def test_missing_file():
    with pytest.raises(ScenarioError) as info:
        load_scenario("no/such.toml")
    assert str(info.value) == "no/such.toml: no such scenario file"


def test_unknown_top_level_entry(tmp_path):
    assert _error(tmp_path, "conections = []\n" + EXPERIMENT + COMPONENTS) == (
        "conections: unknown entry (did you mean 'connections'?); expected one of name, "
        "description, experiment, components, connections, record, metrics")


def test_unknown_fmu(tmp_path):
    text = PD_WIRING + EXPERIMENT + COMPONENTS.replace('"UvmsArm"', '"UvmsArmm"')
    assert _error(tmp_path, text) == (
        "components.plant.fmu: unknown FMU 'UvmsArmm'; expected a built-in name "
        "(JointTrajectory, NNController, PDController, UvmsArm, Vehicle, VehicleController) "
        "or a path to an .fmu file")


def test_missing_fmu_file(tmp_path):
    text = PD_WIRING + EXPERIMENT + COMPONENTS.replace('"UvmsArm"', '"arm.fmu"')
    assert _error(tmp_path, text) == (
        f"components.plant.fmu: no FMU file 'arm.fmu' (looked for {tmp_path / 'arm.fmu'})")


def test_unknown_instance(tmp_path):
    text = PD_WIRING.replace('["plant.q", "ctrl.q"]', '["plant.q", "ctl.q"]') + EXPERIMENT \
        + COMPONENTS
    assert _error(tmp_path, text) == (
        "connections #1 (\"plant.q\" -> \"ctl.q\"): unknown instance 'ctl' in 'ctl.q'; the "
        "instances are plant, traj, ctrl")


def test_unknown_variable(tmp_path):
    text = PD_WIRING.replace('"plant.dq"', '"plant.qd"') + EXPERIMENT + COMPONENTS
    assert _error(tmp_path, text) == (
        "connections #2 (\"plant.qd\" -> \"ctrl.dq\"): plant (UvmsArm) has no variable 'qd' "
        "(did you mean 'q'?)")


def test_unknown_parameter(tmp_path):
    text = PD_WIRING + EXPERIMENT + COMPONENTS.replace(
        'fmu = "PDController"', 'fmu = "PDController"\nparameters = { lambda3 = 1.0 }')
    assert _error(tmp_path, text) == (
        "components.ctrl.parameters.lambda3: ctrl (PDController) has no parameter 'lambda3' "
        "(did you mean 'lambda2'?)")


def test_output_to_output_connection(tmp_path):
    text = PD_WIRING.replace('["plant.q", "ctrl.q"]', '["plant.q", "traj.q_d"]') + EXPERIMENT \
        + COMPONENTS
    assert _error(tmp_path, text) == (
        "connections #1 (\"plant.q\" -> \"traj.q_d\"): connects two outputs; expected an "
        "output of one component followed by an input of another")


def test_connection_from_an_input(tmp_path):
    text = PD_WIRING.replace('["ctrl.u_e", "plant.u_e"]', '["plant.u_e", "ctrl.u_e"]') \
        + EXPERIMENT + COMPONENTS
    assert _error(tmp_path, text) == (
        "connections #5 (\"plant.u_e\" -> \"ctrl.u_e\"): 'plant.u_e' is an input; a "
        "connection starts at an output")


def test_input_fed_twice(tmp_path):
    text = PD_WIRING.replace('["traj.q_d", "ctrl.q_d"]', '["traj.q_d", "ctrl.q"]') \
        + EXPERIMENT + COMPONENTS
    assert _error(tmp_path, text) == (
        "connections #3 (\"traj.q_d\" -> \"ctrl.q\"): input 'ctrl.q[1]' is already fed by "
        "'plant.q[1]' (connections #1); an input takes one connection")


def test_unit_mismatch(tmp_path):
    text = PD_WIRING.replace('["plant.dq", "ctrl.dq"]', '["plant.i", "ctrl.dq"]') \
        + EXPERIMENT + COMPONENTS
    assert _error(tmp_path, text) == (
        "connections #2 (\"plant.i\" -> \"ctrl.dq\"): units differ: 'plant.i[1]' is in A, "
        "'ctrl.dq[1]' in rad/s")


def test_vector_length_mismatch(tmp_path):
    text = PD_WIRING.replace('["plant.q", "ctrl.q"]', '["plant.q", "ctrl.q[1]"]') \
        + EXPERIMENT + COMPONENTS
    assert _error(tmp_path, text) == (
        "connections #1 (\"plant.q\" -> \"ctrl.q[1]\"): vector lengths differ: 'plant.q' has "
        "3 elements, 'ctrl.q[1]' has 1")


def test_type_mismatch():
    real = VariableInfo("y", "Real", "output", "continuous", 0)
    integer = VariableInfo("n", "Integer", "input", "discrete", 0)
    models = {"a": ModelInfo("A", "A", "", {"y": real}), "b": ModelInfo("B", "B", "",
                                                                      {"n": integer})}
    from uvms_cosim.cosim.scenario import Experiment, Scenario

    scenario = Scenario(Path("t.toml"), "t", "", Experiment(0.0, 1.0, 0.1), {},
                        (("a.y", "b.n"),), None, {})
    with pytest.raises(ScenarioError) as info:
        resolve(scenario, models)
    assert str(info.value) == ("t.toml: connections #1 (\"a.y\" -> \"b.n\"): types differ: "
                               "'a.y' is Real, 'b.n' is Integer")


def _string_models():
    text = VariableInfo("s", "String", "output", "discrete", 0)
    real = VariableInfo("y", "Real", "output", "continuous", 1)
    sink = VariableInfo("t", "String", "input", "discrete", 0)
    return {"a": ModelInfo("A", "A", "", {"s": text, "y": real}),
            "b": ModelInfo("B", "B", "", {"t": sink})}


def _string_scenario(connections=(), record=None):
    from uvms_cosim.cosim.scenario import Experiment, Scenario

    return Scenario(Path("t.toml"), "t", "", Experiment(0.0, 1.0, 0.1), {}, connections,
                    record, {})


def test_string_outputs_are_left_out_of_a_default_or_bare_record():
    for record in (None, ("a",)):
        system = resolve(_string_scenario(record=record), _string_models())
        assert system.record == (("a", "y"),)


def test_string_variables_cannot_be_recorded_or_connected():
    with pytest.raises(ScenarioError) as info:
        resolve(_string_scenario(record=("a.s",)), _string_models())
    assert str(info.value) == ("t.toml: record #1 (\"a.s\"): 'a.s' is a String output; only "
                               "Real, Integer, Boolean, Enumeration outputs can be recorded")
    with pytest.raises(ScenarioError) as info:
        resolve(_string_scenario(connections=(("a.s", "b.t"),)), _string_models())
    assert str(info.value) == ("t.toml: connections #1 (\"a.s\" -> \"b.t\"): 'a.s' is a "
                               "String; the master exchanges Real, Integer, Boolean, "
                               "Enumeration values only")


@pytest.mark.parametrize(("experiment", "message"), [
    ("stop = 0.2\nstep = 0.0", "experiment.step: expected a number > 0 (s), got 0.0"),
    ("stop = 0.2\nstep = -1e-3", "experiment.step: expected a number > 0 (s), got -0.001"),
    ("start = 1.0\nstop = 1.0\nstep = 1e-3",
     "experiment.stop: expected a number > start (1.0 s), got 1.0"),
    ("stop = 0.2\nstep = 3e-3",
     "experiment.step: 0.003 s does not divide the interval [0.0, 0.2] s into whole steps"),
    ("stop = 0.2", "experiment.step: missing; expected a number (s)"),
    ('stop = "5"\nstep = 1e-3', "experiment.stop: expected a number > start (0.0 s), got '5'"),
    ('stop = 0.2\nstep = 1e-3\nalgorithm = "seidel"',
     "experiment.algorithm: expected one of gauss-seidel, jacobi, got 'seidel'"),
])
def test_bad_experiment(tmp_path, experiment, message):
    text = PD_WIRING + "\n[experiment]\n" + experiment + "\n" + COMPONENTS
    assert _error(tmp_path, text) == message


@pytest.mark.parametrize(("parameters", "message"), [
    ('{ lambda1 = "300" }',
     "components.ctrl.parameters.lambda1: 'ctrl.lambda1' is Real: expected a Real number, "
     "got \"300\""),
    ("{ lambda1 = true }",
     "components.ctrl.parameters.lambda1: 'ctrl.lambda1' is Real: expected a Real number, "
     "got true"),
])
def test_parameter_of_the_wrong_type(tmp_path, parameters, message):
    text = PD_WIRING + EXPERIMENT + COMPONENTS.replace(
        'fmu = "PDController"', f'fmu = "PDController"\nparameters = {parameters}')
    assert _error(tmp_path, text) == message


def test_integer_and_boolean_parameters_are_type_checked(tmp_path):
    text = PD_WIRING + EXPERIMENT + COMPONENTS.replace(
        'fmu = "UvmsArm"', 'fmu = "UvmsArm"\nparameters = { seed = 1.5 }')
    assert _error(tmp_path, text) == (
        "components.plant.parameters.seed: 'plant.seed' is Integer: expected an Integer, got 1.5")
    text = PD_WIRING + EXPERIMENT + COMPONENTS.replace(
        'fmu = "UvmsArm"', 'fmu = "UvmsArm"\nparameters = { hydrodynamics = 1 }')
    assert _error(tmp_path, text) == (
        "components.plant.parameters.hydrodynamics: 'plant.hydrodynamics' is Boolean: "
        "expected a Boolean (true or false), got 1")


def test_vector_parameter_needs_all_its_values(tmp_path):
    text = PD_WIRING + EXPERIMENT + COMPONENTS.replace(
        'fmu = "UvmsArm"', 'fmu = "UvmsArm"\nparameters = { m = [1.0, 2.0] }')
    assert _error(tmp_path, text) == (
        "components.plant.parameters.m: expected 3 values for m[1..3], got 2")


def test_outputs_cannot_be_set(tmp_path):
    text = PD_WIRING + EXPERIMENT + COMPONENTS
    assert _error(tmp_path, text, ["plant.q[1]=1"]) == (
        "--set plant.q[1]=1: 'plant.q[1]' is an output; only parameters and input start "
        "values can be set")


@pytest.mark.parametrize(("override", "message"), [
    ("plant.m[1]=abc", "--set plant.m[1]=abc: 'plant.m[1]' is Real: expected a Real number, "
                       "got 'abc'"),
    ("plant.seed=1.5", "--set plant.seed=1.5: 'plant.seed' is Integer: expected an Integer, "
                       "got '1.5'"),
    ("plant.hydrodynamics=yes", "--set plant.hydrodynamics=yes: 'plant.hydrodynamics' is "
                                "Boolean: expected a Boolean (true or false), got 'yes'"),
    ("plant.m1=2", "--set plant.m1=2: plant (UvmsArm) has no variable 'm1' (did you mean "
                   "'m[1]'?)"),
    ("plant.m=2", "--set plant.m=2: 'plant.m' is a vector (m[1..3]); expected a list of 3 "
                  "values, e.g. plant.m=[..., ..., ...], or one element, e.g. "
                  "plant.m[1]=..."),
    ("arm.m[1]=2", "--set arm.m[1]=2: unknown instance 'arm'; the instances are plant, traj, "
                   "ctrl"),
    ("plant.m[1]", "--set plant.m[1]: expected INSTANCE.VARIABLE=VALUE"),
])
def test_bad_override(tmp_path, override, message):
    assert _error(tmp_path, PD_WIRING + EXPERIMENT + COMPONENTS, [override]) == message


def test_record_takes_outputs_only(tmp_path):
    text = PD_WIRING + 'record = ["plant.m"]\n' + EXPERIMENT + COMPONENTS
    assert _error(tmp_path, text) == (
        "record #1 (\"plant.m\"): 'plant.m[1]' is a parameter; only outputs can be recorded")


def test_metrics_roles_must_name_outputs(tmp_path):
    text = PD_WIRING + EXPERIMENT + COMPONENTS + '\n[metrics]\nq = "plant.qq"\n'
    assert _error(tmp_path, text) == (
        "metrics.q: plant (UvmsArm) has no output 'qq' (did you mean 'q'?)")
