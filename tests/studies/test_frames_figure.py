"""The frames figure: its geometry is the model's, and the command refuses what it must."""

from __future__ import annotations

import numpy as np
import pytest

from uvms_cosim.model.arm import end_effector_position
from uvms_cosim.model.parameters import VEHICLE_PRESETS, MountParameters, PlantParameters
from uvms_cosim.studies import frames_figure
from uvms_cosim.studies.frames_figure import SCENARIO_MOUNT, frames_geometry


def test_the_drawn_arm_is_the_fixed_base_arm_moved_to_the_mount():
    plant = PlantParameters()
    q = (0.3, 0.9, -0.4)
    g = frames_geometry(VEHICLE_PRESETS["rexrov"], SCENARIO_MOUNT, plant, q)
    # Frame 0's axes are the body's: the closed-form end effector of the fixed base,
    # shifted by the mount position.
    expected = np.array(end_effector_position(q, plant.arm.l)) + np.array(SCENARIO_MOUNT.position)
    np.testing.assert_allclose(g.end_effector, expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(g.joints[0], SCENARIO_MOUNT.position)
    np.testing.assert_allclose(g.joints[1], [0.8, 0.0, 0.8 + plant.arm.l[0]], atol=1e-15)
    np.testing.assert_array_equal(g.centre_of_buoyancy - g.centre_of_gravity, [0.0, 0.0, 0.3])


def test_a_turned_mount_turns_the_arm():
    plant = PlantParameters()
    q = (0.0, 0.5, 0.2)
    mount = MountParameters(position=(0.5, 0.0, -0.6), rpy=(np.pi, 0.0, 0.0))
    g = frames_geometry(VEHICLE_PRESETS["rexrov"], mount, plant, q)
    local = np.array(end_effector_position(q, plant.arm.l))
    # Rolled by pi: y and z of frame 0 point along -y and -z of the body.
    np.testing.assert_allclose(g.end_effector, np.array(mount.position) + local * [1, -1, -1],
                               atol=1e-12)
    np.testing.assert_allclose(g.mount_axes, np.diag([1.0, -1.0, -1.0]), atol=1e-15)


def test_command_writes_a_png_and_keeps_an_existing_file(tmp_path, capsys):
    out = tmp_path / "frames.png"
    assert frames_figure.main([str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert capsys.readouterr().out == f"{out}\n"
    before = out.read_bytes()
    with pytest.raises(SystemExit) as stop:
        frames_figure.main([str(out)])
    assert stop.value.code == 2
    assert capsys.readouterr().err.endswith(
        f"error: {out} exists; choose another OUT, or add --force to replace it\n")
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frames.png"]


@pytest.mark.parametrize("name, message", [
    ("frames.svg", "error: OUT must end in .png, got '{out}'\n"),
    ("missing/frames.png", "error: the folder of OUT, {parent}, does not exist\n"),
])
def test_command_names_a_bad_target(tmp_path, capsys, name, message):
    out = tmp_path / name
    with pytest.raises(SystemExit) as stop:
        frames_figure.main([str(out)])
    assert stop.value.code == 2
    assert capsys.readouterr().err.endswith(message.format(out=out, parent=out.parent))
    assert not out.exists()
