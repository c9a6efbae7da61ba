"""The vehicle and the arm on it as one system, coupled without delay.

The arm's wrench on the vehicle is -(Lambda A0 + b) (``moving_base.py``); mapped to
the body origin it becomes -(X^T Lambda X nu_dot + X^T b), and the vehicle folds
X^T Lambda X into its mass matrix, so the vehicle's acceleration and then the joints'
come out of two linear solves, with no iteration and no delay. This is the
reference integration of the coupled model (and the one the conservation tests
integrate); the co-simulation components split the same equations.

State x = (p, q, nu, q_arm, dq_arm): 13 + 3 + 3 floats.
"""

from __future__ import annotations

import numpy as np

from .moving_base import Mount, MovingBaseArm
from .spatial import FloatArray
from .vehicle import VehicleModel


class VehicleArmSystem:
    """The vehicle with the arm at its mount.

    Parameters
    ----------
    vehicle, arm, mount : the three parts; the arm's ``gravity`` parameter and the
        vehicle's ``current`` parameter apply to the arm.
    """

    def __init__(self, vehicle: VehicleModel, arm: MovingBaseArm, mount: Mount) -> None:
        self.vehicle = vehicle
        self.arm = arm
        self.mount = mount

    def accelerations(
        self, x: FloatArray, tau_thrust: FloatArray, tau_joints: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(nu_dot (6,), ddq (3,), the arm's wrench on the vehicle at the mount (6,)).

        Parameters
        ----------
        x : the system's state, (19,).
        tau_thrust : thrust wrench about the body origin in body axes, (6,).
        tau_joints : joint torques (motors minus friction), (3,), N m.
        """
        x = np.asarray(x, dtype=float)
        xv, q, dq = x[:13], x[13:16], x[16:19]
        base = self.mount.base_motion(xv[3:7], xv[7:13], self.arm.params.gravity,
                                      self.vehicle.params.current)
        dyn = self.arm.mount_dynamics(q, dq, tau_joints, base)
        tx = self.mount.transform
        nu_dot = self.vehicle.acceleration(xv, tau_thrust, tx.T @ dyn.inertia @ tx,
                                           tx.T @ dyn.bias)
        acc0 = tx @ nu_dot
        return nu_dot, dyn.joint_acceleration(acc0), -dyn.base_wrench(acc0)

    def derivative(self, x: FloatArray, tau_thrust: FloatArray,
                   tau_joints: FloatArray) -> FloatArray:
        """dx/dt, (19,)."""
        x = np.asarray(x, dtype=float)
        nu_dot, ddq, _ = self.accelerations(x, tau_thrust, tau_joints)
        return np.concatenate([self.vehicle.kinematics(x[:13]), nu_dot, x[16:19], ddq])

    def step(self, x: FloatArray, h: float, tau_thrust: FloatArray,
             tau_joints: FloatArray) -> FloatArray:
        """One RK4 step of h (s), inputs held; the quaternion is renormalised after."""
        x = np.asarray(x, dtype=float)
        f = self.derivative
        k1 = f(x, tau_thrust, tau_joints)
        k2 = f(x + 0.5 * h * k1, tau_thrust, tau_joints)
        k3 = f(x + 0.5 * h * k2, tau_thrust, tau_joints)
        k4 = f(x + h * k3, tau_thrust, tau_joints)
        out = x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        out[3:7] /= np.linalg.norm(out[3:7])
        return out

    def end_effector_world(self, x: FloatArray) -> FloatArray:
        """The end effector in the world frame, (3,), m."""
        x = np.asarray(x, dtype=float)
        rot, origin = self.mount.world_pose(x[:13])
        return origin + rot @ self.arm.end_effector(x[13:16])
