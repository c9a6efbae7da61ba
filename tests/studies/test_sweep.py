"""Sweep files, case expansion, the SQLite store and the reports (no cluster, no FMU)."""

from __future__ import annotations

import csv
import io
import json
import sqlite3
import tomllib
from pathlib import Path

import pytest

from uvms_cosim.cosim.scenario import load_scenario
from uvms_cosim.studies import sweep_report
from uvms_cosim.studies.sweep import (
    Progress,
    SweepError,
    case_id,
    expand_cases,
    load_sweep,
    unit_draw,
)
from uvms_cosim.studies.sweep_report import (
    scenario_toml,
    summarize,
    summary_markdown,
    write_reports,
)
from uvms_cosim.studies.sweep_store import StoreError, SweepStore

REPO = Path(__file__).resolve().parents[2]
SCENARIOS = REPO / "scenarios"


def sweep_file(folder: Path, body: str, name: str = "sweep.toml") -> Path:
    """A sweep file in ``folder`` whose scenarios are the repository's paper runs."""
    path = folder / name
    path.write_text(f'[scenarios]\nNN = "{SCENARIOS / "paper-nn.toml"}"\n'
                    f'PD = "{SCENARIOS / "paper-pd.toml"}"\n' + body, encoding="utf-8")
    return path


def test_shipped_robustness_sweep_is_50_seeds_by_nn_pd_by_three_payloads():
    spec = load_sweep(SCENARIOS / "sweep-robustness.toml")
    cases = expand_cases(spec)
    assert len(cases) == 300
    assert {c.scenario for c in cases} == {"NN", "PD"}
    assert sorted({c.params["plant.m[3]"] for c in cases}) == [2.0, 3.0, 4.0]
    assert sorted({c.params["plant.seed"] for c in cases}) == list(range(1, 51))
    assert len({c.case_id for c in cases}) == 300
    assert [c.index for c in cases] == list(range(300))


def test_case_ids_are_stable_and_depend_on_what_defines_a_case(tmp_path):
    path = sweep_file(tmp_path, '[seeds]\ncount = 2\n[grid]\n"ctrl.u_max" = [0.0, 50.0]\n')
    first = expand_cases(load_sweep(path))
    again = expand_cases(load_sweep(path))
    assert [c.case_id for c in first] == [c.case_id for c in again]
    # The id is a pure function of label, scenario bytes, experiment and overrides.
    c = first[3]
    assert c.case_id == case_id(c.scenario, c.scenario_sha, c.experiment, c.overrides)
    assert c.overrides == ("ctrl.u_max=50.0", "plant.seed=2")
    assert case_id("NN", c.scenario_sha, {"stop": 0.5}, c.overrides) != c.case_id
    assert case_id("NN", "0" * 64, {}, c.overrides) != case_id("NN", c.scenario_sha, {},
                                                               c.overrides)
    # Growing a dimension keeps the ids of the cases that were there (resume).
    path.write_text(path.read_text().replace("count = 2", "count = 3"))
    grown = {c.case_id for c in expand_cases(load_sweep(path))}
    assert {c.case_id for c in first} < grown and len(grown) == 12


def test_perturbations_are_reproducible_independent_draws_within_bounds(tmp_path):
    body = ('[[perturb]]\nname = "mass"\ntargets = ["plant.m[1]", "plant.m[2]"]'
            '\nrelative = 0.2\ndraws = 40\nseed = 7\n[grid]\n"plant.m[3]" = [3.0]\n')
    cases = [c for c in expand_cases(load_sweep(sweep_file(tmp_path, body)))
             if c.scenario == "NN"]
    assert len(cases) == 40
    m1 = [c.params["plant.m[1]"] for c in cases]
    m2 = [c.params["plant.m[2]"] for c in cases]
    # Nominal: the declared default 1 kg of both; the grid sets another variable.
    assert all(0.8 <= v <= 1.2 for v in m1 + m2) and m1 != m2
    assert {c.params["plant.m[3]"] for c in cases} == {3.0}
    assert max(m1) > 1.1 and min(m1) < 0.9  # spread over the range, not constant
    assert len(set(m1)) == 40
    assert [c.params["draw.mass"] for c in cases] == list(range(40))
    assert m1[5] == 1.0 * (1 + 0.2 * (2 * unit_draw(7, 5, "plant.m[1]") - 1))
    # The controller's nominal model is not touched.
    assert not any(k.startswith("ctrl.") for c in cases for k in c.params)


@pytest.mark.parametrize(("body", "entry", "message"), [
    ('[seeds]\ncount = 0\n', "seeds.count", "expected an integer >= 1, got 0"),
    ('[grid]\n"plant.seed" = [1]\n[seeds]\ncount = 1\n', "grid",
     "'plant.seed' is varied by more than one entry"),
    ('[[perturb]]\ntargets = ["plant.seed"]\nrelative = 0.1\ndraws = 1\nseed = 1\n',
     "perturb 'perturb1'", "'plant.seed' is not a Real parameter of UvmsArm"),
    ('[grid]\n"plant.mass[1]" = [1.0]\n', "scenarios.NN", "has no variable 'mass[1]'"),
    ('[grid]\n"plant.seed" = 1\n', "grid", "expected a non-empty list of values"),
    ('[seed]\ncount = 1\n', "seed", "unknown entry"),
])
def test_bad_sweep_files_name_the_entry(tmp_path, body, entry, message):
    with pytest.raises(SweepError) as err:
        expand_cases(load_sweep(sweep_file(tmp_path, body)))
    assert err.value.entry.startswith(entry.split(".")[0])
    assert message in str(err.value)


def test_store_is_transactional_and_refuses_to_overwrite(tmp_path):
    path = tmp_path / "out" / "sweep.sqlite"
    cases = expand_cases(load_sweep(sweep_file(tmp_path, "[seeds]\ncount = 2\n")))
    with SweepStore.open(path) as store:
        assert store.add_cases(cases) == 4
        assert store.add_cases(cases) == 0
        store.record(cases[0].case_id, "done", {"rms_ee": 0.1}, worker="w:1", run_time=0.5)
        store.record(cases[1].case_id, "failed", error="plant: m[1] must be > 0")
        with pytest.raises(KeyError):
            store.record("nope", "done", {})
    # Another connection (another process) sees every committed result.
    rows = dict(sqlite3.connect(path).execute("SELECT case_id, status FROM cases"))
    assert sorted(rows.values()) == ["done", "failed", "pending", "pending"]
    with pytest.raises(StoreError, match="--resume"):
        SweepStore.open(path)
    with SweepStore.open(path, resume=True) as store:
        got = store.rows()
    assert [r.index for r in got] == [0, 1, 2, 3]
    assert got[0].metrics == {"rms_ee": 0.1} and got[0].runs == 1
    assert got[1].error == "plant: m[1] must be > 0" and got[1].metrics is None


def test_progress_line_counts_failures_and_estimates_the_rest():
    stream = io.StringIO()
    bar = Progress(10, done=4, failed=1, stream=stream)
    assert "4/10 cases, 1 failed, ETA --:--" in bar.line()
    bar.update(True)
    bar.close()
    text = stream.getvalue()
    assert "5/10 cases, 2 failed, ETA " in text and "--:--" not in text.splitlines()[-1]


def test_reports_summaries_and_rerunnable_worst_case(tmp_path):
    path = sweep_file(tmp_path, '[experiment]\nstop = 0.5\n[seeds]\ncount = 3\n'
                      '[grid]\n"plant.m[3]" = [2.0, 4.0]\n')
    spec = load_sweep(path)
    cases = expand_cases(spec)
    with SweepStore.open(tmp_path / "out" / "sweep.sqlite") as store:
        store.add_cases(cases)
        for k, c in enumerate(cases):
            if k == 1:
                store.record(c.case_id, "failed", error="boom")
                continue
            store.record(c.case_id, "done", {"rms_e": [k, 2.0 * k, 0.5], "rms_ee": float(k),
                                             "peak_u": [1.0, 2.0, 3.0 + k], "energy": 1.0})
        rows = store.rows()
    written = write_reports(spec, rows, tmp_path / "out")
    names = {p.name for p in written}
    assert {"cases.csv", "summary.json", "summary.md", "boxplots.png", "worst-NN.toml",
            "worst-PD.toml"} <= names
    with open(tmp_path / "out" / "cases.csv", encoding="utf-8") as f:
        table = list(csv.DictReader(f))
    assert len(table) == 12 and table[1]["status"] == "failed" and table[1]["error"] == "boom"
    assert table[2]["rms_e[2]"] == "4.0" and table[2]["plant.m[3]"] == "2.0"
    doc = json.loads((tmp_path / "out" / "summary.json").read_text())
    nn = doc["by_scenario"]["NN"]
    assert (nn["cases"], nn["done"], nn["failed"]) == (6, 5, 1)
    done = [0, 2, 3, 4, 5]
    assert nn["metrics"]["rms_ee"]["mean"] == pytest.approx(sum(done) / 5)
    assert nn["metrics"]["rms_e[max]"]["max"] == pytest.approx(10.0)
    assert nn["metrics"]["peak_u[3]"]["p50"] == pytest.approx(3.0 + 3)
    assert set(doc["by_scenario_and_grid_point"]) == {
        "NN plant.m[3]=2.0", "NN plant.m[3]=4.0", "PD plant.m[3]=2.0", "PD plant.m[3]=4.0"}
    assert doc["worst"]["PD"]["case_id"] == cases[11].case_id
    # The worst case is a plain scenario: its values written in, the experiment too.
    worst = load_scenario(tmp_path / "out" / "worst-PD.toml")
    assert worst.experiment.stop == 0.5
    assert worst.components["plant"].parameters == {"m[3]": 4.0, "seed": 3}
    assert worst.components["ctrl"].fmu == "PDController"



def test_reports_whose_drawing_fails_leave_the_previous_ones_whole(tmp_path, monkeypatch):
    spec = load_sweep(sweep_file(tmp_path, "[seeds]\ncount = 2\n"))
    cases = expand_cases(spec)
    with SweepStore.open(tmp_path / "out" / "sweep.sqlite") as store:
        store.add_cases(cases)
        for c in cases:
            store.record(c.case_id, "done", {"rms_ee": 1.0, "energy": 2.0})
        rows = store.rows()
    write_reports(spec, rows, tmp_path / "out")
    before = {p.name: p.read_bytes() for p in (tmp_path / "out").iterdir()}

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt  # a Ctrl-C while the box plots are drawn

    monkeypatch.setattr(sweep_report, "box_plots", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_reports(spec, rows[:1], tmp_path / "out")
    assert {p.name: p.read_bytes() for p in (tmp_path / "out").iterdir()} == before


def test_summary_tables_count_the_failed_cases_in_every_row(tmp_path):
    spec = load_sweep(sweep_file(tmp_path, "[seeds]\ncount = 3\n"))
    cases = expand_cases(spec)
    with SweepStore.open(tmp_path / "s.sqlite") as store:
        store.add_cases(cases)
        for k, c in enumerate(cases):
            if c.scenario == "NN" and k != 0:  # a diverged run is a failed case
                store.record(c.case_id, "failed", error="stopped at t = 0.2 s: diverged")
            else:
                store.record(c.case_id, "done", {"rms_e": [0.1 * k, 0.2, 0.3],
                                                 "rms_ee": 0.01 * k})
        rows = store.rows()
    text = summary_markdown("s", {"By scenario": summarize(rows, ["rms_e", "rms_ee"])},
                            {"rms_e": "rad", "rms_ee": "m"})
    lines = text.splitlines()
    header = "| metric | unit | n | failed | mean | std | min | p5 | p25 | p50 | p75 | p95 | max |"
    assert lines.count(header) == 2
    for group, failed in (("NN", 2), ("PD", 0)):
        table = lines[lines.index(f"### {group}") + 6:]
        table = table[:table.index("")]
        assert [row.split(" | ")[0] for row in table] == [
            "| rms_e[1]", "| rms_e[2]", "| rms_e[3]", "| rms_e[max]", "| rms_ee"]
        assert all(row.split(" | ")[2:4] == ["1" if failed else "3", str(failed)]
                   for row in table), table


def test_scenario_toml_writes_elements_into_listed_vectors(tmp_path):
    base = tmp_path / "base.toml"
    base.write_text((SCENARIOS / "paper-nn.toml").read_text().replace(
        'fmu = "UvmsArm"', 'fmu = "UvmsArm"\nparameters = { m = [1.0, 1.0, 2.0], seed = 4 }'))
    text = scenario_toml(base, ["plant.m[2]=1.5", "ctrl.k1=2.0"], {})
    data = tomllib.loads(text)
    assert data["components"]["plant"]["parameters"] == {"m": [1.0, 1.5, 2.0], "seed": 4}
    assert data["components"]["ctrl"]["parameters"] == {"k1": 2.0}
    assert data["experiment"]["stop"] == 5.0


def test_summary_of_a_group_without_results_has_no_numbers(tmp_path):
    cases = expand_cases(load_sweep(sweep_file(tmp_path, "")))
    with SweepStore.open(tmp_path / "s.sqlite") as store:
        store.add_cases(cases)
        out = summarize(store.rows(), ["rms_ee"])
    assert out["NN"]["pending"] == 1 and out["NN"]["metrics"] == {}
