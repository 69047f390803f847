"""Fluidd's connect sequence, replayed over Moonraker's websocket against c5xd and against the
real Moonraker: the methods and params Fluidd sends, in its order, and the fields it reads of
each answer. There is no Fluidd build in ../shared, so this follows its source
(github.com/fluidd-core/fluidd at 192279a8, 2026-08-22); each step names the file it is from.

Fluidd's socket goes identifying -> ready in src/store/socket/actions.ts ``runIdentify``:
identify; the ``fluidd`` database namespace read, and each of its roots Fluidd finds missing
created as ``{}``; then server.info, server.config, machine.proc_stats, machine.system_info
and the ``config`` root's file list, all at once (``Promise.allSettled``: a failure there does
not stop it); then the app renders. server.info's answer (src/store/server/actions.ts
``onServerInfo``) asks printer.info and printer.objects.list when klippy is connected, and
initialises each Moonraker component it lists that Fluidd knows (``initComponents``,
src/globals.ts MOONRAKER_COMPONENTS); the object list is subscribed whole
(src/store/printer/actions.ts ``onPrinterObjectsList``), and the subscription's first answer
asks the gcode store, the gcode help and the temperature store
(``onPrinterObjectsSubscribe``). The dashboard's jobs card lists the gcodes root with
server.files.get_directory (src/components/widgets/filesystem/FileSystem.vue)."""
from __future__ import annotations

import asyncio
import re
import time

from .rpc_client import RpcClient

# src/store/socket/actions.ts runIdentify: client_name Globals.APP_NAME, VERSION-HASH, web
FLUIDD = {"client_name": "fluidd", "version": "1.36.2-192279a", "type": "web",
          "url": "https://github.com/fluidd-core/fluidd"}
# src/globals.ts MOONRAKER_DB.fluidd.ROOTS without the migrate_only one (cameras): what
# runIdentify creates when missing; the "webcams" namespace has no roots, so it is not read
FLUIDD_ROOTS = ("uiSettings", "macros", "sensors", "console", "charts", "webcams", "layout")
JOB_HISTORY_LOAD = 50   # src/globals.ts
MOONRAKER_MIN_VERSION = (0, 8, 0)   # src/globals.ts 'v0.8.0-309' (server/checkMoonrakerMinVersion)
# src/globals.ts MOONRAKER_DB / socket/actions.ts: the objects Fluidd reads without `?.`
# (src/store/printer/getters.ts): a missing one is an exception in its dashboard
UNGUARDED = {"webhooks": ("state", "state_message"), "toolhead": ("homed_axes", "extruder"),
             "idle_timeout": ("state",), "gcode_move": ("gcode_position",),
             "configfile": ("settings", "config")}


def _too_old(version: str) -> bool:
    """Fluidd's "old Moonraker" warning (server/checkMoonrakerMinVersion): a semver version
    below its minimum; one that is not semver (a source tree without git says "?") is not
    warned about."""
    m = re.match(r"v?(\d+)\.(\d+)\.(\d+)(-[0-9A-Za-z.-]+)?$", version)
    return bool(m) and (int(m[1]), int(m[2]), int(m[3])) < MOONRAKER_MIN_VERSION


def _check_history(answers: list) -> None:
    listed, totals = answers
    # src/store/history/mutations.ts setHistoryList: jobs, count
    assert isinstance(listed["jobs"], list) and isinstance(listed["count"], int)
    # src/store/history/mutations.ts setHistoryTotals: job_totals
    assert {"total_jobs", "total_time", "total_print_time", "total_filament_used",
            "longest_job", "longest_print"} <= totals["job_totals"].keys()


def _check_database(answers: list) -> None:
    # src/store/database/mutations.ts setServerDatabaseList: namespaces (the fluidd one now)
    assert "fluidd" in answers[0]["namespaces"] and isinstance(answers[0]["backups"], list)


def _check_announcements(answers: list) -> None:
    # src/store/announcements/mutations.ts setAnnouncementsList: entries, feeds
    entries, feeds = answers[0]["entries"], answers[0]["feeds"]
    assert isinstance(entries, list) and isinstance(feeds, list)
    for entry in entries:   # src/store/announcements/types.ts via Moonraker.Announcements.Entry
        assert {"entry_id", "title", "description", "priority", "date", "dismissed",
                "source", "feed"} <= entry.keys()


def _check_webcams(answers: list) -> None:
    # src/store/webcams/actions.ts onWebcamsList: webcams
    assert isinstance(answers[0]["webcams"], list)


def _check_updates(answers: list) -> None:
    # src/store/version/getters.ts: version_info's entries, busy
    status = answers[0]
    assert isinstance(status["version_info"], dict) and status["busy"] is False
    assert "github_rate_limit" in status


def _check_auth(answers: list) -> None:
    user, users, key = answers
    # src/store/auth/actions.ts init: setCurrentUser, setUsers(users), setApiKey
    assert isinstance(user["username"], str)
    assert isinstance(users["users"], list) and isinstance(key, str)


def _check_job_queue(answers: list) -> None:
    # src/store/jobQueue/actions.ts onJobQueueStatus: queued_jobs, queue_state
    assert isinstance(answers[0]["queued_jobs"], list)
    assert isinstance(answers[0]["queue_state"], str)


# src/globals.ts MOONRAKER_COMPONENTS -> what each component's init sends (src/store/*/actions.ts
# init). A component the server lists and Fluidd knows but this table has not is a failure:
# Fluidd would ask it, so the test must too.
COMPONENT_INIT = {
    "history": ([("server.history.list", {"limit": JOB_HISTORY_LOAD}),
                 ("server.history.totals", None)], _check_history),
    "database": ([("server.database.list", None)], _check_database),
    "announcements": ([("server.announcements.list", None)], _check_announcements),
    "webcam": ([("server.webcams.list", None)], _check_webcams),
    "update_manager": ([("machine.update.status", {"refresh": False})], _check_updates),
    "authorization": ([("access.get_user", None), ("access.users.list", None),
                       ("access.get_api_key", None)], _check_auth),
    "job_queue": ([("server.job_queue.status", None)], _check_job_queue),
}
FLUIDD_COMPONENTS = {"authorization", "power", "update_manager", "history", "database",
                     "timelapse", "announcements", "webcam", "job_queue", "spoolman", "sensor"}


def test_fluidd_connect_sequence(api_url):
    asyncio.run(_fluidd_connects(api_url))


async def _fluidd_connects(url: str) -> None:
    client = await RpcClient.connect(url)
    try:
        # src/store/socket/actions.ts onConnectionId: connection_id
        ident = await client.call("server.connection.identify", FLUIDD)
        assert isinstance(ident["connection_id"], int)

        # src/store/socket/actions.ts getMoonrakerDatabase: a fresh server has no "fluidd"
        # namespace, Moonraker's 404 (Fluidd takes any error as {})
        missing = await client.request("server.database.get_item", {"namespace": "fluidd"})
        assert missing["error"]["code"] == -32601, missing
        posted = await asyncio.gather(*[
            client.call("server.database.post_item",
                        {"namespace": "fluidd", "key": root, "value": {}})
            for root in FLUIDD_ROOTS])
        assert [p["value"] for p in posted] == [{}] * len(FLUIDD_ROOTS)

        # runIdentify's allSettled: all five at once
        info, config, proc, system, config_files = await asyncio.gather(
            client.request("server.info"), client.request("server.config"),
            client.request("machine.proc_stats"), client.request("machine.system_info"),
            client.request("server.files.list", {"root": "config"}))

        info = info["result"]
        # src/store/printer/getters.ts getKlippyReady: klippy_state ready and klippy_connected
        assert info["klippy_connected"] is True and info["klippy_state"] == "ready"
        # src/store/server/actions.ts initComponents / checkMoonrakerMinVersion
        assert isinstance(info["components"], list) and info["components"]
        assert isinstance(info["moonraker_version"], str)
        assert not _too_old(info["moonraker_version"]), info["moonraker_version"]
        # src/store/server/getters.ts: warnings, failed_components, registered_directories
        assert isinstance(info["warnings"], list) and isinstance(info["failed_components"], list)
        assert "gcodes" in info["registered_directories"]

        # src/store/server/actions.ts onServerConfig: config (an object of sections)
        assert isinstance(config["result"]["config"], dict)

        # src/store/server/actions.ts onMachineProcStats: throttled_state's flags where there
        # is one (null off a Raspberry Pi), then src/store/charts/moonraker-history.ts: each
        # moonraker_stats' time and cpu_usage
        proc = proc["result"]
        throttled = proc["throttled_state"]
        assert throttled is None or isinstance(throttled["flags"], list), throttled
        assert proc["moonraker_stats"] and all(
            isinstance(s["time"], float) and isinstance(s["cpu_usage"], (int, float))
            for s in proc["moonraker_stats"])
        assert "cpu_temp" in proc and isinstance(proc["websocket_connections"], int)

        # src/store/server/mutations.ts setSystemInfo; the system card reads cpu_info,
        # distribution, sd_info (src/components/widgets/system/SystemOverview.vue)
        system = system["result"]["system_info"]
        assert isinstance(system["cpu_info"]["cpu_count"], int)
        assert isinstance(system["distribution"]["name"], str)
        assert isinstance(system["sd_info"], dict)

        # src/store/files/actions.ts onServerFilesListRoot: the config root's files, a list
        # (c5xd's machine config among them, read-only)
        assert {"config", "logs", "gcodes"} <= set(info["registered_directories"])
        assert isinstance(config_files["result"], list), config_files
        assert all({"path", "modified", "size", "permissions"} <= set(f)
                   for f in config_files["result"])

        # onServerInfo, klippy connected: printer.info and printer.objects.list, and each
        # listed component's init
        listed = FLUIDD_COMPONENTS & set(info["components"])
        assert not listed - COMPONENT_INIT.keys(), \
            f"Fluidd would initialise {listed - COMPONENT_INIT.keys()}: not replayed here"
        # src/store/printer/actions.ts onPrinterInfo: state, state_message, software_version
        printer = await client.call("printer.info")
        assert printer["state"] == "ready" and isinstance(printer["state_message"], str)
        assert isinstance(printer["software_version"], str)
        for name in sorted(listed):
            calls, check = COMPONENT_INIT[name]
            answers = await asyncio.gather(*[client.request(m, p) for m, p in calls])
            for (method, _), answer in zip(calls, answers):
                assert "error" not in answer, f"{name}: {method}: {answer['error']}"
            check([a["result"] for a in answers])

        # src/store/printer/actions.ts onPrinterObjectsList: every object but menus, whole
        objects = (await client.call("printer.objects.list"))["objects"]
        subscribe = {name: None for name in objects
                     if name != "menu" and not name.startswith("menu ")}
        status = (await client.call("printer.objects.subscribe",
                                    {"objects": subscribe}))["status"]
        assert set(status) == set(subscribe)
        for name, fields in UNGUARDED.items():
            assert name in status, f"Fluidd reads {name} unguarded"
            for field in fields:
                assert status[name].get(field) is not None, f"{name}.{field}: {status[name]}"
        # src/store/printer/actions.ts onPrinterObjectsSubscribe: one of toolhead's
        # max_accel_to_decel (old Klipper) / minimum_cruise_ratio
        assert isinstance(status["toolhead"]["minimum_cruise_ratio"], float)
        # src/store/helpers.ts handlePrintStateChange / handleCurrentFileChange
        assert status["print_stats"]["state"] == "standby"
        assert isinstance(status["print_stats"]["filename"], str)
        # src/store/printer/getters.ts getHeaters: heaters.available_heaters, each an object
        for heater in status["heaters"]["available_heaters"]:
            assert isinstance(status[heater]["temperature"], float)
            assert isinstance(status[heater]["target"], float)

        # onPrinterObjectsSubscribe, then: the gcode store, the help, the temperature store
        gcode_store, gcode_help, temps = await asyncio.gather(
            client.call("server.gcode_store"), client.call("printer.gcode.help"),
            client.call("server.temperature_store", {"include_monitors": True}))
        # src/store/console/actions.ts onGcodeStore: message, time, type of each
        assert all({"message", "time", "type"} <= e.keys() for e in gcode_store["gcode_store"])
        # src/store/console/mutations.ts setGcodeHelp: {command: help}, the console's
        # completions (Klipper gives help for its extended commands, not for G28 ...)
        assert gcode_help and all(isinstance(v, str) for v in gcode_help.values())
        assert {"FIRMWARE_RESTART", "CANCEL_PRINT", "SET_HEATER_TEMPERATURE"} <= gcode_help.keys()
        # src/store/charts/thermal-history.ts buildThermalHistoryBuffer: per chartable sensor
        # its temperatures and targets, lists of numbers (Moonraker starts its store a moment
        # after klippy is ready: a Fluidd connecting then charts from its next sample)
        heaters = status["heaters"]["available_heaters"]
        temps = await client.call_until(
            "server.temperature_store", {"include_monitors": True},
            lambda t: set(heaters) <= t.keys(), "every heater in the temperature store", 15)
        for heater in heaters:
            assert heater in temps, f"no temperature history for {heater}"
            for field in ("temperatures", "targets"):
                assert all(isinstance(v, (int, float)) for v in temps[heater][field])
        # ... on a 1 Hz timeline ending now: a sample a second, as Moonraker keeps them (4 more
        # take 3-5 s; a store sampled every 2 s would take 8 and draw a history twice as fast)
        first, start = len(temps[heaters[0]]["temperatures"]), time.monotonic()
        await client.call_until(
            "server.temperature_store", None,
            lambda t: len(t[heaters[0]]["temperatures"]) >= first + 4, "4 samples more", 15, 0.05)
        assert 3.0 <= time.monotonic() - start <= 5.5, time.monotonic() - start

        # the dashboard's jobs card (src/components/widgets/filesystem/FileSystem.vue), then
        # src/store/files/actions.ts onServerFilesGetDirectory: dirs, files, disk_usage
        listing = await client.call("server.files.get_directory",
                                    {"path": "gcodes", "extended": True})
        assert isinstance(listing["dirs"], list) and isinstance(listing["files"], list)
        assert {"total", "used", "free"} <= listing["disk_usage"].keys()
        assert all(isinstance(d["dirname"], str) for d in listing["dirs"])
        # src/store/files/actions.ts onServerFilesRoots: a list of roots with their name
        roots = await client.call("server.files.roots")
        assert "gcodes" in [r["name"] for r in roots]

        # the keepalive: src/store/socket/actions.ts notifyProcStatUpdate
        await client.wait_notification("notify_proc_stat_update", timeout=5)
    finally:
        await client.close()

    # Fluidd reloaded: the namespace it made is read back whole, nothing to create again
    again = await RpcClient.connect(url)
    try:
        await again.call("server.connection.identify", FLUIDD)
        stored = (await again.call("server.database.get_item", {"namespace": "fluidd"}))["value"]
        assert {root: stored.get(root) for root in FLUIDD_ROOTS} == \
            {root: {} for root in FLUIDD_ROOTS}
    finally:
        await again.close()
