"""The slaves' per-step get/set paths, on the slave classes themselves (no FMI).

A slave checks each list of value references once and then answers it from a plan
(a slice of its value table). These tests make sure that a plan answers exactly as
the full check and the lazy output refresh would.
"""

from __future__ import annotations

import inspect

import pytest
from pythonfmu.enums import Fmi2Status

from uvms_cosim.fmi.components import build
from uvms_cosim.fmi.slave_base import NNControllerSlave, PDControllerSlave, PlantSlave
from uvms_cosim.model.controllers import NNController
from uvms_cosim.model.divergence import DivergenceError

SIGNALS = ("q", "dq", "i", "q_d", "dq_d", "ddq_d")


def _started(slave_class, name: str):
    slave = slave_class(instance_name=name)
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    return slave


def _vrs(slave, names: list[str]) -> list[int]:
    return [slave.index[n] for n in names]


def _vector(name: str) -> list[str]:
    return [f"{name}[{k}]" for k in (1, 2, 3)]


def test_repeated_reads_follow_new_inputs_like_a_direct_computation():
    slave = _started(NNControllerSlave, "nn")
    reference = build("NNController")
    reference.reset()
    u_e = _vrs(slave, _vector("u_e"))
    for k in range(5):
        signals = [[0.1 * k + 0.01 * j + 0.3 * m for j in range(3)] for m in range(6)]
        for name, values in zip(SIGNALS, signals):
            slave.set_real(_vrs(slave, _vector(name)), values)
        expected = reference.output(*signals)
        assert slave.get_real(list(u_e)) == expected  # bit for bit
        assert slave.get_real(list(u_e)) == expected  # the second read: no recomputation
        slave.do_step(k * 1e-3, 1e-3)
        reference.step(1e-3)


def test_pd_slave_passes_zeros_for_the_signals_it_has_no_input_for():
    slave = _started(PDControllerSlave, "pd")
    reference = build("PDController")
    q, dq, q_d, dq_d = [0.1, -0.2, 0.3], [0.0, 0.5, -0.5], [0.4, 0.1, 0.0], [1.0, 0.0, 0.2]
    for name, values in (("q", q), ("dq", dq), ("q_d", q_d), ("dq_d", dq_d)):
        slave.set_real(_vrs(slave, _vector(name)), values)
    zeros = [0.0, 0.0, 0.0]
    assert slave.get_real(_vrs(slave, _vector("u_e"))) == reference.output(
        q, dq, zeros, q_d, dq_d, zeros)


def test_a_bad_reference_is_rejected_on_every_call_not_only_the_first():
    slave = _started(PlantSlave, "arm")
    for _ in range(2):
        with pytest.raises(TypeError, match=r"^arm: cannot get as Real: #999$"):
            slave.get_real([0, 999])
    u = _vrs(slave, _vector("u_e"))
    slave.set_real(u, [1.0, 2.0, 3.0])  # inputs only: planned
    for _ in range(2):
        with pytest.raises(TypeError, match=r"^arm: cannot set a fixed parameter after "
                                            r"initialization: m\[2\]$"):
            slave.set_real([*u, slave.index["m[2]"]], [1.0, 2.0, 3.0, 4.0])


def test_a_set_with_fewer_values_than_references_leaves_the_table_intact():
    slave = _started(PlantSlave, "arm")
    size = len(slave._values)
    u = _vrs(slave, _vector("u_e"))
    slave.set_real(u, [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r"^arm: 3 value references but 2 values$"):
        slave.set_real(list(u), [1.0, 2.0])
    assert len(slave._values) == size
    assert slave.get_real(u) == [1.0, 2.0, 3.0]


def test_values_set_as_integers_are_stored_as_floats():
    slave = _started(PlantSlave, "arm")
    u = _vrs(slave, _vector("u_e"))
    slave.set_real(u, [1, 2, 3])
    assert [type(v) for v in slave.get_real(u)] == [float, float, float]


# --------------------------------------------------------------------------- failures
def _source_line(function, text: str) -> int:
    """The line number of the first line of ``function`` that contains ``text``."""
    lines, first = inspect.getsourcelines(function)
    return first + next(k for k, line in enumerate(lines) if text in line)


def _logged(slave) -> list[tuple[Fmi2Status, str]]:
    return [(m.status, m.msg) for m in slave.log_queue]


def test_a_python_exception_in_do_step_is_logged_with_its_type_text_file_and_line():
    slave = _started(NNControllerSlave, "nn")
    slave.do_step(0.0, 1e-3)
    slave._core.params = None  # a defect inside the controller's step, as a bug would be
    with pytest.raises(AttributeError):
        slave.do_step(1e-3, 1e-3)
    line = _source_line(NNController.step, "_exact_decay(p.k2 * xi_norm, h)")
    assert _logged(slave)[-1] == (
        Fmi2Status.error,
        "nn: fmi2DoStep at t = 0.001 s: AttributeError: 'NoneType' object has no attribute "
        f"'k2' (uvms_cosim/model/controllers.py, line {line})")


def test_a_diverged_plant_step_is_logged_with_the_cause_and_the_time():
    slave = _started(PlantSlave, "arm")
    slave.set_real(_vrs(slave, _vector("u_e")), [1e12, -1e12, 1e12])
    before = slave.get_real(_vrs(slave, _vector("q")))
    with pytest.raises(DivergenceError):
        slave.do_step(0.0, 0.5)
    status, message = _logged(slave)[-1]
    assert status == Fmi2Status.error
    assert message.startswith("arm: fmi2DoStep at t = 0 s: the arm's state ")
    assert message.endswith(": the closed loop diverged")
    assert slave.get_real(_vrs(slave, _vector("q"))) == before  # the state at t is kept


def test_an_output_that_is_not_finite_is_logged_for_the_get_that_computes_it():
    slave = _started(PDControllerSlave, "pd")
    slave.set_real(_vrs(slave, _vector("q_d")), [1e307, 0.0, 0.0])
    with pytest.raises(DivergenceError):
        slave.get_real(_vrs(slave, _vector("u_e")))
    assert _logged(slave)[-1] == (
        Fmi2Status.error,
        "pd: fmi2GetReal at t = 0 s: the PD controller's output u_e is not finite (inf, 0, 0): "
        "the closed loop diverged")


def test_nn_slave_with_antiwindup_outputs_du_and_chi_and_restores_them():
    slave = NNControllerSlave(instance_name="aw")
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.set_real(_vrs(slave, ["u_max"]), [400.0])
    slave.set_boolean(_vrs(slave, ["antiwindup"]), [True])
    slave.exit_initialization_mode()
    reference = build("NNController", {"u_max": 400.0, "antiwindup": True})
    reference.reset()
    aux = _vrs(slave, [*_vector("du"), *_vector("chi")])
    # Joint 2 left behind with no current: the command exceeds 400 V on joints 2 and 3.
    signals = [[0.0, 0.9, 0.1], [0.0, -1.0, 0.5], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0],
               [1.0, 0.0, 1.0], [0.0, -1.0, 0.0]]
    for name, values in zip(SIGNALS, signals):
        slave.set_real(_vrs(slave, _vector(name)), values)
    rows = []
    for k in range(6):
        expected = [*reference.output(*signals), *reference.du, *reference.chi]
        got = slave.get_real(_vrs(slave, _vector("u_e")) + aux)
        assert got == expected  # bit for bit
        rows.append(got)
        if k == 2:
            saved = slave._get_fmu_state()
        slave.do_step(k * 1e-3, 1e-3)
        reference.step(1e-3)
    assert any(rows[0][3:6]) and any(rows[-1][6:9])
    slave._set_fmu_state(saved)  # at t = 2 ms, before its step
    for k in range(2, 5):
        slave.do_step(k * 1e-3, 1e-3)
        assert slave.get_real(_vrs(slave, _vector("u_e")) + aux) == rows[k + 1]
