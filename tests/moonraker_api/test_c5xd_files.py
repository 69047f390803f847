"""What only c5xd's files have to show: an upload through Moonraker's door is a job exactly as
an OctoPrint upload is (the same job, the same refusals and statuses, the same naming), prints
with ``print=true``; a printing file cannot be deleted, moved or replaced; the metadata carries
the planner's estimate (which the simulated print then takes) and filament; files coming and
going through any door are told as ``notify_filelist_changed``; folders are what they are in
our namespace; downloads take a one-shot token where a key is needed."""
from __future__ import annotations

import asyncio
import hashlib
import time

import requests

from tests.daemon.conftest import gcode_bytes
from tests.waiting import holds_for
from .files_helpers import aupload, sliced_gcode, upload
from .rpc_client import RpcClient

KEY = "moon-files-key-1"


def _octo_upload(d, name: str, data: bytes, **fields) -> requests.Response:
    return requests.post(f"{d.url}/api/files/local", files={"file": (name, data)}, data=fields,
                         timeout=60)


def test_an_upload_is_a_stored_job_as_through_octoprints_door(make_daemon):
    d = make_daemon()     # autostart on: a stored upload still never starts by itself
    d.wait_connected()
    body = upload(d.url, "Würfel groß (2).gcode", sliced_gcode(), path="box").json()
    path = body["item"]["path"]
    octo = _octo_upload(d, "Würfel groß (2).gcode", sliced_gcode(), path="octo").json()
    assert path == "box/" + octo["files"]["local"]["path"].removeprefix("octo/")   # one naming
    jobs = {j["sources"]["octoprint"]["path"]: j for j in d.get("/api/jobs").json()["jobs"]}
    job = jobs[path]
    assert job["kind"] == "gcode" and job["state"] == "ready" and job["stored"] is True
    assert job["queue_position"] is None
    # OctoPrint's door sees the same file under the same path
    assert d.get(f"/api/files/local/{path}").json()["c5xd"]["job"] == job["id"]
    holds_for(lambda: d.get(f"/api/jobs/{job['id']}").json()["state"] == "ready",
              "the stored upload waits, unstarted", 1.0)


def test_the_same_refusals_as_octoprints_upload(make_daemon):
    d = make_daemon(**{"limits.max_upload_mb": 1})
    cases = [("part.stl", b"solid x\nendsolid x\n", 415),            # not G-code
             ("bad.gcode", b"G28\nhello printer\n", 400),               # not G-code lines
             ("big.gcode", b"G1 X1\n" * 400_000, 413)]               # limits.max_upload_mb
    for name, data, status in cases:
        ours = upload(d.url, name, data)
        theirs = _octo_upload(d, name, data)
        assert ours.status_code == theirs.status_code == status, (name, ours.text, theirs.text)
        error = ours.json()["error"]       # Moonraker's shape, the same words
        assert error["code"] == status and error["message"].split(":")[0] in theirs.json()["error"]
    data = sliced_gcode()
    wrong = upload(d.url, "sum.gcode", data, checksum="0" * 64)
    assert wrong.status_code == 422      # and it says what differs (Moonraker: only the status)
    assert wrong.json()["error"]["message"] == (
        f"File checksum mismatch: expected {'0' * 64}, calculated "
        f"{hashlib.sha256(data).hexdigest()}")
    assert d.get("/api/jobs").json()["jobs"] == []      # nothing kept


def test_a_full_disk_is_the_same_507(make_daemon):
    full = make_daemon(**{"limits.disk_reserve_mb": 10**9})
    ours, theirs = upload(full.url, "a.gcode", sliced_gcode()), _octo_upload(full, "a.gcode",
                                                                             sliced_gcode())
    assert ours.status_code == theirs.status_code == 507
    assert "limits.disk_reserve_mb" in ours.json()["error"]["message"]


def test_print_true_prints_now_or_next(make_daemon):
    d = make_daemon(**{"simulator.speed": 20.0, "queue.autostart": False})
    d.wait_connected()
    first = upload(d.url, "first.gcode", gcode_bytes(400), print="true").json()
    assert first["print_started"] is True and first["print_queued"] is False
    second = upload(d.url, "second.gcode", gcode_bytes(20), print="true").json()
    assert second["print_started"] is False and second["print_queued"] is True
    jobs = {j["sources"]["octoprint"]["path"]: j for j in d.get("/api/jobs").json()["jobs"]}
    assert jobs["first.gcode"]["state"] == "printing"
    d.wait_state(jobs["first.gcode"]["id"], "done", 120)
    d.wait_state(jobs["second.gcode"]["id"], "done", 120)       # next, as it said


def test_a_printing_file_is_not_deleted_moved_or_replaced(make_daemon):
    d = make_daemon(**{"simulator.speed": 5.0})
    d.wait_connected()
    asyncio.run(_printing_file(d))


async def _printing_file(d) -> None:
    client = await RpcClient.connect(d.url)
    try:
        resp = await aupload(d.url, "busy.gcode", gcode_bytes(2000), print="true")
        assert resp.json()["print_started"] is True
        for method, params in (("server.files.delete_file", {"path": "gcodes/busy.gcode"}),
                               ("server.files.move", {"source": "gcodes/busy.gcode",
                                                      "dest": "gcodes/moved.gcode"})):
            refused = await client.request(method, params)
            assert refused["error"] == {"code": 403, "message": "File currently in use"}, method
        http = await asyncio.to_thread(requests.delete,
                                       f"{d.url}/server/files/gcodes/busy.gcode", timeout=30)
        assert http.status_code == 403
        assert http.json()["error"]["message"] == "File currently in use"
        again = await aupload(d.url, "busy.gcode", gcode_bytes(20))
        assert again.status_code == 409 and "being printed" in again.json()["error"]["message"]
        assert "busy.gcode" in {f["path"] for f in await client.call("server.files.list")}
        await client.call("printer.print.cancel")
    finally:
        await client.close()


def test_metadata_has_the_planners_estimate_and_filament(make_daemon):
    d = make_daemon(**{"simulator.speed": 20.0, "queue.autostart": False})
    d.wait_connected()
    asyncio.run(_planned(d))


async def _planned(d) -> None:
    client = await RpcClient.connect(d.url)
    try:
        # the slicer's comments claim 9 hours and 5 m of filament; the moves say otherwise
        data = sliced_gcode(moves=300, claimed_time="9h 0m 0s", claimed_mm=5000.0, extrude=True)
        since = time.monotonic()
        resp = await aupload(d.url, "claims.gcode", data)
        assert resp.status_code == 201
        await client.wait_notification(
            "notify_filelist_changed",
            lambda p: p[0]["action"] == "modify_file" and p[0]["item"]["path"] == "claims.gcode",
            timeout=60, since=since)
        meta = await client.call("server.files.metadata", {"filename": "claims.gcode"})
        assert 0 < meta["estimated_time"] < 600, meta      # not the slicer's 9 h
        assert abs(meta["filament_total"] - 300 * 0.05) < 0.01    # what the moves feed
        await client.call("printer.objects.subscribe", {"objects": {"print_stats": None}})
        since = time.monotonic()
        assert await client.call("printer.print.start", {"filename": "claims.gcode"}) == "ok"
        done = await client.wait_notification(
            "notify_status_update",
            lambda p: p[0].get("print_stats", {}).get("state") == "complete", 180, since)
        took = (await client.call("printer.objects.query", {"objects": {"print_stats": None}})
                )["status"]["print_stats"]["print_duration"]
        assert done and abs(took - meta["estimated_time"]) <= max(2.0, 0.35 * took), \
            (took, meta["estimated_time"])
        print(f"planner's estimate {meta['estimated_time']} s, the simulated print {took:.1f} s")
    finally:
        await client.close()


def test_every_door_is_told_as_a_filelist_change(make_daemon):
    d = make_daemon(**{"queue.autostart": False})
    asyncio.run(_every_door(d))


async def _every_door(d) -> None:
    client = await RpcClient.connect(d.url)
    try:
        def told(action, test):
            return client.wait_notification(
                "notify_filelist_changed",
                lambda p: p[0]["action"] == action and test(p[0]["item"]["path"]), 15, since)
        since = time.monotonic()
        octo = await asyncio.to_thread(_octo_upload, d, "from-octo.gcode", gcode_bytes())
        assert octo.status_code == 201
        await told("create_file", lambda p: p == "from-octo.gcode")
        since = time.monotonic()
        moved = await asyncio.to_thread(d.post, "/api/files/local/from-octo.gcode",
                                        json={"command": "move", "destination": "o/moved.gcode"})
        assert moved.status_code == 201, moved.text
        note = await told("move_file", lambda p: p == "o/moved.gcode")
        assert note[0]["source_item"] == {"path": "from-octo.gcode", "root": "gcodes"}
        assert note[0]["item"]["size"] == len(gcode_bytes())
        since = time.monotonic()
        job = (await asyncio.to_thread(d.post, "/api/jobs",
                                       files={"gcode": ("own.gcode", gcode_bytes())})).json()
        created = await told("create_file", lambda p: p.startswith("c5xd/own-"))
        assert created[0]["item"]["size"] == len(gcode_bytes())
        since = time.monotonic()
        assert (await asyncio.to_thread(d.request, "DELETE", f"/api/jobs/{job['id']}")
                ).status_code == 200
        await told("delete_file", lambda p: p.startswith("c5xd/own-"))
    finally:
        await client.close()


def test_folders_in_our_namespace(make_daemon):
    d = make_daemon(**{"queue.autostart": False})
    asyncio.run(_folders(d))


async def _folders(d) -> None:
    client = await RpcClient.connect(d.url)
    try:
        await aupload(d.url, "a.gcode", gcode_bytes(), path="new")   # a folder by its file
        top = await client.call("server.files.get_directory", {"path": "gcodes"})
        assert "new" in [f["dirname"] for f in top["dirs"]]
        (await asyncio.to_thread(d.post, "/api/jobs",
                                 files={"gcode": ("own.gcode", gcode_bytes())})).raise_for_status()
        inside = await client.request("server.files.post_directory", {"path": "gcodes/c5xd/x"})
        assert inside["error"]["code"] == 409 and "c5xd's own jobs" in inside["error"]["message"]
        own = await client.request("server.files.delete_directory",
                                   {"path": "gcodes/c5xd", "force": True})
        assert own["error"]["code"] == 409 and "one by one" in own["error"]["message"]
        # a whole folder moves, its files with it
        moved = await client.call("server.files.move", {"source": "gcodes/new",
                                                        "dest": "gcodes/old"})
        assert moved["action"] == "move_dir"
        paths = {f["path"] for f in await client.call("server.files.list")}
        assert "old/a.gcode" in paths and "new/a.gcode" not in paths
        odd = await client.request("server.files.move", {"source": "gcodes/old/a.gcode",
                                                         "dest": "gcodes/a.txt"})
        assert odd["error"]["code"] == 400 and "G-code" in odd["error"]["message"]
        escape = await client.request("server.files.move", {"source": "gcodes/old/a.gcode",
                                                            "dest": "gcodes/../../etc/a.gcode"})
        assert escape["error"]["code"] == 400
    finally:
        await client.close()


def test_an_empty_folder_survives_a_restart(make_daemon):
    d = make_daemon(**{"queue.autostart": False})
    asyncio.run(_call(d.url, "server.files.post_directory", {"path": "gcodes/kept"}))
    d.stop()
    again = make_daemon(**{"queue.autostart": False})      # the same state folder
    top = asyncio.run(_call(again.url, "server.files.get_directory", {"path": "gcodes"}))
    assert "kept" in [f["dirname"] for f in top["dirs"]]


async def _call(url: str, method: str, params: dict):
    client = await RpcClient.connect(url)
    try:
        return await client.call(method, params)
    finally:
        await client.close()


def test_a_download_takes_a_oneshot_token_once(make_daemon):
    d = make_daemon(**{"auth.api_keys": [KEY], "auth.trusted_networks": []})
    keyed = {"X-Api-Key": KEY}
    resp = requests.post(f"{d.url}/server/files/upload", headers=keyed,
                         files={"file": ("t.gcode", gcode_bytes())}, timeout=30)
    assert resp.status_code == 201, resp.text
    url = f"{d.url}/server/files/gcodes/t.gcode"
    assert requests.get(url, timeout=30).status_code == 401
    token = requests.get(f"{d.url}/access/oneshot_token", headers=keyed,
                         timeout=30).json()["result"]
    assert isinstance(token, str) and len(token) >= 32
    got = requests.get(url, params={"token": token}, timeout=30)
    assert got.status_code == 200 and got.content == gcode_bytes()
    assert requests.get(url, params={"token": token}, timeout=30).status_code == 401   # once
    late = requests.get(f"{d.url}/access/oneshot_token", headers=keyed, timeout=30).json()["result"]
    time.sleep(5.5)
    assert requests.get(url, params={"token": late}, timeout=30).status_code == 401
    assert requests.get(url, params={"token": "made-up"}, timeout=30).status_code == 401
    # over the websocket too (its upgrade request carried the key)
    asyncio.run(_token_over_socket(d, url))


async def _token_over_socket(d, url: str) -> None:
    import aiohttp
    async with aiohttp.ClientSession() as session:
        async with session.ws_connect(d.url.replace("http", "ws") + "/websocket",
                                      headers={"X-Api-Key": KEY}) as ws:
            await ws.send_json({"jsonrpc": "2.0", "method": "access.oneshot_token", "id": 1})
            while (answer := await ws.receive_json(timeout=30)).get("id") != 1:
                pass    # the keepalive's notifications
            token = answer["result"]
    got = await asyncio.to_thread(requests.get, url, params={"token": token}, timeout=30)
    assert got.status_code == 200


BAD_CALLS = [
    ("server.files.delete_file", {}), ("server.files.delete_file", {"path": 7}),
    ("server.files.delete_file", {"path": "gcodes"}),
    ("server.files.delete_file", {"path": "gcodes/a\u0000b.gcode"}),
    ("server.files.move", {"source": "gcodes/x.gcode"}),
    ("server.files.move", {"source": ["gcodes/x.gcode"], "dest": "gcodes/y.gcode"}),
    ("server.files.move", {"source": "gcodes", "dest": "gcodes/y"}),
    ("server.files.move", {"source": "gcodes/nothing.gcode", "dest": "gcodes/y.gcode"}),
    ("server.files.copy", {"source": "gcodes/../x.gcode", "dest": "gcodes/y.gcode"}),
    ("server.files.copy", {"source": "config/printer.cfg", "dest": "gcodes/y.gcode"}),
    ("server.files.delete_directory", {"path": None}),
    ("server.files.delete_directory", {"path": "gcodes/none", "force": "yes"}),
    ("server.files.post_directory", {"path": 3}),
    ("server.files.metadata", {"filename": {"a": 1}}),
    ("server.files.thumbnails", {"filename": ""}),
    ("server.history.list", {"limit": "many"}), ("server.history.list", {"start": -1}),
    ("server.history.list", {"before": "NaN"}), ("server.history.list", {"order": 5}),
    ("server.history.get_job", {}), ("server.history.get_job", {"uid": 12}),
    ("server.history.get_job", {"uid": "../../x"}),
    ("server.history.delete_job", {"uid": "nope"}), ("server.history.delete_job", {}),
    ("server.files.metascan", {}), ("server.files.metascan", {"filename": 4}),
    ("server.files.zip", {}), ("server.files.zip", {"items": "gcodes/x.gcode"}),
    ("server.files.zip", {"items": [None]}), ("server.files.zip", {"items": [{"a": 1}]}),
    ("server.files.zip", {"items": ["logs"], "dest": "logs/x.zip"}),
    ("server.files.zip", {"items": ["logs"], "dest": 5}),
    ("server.files.zip", {"items": ["nowhere/x"]}),
    ("server.files.get_directory", {"path": "config/\u0001"}),
    ("server.files.get_directory", {"path": "logs/none"}),
    ("server.files.get_directory", {"path": "gcodes", "extended": "maybe"}),
    ("server.files.list", {"root": "nowhere"}),
    ("server.files.post_directory", {"path": "logs/x"}),
    ("server.files.post_directory", {"path": "config"}),
    ("server.files.delete_directory", {"path": "config"}),
    ("server.files.delete_directory", {"path": "config/none"}),
    ("server.files.move", {"source": "config/none.cfg", "dest": "config/a.cfg"}),
    ("server.files.copy", {"source": "config", "dest": "config/x"}),
    ("server.files.delete_file", {"path": "logs/x.log"}),
    ("server.files.delete_file", {"path": "config/.git/x"}),
]


def test_bad_input_is_moonrakers_error_never_a_500(make_daemon):
    d = make_daemon()
    asyncio.run(_bad_input(d))


async def _bad_input(d) -> None:
    client = await RpcClient.connect(d.url)
    try:
        for method, params in BAD_CALLS:
            answer = await client.request(method, params)
            assert "error" in answer, (method, params, answer)
            assert answer["error"]["code"] in (-32602, -32601, 400, 403, 409), \
                (method, params, answer)
            assert answer["error"]["message"], (method, params)
    finally:
        await client.close()
    # and over HTTP: Moonraker's shape, a 4xx
    for method, path in (("GET", "/server/files/gcodes/..%2F..%2Fetc%2Fpasswd"),
                         ("GET", "/server/files/config/printer.cfg"),
                         ("DELETE", "/server/files/gcodes/none.gcode"),
                         ("GET", "/server/history/list?limit=x"),
                         ("POST", "/server/files/move?source=gcodes/a.gcode"),
                         ("GET", "/server/files/gcodes/.thumbs/x-9x9.png")):
        resp = requests.request(method, d.url + path, timeout=30)
        assert 400 <= resp.status_code < 500, (method, path, resp.status_code, resp.text)
        assert resp.json()["error"]["code"] == resp.status_code


def test_a_binary_gcodes_preview_image_is_kept(make_daemon):
    """PrusaSlicer's binary G-code (written here by gcode-lib, not by our decoder's code) keeps
    its picture once decoded: Mainsail shows it as for a text file."""
    import struct
    from gcode_lib import Thumbnail, write_bgcode
    from .files_helpers import SIZE, png
    d = make_daemon()
    picture = png()
    text = gcode_bytes(30).decode()
    data = write_bgcode(text, [Thumbnail(struct.pack("<HHH", 0, *SIZE), picture, b"")])
    resp = upload(d.url, "prusa.bgcode", data)
    assert resp.status_code == 201, resp.text
    path = resp.json()["item"]["path"]
    meta = requests.get(f"{d.url}/server/files/metadata", params={"filename": path},
                        timeout=30).json()["result"]
    thumb = next(t for t in meta["thumbnails"] if (t["width"], t["height"]) == SIZE)
    shown = requests.get(f"{d.url}/server/files/gcodes/{thumb['relative_path']}", timeout=30)
    assert shown.status_code == 200 and shown.content == picture
    # the G-code itself is the file's, the picture only in comments before it
    stored = requests.get(f"{d.url}/server/files/gcodes/{path}", timeout=30).text
    commands = [ln for ln in stored.splitlines() if ln.strip() and not ln.startswith(";")]
    assert commands == [ln for ln in text.splitlines() if ln.strip() and not ln.startswith(";")]


def test_the_machine_config_is_read_in_the_config_root_never_written(make_daemon):
    d = make_daemon(**{"queue.autostart": False})
    asyncio.run(_machine_config(d))


async def _machine_config(d) -> None:
    from pathlib import Path
    machine = Path(d.server.config.machine_path())
    client = await RpcClient.connect(d.url)
    try:
        # what Fluidd's config list shows: the machine config the daemon runs on, read-only
        top = await client.call("server.files.get_directory", {"path": "config"})
        shown = {f["filename"]: f for f in top["files"]}
        assert shown[machine.name]["permissions"] == "r"
        assert shown[machine.name]["size"] == machine.stat().st_size
        listed = {f["path"]: f["permissions"] for f in
                  await client.call("server.files.list", {"root": "config"})}
        assert listed[machine.name] == "r"
        got = await asyncio.to_thread(requests.get,
                                      f"{d.url}/server/files/config/{machine.name}", timeout=30)
        assert got.status_code == 200 and got.content == machine.read_bytes()
        over = await asyncio.to_thread(
            requests.post, f"{d.url}/server/files/upload",
            files={"file": (machine.name, b"kinematics: none\n")}, data={"root": "config"},
            timeout=60)
        assert over.status_code == 403, over.text
        assert "machine config" in over.json()["error"]["message"]
        # a copy of it is the user's own file, written where they may change it
        copy = await client.call("server.files.copy", {"source": f"config/{machine.name}",
                                                       "dest": "config/mine.yaml"})
        assert copy["item"]["path"] == "mine.yaml" and copy["item"]["permissions"] == "rw"
        for method, params in (
                ("server.files.delete_file", {"path": f"config/{machine.name}"}),
                ("server.files.move", {"source": f"config/{machine.name}",
                                       "dest": "config/other.yaml"}),
                ("server.files.copy", {"source": "config/mine.yaml",
                                       "dest": f"config/{machine.name}"}),
        ):
            refused = await client.request(method, params)
            assert refused["error"]["code"] == 403, (method, refused)
            assert machine.name in refused["error"]["message"]
        assert machine.read_bytes() == got.content          # untouched
        # what Fluidd's editor saves there is checked first: YAML, and a machine config c5xd
        # would load (the option named), else refused with nothing written
        def put(name: str, data: bytes) -> requests.Response:
            return requests.post(f"{d.url}/server/files/upload", data={"root": "config"},
                                 files={"file": (name, data)}, timeout=60)
        broken = await asyncio.to_thread(put, "broken.yaml", b"a: [1, 2\nb: 3\n")
        assert broken.status_code == 400 and "not valid YAML at line" in \
            broken.json()["error"]["message"], broken.text
        text = machine.read_text()
        assert "\nflavour: rrf" in text
        wrong = await asyncio.to_thread(put, "mine.yaml",
                                        text.replace("\nflavour: rrf", "\nflavour: nonsense").encode())
        assert wrong.status_code == 400, wrong.text
        said = wrong.json()["error"]["message"]
        assert "config/mine.yaml: not a machine config" in said and "flavour" in said, said
        assert (d.server.storage.root / "config" / "mine.yaml").read_text() == text  # kept
        names = [f["filename"] for f in (await client.call(
            "server.files.get_directory", {"path": "config"}))["files"]]
        assert "broken.yaml" not in names and not [n for n in names if "checking" in n]
        good = await asyncio.to_thread(put, "mine.yaml",
                                       text.replace("TAMS)", "TAMS, mine)").encode())
        assert good.status_code == 201, good.text
        # a link out of the root (put there by hand) is neither listed nor read
        import os
        os.symlink("/etc/passwd", d.server.storage.root / "config" / "out.cfg")
        names = [f["filename"] for f in (await client.call(
            "server.files.get_directory", {"path": "config"}))["files"]]
        assert "out.cfg" not in names and "mine.yaml" in names
        out = await asyncio.to_thread(requests.get, f"{d.url}/server/files/config/out.cfg",
                                      timeout=30)
        assert out.status_code == 400 and b"root:" not in out.content
        # a folder copied onto one that is there: Moonraker's 400, never a 500
        await client.call("server.files.post_directory", {"path": "config/a"})
        await client.call("server.files.post_directory", {"path": "config/b"})
        await client.call("server.files.post_directory", {"path": "config/b/a"})
        onto = await client.request("server.files.copy", {"source": "config/a",
                                                          "dest": "config/b"})
        assert onto["error"]["code"] == 400, onto
        # the logs root is read-only; a gcodes file does not move into config
        logs = await asyncio.to_thread(
            requests.post, f"{d.url}/server/files/upload", files={"file": ("x.log", b"x")},
            data={"root": "logs"}, timeout=60)
        assert logs.status_code == 403
        assert "read-only" in logs.json()["error"]["message"]
        await aupload(d.url, "a.gcode", gcode_bytes())
        across = await client.request("server.files.move", {"source": "gcodes/a.gcode",
                                                            "dest": "config/a.gcode"})
        assert across["error"]["code"] == 400 and "within a root" in across["error"]["message"]
    finally:
        await client.close()


def test_the_logs_root_offers_the_daemons_log(make_daemon):
    import logging
    d = make_daemon()
    d.wait_connected()
    logging.getLogger("c5xd.printer").warning("a line for the logs root, %s", "told")
    logs = asyncio.run(_call(d.url, "server.files.get_directory", {"path": "logs"}))
    entry = next(f for f in logs["files"] if f["filename"] == "c5xd.log")
    assert entry["permissions"] == "r" and entry["size"] > 0
    got = requests.get(f"{d.url}/server/files/logs/c5xd.log", timeout=30)
    assert got.status_code == 200 and "c5xd.log" in got.headers["Content-Disposition"]
    assert "c5xd.printer WARNING a line for the logs root, told" in got.text
    gone = requests.delete(f"{d.url}/server/files/logs/c5xd.log", timeout=30)
    assert gone.status_code == 403
