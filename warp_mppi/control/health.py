"""Online estimate of each thruster's health from what the vehicle did against what was commanded.

Method (one estimator per environment, run on the host at every command, NumPy): a Kalman filter of
the health and a bias, and a test that lets the health jump only when the data reject "no change".

**Measurement model.** Over one control period dt the measured body velocity is the prediction
model's, one integrator step from the previous measured state x_k-1 under the wrench the thrusters
delivered, linearised about the wrench ``tau_c = B diag(h_k-1) fbar`` the current estimate expects:

    y_k = nu_k - nu(x_k-1, tau_c) + J tau_c = Phi_k theta + v_k,   Phi_k = [J B diag(fbar) | I_6],

``theta = [h; b]``: ``h`` (n) the health (0 failed ... 1 healthy) and ``b`` (6) what else the model
lacks over a period (a current, a buoyancy error; slowly varying); ``J = d nu / d tau`` (6 x 6, by
finite differences of the model step), ``B`` the allocation matrix and ``fbar`` the mean thrust each
thruster was commanded to deliver over the period (its first-order lag from the thrust of the period
before, as the plant's thrusters respond).

**Innovation noise.** ``v_k ~ N(0, R_k)``, ``R_k = diag(r_k) + diag((epsilon J tau_c)^2)``: ``r`` is the
measurement noise of the velocity difference, learnt per axis from the innovations (an exponentially
weighted mean of e_k^2, each clipped at 9 r, over ``NOISE_TIME`` = 5 s, a running mean at first, at
least ``(sqrt 2 NOISE_FLOOR)^2``), and ``epsilon`` = ``MODEL_ERROR`` (0.4) says the model's map from the
wrench to the motion is trusted to 40 %: a model error that grows with the command (added mass or
damping unlike the plant's, an unknown current met at speed) is noise of that size, not lost health.

**Filter.** theta is a random walk, ``theta_k = theta_k-1 + w``, ``w ~ N(0, Q dt)`` with a slow walk of
the health (``HEALTH_WALK`` = 0.001 per sqrt(s)) and of the bias (``BIAS_WALK`` = 0.05 of its prior
scale per sqrt(s)); the start is "all healthy, no bias" with standard deviations ``HEALTH_PRIOR`` =
0.03 and ``s_b`` (the velocity change per period of 10 % of each axis's action limit). Each period:
``P += Q dt``, ``e = y - Phi theta``, ``S = Phi P Phi^T + R``, ``K = P Phi^T S^-1``, ``theta += K e``,
``P -= K Phi P``, h clipped to [0, 1]. With a small walk the health does not follow model errors.

**Jump test.** A failure is a jump of one h_i. Its signature in the innovations is ``e ~ g_i dh``
with ``g_i = Phi[:, i]`` (the residual lies along thruster i's own direction, in proportion to its
command), so for each thruster the generalised likelihood ratio of a jump against none, over the
last ``time_constant`` (1.5 s, exponentially weighted, lambda = exp(-dt / time_constant)):

    N_i = lambda N_i + g_i^T S^-1 e,   D_i = lambda D_i + g_i^T S^-1 g_i,
    dh_i = N_i / D_i,   chi_i = N_i^2 / D_i  (chi-square with one degree of freedom under "no jump").

A model error can look like that too: the RexROV2 at full thrust against an unknown current (seed 19
of the robustness suite's current condition) made innovations along thruster 1's direction for 1.5 s,
chi 37.6 (where the test fired). What tells them apart is time: a lost thrust follows the thruster's
command, period by period, while a model error met at a steady speed is a constant. So the test also
asks whether the jump explains the innovations better than a constant change of the bias over the
same window could (a partial likelihood ratio: the jump given an unknown constant 6-vector),

    C = lambda C + S^-1,   c_e = lambda c_e + S^-1 e,   c_i = lambda c_i + S^-1 g_i,
    D'_i = D_i - c_i^T C^-1 c_i,   N'_i = N_i - c_i^T C^-1 c_e,   chi'_i = N'_i^2 / D'_i

(chi-square with one degree of freedom under "no jump, but maybe a constant change": 15.6 for the
seed-19 innovations; as large as chi_i for a loss under varying commands). Both chi-squares are
nominal: over the exponential window, steady data under the null give about 1 / (1 + lambda) = 0.52
of one, so the thresholds' standard deviations are conservative.

The filter is told that h_i may have changed (``P_ii += 1``; N_i, D_i and c_i restart, and the next
periods' data set h_i) when the jump is large (``|dh_i| > JUMP`` = 0.3, down from a thruster estimated
above 0.3 or up from one below 0.7) and either ``chi_i > THRESHOLD`` (36: 6 standard deviations) with
``chi'_i > THRESHOLD_BEYOND_CONSTANT`` (25: 5 standard deviations beyond a constant; N'_i of N_i's
sign), or ``chi_i > THRESHOLD_CONSTANT`` (49: 7 standard deviations) whatever a constant explains: a
thruster lost while its command holds steady looks like a constant push, and is believed on stronger
evidence.

A thruster that has not been commanded (above ``excitation`` of its range) since it failed leaves its
column of Phi zero: its estimate cannot move and keeps its last value; :attr:`observed` says which
thrusters had such commands within the last 3 time constants.
"""

from __future__ import annotations

import numpy as np

from .. import model as vehicle_model
from ..vehicles import Vehicle

DEFAULT_TIME_CONSTANT = 1.5  # s, the window of the jump test
DEFAULT_EXCITATION = 0.2  # fraction of a thruster's range above which a command observes its health
MODEL_ERROR = 0.4  # epsilon: the fraction of the commanded motion the model may get wrong
NOISE_FLOOR = 0.003  # m/s (rad/s): the least measurement noise assumed
NOISE_TIME = 5.0  # s, the memory of the learnt noise
HEALTH_PRIOR = 0.03  # std of the starting health (1)
HEALTH_WALK = 0.001  # per sqrt(s), the health's random walk
BIAS_PRIOR = 0.1  # the bias's std: the velocity change of this fraction of the action limits over a period
BIAS_WALK = 0.05  # per sqrt(s), the bias's random walk, as a fraction of its std
THRESHOLD = 36.0  # chi-square of the jump test
THRESHOLD_BEYOND_CONSTANT = 25.0  # chi-square of the jump given a constant change of the bias
THRESHOLD_CONSTANT = 49.0  # chi-square of a jump that a constant change could explain as well
JUMP = 0.3  # the least health jump the test reports


class ThrusterHealthEstimator:
    """Health estimates of the n thrusters of E environments (see the module docstring).

    Args:
        vehicle: the prediction model (its thrusters, mass matrix, action limits and integrator step).
        n_envs: E.
        dt: control period (s).
        integrator: the model's integrator ("euler", "rk2", "rk4").
        time_constant: the window (s, >= dt) of the jump test.
        excitation: fraction of a thruster's range (0, 1) above which a command counts as observing it.
    """

    def __init__(self, vehicle: Vehicle, n_envs: int, dt: float, integrator: str, *,
                 time_constant: float = DEFAULT_TIME_CONSTANT, excitation: float = DEFAULT_EXCITATION):  # fmt: skip
        thr = vehicle.thrusters
        self.vehicle, self.n_envs, self.dt, self.integrator = vehicle, n_envs, dt, integrator
        self.count = n = thr.count
        self.excitation = excitation
        self.memory = 3.0 * time_constant
        self._lambda = float(np.exp(-dt / time_constant))
        self._b = thr.allocation_matrix
        self._step = vehicle_model.Stepper(vehicle, dt, integrator)
        # finite-difference steps of the wrench: 1 % of what the thrusters give on each axis
        self._delta = 0.01 * np.abs(thr.allocation_matrix) @ np.maximum(thr.max_thrust, -thr.min_thrust)
        self._delta[self._delta <= 0.0] = 1.0
        self._max, self._min = thr.max_thrust, thr.min_thrust
        self._decay = np.where(thr.time_constant > 0.0, np.exp(-dt / np.maximum(thr.time_constant, 1e-12)), 0.0)
        # mean over a period of a first-order lag's distance to its command, as a fraction of it at the start
        tc = thr.time_constant
        self._mean_lag = np.where(tc > 0.0, tc / dt * (1.0 - self._decay), 0.0)
        s_b = BIAS_PRIOR * dt * np.asarray(vehicle.action_limits, float) * np.abs(np.diag(np.linalg.inv(vehicle.mass_matrix)))
        self._p0 = np.diag(np.r_[np.full(n, HEALTH_PRIOR), s_b] ** 2)
        self._q = np.diag(np.r_[np.full(n, HEALTH_WALK), BIAS_WALK * s_b] ** 2 * dt)
        self._floor = 2.0 * NOISE_FLOOR**2
        self._noise_rate = dt / NOISE_TIME
        self.reset()

    def reset(self, envs=None) -> None:
        """Forget everything of ``envs`` (None: all): health 1, no bias, no history."""
        n, E = self.count, self.n_envs
        rows = range(E) if envs is None else list(envs)
        if envs is None:
            self._theta = np.zeros((E, n + 6))
            self._P = np.zeros((E, n + 6, n + 6))
            self._N, self._D = np.zeros((E, n)), np.zeros((E, n))  # the jump test's sums
            # ... and those of the constant it is tested against: C, c_e, c_i (one column per thruster)
            self._C, self._Ce, self._Cg = np.zeros((E, 6, 6)), np.zeros((E, 6)), np.zeros((E, 6, n))
            self._r = np.zeros((E, 6))  # the learnt noise of y per axis
            self._periods = np.zeros(E)
            self._previous = np.zeros((E, 13))
            self._valid = np.zeros(E, dtype=bool)
            self._thrust = np.zeros((E, n))  # the thrust the lag had reached at the start of the period
            self._last_seen = np.full((E, n), -np.inf)
            self._time = np.zeros(E)
        for e in rows:
            self._theta[e] = np.r_[np.ones(n), np.zeros(6)]
            self._P[e] = self._p0
            self._N[e] = self._D[e] = 0.0
            self._C[e] = self._Ce[e] = self._Cg[e] = 0.0
            self._r[e] = self._floor
            self._periods[e] = 0.0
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
        nu = self._step(np.repeat(prev, 7, axis=0), wrenches.reshape(-1, 6))[:, 7:].reshape(m, 7, 6)
        jac = np.transpose((nu[:, 1:, :] - nu[:, :1, :]) / self._delta[None, :, None], (0, 2, 1))  # (m, 6, 6)
        y = x[:, 7:] - nu[:, 0, :] + np.einsum("mij,mj->mi", jac, tau_c)  # (m, 6)
        g_all = jac @ self._b[None] * fbar[:, None, :]  # (m, 6, n) the health's columns of Phi
        model_noise = (MODEL_ERROR * np.einsum("mij,mj->mi", jac, tau_c)) ** 2
        range_ = np.where(f >= 0.0, self._max, -self._min)
        seen = np.abs(f) >= self.excitation * range_
        eye = np.eye(6)
        for r, e in enumerate(rows):
            g = g_all[r]
            phi = np.concatenate([g, eye], axis=1)
            P = self._P[e] + self._q
            theta = self._theta[e]
            err = y[r] - phi @ theta
            # the measurement noise, learnt from the innovations (each clipped at 3 sigma)
            self._periods[e] += 1.0
            rate = max(self._noise_rate, 1.0 / self._periods[e])
            self._r[e] = np.maximum((1.0 - rate) * self._r[e] + rate * np.minimum(err**2, 9.0 * self._r[e]), self._floor)
            ph = P @ phi.T
            s = phi @ ph + np.diag(self._r[e] + model_noise[r])
            # S^-1 of the gain's and the jump test's right-hand sides (and S^-1 itself), in one solve
            k = ph.shape[0]
            s_inv = np.linalg.solve(s, np.concatenate([ph.T, err[:, None], g, eye], axis=1))
            gain = s_inv[:, :k].T
            theta = theta + gain @ err
            P = P - gain @ ph.T
            P = 0.5 * (P + P.T)
            # the jump test along each thruster's own column, alone and beyond a constant
            lam, s_g, s_e = self._lambda, s_inv[:, k + 1 : k + 1 + n], s_inv[:, k]
            self._N[e] = lam * self._N[e] + g.T @ s_e
            self._D[e] = lam * self._D[e] + np.einsum("ji,ji->i", g, s_g)
            self._C[e] = lam * self._C[e] + s_inv[:, k + 1 + n :]
            self._Ce[e] = lam * self._Ce[e] + s_e
            self._Cg[e] = lam * self._Cg[e] + s_g
            d = np.where(self._D[e] > 0.0, self._D[e], 1.0)
            jump, chi = self._N[e] / d, self._N[e] ** 2 / d
            c_g = self._Cg[e]
            # C^-1 [c_e, c_1 ... c_n] (C is a sum of S^-1: positive definite)
            rhs = np.concatenate([self._Ce[e][:, None], c_g], axis=1)
            c_sol = np.linalg.solve(0.5 * (self._C[e] + self._C[e].T), rhs)
            d_beyond = self._D[e] - np.einsum("ji,ji->i", c_g, c_sol[:, 1:])
            n_beyond = self._N[e] - c_g.T @ c_sol[:, 0]
            chi_beyond = np.where(d_beyond > 1e-9 * d, n_beyond**2 / np.maximum(d_beyond, 1e-300), 0.0)
            h = np.clip(theta[:n], 0.0, 1.0)
            beyond = (chi_beyond > THRESHOLD_BEYOND_CONSTANT) & (n_beyond * self._N[e] > 0.0)  # the same sign
            fire = ((chi > THRESHOLD) & beyond) | (chi > THRESHOLD_CONSTANT)
            fire &= ((jump < -JUMP) & (h > JUMP)) | ((jump > JUMP) & (h < 1.0 - JUMP))
            for i in np.flatnonzero(fire):
                P[i, i] += 1.0
                self._N[e, i] = self._D[e, i] = 0.0
                self._Cg[e, :, i] = 0.0
            theta[:n] = h
            self._theta[e], self._P[e] = theta, P
            self._last_seen[e, seen[r]] = self._time[e] + self.dt
