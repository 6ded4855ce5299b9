"""Benchmark: the live OSC input under hostile traffic (issue 9), the processor as a black box in its own process.

The tool learns a model from a real take (the bundled sample by default, with ``python -m stream calibrate``),
starts ``python -m stream run --model M --osc-in 127.0.0.1:P --osc-out 127.0.0.1:Q --lookahead L`` and sends it
the take's ``/face/frame`` datagrams (the project's own ``encode_frame``, in chunks of ``--chunk-bytes``; the take
is played forth and back until the schedule is done) interleaved with at least ``--hostile`` (100,000) hostile
datagrams of every kind in ``KINDS``, each made by its own seeded generator. The outputs
(``/anticipation/frame``, ``/anticipation/stats``) are decoded on this side with python-osc, and compared with a
clean run: the same frames to a fresh processor with no hostile traffic (and that clean run with offline
``anticipate(take, model, horizon=L)``, for information).

How it is paced, and what it sees from outside. Every datagram, valid or not, is sent alone and then the tool
waits until the processor has handled it: its socket's receive queue is empty (``/proc/net/udp``), its main
thread is sleeping again (``/proc/PID/task/PID/stat``) and has run since the send (``schedstat``). The CPU time
the thread spent in between (``schedstat``, in ns) is that datagram's handling time; the wall time is beside it.
A processor still busy after ``--stall`` seconds has stalled; one whose thread is gone has crashed (or ended,
with status 0). A hostile datagram after which output frames leave was taken as a frame (or ended the stream).
A valid frame whose output does not leave when input ``k + L`` is in froze the output; an output frame that
differs from the clean run's (positions, time, components and plans, to the bit) was corrupted.

Hostile traffic comes in episodes: one kind for at least ``L + 1`` frames, a burst of at most ``--per-frame`` (20)
datagrams before each frame (or between its first and second chunks for ``mid_frame``; the chunk flood is one burst,
for one index), so an episode lasts as many frames as its datagrams need; then at least 1.2 s of quiet frames (and
``L + 1``), so an output frame that differs can depend on one episode only: its kind is to blame. First every kind
once (in seeded order), then every kind again. The valid frames go in real time at the take's rate, the bursts
between them: a sender held back for a whole burst would be quiet long enough (the processor's 0.25 s) for three
forged frames from its own socket, agreeing, to be followed as a restart, which is what a real restart looks like.
Before the next episode the tool has seen the processor's next ``/anticipation/stats`` (once a second, within the
quiet frames), so each stretch between two of them holds one kind's datagrams. When a kind crashes, stalls, ends the
stream, is taken as a frame, freezes or corrupts the output, the round stops there (after ``/face/end``, to see how
the processor ends), that kind is set aside and a new round starts with a fresh processor and the other kinds, until
a round runs to its end (or ``--timeout``). Kinds that cost more than ``--limit-ms`` a datagram ``--max-slow`` times
are stopped for the rest of the round, and so is a kind that used up ``--kind-time`` seconds.

The checks (the verdicts; today's processor is expected to fail several):

- frames: every valid frame comes out equal to the clean replay (the last round, all of them; and no kind
  stopped the stream in an earlier round);
- drops: each datagram's generator says which drop reasons (``DROP_REASONS``) it may be counted under, and
  how many counts it adds (a bundle of 5,457 messages: 1 to 5,457); in every stretch between two
  ``/anticipation/stats`` the counters must grow within the ranges of the datagrams sent in it, reason by
  reason and in total (a reason this tool does not know may stand for any), and the last round must have
  received and emitted every frame. The table's ``counted`` column is this check for the kind's own stretches;
- time: no hostile datagram takes more than ``--limit-ms`` (5 ms) of the processor's CPU, and none stalls;
- memory: VmRSS after the first pass of episodes and at the end of the last round differ by at most
  ``--memory-mb`` (1 MB), and no kind grows it by more than that over its bursts (the table's ``rss KB``);
- alive: every processor stayed up and exited with status 0 after ``/face/end``.

Known defects of python-osc 1.10.2 as the processor used it before issue 9 was fixed, which this shows (run it
with ``--root`` on such a checkout, e.g. ``git archive e5eb56f | tar -x -C /tmp/old``): a 300-byte address of stars
stalls the dispatcher for tens of seconds (``star_pattern``); a 28-byte bundle whose element size is -4 loops
forever (``negative_size_bundle``); a 1000-deep nested bundle raises RecursionError (``nested_bundle``); a
non-UTF-8 address or string raises UnicodeDecodeError (``non_utf8_*``); one frame with index 2^31-1 or next+1000
releases 60 missing frames and then drops every real one (``future_index``); an int64 index above 2^31-1 does
the same and crashes the encoder at the flush (``int64_index``); ``/face/*`` matches ``/face/end``
(``wildcard_face``); chunks for one index with a million chunks grow memory (``chunk_flood``); one 64 KB
bundle of 5,457 tiny messages costs tens of ms (``big_bundle``); a 64 KB address costs tens of ms and stays in
``re``'s cache (``address_64k``); malformed patterns and bundle elements are dropped without being counted.
After the fix it still shows a chunk that claims another chunk count than its frame's, or points its frame
already has, taken into the frame being put together (``mid_frame``).

Everything goes over 127.0.0.1; every wait is bounded, the processor is killed at the end in any case. Exit
status 0 unless ``--check`` (then 1 when a check fails).

Run from the repository root (as a module: it imports ``tools.common``)::

    python -m tools.fuzz_osc [--hostile 100000] [--per-frame 20] [--seed 0] [--kinds a,b] [--timeout 300]
                             [--json OUT] [--check] [--root CHECKOUT] [--take TAKE] [--model MODEL]
"""

from __future__ import annotations

import argparse
import functools
import importlib
import json
import math
import os
import platform
import re
import select
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from tools.common import ROOT, add_common_arguments, child_env, tool_parser

SAMPLE = ROOT / "offline" / "data" / "animface_cheeks_sample.npz"
SAMPLE_REFS = "ForeHead_M,ForeHead_L,ForeHead_R,NoseTop"
FRAME_IN = "/face/frame"
FRAME_OUT = "/anticipation/frame"
COMPONENTS = "/anticipation/components"
PLAN = "/anticipation/plan"
STATS = "/anticipation/stats"
END = "/face/end"
# The followed sequence's reach (docs/live.md, "Order"): a frame up to BEHIND before the next one is stale, one
# within WINDOW of it is taken; anything else is held as a possible jump or restart and counted later.
BEHIND, WINDOW = 60, 8
# The drop reasons the generators' expectations name (stream.osc.wire.DROP_REASONS once issue 9 was fixed; the
# first nine are the older list). Counts under a reason not named here may stand for any expectation.
DROP_REASONS = (
    "unparsable",
    "unknown_address",
    "bad_arguments",
    "bad_blob",
    "wrong_point_count",
    "old_frame",
    "repeated_chunk",
    "incomplete_frame",
    "lost_frame",
    "too_deep",
    "too_many_messages",
    "bad_address",
    "bad_index",
    "far_index",
    "bad_value",
    "empty_bundle",
    "other_sender",
    "early_end",
)
MAX_UDP = 65507  # the largest UDP payload over IPv4
INT32_MAX = 2**31 - 1
INT32_MIN = -(2**31)
IMMEDIATELY = 1  # OSC timetag
START_TIMEOUT_S = 60.0
LISTENING = re.compile(r"listening for \S+ on ([0-9.]+):(\d+)")
SO_TIMESTAMPNS = 35  # Linux; Python's socket module does not name it
PER_FRAME = 20  # hostile datagrams before one valid frame at most (but the chunk flood's one burst)
STATS_GAP_S = 1.2  # quiet frames between episodes last this long: the once-a-second stats comes in them
QUIET_NS = 2_000_000  # asleep with an empty socket this long after a send, and not scheduled: it was handled

UNPARSABLE = ("unparsable",)
NOT_OSC = ("unparsable", "bad_address")  # bytes that do not start like OSC
UNKNOWN = ("unknown_address",)
ANY_ADDRESS = ("unknown_address", "bad_address", "unparsable")  # an address no reader should follow
BAD_ARGUMENTS = ("bad_arguments",)
BAD_BLOB = ("bad_blob",)
WRONG_COUNT = ("wrong_point_count",)
OLD = ("old_frame",)
REPEATED = ("repeated_chunk",)


# --- OSC bytes, well-formed and not ------------------------------------------------------------------------


def osc_string(text: bytes) -> bytes:
    """``text``, a NUL and 0-3 more NULs to a multiple of 4 bytes (whatever the bytes are)."""
    data = text + b"\0"
    return data + b"\0" * (-len(data) % 4)


def osc_blob(data: bytes) -> bytes:
    return struct.pack(">i", len(data)) + data + b"\0" * (-len(data) % 4)


def osc_args(tags: str, values: list) -> bytes:
    """The argument bytes of ``tags`` (``",idb"``): one value per tag that carries data.

    ``i`` int32, ``h`` int64, ``f`` float32, ``d`` float64, ``s``/``S`` string (bytes), ``b`` blob, ``c`` int32
    (a char); ``T F N I [ ]`` and unknown tags carry none.
    """
    packers = {"i": ">i", "h": ">q", "f": ">f", "d": ">d", "c": ">i"}
    out = []
    it = iter(values)
    for tag in tags.removeprefix(","):
        if tag in packers:
            out.append(struct.pack(packers[tag], next(it)))
        elif tag in "sS":
            out.append(osc_string(next(it)))
        elif tag == "b":
            out.append(osc_blob(next(it)))
    return b"".join(out)


def osc_message(address: bytes, tags: bytes = b",", args: bytes = b"") -> bytes:
    return osc_string(address) + osc_string(tags) + args


def osc_bundle(elements: list[bytes], timetag: int = IMMEDIATELY) -> bytes:
    return b"#bundle\0" + struct.pack(">Q", timetag) + b"".join(struct.pack(">i", len(e)) + e for e in elements)


def frame_message(
    index: int,
    time_s: float,
    chunk: int,
    chunks: int,
    first: int,
    blob: bytes,
    address: bytes = FRAME_IN.encode(),
    index_tag: str = "i",
) -> bytes:
    """A ``/face/frame`` message as the README lays it out (``index_tag`` ``h`` sends the index as int64)."""
    tags = f",{index_tag}diiib"
    return osc_message(address, tags.encode(), osc_args(tags, [index, time_s, chunk, chunks, first, blob]))


def encode_frame_raw(index: int, time_s: float, positions: np.ndarray, max_datagram: int = 8192) -> list[bytes]:
    """This file's own encoding of a frame, byte for byte the project's ``encode_frame`` (a stand-in).

    Parameters
    ----------
    positions : (N, 3) float
    """
    per = (max_datagram - 96) // 12
    n = positions.shape[0]
    starts = [0, *range(per, n, per)] if n > per else [0]
    bounds = [*starts[1:], n]
    blobs = [np.ascontiguousarray(positions[a:b], dtype="<f4").tobytes() for a, b in zip(starts, bounds, strict=True)]
    return [
        osc_bundle([frame_message(index, time_s, c, len(starts), a, blob)])
        for c, (a, blob) in enumerate(zip(starts, blobs, strict=True))
    ]


def encode_end_raw() -> bytes:
    return osc_bundle([osc_message(END.encode())])


def project_codec() -> tuple[Callable, Callable, tuple[str, ...], str]:
    """``(encode_frame(index, time_s, positions, max_datagram), encode_end(), DROP_REASONS, where)``.

    The project's own encoder wherever a refactor may have moved it; this file's stand-in when none imports.
    """
    for name in ("stream.osc.wire", "stream.osc", "stream.transports.osc", "stream.io.osc", "stream.wire"):
        try:
            module = importlib.import_module(name)
            encode, end, address = module.encode_frame, module.encode_end, module.FRAME_IN
        except (ImportError, AttributeError):
            continue
        reasons = tuple(getattr(module, "DROP_REASONS", DROP_REASONS))
        return functools.partial(encode, address), end, reasons, name
    return encode_frame_raw, encode_end_raw, DROP_REASONS, "tools/fuzz_osc.py (stand-in)"


# --- hostile datagrams: one generator per kind ------------------------------------------------------------


@dataclass(frozen=True)
class Context:
    """Where in the stream a hostile datagram goes.

    Attributes
    ----------
    index : the frame about to be sent (at a frame boundary) or being put together (``mid_frame``)
    points : N, the model's point count
    positions : (N, 3) float32, frame ``index``'s positions, the base of plausible payloads
    time_s : frame ``index``'s time
    previous : the datagrams of frame ``index - 1`` as they were sent
    layout : ``(first_point, count)`` of each chunk of frame ``index``
    mid_frame : chunk 0 of frame ``index`` is in and no other yet
    position : this datagram's place in its burst
    """

    index: int
    points: int
    positions: np.ndarray
    time_s: float = 0.0
    previous: tuple[bytes, ...] = ()
    layout: tuple[tuple[int, int], ...] = ()
    mid_frame: bool = False
    position: int = 0


@dataclass(frozen=True)
class Hostile:
    """One hostile datagram and the drops it should be counted as.

    ``reasons`` are the acceptable drop reasons (None: any), ``low .. high`` how many counts it should add.
    """

    data: bytes
    reasons: tuple[str, ...] | None
    low: int = 1
    high: int = 1
    variant: str = ""
    held: bool = False  # its index lies outside the followed sequence's reach: the processor holds it as a
    # jump or restart that may come to agree, and counts it when the sequence goes on (the next valid frame)


def _pick(rng: np.random.Generator, items):
    return items[int(rng.integers(len(items)))]


def _wrap(rng: np.random.Generator, message: bytes) -> bytes:
    """Mostly in a bundle (the README's framing), sometimes bare (python-osc takes both)."""
    return osc_bundle([message]) if rng.random() < 0.75 else message


def _garbage(rng: np.random.Generator, ctx: Context, count: int | None = None) -> bytes:
    """Plausible but wrong positions: frame ``ctx.index`` plus unit noise, (count, 3) float32 little-endian."""
    count = ctx.points if count is None else count
    base = np.resize(ctx.positions, (count, 3)) if count else np.zeros((0, 3))
    return (base + rng.normal(0.0, 1.0, (count, 3))).astype("<f4").tobytes()


def _old_index(rng: np.random.Generator, ctx: Context, reach: int = 1000) -> int:
    return ctx.index - 1 - int(rng.integers(0, max(1, min(ctx.index, reach))))


def _held(ctx: Context, index: int) -> bool:
    """Whether a frame `index` sent before frame ``ctx.index`` is held as a jump or a restart (``stream.sequence``:
    neither stale nor in the window) rather than dropped at once."""
    return not ctx.index - BEHIND <= index < ctx.index + WINDOW


_NOT_OSC = bytes(b for b in range(256) if b not in b"/#")
_LETTERS = b"abcdefghijklmnopqrstuvwxyz"


def _letters(rng: np.random.Generator, count: int) -> bytes:
    return bytes(np.frombuffer(_LETTERS, dtype=np.uint8)[rng.integers(0, len(_LETTERS), count)])


def random_bytes(rng: np.random.Generator, ctx: Context) -> Hostile:
    """0-1500 random bytes whose first is neither ``/`` nor ``#`` (so no OSC reader can take them)."""
    size = int(rng.integers(0, 1501))
    data = bytearray(rng.bytes(size))
    if size:
        data[0] = _NOT_OSC[int(rng.integers(len(_NOT_OSC)))]
    return Hostile(bytes(data), NOT_OSC, variant="empty" if size == 0 else "random")


def truncated_message(rng: np.random.Generator, ctx: Context) -> Hostile:
    """A bare ``/face/frame`` message for the next frame cut short anywhere (but where it would be whole)."""
    full = frame_message(ctx.index, ctx.time_s, 0, 1, 0, _garbage(rng, ctx))
    whole = len(osc_string(FRAME_IN.encode()))  # cut there, it is a message without arguments
    cut = int(rng.integers(1, len(full) - 1))
    cut += cut >= whole
    return Hostile(full[:cut], UNPARSABLE, variant="cut")


def truncated_bundle(rng: np.random.Generator, ctx: Context) -> Hostile:
    """A ``/face/frame`` bundle for the next frame cut short, never to an empty bundle or a whole message."""
    full = osc_bundle([frame_message(ctx.index, ctx.time_s, 0, 1, 0, _garbage(rng, ctx))])
    cut = int(rng.integers(1, len(full) - 2))
    for whole in (16, 20 + len(osc_string(FRAME_IN.encode()))):
        cut += cut >= whole
    return Hostile(full[:cut], UNPARSABLE, variant="cut")


_WRONG_TAGS: tuple[tuple[str, str, Callable[[int, float, bytes], list], tuple[str, ...]], ...] = (
    # variant, type tags, arguments from (index, time_s, blob), reasons
    ("index_float", ",fdiiib", lambda n, t, b: [float(n), t, 0, 1, 0, b], BAD_ARGUMENTS),
    ("time_int", ",iiiiib", lambda n, t, b: [n, int(t * 1000), 0, 1, 0, b], BAD_ARGUMENTS),
    ("no_blob", ",idiii", lambda n, t, b: [n, t, 0, 1, 0], BAD_ARGUMENTS),
    ("extra_argument", ",idiiibi", lambda n, t, b: [n, t, 0, 1, 0, b, 7], BAD_ARGUMENTS),
    ("chunk_float", ",idfiib", lambda n, t, b: [n, t, 0.0, 1, 0, b], BAD_ARGUMENTS),
    ("index_string", ",sdiiib", lambda n, t, b: [str(n).encode(), t, 0, 1, 0, b], BAD_ARGUMENTS),
    ("blob_string", ",idiiis", lambda n, t, b: [n, t, 0, 1, 0, b"xyz"], BAD_ARGUMENTS),
    ("blob_double", ",idiiid", lambda n, t, b: [n, t, 0, 1, 0, 1.0], BAD_ARGUMENTS),
    ("index_true", ",Tdiiib", lambda n, t, b: [t, 0, 1, 0, b], BAD_ARGUMENTS),
    ("index_nil", ",Ndiiib", lambda n, t, b: [t, 0, 1, 0, b], BAD_ARGUMENTS),
    ("array", ",[idiii]b", lambda n, t, b: [n, t, 0, 1, 0, b], BAD_ARGUMENTS),
    ("all_blobs", ",bbbbbb", lambda n, t, b: [b"\0" * 4] * 5 + [b], BAD_ARGUMENTS),
    ("no_arguments", ",", lambda n, t, b: [], BAD_ARGUMENTS),
    ("no_comma", "idiiib", lambda n, t, b: [n, t, 0, 1, 0, b], ("unparsable", "bad_arguments")),
)


def wrong_type_tags(rng: np.random.Generator, ctx: Context) -> Hostile:
    """``/face/frame`` for the next frame with arguments of the wrong types (each consistent with its tags)."""
    name, tags, values, reasons = _pick(rng, _WRONG_TAGS)
    args = osc_args(tags, values(ctx.index, ctx.time_s, _garbage(rng, ctx)))
    return Hostile(_wrap(rng, osc_message(FRAME_IN.encode(), tags.encode(), args)), reasons, variant=name)


def unknown_type_tags(rng: np.random.Generator, ctx: Context) -> Hostile:
    """``/face/frame`` for the next frame whose type tags hold tags no reader here knows, with or without data.

    python-osc skips an unknown tag without reading its data, so some of these parse as a good frame.
    """
    n, t, blob = ctx.index, ctx.time_s, _garbage(rng, ctx)
    tag = chr(_pick(rng, b"xZ~I"))
    variants = (
        ("trailing", ",idiiib" + tag, [n, t, 0, 1, 0, blob]),
        ("inserted", ",id" + tag + "iiib", [n, t, 0, 1, 0, blob]),
        ("char_with_data", ",idiiicb", [n, t, 0, 1, 0, 12 * ctx.points, blob]),
        ("symbol_with_data", ",idSiiib", [n, t, b"sym", 0, 1, 0, blob]),
    )
    name, tags, values = _pick(rng, variants)
    message = osc_message(FRAME_IN.encode(), tags.encode(), osc_args(tags, values))
    return Hostile(_wrap(rng, message), ("bad_arguments", "unparsable", "bad_blob", "wrong_point_count"), variant=name)


_INVALID_UTF8 = (
    b"\xff",
    b"\xfe\xff",
    b"\xc3\x28",
    b"\xe2\x28\xa1",
    b"\xf0\x28\x8c\xbc",
    b"\x80",
    b"\xed\xa0\x80",
    b"\xc0\xaf",
)


def non_utf8_address(rng: np.random.Generator, ctx: Context) -> Hostile:
    """An address holding bytes that are not UTF-8, with no arguments or a frame's."""
    address = (
        _pick(rng, (b"/face/", b"/", b"/face/frame"))
        + _pick(rng, _INVALID_UTF8)
        + _letters(rng, int(rng.integers(0, 8)))
    )
    if rng.random() < 0.5:
        message = osc_message(address)
    else:
        tags = ",idiiib"
        message = osc_message(
            address, tags.encode(), osc_args(tags, [ctx.index, ctx.time_s, 0, 1, 0, _garbage(rng, ctx)])
        )
    return Hostile(_wrap(rng, message), ANY_ADDRESS, variant="address")


def non_utf8_string(rng: np.random.Generator, ctx: Context) -> Hostile:
    """A string argument that is not UTF-8: as a frame's index, after a frame's blob, or to an unknown address."""
    bad = _letters(rng, int(rng.integers(0, 4))) + _pick(rng, _INVALID_UTF8)
    n, t, blob = ctx.index, ctx.time_s, _garbage(rng, ctx)
    variants = (
        ("index", FRAME_IN.encode(), ",sdiiib", [bad, t, 0, 1, 0, blob], ("unparsable", "bad_arguments")),
        ("extra", FRAME_IN.encode(), ",idiiibs", [n, t, 0, 1, 0, blob, bad], ("unparsable", "bad_arguments")),
        ("unknown_address", b"/x", ",s", [bad], ANY_ADDRESS),
    )
    name, address, tags, values, reasons = _pick(rng, variants)
    return Hostile(_wrap(rng, osc_message(address, tags.encode(), osc_args(tags, values))), reasons, variant=name)


def nested_bundle(rng: np.random.Generator, ctx: Context, depth: int = 1000) -> Hostile:
    """``depth`` bundles, each the only element of the one around it, around one message to an unknown address."""
    data = osc_message(b"/" + _letters(rng, 1))
    timetag = _pick(rng, (IMMEDIATELY, int(rng.integers(2, 2**63))))
    for _ in range(depth):
        data = osc_bundle([data], timetag)
    return Hostile(data, ("unparsable", "too_deep", "unknown_address"), variant=f"depth_{depth}")


def negative_size_bundle(rng: np.random.Generator, ctx: Context) -> Hostile:
    """28 bytes: a bundle header, then an element size of -4 (at offset 16) and 8 more bytes."""
    tail = _pick(rng, (osc_message(b"/x"), osc_message(b"/a"), rng.bytes(8)))
    data = b"#bundle\0" + struct.pack(">Q", IMMEDIATELY) + struct.pack(">i", -4) + tail
    return Hostile(data, UNPARSABLE, variant="minus_4")


def bad_bundle_elements(rng: np.random.Generator, ctx: Context) -> Hostile:
    """A bundle whose only element is malformed: size 0, 3 or past the end, junk, a cut inner bundle."""
    message = osc_message(b"/" + _letters(rng, 1))
    header = b"#bundle\0" + struct.pack(">Q", IMMEDIATELY)
    junk = bytes([_NOT_OSC[int(rng.integers(len(_NOT_OSC)))]]) + rng.bytes(4 * int(rng.integers(1, 16)) - 1)
    variants = (
        ("zero_size", header + struct.pack(">i", 0), UNPARSABLE),
        ("junk_element", header + struct.pack(">i", len(junk)) + junk, NOT_OSC),
        ("size_not_multiple_of_4", header + struct.pack(">i", 3) + message, UNPARSABLE),
        ("size_past_end", header + struct.pack(">i", 1000) + message, ("unparsable", "unknown_address")),
        ("size_max", header + struct.pack(">i", INT32_MAX) + message, ("unparsable", "unknown_address")),
        ("cut_inner_bundle", header + struct.pack(">i", 8) + b"#bundle\0", UNPARSABLE),
        (
            "inner_junk",
            header + struct.pack(">i", 24 + len(junk)) + header + struct.pack(">i", len(junk)) + junk,
            NOT_OSC,
        ),
    )
    name, data, reasons = _pick(rng, variants)
    return Hostile(data, reasons, variant=name)


def star_pattern(rng: np.random.Generator, ctx: Context) -> Hostile:
    """A 300-byte address pattern: ``/`` and 299 ``*``, no arguments."""
    return Hostile(_wrap(rng, osc_message(b"/" + b"*" * 299)), ANY_ADDRESS + ("bad_arguments",), variant="stars_300")


_BRACKETS = (
    b"/" + b"[" * 299,
    b"/face/[",
    b"/face/[!",
    b"/face/[]",
    b"/face/[]]]",
    b"/[",
    b"/face/[z-a]",
    b"/face/[a-",
    b"/[[[]]]",
    b"/face/{",
    b"/" + b"[!" * 100,
    b"/" + b"[]" * 100,
    b"/face/[" + b"*" * 40,
)


def bracket_pattern(rng: np.random.Generator, ctx: Context) -> Hostile:
    """Address patterns of many or malformed ``[`` (none can match a real address), no arguments."""
    if rng.random() < 0.5:
        address = _pick(rng, _BRACKETS)
        name = "fixed"
    else:  # only "[", "]" and "-": a class of these matches no letter and no "/"
        address = b"/" + bytes(np.frombuffer(b"[]-", dtype=np.uint8)[rng.integers(0, 3, int(rng.integers(2, 300)))])
        name = "random"
    return Hostile(_wrap(rng, osc_message(address)), ANY_ADDRESS + ("bad_arguments",), variant=name)


_WILDCARDS = (
    b"/face/*",
    b"/face/?????",
    b"/face/{frame,end}",
    b"/*/end",
    b"/face/[e]nd",
    b"/face/[!x]rame",
    b"/f*/*",
    b"/face/e*",
    b"/face/???",
    b"/*/*",
    b"/face/*e*",
    b"/[f]ace/*",
)


def wildcard_face(rng: np.random.Generator, ctx: Context) -> Hostile:
    """Address patterns that match ``/face/frame`` or ``/face/end`` (``/face/*``), no arguments: never an end."""
    address = _pick(rng, _WILDCARDS)
    return Hostile(
        _wrap(rng, osc_message(address)), ("unknown_address", "bad_arguments"), 1, 2, variant=address.decode()
    )


_UNKNOWN_ADDRESSES = (
    b"/face/frames",
    b"/face/Frame",
    b"/face/frame/",
    b"/face",
    b"/",
    b"/FACE/FRAME",
    b"/anticipation/frame",
    b"/face/end/now",
    b"//face/frame",
    b"/face//frame",
    b"/face/frame\x01",
    b"/face/end2",
    b"/face/endx",
)


def unknown_address(rng: np.random.Generator, ctx: Context) -> Hostile:
    """Near misses of the real addresses and random ones, with no arguments or a frame's."""
    if rng.random() < 0.5:
        address, name = _pick(rng, _UNKNOWN_ADDRESSES), "near_miss"
    else:
        address, name = b"/" + _letters(rng, int(rng.integers(1, 200))), "random"
    if rng.random() < 0.5:
        message = osc_message(address)
    else:
        tags = ",idiiib"
        message = osc_message(
            address, tags.encode(), osc_args(tags, [ctx.index, ctx.time_s, 0, 1, 0, _garbage(rng, ctx)])
        )
    return Hostile(_wrap(rng, message), ("unknown_address", "bad_address"), variant=name)


def _size_64k(rng: np.random.Generator) -> int:
    return int(rng.integers(65000, MAX_UDP + 1))


def datagram_64k(rng: np.random.Generator, ctx: Context) -> Hostile:
    """65,000-65,507 bytes: random, a frame with a 64 KB blob (a multiple of 12 or not), a 64 KB string, a
    64 KB blob to an unknown address."""
    size = _size_64k(rng)
    bundled = rng.random() < 0.5
    room = size - (20 if bundled else 0)
    n, t = ctx.index, ctx.time_s
    name = _pick(rng, ("random", "frame_blob", "frame_odd_blob", "frame_string", "unknown_blob"))
    if name == "random":
        data = bytearray(rng.bytes(size))
        data[0] = _NOT_OSC[int(rng.integers(len(_NOT_OSC)))]
        return Hostile(bytes(data), NOT_OSC, variant=name)
    if name in ("frame_blob", "frame_odd_blob"):
        room -= 48  # address 12, type tags 8, four scalars 24, blob size 4
        length = room // 12 * 12 if name == "frame_blob" else room // 4 * 4 - int(rng.integers(1, 4))
        blob = rng.bytes(length)
        message = frame_message(n, t, 0, 1, 0, blob)
        reasons = WRONG_COUNT if name == "frame_blob" else BAD_BLOB
    elif name == "frame_string":
        blob = _garbage(rng, ctx)
        room -= 12 + 8 + 20 + 4 + len(blob)  # address, type tags, double and 3 ints, the blob
        tags = ",sdiiib"
        message = osc_message(
            FRAME_IN.encode(), tags.encode(), osc_args(tags, [_letters(rng, room // 4 * 4 - 1), t, 0, 1, 0, blob])
        )
        reasons = BAD_ARGUMENTS
    else:
        room -= 4 + 4 + 4  # "/x", ",b", blob size
        message = osc_message(b"/x", b",b", osc_blob(rng.bytes(room // 4 * 4)))
        reasons = UNKNOWN
    return Hostile(osc_bundle([message]) if bundled else message, reasons, variant=name)


def address_64k(rng: np.random.Generator, ctx: Context) -> Hostile:
    """An address of 64 KB of random letters (each one new), no arguments."""
    size = _size_64k(rng)
    bundled = rng.random() < 0.5
    room = size - (20 if bundled else 0) - 4  # the type tags ","
    address = b"/" + _letters(rng, room // 4 * 4 - 2)
    message = osc_message(address)
    return Hostile(osc_bundle([message]) if bundled else message, ANY_ADDRESS, variant="letters")


def big_bundle(rng: np.random.Generator, ctx: Context) -> Hostile:
    """One 64 KB bundle of as many tiny messages as fit (5,457 of ``/a`` .. ``/z`` without arguments)."""
    count = (MAX_UDP - 16) // 12
    letters = _letters(rng, count)
    data = osc_bundle([osc_message(b"/" + letters[i : i + 1]) for i in range(count)])
    return Hostile(data, ("unknown_address", "unparsable", "too_many_messages"), 1, count, variant=f"{count}_messages")


def empty_bundles(rng: np.random.Generator, ctx: Context) -> Hostile:
    """One 64 KB bundle of as many empty bundles as fit (3,249), or of empty bundles then one message at its end:
    walked one by one, each costs a step (3.5 ms a datagram before issue 16)."""
    header = osc_bundle([])
    count = (MAX_UDP - 16) // 20
    if rng.random() < 0.5:
        return Hostile(osc_bundle([header] * count), ("too_many_messages", "empty_bundle"), variant="empty")
    tail = osc_message(b"/" + _letters(rng, 1))
    data = osc_bundle([header] * (count - 1) + [tail])
    return Hostile(data, ("too_many_messages", "unknown_address"), variant="then_a_message")


def absurd_chunks(rng: np.random.Generator, ctx: Context) -> Hostile:
    """``/face/frame`` for the next frame whose chunk header cannot be: no chunks, a negative or past-the-end chunk,
    more chunks than points, first points out of range, a short single chunk, an empty chunk."""
    p = ctx.points
    k = max(1, p // 3)
    variants = (  # name, chunk, chunks, first point, points in the blob
        ("no_chunks", 0, 0, 0, p),
        ("negative_chunks", 0, -1, 0, p),
        ("min_chunks", 0, INT32_MIN, 0, p),
        ("negative_chunk", -1, 1, 0, p),
        ("min_chunk", INT32_MIN, 4, 0, k),
        ("chunk_past_count", 1, 1, 0, p),
        ("max_chunk", INT32_MAX, 2, 0, k),
        ("max_chunks", 0, INT32_MAX, 0, k),
        ("million_chunks", 0, 10**6, 0, 1),
        ("more_chunks_than_points", 0, p + 1, 0, 1),
        ("negative_first", 0, 1, -1, p),
        ("min_first", 0, 2, INT32_MIN, k),
        ("max_first", 0, 1, INT32_MAX, p),
        ("first_near_max", 1, 2, INT32_MAX - k, k),
        ("past_last_point", 1, 2, p - k // 2, k),
        ("short_single_chunk", 0, 1, 0, p - 1),
        ("empty_chunk", 0, 2, 0, 0),
    )
    name, chunk, chunks, first, count = _pick(rng, variants)
    message = frame_message(ctx.index, ctx.time_s, chunk, chunks, first, _garbage(rng, ctx, count))
    return Hostile(_wrap(rng, message), ("wrong_point_count", "bad_arguments"), variant=name)


def nan_values(rng: np.random.Generator, ctx: Context) -> Hostile:
    """NaN, Inf and 1e38 where they have no place: integer fields sent as floats, an old frame full of them."""
    value = _pick(rng, (math.nan, math.inf, -math.inf, 1e38, -1e38))
    n, t, blob = ctx.index, ctx.time_s, _garbage(rng, ctx)
    old = _old_index(rng, ctx, 100)
    variants = (
        ("index_float", ",fdiiib", [value, t, 0, 1, 0, blob], BAD_ARGUMENTS),
        ("index_double", ",ddiiib", [value, t, 0, 1, 0, blob], BAD_ARGUMENTS),
        ("chunks_float", ",idifib", [n, t, 0, value, 0, blob], BAD_ARGUMENTS),
        ("first_double", ",idiidb", [n, t, 0, 1, value, blob], BAD_ARGUMENTS),
        (
            "old_frame_values",
            ",idiiib",
            [old, t, 0, 1, 0, np.full(ctx.points * 3, value, "<f4").tobytes()],
            ("old_frame", "bad_value"),
        ),
        ("old_frame_time", ",idiiib", [old, value, 0, 1, 0, blob], OLD),
    )
    name, tags, values, reasons = _pick(rng, variants)
    message = osc_message(FRAME_IN.encode(), tags.encode(), osc_args(tags, values))
    return Hostile(_wrap(rng, message), reasons, variant=name, held=name.startswith("old") and _held(ctx, old))


def old_index(rng: np.random.Generator, ctx: Context) -> Hostile:
    """A frame already handed on (up to 1000 back), whole or one of its chunks, with wrong positions."""
    old = _old_index(rng, ctx)
    if len(ctx.layout) > 1 and rng.random() < 0.5:
        chunk = int(rng.integers(len(ctx.layout)))
        first, count = ctx.layout[chunk]
        message = frame_message(old, ctx.time_s, chunk, len(ctx.layout), first, _garbage(rng, ctx, count))
        name = "chunk"
    else:
        message = frame_message(old, ctx.time_s, 0, 1, 0, _garbage(rng, ctx))
        name = "whole"
    return Hostile(_wrap(rng, message), OLD, variant=name, held=_held(ctx, old))


def repeated_index(rng: np.random.Generator, ctx: Context) -> Hostile:
    """One of the previous frame's datagrams again, byte for byte."""
    if not ctx.previous:
        return old_index(rng, ctx)
    return Hostile(_pick(rng, ctx.previous), OLD, variant="previous_frame")


def negative_index(rng: np.random.Generator, ctx: Context) -> Hostile:
    """A whole frame with a negative index."""
    index = _pick(rng, (-1, -2, -(ctx.index + 1), INT32_MIN, int(rng.integers(INT32_MIN, 0))))
    message = frame_message(index, ctx.time_s, 0, 1, 0, _garbage(rng, ctx))
    return Hostile(
        _wrap(rng, message), ("old_frame", "bad_index", "bad_arguments"), variant="negative", held=_held(ctx, index)
    )


def future_index(rng: np.random.Generator, ctx: Context) -> Hostile:
    """A whole frame far ahead: next + 1000 (or more), or 2^31 - 1 (or just under)."""
    index = _pick(
        rng,
        (
            ctx.index + 1000,
            min(ctx.index + 1000 + int(rng.integers(0, 10**6)), INT32_MAX),
            INT32_MAX,
            INT32_MAX - int(rng.integers(0, 1000)),
        ),
    )
    message = frame_message(index, ctx.time_s, 0, 1, 0, _garbage(rng, ctx))
    return Hostile(_wrap(rng, message), ("far_index", "bad_index", "old_frame"), variant="far_ahead", held=True)


def int64_index(rng: np.random.Generator, ctx: Context) -> Hostile:
    """A whole frame whose index is an int64 (``h``) above 2^31 - 1."""
    index = _pick(rng, (2**31, 2**32, 2**63 - 1, int(rng.integers(2**31, 2**63 - 1))))
    message = frame_message(index, ctx.time_s, 0, 1, 0, _garbage(rng, ctx), index_tag="h")
    return Hostile(_wrap(rng, message), ("bad_arguments", "bad_index", "far_index"), variant="above_int32")


def chunk_flood(rng: np.random.Generator, ctx: Context) -> Hostile:
    """One point of frame ``ctx.index`` (not begun yet) as chunk ``1000 + position`` of a million: a burst of
    these asks a frame's bookkeeping to hold one more chunk per datagram."""
    message = frame_message(
        ctx.index, ctx.time_s, 1000 + ctx.position, 10**6, ctx.position % ctx.points, _garbage(rng, ctx, 1)
    )
    return Hostile(osc_bundle([message]), ("wrong_point_count", "bad_arguments", "far_index"), variant="million_chunks")


def mid_frame(rng: np.random.Generator, ctx: Context) -> Hostile:
    """Between a frame's first and second chunks: its first chunk again with other positions, a chunk with
    another chunk count or overlapping points, the previous frame, garbage, an unknown address, wrong types."""
    n, t, layout = ctx.index, ctx.time_s, ctx.layout
    chunks = len(layout)
    (first0, count0), (first1, count1) = layout[0], layout[min(1, chunks - 1)]
    variants = (
        "repeated_first_chunk",
        "other_chunk_count",
        "overlapping_points",
        "previous_frame",
        "garbage",
        "unknown_address",
        "wrong_types",
    )
    name = _pick(rng, variants if chunks > 1 else variants[:1] + variants[3:])
    reasons: tuple[str, ...]
    if name == "repeated_first_chunk":
        message, reasons = frame_message(n, t, 0, chunks, first0, _garbage(rng, ctx, count0)), REPEATED
    elif name == "other_chunk_count":
        message = frame_message(n, t, 1, chunks + 1 + int(rng.integers(0, 5)), first1, _garbage(rng, ctx, count1))
        reasons = ("wrong_point_count", "bad_arguments")
    elif name == "overlapping_points":
        chunk = int(rng.integers(1, chunks))
        message = frame_message(n, t, chunk, chunks, 0, _garbage(rng, ctx, layout[chunk][1]))
        reasons = ("wrong_point_count", "bad_arguments")
    elif name == "previous_frame":
        message, reasons = frame_message(n - 1, t, 1 % chunks, chunks, first1, _garbage(rng, ctx, count1)), OLD
    elif name == "garbage":
        data = bytearray(rng.bytes(int(rng.integers(1, 600))))
        data[0] = _NOT_OSC[int(rng.integers(len(_NOT_OSC)))]
        return Hostile(bytes(data), NOT_OSC, variant=name)
    elif name == "unknown_address":
        message = frame_message(n, t, 1 % chunks, chunks, first1, _garbage(rng, ctx, count1), address=b"/face/frame2")
        reasons = UNKNOWN
    else:
        tags = ",fdiiib"
        message = osc_message(
            FRAME_IN.encode(),
            tags.encode(),
            osc_args(tags, [float(n), t, 1 % chunks, chunks, first1, _garbage(rng, ctx, count1)]),
        )
        reasons = BAD_ARGUMENTS
    return Hostile(_wrap(rng, message), reasons, variant=name)


@dataclass(frozen=True)
class Kind:
    """A kind of hostile traffic: its generator, and how much of it a round sends.

    ``cap``: at most this many datagrams a round (kinds that are costly or stall today); ``mid_frame``: sent
    between a frame's first and second chunks; ``episodes``: how many episodes of it a round has.
    """

    name: str
    make: Callable[[np.random.Generator, Context], Hostile]
    cap: int | None = None
    mid_frame: bool = False
    episodes: int = 2


KINDS = (
    Kind("random_bytes", random_bytes),
    Kind("truncated_message", truncated_message),
    Kind("truncated_bundle", truncated_bundle),
    Kind("wrong_type_tags", wrong_type_tags),
    Kind("unknown_type_tags", unknown_type_tags),
    Kind("non_utf8_address", non_utf8_address),
    Kind("non_utf8_string", non_utf8_string),
    Kind("nested_bundle", nested_bundle, cap=200),
    Kind("negative_size_bundle", negative_size_bundle, cap=20),
    Kind("bad_bundle_elements", bad_bundle_elements),
    Kind("star_pattern", star_pattern, cap=100),
    Kind("bracket_pattern", bracket_pattern),
    Kind("wildcard_face", wildcard_face),
    Kind("unknown_address", unknown_address),
    Kind("datagram_64k", datagram_64k, cap=2000),
    Kind("address_64k", address_64k, cap=100),
    Kind("big_bundle", big_bundle, cap=100),
    Kind("empty_bundles", empty_bundles, cap=100),
    Kind("absurd_chunks", absurd_chunks),
    Kind("nan_values", nan_values),
    Kind("old_index", old_index),
    Kind("repeated_index", repeated_index),
    Kind("negative_index", negative_index),
    Kind("future_index", future_index),
    Kind("int64_index", int64_index),
    Kind("chunk_flood", chunk_flood, episodes=1),
    Kind("mid_frame", mid_frame, mid_frame=True),
)
KIND_NAMES = tuple(k.name for k in KINDS)


def kind_rng(seed: int, name: str) -> np.random.Generator:
    """Each kind's own stream: what it sends does not depend on the other kinds or the schedule's draws."""
    return np.random.default_rng([seed, KIND_NAMES.index(name)])


# --- the schedule ------------------------------------------------------------------------------------------


@dataclass
class Episode:
    kind: str
    start: int  # its first frame
    frames: int
    pass_no: int  # 1: every kind's first episode; 2: the second ones


@dataclass
class Plan:
    """Which frames carry which bursts in one round.

    ``bursts[k] = (kind, count)``: before frame ``k`` (or after its first chunk, for ``mid_frame``).
    """

    frames: int
    quiet: int
    episodes: list[Episode]
    bursts: dict[int, tuple[str, int]]
    counts: dict[str, int]
    pass1_end: int  # the first frame after the first pass of episodes

    def episode_at(self, frame: int) -> Episode | None:
        for e in self.episodes:
            if e.start <= frame < e.start + e.frames:
                return e
        return None


def budgets(kinds: list[Kind], total: int, flood: int) -> dict[str, int]:
    """How many datagrams of each kind a round sends: capped kinds at most their cap (and an equal share), the
    chunk flood ``flood`` (at most half the total), the rest shared equally; they add up to ``total`` unless
    caps make that impossible."""
    if not kinds:
        return {}
    share = total // len(kinds)
    fixed = {}
    for k in kinds:
        if k.name == "chunk_flood":
            fixed[k.name] = min(flood, total // 2)
        elif k.cap is not None:
            fixed[k.name] = min(k.cap, share)
    rest = [k.name for k in kinds if k.name not in fixed]
    left = max(total - sum(fixed.values()), 0)
    out = dict(fixed)
    for i, name in enumerate(rest):
        out[name] = left // len(rest) + (i < left % len(rest))
    return out


def build_plan(
    kinds: list[Kind],
    total: int,
    flood: int,
    lookahead: int,
    seed: int,
    frames: int = 0,
    per_frame: int = PER_FRAME,
    quiet: int = 0,
) -> Plan:
    """Episodes of at least ``L + 1`` frames, long enough that no burst but the chunk flood's holds more than
    ``per_frame`` datagrams, and at least ``max(L + 1, quiet)`` quiet frames before each; at least ``frames``
    frames in all."""
    rng = np.random.default_rng([seed, 1_000_003])
    quiet = max(lookahead + 1, quiet)
    counts = budgets(kinds, total, flood)
    by_name = {k.name: k for k in kinds}
    order = []
    for pass_no in (1, 2):
        names = [k.name for k in kinds if k.episodes >= pass_no]
        order += [(names[i], pass_no) for i in rng.permutation(len(names))]
    shares: dict[tuple[str, int], int] = {}  # (kind, pass) -> its datagrams in that episode
    for name, count in counts.items():
        n = by_name[name].episodes
        for p in range(1, n + 1):
            shares[name, p] = count // n + (p <= count % n)
    episodes, start = [], quiet
    for name, p in order:
        share = shares.get((name, p), 0)
        length = lookahead + 1 if name == "chunk_flood" else max(lookahead + 1, -(-share // max(per_frame, 1)))
        episodes.append(Episode(name, start, length, p))
        start += length + quiet
    pass1_end = next((e.start for e in episodes if e.pass_no == 2), start)
    frames = max(frames, start + quiet)
    bursts: dict[int, tuple[str, int]] = {}
    for e in episodes:
        share = shares.get((e.kind, e.pass_no), 0)
        if e.kind == "chunk_flood":  # one burst: one index
            sizes = [share]
        else:  # spread evenly, the odd ones at random frames
            sizes = [share // e.frames + (j < share % e.frames) for j in range(e.frames)]
            sizes = [sizes[j] for j in rng.permutation(e.frames)]
        for j, size in enumerate(sizes):
            if size:
                bursts[e.start + j] = (e.kind, int(size))
    return Plan(frames, quiet, episodes, bursts, counts, pass1_end)


def pingpong(frames: int, take_frames: int) -> np.ndarray:
    """Take frame of each stream frame, forth and back, so the motion stays continuous: (frames,) int."""
    if take_frames == 1:
        return np.zeros(frames, dtype=np.int64)
    period = 2 * take_frames - 2
    m = np.arange(frames) % period
    return np.where(m < take_frames, m, period - m)


# --- the processor, from outside -----------------------------------------------------------------------------


def free_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Monitor:
    """The processor's main thread and input socket as /proc shows them (Linux).

    ``state()``: the thread's run state (``b"S"`` sleeping, ``b"R"`` running, ...; None once it is gone);
    ``sched()``: (CPU ns, times scheduled); ``queue()``: (bytes waiting in its socket, kernel drops) or None;
    ``rss_kb()``: VmRSS.
    """

    def __init__(self, pid: int, port: int):
        task = f"/proc/{pid}/task/{pid}"
        self.fds = [
            os.open(f"{task}/stat", os.O_RDONLY),
            os.open(f"{task}/schedstat", os.O_RDONLY),
            os.open(f"/proc/{pid}/status", os.O_RDONLY),
            os.open("/proc/net/udp", os.O_RDONLY),
        ]
        self.local = b"0100007F:%04X" % port

    def state(self) -> bytes | None:
        try:
            data = os.pread(self.fds[0], 4096, 0)
        except OSError:
            return None
        at = data.rfind(b")")
        return data[at + 2 : at + 3] if at >= 0 else None

    def faults(self) -> int:
        """The thread's page faults so far (minor and major)."""
        try:
            data = os.pread(self.fds[0], 4096, 0)
            fields = data[data.rfind(b")") + 2 :].split()
            return int(fields[7]) + int(fields[9])  # minflt, majflt (stat fields 10 and 12)
        except (OSError, IndexError, ValueError):
            return 0

    def sched(self) -> tuple[int, int]:
        try:
            fields = os.pread(self.fds[1], 256, 0).split()
            return int(fields[0]), int(fields[2])
        except (OSError, IndexError, ValueError):
            return 0, 0

    def queue(self) -> tuple[int, int] | None:
        data = os.pread(self.fds[3], 1 << 20, 0)
        at = data.find(b" " + self.local + b" ")
        if at < 0:
            return None
        fields = data[at : data.find(b"\n", at)].split()
        return int(fields[3].split(b":")[1], 16), int(fields[-1])

    def rss_kb(self) -> int:
        try:
            data = os.pread(self.fds[2], 1 << 14, 0)
        except OSError:
            return 0
        at = data.find(b"VmRSS:")
        return int(data[at + 6 : data.find(b"kB", at)]) if at >= 0 else 0

    def close(self) -> None:
        for fd in self.fds:
            os.close(fd)
        self.fds = []


@dataclass
class Handled:
    """How one datagram was handled: ``status`` idle (done), busy (still at it after the stall time) or dead."""

    status: str
    cpu_ns: int
    wall_ns: int


def settle(mon: Monitor, before: tuple[int, int], t0_ns: int, stall_s: float) -> Handled:
    """Wait until the processor has handled what was sent after ``before = mon.sched()`` (bounded by ``stall_s``).

    Done: the socket is empty, then the thread sleeps, and it has been scheduled since the send.
    """
    limit = t0_ns + int(stall_s * 1e9)
    polls = 0
    while True:
        q = mon.queue()
        state = mon.state()
        now = time.perf_counter_ns()
        if state is None or state in b"ZX" or q is None:
            return Handled("dead", mon.sched()[0] - before[0], now - t0_ns)
        if q[0] == 0 and state == b"S":
            cpu, runs = mon.sched()
            # Scheduled since the send, or (woken by its own timeout just before it) long enough idle since.
            if (runs != before[1] or now - t0_ns > QUIET_NS) and mon.state() == b"S":
                return Handled("idle", cpu - before[0], time.perf_counter_ns() - t0_ns)
        if now > limit:
            return Handled("busy", mon.sched()[0] - before[0], now - t0_ns)
        polls += 1
        if polls > 20:  # not a quick one: leave the CPU to it (spinning beside it on a small machine delays it)
            time.sleep(0.0001 if now - t0_ns < 20_000_000 else 0.002)


@dataclass
class OutFrame:
    """One output frame as it arrives, chunk by chunk."""

    index: int
    time_s: float
    chunks: int
    parts: dict[int, tuple[int, bytes]] = field(default_factory=dict)
    components: tuple = ()
    plans: tuple = ()
    done_ns: int | None = None  # arrival (CLOCK_REALTIME ns) of its last chunk

    def key(self) -> tuple:
        """What must equal the clean run's: time, positions (float32 bytes), components, plans."""
        blob = b"".join(self.parts[c][1] for c in sorted(self.parts, key=lambda c: self.parts[c][0]))
        return self.time_s, blob, self.components, self.plans

    def positions(self) -> np.ndarray:
        """(n, 3) float32 of the chunks in, in point order."""
        return np.frombuffer(self.key()[1], dtype="<f4").reshape(-1, 3)


class Outputs:
    """This side's socket for ``--osc-out``: frames by index, the last ``/anticipation/stats``, arrival stamps."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            self.kernel = True
        except OSError:
            self.kernel = False
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = int(self.sock.getsockname()[1])
        self.frames: dict[int, OutFrame] = {}
        self.stats: list | None = None
        self.stats_log: list[list] = []  # every /anticipation/stats, in arrival order
        self.bad = 0
        self.datagrams = 0

    def poll(self) -> int:
        """Read what has come; returns how many datagrams."""
        from pythonosc import osc_packet

        count = 0
        while True:
            try:
                data, ancillary, _flags, _addr = self.sock.recvmsg(1 << 16, 256)
            except BlockingIOError:
                return count
            count += 1
            self.datagrams += 1
            stamp = time.time_ns()
            for level, kind, value in ancillary:
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(value) >= 16:
                    sec, nsec = struct.unpack("qq", value[:16])
                    stamp = sec * 1_000_000_000 + nsec
            try:
                messages = [m.message for m in osc_packet.OscPacket(data).messages]
            except Exception:  # noqa: BLE001 - whatever the processor sent, it is counted, not trusted
                self.bad += 1
                continue
            self._take(messages, stamp)

    def _take(self, messages: list, stamp: int) -> None:
        frame = next((m for m in messages if m.address == FRAME_OUT), None)
        for m in messages:
            if m.address == STATS:
                self.stats = list(m.params)
                self.stats_log.append(self.stats)
        if frame is None:
            return
        try:
            index, time_s, chunk, chunks, first, blob = frame.params
        except ValueError:
            self.bad += 1
            return
        out = self.frames.setdefault(index, OutFrame(index, time_s, chunks))
        out.parts[chunk] = (first, bytes(blob))
        for m in messages:
            if m.address == COMPONENTS:
                out.components = tuple(m.params[1:])
            elif m.address == PLAN:  # floats by their bits: a counter-pose's source frame is NaN
                out.plans += (tuple(struct.pack("<f", v) if isinstance(v, float) else v for v in m.params),)
        if len(out.parts) >= out.chunks and out.done_ns is None:
            out.done_ns = stamp

    def complete(self, index: int) -> OutFrame | None:
        out = self.frames.get(index)
        return out if out is not None and out.done_ns is not None else None

    def wait(self, index: int, timeout_s: float) -> OutFrame | None:
        deadline = time.monotonic() + timeout_s
        while True:
            self.poll()
            out = self.complete(index)
            left = deadline - time.monotonic()
            if out is not None or left <= 0:
                return out
            select.select([self.sock], [], [], min(left, 0.05))

    def close(self) -> None:
        self.sock.close()


def plans_text(plans: tuple) -> str:
    """An output frame's plan messages as text, their floats (kept as float32 bits) as numbers."""
    return repr(tuple(tuple(struct.unpack("<f", v)[0] if isinstance(v, bytes) else v for v in p) for p in plans))


def log_tail(path: Path, size: int = 8192) -> str:
    try:
        with open(path, "rb") as f:
            f.seek(max(0, os.path.getsize(path) - size))
            return f.read().decode("utf-8", "replace")
    except OSError:
        return ""


def last_error(text: str) -> str:
    """The exception line of a traceback at the end of a log, else its last line."""
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    if "Traceback (most recent call last):" in text:
        tail = text[text.rfind("Traceback (most recent call last):") :].splitlines()
        body = [line for line in tail[1:] if line and not line.startswith(" ")]
        if body:
            return body[0][:300]
    return lines[-1][:300] if lines else ""


class Child:
    """One ``python -m stream run --osc-in`` process (run in ``root``), its log in a file (never a pipe that could
    fill)."""

    def __init__(self, cmd: list[str], log_path: Path, root: Path = ROOT):
        self.cmd = cmd
        self.log_path = log_path
        self.log = open(log_path, "wb")
        self.proc = subprocess.Popen(
            cmd, cwd=root, env=child_env(root=root), stdin=subprocess.DEVNULL, stdout=self.log, stderr=subprocess.STDOUT
        )
        self.mon: Monitor | None = None

    def wait_listening(self, port: int, timeout_s: float) -> str | None:
        """Wait for its "listening" line (or its socket); None when up, else why not."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            match = LISTENING.search(log_tail(self.log_path, 1 << 16))
            if match and int(match.group(2)) != port:
                return f"it listens on {match.group(2)}, not on {port}"
            if match:
                self.mon = Monitor(self.proc.pid, port)
                if self.mon.queue() is not None:
                    return None
            if self.proc.poll() is not None:
                return f"exited with status {self.proc.returncode}: {last_error(log_tail(self.log_path))}"
            time.sleep(0.02)
        return f"not listening after {timeout_s:.0f} s"

    def wait_exit(self, timeout_s: float) -> int | None:
        try:
            return self.proc.wait(timeout=max(timeout_s, 0.0))
        except subprocess.TimeoutExpired:
            return None

    def stop(self) -> int | None:
        """Kill it if it still runs; its exit status (negative: the signal that ended it)."""
        if self.proc.poll() is None:
            self.proc.kill()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
        if self.mon is not None and self.mon.fds:
            self.mon.close()
        self.log.close()
        return self.proc.returncode


# --- one round: a fresh processor, the take, the plan's bursts -------------------------------------------------


class Expected:
    """The drop counts the datagrams sent should produce: per reason a range, and the total's."""

    def __init__(self):
        self.low: Counter = Counter()  # counts that can only land in this reason
        self.high: Counter = Counter()  # counts that may land in it
        self.any_high = 0  # counts that may land anywhere
        self.total_low = 0
        self.total_high = 0

    def add(self, h: Hostile) -> None:
        self.total_low += h.low
        self.total_high += h.high
        if h.reasons is None:
            self.any_high += h.high
            return
        for r in h.reasons:
            self.high[r] += h.high
        if len(h.reasons) == 1:
            self.low[h.reasons[0]] += h.low

    def add_maybe(self, h: Hostile) -> None:
        """A datagram that may or may not be in this stretch: it can add counts, and need not."""
        self.total_high += h.high
        if h.reasons is None:
            self.any_high += h.high
        else:
            for r in h.reasons:
                self.high[r] += h.high

    def range_of(self, reason: str) -> tuple[int, int]:
        return self.low[reason], self.high[reason] + self.any_high

    def as_dict(self) -> dict:
        return {
            "low": dict(self.low),
            "high": dict(self.high),
            "any_high": self.any_high,
            "total": [self.total_low, self.total_high],
        }


@dataclass
class Interval:
    """What the drop counters added between two ``/anticipation/stats`` messages, and what the hostile datagrams
    sent in between should have added (``kinds``: how many of each kind)."""

    kinds: Counter
    expected: Expected
    counted: dict[str, int]

    def problems(self) -> list[str]:
        """Reasons out of their ranges (counts under reasons this tool does not know may stand for any)."""
        new = sum(n for r, n in self.counted.items() if r not in DROP_REASONS)
        out = []
        for reason in sorted(set(DROP_REASONS) & (set(self.counted) | set(self.expected.high))):
            low, high = self.expected.range_of(reason)
            n = self.counted.get(reason, 0)
            if not low - new <= n <= high:
                out.append(f"{reason} {n} (expected {low}..{high})")
        total = sum(self.counted.values())
        if not self.expected.total_low <= total <= self.expected.total_high:
            out.append(f"{total} in all (expected {self.expected.total_low}..{self.expected.total_high})")
        return out


class Ledger:
    """Cuts a round into stretches at each ``/anticipation/stats`` and keeps, per stretch, the counters' growth
    beside the expected drops of the datagrams sent in it.

    A stats message read before a send follows every datagram sent so far; one read right after a datagram
    was handled may have been sent just before it, so that datagram is a maybe on both sides. A datagram the
    processor holds (``Hostile.held``) is counted once the next valid frame has been handled: until then each
    stats message it waits across makes it a maybe on both of its sides.
    """

    def __init__(self):
        self.current = Expected()
        self.kinds: Counter[str | None] = Counter()
        self.pending: tuple[str | None, Hostile] | None = None
        self.held: list[_Held] = []  # held datagrams no valid frame has come after yet
        self.settling: list[_Held] = []  # held ones a valid frame was sent after: counted once it is handled
        self.previous: dict[str, int] = {}
        self.intervals: list[Interval] = []
        self.closed = False

    def sent(self, kind: str | None, h: Hostile | None) -> None:
        """A datagram goes out (``h`` None: a valid one): what went before it is before any later stats."""
        self._commit()
        for entry in self.settling:  # the valid frame sent after them has been handled since
            self._place(entry)
        self.settling = []
        if h is None:
            self.settling, self.held = self.held, []
        self.pending = None if h is None else (kind, h)

    def stats(self, params: list, straddle: bool) -> None:
        if self.closed:
            return
        counts = dict(zip(params[2::2], params[3::2], strict=False))
        counted = {r: n - self.previous.get(r, 0) for r, n in counts.items()}
        self.previous = counts
        following, kinds = Expected(), Counter[str | None]()
        if straddle and self.pending is not None:
            kind, h = self.pending
            self.pending = None
            if h.held:
                self.held.append(_Held(kind, h))  # a maybe on both sides, below
            else:
                self.current.add_maybe(h)
                following.add_maybe(h)
                self.kinds[kind] += 1
                kinds[kind] += 1
        self._commit()
        for entry in self.held + self.settling:
            self.current.add_maybe(entry.h)
            self.kinds[entry.kind] += 1
            entry.split = True
        self.intervals.append(Interval(self.kinds, self.current, counted))
        self.current, self.kinds = following, kinds

    def _commit(self) -> None:
        if self.pending is not None:
            kind, h = self.pending
            self.pending = None
            if h.held:
                self.held.append(_Held(kind, h))
            else:
                self.current.add(h)
                self.kinds[kind] += 1

    def _place(self, entry: _Held) -> None:
        """A held datagram counted in the current stretch: for certain when it waited across no stats message."""
        if entry.split:
            self.current.add_maybe(entry.h)
        else:
            self.current.add(entry.h)
        self.kinds[entry.kind] += 1


@dataclass
class _Held:
    kind: str | None
    h: Hostile
    split: bool = False  # a stats message came while it was held: a maybe in each stretch it waited across


@dataclass
class KindStats:
    """What one kind did in one round; times in microseconds, memory in KB."""

    planned: int = 0
    sent: int = 0
    cpu_us: list[float] = field(default_factory=list)
    wall_us: list[float] = field(default_factory=list)
    over: int = 0
    stopped: str = ""
    spent_s: float = 0.0
    burst_ms_max: float = 0.0
    rss_second_half_kb: int = 0  # VmRSS growth over the second halves of its bursts
    rss_bursts_kb: int = 0  # over its bursts
    variants: Counter = field(default_factory=Counter)
    expected: Expected = field(default_factory=Expected)
    slow: list = field(default_factory=list)  # (CPU us, page faults, a stats sent meanwhile, variant) of each over


@dataclass
class Event:
    """Why a round stopped: crashed, stalled, ended, took_as_frame, froze, corrupted, timeout, start_failed."""

    what: str
    kind: str | None
    round: int
    frame: int
    datagram: int | None  # its number among its kind's datagrams in that round (1-based)
    detail: str
    variant: str = ""
    size: int = 0
    head_hex: str = ""  # the datagram's first bytes, to reproduce it


@dataclass
class RoundResult:
    number: int
    kinds: list[str]
    frames: int
    kind_stats: dict[str, KindStats] = field(default_factory=dict)
    event: Event | None = None
    compared: int = 0
    equal: int = 0
    missing: int = 0
    first_difference: int | None = None
    latency_us: dict[str, list[float]] = field(default_factory=lambda: {"after_burst": [], "quiet": []})
    chunk_cpu_us: list[float] = field(default_factory=list)
    rss_kb: dict[str, int] = field(default_factory=dict)
    stats: list | None = None
    end_status: int | None = None  # exit status after /face/end (None: it did not get there, or was killed)
    log_bytes: int = 0
    kernel_drops: int = 0
    send_errors: int = 0
    hostile_sent: int = 0
    duration_s: float = 0.0
    expected: Expected = field(default_factory=Expected)
    intervals: list[Interval] = field(default_factory=list)
    reference: dict[int, tuple] = field(default_factory=dict)  # the clean run's outputs


class _RoundStoppedError(Exception):
    def __init__(self, event: Event):
        self.event = event


@dataclass
class Setup:
    """What every round shares: the stream's datagrams, the command, the limits."""

    frames: list[list[bytes]]  # per stream frame, its datagrams
    layouts: list[tuple[tuple[int, int], ...]]  # per stream frame, (first point, count) of each chunk
    positions: np.ndarray  # (F, N, 3) float32, the stream's frames
    times: np.ndarray  # (F,) float64
    points: int
    fps: float
    lookahead: int
    model: Path
    workdir: Path
    encode_end: Callable[[], bytes]
    stall_s: float
    limit_ms: float
    max_slow: int
    kind_time_s: float
    seed: int
    root: Path = ROOT
    python: str = sys.executable

    def command(self, port: int, out_port: int) -> list[str]:
        return [
            self.python,
            "-m",
            "stream",
            "run",
            "--model",
            str(self.model),
            "--osc-in",
            f"127.0.0.1:{port}",
            "--osc-out",
            f"127.0.0.1:{out_port}",
            "--lookahead",
            str(self.lookahead),
            "--idle",
            "60",
        ]


class RoundRunner:
    """Sends one round's stream and bursts to a fresh processor, one datagram at a time, and watches it."""

    def __init__(
        self, s: Setup, plan: Plan, kinds: list[Kind], reference: dict[int, tuple] | None, number: int, deadline: float
    ):
        self.s, self.plan, self.reference, self.deadline = s, plan, reference, deadline
        self.kinds = {k.name: k for k in kinds}
        self.res = RoundResult(number, [k.name for k in kinds], plan.frames)
        for k in kinds:
            self.res.kind_stats[k.name] = KindStats(planned=plan.counts.get(k.name, 0))
        self.rngs = {k.name: kind_rng(s.seed, k.name) for k in kinds}
        self.mon: Monitor
        self.ledger = Ledger()
        self.stats_read = 0
        # After each episode, wait for the next stats message: each stretch then holds one kind.
        self.episode_ends = {e.start + e.frames for e in plan.episodes}
        self.episode_starts = {e.start for e in plan.episodes}
        self.completed = 0  # frames whose last chunk is sent
        self.last_faults = 0  # the processor thread's page faults while it handled the last datagram
        self.sent_ns: dict[int, int] = {}  # per frame, when its last chunk was sent (CLOCK_REALTIME)

    # --- the round ---

    def run(self) -> RoundResult:
        s, res = self.s, self.res
        t0 = time.monotonic()
        self.outputs = Outputs()
        port = free_port()
        self.child = Child(s.command(port, self.outputs.port), s.workdir / f"round-{res.number}.log", s.root)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.target = ("127.0.0.1", port)
        try:
            why = self.child.wait_listening(port, min(START_TIMEOUT_S, max(self.deadline - time.monotonic(), 1.0)))
            if why is not None:
                res.event = Event("start_failed", None, res.number, 0, None, why)
                return res
            mon = self.child.mon
            assert mon is not None  # set once it listens
            self.mon = mon
            try:
                self._stream()
                self._finish()
            except _RoundStoppedError as stop:
                res.event = stop.event
                self.ledger.closed = True
                self._after(stop.event)
            res.intervals = self.ledger.intervals
        finally:
            self.child.stop()
            self.outputs.close()
            self.sock.close()
            res.log_bytes = os.path.getsize(self.child.log_path) if self.child.log_path.exists() else 0
            res.duration_s = time.monotonic() - t0
        return res

    def _stream(self) -> None:
        """The frames in real time at the take's rate when hostile traffic comes between them (a sender held back
        by the bursts would be quiet long enough to make a restart of three forged frames look real); the clean
        run as fast as the processor takes them."""
        s, plan, res = self.s, self.plan, self.res
        res.rss_kb["start"] = self.mon.rss_kb()
        period, paced = 1.0 / s.fps, bool(self.kinds)
        due = time.monotonic()
        awaiting: int | None = None  # stats read when the last episode ended: the next one waits for a newer
        for k in range(plan.frames):
            if time.monotonic() > self.deadline:
                raise _RoundStoppedError(self._timeout(k))
            if k == plan.pass1_end:
                res.rss_kb["after_pass_1"] = self.mon.rss_kb()
            if k in self.episode_ends:
                awaiting = self.stats_read
            if k in self.episode_starts and awaiting is not None:
                self._await_stats(awaiting, 1.5)  # each stretch between two stats holds one kind
                awaiting, due = None, time.monotonic()
            burst = plan.bursts.get(k)
            kind, count = (self.kinds[burst[0]], burst[1]) if burst else (None, 0)
            if kind is not None and not kind.mid_frame:
                self._burst(k, kind, count, mid=False)
            if paced:
                now = time.monotonic()
                if now < due:
                    time.sleep(due - now)
                elif now - due > 4 * period:  # a long burst (the chunk flood): on from here, no rush to catch up
                    due = now
                due += period
            dgrams = s.frames[k]
            for c, data in enumerate(dgrams):
                self._valid(k, data, last=c == len(dgrams) - 1)
                if c == 0 and kind is not None and kind.mid_frame:
                    self._burst(k, kind, count, mid=len(dgrams) > 1)
            if k >= s.lookahead:
                self._expect(k - s.lookahead, k, kind is not None)
        res.rss_kb["end"] = self.mon.rss_kb()
        res.rss_kb.setdefault("after_pass_1", res.rss_kb["end"])
        q = self.mon.queue()
        res.kernel_drops = q[1] if q else 0

    def _finish(self) -> None:
        """``/face/end``: the last L frames leave at the frame rate, then the final stats, then it exits."""
        s, res = self.s, self.res
        self._send(s.encode_end())
        wait = s.lookahead / s.fps + 10.0
        deadline = time.monotonic() + wait
        while self.child.proc.poll() is None and time.monotonic() < deadline:
            self._poll(straddle=False)
            select.select([self.outputs.sock], [], [], 0.05)
        time.sleep(0.05)
        self._poll(straddle=False)
        res.end_status = self.child.proc.poll()
        for j in range(max(0, self.plan.frames - s.lookahead), self.plan.frames):
            out = self.outputs.complete(j)
            if out is None:
                res.missing += 1
                continue
            self._compare(j, out, self.plan.frames - 1)
        res.stats = self.outputs.stats
        if res.end_status is None:
            raise _RoundStoppedError(
                Event(
                    "stalled", None, res.number, self.plan.frames, None, f"still running {wait:.0f} s after /face/end"
                )
            )

    def _after(self, event: Event) -> None:
        """How the processor ends after a round stopped: ``/face/end`` when it still listens, else kill."""
        if event.what in ("took_as_frame", "froze", "corrupted", "timeout"):
            self._send(self.s.encode_end())
            rc = self.child.wait_exit(self.s.lookahead / self.s.fps + 3.0)
            self.res.end_status = rc
            if rc is None:
                event.detail += "; still running after /face/end"
            else:
                event.detail += f"; after /face/end: exit {rc}" + (
                    f" ({last_error(log_tail(self.child.log_path))})" if rc else ""
                )
        elif event.what in ("crashed", "ended"):
            self.res.end_status = None

    # --- one datagram ---

    def _poll(self, straddle: bool) -> None:
        """Read the outputs; each new stats message closes a stretch of the ledger."""
        self.outputs.poll()
        while self.stats_read < len(self.outputs.stats_log):
            self.ledger.stats(self.outputs.stats_log[self.stats_read], straddle)
            self.stats_read += 1

    def _await_stats(self, seen: int, timeout_s: float) -> None:
        """Until a stats message after the first ``seen`` has come (bounded)."""
        deadline = time.monotonic() + timeout_s
        while self.stats_read == seen and time.monotonic() < deadline:
            select.select([self.outputs.sock], [], [], 0.05)
            self._poll(straddle=False)

    def _send(self, data: bytes, kind: str | None = None, h: Hostile | None = None) -> tuple[Handled, int]:
        self._poll(straddle=False)
        self.ledger.sent(kind, h)
        faults = self.mon.faults() if self.mon.fds else 0
        before = self.mon.sched() if self.mon.fds else (0, 0)
        t0 = time.perf_counter_ns()
        wall = time.time_ns()
        try:
            self.sock.sendto(data, self.target)
        except OSError:
            self.res.send_errors += 1
            return Handled("idle", 0, 0), wall
        if self.child.proc.poll() is not None or not self.mon.fds:
            return Handled("dead", 0, 0), wall
        handled = settle(self.mon, before, t0, self.s.stall_s)
        self.last_faults = self.mon.faults() - faults if self.mon.fds else 0
        return handled, wall

    def _burst(self, k: int, kind: Kind, count: int, mid: bool) -> None:
        s, res = self.s, self.res
        ks = res.kind_stats[kind.name]
        rng = self.rngs[kind.name]
        ctx = Context(
            k, s.points, s.positions[k], float(s.times[k]), tuple(s.frames[k - 1]) if k else (), s.layouts[k], mid
        )
        rss0 = rss_mid = self.mon.rss_kb()
        half = count // 2
        t0 = time.perf_counter()
        for i in range(count):
            if ks.stopped:
                break
            if time.monotonic() > self.deadline:
                raise _RoundStoppedError(self._timeout(k))
            h = kind.make(
                rng,
                Context(ctx.index, ctx.points, ctx.positions, ctx.time_s, ctx.previous, ctx.layout, ctx.mid_frame, i),
            )
            stats_before = len(self.outputs.stats_log)
            handled, _ = self._send(h.data, kind.name, h)
            ks.sent += 1
            res.hostile_sent += 1
            ks.variants[h.variant] += 1
            ks.expected.add(h)
            res.expected.add(h)
            ks.cpu_us.append(handled.cpu_ns / 1e3)
            ks.wall_us.append(handled.wall_ns / 1e3)
            ks.spent_s += handled.wall_ns / 1e9
            if handled.status != "idle":
                raise _RoundStoppedError(self._trouble(handled, kind.name, k, ks.sent, h))
            self._poll(straddle=True)
            if len(self.outputs.frames) > max(0, self.completed - s.lookahead):
                raise _RoundStoppedError(self._released(kind.name, k, ks.sent, h))
            if handled.cpu_ns > s.limit_ms * 1e6:
                ks.over += 1
                stats = len(self.outputs.stats_log) > stats_before  # a stats message went out meanwhile
                ks.slow.append((round(handled.cpu_ns / 1e3, 1), self.last_faults, stats, h.variant))
                if ks.over >= s.max_slow:
                    ks.stopped = f"stopped after {ks.over} datagrams over {s.limit_ms:g} ms"
            if ks.spent_s > s.kind_time_s and not ks.stopped:
                ks.stopped = f"stopped: its {s.kind_time_s:g} s were used up"
            if i + 1 == half:
                rss_mid = self.mon.rss_kb()
        rss1 = self.mon.rss_kb()
        ks.rss_second_half_kb += rss1 - rss_mid
        ks.rss_bursts_kb += rss1 - rss0
        ks.burst_ms_max = max(ks.burst_ms_max, (time.perf_counter() - t0) * 1e3)

    def _valid(self, k: int, data: bytes, last: bool) -> None:
        res = self.res
        handled, wall = self._send(data)
        res.chunk_cpu_us.append(handled.cpu_ns / 1e3)
        if handled.status != "idle":
            raise _RoundStoppedError(self._trouble(handled, self._blame(k - self.s.lookahead, k), k, None, None))
        if last:
            self.completed = k + 1
            self.sent_ns[k] = wall
        self._poll(straddle=True)
        if len(self.outputs.frames) > max(0, self.completed - self.s.lookahead):
            extra = sorted(self.outputs.frames)[-1]
            kind = self._blame(k - self.s.lookahead, k)
            raise _RoundStoppedError(
                Event(
                    "corrupted",
                    kind,
                    res.number,
                    k,
                    None,
                    f"output frame {extra} left before its time (frame {k} not yet whole)" + self._sent_so_far(kind),
                )
            )

    def _expect(self, j: int, k: int, after_burst: bool) -> None:
        """Output ``j`` must have left once input ``k = j + L`` is in."""
        out = self.outputs.complete(j) or self.outputs.wait(j, 0.5)
        if out is None:
            seen = self.outputs.frames.get(j)
            what = "its chunks did not all come" if seen is not None else "nothing came"
            kind = self._blame(j, k)
            raise _RoundStoppedError(
                Event(
                    "froze",
                    kind,
                    self.res.number,
                    k,
                    None,
                    f"output frame {j} did not leave when input {k} was in ({what})" + self._sent_so_far(kind),
                )
            )
        if out.done_ns is not None and k in self.sent_ns:
            self.res.latency_us["after_burst" if after_burst else "quiet"].append((out.done_ns - self.sent_ns[k]) / 1e3)
        self._compare(j, out, k)

    def _compare(self, j: int, out: OutFrame, k: int) -> None:
        res = self.res
        key = out.key()
        if self.reference is None:
            res.reference[j] = key
            return
        res.compared += 1
        want = self.reference.get(j)
        if want == key:
            res.equal += 1
            return
        if res.first_difference is None:
            res.first_difference = j
        detail = f"output frame {j} differs from the clean run's"
        if want is not None and len(want[1]) == len(key[1]):
            a = np.frombuffer(want[1], dtype="<f4")
            b = np.frombuffer(key[1], dtype="<f4")
            with np.errstate(invalid="ignore"):
                diff = np.nanmax(np.abs(a.astype(np.float64) - b)) if np.isfinite(a - b).any() else math.nan
            parts = [f"positions up to {diff:.3g} apart" if not np.array_equal(a, b, equal_nan=True) else ""]
            parts += [
                "time" if want[0] != key[0] else "",
                "components" if want[2] != key[2] else "",
                f"plans: clean {plans_text(want[3])}, here {plans_text(key[3])}" if want[3] != key[3] else "",
            ]
            detail += " (" + ", ".join(p for p in parts if p) + ")"
        kind = self._blame(j, k)
        raise _RoundStoppedError(Event("corrupted", kind, res.number, k, None, detail + self._sent_so_far(kind)))

    # --- what went wrong, and whose fault ---

    def _sent_so_far(self, kind: str | None) -> str:
        ks = self.res.kind_stats.get(kind) if kind else None
        if ks is None or not ks.variants:
            return ""
        return " [its datagrams so far: " + ", ".join(f"{v} {n}" for v, n in ks.variants.most_common()) + "]"

    def _blame(self, j: int, k: int) -> str | None:
        """The kind of the episode output ``j`` could see (inputs ``j .. k``), else the last one before."""
        inside = [e for e in self.plan.episodes if e.start <= k and e.start + e.frames > j]
        if inside:
            return inside[-1].kind
        before = [e for e in self.plan.episodes if e.start <= k]
        return before[-1].kind if before else None

    def _trouble(self, handled: Handled, kind: str | None, k: int, number: int | None, h: Hostile | None) -> Event:
        if handled.status == "busy":
            what = "stalled"
            detail = (
                f"still busy {handled.wall_ns / 1e9:.1f} s after the datagram ({handled.cpu_ns / 1e9:.1f} s of CPU)"
            )
        else:
            rc = self.child.wait_exit(2.0)
            what = "ended" if rc == 0 else "crashed"
            detail = f"exit {rc}: {last_error(log_tail(self.child.log_path))}"
        if h is None:
            detail += f" (on a valid chunk of frame {k})"
        return self._event(what, kind, k, number, h, detail)

    def _released(self, kind: str, k: int, number: int, h: Hostile) -> Event:
        new = sorted(i for i in self.outputs.frames if i >= max(0, self.completed - self.s.lookahead))
        rc = self.child.wait_exit(self.s.lookahead / self.s.fps + 1.0)
        span = f"{new[0]}..{new[-1]}" if new else "?"
        if rc is None:
            return self._event("took_as_frame", kind, k, number, h, f"output frames {span} left after it")
        what = "ended" if rc == 0 else "crashed"
        return self._event(
            what,
            kind,
            k,
            number,
            h,
            f"output frames {span} left after it, then exit {rc}"
            + (f": {last_error(log_tail(self.child.log_path))}" if rc else ""),
        )

    def _timeout(self, k: int) -> Event:
        return Event("timeout", None, self.res.number, k, None, "the --timeout came before the round's end")

    def _event(self, what: str, kind: str | None, k: int, number: int | None, h: Hostile | None, detail: str) -> Event:
        if h is None:
            return Event(what, kind, self.res.number, k, number, detail)
        return Event(what, kind, self.res.number, k, number, detail, h.variant, len(h.data), h.data[:64].hex())


# --- the stream, the model, the reference --------------------------------------------------------------------


def read_positions(path: Path) -> tuple[np.ndarray, float, list[str] | None]:
    """(T, N, 3) float64 positions, fps and point names of a take (offline's reader, or a bare .npz)."""
    try:
        from offline import read_take

        take = read_take(str(path))
        return take.positions, float(take.fps), take.names
    except ImportError:
        data = np.load(path)
        names = [str(n) for n in data["marker_names"]] if "marker_names" in data.files else None
        return np.asarray(data["positions"], dtype=np.float64), float(data["fps"]), names


def calibrate(take: Path, out: Path, stabilize: str | None, timeout_s: float, root: Path = ROOT) -> str | None:
    """``python -m stream calibrate TAKE -o OUT [--stabilize REFS]`` in ``root``; None when it worked, else why."""
    cmd = [sys.executable, "-m", "stream", "calibrate", str(take.resolve()), "-o", str(out)]
    if stabilize:
        cmd += ["--stabilize", stabilize]
    try:
        done = subprocess.run(
            cmd, cwd=root, env=child_env(root=root), capture_output=True, text=True, timeout=timeout_s
        )
    except subprocess.TimeoutExpired:
        return f"calibrate took more than {timeout_s:.0f} s"
    if done.returncode != 0 or not out.exists():
        return f"calibrate exited {done.returncode}: {last_error(done.stderr + done.stdout)}"
    return None


def stream_frames(take: np.ndarray, frames: int, fps: float, encode: Callable, chunk_bytes: int):
    """The stream: the take forth and back for ``frames`` frames, each as its ``/face/frame`` datagrams.

    Returns
    -------
    datagrams : list of list of bytes
    layouts : per frame, (first point, count) of each chunk (read back with python-osc)
    positions : (frames, N, 3) float32
    times : (frames,) float64
    """
    from pythonosc import osc_packet

    source = pingpong(frames, take.shape[0])
    positions = take[source].astype(np.float32)
    times = np.arange(frames) / fps
    datagrams, layouts = [], []
    for k in range(frames):
        dgrams = list(encode(k, float(times[k]), take[source[k]], chunk_bytes))
        layout = []
        for d in dgrams:
            m = osc_packet.OscPacket(d).messages[0].message
            layout.append((int(m.params[4]), len(m.params[5]) // 12))
        datagrams.append(dgrams)
        layouts.append(tuple(layout))
    return datagrams, layouts, positions, times


def offline_difference(
    model_path: Path, positions: np.ndarray, fps: float, names, lookahead: int, reference: dict[int, tuple]
) -> dict:
    """The clean run against offline ``anticipate(stream, model, horizon=L)``, as float32."""
    try:
        from offline import Model, anticipate
        from offline.take import Take

        model = Model.load(str(model_path))
        result = anticipate(
            Take(positions=positions.astype(np.float64), fps=fps, names=names), model, horizon=lookahead
        )
    except Exception as exc:  # noqa: BLE001 - informative only; a refactor may have moved things
        return {"skipped": f"{type(exc).__name__}: {exc}"[:300]}
    want = result.positions.astype("<f4")
    got = np.full_like(want, np.nan)
    for j, key in reference.items():
        if 0 <= j < len(got) and len(key[1]) == want[j].nbytes:
            got[j] = np.frombuffer(key[1], dtype="<f4").reshape(want[j].shape)
    both = np.isfinite(want) & np.isfinite(got)
    diff = np.abs(want.astype(np.float64) - got)
    ulp = np.spacing(np.abs(want).astype(np.float32)).astype(np.float64)
    return {
        "frames": int(len(want)),
        "max_abs": float(diff[both].max()) if both.any() else math.nan,
        "max_float32_ulps": float((diff[both] / ulp[both]).max()) if both.any() else math.nan,
        "nan_mismatch": int((np.isfinite(want) != np.isfinite(got)).sum()),
    }


# --- the verdicts ----------------------------------------------------------------------------------------------


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else math.nan


def kind_view(rounds: list[RoundResult], names: list[str]) -> dict[str, tuple[RoundResult, KindStats, Event | None]]:
    """Each kind's last round, its figures there, and the event it caused (if it stopped that round)."""
    out = {}
    for name in names:
        for r in reversed(rounds):
            if name in r.kind_stats:
                out[name] = (r, r.kind_stats[name], r.event if r.event and r.event.kind == name else None)
                break
    return out


def outcome(ks: KindStats, event: Event | None, limit_ms: float) -> str:
    if event is not None:
        at = f"datagram {event.datagram}" if event.datagram else f"frame {event.frame}"
        at += f", {event.variant}" if event.variant else ""
        return f"{event.what.upper().replace('_', ' ')} ({at}): {event.detail}"
    notes = []
    if ks.over:
        notes.append(f"{ks.over} over {limit_ms:g} ms")
    if ks.stopped:
        notes.append(ks.stopped)
    return "; ".join(notes) if notes else "ok"


def counting(r: RoundResult, name: str) -> str:
    """Whether the stretches of round ``r`` that hold only this kind's datagrams count them right."""
    mine = [iv for iv in r.intervals if set(iv.kinds) == {name}]
    if not mine:
        return "-"
    return "WRONG" if any(iv.problems() for iv in mine) else "ok"


def machine_allowance(bare_over: int, bare_cpu_s: float, cpu_s: float) -> int:
    """How many datagrams may go over the limit by the machine's doing alone in `cpu_s` seconds of the processor's
    CPU: a bare receiver's rate of them per CPU second (`bare_over` in `bare_cpu_s`; an interrupt or a migration
    lands on a datagram as often as the datagram is on the CPU) times `cpu_s`, plus two standard deviations of a
    Poisson count and one."""
    expected = bare_over * cpu_s / bare_cpu_s if bare_cpu_s > 0 else 0.0
    return math.floor(expected + 2.0 * math.sqrt(expected) + 1.0)


def time_against_bare(view: dict, bare: dict, limit_ms: float, slow: list[tuple[float, str]]) -> dict:
    """The time check beside the machine's own cost: datagrams over the limit no more often per CPU second than a
    bare Python receiver's, sent the same traffic in the same run (`bare_baseline`), and every kind's p99 under the
    limit."""
    sent = sum(ks.sent for _, ks, _ in view.values())
    over = sum(ks.over for _, ks, _ in view.values())
    cpu_s = sum(sum(ks.cpu_us) for _, ks, _ in view.values()) / 1e6
    p99 = max((pct(ks.cpu_us, 99) / 1e3, name) for name, (_, ks, _) in view.items() if ks.cpu_us)
    allowed = machine_allowance(bare["over_limit"], bare["cpu_s"], cpu_s)
    ok = over <= allowed and p99[0] <= limit_ms
    return {
        "pass": ok,
        "detail": f"{over} of {sent} hostile datagrams over {limit_ms:g} ms of CPU in {cpu_s:.0f} CPU s (worst "
        f"{slow[0][1]} {slow[0][0]:.1f} ms); a bare Python receiver sent the same traffic: {bare['over_limit']} of "
        f"{bare['datagrams']} in {bare['cpu_s']:.0f} CPU s (worst {bare['cpu_us'][2] / 1e3:.1f} ms): "
        + (f"as often, within its noise (at most {allowed})" if over <= allowed else f"more than its {allowed}")
        + f"; every kind's p99 at most {p99[0]:.2f} ms ({p99[1]})",
    }


def verdicts(
    rounds: list[RoundResult],
    names: list[str],
    frames: int,
    limit_ms: float,
    memory_mb: float,
    bare: dict | None = None,
) -> dict[str, dict]:
    final = rounds[-1]
    whole = final.event is None
    events = [r.event for r in rounds if r.event is not None]
    view = kind_view(rounds, names)
    checks = {}

    stopped = [f"{e.kind or '?'} {e.what.replace('_', ' ')}" for e in events]
    ok = whole and final.equal == frames and not events
    checks["frames"] = {
        "pass": ok,
        "detail": (
            f"last round: {final.equal}/{frames} output frames equal to the clean run's"
            + (f", {final.missing} missing" if final.missing else "")
            + ("" if whole else " (it did not run to its end)")
            + (f"; stopped the stream in {len(events)} round(s): " + ", ".join(stopped) if events else "")
        ),
    }

    wrong = []
    if not whole or final.stats is None:
        wrong.append("no round ran to its end with its final /anticipation/stats")
    elif final.stats[0] != frames or final.stats[1] != frames:
        wrong.append(f"last round: received {final.stats[0]}, emitted {final.stats[1]} of {frames} frames")
    checked = 0
    for r in rounds:
        for iv in r.intervals:
            checked += 1
            problems = iv.problems()
            if problems:
                who = ", ".join(f"{k} x{n}" for k, n in iv.kinds.most_common()) or "valid frames only"
                wrong.append(f"round {r.number}, after {who}: {'; '.join(problems)}")
    hostile = sum(r.hostile_sent for r in rounds)
    checks["drops"] = {
        "pass": not wrong,
        "detail": (f"{len(wrong)} problem(s): " + " | ".join(wrong[:6]) + (" | ..." if len(wrong) > 6 else ""))
        if wrong
        else f"{checked} stretches between stats messages, {hostile} hostile datagrams in all: every reason in its "
        "range",
    }

    slow = sorted(((max(ks.cpu_us) / 1e3, name) for name, (_, ks, _) in view.items() if ks.cpu_us), reverse=True)
    stalls = [e.kind or "?" for e in events if e.what == "stalled"]
    over = [(ms, name) for ms, name in slow if ms > limit_ms]
    checks["time"] = {
        "pass": not over and not stalls,
        "detail": (
            ", ".join(f"{name} {ms:.1f} ms" for ms, name in over[:8])
            if over
            else f"every hostile datagram under {limit_ms:g} ms of CPU (worst {slow[0][1]} {slow[0][0]:.2f} ms)"
            if slow
            else "nothing sent"
        )
        + (f"; stalled: {', '.join(stalls)}" if stalls else ""),
    }
    if bare is not None and over and not stalls:
        checks["time"] = time_against_bare(view, bare, limit_ms, slow)

    limit_kb = memory_mb * 1024
    grew = sorted(
        ((ks.rss_bursts_kb, name) for name, (_, ks, _) in view.items() if ks.rss_bursts_kb > limit_kb), reverse=True
    )
    parts = []
    flat = True
    if whole and "after_pass_1" in final.rss_kb:
        growth = final.rss_kb["end"] - final.rss_kb["after_pass_1"]
        flat = growth <= limit_kb
        parts.append(
            f"last round VmRSS {final.rss_kb['start'] / 1024:.1f} MB at its start, "
            f"{final.rss_kb['after_pass_1'] / 1024:.1f} after the first pass, "
            f"{final.rss_kb['end'] / 1024:.1f} at its end ({growth:+d} KB)"
        )
    else:
        flat = False
        parts.append("no round ran to its end")
    if grew:
        parts.append(
            "grew over its bursts: "
            + ", ".join(f"{name} {kb / 1024:+.1f} MB over {view[name][1].sent} datagrams" for kb, name in grew)
        )
    checks["memory"] = {"pass": flat and not grew, "detail": "; ".join(parts)}

    down = [f"{e.kind or '?'} {e.what} in round {e.round}" for e in events if e.what in ("crashed", "stalled", "ended")]
    bad_end = [
        f"round {r.number} exit {r.end_status} after /face/end"
        for r in rounds
        if r.event is None or r.event.what in ("took_as_frame", "froze", "corrupted")
        if r.end_status not in (0,)
    ]
    checks["alive"] = {
        "pass": not down and not bad_end,
        "detail": "; ".join(down + bad_end) or "every processor stayed up and exited 0 after /face/end",
    }
    return checks


# --- the report ------------------------------------------------------------------------------------------------


def expect_text(ks: KindStats) -> str:
    reasons = sorted(set(ks.expected.high) | set(ks.expected.low))
    short = {
        "unknown_address": "unknown",
        "bad_arguments": "args",
        "bad_blob": "blob",
        "wrong_point_count": "count",
        "old_frame": "old",
        "repeated_chunk": "repeated",
        "too_deep": "deep",
        "too_many_messages": "many",
        "bad_address": "address",
        "bad_index": "index",
        "far_index": "far",
        "bad_value": "value",
    }
    text = "|".join(short.get(r, r) for r in reasons)
    return (text + "|any" if text else "any") if ks.expected.any_high else text


def print_report(report: dict, view: dict, rounds: list[RoundResult], checks: dict, limit_ms: float, out) -> None:
    w = out.write
    w(
        f"\n{'kind':<21} {'round':>5} {'sent':>6}  {'expected drops':<42} {'cpu ms p50':>10} {'p99':>6} {'max':>8} "
        f"{'>' + format(limit_ms, 'g') + 'ms':>5} {'rss KB':>7} {'counted':>7}  outcome\n"
    )
    for name, (r, ks, event) in view.items():
        w(
            f"{name:<21} {r.number:>5} {ks.sent:>6}  {expect_text(ks):<42} {pct(ks.cpu_us, 50) / 1e3:>10.3f} "
            f"{pct(ks.cpu_us, 99) / 1e3:>6.2f} {max(ks.cpu_us, default=math.nan) / 1e3:>8.2f} {ks.over:>5} "
            f"{ks.rss_bursts_kb:>+7d} {counting(r, name):>7}  {outcome(ks, event, limit_ms)}\n"
        )
    final = rounds[-1]
    if final.stats is not None:
        counted = dict(zip(final.stats[2::2], final.stats[3::2], strict=False))
        w(
            f"\nlast round's /anticipation/stats: received {final.stats[0]}, emitted {final.stats[1]} of "
            f"{final.frames} frames; {final.hostile_sent} hostile datagrams\n"
        )
        w(f"{'reason':<20} {'counted':>9}  expected\n")
        for reason in sorted(set(counted) | set(final.expected.high) | set(final.expected.low)):
            low, high = final.expected.range_of(reason)
            mark = "" if low <= counted.get(reason, 0) <= high else "   <- out of range"
            w(f"{reason:<20} {counted.get(reason, 0):>9}  {low}..{high}{mark}\n")
    w("\nrounds:\n")
    for r in rounds:
        what = "ran to its end" if r.event is None else f"{r.event.what} ({r.event.kind or 'no kind'})"
        w(
            f"  {r.number:>2}: {len(r.kinds)} kinds, {r.hostile_sent} hostile datagrams, {r.duration_s:.1f} s, "
            f"{what}; log {r.log_bytes / 1e6:.1f} MB\n"
        )
    clean = report["clean"]
    lat = report["latency_us"]
    w(
        f"\nvalid frames' output latency (us, input k's last chunk sent -> output k-L in), p50 / p99 / max: clean "
        f"{lat['clean'][0]:.0f} / {lat['clean'][1]:.0f} / {lat['clean'][2]:.0f}; last round after a burst "
        f"{lat['after_burst'][0]:.0f} / {lat['after_burst'][1]:.0f} / {lat['after_burst'][2]:.0f}, quiet "
        f"{lat['quiet'][0]:.0f} / {lat['quiet'][1]:.0f} / {lat['quiet'][2]:.0f}\n"
    )
    w(
        f"a valid chunk costs {clean['chunk_cpu_us'][0]:.0f} / {clean['chunk_cpu_us'][1]:.0f} / "
        f"{clean['chunk_cpu_us'][2]:.0f} us of CPU (p50 / p99 / max, clean run); clean VmRSS "
        f"{clean['rss_kb'].get('start', 0) / 1024:.1f} -> {clean['rss_kb'].get('end', 0) / 1024:.1f} MB\n"
    )
    off = report.get("offline", {})
    if "skipped" in off:
        w(f"clean run against offline anticipate(horizon=L): skipped ({off['skipped']})\n")
    elif off:
        w(
            f"clean run against offline anticipate(horizon=L): max |difference| {off['max_abs']:.3g} "
            f"({off['max_float32_ulps']:.1f} float32 ulps), {off['nan_mismatch']} NaN mismatches over "
            f"{off['frames']} frames\n"
        )
    drops = sum(r.kernel_drops for r in rounds)
    errors = sum(r.send_errors for r in rounds)
    if drops or errors:
        w(f"kernel drops at the processor's socket: {drops}; send errors here: {errors}\n")
    w("\n")
    for name, c in checks.items():
        w(f"[{'PASS' if c['pass'] else 'FAIL'}] {name}: {c['detail']}\n")


def round_json(r: RoundResult) -> dict:
    kinds = {}
    for name, ks in r.kind_stats.items():
        kinds[name] = {
            "planned": ks.planned,
            "sent": ks.sent,
            "over_limit": ks.over,
            "stopped": ks.stopped,
            "cpu_ms": [pct(ks.cpu_us, 50) / 1e3, pct(ks.cpu_us, 99) / 1e3, max(ks.cpu_us, default=math.nan) / 1e3],
            "wall_ms_max": max(ks.wall_us, default=math.nan) / 1e3,
            "burst_ms_max": ks.burst_ms_max,
            "rss_second_half_kb": ks.rss_second_half_kb,
            "rss_bursts_kb": ks.rss_bursts_kb,
            "variants": dict(ks.variants),
            "expected": ks.expected.as_dict(),
            "slow": ks.slow,  # (CPU us, the thread's page faults meanwhile, stats sent meanwhile, variant) of each over
        }
    return {
        "round": r.number,
        "kinds": kinds,
        "event": asdict(r.event) if r.event else None,
        "frames": r.frames,
        "compared": r.compared,
        "equal": r.equal,
        "missing": r.missing,
        "first_difference": r.first_difference,
        "rss_kb": r.rss_kb,
        "stats": r.stats,
        "end_status": r.end_status,
        "log_bytes": r.log_bytes,
        "kernel_drops": r.kernel_drops,
        "send_errors": r.send_errors,
        "hostile_sent": r.hostile_sent,
        "duration_s": r.duration_s,
        "expected": r.expected.as_dict(),
        "stretches": [
            {
                "kinds": dict(iv.kinds),
                "counted": {k: v for k, v in iv.counted.items() if v},
                "expected": iv.expected.as_dict(),
                "problems": iv.problems(),
            }
            for iv in r.intervals
        ],
        "latency_us": {k: [pct(v, 50), pct(v, 99), max(v, default=math.nan)] for k, v in r.latency_us.items()},
    }


def _clean_floats(x):
    """JSON without NaN: None instead."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _clean_floats(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean_floats(v) for v in x]
    return x


# --- main ------------------------------------------------------------------------------------------------------


def parse_kinds(text: str | None) -> list[Kind]:
    if not text:
        return list(KINDS)
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in KIND_NAMES]
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown kind(s) {', '.join(unknown)}; the kinds: {', '.join(KIND_NAMES)}")
    return [k for k in KINDS if k.name in names]


BARE_RECEIVER = r"""
import select, signal, socket, sys
signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it kills this one
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
s.bind(("127.0.0.1", int(sys.argv[1])))
s.setblocking(False)
buffer = bytearray(1 << 16)
view = memoryview(buffer)
poller = select.poll()
poller.register(s, select.POLLIN)
print("listening", flush=True)
while True:
    while True:
        try:
            size, sender = s.recvfrom_into(buffer)
        except BlockingIOError:
            break
        bytes(view[:size]).startswith(b"#bundle")
    poller.poll(50)
"""


def bare_baseline(kinds: list[Kind], count: int, per_frame: int, fps: float, limit_ms: float, seed: int) -> dict:
    """The machine's own share of a datagram's cost: a bare Python receiver (read, copy, poll; nothing else) in its
    own process, sent `count` of the kinds' datagrams in turn, `per_frame` before each frame period, each timed as
    the processor's are (`settle`)."""
    positions = np.zeros((41, 3), np.float32)
    ctx = Context(1000, 41, positions, 1000 / fps, (), ((0, 41),), False)
    rngs = {k.name: kind_rng(seed, k.name) for k in kinds}
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-c", BARE_RECEIVER, str(port)], stdout=subprocess.PIPE)
    try:
        assert proc.stdout is not None
        proc.stdout.readline()
        mon = Monitor(proc.pid, port)
        cpu = []
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            due = time.monotonic()
            for i in range(count):
                if i % per_frame == 0:
                    due += 1.0 / fps
                    time.sleep(max(0.0, due - time.monotonic()))
                kind = kinds[i % len(kinds)]
                data = kind.make(rngs[kind.name], ctx).data
                before = mon.sched()
                t0 = time.perf_counter_ns()
                sock.sendto(data, ("127.0.0.1", port))
                cpu.append(settle(mon, before, t0, 3.0).cpu_ns / 1e3)
        mon.close()
    finally:
        proc.kill()
        proc.wait()
    return {
        "datagrams": count,
        "cpu_us": [pct(cpu, 50), pct(cpu, 99), max(cpu, default=math.nan)],
        "cpu_s": sum(cpu) / 1e6,
        "over_limit": sum(c > limit_ms * 1e3 for c in cpu),
    }


def main(argv: list[str] | None = None) -> int:
    p = tool_parser(__doc__)
    p.add_argument("--take", type=Path, default=SAMPLE, help="the real take streamed (default: the bundled sample)")
    p.add_argument(
        "--root",
        type=Path,
        default=ROOT,
        help="the checkout whose 'python -m stream' is tested: run there, first on PYTHONPATH (default: this one)",
    )
    p.add_argument("--hostile", type=int, default=100_000, help="hostile datagrams a round (default: %(default)s)")
    p.add_argument("--kinds", default=None, help="a subset of: " + ",".join(KIND_NAMES))
    p.add_argument(
        "--chunk-bytes",
        type=int,
        default=256,
        help="largest input datagram of a valid frame, so frames come in chunks (default: %(default)s)",
    )
    p.add_argument(
        "--chunk-flood",
        type=int,
        default=40_000,
        help="chunk_flood's datagrams (at most half of --hostile; default: %(default)s)",
    )
    p.add_argument(
        "--per-frame",
        type=int,
        default=PER_FRAME,
        help="hostile datagrams before one valid frame at most, the chunk flood's burst aside (default: %(default)s)",
    )
    p.add_argument("--limit-ms", type=float, default=5.0, help="CPU per datagram allowed (default: %(default)s)")
    p.add_argument("--memory-mb", type=float, default=1.0, help="VmRSS growth allowed (default: %(default)s)")
    p.add_argument(
        "--bare",
        type=int,
        default=0,
        metavar="N",
        help="instead: the machine's own cost, N datagrams timed in a bare Python receiver (read, copy, poll)",
    )
    p.add_argument(
        "--baseline",
        type=int,
        default=0,
        metavar="N",
        help="after the rounds, time N datagrams in a bare Python receiver too: datagrams over --limit-ms pass "
        "when no more frequent than its (default: 0, none)",
    )
    p.add_argument(
        "--stall", type=float, default=3.0, help="seconds busy on one datagram that make a stall (default: %(default)s)"
    )
    p.add_argument(
        "--max-slow",
        type=int,
        default=20,
        help="datagrams over the limit before a kind is stopped for the round (default: %(default)s)",
    )
    p.add_argument(
        "--kind-time", type=float, default=20.0, help="seconds one kind may take in a round (default: %(default)s)"
    )
    p.add_argument("--timeout", type=float, default=300.0, help="overall bound in seconds (default: %(default)s)")
    add_common_arguments(
        p,
        model={"type": Path, "help": "a model from 'python -m stream calibrate' (default: calibrate one on the take)"},
        stabilize={"help": f"calibration references (default for the sample: {SAMPLE_REFS})"},
        lookahead={"help": "L in frames (default: 0.3 s at the take's rate)"},
        seed={"help": "(default: %(default)s)"},
        json={"type": Path, "help": "also write the figures as JSON"},
        check=True,
    )
    args = p.parse_args(argv)
    try:
        kinds = parse_kinds(args.kinds)
    except argparse.ArgumentTypeError as exc:
        p.error(str(exc))
    if (
        args.hostile < 1
        or args.per_frame < 1
        or args.chunk_bytes < 108
        or args.chunk_bytes > MAX_UDP
        or args.stall <= 0
        or args.timeout < 30
    ):
        p.error(
            "--hostile and --per-frame must be at least 1, --chunk-bytes 108..65507, --stall positive, "
            "--timeout at least 30"
        )
    if args.bare < 0 or args.baseline < 0:
        p.error("--bare and --baseline take a count of datagrams, 0 or more")
    if not args.take.is_file():
        p.error(f"{args.take}: no such file")
    if not sys.platform.startswith("linux"):
        p.error("this benchmark watches the processor through Linux's /proc")
    signal.signal(signal.SIGTERM, _terminated)  # so that the processor is killed on the way out
    if args.bare > 0:
        fps = read_positions(args.take)[1]
        bare = bare_baseline(kinds, args.bare, args.per_frame, fps, args.limit_ms, args.seed)
        p50, p99, most = bare["cpu_us"]
        print(
            f"a bare Python receiver, {args.bare} datagrams of {len(kinds)} kinds: CPU p50 {p50:.0f} us, p99 "
            f"{p99:.0f} us, max {most:.0f} us; {bare['over_limit']} over {args.limit_ms:g} ms"
        )
        if args.json:
            args.json.write_text(json.dumps(_clean_floats({"bare": bare}), indent=1))
        return 0
    started = time.monotonic()
    deadline = started + args.timeout - 10.0  # the last seconds are for the last /face/end and the report

    def log(msg: str) -> None:
        print(f"[{time.monotonic() - started:6.1f} s] {msg}", file=sys.stderr, flush=True)

    encode, encode_end, reasons, where = project_codec()
    positions, fps, names = read_positions(args.take)
    lookahead = args.lookahead or max(math.ceil(0.3 * fps - 1e-9), 4)
    with tempfile.TemporaryDirectory(prefix="fuzz_osc-") as tmp:
        workdir = Path(tmp)
        model = args.model.resolve() if args.model else None
        if model is None:
            model = workdir / "model.npz"
            refs = args.stabilize or (SAMPLE_REFS if args.take.resolve() == SAMPLE.resolve() else None)
            why = calibrate(args.take, model, refs, min(120.0, args.timeout / 2), args.root.resolve())
            if why:
                print(f"fuzz_osc: cannot learn a model: {why}", file=sys.stderr)
                return 1 if args.check else 0
        quiet = math.ceil(STATS_GAP_S * fps)

        def plan_for(active: list[Kind], frames: int = 0) -> Plan:
            return build_plan(
                active, args.hostile, args.chunk_flood, lookahead, args.seed, frames, args.per_frame, quiet
            )

        # Room for every round: a round without a kind shares its datagrams among the others' longer episodes.
        frames = max((plan_for(kinds[:i] + kinds[i + 1 :]).frames for i in range(len(kinds))), default=0)
        frames = max(frames, plan_for(kinds).frames) * 11 // 10
        dgrams, layouts, stream_positions, times = stream_frames(positions, frames, fps, encode, args.chunk_bytes)
        if any(len(layout) < 2 for layout in layouts) and any(k.mid_frame for k in kinds):
            log("frames of one chunk have no middle: mid_frame is left out (a smaller --chunk-bytes keeps it)")
            kinds = [k for k in kinds if not k.mid_frame]
        setup = Setup(
            dgrams,
            layouts,
            stream_positions,
            times,
            positions.shape[1],
            fps,
            lookahead,
            model,
            workdir,
            encode_end,
            args.stall,
            args.limit_ms,
            args.max_slow,
            args.kind_time,
            args.seed,
            args.root.resolve(),
        )
        log(
            f"{frames} frames ({positions.shape[0]}-frame take forth and back, {positions.shape[1]} points, "
            f"{len(dgrams[0])} datagrams a frame), lookahead {lookahead}, {len(kinds)} kinds, "
            f"{args.hostile} hostile datagrams a round; encoder from {where}"
        )
        clean = RoundRunner(setup, build_plan([], 0, 0, lookahead, args.seed, frames), [], None, 0, deadline).run()
        if clean.event is not None or len(clean.reference) != frames:
            what = clean.event.detail if clean.event else f"{len(clean.reference)} of {frames} frames came out"
            print(f"fuzz_osc: the clean run failed: {what}\n{log_tail(workdir / 'round-0.log', 2000)}", file=sys.stderr)
            return 1 if args.check else 0
        log(f"clean run: {frames} frames out in {clean.duration_s:.1f} s")
        rounds: list[RoundResult] = []
        active = list(kinds)
        while active:
            plan = plan_for(active, frames)
            if plan.frames > frames:  # several kinds set aside: denser bursts, the same frames
                plan = build_plan(
                    active,
                    args.hostile,
                    args.chunk_flood,
                    lookahead,
                    args.seed,
                    frames,
                    math.ceil(args.per_frame * plan.frames / frames) + 1,
                    quiet,
                )
            r = RoundRunner(setup, plan, active, clean.reference, len(rounds) + 1, deadline).run()
            rounds.append(r)
            e = r.event
            log(
                f"round {r.number}: {r.hostile_sent} hostile datagrams in {r.duration_s:.1f} s, "
                + ("ran to its end" if e is None else f"{e.what} ({e.kind}): {e.detail}")
            )
            if e is None or e.kind is None or e.what in ("timeout", "start_failed"):
                break
            active = [k for k in active if k.name != e.kind]
        if not rounds:
            print("fuzz_osc: no kinds to send", file=sys.stderr)
            return 0
        offline = offline_difference(model, stream_positions, fps, names, lookahead, clean.reference)
        bare = None
        if args.baseline > 0:
            bare = bare_baseline(kinds, args.baseline, args.per_frame, fps, args.limit_ms, args.seed)
            log(
                f"a bare Python receiver, {args.baseline} datagrams: CPU p50 / p99 / max "
                + " / ".join(f"{v:.0f}" for v in bare["cpu_us"])
                + f" us, {bare['over_limit']} over {args.limit_ms:g} ms"
            )
    names_run = [k.name for k in kinds]
    view = kind_view(rounds, names_run)
    checks = verdicts(rounds, names_run, frames, args.limit_ms, args.memory_mb, bare)
    final = rounds[-1]
    clean_lat = [v for vs in clean.latency_us.values() for v in vs]
    report = {
        "meta": {
            "python": platform.python_version(),
            "machine": platform.machine(),
            "cpus": os.cpu_count(),
            "python_osc": _version("python-osc"),
            "encoder": where,
            "drop_reasons": list(reasons),
            "seconds": time.monotonic() - started,
        },
        "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
        | {"lookahead": lookahead, "frames": frames, "kinds": names_run},
        "bare": bare,
        "clean": {
            "chunk_cpu_us": [
                pct(clean.chunk_cpu_us, 50),
                pct(clean.chunk_cpu_us, 99),
                max(clean.chunk_cpu_us, default=math.nan),
            ],
            "rss_kb": clean.rss_kb,
            "stats": clean.stats,
            "duration_s": clean.duration_s,
        },
        "latency_us": {"clean": [pct(clean_lat, 50), pct(clean_lat, 99), max(clean_lat, default=math.nan)]}
        | {k: [pct(v, 50), pct(v, 99), max(v, default=math.nan)] for k, v in final.latency_us.items()},
        "offline": offline,
        "rounds": [round_json(r) for r in rounds],
        "kinds": {
            name: {"round": r.number, "outcome": outcome(ks, ev, args.limit_ms)} for name, (r, ks, ev) in view.items()
        },
        "checks": checks,
    }
    print_report(report, view, rounds, checks, args.limit_ms, sys.stdout)
    if args.json:
        args.json.write_text(json.dumps(_clean_floats(report), indent=1))
    return 1 if args.check and not all(c["pass"] for c in checks.values()) else 0


def _terminated(signum, _frame) -> None:
    raise SystemExit(128 + signum)


def _version(package: str) -> str:
    try:
        from importlib.metadata import version

        return version(package)
    except Exception:  # noqa: BLE001
        return "?"


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        print("fuzz_osc: interrupted; nothing written", file=sys.stderr)
        sys.exit(130)
