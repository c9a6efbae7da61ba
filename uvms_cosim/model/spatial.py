"""Rigid-body kinematics shared by the vehicle and the arm on a moving base.

Six-vectors are ordered linear first, as in the marine literature and in
Pinocchio: a twist is (v, w) (velocity of the frame's origin, angular velocity) and
a wrench is (f, n) (force, moment about the frame's origin), both in the frame's own
axes. Quaternions are scalar first, (w, x, y, z), and rotate body axes into the
parent's: a vector with body components b has parent components R(q) b.
"""

from __future__ import annotations

import math

import numpy as np

FloatArray = np.ndarray


def cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """a x b of two 3-vectors, (3,) (np.cross costs ten times more on one pair)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def skew(a: FloatArray) -> FloatArray:
    """S(a), with S(a) b = a x b, (3, 3)."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def quaternion_to_rotation(quat: FloatArray) -> FloatArray:
    """R(q) of a unit quaternion (w, x, y, z), body to parent, (3, 3)."""
    w, x, y, z = (float(c) for c in quat)
    return np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ]
    )


def rotation_floats(w: float, x: float, y: float, z: float) -> tuple[float, ...]:
    """:func:`quaternion_to_rotation` of a unit quaternion on floats: its 9 entries row by
    row (for the RK4 stages, where numpy's per-call cost would dominate)."""
    return (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
            2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
            2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))


def rpy_to_rotation(rpy: FloatArray) -> FloatArray:
    """Rz(yaw) Ry(pitch) Rx(roll), (3, 3)."""
    roll, pitch, yaw = (float(a) for a in rpy)
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def rotation_to_quaternion(rot: FloatArray) -> FloatArray:
    """The unit quaternion (w, x, y, z) with w >= 0 of a rotation matrix, (4,)."""
    m = np.asarray(rot, dtype=float)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    # Shepperd's choice of the largest pivot keeps the square root well conditioned.
    k = int(np.argmax([trace, m[0, 0], m[1, 1], m[2, 2]]))
    if k == 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        quat = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s,
                (m[1, 0] - m[0, 1]) / s]
    elif k == 1:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        quat = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s,
                (m[0, 2] + m[2, 0]) / s]
    elif k == 2:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        quat = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s,
                (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        quat = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s,
                (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    quat = np.array(quat)
    return -quat if quat[0] < 0.0 else quat


def motion_cross(twist: FloatArray, motion: FloatArray) -> FloatArray:
    """twist x motion (the derivative of a motion vector carried by the frame), (6,)."""
    v, w = twist[:3], twist[3:]
    mv, mw = motion[:3], motion[3:]
    return np.concatenate([cross(w, mv) + cross(v, mw), cross(w, mw)])


def force_cross(twist: FloatArray, wrench: FloatArray) -> FloatArray:
    """twist x* wrench (the derivative of a momentum carried by the frame), (6,).

    ``force_cross(nu, M @ nu)`` is C(nu) nu of the marine form for any symmetric
    6x6 M: (w x p, v x p + w x h) with p, h the linear and angular parts of M nu.
    """
    v, w = twist[:3], twist[3:]
    f, n = wrench[:3], wrench[3:]
    return np.concatenate([cross(w, f), cross(v, f) + cross(w, n)])


def motion_transform(rot: FloatArray, origin: FloatArray) -> FloatArray:
    """X with twist_child = X twist_parent for a frame at ``origin`` with axes ``rot``
    (both in parent coordinates), (6, 6). Its transpose maps a child wrench to the
    parent: wrench_parent = X^T wrench_child."""
    rt = np.asarray(rot, dtype=float).T
    x = np.zeros((6, 6))
    x[:3, :3] = rt
    x[:3, 3:] = -rt @ skew(origin)
    x[3:, 3:] = rt
    return x


def rigid_inertia(mass: float, com: FloatArray, inertia_com: FloatArray) -> FloatArray:
    """Spatial inertia (6, 6) about the frame's origin of a body with its centre of mass
    at ``com`` and rotational inertia ``inertia_com`` (3, 3) about it."""
    s = skew(com)
    out = np.zeros((6, 6))
    out[:3, :3] = mass * np.eye(3)
    out[:3, 3:] = -mass * s
    out[3:, :3] = mass * s
    out[3:, 3:] = np.asarray(inertia_com, dtype=float) - mass * s @ s
    return out


def pack_symmetric(matrix: FloatArray) -> list[float]:
    """The 21 upper-triangle entries of a symmetric 6x6 matrix, row by row:
    (1,1), (1,2), ..., (1,6), (2,2), ..., (6,6)."""
    m = np.asarray(matrix, dtype=float)
    return [float(m[i, j]) for i in range(6) for j in range(i, 6)]


def unpack_symmetric(values) -> FloatArray:
    """The symmetric 6x6 matrix of :func:`pack_symmetric`'s 21 values, (6, 6)."""
    if len(values) != 21:
        raise ValueError(f"a packed symmetric 6x6 matrix has 21 values, got {len(values)}")
    return np.asarray(values, dtype=float)[_PACKED_INDEX]


def _packed_index() -> FloatArray:
    index = np.empty((6, 6), dtype=int)
    k = 0
    for i in range(6):
        for j in range(i, 6):
            index[i, j] = index[j, i] = k
            k += 1
    return index


_PACKED_INDEX = _packed_index()
"""Entry (i, j) of a symmetric 6x6 matrix is value _PACKED_INDEX[i, j] of its packing."""
