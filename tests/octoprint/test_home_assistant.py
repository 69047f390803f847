"""Home Assistant's OctoPrint integration against c5xd, with its library (pyoctoprintapi) and its
config flow's sequence (homeassistant/components/octoprint/config_flow.py and coordinator.py):
request an app key ("Home Assistant", the username, 300 s) while a person allows it, read the
discovery settings for the unique id, then the coordinator's first poll; a revoked key makes the
poll raise what starts HA's re-authentication."""
from __future__ import annotations

import asyncio
import threading
from urllib.parse import urlparse

import aiohttp
import pytest
import requests

from tests.octoprint.conftest import KEY, wait_for


def _person_decides(url: str, decision: bool, stop: threading.Event) -> threading.Thread:
    """Someone at the dashboard: waits for Home Assistant's request, then answers it."""
    def run():
        while not stop.is_set():
            pending = requests.get(f"{url}/api/c5xd/appkeys", headers={"X-Api-Key": KEY},
                                   timeout=10).json()["requests"]
            ha = [p for p in pending if p["app"] == "Home Assistant"]
            if ha:
                assert ha[0]["user"] == "admin"
                requests.post(f"{url}/api/c5xd/appkeys/requests/{ha[0]['id']}",
                              json={"decision": decision}, headers={"X-Api-Key": KEY}, timeout=10)
                return
            stop.wait(0.2)   # the person looks again, or the test is over
    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def test_home_assistant_config_flow_and_first_poll(keyed):
    from pyoctoprintapi import OctoprintClient
    from pyoctoprintapi.exceptions import UnauthorizedException
    d = keyed
    url = urlparse(d.url)
    wait_for(lambda: (d.get("/api/c5xd/printer", headers={"X-Api-Key": KEY}).json()
                      ["temperatures"] or {}).get("T0"), "the first temperature report")
    stop = threading.Event()
    person = _person_decides(d.url, True, stop)

    def client(session):  # _get_octoprint_client: host, port, ssl, path from the form
        return OctoprintClient(host=url.hostname, session=session, port=url.port, ssl=False,
                               path="/")

    async def flow():
        # async_step_get_api_key -> _async_get_auth_key
        async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(force_close=True)) as s:
            api_key = await client(s).request_app_key("Home Assistant", "admin", 300)
        # _finish_config: the discovery settings give the unique id
        async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(force_close=True)) as s:
            octoprint = client(s)
            octoprint.set_api_key(api_key)
            discovery = await octoprint.get_discovery_info()
            unique_id = discovery.upnp_uuid
        # OctoprintDataUpdateCoordinator._async_update_data, first poll
        async with aiohttp.ClientSession() as s:
            octoprint = client(s)
            octoprint.set_api_key(api_key)
            job = await octoprint.get_job_info()
            printer = await octoprint.get_printer_info()
        return api_key, unique_id, job, printer

    try:
        api_key, unique_id, job, printer = asyncio.run(flow())
    finally:
        stop.set()
        person.join(10)
    assert api_key and api_key != KEY
    assert unique_id and unique_id == d.get("/api/settings", headers={"X-Api-Key": KEY}).json()[
        "plugins"]["discovery"]["upnpUuid"]
    assert job.state == "Operational" and job.progress.completion is None
    assert printer.state.flags.operational and not printer.state.flags.printing
    tools = {t.name: t for t in printer.temperatures}
    assert tools["tool0"].actual_temp == pytest.approx(20.0, abs=1) and printer.has_heated_bed
    # the key is the app's own: it works on c5xd's API too, and it can be revoked
    assert d.get("/api/queue", headers={"X-Api-Key": api_key}).status_code == 200
    keys = d.get("/api/c5xd/appkeys", headers={"X-Api-Key": KEY}).json()["keys"]
    assert [(k["app"], k["user"]) for k in keys] == [("Home Assistant", "admin")]
    assert "hash" not in keys[0] and api_key not in str(keys)
    assert requests.delete(f"{d.url}/api/c5xd/appkeys/keys/{keys[0]['id']}",
                           headers={"X-Api-Key": KEY}).status_code == 200

    async def poll_after_revoke():
        async with aiohttp.ClientSession() as s:
            octoprint = client(s)
            octoprint.set_api_key(api_key)
            with pytest.raises(UnauthorizedException):  # -> ConfigEntryAuthFailed -> reauth
                await octoprint.get_job_info()
    asyncio.run(poll_after_revoke())


def test_home_assistant_denied(keyed):
    from pyoctoprintapi import OctoprintClient, OctoprintException
    url = urlparse(keyed.url)
    stop = threading.Event()
    person = _person_decides(keyed.url, False, stop)

    async def flow():
        async with aiohttp.ClientSession() as s:
            c = OctoprintClient(host=url.hostname, session=s, port=url.port, ssl=False, path="/")
            with pytest.raises(OctoprintException):  # HA: async_step_auth_failed
                await c.request_app_key("Home Assistant", "admin", 30)
    try:
        asyncio.run(flow())
    finally:
        stop.set()
        person.join(10)
    assert keyed.get("/api/c5xd/appkeys", headers={"X-Api-Key": KEY}).json()["keys"] == []
