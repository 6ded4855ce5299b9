"""Figures of a run as PNG files (an extra: matplotlib). `write_plots` (``run``) picks them; ``faces`` draws the face
(components, filmstrips), ``graphs`` the graphs ``G_c`` (graphs, targets, overview), ``weights`` a blendshape run's,
with the colours and a target's marks of ``common``."""

from offline.figures.run import write_plots

__all__ = ["write_plots"]
