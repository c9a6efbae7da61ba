"""PNG figures of one or more runs, in the layout of the seed paper.

- ``joints.png``: joint angles against the reference, one panel per joint (Fig. 2);
- ``ee_axes.png``: end-effector x, y, z against the reference (Fig. 3);
- ``ee_3d.png``: the end-effector path in space, with its start and end (Fig. 4);
- ``errors.png``: joint tracking errors, with the pulse window shaded;
- ``voltages.png``: armature voltages;
- ``nn.png``: NN weight norms |W1e|, |W2e| and the Lyapunov function V1, when a run
  has them;
- ``vehicle.png``: the vehicle's offset from its start position and its roll, pitch
  and yaw, and ``ee_world.png``: the end effector in the world frame, when a run has
  a vehicle.

Several runs are overlaid (``uvms-cosim compare``): the reference is drawn once,
from the first run, as a dashed black line. Each controller keeps its colour in
every figure and every comparison (:func:`run_colours`). The voltages and V1 start
with a transient two orders of magnitude above the rest of the run (8.5 kV and 2e4
for the paper's NN run), so their axes are symmetric-logarithmic: linear near zero,
logarithmic beyond, which shows both the transient and what follows it.

Long signals are reduced to the minimum and maximum of each pixel column before
drawing (:func:`envelope`), so every peak survives while matplotlib draws a few
thousand points instead of every sample. Drawn with matplotlib's Agg canvas,
without pyplot, so that no display and no global figure state are involved.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .metrics import PULSE, role_matrix

CONTROLLER_COLOURS = {"NNController": "tab:blue", "PDController": "tab:orange"}
"""The colour of each known controller, the same in every figure."""

OTHER_COLOURS = ("tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive",
                 "tab:cyan", "tab:gray", "tab:red")
"""Colours of further runs, in this order."""

PIXEL_COLUMNS = 1000
"""Columns of the envelope: a little more than the width of a panel in pixels."""

_DPI = 110
_WIDTH = 8.0  # in
_TOP = 0.75  # in: the legend and the title
_BOTTOM = 0.5  # in: the time axis
_REFERENCE = {"color": "black", "linestyle": "--", "linewidth": 1.0}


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
    controller : model name of the controller (``NNController``, ...), when known;
        it chooses the run's colour.
    """

    label: str
    time: np.ndarray
    signals: Mapping[str, np.ndarray]
    roles: Mapping[str, tuple[str, str]]
    pulse: tuple[float, float] = PULSE
    controller: str | None = None

    def role(self, name: str) -> np.ndarray | None:
        """The (rows, n) matrix of a role's signals, or None."""
        return role_matrix(self.signals, self.roles.get(name))


def run_colours(runs: Sequence[Curves]) -> list[str]:
    """The colour of each run: its controller's, or the next free one of OTHER_COLOURS.

    A second run of the same controller takes the next free colour, so that no two
    runs of one figure share a colour.
    """
    used: set[str] = set()
    colours = []
    for run in runs:
        colour = CONTROLLER_COLOURS.get(run.controller or "")
        if colour is None or colour in used:
            colour = next((c for c in OTHER_COLOURS if c not in used), "black")
        used.add(colour)
        colours.append(colour)
    return colours


def envelope_indices(values: np.ndarray, columns: int = PIXEL_COLUMNS) -> np.ndarray:
    """Sorted sample indices that keep the minimum and maximum of each column.

    ``values`` is (rows,) or (rows, n); for a matrix, the union over its columns.
    The samples are split into ``columns`` runs of equal length; the first and last
    samples are always kept. Signals of at most ``2 * columns`` samples keep all.
    """
    values = np.asarray(values, dtype=float)
    rows = values.shape[0]
    if rows <= 2 * columns:
        return np.arange(rows)
    size = math.ceil(rows / columns)
    padded = np.pad(values, [(0, size * columns - rows)] + [(0, 0)] * (values.ndim - 1),
                    mode="edge")
    blocks = padded.reshape(columns, size, *values.shape[1:])
    base = (np.arange(columns) * size).reshape(columns, *([1] * (values.ndim - 1)))
    picked = [base + np.argmin(blocks, axis=1), base + np.argmax(blocks, axis=1)]
    keep = np.concatenate([p.ravel() for p in picked] + [np.array([0, rows - 1])])
    return np.unique(np.minimum(keep, rows - 1))


def envelope(time: np.ndarray, values: np.ndarray, columns: int = PIXEL_COLUMNS
             ) -> tuple[np.ndarray, np.ndarray]:
    """(time, values) reduced to :func:`envelope_indices`, in time order."""
    keep = envelope_indices(values, columns)
    return np.asarray(time)[keep], np.asarray(values)[keep]


def _figure(rows: int, height: float = 2.2):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    total = _TOP + _BOTTOM + height * rows
    fig = Figure(figsize=(_WIDTH, total))
    # Fixed margins instead of a layout engine: a layout engine draws every figure
    # twice, which costs more than the rest of the drawing.
    fig.subplots_adjust(left=0.1, right=0.98, bottom=_BOTTOM / total,
                        top=1.0 - _TOP / total, hspace=0.12)
    FigureCanvasAgg(fig)
    return fig


def _legend(fig, handles_of) -> None:
    # Above the panels, outside every axes, so that it never covers data.
    handles, labels = handles_of.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="upper center", ncols=min(len(labels), 4),
                   fontsize="small", frameon=False, bbox_to_anchor=(0.5, 1.0))


_SUPERSCRIPTS = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def decade_label(value: float, _position: object = None) -> str:
    """A symmetric-log tick label: "0", "10³", "−10⁻²", or the number itself when it is
    not a power of ten. Plain text: matplotlib's default labels are mathtext, whose
    parser took a tenth of the drawing time of the figures with such axes."""
    if value == 0.0:
        return "0"
    exponent = math.log10(abs(value))
    sign = "−" if value < 0 else ""
    if abs(exponent - round(exponent)) > 1e-9:
        return f"{value:g}".replace("-", "−")
    return f"{sign}10{str(round(exponent)).translate(_SUPERSCRIPTS)}"


def _symlog(ax, values: Sequence[np.ndarray]) -> None:
    """A symmetric-log y axis, linear up to the power of ten below the typical level."""
    from matplotlib.ticker import FuncFormatter

    finite = np.concatenate([np.abs(v[np.isfinite(v)]) for v in values]) if values else []
    typical = float(np.median(finite)) if len(finite) else 0.0
    if typical <= 0.0:
        return
    ax.set_yscale("symlog", linthresh=10.0 ** math.floor(math.log10(typical)))
    ax.yaxis.set_major_formatter(FuncFormatter(decade_label))


def _save(fig, path: Path) -> None:
    # Light PNG compression: the default level took a tenth of the drawing time, for
    # files only 12 % smaller (606 against 692 kB for the six of the paper run).
    fig.savefig(path, dpi=_DPI, pil_kwargs={"compress_level": 1})


def _stacked(path: Path, runs: Sequence[Curves], colours: Sequence[str], role: str,
             ref_role: str | None, names: Sequence[str], unit: str, title: str,
             symlog: bool = False) -> bool:
    series = [(c, colour, c.role(role)) for c, colour in zip(runs, colours)]
    series = [(c, colour, m) for c, colour, m in series if m is not None]
    if not series:
        return False
    n = max(m.shape[1] for _, _, m in series)
    fig = _figure(n)
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    reference = None
    if ref_role is not None:
        reference = next(((c, c.role(ref_role)) for c in runs if c.role(ref_role) is not None),
                         None)
    for k, ax in enumerate(axes):
        if reference is not None and k < reference[1].shape[1]:
            ax.plot(*envelope(reference[0].time, reference[1][:, k]), label="reference",
                    **_REFERENCE)
        drawn = []
        for c, colour, m in series:
            if k < m.shape[1]:
                ax.plot(*envelope(c.time, m[:, k]), label=c.label, color=colour,
                        linewidth=1.2)
                drawn.append(m[:, k])
        if symlog:
            _symlog(ax, drawn)
        ax.set_ylabel(f"{names[k] if k < len(names) else k + 1} ({unit})")
        ax.grid(True, alpha=0.3)
    # The title's height given: matplotlib would otherwise measure every tick label
    # of the panel to place it, a tenth of the drawing time.
    axes[0].set_title(title, y=1.0)
    _legend(fig, axes[0])
    axes[-1].set_xlabel("time (s)")
    _save(fig, path)
    return True


def _errors(path: Path, runs: Sequence[Curves], colours: Sequence[str]) -> bool:
    series = []
    for c, colour in zip(runs, colours):
        q, q_d = c.role("q"), c.role("q_d")
        if q is not None and q_d is not None:
            series.append((c, colour, q_d - q))
    if not series:
        return False
    n = max(e.shape[1] for _, _, e in series)
    fig = _figure(n)
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    for k, ax in enumerate(axes):
        start, stop = series[0][0].pulse
        ax.axvspan(start, stop, color="tab:red", alpha=0.12, label="end-effector pulse")
        for c, colour, e in series:
            if k < e.shape[1]:
                ax.plot(*envelope(c.time, e[:, k]), label=c.label, color=colour,
                        linewidth=1.0)
        ax.set_ylabel(f"e{k + 1} (rad)")
        ax.grid(True, alpha=0.3)
    axes[0].set_title("Joint tracking error e = q_d - q", y=1.0)
    _legend(fig, axes[0])
    axes[-1].set_xlabel("time (s)")
    _save(fig, path)
    return True


def _space(path: Path, runs: Sequence[Curves], colours: Sequence[str]) -> bool:
    series = [(c, colour, c.role("ee")) for c, colour in zip(runs, colours)]
    series = [(c, colour, m) for c, colour, m in series if m is not None and m.shape[1] == 3]
    if not series:
        return False
    fig = _figure(1, height=5.5)
    ax = fig.add_subplot(projection="3d")
    ref = next((c.role("ee_d") for c in runs if c.role("ee_d") is not None), None)
    if ref is not None and ref.shape[1] == 3:
        r = ref[envelope_indices(ref)]
        ax.plot(r[:, 0], r[:, 1], r[:, 2], label="reference", **_REFERENCE)
    for c, colour, m in series:
        p = m[envelope_indices(m)]
        ax.plot(p[:, 0], p[:, 1], p[:, 2], label=c.label, color=colour, linewidth=1.2)
        ax.scatter(*m[0], color=colour, marker="o", s=30, edgecolors="black", depthshade=False)
        ax.scatter(*m[-1], color=colour, marker="s", s=30, edgecolors="black",
                   depthshade=False)
    # Marker meaning once, in black, for every run.
    ax.scatter([], [], [], color="white", edgecolors="black", marker="o", label="start")
    ax.scatter([], [], [], color="white", edgecolors="black", marker="s", label="end")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title("End-effector path in frame 0", y=1.0)
    _legend(fig, ax)
    _save(fig, path)
    return True


def _nn(path: Path, runs: Sequence[Curves], colours: Sequence[str]) -> bool:
    panels = [("W1_norm", "|W1e|_F (1)", False), ("W2_norm", "|W2e|_F (1)", False),
              ("V1", "V1, eq. 9 (rad² + J)", True)]
    present = [p for p in panels if any(c.role(p[0]) is not None for c in runs)]
    if not present:
        return False
    fig = _figure(len(present))
    axes = fig.subplots(len(present), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (r, label, symlog) in zip(axes, present):
        drawn = []
        for c, colour in zip(runs, colours):
            m = c.role(r)
            if m is not None:
                ax.plot(*envelope(c.time, m[:, 0]), label=c.label, color=colour,
                        linewidth=1.2)
                drawn.append(m[:, 0])
        if symlog:
            _symlog(ax, drawn)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].set_title("NN weight norms and Lyapunov function", y=1.0)
    _legend(fig, axes[0])
    axes[-1].set_xlabel("time (s)")
    _save(fig, path)
    return True


def roll_pitch_yaw(quaternion: np.ndarray) -> np.ndarray:
    """(rows, 3) roll, pitch, yaw (R = Rz Ry Rx) of rows of unit quaternions (w, x, y, z)."""
    w, x, y, z = (quaternion[:, k] for k in range(4))
    return np.column_stack([
        np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)),
        np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0)),
        np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))])


def _vehicle(path: Path, runs: Sequence[Curves], colours: Sequence[str]) -> bool:
    series = []
    for c, colour in zip(runs, colours):
        position, quaternion = c.role("vehicle_position"), c.role("vehicle_quaternion")
        if position is not None and quaternion is not None and len(position):
            series.append((c, colour, np.column_stack([position - position[0],
                                                       roll_pitch_yaw(quaternion)])))
    if not series:
        return False
    fig = _figure(6, height=1.6)
    axes = fig.subplots(6, 1, sharex=True, squeeze=False)[:, 0]
    labels = ["x (m)", "y (m)", "z (m)", "roll (rad)", "pitch (rad)", "yaw (rad)"]
    for k, ax in enumerate(axes):
        for c, colour, m in series:
            ax.plot(*envelope(c.time, m[:, k]), label=c.label, color=colour, linewidth=1.2)
        ax.set_ylabel(labels[k])
        ax.grid(True, alpha=0.3)
    axes[0].set_title("Vehicle: offset from the start position, attitude", y=1.0)
    _legend(fig, axes[0])
    axes[-1].set_xlabel("time (s)")
    _save(fig, path)
    return True


FIGURES = ("joints.png", "ee_axes.png", "ee_3d.png", "errors.png", "voltages.png",
           "nn.png", "vehicle.png", "ee_world.png")
"""The figure files, in the order they are drawn."""


def draw_figure(name: str, out_dir: str | Path, runs: Sequence[Curves]) -> bool:
    """Draw figure ``name`` (one of FIGURES) of ``runs`` into ``out_dir``.

    Returns False, writing nothing, when the runs lack the signals it shows.
    """
    path = Path(out_dir) / name
    colours = run_colours(runs)
    if name == "joints.png":
        return _stacked(path, runs, colours, "q", "q_d", [f"q{k}" for k in (1, 2, 3)], "rad",
                        "Joint positions: tracking (paper Fig. 2)")
    if name == "ee_axes.png":
        return _stacked(path, runs, colours, "ee", "ee_d", ["x", "y", "z"], "m",
                        "End-effector position per axis (paper Fig. 3)")
    if name == "ee_3d.png":
        return _space(path, runs, colours)
    if name == "errors.png":
        return _errors(path, runs, colours)
    if name == "voltages.png":
        return _stacked(path, runs, colours, "u", None, [f"u{k}" for k in (1, 2, 3)], "V",
                        "Armature voltages u_e (symmetric-log axis)", symlog=True)
    if name == "nn.png":
        return _nn(path, runs, colours)
    if name == "vehicle.png":
        return _vehicle(path, runs, colours)
    if name == "ee_world.png":  # on a fixed base the world end effector is ee itself
        return any(c.role("vehicle_position") is not None for c in runs) and _stacked(
            path, runs, colours, "ee_world", None, ["x", "y", "z"], "m",
            "End-effector position in the world frame")
    raise ValueError(f"no figure {name!r}; the figures are {', '.join(FIGURES)}")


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
    return [Path(out_dir) / name for name in FIGURES if draw_figure(name, out_dir, runs)]
