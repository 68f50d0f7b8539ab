"""Mesh obstacles: exact signed distances against the analytic box, the baked grid's error, the grid
in both CPU rollouts, saved grids, mesh files and bad input, the harbour built-in."""

import json
import warnings

import numpy as np
import pytest
import warp as wp

from warp_mppi import rexrov2
from warp_mppi.control import MPPIBatch, MPPIConfig, MPPIController
from warp_mppi.experiments import get_scenario, load_scenario
from warp_mppi.kernels import terrain as kterrain
from warp_mppi.obstacles import clearance
from warp_mppi.state import make_goal
from warp_mppi.structures import (
    DistanceGrid, MeshObstacle, box_mesh, load_distance_grid, merge_meshes, prism_mesh,
)  # fmt: skip
from warp_mppi.terrain import WorldBuffers

START = make_goal([0.0, 0.0, -50.0])
LO, HI = np.array([4.0, -3.0, -53.0]), np.array([5.5, 3.0, -47.0])  # a wall across the way to x = 10


def box_sdf(points, lo, hi):
    """Exact signed distance to the box [lo, hi] (float64)."""
    c, h = (lo + hi) / 2, (hi - lo) / 2
    q = np.abs(points - c) - h
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


@pytest.fixture(scope="module")
def wall():
    v, f = box_mesh(LO - LO, HI - LO)
    return MeshObstacle(v, f, position=LO, cell=0.2, padding=1.5)


def test_exact_distance_and_grid_error_against_the_analytic_box(wall):
    rng = np.random.default_rng(0)
    pts = rng.uniform(wall.grid.lower, wall.grid.upper, (20000, 3))
    want = box_sdf(pts, LO, HI)
    np.testing.assert_allclose(wall.distance(pts), want, atol=2e-5)  # float32 queries near 50 m
    err = np.abs(wall.grid.sample(pts) - want)
    # trilinear interpolation is exact on the faces' planes; the error sits where the distance has a kink
    # (outside edges and corners, the medial planes inside), below half a cell (measured: max 0.075 m,
    # 99th percentile 0.041 m at cell 0.2 m)
    assert err.max() < 0.5 * wall.grid.cell and np.percentile(err, 99) < 0.25 * wall.grid.cell
    assert wall.grid.padding >= 1.5 - 1e-6 and wall.watertight
    buffers = WorldBuffers(None, "cpu", [wall.grid])
    out = wp.zeros(len(pts), dtype=wp.vec3)
    wp.launch(kterrain.seafloor_kernel, dim=len(pts), inputs=[buffers.world, wp.array(pts.astype(np.float32), dtype=wp.vec3)],
              outputs=[out])  # fmt: skip
    np.testing.assert_allclose(-out.numpy()[:, 2], wall.grid.sample(pts), atol=2e-4)  # the kernel's trilinear sample


def test_union_of_parts_and_an_open_mesh_take_the_winding_number_sign():
    parts = merge_meshes([box_mesh((0, 0, 0), (4, 1, 1)), box_mesh((3, 0, 0), (4, 1, 3)), prism_mesh((1, 0.5), 0.3, -2, 0.5)])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = MeshObstacle(*parts, cell=0.1, padding=0.5)  # overlapping closed parts: no warning
    inside = np.array([[3.5, 0.5, 0.5], [3.5, 0.5, 2.5], [1.0, 0.5, -1.0], [1.0, 0.5, 0.2]])
    assert np.all(m.distance(inside) < 0) and m.distance(np.array([2.0, 0.5, 2.0])) > 0
    v, f = box_mesh((0, 0, 0), (2, 2, 2))
    with pytest.warns(RuntimeWarning, match="is not watertight .* winding number"):
        holed = MeshObstacle(v, f[2:], cell=0.2, padding=0.5)  # the bottom face missing
    assert not holed.watertight
    assert holed.distance(np.array([1.0, 1.0, 1.0])) == pytest.approx(-1.0, abs=1e-5)
    assert holed.distance(np.array([1.0, 1.0, 3.0])) == pytest.approx(1.0, abs=1e-5)


def _point_controller(rollout, obstacles):
    cfg = MPPIConfig(samples=256, collision_body="point", vehicle_radius=0.4, collision_margin=0.1, store_rollouts=True,
                     cpu_rollout=rollout)  # fmt: skip
    return MPPIController(cfg, rexrov2("controller"), make_goal([10.0, 0.0, -50.0]), obstacles)


def test_grid_collisions_in_both_rollouts_match_the_grid(wall):
    lanes, scalar = _point_controller("lanes", [wall]), _point_controller("scalar", [wall])
    x = START.copy()
    x[0], x[7] = 1.2, 1.2  # 2.3 m from the wall's face at 1.2 m/s: some samples reach it within 2.5 s
    for _ in range(3):
        np.testing.assert_array_equal(lanes.command(x), scalar.command(x))
        np.testing.assert_array_equal(lanes.costs, scalar.costs)
        np.testing.assert_array_equal(lanes.rollout_positions, scalar.rollout_positions)
    gap = wall.grid.sample(lanes.rollout_positions[:, 1:]) - 0.5
    collided = ~np.isfinite(lanes.costs)
    assert 0 < collided.sum() < len(collided)
    clear = (np.abs(gap) > 1e-3).all(axis=1)
    np.testing.assert_array_equal(collided[clear], (gap <= 0).any(axis=1)[clear])
    assert clearance([wall], np.array([[0.0, 0.0, -50.0]])) == pytest.approx(4.0, abs=1e-5)  # exact, for the metrics


def test_mesh_obstacles_are_shared_and_fixed(wall):
    other = MeshObstacle(*box_mesh((0, 0, 0), (1, 1, 1)), position=(0, 8, -50), cell=0.2, padding=1.5)
    with pytest.raises(ValueError, match="every environment must have the same mesh obstacles"):
        MPPIBatch(MPPIConfig(samples=32), rexrov2("controller"), [START, START], [[wall], [other]])
    ctl = MPPIController(MPPIConfig(samples=32), rexrov2("controller"), START, [wall])
    with pytest.raises(ValueError, match="mesh obstacles are fixed when the controller is built"):
        ctl.set_obstacles([other])
    thin = MeshObstacle(*box_mesh((0, 0, 0), (1, 1, 1)), position=(0, 8, -50), cell=0.2, padding=0.5)
    with pytest.raises(ValueError, match=r"padded by 0.7 m, less than the largest collision sphere with its margin \(1.16 m\)"):
        MPPIController(MPPIConfig(samples=32), rexrov2("controller"), START, [thin])


def test_saved_grid_loads_without_baking_and_is_never_overwritten(tmp_path, wall):
    wall.grid.save(tmp_path / "wall.npz")
    with pytest.raises(FileExistsError):
        wall.grid.save(tmp_path / "wall.npz")
    g = load_distance_grid(tmp_path / "wall.npz")
    np.testing.assert_array_equal(g.values, wall.grid.values)
    again = MeshObstacle(wall.vertices, wall.faces, position=LO, grid=g)
    assert again.grid is g
    with pytest.raises(ValueError, match="does not cover the placed mesh"):
        MeshObstacle(wall.vertices, wall.faces, position=LO + [5.0, 0, 0], grid=g)
    (tmp_path / "bad.npz").write_bytes(b"PK not a zip")
    with pytest.raises(ValueError, match="distance grid file .*bad.npz"):
        load_distance_grid(tmp_path / "bad.npz")
    np.savez(tmp_path / "old.npz", values=np.zeros((2, 2, 2)), lower=np.zeros(3), cell=1.0, format=7)
    with pytest.raises(ValueError, match="format 7, this version reads 1"):
        load_distance_grid(tmp_path / "old.npz")
    with pytest.raises(ValueError, match="values are not finite"):
        DistanceGrid(np.full((2, 2, 2), np.nan), np.zeros(3), 1.0)


def test_scenario_file_with_an_stl_structure_and_its_saved_grid(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    v, f = box_mesh((0, -3, -3), (1.5, 3, 3))
    trimesh.Trimesh(v, f).export(tmp_path / "wall.stl")
    data = {"name": "wall", "waypoints": [[10.0, 0.0, -50.0]], "duration": 1.0,
            "obstacles": [{"type": "mesh", "file": "wall.stl", "position": [4.0, 3.0, -50.0], "yaw": 90.0}]}  # fmt: skip
    (tmp_path / "s.json").write_text(json.dumps(data))
    sc = load_scenario(tmp_path / "s.json")
    (ob,) = sc.obstacles
    assert ob.grid.cell == pytest.approx(0.8504 / 4)  # a quarter of the RexROV2's smallest collision sphere
    # yawed by 90 degrees: the wall's 6 m now runs along x
    np.testing.assert_allclose(ob.world_vertices.min(axis=0), [1.0, 3.0, -53.0], atol=1e-9)
    ob.grid.save(tmp_path / "wall_grid.npz")
    data["obstacles"][0]["grid"] = "wall_grid.npz"
    (tmp_path / "s.json").write_text(json.dumps(data))
    np.testing.assert_array_equal(load_scenario(tmp_path / "s.json").obstacles[0].grid.values, ob.grid.values)
    data["start"] = [3.0, 3.5, -50.0]  # the hull inside the wall
    (tmp_path / "s.json").write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"s.json: start .* puts the hull inside mesh file .*wall.stl"):
        load_scenario(tmp_path / "s.json")


def test_bake_grid_command_writes_the_grid_a_scenario_would_bake_and_never_overwrites(tmp_path, capsys):
    """``warp-mppi bake-grid`` bakes the placed mesh on the vehicle's cell and padding, as a scenario
    file with that mesh does, into a file the scenario's ``grid`` key loads; an existing file is kept
    (exit 2) unless --force; bad arguments exit 2 before anything is written."""
    trimesh = pytest.importorskip("trimesh")
    from warp_mppi import cli

    v, f = box_mesh((0, -3, -3), (1.5, 3, 3))
    trimesh.Trimesh(v, f).export(tmp_path / "wall.stl")
    grid = tmp_path / "wall_grid.npz"
    args = ["bake-grid", str(tmp_path / "wall.stl"), "--out", str(grid), "--position", "4", "3", "-50", "--yaw", "90"]
    assert cli.main(args) == 0
    assert "12 triangles" in capsys.readouterr().out
    mesh = {"type": "mesh", "file": "wall.stl", "position": [4.0, 3.0, -50.0], "yaw": 90.0}
    data = {"name": "wall", "waypoints": [[10.0, 0.0, -50.0]], "duration": 1.0, "obstacles": [mesh]}
    (tmp_path / "s.json").write_text(json.dumps(data))
    baked = load_scenario(tmp_path / "s.json").obstacles[0].grid  # the scenario bakes its own
    loaded = load_distance_grid(grid)
    assert loaded.cell == baked.cell == pytest.approx(0.8504 / 4)
    np.testing.assert_array_equal(loaded.lower, baked.lower)
    np.testing.assert_array_equal(loaded.values, baked.values)
    data["obstacles"][0]["grid"] = "wall_grid.npz"
    (tmp_path / "s.json").write_text(json.dumps(data))
    np.testing.assert_array_equal(load_scenario(tmp_path / "s.json").obstacles[0].grid.values, baked.values)
    before = grid.read_bytes()
    assert cli.main([*args[:-2], "--yaw", "0"]) == 2  # the file exists: kept
    assert "exists; pass --force" in capsys.readouterr().err and grid.read_bytes() == before
    assert cli.main([*args[:-2], "--yaw", "0", "--force", "--cell", "0.5"]) == 0
    assert load_distance_grid(grid).cell == 0.5
    bad_args = ((["--out", str(tmp_path / "g.npy")], "must end in .npz"),
                (["--out", str(tmp_path / "g.npz"), "--scale", "0"], "--scale"),
                (["--out", str(tmp_path / "no" / "g.npz")], "does not exist"))  # fmt: skip
    for bad, word in bad_args:
        assert cli.main([*args[:2], *args[4:], *bad]) == 2
        assert word in capsys.readouterr().err
    assert cli.main(["bake-grid", str(tmp_path / "none.stl"), "--out", str(tmp_path / "g.npz")]) == 2
    assert "none.stl cannot be read" in capsys.readouterr().err and not (tmp_path / "g.npz").exists()


@pytest.mark.parametrize(
    "content, message",
    [(None, "cannot be read: No such file"), (b"", "is empty"), (b"solid x\nendsolid x\n", "holds no triangles|cannot be read")],
)
def test_bad_mesh_files_are_refused_with_the_file(tmp_path, content, message):
    pytest.importorskip("trimesh")
    p = tmp_path / "m.stl"
    if content is not None:
        p.write_bytes(content)
    with pytest.raises(ValueError, match=f"mesh file .*m.stl ({message})"):
        MeshObstacle.from_file(p)
    with pytest.raises(ValueError, match=r"must be one of \.stl, \.obj"):
        MeshObstacle.from_file(tmp_path / "m.ply")


def test_harbour_is_built_from_meshes_and_scaled():
    rex, blue = get_scenario("harbour"), get_scenario("harbour", vehicle="bluerov2_heavy")
    assert [type(o).__name__ for o in rex.obstacles] == ["MeshObstacle", "MeshObstacle"] and rex.seafloor is not None
    s = blue.seafloor.cell / rex.seafloor.cell
    goal = rex.waypoints[0][:3]
    assert min(o.distance(goal) for o in rex.obstacles) > 1.5  # between the piles, under the deck
    deck_bottom = rex.obstacles[0].world_vertices[:8, 2].min()
    assert deck_bottom - goal[2] == pytest.approx(2.0)
    np.testing.assert_allclose(blue.waypoints[0][:3] - blue.start[:3], s * (goal - rex.start[:3]), atol=1e-9)
    assert get_scenario("harbour").obstacles[0] is rex.obstacles[0]  # baked once


def test_harbour_recording_holds_the_seafloor_structures_and_altitude(tmp_path):
    import rerun as rr

    from warp_mppi.experiments import run_case

    run_case("harbour", "mppi", samples=64, horizon=10, duration=0.5, record=tmp_path / "h.rrd", rollouts=4)
    kinds = {}
    for c in rr.chunk.RrdReader(str(tmp_path / "h.rrd")).stream().to_chunks():
        kinds.setdefault(c.entity_path, set()).update(c.to_record_batch().schema.names)
    assert any("Mesh3D" in k for k in kinds["/world/seafloor"])
    assert any("vertex_colors" in k for k in kinds["/world/seafloor"])
    assert all(any("Mesh3D" in k for k in kinds[f"/world/obstacles/{i}"]) for i in (0, 1))
    assert "/plots/altitude" in kinds
