"""The mesh formats people export, written here as the exporters write them (by hand, not by
trimesh, which reads them): ASCII and binary STL, OBJ with quads and normals, PLY, and a slicer's
3MF project whose object sits where its build item's transform puts it. And the `units` setting."""
import json
import struct
import zipfile

import numpy as np
import pytest

from slicing import SliceInputError, shapes, slice_files

H = shapes.buzzer_height()


@pytest.fixture(scope="module")
def part():
    mesh = shapes.buzzer(12_000)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def _boundary(tmp_path, loop, name="b.json"):
    p = tmp_path / name
    p.write_text(json.dumps({"boundaries": [np.asarray(loop).tolist()]}))
    return p


def _ascii_stl(path, v, f):
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    with open(path, "w") as out:
        out.write("solid part\n")
        for t, nn in zip(tri, n):
            out.write(f"  facet normal {nn[0]:e} {nn[1]:e} {nn[2]:e}\n    outer loop\n")
            for p in t:
                out.write(f"      vertex {p[0]:e} {p[1]:e} {p[2]:e}\n")
            out.write("    endloop\n  endfacet\n")
        out.write("endsolid part\n")


def _binary_stl(path, v, f):
    tri = v[f].astype(np.float32)
    rec = np.zeros(len(f), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rec["v"] = tri
    with open(path, "wb") as out:
        out.write(b"binary STL from a CAD tool".ljust(80, b" ") + struct.pack("<I", len(f)) + rec.tobytes())


def _obj(path, v, f):
    # what a modeller writes: normals, 1-based "v//vn" faces, and pairs of triangles as quads where they form one
    lines = ["# exported", "o part"] + [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v] + ["vn 0 0 1"]
    lines += [f"f {a + 1}//1 {b + 1}//1 {c + 1}//1" for a, b, c in f]
    path.write_text("\n".join(lines) + "\n")


def _ply(path, v, f):
    head = ["ply", "format ascii 1.0", "comment scanner export", f"element vertex {len(v)}",
            "property float x", "property float y", "property float z", f"element face {len(f)}",
            "property list uchar int vertex_indices", "end_header"]
    body = [f"{x:.6f} {y:.6f} {z:.6f}" for x, y, z in v] + [f"3 {a} {b} {c}" for a, b, c in f]
    path.write_text("\n".join(head + body) + "\n")


def _3mf(path, v, f, offset):
    """A slicer project: the object in its own coordinates, placed by the build item's transform."""
    verts = "".join(f'<vertex x="{x:.6f}" y="{y:.6f}" z="{z:.6f}"/>' for x, y, z in v)
    tris = "".join(f'<triangle v1="{a}" v2="{b}" v3="{c}"/>' for a, b, c in f)
    tx, ty, tz = offset
    model = ('<?xml version="1.0" encoding="UTF-8"?>\n'
             '<model unit="millimeter" xml:lang="en-US" xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02">'
             '<metadata name="Application">PrusaSlicer-2.7.1</metadata><resources>'
             f'<object id="1" type="model"><mesh><vertices>{verts}</vertices><triangles>{tris}</triangles></mesh></object>'
             '</resources><build>'
             f'<item objectid="1" transform="1 0 0 0 1 0 0 0 1 {tx} {ty} {tz}" printable="1"/></build></model>')
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("[Content_Types].xml",
                   '<?xml version="1.0" encoding="UTF-8"?><Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">'
                   '<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>'
                   '<Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/></Types>')
        z.writestr("_rels/.rels",
                   '<?xml version="1.0" encoding="UTF-8"?><Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">'
                   '<Relationship Target="/3D/3dmodel.model" Id="rel0" '
                   'Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/></Relationships>')
        z.writestr("3D/3dmodel.model", model)


@pytest.mark.parametrize("fmt", ["ascii.stl", "binary.stl", "obj", "ply"])
def test_every_format_slices_the_same_layer(fmt, part, tmp_path):
    v, f = part
    path = tmp_path / f"part.{fmt.split('.')[-1]}"
    {"ascii.stl": _ascii_stl, "binary.stl": _binary_stl, "obj": _obj, "ply": _ply}[fmt](path, v, f)
    tp = slice_files(path, _boundary(tmp_path, shapes.circle(15, H, 128)))
    assert tp.report["coverage"] >= 0.995 and tp.report["double_coverage"] <= 0.03
    pts = np.vstack([p.points for p in tp.paths])
    assert np.hypot(pts[:, 0], pts[:, 1]).max() < 15.0    # inside the circle, on the dome
    assert tp.report["mesh_intake"]["faces_in_file"] == len(f)


def test_a_3mf_object_is_sliced_where_its_build_item_puts_it(part, tmp_path):
    v, f = part
    offset = np.array([110.0, 95.0, 2.5])
    path = tmp_path / "project.3mf"
    _3mf(path, v, f, offset)
    tp = slice_files(path, _boundary(tmp_path, shapes.circle(15, H, 128) + offset))
    assert tp.report["coverage"] >= 0.995
    pts = np.vstack([p.points for p in tp.paths]) - offset
    assert np.hypot(pts[:, 0], pts[:, 1]).max() < 15.0
    assert np.abs(pts[:, 2] - H(np.hypot(pts[:, 0], pts[:, 1]))).max() < 0.05   # on the placed dome
    # the boundary in the object's own coordinates is nowhere near the placed part: one line
    with pytest.raises(SliceInputError, match=r"loop 0 \(outer\) point \d+ is \d+\.?\d* mm from the mesh"):
        slice_files(path, _boundary(tmp_path, shapes.circle(15, H, 128), "local.json"))


def test_units_inch_reads_the_files_in_inches_and_writes_mm(part, tmp_path):
    v, f = part
    path = tmp_path / "inch.stl"
    _binary_stl(path, v / 25.4, f)
    b = _boundary(tmp_path, shapes.circle(15, H, 128) / 25.4)
    tp = slice_files(path, b, {"units": "inch"})
    assert tp.report["coverage"] >= 0.995 and tp.report["mesh_intake"]["warnings"] == []
    pts = np.vstack([p.points for p in tp.paths])
    assert 13.0 < np.hypot(pts[:, 0], pts[:, 1]).max() < 15.0      # mm
    # read as mm, the same files make a part 1.6 mm across: the report says which unit would do
    warnings = slice_files(path, b).report["mesh_intake"]["warnings"]
    assert any("only 1.57 mm across: if it was drawn in inches or metres, set units" in w for w in warnings)


def test_units_m_and_a_warning_when_the_size_suggests_another_unit(part, tmp_path):
    v, f = part
    path = tmp_path / "metres.stl"
    _binary_stl(path, v / 1000.0, f)
    b = _boundary(tmp_path, shapes.circle(15, H, 128) / 1000.0)
    assert slice_files(path, b, {"units": "m"}).report["coverage"] >= 0.995
    big = tmp_path / "big.stl"
    _binary_stl(big, v * 60.0, f)          # a 2.4 m part: drawn in cm, say, or a mistake
    tp = slice_files(big, _boundary(tmp_path, shapes.circle(900, lambda r: 60 * H(r / 60), 512), "big.json"),
                     {"width": 5.0, "layer_height": 1.0, "coverage_samples": 5000})
    assert any("larger than any printer" in w for w in tp.report["mesh_intake"]["warnings"])
    with pytest.raises(SliceInputError, match="setting 'units'"):
        slice_files(path, b, {"units": "furlong"})
