"""MPPI rollout costs, collisions, weights, smoothing, determinism, closed loop and bad input."""

import warnings

import numpy as np
import pytest
from allocations import count_warp_arrays
import reference as ref
import scipy.integrate
import scipy.signal
import scipy.special
import warp as wp

from warp_mppi.kernels import costs as kcosts
from warp_mppi.kernels import reduce
from warp_mppi import load, rexrov2
from warp_mppi.obstacles import pack as obstacle_buffer
from warp_mppi.control import MPPIConfig, MPPIController
from warp_mppi.control.mppi import savgol_matrix
from warp_mppi.state import make_goal
from warp_mppi.obstacles import Cylinder, Sphere, clearance
from warp_mppi.sim import Simulator

START = make_goal([0.0, 0.0, -50.0])
FORWARD = make_goal([10.0, 0.0, -50.0])


def controller(**kw):
    obstacles = kw.pop("obstacles", ())
    return MPPIController(MPPIConfig(**kw), rexrov2("controller"), FORWARD, obstacles)


# -- costs -----------------------------------------------------------------------------------------


def quat_angle(q, g):
    d = abs(np.dot(q, g)) / (np.linalg.norm(q) * np.linalg.norm(g))
    return np.arccos(np.clip(2 * d * d - 1, -1, 1))


def up(q):
    """The body z axis in the world frame of quaternion q (xyzw), from the rotation matrix."""
    return ref.rotation(q)[:, 2]


def stopping_point(v, x, force):
    """Where each linear body axis comes to rest braking with ``force`` against the vehicle's mass and
    diagonal drag: int_0^|u| m s ds / (F + d_lin s + d_quad s^2), integrated numerically."""
    m = np.diag(v.mass_matrix)
    dl, dq = np.diag(v.damping_linear), np.diag(v.damping_quadratic)
    dist = [np.sign(x[7 + i]) * scipy.integrate.quad(lambda s, i=i: m[i] * s / (force[i] + dl[i] * s + dq[i] * s * s),
                                                     0.0, abs(x[7 + i]))[0] for i in range(3)]  # fmt: skip
    return x[:3] + ref.rotation(x[3:7]) @ np.array(dist)


def reference_costs(ctl, x0, plan, noise, samples, goals=None):
    """Costs of ``samples`` in float64; ``goals`` (T, 13): the desired state after each step (None:
    the goal at every step). With the config's ``tilt_weight`` the stage cost adds that times
    |up(q) - up(q_g)|^2; with ``terminal_braking`` b the terminal position error is taken b of the
    way to :func:`stopping_point` (braking with the action limits)."""
    cfg, v = ctl.config, ctl.vehicle
    q, qt = ctl.state_weights, ctl.terminal_weights  # the config's, or resolved for the vehicle
    lim, std = ctl.action_limits, ctl.noise_std
    goals = np.tile(ctl.goal, (cfg.horizon, 1)) if goals is None else goals

    def err(x, t):
        g = goals[t]
        return np.concatenate([x[:3] - g[:3], [quat_angle(x[3:7], g[3:7])], x[7:] - g[7:]])

    centres_body = np.array([s.center for s in v.collision_spheres])
    radii = np.array([s.radius for s in v.collision_spheres]) + cfg.collision_margin  # the margin inflates each
    out = []
    for k in samples:
        x, total = x0.copy(), 0.0
        for t in range(cfg.horizon):
            eps = noise[k, t]
            tau = np.clip(plan[t] + eps, -1, 1) * lim
            x = ref.step(v, x, tau, cfg.dt, cfg.integrator)
            e = err(x, t)
            total += e @ (q * e) + cfg.temperature * plan[t] @ (eps / std**2)
            total += cfg.tilt_weight * np.sum((up(x[3:7]) - up(goals[t][3:7])) ** 2)
            centres = x[:3] + centres_body @ ref.rotation(x[3:7]).T  # the body's spheres
            if np.any(clearance(ctl.obstacles, centres) <= radii):
                total = np.inf
                break
        if np.isfinite(total):
            if cfg.terminal_braking:
                x = x.copy()
                x[:3] += cfg.terminal_braking * (stopping_point(v, x, lim[:3]) - x[:3])
            e = err(x, cfg.horizon - 1)
            total += e @ (qt * e)
        out.append(total)
    return np.array(out)


@pytest.mark.parametrize("with_obstacles", [False, True])
def test_rollout_costs_match_reference(with_obstacles):
    obstacles = [Cylinder([3.5, -5.0, -50.0], [3.5, 5.0, -50.0], 0.4), Sphere([1.5, 0.0, -51.7], 0.3)]
    ctl = controller(samples=64, noise_std=0.3, collision_margin=0.1, obstacles=obstacles if with_obstacles else ())
    x0 = START.copy()
    x0[7:10] = [0.6, 0.1, 0.0]  # moving towards the cylinder
    ctl.command(x0)  # first call: plan becomes non-zero, so the control cost is exercised next
    plan = ctl.plan / ctl.action_limits
    ctl.command(x0)
    got = ctl.costs
    want = reference_costs(ctl, x0, plan, ctl.noise, range(16))
    assert np.all(np.isinf(got[:16]) == np.isinf(want))
    finite = np.isfinite(want)
    assert finite.sum() >= 4
    np.testing.assert_allclose(got[:16][finite], want[finite], rtol=1e-3)
    if with_obstacles:
        assert 0 < np.sum(np.isinf(got)) < 64
        assert ctl.info.collided == np.sum(np.isinf(got))


@pytest.mark.parametrize("braking", [True, 0.3])
def test_braking_terminal_cost_and_tilt_weight_match_reference(braking):
    """The terminal position taken where the vehicle would stop (True: 1) or that fraction of the way
    there, and the tilt term, against float64 (the kernel's Simpson rule for the braking distance is
    within 1 % of the integral)."""
    goal = make_goal([4.0, 1.0, -50.0], (0.0, 0.0, np.sin(0.6), np.cos(0.6)))
    ctl = MPPIController(MPPIConfig(samples=64, noise_std=0.3, collision_margin=0.1, terminal_braking=braking, tilt_weight=500.0),
                         rexrov2("controller"), goal)  # fmt: skip
    x0 = START.copy()
    x0[3:7] = [np.sin(0.1), 0.0, 0.0, np.cos(0.1)]  # rolled 0.2 rad
    x0[7:13] = [1.2, -0.4, 0.3, 0.05, -0.1, 0.2]  # fast, so that the braking distance matters
    ctl.command(x0)
    plan = ctl.plan / ctl.action_limits
    ctl.command(x0)
    want = reference_costs(ctl, x0, plan, ctl.noise, range(16))
    np.testing.assert_allclose(ctl.costs[:16], want, rtol=2e-3)
    plain = MPPIController(MPPIConfig(samples=64, noise_std=0.3), rexrov2("controller"), goal)
    plain.command(x0)
    plain.command(x0)
    assert np.max(np.abs(plain.costs[:16] / want - 1.0)) > 0.01  # the terms change the costs (by 1-3 % here)


def test_braking_term_is_off_while_a_thruster_is_lost():
    """The stopping distance brakes with the action limits: with a thruster told lost (health < 0.5)
    the costs are those of terminal_braking 0, and the term is back once it is healthy."""
    goal = make_goal([4.0, 1.0, -50.0])
    x0 = START.copy()
    x0[7:13] = [1.2, -0.4, 0.3, 0.05, -0.1, 0.2]
    costs = {}
    for name, braking, health in (("lost", 0.5, [1, 1, 0.2, 1, 1, 1]), ("plain", 0.0, None), ("healthy", 0.5, [1] * 6)):
        ctl = MPPIController(MPPIConfig(samples=64, noise_std=0.3, terminal_braking=braking), rexrov2("controller"), goal)
        if health is not None:
            ctl.set_thruster_health(health)
        ctl.command(x0)
        costs[name] = ctl.costs.copy()
    np.testing.assert_array_equal(costs["lost"], costs["plain"])
    assert np.max(np.abs(costs["healthy"] / costs["plain"] - 1.0)) > 0.01


def test_angle_error_has_no_nan_for_nearly_equal_quaternions():
    q = np.array([1e-4, -2e-4, 0.0, 1.0])
    x = START.copy()
    x[3:7] = q / np.linalg.norm(q)
    ctl = controller(samples=8, horizon=2)
    ctl.set_goal(x)  # |<q, q_g>| rounds to 1 in float32
    u = ctl.command(x)
    assert np.all(np.isfinite(ctl.costs)) and np.all(np.isfinite(u))


# -- collisions ------------------------------------------------------------------------------------


def kernel_distances(obstacles, points):
    obs = obstacle_buffer(obstacles, len(obstacles))
    pts = wp.array(np.asarray(points, np.float32), dtype=wp.vec3, device="cpu")
    out = wp.zeros((len(points), len(obstacles)), dtype=float, device="cpu")
    wp.launch(kcosts.obstacle_distance_kernel, dim=(len(points), len(obstacles)), inputs=[obs, pts], outputs=[out])
    return out.numpy()


VERTICAL = Cylinder([0, 0, 0], [0, 0, 4], 1.0)


@pytest.mark.parametrize(
    "point, distance",
    [
        ([0.0, 0.0, 2.0], -1.0),  # on the axis: penetration = radius
        ([0.5, 0.0, 2.0], -0.5),
        ([2.0, 0.0, 2.0], 1.0),  # beside
        ([1.0, 0.0, 2.0], 0.0),  # tangent to the side
        ([0.0, 0.0, 5.5], 1.5),  # beyond the top cap
        ([0.0, 0.0, -0.25], 0.25),  # beyond the bottom cap
        ([2.0, 0.0, 6.0], np.hypot(1.0, 2.0)),  # beyond the rim
        ([0.5, 0.0, 0.1], -0.1),  # inside near the bottom cap
    ],
)
def test_cylinder_distance_analytic(point, distance):
    assert kernel_distances([VERTICAL], [point])[0, 0] == pytest.approx(distance, abs=1e-6)
    assert VERTICAL.distance(point) == pytest.approx(distance, abs=1e-12)


def test_oblique_cylinder_and_sphere():
    axis = np.array([1.0, 1.0, 1.0]) / np.sqrt(3)
    cyl = Cylinder([1.0, 2.0, 3.0], np.array([1.0, 2.0, 3.0]) + 3 * axis, 0.5)
    normal = np.cross(axis, [1.0, 0, 0])
    normal /= np.linalg.norm(normal)
    mid = np.array([1.0, 2.0, 3.0]) + 1.5 * axis
    d = kernel_distances([cyl, Sphere([0, 0, 0], 2.0)], [mid + 0.8 * normal, mid + 0.2 * normal, [0, 0, 3.0]])
    np.testing.assert_allclose(d[:, 0], [0.3, -0.3, cyl.distance([0, 0, 3.0])], atol=1e-5)
    np.testing.assert_allclose(d[2, 1], 1.0, atol=1e-6)


def test_collision_agrees_with_brute_force_sampling():
    rng = np.random.default_rng(5)
    cyl = Cylinder([-1.0, 0.5, -2.0], [2.0, -1.0, 1.5], 0.8)
    # brute force: a dense point cloud of the solid cylinder; a query point collides if it is within
    # the cloud's spacing of some cloud point
    e = cyl.p2 - cyl.p1
    a = e / np.linalg.norm(e)
    u = np.cross(a, [0, 0, 1.0])
    u /= np.linalg.norm(u)
    w = np.cross(a, u)
    s, r, th = np.meshgrid(np.linspace(0, 1, 60), np.linspace(0, 1, 12), np.linspace(0, 2 * np.pi, 48))
    cloud = (
        cyl.p1
        + s.reshape(-1, 1) * e
        + (cyl.radius * r.reshape(-1, 1)) * (np.cos(th).reshape(-1, 1) * u + np.sin(th).reshape(-1, 1) * w)
    )
    pts = rng.uniform(-3, 3, (400, 3))
    d = kernel_distances([cyl], pts)[:, 0]
    nearest = np.array([np.min(np.linalg.norm(cloud - p, axis=1)) for p in pts])
    clear = np.abs(d) > 0.15  # skip points within the cloud's resolution of the surface
    assert np.all((d[clear] <= 0) == (nearest[clear] < 0.1))
    outside = d > 0.15
    np.testing.assert_allclose(d[outside], nearest[outside], atol=0.1)


# -- reduction -------------------------------------------------------------------------------------


def run_weights(costs, temperature=0.06, normalize=True, escape=None):
    """The weights kernel on one environment (a leading dimension of 1)."""
    c = wp.array(np.asarray(costs, np.float32)[None], dtype=float, device="cpu")
    hits = wp.zeros((1, len(costs)), dtype=int, device="cpu")
    esc = np.zeros(len(costs)) if escape is None else np.asarray(escape, float)
    esc = wp.array(esc.astype(np.float32)[None], dtype=float, device="cpu")
    w = wp.zeros((1, len(costs)), dtype=float, device="cpu")
    out = wp.zeros((1, reduce.OUT_SIZE), dtype=float, device="cpu")
    lam = wp.array([temperature], dtype=float, device="cpu")
    wp.launch(reduce.weights_kernel, dim=1, inputs=[c, hits, esc, lam, int(normalize), 1], outputs=[w, out])
    raw, out = w.numpy()[0], out.numpy()[0]  # unnormalised weights; eta is their sum
    assert out[reduce.OUT_ETA] == pytest.approx(raw.sum(), rel=1e-5)
    return (raw / out[reduce.OUT_ETA] if out[reduce.OUT_ETA] > 0 else raw), out


def softmin(costs, lam, normalize):
    c = np.asarray(costs, float)
    fin = np.isfinite(c)
    s = c - c[fin].min()
    if normalize and c[fin].max() > c[fin].min():
        s = s / (c[fin].max() - c[fin].min())
    w = np.where(fin, np.exp(-np.where(fin, s, 0) / lam), 0.0)
    return w / w.sum()


@pytest.mark.parametrize("normalize", [True, False])
def test_weights_match_numpy_softmin(normalize):
    costs = np.random.default_rng(1).uniform(100, 101, 500)
    costs[[3, 70]] = np.inf
    w, out = run_weights(costs, 0.06 if normalize else 0.5, normalize)
    want = softmin(costs, 0.06 if normalize else 0.5, normalize)
    np.testing.assert_allclose(w, want, rtol=1e-4, atol=1e-9)
    assert out[reduce.OUT_ESS] == pytest.approx(1 / np.sum(want**2), rel=1e-4)
    assert out[reduce.OUT_INFEASIBLE] == 2 and out[reduce.OUT_STATUS] == 0


def test_weights_all_but_one_infinite_and_all_infinite():
    w, out = run_weights([np.inf, 5.0, np.inf, np.nan])
    np.testing.assert_array_equal(w, [0, 1, 0, 0])
    assert out[reduce.OUT_ESS] == 1.0
    # none finite: the softmin runs over the escape costs (normalised), and the status says so
    escape = [250.0, 2500.3, 250.1]
    w, out = run_weights([np.inf, np.inf, np.inf], escape=escape)
    np.testing.assert_allclose(w, softmin(escape, 0.06, True), rtol=1e-4, atol=1e-9)
    assert out[reduce.OUT_STATUS] == 1.0 and out[reduce.OUT_INFEASIBLE] == 3


def test_savgol_matrix_matches_scipy_filter():
    x = np.random.default_rng(2).normal(size=(26, 6))
    a = savgol_matrix(26, 25, 5)
    np.testing.assert_allclose(a @ x, scipy.signal.savgol_filter(x, 25, 5, axis=0, mode="nearest"), atol=1e-10)
    a = savgol_matrix(11, 7, 2)
    np.testing.assert_allclose(a @ x[:11], scipy.signal.savgol_filter(x[:11], 7, 2, axis=0, mode="nearest"), atol=1e-10)


def test_smoothing_reduces_plan_roughness():
    rough, smooth = (controller(samples=256, smoothing=s, noise_std=0.3) for s in (None, (25, 5)))
    for ctl in (rough, smooth):
        for _ in range(3):
            ctl.command(START)
    tv = [np.sum(np.abs(np.diff(c.plan, axis=0))) for c in (rough, smooth)]
    assert tv[1] < 0.5 * tv[0]


# -- determinism, limits, degenerate ---------------------------------------------------------------


def commands(seed, n=5):
    ctl = controller(samples=128, seed=seed)
    return np.array([ctl.command(START) for _ in range(n)])


def test_same_seed_same_commands_different_seed_differs():
    a, b, c = commands(3), commands(3), commands(4)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_reset_restarts_the_sequence():
    ctl = controller(samples=128, seed=9)
    first = [ctl.command(START) for _ in range(3)]
    ctl.reset()
    np.testing.assert_array_equal(first, [ctl.command(START) for _ in range(3)])


def test_commands_stay_within_limits_with_huge_noise():
    ctl = controller(samples=256, noise_std=5.0, temperature=10.0)
    lim = ctl.action_limits
    for _ in range(5):
        u = ctl.command(START)
        assert np.all(np.abs(u) <= lim) and np.all(np.isfinite(u))
    assert np.all(np.abs(ctl.plan) <= lim + 1e-6)


def test_all_samples_colliding_steer_by_escape_cost_and_warn():
    ctl = controller(samples=64, obstacles=[Sphere([0.5, 0, -50], 5.0)])
    with pytest.warns(RuntimeWarning, match="finite cost"):
        u = ctl.command(START)
    assert ctl.info.all_infeasible and ctl.info.collided == 64
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= ctl.action_limits)
    w = ctl.weights
    assert w.sum() == pytest.approx(1.0, rel=1e-5) and np.count_nonzero(w) > 1
    assert ctl.info.ess > 1.0


def test_pushed_into_the_sphere_margin_it_backs_off():
    """The RexROV2 starts with its collision spheres already overlapping a cylinder 0.1 m ahead of the
    hull (every sample collides), and a current it does not know pushes it on; steering by the escape
    costs backs it off and keeps the hull clear (keeping the plan, as before, let it drift in)."""
    from warp_mppi.obstacles import hull_clearance, box_surface_points

    wall = Cylinder([1.9, 0.0, -60.0], [1.9, 0.0, -40.0], 0.5)
    ctl = controller(samples=512, obstacles=[wall])
    ctl.set_goal(make_goal([10.0, 0.0, -50.0]))
    plant = Simulator(rexrov2("plant"), current=[0.3, 0.0, 0.0])
    plant.reset(START)
    hull = box_surface_points(rexrov2().hull.size, rexrov2().hull.center)
    x, clear, infeasible = START, [], 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for _ in range(150):
            x = plant.step(ctl.command(x), 0.1)[0]
            infeasible += ctl.info.all_infeasible
            clear.append(hull_clearance([wall], x[None], hull)[0])
    assert infeasible > 0
    assert min(clear) > 0.0 and clear[0] < 0.15


def test_collision_margin_inflates_the_body_and_defaults_to_a_fraction_of_the_hull():
    """Default: 0.12 x the hull length on every sphere (RexROV2 0.312 m, BlueROV2 Heavy 0.055 m); the
    paper preset has none; an explicit margin is used as given, on the point body too."""
    for name in ("rexrov2", "bluerov2-heavy"):
        v = load(name, variant="controller")
        radii = np.array([s.radius for s in v.collision_spheres])
        ctl = MPPIController(MPPIConfig(samples=16, horizon=2), v, FORWARD)
        assert ctl.collision_margin == pytest.approx(0.12 * v.hull.size[0])
        np.testing.assert_allclose(ctl.collision_spheres[:, 3], radii + 0.12 * v.hull.size[0])
    paper = MPPIController(MPPIConfig.paper(samples=16, horizon=2), rexrov2("controller"), FORWARD)
    assert paper.collision_margin == 0.0 and paper.collision_spheres[:, 3].tolist() == [0.0]
    point = controller(samples=16, horizon=2, collision_body="point", vehicle_radius=0.2, collision_margin=0.5)
    assert point.collision_spheres[:, 3].tolist() == pytest.approx([0.7])


def test_goal_within_the_margin_is_reported():
    """A goal whose collision spheres clear a rock is fine without margin, reported with a larger one."""
    v = rexrov2("controller")
    rock = Sphere([12.2, 0.0, -50.0], 0.5)
    gap = min(np.linalg.norm(FORWARD[:3] + s.center - rock.center) - s.radius - rock.radius for s in v.collision_spheres)
    assert 0.05 < gap < 1.0
    assert not controller(samples=16, horizon=2, collision_margin=gap - 0.02, obstacles=[rock]).goal_in_obstacle
    with pytest.warns(RuntimeWarning, match="within collision_margin"):
        assert controller(samples=16, horizon=2, collision_margin=gap + 0.02, obstacles=[rock]).goal_in_obstacle


# -- closed loop -----------------------------------------------------------------------------------


def closed_loop(ctl, seconds=40.0):
    sim = Simulator(rexrov2("plant", "neutral"))
    sim.reset(START)
    x, path = START, []
    for _ in range(int(round(seconds / 0.1))):
        x = sim.step(ctl.command(x), 0.1)[0]
        path.append(x)
    return np.array(path)


def test_closed_loop_forward_reaches_goal_without_overshoot():
    path = closed_loop(controller())
    assert np.linalg.norm(path[-1, :3] - FORWARD[:3]) < 0.2
    assert path[:, 0].max() - 10.0 < 0.2


def test_closed_loop_goes_round_a_cylinder_across_the_path():
    wall = Cylinder([5.0, -1.5, -50.0], [5.0, 1.5, -50.0], 1.0)  # lying across the path
    ctl = controller(obstacles=[wall])
    path = closed_loop(ctl, 60.0)
    assert np.linalg.norm(path[-1, :3] - FORWARD[:3]) < 0.2
    assert np.min(wall.distance(path[:, :3])) > 0.0


# -- bad input -------------------------------------------------------------------------------------

BAD_CONFIG = [
    ({"samples": 0}, ValueError, "samples"),
    ({"samples": 2.5}, TypeError, "samples"),
    ({"horizon": 0}, ValueError, "horizon"),
    ({"temperature": 0.0}, ValueError, "temperature"),
    ({"temperature": float("nan")}, ValueError, "temperature"),
    ({"dt": -0.1}, ValueError, "dt"),
    ({"noise_std": 0.0}, ValueError, "noise_std"),
    ({"noise_std": [0.1, 0.1]}, ValueError, "noise_std"),
    ({"state_weights": [-1] + [1] * 9}, ValueError, "state_weights"),
    ({"terminal_weights": [1] * 9}, ValueError, "terminal_weights"),
    ({"action_limits": [0] * 6}, ValueError, "action_limits"),
    ({"smoothing": (24, 3)}, ValueError, "window"),
    ({"smoothing": (27, 3)}, ValueError, "window"),
    ({"smoothing": (7, 7)}, ValueError, "order"),
    ({"integrator": "verlet"}, ValueError, "integrator"),
    ({"tail": "random"}, ValueError, "tail"),
    ({"vehicle_radius": -1.0}, ValueError, "vehicle_radius"),
    ({"collision_margin": -0.1}, ValueError, r"collision_margin \(m\) must be a finite number >= 0"),
    ({"collision_margin": float("nan")}, ValueError, "collision_margin"),
    ({"tilt_weight": -1.0}, ValueError, r"tilt_weight must be a finite number >= 0"),
    ({"terminal_braking": "yes"}, TypeError, "terminal_braking"),
    ({"terminal_braking": 1.5}, ValueError, r"terminal_braking \(fraction of the stopping distance\) must be a finite number >= 0 and <= 1"),
    ({"seed": -3}, ValueError, "seed"),
]


@pytest.mark.parametrize("fields, error, word", BAD_CONFIG)
def test_bad_config_is_rejected(fields, error, word):
    with pytest.raises(error, match=word):
        MPPIConfig(**fields)


@pytest.mark.parametrize(
    "make, error, word",
    [
        (lambda: Cylinder([0, 0, 0], [0, 0, 1], 0.0), ValueError, "radius"),
        (lambda: Cylinder([0, 0, 0], [0, 0, 0], 1.0), ValueError, "p1 and p2"),
        (lambda: Cylinder([0, 0], [0, 0, 1], 1.0), ValueError, "p1"),
        (lambda: Sphere([0, 0, np.nan], 1.0), ValueError, "center"),
        (lambda: controller(obstacles=["rock"]), TypeError, "obstacles"),
        (lambda: controller().set_goal(np.full(13, np.nan)), ValueError, "goal"),
        (lambda: controller().set_goal(np.zeros(13)), ValueError, "goal"),
        (lambda: controller().command(np.full(13, np.nan)), ValueError, "state"),
        (lambda: controller().command(np.zeros(7)), ValueError, "state"),
        (lambda: MPPIController({"samples": 10}, rexrov2("controller"), FORWARD), TypeError, "config"),
    ],
)
def test_bad_controller_input_is_rejected(make, error, word):
    with pytest.raises(error, match=word):
        make()


def test_normal_quantile_matches_scipy():
    from warp_mppi.kernels import rollout

    q = np.concatenate([np.linspace(-0.5 + 2**-25, 0.5 - 2**-25, 20001), 0.5 - 2.0 ** -np.arange(2, 26)])
    q = q.astype(np.float32)
    out = wp.zeros(len(q), dtype=float, device="cpu")
    wp.launch(rollout.normal_quantile_kernel, dim=len(q), inputs=[wp.array(q, dtype=float, device="cpu")], outputs=[out])
    want = scipy.special.ndtri(0.5 + q.astype(np.float64))
    assert np.all(np.isfinite(out.numpy()))
    assert np.max(np.abs(out.numpy() - want) / np.maximum(1.0, np.abs(want))) < 2e-6


def test_noise_statistics():
    ctl = controller(samples=4000, noise_std=[0.1, 0.2, 0.3, 0.1, 0.2, 0.3])
    ctl.command(START)
    eps = ctl.noise.reshape(-1, 6)
    np.testing.assert_allclose(eps.std(axis=0), [0.1, 0.2, 0.3, 0.1, 0.2, 0.3], rtol=0.01)
    np.testing.assert_allclose(eps.mean(axis=0), 0.0, atol=0.003)
    assert abs(np.corrcoef(eps[:, 0], eps[:, 1])[0, 1]) < 0.01


def test_thread_count_does_not_change_results():
    a = controller(samples=999, threads=1)
    b = controller(samples=999, threads=3)
    for _ in range(3):
        np.testing.assert_array_equal(a.command(START), b.command(START))
    np.testing.assert_array_equal(a.costs, b.costs)


def test_no_warp_allocation_in_steady_state(monkeypatch):
    """After the first command, command() creates no Warp array (no device memory) on the CPU."""
    ctl = controller(samples=500, obstacles=[Sphere([5.0, 0.0, -50.0], 1.0)])
    ctl.command(START)
    created = count_warp_arrays(monkeypatch)
    for _ in range(20):
        ctl.command(START)
    monkeypatch.undo()
    assert created == []


def test_no_warp_allocation_while_following_a_path(monkeypatch):
    """A path's reference is evaluated on the device each command without a new Warp array."""
    from warp_mppi.reference import Path

    ctl = controller(samples=500)
    ctl.set_path(Path([[0, 0, -50], [10, 0, -50], [10, 5, -50]], speed=0.5, corner_radius=1.0))
    ctl.command(START)
    created = count_warp_arrays(monkeypatch)
    x = START.copy()
    for k in range(20):
        x[0] = 0.1 * k
        ctl.command(x)
    monkeypatch.undo()
    assert created == [] and ctl.reference_progress == pytest.approx(1.9, abs=1e-4)
