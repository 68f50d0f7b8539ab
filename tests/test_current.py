"""A water current: the model's current terms for every shipped vehicle, and the holding wrench of
the tail "hover" with a current the controller is told (``set_current``), against the independent
float64 reference (tests/reference.py)."""

import numpy as np
import pytest
import reference as ref
from scipy.spatial.transform import Rotation

from warp_mppi import load, model
from warp_mppi.control import MPPIConfig, MPPIController
from warp_mppi.sim import Simulator
from warp_mppi.state import make_goal, make_state
from warp_mppi.vehicles import builtin_vehicles


@pytest.mark.parametrize("name", builtin_vehicles())
@pytest.mark.parametrize("variant", ["plant", "controller"])
def test_current_terms_of_every_shipped_vehicle_match_reference(name, variant):
    """Relative-velocity damping, added-mass Coriolis C_A(nu_r) nu_r and the turning body-frame current
    M_A [-omega x R^T v_c; 0], on rotating states (the reference's derivative with and without the
    current, so that the current's share itself is compared)."""
    v = load(name, variant=variant)
    rng = np.random.default_rng(5)
    x = ref.random_states(rng, 200)
    x[:, 7:] *= 0.3 if name != "rexrov2" else 1.0  # a small vehicle moves slower
    u = rng.uniform(-1, 1, (200, 6)) * np.asarray(v.action_limits)
    current = np.array([0.2, -0.3, 0.05])
    got = model.derivative(v, x, u, current=current) - model.derivative(v, x, u)
    want = np.array([ref.derivative(v, xi, ui, current) - ref.derivative(v, xi, ui) for xi, ui in zip(x, u)])
    scale = np.abs(want[:, 7:]).max(axis=0)
    assert np.all(scale > 0.0)
    np.testing.assert_allclose(got[:, 7:] / scale, want[:, 7:] / scale, rtol=0.0, atol=2e-3)


def holding_wrench(v, x, current):
    """The body wrench that keeps a still vehicle (twist 0) still in ``current``: tau with nu_dot = 0,
    -(M_RB + M_A) nu_dot(tau = 0)."""
    still = x.copy()
    still[7:] = 0.0
    mass = ref.mass_rigid_body(v) + v.added_mass
    return -mass @ ref.derivative(v, still, np.zeros(6), current)[7:]


@pytest.mark.parametrize("name", ["rexrov2", "bluerov2-heavy"])
def test_hover_tail_holds_the_model_still_in_a_known_current(name):
    """The step appended after the shift (``tail="hover"``, no smoothing: the plan's last row) is the
    wrench that holds the model still at the measured attitude, the drag of the current it was told
    included: without it, it pushes against the restoring force only, and the end of every plan
    drifts with the current."""
    v = load(name, variant="controller")
    current = np.array([0.25, -0.15, 0.0]) * (0.5 if name == "bluerov2-heavy" else 1.0)
    q = Rotation.from_euler("ZYX", [2.0, -0.03, 0.05]).as_quat()  # xyzw: heading across the current, slightly tilted
    x = make_state([0.0, 0.0, -50.0], q)
    cfg = MPPIConfig(samples=32, horizon=4, smoothing=None, tail="hover", estimate_disturbance=False)
    ctl = MPPIController(cfg, v, make_goal([0.0, 0.0, -50.0]))
    ctl.set_current(current)
    ctl.command(x)
    want = holding_wrench(v, x, current)
    assert np.all(np.abs(want) < ctl.action_limits)  # within the limits: the tail is not clipped
    drag = want - holding_wrench(v, x, np.zeros(3))
    assert np.linalg.norm(drag[:2]) > 0.5  # N: the current's share is not negligible
    np.testing.assert_allclose(ctl.plan[-1], want, rtol=1e-4, atol=1e-3 * np.linalg.norm(want))


def test_known_current_holds_station_without_an_upstream_offset():
    """A still vehicle in a current, the plant being the controller's own model and the controller told
    the current: it holds its goal. The current's drag on a still vehicle is even in its velocity to
    second order (d_quad (v_c - v)^2 for |v| < v_c), so rollouts whose velocities the sampled noise
    spreads about zero would drift downstream on average, and a plan that centres them would hold the
    vehicle upstream (about 0.07 m here); the rollouts linearise the current's drag about the
    noise-free plan, which leaves no such mean."""
    v = load("bluerov2-heavy", variant="controller")
    current = np.array([0.03, 0.08, 0.0])
    goal = make_goal([0.0, 0.0, -50.0], [0.0, 0.0, 1.0, 0.0])  # heading 180 deg
    sim = Simulator(v, physics_dt=0.1, integrator="rk2", thrusters=False, current=current)
    sim.reset(goal)
    ctl = MPPIController(MPPIConfig(samples=512), v, goal)
    ctl.set_current(current)
    x, held = goal, []
    for k in range(250):
        x = sim.step(ctl.command(x), 0.1)[0]
        if k >= 150:
            held.append(x[:3])
    offset = np.mean(held, axis=0) - goal[:3]
    assert np.linalg.norm(offset[:2]) < 0.02, offset
