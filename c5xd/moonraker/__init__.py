"""Moonraker's API, served: so Mainsail, Fluidd, KlipperScreen and the other Moonraker clients
drive a printer c5xd runs itself (Marlin, RRF, the simulator) as they drive Klipper.

Not to be confused with c5xd/printer/moonraker/, the *client* of a real Moonraker (c5xd driving
a Klipper printer); the two share nothing but Moonraker's spellings.

One module per concern (as c5xd/octoprint/): ``rpc`` (the method registry: JSON-RPC 2.0 and
each method's HTTP twin, Moonraker's error codes), ``websocket`` (``/websocket``: per-connection
subscriptions, notifications), ``objects`` (Klipper's printer objects from our printer's
state), ``status`` (``printer.objects.*``), ``server_info`` (``server.info``, ``server.config``,
``printer.info``, ``server.connection.identify``, ``server.webcams.list``), ``files`` (the
``gcodes`` root: our G-code jobs, their metadata, the folders kept empty; ``thumbnails``
their preview images, ``images`` the QOI and PNG work they need), ``roots`` (the ``config``
and ``logs`` roots, folders on disk),
``upload`` (``/server/files/upload``, through OctoPrint's upload path), ``download`` (the file
route), ``access`` (``access.oneshot_token``), ``file_ops`` (delete, move, copy, folders, zip),
``filelist`` (``notify_filelist_changed``), ``history`` (``server.history.*`` from the job
store, ``notify_history_changed``), ``gcode`` (``printer.gcode.script`` through the console, print
controls), ``commands`` (Klipper's text commands for the machine's firmware), ``configfile``
(Klipper's ``configfile`` object from the machine YAML), ``machine`` (``machine.system_info``,
``proc_stats``, ``update.status``: nothing managed), ``announcements`` (none), ``database`` (``server.database.*``, in our SQLite), ``stores``
(``server.temperature_store``, ``gcode_store``, the console feed ``notify_gcode_response``).
They keep no state of their own but each connection's subscription (and whether it is
authenticated), the last printed job (print_stats after a print), which the jobs' events set,
the modes ``SAVE_GCODE_STATE`` saved, the one-shot tokens in flight and the file list last
told to the sockets; the folders kept empty and who started each print are in the settings
table.
"""
from __future__ import annotations

import asyncio
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from c5xd.daemon import Daemon


class MoonrakerApi:
    def __init__(self, server: "Daemon"):
        from .access import OneshotTokens
        from .announcements import Announcements
        from .database import Database
        from .download import Downloads
        from .file_ops import FileOps
        from .filelist import FileList
        from .files import FileManager
        from .history import History
        from .gcode import GcodeApi
        from .machine import MachineInfo
        from .objects import PrinterObjects
        from .rpc import Registry
        from .server_info import ServerInfo
        from .status import StatusApi
        from .stores import Stores
        from .upload import MoonrakerUpload
        from .websocket import Websockets
        self.server = server
        self.rpc = Registry(server)
        self.objects = PrinterObjects(server)
        self.websockets = Websockets(server, self.rpc, self.objects)
        self.server_info = ServerInfo(server, self.rpc, self.websockets)
        self.status = StatusApi(server, self.rpc, self.objects)
        self.files = FileManager(server, self.rpc)
        self.filelist = FileList(server, self.websockets)
        self.files.on_estimated = self.filelist.modified
        self.file_ops = FileOps(server, self.rpc, self.filelist, self.files.folders,
                                self.files.disk)
        self.upload = MoonrakerUpload(server, self.files, self.filelist)
        self.downloads = Downloads(server, self.files, self.file_ops)
        self.access = OneshotTokens(server, self.rpc)
        self.history = History(server, self.rpc, self.files, self.websockets)
        self.gcode = GcodeApi(server, self.rpc, self.objects)
        self.machine = MachineInfo(server, self.rpc, self.websockets)
        self.database = Database(server, self.rpc)
        self.announcements = Announcements(self.rpc)
        self.stores = Stores(server, self.rpc, self.websockets)
        self._jobs_task: asyncio.Task | None = None

    async def start(self) -> None:
        self._jobs_task = asyncio.get_running_loop().create_task(self._follow())
        await self.stores.start()
        await self.filelist.start()
        self.files.disk.start()

    async def stop(self) -> None:
        self.files.disk.stop()
        await self.history.stop()
        await self.filelist.stop()
        await self.stores.stop()
        if self._jobs_task is not None:
            self._jobs_task.cancel()

    async def _follow(self) -> None:
        """The jobs (print_stats after a print) and the printer's state: each change of it in
        Klipper's words is told to every socket (notify_klippy_ready / shutdown /
        disconnected), as Moonraker tells them; front ends start again on ready."""
        from .objects import server_state
        from .rpc import notification
        sub = self.server.events.subscribe({"job_changed", "printer_status"})
        last = server_state(self.server.printer.status())
        try:
            while (event := await sub.queue.get()) is not None:
                if event["event"] == "job_changed":
                    self.objects.job_changed(event["data"])
                    continue
                now = server_state(event["data"])
                if now != last and now in KLIPPY_NOTIFICATIONS:
                    await self.websockets.broadcast(notification(KLIPPY_NOTIFICATIONS[now]))
                last = now
        finally:
            self.server.events.unsubscribe(sub)


KLIPPY_NOTIFICATIONS = {"ready": "notify_klippy_ready", "shutdown": "notify_klippy_shutdown",
                        "disconnected": "notify_klippy_disconnected"}
