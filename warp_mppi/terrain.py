"""The seafloor: a bathymetry heightmap the rollouts keep every collision sphere above, that the
altitude rule of the reference follows, and that metrics and recordings measure against.

A :class:`Seafloor` is a ``(ny, nx)`` array of heights (m, world ENU z, up positive: a seabed 55 m
down is -55), element ``[j, i]`` at ``origin + (i, j) * cell``, interpolated bilinearly and held at
its edge values outside the map (kernels/terrain.py evaluates the same surface in the rollout).
:func:`load_seafloor` reads it from ``.npy``, ``.npz``, XYZ text (gridded on load) or a GeoTIFF
(the ``maps`` extra, tifffile). Heights that are not finite (NaN holes, nodata) are refused, not
filled: an unknown bottom is not one a controller should invent. docs/terrain.md has the formats.
"""

from __future__ import annotations

import dataclasses
import io
import pathlib

import numpy as np
import warp as wp

from . import checks, files
from .kernels import terrain as kterrain

GRID_NEIGHBOURS = 8  # scattered XYZ points: the points a cell's height is fitted to
MAX_CELLS = 1 << 26  # heights in one map (256 MiB of float32); the device's free memory is checked too
SEAFLOOR_SUFFIXES = (".npy", ".npz", ".xyz", ".tif", ".tiff")
SEAFLOOR_COLOR = (150, 120, 80)
DRAW_CELLS = 160  # the drawn mesh has at most this many cells along each side


def _bilinear(heights: np.ndarray, origin: np.ndarray, cell: float, x, y):
    """(h, dh/dx, dh/dy) of the bilinear surface at (x, y) (arrays), held at the edges (as the kernel)."""
    ny, nx = heights.shape
    u = np.clip((np.asarray(x, float) - origin[0]) / cell, 0.0, nx - 1)
    v = np.clip((np.asarray(y, float) - origin[1]) / cell, 0.0, ny - 1)
    i = np.minimum(u.astype(int), nx - 2)
    j = np.minimum(v.astype(int), ny - 2)
    fu, fv = u - i, v - j
    h00, h10 = heights[j, i], heights[j, i + 1]
    h01, h11 = heights[j + 1, i], heights[j + 1, i + 1]
    a = h00 + fu * (h10 - h00)
    b = h01 + fu * (h11 - h01)
    return a + fv * (b - a), ((h10 - h00) + fv * ((h11 - h01) - (h10 - h00))) / cell, (b - a) / cell


@dataclasses.dataclass(frozen=True, eq=False)
class Seafloor:
    """A bathymetry heightmap (see the module docstring).

    Attributes:
        heights: (ny, nx) heights (m, world ENU z, up positive), ny, nx >= 2, all finite.
        origin: world (x, y) (m) of element [0, 0].
        cell: grid spacing (m, > 0), the same along x and y.
        source: where it came from (a file name or a built-in), for messages.
    """

    heights: np.ndarray
    origin: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(2))
    cell: float = 1.0
    source: str = "heightmap"

    def __post_init__(self):
        what = self.source
        if not isinstance(self.heights, np.ndarray):
            checks.no_text_or_bools(f"{what}: heights", self.heights)
        try:
            h = np.array(self.heights, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"{what}: heights must be a 2-D array of numbers ({exc})") from None
        if h.ndim != 2 or min(h.shape) < 2:
            raise ValueError(f"{what}: heights must be a 2-D (ny, nx) array with ny, nx >= 2, got shape {h.shape}")
        if h.size > MAX_CELLS:
            raise ValueError(f"{what}: {h.shape[0]} x {h.shape[1]} heights exceed the {MAX_CELLS} allowed")
        bad = ~np.isfinite(h)
        if bad.any():
            j, i = np.argwhere(bad)[0]
            raise ValueError(f"{what}: {int(bad.sum())} heights are not finite (NaN or nodata), the first at [{j}, {i}]; "
                             "fill the holes before use (an unknown bottom is refused, not invented)")  # fmt: skip
        if np.max(np.abs(h)) > checks.MAX_POSITION:
            raise ValueError(f"{what}: heights must lie within +-{checks.MAX_POSITION:g} m, got {np.max(np.abs(h)):g}")
        origin = checks.vector(f"{what}: origin", self.origin, 2)
        cell = checks.number(f"{what}: cell (m)", self.cell, low=0.0, high=1e4, strict=True)
        far = origin + cell * (np.array(h.shape[::-1]) - 1)
        if np.max(np.abs(np.concatenate([origin, far]))) > checks.MAX_POSITION:
            raise ValueError(f"{what}: the map must lie within +-{checks.MAX_POSITION:g} m of the world origin "
                             f"(shift it with origin), it spans x {origin[0]:g} .. {far[0]:g}, y {origin[1]:g} .. {far[1]:g}")  # fmt: skip
        h.setflags(write=False)
        origin.setflags(write=False)
        object.__setattr__(self, "heights", h)
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "cell", cell)

    @property
    def shape(self) -> tuple[int, int]:
        return self.heights.shape

    @property
    def extent(self) -> np.ndarray:
        """[[x_min, y_min], [x_max, y_max]] (m) of the map's samples."""
        return np.array([self.origin, self.origin + self.cell * (np.array(self.shape[::-1]) - 1)])

    @property
    def top(self) -> float:
        """Highest height of the map (m)."""
        return float(np.max(self.heights))

    def height(self, x, y) -> np.ndarray:
        """Seafloor height (m, world z) at (x, y) (m, arrays of one shape)."""
        return _bilinear(self.heights, self.origin, self.cell, x, y)[0]

    def altitude(self, points) -> np.ndarray:
        """Height (m) of points (..., 3) above the seafloor under them (negative below it)."""
        p = np.asarray(points, dtype=np.float64)
        return p[..., 2] - self.height(p[..., 0], p[..., 1])

    def distance(self, points) -> np.ndarray:
        """Distance (m) of points (..., 3) to the plane tangent to the seafloor under them, negative
        below it: the rollout's approximation of the distance to the surface (kernels/terrain.py)."""
        p = np.asarray(points, dtype=np.float64)
        h, gx, gy = _bilinear(self.heights, self.origin, self.cell, p[..., 0], p[..., 1])
        return (p[..., 2] - h) / np.sqrt(1.0 + gx**2 + gy**2)

    def same_map(self, other: Seafloor) -> bool:
        """Whether ``other`` is the same surface (heights, origin and cell)."""
        return (self.shape == other.shape and self.cell == other.cell and np.array_equal(self.origin, other.origin)
                and np.array_equal(self.heights, other.heights))  # fmt: skip

    def least_altitude(self, states, spheres) -> np.ndarray:
        """(N,) the least height (m) of the reference point above the seafloor at which every sphere
        of ``spheres`` (n, 4: centre in the body frame, radius with any margin) clears the seafloor as
        the rollouts measure it (the tangent plane under its centre), for states (N, 13) moved
        vertically with their attitude kept: what an altitude asked below it cannot give."""
        x = np.asarray(states, dtype=np.float64)
        b = np.asarray(spheres, dtype=np.float64)
        q = x[:, 3:7] / np.linalg.norm(x[:, 3:7], axis=1, keepdims=True)
        qv, w = q[:, None, :3], q[:, None, 3:]
        t = 2.0 * np.cross(qv, np.broadcast_to(b[:, :3], (len(x), len(b), 3)))
        off = b[:, :3] + w * t + np.cross(qv, t)  # (N, n, 3) the centres relative to the reference point
        h, gx, gy = _bilinear(self.heights, self.origin, self.cell, x[:, None, 0] + off[..., 0], x[:, None, 1] + off[..., 1])
        z = h + b[:, 3] * np.sqrt(1.0 + gx**2 + gy**2) - off[..., 2]  # the reference point's z at which each touches
        return np.max(z, axis=1) - self.height(x[:, 0], x[:, 1])

    def nbytes(self) -> int:
        """Device memory (bytes) of the map in the rollout (float32)."""
        return 4 * self.heights.size

    def shifted(self, offset) -> Seafloor:
        """The same map moved by ``offset`` (m, world x, y)."""
        return dataclasses.replace(self, origin=self.origin + checks.vector("seafloor offset", offset, 2))

    def mesh(self, max_cells: int = DRAW_CELLS) -> tuple[np.ndarray, np.ndarray]:
        """(vertices (V, 3), triangles (F, 3)) of the surface for drawing, subsampled to at most
        ``max_cells`` cells along each side."""
        ny, nx = self.shape
        xs = np.unique(np.linspace(0, nx - 1, min(nx, max_cells + 1)).round().astype(int))
        ys = np.unique(np.linspace(0, ny - 1, min(ny, max_cells + 1)).round().astype(int))
        jj, ii = np.meshgrid(ys, xs, indexing="ij")
        verts = np.stack([self.origin[0] + ii * self.cell, self.origin[1] + jj * self.cell, self.heights[jj, ii]], -1)
        a = (np.arange(len(ys) - 1)[:, None] * len(xs) + np.arange(len(xs) - 1)[None, :]).ravel()
        tris = np.concatenate([np.stack([a, a + 1, a + len(xs) + 1], 1), np.stack([a, a + len(xs) + 1, a + len(xs)], 1)])
        return verts.reshape(-1, 3), tris


def check_seafloor(seafloor) -> Seafloor | None:
    if seafloor is not None and not isinstance(seafloor, Seafloor):
        raise TypeError(f"seafloor must be a warp_mppi.terrain.Seafloor or None, got {type(seafloor).__name__}")
    return seafloor


# -- files --------------------------------------------------------------------------------------


def _check_header(fh, p: pathlib.Path, device) -> None:
    """Check the shape and type in the header of the .npy data in ``fh`` before the array is read."""
    try:
        version = np.lib.format.read_magic(fh)
        reader = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, _, dtype = reader(fh)
    except (ValueError, OSError) as exc:
        raise ValueError(f"seafloor file {p} is not NumPy data: {exc}") from None
    _check_size(shape, p, device)
    if dtype.hasobject or dtype.kind not in "fiu":
        raise ValueError(f"seafloor file {p} must hold numbers (float or int), not {dtype}")


def _check_size(shape, p, device) -> None:
    if len(shape) != 2 or min(shape) < 2:
        raise ValueError(f"seafloor file {p} must hold a 2-D (ny, nx) array with ny, nx >= 2, got shape {tuple(shape)}")
    n = int(np.prod(shape, dtype=np.int64))
    if n > MAX_CELLS:
        raise ValueError(f"seafloor file {p}: {shape[0]} x {shape[1]} heights exceed the {MAX_CELLS} allowed")
    checks.memory(f"seafloor file {p} ({shape[0]} x {shape[1]} heights)", 4 * n, device)


def _xyz(text: str, p: pathlib.Path, cell: float | None) -> tuple[np.ndarray, np.ndarray, float]:
    """(heights, origin, cell) of XYZ points: a complete lattice as it is, scattered points gridded
    on ``cell`` over their bounding box, each cell's height from the plane fitted (least squares,
    weights 1 / distance^2) through its :data:`GRID_NEIGHBOURS` nearest points: exact on planar
    ground, and the inverse-distance mean where those points are collinear."""
    rows = [ln.replace(",", " ").split() for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        raise ValueError(f"seafloor file {p} holds no points")
    try:
        pts = np.array(rows, dtype=np.float64)
    except ValueError:
        bad = next(i for i, r in enumerate(rows) if len(r) != 3 or not all(_is_float(v) for v in r))
        raise ValueError(f"seafloor file {p}: point {bad + 1} must be three numbers x y z, got {' '.join(rows[bad])!r}") from None
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"seafloor file {p}: every line must hold three numbers x y z")
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"seafloor file {p}: {int((~np.isfinite(pts)).any(axis=1).sum())} points are not finite")
    xs, ys = np.unique(pts[:, 0]), np.unique(pts[:, 1])
    if cell is None and len(xs) >= 2 and len(ys) >= 2 and len(xs) * len(ys) == len(pts):
        dx, dy = np.diff(xs), np.diff(ys)
        step = dx[0]
        if np.allclose(dx, step, rtol=1e-6, atol=1e-9) and np.allclose(dy, step, rtol=1e-6, atol=1e-9):
            ix = np.rint((pts[:, 0] - xs[0]) / step).astype(int)
            iy = np.rint((pts[:, 1] - ys[0]) / step).astype(int)
            h = np.empty((len(ys), len(xs)))
            h[iy, ix] = pts[:, 2]
            return h, np.array([xs[0], ys[0]]), float(step)
    if cell is None:
        raise ValueError(f"seafloor file {p}: the points are not a complete square lattice; give a cell (m) to grid them on")
    import scipy.spatial

    lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
    n = np.floor((hi - lo) / cell).astype(int) + 1
    if n.min() < 2:
        raise ValueError(f"seafloor file {p}: the points span less than two cells of {cell:g} m")
    if n[0] * n[1] > MAX_CELLS:
        raise ValueError(f"seafloor file {p}: {n[1]} x {n[0]} cells of {cell:g} m exceed the {MAX_CELLS} allowed")
    if len(pts) < 3:
        raise ValueError(f"seafloor file {p}: at least 3 points are needed to grid them, got {len(pts)}")
    gx, gy = np.meshgrid(lo[0] + cell * np.arange(n[0]), lo[1] + cell * np.arange(n[1]))
    q = np.column_stack([gx.ravel(), gy.ravel()])
    h = np.empty(len(q))
    tree = scipy.spatial.cKDTree(pts[:, :2])
    k = min(GRID_NEIGHBOURS, len(pts))
    for start in range(0, len(q), 1 << 16):  # the plane through each cell's nearest points, in blocks
        qb = q[start : start + (1 << 16)]
        dist, idx = tree.query(qb, k=k)
        d = pts[idx, :2] - qb[:, None, :]
        w = 1.0 / (dist**2 + (1e-6 * cell) ** 2)
        a = np.concatenate([d, np.ones(d.shape[:2] + (1,))], axis=2)
        ata = np.einsum("mk,mki,mkj->mij", w, a, a)
        atz = np.einsum("mk,mki,mk->mi", w, a, pts[idx, 2])
        ok = np.linalg.cond(ata) < 1e10
        hb = np.sum(w * pts[idx, 2], axis=1) / np.sum(w, axis=1)  # inverse-distance weights where the plane is degenerate
        hb[ok] = np.linalg.solve(ata[ok], atz[ok][..., None])[:, 2, 0]
        h[start : start + len(qb)] = hb
    h = h.reshape(gx.shape)
    return h, lo, float(cell)


def _is_float(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True


GEOGRAPHIC = 2  # GTModelTypeGeoKey (1024): 1 projected, 2 geographic, 3 geocentric
PIXEL_IS_POINT = 2  # GTRasterTypeGeoKey (1025): 1 PixelIsArea (the tie point is a pixel's corner)


def _geotiff(data: bytes, p: pathlib.Path, device) -> tuple[np.ndarray, np.ndarray, float]:
    """(heights, origin, cell) of a single-band GeoTIFF in projected metres: rows flipped so that j
    grows with y (north), origin at the centre of the south-west pixel."""
    try:
        import tifffile
    except ImportError:
        raise ValueError(f"seafloor file {p}: reading GeoTIFF needs the maps extra (pip install 'warp_mppi[maps]')") from None
    try:
        with tifffile.TiffFile(io.BytesIO(data)) as tif:
            page = tif.pages[0]
            tags = {t.code: t.value for t in page.tags.values()}
            shape = page.shape
            _check_size(shape[:2] if len(shape) == 3 and shape[2] == 1 else shape, p, device)
            raster = page.asarray()
    except (tifffile.TiffFileError, ValueError, OSError) as exc:
        if isinstance(exc, ValueError) and str(exc).startswith("seafloor file"):
            raise
        raise ValueError(f"seafloor file {p} is not a readable TIFF: {exc}") from None
    raster = np.squeeze(np.asarray(raster, dtype=np.float64))
    if raster.ndim != 2:
        raise ValueError(f"seafloor file {p} must hold one band of heights, got shape {np.shape(raster)}")
    keys = tags.get(34735)
    geo = {}
    if keys is not None:
        k = list(np.asarray(keys).ravel())
        for n in range(k[3]):
            key, loc, _, value = k[4 + 4 * n : 8 + 4 * n]
            if loc == 0:
                geo[int(key)] = int(value)
    if geo.get(1024) in (GEOGRAPHIC, 3):
        raise ValueError(f"seafloor file {p} is in a geographic CRS (degrees); reproject it to projected metres "
                         "(e.g. UTM: gdalwarp -t_srs EPSG:326xx) before use")  # fmt: skip
    if 34264 in tags:
        raise ValueError(f"seafloor file {p}: a ModelTransformationTag (rotated or sheared raster) is not supported")
    if 33550 not in tags or 33922 not in tags:
        raise ValueError(f"seafloor file {p} has no geotransform (ModelPixelScale and ModelTiepoint tags)")
    sx, sy = float(tags[33550][0]), float(tags[33550][1])
    if not (sx > 0 and abs(sx - sy) <= 1e-9 * sx):
        raise ValueError(f"seafloor file {p} must have square pixels, got {sx:g} x {sy:g} m")
    ti, tj, _, tx, ty = (float(v) for v in tags[33922][:5])
    nodata = tags.get(42113)
    if nodata is not None:
        try:
            raster[raster == float(str(nodata).strip("\x00 "))] = np.nan
        except ValueError:
            pass
    half = 0.0 if geo.get(1025) == PIXEL_IS_POINT else 0.5  # PixelIsArea: the tie point is the corner
    rows = raster.shape[0]
    x0 = tx + (0 - ti + half) * sx
    y0 = ty - (rows - 1 - tj + half) * sy  # the last row is the southmost
    return raster[::-1].copy(), np.array([x0, y0]), sx


def load_seafloor(path, *, origin=None, cell=None, device="cpu") -> Seafloor:
    """A :class:`Seafloor` from ``path`` (ValueError naming the file and the problem).

    ``.npy``: a 2-D array of heights; ``origin`` (world x, y of element [0, 0]) and ``cell`` are
    required. ``.npz``: the array ``heights`` (or its only array), with optional arrays ``origin`` and
    ``cell`` that the arguments override. ``.xyz``: lines of ``x y z`` (spaces or commas, ``#``
    comments): a complete square lattice as it is, scattered points gridded on ``cell`` (a local
    plane through the nearest points);
    ``origin`` shifts the points. ``.tif``/``.tiff`` (the ``maps`` extra): a single-band GeoTIFF in
    projected metres (a geographic CRS is refused), origin and cell from its geotransform;
    ``origin`` shifts it into the world frame (world = projected + origin), ``cell`` is refused.
    The map's size is checked against :data:`MAX_CELLS` and the free memory of ``device`` before
    it is read.
    """
    p = pathlib.Path(path)
    suffix = p.suffix.lower()
    if suffix not in SEAFLOOR_SUFFIXES:
        raise ValueError(f"seafloor file {p} must be one of {', '.join(SEAFLOOR_SUFFIXES)}, got {suffix or 'no suffix'!r}")
    data = files.read_bytes(p, "seafloor file")
    if not data:
        raise ValueError(f"seafloor file {p} is empty")
    shift = np.zeros(2) if origin is None else checks.vector(f"seafloor file {p}: origin", origin, 2)
    if cell is not None:
        cell = checks.number(f"seafloor file {p}: cell (m)", cell, low=0.0, high=1e4, strict=True)
    if suffix in (".npy", ".npz"):
        if suffix == ".npy":
            _check_header(io.BytesIO(data), p, device)
            h, o, c = np.load(io.BytesIO(data), allow_pickle=False), None, None
        else:
            try:
                z = np.load(io.BytesIO(data), allow_pickle=False)
                names = list(z.files)
            except (ValueError, OSError) as exc:
                raise ValueError(f"seafloor file {p} is not a NumPy .npz file: {exc}") from None
            key = "heights" if "heights" in names else names[0] if len(names) == 1 else None
            if key is None:
                raise ValueError(f"seafloor file {p} must hold an array 'heights' (or only one array), got {names}")
            with z.zip.open(f"{key}.npy") as fh:
                _check_header(fh, p, device)
            h = z[key]
            o = np.asarray(z["origin"], float) if "origin" in names else None
            c = float(np.asarray(z["cell"], float).ravel()[0]) if "cell" in names else None
        origin_xy = shift if origin is not None else o
        cell = cell if cell is not None else c
        if origin_xy is None or cell is None:
            missing = " and ".join(n for n, v in (("origin", origin_xy), ("cell", cell)) if v is None)
            raise ValueError(f"seafloor file {p}: {missing} must be given (m) for a NumPy heightmap")
        return Seafloor(h, origin_xy, cell, source=f"seafloor file {p}")
    if suffix == ".xyz":
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ValueError(f"seafloor file {p} is not UTF-8 text: {exc.reason} at byte {exc.start}") from None
        h, o, c = _xyz(text, p, cell)
        checks.memory(f"seafloor file {p} ({h.shape[0]} x {h.shape[1]} heights)", 4 * h.size, device)
        return Seafloor(h, o + shift, c, source=f"seafloor file {p}")
    if cell is not None:
        raise ValueError(f"seafloor file {p}: a GeoTIFF's cell comes from its geotransform; leave cell out")
    h, o, c = _geotiff(data, p, device)
    return Seafloor(h, o + shift, c, source=f"seafloor file {p}")


def seafloor_from_dict(entry, base: pathlib.Path, where: str, device="cpu") -> Seafloor:
    """The ``seafloor`` mapping of a scenario file: ``heightmap`` (a file, relative to ``base``),
    optional ``origin`` and ``cell`` (see :func:`load_seafloor`)."""
    if not isinstance(entry, dict) or "heightmap" not in entry or not set(entry) <= {"heightmap", "origin", "cell"}:
        raise ValueError(f"{where} must be a mapping with heightmap (a file) and optional origin, cell; got {entry!r}")
    name = entry["heightmap"]
    if not isinstance(name, str) or not name:
        raise ValueError(f"{where}.heightmap must be a file name, got {name!r}")
    path = pathlib.Path(name)
    if not path.is_absolute():
        path = base / path
    return load_seafloor(path, origin=entry.get("origin"), cell=entry.get("cell"), device=device)


# -- the rollout's world ------------------------------------------------------------------------


class WorldBuffers:
    """The device arrays of a :class:`~kernels.terrain.World` (the seafloor's heights, the distance
    grids' values) and the struct that names them; keep this object as long as the struct is used.
    ``grids``: objects with ``values`` (nz, ny, nx), ``lower`` (3,) and ``cell``
    (:class:`warp_mppi.structures.DistanceGrid`)."""

    def __init__(self, seafloor: Seafloor | None, device, grids=()):
        sf = check_seafloor(seafloor)
        w = self.world = kterrain.World()
        if sf is not None:
            checks.memory(f"{sf.source} ({sf.shape[0]} x {sf.shape[1]} heights)", sf.nbytes(), device)
        heights = sf.heights if sf is not None else np.zeros((2, 2))
        self.heights = wp.array(heights.astype(np.float32), dtype=float, device=device)
        w.heights = self.heights
        w.origin = wp.vec2(*(sf.origin if sf is not None else (0.0, 0.0)))
        w.inv_cell = 1.0 / sf.cell if sf is not None else 1.0
        w.has_seafloor = int(sf is not None)
        w.top = sf.top if sf is not None else 0.0
        grids = list(grids)
        total = sum(g.values.size for g in grids)
        checks.memory(f"{len(grids)} distance grids ({total} samples)", 4 * total, device)
        rows, offset = [], 0
        for g in grids:
            nz, ny, nx = g.values.shape
            r = kterrain.DistanceGrid()
            r.lower, r.upper = wp.vec3(*g.lower), wp.vec3(*(g.lower + g.cell * (np.array([nx, ny, nz]) - 1)))
            r.inv_cell, r.nx, r.ny, r.nz, r.offset = 1.0 / g.cell, nx, ny, nz, offset
            rows.append(r)
            offset += g.values.size
        values = np.concatenate([g.values.ravel() for g in grids]) if grids else np.zeros(1)
        self.values = wp.array(values.astype(np.float32), dtype=float, device=device)
        self.grids = wp.array(rows or [kterrain.DistanceGrid()], dtype=kterrain.DistanceGrid, device=device)
        w.values, w.grids, w.grid_count = self.values, self.grids, len(grids)


MAX_ALTITUDE = 1e4  # m


def hull_bottom_depth(hull) -> float:
    """Depth (m) of the bottom of a vehicle's hull box (``hull.size``, ``hull.center``, body FLU)
    below its reference point (RexROV2 0.8 m, BlueROV2 Heavy 0.127 m). An altitude is the hull
    bottom's height above the seafloor, as a DVL or altimeter at the bottom of the hull reads it:
    the reference point's height above the seafloor straight under it, less this depth."""
    return float(0.5 * hull.size[2] - hull.center[2])



def check_altitudes(altitude, n: int, seafloor: Seafloor | None) -> np.ndarray:
    """(n,) altitudes (m, > 0) above the seafloor, NaN where none is asked: ``altitude`` None, one
    number for all, or n entries (numbers or None); ValueError without a seafloor to hold it over."""
    if altitude is None:
        return np.full(n, np.nan)
    items = [altitude] * n if np.ndim(altitude) == 0 else list(altitude)
    if len(items) != n:
        raise ValueError(f"altitude must be one number or one per environment ({n}), got {len(items)}")
    out = np.array([np.nan if a is None else checks.number("altitude (m)", a, low=0.0, high=MAX_ALTITUDE, strict=True)
                    for a in items])  # fmt: skip
    if seafloor is None and np.isfinite(out).any():
        raise ValueError("altitude (m above the seafloor) needs a seafloor")
    return out


def synthetic_seabed(seed: int, lower, upper, cell: float, *, depth: float, slope=(0.0, 0.0), roughness: float = 0.0,
                     wavelength: float = 5.0, ridges=(), source: str = "generated seabed") -> Seafloor:  # fmt: skip
    """A generated seabed over [lower, upper] (m, world x, y) on ``cell``: the plane
    ``depth + slope . (x, y)`` (depth in m, world z; slope dz/dx, dz/dy), plus roughness of RMS
    ``roughness`` (m): 12 plane waves of wavelengths within 20 % of ``wavelength`` (m) in directions
    and phases drawn from ``seed``, plus ``ridges``: (height, width, point, direction) Gaussian ridges
    through the (x, y) ``point`` along the ``direction`` (degrees from x), ``width`` their full width
    at half height (m)."""
    rng = np.random.default_rng(checks.integer("seed", seed, 0))
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    n = np.floor((hi - lo) / cell).astype(int) + 1
    x, y = np.meshgrid(lo[0] + cell * np.arange(n[0]), lo[1] + cell * np.arange(n[1]))
    h = depth + slope[0] * x + slope[1] * y
    if roughness > 0.0:
        k = 2.0 * np.pi / (wavelength * rng.uniform(0.8, 1.2, 12))
        theta, phase = rng.uniform(0.0, 2.0 * np.pi, 12), rng.uniform(0.0, 2.0 * np.pi, 12)
        waves = sum(np.sin(ki * (np.cos(t) * x + np.sin(t) * y) + ph) for ki, t, ph in zip(k, theta, phase))
        h = h + roughness * waves / np.sqrt(12 / 2.0)  # each unit sine has variance 1/2
    for height, width, point, direction in ridges:
        a = np.radians(direction)
        across = -(x - point[0]) * np.sin(a) + (y - point[1]) * np.cos(a)
        sigma = width / (2.0 * np.sqrt(2.0 * np.log(2.0)))
        h = h + height * np.exp(-0.5 * (across / sigma) ** 2)
    return Seafloor(h, lo, cell, source=source)
