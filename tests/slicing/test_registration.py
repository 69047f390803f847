"""Registering the real part (slicing.registration): the probe plan, the fit from touches, and
the refusals. The touches are made as the simulator's probe makes them: the first hit of a ray
along each probe direction on the real part's mesh, with a few µm of repeatable noise."""
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from slicing import load_boundary, load_mesh, shapes
from slicing.errors import RegistrationError
from slicing.rays import first_hits
from slicing.probe_plan import ProbePlan, plan_probes
from slicing.registration import Registration, _rot, corrected_inputs, fit_registration
from slicing.surface import Surface

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "buzzer"


def lumpy(x, y):
    """A surface with no symmetry, so every direction of the pose shows in the touches."""
    return 0.012 * x * x + 0.02 * y * y + 0.0006 * x ** 3 + 0.004 * x * y + 2.0 * np.exp(-((x - 4) ** 2 + (y + 3) ** 2) / 40)


@pytest.fixture(scope="module")
def part():
    mesh = shapes.height_field(lumpy, half_size=20.0, n=160)
    phi = np.linspace(0, 2 * np.pi, 120, endpoint=False)
    x, y = 13 * np.cos(phi), 11 * np.sin(phi)
    return mesh, [np.stack([x, y, lumpy(x, y)], 1)]


@pytest.fixture(scope="module")
def plan(part):
    return plan_probes(*part)


@pytest.fixture(scope="module")
def buzzer():
    return load_mesh(EXAMPLE / "buzzer.stl"), load_boundary(EXAMPLE / "boundary.json")


def real_part(mesh, rotation=np.zeros(3), shift=np.zeros(3), warp=None):
    v = np.asarray(mesh.vertices, dtype=np.float64).copy()
    if warp is not None:
        v[:, 2] += warp(v[:, 0], v[:, 1]) * (v[:, 2] > -29)   # the top bends, the base stays
    v = v @ _rot(np.radians(rotation)).T + shift
    return trimesh.Trimesh(v, np.asarray(mesh.faces), process=False)


def touch(real, plan, noise=0.003, seed=7):
    """The probe comes down each plan normal from 3 mm above and stops at the real surface."""
    o = plan.points + 3.0 * plan.normals
    face, bary = first_hits(real.vertices, real.faces, o, -plan.normals)
    hit = np.einsum("ij,ijk->ik", bary, np.asarray(real.triangles)[face.clip(0)])
    hit[(face < 0) | (np.linalg.norm(hit - o, axis=1) > 6.0)] = np.nan
    return hit + np.random.default_rng(seed).normal(0, noise, (len(hit), 1)) * plan.normals


def surface_error(reg, nominal, real, where):
    """Distance from the corrected surface to the real one, at the nominal vertices `where`."""
    corrected = reg.apply_mesh(nominal).vertices[where]
    return Surface(real).closest(corrected)[1]


def region_vertices(mesh, loops):
    """The top's vertices well inside the boundary (the ellipse 13 × 11 mm)."""
    v = np.asarray(mesh.vertices)
    return np.flatnonzero(((v[:, 0] / 12) ** 2 + (v[:, 1] / 10) ** 2 < 1) & (v[:, 2] > -29))[::5]


def test_pose_recovered_where_the_surface_shows_it(part, plan):
    mesh, loops = part
    rotation, shift = np.array([0.4, -0.3, 0.5]), np.array([0.25, -0.18, 0.12])
    real = real_part(mesh, rotation, shift)
    R_true = _rot(np.radians(rotation))
    probed = plan.points[plan.inside]
    # exact touches: the pose itself (what is left is the mesh's facets against its bending)
    reg = fit_registration(plan, touch(real, plan, noise=0.0))
    turn = np.degrees(np.arccos(np.clip((np.trace(R_true.T @ reg.rotation) - 1) / 2, -1, 1)))
    assert turn < 0.015
    assert np.abs(reg.rigid(probed) - (probed @ R_true.T + shift)).max() < 0.003
    # with the probe's 3 µm: poses this surface barely tells apart differ, the surface does not
    reg = fit_registration(plan, touch(real, plan))
    rep = reg.report()
    assert rep["points"] == len(plan.points) and rep["outliers"] == []
    assert rep["rotation_deg"] == pytest.approx(np.degrees(np.linalg.norm(np.radians(rotation))), abs=0.1)
    assert rep["shift_mm"] == pytest.approx(np.linalg.norm(reg.rigid(reg.stats["centre"]) - reg.stats["centre"]), abs=1e-4)
    assert rep["rms_mm"] < 0.01 and rep["deviation_max_mm"] < 0.02
    err = surface_error(reg, mesh, real, region_vertices(mesh, loops))
    assert np.percentile(err, 99) < 0.006


def test_warp_recovered_on_top_of_the_pose(part, plan):
    mesh, loops = part
    real = real_part(mesh, [0.3, 0.2, -0.4], [0.2, 0.1, -0.15],
                     warp=lambda x, y: 0.15 * ((x / 13) ** 2 - 0.5 * (y / 11) ** 2 + 0.3 * x * y / 143))
    before = Surface(real).closest(np.asarray(mesh.vertices)[region_vertices(mesh, loops)])[1]
    assert np.percentile(before, 50) > 0.1   # the nominal mesh is well off the real part
    reg = fit_registration(plan, touch(real, plan))
    err = surface_error(reg, mesh, real, region_vertices(mesh, loops))
    assert np.median(err) < 0.005 and np.percentile(err, 99) < 0.015
    assert 0.05 < reg.report()["deviation_max_mm"] < 0.25


def test_one_bad_touch_is_set_aside(part, plan):
    mesh, loops = part
    real = real_part(mesh, [0.2, 0.0, 0.3], [0.2, 0.0, 0.1], warp=lambda x, y: 0.1 * np.sin(x / 8.0))
    clean = fit_registration(plan, touch(real, plan))
    for burr in (0.15, 4.0):   # a speck of dust, a clamp
        measured = touch(real, plan)
        k = int(np.flatnonzero(plan.inside)[len(plan.points) // 2])
        measured[k] += burr * plan.normals[k]
        reg = fit_registration(plan, measured)
        assert reg.report()["outliers"] == [k]
        where = region_vertices(mesh, loops)
        assert np.percentile(surface_error(reg, mesh, real, where), 99) < 0.015
        assert np.abs(reg.apply_mesh(mesh).vertices[where] - clean.apply_mesh(mesh).vertices[where]).max() < 0.01


def test_the_wrong_part_is_refused(part, plan):
    mesh, loops = part
    other = real_part(mesh, warp=lambda x, y: 0.008 * (x * x - y * y))   # ±1 mm over the region
    with pytest.raises(RegistrationError, match=r"not the one in the job: residual \d+\.\d+ mm after the rigid fit at point \d+"):
        fit_registration(plan, touch(other, plan))


def test_missing_touch_too_few_and_too_far_are_refused(part, plan):
    mesh, loops = part
    real = real_part(mesh, shift=[0.1, 0, 0])
    measured = touch(real, plan)
    k = int(np.flatnonzero(plan.inside)[3])
    missed = measured.copy()
    missed[k] = np.nan
    with pytest.raises(RegistrationError, match=rf"did not trigger at point {k} \("):
        fit_registration(plan, missed)
    beyond = np.flatnonzero(~plan.inside)
    if len(beyond):   # beyond the boundary the part may end: a miss there is no error
        edge = measured.copy()
        edge[beyond[0]] = np.nan
        assert fit_registration(plan, edge).report()["points"] == len(plan.points) - 1
    small = ProbePlan(plan.points[:5], plan.normals[:5], plan.inside[:5])
    with pytest.raises(RegistrationError, match="only 5 probe points"):
        fit_registration(small, measured[:5])
    far = real_part(mesh, shift=[3.0, 0.0, 2.0])
    with pytest.raises(RegistrationError, match=r"the part is 3\.\d\d mm from where the job places it"):
        fit_registration(plan, touch(far, plan), max_shift_mm=3.0)
    with pytest.raises(RegistrationError, match="measured: 3 points for a plan of"):
        fit_registration(plan, measured[:3])


def test_plan_within_budget_deterministic_and_on_the_surface(buzzer):
    mesh, loops = buzzer
    plan = plan_probes(mesh, loops)
    again = plan_probes(mesh, loops)
    assert np.array_equal(plan.points, again.points) and np.array_equal(plan.normals, again.normals)
    assert len(plan.points) <= 60 and 3 <= (~plan.inside).sum() <= 10
    surface = Surface(mesh)
    closest, dist, face, bary = surface.closest(plan.points)
    assert dist.max() < 1e-6
    assert np.allclose(np.linalg.norm(plan.normals, axis=1), 1.0)
    assert (np.einsum("ij,ij->i", plan.normals, surface.normals_at(face, bary)) > 0.99).all()   # outward
    r = np.hypot(plan.points[:, 0], plan.points[:, 1])
    assert (r[~plan.inside] > 19.0).all() and (r[plan.inside] < 19.0).all()   # the boundary: r = 19
    assert len(plan_probes(mesh, loops, max_points=24).points) <= 24
    # the dome curves more towards its rim: the points lie closer together there
    from scipy.spatial import cKDTree
    inner = plan.points[plan.inside]
    gap = cKDTree(inner).query(inner, k=2)[0][:, 1]
    ri = np.hypot(inner[:, 0], inner[:, 1])
    assert np.median(gap[ri > 13]) < 0.9 * np.median(gap[ri < 11])


def test_stored_and_reused(part, plan, tmp_path):
    mesh, loops = part
    real = real_part(mesh, [0.2, 0.1, 0.0], [0.1, 0.0, 0.05], warp=lambda x, y: 0.08 * np.cos(y / 7.0))
    reg = fit_registration(plan, touch(real, plan))
    path = tmp_path / "registration.json"
    path.write_text(json.dumps(reg.to_json()))
    back = Registration.from_json(json.loads(path.read_text()))
    assert np.allclose(back.apply_mesh(mesh).vertices, reg.apply_mesh(mesh).vertices, atol=1e-9)
    assert back.report() == reg.report()
    replan = ProbePlan.from_json(json.loads(json.dumps(plan.to_json())))
    assert np.array_equal(replan.points, plan.points) and np.array_equal(replan.inside, plan.inside)
    with pytest.raises(RegistrationError, match="not a stored registration"):
        Registration.from_json({"rotation": [1, 2]})


def test_triangle_soup_moves_without_opening_seams(buzzer):
    """An STL as slicing reads it (process=False: every triangle its own corners) stays closed."""
    mesh, loops = buzzer
    soup = load_mesh(EXAMPLE / "buzzer.stl", process=False)
    plan = plan_probes(mesh, loops)
    real = real_part(mesh, [0.3, 0.2, 0.0], [0.2, 0, 0], warp=lambda x, y: 0.1 * (x / 20) ** 2)
    reg = fit_registration(plan, touch(real, plan))
    moved, real_loops = corrected_inputs(reg, soup, loops)
    merged = trimesh.Trimesh(moved.vertices, moved.faces, process=True)
    assert len(merged.vertices) == len(mesh.vertices) and merged.is_watertight
    # the boundary lies on the corrected surface, within what slicing's snap would move it
    assert Surface(moved).closest(real_loops[0])[1].max() < 0.02


@pytest.mark.slow   # two slices: 15 s on an idle machine, 45 s on this loaded one
def test_the_layer_is_sliced_on_the_real_surface(part, plan):
    """The tool-path's points and normals come from the corrected surface: on the real part,
    where the one sliced on the mesh is a tenth of a millimetre and more off it."""
    from slicing import slice_surface
    mesh, loops = part
    real = real_part(mesh, [0.3, -0.2, 0.2], [0.25, 0.1, -0.1],
                     warp=lambda x, y: 0.12 * ((x / 13) ** 2 - 0.5 * (y / 11) ** 2))
    reg = fit_registration(plan, touch(real, plan))
    settings = {"pattern": "contour", "width": 1.0, "layer_height": 0.2}
    surface = Surface(real)

    def off_real(tp):
        pts = np.vstack([p.points for p in tp.paths])
        nrm = np.vstack([p.normals for p in tp.paths])
        closest, dist, face, bary = surface.closest(pts)
        turn = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", nrm, surface.normals_at(face, bary)), -1, 1)))
        return dist, turn, np.concatenate([p.heights for p in tp.paths])

    d_nominal, _, _ = off_real(slice_surface(mesh, loops, settings))
    d, turn, heights = off_real(slice_surface(*corrected_inputs(reg, mesh, loops), settings))
    assert np.median(d_nominal) > 0.1
    assert np.percentile(d, 99) < 0.01 and np.median(d) < 0.004
    assert np.percentile(turn, 99) < 0.5
    assert np.allclose(heights, 0.2)


def test_a_hole_in_the_region_is_not_probed(buzzer):
    mesh, _ = buzzer
    loops = load_boundary(EXAMPLE / "boundary-with-hole.json")
    plan = plan_probes(mesh, loops)
    hole = loops[1]
    centre = hole.mean(axis=0)
    radius = np.linalg.norm(hole[:, :2] - centre[:2], axis=1).max()
    assert len(plan.points) <= 60
    assert (np.linalg.norm(plan.points[:, :2] - centre[:2], axis=1) > radius).all()
