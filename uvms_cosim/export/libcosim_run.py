"""Run an exported system in OSP libcosim (through libcosimpy) and record its outputs.

``python -m uvms_cosim.export.libcosim_run FILE.ssp --out results.csv`` loads an SSP archive
(or an OSP folder written by ``export-ssp --osp``) with libcosim, runs it over its
default experiment, and writes ``results.csv`` in the layout of ``uvms-cosim run``:
``time`` then one ``instance.variable`` column per recorded output.

libcosim loads the FMUs into this process; they need the Python they were built
with, which is this one. A crash inside libcosim or an FMU takes the process with
it, so callers that must survive one (the tests) run this module in a subprocess.

What libcosim's fixed-step algorithm does (libcosim ``fixed_step_algorithm`` and
``slave_simulator``), which is what the master's ``jacobi`` algorithm reproduces:

- initialization: the parameter-set values are set in the instantiated state;
  setupExperiment and enterInitializationMode; then, as many times as there are
  simulators, every simulator gets its cached inputs set and its outputs read, and
  the outputs are transferred to the connected inputs; exitInitializationMode, the
  outputs are read once more and transferred. So every input holds its source's
  output at the start time before the first step.
- each step from t_k: every simulator gets the inputs transferred at the end of
  the previous step (its sources' outputs at t_k, read *before* those sources
  received their own t_k inputs), steps to t_k + h, and its outputs are read and
  transferred. A direct-feedthrough output such as the controllers' u_e is read
  right after the controller's step, from the inputs of t_{k-1}: the plant holds
  that value over [t_k, t_k + h).
- observers sample the values read after initialization (step 0, at the start
  time) and after each step.
"""

from __future__ import annotations

import argparse
import ctypes
import sys
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from lxml import etree

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
OSP_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
NANOSECONDS = 1_000_000_000


@dataclass
class LibcosimResult:
    """What a libcosim run recorded.

    Attributes
    ----------
    time : (rows,) s, the start time and every communication point reached.
    columns : recorded "instance.variable" names.
    data : (rows, len(columns)) values (Integer as floats).
    """

    time: np.ndarray
    columns: list[str]
    data: np.ndarray

    def signal(self, name: str) -> np.ndarray:
        """The recorded column ``name`` ("instance.variable")."""
        return self.data[:, self.columns.index(name)]

    def signals(self) -> dict[str, np.ndarray]:
        """Every recorded column by name."""
        return {c: self.data[:, j] for j, c in enumerate(self.columns)}


def _structure(path: Path):
    """The root element of the system structure of an .ssp, an .ssd, an OSP folder or
    its XML."""
    if path.suffix == ".ssp":
        with zipfile.ZipFile(path) as zf:
            return etree.fromstring(zf.read("SystemStructure.ssd"))
    if path.is_dir():
        ssd = path / "SystemStructure.ssd"
        return etree.parse(str(ssd if ssd.is_file() else path / "OspSystemStructure.xml")
                           ).getroot()
    return etree.parse(str(path)).getroot()


def enumeration_connectors(path: str | Path) -> list[str]:
    """"instance.variable" of the SSD's Enumeration connectors, which libcosim's SSP
    parser cannot read (it aborts the process)."""
    root = _structure(Path(path))
    return [f"{component.get('name')}.{connector.get('name')}"
            for component in root.iter(f"{{{SSD_NS}}}Component")
            for connector in component.iter(f"{{{SSD_NS}}}Connector")
            if connector.find("{*}Enumeration") is not None]


def fmi3_components(path: str | Path) -> list[str]:
    """The components of an .ssp archive whose FMU is an FMI 3.0 FMU, which libcosim
    does not load; [] for other files (export-ssp writes no FMI 3.0 OSP structure)."""
    path = Path(path)
    if path.suffix != ".ssp":
        return []
    found = []
    with zipfile.ZipFile(path) as zf:
        root = etree.fromstring(zf.read("SystemStructure.ssd"))
        for component in root.iter(f"{{{SSD_NS}}}Component"):
            source = component.get("source", "")
            if source not in zf.namelist():
                continue
            with zipfile.ZipFile(zf.open(source)) as fmu:
                md = etree.fromstring(fmu.read("modelDescription.xml"))
            if md.get("fmiVersion", "").startswith("3."):
                found.append(component.get("name"))
    return found


def experiment(path: str | Path) -> tuple[float, float | None, float | None]:
    """(start, stop, step) in s of an .ssp archive, an .ssd, an OSP folder or its XML.

    stop and step are None when the file does not give them.
    """
    root = _structure(Path(path))
    if root.tag == f"{{{OSP_NS}}}OspSystemStructure":
        def number(tag: str) -> float | None:
            el = root.find(f"{{{OSP_NS}}}{tag}")
            return None if el is None else float(el.text)

        return number("StartTime") or 0.0, number("EndTime"), number("BaseStepSize")
    exp = root.find(f"{{{SSD_NS}}}DefaultExperiment")
    if exp is None:
        return 0.0, None, None
    step = None
    for el in exp.iter("{*}FixedStepAlgorithm"):
        step = float(el.get("baseStepSize"))
    stop = exp.get("stopTime")
    return float(exp.get("startTime", 0.0)), None if stop is None else float(stop), step


def _samples(observer, slave: int, vr: int, count: int, integer: bool
             ) -> tuple[np.ndarray, np.ndarray]:
    """(values, time points in ns) of steps 0..count-1 of one observed variable.

    Calls libcosimc directly: libcosimpy's ``time_series_real_samples`` trims its
    result by counting step numbers equal to 0, which drops the last sample.
    """
    from libcosimpy._internal import libcosimc, wrap_function
    from libcosimpy.CosimObserver import CosimObserver

    c_value = ctypes.c_int if integer else ctypes.c_double
    name = ("cosim_observer_slave_get_integer_samples" if integer
            else "cosim_observer_slave_get_real_samples")
    values = (c_value * count)()
    steps = (ctypes.c_int64 * count)()
    times = (ctypes.c_int64 * count)()
    get = wrap_function(libcosimc(), name, ctypes.c_int64,
                        [ctypes.POINTER(CosimObserver), ctypes.c_int, ctypes.c_uint32,
                         ctypes.c_int64, ctypes.c_size_t, c_value * count, ctypes.c_int64 * count,
                         ctypes.c_int64 * count])
    got = get(observer.ptr(), slave, vr, 0, count, values,
              steps, times)
    if got != count or list(steps) != list(range(count)):
        raise RuntimeError(f"libcosim returned {got} samples of slave {slave} variable {vr}, "
                           f"expected steps 0..{count - 1}")
    return np.array(values[:], dtype=float), np.array(times[:], dtype=np.int64)


def run_libcosim(path: str | Path, record: Sequence[str] | None = None,
                 stop: float | None = None) -> LibcosimResult:
    """Run an SSP archive or an OSP system structure in libcosim.

    Parameters
    ----------
    path : an .ssp file, or a folder (or file) with OspSystemStructure.xml.
    record : "instance.variable" outputs to record (Real or Integer); None records
        every output of every component.
    stop : s, where to stop; default the file's stop time.

    Returns
    -------
    LibcosimResult
        One row at the start time and one per communication step.

    Raises
    ------
    ValueError
        For an unknown instance or variable, a Boolean or String to record, or no
        stop time.
    RuntimeError
        If libcosim cannot load or run the system (with libcosim's last error).
    """
    from libcosimpy._internal import get_last_error_message
    from libcosimpy.CosimEnums import CosimVariableCausality, CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    # libcosim logs every FMI call at its default level; keep warnings and errors.
    log_output_level(CosimLogLevel.WARNING)
    path = Path(path)
    start, file_stop, step = experiment(path)
    stop = file_stop if stop is None else stop
    if stop is None or step is None:
        raise ValueError(f"{path}: no stop time or step size; pass stop (and write the "
                         "file with export-ssp)")
    n = round((stop - start) / step)
    fmi3 = fmi3_components(path)
    if fmi3:
        raise RuntimeError(f"libcosim cannot load {path}: {', '.join(fmi3)} "
                           f"{'is an FMI 3.0 FMU' if len(fmi3) == 1 else 'are FMI 3.0 FMUs'}, "
                           "and libcosim runs FMI 1.0 and 2.0 FMUs only")
    enumerations = enumeration_connectors(path)
    if enumerations:
        raise RuntimeError(f"libcosim cannot load {path}: it does not support FMI 2.0 "
                           f"Enumeration variables ({', '.join(enumerations)})")
    try:
        if path.suffix == ".ssp" or (path / "SystemStructure.ssd").is_file():
            execution = CosimExecution.from_ssp_file(str(path))
        else:
            execution = CosimExecution.from_osp_config_file(str(path))
    except AssertionError:
        raise RuntimeError(f"libcosim cannot load {path}: {get_last_error_message()}") from None

    slaves = {info.name.decode(): info.index for info in execution.slave_infos()}
    variables = {inst: {v.name.decode(): v for v in execution.slave_variables(index)}
                 for inst, index in slaves.items()}
    if record is None:
        record = [f"{inst}.{name}" for inst in sorted(slaves)
                  for name, v in variables[inst].items()
                  if v.causality == CosimVariableCausality.OUTPUT.value]
    observed = []
    for item in record:
        inst, _, name = item.partition(".")
        if inst not in slaves:
            raise ValueError(f"no instance '{inst}' in {path}; the instances are "
                             + ", ".join(sorted(slaves)))
        if name not in variables[inst]:
            raise ValueError(f"{inst} has no variable '{name}'")
        v = variables[inst][name]
        if v.type not in (CosimVariableType.REAL.value, CosimVariableType.INTEGER.value):
            raise ValueError(f"cannot record '{item}': libcosim's time series observer "
                             "takes Real and Integer variables only")
        observed.append((slaves[inst], v.reference, v.type == CosimVariableType.INTEGER.value))

    observer = CosimObserver.create_time_series(buffer_size=n + 1)
    execution.add_observer(observer)
    for slave, vr, integer in observed:
        kind = CosimVariableType.INTEGER if integer else CosimVariableType.REAL
        observer.start_time_series(slave, vr, kind)
    if not execution.step(n):
        raise RuntimeError(f"libcosim failed to run {path}: {get_last_error_message()}")
    data = np.empty((n + 1, len(observed)))
    times = None
    for j, (slave, vr, integer) in enumerate(observed):
        data[:, j], times = _samples(observer, slave, vr, n + 1, integer)
    time = (start + np.arange(n + 1) * step if times is None
            else times.astype(float) / NANOSECONDS)
    return LibcosimResult(time, list(record), data)


def write_csv(path: str | Path, result: LibcosimResult) -> None:
    """results.csv: ``time`` then one column per recorded variable, full precision."""
    table = np.column_stack([result.time, result.data])
    np.savetxt(path, table, delimiter=",", header=",".join(["time", *result.columns]),
               comments="", fmt="%.17g")


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: run FILE in libcosim and write the recorded outputs as CSV."""
    parser = argparse.ArgumentParser(
        prog="python -m uvms_cosim.export.libcosim_run",
        description="Run an SSP archive (or an OSP folder) in OSP libcosim; write "
                    "results.csv like 'uvms-cosim run'.")
    parser.add_argument("file", type=Path, metavar="FILE", help=".ssp file or OSP folder")
    parser.add_argument("--out", type=Path, required=True, metavar="CSV",
                        help="the CSV file to write")
    parser.add_argument("--record", action="append", metavar="INSTANCE.VAR",
                        help="an output to record (repeatable; default: every output)")
    parser.add_argument("--stop", type=float, metavar="T",
                        help="stop time in s (default: the file's)")
    args = parser.parse_args(argv)
    try:
        result = run_libcosim(args.file, args.record, args.stop)
    except (ValueError, RuntimeError, OSError) as exc:
        print(f"libcosim_run: error: {exc}", file=sys.stderr)
        return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_csv(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
