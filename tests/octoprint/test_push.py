"""OctoPrint's push socket, watched with the OctoPrint package's own client
(``octoprint_client.Client.create_socket``: SockJS over a websocket, passive login, ``auth``),
and the raw websocket."""
from __future__ import annotations

import json
import threading

import pytest

from tests.octoprint.conftest import KEY, gcode_bytes, upload, wait_for


class Watcher:
    """Collects what the socket says, by message type."""

    def __init__(self):
        self.messages: list[tuple[str, dict]] = []
        self.lock = threading.Lock()

    def on_message(self, ws, kind, payload):
        with self.lock:
            self.messages.append((kind, payload))

    def of(self, kind):
        with self.lock:
            return [p for k, p in self.messages if k == kind]


def test_octoprint_client_socket_watches_a_print(make_daemon):
    octoprint_client = pytest.importorskip("octoprint_client")
    # The socket says "current" at most twice a second, so the print must outlast that: on a
    # simulator at 20 its 400 moves take 2.8 s however fast the link. At 200 they took 0.54 s
    # (load 7.9; less on a quiet machine or a faster link), and 100 moves were over before any
    # "current" said printing, 3 times of 3
    d, auth = make_daemon(**{"auth.api_keys": [KEY], "simulator.speed": 20.0}), {"X-Api-Key": KEY}
    wait_for(lambda: d.get("/api/c5xd/printer", headers=auth).json()["connection"] == "connected",
             "the printer to connect")
    watcher = Watcher()
    client = octoprint_client.Client(d.url, KEY)
    socket = client.create_socket(on_message=watcher.on_message)
    try:
        wait_for(lambda: watcher.of("connected"), "connected")
        wait_for(lambda: watcher.of("history"), "history, after auth")  # the client's auth worked
        first = wait_for(lambda: watcher.of("current"), "current")[0]
        assert first["state"]["flags"]["operational"] and first["state"]["text"] == "Operational"
        assert {"tool0", "bed"} <= set(first["temps"][0])
        body = upload(d, "watched.gcode", data=gcode_bytes(400), print="true", headers=auth).json()
        wait_for(lambda: any(e["type"] == "PrintDone" for e in watcher.of("event")), "PrintDone", 60)
        types = [e["type"] for e in watcher.of("event")]
        assert types.index("PrintStarted") < types.index("PrintDone")
        done = [e for e in watcher.of("event") if e["type"] == "PrintDone"][0]["payload"]
        assert done["name"] == "watched.gcode" and done["path"] == "watched.gcode"
        printing = [c for c in watcher.of("current") if c["state"]["flags"]["printing"]]
        assert printing and printing[0]["job"]["file"]["name"] == "watched.gcode"
        assert d.get(f"/api/jobs/{body['job']['id']}", headers=auth).json()["state"] == "done"
    finally:
        socket.disconnect()


def test_push_socket_says_nothing_before_auth_without_a_key(keyed):
    websocket = pytest.importorskip("websocket")
    url = keyed.url.replace("http://", "ws://")
    ws = websocket.create_connection(url + "/sockjs/websocket", timeout=10)
    try:
        assert "connected" in json.loads(ws.recv())
        ws.settimeout(1.5)
        with pytest.raises(websocket.WebSocketTimeoutException):
            ws.recv()  # no history, no current: not authenticated
        ws.send(json.dumps({"auth": "c5xd:made-up-session"}))
        with pytest.raises(websocket.WebSocketTimeoutException):
            ws.recv()
        login = keyed.post("/api/login", json={"passive": True}, headers={"X-Api-Key": KEY}).json()
        ws.send(json.dumps({"auth": f"{login['name']}:{login['session']}"}))
        ws.settimeout(10)
        assert "history" in json.loads(ws.recv())
        assert "current" in json.loads(ws.recv())
    finally:
        ws.close()
