"""Moonraker's files, as Mainsail and Fluidd use them: an upload (``/server/files/upload``) into
a folder, its notification, the file listed, downloaded (and its HEAD), its metadata with the
slicer's preview image downloaded from its ``relative_path``; moving, copying and deleting files
and a folder; the errors. Each against c5xd on its simulator and against the real Moonraker:
the same assertions on both keep c5xd honest about what Moonraker says."""
from __future__ import annotations

import asyncio
import hashlib
import time

import requests

from .files_helpers import SIZE, aupload, png, sliced_gcode
from .rpc_client import MAINSAIL, RpcClient


def test_an_upload_is_listed_told_downloaded_and_shows_its_preview(api_url):
    asyncio.run(_upload_and_read(api_url))


async def _upload_and_read(url: str) -> None:
    picture = png()
    data = sliced_gcode(picture=picture)
    client = await RpcClient.connect(url)
    try:
        await client.call("server.connection.identify", MAINSAIL)
        since = time.monotonic()
        resp = await aupload(url, "cube.gcode", data, root="gcodes", path="mfiles",
                             checksum=hashlib.sha256(data).hexdigest())
        assert resp.status_code == 201, resp.text
        body = resp.json()
        assert body["action"] == "create_file"
        assert body["print_started"] is False and body["print_queued"] is False
        item = body["item"]
        assert (item["path"], item["root"], item["size"]) == ("mfiles/cube.gcode", "gcodes",
                                                              len(data))
        assert resp.headers["Location"].endswith("/server/files/gcodes/mfiles/cube.gcode")
        told = await client.wait_notification(
            "notify_filelist_changed",
            lambda p: p[0]["action"] == "create_file" and p[0]["item"]["path"] == item["path"],
            timeout=15, since=since)
        assert told[0]["item"]["root"] == "gcodes" and told[0]["item"]["size"] == len(data)

        files = await client.call("server.files.list", {"root": "gcodes"})
        assert item["path"] in [f["path"] for f in files]
        folder = await client.call("server.files.get_directory", {"path": "gcodes/mfiles"})
        assert [f["filename"] for f in folder["files"]] == ["cube.gcode"]

        download = await asyncio.to_thread(
            requests.get, f"{url}/server/files/gcodes/mfiles/cube.gcode", timeout=30)
        assert download.status_code == 200 and download.content == data
        assert "cube.gcode" in download.headers["Content-Disposition"]
        head = await asyncio.to_thread(
            requests.head, f"{url}/server/files/gcodes/mfiles/cube.gcode", timeout=30)
        assert head.status_code == 200 and int(head.headers["Content-Length"]) == len(data)
        missing = await asyncio.to_thread(
            requests.get, f"{url}/server/files/gcodes/mfiles/none.gcode", timeout=30)
        assert missing.status_code == 404

        meta = await client.call_until(
            "server.files.metadata", {"filename": item["path"]},
            lambda m: "estimated_time" in m and m.get("thumbnails"), "metadata parsed")
        assert meta["size"] == len(data) and isinstance(meta["estimated_time"], (int, float))
        assert isinstance(meta["filament_total"], (int, float))
        thumb = next(t for t in meta["thumbnails"] if (t["width"], t["height"]) == SIZE)
        assert thumb["relative_path"] == ".thumbs/cube-48x48.png"
        # what Mainsail shows: the picture from the file's folder and its relative path
        shown = await asyncio.to_thread(
            requests.get, f"{url}/server/files/gcodes/mfiles/{thumb['relative_path']}",
            timeout=30)
        assert shown.status_code == 200 and shown.content == picture
        # and the miniature both make of it (KlipperScreen's and Mainsail's list icon)
        mini = next(t for t in meta["thumbnails"] if t["relative_path"] == ".thumbs/cube-32x32.png")
        assert (mini["width"], mini["height"]) == (32, 32)
        small = await asyncio.to_thread(
            requests.get, f"{url}/server/files/gcodes/mfiles/.thumbs/cube-32x32.png", timeout=30)
        assert small.status_code == 200 and len(small.content) == mini["size"]
        listed = await client.call("server.files.thumbnails", {"filename": item["path"]})
        assert f"mfiles/{thumb['relative_path']}" in [t["thumbnail_path"] for t in listed]
    finally:
        await client.close()


def test_bad_uploads_are_refused_with_nothing_kept(api_url):
    data = sliced_gcode()
    wrong = requests.post(f"{api_url}/server/files/upload",
                          files={"file": ("sum.gcode", data)},
                          data={"checksum": hashlib.sha256(b"other").hexdigest()}, timeout=30)
    assert wrong.status_code == 422 and wrong.json()["error"]["code"] == 422
    unnamed = requests.post(f"{api_url}/server/files/upload", files={"file": ("", data)},
                            timeout=30)
    assert unnamed.status_code == 400
    files = requests.get(f"{api_url}/server/files/list", timeout=30).json()["result"]
    assert "sum.gcode" not in [f["path"] for f in files]


def test_move_copy_and_delete_files_and_a_folder(api_url):
    asyncio.run(_move_copy_delete(api_url))


async def _move_copy_delete(url: str) -> None:
    client = await RpcClient.connect(url)
    try:
        for name, path in (("a.gcode", ""), ("x.gcode", "box")):
            resp = await aupload(url, name, sliced_gcode(), path=path)
            assert resp.status_code == 201, resp.text

        async def paths() -> set[str]:
            return {f["path"] for f in await client.call("server.files.list")}

        since = time.monotonic()
        moved = await client.call("server.files.move", {"source": "gcodes/a.gcode",
                                                        "dest": "gcodes/box/a2.gcode"})
        assert moved["action"] == "move_file"
        assert moved["item"]["path"] == "box/a2.gcode" and moved["item"]["root"] == "gcodes"
        assert moved["source_item"] == {"path": "a.gcode", "root": "gcodes"}
        await client.wait_notification(
            "notify_filelist_changed",
            lambda p: p[0]["action"] == "move_file" and p[0]["item"]["path"] == "box/a2.gcode"
            and p[0]["source_item"]["path"] == "a.gcode", timeout=15, since=since)
        now = await paths()
        assert "box/a2.gcode" in now and "a.gcode" not in now

        copied = await client.call("server.files.copy", {"source": "gcodes/box/a2.gcode",
                                                         "dest": "gcodes/c.gcode"})
        assert copied["action"] == "create_file" and copied["item"]["path"] == "c.gcode"
        assert {"box/a2.gcode", "c.gcode"} <= await paths()
        same = await asyncio.to_thread(requests.get, f"{url}/server/files/gcodes/c.gcode",
                                       timeout=30)
        assert same.content == sliced_gcode()

        since = time.monotonic()
        deleted = await client.call("server.files.delete_file", {"path": "gcodes/c.gcode"})
        assert deleted["action"] == "delete_file" and deleted["item"]["path"] == "c.gcode"
        await client.wait_notification(
            "notify_filelist_changed",
            lambda p: p[0]["action"] == "delete_file" and p[0]["item"]["path"] == "c.gcode",
            timeout=15, since=since)
        assert "c.gcode" not in await paths()
        again = await client.request("server.files.delete_file", {"path": "gcodes/c.gcode"})
        assert again["error"]["code"] == 400
        other = await client.request("server.files.delete_file", {"path": "nope/c.gcode"})
        assert other["error"]["code"] == 400

        full = await client.request("server.files.delete_directory", {"path": "gcodes/box"})
        assert full["error"]["code"] == 400          # not empty, without force
        assert {"box/a2.gcode", "box/x.gcode"} <= await paths()
        gone = await client.call("server.files.delete_directory",
                                 {"path": "gcodes/box", "force": True})
        assert gone["action"] == "delete_dir" and gone["item"]["path"] == "box"
        assert not {p for p in await paths() if p.startswith("box/")}
        root = await client.request("server.files.delete_directory", {"path": "gcodes"})
        assert root["error"]["code"] == 400
    finally:
        await client.close()


def test_fluidds_extended_listing_carries_each_files_metadata(api_url):
    asyncio.run(_extended(api_url))


async def _extended(url: str) -> None:
    client = await RpcClient.connect(url)
    try:
        data = sliced_gcode(picture=png())
        resp = await aupload(url, "ext.gcode", data, path="jobs")
        assert resp.status_code == 201, resp.text
        # what Fluidd's jobs card asks for: the folder with each file's metadata laid over it
        listing = await client.call_until(
            "server.files.get_directory", {"path": "gcodes/jobs", "extended": True},
            lambda d: d["files"] and "estimated_time" in d["files"][0]
            and d["files"][0].get("thumbnails"), "the metadata in the listing")
        entry = listing["files"][0]
        assert entry["filename"] == "ext.gcode" and entry["size"] == len(data)
        assert isinstance(entry["estimated_time"], (int, float)) and entry["estimated_time"] > 0
        assert isinstance(entry["filament_total"], (int, float))
        assert entry["permissions"] == "rw" and isinstance(entry["modified"], float)
        assert ".thumbs/ext-48x48.png" in [t["relative_path"] for t in entry["thumbnails"]]
        meta = await client.call("server.files.metadata", {"filename": "jobs/ext.gcode"})
        assert entry["estimated_time"] == meta["estimated_time"]
        # over HTTP too (Fluidd's query string), and without it the plain entries
        http = await asyncio.to_thread(
            requests.get, f"{url}/server/files/directory",
            params={"path": "gcodes/jobs", "extended": "true"}, timeout=30)
        assert http.json()["result"]["files"][0]["estimated_time"] == entry["estimated_time"]
        plain = await client.call("server.files.get_directory", {"path": "gcodes/jobs"})
        assert "estimated_time" not in plain["files"][0]
        assert plain["files"][0]["filename"] == "ext.gcode"
    finally:
        await client.close()


def test_metascan_reads_a_file_again(api_url):
    asyncio.run(_metascan(api_url))


async def _metascan(url: str) -> None:
    client = await RpcClient.connect(url)
    try:
        data = sliced_gcode(picture=png())
        resp = await aupload(url, "scan.gcode", data)
        assert resp.status_code == 201, resp.text
        # a scan answers the metadata it made, whether or not it was parsed before
        scanned = await client.call("server.files.metascan", {"filename": "scan.gcode"})
        assert scanned["filename"] == "scan.gcode" and scanned["size"] == len(data)
        assert isinstance(scanned["estimated_time"], (int, float))
        assert ".thumbs/scan-48x48.png" in [t["relative_path"] for t in scanned["thumbnails"]]
        again = await asyncio.to_thread(requests.post, f"{url}/server/files/metascan",
                                        params={"filename": "scan.gcode"}, timeout=60)
        assert again.status_code == 200
        assert again.json()["result"]["estimated_time"] == scanned["estimated_time"]
        shown = await asyncio.to_thread(
            requests.get, f"{url}/server/files/gcodes/.thumbs/scan-48x48.png", timeout=30)
        assert shown.status_code == 200 and shown.content == png()
        missing = await asyncio.to_thread(requests.post, f"{url}/server/files/metascan",
                                          params={"filename": "none.gcode"}, timeout=30)
        assert missing.status_code == 404
        assert "does not exist" in missing.json()["error"]["message"]
    finally:
        await client.close()


def test_an_empty_folder_is_made_listed_kept_and_removed(api_url):
    asyncio.run(_empty_folder(api_url))


async def _empty_folder(url: str) -> None:
    client = await RpcClient.connect(url)
    try:
        await client.call("server.connection.identify", MAINSAIL)
        since = time.monotonic()
        # Mainsail's "New Folder"
        made = await client.call("server.files.post_directory", {"path": "gcodes/empty"})
        assert made["action"] == "create_dir"
        assert (made["item"]["path"], made["item"]["root"]) == ("empty", "gcodes")
        await client.wait_notification(
            "notify_filelist_changed",
            lambda p: p[0]["action"] == "create_dir" and p[0]["item"]["path"] == "empty",
            timeout=15, since=since)
        top = await client.call("server.files.get_directory", {"path": "gcodes"})
        assert "empty" in [d["dirname"] for d in top["dirs"]]
        inside = await client.call("server.files.get_directory", {"path": "gcodes/empty"})
        assert inside["files"] == [] and inside["dirs"] == []
        twice = await client.request("server.files.post_directory", {"path": "gcodes/empty"})
        assert twice["error"]["code"] == 400
        orphan = await client.request("server.files.post_directory",
                                      {"path": "gcodes/none/deeper"})
        assert orphan["error"]["code"] == 400
        nested = await client.call("server.files.post_directory",
                                   {"path": "gcodes/empty/inner"})
        assert nested["item"]["path"] == "empty/inner"
        listed = await client.call("server.files.get_directory", {"path": "gcodes/empty"})
        assert [d["dirname"] for d in listed["dirs"]] == ["inner"]
        full = await client.request("server.files.delete_directory", {"path": "gcodes/empty"})
        assert full["error"]["code"] == 400          # a folder in it, without force
        await client.call("server.files.delete_directory", {"path": "gcodes/empty/inner"})

        # a file uploaded into it and deleted again: the folder stays, as a real one does
        resp = await aupload(url, "one.gcode", sliced_gcode(), path="empty")
        assert resp.status_code == 201, resp.text
        await client.call("server.files.delete_file", {"path": "gcodes/empty/one.gcode"})
        kept = await client.call("server.files.get_directory", {"path": "gcodes"})
        assert "empty" in [d["dirname"] for d in kept["dirs"]]
        moved = await client.call("server.files.move", {"source": "gcodes/empty",
                                                        "dest": "gcodes/renamed"})
        assert moved["action"] == "move_dir"
        names = [d["dirname"] for d in
                 (await client.call("server.files.get_directory", {"path": "gcodes"}))["dirs"]]
        assert "renamed" in names and "empty" not in names

        since = time.monotonic()
        # force: Moonraker leaves the .thumbs folder its scan of one.gcode made in it
        gone = await client.call("server.files.delete_directory", {"path": "gcodes/renamed",
                                                                   "force": True})
        assert gone["action"] == "delete_dir" and gone["item"]["path"] == "renamed"
        await client.wait_notification(
            "notify_filelist_changed",
            lambda p: p[0]["action"] == "delete_dir" and p[0]["item"]["path"] == "renamed",
            timeout=15, since=since)
        after = await client.call("server.files.get_directory", {"path": "gcodes"})
        assert "renamed" not in [d["dirname"] for d in after["dirs"]]
        absent = await client.request("server.files.get_directory", {"path": "gcodes/renamed"})
        assert absent["error"]["code"] == 400
    finally:
        await client.close()


CSS = b":root { --c5xd-theme-test: 1; }\n"


def test_the_config_root_keeps_mainsails_theme(api_url):
    asyncio.run(_config_root(api_url))


async def _config_root(url: str) -> None:
    client = await RpcClient.connect(url)
    try:
        await client.call("server.connection.identify", MAINSAIL)
        roots = {r["name"]: r["permissions"] for r in await client.call("server.files.roots")}
        assert roots["config"] == "rw" and roots["logs"] == "r" and roots["gcodes"] == "rw"
        # a theme as a Mainsail user puts it there: config/.theme/custom.css
        since = time.monotonic()
        resp = await asyncio.to_thread(
            requests.post, f"{url}/server/files/upload",
            files={"file": ("custom.css", CSS)}, data={"root": "config", "path": ".theme"},
            timeout=60)
        assert resp.status_code == 201, resp.text
        item = resp.json()["item"]
        assert (item["path"], item["root"], item["size"]) == (".theme/custom.css", "config",
                                                              len(CSS))
        await client.wait_notification(
            "notify_filelist_changed",
            lambda p: p[0]["item"]["root"] == "config"
            and p[0]["item"]["path"] == ".theme/custom.css", timeout=15, since=since)
        top = await client.call("server.files.get_directory", {"path": "config"})
        assert ".theme" in [d["dirname"] for d in top["dirs"]]
        assert top["root_info"] == {"name": "config", "permissions": "rw"}
        theme = await client.call("server.files.get_directory", {"path": "config/.theme"})
        assert [f["filename"] for f in theme["files"]] == ["custom.css"]
        assert theme["files"][0]["permissions"] == "rw"
        listed = await client.call("server.files.list", {"root": "config"})
        assert ".theme/custom.css" in [f["path"] for f in listed]
        got = await asyncio.to_thread(requests.get,
                                      f"{url}/server/files/config/.theme/custom.css", timeout=30)
        assert got.status_code == 200 and got.content == CSS

        made = await client.call("server.files.post_directory", {"path": "config/extra"})
        assert made["action"] == "create_dir" and made["item"]["root"] == "config"
        copied = await client.call("server.files.copy", {"source": "config/.theme/custom.css",
                                                         "dest": "config/extra/old.css"})
        assert copied["action"] == "create_file" and copied["item"]["path"] == "extra/old.css"
        moved = await client.call("server.files.move", {"source": "config/extra/old.css",
                                                        "dest": "config/kept.css"})
        assert moved["action"] == "move_file"
        assert moved["source_item"] == {"path": "extra/old.css", "root": "config"}
        full = await client.request("server.files.delete_directory", {"path": "config/.theme"})
        assert full["error"]["code"] == 400                  # not empty, without force
        deleted = await client.call("server.files.delete_file", {"path": "config/kept.css"})
        assert deleted["action"] == "delete_file" and deleted["item"]["root"] == "config"
        await client.call("server.files.delete_directory", {"path": "config/extra"})
        outside = await client.request("server.files.get_directory", {"path": "config/../.."})
        assert outside["error"]["code"] == 400
        logs = await client.call("server.files.get_directory", {"path": "logs"})
        assert logs["root_info"] == {"name": "logs", "permissions": "r"}
        gone = await asyncio.to_thread(requests.delete,
                                       f"{url}/server/files/config/.theme/custom.css",
                                       timeout=30)
        assert gone.status_code == 200 and gone.json()["result"]["action"] == "delete_file"
        missing = await asyncio.to_thread(requests.get,
                                          f"{url}/server/files/config/.theme/custom.css",
                                          timeout=30)
        assert missing.status_code == 404
    finally:
        await client.close()


def test_zip_archives_files_of_two_roots(api_url):
    asyncio.run(_zip(api_url))


async def _zip(url: str) -> None:
    import io
    import zipfile
    client = await RpcClient.connect(url)
    try:
        data = sliced_gcode()
        assert (await aupload(url, "z.gcode", data, path="arch")).status_code == 201
        css = await asyncio.to_thread(
            requests.post, f"{url}/server/files/upload", files={"file": ("custom.css", CSS)},
            data={"root": "config", "path": ".theme"}, timeout=60)
        assert css.status_code == 201, css.text
        since = time.monotonic()
        made = await client.call("server.files.zip", {
            "items": ["gcodes/arch/z.gcode", "config/.theme"], "dest": "config/backup.zip"})
        assert made["action"] == "zip_files"
        assert (made["destination"]["path"], made["destination"]["root"]) == ("backup.zip",
                                                                              "config")
        await client.wait_notification(
            "notify_filelist_changed",
            lambda p: p[0]["action"] == "create_file" and p[0]["item"]["path"] == "backup.zip",
            timeout=15, since=since)
        got = await asyncio.to_thread(requests.get, f"{url}/server/files/config/backup.zip",
                                      timeout=30)
        assert got.status_code == 200
        with zipfile.ZipFile(io.BytesIO(got.content)) as zf:
            assert sorted(zf.namelist()) == ["config/.theme/custom.css", "gcodes/arch/z.gcode"]
            assert zf.read("gcodes/arch/z.gcode") == data
            assert zf.read("config/.theme/custom.css") == CSS
        # over HTTP, a folder of the gcodes root, the default name
        http = await asyncio.to_thread(requests.post, f"{url}/server/files/zip",
                                       json={"items": ["gcodes/arch"], "store_only": True},
                                       timeout=60)
        assert http.status_code == 200, http.text
        name = http.json()["result"]["destination"]["path"]
        assert name.startswith("collection-") and name.endswith(".zip")
        missing = await client.request("server.files.zip", {"items": ["gcodes/none.gcode"],
                                                            "dest": "config/x.zip"})
        assert missing["error"]["code"] == 400
        empty = await client.request("server.files.zip", {"items": []})
        assert empty["error"]["code"] == 400
        nowhere = await client.request("server.files.zip", {"items": ["config/.theme"],
                                                            "dest": "config/no/x.zip"})
        assert nowhere["error"]["code"] == 400 and "Parent" in nowhere["error"]["message"]
    finally:
        await client.close()


def test_a_qoi_preview_becomes_a_png_with_its_miniature(api_url):
    asyncio.run(_qoi(api_url))


async def _qoi(url: str) -> None:
    import numpy as np
    from c5xd.moonraker.images import decode_png, shrink
    from .files_helpers import picture, qoi, qoi_gcode
    width, height = 48, 40
    rgba = picture(width, height)
    client = await RpcClient.connect(url)
    try:
        resp = await aupload(url, "q.gcode", qoi_gcode(width, height, qoi(width, height, rgba)))
        assert resp.status_code == 201, resp.text
        meta = await client.call_until("server.files.metadata", {"filename": "q.gcode"},
                                       lambda m: m.get("thumbnails"), "the pictures")
        shown = {t["relative_path"]: t for t in meta["thumbnails"]}
        # the QOI picture as a PNG, and the miniature first (the aspect kept: 32x27)
        assert set(shown) == {".thumbs/q-48x40.png", ".thumbs/q-32x32.png"}, shown
        assert meta["thumbnails"][0]["relative_path"] == ".thumbs/q-32x32.png"
        assert (shown[".thumbs/q-32x32.png"]["width"],
                shown[".thumbs/q-32x32.png"]["height"]) == (32, 27)
        expected = np.frombuffer(rgba, np.uint8).reshape(height, width, 4)
        full = await asyncio.to_thread(requests.get, f"{url}/server/files/gcodes/.thumbs/"
                                       "q-48x40.png", timeout=30)
        assert full.status_code == 200 and full.content[:8] == b"\x89PNG\r\n\x1a\n"
        assert shown[".thumbs/q-48x40.png"]["size"] == len(full.content)
        assert np.array_equal(decode_png(full.content), expected)     # every pixel as sent
        mini = await asyncio.to_thread(requests.get, f"{url}/server/files/gcodes/.thumbs/"
                                       "q-32x32.png", timeout=30)
        small = decode_png(mini.content)
        assert small.shape == (27, 32, 4)
        # the same picture made small (Moonraker's Pillow filters it its own way)
        diff = np.abs(small.astype(int) - shrink(expected, (32, 27)).astype(int))
        print(f"miniature: mean difference {diff.mean():.2f}, largest {diff.max()}")
        assert diff.mean() < 8
    finally:
        await client.close()
