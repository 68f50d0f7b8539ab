"""MPPI controller: configuration, device buffers and the command loop, for one environment
(:class:`MPPIController`) or E at once (:class:`MPPIBatch`).

Both are one implementation: every per-environment device array has a leading environment dimension
E (the single controller is E = 1), and one launch of each kernel covers all environments. One
command is a handful of Warp launches on preallocated buffers, captured once and replayed as a CUDA
graph on GPUs:

0. ``observe_kernel`` (a thread per environment): the disturbance estimate and the holding wrench
   (:mod:`warp_mppi.control.estimator`);
1. ``rollout_kernel`` (dim E K, flat index e K + k; on the CPU by default its lanes driver
   ``rollout_lanes``, 16 samples of one environment per thread in SIMD lanes; on the CPU split into
   slices launched from threads): noise, integration, stage/control/collision/terminal costs; before
   it ``plan_rollout_kernel`` integrates the noise-free plan, about whose twist every sampled step
   linearises the current's drag (``kernels/dynamics.py twist_acceleration_about``);
2. ``weights_kernel`` (a block per environment): softmin weights, ESS, cost statistics; with
   ``temperature_mode="ess"`` preceded by ``ess_temperature_kernel``, which sets each environment's
   lambda for the command's costs (the ESS target, by bisection);
3. ``update_kernel`` (a block per environment and step): U_e += sum_k w_ek eps_ek;
4. smoothing and shift: Savitzky-Golay (or identity) over [U_e; tail], clipped, the shifted plan,
   the physical command and the next seed (``smooth_commit_block_kernel``, a block per environment,
   on CUDA; ``smooth_shift_kernel`` + ``commit_kernel`` on the CPU).

Per environment: state, goal, plan, seed, obstacles (an (E, max_obstacles) buffer and E counts),
current, disturbance estimate, and the sampling and cost parameters (temperature, noise std, stage
and terminal weights, smoothing filter). Shared: K, T, dt, the prediction model and everything else
in :class:`MPPIConfig`.

On CUDA the states are copied in from, and the (E, 14) ``out`` array (commands and statistics) back
to, pinned host buffers inside the graph; on the CPU they are the device buffers, and the launches
are recorded once (``wp.Launch``) and replayed.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import functools
import os
import threading
import warnings
from collections.abc import Sequence

import numpy as np
import scipy.signal
import warp as wp

from .. import checks
from ..devices import resolve_device
from ..kernels import costs as kcosts
from ..kernels import dynamics, estimate, reduce, rollout, rollout_lanes, thrusters
from ..kernels import reference as kref
from ..model import integrator_id, pack_vehicle
from ..obstacles import check_obstacles, clearance
from ..obstacles import pack as pack_obstacles
from ..reference import Path, Trajectory, end_state
from ..state import rotation_matrix
from ..structures import MeshObstacle
from ..terrain import WorldBuffers, check_altitudes, check_seafloor, hull_bottom_depth
from ..vehicles import Vehicle
from ..vehicles.reading import parse_data, read_input
from .estimator import FAULT_HEALTH, observer
from .health import DEFAULT_TIME_CONSTANT as HEALTH_TIME_CONSTANT
from .health import ThrusterHealthEstimator

UNDERACTUATED_ATTITUDE_SCALE = 0.1  # MPPIConfig.underactuated_attitude_scale
FULL_AUTHORITY_RATIO = 0.5  # rho from which the attitude weights are whole

PAPER_STATE_WEIGHTS = (10.0, 10.0, 10.0, 100.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0)
REFERENCE_LENGTH = 2.6  # m, the RexROV2's hull length, for which PAPER_STATE_WEIGHTS were tuned
TAILS = ("zeros", "hold", "hover")
COLLISION_BODIES = ("point", "vehicle")
PRESETS = ("default", "paper", "adaptive")
TEMPERATURE_MODES = ("fixed", "ess")
MAX_CORRELATION = 0.999  # noise_correlation: 1 would freeze the noise along the horizon
CPU_ROLLOUTS = ("lanes", "scalar")
ACTION_SPACES = ("wrench", "thrusters")
PAPER_NOISE_STD = (0.25, 0.25, 1.25, 0.25, 0.25, 0.25)
DEFAULT_NOISE_STD = 0.25  # for vehicles whose file recommends none
COLLISION_MARGIN_FRACTION = 0.12  # default collision_margin: this fraction of the hull length (RexROV2 0.31 m)
MAX_SAMPLES = 1 << 22  # K beyond this exhausts memory long before it helps (4M samples)
MAX_HORIZON = 4096
# Threads: Warp's CPU code keeps one tile-arena pointer per module (warp/native/tile.h, not thread-local),
# so reduce kernels launched from two threads at once corrupt each other; wp.ScopedDevice sets a
# process-wide default device; and while a CUDA graph is captured, other launches and synchronisations
# on the device fail. All of these happen under this lock (docs/reliability.md).
_LOCK = threading.RLock()
_NO_LOCK = contextlib.nullcontext()


MIN_TEMPERATURE, MAX_TEMPERATURE = 1e-30, 1e30  # lambda: float32 keeps costs / lambda meaningful


def _locked(method):
    @functools.wraps(method)
    def locked(*args, **kwargs):
        with _LOCK:
            return method(*args, **kwargs)

    return locked


@dataclasses.dataclass(frozen=True)
class MPPIConfig:
    """MPPI parameters, validated at construction (ValueError/TypeError naming the field).

    Attributes:
        samples: K, sampled trajectories per command (1 ... 2^22).
        horizon: T, steps per trajectory (1 ... 4096; <= 1023 on CUDA).
        dt: prediction step (s, > 0); the command period.
        temperature: lambda (> 0). With ``normalize_costs`` it acts on costs scaled to [0, 1]. The
            default 0.02 (the paper 0.06) keeps the forward task's overshoot under 0.02 m.
        noise_std: std of the action noise in normalised action units, > 0: with ``action_space``
            "wrench" per axis (fraction of the action limits), scalar or 6 values; with "thrusters"
            per thruster (fraction of each thruster's range: its max_thrust for forward commands, its
            |min_thrust| for reverse ones), scalar or one value per thruster of the vehicle. None = what
            the vehicle file recommends (``mppi.noise_std``), else 0.25; in the thruster space that
            times :func:`thruster_noise_scale` (the same exploration of each axis: BlueROV2 Heavy 0.2).
        state_weights: diagonal Q (10) of e = [p - p_g (3); theta (1); nu - nu_g (6)], >= 0; None (the
            default) = the paper's Q scaled for the controller's vehicle when it is built
            (:func:`vehicle_state_weights`: the position and linear-velocity weights divided by
            (hull length / 2.6 m)^2, so that errors count in vehicle lengths as they do for the
            RexROV2, which keeps the paper's numbers); :meth:`paper` pins the paper's.
        terminal_weights: diagonal weights (10) of the terminal cost, >= 0; None = 100 x the pose part
            of the (resolved) stage weights and zero on velocity, as the paper's code.
        terminal_braking: b in [0, 1] (True = 1, False = 0): score the terminal position at the
            horizon's last position plus b times the distance the vehicle would cover if it braked at
            once with its action limits against the model's drag (:func:`kernels.costs.stopping_point`),
            not where the horizon ends: a plan that reaches the goal too fast to stop then costs (that
            fraction of) its overshoot even when the horizon is shorter than the time to stop. 1 is
            the whole stopping distance, the most cautious (slower approaches); 0 the paper's terminal
            cost. It is 0 while a thruster's health (told or estimated) is below 0.5: the vehicle can
            no longer brake with its action limits.
        tilt_weight: weight (>= 0) of the tilt away from the goal's, |up(q) - up(q_goal)|^2 (about
            the tilt angle squared, rad^2), in the stage cost, whatever the heading: the geodesic angle
            of ``state_weights`` hardly sees a roll while a large yaw error remains, which a vehicle
            with a weak restoring moment (BlueROV2 Heavy: 1.3 N m/rad) turns into a large roll in a
            turn. 0: no such term (the paper's cost).
        action_limits: symmetric wrench limits (6) in N and N m, > 0; None = the vehicle's.
        integrator: "euler", "rk2" (Heun) or "rk4" for the prediction model.
        smoothing: (window, order) of a Savitzky-Golay filter over the plan (window odd,
            <= horizon + 1, order < window), None for no smoothing, or "auto": (25, 5), the window cut
            to the largest odd number <= horizon + 1 for short horizons (none below 3).
        tail: how the step appended after the shift starts: "zeros", "hold" (repeat the last) or
            "hover" (the wrench that holds the model still, see :mod:`warp_mppi.control.estimator`).
        normalize_costs: scale costs to [0, 1] before the softmin (paper's code).
        control_cost: include lambda U^T Sigma^-1 eps in the rollout cost.
        estimate_disturbance: estimate the unmodelled generalised force online and plan with it
            (:mod:`warp_mppi.control.estimator`).
        disturbance_time_constant: time constant tau (s, >= dt) of the estimate's filter.
        disturbance_quiet_time_constant: None (the default: off), or the filter's longer time
            constant (s, >= disturbance_time_constant) on an axis whose innovation looks like noise,
            its running mean within one or two of the standard deviations white noise would give it
            (the quiet gain, :mod:`warp_mppi.control.estimator`): a quieter hold under measurement
            noise; a new push is learnt a little later (docs/results.md, "The quiet gain").
        disturbance_bound: |d_i| limit (6: world force N, body moment N m, > 0); None = the action limits.
        adapt_damping: with ``estimate_disturbance``, also learn a per-axis correction of the model's
            linear and quadratic damping online (recursive least squares with forgetting, bounded so
            that the damping stays dissipative) and, from what a still vehicle feels horizontally,
            the water current (:mod:`warp_mppi.control.estimator`); every rollout then uses the
            corrected model and current at its own velocities. Off by default: it removes the
            overshoot of a plant with more drag than the model (RexROV2, damping x 2: 0.303 -> 0.009
            m) but overshoots one with less (x 0.5: 0.002 -> 0.050 m), where the constant-only
            estimate's "headwind" happens to brake; docs/results.md "Model mismatch".
        adaptation_time_constant: memory (s, >= dt) of the damping correction: forgetting factor
            lambda = 1 - dt / adaptation_time_constant per command in which the axis moves.
        collision_body: "point": the reference point, inflated by ``vehicle_radius``, as the paper;
            "vehicle": the vehicle's collision spheres placed by each sampled pose.
        vehicle_radius: radius (m, >= 0) of the point body.
        collision_margin: clearance (m, >= 0) the plan keeps: every sphere of the collision body is
            inflated by it in the rollouts, so that a sample counts as colliding this close to an
            obstacle. It leaves room to brake or swerve when an unmodelled current or a lagging
            disturbance estimate carries the vehicle off its plan. None =
            ``COLLISION_MARGIN_FRACTION`` (0.12) x the vehicle's hull length (RexROV2: 0.31 m).
        max_obstacles: capacity of the obstacle buffer (>= 1); :meth:`MPPIController.set_obstacles`
            takes up to this many without a new allocation or graph capture.
        max_reference_points: capacity (2 ... 65536) of the buffer of a path's or trajectory's
            polyline (with the points of its rounded corners: :attr:`warp_mppi.reference.Path.polyline`);
            :meth:`MPPIController.set_path` and :meth:`~MPPIController.set_trajectory` take up to this many.
        seed: RNG seed (0 ... 2^31 - 1).
        device: Warp device, "cpu" or "cuda[:N]".
        store_rollouts: keep the K x (T+1) sampled positions for inspection and recording.
        cuda_graph: CUDA only: replay the command as one captured graph (True) or launch each kernel
            (False, for debugging; same numbers).
        threads: CPU only: concurrent rollout launches over slices of the E K samples of E
            environments (Warp releases the GIL during CPU launches), at most E K; None picks
            min(cores, E K // 500, 8). Results do not depend on it.
        cpu_rollout: CPU only: "lanes" rolls out ``rollout_lanes.LANES`` samples per thread in SIMD
            lanes (kernels/rollout_lanes.py, several times faster), "scalar" one sample per thread
            with the CUDA kernel. The results are the same, bit for bit. CUDA always runs the scalar
            kernel.
        temperature_mode: "fixed" (the default): lambda is ``temperature``; "ess": each command, on
            the device, lambda is the one whose softmin weights have an effective sample size of
            ``target_ess`` x K (found by bisection over the command's own costs,
            :func:`kernels.reduce.ess_temperature_kernel`; docs/tuning.md gives the equations).
            ``temperature`` then only sets the control cost's lambda.
        target_ess: with ``temperature_mode="ess"``, the effective sample size to hold, a fraction of
            K in (0, 1].
        noise_correlation: a (scalar or 6 values, in [0, 0.999]) per axis: the sampled noise is the
            first-order low-pass (AR(1)) eps_t = a eps_t-1 + sqrt(1 - a^2) w_t of white normal w_t,
            eps_0 = w_0, drawn inside the rollout launch: each step keeps the std ``noise_std`` while
            a (its correlation from one step to the next) makes the samples smoother and of lower
            frequency (0, the default: white noise, as before). Wrench space only.
        action_space: what the rollouts sample: "wrench" (the body wrench within the box
            ``action_limits``, allocated to the thrusters by the vehicle) or "thrusters" (one command
            per thruster of the vehicle, mapped through its allocation matrix with each thruster's own
            forward and reverse limits and its health, :meth:`MPPIController.set_thruster_health`,
            inside the rollout; kernels/thrusters.py). ``command()`` returns the body wrench either way;
            in the thruster space also :attr:`MPPIController.thruster_command`, the thrusts planned.
        estimate_thruster_health: estimate each thruster's health online from the measured motion
            against the thrusts commanded (:mod:`warp_mppi.control.health`; in the wrench space the
            thrusts of the command's clipped pseudo-inverse allocation) into
            :attr:`MPPIController.thruster_health`, which it replaces at every command. The thruster
            space plans with it; the wrench space plans the wrench without it, but with
            ``adapt_damping`` a thruster below health 0.5 there stops the damping and current
            correction (:mod:`warp_mppi.control.estimator`, "A lost thruster").
        health_time_constant: the window (s, >= dt) of that estimate's jump test.
        underactuated_attitude_scale: thruster space: the factor (in [0, 1]) on the attitude weights
            (stage and terminal) while the thruster health the rollouts assume leaves the vehicle
            underactuated. With a thruster lost, a vehicle with as many thrusters as axes (the RexROV2's
            six) can no longer produce every wrench: with an aft thruster out, surge comes with a yaw
            moment, and a plan that must hold its heading cannot close a position error. The factor is
            ``s + (1 - s) min(1, rho / 0.5)`` with ``rho = sigma_6(B diag(h)) / sigma_6(B)`` (the smallest
            singular value of the allocation with the health against the healthy one's): 1 while every
            wrench stays within reach (the BlueROV2 Heavy's eight with one lost: rho >= 0.67), ``s`` with
            a thruster lost on the RexROV2 (rho = 0).
    """

    samples: int = 2000
    horizon: int = 25
    dt: float = 0.1
    temperature: float = 0.02
    noise_std: float | Sequence[float] | None = None
    state_weights: Sequence[float] | None = None
    terminal_weights: Sequence[float] | None = None
    terminal_braking: float = 0.0
    tilt_weight: float = 0.0
    action_limits: Sequence[float] | None = None
    integrator: str = "rk2"
    smoothing: tuple[int, int] | str | None = "auto"
    tail: str = "hover"
    normalize_costs: bool = True
    control_cost: bool = True
    estimate_disturbance: bool = True
    disturbance_time_constant: float = 2.0
    disturbance_quiet_time_constant: float | None = None
    disturbance_bound: Sequence[float] | None = None
    adapt_damping: bool = False
    adaptation_time_constant: float = 5.0
    collision_body: str = "vehicle"
    vehicle_radius: float = 0.0
    collision_margin: float | None = None
    max_obstacles: int = 32
    max_reference_points: int = 512
    seed: int = 0
    device: str = "cpu"
    store_rollouts: bool = False
    cuda_graph: bool = True
    threads: int | None = None
    cpu_rollout: str = "lanes"
    temperature_mode: str = "fixed"
    target_ess: float = 0.1
    noise_correlation: float | Sequence[float] = 0.0
    action_space: str = "wrench"
    estimate_thruster_health: bool = False
    health_time_constant: float = HEALTH_TIME_CONSTANT
    underactuated_attitude_scale: float = UNDERACTUATED_ATTITUDE_SCALE

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("samples", checks.integer("samples", self.samples, 1, MAX_SAMPLES))
        set_("horizon", checks.integer("horizon", self.horizon, 1, MAX_HORIZON))
        set_("seed", checks.integer("seed", self.seed, 0, 2**31 - 1))
        set_("max_obstacles", checks.integer("max_obstacles", self.max_obstacles, 1, 4096))
        set_("max_reference_points", checks.integer("max_reference_points", self.max_reference_points, 2, 1 << 16))
        if self.threads is not None:
            set_("threads", checks.integer("threads", self.threads, 1, 256))
        set_("dt", checks.number("dt (s)", self.dt, low=0.0, high=10.0, strict=True))
        set_("temperature", checks.number("temperature", self.temperature, low=MIN_TEMPERATURE, high=MAX_TEMPERATURE))
        checks.choice("action_space", self.action_space, ACTION_SPACES)
        set_("estimate_thruster_health", checks.flag("estimate_thruster_health", self.estimate_thruster_health))
        tau_h = checks.positive("health_time_constant (s)", self.health_time_constant)
        if tau_h < self.dt:
            raise ValueError(f"health_time_constant must be >= dt = {self.dt:g} s, got {tau_h:g}")
        set_("health_time_constant", tau_h)
        set_("underactuated_attitude_scale", checks.number("underactuated_attitude_scale",
                                                           self.underactuated_attitude_scale, low=0.0, high=1.0))
        if self.noise_std is not None:
            if self.action_space == "wrench":
                set_("noise_std", tuple(checks.vector("noise_std", self.noise_std, 6, low=0.0, strict=True)))
            else:  # one per thruster: the count is checked against the vehicle by the controller
                count = 1 if np.ndim(self.noise_std) == 0 else len(self.noise_std)
                if not 1 <= count <= 6 * thrusters.MAX_SLOTS:
                    raise ValueError(f"noise_std must be one number or one per thruster (at most 18), got {count}")
                set_("noise_std", tuple(checks.vector("noise_std", self.noise_std, count, low=0.0, strict=True)))
        if self.state_weights is not None:
            set_("state_weights", tuple(checks.vector("state_weights", self.state_weights, 10, low=0.0)))
            if self.terminal_weights is None:
                set_("terminal_weights", terminal_weights_for(self.state_weights))
        if self.terminal_weights is not None:
            set_("terminal_weights", tuple(checks.vector("terminal_weights", self.terminal_weights, 10, low=0.0)))
        if self.action_limits is not None:
            limits = checks.vector("action_limits", self.action_limits, 6, low=0.0, strict=True)
            if np.any(limits > checks.MAX_WRENCH) or np.any(limits < 1e-6):
                raise ValueError(f"action_limits must lie in [1e-6, 1e9] (N, N m), got {limits.tolist()}")
            set_("action_limits", tuple(limits))
        integrator_id(self.integrator)
        checks.choice("tail", self.tail, TAILS)
        checks.choice("collision_body", self.collision_body, COLLISION_BODIES)
        checks.choice("cpu_rollout", self.cpu_rollout, CPU_ROLLOUTS)
        checks.choice("temperature_mode", self.temperature_mode, TEMPERATURE_MODES)
        set_("target_ess", checks.number("target_ess (fraction of K)", self.target_ess, low=0.0, high=1.0, strict=True))
        set_("noise_correlation", check_correlation("noise_correlation", self.noise_correlation))
        if self.action_space == "thrusters" and np.any(np.asarray(self.noise_correlation) != 0.0):
            raise ValueError("noise_correlation must be 0 with action_space='thrusters' (coloured noise is drawn in the "
                             f"wrench space only); got {self.noise_correlation}")  # fmt: skip
        set_("normalize_costs", checks.flag("normalize_costs", self.normalize_costs))
        set_("control_cost", checks.flag("control_cost", self.control_cost))
        set_("store_rollouts", checks.flag("store_rollouts", self.store_rollouts))
        set_("cuda_graph", checks.flag("cuda_graph", self.cuda_graph))
        set_("estimate_disturbance", checks.flag("estimate_disturbance", self.estimate_disturbance))
        tau = checks.positive("disturbance_time_constant (s)", self.disturbance_time_constant)
        if tau < self.dt:
            raise ValueError(f"disturbance_time_constant must be >= dt = {self.dt:g} s, got {tau:g}")
        set_("disturbance_time_constant", tau)
        if self.disturbance_quiet_time_constant is not None:
            quiet = checks.positive("disturbance_quiet_time_constant (s)", self.disturbance_quiet_time_constant)
            if quiet < tau:
                raise ValueError(f"disturbance_quiet_time_constant must be >= disturbance_time_constant = {tau:g} s "
                                 f"(or None: off), got {quiet:g}")  # fmt: skip
            set_("disturbance_quiet_time_constant", quiet)
        set_("adapt_damping", checks.flag("adapt_damping", self.adapt_damping))
        braking = self.terminal_braking  # True / False: 1 / 0 (the whole stopping distance, or none)
        set_("terminal_braking", float(braking) if isinstance(braking, (bool, np.bool_))
             else checks.number("terminal_braking (fraction of the stopping distance)", braking, low=0.0, high=1.0))
        set_("tilt_weight", checks.number("tilt_weight", self.tilt_weight, low=0.0, high=float(np.finfo(np.float32).max)))
        tau_a = checks.positive("adaptation_time_constant (s)", self.adaptation_time_constant)
        if tau_a < self.dt:
            raise ValueError(f"adaptation_time_constant must be >= dt = {self.dt:g} s, got {tau_a:g}")
        set_("adaptation_time_constant", tau_a)
        if self.disturbance_bound is not None:
            set_("disturbance_bound", tuple(checks.vector("disturbance_bound", self.disturbance_bound, 6, low=0.0,
                                                          strict=True)))  # fmt: skip
        set_("vehicle_radius", checks.number("vehicle_radius (m)", self.vehicle_radius, low=0.0, high=1e3))
        if self.collision_margin is not None:
            set_("collision_margin", checks.number("collision_margin (m)", self.collision_margin, low=0.0, high=1e3))
        for name in ("noise_std", "disturbance_bound"):  # inf in float32 (huge weights: a reported cost overflow)
            if getattr(self, name) is not None and max(getattr(self, name)) > np.finfo(np.float32).max:
                raise ValueError(f"{name} must be <= 3.4e38 (float32), got {list(getattr(self, name))}")
        set_("smoothing", check_smoothing("smoothing", self.smoothing, self.horizon))
        # what the controller will allocate: costs, weights and hits, noise (T x 24 B) and stored rollouts per
        # sample, and the (T+1)^2 filter matrix (float64, then float32), against the device's free memory
        K, T, kept = self.samples, self.horizon, self.store_rollouts
        slots = thrusters.MAX_SLOTS if self.action_space == "thrusters" else 1  # an upper bound
        checks.memory(f"MPPIConfig(samples={K}, horizon={T}{', store_rollouts=True' if kept else ''})",
                      K * (12 + 24 * T * slots + (12 * (T + 1) if kept else 0)) + 12 * (T + 1) ** 2, self.device)  # fmt: skip

    def replace(self, **changes) -> MPPIConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def paper(cls, **changes) -> MPPIConfig:
        """The settings of the paper's code (Nicolay et al., mppi-rexrov2 ``marine_paper.default.yaml``):
        the vehicle as a point without collision margin, no disturbance estimate, zero tail, no
        smoothing, lambda 0.06 on normalised costs, per-axis noise (0.01, 0.01, 0.05, 0.01, 0.01,
        0.01) x 25, i.e. heave five times the other axes, and the paper's Q
        (:data:`PAPER_STATE_WEIGHTS`, whatever the vehicle). ``changes`` override fields."""
        paper = dict(temperature=0.06, noise_std=PAPER_NOISE_STD, smoothing=None, tail="zeros",
                     state_weights=PAPER_STATE_WEIGHTS, adapt_damping=False, terminal_braking=0.0, tilt_weight=0.0,
                     estimate_disturbance=False, collision_body="point", vehicle_radius=0.0,
                     collision_margin=0.0)  # fmt: skip
        return cls(**{**paper, **changes})

    @classmethod
    def adaptive(cls, **changes) -> MPPIConfig:
        """The defaults with the online model correction (``adapt_damping``: damping, current and the
        thrusters' lag, see :mod:`warp_mppi.control.estimator`), a fifth of the stopping distance in
        the terminal cost (``terminal_braking=0.2``) and the thruster health estimated
        (``estimate_thruster_health``: in the wrench space a lost thruster stops the correction, which
        would take its missing thrust for a current or drag; it needs a vehicle with thrusters): for a
        vehicle whose drag is not known well. On a weakly self-righting vehicle add ``tilt_weight``
        (BlueROV2 Heavy: 2000). Measured against the default in docs/results.md ("Model mismatch").
        ``changes`` override fields."""
        return cls(**{"adapt_damping": True, "terminal_braking": 0.2, "estimate_thruster_health": True, **changes})

    @classmethod
    def from_file(cls, path, **changes) -> MPPIConfig:
        """The configuration of an MPPI configuration file (YAML or JSON; ``warp-mppi tune`` writes
        them): a mapping of :class:`MPPIConfig` field names (all but ``device``) to values, lists for
        vectors (``smoothing``: [window, order], null or "auto"), over the defaults; ``changes``
        override both. Read through :func:`warp_mppi.files.read_input` (a regular file of at most
        1 MiB, bounded nesting, no duplicate keys); ValueError/TypeError naming the file and the
        key for an unknown key or a bad value."""
        return cls(**{**config_file_fields(path), **changes})

    @classmethod
    def preset(cls, name: str, **changes) -> MPPIConfig:
        """The preset ``name`` ("default": :class:`MPPIConfig` itself, "paper": :meth:`paper`, "adaptive":
        :meth:`adaptive`) with ``changes``."""
        checks.choice("preset", name, PRESETS)
        return {"paper": cls.paper, "adaptive": cls.adaptive}.get(name, cls)(**changes)


CONFIG_FILE = "MPPI configuration file"
FILE_FIELDS = tuple(f.name for f in dataclasses.fields(MPPIConfig) if f.name != "device")


def config_file_fields(path) -> dict:
    """The fields an MPPI configuration file gives (see :meth:`MPPIConfig.from_file`), each checked by
    :class:`MPPIConfig` alone; errors name the file and the key."""
    data = parse_data(read_input(path, CONFIG_FILE), path, CONFIG_FILE)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ValueError(f"{CONFIG_FILE} {path}: must be a mapping of MPPIConfig fields, got {type(data).__name__}")
    fields = {}
    for key, value in data.items():
        if key not in FILE_FIELDS:
            raise ValueError(f"{CONFIG_FILE} {path}: unknown key {key!r}; the keys are MPPIConfig's fields: "
                             f"{', '.join(FILE_FIELDS)}")  # fmt: skip
        fields[key] = tuple(value) if key == "smoothing" and isinstance(value, list) else value
    try:
        MPPIConfig(**fields)
    except (TypeError, ValueError) as exc:
        for key, value in fields.items():  # name the key whose value is wrong by itself, if one is
            try:
                MPPIConfig(**{key: value}, **({"horizon": fields["horizon"]} if key == "smoothing" and "horizon" in fields
                                              else {}))  # fmt: skip
            except (TypeError, ValueError) as alone:
                raise type(alone)(f"{CONFIG_FILE} {path}: key {key!r}: {alone}") from None
        raise type(exc)(f"{CONFIG_FILE} {path}: {exc}") from None
    return fields


def check_correlation(name: str, value) -> float | tuple:
    """``value`` as a noise correlation: one number or 6, each in [0, 0.999] (a float, or a 6-tuple)."""
    if np.ndim(value) == 0:
        return checks.number(name, value, low=0.0, high=MAX_CORRELATION)
    a = checks.vector(name, value, 6, low=0.0)
    if np.any(a > MAX_CORRELATION):
        raise ValueError(f"{name} must lie in [0, {MAX_CORRELATION:g}] on every axis, got {a.tolist()}")
    return tuple(float(v) for v in a)


def check_smoothing(name: str, value, horizon: int) -> tuple[int, int] | None:
    """``value`` as a Savitzky-Golay (window, order) for a plan of ``horizon`` steps, or None;
    "auto" is (25, 5) with the window cut to the largest odd number <= horizon + 1 (None below 3)."""
    if isinstance(value, str) and value == "auto":
        window = min(25, horizon + 1 - (horizon % 2))  # odd, <= horizon + 1
        return (window, min(5, window - 1)) if window >= 3 else None
    if value is None:
        return None
    try:
        window, order = (checks.integer(name, v, 0) for v in value)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be (window, order), two integers, or None; got {value!r}") from exc
    if window % 2 == 0 or window < 3 or window > horizon + 1:
        raise ValueError(f"{name} window must be odd and in [3, horizon + 1 = {horizon + 1}], got {window}")
    if not 0 <= order < window:
        raise ValueError(f"{name} order must be in [0, window - 1 = {window - 1}], got {order}")
    return (window, order)


def savgol_matrix(length: int, window: int, order: int) -> np.ndarray:
    """(length, length) matrix A with A @ x == scipy.signal.savgol_filter(x, window, order, mode="nearest")."""
    coeffs = scipy.signal.savgol_coeffs(window, order, use="dot")
    half = window // 2
    a = np.zeros((length, length))
    for i in range(length):
        for j, c in enumerate(coeffs):
            a[i, min(max(i - half + j, 0), length - 1)] += c
    return a


@dataclasses.dataclass(frozen=True)
class StepInfo:
    """Statistics of the last command: ESS, costs, infeasible and collided sample counts, status."""

    ess: float
    eta: float
    min_cost: float
    mean_cost: float
    max_cost: float
    infeasible: int
    collided: int
    all_infeasible: bool


@dataclasses.dataclass(frozen=True)
class BatchInfo:
    """Statistics of the last batched command, one entry per environment (arrays of shape (E,)).

    ``info[e]`` is environment e's :class:`StepInfo`.
    """

    ess: np.ndarray
    eta: np.ndarray
    min_cost: np.ndarray
    mean_cost: np.ndarray
    max_cost: np.ndarray
    infeasible: np.ndarray
    collided: np.ndarray
    all_infeasible: np.ndarray

    def __len__(self) -> int:
        return len(self.ess)

    def __getitem__(self, env: int) -> StepInfo:
        return StepInfo(*(v.item() for v in (getattr(self, f.name)[env] for f in dataclasses.fields(self))))


def _info_of(out: np.ndarray) -> BatchInfo:
    """The statistics in ``out`` rows (E, OUT_SIZE)."""
    return BatchInfo(
        ess=out[:, reduce.OUT_ESS].astype(np.float64),
        eta=out[:, reduce.OUT_ETA].astype(np.float64),
        min_cost=out[:, reduce.OUT_MIN_COST].astype(np.float64),
        mean_cost=out[:, reduce.OUT_MEAN_COST].astype(np.float64),
        max_cost=out[:, reduce.OUT_MAX_COST].astype(np.float64),
        infeasible=out[:, reduce.OUT_INFEASIBLE].astype(np.int64),
        collided=out[:, reduce.OUT_COLLIDED].astype(np.int64),
        all_infeasible=out[:, reduce.OUT_STATUS] != 0.0,
    )


# Per-environment parameters of a batch (the other MPPIConfig fields are shared by its environments).
PER_ENV_FIELDS = ("seed", "temperature", "noise_std", "state_weights", "terminal_weights", "smoothing",
                  "temperature_mode", "target_ess", "noise_correlation")
_OBSTACLE_BYTES = 32  # kernels/costs.py Obstacle: kind, p1, p2, radius
_STRUCT_BYTES = 256  # the per-environment Sampling and CostWeights structs, rounded up


def terminal_weights_for(state_weights) -> tuple:
    """The default terminal weights of stage weights Q (10): 100 x its pose part, zero on velocity."""
    return tuple(100.0 * float(w) for w in state_weights[:4]) + (0.0,) * 6


def vehicle_state_weights(vehicle: Vehicle, weights=PAPER_STATE_WEIGHTS) -> tuple:
    """Stage weights Q (10) for ``vehicle``: ``weights`` (tuned for the RexROV2) with the position and
    linear-velocity weights divided by s^2, s = hull length / :data:`REFERENCE_LENGTH` (2.6 m), so
    that the cost counts errors in vehicle lengths as it does for the RexROV2 (s = 1: unchanged)."""
    if not isinstance(vehicle, Vehicle):
        raise TypeError(f"vehicle must be a warp_mppi.vehicles.Vehicle, got {type(vehicle).__name__}")
    q = checks.vector("weights", weights, 10, low=0.0).astype(float)
    scale = float(vehicle.hull.size[0]) / REFERENCE_LENGTH
    q[[0, 1, 2, 4, 5, 6]] /= scale**2
    return tuple(float(v) for v in q)


def default_state_weights(config: MPPIConfig, vehicle: Vehicle) -> tuple:
    """(10,) the stage weights a controller of ``config`` uses with ``vehicle``: the config's, else
    :func:`vehicle_state_weights` of the vehicle."""
    return config.state_weights if config.state_weights is not None else vehicle_state_weights(vehicle)


def default_terminal_weights(config: MPPIConfig, vehicle: Vehicle) -> tuple:
    """(10,) the terminal weights a controller of ``config`` uses with ``vehicle``: the config's, else
    100 x the pose part of :func:`default_state_weights`."""
    if config.terminal_weights is not None:
        return config.terminal_weights
    return terminal_weights_for(default_state_weights(config, vehicle))


def default_noise_std(config: MPPIConfig, vehicle: Vehicle) -> np.ndarray:
    """The action noise std a controller of ``config`` uses with ``vehicle``: (6,) in the wrench space,
    (n,) per thruster in the thruster space; the config's, else the vehicle file's recommendation (in
    the thruster space the same exploration: :func:`thruster_noise_scale` times its mean), else
    :data:`DEFAULT_NOISE_STD` (the same way)."""
    if config.action_space == "wrench":
        std = (config.noise_std if config.noise_std is not None
               else vehicle.noise_std if vehicle.noise_std is not None else DEFAULT_NOISE_STD)  # fmt: skip
        return np.broadcast_to(np.array(std, dtype=float), (6,)).copy()
    n = vehicle.thrusters.count if vehicle.thrusters is not None else 0
    if config.noise_std is not None:
        if len(config.noise_std) not in (1, n):
            raise ValueError(f"noise_std must have one value or one per thruster ({n} for {vehicle.name}), "
                             f"got {len(config.noise_std)}")  # fmt: skip
        std = config.noise_std
    else:
        wrench = float(np.mean(vehicle.noise_std)) if vehicle.noise_std is not None else DEFAULT_NOISE_STD
        limits = np.array(config.action_limits if config.action_limits is not None else vehicle.action_limits)
        std = wrench * thruster_noise_scale(vehicle, limits)
    return np.broadcast_to(np.array(std, dtype=float), (n,)).copy()


def thruster_noise_scale(vehicle: Vehicle, action_limits) -> float:
    """The factor c that gives per-thruster noise c sigma about the wrench noise sigma of the wrench
    space: the median over the actuated axes a of L_a / sqrt(sum_i (B_ai r_i)^2), with L_a the action
    limit and r_i thruster i's range (the larger of max_thrust, |min_thrust|), i.e. independent noise
    of std c sigma r_i on every thruster moves each axis about as much as noise of std sigma L_a on the
    wrench (BlueROV2 Heavy: 2.0; RexROV2: 0.98)."""
    thr = vehicle.thrusters
    spread = np.sqrt(((thr.allocation_matrix * np.maximum(thr.max_thrust, -thr.min_thrust)) ** 2).sum(axis=1))
    limits = np.asarray(action_limits, dtype=float)
    axes = (limits > 0.0) & (spread > 0.0)
    return float(np.median(limits[axes] / spread[axes]))


def bytes_per_env(config: MPPIConfig) -> int:
    """Device memory (bytes) that one environment of a batch with ``config`` takes: the K x T noise
    and the per-sample costs, weights and flags, the stored rollouts with ``store_rollouts``, the
    plan, the obstacle buffer and the small per-environment rows."""
    if not isinstance(config, MPPIConfig):
        raise TypeError(f"config must be an MPPIConfig, got {type(config).__name__}")
    K, T = config.samples, config.horizon
    slots = thrusters.MAX_SLOTS if config.action_space == "thrusters" else 1  # an upper bound
    per_sample = T * 24 * slots + 12 + (12 * (T + 1) if config.store_rollouts else 0)
    rows = 24 * (3 * T + 2) + 52 * (T + 4) + 4 * reduce.OUT_SIZE * 2 + _STRUCT_BYTES
    reference = 52 * T + 20 * config.max_reference_points + 24  # the per-step reference and the polyline
    return K * per_sample + rows + reference + _OBSTACLE_BYTES * config.max_obstacles


# the per-environment scalars of kernels.reference.ReferenceTrack
_TRACK_SCALARS = (("kind", int), ("count", int), ("speed", float), ("window", float), ("progress", float),
                  ("segment", int), ("anchor", float), ("anchor_segment", int))  # fmt: skip


class _Rows:
    """A per-environment device array written from the host without allocating: on the CPU the
    device array's own memory, on CUDA a pinned host copy from which the written rows are copied."""

    def __init__(self, n: int, dtype, width: int, device: wp.Device):
        self.array = wp.zeros(n, dtype=dtype, device=device)
        self.host = wp.zeros(n, dtype=dtype, device="cpu", pinned=True) if device.is_cuda else self.array
        self.view = self.host.numpy().view(np.int32 if dtype is int else np.float32).reshape(n, width)
        self.device = device

    def write(self, rows: Sequence[int], values: np.ndarray) -> None:
        """Rows ``rows`` <- ``values`` (len(rows), width)."""
        self.view[rows] = values
        if self.device.is_cuda:
            if len(rows) == len(self.view):
                wp.copy(self.array, self.host)
            else:
                for r in rows:
                    wp.copy(self.array, self.host, dest_offset=r, src_offset=r, count=1)

    def read(self) -> np.ndarray:
        """(n, width) float64 from the device."""
        return self.array.numpy().view(np.float32).reshape(self.view.shape).astype(np.float64)


def _env_rows(name: str, value, n: int, width: int | None, *, low: float | None, strict: bool = False,
              high: float | None = None) -> np.ndarray:  # fmt: skip
    """A per-environment parameter: shape (n,) (``width`` None) or (n, width), or (n,) broadcast along
    each row; numbers (never booleans or text), finite, >= low (> low with ``strict``) and <= high;
    errors name the first bad row."""
    checks.no_text_or_bools(name, value)
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be an array of numbers, one row per environment") from exc
    want = f"({n},)" if width is None else f"({n},) or ({n}, {width})"
    if a.ndim == 0 or a.shape[0] != n or (width is None and a.ndim != 1) or a.ndim > 2 or (a.ndim == 2 and a.shape[1] != width):
        raise ValueError(f"{name} must have shape {want} for {n} environments, got {a.shape}")
    if width is not None and a.ndim == 1:
        a = np.repeat(a[:, None], width, axis=1)
    if not np.all(np.isfinite(a)):
        bad = int(np.argwhere(~np.isfinite(a))[0][0])
        raise ValueError(f"{name}[{bad}] must be finite, got {a[bad].tolist()}")
    if low is not None and np.any(a <= low if strict else a < low):
        bad = int(np.argwhere(a <= low if strict else a < low)[0][0])
        raise ValueError(f"{name}[{bad}] must be {'>' if strict else '>='} {low:g}, got {a[bad].tolist()}")
    if high is not None and np.any(a > high):
        bad = int(np.argwhere(a > high)[0][0])
        raise ValueError(f"{name}[{bad}] must be <= {high:g}, got {a[bad].tolist()}")
    return a


def _run_all(launches: Sequence[wp.Launch]):
    """A function that replays ``launches`` in turn."""

    def run():
        for launch in launches:
            launch.launch()

    return run


def _is_per_env(obstacles) -> bool:
    """Whether ``obstacles`` is a sequence of per-environment sequences (not of shapes)."""
    if isinstance(obstacles, (str, bytes, dict)):
        return False
    try:
        items = list(obstacles)
    except TypeError:
        return False
    return bool(items) and all(not hasattr(o, "pack") for o in items)


class _MPPIBase:
    """The buffers and launches of E MPPI controllers (one implementation for :class:`MPPIController`,
    E = 1, and :class:`MPPIBatch`): every per-environment device array has a leading dimension E."""

    def _setup(self, config: MPPIConfig, vehicle: Vehicle, goals: np.ndarray, obstacles: list, *, current,
               seeds, temperature, noise_std, state_weights, terminal_weights, smoothing, seafloor=None,
               altitude=None, target_ess=None, noise_correlation=None) -> None:  # fmt: skip
        """Validate the shared and per-environment parameters and allocate everything (``goals`` (E, 13),
        ``obstacles`` one sequence of shapes per environment, the shared ``seafloor``, ``altitude`` None
        or (E,) with NaN for none); per-environment parameters are None or arrays with a leading E."""
        if not isinstance(config, MPPIConfig):
            raise TypeError(f"config must be an MPPIConfig, got {type(config).__name__}")
        if not isinstance(vehicle, Vehicle):
            raise TypeError(f"vehicle must be a warp_mppi.vehicles.Vehicle, got {type(vehicle).__name__}")
        self.config = cfg = config
        self.vehicle = vehicle
        self.n_envs = E = len(goals)
        self.device = dev = resolve_device(cfg.device)
        self.seafloor = check_seafloor(seafloor)
        self._altitudes = altitudes = check_altitudes(altitude, E, self.seafloor)
        self._model = pack_vehicle(vehicle)
        K, T = cfg.samples, cfg.horizon
        if dev.is_cuda and T + 1 > 1024:
            raise ValueError(f"horizon must be <= 1023 on CUDA (one block smooths the plan), got {T}")
        limits = np.array(cfg.action_limits if cfg.action_limits is not None else vehicle.action_limits, dtype=float)
        self.action_limits = limits
        thr = vehicle.thrusters
        self.thruster_count = n_thr = thr.count if thr is not None else 0
        if cfg.action_space == "thrusters" and n_thr == 0:
            raise ValueError(f"action_space='thrusters' needs a vehicle with thrusters; {vehicle.name} has none")
        if cfg.estimate_thruster_health and n_thr == 0:
            raise ValueError(f"estimate_thruster_health=True needs a vehicle with thrusters; {vehicle.name} has none")
        # thruster space: S six-vectors per plan step (kernels/thrusters.py); 0 in the wrench space
        self._slots = -(-n_thr // 6) if cfg.action_space == "thrusters" else 0
        self._per_step = S = max(self._slots, 1)
        self._action_width = A = n_thr if self._slots else 6
        # per-environment parameters: the config's unless given
        self._seeds = (np.full(E, cfg.seed, dtype=np.int64) if seeds is None
                       else _env_rows("seeds", seeds, E, None, low=0.0, high=2**31 - 1))  # fmt: skip
        if np.any(self._seeds != np.round(self._seeds)):
            bad = int(np.argmax(self._seeds != np.round(self._seeds)))
            raise ValueError(f"seeds[{bad}] must be an integer in [0, 2^31 - 1], got {self._seeds[bad]!r}")
        self._seeds = self._seeds.astype(np.int64)
        self._temperature = (np.full(E, cfg.temperature) if temperature is None
                             else _env_rows("temperature", temperature, E, None, low=MIN_TEMPERATURE,
                                            high=MAX_TEMPERATURE))  # MPPIConfig's range  # fmt: skip
        self._noise_std = (np.tile(default_noise_std(cfg, vehicle), (E, 1)) if noise_std is None
                           else _env_rows("noise_std", noise_std, E, A, low=0.0, strict=True,
                                          high=float(np.finfo(np.float32).max)))  # fmt: skip
        self._state_weights = (np.tile(np.array(default_state_weights(cfg, vehicle)), (E, 1)) if state_weights is None
                               else _env_rows("state_weights", state_weights, E, 10, low=0.0))  # fmt: skip
        if terminal_weights is None:
            terminal_weights = (np.tile(np.array(default_terminal_weights(cfg, vehicle)), (E, 1)) if state_weights is None
                                else np.hstack([100.0 * self._state_weights[:, :4], np.zeros((E, 6))]))  # fmt: skip
        self._terminal_weights = _env_rows("terminal_weights", terminal_weights, E, 10, low=0.0)
        if smoothing is None:
            smoothing = [cfg.smoothing] * E
        elif len(smoothing) != E:
            raise ValueError(f"smoothing must have one entry per environment ({E}), got {len(smoothing)}")
        self._smoothing = [check_smoothing(f"smoothing[{e}]", v, T) for e, v in enumerate(smoothing)]
        default_target = cfg.target_ess if cfg.temperature_mode == "ess" else 0.0
        self._target_ess = (np.full(E, default_target) if target_ess is None
                            else _env_rows("target_ess", target_ess, E, None, low=0.0, high=1.0))  # 0: fixed  # fmt: skip
        self._noise_correlation = (np.tile(np.broadcast_to(np.array(cfg.noise_correlation, dtype=float), (6,)), (E, 1))
                                   if noise_correlation is None
                                   else _env_rows("noise_correlation", noise_correlation, E, 6, low=0.0,
                                                  high=MAX_CORRELATION))  # fmt: skip
        if self._slots > 0 and np.any(self._noise_correlation != 0.0):
            raise ValueError("noise_correlation must be 0 with action_space='thrusters' (coloured noise is drawn in the "
                             "wrench space only)")  # fmt: skip
        if cfg.collision_body == "point":
            body = np.array([[0.0, 0.0, 0.0, cfg.vehicle_radius]])
        else:
            body = np.array([[*s.center, s.radius] for s in vehicle.collision_spheres])
        self.collision_margin = (cfg.collision_margin if cfg.collision_margin is not None
                                 else COLLISION_MARGIN_FRACTION * float(vehicle.hull.size[0]))  # fmt: skip
        body[:, 3] += self.collision_margin
        self.collision_spheres = body  # (n, 4): centre (m, body FLU), radius (m) with the margin

        method = integrator_id(cfg.integrator)
        weights, samplings = [], []
        for e in range(E):
            w = kcosts.CostWeights()
            q, qt = self._state_weights[e], self._terminal_weights[e]
            w.stage_position, w.stage_angle, w.stage_twist = wp.vec3(*q[:3]), q[3], wp.spatial_vector(*q[4:])
            w.terminal_position, w.terminal_angle = wp.vec3(*qt[:3]), qt[3]
            w.terminal_twist = wp.spatial_vector(*qt[4:])
            w.braking_force = wp.vec3(*limits[:3])
            w.braking = cfg.terminal_braking
            w.stage_tilt = cfg.tilt_weight
            weights.append(w)
            std = self._noise_std[e] if not self._slots else np.ones(6)  # thruster space: action_std below
            sp = rollout.Sampling()
            sp.noise_std = wp.spatial_vector(*std)
            sp.control_weight = wp.spatial_vector(*(self._temperature[e] / std**2 if cfg.control_cost and not self._slots
                                                    else np.zeros(6)))  # fmt: skip
            sp.action_scale = wp.spatial_vector(*limits)
            sp.dt = cfg.dt
            sp.method = method
            sp.noise_correlation = wp.spatial_vector(*self._noise_correlation[e])
            sp.noise_innovation = wp.spatial_vector(*np.sqrt(1.0 - self._noise_correlation[e] ** 2))
            samplings.append(sp)
        self._action_scale = wp.spatial_vector(*limits)
        bound = limits if cfg.disturbance_bound is None else np.array(cfg.disturbance_bound)
        self._observer = observer(enabled=cfg.estimate_disturbance, time_constant=cfg.disturbance_time_constant,
                                  bound=bound, action_scale=limits, dt=cfg.dt, method=method, vehicle=vehicle,
                                  adapt=cfg.adapt_damping, adaptation_time_constant=cfg.adaptation_time_constant,
                                  fault_count=0 if self._slots else n_thr,
                                  quiet_time_constant=cfg.disturbance_quiet_time_constant)  # fmt: skip
        # one filter per distinct smoothing setting; environment e uses filters[filter_index[e]]
        settings = list(dict.fromkeys(self._smoothing))
        filters = np.stack([savgol_matrix(T + 1, *s) if s else np.eye(T + 1) for s in settings])
        filter_index = np.array([settings.index(s) for s in self._smoothing], dtype=np.int32)

        # Host staging: pinned on CUDA so the graph copies in and out; on CPU the device arrays are host.
        self._host_x0 = wp.zeros(E, dtype=dynamics.vec13, device="cpu", pinned=dev.is_cuda)
        self._host_out = wp.zeros((E, reduce.OUT_SIZE), dtype=float, device="cpu", pinned=dev.is_cuda)
        self._host_x0_np = self._host_x0.numpy().view(np.float32).reshape(E, 13)
        self._host_out_np = self._host_out.numpy()
        self._last_out = np.zeros((E, reduce.OUT_SIZE), dtype=np.float32)
        self._has_out = False
        with wp.ScopedDevice(dev):
            self._x0 = wp.zeros(E, dtype=dynamics.vec13) if dev.is_cuda else self._host_x0
            self._predict_x0 = _Rows(E, dynamics.vec13, 13, dev)
            self._predicted = wp.zeros((E, T + 1), dtype=dynamics.vec13)
            self._nominal = wp.zeros((E, T + 1), dtype=dynamics.vec13)  # the plan the rollouts linearise about
            self._goal = _Rows(E, dynamics.vec13, 13, dev)
            self._reference = wp.zeros((E, T), dtype=dynamics.vec13)  # the desired state after each step
            self._track = kref.ReferenceTrack()
            tr, P = self._track, cfg.max_reference_points
            tr.goal = self._goal.array
            tr.points, tr.station, tr.yaw = (wp.zeros((E, P), dtype=wp.vec3), wp.zeros((E, P), dtype=float),
                                             wp.zeros((E, P), dtype=float))  # fmt: skip
            # per-environment scalars, written from the host without allocating (set_goal may come every step)
            self._track_rows = {name: _Rows(E, dtype, 1, dev) for name, dtype in _TRACK_SCALARS}
            for name, rows in self._track_rows.items():
                setattr(tr, name, rows.array)
            tr.dt = cfg.dt
            self._plan = wp.zeros((E, T * S), dtype=wp.spatial_vector)  # step t's slot j at t S + j
            # CPU smoothing (CUDA too in the thruster space, whose smoothing is not the one-block kernel's)
            self._smoothed = (None if dev.is_cuda and not self._slots
                              else wp.zeros((E, (T + 1) * S), dtype=wp.spatial_vector))  # fmt: skip
            self._space = self._thruster_space(thr)
            std_slots, weight_slots = np.zeros((E, S * 6)), np.zeros((E, S * 6))
            if self._slots:
                std_slots[:, :A] = self._noise_std
                if cfg.control_cost:
                    weight_slots[:, :A] = self._temperature[:, None] / self._noise_std**2
            self._action_std = wp.array(std_slots.reshape(E, S, 6).astype(np.float32), dtype=wp.spatial_vector)
            self._action_weight = wp.array(weight_slots.reshape(E, S, 6).astype(np.float32), dtype=wp.spatial_vector)
            self._health = wp.ones((E, max(n_thr, 1)), dtype=float)  # per thruster, 1 = healthy
            # its host side, written without allocating: the array itself on the CPU, a pinned copy on CUDA
            self._health_host = (wp.ones((E, max(n_thr, 1)), dtype=float, device="cpu", pinned=True) if dev.is_cuda
                                 else self._health)  # fmt: skip
            self._health_view = self._health_host.numpy()
            # the pseudo-inverse of B diag(h) of each environment, for the tail "hover" (kernels/thrusters.py)
            pinv = np.linalg.pinv(thr.allocation_matrix) if self._slots else np.zeros((1, 6))
            self._hold_pinv = wp.array(np.tile(pinv, (E, 1, 1)).astype(np.float32), dtype=float)
            self._hold_pinv_host = (wp.empty_like(self._hold_pinv, device="cpu", pinned=True) if dev.is_cuda
                                    else self._hold_pinv)  # fmt: skip
            self._hold_pinv_view = self._hold_pinv_host.numpy()
            self._hold_thrusts = wp.zeros((E, S), dtype=wp.spatial_vector)
            self._seed = wp.zeros(E, dtype=int)
            self._current = _Rows(E, wp.vec3, 3, dev)
            self._disturbance = _Rows(E, wp.spatial_vector, 6, dev)
            self._hold = wp.zeros(E, dtype=wp.spatial_vector)  # normalised holding wrench (tail "hover")
            self._correction = wp.zeros(E, dtype=dynamics.ModelCorrection)  # the damping correction
            self._covariance = wp.zeros((E, 6), dtype=wp.mat22)  # its RLS covariance, per axis
            self._last_command = wp.zeros(E, dtype=wp.spatial_vector)  # the estimator's u_k-2 (N, N m)
            self._delivered = wp.zeros(E, dtype=wp.spatial_vector)  # the lagged wrench at the last measurement
            self._innovation = wp.zeros(E, dtype=estimate.InnovationStats)  # for the quiet gain
            self._previous = wp.zeros(E, dtype=dynamics.vec13)  # the observer's previous measurement
            self._previous_valid = wp.zeros(E, dtype=int)
            self._obstacles = wp.zeros((E, cfg.max_obstacles), dtype=kcosts.Obstacle)
            self._obstacle_count = wp.zeros(E, dtype=int)
            self._meshes = self._mesh_obstacles(obstacles, body)
            self._world = WorldBuffers(self.seafloor, dev, [m.grid for m in self._meshes])
            self._altitude = _Rows(E, float, 1, dev)
            self._body = wp.array(body.astype(np.float32), dtype=wp.vec4)
            self._weights = wp.array(weights, dtype=kcosts.CostWeights)
            self._weights_host = (wp.empty_like(self._weights, device="cpu", pinned=True) if dev.is_cuda
                                  else self._weights)  # fmt: skip
            if dev.is_cuda:
                wp.copy(self._weights_host, self._weights)
            self._weights_view = self._weights_host.numpy()
            # the smallest singular value of the healthy allocation (0 with fewer than six thrusters)
            self._full_sigma = (float(np.linalg.svd(thr.allocation_matrix, compute_uv=False)[5])
                                if self._slots and n_thr >= 6 else 0.0)  # fmt: skip
            self._sampling = wp.array(samplings, dtype=rollout.Sampling)
            self._temperatures = wp.array(self._temperature.astype(np.float32), dtype=float)  # "ess": per command
            self._targets = wp.array(self._target_ess.astype(np.float32), dtype=float)
            self._costs = wp.zeros((E, K), dtype=float)
            self._sample_weights = wp.zeros((E, K), dtype=float)
            self._collided = wp.zeros((E, K), dtype=int)
            self._escape = wp.zeros((E, K), dtype=float)
            self._noise = wp.zeros((E, T * S, K), dtype=wp.spatial_vector)
            shape = (E, K, T + 1) if cfg.store_rollouts else (1, 1, 1)
            self._positions = wp.zeros(shape, dtype=wp.vec3)
            self._out = wp.zeros((E, reduce.OUT_SIZE), dtype=float) if dev.is_cuda else self._host_out
            self._filters = wp.array(filters.astype(np.float32), dtype=float)
            self._filter_index = wp.array(filter_index, dtype=int)
        self._tail = int({"zeros": reduce.TAIL_ZEROS, "hold": reduce.TAIL_HOLD, "hover": reduce.TAIL_HOVER}[cfg.tail])
        # CUDA: E K threads may be few for a GPU; smaller blocks spread them over more multiprocessors.
        self._rollout_block = 256
        if dev.is_cuda:
            per_sm = E * K // max(1, dev.sm_count)
            self._rollout_block = int(min(256, max(32, 2 ** int(np.log2(max(per_sm, 1))))))
        # CPU: slices of the E K samples rolled out concurrently; the first slice runs on the calling thread.
        # The lanes kernel's unit is a group of LANES samples of one environment: its slices are of the
        # E ceil(K / LANES) groups.
        self._lanes = not dev.is_cuda and cfg.cpu_rollout == "lanes"
        self._lanes_key = (method, self._model.diagonal, self._model.damping_diagonal)
        follow = int(self.seafloor is not None)  # the altitude rule (a NaN altitude keeps the reference's depth)
        if self._lanes:  # one per current_flag
            n_space = self.thruster_count if self._slots else 0
            self._lanes_kernels = [rollout_lanes.rollout_lanes_kernel(*self._lanes_key, f, follow, n_space) for f in (0, 1)]
        units = E * rollout_lanes.groups(K) if self._lanes else E * K
        threads = cfg.threads if cfg.threads is not None else max(1, min(os.cpu_count() or 1, E * K // 500, 8))
        bounds = np.linspace(0, units, (1 if dev.is_cuda else min(threads, units)) + 1).astype(int)
        self._slices = [(int(a), int(b - a)) for a, b in zip(bounds[:-1], bounds[1:])]
        self._pool = (
            concurrent.futures.ThreadPoolExecutor(len(self._slices) - 1, thread_name_prefix="warp-mppi-rollout")
            if len(self._slices) > 1
            else None
        )
        self._goal_states = np.zeros((E, 13))
        self._references: list = [None] * E  # a Path or Trajectory per environment, None for a goal
        self._obstacle_items: list[tuple] = [()] * E
        self._goal_in_obstacle = np.zeros(E, dtype=bool)
        self._warned = np.zeros(E, dtype=bool)
        everyone = list(range(E))
        for e in everyone:
            self._write_goal(e, goals[e], check=False)
            self._write_obstacles(e, obstacles[e])
        if current is not None:
            self._current.write(everyone, current)
        self._write_altitudes(everyone, altitudes)
        args = self._rollout_args = rollout.RolloutInputs()
        args.model, args.weights, args.sampling, args.x0 = self._model, self._weights, self._sampling, self._x0
        args.reference, args.plan, args.seed, args.current = self._reference, self._plan, self._seed, self._current.array
        args.disturbance, args.obstacles, args.obstacle_count = self._disturbance.array, self._obstacles, self._obstacle_count
        args.correction = self._correction
        args.body, args.store_positions = self._body, int(cfg.store_rollouts)
        args.costs, args.noise, args.collided = self._costs, self._noise, self._collided
        args.escape, args.positions = self._escape, self._positions
        args.world, args.altitude = self._world.world, self._altitude.array
        args.slots, args.thrusters, args.health = self._slots, self._space, self._health
        args.action_std, args.action_weight = self._action_std, self._action_weight
        args.nominal = self._nominal
        self._health_estimator = (ThrusterHealthEstimator(vehicle, E, cfg.dt, cfg.integrator,
                                                          time_constant=cfg.health_time_constant)
                                  if cfg.estimate_thruster_health else None)  # fmt: skip
        self._recorded = None  # the CPU launches, recorded by the first command
        # Load (compile) every kernel once with a complete command, then start from a clean state;
        # on CUDA the same launches are then captured as one graph that command() replays.
        self._launch_all(concurrent=False)  # one thread loads the module
        self._reset(everyone)
        self._graph = None
        if dev.is_cuda and cfg.cuda_graph:
            with wp.ScopedCapture(device=dev) as capture:
                self._launch_all()
            self._graph = capture.graph

    def _thruster_space(self, thr) -> thrusters.ThrusterSpace:
        """The prediction model's thrusters for the kernels (an empty one for a vehicle without)."""
        space = thrusters.ThrusterSpace()
        space.count = thr.count if thr is not None and self._slots else 0
        space.allocation = wp.array((thr.allocation_matrix if space.count else np.zeros((6, 1))).astype(np.float32),
                                    dtype=float)  # fmt: skip
        space.max_thrust = wp.array((thr.max_thrust if space.count else np.ones(1)).astype(np.float32), dtype=float)
        space.min_thrust = wp.array((thr.min_thrust if space.count else -np.ones(1)).astype(np.float32), dtype=float)
        return space

    def _write_health(self, rows: Sequence[int], health) -> None:
        """Thruster health (len(rows), n) in [0, 1] of ``rows`` into the device array the rollouts read."""
        if self.thruster_count == 0:
            raise ValueError(f"thruster health needs a vehicle with thrusters; {self.vehicle.name} has none")
        h = checks.finite_array("health", health, self.thruster_count)
        if h.shape[0] != len(rows):
            raise ValueError(f"health must have {len(rows)} row(s) of {self.thruster_count} values, got {np.shape(health)}")
        if np.any((h < 0.0) | (h > 1.0)):
            bad = np.argwhere((h < 0.0) | (h > 1.0))[0]
            raise ValueError(f"health must lie in [0, 1] (1 healthy, 0 failed); thruster {int(bad[1])} is {h[tuple(bad)]:g}")
        self._health_view[rows, : self.thruster_count] = h
        if self._slots:
            b = self.vehicle.thrusters.allocation_matrix
            for r, e in enumerate(rows):
                # one SVD of B diag(h): its pseudo-inverse (as np.linalg.pinv) and its smallest singular value
                u, sv, vt = np.linalg.svd(b * h[r], full_matrices=False)
                keep = sv > 1e-15 * sv[0]
                self._hold_pinv_view[e] = (vt[keep].T / sv[keep]) @ u[:, keep].T
                self._scale_attitude_weights(e, sv[5] if len(sv) > 5 else 0.0)
        braking = self.config.terminal_braking
        if braking > 0.0:  # the stopping distance brakes with the action limits, which a lost thruster no longer gives
            self._weights_view["braking"][rows] = np.where(h.min(axis=1) < FAULT_HEALTH, 0.0, braking)
        if self.device.is_cuda:
            with _LOCK:  # never during a graph capture
                wp.copy(self._health, self._health_host)
                wp.copy(self._hold_pinv, self._hold_pinv_host)
                if self._slots or braking > 0.0:
                    wp.copy(self._weights, self._weights_host)

    def _scale_attitude_weights(self, e: int, sigma: float) -> None:
        """The attitude weights of environment ``e`` whose allocation with the health has the smallest
        singular value ``sigma``: see ``MPPIConfig.underactuated_attitude_scale``."""
        full = self._full_sigma
        rho = sigma / full if full > 0.0 else 1.0
        s = self.config.underactuated_attitude_scale
        factor = s + (1.0 - s) * min(1.0, rho / FULL_AUTHORITY_RATIO)
        self._weights_view["stage_angle"][e] = factor * self._state_weights[e][3]
        self._weights_view["terminal_angle"][e] = factor * self._terminal_weights[e][3]

    def _estimate_health(self, rows: Sequence[int], states: np.ndarray) -> None:
        """With ``estimate_thruster_health``: update the estimate of ``rows`` from their measured
        ``states`` and the thrusts of their last command, and plan with it."""
        est = self._health_estimator
        if est is None:
            return
        f = None
        if self._has_out:
            thr = self.vehicle.thrusters
            if self._slots:
                f = self._last_out[rows, reduce.OUT_THRUST : reduce.OUT_THRUST + self.thruster_count].astype(np.float64)
                f = np.clip(np.where(np.isfinite(f), f, 0.0), thr.min_thrust, thr.max_thrust)
            else:  # the wrench space: the thrusts of the command's clipped pseudo-inverse allocation
                f = thr.allocate(self._last_out[rows, reduce.OUT_COMMAND : reduce.OUT_COMMAND + 6].astype(np.float64))
        self._write_health(rows, est.update(rows, states, f))

    def _thrust_plan(self) -> np.ndarray:
        """(E, T, n) thrusts (N) of the plan (thruster space)."""
        E, T, n = self.n_envs, self.config.horizon, self.thruster_count
        a = np.clip(self._plan.numpy().astype(np.float64).reshape(E, T, -1)[:, :, :n], -1.0, 1.0)
        thr = self.vehicle.thrusters
        return np.where(a > 0.0, a * thr.max_thrust, -a * thr.min_thrust)

    # -- per-environment inputs ------------------------------------------------------------------

    def _label(self, env: int) -> str:
        return "MPPI" if self.n_envs == 1 else f"MPPI environment {env}"

    def _write_goal(self, env: int, goal, *, check: bool = True) -> None:
        g = checks.goal(goal)
        self._goal.write([env], g[None])
        self._goal_states[env] = g
        self._references[env] = None
        self._track_rows["kind"].write([env], [[kref.GOAL]])
        if check:
            self._check_goal_clear(env)

    def _write_reference(self, env: int, ref: Path | Trajectory) -> None:
        """Follow ``ref`` from the next command: its polyline into row ``env`` of the track buffers,
        the progress (or clock) restarted; the goal becomes its end point at rest."""
        pts, station, yaws = ref.polyline, ref.station, ref.yaws if isinstance(ref, Path) else ref.yaws_rad
        P = self.config.max_reference_points
        if len(pts) > P:
            raise ValueError(f"the {type(ref).__name__.lower()} has {len(pts)} polyline points (with rounded corners); "
                             f"MPPIConfig.max_reference_points = {P} holds at most {P}")  # fmt: skip
        tr = self._track
        pad = lambda a: np.concatenate([a, np.repeat(a[-1:], P - len(a), axis=0)]).astype(np.float32)  # noqa: E731
        wp.copy(tr.points[env], wp.array(pad(pts), dtype=wp.vec3, device="cpu"))
        wp.copy(tr.station[env], wp.array(pad(station), dtype=float, device="cpu"))
        wp.copy(tr.yaw[env], wp.array(pad(yaws), dtype=float, device="cpu"))
        is_path = isinstance(ref, Path)
        window = ref.window(self.vehicle.hull.size[0]) if is_path else 0.0
        self._write_track([env], count=len(pts), speed=ref.speed if is_path else 0.0, window=window)
        self._write_track([env], progress=0.0, segment=0, anchor=-1.0)
        g = end_state(ref)
        self._goal.write([env], g[None])
        self._goal_states[env] = g
        self._references[env] = ref
        self._write_track([env], kind=kref.PATH if is_path else kref.TRAJECTORY)
        self._check_goal_clear(env)

    def _write_track(self, rows: Sequence[int], **values) -> None:
        """Per-environment scalars of the reference track (``kind=``, ``progress=``, ...) of ``rows``."""
        for name, value in values.items():
            self._track_rows[name].write(rows, np.full((len(rows), 1), value))

    def _mesh_obstacles(self, obstacles: list, body: np.ndarray) -> tuple:
        """The mesh obstacles, the same for every environment (their grids are shared), each grid
        padded by at least the largest collision sphere (with its margin)."""
        per_env = [tuple(o for o in check_obstacles(items) if isinstance(o, MeshObstacle)) for items in obstacles]
        meshes = per_env[0]
        for e, m in enumerate(per_env):
            if len(m) != len(meshes) or any(a is not b for a, b in zip(m, meshes)):
                raise ValueError(f"obstacles of environment {e}: every environment must have the same mesh obstacles "
                                 "(their distance grids are shared); give analytic shapes per environment")  # fmt: skip
        reach = float(np.max(body[:, 3]))
        for m in meshes:
            if m.grid.padding < reach:
                raise ValueError(f"{m.source}: its distance grid is padded by {m.grid.padding:.3g} m, less than the "
                                 f"largest collision sphere with its margin ({reach:.3g} m); bake it with padding "
                                 f">= {reach:.3g}")  # fmt: skip
        return meshes

    def _write_obstacles(self, env: int, obstacles) -> None:
        items = check_obstacles(obstacles)
        meshes = tuple(o for o in items if isinstance(o, MeshObstacle))
        if len(meshes) != len(self._meshes) or any(a is not b for a, b in zip(meshes, self._meshes)):
            raise ValueError("mesh obstacles are fixed when the controller is built (their distance grids are on the "
                             "device); set_obstacles may change the analytic shapes only")  # fmt: skip
        shapes = tuple(o for o in items if not isinstance(o, MeshObstacle))
        wp.copy(self._obstacles[env], pack_obstacles(shapes, self.config.max_obstacles))
        wp.copy(self._obstacle_count, wp.array([len(shapes)], dtype=int, device="cpu"), dest_offset=env, count=1)
        self._obstacle_items[env] = items
        self._check_goal_clear(env)

    def _write_altitudes(self, rows: Sequence[int], altitudes: np.ndarray) -> None:
        """Hold ``altitudes`` (of the hull's bottom, NaN: none): the rollouts' altitude rule holds the
        reference point, :func:`~warp_mppi.terrain.hull_bottom_depth` higher."""
        self._altitudes[rows] = altitudes
        self._altitude.write(rows, (altitudes + hull_bottom_depth(self.vehicle.hull))[:, None])

    def _check_goal_clear(self, env: int) -> None:
        goal = self._goal_states[env]
        centres = goal[:3] + self.collision_spheres[:, :3] @ rotation_matrix(goal[3:7]).T
        gaps = clearance(self._obstacle_items[env], centres) - self.collision_spheres[:, 3]
        if self.seafloor is not None and not np.isfinite(self._altitudes[env]):  # an altitude replaces the goal's z
            gaps = np.minimum(gaps, self.seafloor.distance(centres) - self.collision_spheres[:, 3])
        self._goal_in_obstacle[env] = inside = bool(np.min(gaps) <= 0.0)
        if inside:
            warnings.warn(
                f"{self._label(env)}: the goal position {goal[:3].tolist()} puts the collision body inside an obstacle "
                f"or the seafloor (or within collision_margin = {self.collision_margin:g} m of one); the vehicle will "
                "stop at its boundary",
                RuntimeWarning,
                stacklevel=4,
            )

    def _reset(self, envs: Sequence[int]) -> None:
        """Zero the plans of ``envs``, restart their seeds and statistics (and estimates with
        ``estimate_disturbance``)."""
        rows = list(envs)
        if len(rows) == self.n_envs:
            self._plan.zero_()
            self._out.zero_()
            self._previous_valid.zero_()
            self._seed.assign(self._seeds.astype(np.int32))
            self._write_track(rows, progress=0.0, segment=0, anchor=-1.0)
            self._has_out = False
        else:
            for e in rows:
                self._plan[e].zero_()
                self._out[e].zero_()
                self._previous_valid[e : e + 1].zero_()
                self._seed[e : e + 1].assign(self._seeds[e : e + 1].astype(np.int32))
                self._write_track([e], progress=0.0, segment=0, anchor=-1.0)
        if self.config.estimate_disturbance:
            self._disturbance.write(rows, np.zeros((len(rows), 6)))
            for first, count in ([(0, self.n_envs)] if len(rows) == self.n_envs else [(e, 1) for e in rows]):
                wp.launch(estimate.reset_estimate_kernel, dim=count, inputs=[self._observer, first],
                          outputs=[self._correction, self._covariance, self._last_command, self._delivered,
                                   self._innovation], device=self.device)  # fmt: skip
        self._last_out[rows] = 0.0
        self._warned[rows] = False
        if self._health_estimator is not None:
            self._health_estimator.reset(rows)
            self._write_health(rows, np.ones((len(rows), self.thruster_count)))

    # -- optimisation ----------------------------------------------------------------------------

    def _launch_rollout(self, offset: int, count: int, record: bool = False, has_current: int = 0) -> wp.Launch | None:
        """Rollouts of samples offset ... offset + count - 1 of the E K; with the lanes driver of groups
        offset ... offset + count - 1 of the environments whose current_flag is ``has_current``."""
        inputs = [self._rollout_args, offset]
        if self._lanes:
            return wp.launch(self._lanes_kernels[has_current], dim=count, inputs=inputs, device=self.device, record_cmd=record)
        return wp.launch(
            rollout.rollout_kernel,
            dim=count,
            inputs=inputs,
            device=self.device,
            record_cmd=record,
            **({"block_dim": self._rollout_block} if self.device.is_cuda else {}),
        )  # fmt: skip

    def _launch_observe(self, record: bool = False) -> wp.Launch | None:
        return wp.launch(estimate.observe_kernel, dim=self.n_envs,
                         inputs=[self._model, self._observer, self._x0, self._current.array, self._out],
                         outputs=[self._previous, self._previous_valid, self._disturbance.array, self._correction,
                                  self._covariance, self._last_command, self._delivered, self._health,
                                  self._innovation, self._hold],
                         device=self.device, record_cmd=record)  # fmt: skip

    def _launch_nominal(self, record: bool = False) -> wp.Launch | None:
        """The noise-free plan from x0 (after the estimate: its disturbance and current): the twist about
        which each rollout step linearises the current's drag (kernels/dynamics.py twist_acceleration_about).
        On the CPU it is skipped while the model has no current (known or, with ``adapt_damping``,
        estimated); in the CUDA graph it always runs, as a current may be set after the capture."""
        return wp.launch(rollout.plan_rollout_kernel, dim=self.n_envs,
                         inputs=[self._model, self._sampling, self._x0, self._plan, self._current.array,
                                 self._disturbance.array, self._correction, self._space, self._health, self._slots, 0],
                         outputs=[self._nominal], device=self.device, record_cmd=record)  # fmt: skip

    def _launch_reference(self, record: bool = False) -> wp.Launch | None:
        return wp.launch(kref.reference_kernel, dim=self.n_envs, inputs=[self._track, self._x0],
                         outputs=[self._reference], device=self.device, record_cmd=record)  # fmt: skip

    def _launch_reduction(self, record: bool = False) -> list:
        """Weights, plan update, smoothing, shift and command (launched, or recorded and returned)."""
        cfg, dev, E, T = self.config, self.device, self.n_envs, self.config.horizon
        block = reduce.REDUCE_BLOCK if dev.is_cuda else 1  # a CPU block is one thread
        blocks = {"block_dim": block} if dev.is_cuda else {}  # one CPU build of the module serves all
        out = []
        if np.any(self._target_ess > 0.0):  # temperature_mode "ess": lambda for this command's costs first
            ess = reduce.ESS_BLOCK if dev.is_cuda else 1
            out.append(wp.launch(reduce.ess_temperature_kernel, dim=E * ess,
                                 inputs=[self._costs, self._targets, int(cfg.normalize_costs), ess],
                                 outputs=[self._temperatures], device=dev, record_cmd=record,
                                 **({"block_dim": ess} if dev.is_cuda else {})))  # fmt: skip
        out += [
            wp.launch(reduce.weights_kernel, dim=E * block,
                      inputs=[self._costs, self._collided, self._escape, self._temperatures, int(cfg.normalize_costs),
                              block],
                      outputs=[self._sample_weights, self._out], device=dev, record_cmd=record, **blocks),
            wp.launch(reduce.update_kernel, dim=E * T * self._per_step * block,
                      inputs=[self._sample_weights, self._noise, self._out, block], outputs=[self._plan],
                      device=dev, record_cmd=record, **blocks),
        ]  # fmt: skip
        S = self._per_step
        if self._slots:  # the holding wrench as thruster commands, for the tail "hover"
            out.append(wp.launch(thrusters.thruster_hold_kernel, dim=E,
                                 inputs=[self._space, self._hold, self._hold_pinv, self._action_scale, self._slots],
                                 outputs=[self._hold_thrusts], device=dev, record_cmd=record))  # fmt: skip
        if dev.is_cuda and not self._slots:  # one block per environment: the command, the shift and the next seed
            out.append(wp.launch(reduce.smooth_commit_block_kernel, dim=E * (T + 1), block_dim=T + 1,
                                 inputs=[self._filters, self._filter_index, self._tail, self._hold, self._action_scale],
                                 outputs=[self._plan, self._out, self._seed], device=dev, record_cmd=record))  # fmt: skip
        else:
            out.append(wp.launch(reduce.smooth_shift_kernel, dim=E * (T + 1) * S,
                                 inputs=[self._plan, self._filters, self._filter_index, self._tail, self._hold,
                                         self._slots, self._hold_thrusts],
                                 outputs=[self._smoothed], device=dev, record_cmd=record))  # fmt: skip
            out.append(wp.launch(reduce.commit_kernel, dim=E * T * S,
                                 inputs=[self._smoothed, self._action_scale, self._slots, self._space, self._health],
                                 outputs=[self._plan, self._out, self._seed], device=dev, record_cmd=record))  # fmt: skip
        return out

    def _launch_all(self, concurrent: bool = True) -> None:
        """One command's launches. CUDA: launched (captured into a graph by ``_setup``). CPU: recorded
        once as wp.Launch objects (every buffer they name lives as long as the controller) and
        replayed; the rollout slices run concurrently, the first on the calling thread."""
        if self.device.is_cuda:
            wp.copy(self._x0, self._host_x0)
            self._launch_observe()
            self._launch_reference()
            self._launch_nominal()
            for offset, count in self._slices:
                self._launch_rollout(offset, count)
            with _LOCK:  # the reduce kernels use tiles: one CPU launch at a time (see _LOCK)
                self._launch_reduction()
            wp.copy(self._host_out, self._out)
            return
        if self._recorded is None:  # recording loads (builds) the modules: with lanes both kernels
            per_flag = [[self._launch_rollout(*sl, record=True, has_current=f) for sl in self._slices]
                        for f in ((0, 1) if self._lanes else (0,))]  # fmt: skip
            rollouts = {(f,): [r.launch for r in launches] for f, launches in enumerate(per_flag)}
            if self._lanes:  # a batch with zero and non-zero currents: both kernels per slice
                rollouts[(0, 1)] = [_run_all(pair) for pair in zip(*per_flag)]
            self._recorded = (self._launch_observe(record=True), self._launch_reference(record=True),
                              self._launch_nominal(record=True), rollouts,
                              self._launch_reduction(record=True))  # fmt: skip
        observe, reference, nominal, rollouts, reduction = self._recorded
        flags = (0,)  # the scalar kernel: one launch per slice whatever the currents
        if self._lanes and self.config.adapt_damping:  # the estimated current lives on the device: both kernels
            flags = (0, 1)
        elif self._lanes:  # the lanes kernel of each current_flag of the environments (on the host: the array's memory)
            has = self._current.view.any(axis=1)
            flags = (0, 1) if has.any() and not has.all() else (int(has[0]),)
        slices = rollouts[flags]
        observe.launch()
        reference.launch()
        if self.config.adapt_damping or self._current.view.any():  # the rollouts read it only with a current
            nominal.launch()
        if self._pool is None or not concurrent:
            for run in slices:
                run()
        else:
            futures = [self._pool.submit(run) for run in slices[1:]]
            slices[0]()
            for f in futures:
                f.result()
        with _LOCK:  # the reduce kernels use tiles: one CPU launch at a time (see _LOCK)
            for r in reduction:
                r.launch()

    def _step(self) -> np.ndarray:
        """One command of every environment from the states in the host buffer; the (E, OUT_SIZE) out rows."""
        with _LOCK if self.device.is_cuda else _NO_LOCK:  # CUDA: never during another's graph capture
            if self._graph is not None:
                wp.capture_launch(self._graph)
            else:
                self._launch_all()
            if self.device.is_cuda:
                wp.synchronize_device(self.device)
        out = self._last_out
        np.copyto(out, self._host_out_np)
        self._has_out = True
        return out

    def _warn_infeasible(self, env: int, stacklevel: int) -> None:
        warnings.warn(
            f"{self._label(env)}: no sampled trajectory has a finite cost (all collide or overflow); "
            "steering by the samples that collide latest and least",
            RuntimeWarning,
            stacklevel=stacklevel + 1,
        )
        self._warned[env] = True

    # -- inspection ------------------------------------------------------------------------------

    @property
    def store_rollouts(self) -> bool:
        """Whether the sampled positions are kept (``config.store_rollouts``)."""
        return self.config.store_rollouts

    @_locked  # CUDA: never during another controller's graph capture
    def _predict_rows(self, envs: Sequence[int], states: np.ndarray, first: int, count: int) -> np.ndarray:
        self._predict_x0.write(envs, states)
        wp.launch(rollout.plan_rollout_kernel, dim=count,
                  inputs=[self._model, self._sampling, self._predict_x0.array, self._plan, self._current.array,
                          self._disturbance.array, self._correction, self._space, self._health, self._slots, first],
                  outputs=[self._predicted], device=self.device)  # fmt: skip
        return self._predicted.numpy()[first : first + count].astype(np.float64)

    def _model_corrections(self) -> np.ndarray:
        """(E, 2, 6) damping corrections (linear, quadratic) from the device."""
        c = self._correction.numpy()
        return np.stack([np.asarray(c["linear"], dtype=np.float64), np.asarray(c["quadratic"], dtype=np.float64)], axis=1)

    def _current_estimates(self) -> np.ndarray:
        """(E, 3) estimated currents (world, m/s) from the device."""
        return np.asarray(self._correction.numpy()["current"], dtype=np.float64).reshape(self.n_envs, 3)

    @staticmethod
    def _weights_of(w: np.ndarray) -> np.ndarray:
        """Normalised weights from the unnormalised ones (K,) or rows (E, K); zero where none is finite."""
        w = w.astype(np.float64)
        if w.ndim == 1:
            eta = float(np.sum(w))
            return w / eta if eta > 0.0 else w
        eta = np.sum(w, axis=1, keepdims=True)
        return np.divide(w, eta, out=np.zeros_like(w), where=eta > 0.0)

    def _positions_of(self, env: int, samples) -> np.ndarray:
        if not self.config.store_rollouts:
            raise RuntimeError("rollout positions are kept only with MPPIConfig(store_rollouts=True)")
        return self._positions.numpy()[env][samples].astype(np.float64)


class _EnvAccess:
    """The single-environment members (those of :class:`MPPIController`) of environment ``_index`` of
    the engine ``_engine``."""

    _engine: _MPPIBase
    _index: int

    # -- task ------------------------------------------------------------------------------------

    def set_goal(self, goal) -> None:
        """Change the desired state (13,); the plan is kept (warm start)."""
        self._engine._write_goal(self._index, goal)

    @property
    def goal(self) -> np.ndarray:
        """(13,) the goal state; with a path or trajectory its end point at rest (its end yaw)."""
        return self._engine._goal_states[self._index].copy()

    def set_path(self, path: Path) -> None:
        """Follow ``path`` (a :class:`~warp_mppi.reference.Path`) from its start, from the next command
        (the progress restarts at 0; the plan is kept); :meth:`set_goal` goes back to a goal."""
        if not isinstance(path, Path):
            raise TypeError(f"path must be a warp_mppi.reference.Path, got {type(path).__name__}")
        self._engine._write_reference(self._index, path)

    def set_trajectory(self, trajectory: Trajectory) -> None:
        """Track ``trajectory`` (a :class:`~warp_mppi.reference.Trajectory`); its clock starts at 0 at the
        next command and advances by ``config.dt`` per command."""
        if not isinstance(trajectory, Trajectory):
            raise TypeError(f"trajectory must be a warp_mppi.reference.Trajectory, got {type(trajectory).__name__}")
        self._engine._write_reference(self._index, trajectory)

    @property
    def reference(self) -> Path | Trajectory | None:
        """The path or trajectory followed, or None (a goal)."""
        return self._engine._references[self._index]

    @property
    def reference_progress(self) -> float:
        """With a path: the arc length (m) the vehicle has reached at the last command; with a
        trajectory: the time (s) of the next command's state; 0 for a goal."""
        return float(self._engine._track.progress.numpy()[self._index])

    @property
    def reference_states(self) -> np.ndarray:
        """(T, 13) the desired state after each horizon step of the last command."""
        return self._engine._reference.numpy()[self._index].astype(np.float64)

    @property
    def goal_in_obstacle(self) -> bool:
        """Whether the goal puts the collision body, with its ``collision_margin``, inside an obstacle (a
        RuntimeWarning said so)."""
        return bool(self._engine._goal_in_obstacle[self._index])

    def set_obstacles(self, obstacles) -> None:
        """Replace the obstacles (sequence of shapes, at most ``config.max_obstacles``)."""
        self._engine._write_obstacles(self._index, obstacles)

    @property
    def obstacles(self) -> tuple:
        """The obstacles (shapes) the rollouts avoid."""
        return self._engine._obstacle_items[self._index]

    def set_altitude(self, altitude) -> None:
        """Hold the hull's bottom ``altitude`` (m above the seafloor, > 0) from the next command, or
        the reference's depth (None); needs a seafloor."""
        self._engine._write_altitudes([self._index], check_altitudes(altitude, 1, self._engine.seafloor))

    @property
    def altitude(self) -> float | None:
        """The altitude (m, of the hull's bottom) held above the seafloor, None for the reference's depth."""
        a = float(self._engine._altitudes[self._index])
        return a if np.isfinite(a) else None

    def set_current(self, current) -> None:
        """The world-frame water current (3,) in m/s that the prediction model assumes from the next command."""
        c = checks.current(current)
        self._engine._current.write([self._index], c[None])

    def set_disturbance(self, wrench) -> None:
        """The generalised force (6,) the prediction model adds from the next command: a world-frame
        force (N) then a body-frame moment (N m). With ``estimate_disturbance`` it is the estimate's
        new starting value."""
        d = checks.wrench("disturbance", wrench)
        self._engine._disturbance.write([self._index], d[None])

    @property
    def disturbance(self) -> np.ndarray:
        """(6,) generalised force in the prediction model: world force (N), body moment (N m)."""
        return self._engine._disturbance.read()[self._index]

    @property
    def current(self) -> np.ndarray:
        """(3,) world-frame current (m/s) in the prediction model."""
        return self._engine._current.read()[self._index]

    @property
    def model_correction(self) -> np.ndarray:
        """(2, 6) the damping correction learnt online (``adapt_damping``), added to the diagonals of
        the model's damping in every rollout: row 0 linear (N/(m/s), N m/(rad/s)), row 1 quadratic
        (N/(m/s)^2, N m/(rad/s)^2), per axis x, y, z, roll, pitch, yaw. Zeros without adaptation.
        The constant part of the estimate is :attr:`disturbance`, the current :attr:`current_estimate`."""
        return self._engine._model_corrections()[self._index]

    @property
    def current_estimate(self) -> np.ndarray:
        """(3,) the world-frame water current (m/s, horizontal) learnt online (``adapt_damping``), added
        to :attr:`current` (the known one) in every rollout. Zeros without adaptation."""
        return self._engine._current_estimates()[self._index]

    # -- inspection ------------------------------------------------------------------------------

    @property
    def noise_std(self) -> np.ndarray:
        """(6,) the action noise std in use (normalised units)."""
        return self._engine._noise_std[self._index].copy()

    @property
    def state_weights(self) -> np.ndarray:
        """(10,) the stage weights Q in use (the config's, or resolved for the vehicle)."""
        return self._engine._state_weights[self._index].copy()

    @property
    def terminal_weights(self) -> np.ndarray:
        """(10,) the terminal weights in use."""
        return self._engine._terminal_weights[self._index].copy()

    @property
    def info(self) -> StepInfo | None:
        """Statistics of the last command, or None before the first."""
        eng = self._engine
        if not eng._has_out:
            return None
        return _info_of(eng._last_out[self._index : self._index + 1])[0]

    @property
    def plan(self) -> np.ndarray:
        """(T, 6) planned wrenches (N, N m) for the next T steps, after the shift; in the thruster
        space (T, n) planned thrusts (N)."""
        eng = self._engine
        if eng._slots:
            return eng._thrust_plan()[self._index]
        return eng._plan.numpy()[self._index].astype(np.float64) * eng.action_limits

    @property
    def action_space(self) -> str:
        """``config.action_space``: "wrench" or "thrusters"."""
        return self._engine.config.action_space

    @property
    def thruster_command(self) -> np.ndarray | None:
        """(n,) the thrusts (N) of the last command in the thruster space, each within its thruster's
        [min_thrust, max_thrust] (what the vehicle's thrusters are to be sent); None in the wrench space."""
        eng = self._engine
        if not eng._slots:
            return None
        f = eng._last_out[self._index, reduce.OUT_THRUST : reduce.OUT_THRUST + eng.thruster_count].astype(np.float64)
        thr = eng.vehicle.thrusters
        return np.clip(np.where(np.isfinite(f), f, 0.0), thr.min_thrust, thr.max_thrust)

    def set_thruster_health(self, health) -> None:
        """The health (n,) of each thruster in [0, 1] (1 healthy, 0 failed) that the rollouts assume
        from the next command: thruster i delivers health_i times its thrust. A device array: no new
        allocation or graph."""
        self._engine._write_health([self._index], np.atleast_2d(health))

    @property
    def thruster_health(self) -> np.ndarray:
        """(n,) the thruster health the rollouts assume: the one set, or the estimate with
        ``estimate_thruster_health``."""
        eng = self._engine
        return eng._health.numpy()[self._index, : eng.thruster_count].astype(np.float64)

    @property
    def thruster_health_observed(self) -> np.ndarray | None:
        """(n,) with ``estimate_thruster_health``: whether each thruster was commanded above 20 % of its
        range within the last 3 ``health_time_constant``; where False its estimate is held at its last
        value (a thruster not commanded since it failed cannot be observed). None without the estimate."""
        est = self._engine._health_estimator
        return None if est is None else est.observed[self._index].copy()

    def predict(self, state) -> np.ndarray:
        """(T+1, 13) states of the current plan integrated by the prediction model from ``state`` (13,)."""
        x = checks.state(state)
        return self._engine._predict_rows([self._index], x[None], self._index, 1)[0]

    @property
    def costs(self) -> np.ndarray:
        """(K,) rollout costs of the last command (+inf for collisions)."""
        return self._engine._costs.numpy()[self._index].astype(np.float64)

    @property
    def escape_costs(self) -> np.ndarray:
        """(K,) escape costs of the last command: for a sample that collides, 100 x the horizon steps
        lost to the collision plus the overlap (m) at the hit, what the plan is weighted by when no
        sample is collision-free; 0 for a sample that does not collide."""
        return self._engine._escape.numpy()[self._index].astype(np.float64)

    @property
    def applied_temperature(self) -> float:
        """lambda of the last command's softmin: ``config.temperature``, or with ``temperature_mode="ess"``
        the one adapted to the command's costs (with ``normalize_costs``, on the normalised costs)."""
        return float(self._engine._temperatures.numpy()[self._index])

    @property
    def weights(self) -> np.ndarray:
        """(K,) normalised sample weights of the last command (all 0 when no cost was finite)."""
        return self._engine._weights_of(self._engine._sample_weights.numpy()[self._index])

    @property
    def noise(self) -> np.ndarray:
        """(K, T, 6) normalised action noise of the last command; (K, T, n) in the thruster space."""
        eng = self._engine
        a = eng._noise.numpy()[self._index].astype(np.float64).transpose(1, 0, 2)  # (K, T P, 6)
        return a.reshape(a.shape[0], eng.config.horizon, -1)[:, :, : eng._action_width]

    @property
    def rollout_positions(self) -> np.ndarray:
        """(K, T+1, 3) sampled positions of the last command (needs ``config.store_rollouts``)."""
        return self.rollout_positions_of(slice(None))

    def rollout_positions_of(self, samples) -> np.ndarray:
        """(n, T+1, 3) sampled positions of the chosen ``samples`` (indices or a slice) of the last command."""
        return self._engine._positions_of(self._index, samples)


class MPPIController(_EnvAccess, _MPPIBase):
    """Model predictive path integral controller on Warp.

    Args:
        config: an :class:`MPPIConfig`.
        vehicle: the prediction model, e.g. ``rexrov2("controller")``; its action limits are used
            unless ``config.action_limits`` sets them, its collision spheres with
            ``config.collision_body="vehicle"``.
        goal: desired state (13,) [p (m); q xyzw; nu body (m/s, rad/s)].
        obstacles: sequence of :class:`~warp_mppi.obstacles.Shape` (at most ``config.max_obstacles``).
        current: world-frame current (3,) m/s known to the prediction model, or None.
        seafloor: a :class:`~warp_mppi.terrain.Seafloor` every collision sphere of every rollout is
            kept above (a sample that touches it collides), or None.
        altitude: with a seafloor, the height (m, > 0) of the hull's bottom above it (as a DVL at the
            bottom of the hull reads it, :func:`~warp_mppi.terrain.hull_bottom_depth`) that replaces
            the depth of the reference (goal, path or trajectory), evaluated per sample and step
            under the sampled position (terrain following); None keeps the reference's depth.

    ``goal_in_obstacle`` tells (and a RuntimeWarning says) when the goal lies inside an obstacle.
    ``collision_spheres`` (n, 4: centre in body FLU, radius, m) is the body the rollouts check, each
    radius including ``collision_margin`` (m, the config's or its default for this vehicle).

    Lifecycle: ``__init__`` validates and allocates every buffer, loads the kernels and, on CUDA,
    captures the whole command as one graph; :meth:`command` only launches (or replays the graph);
    :meth:`reset` zeroes the plan and restarts the seed; :meth:`set_goal`, :meth:`set_obstacles`,
    :meth:`set_current` and :meth:`set_disturbance` write device buffers that the next command reads.

    It is the one-environment case (E = 1) of the kernels and buffers of :class:`MPPIBatch`.
    """

    @_locked  # one construction at a time (default device, first launches, graph capture)
    def __init__(self, config: MPPIConfig, vehicle: Vehicle, goal, obstacles=(), *, current=None, seafloor=None,
                 altitude=None):  # fmt: skip
        self._engine, self._index = self, 0
        goal = checks.goal(goal)
        c = None if current is None else checks.current(current)[None]
        self._setup(config, vehicle, goal[None], [obstacles], current=c, seeds=None, temperature=None,
                    noise_std=None, state_weights=None, terminal_weights=None, smoothing=None, seafloor=seafloor,
                    altitude=altitude)  # fmt: skip

    def reset(self) -> None:
        """Zero the plan, restart the RNG at ``config.seed`` and clear the statistics; with
        ``estimate_disturbance`` the estimate restarts at zero."""
        self._reset([0])

    def command(self, state) -> np.ndarray:
        """One MPPI iteration from the measured ``state`` (13,); returns the body wrench (6,) in N, N m.

        The wrench is finite and within :attr:`action_limits`. A non-finite state raises ValueError.
        If no sample has a finite cost (all collide), the plan is updated by the escape costs instead
        (the samples that collide latest and least weigh most; ``kernels/reduce.py``), :attr:`info`
        reports ``all_infeasible`` and a RuntimeWarning is issued once.
        """
        x = np.asarray(state, dtype=np.float64)
        if x.shape != (13,) or not np.isfinite(x).all():  # the slow path explains what is wrong
            x = checks.state(state)
        qn = float(np.sqrt(x[3:7] @ x[3:7]))
        if qn < 1e-9:
            raise ValueError("state: quaternion (columns 3:7, xyzw) must be non-zero")
        self._estimate_health([0], x[None])
        row = self._host_x0_np[0]
        row[:] = x
        row[3:7] /= qn
        out = self._step()[0]
        if out[reduce.OUT_STATUS] != 0.0 and not self._warned[0]:
            self._warn_infeasible(0, stacklevel=2)
        u = out[:6].astype(np.float64)  # clipped on the device; the guard below costs a microsecond
        if not np.isfinite(u).all():
            u = np.zeros(6)
        return np.clip(u, -self.action_limits, self.action_limits)


class MPPIEnv(_EnvAccess):
    """Environment ``index`` of an :class:`MPPIBatch`, seen as one controller: its task setters and
    the inspection members of :class:`MPPIController` (it satisfies
    :class:`~warp_mppi.control.SamplingController`, so a :class:`~warp_mppi.record.Recorder` can log
    it). Commands come from :meth:`MPPIBatch.command`, for all environments at once."""

    def __init__(self, batch: MPPIBatch, index: int):
        self._engine = batch
        self._index = checks.integer("env", index, 0, batch.n_envs - 1)

    @property
    def index(self) -> int:
        return self._index

    @property
    def action_limits(self) -> np.ndarray:
        return self._engine.action_limits

    @property
    def config(self) -> MPPIConfig:
        return self._engine.config

    @property
    def store_rollouts(self) -> bool:
        return self._engine.config.store_rollouts


class MPPIBatch(_MPPIBase):
    """E independent MPPI controllers in one set of launches: one launch of each kernel covers all
    E x K samples, and on CUDA one graph covers the whole batched command.

    Each environment has its own goal, obstacles, current, disturbance estimate, plan and noise
    seed, and may have its own temperature, noise std, stage and terminal weights and smoothing;
    everything else (K, T, dt, the prediction model, the action limits, the integrator, the tail,
    the collision body, the device, ...) comes from ``config`` and is shared. Environment e with
    the same inputs gives the same numbers as an :class:`MPPIController` with environment e's
    parameters.

    Args:
        config: the shared :class:`MPPIConfig` (and the default of every per-environment parameter).
        vehicle: the prediction model (see :class:`MPPIController`).
        goals: (E, 13) desired states, one per environment (E >= 1).
        obstacles: shapes for every environment, or a sequence of E such sequences (at most
            ``config.max_obstacles`` each).
        current: (E, 3) world-frame currents (m/s), or None.
        seeds: (E,) noise seeds in [0, 2^31 - 1]; None: ``config.seed`` for all (common random numbers).
        temperature: (E,) lambda per environment (> 0), or None.
        noise_std: (E,) or (E, 6) action noise std per environment (normalised units, > 0), or None
            (the config's, else the vehicle's recommendation, as :class:`MPPIController`).
        state_weights: (E, 10) stage weights Q per environment (>= 0), or None.
        terminal_weights: (E, 10) terminal weights (>= 0); None: ``config.terminal_weights`` when
            ``state_weights`` is None, else 100 x the pose part of each row (as :class:`MPPIConfig`).
        smoothing: E entries of (window, order), "auto" or None, or None for ``config.smoothing``
            everywhere.
        seafloor: a :class:`~warp_mppi.terrain.Seafloor` shared by every environment, or None.
        altitude: with a seafloor, the hull bottom's height above it to hold (m, see
            :class:`MPPIController`): one value for all, (E,) values with None or NaN for
            environments that keep their depth, or None.
        target_ess: (E,) ESS target per environment (a fraction of K in (0, 1], the temperature
            adapted as ``temperature_mode="ess"``; 0: the fixed temperature), or None (the config's).
        noise_correlation: (E,) or (E, 6) noise correlation per environment (in [0, 0.999]), or None.

    :meth:`from_configs` builds a batch from one :class:`MPPIConfig` per environment. Arrays from
    the inspection members have a leading E; :meth:`env` gives one environment as an
    :class:`MPPIEnv`.
    """

    @_locked  # one construction at a time (default device, first launches, graph capture)
    def __init__(self, config: MPPIConfig, vehicle: Vehicle, goals, obstacles=(), *, current=None, seeds=None,
                 temperature=None, noise_std=None, state_weights=None, terminal_weights=None, smoothing=None,
                 seafloor=None, altitude=None, target_ess=None, noise_correlation=None):  # fmt: skip
        g = self._goal_rows(goals)
        E = len(g)
        if _is_per_env(obstacles):
            obstacles = list(obstacles)
            if len(obstacles) != E:
                raise ValueError(f"obstacles must hold one sequence per environment ({E}), got {len(obstacles)}")
        else:
            obstacles = [check_obstacles(obstacles)] * E
        c = None if current is None else self._rows_of("current", current, 3, E)
        self._setup(config, vehicle, g, obstacles, current=c, seeds=seeds, temperature=temperature,
                    noise_std=noise_std, state_weights=state_weights, terminal_weights=terminal_weights,
                    smoothing=smoothing, seafloor=seafloor, altitude=altitude, target_ess=target_ess,
                    noise_correlation=noise_correlation)  # fmt: skip

    @classmethod
    def from_configs(cls, configs: Sequence[MPPIConfig], vehicle: Vehicle, goals, obstacles=(), *,
                     current=None, seafloor=None, altitude=None) -> MPPIBatch:  # fmt: skip
        """A batch with one :class:`MPPIConfig` per environment: they must agree in every field but
        :data:`PER_ENV_FIELDS` (seed, temperature, noise_std, state_weights, terminal_weights,
        smoothing, temperature_mode, target_ess, noise_correlation); ValueError naming the first
        field that differs."""
        configs = list(configs)
        if not configs:
            raise ValueError("configs must hold at least one MPPIConfig (E = 0 environments)")
        for i, c in enumerate(configs):
            if not isinstance(c, MPPIConfig):
                raise TypeError(f"configs[{i}] must be an MPPIConfig, got {type(c).__name__}")
        first = configs[0]
        for i, c in enumerate(configs[1:], start=1):
            for f in dataclasses.fields(MPPIConfig):
                if f.name not in PER_ENV_FIELDS and getattr(c, f.name) != getattr(first, f.name):
                    raise ValueError(
                        f"configs[{i}].{f.name} = {getattr(c, f.name)!r} differs from configs[0].{f.name} = "
                        f"{getattr(first, f.name)!r}; a batch shares every field but {', '.join(PER_ENV_FIELDS)}"
                    )
        return cls(first, vehicle, goals, obstacles, current=current, seafloor=seafloor, altitude=altitude,
                   seeds=[c.seed for c in configs], temperature=[c.temperature for c in configs],
                   noise_std=[default_noise_std(c, vehicle) for c in configs],
                   state_weights=[default_state_weights(c, vehicle) for c in configs],
                   terminal_weights=[default_terminal_weights(c, vehicle) for c in configs],
                   smoothing=[c.smoothing for c in configs],
                   target_ess=[c.target_ess if c.temperature_mode == "ess" else 0.0 for c in configs],
                   noise_correlation=[np.broadcast_to(np.array(c.noise_correlation, dtype=float), (6,)) for c in configs])  # fmt: skip

    @staticmethod
    def _goal_rows(goals) -> np.ndarray:
        try:
            a = np.array(goals, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise TypeError("goals must be an array of shape (E, 13)") from exc
        if a.ndim != 2 or a.shape[1] != 13:
            raise ValueError(f"goals must have shape (E, 13), one goal state per environment; got {a.shape}")
        if a.shape[0] == 0:
            raise ValueError("goals must hold at least one goal state (E = 0 environments)")
        return np.array([checks.state(g, name=f"goals[{e}]") for e, g in enumerate(a)])

    def _rows_of(self, name: str, value, width: int, n: int | None = None) -> np.ndarray:
        n = self.n_envs if n is None else n
        a = checks.finite_array(name, value, width)
        if a.shape[0] != n:
            raise ValueError(f"{name} must have shape ({n}, {width}), one row per environment; got {np.shape(value)}")
        return a

    def _envs(self, envs) -> list[int]:
        if envs is None:
            return list(range(self.n_envs))
        rows = [checks.integer("envs[]", e, 0, self.n_envs - 1) for e in np.atleast_1d(np.asarray(envs)).tolist()]
        if len(set(rows)) != len(rows):
            raise ValueError(f"envs must not repeat an environment, got {rows}")
        return rows

    def env(self, index: int) -> MPPIEnv:
        """Environment ``index`` as an :class:`MPPIEnv` (goal, obstacles, inspection)."""
        return MPPIEnv(self, index)

    # -- task ------------------------------------------------------------------------------------

    def set_goal(self, goals, envs=None) -> None:
        """Desired states (n, 13) of environments ``envs`` (indices; None: all E); plans are kept."""
        rows = self._envs(envs)
        g = self._rows_of("goals", goals, 13, len(rows))
        for e, goal in zip(rows, g):
            self._write_goal(e, goal)

    @property
    def goals(self) -> np.ndarray:
        """(E, 13) desired states (with a path or trajectory its end point at rest)."""
        return self._goal_states.copy()

    def set_path(self, paths, envs=None) -> None:
        """Environments ``envs`` (None: all) follow ``paths``: one :class:`~warp_mppi.reference.Path`
        for all of them or one per environment (see :meth:`MPPIController.set_path`)."""
        self._set_references("paths", paths, envs, Path)

    def set_trajectory(self, trajectories, envs=None) -> None:
        """Environments ``envs`` (None: all) track ``trajectories``: one
        :class:`~warp_mppi.reference.Trajectory` or one per environment (see
        :meth:`MPPIController.set_trajectory`)."""
        self._set_references("trajectories", trajectories, envs, Trajectory)

    def _set_references(self, name: str, refs, envs, kind: type) -> None:
        rows = self._envs(envs)
        items = [refs] * len(rows) if isinstance(refs, kind) else list(refs) if isinstance(refs, (list, tuple)) else None
        if items is None or len(items) != len(rows):
            raise ValueError(f"{name} must be one {kind.__name__} or a sequence of {len(rows)}, one per environment")
        for i, r in enumerate(items):
            if not isinstance(r, kind):
                raise TypeError(f"{name}[{i}] must be a warp_mppi.reference.{kind.__name__}, got {type(r).__name__}")
        for e, r in zip(rows, items):
            self._write_reference(e, r)

    @property
    def references(self) -> list:
        """The path or trajectory each environment follows (None: a goal)."""
        return list(self._references)

    @property
    def reference_progress(self) -> np.ndarray:
        """(E,) path progress (m) or trajectory clock (s) of each environment (see :attr:`MPPIController.reference_progress`)."""
        return self._track.progress.numpy().astype(np.float64)

    @property
    def reference_states(self) -> np.ndarray:
        """(E, T, 13) the desired state after each horizon step of the last command."""
        return self._reference.numpy().astype(np.float64)

    @property
    def goal_in_obstacle(self) -> np.ndarray:
        """(E,) whether each environment's goal lies inside one of its obstacles."""
        return self._goal_in_obstacle.copy()

    def set_obstacles(self, obstacles, envs=None) -> None:
        """Obstacles of environments ``envs`` (None: all): shapes for each of them, or one sequence
        of shapes per environment."""
        rows = self._envs(envs)
        if _is_per_env(obstacles):
            obstacles = list(obstacles)
            if len(obstacles) != len(rows):
                raise ValueError(f"obstacles must hold one sequence per environment ({len(rows)}), got {len(obstacles)}")
        else:
            obstacles = [check_obstacles(obstacles)] * len(rows)
        for e, items in zip(rows, obstacles):
            self._write_obstacles(e, items)

    @property
    def obstacles(self) -> list[tuple]:
        """The obstacles of each environment (E tuples of shapes)."""
        return list(self._obstacle_items)

    def set_current(self, current, envs=None) -> None:
        """World-frame currents (n, 3) in m/s of environments ``envs`` (None: all), from the next command."""
        rows = self._envs(envs)
        c = self._rows_of("current", current, 3, len(rows))
        self._current.write(rows, np.array([checks.current(r, name=f"current[{i}]") for i, r in enumerate(c)]))

    @property
    def current(self) -> np.ndarray:
        """(E, 3) world-frame currents (m/s) in the prediction model."""
        return self._current.read()

    def set_altitude(self, altitudes, envs=None) -> None:
        """Environments ``envs`` (None: all) hold ``altitudes`` (m of the hull's bottom above the
        seafloor: one value, or one per environment, None for the reference's depth) from the next
        command."""
        rows = self._envs(envs)
        self._write_altitudes(rows, check_altitudes(altitudes, len(rows), self.seafloor))

    @property
    def altitudes(self) -> np.ndarray:
        """(E,) altitudes (m, of the hull's bottom) held above the seafloor, NaN where the reference keeps its depth."""
        return self._altitudes.copy()

    def set_disturbance(self, wrenches, envs=None) -> None:
        """Generalised forces (n, 6) (world force N, body moment N m) of environments ``envs`` (None: all)."""
        rows = self._envs(envs)
        d = self._rows_of("disturbance", wrenches, 6, len(rows))
        self._disturbance.write(rows, np.array([checks.wrench(f"disturbance[{i}]", r) for i, r in enumerate(d)]))

    @property
    def disturbance(self) -> np.ndarray:
        """(E, 6) generalised forces in the prediction model: world force (N), body moment (N m)."""
        return self._disturbance.read()

    @property
    def model_correction(self) -> np.ndarray:
        """(E, 2, 6) damping corrections learnt online (see :attr:`MPPIController.model_correction`)."""
        return self._model_corrections()

    @property
    def current_estimate(self) -> np.ndarray:
        """(E, 3) currents learnt online (see :attr:`MPPIController.current_estimate`)."""
        return self._current_estimates()

    def reset(self, envs=None) -> None:
        """Zero the plans of ``envs`` (None: all), restart their seeds and statistics; with
        ``estimate_disturbance`` their estimates restart at zero."""
        self._reset(self._envs(envs))

    # -- per-environment parameters --------------------------------------------------------------

    @property
    def seeds(self) -> np.ndarray:
        """(E,) noise seeds the environments restart from."""
        return self._seeds.copy()

    @property
    def temperature(self) -> np.ndarray:
        """(E,) softmin temperature lambda."""
        return self._temperature.copy()

    @property
    def applied_temperature(self) -> np.ndarray:
        """(E,) lambda of each environment's last softmin (adapted with ``temperature_mode="ess"``)."""
        return self._temperatures.numpy().astype(np.float64)

    @property
    def target_ess(self) -> np.ndarray:
        """(E,) ESS target (fraction of K) of each environment; 0 where the temperature is fixed."""
        return self._target_ess.copy()

    @property
    def noise_correlation(self) -> np.ndarray:
        """(E, 6) per-axis correlation of the sampled noise from step to step (0: white)."""
        return self._noise_correlation.copy()

    @property
    def noise_std(self) -> np.ndarray:
        """(E, 6) action noise std (normalised units)."""
        return self._noise_std.copy()

    @property
    def state_weights(self) -> np.ndarray:
        """(E, 10) stage weights Q."""
        return self._state_weights.copy()

    @property
    def terminal_weights(self) -> np.ndarray:
        """(E, 10) terminal weights."""
        return self._terminal_weights.copy()

    @property
    def smoothing(self) -> list:
        """E entries of (window, order) or None."""
        return list(self._smoothing)

    # -- optimisation ----------------------------------------------------------------------------

    def command(self, states) -> np.ndarray:
        """One MPPI iteration of every environment from the measured ``states`` (E, 13); returns the
        body wrenches (E, 6) in N, N m, each finite and within :attr:`action_limits`.

        A non-finite or mis-shaped state raises ValueError naming its row, before anything launches.
        An environment with no finite-cost sample is steered by its escape costs (as
        :meth:`MPPIController.command`), reported by ``info.all_infeasible`` and warned about once.
        """
        E = self.n_envs
        numeric = isinstance(states, np.ndarray) and states.dtype.kind in "fiu"
        x = np.asarray(states, dtype=np.float64) if numeric else None
        if x is None or x.shape != (E, 13) or not np.isfinite(x).all():  # the slow path explains what is wrong
            x = checks.finite_array("states", states, 13)
            if x.shape[0] != E:
                raise ValueError(f"states must have shape ({E}, 13), one row per environment; got {np.shape(states)}")
        q = x[:, 3:7]
        qn = np.sqrt((q[:, None, :] @ q[:, :, None])[:, 0, 0])  # the same products and sums as q @ q per row
        if np.any(qn < 1e-9):
            raise ValueError(f"states[{int(np.argmax(qn < 1e-9))}]: quaternion (columns 3:7, xyzw) must be non-zero")
        self._estimate_health(list(range(E)), x)
        buf = self._host_x0_np
        buf[:] = x
        buf[:, 3:7] /= qn.astype(np.float32)[:, None]
        out = self._step()
        failed = (out[:, reduce.OUT_STATUS] != 0.0) & ~self._warned
        for e in np.flatnonzero(failed):
            self._warn_infeasible(int(e), stacklevel=2)
        u = out[:, :6].astype(np.float64)
        u[~np.isfinite(u).all(axis=1)] = 0.0
        return np.clip(u, -self.action_limits, self.action_limits, out=u)

    # -- inspection ------------------------------------------------------------------------------

    @property
    def info(self) -> BatchInfo | None:
        """Statistics of the last :meth:`command` per environment, or None before the first."""
        return _info_of(self._last_out) if self._has_out else None

    @property
    def plan(self) -> np.ndarray:
        """(E, T, 6) planned wrenches (N, N m) for the next T steps, after the shift; in the thruster
        space (E, T, n) planned thrusts (N)."""
        if self._slots:
            return self._thrust_plan()
        return self._plan.numpy().astype(np.float64) * self.action_limits

    @property
    def thruster_command(self) -> np.ndarray | None:
        """(E, n) thrusts (N) of the last command in the thruster space (see
        :attr:`MPPIController.thruster_command`); None in the wrench space."""
        if not self._slots:
            return None
        f = self._last_out[:, reduce.OUT_THRUST : reduce.OUT_THRUST + self.thruster_count].astype(np.float64)
        thr = self.vehicle.thrusters
        return np.clip(np.where(np.isfinite(f), f, 0.0), thr.min_thrust, thr.max_thrust)

    def set_thruster_health(self, health, envs=None) -> None:
        """Thruster health (n, n_thrusters) in [0, 1] of environments ``envs`` (None: all), from the
        next command (see :meth:`MPPIController.set_thruster_health`)."""
        rows = self._envs(envs)
        self._write_health(rows, np.atleast_2d(health) if np.ndim(health) == 1 and len(rows) == 1 else health)

    @property
    def thruster_health(self) -> np.ndarray:
        """(E, n) the thruster health the rollouts assume."""
        return self._health.numpy()[:, : self.thruster_count].astype(np.float64)

    def predict(self, states) -> np.ndarray:
        """(E, T+1, 13) states of each environment's plan integrated by the prediction model from
        ``states`` (E, 13)."""
        x = self._rows_of("states", states, 13)
        x = np.array([checks.state(r, name=f"states[{e}]") for e, r in enumerate(x)])
        return self._predict_rows(list(range(self.n_envs)), x, 0, self.n_envs)

    @property
    def costs(self) -> np.ndarray:
        """(E, K) rollout costs of the last command (+inf for collisions)."""
        return self._costs.numpy().astype(np.float64)

    @property
    def escape_costs(self) -> np.ndarray:
        """(E, K) escape costs of the last command (see :attr:`MPPIController.escape_costs`)."""
        return self._escape.numpy().astype(np.float64)

    @property
    def weights(self) -> np.ndarray:
        """(E, K) normalised sample weights of the last command (a row of 0 where no cost was finite)."""
        return self._weights_of(self._sample_weights.numpy())

    @property
    def noise(self) -> np.ndarray:
        """(E, K, T, 6) normalised action noise of the last command; (E, K, T, n) in the thruster space."""
        a = self._noise.numpy().astype(np.float64).transpose(0, 2, 1, 3)
        return a.reshape(*a.shape[:2], self.config.horizon, -1)[..., : self._action_width]

    def rollout_positions_of(self, samples, env: int) -> np.ndarray:
        """(n, T+1, 3) sampled positions of ``samples`` (indices or a slice) of environment ``env``
        (needs ``config.store_rollouts``)."""
        return self._positions_of(checks.integer("env", env, 0, self.n_envs - 1), samples)
