"""The quadrotor body: motor lag, forces and torques in the right frames, drag, no hidden damping."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pybullet
import pytest
from pybullet_utils.bullet_client import BulletClient

from services.camera_sim.airframe import GRAVITY_MPS2, Airframe
from services.camera_sim.vehicle import Quadrotor

DT_S = 1.0 / 240.0


@pytest.fixture
def client() -> Iterator[BulletClient]:
    c = BulletClient(pybullet.DIRECT)
    c.setGravity(0.0, 0.0, -GRAVITY_MPS2)
    c.setTimeStep(DT_S)
    yield c
    c.disconnect()


def fly(client: BulletClient, quad: Quadrotor, thrusts: np.ndarray, seconds: float) -> None:
    for _ in range(round(seconds / DT_S)):
        quad.apply_forces(thrusts, DT_S)
        client.stepSimulation()
        quad.invalidate()


def test_motor_lag_is_first_order_with_a_25_ms_time_constant(client: BulletClient) -> None:
    quad = Quadrotor(client, Airframe(), (0.0, 0.0, 5.0), 0.0)
    command = np.full(4, 4.0)
    thrust = [float(quad.update_motors(command, DT_S)[0]) for _ in range(48)]  # 0.2 s
    t = DT_S * np.arange(1, 49)
    expected = 4.0 * (1.0 - np.exp(-t / 0.025))
    assert thrust == pytest.approx(expected, rel=1e-9), "thrust(t) = T (1 - exp(-t / 25 ms))"
    assert thrust[5] / 4.0 == pytest.approx(1 - math.exp(-1), abs=1e-9), "63.2 % after one time constant"
    # First order: the remaining error shrinks by the same factor every step, with no overshoot.
    remaining = 4.0 - np.array(thrust)
    assert np.allclose(remaining[1:] / remaining[:-1], math.exp(-DT_S / 0.025)) and max(thrust) < 4.0
    over = quad.update_motors(np.full(4, 100.0), 10.0)
    assert over == pytest.approx([Airframe().max_rotor_thrust_n] * 4), "commands clipped to the rotor limit"


def test_hover_thrust_holds_the_vehicle_and_pybullet_damping_is_off(client: BulletClient) -> None:
    airframe = Airframe(drag_n_per_mps=0.0)
    quad = Quadrotor(client, airframe, (0.0, 0.0, 5.0), 0.3)
    info = client.getDynamicsInfo(quad.body_id, -1)
    assert info[0] == airframe.mass_kg and info[2] == pytest.approx(airframe.inertia_kg_m2)
    quad.rotor_thrust_n[:] = airframe.hover_thrust_n / 4  # rotors already spun up
    fly(client, quad, np.full(4, airframe.hover_thrust_n / 4), 1.0)
    state = quad.state()
    assert np.abs(state.velocity_mps).max() < 1e-6 and state.position_m[2] == pytest.approx(5.0, abs=1e-5)
    # Coasting with no drag and no damping: a velocity is kept exactly (pybullet's default 0.04 would decay it).
    client.resetBaseVelocity(quad.body_id, [1.0, 0.0, 0.0], [0.0, 0.0, 0.5])
    quad.invalidate()
    fly(client, quad, np.full(4, airframe.hover_thrust_n / 4), 1.0)
    state = quad.state()
    assert state.velocity_mps[0] == pytest.approx(1.0, abs=1e-4) and state.yaw_rate_rps == pytest.approx(0.5, abs=1e-4)


def test_drag_is_linear_in_velocity(client: BulletClient) -> None:
    airframe = Airframe()
    quad = Quadrotor(client, airframe, (0.0, 0.0, 5.0), 0.0)
    quad.rotor_thrust_n[:] = airframe.hover_thrust_n / 4
    client.resetBaseVelocity(quad.body_id, [2.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    quad.invalidate()
    fly(client, quad, np.full(4, airframe.hover_thrust_n / 4), 1.0)
    expected = 2.0 * math.exp(-airframe.drag_n_per_mps / airframe.mass_kg * 1.0)
    assert quad.state().velocity_mps[0] == pytest.approx(expected, rel=2e-3)


@pytest.mark.parametrize("yaw_deg", [0.0, 90.0])
def test_rotor_differentials_turn_the_body_the_right_way(client: BulletClient, yaw_deg: float) -> None:
    airframe = Airframe()
    hover = airframe.hover_thrust_n / 4
    cases = {  # rotor deltas (PX4 order: FR, RL, FL, RR) -> body rate axis and sign
        "yaw left": (np.array([-1, -1, 1, 1]), 2, 1.0),
        "roll right wing down": (np.array([-1, 1, 1, -1]), 0, 1.0),
        "nose down": (np.array([-1, 1, -1, 1]), 1, 1.0),
    }
    for name, (delta, axis, sign) in cases.items():
        quad = Quadrotor(client, airframe, (0.0, 0.0, 5.0), math.radians(yaw_deg))
        quad.rotor_thrust_n[:] = hover
        fly(client, quad, hover + 0.2 * delta, 0.1)
        rates = quad.state().body_rates_rps
        assert sign * rates[axis] > 0.05, f"{name} at yaw {yaw_deg}: body rates {rates}"
        others = np.delete(np.abs(rates), axis)
        assert others.max() < 0.05 * abs(rates[axis]) + 1e-6, f"{name}: only axis {axis} turns, got {rates}"
        client.removeBody(quad.body_id)
