"""The real-mesh corpus (issue 11), made by code: one mesh per kind of file people actually have,
each with a boundary, and the defects common exporters and scanners put into STL files, applied to
the example buzzer.

Nothing here is clean on purpose: the scan is noisy and open with holes and bowtie vertices, the
CAD exports are long slivers and big flat facets. Boundaries are curves in the plan view lifted
onto the mesh itself by casting straight down (or, for the torus, its own parametrisation), so they
lie on the faceted surface the file holds, as a user picking points on it would get them.

    from benchmarks import corpus
    for name, mesh, loops in corpus.meshes(): ...
    for name, mesh, loops, expect in corpus.defects(): ...   # expect: "slices" or "refused"
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "buzzer"


# ---------------------------------------------------------------- helpers

def _grid(n: int, half: float, fn, jitter: float = 0.0, seed: int = 0):
    """An open heightfield sheet z = fn(x, y) on an n x n grid of a square (jittered in plan)."""
    xs = np.linspace(-half, half, n + 1)
    x, y = np.meshgrid(xs, xs, indexing="ij")
    if jitter:
        rng = np.random.default_rng(seed)
        step = 2 * half / n
        inner = np.zeros_like(x, dtype=bool)
        inner[1:-1, 1:-1] = True
        x = x + inner * rng.uniform(-jitter, jitter, x.shape) * step
        y = y + inner * rng.uniform(-jitter, jitter, y.shape) * step
    v = np.stack([x, y, fn(x, y)], -1).reshape(-1, 3)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[:-1, 1:], idx[1:, 1:]
    f = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    return v, f


def _closed_block(top_v, top_f, n: int, base: float):
    """Close a heightfield sheet made by _grid into a solid: walls down to z = base and a floor."""
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    rim = np.concatenate([idx[:, 0], idx[-1, 1:], idx[-2::-1, -1], idx[0, -2:0:-1]])
    m = len(top_v)
    bottom = top_v[rim].copy()
    bottom[:, 2] = base
    v = np.vstack([top_v, bottom, [[0.0, 0.0, base]]])
    t, b = rim, m + np.arange(len(rim))
    tn, bn = np.roll(t, -1), np.roll(b, -1)
    c = len(v) - 1
    f = np.vstack([top_f, np.stack([t, b, bn], 1), np.stack([t, bn, tn], 1), np.stack([np.full(len(rim), c), bn, b], 1)])
    return _outward(trimesh.Trimesh(v, f, process=False))


def _outward(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def lift(mesh: trimesh.Trimesh, xy: np.ndarray) -> np.ndarray:
    """Plan-view points lifted onto the mesh's top surface by casting straight down."""
    xy = np.asarray(xy, dtype=np.float64)
    top = float(mesh.bounds[1, 2]) + 1.0
    origins = np.c_[xy, np.full(len(xy), top)]
    caster = trimesh.ray.ray_triangle.RayMeshIntersector(mesh)
    loc, ray, _ = caster.intersects_location(origins, np.tile([0.0, 0.0, -1.0], (len(xy), 1)), multiple_hits=False)
    z = np.full(len(xy), np.nan)
    z[ray] = loc[:, 2]
    if np.isnan(z).any():
        raise RuntimeError(f"corpus: {np.isnan(z).sum()} boundary points miss the mesh")
    return np.c_[xy, z]


def _circle_xy(r: float, n: int = 256, centre=(0.0, 0.0)) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.c_[centre[0] + r * np.cos(t), centre[1] + r * np.sin(t)]


# ---------------------------------------------------------------- the corpus

def scan(seed: int = 1):
    """A 3D scan of a gentle bump: an open, noisy, irregular sheet (60 x 60 mm, ~46k faces) with
    holes beside the region and bowtie (non-manifold) vertices, some inside it."""
    n, half = 150, 30.0
    v, f = _grid(n, half, lambda x, y: 6.0 * np.exp(-(x ** 2 + y ** 2) / 300.0), jitter=0.3, seed=seed)
    rng = np.random.default_rng(seed)
    v[:, 2] += rng.normal(0.0, 0.02, len(v))  # scanner noise, 20 µm
    centres = v[f].mean(axis=1)
    keep = np.ones(len(f), dtype=bool)
    for cx, cy, r in ((22.0, 3.0, 2.5), (-20.0, -18.0, 3.0), (5.0, -23.0, 1.5), (-24.0, 12.0, 2.0)):
        keep &= np.hypot(centres[:, 0] - cx, centres[:, 1] - cy) > r  # holes beside the region
    # bowties: around a few vertices drop two opposite faces of the six, leaving two fans that
    # touch only at the vertex (what a scanner's hole filling often leaves)
    for cx, cy in ((17.5, -3.0), (-9.0, 9.0), (2.0, -6.0), (-25.0, -2.0)):
        vi = int(np.argmin(np.hypot(v[:, 0] - cx, v[:, 1] - cy) + 1e9 * (np.abs(v[:, 0]) > half - 1)))
        around = np.flatnonzero((f == vi).any(axis=1) & keep)
        ang = np.arctan2(centres[around, 1] - v[vi, 1], centres[around, 0] - v[vi, 0])
        order = around[np.argsort(ang)]
        keep[order[[0, 3]]] = False
    mesh = trimesh.Trimesh(v, f[keep], process=False)
    loop = lift(mesh, _circle_xy(15.0, 256))
    return mesh, [loop]


def sliver_cad(sectors: int = 72):
    """A CAD export of a surface of revolution (the buzzer's shape) as long strips: the dome in
    four bands of slivers and the wall one band of strips running its whole height (< 1,000
    faces); the region is a patch of that wall, so every triangle it touches crosses its boundary."""
    radius, dome, wall = 20.0, 8.0, 10.0
    t = np.linspace(0.0, np.pi / 2, 5)[1:]                 # four dome bands below the pole
    rings = [(radius * np.sin(a), wall + dome * np.cos(a)) for a in t] + [(radius, 0.0)]
    phi = np.linspace(0, 2 * np.pi, sectors, endpoint=False)
    v = [[0.0, 0.0, wall + dome]]
    for r, z in rings:
        v += np.c_[r * np.cos(phi), r * np.sin(phi), np.full(sectors, z)].tolist()
    v.append([0.0, 0.0, 0.0])
    v = np.asarray(v)
    ring = lambda k: 1 + k * sectors + np.arange(sectors)        # noqa: E731
    f = [np.c_[np.zeros(sectors, int), ring(0), np.roll(ring(0), -1)]]
    for k in range(len(rings) - 1):
        a, b = ring(k), ring(k + 1)
        f += [np.c_[a, b, np.roll(b, -1)], np.c_[a, np.roll(b, -1), np.roll(a, -1)]]
    last = ring(len(rings) - 1)
    f.append(np.c_[np.full(sectors, len(v) - 1), np.roll(last, -1), last])
    mesh = _outward(trimesh.Trimesh(v, np.vstack(f), process=False))
    assert len(mesh.faces) < 1000
    s = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    th, z = 0.4 * np.cos(s), 5.0 + 3.5 * np.sin(s)      # 16 x 7 mm on the wall
    loop = np.c_[radius * np.cos(th), radius * np.sin(th), z]
    return mesh, [trimesh.proximity.closest_point(mesh, loop)[0]]


def steep_dome(radius: float = 20.0, n: int = 100):
    """A heightfield dome (a sphere's cap on a square grid, 0.5 mm cells) whose rim drops
    vertically: slivers stand nearly upright round it, and the boundary sits at 85° of slope."""
    half = 25.0
    v, f = _grid(n, half, lambda x, y: np.sqrt(np.clip(radius ** 2 - x ** 2 - y ** 2, 0.0, None)))
    mesh = _closed_block(v, f, n, -5.0)
    return mesh, [lift(mesh, _circle_xy(radius * np.sin(np.radians(85.0)), 360))]


def creased_cad():
    """A CAD part with sharp creases: a truncated pyramid (flat top, 55° sides, sharp corners)
    exported as a few big triangles, the region spanning the top and all four sides."""
    top, base_half, height = 8.0, 8.0 + 10.0 / np.tan(np.radians(55.0)), 10.0
    sq = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)
    v = np.vstack([np.c_[top * sq, np.full(4, height)], np.c_[base_half * sq, np.zeros(4)]])
    f = [[0, 1, 2], [0, 2, 3], [4, 6, 5], [4, 7, 6]]
    for i in range(4):
        j = (i + 1) % 4
        f += [[i, 4 + i, 4 + j], [i, 4 + j, j]]
    mesh = _outward(trimesh.Trimesh(v, np.array(f), process=False))
    return mesh, [lift(mesh, _circle_xy(12.5, 256))]


def torus(R: float = 20.0, r: float = 8.0, n_major: int = 256, n_minor: int = 96):
    """A torus whose region climbs the tube's outer side from its top down past the equator."""
    u = np.linspace(0, 2 * np.pi, n_major, endpoint=False)
    w = np.linspace(0, 2 * np.pi, n_minor, endpoint=False)
    U, W = np.meshgrid(u, w, indexing="ij")
    v = np.stack([(R + r * np.cos(W)) * np.cos(U), (R + r * np.cos(W)) * np.sin(U), r * np.sin(W)], -1).reshape(-1, 3)
    idx = np.arange(n_major * n_minor).reshape(n_major, n_minor)
    a, b = idx, np.roll(idx, -1, axis=0)
    c, d = np.roll(idx, -1, axis=1), np.roll(b, -1, axis=1)
    f = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    mesh = _outward(trimesh.Trimesh(v, f, process=False))
    s = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    uu, ww = 0.5 * np.cos(s), np.radians(40.0) + np.radians(55.0) * np.sin(s)
    loop = np.c_[(R + r * np.cos(ww)) * np.cos(uu), (R + r * np.cos(ww)) * np.sin(uu), r * np.sin(ww)]
    # onto the facets (the parametric curve lies up to 4 µm off the chords)
    loop = trimesh.proximity.closest_point(mesh, loop)[0]
    return mesh, [loop]


def faceted():
    """A coarse faceted part: a low-poly sphere (320 facets, edges ~6 mm), region on its cap."""
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=20.0)
    return mesh, [lift(mesh, _circle_xy(14.0, 256))]


def meshes():
    """(name, mesh, loops) for every mesh of the corpus."""
    yield "scan (noise, holes, bowties)", *scan()
    yield "sliver CAD export (<1k faces)", *sliver_cad()
    yield "heightfield dome, boundary at 85°", *steep_dome()
    yield "creased CAD part (55° sides)", *creased_cad()
    yield "torus, up the tube's side", *torus()
    yield "coarse faceted sphere (320 faces)", *faceted()


# ---------------------------------------------------------------- defects on the example buzzer

def example():
    """The example buzzer as its file holds it (a triangle soup, as every STL is) and its boundary."""
    import json
    mesh = trimesh.load(str(EXAMPLE / "buzzer.stl"), process=False)
    loops = [np.asarray(l, dtype=float) for l in json.loads((EXAMPLE / "boundary.json").read_text())["boundaries"]]
    return mesh, loops


def _merged(mesh):
    m = mesh.copy()
    m.merge_vertices()
    return m


def _faces_near(mesh, centre, r):
    c = mesh.triangles_center
    return np.hypot(c[:, 0] - centre[0], c[:, 1] - centre[1]) < r


def defects():
    """(name, mesh, loops, expect) for each defect applied to the example buzzer; expect is
    "slices" (it must slice, covering what is left) or "refused" (one line, exit 2)."""
    soup, loops = example()
    base = _merged(soup)
    top = base.triangles_center[:, 2] > 12.0 + 0.0 * base.faces[:, 0]

    v, f = base.vertices.copy(), base.faces.copy()
    collapsed = f.copy()
    collapsed[::50, 2] = collapsed[::50, 1]      # every 50th face collapsed onto an edge
    yield "every 50th face zero-area", trimesh.Trimesh(v, collapsed, process=False), loops, "slices"

    yield "every face duplicated", trimesh.Trimesh(v, np.vstack([f, f]), process=False), loops, "slices"

    tri = base.triangles.reshape(-1, 3)
    yield "unmerged vertices (triangle soup)", trimesh.Trimesh(tri, np.arange(len(tri)).reshape(-1, 3), process=False), loops, "slices"

    flipped = f.copy()
    patch = _faces_near(base, (6.0, -4.0), 5.0) & top
    flipped[patch] = flipped[patch][:, ::-1]
    yield "flipped patch (r = 5 mm, in the region)", trimesh.Trimesh(v, flipped, process=False), loops, "slices"

    hole = ~(_faces_near(base, (-6.0, 5.0), 2.5) & top)
    yield "hole inside the region (r = 2.5 mm)", trimesh.Trimesh(v, f[hole], process=False), loops, "slices"

    # a fin: a strip of triangles standing up along a row of region edges, sharing them
    e = base.edges_unique
    mid = base.vertices[e].mean(axis=1)
    chain = e[(np.abs(mid[:, 1] - 3.0) < 0.3) & (np.abs(mid[:, 0]) < 4.0) & (mid[:, 2] > 12.0)]
    up = np.arange(len(chain)) + len(v)
    fin_v = np.vstack([v, base.vertices[chain[:, 0]] + [0.0, 0.0, 3.0]])
    fin_f = np.vstack([f, np.c_[chain[:, 0], chain[:, 1], up]])
    yield "non-manifold fin (edges shared by 3 faces)", trimesh.Trimesh(fin_v, fin_f, process=False), loops, "slices"

    body = trimesh.creation.icosphere(subdivisions=3, radius=8.0)
    body.apply_translation([40.0, 0.0, 8.0])
    two = trimesh.util.concatenate([base, body])
    yield "second body beside the part", trimesh.Trimesh(two.vertices, two.faces, process=False), loops, "slices"

    nan_v = v.copy()
    inside = np.flatnonzero(np.hypot(v[:, 0] - 4.0, v[:, 1] - 9.0) < 0.6)[:1]
    away = np.flatnonzero(v[:, 2] < 0.01)[:5]                     # on the floor, far from the region
    nan_v[np.r_[inside, away]] = np.nan
    yield "NaN vertices (one in the region, five away)", trimesh.Trimesh(nan_v, f, process=False), loops, "slices"

    bow = np.ones(len(f), dtype=bool)
    centres = base.triangles_center
    for cx, cy in ((3.0, 3.0), (-8.0, -8.0), (10.0, -2.0), (-12.0, 6.0), (0.0, -15.0)):
        vi = int(np.argmin(np.hypot(v[:, 0] - cx, v[:, 1] - cy) + 100 * (v[:, 2] < 12)))
        around = np.flatnonzero((f == vi).any(axis=1))
        ang = np.arctan2(centres[around, 1] - v[vi, 1], centres[around, 0] - v[vi, 0])
        order = around[np.argsort(ang)]
        bow[order[[0, len(order) // 2]]] = False
    yield "non-manifold vertices (bowties, in the region)", trimesh.Trimesh(v, f[bow], process=False), loops, "slices"

    cross = ~_faces_near(base, (19.0, 0.0), 1.5)
    yield "hole the boundary crosses", trimesh.Trimesh(v, f[cross], process=False), loops, "refused"

    halves = base.triangles_center[:, 0] > 0
    a = base.submesh([np.flatnonzero(halves)], append=True)
    b = base.submesh([np.flatnonzero(~halves)], append=True)
    b.apply_translation([-0.3, 0.0, 0.0])
    split = trimesh.util.concatenate([a, b])
    yield "boundary on two bodies (part cut in two, 0.3 mm apart)", trimesh.Trimesh(split.vertices, split.faces,
                                                                                     process=False), loops, "refused"


# ---------------------------------------------------------------- issue 26: the hard cases, made

SHARED_MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"


def geodesic_disc(mesh: trimesh.Trimesh, centre, radius: float) -> np.ndarray:
    """The loop at geodesic distance `radius` round the surface point nearest `centre` (the region
    a user draws as "everything within r of here"), on the body that point lies on."""
    import potpourri3d as pp3d
    from slicing.marching import iso_lines
    m = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
    body = m.split(only_watertight=False)
    _, _, tri = trimesh.proximity.closest_point(m, [centre])
    on = [b for b in body if np.isclose(trimesh.proximity.closest_point(b, [centre])[1][0],
                                        trimesh.proximity.closest_point(m, [centre])[1][0])][0]
    vi = int(np.argmin(np.linalg.norm(on.vertices - centre, axis=1)))
    d = pp3d.MeshHeatMethodDistanceSolver(on.vertices, on.faces).compute_distance(vi)
    lines = [l for l in iso_lines(on.vertices, on.faces, d, radius) if l[4]]
    loop = max(lines, key=lambda l: len(l[0]))[0]
    return _even(loop, 0.25)


def _even(loop: np.ndarray, step: float) -> np.ndarray:
    """A closed polyline resampled to points about `step` apart along it (on its chords)."""
    closed = np.vstack([loop, loop[:1]])
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))]
    t = np.linspace(0.0, s[-1], max(int(s[-1] / step), 64), endpoint=False)
    return np.stack([np.interp(t, s, closed[:, k]) for k in range(3)], 1)


def _top_point(mesh, xy):
    return lift(mesh, np.asarray([xy], dtype=float))[0]


def _sphere(subdivisions: int, radius: float, bumps=(), seed: int = 0, noise: float = 0.0):
    """An icosphere, its radius raised by gaussian bumps (direction, height, width) and noise."""
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    u = m.vertices / np.linalg.norm(m.vertices, axis=1, keepdims=True)
    r = np.full(len(u), radius)
    for d, h, wdt in bumps:
        d = np.asarray(d, float) / np.linalg.norm(d)
        r += h * np.exp(-(1.0 - u @ d) / wdt)
    if noise:
        r += np.random.default_rng(seed).normal(0.0, noise, len(u))
    return trimesh.Trimesh(u * r[:, None], m.faces, process=False)


def _flaps(mesh: trimesh.Trimesh, pairs: np.ndarray, size: float, rng) -> tuple[np.ndarray, np.ndarray]:
    """Two-face fins on the edges between the given face_adjacency pairs (each edge then has
    three faces), as a scanner's hole filling leaves them: every other one standing up from the
    edge, the rest folded down to half a degree over the second face of the pair, so they lie
    flatter to it than the surface's own faces do to each other."""
    adj = mesh.face_adjacency[pairs]
    edges = mesh.face_adjacency_edges[pairs]
    v0, v1 = mesh.vertices[edges[:, 0]], mesh.vertices[edges[:, 1]]
    mid = 0.5 * (v0 + v1)
    n2 = mesh.face_normals[adj[:, 1]]
    over = mesh.triangles_center[adj[:, 1]] - mid
    over = size * over / np.linalg.norm(over, axis=1, keepdims=True)
    folded = (np.arange(len(pairs)) % 2 == 1)[:, None]
    up = mesh.face_normals[adj[:, 0]] + mesh.face_normals[adj[:, 1]]
    up = size * up / np.linalg.norm(up, axis=1, keepdims=True)
    tip = mid + np.where(folded, over + n2 * size * np.tan(np.radians(0.5)), up * rng.uniform(0.5, 1.0, (len(pairs), 1)))
    side = tip + (v1 - v0) * 0.3
    k = len(mesh.vertices)
    nv = np.vstack([mesh.vertices, tip, side])
    a = k + np.arange(len(edges))
    b = a + len(edges)
    f = np.vstack([mesh.faces, np.c_[edges[:, 0], edges[:, 1], a], np.c_[edges[:, 1], b, a]])
    return nv, f


def scan_of_many_bodies(seed: int = 3):
    """A scan as commonly distributed (the Stanford bunny's defects): a closed bumpy body with 93
    stray shards beside and under it, and 150 edges shared by three faces, two-face fins of
    0.1-0.5 mm² on them, some in the region and round its boundary."""
    rng = np.random.default_rng(seed)
    body = _sphere(5, 30.0, bumps=[((0, 0, 1), 4.0, 0.08), ((1, 0, 0.3), 6.0, 0.05)], seed=seed, noise=0.01)
    loop = geodesic_disc(body, [0.0, 0.0, 40.0], 14.0)
    mid = body.vertices[body.face_adjacency_edges].mean(axis=1)
    near = np.flatnonzero(np.linalg.norm(mid - [0.0, 0.0, 34.0], axis=1) < 20.0)
    pick = rng.choice(near, 100, replace=False)
    far = rng.choice(np.setdiff1d(np.arange(len(mid)), near), 50, replace=False)
    v, f = _flaps(body, np.r_[pick, far], 0.6, rng)
    shards = []
    for c in rng.normal(0.0, 25.0, (93, 3)):
        t = trimesh.creation.icosphere(subdivisions=0, radius=rng.uniform(0.2, 1.5))
        t.apply_translation(c)
        shards.append(t)
    s = trimesh.util.concatenate(shards)
    return trimesh.Trimesh(np.vstack([v, s.vertices]), np.vstack([f, s.faces + len(v)]), process=False), [loop]


def skin_over_inner_body():
    """A sculpted head whose file holds an inner body 0.3 mm under its skin (an eye socket's
    shell, a hollowing left in): the inner one finely meshed, so its vertices lie nearer many
    boundary points than the coarse skin's do."""
    skin = _sphere(4, 30.0, bumps=[((0, 0.3, 1), 3.0, 0.1)])
    inner = _sphere(6, 29.7, bumps=[((0, 0.3, 1), 3.0, 0.1)])
    inner.invert()
    loop = geodesic_disc(skin, [0.0, 0.0, 40.0], 15.0)
    both = trimesh.util.concatenate([skin, inner])
    return trimesh.Trimesh(both.vertices, both.faces, process=False), [loop]


def cap_to_the_rim(slope_deg: float = 85.0, radius: float = 20.0, gap: float = 0.03):
    """An open heightfield cap (a sphere's, from its pole down to 85° of slope) and a region
    whose boundary runs `gap` (30 µm) inside the mesh's rim: nothing of the mesh lies outside it
    but a band narrower than any triangle."""
    rings, sectors = 60, 256
    top = np.radians(slope_deg)
    th = np.linspace(0.0, top, rings + 1)[1:]
    ph = np.linspace(0.0, 2 * np.pi, sectors, endpoint=False)
    T, P = np.meshgrid(th, ph, indexing="ij")
    v = np.vstack([[0.0, 0.0, radius], np.stack([radius * np.sin(T) * np.cos(P), radius * np.sin(T) * np.sin(P),
                                                  radius * np.cos(T)], -1).reshape(-1, 3)])
    ring = lambda k: 1 + k * sectors + np.arange(sectors)        # noqa: E731
    f = [np.c_[np.zeros(sectors, int), ring(0), np.roll(ring(0), -1)]]
    for k in range(rings - 1):
        a, b = ring(k), ring(k + 1)
        f += [np.c_[a, b, np.roll(b, -1)], np.c_[a, np.roll(b, -1), np.roll(a, -1)]]
    mesh = trimesh.Trimesh(v, np.vstack(f), process=False)
    if mesh.face_normals[:, 2].mean() < 0:
        mesh.invert()
    a = top - gap / radius
    q = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    loop = np.c_[radius * np.sin(a) * np.cos(q), radius * np.sin(a) * np.sin(q), np.full(len(q), radius * np.cos(a))]
    return mesh, [trimesh.proximity.closest_point(mesh, loop)[0]]


def steep_creases():
    """A machined part with 60°, 70°, 80° and 90° creases: a flat top, four sides at those
    slopes, exported as a few big triangles; the region a geodesic disc over the top and sides."""
    top, h = 8.0, 10.0
    run = [h / np.tan(np.radians(a)) for a in (60.0, 70.0, 80.0, 90.0)]
    sq = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)
    # side i (between corners i and i+1) steps out by run[i]
    out = np.array([[-run[3], -run[0]], [run[1], -run[0]], [run[1], run[2]], [-run[3], run[2]]])
    v = np.vstack([np.c_[top * sq, np.full(4, h)], np.c_[top * sq + out, np.zeros(4)]])
    f = [[0, 1, 2], [0, 2, 3], [4, 6, 5], [4, 7, 6]]
    for i in range(4):
        j = (i + 1) % 4
        f += [[i, 4 + i, 4 + j], [i, 4 + j, j]]
    mesh = _outward(trimesh.Trimesh(v, np.array(f), process=False))
    fine = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, 0.5)[:2], process=False)
    return mesh, [geodesic_disc(fine, [0.0, 0.0, h], 12.0)]


def sculpted_bust(seed: int = 5):
    """A sculpted bust's crown: a fine scan-like head with brow, nose and cheek bumps."""
    head = _sphere(6, 25.0, bumps=[((0, 1, 0.6), 5.0, 0.03), ((0.4, 1, 0.2), 3.0, 0.02), ((-0.4, 1, 0.2), 3.0, 0.02),
                                   ((0, 0.4, 1), 2.0, 0.2)], seed=seed, noise=0.005)
    return head, [geodesic_disc(head, [0.0, 12.0, 30.0], 14.0)]


def low_poly_solid(seed: int = 7):
    """A low-poly print (the monkey's kind): 320 facets pushed in and out by up to 15 %, so every
    edge is a crease of its own and facets are 5-8 mm across."""
    rng = np.random.default_rng(seed)
    m = trimesh.creation.icosphere(subdivisions=2, radius=20.0)
    v = m.vertices * rng.uniform(0.85, 1.15, (len(m.vertices), 1))
    mesh = trimesh.Trimesh(v, m.faces, process=False)
    fine = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, 0.5)[:2], process=False)
    return mesh, [geodesic_disc(fine, [0.0, 0.0, 30.0], 13.0)]


def _beast():
    from slicing import load_mesh
    beast = load_mesh(SHARED_MESHES / "beast.obj", process=False)
    return beast, [geodesic_disc(beast, _top_point(beast, (0.0, 120.0)), 12.0)]


def _horse():
    from slicing import load_mesh
    horse = load_mesh(SHARED_MESHES / "horse.ply", units="m", process=False)
    return horse, [geodesic_disc(horse, _top_point(horse, (0.0, 0.0)), 12.0)]


# the public meshes in ../shared/meshes (read from there, never copied), each with a geodesic disc
# on a smooth area, in mm (the horse is drawn in metres): name -> (file, maker)
PUBLIC = {"beast.obj (20 open bodies)": ("beast.obj", _beast),
          "horse.ply (a scan in metres)": ("horse.ply", _horse)}

# issue 26's hard cases, every one made here: name -> maker
HARD = {"scan of 94 bodies, 150 three-face edges": scan_of_many_bodies,
        "skin over an inner body 0.3 mm under it": skin_over_inner_body,
        "open cap, boundary 30 µm inside its rim": cap_to_the_rim,
        "machined part, 60-90° creases": steep_creases,
        "sculpted bust's crown": sculpted_bust,
        "low-poly solid (320 facets)": low_poly_solid}


def public():
    """(name, mesh, loops) for each public mesh present (absent: nothing)."""
    for name, (file, make) in PUBLIC.items():
        if (SHARED_MESHES / file).is_file():
            yield name, *make()


def hard():
    """(name, mesh, loops) for issue 26's hard cases."""
    for name, make in HARD.items():
        yield name, *make()
