"""Vehicle types, the YAML vehicle files, their validation and the two built-in vehicles.

Expected values are computed here from the sources (uuvsimulator/rexrov2 and NicolayP/mppi-rexrov2 for the
RexROV2, von Benzon et al. 2022 Table A1 / ArduSub / Blue Robotics T200 data for the BlueROV2 Heavy), not
copied from the package's output.
"""

import ast
import copy
import math
import pathlib
import sys

import numpy as np
import pytest
import yaml

from warp_mppi.vehicles import (
    BUOYANCIES,
    DATA_DIR,
    MAX_COLLISION_SPHERES,
    MAX_THRUSTERS,
    VARIANTS,
    CollisionSphere,
    Hull,
    Thrusters,
    Vehicle,
    VehicleFileError,
    builtin_vehicles,
    load,
    rexrov2,
    skew,
)

G0 = 9.80665  # N per kgf

# ----------------------------------------------------------------------------------------------------
# RexROV2 as written in its sources (uuvsimulator/rexrov2 urdf and thruster files, mppi-rexrov2 rexrov2.diag.yaml)

REX_MASS = 1862.87
REX_INERTIA = np.array([[525.39, 1.44, 33.41], [1.44, 794.20, 2.6], [33.41, 2.6, 691.23]])
REX_ADDED_FRD = np.array(
    [
        [779.79, -6.8773, -103.32, 8.5426, -165.54, -7.8033],
        [-6.8773, 1222, 51.29, 409.44, -5.8488, 62.726],
        [-103.32, 51.29, 3659.9, 6.1112, -386.42, 10.774],
        [8.5426, 409.44, 6.1112, 534.9, -10.027, 21.019],
        [-165.54, -5.8488, -386.42, -10.027, 842.69, -1.1162],
        [-7.8033, 62.726, 10.775, 21.019, -1.1162, 224.32],
    ]
)
REX_LIN = [74.82, 69.48, 728.4, 268.8, 309.77, 105]
REX_QUAD = [748.22, 992.53, 1821.01, 672, 774.44, 523.27]
REX_POSES = [
    ((0.4878, 0, 0.2373), (0, 0, 90)),
    ((-0.8217, 0, 0.589), (0, -75, 0)),
    ((0.8654, -0.5322, 0.5332), (0, -67.5, 90)),
    ((0.8654, 0.5322, 0.5332), (0, 67.5, 90)),
    ((-0.7076, 0.5129, 0.2404), (0, 0, 25)),
    ((-0.7076, -0.5129, 0.2404), (0, 0, -25)),
]
FACT_SHEET_TAM = np.array(
    [
        [0, 0.2588, 0, 0, 0.9063, 0.9063],
        [1.0, 0, 0.3827, 0.3827, 0.4226, -0.4226],
        [0, 0.9659, 0.9239, -0.9239, 0, 0],
        [-0.2373, 0, -0.6957, -0.6957, -0.1016, 0.1016],
        [0, 0.9461, -0.7995, 0.7995, 0.2179, 0.2179],
        [0.4878, 0, 0.3312, 0.3312, -0.7639, 0.7639],
    ]
)
REX_CAPACITY = [2694, 1600, 3060, 1864, 2649, 2989]  # pure-axis wrench of the six 1540 N thrusters (rexrov2_actuators.xacro)
T_FRD = np.diag([1.0, -1, -1, 1, -1, -1])


def rpy_matrix(roll, pitch, yaw):
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def allocation(positions, directions):
    p, d = np.asarray(positions, float), np.asarray(directions, float)
    return np.vstack([d.T, np.cross(p, d).T])


def pinv_capacity(b, hi, lo):
    """Pure-axis capacity computed independently: pinv of B with |B_ij| < 1e-3 zeroed, both signs."""
    bz = b.copy()
    bz[np.abs(bz) < 1e-3] = 0.0
    pinv = np.linalg.pinv(bz)
    out = []
    for a in range(6):
        best = np.inf
        for sign in (1.0, -1.0):
            f = sign * pinv[:, a]
            for fi, top, bottom in zip(f, hi, lo, strict=True):
                if fi > 1e-15:
                    best = min(best, top / fi)
                elif fi < -1e-15:
                    best = min(best, bottom / fi)
        out.append(best)
    return np.array(out)


# ----------------------------------------------------------------------------------------------------
# BlueROV2 Heavy as printed in von Benzon et al. 2022 (Table A1, thruster appendix), NED/FRD

BLUE = dict(m=13.5, V=0.0134, rho=1000.0, g=9.82, I=(0.26, 0.23, 0.37), r_b_frd=(0, 0, -0.01),
            added=(6.36, 7.12, 18.68, 0.189, 0.135, 0.222), lin=(13.7, 0, 33.0, 0, 0.8, 0),
            quad=(141.0, 217.0, 190.0, 1.19, 0.47, 1.5))  # fmt: skip
FRD = np.array([1.0, -1.0, -1.0])


def blue_thrusters_frd():
    """Positions and the paper's thrust directions (FRD), built the paper's way (rotations about z)."""

    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    r1234, r5678 = np.array([0.156, 0.111, 0.085]), np.array([0.12, 0.218, 0.0])
    e1234 = np.array([1, -1, 0]) / np.sqrt(2)
    pos = [rz(a) @ r1234 for a in (0, 5.05, 1.91, np.pi)] + [rz(a) @ r5678 for a in (0, 4.15, 1.01, np.pi)]
    dirs = [rz(a) @ e1234 for a in (0, np.pi / 2, 3 * np.pi / 2, np.pi)] + [np.array([0, 0, -1.0])] * 4
    return np.array(pos), np.array(dirs)


def mirrored(pos_frd):
    """The paper's two base positions mirrored exactly into the quadrants its rotations aim at."""
    base = np.array([[0.156, 0.111, 0.085]] * 4 + [[0.12, 0.218, 0.0]] * 4)
    return np.sign(np.round(pos_frd, 6)) * base + 0.0


# ArduSub AP_Motors6DOF.cpp, SUB_FRAME_VECTORED_6DOF: (roll, pitch, yaw, throttle, forward, lateral) per motor,
# ArduPilot axes: roll right, pitch nose-up, yaw nose-right, throttle up, forward, lateral right.
ARDUSUB_V6DOF = np.array(
    [
        [0, 0, 1, 0, -1, 1],
        [0, 0, -1, 0, -1, -1],
        [0, 0, -1, 0, 1, 1],
        [0, 0, 1, 0, 1, -1],
        [1, -1, 0, -1, 0, 0],
        [-1, -1, 0, -1, 0, 0],
        [1, 1, 0, -1, 0, 0],
        [-1, 1, 0, -1, 0, 0],
    ]
)

# ----------------------------------------------------------------------------------------------------
# a third vehicle: 4 thrusters, no roll or pitch authority

THIRD = """
name: quad-test
mass: 20.0
inertia: [0.5, 0.8, 0.9]
center_of_gravity: [0.0, 0.0, 0.0]
center_of_buoyancy: [0.0, 0.0, 0.05]
buoyancy: 200.0
water_density: 1025.0
added_mass: [5.0, 10.0, 12.0, 0.1, 0.2, 0.3]
linear_damping: [[4.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 6.0, 0.0, 0.0, 0.0, 0.5], [0.0, 0.0, 8.0, 0.0, 0.0, 0.0],
                 [0.0, 0.0, 0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 1.0, 0.0], [0.0, 0.5, 0.0, 0.0, 0.0, 2.0]]
quadratic_damping: [20.0, 30.0, 40.0, 2.0, 2.0, 3.0]
thrusters:
  - {position: [0.0, 0.2, 0.0], direction: [2.0, 0.0, 0.0], max_thrust: 10.0, min_thrust: -8.0, time_constant: 0.1}
  - {position: [0.0, -0.2, 0.0], direction: [1.0, 0.0, 0.0], max_thrust: 10.0, min_thrust: -8.0, time_constant: 0.1}
  - {position: [0.0, 0.0, 0.0], direction: [0.0, 0.0, 1.0], max_thrust: 10.0, min_thrust: -8.0, time_constant: 0.0}
  - {position: [0.3, 0.0, 0.0], direction: [0.0, 1.0, 0.0], max_thrust: 10.0, min_thrust: -8.0, time_constant: 0.1}
unactuated_axes: [pitch, roll]
collision_spheres:
  - {center: [0.0, 0.0, 0.0], radius: 0.5}
hull: {size: [0.6, 0.5, 0.3], center: [0.0, 0.0, 0.0]}
buoyancy_variants:
  heavy: {payload_kg: 1.0}
controller_model: {diagonal: true}
"""


@pytest.fixture
def third(tmp_path):
    path = tmp_path / "quad.yaml"
    path.write_text(THIRD)
    return path


def all_vehicles(third_path):
    return ["rexrov2", "bluerov2-heavy", str(third_path)]


# ====================================================================================================
# the package itself


def test_package_imports_only_numpy_yaml_and_the_stdlib():
    pkg = pathlib.Path(DATA_DIR).parent
    allowed = {"numpy", "yaml"}
    for src in pkg.glob("*.py"):
        for node in ast.walk(ast.parse(src.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name.split(".")[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level > 0:  # relative: must stay inside the package
                    assert node.level == 1, f"{src.name} imports from outside warp_mppi.vehicles"
                    continue
                names = [node.module.split(".")[0]]
            else:
                continue
            for name in names:
                assert name in allowed or name in sys.stdlib_module_names, f"{src.name} imports {name}"


def test_constants_and_builtins():
    assert VARIANTS == ("plant", "controller")
    assert MAX_THRUSTERS == 16 and MAX_COLLISION_SPHERES == 16
    assert builtin_vehicles() == ("rexrov2", "bluerov2-heavy")
    assert BUOYANCIES == ("neutral", "negative", "positive", "stock")
    np.testing.assert_array_equal(skew([1.0, 2.0, 3.0]) @ [4.0, 5.0, 6.0], np.cross([1, 2, 3], [4, 5, 6]))
    for name in builtin_vehicles():
        v = load(name)
        assert isinstance(v, Vehicle) and v.source == f"builtin:{name}" and v.name == name
        assert set(v.buoyancy_variants) == set(BUOYANCIES) and v.buoyancy == "neutral"
    assert load("bluerov2_heavy").name == "bluerov2-heavy"


def test_vehicle_arrays_are_read_only():
    v = rexrov2()
    for a in (v.inertia, v.added_mass, v.damping_linear, v.action_limits, v.thrusters.positions,
              v.thrusters.allocation_pinv, v.hull.size, v.collision_spheres[0].center):  # fmt: skip
        with pytest.raises(ValueError):
            a[0] = 1.0


# ====================================================================================================
# RexROV2


@pytest.mark.parametrize("variant", VARIANTS)
def test_rexrov2_mass_matrix_matches_fact_sheet(variant):
    v = rexrov2(variant)
    if variant == "plant":
        added, inertia = T_FRD @ REX_ADDED_FRD @ T_FRD, REX_INERTIA
    else:
        added, inertia = np.diag(np.diag(REX_ADDED_FRD)), np.diag(np.diag(REX_INERTIA))
    m_rb = np.block([[REX_MASS * np.eye(3), np.zeros((3, 3))], [np.zeros((3, 3)), inertia]])
    np.testing.assert_array_equal(v.mass_matrix, m_rb + added)
    np.testing.assert_array_equal(v.damping_linear, np.diag(REX_LIN))
    np.testing.assert_array_equal(v.damping_quadratic, np.diag(REX_QUAD))
    np.testing.assert_array_equal(v.r_b, [0, 0, 0.3])
    np.testing.assert_array_equal(v.action_limits, [2500, 2500, 2500, 1500, 1500, 1500])
    assert v.density == 1028.0 and v.gravity == 9.81
    assert v.damping_is_diagonal and v.mass_is_diagonal == (variant == "controller")


def test_rexrov2_plant_added_mass_is_converted_to_flu():
    ma = rexrov2("plant").added_mass
    assert ma[0, 1] == 6.8773 and ma[0, 2] == 103.32 and ma[0, 4] == 165.54
    assert ma[1, 3] == -409.44 and ma[3, 5] == -21.019


def test_rexrov2_buoyancy_variants():
    rho, g, m = 1028.0, 9.81, REX_MASS
    assert rexrov2(buoyancy="neutral").net_buoyancy == 0.0
    assert rexrov2(buoyancy="neutral").volume == m / rho == 1.8121303501945525
    neg = rexrov2(buoyancy="negative")
    assert neg.mass == m + 100.0 and neg.volume == m / rho
    assert neg.net_buoyancy == pytest.approx(-981.0, abs=1e-9)
    assert rexrov2(buoyancy="positive").net_buoyancy == pytest.approx(250.0, abs=1e-9)
    stock = rexrov2(buoyancy="stock")
    assert stock.volume == 1.83826
    assert stock.net_buoyancy == pytest.approx(rho * g * 1.83826 - m * g, abs=1e-9)
    assert stock.net_buoyancy == pytest.approx(263.5, abs=0.05)
    for b in BUOYANCIES:  # the controller takes the same buoyancy (the file does not force it neutral)
        assert rexrov2("controller", b).net_buoyancy == rexrov2("plant", b).net_buoyancy
        assert rexrov2("controller", b).buoyancy == b


def test_rexrov2_thrusters_match_fact_sheet():
    thr = rexrov2().thrusters
    pos = np.array([p for p, _ in REX_POSES])
    dirs = np.array([rpy_matrix(*np.radians(rpy)) @ [1.0, 0, 0] for _, rpy in REX_POSES])
    np.testing.assert_array_equal(thr.positions, pos)
    np.testing.assert_allclose(thr.directions, dirs, rtol=0, atol=1e-15)
    np.testing.assert_allclose(thr.allocation_matrix, FACT_SHEET_TAM, atol=1e-4)
    np.testing.assert_array_equal(thr.max_thrust, [1540.0] * 6)
    np.testing.assert_array_equal(thr.min_thrust, [-1540.0] * 6)
    np.testing.assert_array_equal(thr.time_constant, [0.05] * 6)
    cap = thr.capacity()
    np.testing.assert_allclose(cap, REX_CAPACITY, rtol=0.01)
    np.testing.assert_allclose(cap, pinv_capacity(allocation(pos, dirs), [1540] * 6, [-1540] * 6), rtol=1e-9)


# ====================================================================================================
# BlueROV2 Heavy


def test_bluerov2_matches_the_paper_converted_to_flu():
    v = load("bluerov2-heavy", buoyancy="stock")
    assert v.mass == BLUE["m"] and v.volume == BLUE["V"] and v.density == BLUE["rho"] and v.gravity == BLUE["g"]
    np.testing.assert_array_equal(v.inertia, np.diag(BLUE["I"]))
    np.testing.assert_array_equal(v.r_g, [0, 0, 0])
    np.testing.assert_array_equal(v.r_b, FRD * BLUE["r_b_frd"])  # CoB 1 cm above the CoG: z = +0.01
    np.testing.assert_array_equal(v.added_mass, np.diag(BLUE["added"]))
    np.testing.assert_array_equal(v.damping_linear, np.diag(BLUE["lin"]))
    np.testing.assert_array_equal(v.damping_quadratic, np.diag(BLUE["quad"]))
    w, b = BLUE["m"] * BLUE["g"], BLUE["rho"] * BLUE["g"] * BLUE["V"]
    assert v.net_buoyancy == pytest.approx(b - w, abs=1e-12) and v.net_buoyancy == pytest.approx(-0.982, abs=1e-6)
    assert load("bluerov2-heavy").net_buoyancy == 0.0


def test_bluerov2_thrusters_match_the_paper_and_ardusub():
    thr = load("bluerov2-heavy").thrusters
    pos_frd, dir_frd = blue_thrusters_frd()
    # the paper's rounded rotation angles misplace the thrusters by under 1 mm; the file mirrors them exactly
    np.testing.assert_allclose(thr.positions, pos_frd * FRD, atol=1.1e-3)
    np.testing.assert_array_equal(thr.positions, mirrored(pos_frd) * FRD)
    # directions: the T200 forward direction, the negative of the paper's
    np.testing.assert_allclose(thr.directions, -dir_frd * FRD, atol=1e-12)
    # ArduSub's vectored-6DOF factors follow each thruster's forward direction: same signs where non-zero
    b = thr.allocation_matrix  # FLU rows Fx Fy Fz Mx My Mz
    ardusub = np.array([b[3], -b[4], -b[5], b[2], b[0], -b[1]]).T  # roll, pitch, yaw, throttle, forward, lateral
    nz = ARDUSUB_V6DOF != 0
    np.testing.assert_array_equal(np.sign(ardusub[nz]), ARDUSUB_V6DOF[nz])
    np.testing.assert_allclose(ardusub[:4, 4:], np.sign(ardusub[:4, 4:]) / np.sqrt(2), atol=1e-12)
    # the paper's simulator's +-30 N by default (tests/test_thrusters.py), T200 at 16 V as a named set:
    # 5.25 kgf forward, 4.07 kgf reverse
    np.testing.assert_array_equal(thr.max_thrust, [30.0] * 8)
    np.testing.assert_array_equal(thr.min_thrust, [-30.0] * 8)
    t200 = load("bluerov2-heavy", thruster_limits="t200-16v").thrusters
    np.testing.assert_allclose(t200.max_thrust, [5.25 * G0] * 8, rtol=1e-12)
    np.testing.assert_allclose(t200.min_thrust, [-4.07 * G0] * 8, rtol=1e-12)
    np.testing.assert_array_equal(t200.directions, thr.directions)
    np.testing.assert_array_equal(thr.time_constant, [0.02] * 8)


def test_bluerov2_capacity_and_default_action_limits():
    paper = load("bluerov2-heavy")
    np.testing.assert_array_equal(paper.action_limits, paper.thrusters.capacity())
    assert paper.action_limits[0] == pytest.approx(4 * 30.0 / np.sqrt(2), rel=1e-9)  # four horizontals at 45 deg
    assert paper.action_limits[2] == pytest.approx(4 * 30.0, rel=1e-9)
    v = load("bluerov2-heavy", thruster_limits="t200-16v")
    pos_frd, dir_frd = blue_thrusters_frd()
    pos = mirrored(pos_frd) * FRD
    expected = pinv_capacity(allocation(pos, -dir_frd * FRD), [5.25 * G0] * 8, [-4.07 * G0] * 8)
    np.testing.assert_allclose(v.thrusters.capacity(), expected, rtol=1e-9)
    np.testing.assert_array_equal(v.action_limits, v.thrusters.capacity())
    # heave: four vertical thrusters, limited by reverse thrust when pushing up
    assert v.action_limits[2] == pytest.approx(4 * 4.07 * G0, rel=1e-9)


def test_bluerov2_buoyancy_variants_scale_the_rexrov2_ones():
    rex_w = REX_MASS * 9.81
    blue_w = BLUE["m"] * BLUE["g"]
    neg = load("bluerov2-heavy", buoyancy="negative")
    assert neg.net_buoyancy / neg.weight * (neg.mass / BLUE["m"]) == pytest.approx(-981.0 / rex_w, rel=1e-9)
    assert neg.mass - BLUE["m"] == pytest.approx(BLUE["m"] * 100 / REX_MASS, rel=1e-12)
    pos = load("bluerov2-heavy", buoyancy="positive")
    assert pos.net_buoyancy == pytest.approx(blue_w * 250.0 / rex_w, rel=1e-9)


def test_recommended_mppi_noise():
    assert load("rexrov2").noise_std is None
    np.testing.assert_array_equal(load("bluerov2-heavy", variant="controller").noise_std, [0.1] * 6)


def test_controller_model_of_the_bluerov2_is_diagonal_and_neutral():
    for b in BUOYANCIES:
        c = load("bluerov2-heavy", variant="controller", buoyancy=b)
        assert c.net_buoyancy == pytest.approx(0.0, abs=1e-12) and c.mass == load("bluerov2-heavy", buoyancy=b).mass
        assert c.mass_is_diagonal and c.damping_is_diagonal


# ====================================================================================================
# collision bodies


@pytest.mark.parametrize("name, overshoot", [("rexrov2", 0.475), ("bluerov2-heavy", 0.100)])
def test_collision_spheres_cover_the_hull(name, overshoot):
    v = load(name)
    assert 1 <= len(v.collision_spheres) <= 8
    half, c = v.hull.size / 2, v.hull.center
    rng = np.random.default_rng(1)
    pts = rng.uniform(-1, 1, (200000, 3))
    face = rng.integers(0, 3, len(pts))
    pts[np.arange(len(pts)), face] = np.sign(pts[np.arange(len(pts)), face])  # project onto a face
    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    inside = rng.uniform(-1, 1, (50000, 3))
    for p in (pts, corners, inside):
        x = c + p * half
        d = np.min([np.linalg.norm(x - s.center, axis=1) - s.radius for s in v.collision_spheres], axis=0)
        assert np.all(d <= 1e-12), f"{np.sum(d > 1e-12)} points of the hull outside every sphere"
    # how far a sphere surface reaches beyond the box (the figure the docs quote)
    u = rng.normal(size=(100000, 3))
    u = np.vstack([u / np.linalg.norm(u, axis=1)[:, None], np.eye(3), -np.eye(3)])
    worst = 0.0
    for s in v.collision_spheres:
        q = s.center + s.radius * u
        worst = max(worst, np.max(np.linalg.norm(q - np.clip(q, c - half, c + half), axis=1)))
    assert worst == pytest.approx(overshoot, abs=1e-3)


# ====================================================================================================
# the third vehicle, modifiers, controller variants


def test_third_vehicle_with_unactuated_roll_and_pitch(third):
    v = load(third)
    assert v.name == "quad-test" and v.source == str(third) and v.buoyancy == "custom"
    assert v.unactuated_axes == ("roll", "pitch")
    assert v.volume == pytest.approx(200.0 / (1025.0 * 9.81), rel=1e-15)
    np.testing.assert_array_equal(v.thrusters.directions[0], [1.0, 0, 0])  # normalised
    assert v.thrusters.rank == 4 and v.thrusters.pure_axes() == ("x", "y", "z", "yaw")
    # capacity by hand: surge = 2 x 8 N (reverse-limited), heave = 8 N, sway: T4 = w with T1/T2 = +-0.75 w
    # cancelling T4's yaw moment -> 8 N, yaw: T1 = -T2 = w / 0.4 -> 0.4 x 8 N m; roll and pitch: none
    expected = [16.0, 8.0, 8.0, 0.0, 0.0, 3.2]
    np.testing.assert_allclose(v.thrusters.capacity(), expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(v.action_limits, expected, rtol=1e-12, atol=1e-12)
    assert v.damping_linear[1, 5] == 0.5
    c = load(third, variant="controller")
    assert c.damping_linear[1, 5] == 0.0 and c.damping_is_diagonal and c.net_buoyancy == v.net_buoyancy


@pytest.mark.parametrize("index", [0, 1, 2])
def test_modifiers_work_on_every_vehicle(third, index):
    src = all_vehicles(third)[index]
    for variant in VARIANTS:
        base = load(src, variant=variant)
        heavy = load(src, variant=variant, payload_kg=3.5)
        light = load(src, variant=variant, extra_buoyancy_n=12.0)
        assert heavy.mass == base.mass + 3.5 and heavy.buoyancy == "custom" and light.buoyancy == "custom"
        assert light.mass == base.mass
        if variant == "controller" and base.source == "builtin:bluerov2-heavy":
            # controller_model.neutral: the prediction model keeps the payload's mass but stays neutral
            assert heavy.net_buoyancy == pytest.approx(0.0, abs=1e-12) and light.net_buoyancy == 0.0
            continue
        assert heavy.volume == base.volume and light.volume > base.volume
        assert heavy.net_buoyancy == pytest.approx(base.net_buoyancy - 3.5 * base.gravity, rel=1e-12, abs=1e-9)
        assert light.net_buoyancy == pytest.approx(base.net_buoyancy + 12.0, rel=1e-12, abs=1e-9)


def test_modifiers_stack_on_a_named_variant():
    v = load("rexrov2", buoyancy="negative", payload_kg=-100.0)
    assert v.mass == REX_MASS and v.net_buoyancy == pytest.approx(0.0, abs=1e-9) and v.buoyancy == "custom"
    v = load("rexrov2", buoyancy="stock", extra_buoyancy_n=-263.5091568)
    assert v.net_buoyancy == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("name", ["rexrov2", "bluerov2-heavy"])
def test_controller_variant_is_diagonal(name):
    c = load(name, variant="controller")
    p = load(name, variant="plant")
    for a, b in ((c.added_mass, p.added_mass), (c.damping_linear, p.damping_linear),
                 (c.damping_quadratic, p.damping_quadratic)):  # fmt: skip
        np.testing.assert_array_equal(a, np.diag(np.diag(b)))
    np.testing.assert_array_equal(c.inertia, np.diag(np.diag(p.inertia)))
    assert c.mass_is_diagonal and c.damping_is_diagonal and c.variant == "controller"


# ====================================================================================================
# allocation


def test_allocation_modes_respect_asymmetric_limits():
    thr = load("bluerov2-heavy").thrusters
    rng = np.random.default_rng(0)
    w = rng.normal(size=(500, 6)) * np.array([300, 300, 300, 60, 60, 60])
    clipped = thr.allocate(w, "clip")
    scaled = thr.allocate(w, "scale")
    assert clipped.shape == scaled.shape == (500, 8)
    for f in (clipped, scaled):
        assert np.all(f <= thr.max_thrust + 1e-9) and np.all(f >= thr.min_thrust - 1e-9)
    raw = w @ thr.allocation_pinv.T
    s = scaled / raw  # one factor per wrench, in (0, 1]
    assert np.allclose(s, s[:, :1]) and np.all(s > 0) and np.all(s <= 1)
    # saturated wrenches: at least one thruster sits at a limit
    at_limit = np.isclose(scaled, thr.max_thrust) | np.isclose(scaled, thr.min_thrust)
    assert np.all(at_limit[s[:, 0] < 1].any(axis=1))
    small = np.array([5.0, -3.0, 2.0, 0.1, 0.0, -0.2])
    np.testing.assert_allclose(thr.allocate(small, "scale"), thr.allocate(small, "clip"), rtol=1e-12)
    np.testing.assert_allclose(thr.allocation_matrix @ thr.allocate(small), small, atol=1e-9)
    with pytest.raises(ValueError, match="clip, scale"):
        thr.allocate(small, "round")


def test_thrusters_and_spheres_built_directly():
    thr = Thrusters(positions=[[0, 0.1, 0], [0, -0.1, 0]], directions=[[1, 0, 0], [1, 0, 0]], max_thrust=5.0,
                    min_thrust=-5.0, time_constant=0.0)  # fmt: skip
    assert thr.count == 2 and thr.max_thrust.shape == (2,)
    assert thr.pure_axes() == ("x", "yaw")
    s = CollisionSphere(center=[0, 0, 0], radius=1)
    h = Hull(size=[1, 1, 1], center=[0, 0, 0])
    assert s.radius == 1.0 and h.size.shape == (3,)
    with pytest.raises(ValueError, match="shape"):
        Thrusters(positions=[[0, 0]], directions=[[1, 0, 0]], max_thrust=1, min_thrust=-1, time_constant=0)


# ====================================================================================================
# bad files: each message names the file and the key


def base_data() -> dict:
    return yaml.safe_load((DATA_DIR / "bluerov2_heavy.yaml").read_text())


def _set(path):
    def edit(d, value):
        *head, last = path
        for k in head:
            d = d[k]
        d[last] = value

    return edit


def _delete(path):
    def edit(d, _):
        *head, last = path
        for k in head:
            d = d[k]
        del d[last]

    return edit


BAD = [
    # (id, edit, value, key, words in the message)
    ("missing key", _delete(["mass"]), None, "mass", "missing"),
    ("missing volume and buoyancy", _delete(["volume"]), None, "volume", "buoyancy (N)"),
    ("both volume and buoyancy", _set(["buoyancy"]), 130.0, "buoyancy", "only one"),
    ("unknown top-level key", _set(["colour"]), "yellow", "colour", "unknown key"),
    ("unknown nested key", _set(["thrusters", 2, "colour"]), "red", "thrusters[2].colour", "unknown key"),
    ("unknown hull key", _set(["hull", "shape"]), "box", "hull.shape", "allowed keys here: size, center"),
    ("unknown controller key", _set(["controller_model", "exact"]), True, "controller_model.exact", "unknown"),
    ("wrong shape inertia", _set(["inertia"]), [1.0, 2.0], "inertia", "3 numbers"),
    ("wrong shape position", _set(["thrusters", 0, "position"]), [0.0, 0.0], "thrusters[0].position", "3 numbers"),
    ("wrong shape added mass", _set(["added_mass"]), [[1.0] * 6] * 5, "added_mass", "6 rows of 6"),
    ("string for a number", _set(["mass"]), "heavy", "mass", "must be a number"),
    ("YAML 1e3 is text", _set(["mass"]), "1e3", "mass", "1.0e3"),
    ("boolean for a number", _set(["thrusters", 1, "max_thrust"]), True, "thrusters[1].max_thrust", "boolean"),
    ("NaN", _set(["added_mass", 2]), float("nan"), "added_mass[2]", "finite"),
    ("inf", _set(["volume"]), float("inf"), "volume", "finite"),
    ("non-positive mass", _set(["mass"]), -1.0, "mass", "> 0"),
    ("zero volume", _set(["volume"]), 0.0, "volume", "> 0"),
    ("zero radius", _set(["collision_spheres", 1, "radius"]), 0.0, "collision_spheres[1].radius", "> 0"),
    ("negative time constant", _set(["thrusters", 4, "time_constant"]), -0.1, "thrusters[4].time_constant", ">= 0"),
    ("inertia not positive definite", _set(["inertia"]), [[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
     "inertia", "positive definite"),
    ("inertia not symmetric", _set(["inertia"]), [[1.0, 0.2, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
     "inertia", "symmetric"),
    ("total mass matrix not positive definite", _set(["added_mass", 2]), -20.0, "added_mass", "total mass matrix"),
    ("negative damping", _set(["linear_damping", 2]), -33.0, "linear_damping", "damping must be >= 0"),
    ("negative quadratic damping", _set(["quadratic_damping"]), [[-1.0 if i == j == 5 else 0.0 for j in range(6)]
                                                                for i in range(6)], "quadratic_damping", "yaw"),
    ("zero-length direction", _set(["thrusters", 3, "direction"]), [0.0, 0.0, 0.0], "thrusters[3].direction",
     "length in [0.5, 2]"),
    ("min above max", _set(["thrusters", 0, "min_thrust"]), 60.0, "thrusters[0].min_thrust", "greater than max"),
    ("too many thrusters", None, "many_thrusters", "thrusters", "1 to 16 thrusters, got 17"),
    ("too many spheres", None, "many_spheres", "collision_spheres", "1 to 16 collision spheres, got 17"),
    ("no spheres", _set(["collision_spheres"]), [], "collision_spheres", "got 0"),
    ("rank deficient", None, "no_verticals", "thrusters", "rank 3 < 6; the thrusters cannot produce a pure wrench "
     "on x, y, z, roll, pitch"),
    ("unactuated axis that is actuated", _set(["unactuated_axes"]), ["roll"], "unactuated_axes", "must be 5"),
    ("unknown axis", _set(["unactuated_axes"]), ["sideways"], "unactuated_axes[0]", "x, y, z, roll, pitch, yaw"),
    ("zero action limit", _set(["action_limits"]), [100.0, 100.0, 0.0, 10.0, 10.0, 10.0], "action_limits[2]",
     "in [1e-06, 1e+09]"),
    ("negative action limit", _set(["action_limits"]), [-1.0, 100.0, 100.0, 10.0, 10.0, 10.0], "action_limits[0]",
     "in [1e-06, 1e+09]"),
    ("unknown default buoyancy", _set(["default_buoyancy"]), "floaty", "default_buoyancy",
     "allowed: neutral, negative, positive, stock"),
    ("variant payload makes mass negative", _set(["buoyancy_variants", "negative", "payload_kg"]), -20.0,
     "buoyancy_variants.negative.payload_kg", "must stay > 0"),
    ("variant payload not finite", _set(["buoyancy_variants", "negative", "payload_kg"]), float("nan"),
     "buoyancy_variants.negative.payload_kg", "finite"),
    ("variant neutral not a boolean", _set(["buoyancy_variants", "neutral", "neutral"]), 1,
     "buoyancy_variants.neutral.neutral", "true or false"),
    ("variant unknown key", _set(["buoyancy_variants", "stock", "ballast"]), 1.0, "buoyancy_variants.stock.ballast",
     "neutral, payload_kg, extra_buoyancy_n"),
    ("thrusters not a list", _set(["thrusters"]), {"a": 1}, "thrusters", "must be a list"),
    ("mppi noise out of range", _set(["mppi", "noise_std"]), 3.0, "mppi.noise_std", "(0, 2]"),
    ("mppi unknown key", _set(["mppi", "lambda"]), 0.1, "mppi.lambda", "unknown"),
]  # fmt: skip


@pytest.mark.parametrize("case", BAD, ids=[c[0] for c in BAD])
def test_bad_file_is_reported_with_file_and_key(tmp_path, case):
    _, edit, value, key, words = case
    data = base_data()
    if edit is not None:
        edit(data, value)
    elif value == "many_thrusters":
        data["thrusters"] = [copy.deepcopy(data["thrusters"][i % 8]) for i in range(17)]
    elif value == "many_spheres":
        data["collision_spheres"] = [copy.deepcopy(data["collision_spheres"][0]) for _ in range(17)]
    elif value == "no_verticals":
        data["thrusters"] = data["thrusters"][:4]
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(VehicleFileError) as info:
        load(path)
    err = info.value
    assert isinstance(err, ValueError)
    assert str(path) in str(err) and err.key == key and f": {key}: " in str(err)
    assert words in str(err), str(err)


@pytest.mark.parametrize(
    "text, words",
    [
        ("mass: [1.0, 2.0\n", "not valid YAML"),
        ("- 1.0\n- 2.0\n", "must be a YAML mapping"),
        ("name: a\nname: b\n", "duplicate key 'name'"),
        (b"\xff\xfe name: x", "cannot read"),
    ],
)
def test_unreadable_files(tmp_path, text, words):
    path = tmp_path / "v.yaml"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(VehicleFileError, match=words) as info:
        load(path)
    assert str(path) in str(info.value)


def test_missing_file_and_unknown_name(tmp_path):
    with pytest.raises(VehicleFileError, match="no such vehicle file") as info:
        load(tmp_path / "nope.yaml")
    assert str(tmp_path / "nope.yaml") in str(info.value)
    with pytest.raises(VehicleFileError, match="not a built-in vehicle"):
        load("bluerov3")
    with pytest.raises(VehicleFileError, match="cannot read"):
        load(tmp_path)  # a directory


@pytest.mark.parametrize(
    "kwargs, key, words",
    [
        ({"buoyancy": "floaty"}, "buoyancy", "allowed: neutral, negative, positive, stock"),
        ({"variant": "model"}, "variant", "plant, controller"),
        ({"payload_kg": float("nan")}, "payload_kg", "finite"),
        ({"extra_buoyancy_n": float("inf")}, "extra_buoyancy_n", "finite"),
        ({"payload_kg": -14.0}, "payload_kg", "must stay > 0"),
        ({"extra_buoyancy_n": -1000.0}, "extra_buoyancy_n", "must stay > 0"),
        ({"payload_kg": True}, "payload_kg", "boolean"),
    ],
)
def test_bad_load_arguments(kwargs, key, words):
    with pytest.raises(VehicleFileError, match=words) as info:
        load("bluerov2-heavy", **kwargs)
    assert info.value.key == key and "bluerov2_heavy.yaml" in str(info.value)


def test_file_without_variants_rejects_a_buoyancy_name(third):
    with pytest.raises(VehicleFileError, match="allowed: heavy"):
        load(third, buoyancy="neutral")
    assert load(third, buoyancy="heavy").mass == 21.0


def test_unactuated_axis_needs_zero_action_limit(tmp_path):
    data = yaml.safe_load(THIRD)
    data["action_limits"] = [10.0, 10.0, 10.0, 1.0, 0.0, 1.0]
    path = tmp_path / "q.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(VehicleFileError, match="0 on the unactuated axis roll") as info:
        load(path)
    assert info.value.key == "action_limits[3]"
    data["action_limits"][3] = 0.0
    path.write_text(yaml.safe_dump(data))
    assert load(path).action_limits[3] == 0.0


def test_merge_keys_are_not_duplicates():
    assert load("bluerov2-heavy").thrusters.max_thrust[7] == 30.0
    assert math.isclose(load("bluerov2-heavy", thruster_limits="t200-16v").thrusters.max_thrust[7], 5.25 * G0)


def test_docs_example_is_the_builtin_bluerov2(tmp_path):
    text = (pathlib.Path(__file__).resolve().parent.parent / "docs" / "vehicles.md").read_text()
    block = text.split("```yaml\n# example: bluerov2-heavy\n", 1)[1].split("```", 1)[0]
    path = tmp_path / "example.yaml"
    path.write_text(block)
    for variant in VARIANTS:
        for b in BUOYANCIES:
            a, c = load(path, variant=variant, buoyancy=b), load("bluerov2-heavy", variant=variant, buoyancy=b)
            for f in ("mass", "volume", "density", "gravity", "net_buoyancy", "name"):
                assert getattr(a, f) == getattr(c, f), f
            for f in ("mass_matrix", "damping_linear", "damping_quadratic", "r_b", "action_limits"):
                np.testing.assert_array_equal(getattr(a, f), getattr(c, f))
            for f in ("positions", "directions", "max_thrust", "min_thrust", "time_constant"):
                np.testing.assert_array_equal(getattr(a.thrusters, f), getattr(c.thrusters, f))
            assert [(tuple(s.center), s.radius) for s in a.collision_spheres] == [
                (tuple(s.center), s.radius) for s in c.collision_spheres
            ]


def test_unactuated_axes_must_be_the_missing_ones(tmp_path):
    data = yaml.safe_load(THIRD)
    data["unactuated_axes"] = ["roll", "yaw"]  # rank 4 as required, but pitch is the missing one, not yaw
    path = tmp_path / "q.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(VehicleFileError, match="does not match the thrusters; .* pure wrench on roll, pitch") as info:
        load(path)
    assert info.value.key == "unactuated_axes"
