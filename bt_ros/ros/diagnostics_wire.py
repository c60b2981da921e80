"""/diagnostics as bytes: the CDR encoding of a one-status DiagnosticArray, joined from
cached pieces.

Why: publishing a DiagnosticArray that lists 1000 node statuses converted 2000 Python
strings to C and serialized them again every status_period (about 4 ms on the dev VM),
though nearly all of them repeat from report to report. In CDR (XCDR1, little endian,
as rmw_fastrtps writes it) a string is a 4-aligned uint32 length (bytes + 1), the
UTF-8 bytes and a NUL; a KeyValue is two strings. From an aligned offset, the encoding
of a KeyValue is always the same bytes, so each one is cached by (key, value) and a
report is the header, the status fields and the cached pieces with the padding before
each; the publisher sends the bytes as they are (``Publisher.publish`` of ``bytes``).
``test/test_diagnostics_wire.py`` checks the bytes against rclpy's ``serialize_message``.
No rclpy import: the bytes are the whole interface.
"""
from __future__ import annotations

import struct

from bt_ros.bounds import encodable

#: Encapsulation header: CDR, little endian, no options.
CDR_LE = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
#: Zero bytes that align an offset with this remainder modulo 4 to the next multiple of 4.
_PADS = (b"", b"\x00\x00\x00", b"\x00\x00", b"\x00")


def _utf8(text: str) -> bytes:
    """The bytes of a ROS string: UTF-8 (lone surrogates escaped, as ``safe_text`` does),
    cut at the first NUL as the C type support sends a ``char *``."""
    data = encodable(text).encode("utf-8")
    nul = data.find(b"\x00")
    return data if nul < 0 else data[:nul]


def _string(data: bytes) -> bytes:
    """An encoded string starting at an aligned offset (length, bytes, NUL)."""
    return _U32.pack(len(data) + 1) + data + b"\x00"


def _key_value(key: str, value: str) -> tuple[bytes, int]:
    """(encoding of KeyValue(key, value) from an aligned offset, its end modulo 4)."""
    k = _string(_utf8(key))
    v = _string(_utf8(value))
    body = k + _PADS[len(k) % 4] + v
    return body, len(body) % 4


class DiagnosticsEncoder:
    """Builds the bytes of DiagnosticArray(header.stamp, [DiagnosticStatus(...)])."""

    def __init__(self, cache_slack: int = 256) -> None:
        self._cache: dict[tuple[str, str], tuple[bytes, int]] = {}
        self._slack = cache_slack

    def encode(self, stamp_ns: int, level: bytes, name: str, message: str, hardware_id: str,
               values: list[tuple[str, str]], frame_id: str = "") -> bytes:
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        parts = [CDR_LE, _STAMP.pack(sec, nanosec), _string(_utf8(frame_id))]
        pos = 8 + len(parts[2])  # offset from the start of the payload (after CDR_LE)
        # status: a sequence (4-aligned length) of one DiagnosticStatus
        parts.append(_PADS[pos % 4])
        pos += len(parts[-1])
        parts.append(_U32.pack(1) + level[:1])  # sequence length, then the octet level
        pos += 5
        for text in (name, message, hardware_id):
            pad = _PADS[pos % 4]
            encoded = _string(_utf8(text))
            parts.append(pad)
            parts.append(encoded)
            pos += len(pad) + len(encoded)
        pad = _PADS[pos % 4]
        parts.append(pad)
        parts.append(_U32.pack(len(values)))
        end = (pos + len(pad) + 4) % 4  # 0: aligned
        cache = self._cache
        if len(cache) > 2 * len(values) + self._slack:
            cache.clear()
        append = parts.append
        for pair in values:  # most pairs (node paths and statuses) repeat from report to report
            piece = cache.get(pair)
            if piece is None:
                piece = cache[pair] = _key_value(*pair)
            append(_PADS[end])
            append(piece[0])
            end = piece[1]
        return b"".join(parts)
