"""The ROS 2 controller node with a seafloor, an altitude and mesh structures from files named in its
parameters (docs/ros2.md); bad files and combinations refused with the parameter's name."""

from __future__ import annotations

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from test_ros import add, context, params, spin_until  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from warp_mppi.obstacles import Sphere  # noqa: E402
from warp_mppi.ros import messages as msgs  # noqa: E402
from warp_mppi.ros.controller_node import ControllerNode  # noqa: E402
from warp_mppi.ros.params import ParameterError  # noqa: E402
from warp_mppi.structures import MeshObstacle, box_mesh  # noqa: E402

__all__ = ["context"]  # the fixture, imported from test_ros


def _files(tmp_path):
    np.save(tmp_path / "bed.npy", np.full((20, 20), -56.0))
    trimesh = pytest.importorskip("trimesh")
    v, f = box_mesh((0.0, -3.0, -3.0), (1.5, 3.0, 3.0))
    trimesh.Trimesh(v, f).export(tmp_path / "wall.stl")
    (tmp_path / "world.yaml").write_text("obstacles:\n  - {type: mesh, file: wall.stl, position: [8, 0, -50]}\n")


def test_controller_node_takes_the_seafloor_altitude_and_meshes_from_files(context, tmp_path):
    _files(tmp_path)
    node = add(context, ControllerNode("ctl_terrain", context=context, parameter_overrides=params(
        samples=200, horizon=10, goal=[4.0, 0.0, -50.0], obstacles_file=str(tmp_path / "world.yaml"),
        seafloor_file=str(tmp_path / "bed.npy"), seafloor_origin=[-10.0, -10.0], seafloor_cell=2.0, altitude=3.0,
        obstacles_topic="/terrain_test/obstacles")))  # fmt: skip
    ctl = node.controller
    assert ctl.seafloor.height(0.0, 0.0) == pytest.approx(-56.0) and ctl.altitude == 3.0
    (mesh,) = ctl.obstacles
    assert isinstance(mesh, MeshObstacle)
    # a list from the topic replaces the analytic shapes; the file's structures stay
    pub = node.create_publisher(MarkerArray, "/terrain_test/obstacles", 10)
    pub.publish(msgs.obstacles_to_markers([Sphere([2.0, 4.0, -50.0], 0.5)], "world", msgs.time_msg(0)))
    spin_until(context, lambda: len(node.controller.obstacles) == 2, "the obstacle list")
    assert node.controller.obstacles[0] is mesh and isinstance(node.controller.obstacles[1], Sphere)


@pytest.mark.parametrize("change, name, words", [
    ({"seafloor_file": "missing.npy"}, "seafloor_file", "missing.npy cannot be read"),
    ({"seafloor_file": "bed.npy"}, "seafloor_file", "origin and cell must be given"),
    ({"altitude": 2.0}, "altitude", "needs a seafloor_file"),
    ({"seafloor_cell": -1.0}, "seafloor_cell", "must be > 0"),
    ({"obstacles_file": "bad.yaml"}, "obstacles_file", "mesh file .*nothing.stl cannot be read"),
])  # fmt: skip
def test_bad_terrain_parameters_name_the_parameter(context, tmp_path, change, name, words):
    _files(tmp_path)
    (tmp_path / "bad.yaml").write_text("- {type: mesh, file: nothing.stl, position: [8, 0, -50]}\n")
    values = {k: str(tmp_path / v) if k.endswith("_file") else v for k, v in change.items()}
    with pytest.raises(ParameterError, match=f"parameter '{name}' .*{words}"):
        ControllerNode(context=context, parameter_overrides=params(samples=50, horizon=5, **values))
