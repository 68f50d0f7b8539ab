"""Batched plant simulator: the "truth" vehicle the controllers act on."""

from __future__ import annotations

import numpy as np
import warp as wp

from kernels import dynamics, plant

from . import _wp
from .vehicles import ALLOCATIONS, Vehicle


class Simulator:
    """N independent copies of a vehicle, stepped one control period per kernel launch.

    Each :meth:`step` holds the commanded wrench for ``duration`` seconds, split into sub-steps of
    ``physics_dt``. With thrusters enabled, every sub-step allocates the wrench to the thrusters
    (pseudo-inverse, then per-thruster clipping or direction-preserving scaling), applies the
    first-order thrust lag (exact exponential discretisation) and integrates the model under the
    delivered wrench B f.

    Args:
        vehicle: the plant :class:`~warp_mppi.vehicles.Vehicle` (normally ``rexrov2("plant", ...)``).
        n_envs: number of environments N (>= 1).
        physics_dt: integration sub-step (s, > 0).
        integrator: "euler", "rk2" or "rk4".
        thrusters: model the thrusters (True) or apply commanded wrenches as they are (False).
        current: constant world-frame current (3,) in m/s, or None.
        device: Warp device.
        allocation: "clip" (UUV Simulator) or "scale".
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
        if not isinstance(n_envs, (int, np.integer)) or isinstance(n_envs, bool) or n_envs < 1:
            raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
        if allocation not in ALLOCATIONS:
            raise ValueError(f"allocation must be one of {', '.join(ALLOCATIONS)}; got {allocation!r}")
        self.vehicle = vehicle
        self.n_envs = int(n_envs)
        self.physics_dt = _wp.positive("physics_dt", physics_dt)
        self._method = _wp.integrator_id(integrator)
        self.device = _wp.resolve_device(device)
        self._model = _wp.vehicle_model(vehicle, current)
        if thrusters and (vehicle.thrusters is None or vehicle.thrusters.count != 6):
            raise ValueError("thrusters=True needs a vehicle with 6 thrusters")
        act = plant.Actuators()
        if vehicle.thrusters is not None and vehicle.thrusters.count == 6:
            thr = vehicle.thrusters
            act.allocation = wp.spatial_matrix(*thr.allocation_matrix.astype(np.float32).ravel())
            act.allocation_pinv = wp.spatial_matrix(*thr.allocation_pinv.astype(np.float32).ravel())
            act.max_thrust = float(thr.max_thrust)
            act.time_constant = float(thr.time_constant)
        act.mode = plant.ALLOC_CLIP if allocation == "clip" else plant.ALLOC_SCALE
        act.enabled = int(bool(thrusters))
        self._act = act
        n, dev = self.n_envs, self.device
        self._states = wp.zeros(n, dtype=dynamics.vec13, device=dev)
        self._thrusts = wp.zeros(n, dtype=wp.spatial_vector, device=dev)
        self._commands = wp.zeros(n, dtype=wp.spatial_vector, device=dev)
        self._health = wp.array(np.ones((n, 6), np.float32), dtype=wp.spatial_vector, device=dev)
        self.time = 0.0

    def reset(self, states) -> None:
        """Set the plant state, (N, 13) or one (13,) row for all environments; thrusts go to zero."""
        x = _wp.as_states(states)
        if x.shape[0] == 1 and self.n_envs > 1:
            x = np.repeat(x, self.n_envs, axis=0)
        if x.shape[0] != self.n_envs:
            raise ValueError(f"states must have n_envs={self.n_envs} rows, got {x.shape[0]}")
        self._states.assign(x.astype(np.float32))
        self._thrusts.zero_()
        self.time = 0.0

    def set_thruster_health(self, health) -> None:
        """Scale the thrust each thruster delivers: (6,) or (N, 6) in [0, 1] (0 = failed)."""
        h = _wp.finite_array("health", health, 6)
        if np.any((h < 0.0) | (h > 1.0)):
            raise ValueError("health must lie in [0, 1]")
        if h.shape[0] == 1:
            h = np.repeat(h, self.n_envs, axis=0)
        if h.shape[0] != self.n_envs:
            raise ValueError(f"health must have n_envs={self.n_envs} rows, got {h.shape[0]}")
        self._health.assign(h.astype(np.float32))

    def step(self, wrench_commands, duration: float) -> np.ndarray:
        """Hold the body wrench commands (N, 6) or (6,) (N, N m) for ``duration`` s; returns the states."""
        duration = _wp.positive("duration", duration)
        u = _wp.as_wrenches(wrench_commands, self.n_envs, name="wrench_commands")
        substeps = max(1, int(round(duration / self.physics_dt)))
        if abs(substeps * self.physics_dt - duration) > 1e-9 * max(1.0, duration):
            raise ValueError(f"duration ({duration} s) must be a multiple of physics_dt ({self.physics_dt} s)")
        self._commands.assign(u.astype(np.float32))
        wp.launch(
            plant.plant_step_kernel,
            dim=self.n_envs,
            inputs=[self._model, self._act, self._commands, self._health, self.physics_dt, substeps, self._method],
            outputs=[self._states, self._thrusts],
            device=self.device,
        )
        self.time += substeps * self.physics_dt
        return self.states

    @property
    def states(self) -> np.ndarray:
        """(N, 13) float64 plant states."""
        return self._states.numpy().astype(np.float64)

    @property
    def thrusts(self) -> np.ndarray:
        """(N, 6) per-thruster thrust (N) delivered at the end of the last step."""
        return self._thrusts.numpy().astype(np.float64)
