"""FMI 2.0 semantics with a third-party FMU (tests/c_fmu/Tank.c): an FMU that ends its
model before the stop time, Enumeration variables, and unconnected inputs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uvms_cosim.cosim.in_process import builtin_models
from uvms_cosim.cosim.master import run
from uvms_cosim.cosim.scenario import (
    ModelInfo,
    ScenarioError,
    VariableInfo,
    load_models,
    load_scenario,
    resolve,
)

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def cli(*args, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uvms_cosim", *map(str, args)],
                          capture_output=True, text=True, timeout=600, cwd=cwd)


def _tank_scenario(folder: Path, tank_fmu: Path, body: str, name: str = "tanks") -> Path:
    """A scenario file next to a copy of Tank.fmu; ``body`` holds its tables."""
    (folder / "Tank.fmu").write_bytes(tank_fmu.read_bytes())
    path = folder / f"{name}.toml"
    path.write_text(body, encoding="utf-8")
    return path


def _system(path: Path, overrides=(), strict: bool = False):
    scenario = load_scenario(path)
    return resolve(scenario, load_models(scenario, path.parent), overrides, strict)


ONE_TANK = """
[experiment]
stop = 5.0
step = 0.1

[components.tank]
fmu = "Tank.fmu"
parameters = { inflow = 0.3, valve = "open" }
"""


# --------------------------------------------------------------------------- ending early
@pytest.mark.fmi
def test_an_fmu_that_ends_its_model_stops_the_run_with_its_last_row(tmp_path, tank_fmu):
    from fmpy import simulate_fmu

    result = run(_system(_tank_scenario(tmp_path, tank_fmu, ONE_TANK)))
    assert result.partial is None
    assert result.columns == ["tank.volume", "tank.steps", "tank.valve_state", "tank.full"]
    # The tank fills during the 34th step, from t_33 = 3.3 s: the last row is at the
    # instant it is full, the FMU's fmi2LastSuccessfulTime.
    volumes = [0.0]
    for _ in range(33):
        volumes.append(volumes[-1] + 0.3 * 0.1)
    end = 33 * 0.1 + (1.0 - volumes[-1]) / 0.3
    assert result.steps == 34
    assert result.time.tolist() == [k * 0.1 for k in range(34)] + [end]
    assert result.signal("tank.volume").tolist() == [*volumes, 1.0]
    assert result.data[-1].tolist() == [1.0, 34.0, 2.0, 1.0]
    assert result.stopped_early == {
        "time": end, "instance": "tank",
        "reason": f"tank (Tank) ended the simulation at t = {end:.6g} s (fmi2Terminated in "
                  "the step from 3.3 s): the tank is full: the model ends here"}
    # fmpy, another host, ends at the same row (its step sizes differ from h in the
    # last bits, so its Real values do too).
    other = simulate_fmu(str(tmp_path / "Tank.fmu"), start_values={"inflow": 0.3},
                         stop_time=5.0, step_size=0.1, output_interval=0.1,
                         output=["volume", "steps", "valve_state", "full"])
    assert len(other) == len(result.time)
    for j, name in enumerate(["steps", "valve_state", "full"], start=1):
        assert other[name].astype(float).tolist() == result.data[:, j].tolist(), name
    assert other["volume"] == pytest.approx(result.signal("tank.volume"), rel=1e-12)
    assert other["time"] == pytest.approx(result.time, rel=1e-12)


@pytest.mark.fmi
def test_an_fmu_that_ends_without_progress_leaves_the_row_before_as_the_last(tmp_path,
                                                                             tank_fmu):
    path = _tank_scenario(tmp_path, tank_fmu, ONE_TANK.replace("inflow = 0.3,",
                                                               "inflow = 0.3, v0 = 1.0,"))
    result = run(_system(path))  # full from the start: the first step ends at t = 0
    assert result.partial is None
    assert (result.steps, result.time.tolist()) == (0, [0.0])
    assert result.data.tolist() == [[1.0, 0.0, 2.0, 1.0]]
    assert result.stopped_early["time"] == 0.0


@pytest.mark.fmi
def test_the_other_fmus_finish_the_step_in_which_one_ended(tmp_path, tank_fmu):
    path = _tank_scenario(tmp_path, tank_fmu, """
connections = [["a.valve_state", "b.valve"]]

[experiment]
stop = 5.0
step = 0.1

[components.a]
fmu = "Tank.fmu"
parameters = { inflow = 0.3 }

[components.b]
fmu = "Tank.fmu"
parameters = { inflow = 0.1, capacity = 10.0 }
""")
    result = run(_system(path))
    assert result.partial is None and result.stopped_early["instance"] == "a"
    assert result.steps == 34 and len(result.time) == 35
    last = dict(zip(result.columns, result.data[-1]))
    assert last["a.volume"] == 1.0 and last["a.full"] == 1.0
    b = 0.0
    for _ in range(34):  # b took the whole 34th step, to 3.4 s
        b += 0.1 * 0.1
    assert last["b.volume"] == b and last["b.steps"] == 34.0


@pytest.mark.fmi
def test_cli_run_that_an_fmu_ends_exits_0_with_stopped_early(tmp_path, tank_fmu):
    path = _tank_scenario(tmp_path, tank_fmu, ONE_TANK, name="one")
    done = cli("run", path, "--out", tmp_path / "out", "--no-figures", "--quiet")
    assert done.returncode == 0, done.stderr
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    end = metrics["stopped_early"]["time"]
    assert end == pytest.approx(10 / 3, rel=1e-14)
    assert metrics["partial"] is None and metrics["steps"] == 34
    assert done.stderr == (f"uvms-cosim: one: stopped early: {metrics['stopped_early']['reason']}"
                           "\n")
    rows = np.loadtxt(tmp_path / "out" / "results.csv", delimiter=",", skiprows=1)
    assert rows.shape == (35, 5)
    assert rows[-1].tolist() == [end, 1.0, 34.0, 2.0, 1.0]


@pytest.mark.fmi
def test_cli_compare_names_the_run_that_an_fmu_ended(tmp_path, tank_fmu):
    path = _tank_scenario(tmp_path, tank_fmu, ONE_TANK, name="one")
    done = cli("compare", path, path, "--out", tmp_path / "cmp", "--no-figures", "--quiet")
    assert done.returncode == 0, done.stderr
    metrics = json.loads((tmp_path / "cmp" / "metrics.json").read_text())["metrics"]
    assert list(metrics) == ["one", "one-2"]
    lines = done.stderr.splitlines()
    for label in metrics:
        reason = metrics[label]["stopped_early"]["reason"]
        assert f"uvms-cosim: {label}: stopped early: {reason}" in lines


# --------------------------------------------------------------------------- enumerations
@pytest.mark.fmi
def test_enumeration_is_read_with_its_items_and_connects_to_an_enumeration(tmp_path,
                                                                           tank_fmu):
    path = _tank_scenario(tmp_path, tank_fmu, """
connections = [["a.valve_state", "b.valve"]]

[experiment]
stop = 1.0
step = 0.1

[components.a]
fmu = "Tank.fmu"
parameters = { valve = "closed", inflow = 0.3 }

[components.b]
fmu = "Tank.fmu"
parameters = { inflow = 0.3 }
""")
    system = _system(path)
    valve = system.models["a"].variables["valve"]
    assert (valve.type, valve.declared_type, valve.items) == (
        "Enumeration", "Valve", (("closed", 1), ("open", 2)))
    assert system.values["a"]["valve"] == 1
    result = run(system)
    # a's closed valve reaches b through the connection: neither tank fills.
    assert set(result.signal("b.valve_state")) == {1.0}
    assert set(result.signal("b.volume")) == {0.0}


@pytest.mark.fmi
def test_integer_to_enumeration_connection_is_refused_at_load_time(tmp_path, tank_fmu):
    path = _tank_scenario(tmp_path, tank_fmu, """
connections = [["a.steps", "b.valve"]]

[experiment]
stop = 1.0
step = 0.1

[components.a]
fmu = "Tank.fmu"

[components.b]
fmu = "Tank.fmu"
""")
    with pytest.raises(ScenarioError) as info:
        _system(path)
    assert str(info.value) == (f"{path}: connections #1 (\"a.steps\" -> \"b.valve\"): types "
                               "differ: 'a.steps' is Integer, 'b.valve' is Enumeration")
    done = cli("run", path, "--out", tmp_path / "out", "--quiet")
    assert done.returncode == 2
    assert done.stderr == f"uvms-cosim: error: {info.value}\n"
    assert not (tmp_path / "out").exists()


@pytest.mark.fmi
@pytest.mark.parametrize(("parameters", "overrides", "message"), [
    ("valve = 3", (), "components.tank.parameters.valve: 'tank.valve' is Enumeration: "
     "expected an item of Valve (closed = 1, open = 2) by name or value, got 3"),
    ('valve = "half"', (), "components.tank.parameters.valve: 'tank.valve' is Enumeration: "
     "expected an item of Valve (closed = 1, open = 2) by name or value, got 'half'"),
    ("valve = true", (), "components.tank.parameters.valve: 'tank.valve' is Enumeration: "
     "expected an item of Valve (closed = 1, open = 2) by name or value, got true"),
    ("valve = 1.0", (), "components.tank.parameters.valve: 'tank.valve' is Enumeration: "
     "expected an item of Valve (closed = 1, open = 2) by name or value, got 1.0"),
    ("", ("tank.valve=7",), "--set tank.valve=7: 'tank.valve' is Enumeration: expected an "
     "item of Valve (closed = 1, open = 2) by name or value, got '7'"),
    ("", ("tank.valve=shut",), "--set tank.valve=shut: 'tank.valve' is Enumeration: "
     "expected an item of Valve (closed = 1, open = 2) by name or value, got 'shut'"),
])
def test_enumeration_values_are_checked_against_the_declared_items(tmp_path, tank_fmu,
                                                                   parameters, overrides,
                                                                   message):
    path = _tank_scenario(tmp_path, tank_fmu, f"""
[experiment]
stop = 1.0
step = 0.1

[components.tank]
fmu = "Tank.fmu"
parameters = {{ {parameters} }}
""")
    with pytest.raises(ScenarioError) as info:
        _system(path, overrides)
    assert str(info.value) == f"{path}: {message}"


@pytest.mark.fmi
@pytest.mark.parametrize(("parameters", "overrides", "value"), [
    ('valve = "closed"', (), 1), ("valve = 2", (), 2), ("", ("tank.valve=closed",), 1),
    ("", ("tank.valve=2",), 2), ("", (" tank.valve = open ",), 2),
])
def test_enumeration_values_by_name_or_number(tmp_path, tank_fmu, parameters, overrides,
                                              value):
    path = _tank_scenario(tmp_path, tank_fmu, f"""
[experiment]
stop = 1.0
step = 0.1

[components.tank]
fmu = "Tank.fmu"
parameters = {{ {", ".join(["inflow = 0.1", parameters] if parameters else ["inflow = 0.1"])} }}
""")
    assert _system(path, overrides).values["tank"]["valve"] == value


def _enumeration_model(name: str, items: tuple[tuple[str, int], ...], causality: str,
                       type_name: str = "Mode") -> ModelInfo:
    variable = VariableInfo("m", "Enumeration", causality, "discrete", 0,
                            declared_type=type_name, items=items)
    deps = {"m": frozenset()} if causality == "output" else {}
    return ModelInfo(name, name, "", {"m": variable}, deps)


def test_enumerations_with_other_items_do_not_connect(tmp_path):
    path = tmp_path / "e.toml"
    path.write_text("""connections = [["a.m", "b.m"]]
[experiment]
stop = 1.0
step = 0.5
[components.a]
fmu = "UvmsArm"
[components.b]
fmu = "UvmsArm"
""", encoding="utf-8")
    scenario = load_scenario(path)
    a = _enumeration_model("A", (("off", 0), ("on", 1)), "output")
    same = _enumeration_model("B", (("on", 1), ("off", 0)), "input", "Switch")
    assert len(resolve(scenario, {"a": a, "b": same}).connections) == 1
    other = _enumeration_model("B", (("off", 0), ("on", 1), ("boost", 2)), "input")
    with pytest.raises(ScenarioError) as info:
        resolve(scenario, {"a": a, "b": other})
    assert str(info.value) == (f"{path}: connections #1 (\"a.m\" -> \"b.m\"): enumerations "
                               "differ: 'a.m' is Mode (off = 0, on = 1), 'b.m' is Mode (off = "
                               "0, on = 1, boost = 2)")


# --------------------------------------------------------------------------- unconnected
def _nn_without_currents(tmp_path: Path, extra: str = "", experiment: str = "") -> Path:
    """paper-nn.toml without its plant.i -> ctrl.i connection, 20 ms long."""
    text = (SCENARIOS / "paper-nn.toml").read_text(encoding="utf-8")
    assert '    ["plant.i", "ctrl.i"],\n' in text and "stop = 5.0\n" in text
    text = text.replace('    ["plant.i", "ctrl.i"],\n', "")
    text = text.replace("stop = 5.0\n", "stop = 0.02\n" + experiment) + extra
    path = tmp_path / "nn-open.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _builtin_system(path: Path, strict: bool = False):
    scenario = load_scenario(path)
    return resolve(scenario, builtin_models(scenario), (), strict)


def test_unconnected_inputs_and_lone_instances_are_listed(tmp_path):
    system = _builtin_system(_nn_without_currents(tmp_path, '\n[components.spare]\n'
                                                            'fmu = "JointTrajectory"\n'))
    assert system.unconnected == {"ctrl": ("i[1]", "i[2]", "i[3]")}
    assert system.isolated == ("spare",)
    assert system.unconnected_text() == (
        "unconnected inputs left at their start values: ctrl.i[1..3]; instances without "
        "any connection: spare")


def test_an_input_given_a_value_is_not_unconnected(tmp_path):
    path = _nn_without_currents(tmp_path)
    text = path.read_text().replace('fmu = "NNController"',
                                    'fmu = "NNController"\nparameters = { "i[2]" = 0.5 }')
    path.write_text(text)
    assert _builtin_system(path).unconnected == {"ctrl": ("i[1]", "i[3]")}
    assert _builtin_system(path).unconnected_text() == (
        "unconnected inputs left at their start values: ctrl.i[1], ctrl.i[3]")


@pytest.mark.parametrize("strict_in", ["argument", "file"])
def test_strict_refuses_unconnected_inputs(tmp_path, strict_in):
    path = _nn_without_currents(tmp_path, experiment="strict = true\n"
                                if strict_in == "file" else "")
    with pytest.raises(ScenarioError) as info:
        _builtin_system(path, strict=strict_in == "argument")
    assert str(info.value) == (f"{path}: connections: unconnected inputs left at their start "
                               "values: ctrl.i[1..3]; strict mode wants every input "
                               "connected or given a value")


def test_strict_in_the_file_must_be_a_boolean(tmp_path):
    path = _nn_without_currents(tmp_path, experiment="strict = 1\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path}: experiment.strict: expected true or false, got 1"


@pytest.mark.fmi
def test_cli_warns_about_unconnected_inputs_and_records_them(tmp_path, fmus):
    path = _nn_without_currents(tmp_path)
    fmu_dir = next(iter(fmus.values())).parent
    done = cli("run", path, "--fmu-dir", fmu_dir, "--out", tmp_path / "out", "--no-figures",
               "--quiet")
    assert done.returncode == 0, done.stderr
    assert done.stderr == ("uvms-cosim: warning: paper-nn: unconnected inputs left at their "
                           "start values: ctrl.i[1..3] (--strict makes this an error)\n")
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["unconnected"] == {"inputs": {"ctrl": ["i[1]", "i[2]", "i[3]"]},
                                      "instances": []}
    strict = cli("run", path, "--fmu-dir", fmu_dir, "--out", tmp_path / "strict", "--quiet",
                 "--strict")
    assert strict.returncode == 2
    assert strict.stderr == (f"uvms-cosim: error: {path}: connections: unconnected inputs "
                             "left at their start values: ctrl.i[1..3]; strict mode wants "
                             "every input connected or given a value\n")
    assert not (tmp_path / "strict").exists()


@pytest.mark.parametrize("name", sorted(p.name for p in SCENARIOS.glob("*.toml")
                                        if not p.name.startswith("sweep-")))
def test_shipped_scenarios_leave_no_input_unconnected(name):
    system = _builtin_system(SCENARIOS / name, strict=True)
    assert system.unconnected == {} and system.isolated == ()
