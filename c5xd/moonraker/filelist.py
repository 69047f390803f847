"""``notify_filelist_changed``: every socket told when a file of the gcodes root comes, goes,
moves or changes, whichever door did it (Moonraker's upload, an OctoPrint upload, a job
submitted to c5xd's own API, a conformal job sliced, a job removed).

The gcodes root is a view of the job store, so the changes are found by comparing it with what
it was (the job store's events say when to look, the look a moment later so a burst is one);
a change this API makes itself (a move, a folder's removal) is told in Moonraker's words
(``move_file`` with its ``source_item``, ``delete_dir``) rather than as the removals and
creations it is made of. Each notification is Moonraker's ``{"action", "item": {"path",
"root", "size", "modified", "permissions"}}``.
"""
from __future__ import annotations

import asyncio
import contextlib
from typing import TYPE_CHECKING

from .rpc import notification

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from .websocket import Websockets

SETTLE = 0.05   # s after a job event before the root is compared: one look for a burst


class FileList:
    def __init__(self, server: "Daemon", websockets: "Websockets"):
        self.server = server
        self.websockets = websockets
        self.known: dict[str, dict] = {}    # path -> {"job", "size", "modified"}
        self._held = 0
        self._told: list[dict] = []     # what changes made here say, until none is under way
        self._pending: asyncio.TimerHandle | None = None
        self._tasks: set[asyncio.Task] = set()
        # with no socket open nobody is told, so the root is not compared either (a stat of
        # every file at each job event); the first socket to open has it looked at afresh
        self._stale = False
        websockets.on_first_open = self._afresh
        for event in ("job:created", "job:removed", "job:state_changed"):
            server.bus.subscribe(event, self._job_event)
        server.bus.subscribe("file:moved", self._moved)
        server.bus.subscribe("folder:changed", self._folder)

    async def start(self) -> None:
        self.known = self._snapshot()

    async def stop(self) -> None:
        if self._pending is not None:
            self._pending.cancel()
        for task in list(self._tasks):
            task.cancel()

    def _snapshot(self) -> dict[str, dict]:
        from .files import octo_files
        files = octo_files(self.server)
        out = {}
        for path, jobs in files.index().items():
            try:
                stat = files.gcode_path(jobs[0]).stat()
            except OSError:
                continue    # removed between the listing and here
            out[path] = {"job": jobs[0]["id"], "size": stat.st_size,
                         "modified": round(stat.st_mtime, 3)}
        return out

    def _afresh(self) -> None:
        if self._stale:
            self._stale = False
            self.known = self._snapshot()

    def _nobody(self) -> bool:
        """No socket is open: nothing is told or compared, and the next one starts afresh."""
        if self.websockets.count():
            return False
        self._stale, self._told = True, []
        return True

    def _job_event(self, **_) -> None:
        if self._nobody():
            return
        if self._held or self._pending is not None:
            return   # a change under way tells its own, or a look is already due
        self._pending = asyncio.get_running_loop().call_later(SETTLE, self._look)

    def _moved(self, path: str, dest: str, folder: bool, paths: list[str]) -> None:
        """Another door (OctoPrint's) moved a file or folder: told in Moonraker's words, as a
        move made here is, at the next look."""
        self._tell(self.note("move_dir" if folder else "move_file", dest, path, folder), paths)

    def _folder(self, path: str, action: str, paths: list[str]) -> None:
        """Another door (OctoPrint's) made or deleted a folder: ``create_dir``/``delete_dir``
        (the files that went with it not told one by one), as a change made here is."""
        self._tell(self.note("create_dir" if action == "created" else "delete_dir", path,
                             is_dir=True), paths)

    def _tell(self, note: dict, covers: list[str]) -> None:
        """A change another door made, told at the next look (its files not told again)."""
        note["_covers"] = list(covers)
        self._told.append(note)
        self._job_event()

    def _look(self) -> None:
        self._pending = None
        task = asyncio.ensure_future(self.sync())
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    @contextlib.asynccontextmanager
    async def change(self, told: list[dict]):
        """Around a change this API makes: nothing is told meanwhile (nor while another one is
        under way); after it, ``told`` (the notifications it fills in, Moonraker's) and
        whatever else changed."""
        self._held += 1
        try:
            yield told
        finally:
            self._held -= 1
            self._told += told
            await self.sync()

    async def sync(self) -> None:
        """Tell the sockets what changed since the last look (what the changes made here said
        first, and the paths they cover not again)."""
        if self._held or self._nobody():
            return
        told, self._told = self._told, []
        before, now = self.known, self._snapshot()
        self.known = now
        covered: set[str] = set()
        out = []
        for note in told:
            covered.add(note["item"]["path"])
            if "source_item" in note:
                covered.add(note["source_item"]["path"])
            covered.update(note.pop("_covers", ()))
            if (found := now.get(note["item"]["path"])) is not None:
                note["item"].update(size=found["size"], modified=found["modified"],
                                    permissions="rw")
            out.append(note)
        for path in sorted(set(before) | set(now)):
            if path in covered:
                continue
            old, new = before.get(path), now.get(path)
            if new is None:
                out.append(self.note("delete_file", path))
                continue
            if old is None:
                note = self.note("create_file", path)
            elif (old["job"], old["size"], old["modified"]) != (new["job"], new["size"],
                                                                new["modified"]):
                note = self.note("modify_file", path)
            else:
                continue
            note["item"].update(size=new["size"], modified=new["modified"], permissions="rw")
            out.append(note)
        for note in out:
            await self.websockets.broadcast(notification("notify_filelist_changed", note))

    async def modified(self, path: str) -> None:
        """The file at ``path`` has new metadata (the planner's figures): ``modify_file``, as
        Moonraker tells a file whose metadata it has parsed again."""
        found = self.known.get(path)
        if found is not None:
            note = self.note("modify_file", path)
            note["item"].update(size=found["size"], modified=found["modified"], permissions="rw")
            await self.websockets.broadcast(notification("notify_filelist_changed", note))

    @staticmethod
    def note(action: str, path: str, source: str | None = None, is_dir: bool = False) -> dict:
        """Moonraker's notification; the item's size and dates are filled in when it is sent
        (a gone one keeps 0 and no permissions, as Moonraker sends it; a folder is 4096)."""
        item = {"path": path, "root": "gcodes", "size": 0, "modified": 0, "permissions": ""}
        if is_dir and not action.startswith("delete"):
            item.update(size=4096, permissions="rw")
        out: dict = {"action": action, "item": item}
        if source is not None:
            out["source_item"] = {"path": source, "root": "gcodes"}
        return out
