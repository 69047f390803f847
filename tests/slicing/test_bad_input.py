"""Bad input: one line that says what and where, through the library and through `c5x slice`."""
import json
import subprocess
import sys

import numpy as np
import pytest

from slicing import SliceInputError, SliceSettings, shapes, slice_files, slice_surface
from tests.slicing.conftest import write_job

H = shapes.buzzer_height()


@pytest.fixture(scope="module")
def buzzer_stl(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    path = d / "buzzer.stl"
    shapes.buzzer(20_000).export(str(path))
    return path


def boundary_file(tmp_path, loops, name="b.json"):
    p = tmp_path / name
    p.write_text(json.dumps({"boundaries": [np.asarray(l).tolist() for l in loops]}))
    return p


def expect_error(mesh, boundary, match, **settings):
    with pytest.raises(SliceInputError, match=match) as exc:
        slice_files(mesh, boundary, settings or None)
    assert "\n" not in str(exc.value)


def test_point_off_the_surface_names_loop_and_index(buzzer_stl, tmp_path):
    outer = shapes.circle(15, H, 64)
    hole = shapes.circle(3, H, 32)
    hole[7, 2] += 2.0
    expect_error(buzzer_stl, boundary_file(tmp_path, [outer, hole]), r"loop 1 \(hole 1\) point 7 is \d\.\d+ mm from the surface \(tolerance 0\.5 mm\)")


def test_loop_with_two_points(buzzer_stl, tmp_path):
    outer = shapes.circle(15, H, 2)
    expect_error(buzzer_stl, boundary_file(tmp_path, [outer]), r"loop 0 \(outer\) has 2 distinct points; a loop needs at least 3")


def test_self_intersecting_loop(buzzer_stl, tmp_path):
    bow = np.array([[-5, -5], [5, 5], [5, -5], [-5, 5]], float)
    loop = np.c_[bow, H(np.hypot(bow[:, 0], bow[:, 1]))]
    expect_error(buzzer_stl, boundary_file(tmp_path, [loop]), r"loop 0 \(outer\) crosses itself \(edge 0-1 crosses edge 2-3\)")


def test_hole_outside_outer(buzzer_stl, tmp_path):
    outer = shapes.circle(8, H, 64)
    hole = shapes.circle(3, H, 32, centre=(12.0, 0.0))
    expect_error(buzzer_stl, boundary_file(tmp_path, [outer, hole]), r"loop 1 \(hole 1\) is not inside the outer loop")


def test_overlapping_holes(buzzer_stl, tmp_path):
    outer = shapes.circle(15, H, 64)
    h1 = shapes.circle(3, H, 32, centre=(2.0, 0.0))
    h2 = shapes.circle(3, H, 32, centre=(-2.0, 0.0))
    expect_error(buzzer_stl, boundary_file(tmp_path, [outer, h1, h2]), r"loop 1 \(hole 1\) and loop 2 \(hole 2\) overlap")


def test_empty_and_non_mesh_files(tmp_path):
    b = boundary_file(tmp_path, [shapes.circle(5, H, 16)])
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    expect_error(empty, b, r"empty.stl: the file is empty")
    junk = tmp_path / "junk.stl"
    junk.write_bytes(b"this is not a mesh at all\n" * 20)
    expect_error(junk, b, r"junk.stl: (not a readable STL mesh|contains no triangles)")
    txt = tmp_path / "notes.txt"
    txt.write_text("hello")
    expect_error(txt, b, r"unknown mesh type '\.txt'")


def test_nan_coordinates(buzzer_stl, tmp_path):
    p = tmp_path / "nan.json"
    p.write_text('{"boundaries": [[[0, 0, 18], [1, NaN, 18], [0, 1, 18]]]}')
    expect_error(buzzer_stl, p, r"loop 0 \(outer\) point 1 has a NaN or infinite coordinate")


def test_region_too_small_for_one_bead(buzzer_stl, tmp_path):
    tiny = shapes.circle(0.2, H, 16)
    expect_error(buzzer_stl, boundary_file(tmp_path, [tiny]), r"region too small for one bead")


@pytest.mark.parametrize("settings, match", [
    ({"width": -0.5}, r"setting 'width': Input should be greater than 0\.05 \(got -0\.5\)"),
    ({"width": 9}, r"setting 'width'"),
    ({"layer_height": 0}, r"setting 'layer_height'"),
    ({"layer_height": 0.6, "width": 0.5}, r"layer_height \(0\.6 mm\) must be smaller than width"),
    ({"pattern": "spiral"}, r"setting 'pattern'"),
    ({"colour": "red"}, r"setting 'colour': unknown option"),
])
def test_settings_out_of_range(settings, match):
    with pytest.raises(SliceInputError, match=match):
        SliceSettings.parse(settings)


def test_cli_prints_one_line_and_exits_non_zero(buzzer_stl, tmp_path):
    outer = shapes.circle(15, H, 64)
    outer[3, 2] += 5
    b = boundary_file(tmp_path, [outer])
    r = subprocess.run([sys.executable, "-m", "clients.cli", "slice", str(buzzer_stl), "--boundary", str(b),
                        "--toolpath", str(tmp_path / "o.json")], capture_output=True, text=True)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "loop 0 (outer) point 3" in lines[0] and "Traceback" not in r.stderr
    assert not (tmp_path / "o.json").exists()
    r = subprocess.run([sys.executable, "-m", "clients.cli", "slice", str(buzzer_stl), "--boundary", str(b),
                        "--width", "-1"], capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "width" in r.stderr


def test_cli_writes_toolpath(buzzer_stl, tmp_path):
    b = boundary_file(tmp_path, [shapes.circle(10, H, 64)])
    out = tmp_path / "tp.json"
    r = subprocess.run([sys.executable, "-m", "clients.cli", "slice", str(buzzer_stl), "--boundary", str(b),
                        "--pattern", "zigzag", "--angle", "30", "--toolpath", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert doc["report"]["pattern"] == "zigzag" and doc["report"]["settings"]["angle"] == 30
    assert json.loads(r.stdout)["coverage"] > 0.95


@pytest.mark.parametrize("ext", ["stl", "obj", "ply", "3mf"])
def test_mesh_formats_slice_alike(tmp_path, ext):
    mesh = shapes.buzzer(8_000)
    loops = [shapes.circle(10, H, 64)]
    m, b = write_job(tmp_path, mesh, loops, "part", ext)
    tp = slice_files(m, b, {"pattern": "contour"})
    ref = slice_surface(mesh, loops, {"pattern": "contour"})
    assert tp.n_points == ref.n_points
    # formats store coordinates to different precision (OBJ keeps ~8 digits), so the same
    # tool-path up to that, and the sampled coverage estimate up to its sampling noise
    a = np.vstack([p.points for p in tp.paths])
    b = np.vstack([p.points for p in ref.paths])
    assert np.abs(a - b).max() < 0.01
    assert tp.report["coverage"] == pytest.approx(ref.report["coverage"], abs=1e-3)
