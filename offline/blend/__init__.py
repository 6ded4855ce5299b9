"""The blend of a window into the take (SPEC step 12; the refined method's R5, R7, R10), one module per concept.

- ``offline.blend.sampling``: ``X_f~``, the filtered take's interpolant at sub-frame times (``hermite_into``,
  ``take_sampler``, ``sample_take``, ``gradient_at``), read from a take offline and from the ring in the stream.
- ``offline.blend.paper``: the paper's window (hold, anticipate, replay; its gain ``alpha``), the per-frame kernel
  ``blend_frame`` and offline's loop over a take's windows, ``blend_paper``.
- ``offline.blend.release``: the refined method's wind-up and release over a rise, the per-frame kernel
  ``release_frame`` and offline's loop, ``blend_refined``.
- ``offline.blend.consume``: the same blends written into ``X_f`` itself (``anticipate(consume=True)``).

Offline and the stream (``stream.processor.decider``) blend every frame through the same two kernels,
``blend_frame`` and ``release_frame``: this is how the stream's output equals offline's frame for frame. The
weights ``w`` of the refined blend are R5's (``offline.falloff``). Nothing is re-exported here: each name is
imported from the module that defines it.
"""
