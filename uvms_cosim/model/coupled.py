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

from .integration import rk4_step
from .moving_base import Mount, MovingBaseArm
from .parameters import MotorParameters
from .spatial import FloatArray, quaternion_to_rotation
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
        return rk4_step(self.derivative, x, h, tau_thrust, tau_joints)

    def momentum(self, x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Rigid linear and angular momentum in the world (about its origin), of the
        vehicle and the arm together and of the arm's links alone:
        (linear, angular, arm linear, arm angular), (3,) each. Added mass is not
        included: in a dry run the sum is conserved."""
        x = np.asarray(x, dtype=float)
        xv = x[:13]
        r_v = quaternion_to_rotation(xv[3:7])
        p = xv[:3]
        h = self.vehicle.rigid_mass @ xv[7:13]
        lin_v = r_v @ h[:3]
        ang_v = r_v @ h[3:] + np.cross(p, lin_v)
        rot0, origin0 = self.mount.world_pose(xv)
        lin_a, ang_a = np.zeros(3), np.zeros(3)
        twist0 = self.mount.transform @ xv[7:13]
        for rot, origin, hk in self.arm.link_momenta(x[13:16], x[16:19], twist0):
            r_k = rot0 @ rot
            o_k = origin0 + rot0 @ origin
            lin = r_k @ hk[:3]
            lin_a += lin
            ang_a += r_k @ hk[3:] + np.cross(o_k, lin)
        return lin_v + lin_a, ang_v + ang_a, lin_a, ang_a

    def end_effector_world(self, x: FloatArray) -> FloatArray:
        """The end effector in the world frame, (3,), m."""
        x = np.asarray(x, dtype=float)
        rot, origin = self.mount.world_pose(x[:13])
        return origin + rot @ self.arm.end_effector(x[13:16])


class MotorizedSystem:
    """The coupled system with the arm's DC motors: the reference integration of what
    the Vehicle and UvmsArm components (moving base) split between them.

    State x = (p, q, nu, q_arm, dq_arm, I): 13 + 3 + 3 + 3 floats; the joint torques
    are Km I - b dq and L dI/dt + R I + K dq = u_e.

    Parameters
    ----------
    system : the vehicle with the arm at its mount.
    motor : the arm's motors.
    """

    def __init__(self, system: VehicleArmSystem, motor: MotorParameters) -> None:
        self.system = system
        self._km = np.array(motor.Km, dtype=float)
        self._r = np.array(motor.R, dtype=float)
        self._k = np.array(motor.K, dtype=float)
        self._l = np.array(motor.L, dtype=float)
        self._b = np.array(system.arm.params.b, dtype=float)

    def derivative(self, x: FloatArray, tau_thrust: FloatArray, u_e: FloatArray) -> FloatArray:
        """dx/dt, (22,), for the thrust wrench (body axes) and the armature voltages."""
        x = np.asarray(x, dtype=float)
        dq, current = x[16:19], x[19:22]
        nu_dot, ddq, _ = self.system.accelerations(x[:19], tau_thrust,
                                                   self._km * current - self._b * dq)
        return np.concatenate([self.system.vehicle.kinematics(x[:13]), nu_dot, dq, ddq,
                               (np.asarray(u_e) - self._r * current - self._k * dq) / self._l])

    def step(self, x: FloatArray, h: float, tau_thrust: FloatArray,
             u_e: FloatArray) -> FloatArray:
        """One RK4 step of h (s), inputs held; the quaternion is renormalised after."""
        return rk4_step(self.derivative, x, h, tau_thrust, u_e)
