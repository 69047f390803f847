"""A job's preview images, as Moonraker's ``thumbnails`` metadata: the pictures a slicer puts in
its G-code's comments (PrusaSlicer, OrcaSlicer, SuperSlicer and Cura with its plugin write
``; thumbnail begin 300x300 12345`` ... ``; thumbnail end``, base64, ``thumbnail_JPG`` for a
JPEG, ``thumbnail_QOI`` for a QOI image, which is made a PNG as Moonraker makes it).

Where the slicer gave no 32×32 picture, a miniature of the largest one is made, as Moonraker
makes it (``<stem>-32x32.png``, the aspect kept, first in the list; KlipperScreen and
Mainsail's file list show it): from the largest PNG or QOI picture (a JPEG is not decoded
here, so a file with JPEGs alone has no miniature).

Moonraker writes each to ``.thumbs/<stem>-<w>x<h>.png`` beside the file and lists that path;
Mainsail and Fluidd fetch it from the file route (``/server/files/gcodes/<folder>/.thumbs/...``).
Here the pictures are decoded once into the job's folder (``thumbs/``, fixed names: nothing a
client sends becomes a path) and the file route serves them under Moonraker's names
(c5xd/moonraker/download.py). Only the file's first MiB is read, as Moonraker reads it.
"""
from __future__ import annotations

import base64
import binascii
import json
import logging
import re
from pathlib import Path

from . import images

log = logging.getLogger("c5xd.moonraker")
READ = 1024 * 1024
MINI = "32x32.png"      # Moonraker's name for the miniature, whatever its aspect makes it
FOLDER = "thumbs"
INDEX = "index.json"
FORMATS = {"": "png", "png": "png", "jpg": "jpg", "qoi": "png"}   # QOI is made a PNG
_BLOCK = re.compile(rb"; (thumbnail(?:_([A-Za-z0-9]+))?) begin\s+(\d+)x(\d+)\s+(\d+)\s*\r?\n"
                    rb"(.*?)\r?\n; \1 end", re.S)


def extract(gcode: Path, folder: Path) -> list[dict]:
    """Decode ``gcode``'s pictures into ``folder/thumbs`` (once: kept while the G-code is not
    newer); each as {width, height, size, file} (``file``: its name in that folder). Blocking:
    call it in a thread."""
    out_dir = folder / FOLDER
    index = out_dir / INDEX
    if index.exists() and index.stat().st_mtime >= gcode.stat().st_mtime:
        return json.loads(index.read_text())
    with open(gcode, "rb") as fh:
        head = fh.read(READ)
    found = []
    decodable: dict[str, bytes] = {}        # name -> PNG bytes, for the miniature
    for m in _BLOCK.finditer(head):
        kind = (m.group(2) or b"").decode().lower()
        ext = FORMATS.get(kind)
        width, height, length = int(m.group(3)), int(m.group(4)), int(m.group(5))
        data = b"".join(line.strip().removeprefix(b";").strip()
                        for line in m.group(6).splitlines())
        if ext is None or len(data) != length:
            continue    # a format we cannot show, or a block cut short: as Moonraker skips it
        try:
            image = base64.b64decode(data, validate=True)
            if kind == "qoi":
                image = images.encode_png(images.decode_qoi(image))
        except (binascii.Error, ValueError):
            continue
        name = f"{width}x{height}.{ext}"
        out_dir.mkdir(exist_ok=True)
        (out_dir / name).write_bytes(image)
        found.append({"width": width, "height": height, "size": len(image), "file": name})
        if ext == "png":
            decodable[name] = image
    if found and not any((f["width"], f["height"]) == (32, 32) for f in found):
        mini = _miniature(found, decodable)
        if mini is not None:
            (out_dir / MINI).write_bytes(mini[2])
            found.insert(0, {"width": mini[0], "height": mini[1], "size": len(mini[2]),
                             "file": MINI})
    out_dir.mkdir(exist_ok=True)
    index.write_text(json.dumps(found))
    return found


def _miniature(found: list[dict], decodable: dict[str, bytes]) -> tuple[int, int, bytes] | None:
    """(width, height, PNG) of the largest decodable picture made small, or None."""
    for entry in sorted(found, key=lambda f: f["size"], reverse=True):
        if entry["file"] in decodable:
            try:
                small = images.miniature(images.decode_png(decodable[entry["file"]]))
            except ValueError as exc:
                log.info("no miniature from %s: %s", entry["file"], exc)
                continue
            return small.shape[1], small.shape[0], images.encode_png(small)
    return None


def forget(folder: Path) -> None:
    """The next :func:`extract` decodes the pictures again."""
    (folder / FOLDER / INDEX).unlink(missing_ok=True)


def listed(path: str, found: list[dict]) -> list[dict]:
    """Moonraker's entries for a file at ``path`` in the gcodes root: ``relative_path`` is
    relative to the file's folder, as Moonraker has it."""
    stem = Path(path).stem
    # the served name is the picture's file name here (the miniature's is 32x32 whatever its
    # aspect made it, as Moonraker names it)
    return [{"width": f["width"], "height": f["height"], "size": f["size"],
             "relative_path": f".thumbs/{stem}-{f['file']}"} for f in found]


_SERVED = re.compile(r"^(?:(?P<folder>.*)/)?\.thumbs/(?P<stem>.+)-(?P<w>\d+)x(?P<h>\d+)"
                     r"\.(?P<ext>png|jpg)$")


def parse_served(path: str) -> tuple[str, str, str] | None:
    """A thumbnail's path in the gcodes root (``folder/.thumbs/stem-WxH.png``) -> (folder,
    stem, the picture's name in the job's thumbs folder); None if it is not one."""
    m = _SERVED.match(path)
    if m is None:
        return None
    return m.group("folder") or "", m.group("stem"), f"{m.group('w')}x{m.group('h')}.{m.group('ext')}"
