"""ROS parameters of the nodes: one table per node, read once at start-up and validated.

Every problem raises :class:`ParameterError` naming the parameter, before any Warp buffer is allocated.
Parameter names not in the table (a typo in a YAML file or a ``-p`` argument) are refused too.
"""

from __future__ import annotations

import dataclasses
import math
import types
from collections.abc import Callable

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node

# Parameters rclpy itself may declare on every node.
BUILTIN = frozenset({"use_sim_time", "start_type_description_service"})
BUILTIN_PREFIXES = ("qos_overrides.",)


class ParameterError(ValueError):
    """A parameter is missing, of the wrong type, or out of range."""

    def __init__(self, name: str | None, message: str):
        self.name = name
        super().__init__(f"parameter '{name}' {message}" if name else message)


@dataclasses.dataclass(frozen=True)
class Param:
    """One parameter: name, default (None = "not set": the preset's or the scenario's value), kind,
    description, and an optional extra check ``check(value) -> message or None``."""

    name: str
    default: object
    kind: str  # str, int, float, bool, floats
    description: str
    check: Callable[[object], str | None] | None = None
    lengths: tuple[int, ...] = ()  # for kind "floats": the allowed lengths (empty list always allowed)


def _coerce(p: Param, value):
    """``value`` converted to the parameter's kind; ParameterError otherwise."""
    if value is None:
        return None
    k = p.kind
    if k == "str":
        if not isinstance(value, str):
            raise ParameterError(p.name, f"must be a string, got {value!r}")
        return value
    if k == "bool":
        if not isinstance(value, bool):
            raise ParameterError(p.name, f"must be true or false, got {value!r}")
        return value
    if k == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(p.name, f"must be an integer, got {value!r}")
        return int(value)
    if k == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ParameterError(p.name, f"must be a finite number, got {value!r}")
        return float(value)
    if k == "floats":
        if isinstance(value, (str, bytes, bool)) or not hasattr(value, "__len__"):
            raise ParameterError(p.name, f"must be a list of numbers, got {value!r}")
        items = list(value)
        if any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) for v in items):
            raise ParameterError(p.name, f"must be a list of finite numbers, got {items!r}")
        if items and p.lengths and len(items) not in p.lengths:
            sizes = " or ".join(str(n) for n in p.lengths)
            raise ParameterError(p.name, f"must hold {sizes} numbers (or be empty), got {len(items)}")
        return tuple(float(v) for v in items)
    raise AssertionError(k)


def read(node, table: tuple[Param, ...], *, strict: bool = True) -> types.SimpleNamespace:
    """Declare the parameters of ``table`` on ``node`` (created with
    ``automatically_declare_parameters_from_overrides=True``), check them and, when ``strict``, refuse
    names that are not in the table.

    Returns a namespace of the values (None where not set and the default is None).
    """
    known = {p.name for p in table}
    for name in sorted(n for n in node.list_parameters([], 0).names if n not in known):
        if strict and name not in BUILTIN and not name.startswith(BUILTIN_PREFIXES):
            raise ParameterError(name, f"is not a parameter of {node.get_name()} (known: {', '.join(sorted(known))})")
    values = {}
    for p in table:
        if not node.has_parameter(p.name):
            node.declare_parameter(
                p.name, p.default, ParameterDescriptor(description=p.description, dynamic_typing=True)
            )
        v = _coerce(p, node.get_parameter(p.name).value)
        if v is not None and p.check is not None:
            msg = p.check(v)
            if msg:
                raise ParameterError(p.name, msg)
        values[p.name] = v
    node.add_on_set_parameters_callback(lambda params: _refuse_changes(params, known))
    return types.SimpleNamespace(**values)


def _refuse_changes(params, known) -> SetParametersResult:
    for prm in params:
        if prm.name in known:
            return SetParametersResult(successful=False, reason=f"{prm.name} is read at start-up: restart the node")
    return SetParametersResult(successful=True)


# -- checks ------------------------------------------------------------------------------------------


def at_least(low, *, strict: bool = False):
    def check(v):
        bad = v <= low if strict else v < low
        return f"must be {'>' if strict else '>='} {low}, got {v!r}" if bad else None

    return check


def within(low, high, *, strict: bool = False):
    def check(v):
        ok = (low < v if strict else low <= v) and v <= high
        return None if ok else f"must lie in {'(' if strict else '['}{low:g}, {high:g}], got {v!r}"

    return check


def one_of(*allowed):
    def check(v):
        return None if v in allowed else f"must be one of {', '.join(allowed)}; got {v!r}"

    return check


def device(v):
    if v == "cpu" or v == "cuda" or (v.startswith("cuda:") and v[5:].isdigit()):
        return None
    return f"must be 'cpu', 'cuda' or 'cuda:N', got {v!r}"


def topic(v):
    """A valid ROS 2 topic name (relative names resolve in the node's namespace), or '' (off)."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.validate_topic_name import validate_topic_name

    if v == "":
        return None
    try:
        validate_topic_name(v)
    except InvalidTopicNameException as exc:
        return f"is not a valid topic name: {str(exc).splitlines()[0]}"
    return None


def topic_or_off(v):
    return None if v == "" else topic(v)


def thruster_prefix(v):
    """<prefix><i>/input must be a valid topic name (ROS 2 tokens cannot start with a digit)."""
    return None if v == "" else (topic(f"{v}0/input") and f"gives invalid topic names such as {v}0/input")


def frame(v):
    return None if v and not any(c.isspace() for c in v) else f"must be a non-empty frame id without spaces, got {v!r}"


def unit_interval(v):
    return None if all(0.0 <= h <= 1.0 for h in v) else f"values must lie in [0, 1], got {list(v)}"


# -- tables ------------------------------------------------------------------------------------------

CONVENTIONS = ("enu_flu", "ned_frd")
TWIST_FRAMES = ("child", "world")

CONTROLLER = (
    Param("vehicle", "rexrov2", "str", "prediction model: a vehicle name or parameter file (controller variant)"),
    Param("preset", "default", "str", "MPPIConfig preset the other MPPI parameters change"),
    Param("config_file", "", "str", "MPPI configuration file (YAML/JSON of MPPIConfig fields, e.g. warp-mppi "
          "tune's best.yaml): its fields change the preset's; samples, horizon, rate, seed and collision_margin "
          "given here win over it ('' = none)"),
    Param("samples", None, "int", "K, sampled trajectories per command (default: the preset's)", at_least(1)),
    Param("horizon", None, "int", "T, prediction steps (default: the preset's)", at_least(1)),
    Param("rate", None, "float", "control rate (Hz) in [0.1, 1000]; the prediction step is 1/rate (default: "
          "1/preset dt)", within(0.1, 1000.0)),
    Param("seed", None, "int", "RNG seed (default: the preset's)", at_least(0)),
    Param("collision_margin", None, "float", "clearance (m) the plan keeps from obstacles (default: the preset's)",
          at_least(0.0)),
    Param("device", "cpu", "str", "Warp device: cpu, cuda or cuda:N", device),
    Param("action_space", "wrench", "str", "what MPPI samples: wrench or thrusters (one command per thruster, "
          "published on the per-thruster topics)", one_of("wrench", "thrusters")),
    Param("estimate_thruster_health", None, "bool", "estimate each thruster's health online (in the status; "
          "planned with in the thruster space, stops adapt_damping's correction on a loss in the wrench space; "
          "default: the preset's)"),
    Param("goal", (), "floats", "initial goal [x, y, z] or [x, y, z, qx, qy, qz, qw] in world_frame; [] = none",
          lengths=(3, 7)),
    Param("obstacles_file", "", "str", "JSON/YAML file of cylinders, spheres and meshes (world frame, ENU); "
          "'' = none"),
    Param("seafloor_file", "", "str", "seafloor heightmap (.npy, .npz, .xyz, .tif; world ENU, heights up "
          "positive); '' = none"),
    Param("seafloor_origin", (), "floats", "world [x, y] (m) of the heightmap's element [0, 0] (.npy, .npz), or "
          "the shift of an .xyz or GeoTIFF's coordinates; [] = the file's", lengths=(2,)),
    Param("seafloor_cell", None, "float", "heightmap spacing (m) of a .npy/.npz, or the grid of scattered .xyz "
          "points (default: the file's)", at_least(0.0, strict=True)),
    Param("altitude", None, "float", "hold the hull's bottom this height (m) above the seafloor instead of the "
          "goal's or path's depth (default: off)", at_least(0.0, strict=True)),
    Param("world_frame", "world", "str", "frame_id the odometry pose, the goal and the obstacles must be in", frame),
    Param("base_frame", "rexrov/base_link", "str", "frame_id of the published wrench", frame),
    Param("frame_convention", "enu_flu", "str", "enu_flu (REP-103) or ned_frd (world NED, body FRD) for the "
          "odometry, goal, obstacles, plan and wrench", one_of(*CONVENTIONS)),
    Param("twist_frame", "child", "str", "frame of the odometry twist: child (body, as nav_msgs/Odometry "
          "specifies) or world (UUV Simulator's pose_gt)", one_of(*TWIST_FRAMES)),
    Param("odometry_timeout", 0.5, "float", "seconds without valid odometry before the zero wrench, in "
          "(0, 3600]", within(0.0, 3600.0, strict=True)),
    Param("odometry_topic", "/rexrov/pose_gt", "str", "nav_msgs/Odometry in", topic),
    Param("goal_topic", "/rexrov/goal", "str", "geometry_msgs/PoseStamped in", topic),
    Param("path_topic", "/rexrov/path", "str", "nav_msgs/Path in: a path to follow at path_speed ('' = off)", topic),
    Param("path_speed", 0.5, "float", "speed (m/s) along a path from path_topic, heading along the path",
          at_least(0.0, strict=True)),
    Param("obstacles_topic", "/rexrov/obstacles", "str", "visualization_msgs/MarkerArray in ('' = off)", topic),
    Param("wrench_topic", "/rexrov/thruster_manager/input_stamped", "str", "geometry_msgs/WrenchStamped out", topic),
    Param("thruster_topic_prefix", "/rexrov/thrusters/id_", "str",
          "std_msgs/Float64 out on <prefix><i>/input per thruster, N ('' = off)", thruster_prefix),
    Param("thruster_health_topic", "/rexrov/thrusters/health", "str", "std_msgs/Float64MultiArray in: one "
          "health in [0, 1] per thruster, in the vehicle file's order, that MPPI plans with in the thruster "
          "space (in the wrench space a lost one stops adapt_damping's correction; '' = off)", topic_or_off),
    Param("plan_topic", "/rexrov/mppi/plan", "str", "nav_msgs/Path out ('' = off)", topic),
    Param("status_topic", "/rexrov/mppi/status", "str", "std_msgs/Float64MultiArray out ('' = off)", topic),
)  # fmt: skip

SIM = (
    Param("vehicle", "rexrov2", "str", "plant vehicle: a name or parameter file"),
    Param("scenario", "forward", "str", "scenario name or JSON file: start, buoyancy, current, thruster health, "
          "obstacles, physics step ('' = none)"),
    Param("buoyancy", None, "str", "buoyancy variant (default: the scenario's, else neutral)"),
    Param("payload_kg", 0.0, "float", "extra mass at the CoG (kg)", at_least(0.0)),
    Param("extra_buoyancy_n", 0.0, "float", "extra buoyancy (N)"),
    Param("start", (), "floats", "initial [x, y, z], [x, y, z, qx, qy, qz, qw] or 13-vector (default: the "
          "scenario's, else (0, 0, -50))", lengths=(3, 7, 13)),
    Param("current", (), "floats", "world current [vx, vy, vz] m/s (default: the scenario's)", lengths=(3,)),
    Param("thruster_health", (), "floats", "per-thruster health, 6 values in [0, 1] (default: the scenario's)",
          unit_interval, lengths=(6,)),
    Param("physics_dt", None, "float", "plant sub-step (s) (default: the scenario's, else 0.01)",
          at_least(0.0, strict=True)),
    Param("integrator", "rk4", "str", "plant integrator", one_of("euler", "rk2", "rk4")),
    Param("thrusters", True, "bool", "model thruster allocation, saturation and lag"),
    Param("odometry_rate", 100.0, "float", "odometry and /clock rate (Hz, simulated time), in [50, 10000]",
          within(50.0, 10000.0)),
    Param("rate_factor", 1.0, "float", "simulated seconds per wall second, in [0, 1000]; 0 = as fast as possible",
          within(0.0, 1000.0)),
    Param("lockstep_period", 0.0, "float", "> 0: every this many simulated seconds, wait for a command stamped "
          "at or after that time (deterministic closed loop); 0 = off", at_least(0.0)),
    Param("lockstep_timeout", 10.0, "float", "wall seconds a lockstep wait lasts at most",
          at_least(0.0, strict=True)),
    Param("input", "wrench", "str", "command input: wrench or thrusters", one_of("wrench", "thrusters")),
    Param("command_timeout", 1.0, "float", "simulated seconds a command is held before the plant gets zero",
          at_least(0.0, strict=True)),
    Param("world_frame", "world", "str", "frame_id of the published odometry", frame),
    Param("base_frame", "rexrov/base_link", "str", "child_frame_id of the published odometry", frame),
    Param("odometry_topic", "/rexrov/pose_gt", "str", "nav_msgs/Odometry out", topic),
    Param("wrench_topic", "/rexrov/thruster_manager/input_stamped", "str", "geometry_msgs/WrenchStamped in",
          topic),
    Param("thruster_topic_prefix", "/rexrov/thrusters/id_", "str", "std_msgs/Float64 in on <prefix><i>/input "
          "(input: thrusters)", thruster_prefix),
    Param("obstacles_topic", "/rexrov/obstacles", "str", "visualization_msgs/MarkerArray out, the scenario's "
          "obstacles at 1 Hz ('' = off)", topic),
    Param("publish_clock", True, "bool", "publish rosgraph_msgs/Clock on /clock"),
)  # fmt: skip


def table_markdown(table: tuple[Param, ...]) -> str:
    """The table as Markdown (for docs/ros2.md)."""
    rows = ["| parameter | default | description |", "|---|---|---|"]
    for p in table:
        d = "(preset/scenario)" if p.default is None else repr(list(p.default) if p.kind == "floats" else p.default)
        rows.append(f"| `{p.name}` | `{d}` | {p.description} |")
    return "\n".join(rows)


class ParameterNode(Node):
    """A node whose parameters (declared from the overrides) are read and acted on by ``_setup`` at
    construction; a failing set-up destroys the node again before the error propagates."""

    def __init__(self, node_name: str, *, strict_parameters: bool = True, **node_kwargs):
        self._strict = strict_parameters
        node_kwargs.setdefault("automatically_declare_parameters_from_overrides", True)
        super().__init__(node_name, **node_kwargs)
        try:
            self._setup()
        except Exception:
            self.destroy_node()
            raise

    def _setup(self) -> None:
        raise NotImplementedError
