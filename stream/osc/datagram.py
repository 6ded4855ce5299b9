"""Incoming OSC datagrams, checked before python-osc reads them: hostile traffic never stops or stalls the show.

python-osc's parser and dispatcher are not safe on hostile input (a bundle element of size -4 loops for ever, a
1000-deep bundle overflows the stack, an address of 300 ``*`` is compiled into a regular expression that takes
tens of seconds, a non-UTF-8 address raises). So a datagram is walked here first, with every size checked against
the datagram and the nesting, the bundles and the messages bounded, and each message's address and type tags are
read as bytes and matched by exact string: only ``/face/frame`` with exactly the frame's type tags and ``/face/end``
go on. Everything else is a counted drop with a reason.

A frame's arguments then sit at fixed places (int32, float64, three int32, a blob), so they are read with one
``struct`` call (`frame_arguments`, the same values python-osc's ``OscMessage`` reads, tested on every kind of
datagram): python-osc copies the rest of the datagram for each argument it reads, which made a 64 KB frame cost
0.4 ms.
"""

from __future__ import annotations

import struct

from stream.osc.wire import END, FRAME_IN

BUNDLE = b"#bundle\x00"
MAX_DEPTH = 8  # bundles inside bundles: ours are one deep
MAX_BUNDLES = 16  # bundles in one datagram, nested or side by side: ours have one
MAX_MESSAGES = 32  # messages in one datagram: ours carry one to three
MAX_ADDRESS = 1024  # bytes an address may take
FRAME_TAGS = b",idiiib"  # int32 index, float64 time, int32 chunk, chunks, first point, blob
_FRAME = FRAME_IN.encode()
_END = END.encode()
_FRAME_TAGS = FRAME_TAGS + b"\x00"
_PRINTABLE = bytes(range(0x21, 0x7F))  # what an address may hold (deleted by translate: what is left is not)
_SIZE = struct.Struct(">i")
_FRAME_HEAD = struct.Struct(">idiiii")  # index, time, chunk, chunks, first point, the blob's size


class Dropped(Exception):  # noqa: N818 - a reason to drop, raised and counted
    """A datagram (or one of its messages) that cannot be used, with the reason it is counted under."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def elements(data: bytes | bytearray | memoryview, max_messages: int = MAX_MESSAGES) -> list[bytes]:
    """The messages of a datagram in order, each a copy (bytes): the datagram itself, or a bundle's elements,
    recursively (at most ``max_messages``: VMC's bone bundles need more than ``/face/frame``'s).

    The walk visits at most ``max_messages`` messages and `MAX_BUNDLES` bundles, so its cost is bounded whatever
    the datagram holds (a 64 KB bundle of 3,000 empty bundles is refused at the seventeenth); every step is a
    bytes method, nothing is read byte by byte in Python.

    Raises
    ------
    Dropped
        ``unparsable`` (a size outside the datagram, not a multiple of 4, a bundle shorter than its header),
        ``too_deep`` (more than ``MAX_DEPTH`` bundles inside each other), ``too_many_messages`` (more than
        ``max_messages`` messages or `MAX_BUNDLES` bundles), ``empty_bundle`` (a bundle, and the bundles inside it,
        without a message: a datagram that carries nothing is counted too).
    """
    raw = data if isinstance(data, bytes) else bytes(data)
    if not raw.startswith(BUNDLE):
        return [raw]
    out: list[bytes] = []
    _walk(raw, 0, len(raw), max_messages, 0, out, [0])
    if not out:
        raise Dropped("empty_bundle")
    return out


def _walk(raw: bytes, start: int, end: int, max_messages: int, depth: int, out: list[bytes], bundles: list[int]):
    """The elements of the bundle at ``raw[start:end]`` into `out` (`bundles`: the bundles seen so far)."""
    if depth >= MAX_DEPTH:
        raise Dropped("too_deep")
    bundles[0] += 1
    if bundles[0] > MAX_BUNDLES:
        raise Dropped("too_many_messages")
    if end - start < 16:
        raise Dropped("unparsable")
    pos = start + 16
    while pos < end:
        if pos + 4 > end:
            raise Dropped("unparsable")
        (size,) = _SIZE.unpack_from(raw, pos)
        pos += 4
        if size <= 0 or size % 4 or pos + size > end:
            raise Dropped("unparsable")
        if raw.startswith(BUNDLE, pos, pos + size):
            _walk(raw, pos, pos + size, max_messages, depth + 1, out, bundles)
        else:
            if len(out) >= max_messages:
                raise Dropped("too_many_messages")
            out.append(raw[pos : pos + size])
        pos += size


def osc_string(data: bytes, pos: int, limit: int) -> tuple[bytes, int]:
    """The NUL-terminated, 4-padded OSC string at ``pos`` (at most ``limit`` bytes) and the position after it."""
    nul = data.find(b"\x00", pos, pos + limit)
    if nul < 0:
        raise Dropped("unparsable")
    return data[pos:nul], pos + (nul - pos + 4) // 4 * 4


def printable_address(address: bytes) -> bool:
    """Whether `address` is an OSC address of printable ASCII (``/`` first)."""
    return address.startswith(b"/") and not address.translate(None, _PRINTABLE)


def message(data: bytes | memoryview) -> tuple[str, list]:
    """One message element: its address (``/face/frame`` or ``/face/end``) and arguments.

    Raises
    ------
    Dropped
        ``bad_address`` (not a printable ASCII OSC address), ``unknown_address`` (any other address, patterns
        included: they are never expanded), ``bad_arguments`` (a frame whose type tags are not exactly the
        frame's), ``unparsable`` (shorter than its arguments: `frame_arguments`).
    """
    raw = data if isinstance(data, bytes) else bytes(data)
    if len(raw) % 4 or len(raw) < 4:
        raise Dropped("unparsable")
    address, pos = osc_string(raw, 0, MAX_ADDRESS)
    if address == _END:
        return END, []
    if address != _FRAME:
        raise Dropped("unknown_address" if printable_address(address) else "bad_address")
    if not raw.startswith(_FRAME_TAGS, pos):
        osc_string(raw, pos, 64)  # no type tags at all: unparsable
        raise Dropped("bad_arguments")
    return FRAME_IN, frame_arguments(raw, pos + len(_FRAME_TAGS))


def frame_arguments(raw: bytes, pos: int) -> list:
    """A ``/face/frame`` message's arguments, ``raw[pos:]`` after its type tags: [index, time, chunk, chunks,
    first, blob] (the blob a copy).

    Raises
    ------
    Dropped
        ``unparsable``: the message is shorter than its arguments, or the blob's size is negative.
    """
    if len(raw) < pos + _FRAME_HEAD.size:
        raise Dropped("unparsable")
    index, time_s, chunk, chunks, first, size = _FRAME_HEAD.unpack_from(raw, pos)
    start = pos + _FRAME_HEAD.size
    if size < 0 or start + size > len(raw):
        raise Dropped("unparsable")
    return [index, time_s, chunk, chunks, first, raw[start : start + size]]
