"""Wrong types are refused, not coerced; a mesh's NaN vertices are named as the cause; ASCII STL
reads in any text encoding."""
from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from .conftest import EXAMPLE, conformal_files


@pytest.mark.parametrize("settings,words", [
    ({"width": True}, ["'width'", "valid number", "True"]),
    ({"width": "0.5"}, ["'width'", "valid number", "'0.5'"]),
    ({"perimeters": 2.0, "pattern": "zigzag"}, ["'perimeters'", "valid integer"]),
    ({"compensation": 1}, ["'compensation'", "valid boolean"]),
    ({"split_angle": "55"}, ["'split_angle'"]),
    ({"layers": "3"}, ["'layers'", "valid integer"]),
    ({"layers": 3.5}, ["'layers'", "valid integer"]),
    ({"angles": "0,90"}, ["'angles'", "valid list"]),
    ({"angles": [0, "90"]}, ["'angles.1'", "valid number"]),
    ({"layer_inset": -1}, ["'layer_inset'", "greater than or equal to 0"]),
])
def test_settings_are_not_coerced(daemon, settings, words):
    resp = daemon.post("/api/jobs", files=conformal_files(settings=settings))
    assert resp.status_code == 400, resp.text
    err = resp.json()["error"]
    assert err["code"] == "invalid_settings"
    for w in words:
        assert w in err["message"], err


def test_whole_numbers_are_numbers(daemon):
    resp = daemon.post("/api/jobs", files=conformal_files(settings={"width": 1, "layer_height": 0.3}))
    assert resp.status_code == 201, resp.text
    assert resp.json()["settings"]["width"] == 1.0


def _box_files(tmp_path, mesh_bytes: bytes, name: str) -> dict:
    loop = [[-5, -5, 10], [5, -5, 10], [5, 5, 10], [-5, 5, 10]]
    return {"mesh": (name, mesh_bytes), "boundary": ("b.json", json.dumps({"boundaries": [loop]}).encode()),
            "settings": (None, json.dumps({"width": 1.0, "layer_height": 0.3}))}


def _box() -> trimesh.Trimesh:
    m = trimesh.creation.box((30, 30, 10))
    m.apply_translation((0, 0, 5))
    return m


def test_nan_vertices_are_named(daemon, tmp_path):
    m = _box()
    v = m.vertices.copy()
    top = np.flatnonzero(np.isclose(v[:, 2], 10))[0]
    v[top] = np.nan
    stl = trimesh.exchange.stl.export_stl(trimesh.Trimesh(v, m.faces, process=False))
    resp = daemon.post("/api/jobs", files=_box_files(tmp_path, stl, "nan.stl"))
    assert resp.status_code == 400, resp.text
    err = resp.json()["error"]
    assert err["code"] == "invalid_mesh" and "'nan.stl'" in err["message"]
    assert "NaN or infinite" in err["message"], err


@pytest.mark.parametrize("encoding", ["utf-8", "latin-1", "utf-16"])
def test_ascii_stl_in_any_encoding(daemon, tmp_path, encoding):
    text = trimesh.exchange.stl.export_stl_ascii(_box()).replace("solid", "solid Würfel-ü", 1)
    resp = daemon.post("/api/jobs", files=_box_files(tmp_path, text.encode(encoding), "würfel.stl"))
    assert resp.status_code == 201, resp.text
