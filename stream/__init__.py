"""Live anticipation: a ring-buffered processor with a fixed lookahead (SPEC 14-18).

from offline import learn, read_take
from stream import Processor
proc = Processor(learn(read_take("calibration.c3d")), lookahead=12)
for frame in frames:            # (N, 3) each
    for out in proc.push(frame):
        send(out)
for out in proc.close():
    send(out)
"""

from stream.processor import Processor

__all__ = ["Processor"]
