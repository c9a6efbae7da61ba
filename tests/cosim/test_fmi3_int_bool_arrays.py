"""The master's Int32 and Boolean array paths, with a small FMI 3.0 FMU built here
(tests/toy_fmu3/Tally3.py): connected as wholes and element by element, set, recorded,
and the type, size and unit checks of their connections."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uvms_cosim.cosim.output import read_csv
from uvms_cosim.cosim.scenario import ScenarioError, load_models, load_scenario, resolve

TESTS = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(TESTS / "toy_fmu3"))
sys.path.insert(0, str(TESTS / "toy_fmu"))
from build_tally3 import build_tally3  # noqa: E402
from build_toy import build_toy  # noqa: E402

pytestmark = pytest.mark.fmi

STEPS = 5


@pytest.fixture(scope="module")
def fmu_folder(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("tally3")
    build_tally3(folder)
    build_toy(folder)
    return folder


def scenario(folder: Path, algorithm: str, connections: str, a: str = "", more: str = "",
             name: str = "tally") -> Path:
    path = folder / f"{name}-{algorithm}.toml"
    path.write_text(f"""
name = "{name}"
connections = [{connections}]
record = ["a.total", "a.negated", "b.total", "b.negated", "b.level", "a.steps"]

[experiment]
stop = {STEPS * 1e-3!r}
step = 1e-3
algorithm = "{algorithm}"

[components.a]
fmu = "Tally3.fmu"
parameters = {{ k = [1, 2], flags = [true, false]{a} }}

[components.b]
fmu = "Tally3.fmu"
{more}
""", encoding="utf-8")
    return path


# a.total[2] -> b.k[1] and a.total[1] -> b.k[2]: element by element, swapped; the
# Booleans as a whole array.
SWAPPED = '["a.total[2]", "b.k[1]"], ["a.total[1]", "b.k[2]"], ["a.negated", "b.flags"]'


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_int32_and_boolean_arrays_connect_and_record(fmu_folder, tmp_path, algorithm):
    path = scenario(fmu_folder, algorithm, SWAPPED, a=", offset = [0, 10]")
    out = tmp_path / algorithm
    done = subprocess.run([sys.executable, "-m", "uvms_cosim", "run", str(path), "--out",
                           str(out), "--no-figures", "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    time, columns, data = read_csv(out / "results.csv")
    assert columns == ["a.total[1]", "a.total[2]", "a.negated[1]", "a.negated[2]",
                       "b.total[1]", "b.total[2]", "b.negated[1]", "b.negated[2]",
                       "b.level[1]", "b.level[2]", "a.steps"]
    got = {c: data[:, j] for j, c in enumerate(columns)}
    n = np.arange(STEPS + 1)
    # a adds k + offset = [1, 12] per step; b adds a's total at the start of each step,
    # swapped (both schemes exchange before every component steps, and Tally3's
    # outputs change only in a step).
    summed = (n - 1) * n // 2
    expected = {"a.total[1]": n, "a.total[2]": 12 * n, "a.steps": n,
                "b.total[1]": 12 * summed, "b.total[2]": summed,
                "b.level[1]": 12.0 * summed, "b.level[2]": 1.0 * summed,
                "a.negated[1]": 0 * n, "a.negated[2]": 1 + 0 * n,
                # b's flags are a's negated flags from the initial exchange on.
                "b.negated[1]": 1 + 0 * n, "b.negated[2]": 0 * n}
    for name, values in expected.items():
        np.testing.assert_array_equal(got[name], values, err_msg=name)


def _resolve(path: Path):
    loaded = load_scenario(path)
    return resolve(loaded, load_models(loaded, path.parent))


@pytest.mark.parametrize("connections, message", [
    ('["a.total", "b.flags"]', "types differ: 'a.total[1]' is Integer, 'b.flags[1]' is Boolean"),
    ('["a.negated", "b.k"]', "types differ: 'a.negated[1]' is Boolean, 'b.k[1]' is Integer"),
    ('["a.total", "b.k[1]"]', "vector lengths differ: 'a.total' has 2 elements, 'b.k[1]' has 1"),
    ('["a.level[1]", "c.u"]', "units differ: 'a.level[1]' is in m, 'c.u' in V"),
])
def test_array_connections_are_checked(fmu_folder, connections, message):
    path = scenario(fmu_folder, "jacobi", connections, name="bad",
                    more='[components.c]\nfmu = "FirstOrder.fmu"')
    with pytest.raises(ScenarioError) as error:
        _resolve(path)
    first = connections.split('"')
    assert str(error.value) == (f"{path}: connections #1 (\"{first[1]}\" -> \"{first[3]}\"): "
                                f"{message}")


def test_int32_array_values_are_typed(fmu_folder):
    path = scenario(fmu_folder, "jacobi", SWAPPED, a=", offset = [1.5, 2]", name="typed")
    with pytest.raises(ScenarioError) as error:
        _resolve(path)
    assert str(error.value) == (f"{path}: components.a.parameters.offset: 'a.offset[1]' is "
                                "Integer: expected an Integer, got 1.5")
    path = scenario(fmu_folder, "jacobi", SWAPPED, a=", offset = [3, -4]", name="set")
    assert _resolve(path).values["a"] == {"k[1]": 1, "k[2]": 2, "flags[1]": True,
                                          "flags[2]": False, "offset[1]": 3, "offset[2]": -4}
