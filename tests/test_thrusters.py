"""Thrusters: the BlueROV2 Heavy's thrust model against von Benzon et al. 2022 and its named limit sets."""

import numpy as np
import pytest

from warp_mppi.sim import Simulator
from warp_mppi.vehicles import VehicleFileError, load

A = np.sqrt(0.5)
# The paper's simulator's thrust configuration matrix, Bebel19/BlueROV2_IOC_matlab Parameters/TAM.mat
# (variable T; NED/FRD, rows X Y Z K M N, columns T1..T8). It leaves out the roll and pitch moments of the
# horizontal thrusters, which sit 8.5 cm below the CoG (the vehicle file includes them).
PAPER_TAM = np.array([
    [A, A, -A, -A, 0, 0, 0, 0],
    [-A, A, -A, A, 0, 0, 0, 0],
    [0, 0, 0, 0, -1, 1, 1, -1],
    [0, 0, 0, 0, 0.218, 0.218, -0.218, -0.218],
    [0, 0, 0, 0, 0.12, -0.12, 0.12, -0.12],
    [-0.1888, 0.1888, 0.1888, -0.1888, 0, 0, 0, 0],
])  # fmt: skip
FRD_TO_FLU = np.diag([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])
PAPER_LIMIT = 30.0  # N, Parameters/thrusterLimit.mat (thrustUpperLimit 30, thrustLowerLimit -30)
TABLE4_SPEED = (0.72, 0.63, 0.71)  # m/s, surge, sway, heave (the paper's Table 4)
TABLE4_FORCE = (85.0, 85.0, 120.0, 26.0, 14.0, 22.0)  # N, N m, the same table


def test_bluerov2_allocation_is_the_papers_tam_up_to_each_thrusters_sign():
    """Every column of B is the paper's TAM column (in FLU) up to its sign (the paper's thrust model is
    symmetric). The paper's simulator numbers the vertical thrusters mirrored left-right against
    ArduSub's motor numbering that the file follows: its T5, T6, T7, T8 are the file's T6, T5, T8, T7."""
    b = load("bluerov2-heavy").thrusters.allocation_matrix
    paper = FRD_TO_FLU @ PAPER_TAM
    for i, j in enumerate((0, 1, 2, 3, 5, 4, 7, 6)):
        rows = [0, 1, 2, 5] if i < 4 else list(range(6))  # the paper's TAM omits the horizontals' K, M
        col, ref = b[rows, i], paper[rows, j]
        sign = np.sign(col @ ref)
        assert np.allclose(col, sign * ref, atol=5e-4), (i, col, ref)
    assert not any(np.allclose(b[:, 4], s * paper[:, 4], atol=5e-4) for s in (1, -1))  # the numbering does differ


def test_bluerov2_default_thrust_is_the_papers_and_t200_16v_is_a_named_option():
    v = load("bluerov2-heavy")
    assert v.thruster_limits is None and v.thruster_limit_sets == ("paper", "t200-16v")
    assert np.all(v.thrusters.max_thrust == PAPER_LIMIT) and np.all(v.thrusters.min_thrust == -PAPER_LIMIT)
    assert np.allclose(v.action_limits, TABLE4_FORCE, rtol=0.05)  # the capacity is the paper's Table 4 force
    paper = load("bluerov2-heavy", thruster_limits="paper")
    assert np.array_equal(paper.thrusters.max_thrust, v.thrusters.max_thrust)
    t200 = load("bluerov2-heavy", thruster_limits="t200-16v", variant="controller")
    assert np.allclose(t200.thrusters.max_thrust, 5.25 * 9.80665) and np.allclose(t200.thrusters.min_thrust, -4.07 * 9.80665)
    assert np.allclose(t200.action_limits[:3], [112.89, 112.89, 159.65], atol=0.01)  # re-derived from the limits
    assert "thruster limits t200-16v" in t200.source and t200.thruster_limits == "t200-16v"
    with pytest.raises(VehicleFileError, match=r"thruster_limits: unknown thruster limit set 'x'; allowed: paper, t200-16v"):
        load("bluerov2-heavy", thruster_limits="x")
    with pytest.raises(VehicleFileError, match="the file defines no thruster_limits"):
        load("rexrov2", thruster_limits="paper")


def test_bad_thruster_limit_sets_are_refused_naming_the_key(tmp_path):
    from warp_mppi.vehicles import DATA_DIR

    text = (DATA_DIR / "bluerov2_heavy.yaml").read_text()
    for bad, key in (("t200-16v: {max_thrust: -1.0, min_thrust: -39.9}", "thruster_limits.t200-16v.max_thrust"),
                     ("t200-16v: {max_thrust: 50.0, min_thrust: 2.0}", "thruster_limits.t200-16v.min_thrust"),
                     ("t200-16v: {max_thrust: [1, 2], min_thrust: -2.0}", "thruster_limits.t200-16v.max_thrust"),
                     ("t200-16v: {max_thrust: 50.0}", "thruster_limits.t200-16v.min_thrust")):  # fmt: skip
        p = tmp_path / "rov.yaml"
        p.write_text(text.replace("t200-16v: {max_thrust: 51.4849125, min_thrust: -39.9130655}", bad))
        with pytest.raises(VehicleFileError) as err:
            load(p)
        assert err.value.key == key, (bad, err.value)


@pytest.mark.parametrize("limits", [None, "t200-16v"])
def test_bluerov2_top_speeds_are_the_papers_table_4_with_its_thrust(limits):
    """Full pure-axis thrust held for 30 s from rest: the steady speeds of the paper's Table 4 with its
    thrust; the T200-16-V limits give about 1.1-1.17x those speeds."""
    v = load("bluerov2-heavy", thruster_limits=limits)
    speeds = []
    for axis in range(3):
        sim = Simulator(v, physics_dt=0.01)
        x0 = np.zeros(13)
        x0[2], x0[6] = -50.0, 1.0
        sim.reset(x0)
        w = np.zeros(6)
        w[axis] = v.action_limits[axis]
        speeds.append(sim.step(w, 30.0)[0, 7 + axis])
    if limits is None:
        assert np.allclose(speeds, TABLE4_SPEED, atol=0.01), speeds
    else:
        assert np.all(np.array(speeds) > np.array(TABLE4_SPEED) * 1.09), speeds
