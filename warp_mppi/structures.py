"""Structures from meshes (piers, quay walls, wrecks): a :class:`MeshObstacle` is baked once into a
signed distance grid that every rollout samples (kernels/terrain.py), and measured exactly (closest
point on the triangles) for the clearance metrics after a run.

The sign comes from the generalised winding number of the mesh (Jacobson et al. 2013, Warp's
``mesh_query_point_sign_winding_number``, inside where it exceeds 0.5): exact for a closed mesh,
and robust to small holes and to overlapping closed parts (a pier's deck and piles as separate
boxes and prisms). A mesh that is not watertight is accepted with a RuntimeWarning that says so.
The grid's cell is a quarter of the smallest collision sphere's radius by default, its box the
mesh's bounds padded by at least the largest sphere with its margin (docs/terrain.md has the
measured error against the exact distance).
"""

from __future__ import annotations

import dataclasses
import io
import pathlib
import warnings

import numpy as np
import warp as wp

from . import checks, files
from .kernels import terrain as kterrain
from .obstacles import OBSTACLE_COLOR, Shape, _point

MAX_GRID_POINTS = 1 << 26  # samples in one distance grid (256 MiB of float32)
MAX_TRIANGLES = 1 << 24
GRID_FORMAT = 1  # the version of a saved grid (.npz)
MESH_SUFFIXES = (".stl", ".obj")


def mesh_is_watertight(faces: np.ndarray) -> bool:
    """Whether every edge of the triangles (F, 3) is shared by exactly two of them."""
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    return bool(np.all(counts == 2))


def _warp_mesh(vertices: np.ndarray, faces: np.ndarray) -> wp.Mesh:
    return wp.Mesh(points=wp.array(vertices.astype(np.float32), dtype=wp.vec3, device="cpu"),
                   indices=wp.array(faces.astype(np.int32).ravel(), dtype=int, device="cpu"),
                   support_winding_number=True)  # fmt: skip


def _query(kernel, mesh: wp.Mesh, points: np.ndarray, max_distance: float) -> np.ndarray:
    out = wp.zeros(len(points), dtype=float, device="cpu")
    if len(points):
        wp.launch(kernel, dim=len(points), device="cpu",
                  inputs=[mesh.id, wp.array(points.astype(np.float32), dtype=wp.vec3, device="cpu"), float(max_distance)],
                  outputs=[out])  # fmt: skip
    return out.numpy().astype(np.float64)


def unsigned_distance(mesh: wp.Mesh, points, max_distance: float = 1e6) -> np.ndarray:
    """Exact distance (m) from points (N, 3) to the triangles of ``mesh``."""
    return _query(kterrain.mesh_unsigned_kernel, mesh, np.asarray(points, dtype=np.float64).reshape(-1, 3), max_distance)


def winding_sign(mesh: wp.Mesh, points, max_distance: float = 1e6) -> np.ndarray:
    """-1 for points (N, 3) inside ``mesh`` (generalised winding number > 0.5), +1 outside; about ten
    times the cost of :func:`unsigned_distance` per point (measured on the harbour's pier)."""
    return _query(kterrain.mesh_sign_kernel, mesh, np.asarray(points, dtype=np.float64).reshape(-1, 3), max_distance)


def signed_distance(mesh: wp.Mesh, points, max_distance: float = 1e6) -> np.ndarray:
    """Exact distance (m) from points (..., 3) to the triangles of ``mesh``, negative inside (the
    winding number's sign)."""
    p = np.asarray(points, dtype=np.float64)
    flat = p.reshape(-1, 3)
    return (unsigned_distance(mesh, flat, max_distance) * winding_sign(mesh, flat, max_distance)).reshape(p.shape[:-1])


@dataclasses.dataclass(frozen=True, eq=False)
class DistanceGrid:
    """A dense signed distance grid: ``values[k, j, i]`` (m, negative inside) at
    ``lower + (i, j, k) * cell`` (world ENU), trilinear in between (as kernels/terrain.py)."""

    values: np.ndarray
    lower: np.ndarray
    cell: float
    source: str = "distance grid"

    def __post_init__(self):
        v = np.asarray(self.values, dtype=np.float32)
        if v.ndim != 3 or min(v.shape) < 2:
            raise ValueError(f"{self.source}: values must be a 3-D (nz, ny, nx) array with every side >= 2, got {v.shape}")
        if v.size > MAX_GRID_POINTS:
            raise ValueError(f"{self.source}: {v.size} samples exceed the {MAX_GRID_POINTS} allowed")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{self.source}: {int((~np.isfinite(v)).sum())} values are not finite")
        lower = checks.vector(f"{self.source}: lower", self.lower, 3)
        if np.max(np.abs(lower)) > checks.MAX_POSITION:
            raise ValueError(f"{self.source}: lower must lie within +-{checks.MAX_POSITION:g} m, got {lower.tolist()}")
        cell = checks.number(f"{self.source}: cell (m)", self.cell, low=0.0, high=1e3, strict=True)
        v.setflags(write=False)
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "cell", cell)

    @property
    def upper(self) -> np.ndarray:
        return self.lower + self.cell * (np.array(self.values.shape[::-1]) - 1)

    @property
    def padding(self) -> float:
        """The smallest distance (m) stored on the grid's faces: every point outside the box is at
        least this far from the mesh (the mesh lies inside the box)."""
        v = self.values
        return float(min(v[0].min(), v[-1].min(), v[:, 0].min(), v[:, -1].min(), v[:, :, 0].min(), v[:, :, -1].min()))

    def sample(self, points) -> np.ndarray:
        """Trilinear distance (m) at points (..., 3) clamped into the box."""
        p = np.asarray(points, dtype=np.float64)
        nz, ny, nx = self.values.shape
        uvw = np.clip((p - self.lower) / self.cell, 0.0, [nx - 1, ny - 1, nz - 1])
        ijk = np.minimum(uvw.astype(int), [nx - 2, ny - 2, nz - 2])
        f = uvw - ijk
        i, j, k = ijk[..., 0], ijk[..., 1], ijk[..., 2]
        out = 0.0
        for di in (0, 1):
            for dj in (0, 1):
                for dk in (0, 1):
                    w = ((f[..., 0] if di else 1 - f[..., 0]) * (f[..., 1] if dj else 1 - f[..., 1])
                         * (f[..., 2] if dk else 1 - f[..., 2]))  # fmt: skip
                    out = out + w * self.values[k + dk, j + dj, i + di]
        return out

    def save(self, path, *, force: bool = False) -> None:
        """Write the grid to ``path`` (.npz); an existing file is kept unless ``force``."""
        p = pathlib.Path(path)
        if p.suffix.lower() != ".npz":
            raise ValueError(f"distance grid file {p} must end in .npz")
        buf = io.BytesIO()
        np.savez_compressed(buf, values=self.values, lower=self.lower, cell=np.float64(self.cell),
                            format=np.int64(GRID_FORMAT))  # fmt: skip
        files.write_bytes(p, buf.getvalue(), overwrite=force)


def load_distance_grid(path, device="cpu") -> DistanceGrid:
    """A :class:`DistanceGrid` saved by :meth:`DistanceGrid.save` (ValueError naming the file)."""
    p = pathlib.Path(path)
    data = files.read_bytes(p, "distance grid file")
    try:
        z = np.load(io.BytesIO(data), allow_pickle=False)
        missing = {"values", "lower", "cell", "format"} - set(z.files)
        if missing:
            raise ValueError(f"missing arrays {sorted(missing)}")
        if int(z["format"]) != GRID_FORMAT:
            raise ValueError(f"format {int(z['format'])}, this version reads {GRID_FORMAT}")
        with z.zip.open("values.npy") as fh:
            version = np.lib.format.read_magic(fh)
            reader = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape = reader(fh)[0]
        n = int(np.prod(shape, dtype=np.int64))
        if n > MAX_GRID_POINTS:
            raise ValueError(f"{n} samples exceed the {MAX_GRID_POINTS} allowed")
        checks.memory(f"distance grid file {p} ({n} samples)", 4 * n, device)
        return DistanceGrid(z["values"], z["lower"], float(z["cell"]), source=f"distance grid file {p}")
    except (ValueError, OSError, KeyError) as exc:
        msg = str(exc)
        raise ValueError(msg if msg.startswith("distance grid file") else f"distance grid file {p}: {msg}") from None


def bake(vertices: np.ndarray, faces: np.ndarray, cell: float, padding: float, source: str = "mesh",
         device="cpu") -> DistanceGrid:  # fmt: skip
    """The signed distance grid of a mesh (world vertices (V, 3), triangles (F, 3)) on ``cell`` (m)
    over its bounds padded by ``padding`` plus one cell (m; the far sides rounded up to whole cells),
    so that every face of the box is at least ``padding`` from the mesh despite float32 rounding."""
    lo = vertices.min(axis=0) - (padding + cell)
    n = np.ceil((vertices.max(axis=0) + padding + cell - lo) / cell).astype(int) + 1
    total = int(np.prod(n))
    if total > MAX_GRID_POINTS:
        raise ValueError(f"{source}: a distance grid of {n[0]} x {n[1]} x {n[2]} cells of {cell:g} m exceeds the "
                         f"{MAX_GRID_POINTS} samples allowed; use a larger cell")  # fmt: skip
    checks.memory(f"{source}: distance grid ({n[0]} x {n[1]} x {n[2]})", 4 * total, device)
    k, j, i = np.meshgrid(np.arange(n[2]), np.arange(n[1]), np.arange(n[0]), indexing="ij")
    pts = (lo + cell * np.stack([i, j, k], -1)).reshape(-1, 3)
    mesh = _warp_mesh(vertices, faces)
    reach = float(np.linalg.norm(n * cell)) + 1.0
    dist = unsigned_distance(mesh, pts, reach).reshape(n[::-1])
    # The sign by winding number only where it can change: two neighbours both farther than half a cell
    # from the surface have no surface between them, and for a closed mesh the winding number changes
    # only across the surface, so the sign is constant over each connected region of such samples (one
    # query each); the samples within half a cell are queried one by one. A mesh with holes (its winding
    # number also changes through them): every sample is queried.
    import scipy.ndimage

    free = dist > 0.5 * cell if mesh_is_watertight(faces) else np.zeros(dist.shape, dtype=bool)
    labels, regions = scipy.ndimage.label(free)
    sign = np.ones(total)
    near = ~free.ravel()
    sign[near] = winding_sign(mesh, pts[near], reach)
    if regions:
        first = scipy.ndimage.minimum_position(np.arange(total).reshape(n[::-1]), labels, np.arange(1, regions + 1))
        seeds = np.array([np.ravel_multi_index(ix, n[::-1]) for ix in first])
        per_region = np.concatenate([[1.0], winding_sign(mesh, pts[seeds], reach)])
        sign[~near] = per_region[labels.ravel()[~near]]
    values = dist * sign.reshape(n[::-1])
    return DistanceGrid(values, lo, cell, source=f"{source} (baked)")


def _rotation_z(yaw_deg: float) -> np.ndarray:
    a = np.radians(yaw_deg)
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])


def read_mesh(path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3), triangles (F, 3)) of an STL or OBJ file (the ``maps`` extra: trimesh)."""
    p = pathlib.Path(path)
    if p.suffix.lower() not in MESH_SUFFIXES:
        raise ValueError(f"mesh file {p} must be one of {', '.join(MESH_SUFFIXES)}, got {p.suffix or 'no suffix'!r}")
    data = files.read_bytes(p, "mesh file")
    if not data:
        raise ValueError(f"mesh file {p} is empty")
    try:
        import trimesh
    except ImportError:
        raise ValueError(f"mesh file {p}: reading STL/OBJ needs the maps extra (pip install 'warp_mppi[maps]')") from None
    try:
        m = trimesh.load(io.BytesIO(data), file_type=p.suffix.lower()[1:], force="mesh", process=True)
    except Exception as exc:  # trimesh raises many kinds for a corrupt file
        raise ValueError(f"mesh file {p} cannot be read: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    v, f = np.asarray(getattr(m, "vertices", []), float), np.asarray(getattr(m, "faces", []), int)
    if len(f) == 0:
        raise ValueError(f"mesh file {p} holds no triangles")
    return v, f


@dataclasses.dataclass(frozen=True, eq=False)
class MeshObstacle(Shape):
    """A solid structure given as a triangle mesh, placed by ``position`` (m), ``yaw`` (degrees about
    z) and ``scale``: world = position + R_z(yaw) (scale v). The rollouts sample its baked distance
    grid (:attr:`grid`); :meth:`distance` is exact (closest point on the triangles).

    Build it with :meth:`from_file` (STL/OBJ) or from ``vertices`` (V, 3) and ``faces`` (F, 3) in
    the mesh's own frame; ``cell`` and ``padding`` (m) of the grid to bake, or a ready ``grid``
    (:func:`load_distance_grid`) whose bounds must cover the placed mesh.
    """

    vertices: np.ndarray
    faces: np.ndarray
    position: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0
    scale: float = 1.0
    cell: float = 0.25
    padding: float = 2.0
    grid: DistanceGrid | None = None
    source: str = "mesh"
    kind = "mesh"
    keys = ("file", "position", "yaw", "scale")

    def __post_init__(self):
        src = self.source
        v = np.asarray(self.vertices, dtype=np.float64)
        f = np.asarray(self.faces)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4 or not np.all(np.isfinite(v)):
            raise ValueError(f"{src}: vertices must be a finite (V, 3) array with V >= 4, got shape {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or len(f) < 4 or not np.issubdtype(f.dtype, np.integer):
            raise ValueError(f"{src}: faces must be an integer (F, 3) array with F >= 4, got shape {f.shape}")
        if len(f) > MAX_TRIANGLES:
            raise ValueError(f"{src}: {len(f)} triangles exceed the {MAX_TRIANGLES} allowed")
        if f.min() < 0 or f.max() >= len(v):
            raise ValueError(f"{src}: faces index vertices outside 0 .. {len(v) - 1}")
        position = _point("position", self.position)
        yaw = checks.number(f"{src}: yaw (degrees)", self.yaw, low=-360.0, high=360.0)
        scale = checks.number(f"{src}: scale", self.scale, low=0.0, high=1e4, strict=True)
        world = position + (scale * v) @ _rotation_z(yaw).T
        if np.max(np.abs(world)) > checks.MAX_POSITION:
            raise ValueError(f"{src}: the placed mesh must lie within +-{checks.MAX_POSITION:g} m of the origin")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f.astype(np.int64))
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "yaw", yaw)
        object.__setattr__(self, "scale", scale)
        object.__setattr__(self, "world_vertices", world)
        object.__setattr__(self, "watertight", mesh_is_watertight(f))
        if not self.watertight:
            warnings.warn(f"{src} is not watertight (some edges do not join two triangles): inside and outside "
                          "are told by its winding number (> 0.5 inside)", RuntimeWarning, stacklevel=3)  # fmt: skip
        object.__setattr__(self, "_mesh", _warp_mesh(world, f))
        if self.grid is None:
            cell = checks.number(f"{src}: cell (m)", self.cell, low=0.0, high=1e3, strict=True)
            pad = checks.number(f"{src}: padding (m)", self.padding, low=0.0, high=1e3, strict=True)
            object.__setattr__(self, "grid", bake(world, f, cell, pad, source=src))
        else:
            if not isinstance(self.grid, DistanceGrid):
                raise TypeError(f"{src}: grid must be a DistanceGrid, got {type(self.grid).__name__}")
            g = self.grid
            if np.any(world.min(axis=0) < g.lower - 1e-6) or np.any(world.max(axis=0) > g.upper + 1e-6):
                raise ValueError(f"{src}: {g.source} does not cover the placed mesh (grid {g.lower.tolist()} .. "
                                 f"{g.upper.tolist()}, mesh {world.min(axis=0).tolist()} .. {world.max(axis=0).tolist()})")  # fmt: skip

    @classmethod
    def from_file(cls, path, *, position=(0.0, 0.0, 0.0), yaw: float = 0.0, scale: float = 1.0, cell: float = 0.25,
                  padding: float = 2.0, grid=None) -> MeshObstacle:  # fmt: skip
        """A mesh obstacle from an STL or OBJ file; ``grid`` a saved grid file (or DistanceGrid) to use
        instead of baking one."""
        v, f = read_mesh(path)
        if grid is not None and not isinstance(grid, DistanceGrid):
            grid = load_distance_grid(grid)
        return cls(v, f, position, yaw, scale, cell, padding, grid, source=f"mesh file {path}")

    @classmethod
    def from_dict(cls, entry: dict, where: str, base: pathlib.Path | None = None, *, cell: float = 0.25,
                  padding: float = 2.0) -> MeshObstacle:  # fmt: skip
        """``{type: mesh, file, position, yaw, scale, grid}`` of a scenario file (yaw, scale, grid
        optional; files relative to ``base``)."""
        allowed = {"type", "file", "position", "yaw", "scale", "grid"}
        if not isinstance(entry, dict) or not {"type", "file", "position"} <= set(entry) <= allowed:
            raise ValueError(f"{where} (mesh) needs the keys type, file, position and optionally yaw, scale, grid; "
                             f"got {sorted(entry) if isinstance(entry, dict) else entry!r}")  # fmt: skip

        def rel(name):
            q = pathlib.Path(name)
            return q if q.is_absolute() or base is None else base / q

        try:
            return cls.from_file(rel(entry["file"]), position=entry["position"], yaw=entry.get("yaw", 0.0),
                                 scale=entry.get("scale", 1.0), cell=cell, padding=padding,
                                 grid=rel(entry["grid"]) if "grid" in entry else None)  # fmt: skip
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: {exc}") from None

    def distance(self, points) -> np.ndarray:
        """Exact distance (m) to the triangles, negative inside: the sign of the baked grid where its
        value is farther from zero than a cell (its error is below half a cell), outside its box
        positive, else by winding number."""
        p = np.asarray(points, dtype=np.float64)
        flat = p.reshape(-1, 3)
        g = self.grid  # baked with the winding number's sign (sample by sample for a mesh with holes)
        d = unsigned_distance(self._mesh, flat, float(np.linalg.norm(g.upper - g.lower)) + 1e3)
        inside_box = np.all((flat >= g.lower) & (flat <= g.upper), axis=1)
        coarse = np.where(inside_box, g.sample(flat), np.inf)
        sign = np.sign(coarse)
        unsure = np.abs(coarse) <= g.cell
        sign[unsure] = winding_sign(self._mesh, flat[unsure])
        return (d * sign).reshape(p.shape[:-1])

    def pack(self):
        raise TypeError("a MeshObstacle is sampled from its distance grid, not packed as an analytic shape")

    def side_passed(self, path: np.ndarray) -> str:
        d = self.distance(path)
        centre = self.world_vertices.mean(axis=0)
        offset = path[int(np.argmin(d))] - centre
        if abs(offset[2]) > np.hypot(offset[0], offset[1]):
            return "above" if offset[2] > 0 else "below"
        return "left" if offset[1] > 0 else "right"

    def draw(self, rr):
        return rr.Mesh3D(vertex_positions=self.world_vertices.astype(np.float32), triangle_indices=self.faces.astype(np.uint32),
                         albedo_factor=OBSTACLE_COLOR)  # fmt: skip


def box_mesh(lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of the closed box [lower, upper] (outward triangles)."""
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    v = np.array([[hi[0] if i & 1 else lo[0], hi[1] if i & 2 else lo[1], hi[2] if i & 4 else lo[2]] for i in range(8)])
    f = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                  [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]])  # fmt: skip
    return v, f


def prism_mesh(center, radius: float, z0: float, z1: float, sides: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of a closed vertical prism of ``sides`` around (x, y) ``center``, its
    faces tangent to the circle of ``radius`` from outside (it contains the cylinder)."""
    a = 2.0 * np.pi * np.arange(sides) / sides
    r = radius / np.cos(np.pi / sides)
    ring = np.column_stack([center[0] + r * np.cos(a), center[1] + r * np.sin(a)])
    v = np.vstack([np.column_stack([ring, np.full(sides, z0)]), np.column_stack([ring, np.full(sides, z1)]),
                   [[center[0], center[1], z0], [center[0], center[1], z1]]])  # fmt: skip
    f = []
    for i in range(sides):
        j = (i + 1) % sides
        f += [[i, j, sides + j], [i, sides + j, sides + i], [2 * sides, j, i], [2 * sides + 1, sides + i, sides + j]]
    return v, np.array(f)


def merge_meshes(parts) -> tuple[np.ndarray, np.ndarray]:
    """One (vertices, faces) of several closed parts (a union: overlapping parts are fine for the
    winding number's sign)."""
    verts, faces, n = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(f + n)
        n += len(v)
    return np.vstack(verts), np.vstack(faces)


def grids_of(obstacles) -> list[DistanceGrid]:
    """The distance grids of the mesh obstacles among ``obstacles``."""
    return [ob.grid for ob in obstacles if isinstance(ob, MeshObstacle)]


def grid_cell_for(vehicle) -> float:
    """The distance grid's cell (m) for ``vehicle``: a quarter of its smallest collision sphere's radius."""
    return 0.25 * float(min(s.radius for s in vehicle.collision_spheres))


def grid_padding_for(vehicle) -> float:
    """The distance grid's padding (m) for ``vehicle``: its largest collision sphere plus a quarter
    of its hull length (room for the default collision margin, 0.12 hull lengths)."""
    return float(max(s.radius for s in vehicle.collision_spheres)) + 0.25 * float(vehicle.hull.size[0])
