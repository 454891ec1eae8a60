"""PNG chunks OpenCV does not write: ``sBIT`` (significant bits), added to the encoded bytes.

A PNG file is an 8-byte signature followed by chunks, each ``length`` (4 bytes, big-endian,
of the data alone), ``type`` (4 ASCII letters), ``data`` and a CRC-32 of type and data. The
PNG specification (section 11.3.3.4) places ``sBIT`` before ``PLTE`` and the first ``IDAT``;
:func:`add_sbit` puts it right after ``IHDR``, which always satisfies that.

A 12-bit sensor image is stored in a 16-bit PNG with its digital numbers as they are (0 to
4095, not scaled up); ``sBIT`` = 12 tells a viewer or loader that only 12 bits carry data.
"""

from __future__ import annotations

import struct
import zlib

from cornersim.errors import CornersimError

#: The 8 bytes every PNG file starts with.
SIGNATURE = b"\x89PNG\r\n\x1a\n"

#: Channels per pixel of each IHDR colour type (0 grey, 2 RGB, 3 palette, 4 grey+alpha, 6 RGBA).
CHANNELS = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}


def chunk(kind: bytes, data: bytes) -> bytes:
    """One PNG chunk: length, type, data, CRC-32 of type and data."""
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def chunks(png: bytes) -> list[tuple[bytes, bytes]]:
    """The ``(type, data)`` of every chunk of a PNG byte string, CRCs checked.

    Raises
    ------
    CornersimError
        If the bytes are not a well-formed PNG.
    """
    if not png.startswith(SIGNATURE):
        raise CornersimError("not a PNG file (bad signature)")
    out, pos = [], len(SIGNATURE)
    while pos < len(png):
        if pos + 12 > len(png):
            raise CornersimError("PNG file is truncated")
        (length,) = struct.unpack(">I", png[pos:pos + 4])
        kind, data = png[pos + 4:pos + 8], png[pos + 8:pos + 8 + length]
        (crc,) = struct.unpack(">I", png[pos + 8 + length:pos + 12 + length])
        if len(data) != length or zlib.crc32(kind + data) != crc:
            raise CornersimError(f"PNG chunk {kind!r} is truncated or corrupt")
        out.append((kind, data))
        pos += 12 + length
    return out


def add_sbit(png: bytes, bits: int) -> bytes:
    """``png`` with an ``sBIT`` chunk of ``bits`` significant bits per channel after ``IHDR``.

    Parameters
    ----------
    png : bytes
        An encoded PNG without ``sBIT`` (OpenCV's output).
    bits : int
        Significant bits of every channel, in [1, bit depth].

    Raises
    ------
    CornersimError
        If ``bits`` is outside [1, bit depth] or the bytes are not a PNG.
    """
    parsed = chunks(png)
    if not parsed or parsed[0][0] != b"IHDR":
        raise CornersimError("PNG file does not start with IHDR")
    ihdr = parsed[0][1]
    depth, colour = ihdr[8], ihdr[9]
    depth = 8 if colour == 3 else depth  # a palette's entries are 8-bit
    if not 1 <= bits <= depth:
        raise CornersimError(f"significant bits must be in [1, {depth}], got {bits}")
    end_of_ihdr = len(SIGNATURE) + 12 + len(ihdr)
    sbit = chunk(b"sBIT", bytes([bits]) * CHANNELS[colour])
    return png[:end_of_ihdr] + sbit + png[end_of_ihdr:]


def read_sbit(png: bytes) -> tuple[int, ...] | None:
    """The ``sBIT`` values of a PNG byte string (one per channel), or None without one."""
    for kind, data in chunks(png):
        if kind == b"sBIT":
            return tuple(data)
    return None
