"""Heater limits from the machine YAML, the same on every door: the dashboard's heaters, the
OctoPrint tool and bed commands, the console (c5xd's and OctoPrint's), and uploaded files. The
report: 350/150 °C on one door, 500/200 on the OctoPrint ones, none on the console
(``M104 S990`` heated the simulator to 990) and none in a file."""
from __future__ import annotations

import yaml

from .conftest import REPO, gcode_bytes


def test_defaults_hold_on_every_door(daemon):
    daemon.wait_connected()
    for path, body, said in (
            ("/api/printer/command", {"commands": ["M104 S990", "M140 S990"]}, "350"),
            ("/api/printer/command", {"command": "M140 S151"}, "150"),
            ("/api/printer/gcode", {"command": "M109 T1 S351"}, "350"),
            ("/api/printer/gcode", {"command": "M190 R200"}, "150"),
            ("/api/printer/tool", {"command": "target", "targets": {"tool0": 400}}, "350"),
            ("/api/printer/bed", {"command": "target", "target": 180}, "150")):
        resp = daemon.post(path, json=body)
        assert resp.status_code == 400, (path, body, resp.status_code, resp.text)
        assert f"limit of {said}" in resp.text, resp.text
    heaters = daemon.get("/api/c5xd/printer").json()["heaters"]
    assert all(h["target"] in (0, None) for h in heaters.values()), heaters  # nothing was sent
    assert daemon.post("/api/printer/command", json={"command": "M104 S200"}).status_code == 204


def test_the_machine_yaml_sets_the_limits(make_daemon, tmp_path):
    config = yaml.safe_load((REPO / "config" / "e3d-toolchanger.yaml").read_text())
    config["tools"][0]["max_temperature"] = 260
    config["platter"]["max_temperature"] = 100
    machine = tmp_path / "limited.yaml"
    machine.write_text(yaml.safe_dump(config))
    d = make_daemon(machine=str(machine))
    d.wait_connected()
    tool = config["tools"][0]
    name, number = tool["name"], tool["number"]
    assert d.post(f"/api/printer/heaters/{name}", json={"target": 270}).status_code == 400
    resp = d.post("/api/printer/gcode", json={"command": f"M104 T{number} S270"})
    assert resp.status_code == 400 and "limit of 260" in resp.text, resp.text
    resp = d.post("/api/printer/bed", json={"command": "target", "target": 110})
    assert resp.status_code == 400 and "limit of 100" in resp.text, resp.text
    assert d.post(f"/api/printer/heaters/{name}", json={"target": 250}).status_code == 200
    # the API's own description says the machine's limits, not a fixed 350
    op = d.get("/openapi.json").json()["paths"]["/api/printer/heaters/{name}"]["post"]
    target = op["requestBody"]["content"]["application/json"]["schema"]["properties"]["target"]
    limits = {h.name: h.limit for h in d.server.machine.heaters}
    assert limits[name] == 260 and 100 in limits.values()
    assert target["maximum"] == max(limits.values()) and f"{name} 260" in target["description"]


def test_an_uploaded_file_over_a_limit_is_refused_naming_the_line(daemon):
    text = gcode_bytes().replace(b"G28\n", b"G28\nM104 S999\n")
    for resp in (daemon.post("/api/jobs", files={"gcode": ("hot.gcode", text)}),
                 daemon.post("/api/files/local", files={"file": ("hot.gcode", text)})):
        assert resp.status_code == 400, resp.text
        assert "line 6" in resp.text and "limit of 350" in resp.text, resp.text
    fine = gcode_bytes().replace(b"G28\n", b"G28\nM104 S215\nM140 S60\n")
    assert daemon.post("/api/jobs", files={"gcode": ("warm.gcode", fine)}).status_code == 201
