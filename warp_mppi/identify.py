"""Identification of a vehicle's hydrodynamics from a log, by least squares on the model's own structure.

The model (Fossen 2011, as in :mod:`warp_mppi.kernels.dynamics`, no current)::

    (M_RB + M_A) nu_dot + C_RB(nu) nu + C_A(nu) nu + D(nu) nu - g_rest(q) = tau

is linear in the parameters this module fits, with the rigid body (mass, inertia, CoG) taken from
the vehicle file:

* ``d_lin`` (6) and ``d_quad`` (6): the diagonals of the damping, ``D(nu) nu = d_lin * nu + d_quad * |nu| nu``;
* ``a`` (6): the diagonal of the added mass, in ``M_A nu_dot`` and in ``C_A(nu) nu = [w x (a_v * v);
  v x (a_v * v) + w x (a_w * w)]``;
* ``B`` (N): the buoyancy, and ``s = B r_b`` (N m): its moment arm, in ``g_rest = [(B - W) u;
  (s - W r_g) x u]`` with ``u = R(q)^T e_z`` (up in the body frame); ``r_b = s / B``.

Each logged interval [t_k, t_k+1] gives six equations at its midpoint: ``nu_dot = (nu_k+1 - nu_k) /
dt``, ``nu = (nu_k + nu_k+1) / 2``, the attitude the normalised mean of the two quaternions, and
``tau`` the mean wrench over the interval. With thruster forces in the log, ``tau = B f_mean`` where
``f_mean`` is the mean of each thruster's first-order response over the interval (its logged
forces at the interval's start and end, its time constant from the vehicle file; exact for the
simulator's thrusters); without them, the commanded wrench. Logs: a CSV (:func:`read_csv`, the
project's result CSVs among them) or a ROS 2 MCAP bag with Odometry and WrenchStamped topics
(:func:`read_mcap`, optional extra ``mcap``). The fit is weighted least squares (each
axis's rows by the inverse of its residual RMS from an unweighted first pass); the confidence of
each parameter is its standard error from the weighted normal equations. A parameter that the log
does not excite has a large standard error: fly :func:`excitation_scenario`.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import pathlib

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from . import files, vehicles
from .state import make_state
from .vehicles import AXES, Vehicle

PARAMETERS = tuple([f"linear_damping.{a}" for a in AXES] + [f"quadratic_damping.{a}" for a in AXES]
                   + [f"added_mass.{a}" for a in AXES] + ["buoyancy", "buoyancy_moment.x", "buoyancy_moment.y",
                                                          "buoyancy_moment.z"])  # fmt: skip
MIN_ROWS = 30  # intervals a log needs at least (22 parameters)


@dataclasses.dataclass(frozen=True)
class Log:
    """A flight log: ``time`` (N,) s, ``states`` (N, 13), ``wrenches`` (N-1, 6) the mean body wrench of each
    interval (N, N m)."""

    time: np.ndarray
    states: np.ndarray
    wrenches: np.ndarray


@dataclasses.dataclass(frozen=True)
class Fit:
    """The result of :func:`fit`.

    Attributes:
        damping_linear, damping_quadratic, added_mass: (6,) fitted diagonals.
        buoyancy: B (N); center_of_buoyancy: r_b (3,) m, body FLU.
        std: {parameter name: standard error}, names of :data:`PARAMETERS` plus ``center_of_buoyancy.x/y/z``.
        residual_rms: (6,) RMS of the equation residual per axis (N, N m).
        rows: intervals used.
    """

    damping_linear: np.ndarray
    damping_quadratic: np.ndarray
    added_mass: np.ndarray
    buoyancy: float
    center_of_buoyancy: np.ndarray
    std: dict
    residual_rms: np.ndarray
    rows: int

    def values(self) -> dict:
        """{parameter name: fitted value} (names as in :attr:`std`)."""
        out = {}
        for i, a in enumerate(AXES):
            out[f"linear_damping.{a}"] = float(self.damping_linear[i])
            out[f"quadratic_damping.{a}"] = float(self.damping_quadratic[i])
            out[f"added_mass.{a}"] = float(self.added_mass[i])
        out["buoyancy"] = float(self.buoyancy)
        for i, a in enumerate("xyz"):
            out[f"center_of_buoyancy.{a}"] = float(self.center_of_buoyancy[i])
        return out

    def table(self, vehicle: Vehicle | None = None) -> str:
        """The fit as text: each parameter, its standard error and (with ``vehicle``) the file's value."""
        base = _file_values(vehicle) if vehicle is not None else {}
        lines = [f"{'parameter':28s} {'fitted':>12s} {'std error':>10s}" + (f" {'file':>12s}" if base else "")]
        for name, v in self.values().items():
            line = f"{name:28s} {v:12.5g} {self.std.get(name, float('nan')):10.3g}"
            lines.append(line + (f" {base[name]:12.5g}" if base else ""))
        lines.append(f"intervals: {self.rows}; residual RMS per axis (N, N m): "
                     + ", ".join(f"{a} {r:.3g}" for a, r in zip(AXES, self.residual_rms)))  # fmt: skip
        return "\n".join(lines)


def _file_values(v: Vehicle) -> dict:
    out = {}
    for i, a in enumerate(AXES):
        out[f"linear_damping.{a}"] = float(v.damping_linear[i, i])
        out[f"quadratic_damping.{a}"] = float(v.damping_quadratic[i, i])
        out[f"added_mass.{a}"] = float(v.added_mass[i, i])
    out["buoyancy"] = float(v.buoyancy_force)
    for i, a in enumerate("xyz"):
        out[f"center_of_buoyancy.{a}"] = float(v.r_b[i])
    return out


# -- logs ------------------------------------------------------------------------------------------


def _quat_rotate_inv(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R(q)^T v for rows of unit quaternions q (n, 4) xyzw."""
    x, y, z, w = q.T
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])  # fmt: skip
    return np.einsum("jin,nj->ni", r, np.broadcast_to(v, (len(q), 3)))


def mean_thrusts(start: np.ndarray, end: np.ndarray, dt: np.ndarray, time_constants: np.ndarray,
                 substep: float | None = None) -> np.ndarray:  # fmt: skip
    """(n, m) mean force of m first-order thrusters over intervals of ``dt`` (n,) from the forces at
    their ``start`` and ``end`` (n, m): with a = exp(-dt / tau) the target is (end - a start) / (1 - a)
    and the mean target + (start - target) tau / dt (1 - a) (a continuous lag); ``end`` where tau = 0.
    With ``substep`` h (s), the lag of warp_mppi's simulator instead: the force steps to
    target + (start - target) b^j after sub-step j of h (b = exp(-h / tau)) and is held over it, so
    the mean is target + (start - target) b (1 - a) / ((1 - b) dt / h)."""
    tau = np.broadcast_to(np.asarray(time_constants, float), start.shape[1:])
    out = end.copy()
    lag = tau > 0.0
    if np.any(lag):
        a = np.exp(-dt[:, None] / tau[lag])
        target = (end[:, lag] - a * start[:, lag]) / (1.0 - a)
        if substep is None:
            share = tau[lag] / dt[:, None] * (1.0 - a)
        else:
            b = np.exp(-substep / tau[lag])
            share = b * (1.0 - a) / ((1.0 - b) * dt[:, None] / substep)
        out[:, lag] = target + (start[:, lag] - target) * share
    return out


def read_csv(path, vehicle: Vehicle, *, thrust_substep: float | None = None) -> Log:
    """A :class:`Log` from a CSV with a header row: ``time``, the state ``x0`` ... ``x12`` (position world
    ENU m, quaternion xyzw body->world, body twist), and either thruster forces ``f0`` ... ``f{n-1}`` (N,
    at the end of each row's interval, as the project's result CSVs) or the applied body wrench
    ``u0`` ... ``u5`` (N, N m, held over each row's interval). The project's own result CSVs
    (``Result.save``) qualify: they hold both, and the thruster forces are used. ``thrust_substep``:
    the simulator's ``physics_dt`` for a log of warp_mppi's simulator (see :func:`mean_thrusts`);
    None (real thrusters) for a continuous lag."""
    p = pathlib.Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"log {p} cannot be read: {exc}") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        raise ValueError(f"log {p} is empty")
    header = rows[0]
    col = {name: i for i, name in enumerate(header)}
    need = ["time"] + [f"x{i}" for i in range(13)]
    missing = [n for n in need if n not in col]
    if missing:
        raise ValueError(f"log {p}: missing column {missing[0]!r} (needs time, x0 ... x12 and f0 ... or u0 ... u5)")
    n_thr = vehicle.thrusters.count if vehicle.thrusters is not None else 0
    thrust_cols = [f"f{i}" for i in range(n_thr)]
    use_thrusts = n_thr > 0 and all(c in col for c in thrust_cols)
    wrench_cols = [f"u{i}" for i in range(6)]
    if not use_thrusts and not all(c in col for c in wrench_cols):
        raise ValueError(f"log {p}: needs thruster forces f0 ... f{n_thr - 1} ({vehicle.name} has {n_thr}) or the "
                         "wrench u0 ... u5")  # fmt: skip
    cols = need + (thrust_cols if use_thrusts else wrench_cols)
    try:
        data = np.array([[float(r[col[c]]) for c in cols] for r in rows[1:] if r], dtype=float)
    except (ValueError, IndexError) as exc:
        raise ValueError(f"log {p}: a row is not numbers in every needed column ({exc})") from None
    if len(data) < MIN_ROWS + 1:
        raise ValueError(f"log {p} has {len(data)} rows; identification needs at least {MIN_ROWS + 1}")
    if not np.all(np.isfinite(data)):
        raise ValueError(f"log {p}: a needed value is empty or not finite (row {int(np.argwhere(~np.isfinite(data))[0][0]) + 2})")
    t, x, rest = data[:, 0], data[:, 1:14], data[:, 14:]
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        raise ValueError(f"log {p}: time must increase from row to row")
    if use_thrusts:  # forces at the end of each interval; zero before the first
        end = rest[:-1]
        start = np.vstack([np.zeros((1, n_thr)), rest[:-2]])
        f = mean_thrusts(start, end, dt, vehicle.thrusters.time_constant, thrust_substep)
        wrenches = f @ vehicle.thrusters.allocation_matrix.T
    else:
        wrenches = rest[:-1]
    return Log(time=t, states=x, wrenches=wrenches)


def read_mcap(path, *, odometry_topic: str | None = None, wrench_topic: str | None = None) -> Log:
    """A :class:`Log` from an MCAP file (ROS 2, CDR) with a ``nav_msgs/msg/Odometry`` topic (pose of the
    body in the world frame, twist in the body frame, ENU / FLU as REP 103 and the project's ROS 2
    nodes with ``ned: false``) and a ``geometry_msgs/msg/WrenchStamped`` topic (the body wrench applied,
    N and N m, held until the next message). The times are the Odometry header stamps; each interval
    between two odometry messages takes the last wrench stamped at or before its start. Topics:
    the only one of each type, unless named. Needs the optional extra ``mcap`` (``pip install
    'warp_mppi[mcap]'``: the mcap and mcap-ros2-support readers)."""
    try:
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory
    except ImportError:
        raise ValueError("reading MCAP logs needs the mcap extra: pip install 'warp_mppi[mcap]'") from None
    p = pathlib.Path(path)
    if not p.is_file():
        raise ValueError(f"log {p} cannot be read: no such file")
    odometry, wrenches, topics = [], [], {}
    try:
        with open(p, "rb") as f:
            messages = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    except Exception as exc:  # a damaged file: the readers raise their own types
        raise ValueError(f"log {p} is not a readable ROS 2 MCAP file: {exc}") from None
    for schema, channel, _, msg in messages:
        kind = schema.name if schema is not None else ""
        topic = channel.topic
        if kind == "nav_msgs/msg/Odometry" and odometry_topic in (None, topic):
            topics.setdefault("odometry", set()).add(topic)
            o = msg
            t = o.header.stamp.sec + 1e-9 * o.header.stamp.nanosec
            q, pos, tw = o.pose.pose.orientation, o.pose.pose.position, o.twist.twist
            odometry.append([t, pos.x, pos.y, pos.z, q.x, q.y, q.z, q.w, tw.linear.x, tw.linear.y, tw.linear.z,
                             tw.angular.x, tw.angular.y, tw.angular.z])  # fmt: skip
        elif kind == "geometry_msgs/msg/WrenchStamped" and wrench_topic in (None, topic):
            topics.setdefault("wrench", set()).add(topic)
            w = msg
            t = w.header.stamp.sec + 1e-9 * w.header.stamp.nanosec
            fo, tq = w.wrench.force, w.wrench.torque
            wrenches.append([t, fo.x, fo.y, fo.z, tq.x, tq.y, tq.z])
    for what, msgs, named in (("odometry", "nav_msgs/msg/Odometry", odometry_topic),
                              ("wrench", "geometry_msgs/msg/WrenchStamped", wrench_topic)):  # fmt: skip
        found = topics.get(what, set())
        if not found:
            raise ValueError(f"log {p} has no {msgs} messages" + (f" on {named}" if named else ""))
        if len(found) > 1:
            raise ValueError(f"log {p} has {msgs} on several topics ({', '.join(sorted(found))}); name the one to use")
    odo = np.array(sorted(odometry), dtype=float)
    wr = np.array(sorted(wrenches), dtype=float)
    if len(odo) < MIN_ROWS + 1:
        raise ValueError(f"log {p} has {len(odo)} odometry messages; identification needs at least {MIN_ROWS + 1}")
    first = np.searchsorted(wr[:, 0], odo[0, 0], side="right")
    if first == 0:  # no wrench yet at the first odometry message: start at the first one that has one
        odo = odo[odo[:, 0] >= wr[0, 0]]
    idx = np.searchsorted(wr[:, 0], odo[:-1, 0], side="right") - 1
    if len(odo) < MIN_ROWS + 1 or np.any(np.diff(odo[:, 0]) <= 0.0):
        raise ValueError(f"log {p}: needs at least {MIN_ROWS + 1} odometry messages after the first wrench, with "
                         "increasing stamps")  # fmt: skip
    return Log(time=odo[:, 0], states=odo[:, 1:], wrenches=wr[idx, 1:])


# -- the fit ---------------------------------------------------------------------------------------


def regressors(vehicle: Vehicle, log: Log) -> tuple[np.ndarray, np.ndarray]:
    """(X (6n, 22), y (6n,)): the equations of the n intervals, rows axis-major per interval."""
    x, t = log.states, log.time
    dt = np.diff(t)
    q = x[:-1, 3:7] + np.where((np.sum(x[:-1, 3:7] * x[1:, 3:7], axis=1) < 0)[:, None], -x[1:, 3:7], x[1:, 3:7])
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    nu = 0.5 * (x[:-1, 7:] + x[1:, 7:])
    nu_dot = (x[1:, 7:] - x[:-1, 7:]) / dt[:, None]
    n = len(dt)
    v, w = nu[:, :3], nu[:, 3:]
    up = _quat_rotate_inv(q, np.array([0.0, 0.0, 1.0]))
    m_rb = vehicle.mass_rigid_body
    a_rb = nu @ m_rb.T
    c_rb = np.hstack([np.cross(w, a_rb[:, :3]), np.cross(v, a_rb[:, :3]) + np.cross(w, a_rb[:, 3:])])
    weight = vehicle.weight
    g_w = np.hstack([-weight * up, -weight * np.cross(vehicle.r_g, up)])
    y = log.wrenches - nu_dot @ m_rb.T - c_rb + g_w  # (n, 6)
    X = np.zeros((n, 6, 22))
    for i in range(6):
        X[:, i, i] = nu[:, i]
        X[:, i, 6 + i] = np.abs(nu[:, i]) * nu[:, i]
        X[:, i, 12 + i] = nu_dot[:, i]
    for j in range(3):  # C_A: the linear added mass a_j (j < 3) and the rotational a_3+j
        e = np.zeros((n, 3))
        e[:, j] = v[:, j]
        X[:, :3, 12 + j] += np.cross(w, e)
        X[:, 3:, 12 + j] += np.cross(v, e)
        e = np.zeros((n, 3))
        e[:, j] = w[:, j]
        X[:, 3:, 15 + j] += np.cross(w, e)
    X[:, :3, 18] = -up  # -g_B: -(B u) and -(s x u) = u x s
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1.0
        X[:, 3:, 19 + j] = np.cross(up, e)
    return X.reshape(6 * n, 22), y.reshape(6 * n)


def fit(vehicle: Vehicle, log: Log) -> Fit:
    """Fit the damping and added-mass diagonals, the buoyancy and the CoB of ``vehicle`` (whose mass,
    inertia and CoG are taken as known) to ``log``."""
    if not isinstance(vehicle, Vehicle):
        raise TypeError(f"vehicle must be a warp_mppi.vehicles.Vehicle, got {type(vehicle).__name__}")
    X, y = regressors(vehicle, log)
    n = len(y) // 6
    if n < MIN_ROWS:
        raise ValueError(f"the log has {n} intervals; identification needs at least {MIN_ROWS}")
    theta = np.linalg.lstsq(X, y, rcond=None)[0]
    res = (y - X @ theta).reshape(n, 6)
    scale = np.sqrt(np.mean(res**2, axis=0))
    scale = np.where(scale > 0.0, scale, 1.0)
    wts = np.tile(1.0 / scale, n)
    Xw, yw = X * wts[:, None], y * wts
    theta, *_ = np.linalg.lstsq(Xw, yw, rcond=None)
    res = (y - X @ theta).reshape(n, 6)
    dof = max(1, len(y) - 22)
    sigma2 = float(np.sum(((yw - Xw @ theta)) ** 2) / dof)
    cov = sigma2 * np.linalg.pinv(Xw.T @ Xw)
    std = dict(zip(PARAMETERS, np.sqrt(np.maximum(np.diag(cov), 0.0))))
    b, s = float(theta[18]), theta[19:22]
    r_b = s / b
    # the CoB's standard error to first order: r = s / B
    jac = np.zeros((3, 22))
    jac[:, 19:22] = np.eye(3) / b
    jac[:, 18] = -s / b**2
    cob_cov = jac @ cov @ jac.T
    for i, a in enumerate("xyz"):
        std[f"center_of_buoyancy.{a}"] = float(np.sqrt(max(cob_cov[i, i], 0.0)))
    return Fit(damping_linear=theta[:6].copy(), damping_quadratic=theta[6:12].copy(), added_mass=theta[12:18].copy(),
               buoyancy=b, center_of_buoyancy=r_b, std=std, residual_rms=np.sqrt(np.mean(res**2, axis=0)), rows=n)  # fmt: skip


# -- outputs ---------------------------------------------------------------------------------------


def _diagonal_into(value, diagonal: np.ndarray):
    """A file's 6-vector or 6x6 entry with its diagonal replaced."""
    if isinstance(value, list) and value and isinstance(value[0], list):
        rows = [list(map(float, r)) for r in value]
        for i in range(6):
            rows[i][i] = float(diagonal[i])
        return rows
    return [float(v) for v in diagonal]


def fitted_vehicle_text(source, result: Fit, log_name: str) -> str:
    """The vehicle file ``source`` (a built-in name or a path) with the fitted values in place: the
    diagonals of ``added_mass``, ``linear_damping``, ``quadratic_damping``, ``volume`` (B / (rho g)) and
    ``center_of_buoyancy``; the file's ``default_buoyancy`` is dropped, so that loading it gives the
    fitted volume. Negative fitted damping or added mass (a log that does not excite that
    axis) is refused."""
    for name, arr in (("linear_damping", result.damping_linear), ("quadratic_damping", result.damping_quadratic),
                      ("added_mass", result.added_mass)):  # fmt: skip
        bad = np.flatnonzero(arr < 0.0)
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"the fitted {name}.{AXES[i]} is {arr[i]:.4g} < 0: the log does not excite that axis "
                             "enough (fly the excitation manoeuvre: warp-mppi identify --manoeuvre)")  # fmt: skip
    if result.buoyancy <= 0.0:
        raise ValueError(f"the fitted buoyancy is {result.buoyancy:.4g} N <= 0")
    path, _ = vehicles.loader._resolve(source)
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    v = vehicles.load(source)
    data["added_mass"] = _diagonal_into(data["added_mass"], result.added_mass)
    data["linear_damping"] = _diagonal_into(data["linear_damping"], result.damping_linear)
    data["quadratic_damping"] = _diagonal_into(data["quadratic_damping"], result.damping_quadratic)
    data.pop("buoyancy", None)
    data.pop("default_buoyancy", None)  # the fitted volume is the vehicle as flown (variants stay selectable)
    data["volume"] = float(result.buoyancy / (v.density * v.gravity))
    data["center_of_buoyancy"] = [float(c) for c in result.center_of_buoyancy]
    head = (f"# {v.name} fitted by `warp-mppi identify` from {log_name}: damping and added-mass diagonals,\n"
            f"# volume and centre of buoyancy; everything else as in {path.name} (without its default_buoyancy:\n"
            "# the fitted volume is the vehicle as flown).\n")  # fmt: skip
    return head + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=110)


def excitation_scenario(vehicle_name: str) -> dict:
    """A scenario (as a dict for a scenario file) that makes every fitted parameter observable: legs
    along x, y and z at two distances (so the speed varies and linear and quadratic drag separate;
    the starts and stops excite the added mass), and legs that end rolled, pitched and yawed (the
    restoring moment at several attitudes gives the CoB in all three axes, the turns the rotational
    damping and added mass). Distances scale with the hull length."""
    v = vehicles.load(vehicle_name)
    s = float(v.hull.size[0])
    start = np.array([0.0, 0.0, -50.0])
    deg = np.pi / 180.0

    def quat(roll=0.0, pitch=0.0, yaw=0.0):  # xyzw of R = Rz(yaw) Ry(pitch) Rx(roll)
        return Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()

    legs = [((3, 0, 0), {}), ((0, 0, 0), {}), ((1, 0, 0), {}), ((0, 0, 0), {}),
            ((0, 2, 0), {}), ((0, 0, 0), {}), ((0, 0, 1.5), {}), ((0, 0, 0), {}), ((0, 0, -0.6), {}),
            ((0.8, 0, 0), {"yaw": 90 * deg}), ((0, 0, 0), {"yaw": -90 * deg}), ((0.8, 0, 0), {"roll": 25 * deg}),
            ((0, 0, 0), {"roll": -25 * deg}), ((0.8, 0, 0), {"pitch": 25 * deg}), ((0, 0, 0), {"pitch": -25 * deg}),
            ((0.8, 0, 0), {"roll": 20 * deg, "pitch": 20 * deg}), ((0, 0, 0), {})]  # fmt: skip
    waypoints = [make_state(start + s * np.array(p), quat(**att)).tolist() for p, att in legs]
    return {"name": f"excitation-{v.name}", "vehicle": vehicle_name,
            "description": "identification manoeuvre: legs along each axis at two lengths, turns and tilts",
            "waypoints": waypoints, "start": make_state(start).tolist(), "duration": 240.0,
            "switch_distance": 0.25 * s}  # fmt: skip


def write_excitation(path, vehicle_name: str, *, force: bool = False) -> pathlib.Path:
    """Write :func:`excitation_scenario` as a YAML scenario file (refusing to overwrite without ``force``)."""
    text = ("# fly this, log time, state and thruster forces (or the wrench), then: warp-mppi identify LOG "
            f"--vehicle {vehicle_name} --output fitted.yaml\n") + yaml.safe_dump(excitation_scenario(vehicle_name),
                                                                          sort_keys=False, width=110)  # fmt: skip
    p = files.check_path(path, "excitation scenario")
    files.write_text(p, text, overwrite=force)
    return p
