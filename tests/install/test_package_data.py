"""The wheel carries every file of config/ as c5xd.bundled (setup.py maps the folder, pyproject's
package-data says which files), config/klipper/printer.cfg included: a Klipper user of an
installed c5xd finds the printer.cfg docs/machines.md tells them to start from. Builds the wheel
with pip (its isolated build fetches setuptools from PyPI)."""
from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_the_wheel_holds_every_config_file_as_c5xd_bundled(tmp_path):
    # built from a copy of the tracked files: setuptools leaves build/ and *.egg-info in the
    # tree it builds
    tracked = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True,
                             check=True).stdout.splitlines()
    source = tmp_path / "source"
    for name in tracked:
        if (REPO / name).is_file():
            (source / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, source / name)
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "-q",
                           "-w", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "is absent from the `packages` configuration" not in proc.stderr
    wheel = next(tmp_path.glob("c5xd-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    tracked = [name for name in tracked if name.startswith("config/")]
    assert "config/klipper/printer.cfg" in tracked
    missing = [p for p in tracked if "c5xd/bundled/" + p.removeprefix("config/") not in names]
    assert missing == []
