"""The readmes of each FMU folder, generated from the declaration table.

``python -m uvms_cosim.fmi.readme`` rewrites, for every FMU, ``fmus/<Name>/readme.md``
(equations, variables, reference result) and ``fmus/<Name>/ReadMe.txt`` (the notes
that go with the FMU in the FMI cross-check layout); a test checks that the committed
files equal the generated ones.
"""

from __future__ import annotations

import textwrap
from collections.abc import Iterable
from pathlib import Path

from .. import __version__
from . import reference
from .arrays import fmi3_variables
from .declarations import COMPONENTS, Component
from .folders import fmu_folders

EQUATIONS: dict[str, str] = {
    "UvmsArm": """\
State x = (q, dq, i) (rad, rad/s, A), input u_e (V) held over each step:

    M(q) ddq + C(q, dq) dq + D(q, dq) dq + g(q) + b dq + w = Km i
    L di/dt + R i + K dq = u_e
    w = (w_int(t), 0, 0) - J(q)^T F(t)

M includes the added mass Ca rho pi r^2 per unit length, g the buoyancy of each
link (wet mass m - rho pi r^2 l), D the cross-flow drag 1/2 rho Cd 2r |v_n| v_n
integrated along each link (all three off with `hydrodynamics = false`).
w_int is uniform in [w_min, w_max], one sample per `w_period`, a pure function of
(seed, sample index); F is a force of `pulse_force` along `pulse_dir` on the end
effector for pulse_start <= t < pulse_stop. The step is fixed-step RK4 (at most
`max_step`, split at every jump of w). Outputs depend on the state only: no direct
feedthrough from u_e.""",
    "JointTrajectory": """\
Per joint j, evaluated at the current communication point t:

    q_d = offset + amplitude sin(omega t + phase)
    dq_d = amplitude omega cos(omega t + phase)
    ddq_d = -amplitude omega^2 sin(omega t + phase)
    ee_d = [c1 (l2 c2 + l3 c23), s1 (l2 c2 + l3 c23), l1 + l2 s2 + l3 s23] at q_d""",
    "NNController": """\
The seed paper's Lyapunov-designed controller (eqs. 5, 6, 13, 14, 16, 17), with the
nominal model `model.*` (M, C, D, g, L, R, K, Km):

    e = q_d - q,  xi = de + alpha e
    u1 = W1e^T phi(V1 X1) + alpha1 M xi,  X1 = [e, de, q_d, dq_d, ddq_d, 1]
    I_d = Km^-1 (M ddq_d + C dq_d + D dq + g + u1),  eta = I_d - i
    u2 = W2e^T phi(V2 X2) + alpha2 L eta,  X2 = [xi, eta, dq, i, 1]
    u_e = R I_d + K dq_d + u2   (clipped to |u_e| <= u_max when u_max > 0)
    dW1e/dt = k1 phi(V1 X1) xi^T - k2 |xi| W1e
    dW2e/dt = k1 phi(V2 X2) eta^T - k2 |(xi, eta)| W2e

phi is the sigmoid; V1, V2 (`hidden` rows) are drawn once from U[-1, 1] with `seed`;
W1e = W2e = 0 at the start. u_e depends on the inputs at the same instant (direct
feedthrough). Over a step the errors are held and the weight ODEs are integrated
exactly.""",
    "PDController": """\
Eq. 22 of the seed paper, with e = q_d - q:

    u_e = lambda1 de + lambda2 e   (clipped to |u_e| <= u_max when u_max > 0)

u_e depends on the inputs at the same instant (direct feedthrough).""",
    "Vehicle": """\
State eta = (p, q) (world position of the body origin, attitude quaternion w, x, y, z)
and nu = (v, w) (body velocity), world z up, body x forward, y to port, z up:

    (M_RB + M_A + X^T Lambda X) nu_dot = tau - C_RB(nu) nu - C_A(nu_r) nu_r
                                         - D(nu_r) nu_r - g(eta) - X^T b
    p_dot = R(q) v,  q_dot = 1/2 q (0, w),  nu_r = nu - (R^T v_c, 0)

D = D_l + D_q |nu_r| (diagonal), g the restoring wrench of weight m g at r_g and
buoyancy rho g V at r_b; X maps a body twist to the arm's frame 0 at the mount
(`mount_position`, `mount_rpy`), Lambda (21 upper-triangle values) and b are the
arm's mount interface: the arm's wrench on the vehicle is -(Lambda X nu_dot + b).
The defaults are the `rexrov` preset; `docs/model.md` gives the `bluerov2-heavy`
values and the sources. Fixed-step RK4 (at most `max_step`); tau is held over a
step and the mount interface extrapolated linearly from the last two communication
points (held over the first step). nu_dot depends on the inputs at the same
instant; the pose and nu do not.""",
    "VehicleController": """\
A PID on the pose error in body axes, sampled at each communication point t_k:

    e = (R(q)^T (position_d - p), rotation vector of q^-1 q_d)
    tau = sat(kp e + ki integral(e) - kd nu),  |tau_j| <= tau_max_j (0: no limit)

The thrust computed from the inputs of t_k is the output from t_k + h on (one
sample of computation delay), so the output never depends on the inputs at the same
instant. The integral stops on an axis that saturates in the direction of its
error.""",
}


def _start(v) -> str:
    if v.start is None:
        return ""
    if v.type == "Boolean":
        return "true" if v.start else "false"
    return repr(v.start)


def _procedure(name: str) -> list[str]:
    """Paragraphs: how an importer runs the reference experiment, and what it then reads."""
    component = COMPONENTS[name]
    inputs = (f"sets the inputs of `{name}_in.csv`, interpolated linearly at t_k, and "
              if component.names("input") else "")
    steps = [
        "A cross-check importer steps from StartTime with StepSize, t_k = StartTime + k StepSize "
        f"(k = 0 ... {reference.ROWS - 1}): it reads the row at StartTime after "
        "initialization" + (" (with the inputs of StartTime set)" if inputs else "")
        + f"; at each t_k it {inputs}calls fmi2DoStep(t_k, StepSize), then reads the row "
        "at t_(k+1). fmpy's simulate_fmu and its cross_check module import FMUs this way.",
    ]
    if name == "UvmsArm":
        period = component.by_name()["w_period"].start
        steps.append(
            "The outputs depend on the state only. The disturbance `w` is held for "
            f"`w_period` = {period!r} s, one step, so the reference has every "
            "communication point: the importer's `w` jumps at every step, outside any "
            "band interpolated between sparser rows.")
    elif name == "JointTrajectory":
        steps.append("No inputs: the outputs are functions of the communication point.")
    elif name == "Vehicle":
        steps.append(
            "The pose and nu depend on the state only; nu_dot is computed from the state "
            "at t_(k+1) and the inputs of t_k, which the FMU holds until the importer "
            "sets new ones.")
    elif name == "VehicleController":
        steps.append(
            "The output at t_(k+1) is the thrust computed in the step from t_k, from the "
            "inputs of t_k: no direct feedthrough.")
    else:
        steps.append(
            "Direct feedthrough: the row at t_(k+1) is computed from the state at "
            "t_(k+1) and the inputs of t_k, which the FMU holds until the importer sets "
            "new ones. A master that sets the inputs of t_(k+1) before reading (as a "
            "closed loop does) reads the outputs for those inputs instead.")
    steps.append(
        f"Such an importer reproduces `{name}_ref.csv` to RelTol = {reference.REL_TOL!r}: "
        "for every output y, max_k |y(t_k) - y_ref(t_k)| <= RelTol max_k |y_ref(t_k)|.")
    return steps


def variable_table(component: Component) -> list[str]:
    """The markdown table of a component's variables: name, causality, type, unit,
    start value and description."""
    lines = ["| Name | Causality | Type | Unit | Start | Description |",
             "|---|---|---|---|---|---|"]
    for v in component.variables:
        lines.append(f"| `{v.name}` | {v.causality} | {v.type} | {v.unit or '1'} | "
                     f"{_start(v)} | {v.description} |")
    return lines


def fmi3_table(component: Component) -> list[str]:
    """The markdown table of the variables of the FMI 3.0 build: value reference,
    name, type, causality and dimension (the rest is in the scalar table)."""
    lines = ["| Value reference | Name | Type | Causality | Dimension | Elements |",
             "|---|---|---|---|---|---|"]
    scalars = component.variables
    for vr, a in enumerate(fmi3_variables(component)):
        elements = ", ".join(f"`{scalars[k].name}`" for k in a.elements) if a.dimension \
            else ""
        lines.append(f"| {vr} | `{a.name}` | {a.fmi3_type} | {a.causality} | "
                     f"{a.dimension or ''} | {elements} |")
    return lines


def readme_text(name: str) -> str:
    """The readme of FMU ``name``: description, equations and variable table (markdown)."""
    component: Component = COMPONENTS[name]
    lines = [
        f"# {component.name}",
        "",
        f"{component.description}.",
        "",
        "FMI 2.0 co-simulation FMU, built by `uvms-cosim build` from the slave module in",
        "this folder and the `uvms_cosim` package (see `docs/interface.md`). This file is",
        "generated from `uvms_cosim/fmi/declarations.py` by `python -m uvms_cosim.fmi.readme`.",
        "",
        "## Equations",
        "",
        EQUATIONS[name],
        "",
        "## Variables",
        "",
        *variable_table(component),
        "",
        "## FMI 3.0",
        "",
        *textwrap.wrap("`uvms-cosim build --fmi-version 3` builds the same FMU for FMI 3.0 "
                       "(see `docs/fmi3.md`): each vector above is one Float64 array, "
                       "Integer is Int32, and `time` is the independent variable. Its "
                       "variables, with their value references:", 88,
                       break_on_hyphens=False),
        "",
        *fmi3_table(component),
        "",
        "## Reference result",
        "",
    ]
    files = (f"`{name}_ref.csv` (outputs at every communication point), `{name}_ref.opt` "
             "(experiment)"
             + (f", `{name}_in.csv` (inputs)" if component.names("input") else "")
             + " and `ReadMe.txt` (the notes for importers) follow the FMI cross-check "
             "layout; `python -m uvms_cosim.fmi.reference` computes the results from the "
             "in-process core, without FMI.")
    for paragraph in (files, *_procedure(name)):
        lines += textwrap.wrap(paragraph, 88, break_on_hyphens=False) + [""]
    return "\n".join(lines)


def cross_check_readme_text(name: str) -> str:
    """``ReadMe.txt`` of FMU ``name`` in the FMI cross-check layout (plain text)."""
    component: Component = COMPONENTS[name]

    def paragraph(text: str, indent: str = "  ") -> list[str]:
        return textwrap.wrap(text.replace("`", ""), 88, initial_indent=indent,
                             subsequent_indent=indent, break_on_hyphens=False)

    files = [
        (f"{name}.fmu", "the FMU"),
        (f"{name}_ref.opt", f"StartTime {reference.START_TIME!r} s, StopTime "
         f"{reference.STOP_TIME!r} s, StepSize {reference.STEP_SIZE!r} s (the communication "
         f"step), RelTol {reference.REL_TOL!r}"),
    ]
    if component.names("input"):
        times = reference.INPUT_TIMES
        files.append((f"{name}_in.csv", f"the inputs: {len(times)} rows from {times[0]!r} to "
                      f"{times[-1]!r} s, interpolated linearly between them"))
    files.append((f"{name}_ref.csv", f"the outputs at every communication point "
                  f"({reference.ROWS} rows), computed by the in-process model of uvms-cosim "
                  "(python -m uvms_cosim.fmi.reference), without FMI"))
    width = max(len(f) for f, _ in files) + 2
    lines = [f"{name}: FMI 2.0 co-simulation FMU for linux64, exported by uvms-cosim "
             f"{__version__}", "", *paragraph(f"{component.description}.", ""), "", "Files"]
    for file, what in files:
        lines += textwrap.wrap(what, 88, initial_indent=f"  {file:<{width}}",
                               subsequent_indent=" " * (width + 2), break_on_hyphens=False)
    lines += ["", "How the reference is read"]
    for k, text in enumerate(_procedure(name)):
        lines += ([""] if k else []) + paragraph(text)
    lines += ["", *paragraph(
        f"The variables, their units and the equations are in fmus/{name}/readme.md of "
        "the uvms-cosim repository; what a host needs to run the FMU is in its README "
        "(Limitations).", ""), ""]
    return "\n".join(lines)


def write_readmes(root: Path | None = None, names: Iterable[str] | None = None) -> list[Path]:
    """Write ``<root>/<Name>/readme.md`` and ``ReadMe.txt`` for ``names`` (default:
    every FMU).

    Parameters
    ----------
    root : the folder holding the FMU folders; default the repository's ``fmus``.
    names : model names; None writes all.

    Returns
    -------
    The paths written.
    """
    out = []
    for name, folder in fmu_folders(root, names):
        for path, text in ((folder / "readme.md", readme_text(name)),
                           (folder / "ReadMe.txt", cross_check_readme_text(name))):
            path.write_text(text, encoding="utf-8")
            out.append(path)
    return out


if __name__ == "__main__":
    for written in write_readmes():
        print(written)
