"""slicing.rays against trimesh's own exact (float64, pure numpy) triangle caster, on rays of
every kind a slice casts and a few it should not find easy: from inside a closed part, through
edges and corners of the grid, grazing past, pointing away."""
import numpy as np
import trimesh

from slicing import rays, shapes


def _trimesh_first_hits(mesh, origins, dirs):
    face, points = np.full(len(origins), -1), np.full((len(origins), 3), np.nan)
    loc, ray, tri = trimesh.ray.ray_triangle.RayMeshIntersector(mesh).intersects_location(
        origins, np.broadcast_to(dirs, np.shape(origins)), multiple_hits=False)
    face[ray], points[ray] = tri, loc
    return face, points


def _points(mesh, face, bary):
    out = np.full((len(face), 3), np.nan)
    hit = face >= 0
    out[hit] = np.einsum("ij,ijk->ik", bary[hit], mesh.triangles[face[hit]])
    return out


def _agree(mesh, origins, dirs):
    face, bary = rays.first_hits(mesh.vertices, mesh.faces, origins, dirs)
    ref_face, ref_points = _trimesh_first_hits(mesh, origins, dirs)
    assert np.array_equal(face >= 0, ref_face >= 0), "hit or miss differs from the exact caster"
    got = _points(mesh, face, bary)
    hit = face >= 0
    assert np.abs(got[hit] - ref_points[hit]).max(initial=0.0) < 1e-9
    assert np.allclose(bary.sum(axis=1)[hit], 1.0) and (bary[hit] > -1e-9).all()
    assert (bary[~hit] == 0).all()
    return face


def test_rays_down_onto_the_buzzer_match_the_exact_caster():
    mesh = shapes.buzzer(60_000)
    rng = np.random.default_rng(1)
    n = 20_000
    # a projection plane above the part, wider than it: some rays miss
    origins = np.c_[rng.uniform(-30, 30, (n, 2)), np.full(n, 40.0)]
    face = _agree(mesh, origins, np.array([0.0, 0.0, -1.0]))
    assert 0.3 < (face >= 0).mean() < 0.95


def test_rays_from_inside_and_pointing_away_find_what_lies_ahead_only():
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=10.0)
    rng = np.random.default_rng(2)
    n = 5_000
    dirs = rng.normal(size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    # just inside the wall, looking inwards: the wall behind is far nearer than the far side,
    # which is the case the two-way batch call gets wrong and must be cast again
    inside = 9.9 * dirs
    face = _agree(mesh, inside, -dirs)
    assert (face >= 0).all()
    # outside looking away: nothing ahead, the sphere right behind
    face = _agree(mesh, 10.5 * dirs, dirs)
    assert (face < 0).all()
    # unnormalised directions, all over the place
    origins = rng.uniform(-15, 15, (n, 3))
    _agree(mesh, origins, rng.normal(size=(n, 3)) * 3.0)


def test_rays_through_grid_edges_and_corners_hit():
    # the top of a cube as a 0.1 mm grid: rays straight down through its vertices and edge midpoints
    mesh = trimesh.creation.box(extents=(1, 1, 1))
    grid = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, 0.1))
    top = grid.vertices[np.isclose(grid.vertices[:, 2], 0.5)]
    edges = grid.vertices[grid.edges_unique].mean(axis=1)
    edges = edges[np.isclose(edges[:, 2], 0.5)]
    origins = np.r_[top, edges] + [0, 0, 2.0]
    origins = origins[(np.abs(origins[:, :2]) < 0.45).all(axis=1)]  # not down the box's own edges
    face = _agree(grid, origins, np.array([0.0, 0.0, -1.0]))
    assert (face >= 0).all()
    assert np.allclose(_points(grid, *rays.first_hits(grid.vertices, grid.faces, origins, [0, 0, -1]))[:, 2], 0.5)


def test_no_rays_and_no_faces():
    mesh = shapes.buzzer(2_000)
    face, bary = rays.first_hits(mesh.vertices, mesh.faces, np.zeros((0, 3)), [0, 0, -1])
    assert face.shape == (0,) and bary.shape == (0, 3)
    face, bary = rays.first_hits(np.zeros((0, 3)), np.zeros((0, 3), int), np.zeros((4, 3)), [0, 0, -1])
    assert (face == -1).all() and (bary == 0).all()


def test_short_rays_cast_on_the_faces_near_them_hit_what_the_whole_mesh_gives():
    """Surface.cast(within=...) intersects each ray in numpy with the faces it can reach only
    (snaps, drops, joins between rings: no Embree scene built for them); every hit within reach
    is the same face and point as Embree's on the whole mesh, and each ray really was tested
    against a few faces only. Rays cast one way from afar (cast_along) hit the same too."""
    from slicing.surface import Surface
    surface = Surface(shapes.buzzer(60_000))
    rng = np.random.default_rng(3)
    on, _, face, bary = surface.snap(np.c_[rng.uniform(-15, 15, (300, 2)), np.full(300, 20.0)], 30.0)
    normals = surface.normals_at(face, bary)
    lift = 0.2
    origins = on + lift * normals + rng.normal(0, 0.05, on.shape)
    dirs = -normals + rng.normal(0, 0.1, on.shape)
    ray, _ = surface._pairs_near_rays(origins[:5], dirs[:5], 3 * lift)
    assert 0 < len(ray) < 0.01 * len(surface.mesh.faces)   # 5 rays, each against a few faces
    for batch in (slice(0, 2), slice(0, 5), slice(0, 300)):
        whole = surface.cast(origins[batch], dirs[batch])
        local = surface.cast(origins[batch], dirs[batch], within=3 * lift)
        t = np.linalg.norm(whole[1] - origins[batch], axis=1) / np.linalg.norm(dirs[batch], axis=1)
        reach = whole[0] & (t <= 3 * lift)
        assert reach.sum() >= 0.9 * len(t)
        assert np.array_equal(whole[2][reach], local[2][reach])
        assert np.abs(whole[1][reach] - local[1][reach]).max(initial=0.0) == 0.0
    down = np.array([0.0, 0.0, -1.0])
    above = np.c_[rng.uniform(-25, 25, (400, 2)), np.full(400, 60.0)]   # some miss the buzzer
    whole, along = surface.cast(above, down), surface.cast_along(above, down)
    assert 0 < whole[0].sum() < len(above)
    assert np.array_equal(whole[0], along[0]) and np.array_equal(whole[2], along[2])
    assert np.abs(whole[1][whole[0]] - along[1][whole[0]]).max() == 0.0


def test_short_rays_with_no_face_in_reach_miss_and_say_so():
    """A boundary drawn 200 mm from the part: its snapping rays reach no face at all (a
    submission got an IndexError, a 500, for it)."""
    from slicing.surface import Surface
    surface = Surface(shapes.buzzer(2_000))
    origins = np.array([[200.0, 0.0, 40.0], [205.0, 0.0, 40.0]])
    hit, points, face, _ = surface.cast(origins, [0.0, 0.0, -1.0], within=1.0)
    assert not hit.any() and (face == -1).all() and np.isnan(points).all()
