"""The readme of each FMU folder, generated from the declaration table.

``python -m uvms_cosim.fmi.readme`` rewrites ``fmus/<Name>/readme.md`` for every FMU;
a test checks that the committed readmes equal the generated ones.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from .declarations import COMPONENTS, Component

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
}


def _start(v) -> str:
    if v.start is None:
        return ""
    if v.type == "Boolean":
        return "true" if v.start else "false"
    return repr(v.start)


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
        "| Name | Causality | Type | Unit | Start | Description |",
        "|---|---|---|---|---|---|",
    ]
    for v in component.variables:
        lines.append(f"| `{v.name}` | {v.causality} | {v.type} | {v.unit or '1'} | "
                     f"{_start(v)} | {v.description} |")
    lines += [
        "",
        "## Reference result",
        "",
        f"`{name}_ref.csv` (outputs), `{name}_ref.opt` (experiment)"
        + (f" and `{name}_in.csv` (inputs)" if component.names("input") else "")
        + " follow the FMI cross-check layout; `python -m uvms_cosim.fmi.reference`",
        "computes them from the in-process core.",
        "",
    ]
    return "\n".join(lines)


def write_readmes(root: Path | None = None, names: Iterable[str] | None = None) -> list[Path]:
    """Write ``<root>/<Name>/readme.md`` for ``names`` (default: every FMU).

    Parameters
    ----------
    root : the folder holding the FMU folders; default the repository's ``fmus``.
    names : model names; None writes all.

    Returns
    -------
    The paths written.
    """
    from .build import fmu_folders

    out = []
    for name, folder in fmu_folders(root, names):
        path = folder / "readme.md"
        path.write_text(readme_text(name), encoding="utf-8")
        out.append(path)
    return out


if __name__ == "__main__":
    for written in write_readmes():
        print(written)
