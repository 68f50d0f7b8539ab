"""The seafloor and the distance grids of the world, sampled in the rollout (see
:mod:`warp_mppi.terrain` for the host side).

The seafloor is a heightmap ``heights[j, i]`` (m, world ENU z, up positive) at
``origin + (i, j) cell``, interpolated bilinearly and held at its edge values outside the grid. The
distance of a point p above it is taken to the plane tangent to the interpolated surface under p,
(p_z - h(p_x, p_y)) / sqrt(1 + |grad h|^2): exact over a plane, within the curvature's second-order
term elsewhere (docs/terrain.md). Distance grids (signed distances baked from meshes, negative
inside) are dense boxes of ``dims`` samples ``cell`` apart from ``lower``, read trilinearly; a
point outside a grid's box is farther from its mesh than the box's padding, which is at least the
largest collision sphere (with its margin), so it is never tested.
"""

import warp as wp

from .dynamics import vec13

wp.set_module_options({"enable_backward": False})


@wp.struct
class DistanceGrid:
    """One baked distance grid: ``dims`` samples per axis, the first at ``lower`` (m, world ENU),
    ``cell`` (m) apart; its values are ``values[offset : offset + nx ny nz]`` of the world's flat
    array, x fastest; ``upper`` is the last sample's position."""

    lower: wp.vec3
    upper: wp.vec3
    inv_cell: float
    nx: int
    ny: int
    nz: int
    offset: int


@wp.struct
class World:
    """The seafloor and the distance grids shared by every environment of a controller.

    ``has_seafloor`` 0: no seafloor (``heights`` is a 2 x 2 placeholder). ``top`` is the highest
    height of the map (m): a sphere whose lowest point is above it cannot touch the bottom."""

    heights: wp.array2d(dtype=float)
    origin: wp.vec2
    inv_cell: float
    has_seafloor: int
    top: float
    values: wp.array(dtype=float)
    grids: wp.array(dtype=DistanceGrid)
    grid_count: int


@wp.func
def seafloor_sample(world: World, x: float, y: float):
    """(h, dh/dx, dh/dy) of the bilinear seafloor at (x, y) (m), held at the edges outside the map."""
    ny = world.heights.shape[0]
    nx = world.heights.shape[1]
    u = wp.clamp((x - world.origin[0]) * world.inv_cell, 0.0, float(nx - 1))
    v = wp.clamp((y - world.origin[1]) * world.inv_cell, 0.0, float(ny - 1))
    i = wp.min(int(u), nx - 2)
    j = wp.min(int(v), ny - 2)
    fu = u - float(i)
    fv = v - float(j)
    h00 = world.heights[j, i]
    h10 = world.heights[j, i + 1]
    h01 = world.heights[j + 1, i]
    h11 = world.heights[j + 1, i + 1]
    a = h00 + fu * (h10 - h00)
    b = h01 + fu * (h11 - h01)
    h = a + fv * (b - a)
    gx = ((h10 - h00) + fv * ((h11 - h01) - (h10 - h00))) * world.inv_cell
    gy = (b - a) * world.inv_cell
    return wp.vec3(h, gx, gy)


@wp.func
def seafloor_height(world: World, x: float, y: float):
    """Height (m, world z) of the seafloor at (x, y)."""
    return seafloor_sample(world, x, y)[0]


@wp.func
def seafloor_distance(world: World, p: wp.vec3):
    """Distance (m) from p to the seafloor: to the plane tangent under p, negative below it."""
    s = seafloor_sample(world, p[0], p[1])
    return (p[2] - s[0]) / wp.sqrt(1.0 + s[1] * s[1] + s[2] * s[2])


@wp.func
def grid_distance(world: World, g: DistanceGrid, p: wp.vec3):
    """Trilinear signed distance (m) of grid g at p, clamped into its box (call for p inside it)."""
    u = wp.clamp((p[0] - g.lower[0]) * g.inv_cell, 0.0, float(g.nx - 1))
    v = wp.clamp((p[1] - g.lower[1]) * g.inv_cell, 0.0, float(g.ny - 1))
    w = wp.clamp((p[2] - g.lower[2]) * g.inv_cell, 0.0, float(g.nz - 1))
    i = wp.min(int(u), g.nx - 2)
    j = wp.min(int(v), g.ny - 2)
    k = wp.min(int(w), g.nz - 2)
    fu = u - float(i)
    fv = v - float(j)
    fw = w - float(k)
    sx = 1
    sy = g.nx
    sz = g.nx * g.ny
    b = g.offset + i + sy * j + sz * k
    c000 = world.values[b]
    c100 = world.values[b + sx]
    c010 = world.values[b + sy]
    c110 = world.values[b + sx + sy]
    c001 = world.values[b + sz]
    c101 = world.values[b + sx + sz]
    c011 = world.values[b + sy + sz]
    c111 = world.values[b + sx + sy + sz]
    c00 = c000 + fu * (c100 - c000)
    c10 = c010 + fu * (c110 - c010)
    c01 = c001 + fu * (c101 - c001)
    c11 = c011 + fu * (c111 - c011)
    c0 = c00 + fv * (c10 - c00)
    c1 = c01 + fv * (c11 - c01)
    return c0 + fw * (c1 - c0)


@wp.func
def in_grid(g: DistanceGrid, p: wp.vec3):
    """Whether p lies inside the box of grid g."""
    return (
        p[0] >= g.lower[0] and p[0] <= g.upper[0] and p[1] >= g.lower[1] and p[1] <= g.upper[1]
        and p[2] >= g.lower[2] and p[2] <= g.upper[2]
    )  # fmt: skip


@wp.func
def world_depth(world: World, p: wp.vec3, radius: float):
    """Largest overlap (m) of the sphere (centre p, ``radius``) with the seafloor and the distance
    grids, -inf when it is clear of all of them by more than the grids' padding."""
    depth = float(-wp.inf)
    if world.has_seafloor != 0 and p[2] - radius <= world.top:
        depth = radius - seafloor_distance(world, p)
    for j in range(world.grid_count):
        g = world.grids[j]
        if in_grid(g, p):
            depth = wp.max(depth, radius - grid_distance(world, g, p))
    return depth


@wp.func
def altitude_goal(world: World, goal: vec13, p: wp.vec3, altitude: float):
    """``goal`` with its z replaced by ``altitude`` (m) above the seafloor under p (the position of
    the sample); unchanged when ``altitude`` is NaN (the environment holds its depth; altitudes are
    > 0, and a comparison with NaN is false: no library call in the CPU lanes' vector loop)."""
    g = goal
    z = seafloor_height(world, p[0], p[1]) + altitude
    g[2] = wp.where(altitude > 0.0, z, goal[2])
    return g


@wp.func
def body_world_depth(world: World, body: wp.array(dtype=wp.vec4), p: wp.vec3, q: wp.quat):
    """Largest overlap (m) of a body sphere (centre xyz in body FLU, radius w) of the vehicle at
    position p with attitude q with the world (:func:`world_depth`), -inf for an empty world."""
    depth = float(-wp.inf)
    if world.has_seafloor == 0 and world.grid_count == 0:
        return depth
    for b in range(body.shape[0]):
        s = body[b]
        c = p + wp.quat_rotate(q, wp.vec3(s[0], s[1], s[2]))
        depth = wp.max(depth, world_depth(world, c, s[3]))
    return depth


@wp.func
def altitude_cost(world: World, weight_z: float, x: vec13, goal: vec13, altitude: float):
    """What the stage cost's z term gains when the goal's z becomes ``altitude`` above the seafloor
    under the sample's position (x the state after the step, ``weight_z`` the stage weight of z):
    w_z ((z - h(x, y) - altitude)^2 - (z - z_goal)^2); 0 when ``altitude`` is NaN (none)."""
    a = x[2] - (seafloor_height(world, x[0], x[1]) + altitude)
    b = x[2] - goal[2]
    return wp.where(altitude > 0.0, weight_z * (a * a - b * b), 0.0)


@wp.kernel
def seafloor_kernel(world: World, points: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.vec3)):
    """(height, distance, world_depth at radius 0) of every point: for the tests."""
    i = wp.tid()
    p = points[i]
    out[i] = wp.vec3(seafloor_height(world, p[0], p[1]), seafloor_distance(world, p), world_depth(world, p, 0.0))


@wp.kernel
def mesh_unsigned_kernel(mesh: wp.uint64, points: wp.array(dtype=wp.vec3), max_distance: float,
                         out: wp.array(dtype=float)):  # fmt: skip
    """Exact distance (m) from each point to the mesh's triangles (closest point); ``max_distance``
    where none is that close."""
    i = wp.tid()
    p = points[i]
    q = wp.mesh_query_point_no_sign(mesh, p, max_distance)
    d = max_distance
    if q.result:
        d = wp.length(p - wp.mesh_eval_position(mesh, q.face, q.u, q.v))
    out[i] = d


@wp.kernel
def mesh_sign_kernel(mesh: wp.uint64, points: wp.array(dtype=wp.vec3), max_distance: float,
                     out: wp.array(dtype=float)):  # fmt: skip
    """-1 inside the mesh (its generalised winding number above 0.5), +1 outside."""
    i = wp.tid()
    q = wp.mesh_query_point_sign_winding_number(mesh, points[i], max_distance, 2.0, 0.5)
    out[i] = wp.where(q.result, q.sign, 1.0)
