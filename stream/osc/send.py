"""A recorded take sent as ``/face/frame`` bundles (``python -m stream send``): what a capture rig would send."""

from __future__ import annotations

import socket
import time

import numpy as np

from stream.net import resolve
from stream.osc.wire import FRAME_IN, MAX_DATAGRAM, encode_end, encode_frame


def send_take(
    positions: np.ndarray,
    fps: float,
    to: tuple[str, int],
    realtime: bool = True,
    max_datagram: int = MAX_DATAGRAM,
    end: bool = True,
    first_index: int = 0,
) -> int:
    """Stream a recorded take as ``/face/frame`` bundles at its frame rate; returns datagrams sent.

    The destination is resolved once (a ValueError naming it when it does not resolve). Interrupted (Ctrl-C),
    it still sends ``/face/end`` before the KeyboardInterrupt goes on, so the processor flushes and stops.
    """
    address = resolve(to)
    sent = 0
    start = time.perf_counter()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            for k, frame in enumerate(positions):
                if realtime:
                    delay = start + k / fps - time.perf_counter()
                    if delay > 0:
                        time.sleep(delay)
                for dgram in encode_frame(FRAME_IN, first_index + k, k / fps, frame, max_datagram):
                    sock.sendto(dgram, address)
                    sent += 1
        finally:
            if end:  # also when interrupted: the processor flushes and stops
                sock.sendto(encode_end(), address)
                sent += 1
    return sent
