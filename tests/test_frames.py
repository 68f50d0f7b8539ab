"""The one NED/FRD <-> ENU/FLU conversion the ROS 2 node and the MAVLink bridge share (NumPy, no ROS)."""

import numpy as np
import pytest

from warp_mppi import frames


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def test_euler_angles_are_yaw_pitch_roll_body_to_world():
    rng = np.random.default_rng(1)
    for roll, pitch, yaw in rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi], size=(20, 3)):
        q = frames.quat_from_euler(roll, pitch, yaw)
        assert q[3] >= 0.0 and np.isclose(np.linalg.norm(q), 1.0)
        np.testing.assert_allclose(frames.quat_to_matrix(q), _rz(yaw) @ _ry(pitch) @ _rx(roll), atol=1e-12)


def test_ned_heading_maps_to_enu_yaw():
    for yaw_ned, yaw_enu in [(0.0, np.pi / 2), (np.pi / 2, 0.0), (np.pi, -np.pi / 2), (-np.pi / 2, -np.pi)]:
        assert frames.yaw_ned_to_enu(yaw_ned) == pytest.approx(yaw_enu)
        # the same physical heading: the attitude map agrees
        q = frames.flip_attitude(frames.quat_from_euler(0.0, 0.0, yaw_ned))
        np.testing.assert_allclose(frames.quat_to_matrix(q), _rz(yaw_enu), atol=1e-12)
        assert frames.yaw_ned_to_enu(frames.yaw_ned_to_enu(yaw_ned)) == pytest.approx(
            (yaw_ned + np.pi) % (2 * np.pi) - np.pi)


def test_pitched_and_rolled_attitude_keeps_physical_vectors():
    # nose up 0.3 rad and right side down 0.2 rad in NED/FRD: the nose points up in ENU, the left side up
    q = frames.flip_attitude(frames.quat_from_euler(0.2, 0.3, 0.0))
    r = frames.quat_to_matrix(q)
    nose, left = r @ [1.0, 0.0, 0.0], r @ [0.0, 1.0, 0.0]
    assert nose[2] == pytest.approx(np.sin(0.3)) and nose[1] == pytest.approx(np.cos(0.3))  # north, up
    assert left[2] == pytest.approx(np.sin(0.2) * np.cos(0.3))


def test_state_and_wrench_round_trip():
    rng = np.random.default_rng(2)
    p, nu = rng.normal(size=3), rng.normal(size=6)
    q = frames.quat_from_euler(*rng.uniform(-1, 1, size=3))
    x = frames.state_from_ned_frd(p, q, nu)
    np.testing.assert_allclose(frames.flip_world(x[:3]), p)
    np.testing.assert_allclose(frames.flip_body(x[7:]), nu)
    back = frames.flip_attitude(x[3:7])
    np.testing.assert_allclose(back * np.sign(back[3]), q * np.sign(q[3]), atol=1e-12)
    wrench_flu = rng.normal(size=6)
    np.testing.assert_allclose(frames.flip_body(wrench_flu), wrench_flu * [1, -1, -1, 1, -1, -1])
