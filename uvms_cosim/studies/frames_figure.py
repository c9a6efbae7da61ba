"""The frames of the vehicle in the loop, drawn from the model itself.

``python -m uvms_cosim.studies.frames_figure OUT.png [--preset NAME] [--force]`` draws
a side view (x-z) and a top view (x-y) of the vehicle at its start pose with the
arm of the RexROV scenarios at its mount: the world frame W, the body frame B, the
centres of gravity and buoyancy, frame 0 at the mount and the arm's joints and end
effector at q0. Every point comes from ``uvms_cosim.model`` (the mount transform and
the arm's link frames), so the figure shows what the equations use; the vehicle's
outline is only a schematic box around its body origin.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..model.moving_base import Mount, MovingBaseArm
from ..model.parameters import (
    VEHICLE_PRESETS,
    MountParameters,
    PlantParameters,
    VehicleParameters,
)

SCENARIO_MOUNT = MountParameters(position=(0.8, 0.0, 0.8))
"""The mount of ``scenarios/uvms-rexrov-*.toml``: frame 0 0.8 m forward of the body
origin and 0.8 m above it, its axes those of the body."""


@dataclass(frozen=True)
class FramesGeometry:
    """The points and axes of the figure, in world coordinates (m), vehicle at rest at
    the world origin, upright.

    Attributes
    ----------
    body_origin, centre_of_gravity, centre_of_buoyancy : (3,) each.
    mount_origin : frame 0's origin, (3,).
    mount_axes : frame 0's axes as columns, (3, 3).
    joints : the origins of joints 1-3, (3, 3) (one per row).
    end_effector : (3,).
    """

    body_origin: np.ndarray
    centre_of_gravity: np.ndarray
    centre_of_buoyancy: np.ndarray
    mount_origin: np.ndarray
    mount_axes: np.ndarray
    joints: np.ndarray
    end_effector: np.ndarray


def frames_geometry(vehicle: VehicleParameters, mount: MountParameters,
                    plant: PlantParameters, q: Sequence[float] | None = None
                    ) -> FramesGeometry:
    """Where everything sits for the arm at ``q`` (default: the plant's q0), rad."""
    angles = np.asarray(plant.q0 if q is None else q, dtype=float)
    m = Mount(mount)
    arm = MovingBaseArm(plant.arm)
    # The vehicle at the world origin, upright: body and world coordinates agree.
    at_rest = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, *[0.0] * 6])
    rot0, origin0 = m.world_pose(at_rest)
    joints = np.array([origin0 + rot0 @ origin for _, origin in arm.link_frames(angles)])
    return FramesGeometry(
        body_origin=np.zeros(3),
        centre_of_gravity=np.array(vehicle.r_g, dtype=float),
        centre_of_buoyancy=np.array(vehicle.r_b, dtype=float),
        mount_origin=origin0,
        mount_axes=rot0,
        joints=joints,
        end_effector=origin0 + rot0 @ arm.end_effector(angles),
    )


_VIEWS = (("side view (x-z)", 0, 2), ("top view (x-y)", 0, 1))
_AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")


def _axes_arrows(ax, origin: np.ndarray, axes: np.ndarray, name: str, i: int, j: int,
                 length: float) -> None:
    for k, colour in enumerate(_AXIS_COLOURS):
        d = axes[:, k] * length
        if abs(d[i]) + abs(d[j]) < 1e-9:
            continue  # this axis points out of the view
        ax.annotate("", xy=(origin[i] + d[i], origin[j] + d[j]), xytext=(origin[i], origin[j]),
                    arrowprops={"arrowstyle": "->", "color": colour, "lw": 1.5})
        ax.text(origin[i] + 1.12 * d[i], origin[j] + 1.12 * d[j], f"{'xyz'[k]}$_{{{name}}}$",
                color=colour, ha="center", va="center", fontsize="small")


def draw_frames(path: str | Path, preset: str = "rexrov",
                mount: MountParameters = SCENARIO_MOUNT,
                plant: PlantParameters | None = None) -> Path:
    """Draw the frames figure into ``path`` (PNG); returns the path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    vehicle = VEHICLE_PRESETS[preset]
    plant = plant if plant is not None else PlantParameters()
    g = frames_geometry(vehicle, mount, plant)
    reach = float(np.max(np.abs(np.vstack([g.joints, g.end_effector, g.mount_origin]))))
    # The schematic box: its top at the mount's height, so that the arm stands on it.
    top = float(g.mount_origin[2]) if g.mount_origin[2] > 0.1 * reach else 0.3 * reach
    half = (1.6 * top, 0.95 * top, top)
    arrow = 0.25 * reach
    fig = Figure(figsize=(10.0, 4.6))
    FigureCanvasAgg(fig)
    fig.suptitle(f"Frames of the vehicle in the loop ({preset}, mount at "
                 f"{tuple(float(v) for v in mount.position)} m, arm at q0 = "
                 f"{tuple(float(v) for v in plant.q0)} rad)", fontsize="medium", y=0.98)
    for n, (title, i, j) in enumerate(_VIEWS):
        ax = fig.add_subplot(1, 2, n + 1)
        ax.set_title(title, fontsize="small", y=1.0)
        ax.add_patch(Rectangle((-half[i], -half[j]), 2 * half[i], 2 * half[j], fill=False,
                               ls="--", color="0.6", lw=1.0))
        ax.text(-half[i], -half[j] * 1.08, "vehicle (schematic outline)", color="0.5",
                fontsize="x-small", va="top")
        _axes_arrows(ax, g.body_origin, np.eye(3), "B", i, j, arrow)
        world = np.array([-1.9 * half[0], -1.9 * half[1], -1.9 * half[2]])
        _axes_arrows(ax, world, np.eye(3), "W", i, j, 0.6 * arrow)
        ax.text(world[i] + 0.05 * reach, world[j] - 0.04 * reach,
                "world W, z up (= B at t = 0)", fontsize="x-small", ha="left", va="top")
        ax.plot(g.centre_of_gravity[i], g.centre_of_gravity[j], "ko", ms=5)
        ax.plot(g.centre_of_buoyancy[i], g.centre_of_buoyancy[j], "o", ms=5, mfc="white",
                mec="k")
        ax.text(g.centre_of_buoyancy[i] - 0.05 * reach, g.centre_of_buoyancy[j],
                "r_b", fontsize="x-small", ha="right", va="center")
        ax.text(g.centre_of_gravity[i] - 0.05 * reach, g.centre_of_gravity[j] - 0.04 * reach,
                "r_g", fontsize="x-small", ha="right", va="top")
        _axes_arrows(ax, g.mount_origin, g.mount_axes, "0", i, j, 0.6 * arrow)
        chain = np.vstack([g.joints, g.end_effector])
        ax.plot(chain[:, i], chain[:, j], "-", color="tab:orange", lw=3, solid_capstyle="round")
        ax.plot(g.joints[:, i], g.joints[:, j], "o", color="tab:orange", mec="k", ms=6)
        ax.plot(g.end_effector[i], g.end_effector[j], "s", color="k", ms=5)
        ax.text(g.end_effector[i], g.end_effector[j] + 0.06 * reach, "end effector",
                fontsize="x-small", ha="center")
        ax.set_xlabel(f"{'xyz'[i]} (m)")
        ax.set_ylabel(f"{'xyz'[j]} (m)")
        ax.set_aspect("equal")
        ax.set_xlim(-2.1 * half[0], 1.2 * reach)
        ax.set_ylim(-2.4 * half[j], max(1.15 * reach * (j == 2), 1.6 * half[j]))
        ax.grid(True, lw=0.3)
    out = Path(path)
    fig.savefig(out, dpi=110)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m uvms_cosim.studies.frames_figure",
        description="Draw the frames of the vehicle in the loop (docs/model.md).")
    parser.add_argument("out", type=Path, help="the PNG file to write")
    parser.add_argument("--preset", default="rexrov", choices=sorted(VEHICLE_PRESETS),
                        help="the vehicle's centres of gravity and buoyancy (default rexrov)")
    parser.add_argument("--force", action="store_true", help="replace OUT if it exists")
    args = parser.parse_args(argv)
    if args.out.suffix.lower() != ".png":
        parser.error(f"OUT must end in .png, got {str(args.out)!r}")
    if args.out.exists() and not args.force:
        parser.error(f"{args.out} exists; choose another OUT, or add --force to replace it")
    if not args.out.parent.is_dir():
        parser.error(f"the folder of OUT, {args.out.parent}, does not exist")
    # Written beside the target and renamed, so a failed drawing leaves no broken file.
    partial = args.out.with_name(args.out.name + ".partial.png")
    try:
        draw_frames(partial, args.preset)
        partial.replace(args.out)
    finally:
        partial.unlink(missing_ok=True)
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
