"""The Moonraker printer in the config: printer.moonraker (url, api_key) and --moonraker, each
error naming the option, as every config error does."""
from __future__ import annotations

import subprocess
import sys

import pytest

from c5xd.config import ConfigError, load_config
from tests.klipper.klippy import REPO


@pytest.mark.parametrize("yaml_text, words", [
    ("printer:\n  moonraker: {url: 'ftp://printer:7125'}\n", ["printer.moonraker.url", "http://host"]),
    ("printer:\n  moonraker: {url: 'http://printer:99999'}\n", ["printer.moonraker.url"]),
    ("printer:\n  moonraker: {url: 'http://printer/api'}\n", ["printer.moonraker.url"]),
    ("printer:\n  moonraker: {api_key: abcdef}\n", ["printer.moonraker.url", "required"]),
    ("printer:\n  moonraker: {url: 'http://p', api_key: 'two words'}\n",
     ["printer.moonraker.api_key", "one word"]),
    ("printer:\n  moonraker: {url: 'http://p', apikey: x}\n",
     ["printer.moonraker.apikey", "unknown option"]),
    ("printer:\n  port: /dev/ttyACM0\n  moonraker: {url: 'http://p'}\n",
     ["printer.port", "printer.moonraker", "not both"]),
    ("simulator:\n  enabled: true\nprinter:\n  moonraker: {url: 'http://p'}\n",
     ["simulator.enabled", "printer.moonraker"]),
])
def test_moonraker_config_errors_name_the_option(tmp_path, yaml_text, words):
    path = tmp_path / "c5xd.yaml"
    path.write_text(yaml_text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert str(path) in message and "\n" not in message
    for word in words:
        assert word in message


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
