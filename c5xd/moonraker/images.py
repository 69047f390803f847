"""The little image work Moonraker's thumbnails need, without an image library in the daemon:
QOI decoded (PrusaSlicer's ``; thumbnail_QOI begin`` blocks; Moonraker converts them to PNG),
PNG decoded and written (8-bit, not interlaced: what slicers embed), and the picture made
small (Moonraker's 32×32 miniature, which KlipperScreen and Mainsail's file list show).

Pixels are ``(height, width, 4)`` uint8 RGBA arrays. QOI is a byte stream each of whose codes
depends on the one before, so it is decoded in a loop (a 300×300 preview in ~0.1 s, once per
file, in a worker thread); PNG rows are unfiltered a row at a time, the shrinking is two
matrix products. Every function here blocks: call it in a thread.
"""
from __future__ import annotations

import struct
import zlib

import numpy as np

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MINIATURE = 32


class ImageError(ValueError):
    """Not a picture this module reads (say which part is wrong)."""


# -- QOI (the format's specification, qoiformat.org) ------------------------------------------
def decode_qoi(data: bytes) -> np.ndarray:
    if len(data) < 22 or data[:4] != b"qoif":
        raise ImageError("not a QOI image (no 'qoif' header)")
    width, height, channels, _ = struct.unpack(">IIBB", data[4:14])
    if not width or not height or channels not in (3, 4) or width * height > 4096 * 4096:
        raise ImageError(f"QOI header: {width}x{height}, {channels} channels")
    total = width * height
    out = bytearray(total * 4)
    index = [(0, 0, 0, 0)] * 64
    r, g, b, a = 0, 0, 0, 255
    pos, end = 14, len(data) - 8       # the stream ends with 7 zero bytes and a 1
    n = 0
    while n < total:
        if pos >= end:
            raise ImageError(f"QOI stream ends after {n} of {total} pixels")
        byte = data[pos]
        pos += 1
        if byte == 0xFE:
            r, g, b = data[pos], data[pos + 1], data[pos + 2]
            pos += 3
        elif byte == 0xFF:
            r, g, b, a = data[pos], data[pos + 1], data[pos + 2], data[pos + 3]
            pos += 4
        elif byte >> 6 == 0:
            r, g, b, a = index[byte]
        elif byte >> 6 == 1:
            r = (r + ((byte >> 4) & 3) - 2) & 255
            g = (g + ((byte >> 2) & 3) - 2) & 255
            b = (b + (byte & 3) - 2) & 255
        elif byte >> 6 == 2:
            dg = (byte & 0x3F) - 32
            second = data[pos]
            pos += 1
            g = (g + dg) & 255
            r = (r + dg + (second >> 4) - 8) & 255
            b = (b + dg + (second & 15) - 8) & 255
        else:                                    # a run of the previous pixel
            run = min((byte & 0x3F) + 1, total - n)
            out[n * 4:(n + run) * 4] = bytes((r, g, b, a)) * run
            n += run
            continue
        index[(r * 3 + g * 5 + b * 7 + a * 11) % 64] = (r, g, b, a)
        out[n * 4:n * 4 + 4] = bytes((r, g, b, a))
        n += 1
    return np.frombuffer(bytes(out), np.uint8).reshape(height, width, 4)


# -- PNG ----------------------------------------------------------------------------------------
def _chunks(data: bytes):
    if data[:8] != PNG_SIGNATURE:
        raise ImageError("not a PNG image (no PNG signature)")
    pos = 8
    while pos + 8 <= len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        yield kind, data[pos + 8:pos + 8 + length]
        pos += 12 + length


_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}     # colour type -> samples per pixel


def decode_png(data: bytes) -> np.ndarray:
    header, palette, alpha, idat = None, None, None, []
    for kind, body in _chunks(data):
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body[:13])
        elif kind == b"PLTE":
            palette = np.frombuffer(body, np.uint8).reshape(-1, 3)
        elif kind == b"tRNS":
            alpha = np.frombuffer(body, np.uint8)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
    if header is None:
        raise ImageError("PNG without its IHDR header")
    width, height, depth, colour, _, _, interlace = header
    if colour not in _CHANNELS or depth not in (8, 16) or interlace:
        raise ImageError(f"PNG of colour type {colour}, depth {depth}, interlace {interlace}: "
                         f"only 8- and 16-bit, not interlaced, are read")
    samples = _CHANNELS[colour]
    bpp = samples * depth // 8                   # bytes per pixel, the filters' distance
    stride = width * bpp
    try:
        raw = np.frombuffer(zlib.decompress(b"".join(idat)), np.uint8)
    except zlib.error as exc:
        raise ImageError(f"PNG image data: {exc}") from None
    if raw.size < height * (stride + 1):
        raise ImageError("PNG image data cut short")
    rows = raw[:height * (stride + 1)].reshape(height, stride + 1)
    image = np.zeros((height, stride), np.uint8)
    prior = np.zeros(stride, np.int32)
    for y in range(height):
        kind, line = rows[y, 0], rows[y, 1:].astype(np.int32)
        if kind == 1:        # Sub: a running sum along the row, per byte of the pixel
            line = np.cumsum(line.reshape(width, bpp), axis=0).reshape(-1) & 255
        elif kind == 2:
            line = (line + prior) & 255
        elif kind in (3, 4):   # Average, Paeth: each byte needs the one just decoded
            line = np.array(_sequential(kind, line.tolist(), prior.tolist(), bpp), np.int32)
        elif kind != 0:
            raise ImageError(f"PNG row {y}: filter type {kind}")
        image[y] = line
        prior = line
    pixels = image.reshape(height, width, bpp)
    if depth == 16:
        pixels = pixels[:, :, 0::2]              # the high byte of each sample
    return _rgba(pixels, colour, palette, alpha)


def _sequential(kind: int, line: list[int], prior: list[int], bpp: int) -> list[int]:
    """One row's Average (3) or Paeth (4) filter undone, in plain ints (a byte depends on the
    one decoded just before it, so no array operation does it)."""
    out = line
    for x in range(len(out)):
        left = out[x - bpp] if x >= bpp else 0
        up = prior[x]
        if kind == 3:
            out[x] = (out[x] + ((left + up) >> 1)) & 255
            continue
        corner = prior[x - bpp] if x >= bpp else 0
        pa, pb, pc = abs(up - corner), abs(left - corner), abs(left + up - 2 * corner)
        out[x] = (out[x] + (left if pa <= pb and pa <= pc else up if pb <= pc else corner)) & 255
    return out


def _rgba(pixels: np.ndarray, colour: int, palette, alpha) -> np.ndarray:
    h, w = pixels.shape[:2]
    out = np.full((h, w, 4), 255, np.uint8)
    if colour == 3:
        if palette is None:
            raise ImageError("PNG with a palette colour type and no PLTE")
        idx = pixels[:, :, 0]
        out[:, :, :3] = palette[np.minimum(idx, len(palette) - 1)]
        if alpha is not None:
            full = np.full(256, 255, np.uint8)
            full[:len(alpha)] = alpha
            out[:, :, 3] = full[idx]
    elif colour in (0, 4):
        out[:, :, :3] = pixels[:, :, :1]
        if colour == 4:
            out[:, :, 3] = pixels[:, :, 1]
    else:
        out[:, :, :pixels.shape[2]] = pixels
    return out


def encode_png(pixels: np.ndarray) -> bytes:
    """An RGBA PNG (every row unfiltered: small pictures, compressed all the same)."""
    h, w = pixels.shape[:2]
    rows = np.concatenate([np.zeros((h, 1), np.uint8), pixels.reshape(h, w * 4)], axis=1)

    def chunk(kind: bytes, body: bytes) -> bytes:
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF))
    return (PNG_SIGNATURE + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(rows.tobytes(), 9)) + chunk(b"IEND", b""))


# -- shrinking ------------------------------------------------------------------------------------
def fitted(width: int, height: int, box: int = MINIATURE) -> tuple[int, int]:
    """The size Pillow's ``thumbnail((box, box))`` gives (Moonraker's miniature): the aspect
    kept, the long side ``box``; a picture already inside the box keeps its size."""
    if width <= box and height <= box:
        return width, height
    aspect = width / height
    if aspect >= 1:
        candidates = (int(np.floor(box / aspect)), int(np.ceil(box / aspect)))
        return box, max(min(candidates, key=lambda n: abs(aspect - box / n) if n else 0), 1)
    candidates = (int(np.floor(box * aspect)), int(np.ceil(box * aspect)))
    return max(min(candidates, key=lambda n: abs(aspect - n / box)), 1), box


def _weights(source: int, target: int) -> np.ndarray:
    """(target, source): how much of each source pixel falls in each target pixel (area
    averaging, each row summing to 1)."""
    edges = np.arange(target + 1) * (source / target)
    left, right = edges[:-1, None], edges[1:, None]
    cells = np.arange(source)[None, :]
    overlap = np.clip(np.minimum(right, cells + 1) - np.maximum(left, cells), 0, None)
    return overlap / overlap.sum(axis=1, keepdims=True)


def shrink(pixels: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``pixels`` at ``size`` (width, height), each new pixel the area average of the ones it
    covers (colours weighted by their alpha, so a transparent edge does not darken)."""
    w, h = size
    if (h, w) == pixels.shape[:2]:
        return pixels
    rows, cols = _weights(pixels.shape[0], h), _weights(pixels.shape[1], w)
    data = pixels.astype(np.float64)
    alpha = data[:, :, 3:] / 255.0
    premultiplied = np.concatenate([data[:, :, :3] * alpha, alpha], axis=2)
    small = np.tensordot(np.tensordot(rows, premultiplied, axes=(1, 0)), cols,
                         axes=(1, 1)).transpose(0, 2, 1)
    a = small[:, :, 3:]
    colour = np.where(a > 0, small[:, :, :3] / np.maximum(a, 1e-12), 0)
    out = np.concatenate([colour, a * 255.0], axis=2)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def miniature(pixels: np.ndarray) -> np.ndarray:
    h, w = pixels.shape[:2]
    return shrink(pixels, fitted(w, h))
