"""The thesis's own test object: coverage with and without compensation, both patterns, a hole."""
import json

import numpy as np
import pytest
from scipy.integrate import quad

from slicing import SliceSettings, shapes, slice_files


def spheroid_cap_area(r_max, a=20.0, c=8.0):
    integrand = lambda r: 2 * np.pi * r * np.sqrt(1 + (c * r / (a * a * np.sqrt(1 - (r / a) ** 2))) ** 2)
    return quad(integrand, 0, r_max)[0]


@pytest.mark.parametrize("pattern, compensation, bar", [
    ("contour", True, 0.99), ("contour", False, 0.88), ("zigzag", True, 0.97)])
def test_buzzer_coverage_meets_the_bar(buzzer_files, pattern, compensation, bar):
    mesh, boundary = buzzer_files
    tp = slice_files(mesh, boundary, SliceSettings(strategy="projection", pattern=pattern, compensation=compensation))
    assert tp.report["coverage"] >= bar, tp.report
    widths = np.concatenate([p.widths for p in tp.paths])
    assert widths.min() >= 0.375 - 1e-9 and widths.max() <= 0.75 + 1e-9


def test_uncompensated_coverage_matches_the_area_ratio(buzzer_files):
    """Without compensation, beads of width w laid at planar spacing w cover the flattened area:
    coverage ~ (planar area) / (surface area). An independent check of the estimator."""
    mesh, boundary = buzzer_files
    tp = slice_files(mesh, boundary, SliceSettings(strategy="projection", compensation=False))
    expected = np.pi * 19 ** 2 / spheroid_cap_area(19)
    assert tp.report["coverage"] == pytest.approx(expected, abs=0.01)
    assert tp.report["region_area_mm2"] == pytest.approx(spheroid_cap_area(19), rel=0.01)


def test_compensation_widens_beads_on_the_slope(buzzer_files):
    mesh, boundary = buzzer_files
    tp = slice_files(mesh, boundary, SliceSettings(strategy="projection"))
    pts = np.vstack([p.points for p in tp.paths])
    w = np.concatenate([p.widths for p in tp.paths])
    r = np.hypot(pts[:, 0], pts[:, 1])
    assert np.median(w[r > 18]) > 0.6          # steep rim: wide beads
    # flat top: nominal, give or take the greedy pass's own wide/thin alternation
    assert 0.45 < np.percentile(w[r < 5], 5) and np.percentile(w[r < 5], 95) < 0.55


@pytest.mark.slow
def test_region_with_a_hole(tmp_path):
    from tests.slicing.conftest import write_job
    h = shapes.buzzer_height()
    outer = shapes.circle(19, h, 256)
    hole = shapes.circle(4, h, 128, centre=(6.0, 0.0))
    mesh, boundary = write_job(tmp_path, shapes.buzzer(40_000), [outer, hole])
    for strategy, pattern in [(s, p) for s in ("projection", "geodesic") for p in ("contour", "zigzag")]:
        tp = slice_files(mesh, boundary, SliceSettings(strategy=strategy, pattern=pattern, angle=30))
        pts = np.vstack([p.points for p in tp.paths])
        w = np.concatenate([p.widths for p in tp.paths])
        d_hole = np.hypot(pts[:, 0] - 6.0, pts[:, 1])
        # no bead strays into the hole: its centreline stays half a width outside the hole's edge
        assert (d_hole - 0.5 * w).min() > 4.0 - 0.05, (strategy, pattern)
        assert tp.report["coverage"] >= 0.95, (strategy, pattern, tp.report["coverage"])
        # beads do hug the hole
        assert (d_hole < 4.0 + 0.6).any()


def test_toolpath_file_follows_the_spec(buzzer_files, tmp_path):
    mesh, boundary = buzzer_files
    tp = slice_files(mesh, boundary, SliceSettings(pattern="zigzag", angle=15))
    out = tmp_path / "tp.json"
    tp.write(out)
    doc = json.loads(out.read_text())
    assert doc["units"] == "mm" and doc["frame"] == "part"
    assert doc["paths"]
    for p in doc["paths"]:
        assert p["kind"] in ("perimeter", "infill", "gapfill")
        n = len(p["points"])
        assert n >= 2 and all(len(p[k]) == n for k in ("normals", "widths", "heights", "speeds"))
        pts = np.asarray(p["points"])
        assert np.linalg.norm(np.diff(pts, axis=0), axis=1).max() <= 0.2 + 1e-4
        assert np.allclose(np.linalg.norm(p["normals"], axis=1), 1.0, atol=1e-6)
    for key in ("coverage", "spacing_mm", "widths_mm"):
        assert key in doc["report"]
