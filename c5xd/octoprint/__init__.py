"""OctoPrint's REST API, so slicers, Home Assistant and OctoPrint apps drive c5xd as they drive
an OctoPrint server: PrusaSlicer's and Cura's "send to printer", pyoctoprintapi, octorest and
the ``octoprint client`` command.

One module per part of OctoPrint's API (Moonraker's layout): ``upload`` and ``files`` (files
are c5xd's G-code jobs), ``job``, ``printer`` and ``connection`` (c5xd's printer, its state
translated in ``state``), ``profiles`` (the machine config), ``server_info`` (version,
settings, login), ``appkeys``, ``push`` (the SockJS socket apps watch prints with). They answer in OctoPrint's documented shapes, errors too
(``{"error": "..."}``, 403 for a bad key), and hold no state of their own beyond the app-key
requests in flight: jobs, queue and printer stay the owners.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from c5xd.daemon import Daemon


class OctoPrintCompat:
    def __init__(self, server: "Daemon"):
        from .appkeys import AppKeys
        from .connection import ConnectionApi
        from .files import Files
        from .job import JobApi
        from .printer import PrinterApi
        from .profiles import PrinterProfile
        from .push import Push
        from .server_info import ServerInfo
        from .upload import Upload
        self.profile = PrinterProfile(server)
        self.server_info = ServerInfo(server, self.profile)
        self.files = Files(server)
        self.upload = Upload(server, self.files)
        self.job = JobApi(server, self.files)
        self.printer = PrinterApi(server, self.profile)
        self.connection = ConnectionApi(server, self.profile)
        self.appkeys = AppKeys(server)
        self.push = Push(server, self.server_info, self.job)

    async def start(self) -> None:
        await self.appkeys.start()

    async def stop(self) -> None:
        await self.appkeys.stop()
        await self.printer.stop()
