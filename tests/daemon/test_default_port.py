"""The default port is clear of the services c5xd shares a printer host with: Moonraker (7125,
and 7126... for KIAUH's further instances) and OctoPrint (5000, 5001... likewise), and the
daemon, its client, the example config and the README agree on it."""
from __future__ import annotations

import re
import subprocess
import sys
import urllib.parse

import yaml

from c5xd import DEFAULT_PORT
from c5xd.config import load_config
from clients.http import DEFAULT_URL

from .conftest import REPO


def test_default_port_clashes_with_neither_moonraker_nor_octoprint():
    assert DEFAULT_PORT not in range(7125, 7136) and DEFAULT_PORT not in range(5000, 5011)
    assert load_config(None).server.port == DEFAULT_PORT
    assert urllib.parse.urlsplit(DEFAULT_URL).port == DEFAULT_PORT
    example = yaml.safe_load((REPO / "config" / "c5xd.yaml").read_text())
    assert example["server"]["port"] == DEFAULT_PORT
    proc = subprocess.run([sys.executable, "-m", "c5xd.main", "--help"], capture_output=True, text=True)
    assert f"default {DEFAULT_PORT};" in proc.stdout


def _ports(doc) -> set[int]:
    """The ports the doc addresses c5xd at: a Moonraker's URL (``--moonraker URL``,
    ``printer.moonraker.url``) is another service's address, not c5xd's."""
    text = re.sub(r"(?:--moonraker\s+|url:\s*)https?://\S+", "", doc.read_text())
    return {int(p) for p in re.findall(r"(?:127\.0\.0\.1|HOST|printer\.local|port): ?(\d{4})\b", text)}


def test_readme_and_docs_name_the_default_port_only():
    assert _ports(REPO / "README.md") == {DEFAULT_PORT}
    for doc in sorted((REPO / "docs").glob("*.md")):   # the reference moved out of the README
        assert _ports(doc) <= {DEFAULT_PORT}, f"{doc.name} names the ports {_ports(doc)}"
