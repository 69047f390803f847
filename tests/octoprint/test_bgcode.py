"""Binary G-code decoding against files written by others' code: gcode-lib's writer, the
heatshrink2 library's compressor, and gcode-lib's own MeatPack decoder as a second opinion."""
from __future__ import annotations

import struct
import zlib

import heatshrink2
import pytest

from c5xd.octoprint import bgcode

TEXT = "".join(
    f"G1 X{10 + i * 0.125:.3f} Y{20 - i * 0.5:.2f} Z0.2 E{i * 0.0315:.4f} F1800 ; bead {i}\n"
    for i in range(400)) + "M104 S0\nM140 S0\nT0\nG28 X Y\n"


def _block(kind: int, payload: bytes, compression: int, params: bytes) -> bytes:
    """One block as the format's description lays it out (header, parameters, data, CRC32)."""
    if compression == bgcode.NONE:
        stored, head = payload, struct.pack("<HHI", kind, compression, len(payload))
    else:
        stored = (zlib.compress(payload) if compression == bgcode.DEFLATE else
                  heatshrink2.compress(payload, window_sz2=11 if compression ==
                                       bgcode.HEATSHRINK_11_4 else 12, lookahead_sz2=4))
        head = struct.pack("<HHII", kind, compression, len(payload), len(stored))
    body = head + params + stored
    return body + struct.pack("<I", zlib.crc32(body))


def _file(*blocks: bytes) -> bytes:
    return b"GCDE" + struct.pack("<IH", 1, 1) + b"".join(blocks)


def _meatpack(text: str, no_spaces: bool = False) -> bytes:
    """MeatPack as the protocol describes it (two 4-bit codes a byte, low first; 0xF escapes
    the next whole byte; 0xFF 0xFF CMD signals), for the decoders to read."""
    alphabet = bgcode.PACKED.replace(" ", "E") if no_spaces else bgcode.PACKED
    if no_spaces:
        text = "\n".join(line.split(";")[0].replace(" ", "") for line in text.split("\n"))
    out = bytearray(b"\xff\xff\xfb" + (b"\xff\xff\xf7" if no_spaces else b""))
    tail = ""
    if len(text) % 2:
        text, tail = text[:-1], text[-1]
    for a, b in zip(text[::2], text[1::2]):
        codes = [alphabet.index(c) if c in alphabet else 0xF for c in (a, b)]
        out.append(codes[0] | codes[1] << 4)
        out += bytes(ord(c) for c, code in zip((a, b), codes) if code == 0xF)
    if tail:
        out += b"\xff\xff\xfa" + tail.encode()
    return bytes(out)


def test_gcode_libs_own_writer_decodes_to_the_same_text():
    from gcode_lib import write_bgcode
    assert bgcode.decode_text(write_bgcode(TEXT)) == TEXT


@pytest.mark.parametrize("compression", [bgcode.NONE, bgcode.DEFLATE, bgcode.HEATSHRINK_11_4,
                                         bgcode.HEATSHRINK_12_4])
def test_every_compression_with_metadata_and_a_thumbnail(compression):
    meta = b"Producer=PrusaSlicer 2.7.1\n"
    data = _file(_block(0, meta, bgcode.DEFLATE, b"\0\0"),
                 _block(3, b"printer_model=MK4\n", compression, b"\0\0"),
                 _block(5, b"\x89PNG" + bytes(200), compression, struct.pack("<HHH", 0, 16, 16)),
                 _block(1, TEXT[:5000].encode(), compression, b"\0\0"),
                 _block(1, TEXT[5000:].encode(), compression, b"\0\0"))
    assert bgcode.decode_text(data) == TEXT


@pytest.mark.parametrize("encoding", [bgcode.ENCODING_MEATPACK,
                                      bgcode.ENCODING_MEATPACK_COMMENTS])
def test_meatpack_agrees_with_gcode_lib_and_with_the_original(encoding):
    from gcode_lib._bgcode import _meatpack_decode
    packed = _meatpack(TEXT)
    assert len(packed) < 0.75 * len(TEXT)  # it really packs
    data = _file(_block(1, packed, bgcode.HEATSHRINK_12_4, struct.pack("<H", encoding)))
    assert bgcode.decode_text(data) == TEXT == _meatpack_decode(packed)


def test_meatpack_without_spaces_gives_the_words_back():
    from gcode_lib._bgcode import _meatpack_decode
    packed = _meatpack(TEXT, no_spaces=True)
    ours = bgcode.meatpack_text(packed)
    expected = "\n".join(line.split(";")[0].rstrip() for line in TEXT.split("\n"))
    assert ours.splitlines()[:3] == ["G1 X10.000 Y20.00 Z0.2 E0.0000 F1800",
                                     "G1 X10.125 Y19.50 Z0.2 E0.0315 F1800",
                                     "G1 X10.250 Y19.00 Z0.2 E0.0630 F1800"]
    assert ours == expected
    assert ours.replace(" ", "") == _meatpack_decode(packed).replace(" ", "")


@pytest.mark.parametrize("damage, message", [
    (lambda d: d[:-4] + b"\0\0\0\0", r"block 2 \(byte 45\): wrong CRC32 checksum"),
    (lambda d: d[:60], r"block 2 \(byte 45\): the file ends inside the block"),
    (lambda d: d[:10] + struct.pack("<HHI", 1, 9, 5) + d[18:], "unknown compression 9"),
    (lambda d: b"GCDX" + d[4:], "does not start with GCDE"),
    (lambda d: d[:45], "holds no G-code block"),
])
def test_a_damaged_file_is_refused_saying_where(damage, message):
    good = _file(_block(0, b"Producer=PrusaSlicer\n", bgcode.NONE, b"\0\0"),
                 _block(1, TEXT.encode(), bgcode.DEFLATE, b"\0\0"))
    assert bgcode.decode_text(good) == TEXT
    with pytest.raises(ValueError, match=message):
        bgcode.decode_text(damage(good))
