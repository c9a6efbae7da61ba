"""PNG figures of one or more runs, in the layout of the seed paper.

- ``joints.png``: joint angles against the reference, one panel per joint (Fig. 2);
- ``ee_axes.png``: end-effector x, y, z against the reference (Fig. 3);
- ``ee_3d.png``: the end-effector path in space (Fig. 4);
- ``errors.png``: joint tracking errors, with the pulse window shaded;
- ``voltages.png``: armature voltages;
- ``nn.png``: NN weight norms |W1e|, |W2e| and the Lyapunov function V1, when a run
  has them.

Several runs are overlaid (``uvms-cosim compare``): the reference is drawn once,
from the first run, as a dashed black line. Drawn with matplotlib's Agg canvas,
without pyplot, so that no display and no global figure state are involved.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .metrics import PULSE, role_matrix


@dataclass(frozen=True)
class Curves:
    """The signals of one run for plotting.

    Attributes
    ----------
    label : legend label (the scenario name).
    time : (rows,) s.
    signals : "instance.variable" -> (rows,).
    roles : role -> (instance, base name).
    pulse : (start, stop) of the end-effector pulse, s.
    """

    label: str
    time: np.ndarray
    signals: Mapping[str, np.ndarray]
    roles: Mapping[str, tuple[str, str]]
    pulse: tuple[float, float] = PULSE

    def role(self, name: str) -> np.ndarray | None:
        return role_matrix(self.signals, self.roles.get(name))


_REFERENCE = {"color": "black", "linestyle": "--", "linewidth": 1.0}


def _figure(rows: int, height: float = 2.2):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 0.8 + height * rows), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _stacked(path: Path, runs: Sequence[Curves], role: str, ref_role: str | None,
             names: Sequence[str], ylabel: str, title: str) -> bool:
    series = [(c, c.role(role)) for c in runs]
    series = [(c, m) for c, m in series if m is not None]
    if not series:
        return False
    n = max(m.shape[1] for _, m in series)
    fig = _figure(n)
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    reference = None
    if ref_role is not None:
        reference = next(((c, c.role(ref_role)) for c in runs if c.role(ref_role) is not None),
                         None)
    for k, ax in enumerate(axes):
        if reference is not None and k < reference[1].shape[1]:
            ax.plot(reference[0].time, reference[1][:, k], label="reference", **_REFERENCE)
        for c, m in series:
            if k < m.shape[1]:
                ax.plot(c.time, m[:, k], label=c.label, linewidth=1.2)
        ax.set_ylabel(f"{names[k] if k < len(names) else k + 1} ({ylabel})")
        ax.grid(True, alpha=0.3)
    axes[0].set_title(title)
    axes[0].legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("time (s)")
    fig.savefig(path, dpi=110)
    return True


def _errors(path: Path, runs: Sequence[Curves]) -> bool:
    series = []
    for c in runs:
        q, q_d = c.role("q"), c.role("q_d")
        if q is not None and q_d is not None:
            series.append((c, q_d - q))
    if not series:
        return False
    n = max(e.shape[1] for _, e in series)
    fig = _figure(n)
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    for k, ax in enumerate(axes):
        start, stop = series[0][0].pulse
        ax.axvspan(start, stop, color="tab:red", alpha=0.12, label="end-effector pulse")
        for c, e in series:
            if k < e.shape[1]:
                ax.plot(c.time, e[:, k], label=c.label, linewidth=1.0)
        ax.set_ylabel(f"e{k + 1} (rad)")
        ax.grid(True, alpha=0.3)
    axes[0].set_title("Joint tracking error e = q_d - q")
    axes[0].legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("time (s)")
    fig.savefig(path, dpi=110)
    return True


def _space(path: Path, runs: Sequence[Curves]) -> bool:
    series = [(c, c.role("ee")) for c in runs]
    series = [(c, m) for c, m in series if m is not None and m.shape[1] == 3]
    if not series:
        return False
    fig = _figure(1, height=5.5)
    ax = fig.add_subplot(projection="3d")
    ref = next((c.role("ee_d") for c in runs if c.role("ee_d") is not None), None)
    if ref is not None and ref.shape[1] == 3:
        ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], label="reference", **_REFERENCE)
    for c, m in series:
        ax.plot(m[:, 0], m[:, 1], m[:, 2], label=c.label, linewidth=1.2)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title("End-effector path in frame 0")
    ax.legend(loc="upper left", fontsize="small")
    fig.savefig(path, dpi=110)
    return True


def _nn(path: Path, runs: Sequence[Curves]) -> bool:
    panels = [("W1_norm", "|W1e|_F"), ("W2_norm", "|W2e|_F"), ("V1", "V1 (eq. 9)")]
    present = [(r, label) for r, label in panels if any(c.role(r) is not None for c in runs)]
    if not present:
        return False
    fig = _figure(len(present))
    axes = fig.subplots(len(present), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (r, label) in zip(axes, present):
        for c in runs:
            m = c.role(r)
            if m is not None:
                ax.plot(c.time, m[:, 0], label=c.label, linewidth=1.2)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].set_title("NN weight norms and Lyapunov function")
    axes[0].legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("time (s)")
    fig.savefig(path, dpi=110)
    return True


def write_figures(out_dir: str | Path, runs: Sequence[Curves]) -> list[Path]:
    """Draw every figure the runs have the signals for into ``out_dir``.

    Parameters
    ----------
    out_dir : existing folder.
    runs : one run, or several to overlay.

    Returns
    -------
    list of Path
        The PNG files written.
    """
    out = Path(out_dir)
    joints = [f"q{k}" for k in (1, 2, 3)]
    axes = ["x", "y", "z"]
    jobs = [
        ("joints.png", lambda p: _stacked(p, runs, "q", "q_d", joints, "rad",
                                          "Joint positions: tracking (paper Fig. 2)")),
        ("ee_axes.png", lambda p: _stacked(p, runs, "ee", "ee_d", axes, "m",
                                           "End-effector position per axis (paper Fig. 3)")),
        ("ee_3d.png", lambda p: _space(p, runs)),
        ("errors.png", lambda p: _errors(p, runs)),
        ("voltages.png", lambda p: _stacked(p, runs, "u", None, [f"u{k}" for k in (1, 2, 3)],
                                            "V", "Armature voltages u_e")),
        ("nn.png", lambda p: _nn(p, runs)),
    ]
    written = []
    for name, draw in jobs:
        if draw(out / name):
            written.append(out / name)
    return written
