"""Figures: the envelope keeps every peak, colours follow the controller, files appear."""

from __future__ import annotations

import numpy as np
import pytest

from uvms_cosim.studies.figures import (
    CONTROLLER_COLOURS,
    FIGURES,
    OTHER_COLOURS,
    Curves,
    decade_label,
    draw_figure,
    envelope,
    envelope_indices,
    run_colours,
    write_figures,
)


def test_envelope_keeps_the_extremes_of_every_column():
    rng = np.random.default_rng(3)
    values = rng.normal(size=10_001)
    values[4321] = 50.0  # a one-sample spike must survive
    values[77] = -50.0
    columns = 100
    keep = envelope_indices(values, columns)
    assert len(keep) <= 2 * columns + 2
    assert np.all(np.diff(keep) > 0)
    assert keep[0] == 0 and keep[-1] == len(values) - 1
    assert {4321, 77} <= set(keep.tolist())
    size = -(-len(values) // columns)
    for start in range(0, len(values), size):
        block = values[start:start + size]
        kept = values[keep[(keep >= start) & (keep < start + size)]]
        assert kept.min() == block.min() and kept.max() == block.max()


def test_envelope_keeps_short_signals_whole_and_takes_the_union_over_columns():
    t = np.linspace(0.0, 1.0, 50)
    y = np.sin(t)
    assert np.array_equal(envelope(t, y, columns=25)[1], y)
    matrix = np.zeros((1000, 2))
    matrix[10, 0] = 1.0
    matrix[900, 1] = -1.0
    keep = envelope_indices(matrix, columns=10)
    assert {10, 900} <= set(keep.tolist())


def _curves(label: str, controller: str | None) -> Curves:
    return Curves(label, np.zeros(1), {}, {}, controller=controller)


def test_each_controller_keeps_its_colour_in_any_order():
    nn, pd = _curves("a", "NNController"), _curves("b", "PDController")
    assert run_colours([nn, pd]) == [CONTROLLER_COLOURS["NNController"],
                                     CONTROLLER_COLOURS["PDController"]]
    assert run_colours([pd, nn]) == [CONTROLLER_COLOURS["PDController"],
                                     CONTROLLER_COLOURS["NNController"]]
    # A second NN run and an unknown controller take the next colours in order.
    other = _curves("c", "MyController")
    assert run_colours([nn, nn, other]) == [CONTROLLER_COLOURS["NNController"],
                                            OTHER_COLOURS[0], OTHER_COLOURS[1]]


@pytest.fixture
def paper_like_run() -> Curves:
    t = np.linspace(0.0, 2.0, 4001)
    q_d = np.column_stack([np.sin(t), np.cos(t), np.sin(2 * t)])
    q = q_d + 0.01
    u = np.column_stack([8000.0 * np.exp(-50 * t) + 100 * np.sin(40 * t)] * 3)
    signals = {f"traj.q_d[{k + 1}]": q_d[:, k] for k in range(3)}
    signals |= {f"plant.q[{k + 1}]": q[:, k] for k in range(3)}
    signals |= {f"ctrl.u_e[{k + 1}]": u[:, k] for k in range(3)}
    signals |= {"ctrl.V1": 2e4 * np.exp(-50 * t) + 1.0}
    roles = {"q": ("plant", "q"), "q_d": ("traj", "q_d"), "u": ("ctrl", "u_e"),
             "V1": ("ctrl", "V1")}
    return Curves("nn", t, signals, roles, controller="NNController")


def test_write_figures_draws_what_the_signals_allow(tmp_path, paper_like_run):
    written = write_figures(tmp_path, [paper_like_run])
    assert sorted(p.name for p in written) == ["errors.png", "joints.png", "nn.png",
                                               "voltages.png"]
    for path in written:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_draw_figure_names_the_figures_it_knows(tmp_path, paper_like_run):
    with pytest.raises(ValueError) as err:
        draw_figure("joint.png", tmp_path, [paper_like_run])
    assert str(err.value) == ("no figure 'joint.png'; the figures are joints.png, "
                              "ee_axes.png, ee_3d.png, errors.png, voltages.png, nn.png, "
                              "vehicle.png, ee_world.png")
    assert not any(tmp_path.iterdir())
    assert len(FIGURES) == 8


def test_symmetric_log_labels_are_plain_text_powers_of_ten():
    assert [decade_label(v) for v in (0.0, 1.0, 1e3, -1e3, 1e-2, -1e-2, 10.0)] == [
        "0", "10⁰", "10³", "−10³", "10⁻²", "−10⁻²", "10¹"]
    assert decade_label(2.5) == "2.5" and decade_label(-30.0) == "−30"


def test_vehicle_figures_only_for_a_run_with_a_vehicle(tmp_path, paper_like_run):
    from uvms_cosim.model.spatial import rotation_to_quaternion, rpy_to_rotation
    from uvms_cosim.studies.figures import roll_pitch_yaw

    t = paper_like_run.time
    angles = np.column_stack([0.1 * np.sin(t), -0.2 * t, 0.5 + t])
    quat = np.array([rotation_to_quaternion(rpy_to_rotation(a)) for a in angles])
    np.testing.assert_allclose(roll_pitch_yaw(quat), angles, atol=1e-12)
    signals = dict(paper_like_run.signals)
    signals |= {f"vehicle.quaternion[{k + 1}]": quat[:, k] for k in range(4)}
    signals |= {f"vehicle.position[{k + 1}]": 0.1 * t for k in range(3)}
    signals |= {f"plant.ee_world[{k + 1}]": np.cos(t) for k in range(3)}
    roles = {**paper_like_run.roles, "vehicle_position": ("vehicle", "position"),
             "vehicle_quaternion": ("vehicle", "quaternion"), "ee_world": ("plant", "ee_world")}
    run = Curves("uvms", t, signals, roles, controller="NNController")
    written = {p.name for p in write_figures(tmp_path, [run])}
    assert {"vehicle.png", "ee_world.png"} <= written
    # A fixed-base run has the world end effector too, but no vehicle: no new figures.
    fixed = Curves("nn", t, {k: v for k, v in signals.items() if not k.startswith("vehicle")},
                   {k: v for k, v in roles.items() if not k.startswith("vehicle")},
                   controller="NNController")
    other = tmp_path / "fixed"
    other.mkdir()
    assert not {"vehicle.png", "ee_world.png"} & {p.name for p in write_figures(other, [fixed])}
