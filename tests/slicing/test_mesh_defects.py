"""The example buzzer with the defects real STL files have (benchmarks/corpus.py makes them), each
written to a real STL file and sliced from it as a user would: it slices, covering what is left,
with the mends named in the report; or, where it truly cannot, `c5x slice` says so in one line and
exits 2. Never an internal error."""
import json
import subprocess
import sys

import numpy as np
import pytest

from benchmarks import corpus
from slicing import slice_files

DEFECTS = {name: (mesh, loops, expect) for name, mesh, loops, expect in corpus.defects()}

# what the report must say was mended, counted against the defect as made on the faces near the
# region (n: the faces intake read there; the rest of the part is never read)
MENDS = {
    "every 50th face zero-area": lambda c, n: c["zero_area_faces"] >= 0.9 * n / 50 and c["holes_closed"] >= 0.7 * n / 50,
    "every face duplicated": lambda c, n: c["duplicate_faces"] == n // 2,
    "unmerged vertices (triangle soup)": lambda c, n: c["merged_vertices"] >= 2 * n,
    "flipped patch (r = 5 mm, in the region)": lambda c, n: c["flipped_faces"] > 100,
    "non-manifold fin (edges shared by 3 faces)": lambda c, n: c["nonmanifold_edges"] > 0 and c["other_pieces"] >= 1,
    "NaN vertices (one in the region, five away)": lambda c, n: c["broken_vertices"] > 0,
    "non-manifold vertices (bowties, in the region)": lambda c, n: c["split_vertices"] >= 5,
}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("defects")
    out = {}
    for k, (name, (mesh, loops, _)) in enumerate(DEFECTS.items()):
        stl = d / f"defect{k}.stl"
        mesh.export(str(stl))               # binary STL: a triangle soup with the defect in it
        b = d / f"defect{k}.json"
        b.write_text(json.dumps({"boundaries": [np.asarray(l).tolist() for l in loops]}))
        out[name] = (stl, b)
    return out


def test_the_defect_set_has_the_issues_eight_and_more():
    assert len(DEFECTS) >= 10
    assert sum(e == "slices" for _, _, e in DEFECTS.values()) >= 8


@pytest.mark.parametrize("name", [n for n, (_, _, e) in DEFECTS.items() if e == "slices"])
def test_a_defective_mesh_slices_covering_what_is_left(name, files):
    stl, boundary = files[name]
    tp = slice_files(stl, boundary)
    r = tp.report
    assert r["coverage"] >= 0.99, (name, r["coverage"])
    assert r["double_coverage"] <= 0.03
    intake = r["mesh_intake"]
    if name in MENDS:
        assert MENDS[name](intake["counts"], intake["faces_read"]), (name, intake["counts"])
        assert intake["mended"] and all(any(ch.isdigit() for ch in line) for line in intake["mended"])


@pytest.mark.parametrize("name", [n for n, (_, _, e) in DEFECTS.items() if e == "refused"])
def test_what_cannot_be_mended_is_one_line_and_exit_2(name, files, tmp_path):
    stl, boundary = files[name]
    res = subprocess.run([sys.executable, "-m", "clients.cli", "slice", str(stl), "--boundary", str(boundary),
                          "--toolpath", str(tmp_path / "t.json")], capture_output=True, text=True, timeout=300)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "internal error" not in lines[0] and "Traceback" not in res.stderr
    assert "boundary" in lines[0]            # says what: the boundary ...
    assert ("point" in lines[0]) or ("points" in lines[0])   # ... and where on it
    assert not (tmp_path / "t.json").exists()
