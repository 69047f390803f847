"""Every dependency installs from binary wheels on a Raspberry Pi (Linux aarch64): pip resolves
the whole set for 64-bit Raspberry Pi OS / Debian 12 "bookworm" (Python 3.11, glibc 2.36) and
Debian 13 "trixie" (Python 3.13, glibc 2.41) with ``--only-binary=:all:`` and the platform's
manylinux tags, as a dry run against PyPI. Needs PyPI (CI has it)."""
from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.network   # pip asks PyPI
DEPENDENCIES = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]


def _name(requirement: str) -> str:
    return re.split(r"[<>=!~;\[ ]", requirement, maxsplit=1)[0].lower().replace("_", "-")


TARGETS = {"bookworm-py3.11": ("3.11", 36), "trixie-py3.13": ("3.13", 41)}


def _aarch64(python: str, glibc: int, requirements: list[str], where: Path) -> subprocess.Popen:
    # a glibc of 2.N runs wheels for manylinux_2_17 ... manylinux_2_N (2014 is 2_17)
    platforms = [a for v in range(17, glibc + 1) for a in ("--platform", f"manylinux_2_{v}_aarch64")]
    where.mkdir()
    cmd = [sys.executable, "-m", "pip", "install", "--dry-run", "--ignore-installed", "--quiet",
           "--disable-pip-version-check", "--only-binary=:all:", *platforms,
           "--platform", "manylinux2014_aarch64", "--python-version", python, "--implementation", "cp",
           "--target", str(where / "target"), "--report", str(where / "report.json"), *requirements]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=open(where / "stderr", "w"), text=True)


@pytest.fixture(scope="module")
def resolved(tmp_path_factory):
    """All the dry runs at once (each mostly waits on PyPI): name -> (exit status, report, stderr)."""
    root = tmp_path_factory.mktemp("aarch64")
    runs = {name: _aarch64(py, glibc, DEPENDENCIES, root / name) for name, (py, glibc) in TARGETS.items()}
    runs["embreex"] = _aarch64("3.11", 36, ["embreex"], root / "embreex")
    out = {}
    for name, proc in runs.items():
        rc = proc.wait(600)
        report = root / name / "report.json"
        out[name] = (rc, json.loads(report.read_text()) if report.exists() else None,
                     (root / name / "stderr").read_text())
    return out


@pytest.mark.parametrize("target", TARGETS)
def test_every_dependency_has_an_aarch64_wheel(target, resolved):
    rc, report, stderr = resolved[target]
    assert rc == 0, stderr[-3000:]
    chosen = {item["metadata"]["name"].lower().replace("_", "-"): item["download_info"]["url"].rsplit("/", 1)[1]
              for item in report["install"]}
    assert {_name(r) for r in DEPENDENCIES} <= set(chosen), sorted(chosen)
    tag = "cp" + TARGETS[target][0].replace(".", "")
    for name, wheel in chosen.items():
        assert wheel.endswith(".whl"), (name, wheel)
        if not wheel.endswith("-none-any.whl"):
            assert "aarch64" in wheel and (tag in wheel or "-abi3-" in wheel or "py3-none" in wheel), (name, wheel)
    assert "libigl" in chosen and "embreex" not in chosen  # slicing/rays.py casts with libigl's Embree


def test_the_check_can_fail_embreex_has_no_aarch64_wheel(resolved):
    rc, _, stderr = resolved["embreex"]
    assert rc != 0 and "No matching distribution found for embreex" in stderr
