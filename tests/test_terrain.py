"""The seafloor: heightmap files and their bad input, the surface in the rollout against a float64
reference, collisions with the bottom in both CPU rollouts, the altitude rule, metrics, the
terrain-survey built-in."""

import json
import sys
import warnings

import numpy as np
import pytest
import scipy.interpolate
import warp as wp

from warp_mppi import rexrov2
from warp_mppi.control import MPPIBatch, MPPIConfig, MPPIController
from warp_mppi.experiments import get_scenario, load_scenario
from warp_mppi.experiments.metrics import compute_metrics
from warp_mppi.kernels import terrain as kterrain
from warp_mppi.state import make_goal
from warp_mppi.terrain import MAX_CELLS, Seafloor, WorldBuffers, load_seafloor, synthetic_seabed

START = make_goal([0.0, 0.0, -50.0])
GOAL = make_goal([8.0, 0.0, -50.0])


def rough_floor(depth=-53.0):
    return synthetic_seabed(3, (-20.0, -20.0), (30.0, 20.0), 0.5, depth=depth, slope=(0.03, -0.01), roughness=0.4,
                            ridges=[(2.0, 4.0, (4.0, 0.0), 90.0)])  # fmt: skip


def reference_surface(floor: Seafloor, x, y):
    """float64 bilinear interpolation by SciPy (points clamped into the map: the edge values held)."""
    xs = floor.origin[0] + floor.cell * np.arange(floor.shape[1])
    ys = floor.origin[1] + floor.cell * np.arange(floor.shape[0])
    f = scipy.interpolate.RegularGridInterpolator((ys, xs), floor.heights, method="linear")
    return f(np.stack([np.clip(y, ys[0], ys[-1]), np.clip(x, xs[0], xs[-1])], -1))


def test_surface_matches_a_float64_reference_on_the_host_and_in_the_kernel():
    floor = rough_floor()
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-25, 35, 4000), rng.uniform(-25, 25, 4000), rng.uniform(-56, -48, 4000)])
    want = reference_surface(floor, pts[:, 0], pts[:, 1])
    np.testing.assert_allclose(floor.height(pts[:, 0], pts[:, 1]), want, rtol=0, atol=1e-9)
    # distance to the tangent plane: the gradient by central differences of the reference
    e = 1e-4
    gx = (reference_surface(floor, pts[:, 0] + e, pts[:, 1]) - reference_surface(floor, pts[:, 0] - e, pts[:, 1])) / (2 * e)
    gy = (reference_surface(floor, pts[:, 0], pts[:, 1] + e) - reference_surface(floor, pts[:, 0], pts[:, 1] - e)) / (2 * e)
    inside = (np.abs(np.mod((pts[:, :2] - floor.origin) / floor.cell + 0.5, 1.0) - 0.5) > 1e-3).all(axis=1)
    inside &= (pts[:, 0] > -20) & (pts[:, 0] < 30) & (pts[:, 1] > -20) & (pts[:, 1] < 20)  # no kink under the point
    dist = (pts[:, 2] - want) / np.sqrt(1 + gx**2 + gy**2)
    np.testing.assert_allclose(floor.distance(pts)[inside], dist[inside], atol=1e-6)
    buffers = WorldBuffers(floor, "cpu")
    out = wp.zeros(len(pts), dtype=wp.vec3)
    wp.launch(kterrain.seafloor_kernel, dim=len(pts), inputs=[buffers.world, wp.array(pts.astype(np.float32), dtype=wp.vec3)],
              outputs=[out])  # fmt: skip
    got = out.numpy()
    np.testing.assert_allclose(got[:, 0], want, atol=2e-5)  # float32 coordinates near 50 m
    np.testing.assert_allclose(got[inside, 1], dist[inside], atol=5e-4)
    high = pts[:, 2] > floor.top  # culled: a point above the map's highest height cannot touch it
    assert high.any() and not high.all()
    np.testing.assert_array_equal(got[high, 2], -np.inf)
    low = ~high & inside
    np.testing.assert_allclose(got[low, 2], -floor.distance(pts[low]), atol=5e-4)  # world_depth at radius 0


def _point_controller(floor, rollout, **kw):
    cfg = MPPIConfig(samples=256, collision_body="point", vehicle_radius=0.3, collision_margin=0.2, store_rollouts=True,
                     cpu_rollout=rollout, **kw)  # fmt: skip
    return MPPIController(cfg, rexrov2("controller"), make_goal([6.0, 0.0, -53.0]), seafloor=floor)


@pytest.mark.filterwarnings("ignore:MPPI. no sampled trajectory:RuntimeWarning")  # some commands: all collide
@pytest.mark.filterwarnings("ignore:MPPI. the goal position:RuntimeWarning")  # a goal in the ridge, on purpose
def test_samples_that_touch_the_bottom_collide_in_both_rollouts():
    """The point body (radius 0.5 m with its margin): a sample collides at the first step whose
    position is within 0.5 m of the seafloor (NumPy distance), and the lanes rollout gives the scalar
    kernel's numbers bit for bit."""
    floor = rough_floor(depth=-52.0)
    lanes, scalar = _point_controller(floor, "lanes"), _point_controller(floor, "scalar")
    x = START.copy()
    x[7:10] = [1.0, 0.0, -0.6]  # heading down into the ridge
    for step in range(3):
        np.testing.assert_array_equal(lanes.command(x), scalar.command(x))
        np.testing.assert_array_equal(lanes.costs, scalar.costs)
        np.testing.assert_array_equal(lanes.escape_costs, scalar.escape_costs)
        np.testing.assert_array_equal(lanes.rollout_positions, scalar.rollout_positions)
    positions = lanes.rollout_positions[:, 1:]  # (K, T, 3), held at the collision point after it
    gap = floor.distance(positions) - 0.5
    collided = ~np.isfinite(lanes.costs)
    assert 0 < collided.sum() < len(collided)
    clear = (np.abs(gap) > 1e-3).all(axis=1)  # float32 borderline cases left out
    np.testing.assert_array_equal(collided[clear], (gap <= 0).any(axis=1)[clear])


@pytest.mark.filterwarnings("ignore:MPPI. no sampled trajectory:RuntimeWarning")  # some commands: all collide
def test_the_vehicle_spheres_collide_with_the_bottom_in_both_rollouts():
    floor = rough_floor(depth=-53.6)
    ctls = [MPPIController(MPPIConfig(samples=300, cpu_rollout=r), rexrov2("controller"), GOAL, seafloor=floor)
            for r in ("lanes", "scalar")]  # fmt: skip
    x = START.copy()
    x[7:10] = [0.6, 0.0, -0.1]
    for _ in range(3):
        np.testing.assert_array_equal(ctls[0].command(x), ctls[1].command(x))
        np.testing.assert_array_equal(ctls[0].costs, ctls[1].costs)
    assert 0 < ctls[0].info.collided < 300
    free = MPPIController(MPPIConfig(samples=300), rexrov2("controller"), GOAL)
    free.command(x)
    assert free.info.collided == 0


def test_altitude_over_a_flat_bottom_is_the_goal_at_that_depth():
    """Over a flat seabed at -57 m, ``altitude`` 4.2 m (of the hull's bottom, 0.8 m below the
    RexROV2's reference point: its 1.6 m tall hull box is centred on it) asks for z = -52 m at every
    sample and step: the same costs as the goal at -52 m without the altitude rule (and no collision
    so far above it)."""
    flat = Seafloor(np.full((10, 12), -57.0), origin=(-20.0, -20.0), cell=5.0)
    cfg = MPPIConfig(samples=200)
    follow = MPPIController(cfg, rexrov2("controller"), GOAL, seafloor=flat, altitude=4.2)
    deep = MPPIController(cfg, rexrov2("controller"), make_goal([8.0, 0.0, -52.0]), seafloor=flat)
    for _ in range(3):
        # float32: the altitude rule adds w_z ((z - h - a)^2 - (z - z_goal)^2) to the cost, rounded
        np.testing.assert_allclose(follow.command(START), deep.command(START), rtol=1e-4, atol=1e-3)
        np.testing.assert_allclose(follow.costs, deep.costs, rtol=1e-6)
    assert follow.altitude == 4.2 and deep.altitude is None
    follow.set_altitude(None)  # back to the goal's depth: the plain controller's costs
    plain = MPPIController(cfg, rexrov2("controller"), GOAL, seafloor=flat)
    follow.reset()
    np.testing.assert_array_equal(follow.command(START), plain.command(START))
    np.testing.assert_array_equal(follow.costs, plain.costs)


def test_altitude_is_evaluated_under_each_sample():
    """Over a slope, the altitude rule gives each sample the depth under its own position: the costs
    differ from any single goal depth, and a batch's environments keep their own altitudes."""
    slope = Seafloor(np.array([[-62.0, -52.0]] * 2), origin=(-10.0, -10.0), cell=20.0)  # dz/dx = 0.5
    batch = MPPIBatch(MPPIConfig(samples=128), rexrov2("controller"), [GOAL, GOAL], seafloor=slope, altitude=[3.0, None])
    np.testing.assert_array_equal(np.isnan(batch.altitudes), [False, True])
    batch.command([START, START])
    single = MPPIController(MPPIConfig(samples=128), rexrov2("controller"), GOAL, seafloor=slope)
    single.command(START)
    np.testing.assert_array_equal(batch.costs[1], single.costs)
    lanes, scalar = (MPPIController(MPPIConfig(samples=128, cpu_rollout=r), rexrov2("controller"), GOAL, seafloor=slope,
                                    altitude=3.0) for r in ("lanes", "scalar"))  # fmt: skip
    np.testing.assert_array_equal(lanes.command(START), scalar.command(START))
    np.testing.assert_array_equal(lanes.costs, scalar.costs)
    np.testing.assert_array_equal(lanes.costs, batch.costs[0])
    flat_goal = MPPIController(MPPIConfig(samples=128), rexrov2("controller"), make_goal([8.0, 0.0, -54.0]))
    flat_goal.command(START)
    assert not np.allclose(batch.costs[0], flat_goal.costs, rtol=1e-3)


def test_altitude_needs_a_seafloor_and_a_positive_value():
    with pytest.raises(ValueError, match="needs a seafloor"):
        MPPIController(MPPIConfig(samples=16), rexrov2("controller"), GOAL, altitude=2.0)
    with pytest.raises(ValueError, match="altitude"):
        MPPIController(MPPIConfig(samples=16), rexrov2("controller"), GOAL, seafloor=rough_floor(), altitude=-1.0)
    with pytest.raises(TypeError, match="Seafloor"):
        MPPIController(MPPIConfig(samples=16), rexrov2("controller"), GOAL, seafloor=np.zeros((4, 4)))


# -- files ----------------------------------------------------------------------------------------


def test_npy_npz_and_xyz_load_the_same_map(tmp_path):
    floor = rough_floor()
    np.save(tmp_path / "a.npy", floor.heights)
    np.savez(tmp_path / "b.npz", heights=floor.heights, origin=floor.origin, cell=floor.cell)
    jj, ii = np.mgrid[: floor.shape[0], : floor.shape[1]]
    xyz = np.column_stack([(floor.origin[0] + ii * floor.cell).ravel(), (floor.origin[1] + jj * floor.cell).ravel(),
                           floor.heights.ravel()])  # fmt: skip
    np.savetxt(tmp_path / "c.xyz", np.random.default_rng(0).permutation(xyz), fmt="%.9f", delimiter=",")
    maps = [load_seafloor(tmp_path / "a.npy", origin=floor.origin, cell=floor.cell), load_seafloor(tmp_path / "b.npz"),
            load_seafloor(tmp_path / "c.xyz")]  # fmt: skip
    for m in maps:
        np.testing.assert_allclose(m.heights, floor.heights, atol=1e-8)
        np.testing.assert_allclose(m.origin, floor.origin, atol=1e-8)
        assert m.cell == pytest.approx(floor.cell)
    shifted = load_seafloor(tmp_path / "c.xyz", origin=(100.0, -5.0))
    np.testing.assert_allclose(shifted.origin, floor.origin + [100.0, -5.0], atol=1e-8)


def test_scattered_xyz_points_are_gridded_on_the_cell(tmp_path):
    rng = np.random.default_rng(2)
    pts = rng.uniform(0.0, 10.0, (3000, 2))
    z = -40.0 + 0.1 * pts[:, 0] - 0.05 * pts[:, 1]  # a plane: linear interpolation is exact inside the hull
    np.savetxt(tmp_path / "s.xyz", np.column_stack([pts, z]))
    with pytest.raises(ValueError, match="not a complete square lattice; give a cell"):
        load_seafloor(tmp_path / "s.xyz")
    m = load_seafloor(tmp_path / "s.xyz", cell=0.5)
    x, y = 2.0 + 6.0 * rng.random(100), 2.0 + 6.0 * rng.random(100)
    np.testing.assert_allclose(m.height(x, y), -40.0 + 0.1 * x - 0.05 * y, atol=1e-6)


def _geotiff(path, heights, *, geographic=False, scale=(2.0, 2.0), tie=(500000.0, 4100000.0), nodata=None):
    tifffile = pytest.importorskip("tifffile")
    keys = [1, 1, 0, 2, 1024, 0, 1, 2 if geographic else 1, 1025, 0, 1, 1]  # model type, PixelIsArea
    tags = [(33550, "d", 3, (scale[0], scale[1], 0.0)), (33922, "d", 6, (0.0, 0.0, 0.0, tie[0], tie[1], 0.0)),
            (34735, "H", len(keys), keys)]  # fmt: skip
    if nodata is not None:
        tags.append((42113, "s", 0, str(nodata)))
    tifffile.imwrite(path, heights.astype(np.float32), extratags=tags)


def test_geotiff_in_projected_metres_gives_origin_and_cell(tmp_path):
    h = np.arange(12.0).reshape(3, 4) - 60.0  # row 0 is the north edge
    _geotiff(tmp_path / "b.tif", h)
    m = load_seafloor(tmp_path / "b.tif", origin=(-500000.0, -4100000.0))
    assert m.cell == 2.0
    np.testing.assert_allclose(m.origin, [1.0, -5.0])  # the south-west pixel's centre
    np.testing.assert_allclose(m.heights, h[::-1])
    assert m.height(1.0, -5.0) == pytest.approx(h[2, 0]) and m.height(7.0, -1.0) == pytest.approx(h[0, 3])
    with pytest.raises(ValueError, match="cell comes from its geotransform"):
        load_seafloor(tmp_path / "b.tif", cell=1.0)


@pytest.mark.parametrize(
    "case, message",
    [
        ("missing", "seafloor file .*missing.npy cannot be read: No such file"),
        ("empty", "seafloor file .*empty.npy is empty"),
        ("nan", r"seafloor file .*nan.npy: 2 heights are not finite \(NaN or nodata\), the first at \[1, 2\]; fill"),
        ("shape", r"must hold a 2-D \(ny, nx\) array with ny, nx >= 2, got shape \(5,\)"),
        ("no-cell", "cell must be given"),
        ("too-large", f"heights exceed the {MAX_CELLS} allowed"),
        ("text", "not NumPy data"),
        ("geographic", "geographic CRS .* reproject it to projected metres"),
        ("nodata", "heights are not finite"),
        ("suffix", r"must be one of \.npy, \.npz, \.xyz, \.tif, \.tiff"),
        ("xyz", "point 2 must be three numbers x y z"),
        ("dir", "it is a directory, not a regular file"),
    ],
)
def test_bad_seafloor_files_are_refused_with_the_file_and_the_problem(tmp_path, case, message):
    p = tmp_path / f"{case}.npy"
    kw = {"origin": (0.0, 0.0), "cell": 1.0}
    if case == "empty":
        p.write_bytes(b"")
    elif case == "nan":
        h = np.zeros((4, 5))
        h[1, 2] = h[3, 0] = np.nan
        np.save(p, h)
    elif case == "shape":
        np.save(p, np.zeros(5))
    elif case == "no-cell":
        np.save(p, np.zeros((3, 3)))
        kw = {"origin": (0.0, 0.0)}
    elif case == "too-large":  # only the header: the size is refused before any data is read
        with open(p, "wb") as fh:
            np.lib.format.write_array_header_1_0(fh, {"descr": "<f4", "fortran_order": False, "shape": (9000, 9000)})
    elif case == "text":
        p.write_text("not an array")
    elif case in ("geographic", "nodata"):
        p = tmp_path / f"{case}.tif"
        h = np.full((3, 3), -20.0)
        h[1, 1] = -9999.0
        _geotiff(p, h, geographic=case == "geographic", nodata=-9999 if case == "nodata" else None)
        kw = {}
    elif case == "suffix":
        p = tmp_path / "map.csv"
        p.write_text("1,2,3")
    elif case == "xyz":
        p = tmp_path / "xyz.xyz"
        p.write_text("0 0 -10\n1 0 deep\n")
        kw = {}
    elif case == "dir":
        p = tmp_path / "dir.npy"
        p.mkdir()
    with pytest.raises(ValueError, match=message) as info:
        load_seafloor(p, **kw)
    assert "\n" not in str(info.value)


def test_scenario_file_with_a_seafloor_and_a_start_below_it(tmp_path):
    floor = rough_floor()
    (tmp_path / "maps").mkdir()
    np.save(tmp_path / "maps" / "bed.npy", floor.heights)
    data = {"name": "low", "waypoints": [[8.0, 0.0, -50.0]], "duration": 1.0, "altitude": 2.5,
            "seafloor": {"heightmap": "maps/bed.npy", "origin": floor.origin.tolist(), "cell": floor.cell}}  # fmt: skip
    (tmp_path / "s.json").write_text(json.dumps(data))
    sc = load_scenario(tmp_path / "s.json")
    np.testing.assert_array_equal(sc.seafloor.heights, floor.heights)
    assert sc.altitude == 2.5
    data["start"] = [4.0, 0.0, float(floor.height(4.0, 0.0)) + 0.5]  # the hull reaches 0.8 m down
    (tmp_path / "s.json").write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"scenario file .*s.json: start .* puts the hull .* m below the seafloor"):
        load_scenario(tmp_path / "s.json")
    data["seafloor"]["heightmap"] = True
    (tmp_path / "s.json").write_text(json.dumps(data))
    with pytest.raises(ValueError, match="seafloor.heightmap must be a string"):
        load_scenario(tmp_path / "s.json")


def test_seafloor_metrics_count_contacts_as_collisions():
    t = np.arange(5) * 0.1
    zeros = np.zeros((5, 6))
    m = compute_metrics(t, zeros, zeros[:4], 0.1, np.full(5, np.inf), np.ones(4), hull_clearances=np.full(5, np.inf),
                        seafloor_altitudes=np.array([1.0, 0.4, -0.1, 0.0, 0.7]))  # fmt: skip
    assert m["min_altitude"] == pytest.approx(-0.1) and m["seafloor_contacts"] == 2 and m["collisions"] == 2
    m = compute_metrics(t, zeros, zeros[:4], 0.1, np.full(5, np.inf), np.ones(4), hull_clearances=np.full(5, np.inf))
    assert m["min_altitude"] is None and m["seafloor_contacts"] is None and m["collisions"] == 0


def test_terrain_survey_is_generated_and_scaled():
    rex, blue = get_scenario("terrain-survey"), get_scenario("terrain-survey", vehicle="bluerov2_heavy")
    s = blue.altitude / rex.altitude
    assert rex.altitude == 2.0 and s == pytest.approx(0.575 / 1.5)  # by the BlueROV2's width
    np.testing.assert_array_equal(rex.seafloor.heights, get_scenario("terrain-survey").seafloor.heights)  # seeded
    # the start's hull bottom (0.8 m and 0.127 m below the reference points) is at the altitude
    assert rex.seafloor.altitude(rex.start[:3]) == pytest.approx(2.0 + 0.8)
    assert blue.seafloor.altitude(blue.start[:3]) == pytest.approx(blue.altitude + 0.254 / 2)
    h = rex.seafloor
    rel = h.heights - h.heights.mean()
    assert 4.0 < np.ptp(rel) < 8.0  # the 4 m ridge on the roughness and the slope
    np.testing.assert_allclose(blue.seafloor.heights - blue.seafloor.heights[0, 0], s * (h.heights - h.heights[0, 0]),
                               atol=1e-9)  # fmt: skip
    assert rex.current == pytest.approx((0.0, 0.2, 0.0))
    # the survey line's weights: the task weights' position and linear velocity x 3 (then per hull length)
    assert rex.state_weights == (30.0, 30.0, 30.0, 100.0, 30.0, 30.0, 0.0, 10.0, 10.0, 10.0)
    assert blue.state_weights[:3] == pytest.approx([30.0 / (0.457 / 2.6) ** 2] * 3)


def test_terrain_script_prints_the_table_and_the_targets(tmp_path, monkeypatch, capsys):
    from scripts import SHORT, run_script

    assert run_script("terrain.py", [*SHORT, "--out", str(tmp_path)], monkeypatch) == 0
    text = (tmp_path / "terrain_rexrov2.md").read_text()
    assert "| terrain-survey | mppi | 0 |" in text and "| harbour | mppi |" in text
    assert "altitude rms <= 0.3 m:" in text and "final error <= 0.05 m:" in text


def test_a_batch_shares_the_seafloor_and_equals_the_runs_alone():
    from warp_mppi.experiments import make_controller, run, run_batch

    sc = get_scenario("terrain-survey", duration=1.0)
    cfg = MPPIConfig(samples=64, horizon=8, state_weights=sc.state_weights, dt=sc.control_period)
    other = sc.replace(altitude=3.0)
    batch = run_batch([sc, other], configs=[cfg, cfg])
    for result, scenario in zip(batch, (sc, other)):
        alone = run(scenario, make_controller("mppi", scenario, config=cfg))
        np.testing.assert_array_equal(result.states, alone.states)
        assert result.metrics["min_altitude"] == alone.metrics["min_altitude"]
    with pytest.raises(ValueError, match=r"scenarios\[1\].seafloor differs .* share one seafloor"):
        run_batch([sc, get_scenario("harbour", duration=1.0)], configs=[cfg, cfg])


def test_the_altitude_error_is_the_hull_bottoms():
    """``altitude_rms_error`` measures the height of the hull's bottom (0.8 m below the RexROV2's
    reference point) above the seabed straight under it, against the altitude asked."""
    from warp_mppi.experiments.metrics import altitude_metrics

    sc = get_scenario("terrain-survey")
    s = np.linspace(0.0, sc.path.length, 400)
    xy = np.array([sc.path.point_at(v)[:2] for v in s])
    states = np.tile(START, (len(s), 1))
    states[:, :2] = xy
    high = np.where(np.arange(len(s)) % 2 == 0, 0.3, -0.3)  # alternately 0.3 m above and below the altitude
    states[:, 2] = sc.seafloor.height(xy[:, 0], xy[:, 1]) + 0.8 + sc.altitude + high
    assert altitude_metrics(sc, rexrov2().hull, states)["altitude_rms_error"] == pytest.approx(0.3)
    states[:, 2] -= 0.8  # the reference point at the altitude: the hull's bottom 0.8 m lower
    error = altitude_metrics(sc, rexrov2().hull, states)["altitude_rms_error"]
    assert error == pytest.approx(np.sqrt(0.8**2 + 0.3**2), rel=0.05)  # 0.8 +- 0.3 over the counted states
    assert altitude_metrics(sc.replace(altitude=None), rexrov2().hull, states)["altitude_rms_error"] is None


def test_a_path_flown_through_the_bottom_is_not_completed():
    """``completed`` needs the end reached with nothing touched on the way: the PID baselines hold the
    path's depth, not the altitude, and fly through the terrain-survey's ridge."""
    from warp_mppi.experiments.metrics import reference_metrics

    sc = get_scenario("terrain-survey")
    s = np.linspace(0.0, sc.path.length, 800)
    states = np.tile(START, (len(s), 1))
    states[:, :3] = [sc.path.point_at(v) for v in s]
    t = np.arange(len(s)) * sc.path.duration / (len(s) - 1)
    touched = np.zeros(len(s), bool)
    clean = reference_metrics(sc, 2.6, t, states, touched)
    assert clean["completed"] and clean["time_to_complete"] is not None
    touched[300] = True  # one state with the hull in the seafloor
    hit = reference_metrics(sc, 2.6, t, states, touched)
    assert not hit["completed"] and hit["time_to_complete"] is None
    assert hit["cross_track_rms_error"] == clean["cross_track_rms_error"]


def test_the_pid_baselines_hold_the_altitude_over_the_seafloor_under_them():
    """With an altitude, line-of-sight guidance aims the pose controller at the hull's bottom that
    high above the seafloor under the vehicle (a DVL's altitude hold), horizontally along a path."""
    from warp_mppi.control import PID
    from warp_mppi.control.los import LineOfSight
    from warp_mppi.experiments import make_controller

    slope = Seafloor(np.array([[-62.0, -52.0]] * 2), origin=(-10.0, -10.0), cell=20.0)  # dz/dx = 0.5
    pid = PID(GOAL, rexrov2().action_limits, dt=0.1)
    los = LineOfSight(pid, hull_length=2.6, dt=0.1, seafloor=slope, altitude=3.0, bottom_depth=0.8)
    los.set_goal(GOAL)
    x = START.copy()
    x[0] = 2.0  # h(2, 0) = -56 m
    los.command(x)
    assert pid.goal[2] == pytest.approx(-56.0 + 0.8 + 3.0) and pid.goal[0] == GOAL[0]
    np.testing.assert_array_equal(los.goal, GOAL)
    los.set_altitude(None)  # the goal's own depth again
    los.command(x)
    assert pid.goal[2] == GOAL[2] and los.altitude is None
    with pytest.raises(ValueError, match="needs a seafloor"):
        LineOfSight(pid, hull_length=2.6, dt=0.1, altitude=3.0)
    sc = get_scenario("terrain-survey")
    ctl = make_controller("pid", sc)
    x = sc.start.copy()
    x[:2] += [3.0, 0.4]  # on the first leg, 0.4 m to its left, the start's depth
    ctl.command(x)
    want = sc.seafloor.height(x[0], x[1]) + 0.8 + 2.0
    assert ctl.altitude == 2.0 and ctl.inner.goal[2] == pytest.approx(want)
    assert ctl.inner.goal[0] > x[0] and ctl.inner.goal[1] < x[1]  # ahead, back towards the line


def test_least_altitude_of_a_level_body_over_a_slope():
    """Over the plane z = -50 + 0.5 x, a level sphere of radius 1 (with its margin) 0.4 m below and
    0.6 m ahead of the reference point touches when the point is h(x) + 0.3 + 1.118 + 0.4 up."""
    slope = Seafloor(np.array([[-60.0, -40.0]] * 2), origin=(-20.0, -10.0), cell=40.0)
    states = np.array([make_goal([x, 0.0, -45.0]) for x in (-2.0, 0.0, 3.0)])
    want = 0.5 * 0.6 + np.sqrt(1.25) + 0.4
    np.testing.assert_allclose(slope.least_altitude(states, [[0.6, 0.0, -0.4, 1.0]]), want, atol=1e-12)


def test_a_goal_in_the_seafloor_is_told_unless_an_altitude_replaces_its_depth():
    flat = Seafloor(np.full((10, 12), -52.0), origin=(-20.0, -20.0), cell=5.0)
    with pytest.warns(RuntimeWarning, match="inside an obstacle or the seafloor"):
        low = MPPIController(MPPIConfig(samples=16), rexrov2("controller"), make_goal([8.0, 0.0, -51.5]), seafloor=flat)
    assert low.goal_in_obstacle
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        held = MPPIController(MPPIConfig(samples=16), rexrov2("controller"), make_goal([8.0, 0.0, -51.5]),
                              seafloor=flat, altitude=3.0)  # fmt: skip
    assert not held.goal_in_obstacle


def test_without_the_maps_extra_numpy_maps_load_and_geotiff_says_what_to_install(tmp_path, monkeypatch):
    from warp_mppi.structures import MeshObstacle

    monkeypatch.setitem(sys.modules, "tifffile", None)  # import tifffile raises ImportError
    monkeypatch.setitem(sys.modules, "trimesh", None)
    np.save(tmp_path / "a.npy", np.zeros((3, 3)))
    assert load_seafloor(tmp_path / "a.npy", origin=(0, 0), cell=1.0).shape == (3, 3)
    (tmp_path / "b.tif").write_bytes(b"II*\x00not really")
    with pytest.raises(ValueError, match=r"b.tif: reading GeoTIFF needs the maps extra \(pip install 'warp_mppi\[maps\]'\)"):
        load_seafloor(tmp_path / "b.tif")
    (tmp_path / "m.stl").write_bytes(b"solid m\nendsolid m\n")
    with pytest.raises(ValueError, match=r"m.stl: reading STL/OBJ needs the maps extra"):
        MeshObstacle.from_file(tmp_path / "m.stl")
