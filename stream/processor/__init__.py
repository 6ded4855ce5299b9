"""The live processor (SPEC 14-16) and its stages: intake (stabilise), filtered (filter), segmenter (segment),
decider (decide and blend), over fixed-capacity rings (ring); ``processor`` is the loop that passes each frame on."""

from stream.processor.decider import PlanEvent
from stream.processor.processor import Processor

__all__ = ["PlanEvent", "Processor"]
