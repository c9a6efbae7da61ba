"""Metrics of a run, on signals with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from uvms_cosim.studies.metrics import compute_metrics, energy, metrics_table, pulse_recovery


def test_energy_is_the_held_voltage_times_the_trapezoidal_current():
    time = np.linspace(0.0, 1.0, 11)
    u = np.column_stack([np.where(time < 0.5, 2.0, -1.0)])  # held from each t_k
    i = np.column_stack([3.0 * time])  # linear: the trapezoid is exact
    exact = 2.0 * 1.5 * 0.5 ** 2 - 1.0 * 1.5 * (1.0 - 0.5 ** 2)
    assert energy(time, u, i) == pytest.approx(exact, abs=1e-12)


def test_pulse_recovery():
    time = np.round(np.arange(0, 4001) * 1e-3, 12)
    err = np.full_like(time, 0.01)
    hit = (time >= 1.5) & (time < 1.9)
    err[hit] = 0.2  # the pulse and 0.2 s after it
    assert pulse_recovery(time, err, (1.5, 1.7)) == pytest.approx(0.2)
    assert pulse_recovery(time, np.full_like(time, 0.01), (1.5, 1.7)) == 0.0
    err[time >= 1.5] = 0.2  # never comes back
    assert pulse_recovery(time, err, (1.5, 1.7)) is None


def test_metrics_by_role_and_missing_roles():
    time = np.linspace(0.0, 3.0, 3001)
    signals = {"p.q[1]": np.zeros_like(time), "p.q[2]": np.zeros_like(time),
               "r.q_d[1]": np.full_like(time, 0.1), "r.q_d[2]": np.sin(time)}
    roles = {"q": ("p", "q"), "q_d": ("r", "q_d")}
    m = compute_metrics(time, signals, roles)
    assert m["rms_e"][0] == pytest.approx(0.1)
    assert m["max_e"][1] == pytest.approx(1.0, abs=1e-6)
    assert m["rms_e"][1] == pytest.approx(np.sqrt(0.5 - np.sin(6.0) / 12.0), rel=1e-3)
    assert m["pulse_peak_e"] == pytest.approx(np.max(np.abs(np.sin(time[(time >= 1.5)
                                                                          & (time < 2.5)]))))
    assert m["rms_u"] is None and m["energy"] is None and m["rms_ee"] is None
    table = metrics_table([("a", m)])
    assert table.splitlines()[:3] == ["| metric | unit | a |", "|---|---|---|",
                                      "| rms_e | rad | 0.1, 0.7233 |"]
