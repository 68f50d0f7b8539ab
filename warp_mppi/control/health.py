"""Online estimate of each thruster's health from what the vehicle did against what was commanded.

Method (one estimator per environment, run on the host at every command, NumPy):

Over one control period dt the measured body velocity is the prediction model's, one integrator step
from the previous measured state x_k-1 under the wrench the thrusters delivered, linearised about the
wrench ``tau_c = B diag(h_k-1) fbar`` the current estimate expects:
``nu_k = nu(x_k-1, tau_c) + J (B diag(fbar) h - tau_c) + b + noise``, with ``J = d nu / d tau``
(6 x 6, by finite differences of the model step), ``B`` the allocation matrix, ``fbar`` the mean
thrust each thruster was commanded to deliver over the period (its first-order lag from the thrust
of the period before, as the plant's thrusters respond), ``h`` the health (0 failed ... 1 healthy)
and ``b`` (6) what else the model lacks (a current, a buoyancy or damping error; slowly varying).
With y = nu_k - nu(x_k-1, tau_c) + J tau_c and the regressor ``Phi = [J B diag(fbar) | I_6]``
(6 x (n + 6)), theta = [h; b] minimises

    sum_j lambda^(k-j) |y_j - Phi_j theta|^2 + rho |D (theta - theta_k-1)|^2,

an exponentially weighted least squares (forgetting factor lambda = 1 - dt / time_constant), started
from "all healthy, no bias" weighted as ``START_WEIGHT`` (10) periods of full-range commands (and
forgotten as they are), whose second term holds theta where the data say nothing: ``D = diag(s_i)`` with s_i the velocity change a
full-range command of thruster i makes in one period (and the bias's scale for b), so that
rho = ``prior_weight`` weighs "no change" as much as ``prior_weight`` periods of commands at full range
would. It is solved at every period from the accumulated normal equations
``A <- lambda A + Phi^T Phi``, ``g <- lambda g + Phi^T y``: theta = (A + rho D^2)^-1 (g + rho D^2 theta_k-1),
h clipped to [0, 1].

A thruster that has not been commanded (above ``excitation`` of its range) since it failed leaves its
column of Phi zero: its estimate cannot move and keeps its last value; :attr:`observed` says which
thrusters had such commands within the last 3 time constants. Measurement noise averages out over the
time constant (the robustness suite's 0.02 m/s velocity noise gives about sqrt(2) 0.02 m/s per
period in y, against 0.15 m/s for a BlueROV2 thruster at full thrust).
"""

from __future__ import annotations

import numpy as np

from .. import model as vehicle_model
from ..vehicles import Vehicle

DEFAULT_TIME_CONSTANT = 1.0  # s, memory of the estimate
DEFAULT_PRIOR_WEIGHT = 0.5  # periods of full-range commands that "no change" weighs as much as
START_WEIGHT = 10.0  # periods of full-range commands the starting estimate (all healthy) is worth
DEFAULT_EXCITATION = 0.2  # fraction of a thruster's range above which a command observes its health
BIAS_SCALE = 0.05  # m/s (rad/s) per period: the bias's prior scale


class ThrusterHealthEstimator:
    """Health estimates of the n thrusters of E environments (see the module docstring).

    Args:
        vehicle: the prediction model (its thrusters, mass matrix and integrator step).
        n_envs: E.
        dt: control period (s).
        integrator: the model's integrator ("euler", "rk2", "rk4").
        time_constant: memory tau (s, >= dt): lambda = 1 - dt / tau.
        prior_weight: rho (> 0).
        excitation: fraction of a thruster's range (0, 1) above which a command counts as observing it.
    """

    def __init__(self, vehicle: Vehicle, n_envs: int, dt: float, integrator: str, *,
                 time_constant: float = DEFAULT_TIME_CONSTANT, prior_weight: float = DEFAULT_PRIOR_WEIGHT,
                 excitation: float = DEFAULT_EXCITATION):  # fmt: skip
        thr = vehicle.thrusters
        self.vehicle, self.n_envs, self.dt, self.integrator = vehicle, n_envs, dt, integrator
        self.count = n = thr.count
        self.forget = 1.0 - dt / time_constant
        self.excitation = excitation
        self.memory = 3.0 * time_constant
        m_inv = np.linalg.inv(vehicle.mass_matrix)
        self._gain = dt * m_inv @ thr.allocation_matrix  # (6, n): about the velocity change per newton (scales)
        self._b = thr.allocation_matrix
        # finite-difference steps of the wrench: 1 % of what the thrusters give on each axis
        self._delta = 0.01 * np.abs(thr.allocation_matrix) @ np.maximum(thr.max_thrust, -thr.min_thrust)
        self._delta[self._delta <= 0.0] = 1.0
        self._max, self._min = thr.max_thrust, thr.min_thrust
        self._decay = np.where(thr.time_constant > 0.0, np.exp(-dt / np.maximum(thr.time_constant, 1e-12)), 0.0)
        # mean over a period of a first-order lag's distance to its command, as a fraction of it at the start
        tc = thr.time_constant
        self._mean_lag = np.where(tc > 0.0, tc / dt * (1.0 - self._decay), 0.0)
        full = np.linalg.norm(self._gain, axis=0) * np.maximum(self._max, -self._min)
        scale = np.r_[full, np.full(6, BIAS_SCALE)]
        self._prior = prior_weight * np.diag(scale**2)
        self._start = START_WEIGHT * np.diag(scale**2)
        self.reset()

    def reset(self, envs=None) -> None:
        """Forget everything of ``envs`` (None: all): health 1, no bias, no history."""
        n, E = self.count, self.n_envs
        rows = range(E) if envs is None else list(envs)
        if envs is None:
            self._theta = np.zeros((E, n + 6))
            self._A = np.zeros((E, n + 6, n + 6))
            self._g = np.zeros((E, n + 6))
            self._previous = np.zeros((E, 13))
            self._valid = np.zeros(E, dtype=bool)
            self._thrust = np.zeros((E, n))  # the thrust the lag had reached at the start of the period
            self._last_seen = np.full((E, n), -np.inf)
            self._time = np.zeros(E)
        for e in rows:  # the start: healthy, as if START_WEIGHT periods had said so (forgotten as any data)
            self._theta[e] = np.r_[np.ones(n), np.zeros(6)]
            self._A[e] = self._start
            self._g[e] = self._start @ self._theta[e]
            self._valid[e] = False
            self._thrust[e] = 0.0
            self._last_seen[e] = -np.inf
            self._time[e] = 0.0

    @property
    def health(self) -> np.ndarray:
        """(E, n) the estimates, in [0, 1]."""
        return np.clip(self._theta[:, : self.count], 0.0, 1.0)

    @property
    def observed(self) -> np.ndarray:
        """(E, n) whether each thruster was commanded above ``excitation`` of its range within the last
        3 time constants: where False its estimate is the last one it could be given."""
        return self._time[:, None] - self._last_seen <= self.memory

    def update(self, rows, states: np.ndarray, commands: np.ndarray | None) -> np.ndarray:
        """Take the measured ``states`` (len(rows), 13) of environments ``rows`` and the thrusts
        ``commands`` (len(rows), n) (N) sent to them since their previous measurement (None: none yet);
        returns their estimates (len(rows), n)."""
        rows = list(rows)
        x = np.asarray(states, dtype=float)
        if commands is not None:
            f = np.asarray(commands, dtype=float)
            learn = [r for r, e in enumerate(rows) if self._valid[e]]
            if learn:
                self._learn([rows[r] for r in learn], x[learn], f[learn])
            self._thrust[rows] = f + (self._thrust[rows] - f) * self._decay
            self._time[rows] += self.dt
        self._previous[rows] = x
        self._valid[rows] = True
        return self.health[rows]

    def _learn(self, rows: list, x: np.ndarray, f: np.ndarray) -> None:
        n, m = self.count, len(rows)
        prev = self._previous[rows]
        fbar = f + (self._thrust[rows] - f) * self._mean_lag  # the mean thrust over the period
        tau_c = (fbar * self.health[rows]) @ self._b.T  # (m, 6) the wrench the estimate expects
        # the model step from x_k-1 under tau_c and under tau_c + delta_j e_j (j < 6), in one launch
        wrenches = np.repeat(tau_c[:, None, :], 7, axis=1)
        wrenches[:, 1:, :] += np.diag(self._delta)[None]
        nu = vehicle_model.step(self.vehicle, np.repeat(prev, 7, axis=0), wrenches.reshape(-1, 6), self.dt,
                                self.integrator)[:, 7:].reshape(m, 7, 6)  # fmt: skip
        jac = np.transpose((nu[:, 1:, :] - nu[:, :1, :]) / self._delta[None, :, None], (0, 2, 1))  # (m, 6, 6)
        y = x[:, 7:] - nu[:, 0, :] + np.einsum("mij,mj->mi", jac, tau_c)  # (m, 6)
        phi = np.concatenate([jac @ self._b[None] * fbar[:, None, :], np.broadcast_to(np.eye(6), (m, 6, 6))],
                             axis=2)  # fmt: skip
        range_ = np.where(f >= 0.0, self._max, -self._min)
        seen = np.abs(f) >= self.excitation * range_
        for r, e in enumerate(rows):
            self._A[e] = self.forget * self._A[e] + phi[r].T @ phi[r]
            self._g[e] = self.forget * self._g[e] + phi[r].T @ y[r]
            prior = self._prior
            theta = np.linalg.solve(self._A[e] + prior, self._g[e] + prior @ self._theta[e])
            theta[:n] = np.clip(theta[:n], 0.0, 1.0)
            self._theta[e] = theta
            self._last_seen[e, seen[r]] = self._time[e] + self.dt
