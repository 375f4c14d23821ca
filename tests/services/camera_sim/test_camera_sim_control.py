"""The inner controller: pure mixer and set-point checks, then step responses of the vehicle in pybullet."""

from __future__ import annotations

import math

import numpy as np
import pytest

from camera_sim_helpers import fly_to_follow, make_sim, run_for
from services.camera_sim.airframe import Airframe, BodyState
from services.camera_sim.control import ControlLimits, Setpoint, VelocityController
from services.camera_sim.sim import VelocitySetpoint

HOVER_TOL_M = 0.01
ALTITUDE_TOL_M = 0.03
SPEED_BAND = (0.18, 0.22)


def level_state(yaw_rad: float = 0.0, z_m: float = 1.0, velocity=(0.0, 0.0, 0.0)) -> BodyState:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return BodyState(np.array([0.0, 0.0, z_m]), np.array(velocity, dtype=float),
                     np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.array([0.0, 0.0, yaw_rad]),
                     np.zeros(3), 0.0)


# -- pure -----------------------------------------------------------------------------------------------------
def test_mixer_inverts_the_allocation_and_respects_rotor_limits() -> None:
    airframe = Airframe()
    controller = VelocityController(airframe)
    hover = controller.mix(airframe.hover_thrust_n, np.zeros(3))
    assert hover == pytest.approx([airframe.hover_thrust_n / 4] * 4)
    wrench = np.array([15.0, 0.05, -0.08, 0.02])
    thrusts = controller.mix(wrench[0], wrench[1:])
    assert airframe.allocation_matrix() @ thrusts == pytest.approx(wrench), "unsaturated: exact allocation"
    # A yaw demand far beyond what the rotors can give is cut; roll and pitch are kept.
    thrusts = controller.mix(airframe.hover_thrust_n, np.array([0.3, 0.0, 5.0]))
    assert np.all(thrusts >= 0.0) and np.all(thrusts <= airframe.max_rotor_thrust_n)
    achieved = airframe.allocation_matrix() @ thrusts
    assert achieved[1] == pytest.approx(0.3) and achieved[0] == pytest.approx(airframe.hover_thrust_n)
    assert 0.0 < achieved[3] < 5.0


def test_yaw_torque_direction_follows_the_spin_directions() -> None:
    airframe = Airframe()
    a = airframe.allocation_matrix()
    # Rotors 3 and 4 spin clockwise: speeding them up yaws the body left (+z).
    assert a[3] @ np.array([0, 0, 1, 1]) > 0 and a[3] @ np.array([1, 1, 0, 0]) < 0
    assert a[1] @ np.array([0, 1, 1, 0]) > 0, "left rotors (2, 3) up -> roll right wing down (+x)"
    assert a[2] @ np.array([1, 0, 1, 0]) < 0, "front rotors (1, 3) up -> nose up (-y torque)"


def test_velocity_setpoint_is_yaw_aligned_and_limited() -> None:
    controller = VelocityController(Airframe(), ControlLimits(max_speed_mps=1.0, max_climb_mps=0.5))
    v = controller.velocity_setpoint(level_state(math.pi / 2), Setpoint((0.4, 0.0, 0.0), 0.0, 1.0))
    assert v == pytest.approx([0.0, 0.4, 0.0], abs=1e-12), "forward at yaw 90 deg is world +y"
    v = controller.velocity_setpoint(level_state(), Setpoint((3.0, 4.0, 0.0), 0.0, 1.0))
    assert np.hypot(*v[:2]) == pytest.approx(1.0), "horizontal speed clamped to max_speed"
    v = controller.velocity_setpoint(level_state(z_m=0.2), Setpoint((0.0, 0.0, 0.0), 0.0, 1.0))
    assert v[2] == pytest.approx(0.5), "altitude error asks for at most max_climb"
    v = controller.velocity_setpoint(level_state(), Setpoint((0.9, 0.0, 0.0), 0.0, 1.0, hold_xy_m=(0.1, 0.0)))
    assert v[0] == pytest.approx(0.1) and v[1] == 0.0, "a held position overrides the commanded velocity"


def test_tilt_request_never_exceeds_the_limit() -> None:
    limits = ControlLimits(max_tilt_rad=math.radians(20.0))
    controller = VelocityController(Airframe(), limits)
    controller.step(1 / 240, level_state(velocity=(-1.0, 0.0, 0.0)), Setpoint((1.0, 0.0, 0.0), 0.0, 1.0))
    assert controller.last_tilt_sp_rad == pytest.approx(limits.max_tilt_rad), "saturated at the tilt limit"


# -- closed loop in pybullet ----------------------------------------------------------------------------------
def test_hover_holds_one_metre_within_a_centimetre() -> None:
    sim = make_sim()
    fly_to_follow(sim, settle_s=2.0)
    log = run_for(sim, 3.0, VelocitySetpoint())
    z_err = np.abs(log[:, 3] - 1.0).max()
    drift = np.hypot(log[:, 1] - log[0, 1], log[:, 2] - log[0, 2]).max()
    assert z_err < HOVER_TOL_M, f"expected |z - 1| < {HOVER_TOL_M} m, got {z_err:.4f}"
    assert drift < 0.01, f"horizontal drift {drift:.4f} m while hovering"
    sim.close()


def test_forward_step_reaches_the_speed_within_two_seconds_under_the_tilt_limit() -> None:
    sim = make_sim()
    fly_to_follow(sim, settle_s=1.0)
    log = run_for(sim, 4.0, VelocitySetpoint(vx_mps=0.2))
    t = log[:, 0] - log[0, 0]
    forward = log[:, 10]
    after = t >= 2.0
    assert np.all((forward[after] >= SPEED_BAND[0]) & (forward[after] <= SPEED_BAND[1])), \
        f"expected {SPEED_BAND} m/s from 2 s on, got {forward[after].min():.3f}..{forward[after].max():.3f}"
    first = t[np.argmax(forward >= SPEED_BAND[0])]
    assert first < 1.5, f"0.18 m/s reached after {first:.2f} s"
    max_tilt = math.degrees(log[:, 9].max())
    assert max_tilt < sim.settings.max_tilt_deg, f"tilt {max_tilt:.1f} deg"
    assert np.abs(log[:, 3] - 1.0).max() < ALTITUDE_TOL_M
    sim.close()


def test_yaw_rate_step_is_tracked() -> None:
    sim = make_sim()
    fly_to_follow(sim, settle_s=0.5)
    log = run_for(sim, 2.0, VelocitySetpoint(yaw_rate_rps=0.5))
    t = log[:, 0] - log[0, 0]
    rate = log[:, 8]
    assert t[np.argmax(rate >= 0.45)] < 0.5, "90 % of the yaw rate within 0.5 s"
    assert rate[t >= 0.7] == pytest.approx(0.5, abs=0.02), "steady yaw rate"
    assert np.abs(log[:, 3] - 1.0).max() < ALTITUDE_TOL_M
    log = run_for(sim, 2.0, VelocitySetpoint(yaw_rate_rps=-1.0))
    assert log[-1, 8] == pytest.approx(-1.0, abs=0.03), "and to the right"
    sim.close()


@pytest.mark.parametrize("command", [
    VelocitySetpoint(vx_mps=0.2), VelocitySetpoint(vx_mps=0.5), VelocitySetpoint(vx_mps=0.3, yaw_rate_rps=0.4),
    VelocitySetpoint(yaw_rate_rps=1.0),
], ids=["fwd0.2", "fwd0.5", "fwd0.3+yaw0.4", "yaw1.0"])
def test_altitude_is_held_while_flying_and_yawing(command: VelocitySetpoint) -> None:
    sim = make_sim("env2")  # the open middle of env2 leaves room to fly 3 m in any direction
    fly_to_follow(sim, settle_s=0.5)
    log = np.vstack([run_for(sim, 3.0, command), run_for(sim, 1.5, VelocitySetpoint())])  # and stopping again
    z_err = np.abs(log[:, 3] - 1.0).max()
    assert z_err < ALTITUDE_TOL_M, f"{command}: altitude error {z_err:.4f} m"
    sim.close()


def test_commands_are_clamped_to_the_vehicle_limits() -> None:
    sim = make_sim(max_speed_mps=0.6, max_yaw_rate_rps=0.8)
    sim.set_command(VelocitySetpoint(3.0, 4.0, 2.0, -2.5))
    c = sim.command
    assert math.hypot(c.vx_mps, c.vy_mps) == pytest.approx(0.6) and c.vx_mps / c.vy_mps == pytest.approx(0.75)
    assert c.vz_mps == sim.settings.max_climb_mps and c.yaw_rate_rps == -0.8
    sim.close()
