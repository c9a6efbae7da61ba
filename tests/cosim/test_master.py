"""The co-simulation master: exchange order, and a non-UVMS FMU through it."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from uvms_cosim.cosim.master import AlgebraicLoopError, Read, Send, exchange_order, run, step_plan
from uvms_cosim.cosim.scenario import (
    Connection,
    ModelInfo,
    System,
    VariableInfo,
    load_models,
    load_scenario,
    resolve,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "toy_fmu"))
from build_toy import build_toy  # noqa: E402


# --------------------------------------------------------------------------- ordering
def _model(name: str, inputs: list[str], outputs: dict[str, list[str] | None]) -> ModelInfo:
    """A fake model description: outputs map to the inputs they depend on (None: all)."""
    variables = {}
    for vr, n in enumerate(inputs):
        variables[n] = VariableInfo(n, "Real", "input", "continuous", vr)
    for vr, n in enumerate(outputs, start=len(inputs)):
        variables[n] = VariableInfo(n, "Real", "output", "continuous", vr)
    deps = {n: (None if d is None else frozenset(d)) for n, d in outputs.items()}
    return ModelInfo(name, name, "", variables, deps)


def _c(src: str, dst: str) -> Connection:
    a, _, va = src.partition(".")
    b, _, vb = dst.partition(".")
    return Connection(a, va, b, vb, "Real")


PLANT = _model("Plant", ["u"], {"y": []})
CONTROLLER = _model("Controller", ["y", "r"], {"u": ["y", "r"]})
REFERENCE = _model("Reference", [], {"r": []})


def test_feedthrough_component_comes_after_its_sources():
    models = {"ctrl": CONTROLLER, "plant": PLANT, "ref": REFERENCE}
    connections = [_c("plant.y", "ctrl.y"), _c("ref.r", "ctrl.r"), _c("ctrl.u", "plant.u")]
    assert exchange_order(models, connections) == ["plant", "ref", "ctrl"]


def test_chain_of_feedthrough_components_is_ordered_along_the_chain():
    gain = _model("Gain", ["x"], {"z": ["x"]})
    models = {"g2": gain, "g1": gain, "src": REFERENCE, "sink": PLANT}
    connections = [_c("g1.z", "g2.x"), _c("src.r", "g1.x"), _c("g2.z", "sink.u")]
    assert exchange_order(models, connections) == ["src", "g1", "g2", "sink"]


def test_unconnected_feedthrough_output_imposes_no_order():
    # Recorded outputs are read after every exchange, so only connected ones matter.
    gain = _model("Gain", ["x"], {"z": ["x"]})
    models = {"g": gain, "src": REFERENCE}
    assert exchange_order(models, [_c("src.r", "g.x")]) == ["g", "src"]


def test_missing_dependencies_attribute_means_every_input():
    # Two outputs without a dependencies attribute feeding each other: a loop.
    a = _model("A", ["in"], {"out": None})
    models = {"a": a, "b": a}
    connections = [_c("a.out", "b.in"), _c("b.out", "a.in")]
    with pytest.raises(AlgebraicLoopError) as info:
        exchange_order(models, connections)
    assert str(info.value) == (
        "algebraic loop of direct feedthrough: a -> b -> a; the outputs of each of a, b "
        "depend directly on inputs fed by the next, so no exchange order exists (break the "
        "loop with a component whose connected outputs do not depend on its inputs)")


def test_dependency_on_one_input_only_creates_no_loop():
    # z depends on x1 only; the feedback into x2 closes no algebraic loop.
    partial = _model("P", ["x1", "x2"], {"z": ["x1"]})
    gain = _model("Gain", ["x"], {"w": ["x"]})
    models = {"p": partial, "g": gain, "src": REFERENCE}
    connections = [_c("src.r", "p.x1"), _c("p.z", "g.x"), _c("g.w", "p.x2")]
    assert exchange_order(models, connections) == ["src", "p", "g"]


def test_loop_through_three_components_is_named():
    gain = _model("Gain", ["x"], {"z": ["x"]})
    models = {"a": gain, "b": gain, "c": gain, "d": PLANT}
    connections = [_c("a.z", "b.x"), _c("b.z", "c.x"), _c("c.z", "a.x")]
    with pytest.raises(AlgebraicLoopError, match=r"^algebraic loop of direct feedthrough: "
                                                 r"a -> b -> c -> a;"):
        exchange_order(models, connections)


# --------------------------------------------------------------------------- step plan
def _plan_system(models, connections, record) -> System:
    pairs = tuple(tuple(r.split(".")) for r in record)
    return System(None, models, {i: {} for i in models}, tuple(connections), pairs, {})


LOOP_MODELS = {
    "ctrl": _model("Controller", ["y", "r"], {"u": ["y", "r"], "e": ["y", "r"]}),
    "plant": _model("Plant", ["u"], {"y": [], "energy": []}),
    "ref": REFERENCE,
}
LOOP_CONNECTIONS = [_c("plant.y", "ctrl.y"), _c("ref.r", "ctrl.r"), _c("ctrl.u", "plant.u")]


def test_each_fmu_is_read_once_per_step_for_its_connections_and_its_recording():
    record = ["ctrl.u", "ctrl.e", "plant.y", "plant.energy", "ref.r"]
    plan = step_plan(_plan_system(LOOP_MODELS, LOOP_CONNECTIONS, record))
    assert plan.reads == (
        Read("plant", "Real", ("y", "energy"), 0, (Send("ctrl", 0, ("y",)),)),
        Read("ref", "Real", ("r",), 2, (Send("ctrl", 0, ("r",)),)),
        Read("ctrl", "Real", ("u", "e"), 3, (Send("plant", 0, ("u",)),)),
    )
    assert plan.late == ()
    assert plan.steps == ("plant", "ref", "ctrl")
    # The recorded values are where the reads put them: ctrl.u at 3, ctrl.e at 4, ...
    assert plan.record == (("Real", 3), ("Real", 4), ("Real", 0), ("Real", 1), ("Real", 2))


def test_recorded_output_that_depends_on_an_input_set_later_is_read_after_the_exchange():
    # g comes first (its connected output w does not depend on x), so its recorded z,
    # which does, must wait for src's value: the late read, as before the exchange
    # was merged into one read per FMU. Jacobi reads everything before any set.
    gain = _model("Gain", ["x"], {"z": ["x"], "w": []})
    models = {"g": gain, "src": REFERENCE, "sink": PLANT}
    connections = [_c("src.r", "g.x"), _c("g.w", "sink.u")]
    record = ["g.z", "g.w", "src.r"]
    system = _plan_system(models, connections, record)
    seidel = step_plan(system)
    assert [r.instance for r in seidel.reads] == ["g", "src"]
    assert seidel.reads[0].variables == ("w",)
    assert seidel.late == (Read("g", "Real", ("z",), 2),)
    assert seidel.record == (("Real", 2), ("Real", 0), ("Real", 1))
    jacobi = step_plan(system, "jacobi")
    assert jacobi.late == ()
    assert jacobi.reads[0].variables == ("w", "z")


def test_an_output_feeding_two_fmus_is_read_once_per_destination_run():
    models = {"ref": REFERENCE, "a": PLANT, "b": PLANT}
    connections = [_c("ref.r", "b.u"), _c("ref.r", "a.u")]
    plan = step_plan(_plan_system(models, connections, ["ref.r", "a.y"]))
    assert plan.reads[0] == Read("ref", "Real", ("r", "r"), 0,
                                 (Send("a", 0, ("u",)), Send("b", 1, ("u",))))
    assert plan.record == (("Real", 0), ("Real", 2))


# --------------------------------------------------------------------------- toy FMU
@pytest.fixture(scope="module")
def toy_fmu(tmp_path_factory) -> Path:
    return build_toy(tmp_path_factory.mktemp("toy"))


def _scenario(folder: Path, fmu: Path, *, a: str = "", stop: float = 1.0, step: float = 0.1,
              algorithm: str = "gauss-seidel") -> Path:
    text = f"""
connections = [["a.y", "b.u"]]

[experiment]
stop = {stop}
step = {step}
algorithm = "{algorithm}"

[components.a]
fmu = "{fmu.name}"
parameters = {{ u = 1.0, tau = 0.5, gain = 2.0{a} }}

[components.b]
fmu = "{fmu.name}"
parameters = {{ tau = 0.2, invert = true, y0 = 0.25 }}
"""
    path = folder / "toy.toml"
    path.write_text(text, encoding="utf-8")
    (folder / fmu.name).write_bytes(fmu.read_bytes())
    return path


def _system(path: Path, overrides=()):
    scenario = load_scenario(path)
    return resolve(scenario, load_models(scenario, path.parent), overrides)


def _expected(time: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """a.y in closed form; b.y by the exact zero-order-hold recursion."""
    ya = 2.0 * (1.0 - np.exp(-time / 0.5))
    yb = np.empty_like(time)
    yb[0] = 0.25
    decay = math.exp(-h / 0.2)
    for k in range(len(time) - 1):
        target = -ya[k]  # invert: k = -gain, gain 1
        yb[k + 1] = target + (yb[k] - target) * decay
    return ya, yb


@pytest.mark.fmi
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_toy_fmu_matches_the_analytic_solution(tmp_path, toy_fmu, algorithm):
    system = _system(_scenario(tmp_path, toy_fmu, algorithm=algorithm))
    result = run(system)
    assert result.partial is None
    assert result.steps == 10
    assert result.columns == ["a.y", "a.steps", "a.positive", "b.y", "b.steps", "b.positive"]
    np.testing.assert_array_equal(result.time, 0.1 * np.arange(11))
    ya, yb = _expected(result.time, 0.1)
    np.testing.assert_allclose(result.signal("a.y"), ya, rtol=0, atol=1e-14)
    np.testing.assert_allclose(result.signal("b.y"), yb, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(result.signal("b.steps"), np.arange(11))
    np.testing.assert_array_equal(result.signal("b.positive"), yb > 0)


@pytest.mark.fmi
def test_toy_fmu_failure_midway_keeps_the_rows_recorded(tmp_path, toy_fmu):
    system = _system(_scenario(tmp_path, toy_fmu, a=", fail_at = 4"))
    result = run(system)
    assert result.steps == 3
    assert len(result.time) == 4
    assert result.partial == {
        "time": pytest.approx(0.3), "instance": "a",
        "reason": "a (FirstOrder): doStep failed at t = 0.3 s: step 4 at t=0.30000000000000004 "
                  "s refused on purpose (fmi2DoStep returned discard)",
    }
    ya, _ = _expected(result.time, 0.1)
    np.testing.assert_allclose(result.signal("a.y"), ya, rtol=0, atol=1e-14)


@pytest.mark.fmi
def test_toy_fmu_rejecting_a_parameter_reports_its_own_message(tmp_path, toy_fmu):
    from uvms_cosim.cosim.master import InitializationError

    system = _system(_scenario(tmp_path, toy_fmu), ["b.tau=-1"])
    with pytest.raises(InitializationError) as info:
        run(system)
    assert str(info.value) == ("b (FirstOrder): initialization failed: tau must be > 0 s, "
                               "got -1.0 (fmi2ExitInitializationMode returned fatal)")


def _spy_on_ending_calls(monkeypatch) -> list[tuple[str, str]]:
    """(instance, function) of every fmi2Terminate and fmi2FreeInstance the master makes."""
    from fmpy.fmi2 import FMU2Slave

    calls: list[tuple[str, str]] = []
    for name in ("terminate", "freeInstance"):
        original = getattr(FMU2Slave, name)

        def spy(self, *args, _name=name, _original=original, **kwargs):
            calls.append((self.instanceName, _name))
            return _original(self, *args, **kwargs)

        monkeypatch.setattr(FMU2Slave, name, spy)
    return calls


@pytest.mark.fmi
def test_an_instance_that_returned_fatal_is_not_called_again(tmp_path, toy_fmu, monkeypatch):
    # FMI 2.0: after fmi2Fatal no function of the instance may be called, not even
    # fmi2FreeInstance; pythonfmu has then already released the slave's objects.
    from uvms_cosim.cosim.master import InitializationError

    calls = _spy_on_ending_calls(monkeypatch)
    system = _system(_scenario(tmp_path, toy_fmu), ["b.tau=-1"])
    with pytest.raises(InitializationError, match="returned fatal"):
        run(system)
    assert calls == [("a", "terminate"), ("a", "freeInstance")]


@pytest.mark.fmi
def test_a_python_exception_in_a_third_party_fmu_is_reported_with_its_text(
        tmp_path, toy_fmu, monkeypatch):
    # A bare pythonfmu FMU: its binary reports the exception's text only, as fmi2Fatal.
    calls = _spy_on_ending_calls(monkeypatch)
    result = run(_system(_scenario(tmp_path, toy_fmu, a=", fail_at = -4")))
    assert result.steps == 3
    assert result.partial["reason"] == (
        "a (FirstOrder): doStep failed at t = 0.3 s: the Python model raised "
        "RuntimeError('step 4 raises on purpose') in doStep (fmi2DoStep returned fatal)")
    assert calls == [("b", "terminate"), ("b", "freeInstance")]  # a: nothing after fatal


def test_fmu_messages_prefers_the_fmus_own_words_to_the_wrappers_echo():
    from uvms_cosim.cosim.master import LogMessage, fmu_messages

    def log(*texts: str) -> list[LogMessage]:
        return [LogMessage("x", "Error", "logStatusError", t) for t in texts]

    own = "x: fmi2DoStep at t = 1 s: ValueError: bad (uvms_cosim/model/plant.py, line 3)"
    python = "Fatal py exception encountered: [doStep] PyObject_CallMethod\n'bad'"
    guard = ("fmi2DoStep failed in the Python model (see the messages before this one); the "
             "instance can now only be reset or freed")
    assert fmu_messages(log(own, python, guard), "x") == own[3:]
    assert fmu_messages(log(python, guard), "x") == "the Python model raised 'bad' in doStep"
    assert fmu_messages(log(guard), "x") == guard
    assert fmu_messages([LogMessage("x", "Warning", "", "careful"),
                         LogMessage("y", "Error", "", "not mine")], "x") == "careful"
