"""The reset and FMU-state checks of ``uvms-cosim validate`` name the calls of the FMI
version under test (fmi2Reset / fmi3Reset, fmi2SetFMUstate / fmi3SetFMUState)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from uvms_cosim.fmi import validate


class _Slave:
    """An instance whose calls do nothing (the fake FMU below makes the outputs)."""

    def __getattr__(self, name):
        return lambda *args, **kwargs: None


def _drifting(base: type) -> validate.FmuUnderTest:
    """An FMU of class ``base`` whose output differs in every run: restoring a state or
    resetting never repeats a run."""

    class Drifting(base):
        exercise_parameters: dict = {}
        output_names = ["y"]

        def __init__(self) -> None:  # no file: the calls below make the runs
            self.md = SimpleNamespace(coSimulation=SimpleNamespace(
                canGetAndSetFMUstate=True, canSerializeFMUstate=True))
            self.runs = 0
            self.calls: list[str] = []  # what the checks asked of the FMU, in order

        def start(self, stage, name="validate"):
            return _Slave(), None

        def instantiate(self, name="validate", guid=None):
            self.calls.append(f"instantiate {name}")
            return _Slave(), None

        def initialize(self, slave, parameters) -> None:
            self.calls.append("initialize")

        def set_values(self, slave, values) -> None:
            self.calls.append("set_values")

        def free(self, slave) -> None:
            self.calls.append("free")

        def run(self, slave, k0, k1):
            self.runs += 1
            return [[float(self.runs)] for _ in range(k0, k1 + 1)]

    return Drifting()


@pytest.mark.parametrize("base, reset, set_state", [
    (validate.FmuUnderTest, "fmi2Reset", "fmi2SetFMUstate"),
    (validate.Fmu3UnderTest, "fmi3Reset", "fmi3SetFMUState")])
def test_failed_reset_and_state_checks_name_the_calls_of_the_version(base, reset, set_state):
    state = validate.check_state(_drifting(base))
    assert (state.result, state.detail) == (
        "failed", f"after {set_state} the outputs differ: y at step {validate.SAVE_AFTER}: "
                  "3.0 against 2.0")
    fmu = _drifting(base)
    check = validate.check_reset(fmu)
    assert check.result == "failed"
    # Every instance the check made was initialized before its run and freed after.
    assert fmu.calls.count("free") == sum(c.startswith("instantiate") for c in fmu.calls) == 2
    assert fmu.calls.count("initialize") == fmu.runs == 3
    assert check.problems == [
        f"the run after {reset} differs from a fresh instance's: y at step 0: 2.0 against 3.0",
        "two fresh instances' runs differ: y at step 0: 1.0 against 3.0"]
