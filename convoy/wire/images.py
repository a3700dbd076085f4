"""Image dimensions read from an encoded frame's header, before anything is decoded.

A 300 KB PNG can claim 10000×10000 pixels (300 MB once decoded); a follower must refuse it from the
header, on a budget of a few microseconds, instead of decoding it. :func:`image_size` reads the
size that a JPEG (its SOF segment) or a PNG (its IHDR chunk) declares and returns None for anything
else, truncated or malformed: only JPEG and PNG are accepted as encoded frames.
"""

from __future__ import annotations

_PNG = b"\x89PNG\r\n\x1a\n"
# Start-of-frame markers: baseline, extended, progressive, lossless (not DHT C4, JPG C8, DAC CC).
_SOF = frozenset((0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF))
_STANDALONE = frozenset((0x01, *range(0xD0, 0xD8)))  # TEM, RST0-7: no length field
_SOS = 0xDA


def image_size(data: bytes | bytearray | memoryview) -> tuple[int, int] | None:
    """(width, height) declared by a JPEG or PNG header, or None if ``data`` is neither (or malformed)."""
    if isinstance(data, memoryview):
        data = data.tobytes()
    if data[:8] == _PNG:
        return _png_size(data)
    if data[:2] == b"\xff\xd8":
        return _jpeg_size(data)
    return None


def _png_size(data: bytes | bytearray) -> tuple[int, int] | None:
    if len(data) < 24 or data[12:16] != b"IHDR":
        return None
    w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    return (w, h) if w > 0 and h > 0 else None


def _jpeg_size(data: bytes | bytearray) -> tuple[int, int] | None:
    i, n = 2, len(data)
    while i + 4 <= n:  # every pass moves i forward by at least 2 bytes: bounded by len(data)
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in _STANDALONE:
            i += 2
            continue
        if marker == _SOS or marker == 0xD9:  # scan data or end of image before any frame header
            return None
        length = int.from_bytes(data[i + 2 : i + 4], "big")
        if length < 2:
            return None
        if marker in _SOF:
            if i + 9 > n:
                return None
            h, w = int.from_bytes(data[i + 5 : i + 7], "big"), int.from_bytes(data[i + 7 : i + 9], "big")
            return (w, h) if w > 0 and h > 0 else None
        i += 2 + length
    return None
