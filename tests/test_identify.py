"""Identification from logs: fly the excitation manoeuvre on a plant with known scaled damping, added
mass and buoyancy, log it as the project's result CSV, fit with ``warp-mppi identify`` and compare."""

import numpy as np
import pytest
import yaml
from warp_mppi import identify, load
from warp_mppi.cli import main
from warp_mppi.experiments.runner import make_controller, run
from warp_mppi.experiments.scenario import load_scenario

DAMPING = (1.3, 0.8, 1.2, 0.9, 1.1, 1.25)
ADDED = (1.2, 0.9, 1.1, 1.3, 0.8, 1.15)


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """The manoeuvre written by the CLI, flown by MPPI on the BlueROV2 Heavy's plant (stock buoyancy:
    about 1 N heavy) with scaled damping and added mass; the log as a result CSV."""
    d = tmp_path_factory.mktemp("identify")
    assert main(["identify", "--vehicle", "bluerov2-heavy", "--manoeuvre", str(d / "manoeuvre.yaml")]) == 0
    data = yaml.safe_load((d / "manoeuvre.yaml").read_text())
    data.update(plant_damping_scale=list(DAMPING), plant_added_mass_scale=list(ADDED), buoyancy="stock")
    (d / "plant.yaml").write_text(yaml.safe_dump(data))
    sc = load_scenario(d / "plant.yaml")
    result = run(sc, make_controller("mppi", sc))
    assert result.goal_index[-1] == len(sc.waypoints) - 1  # the whole manoeuvre was flown
    result.save(d, stem="log")
    return d, sc.plant_vehicle()


def _truth(v):
    out = {}
    for i, a in enumerate(("x", "y", "z", "roll", "pitch", "yaw")):
        out[f"linear_damping.{a}"] = v.damping_linear[i, i]
        out[f"quadratic_damping.{a}"] = v.damping_quadratic[i, i]
        out[f"added_mass.{a}"] = v.added_mass[i, i]
    out["buoyancy"] = v.buoyancy_force
    for i, a in enumerate("xyz"):
        out[f"center_of_buoyancy.{a}"] = v.r_b[i]
    return out


def _kind(name):
    """Parameters of one kind share a unit: translational and rotational axes apart."""
    quantity, _, axis = name.partition(".")
    return (quantity, axis in ("roll", "pitch", "yaw"))


def test_identify_recovers_every_parameter(flown, capsys):
    d, plant = flown
    code = main(["identify", str(d / "log.csv"), "--vehicle", "bluerov2-heavy", "--output", str(d / "fitted.yaml"),
                 "--physics-dt", "0.01"])  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    assert "std error" in printed and "residual RMS" in printed
    fitted = _truth(load(d / "fitted.yaml"))  # the written file loads, with the fitted values
    truth = _truth(plant)
    for name, want in truth.items():
        biggest = max(abs(v) for k, v in truth.items() if _kind(k) == _kind(name))
        err = abs(fitted[name] - want)
        assert err <= 0.05 * abs(want) or (abs(want) < 0.02 * biggest and err <= 0.02 * biggest), (name, fitted[name], want)
    # the stock buoyancy differs from the file's neutral default by the 1 N the fit must see
    assert abs(fitted["buoyancy"] - plant.buoyancy_force) < 0.2 * abs(plant.net_buoyancy)


def test_identify_errors(flown, tmp_path):
    d, _ = flown
    assert main(["identify", str(d / "log.csv"), "--vehicle", "bluerov2-heavy", "--output", str(d / "fitted2.yaml")]) == 0
    assert main(["identify", str(d / "log.csv"), "--vehicle", "bluerov2-heavy", "--output", str(d / "fitted2.yaml")]) == 2
    assert main(["identify", "--vehicle", "bluerov2-heavy"]) == 2  # nothing to do
    bad = tmp_path / "short.csv"
    bad.write_text("time,x0\n0,0\n")
    with pytest.raises(ValueError, match="missing column 'x1'"):
        identify.read_csv(bad, load("bluerov2-heavy"))
    assert main(["identify", str(bad), "--vehicle", "bluerov2-heavy"]) == 2
    assert main(["identify", str(d / "log.csv"), "--vehicle", "no-such-rov"]) == 2


# the message definitions a ROS 2 bag records (ros2 interface show, dependencies appended)
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_TIME = "int32 sec\nuint32 nanosec\n"
_SEP = "=" * 80 + "\n"
ODOMETRY_DEF = (
    "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n"
    "geometry_msgs/TwistWithCovariance twist\n"
    + _SEP + "MSG: std_msgs/Header\n" + _HEADER
    + _SEP + "MSG: builtin_interfaces/Time\n" + _TIME
    + _SEP + "MSG: geometry_msgs/PoseWithCovariance\ngeometry_msgs/Pose pose\nfloat64[36] covariance\n"
    + _SEP + "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"
    + _SEP + "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
    + _SEP + "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
    + _SEP + "MSG: geometry_msgs/TwistWithCovariance\ngeometry_msgs/Twist twist\nfloat64[36] covariance\n"
    + _SEP + "MSG: geometry_msgs/Twist\ngeometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n"
    + _SEP + "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
)
WRENCH_DEF = (
    "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n"
    + _SEP + "MSG: std_msgs/Header\n" + _HEADER
    + _SEP + "MSG: builtin_interfaces/Time\n" + _TIME
    + _SEP + "MSG: geometry_msgs/Wrench\ngeometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n"
    + _SEP + "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
)


def _stamp(t):
    sec = int(np.floor(t))
    return {"stamp": {"sec": sec, "nanosec": int(round((t - sec) * 1e9))}, "frame_id": "world"}


def test_identify_from_mcap(flown, capsys):
    """The same log as an MCAP bag (Odometry, and WrenchStamped with the mean wrench of each interval):
    read back to the same arrays, and fitted as well as from the CSV."""
    writer_mod = pytest.importorskip("mcap_ros2.writer")
    from mcap.writer import CompressionType

    d, plant = flown
    vehicle = load("bluerov2-heavy")
    log = identify.read_csv(d / "log.csv", vehicle, thrust_substep=0.01)
    path = d / "log.mcap"
    with open(path, "wb") as f:
        w = writer_mod.Writer(f, compression=CompressionType.NONE)
        odo = w.register_msgdef("nav_msgs/msg/Odometry", ODOMETRY_DEF)
        wre = w.register_msgdef("geometry_msgs/msg/WrenchStamped", WRENCH_DEF)
        for k, (t, x) in enumerate(zip(log.time, log.states)):
            ns = int(round(t * 1e9))
            if k < len(log.wrenches):
                u = log.wrenches[k]
                w.write_message("/rov/wrench", wre, {"header": _stamp(t), "wrench": {
                    "force": dict(zip("xyz", u[:3])), "torque": dict(zip("xyz", u[3:]))}}, log_time=ns)  # fmt: skip
            w.write_message("/rov/odom", odo, {
                "header": _stamp(t), "child_frame_id": "base_link",
                "pose": {"pose": {"position": dict(zip("xyz", x[:3])), "orientation": dict(zip("xyzw", x[3:7]))},
                         "covariance": [0.0] * 36},
                "twist": {"twist": {"linear": dict(zip("xyz", x[7:10])), "angular": dict(zip("xyz", x[10:13]))},
                          "covariance": [0.0] * 36}}, log_time=ns)  # fmt: skip
        w.finish()
    back = identify.read_mcap(path)
    np.testing.assert_allclose(back.time, log.time, atol=1e-9)
    np.testing.assert_allclose(back.states, log.states, rtol=0, atol=1e-12)
    np.testing.assert_allclose(back.wrenches, log.wrenches, rtol=0, atol=1e-12)
    assert main(["identify", str(path), "--vehicle", "bluerov2-heavy"]) == 0
    assert "residual RMS" in capsys.readouterr().out
    fit = identify.fit(vehicle, back)
    np.testing.assert_allclose(fit.damping_quadratic, np.diag(plant.damping_quadratic), rtol=0.05)
    with pytest.raises(ValueError, match="no geometry_msgs/msg/WrenchStamped"):
        identify.read_mcap(path, wrench_topic="/elsewhere")
