"""The FMI 3.0 FMUs reproduce the committed reference results of the cross-check
layout (``fmus/<Name>/<Name>_ref.csv``), imported as the cross-check importers do:
the row at StartTime after initialization with the inputs of StartTime, the row at
t_(k+1) after the inputs of t_k were set and the step from t_k was done."""

from __future__ import annotations

import numpy as np
import pytest

from uvms_cosim.fmi import reference
from uvms_cosim.fmi.arrays import fmi3_variables
from uvms_cosim.fmi.declarations import COMPONENTS
from uvms_cosim.fmi.folders import FMUS_DIR

pytestmark = pytest.mark.fmi


def _elements(name: str) -> dict[str, tuple[int, int]]:
    """Scalar name -> (FMI 3.0 value reference, position in its array)."""
    scalars = [v.name for v in COMPONENTS[name].variables]
    return {scalars[k]: (vr, e) for vr, a in enumerate(fmi3_variables(COMPONENTS[name]))
            for e, k in enumerate(a.elements)}


@pytest.mark.parametrize("name", list(COMPONENTS))
def test_fmi3_fmu_reproduces_the_reference_result(fmus3, tmp_path, name):
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave

    out_names, ref = reference.read_csv(FMUS_DIR / name / f"{name}_ref.csv")
    in_names, table = reference.input_table(name)
    folder = extract(str(fmus3[name]), unzipdir=str(tmp_path / name))
    md = read_model_description(folder)
    slave = FMU3Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=name,
                      instanceName="reference")
    where = _elements(name)
    input_vrs = list(dict.fromkeys(where[n][0] for n in in_names))
    output_vrs = list(dict.fromkeys(where[n][0] for n in out_names))
    sizes = {vr: sum(1 for v, _ in where.values() if v == vr) for vr, _ in where.values()}
    offsets = np.cumsum([0] + [sizes[vr] for vr in output_vrs])
    columns = [offsets[output_vrs.index(where[n][0])] + where[n][1] for n in out_names]

    def set_inputs(t: float) -> None:
        if input_vrs:
            values = dict(zip(in_names, reference.inputs_at(table, t)))
            # The inputs in the order of their arrays' elements.
            ordered = sorted(in_names, key=lambda n: (input_vrs.index(where[n][0]),
                                                       where[n][1]))
            slave.setFloat64(input_vrs, [values[n] for n in ordered])

    def outputs(t: float) -> list[float]:
        values = slave.getFloat64(output_vrs, nValues=int(offsets[-1]))
        return [t, *(values[c] for c in columns)]

    slave.instantiate()
    slave.enterInitializationMode(startTime=reference.START_TIME)
    set_inputs(reference.START_TIME)
    slave.exitInitializationMode()
    rows = [outputs(reference.START_TIME)]
    h = reference.STEP_SIZE
    for k in range(reference.ROWS - 1):
        t = reference.START_TIME + k * h
        set_inputs(t)
        slave.doStep(t, h)
        rows.append(outputs(reference.START_TIME + (k + 1) * h))
    slave.terminate()
    slave.freeInstance()
    worst = reference.deviation(np.array(rows), ref)
    assert worst.max() <= reference.REL_TOL, (
        f"{out_names[int(np.argmax(worst))]} is {worst.max():.3g} off the reference")
