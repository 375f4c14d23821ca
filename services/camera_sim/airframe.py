"""The quadrotor's figures and rigid-body state, shared by the vehicle model and the controller (numpy only).

Figures are those of the PX4 Gazebo IRIS (``Tools/simulation/gazebo-classic/sitl_gazebo-classic/models/iris/iris.sdf``
in PX4-Autopilot): 1.5 kg, inertia 0.029125 / 0.029125 / 0.055225 kg m^2, base collision box 0.47 x 0.47 x 0.11 m,
``motorConstant`` 5.84e-6 N/(rad/s)^2 with ``maxRotVelocity`` 1100 rad/s (7.07 N per rotor, 28.3 N in all: 1.92x
hover), ``momentConstant`` 0.06 m, ``rotorDragCoefficient`` 8.06e-5 (about 0.25 N per m/s for the four rotors at hover
speed). The IRIS arms are slightly asymmetric; here they are a symmetric X of 0.25 m arms.

Frames: world ENU (x, y on the floor, z up). Body FLU (x forward, y left, z up). Rotor order is PX4's quad-X order:
1 front-right, 2 rear-left, 3 front-left, 4 rear-right; 1 and 2 spin counter-clockwise seen from above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

GRAVITY_MPS2 = 9.81


@dataclass(frozen=True)
class Airframe:
    """Mass, inertia, geometry and rotor limits of the vehicle (SI units)."""

    mass_kg: float = 1.5
    inertia_kg_m2: tuple[float, float, float] = (0.029125, 0.029125, 0.055225)  # body x, y, z principal moments
    arm_m: float = 0.25  # centre to rotor axis
    max_rotor_thrust_n: float = 7.07  # per rotor: 5.84e-6 * 1100^2
    motor_time_constant_s: float = 0.025  # first-order lag of each rotor's thrust
    torque_per_thrust_m: float = 0.06  # rotor reaction torque / thrust (k_torque / k_thrust)
    drag_n_per_mps: float = 0.25  # linear drag force per unit of velocity, every axis
    body_half_extents_m: tuple[float, float, float] = (0.235, 0.235, 0.055)  # collision box (x, y, z)
    # +1 = counter-clockwise seen from above: its reaction torque on the body is clockwise (-z).
    rotor_spin: tuple[int, int, int, int] = (1, 1, -1, -1)
    rotor_xy_sign: tuple[tuple[int, int], ...] = field(default=((1, -1), (-1, 1), (1, 1), (-1, -1)))

    @property
    def hover_thrust_n(self) -> float:
        return self.mass_kg * GRAVITY_MPS2

    @property
    def max_total_thrust_n(self) -> float:
        return 4.0 * self.max_rotor_thrust_n

    def rotor_positions_m(self) -> np.ndarray:
        """(4, 2) rotor centres in the body frame (x forward, y left), metres."""
        half = self.arm_m / math.sqrt(2.0)
        return np.array([(sx * half, sy * half) for sx, sy in self.rotor_xy_sign], dtype=float)

    def allocation_matrix(self) -> np.ndarray:
        """(4, 4) matrix A with [total thrust N, torque x, y, z N m] = A @ rotor thrusts (4,) N; body frame."""
        xy = self.rotor_positions_m()
        spin = np.asarray(self.rotor_spin, dtype=float)
        return np.vstack([
            np.ones(4),
            xy[:, 1],  # a lift force at +y rolls the body about +x
            -xy[:, 0],  # a lift force at +x pitches the nose down: torque about -y
            -spin * self.torque_per_thrust_m,
        ])


@dataclass(frozen=True)
class BodyState:
    """Rigid-body state of the vehicle as the controller sees it.

    position_m: (3,) world ENU, m. velocity_mps: (3,) world ENU, m/s. rotation: (3, 3) body-to-world rotation matrix
    (columns are the body axes in world coordinates). rpy_rad: (3,) roll, pitch, yaw (ZYX Euler angles), rad.
    body_rates_rps: (3,) angular velocity in the body frame (p, q, r), rad/s. yaw_rate_rps: angular velocity about
    the world z axis, rad/s, + = left.
    """

    position_m: np.ndarray
    velocity_mps: np.ndarray
    rotation: np.ndarray
    rpy_rad: np.ndarray
    body_rates_rps: np.ndarray
    yaw_rate_rps: float

    @property
    def tilt_rad(self) -> float:
        """Angle between the body z axis and the world vertical."""
        return math.acos(max(-1.0, min(1.0, float(self.rotation[2, 2]))))
