import json

import numpy as np
import pytest

from slicing import shapes


def write_job(tmp_path, mesh, loops, name="part", ext="stl"):
    mesh_path = tmp_path / f"{name}.{ext}"
    mesh.export(str(mesh_path))
    boundary_path = tmp_path / f"{name}-boundary.json"
    boundary_path.write_text(json.dumps({"boundaries": [np.asarray(l).tolist() for l in loops]}))
    return mesh_path, boundary_path


@pytest.fixture(scope="session")
def buzzer_files(tmp_path_factory):
    """The thesis's test object as real files: the buzzer mesh and a circle of radius 19 on it."""
    d = tmp_path_factory.mktemp("buzzer")
    return write_job(d, shapes.buzzer(60_000), [shapes.circle(19, shapes.buzzer_height(), 256)], "buzzer")
