"""Frame conventions (NumPy only): REP-103 ENU/FLU, the library's convention, and NED/FRD.

* world ENU (x east, y north, z up) <-> world NED (x north, y east, z down): ``p_enu = W p_ned`` with
  ``W = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]`` (W is its own inverse);
* body FLU (x forward, y left, z up) <-> body FRD (x forward, y right, z down): ``v_flu = B v_frd`` with
  ``B = diag(1, -1, -1)``, for linear and angular velocities, forces and moments alike;
* attitude (body -> world): ``R_enu_flu = W R_ned_frd B``.

Quaternions are xyzw, as in geometry_msgs and the library's state. The ROS 2 node and the MAVLink
bridge both convert through this module (ArduSub's MAVLink frames are NED/FRD).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

W_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
B_FRD_FLU = np.diag([1.0, -1.0, -1.0])


def quat_to_matrix(q) -> np.ndarray:
    """(3, 3) rotation of a unit xyzw quaternion."""
    return Rotation.from_quat(np.asarray(q, dtype=np.float64)).as_matrix()


def matrix_to_quat(r) -> np.ndarray:
    """xyzw quaternion (w >= 0) of a rotation matrix."""
    q = Rotation.from_matrix(np.asarray(r, dtype=np.float64)).as_quat()
    return -q if q[3] < 0 else q


def flip_body(v) -> np.ndarray:
    """FRD <-> FLU (either way) of body vectors (..., 3) or twists / wrenches (..., 6)."""
    a = np.array(v, dtype=np.float64)
    a[..., 1:3] *= -1.0
    if a.shape[-1] == 6:
        a[..., 4:6] *= -1.0
    return a


def flip_world(p) -> np.ndarray:
    """NED <-> ENU (either way) of world points or vectors (..., 3)."""
    a = np.asarray(p, dtype=np.float64)
    return np.stack([a[..., 1], a[..., 0], -a[..., 2]], axis=-1)


def flip_attitude(q) -> np.ndarray:
    """Body->world quaternion NED/FRD <-> ENU/FLU (either way): W R B."""
    return matrix_to_quat(W_NED_ENU @ quat_to_matrix(q) @ B_FRD_FLU)


def state_from_ned_frd(p_ned, q_ned_frd, nu_frd) -> np.ndarray:
    """The library's 13-vector state (ENU/FLU) from a NED position, NED/FRD attitude and FRD twist."""
    return np.concatenate([flip_world(p_ned), flip_attitude(q_ned_frd), flip_body(nu_frd)])


def twist_world_to_body(q, v_world, w_world) -> np.ndarray:
    """Body twist (6,) from world-frame linear and angular velocities and the body->world attitude q."""
    rt = quat_to_matrix(q).T
    return np.concatenate([rt @ np.asarray(v_world, float), rt @ np.asarray(w_world, float)])


def quat_from_euler(roll, pitch, yaw) -> np.ndarray:
    """xyzw quaternion (w >= 0) of Z-Y-X (yaw, then pitch, then roll) Euler angles in rad, body->world.

    MAVLink's ``ATTITUDE`` angles are of this kind with the world NED and the body FRD.
    """
    q = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
    return -q if q[3] < 0 else q


def yaw_ned_to_enu(yaw_ned: float) -> float:
    """Heading about down from north (NED) -> yaw about up from east (ENU), either way, wrapped to [-pi, pi)."""
    return float((np.pi / 2 - yaw_ned + np.pi) % (2 * np.pi) - np.pi)
