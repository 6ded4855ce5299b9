"""Incoming OSC datagrams, checked before python-osc reads them: hostile traffic never stops or stalls the show.

python-osc's parser and dispatcher are not safe on hostile input (a bundle element of size -4 loops for ever, a
1000-deep bundle overflows the stack, an address of 300 ``*`` is compiled into a regular expression that takes
tens of seconds, a non-UTF-8 address raises). So a datagram is walked here first, with every size checked against
the datagram and the nesting and the message count bounded, and each message's address and type tags are read
as bytes and matched by exact string: only ``/face/frame`` with exactly the frame's type tags and ``/face/end``
go on, to python-osc's ``OscMessage`` for the arguments. Everything else is a counted drop with a reason.
"""

from __future__ import annotations

from pythonosc.osc_message import OscMessage

from stream.osc.wire import END, FRAME_IN

BUNDLE = b"#bundle\x00"
MAX_DEPTH = 8  # bundles inside bundles: ours are one deep
MAX_MESSAGES = 32  # messages in one datagram: ours carry one to three
MAX_ADDRESS = 1024  # bytes an address may take
FRAME_TAGS = b",idiiib"  # int32 index, float64 time, int32 chunk, chunks, first point, blob
_FRAME = FRAME_IN.encode()
_END = END.encode()


class Dropped(Exception):  # noqa: N818 - a reason to drop, raised and counted
    """A datagram (or one of its messages) that cannot be used, with the reason it is counted under."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def elements(
    data: memoryview, max_messages: int = MAX_MESSAGES, depth: int = 0, out: list | None = None
) -> list[memoryview]:
    """The messages of a datagram in order: the datagram itself, or a bundle's elements, recursively (at most
    ``max_messages``: VMC's bone bundles need more than ``/face/frame``'s).

    Raises
    ------
    Dropped
        ``unparsable`` (a size outside the datagram, not a multiple of 4, a bundle shorter than its header),
        ``too_deep`` (more than ``MAX_DEPTH`` bundles inside each other), ``too_many_messages``, ``empty_bundle``
        (a bundle, and the bundles inside it, without a message: a datagram that carries nothing is counted too).
    """
    out = [] if out is None else out
    if bytes(data[:8]) != BUNDLE:
        if len(out) >= max_messages:
            raise Dropped("too_many_messages")
        out.append(data)
        return out
    if depth >= MAX_DEPTH:
        raise Dropped("too_deep")
    if len(data) < 16:
        raise Dropped("unparsable")
    pos, end = 16, len(data)
    while pos < end:
        if pos + 4 > end:
            raise Dropped("unparsable")
        size = int.from_bytes(data[pos : pos + 4], "big", signed=True)
        if size <= 0 or size % 4 or pos + 4 + size > end:
            raise Dropped("unparsable")
        elements(data[pos + 4 : pos + 4 + size], max_messages, depth + 1, out)
        pos += 4 + size
    if depth == 0 and not out:
        raise Dropped("empty_bundle")
    return out


def osc_string(data: memoryview, pos: int, limit: int) -> tuple[bytes, int]:
    """The NUL-terminated, 4-padded OSC string at ``pos`` (at most ``limit`` bytes) and the position after it."""
    window = bytes(data[pos : pos + limit])
    nul = window.find(b"\x00")
    if nul < 0:
        raise Dropped("unparsable")
    return window[:nul], pos + (nul + 4) // 4 * 4


def message(data: memoryview) -> tuple[str, list]:
    """One message element: its address (``/face/frame`` or ``/face/end``) and arguments.

    Raises
    ------
    Dropped
        ``bad_address`` (not a printable ASCII OSC address), ``unknown_address`` (any other address, patterns
        included: they are never expanded), ``bad_arguments`` (a frame whose type tags are not exactly the
        frame's), ``unparsable`` (python-osc cannot read it).
    """
    if len(data) % 4 or len(data) < 4:
        raise Dropped("unparsable")
    address, pos = osc_string(data, 0, MAX_ADDRESS)
    if not address.startswith(b"/") or not all(0x21 <= b <= 0x7E for b in address):
        raise Dropped("bad_address")
    if address == _END:
        return END, []
    if address != _FRAME:
        raise Dropped("unknown_address")
    tags, _ = osc_string(data, pos, 64)
    if tags != FRAME_TAGS:
        raise Dropped("bad_arguments")
    try:
        parsed = OscMessage(bytes(data))
        return FRAME_IN, list(parsed.params)
    except Exception:  # noqa: BLE001 - hostile input: whatever python-osc raises, the datagram is dropped
        raise Dropped("unparsable") from None
