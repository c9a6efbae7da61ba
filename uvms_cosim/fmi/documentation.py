"""The ``documentation/`` folder of a built FMU: its readme and the host requirements.

FMI 2.0 names ``documentation/index.html`` as the entry point of an FMU's
documentation, so the facts a user needs travel with the archive: the readme of
``fmus/<Name>/`` (equations, variables, reference result) and, depending on the
build, what a host must provide to run it.
"""

from __future__ import annotations

import html
import platform
import sys
from pathlib import Path

from .readme import readme_text


def host_requirements(standalone: bool, fmi_version: int = 2) -> str:
    """The "Host requirements" section (markdown) for a normal or a standalone build
    of FMI ``fmi_version`` (2 or 3)."""
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    machine = platform.machine()
    platform_folder = "linux64" if fmi_version == 2 else "x86_64-linux"
    if standalone:
        body = [
            f"This FMU carries its own Python {platform.python_version()} runtime and numpy "
            "packed in `resources/python-runtime.zip` (licences under "
            "`documentation/licenses/`), so no Python is needed on the machine. The FMU "
            "unpacks it into `resources/python/` the first time it starts its own "
            "interpreter, so the folder the host unzipped the FMU into must be writable.",
            "",
            f"- A C or C++ host ({'libcosim, fmusim' if fmi_version == 2 else 'fmusim'}, "
            f"...) on {platform_folder} ({machine}) needs only the system's glibc (2.36 or "
            "newer), libstdc++, libz and libffi.",
            f"- A Python {version} host "
            f"({'fmpy, libcosimpy' if fmi_version == 2 else 'fmpy'}) shares its own "
            "interpreter and numpy with the FMU; a host of another Python version runs the "
            "bundled runtime in a link-map namespace of its own. The FMU's log says which.",
        ]
    else:
        body = [
            f"This FMU runs Python code on the Python that built it: Python "
            f"{platform.python_version()} at `{sys.base_prefix}`, with numpy.",
            "",
            f"- A Python host (fmpy, libcosimpy) must run Python {version} with numpy."
            if fmi_version == 2 else
            f"- A Python host (fmpy) must run Python {version} with numpy (OSP libcosim "
            "does not run FMI 3.0 FMUs).",
            f"- A C or C++ host on linux64 ({machine}) needs that Python installation on "
            "the machine: the FMU's C layer starts it (without reading or changing the "
            "host's environment); `UVMS_COSIM_PYTHONHOME` and `UVMS_COSIM_PYTHONPATH` "
            "point it elsewhere.",
            "- For a machine without that Python, build the standalone FMUs: "
            "`uvms-cosim build --standalone`." if fmi_version == 2 else
            "- For a machine without that Python, build the standalone FMUs: "
            "`uvms-cosim build --fmi-version 3 --standalone`.",
        ]
    return "\n".join(["## Host requirements", "", *body, ""])


def documentation_text(name: str, standalone: bool, fmi_version: int = 2) -> str:
    """``documentation/readme.md`` of FMU ``name``: its readme and host requirements."""
    return (readme_text(name).rstrip("\n") + "\n\n"
            + host_requirements(standalone, fmi_version))


def write_documentation(unzipped: Path, name: str, standalone: bool,
                        fmi_version: int = 2) -> None:
    """Write ``documentation/readme.md`` and ``documentation/index.html`` into an
    unzipped FMU (the page shows the readme's text as it is)."""
    folder = Path(unzipped) / "documentation"
    folder.mkdir(parents=True, exist_ok=True)
    text = documentation_text(name, standalone, fmi_version)
    (folder / "readme.md").write_text(text, encoding="utf-8")
    page = ("<!DOCTYPE html>\n<html lang=\"en\">\n<head><meta charset=\"utf-8\">"
            f"<title>{html.escape(name)}</title></head>\n<body>\n<pre>\n"
            f"{html.escape(text)}</pre>\n</body>\n</html>\n")
    (folder / "index.html").write_text(page, encoding="utf-8")
