"""Animation graphs, their pieces, segments and expressions (paper 4.3, SPEC steps 6-7), one module per concept.

- ``offline.graph.projection``: ``G_c(t)``, the projection of poses on the components' axes (``animation_graphs``
  for a take, ``PoseProjection`` for one pose).
- ``offline.graph.pieces``: the graphs' interpolant as cubic pieces (``interpolant``, ``Pieces``,
  ``local_pieces``, ``hermite_coefficients``), read by ``evaluate`` and ``peak``; the ties' tolerance ``TIE``.
- ``offline.graph.segments``: the segments cut at the neutral band's crossings (``SegmentTracker``, ``segments``)
  and the expressions in them (``Segment``, ``Expression``, ``expression_of``, ``expressions``, ``Thresholds``).

Nothing is re-exported here: each name is imported from the module that defines it.
"""
