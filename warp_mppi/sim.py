"""Batched plant simulator: the "truth" vehicle the controllers act on."""

from __future__ import annotations

import numpy as np
import warp as wp

from . import checks
from .devices import resolve_device
from .kernels import dynamics, plant
from .model import integrator_id, pack_vehicle
from .vehicles import ALLOCATIONS, Vehicle

MAX_CURRENT = checks.MAX_CURRENT  # m/s; faster water is outside the model's validity
MAX_PHYSICS_DT = 1.0  # s
MAX_SUBSTEPS = 1_000_000  # physics sub-steps in one step() call


class PhysicsError(RuntimeError):
    """The plant state left the physical range (NaN, inf, or beyond the ranges of
    :mod:`warp_mppi.checks`): the model ran away, and nothing after it is meaningful."""


class Simulator:
    """N independent copies of a vehicle, stepped one control period per kernel launch.

    Each :meth:`step` holds the commanded wrench for ``duration`` seconds, split into sub-steps of
    ``physics_dt``. With thrusters enabled, every sub-step allocates the wrench to the vehicle's
    thrusters (pseudo-inverse, then per-thruster clipping to [min_thrust, max_thrust] or
    direction-preserving scaling), applies each thruster's first-order lag (exact exponential
    discretisation) and integrates the model under the delivered wrench B f.

    Args:
        vehicle: the plant :class:`~warp_mppi.vehicles.Vehicle`.
        n_envs: number of environments N (>= 1).
        physics_dt: integration sub-step (s, > 0).
        integrator: "euler", "rk2" or "rk4".
        thrusters: model the thrusters (True; the vehicle must have some) or apply commanded
            wrenches as they are (False).
        current: world-frame current (3,) or (N, 3) in m/s (|v| <= 10 m/s), or None.
        device: Warp device.
        allocation: "clip" (UUV Simulator) or "scale".

    Inputs outside the ranges of :mod:`warp_mppi.checks` are refused (ValueError): positions within
    +-1e5 m, speeds within 100 m/s and 100 rad/s, currents up to 10 m/s, wrenches up to 1e9 N (N m),
    physics_dt up to 1 s. If the state still leaves those ranges or turns non-finite (a model run
    away), :meth:`step` raises :class:`PhysicsError`.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        n_envs: int = 1,
        physics_dt: float = 0.01,
        integrator: str = "rk4",
        thrusters: bool = True,
        current=None,
        device="cpu",
        *,
        allocation: str = "clip",
    ):
        self.n_envs = n = checks.integer("n_envs", n_envs, 1)
        checks.choice("allocation", allocation, ALLOCATIONS)
        self.vehicle = vehicle
        self.physics_dt = checks.number("physics_dt (s)", physics_dt, low=0.0, high=MAX_PHYSICS_DT, strict=True)
        self._method = integrator_id(integrator)
        self.device = dev = resolve_device(device)
        self._model = pack_vehicle(vehicle)
        if thrusters and vehicle.thrusters is None:
            raise ValueError(f"thrusters=True needs a vehicle with thrusters; {vehicle.name} has none")
        thr = vehicle.thrusters
        count = thr.count if thr is not None else 0
        # device: state, commands, current, external load, thrusts and health; host: the states read back
        checks.memory(f"Simulator(n_envs={n})", n * (52 + 24 + 12 + 24 + 8 * max(count, 1) + 104), dev)
        act = plant.Actuators()
        act.count = count
        act.allocation = wp.array(thr.allocation_matrix if thr else np.zeros((6, 1)), dtype=float, device=dev)
        act.allocation_pinv = wp.array(thr.allocation_pinv if thr else np.zeros((1, 6)), dtype=float, device=dev)
        act.max_thrust = wp.array(thr.max_thrust if thr else np.zeros(1), dtype=float, device=dev)
        act.min_thrust = wp.array(thr.min_thrust if thr else np.zeros(1), dtype=float, device=dev)
        act.time_constant = wp.array(thr.time_constant if thr else np.zeros(1), dtype=float, device=dev)
        act.mode = plant.ALLOC_CLIP if allocation == "clip" else plant.ALLOC_SCALE
        act.enabled = int(bool(thrusters))
        self._act = act
        self.thruster_count = count
        self._states = wp.zeros(n, dtype=dynamics.vec13, device=dev)
        self._thrusts = wp.zeros((n, max(count, 1)), dtype=float, device=dev)
        self._commands = wp.zeros(n, dtype=wp.spatial_vector, device=dev)
        self._thrust_commands = wp.zeros((n, max(count, 1)), dtype=float, device=dev)  # step_thrusters()
        # Host side of the commands, states and thrusts, written and read without allocating: the
        # device arrays themselves on the CPU, pinned copies on CUDA.
        host = (lambda a: a) if not dev.is_cuda else (lambda a: wp.empty_like(a, device="cpu", pinned=True))
        self._host_commands, self._host_states, self._host_thrusts, self._host_thrust_commands = (
            host(a) for a in (self._commands, self._states, self._thrusts, self._thrust_commands))  # fmt: skip
        self._host_thrust_commands_np = self._host_thrust_commands.numpy()
        self._host_commands_np = self._host_commands.numpy().reshape(n, 6)
        self._host_states_np = self._host_states.numpy().reshape(n, 13)
        self._host_thrusts_np = self._host_thrusts.numpy()
        self._health = wp.array(np.ones((n, max(count, 1)), np.float32), dtype=float, device=dev)
        self._currents = wp.zeros(n, dtype=wp.vec3, device=dev)
        self._external = wp.zeros(n, dtype=wp.spatial_vector, device=dev)
        if current is not None:
            self.set_current(current)
        self.time = 0.0

    def _rows(self, name: str, value, width: int) -> np.ndarray:
        a = checks.finite_array(name, value, width)
        if a.shape[0] == 1:
            a = np.repeat(a, self.n_envs, axis=0)
        if a.shape[0] != self.n_envs:
            raise ValueError(f"{name} must have n_envs={self.n_envs} rows, got {a.shape[0]}")
        return a

    def reset(self, states) -> None:
        """Set the plant state, (N, 13) or one (13,) row for all environments; thrusts go to zero."""
        x = checks.states(states)
        x = self._rows("states", x, 13)
        self._states.assign(x.astype(np.float32))
        self._thrusts.zero_()
        self._fetch()
        self.time = 0.0

    def set_current(self, current) -> None:
        """World-frame water current, (3,) or (N, 3) in m/s, |v| <= 10 m/s."""
        c = self._rows("current", current, 3)
        fast = np.linalg.norm(c, axis=1) > MAX_CURRENT
        if np.any(fast):
            raise ValueError(f"current must have a magnitude <= {MAX_CURRENT:g} m/s, got {c[fast][0].tolist()}")
        self._currents.assign(c.astype(np.float32))

    def set_external_force(self, wrench) -> None:
        """An external load on the vehicle, (6,) or (N, 6): world-frame force (N) then body-frame
        moment (N m), held until changed (a tether, a push, a step disturbance)."""
        w = self._rows("external force", wrench, 6)
        big = np.any(np.abs(w) > checks.MAX_WRENCH, axis=1)
        if np.any(big):
            raise ValueError(f"external force must lie within +-{checks.MAX_WRENCH:g} (N, N m), got {w[big][0].tolist()}")
        self._external.assign(w.astype(np.float32))

    def set_thruster_health(self, health) -> None:
        """Scale the thrust each thruster delivers: (n_thrusters,) or (N, n_thrusters) in [0, 1] (0 = failed)."""
        if self.thruster_count == 0:
            raise ValueError(f"thruster health needs a vehicle with thrusters; {self.vehicle.name} has none")
        h = self._rows("health", health, self.thruster_count)
        if np.any((h < 0.0) | (h > 1.0)):
            raise ValueError("health must lie in [0, 1]")
        self._health.assign(h.astype(np.float32))

    def step(self, wrench_commands, duration: float, *, check: bool = True) -> np.ndarray:
        """Hold the body wrench commands (N, 6) or (6,) (N, N m, each within +-1e9) for ``duration`` s
        (a multiple of physics_dt); returns the states. PhysicsError if a state leaves the physical
        range (the plant keeps the state it reached, for inspection); with ``check=False`` the caller
        checks each environment (:meth:`state_problems`), and the others go on unaffected (every
        environment is integrated on its own)."""
        u = checks.wrenches(wrench_commands, self.n_envs, name="wrench_commands")
        self._host_commands_np[:] = u
        if self.device.is_cuda:
            wp.copy(self._commands, self._host_commands)
        return self._advance(duration, check, direct=False)

    def step_thrusters(self, thrust_commands, duration: float, *, check: bool = True) -> np.ndarray:
        """Hold per-thruster commands (N, n_thrusters) or (n_thrusters,) (N; each clipped to its
        thruster's [min_thrust, max_thrust]) for ``duration`` s, applied to the thrusters directly (no
        allocation; health and lag as in :meth:`step`); returns the states. Errors as :meth:`step`."""
        if not self._act.enabled or self.thruster_count == 0:
            raise ValueError("step_thrusters needs a simulator with thrusters (thrusters=True, a vehicle that has some)")
        f = checks.finite_array("thrust_commands", thrust_commands, self.thruster_count)
        if f.shape[0] == 1:
            f = np.repeat(f, self.n_envs, axis=0)
        if f.shape[0] != self.n_envs:
            raise ValueError(f"thrust_commands must have n_envs={self.n_envs} rows, got {f.shape[0]}")
        if np.any(np.abs(f) > checks.MAX_WRENCH):
            raise ValueError(f"thrust_commands must lie within +-{checks.MAX_WRENCH:g} N")
        self._host_thrust_commands_np[:, : self.thruster_count] = f
        if self.device.is_cuda:
            wp.copy(self._thrust_commands, self._host_thrust_commands)
        return self._advance(duration, check, direct=True)

    def _advance(self, duration, check: bool, *, direct: bool) -> np.ndarray:
        duration = checks.positive("duration", duration)
        if duration / self.physics_dt > MAX_SUBSTEPS:
            raise ValueError(f"duration ({duration:g} s) must be at most {MAX_SUBSTEPS} physics steps of "
                             f"{self.physics_dt:g} s")
        substeps = max(1, int(round(duration / self.physics_dt)))
        if abs(substeps * self.physics_dt - duration) > 1e-9 * max(1.0, duration):
            raise ValueError(f"duration ({duration} s) must be a multiple of physics_dt ({self.physics_dt} s)")
        wp.launch(
            plant.plant_step_kernel,
            dim=self.n_envs,
            inputs=[self._model, self._act, self._commands, self._health, self._currents, self._external,
                    self.physics_dt, substeps, self._method],
            outputs=[self._states, self._thrusts, self._thrust_commands, int(direct)],
            device=self.device,
        )  # fmt: skip
        self._fetch()
        self.time += substeps * self.physics_dt
        x = self.states
        if not check:
            return x
        finite = np.isfinite(x).all(axis=1)
        problem = checks.state_range_error(x) if finite.all() else None
        if problem or not finite.all():
            what = f"left the physical range ({problem})" if problem else (
                f"is not finite (NaN or inf) in environment {int(np.argmin(finite))}")
            raise PhysicsError(
                f"the plant state {what} at t = {self.time:g} s: the model ran away; check the wrench, the current, "
                "the external load and physics_dt"
            )
        return x

    def state_problems(self, rows=None) -> dict[int, str]:
        """{environment: why its state is unusable (the PhysicsError text)} of the environments ``rows``
        (None: all) whose state is not finite or outside the physical ranges."""
        x = self.states
        rows = np.arange(self.n_envs) if rows is None else np.asarray(rows, dtype=int)
        with np.errstate(invalid="ignore"):
            bounds = np.array([checks.MAX_POSITION] * 3 + [np.inf] * 4 + [checks.MAX_SPEED] * 3 + [checks.MAX_RATE] * 3)
            bad = ~(np.isfinite(x[rows]).all(axis=1) & (np.abs(x[rows]) <= bounds).all(axis=1))
        out = {}
        for r in rows[bad]:
            if not np.isfinite(x[r]).all():
                what = "is not finite (NaN or inf)"
            else:
                problem = checks.state_range_error(x[r : r + 1])
                if problem is None:
                    continue
                what = f"left the physical range ({problem})"
            out[int(r)] = (f"the plant state {what} at t = {self.time:g} s: the model ran away; check the wrench, "
                           "the current, the external load and physics_dt")  # fmt: skip
        return out

    def _fetch(self) -> None:
        """Bring the states and thrusts to the host side (CUDA: copy and wait)."""
        if self.device.is_cuda:
            wp.copy(self._host_states, self._states)
            wp.copy(self._host_thrusts, self._thrusts)
            wp.synchronize_device(self.device)

    @property
    def states(self) -> np.ndarray:
        """(N, 13) float64 plant states."""
        return self._host_states_np.astype(np.float64)

    @property
    def thrusts(self) -> np.ndarray:
        """(N, n_thrusters) per-thruster thrust (N) delivered at the end of the last step."""
        return self._host_thrusts_np[:, : self.thruster_count].astype(np.float64)
