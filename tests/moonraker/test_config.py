"""The Moonraker printer in the config: printer.moonraker (url, api_key) and --moonraker (its
errors, naming the option, are among tests/daemon/test_config_auth_openapi.py's)."""
from __future__ import annotations

import subprocess
import sys

from c5xd.config import load_config
from tests.klipper.klippy import REPO


def test_a_moonraker_printer_is_not_the_simulator(tmp_path):
    path = tmp_path / "c5xd.yaml"
    path.write_text("printer:\n  moonraker:\n    url: http://printer.local:7125/\n"
                    "    api_key: 1f2e3d4c5b6a\n")
    config = load_config(path)
    assert config.moonraker.url == "http://printer.local:7125"
    assert config.moonraker.api_key == "1f2e3d4c5b6a" and not config.simulate
    flag = load_config(None, {"printer.moonraker.url": "http://127.0.0.1:7125"})
    assert flag.moonraker.url == "http://127.0.0.1:7125" and not flag.simulate


def test_a_bad_moonraker_flag_is_one_line_naming_it():
    proc = subprocess.run([sys.executable, "-m", "c5xd.main", "--moonraker", "printer:7125"],
                          capture_output=True, text=True, cwd=REPO, timeout=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1 and "printer.moonraker.url" in proc.stderr
