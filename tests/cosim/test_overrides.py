"""Command-line changes to a scenario: whole vectors in --set, --stop and --step."""

from __future__ import annotations

from pathlib import Path

import pytest

from uvms_cosim import cli
from uvms_cosim.cosim.scenario import (
    ScenarioError,
    builtin_model_info,
    load_scenario,
    resolve,
    with_experiment,
)
from uvms_cosim.cosim.service import execute, prepare

PAPER_PD = Path(__file__).resolve().parents[2] / "scenarios" / "paper-pd.toml"


def _values(overrides):
    scenario = load_scenario(PAPER_PD)
    models = {inst: builtin_model_info(spec.builtin)
              for inst, spec in scenario.components.items()}
    return resolve(scenario, models, overrides).values


def test_a_vector_is_set_whole_or_by_element_alike():
    whole = _values(["plant.m=[1, 1, 3]"])["plant"]
    one = _values(["plant.m[1]=1", "plant.m[2]=1", "plant.m[3]=3"])["plant"]
    assert (whole["m[1]"], whole["m[2]"], whole["m[3]"]) == (1.0, 1.0, 3.0)
    assert whole == one
    assert _values(["plant.pulse_dir=[0,0,-1]"])["plant"]["pulse_dir[3]"] == -1.0


@pytest.mark.parametrize("text, message", [
    ("plant.m=3", "'plant.m' is a vector (m[1..3]); expected a list of 3 values, e.g. "
                  "plant.m=[..., ..., ...], or one element, e.g. plant.m[1]=..."),
    ("plant.m=[1,2]", "expected 3 values for m[1..3], got 2"),
    ("plant.m=[]", "expected 3 values for m[1..3], got 0"),
    ("plant.seed=[1]", "'plant.seed' is a scalar, got a list"),
    ("plant.m=[1,x,3]", "'plant.m[2]' is Real: expected a Real number, got 'x'"),
])
def test_bad_vector_overrides_name_the_problem(text, message):
    with pytest.raises(ScenarioError) as err:
        _values([text])
    assert str(err.value) == f"{PAPER_PD}: --set {text}: {message}"


def test_stop_and_step_replace_the_experiment():
    scenario = load_scenario(PAPER_PD)
    changed = with_experiment(scenario, stop=1.0, step=2e-3)
    assert (changed.experiment.start, changed.experiment.stop, changed.experiment.step) == \
        (0.0, 1.0, 2e-3)
    assert changed.experiment.algorithm == scenario.experiment.algorithm
    assert with_experiment(scenario) is scenario


@pytest.mark.parametrize("stop, step, message", [
    (None, 0.3, "--step: 0.3 s does not divide the interval [0.0, 5.0] s into whole steps"),
    (1.0001, None, "--stop: 0.001 s does not divide the interval [0.0, 1.0001] s into "
                   "whole steps"),
    (-1.0, None, "--stop: expected a number > start (0.0 s), got -1.0"),
    (None, 0.0, "--step: expected a number > 0 (s), got 0.0"),
    (float("nan"), None, "--stop: expected a number > start (0.0 s), got nan"),
])
def test_bad_stop_or_step_is_refused(stop, step, message):
    with pytest.raises(ScenarioError) as err:
        with_experiment(load_scenario(PAPER_PD), stop, step)
    assert str(err.value) == f"{PAPER_PD}: {message}"


def test_run_follows_stop_and_step(tmp_path, capsys):
    result = execute(prepare(PAPER_PD, in_process=True, stop=0.5, step=2e-3), progress=False)
    assert result.steps == 250 and result.time[-1] == pytest.approx(0.5)
    code = cli.main(["run", str(PAPER_PD), "--in-process", "--stop", "0.2", "--step", "0.004",
                     "--no-figures", "--quiet", "--out", str(tmp_path / "r")])
    assert code == 0
    assert "| steps |  | 50 |" in capsys.readouterr().out
    code = cli.main(["run", str(PAPER_PD), "--in-process", "--step", "0.3", "--no-figures",
                     "--quiet", "--out", str(tmp_path / "bad")])
    assert code == 2
    assert capsys.readouterr().err == (f"uvms-cosim: error: {PAPER_PD}: --step: 0.3 s does "
                                       "not divide the interval [0.0, 5.0] s into whole "
                                       "steps\n")
    assert not (tmp_path / "bad").exists()
