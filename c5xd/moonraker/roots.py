"""Moonraker's ``config`` and ``logs`` roots: folders on disk, beside the ``gcodes`` root (which
is a view of c5xd's jobs, files.py).

- **config** is ``<state_dir>/config/``: what the front ends keep there (Mainsail reads its
  theme from ``.theme/``: ``custom.css``, ``sidebar-logo.png`` ...; Fluidd lists and edits the
  root), uploaded, moved, copied and deleted as under Moonraker (``rw``); an uploaded YAML file
  is checked first (upload.py ``check_yaml``: YAML, and a machine config c5xd would load). The machine config
  the daemon runs on shows at its top as read-only (``r``), as Moonraker shows a file it will
  not write: readable and downloadable, so Fluidd's editor opens it, but never written through
  the API (the daemon loaded it at start; a changed machine needs its own checks and a restart,
  so an upload, move, copy or delete over it is a 403 naming the file to edit instead). c5xd's
  own config file is not shown: it holds the API keys.
- **logs** is ``<state_dir>/logs/``, read-only (Moonraker's ``logs`` root is ``r`` too), with
  ``c5xd.log`` at its top: the daemon's last log lines (:class:`LogTail`, held in memory:
  c5xd writes its log to standard error, the journal under systemd, and nothing to the SD
  card a Pi runs from), beside whatever log files are put in the folder.

A path is ``root/part/part``: no ``.`` or ``..`` part, no control characters, nothing that
resolves outside the root (a symlink out of it is refused as Moonraker refuses a path outside
its root). Every call is short file-system work on small files; the few that can be large
(a copy, a folder's removal, listing) run in a thread.
"""
from __future__ import annotations

import asyncio
import collections
import logging
import os
import shutil
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

from .rpc import RpcError, invalid_params

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

DISK_ROOTS = ("config", "logs")


def split(value: Any, what: str) -> tuple[str, str]:
    """A request's path (``config/.theme/custom.css``) -> (its root, the path in it, '' for the
    root itself), each part checked."""
    if not isinstance(value, str) or not value.strip("/"):
        raise invalid_params(f"'{what}' must be a path such as gcodes/<file>")
    parts = [p for p in value.strip("/").split("/") if p]
    for p in parts[1:]:
        if p in (".", ".."):
            raise RpcError(400, f"Invalid path request, '{value}' is outside root '{parts[0]}'")
        if any(ord(c) < 32 for c in p) or "\\" in p:
            raise RpcError(400, f"{what} {value!r}: a part holds a control character or a "
                                f"backslash")
    return parts[0], "/".join(parts[1:])


def _info(path: Path, permissions: str) -> dict:
    st = path.stat()
    return {"modified": st.st_mtime, "size": st.st_size, "permissions": permissions}


class LogTail(logging.Handler):
    """The daemon's last log lines (c5xd's loggers), as the logs root's ``c5xd.log``: a
    bounded queue a record is appended to, formatted as the daemon's standard error has it."""

    def __init__(self, lines: int = 5000):
        super().__init__()
        self.lines: collections.deque[str] = collections.deque(maxlen=lines)
        self.last = time.time()
        self.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.lines.append(self.format(record))
            self.last = record.created
        except Exception:       # a record that cannot be formatted: logging's own rule
            self.handleError(record)

    def text(self) -> tuple[bytes, float]:
        return "".join(f"{line}\n" for line in list(self.lines)).encode(), self.last


class DiskRoot:
    def __init__(self, name: str, folder: Path, writable: bool,
                 fixed: dict[str, Path] | None = None,
                 virtual: dict[str, Callable[[], tuple[bytes, float]]] | None = None):
        self.name = name
        self.folder = folder
        self.writable = writable
        # read-only files shown at the top of the root (the machine config): name -> real path
        self.fixed = fixed or {}
        # read-only files made when read (the daemon's log): name -> (content, modified)
        self.virtual = virtual or {}
        folder.mkdir(parents=True, exist_ok=True)

    def _virtual_entries(self, key: str) -> list[dict]:
        out = []
        for name, make in sorted(self.virtual.items()):
            body, modified = make()
            out.append({key: name, "modified": modified, "size": len(body), "permissions": "r"})
        return out

    @property
    def permissions(self) -> str:
        return "rw" if self.writable else "r"

    def path(self, rel: str) -> Path:
        """The file or folder at ``rel`` (on disk; a fixed file's real path)."""
        if rel in self.fixed:
            return self.fixed[rel]
        target = (self.folder / rel) if rel else self.folder
        if not self.inside(target):
            raise RpcError(400, f"Invalid path request, '{self.name}/{rel}' is outside root "
                                f"'{self.name}'")
        if ".git" in target.resolve().relative_to(self.folder.resolve()).parts:
            raise RpcError(403, "Access to .git folders is forbidden")    # Moonraker's words
        return target

    def writable_path(self, rel: str) -> Path:
        """``path(rel)`` where a write may go: a 403 for a read-only root or a fixed file."""
        if not self.writable:
            raise RpcError(403, f"Destination path is read-only: {self.name}")  # Moonraker's
        if not rel:
            raise RpcError(400, f"Cannot change the root folder {self.name}")
        top = rel.split("/", 1)[0]
        if top in self.virtual:
            raise RpcError(403, f"{self.name}/{top} is the daemon's own log: read-only")
        if top in self.fixed:
            raise RpcError(403, f"{self.name}/{top} is the machine config c5xd runs on: it is "
                                f"read here, not written (edit {self.fixed[top]} and restart "
                                f"c5xd)")
        return self.path(rel)

    # -- reading --------------------------------------------------------------------------
    def list_files(self) -> list[dict]:
        """Every file, as server.files.list answers: {path, modified, size, permissions}."""
        out = self._virtual_entries("path") + [
            {"path": name, **_info(p, "r")} for name, p in sorted(self.fixed.items())
            if p.is_file()]
        for dirpath, dirnames, filenames in os.walk(self.folder):
            dirnames[:] = sorted(d for d in dirnames if d != ".git")
            for name in sorted(filenames):
                full = Path(dirpath) / name
                rel = full.relative_to(self.folder).as_posix()
                if (rel in self.fixed or rel in self.virtual or not full.is_file()
                        or not self.inside(full)):
                    continue
                out.append({"path": rel, **_info(full, self.permissions)})
        return out

    def directory(self, rel: str) -> dict:
        folder = self.path(rel)
        if not folder.is_dir():
            raise RpcError(400, f"Directory does not exist ({self.name}/{rel})".rstrip("/"))
        dirs, files = [], []
        if not rel:
            files = self._virtual_entries("filename") + [
                {"filename": name, **_info(p, "r")} for name, p in sorted(self.fixed.items())
                if p.is_file()]
        for entry in sorted(folder.iterdir()):
            if (rel == "" and (entry.name in self.fixed or entry.name in self.virtual)
                    or entry.name == ".git"
                    or not self.inside(entry)):
                continue
            if entry.is_dir():
                dirs.append({"dirname": entry.name, **_info(entry, self.permissions)})
            elif entry.is_file():
                files.append({"filename": entry.name, **_info(entry, self.permissions)})
        usage = shutil.disk_usage(self.folder)
        return {"dirs": dirs, "files": files,
                "disk_usage": {"total": usage.total, "used": usage.used, "free": usage.free},
                "root_info": {"name": self.name, "permissions": self.permissions}}

    def item(self, rel: str) -> dict:
        """Moonraker's ``item`` of a change: {path, root, modified, size, permissions}."""
        try:
            info = _info(self.path(rel), self.permissions)
        except OSError:
            info = {"modified": 0, "size": 0, "permissions": ""}
        return {"path": rel, "root": self.name, **info}

    # -- changing ---------------------------------------------------------------------------
    def mkdir(self, rel: str) -> None:
        target = self.writable_path(rel)
        try:
            target.mkdir()
        except OSError as exc:       # there already, or no parent: Moonraker's os.mkdir error
            raise RpcError(400, f"{exc.strerror}: {self.name}/{rel}") from None

    async def rmdir(self, rel: str, force: bool) -> None:
        if not rel:
            raise RpcError(400, "Cannot delete root directory")          # Moonraker's words
        target = self.writable_path(rel)
        if not target.is_dir():
            raise RpcError(400, f"Directory does not exist ({self.name}/{rel})")
        if force:
            try:
                await asyncio.to_thread(shutil.rmtree, target)
            except OSError as exc:
                raise RpcError(400, f"{exc.strerror or exc}: {self.name}/{rel}") from None
            return
        try:
            target.rmdir()
        except OSError as exc:
            raise RpcError(400, f"{exc.strerror}: {self.name}/{rel}") from None

    def delete_file(self, rel: str) -> None:
        target = self.writable_path(rel)
        if not target.is_file():
            raise RpcError(400, f"Invalid file path: {self.name}/{rel}")  # Moonraker's words
        try:
            target.unlink()
        except OSError as exc:
            raise RpcError(400, f"{exc.strerror or exc}: {self.name}/{rel}") from None

    def inside(self, path: Path) -> bool:
        """Whether ``path`` resolves inside the root (a symlink out of it is not listed)."""
        base = self.folder.resolve()
        real = path.resolve()
        return real == base or base in real.parents

    async def move_or_copy(self, source: str, dest: str, copy: bool) -> tuple[str, bool]:
        """(the destination's path, whether the source is a folder): a destination that is a
        folder takes the source under its own name, as Moonraker (shutil) does."""
        src = self.path(source) if copy else self.writable_path(source)
        if not source or not src.exists():
            raise RpcError(400, f"File {self.name}/{source} does not exist")
        if not dest or self.path(dest).is_dir():
            dest = "/".join(filter(None, [dest, source.rsplit("/", 1)[-1]]))
        target = self.writable_path(dest)
        if target.resolve() == src.resolve() or target.resolve().is_relative_to(src.resolve()):
            raise RpcError(400, f"Cannot move or copy {self.name}/{source} onto itself")
        if not target.parent.is_dir():
            raise RpcError(400, f"No such file or directory: {self.name}/{dest}")
        is_dir = src.is_dir()
        try:
            if copy:
                await asyncio.to_thread(shutil.copytree if is_dir else shutil.copy2, src, target)
            else:
                await asyncio.to_thread(shutil.move, src, target)
        except OSError as exc:     # a folder there already, a file in a folder's way ...
            raise RpcError(400, f"{exc.strerror or exc}: {self.name}/{dest}") from None
        return dest, is_dir


class DiskRoots:
    """The config and logs roots of one daemon."""

    def __init__(self, server: "Daemon"):
        machine = Path(server.config.machine_path())
        state = server.storage.root
        self.log = LogTail()
        self.roots = {
            "config": DiskRoot("config", state / "config", True, {machine.name: machine}),
            "logs": DiskRoot("logs", state / "logs", False, virtual={"c5xd.log": self.log.text}),
        }

    def start(self) -> None:
        logging.getLogger("c5xd").addHandler(self.log)

    def stop(self) -> None:
        logging.getLogger("c5xd").removeHandler(self.log)

    def get(self, name: str) -> DiskRoot | None:
        return self.roots.get(name)
