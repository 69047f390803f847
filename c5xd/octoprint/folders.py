"""The folders of the file view both doors show (OctoPrint's ``local``, Moonraker's ``gcodes``).

The view is of the job store, where a folder is the common path of its files. A front end also
makes one before it uploads into it (OctoPrint's ``foldername``, Moonraker's ``post_directory``,
Mainsail's "New Folder"), and one stays when its last file is moved or deleted out of it, as a
real folder does. Those are kept here, in c5xd's settings so they survive a restart: a folder
exists while it is kept, or a file is in it, or a folder below it exists. One record for both
doors, so a folder one makes the other lists, moves and deletes.
"""
from __future__ import annotations

import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from c5xd.storage import Storage

# the setting's name predates OctoPrint's door keeping folders: kept so that existing
# installs keep the folders made through Moonraker's
SETTING = "moonraker.folders"   # {path: modified}
C5XD_FOLDER = "c5xd"   # c5xd's own jobs' G-code, a view of them: no folder is kept there


class Folders:
    def __init__(self, storage: "Storage"):
        self.storage = storage

    def kept(self) -> dict[str, float]:
        return dict(self.storage.get_setting(SETTING, {}) or {})

    def _save(self, kept: dict[str, float]) -> None:
        self.storage.set_setting(SETTING, dict(sorted(kept.items())))

    def exists(self, path: str, index: dict) -> bool:
        """``path`` is a folder (the top level always is); ``index``: the view's files."""
        if not path:
            return True
        below = path + "/"
        return (any(k == path or k.startswith(below) for k in self.kept())
                or any(p.startswith(below) for p in index))

    def every(self, index: dict) -> set[str]:
        """Every folder of the view: the kept ones, those files are in, and their parents."""
        leaves = set(self.kept()) | {p.rsplit("/", 1)[0] for p in index if "/" in p}
        return {"/".join(f.split("/")[:i]) for f in leaves for i in range(1, f.count("/") + 2)}

    def add(self, path: str, when: float | None = None) -> None:
        if path:
            kept = self.kept()
            kept.setdefault(path, round(time.time() if when is None else when, 3))
            self._save(kept)

    def keep_parent(self, path: str) -> None:
        """The folder a file or folder left stays, as a real one would."""
        parent = path.rpartition("/")[0]
        if parent and parent.split("/", 1)[0] != C5XD_FOLDER:
            self.add(parent)

    def under(self, path: str) -> list[str]:
        """The kept folders at ``path`` and below it."""
        return [k for k in self.kept() if k == path or k.startswith(path + "/")]

    def remove(self, path: str) -> None:
        """``path`` and every kept folder below it go."""
        self._save({k: v for k, v in self.kept().items()
                    if not (k == path or k.startswith(path + "/"))})

    def moved(self, source: str, dest: str, copy: bool = False) -> None:
        """The kept folders at and below ``source`` now (also, for a copy) under ``dest``."""
        kept = self.kept()
        for k in self.under(source):
            when = kept[k] if copy else kept.pop(k)
            kept.setdefault(dest + k[len(source):], when)
        self._save(kept)
