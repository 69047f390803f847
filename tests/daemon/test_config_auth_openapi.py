"""Config errors name the option; auth is keys, trusted networks, or loopback; OpenAPI is whole."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import requests

from c5xd.config import ConfigError, load_config

from .conftest import REPO, gcode_bytes


@pytest.mark.parametrize("yaml_text, words", [
    ("server:\n  port: 70000\n", ["server.port", "65535"]),
    ("printer:\n  baud: fast\n", ["printer.baud", "integer"]),
    ("queue:\n  autostrat: true\n", ["queue.autostrat", "unknown option"]),
    ("auth:\n  trusted_networks: [10.0.0.0/33]\n", ["auth.trusted_networks", "CIDR"]),
    ("server:\n  host: 0.0.0.0\n", ["server.host", "no auth"]),
    ("server: [1, 2\n", ["not valid YAML", "line"]),
    ("- 1\n- 2\n", ["mapping"]),
    # a Klipper printer behind Moonraker (c5xd/printer/moonraker/)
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
def test_config_errors_name_the_option(tmp_path, yaml_text, words):
    path = tmp_path / "c5xd.yaml"
    path.write_text(yaml_text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert str(path) in message and "\n" not in message
    for word in words:
        assert word in message


def test_public_host_allowed_with_auth(tmp_path):
    path = tmp_path / "c5xd.yaml"
    path.write_text("server:\n  host: 0.0.0.0\nauth:\n  api_keys: [abcdefgh12]\n")
    assert load_config(path).server.host == "0.0.0.0"


def test_cli_bad_config_is_one_line(tmp_path):
    path = tmp_path / "c5xd.yaml"
    path.write_text("limits:\n  max_upload_mb: -1\n")
    proc = subprocess.run([sys.executable, "-m", "c5xd.main", "--config", str(path)],
                          capture_output=True, text=True, cwd=REPO, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "limits.max_upload_mb" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_api_keys(make_daemon):
    d = make_daemon(**{"auth.api_keys": ["sekrit-key-1"]})
    assert d.get("/healthz").status_code == 200
    resp = d.get("/api/jobs")
    assert resp.status_code == 401 and "X-Api-Key" in resp.json()["error"]["message"]
    assert d.get("/api/jobs", headers={"X-Api-Key": "wrong-key"}).status_code == 401
    assert d.get("/api/jobs", headers={"X-Api-Key": "sekrit-key-1"}).status_code == 200
    assert d.get("/api/jobs", headers={"Authorization": "Bearer sekrit-key-1"}).status_code == 200
    up = d.post("/api/files/local", files={"file": ("base.gcode", gcode_bytes())},
                headers={"X-Api-Key": "sekrit-key-1"})
    assert up.status_code == 201 and up.json()["done"] is True


def test_trusted_network(make_daemon):
    d = make_daemon(**{"auth.api_keys": ["sekrit-key-1"], "auth.trusted_networks": ["127.0.0.0/8"]})
    assert d.get("/api/jobs").status_code == 200


def test_untrusted_network_needs_a_key(make_daemon):
    d = make_daemon(**{"auth.trusted_networks": ["10.1.0.0/16"]})
    assert d.get("/api/jobs").status_code == 401


def test_openapi_describes_every_route(daemon):
    doc = daemon.get("/openapi.json").json()
    assert doc["openapi"].startswith("3.")
    served = set()
    for route in daemon.server.app.router.routes():
        if route.method == "HEAD":
            continue
        path = route.resource.canonical
        served.add((route.method.lower(), path))
    described = {(m, p) for p, ops in doc["paths"].items() for m in ops}
    assert served == described
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            assert op["summary"] and op["responses"], (method, path)
    submit = doc["paths"]["/api/jobs"]["post"]
    props = submit["requestBody"]["content"]["multipart/form-data"]["schema"]["properties"]
    assert {"mesh", "boundary", "settings", "gcode", "toolpath"} <= set(props)
    assert doc["components"]["schemas"]["Job"]["properties"]["state"]["enum"] == [
        "queued", "slicing", "ready", "printing", "paused", "done", "failed", "cancelled"]
    settings = doc["components"]["schemas"]["Settings"]["properties"]
    assert "width" in settings
    assert settings["layers"]["minimum"] == 1 and settings["layers"]["type"] == "integer"
    assert {"angles", "patterns", "layer_inset", "seam", "tool", "material"} <= set(settings)


def test_octoprint_version(daemon):
    v = daemon.get("/api/version").json()
    assert v["api"] and "OctoPrint" in v["text"]


def test_example_config_documents_every_option(tmp_path):
    import yaml
    from c5xd.config import Config, check_machine
    example = REPO / "config" / "c5xd.yaml"
    config = load_config(example)
    check_machine(config)
    written = yaml.safe_load(example.read_text())
    for name, field in Config.model_fields.items():
        assert name in written, f"config/c5xd.yaml lacks option {name!r}"
        sub = field.annotation
        if hasattr(sub, "model_fields"):
            missing = set(sub.model_fields) - set(written[name])
            assert not missing, f"config/c5xd.yaml lacks {name}.{sorted(missing)}"
    # "every option shown with its default": the example changes nothing but where it looks
    defaults = load_config(None).model_dump()
    assert {**config.model_dump(), "machine": None} == {**defaults, "machine": None}
    assert Path(config.machine).resolve() == (REPO / "config" / "e3d-toolchanger.yaml").resolve()


def test_missing_machine_is_named(tmp_path):
    path = tmp_path / "c5xd.yaml"
    path.write_text("machine: nowhere.yaml\n")
    proc = subprocess.run([sys.executable, "-m", "c5xd.main", "--config", str(path)],
                          capture_output=True, text=True, cwd=REPO, timeout=60)
    assert proc.returncode == 2 and "option 'machine'" in proc.stderr and "nowhere.yaml" in proc.stderr
