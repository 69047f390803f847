from __future__ import annotations

from pathlib import Path

import pytest
import yaml

CONFIG = Path(__file__).resolve().parents[2] / "config"
MACHINES = ["e3d-toolchanger.yaml", "open5x-prusa.yaml", "klipper-5axis.yaml", "e3d-toolchanger-urdf.yaml"]


def machine_path(name: str) -> Path:
    return CONFIG / name


def raw_config(name: str = "e3d-toolchanger.yaml") -> dict:
    return yaml.safe_load((CONFIG / name).read_text())


@pytest.fixture(scope="session")
def buzzer():
    from tests.kinematics.synthetic import buzzer_mesh
    return buzzer_mesh()
