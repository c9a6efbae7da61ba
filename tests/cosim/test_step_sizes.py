"""Every communication step a host may choose, through the co-simulation.

A run at any step either finishes or, where the closed loop diverges at that step,
ends as a partial result that names the instance, the call, the time and what
stopped being finite: in process for the whole grid, through the FMUs for a few
representative steps, and both paths agree on where a run ends.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from uvms_cosim.cosim.service import execute, prepare
from uvms_cosim.studies.metrics import ORDER, VEHICLE_KEYS, metrics_table
from uvms_cosim.studies.run_metrics import run_metrics

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
STEPS = (1e-4, 1e-3, 2e-3, 5e-3, 1e-2, 2e-2, 5e-2, 0.1, 0.5, 1.0)
N = 40
"""Communication steps per run: short runs, long enough for the loop to diverge."""

CAUSE = (r"(doStep|fmi2DoStep|computing the outputs|fmi2GetReal) at t = \S+ s: "
         r".*(not finite|beyond the float range)")


def at_step(tmp_path: Path, name: str, step: float, steps: int = N) -> Path:
    """A copy of a shipped scenario at communication step ``step``, ``steps`` steps long."""
    text = (SCENARIOS / f"{name}.toml").read_text(encoding="utf-8")
    assert "stop = 5.0" in text and "step = 1e-3" in text
    text = text.replace("stop = 5.0", f"stop = {steps * step!r}")
    path = tmp_path / f"{name}-{step!r}.toml"
    path.write_text(text.replace("step = 1e-3", f"step = {step!r}"), encoding="utf-8")
    return path


def check_outcome(result, step: float) -> None:
    """A finished run, or a partial one that says where and why it ended."""
    assert np.all(np.isfinite(result.data))
    np.testing.assert_array_equal(result.time, np.arange(len(result.time)) * step)
    if result.partial is None:
        assert (result.steps, len(result.time)) == (N, N + 1)
        return
    partial = result.partial
    assert partial["time"] == result.steps * step
    assert partial["instance"] in ("plant", "ctrl")
    assert re.fullmatch(rf"{partial['instance']} \((UvmsArm|NNController|PDController)\): "
                        rf"{CAUSE}.*: the closed loop diverged( \(.*\))?",
                        partial["reason"]), partial["reason"]
    assert len(result.time) in (result.steps, result.steps + 1)


@pytest.mark.parametrize("name", ["paper-nn", "paper-pd"])
@pytest.mark.parametrize("step", STEPS)
def test_in_process_a_run_finishes_or_ends_as_a_marked_partial_result(tmp_path, name, step):
    prepared = prepare(at_step(tmp_path, name, step), in_process=True)
    result = execute(prepared, progress=False)
    check_outcome(result, step)
    table = metrics_table([(name, run_metrics(prepared, result, []))]).splitlines()
    rows = [line for line in table[2:] if line.startswith("| ")]
    assert len(rows) == len(ORDER) - len(VEHICLE_KEYS)  # no vehicle here
    if result.partial is None:
        assert not any("PARTIAL" in row for row in rows)
    else:
        assert all(row.endswith("| PARTIAL |") for row in rows), table
        assert result.log[0].message in result.partial["reason"]


def test_the_in_process_grid_holds_both_outcomes(tmp_path):
    outcomes = {}
    for step in (1e-3, 5e-2):
        result = execute(prepare(at_step(tmp_path, "paper-nn", step), in_process=True),
                         progress=False)
        outcomes[step] = result.partial
    assert outcomes[1e-3] is None
    assert outcomes[5e-2] == {
        "time": 0.2, "instance": "plant",
        "reason": "plant (UvmsArm): doStep at t = 0.2 s: the arm's state is not finite after "
                  "the step (q[1] = nan): the closed loop diverged"}


@pytest.mark.fmi
@pytest.mark.parametrize(("name", "step"), [("paper-nn", 1e-3), ("paper-nn", 5e-2),
                                            ("paper-pd", 1e-6), ("paper-pd", 0.1),
                                            ("paper-pd", 1.0)])
def test_through_the_fmus_a_run_ends_where_it_ends_in_process(tmp_path, fmus, name, step):
    scenario = at_step(tmp_path, name, step)
    fmu_dir = next(iter(fmus.values())).parent
    result = execute(prepare(scenario, fmu_dir=fmu_dir, build=False), progress=False)
    check_outcome(result, step)
    reference = execute(prepare(scenario, in_process=True), progress=False)
    assert result.steps == reference.steps
    # The paths differ by round-off (the FMUs count their time by adding the steps),
    # which a loop near its stability limit amplifies from step to step: the first
    # steps agree closely, the outcome exactly.
    np.testing.assert_allclose(result.data[:10], reference.data[:10], rtol=1e-9, atol=1e-9)
    if reference.partial is None:
        assert result.partial is None
    else:
        assert {k: result.partial[k] for k in ("time", "instance")} == {
            k: reference.partial[k] for k in ("time", "instance")}
        # The FMU says what the model said, prefixed with the FMI function.
        assert result.partial["reason"].startswith(
            reference.partial["reason"].replace(": doStep at", ": fmi2DoStep at"))
    # After the failure only what FMI 2.0 allows was called (the guard names the rest).
    assert not [m for m in result.log if "is not allowed" in m.message]


@pytest.mark.fmi
def test_a_failed_instance_is_freed_without_fmi2terminate(tmp_path, fmus, monkeypatch):
    from fmpy.fmi2 import FMU2Slave

    calls: list[tuple[str, str]] = []
    for function in ("terminate", "freeInstance"):
        original = getattr(FMU2Slave, function)

        def spy(self, *args, _function=function, _original=original, **kwargs):
            calls.append((self.instanceName, _function))
            return _original(self, *args, **kwargs)

        monkeypatch.setattr(FMU2Slave, function, spy)
    fmu_dir = next(iter(fmus.values())).parent
    prepared = prepare(at_step(tmp_path, "paper-nn", 5e-2), fmu_dir=fmu_dir, build=False)
    result = execute(prepared, progress=False)
    assert result.partial["reason"] == (
        "plant (UvmsArm): fmi2DoStep at t = 0.2 s: the arm's state is not finite after the "
        "step (q[1] = nan): the closed loop diverged (fmi2DoStep returned error)")
    assert calls == [("ctrl", "terminate"), ("ctrl", "freeInstance"),
                     ("traj", "terminate"), ("traj", "freeInstance"),
                     ("plant", "freeInstance")]
