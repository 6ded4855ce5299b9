"""R5's locality: the weights of the refined method's blend around the participating components.

``w_n = 1`` on the participants' points, ``exp(-(d / r)^2)`` on other analysed points up to ``d = 3 r`` (``d`` the
distance in ``X0`` to the nearest participating point, ``r = falloff`` times ``point_spacing``), 0 beyond: a
blink never moves the chin. The stabilisation's reference points keep ``w = 0`` whatever their component: the head's
motion the output is mapped back with is measured on them, so a wind-up that moved them would move the head for
whoever stabilises the output on the same points. The blend that applies them is ``offline.blend.release``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

MEMO_SIZE = 256  # sets of participants whose weights are kept (all of them are forgotten when it is full)


class Falloff:
    """R5's weights for any set of participating components, from each component's distance table.

    ``distance[c, n]`` is the distance in ``X0`` from point ``n`` to the nearest point of component ``c``
    (infinite beyond ``3 r``), computed once per model: a plan's weights are then a minimum over a few rows.
    """

    def __init__(
        self,
        x0: np.ndarray,
        analysed: np.ndarray,
        label: np.ndarray,
        count: int,
        spacing: float,
        falloff: float,
        fixed: np.ndarray | None = None,
    ):
        self.label = label
        self.fixed = np.empty(0, dtype=np.int64) if fixed is None else np.asarray(fixed, dtype=np.int64)
        self.analysed = analysed
        self.r = falloff * spacing
        self.distance = np.full((count, x0.shape[0]), np.inf)
        if self.r > 0:
            for c in range(count):
                members = np.flatnonzero(label == c)
                if members.size:
                    d, _ = cKDTree(x0[members]).query(x0, distance_upper_bound=3.0 * self.r)
                    self.distance[c] = d
        self._memo: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray]] = {}

    def weights(self, components: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """1 on the components' points, ``exp(-(d / r)^2)`` up to ``d = 3 r`` on other analysed points, ``d``
        the distance to the nearest participating point and ``r = falloff * spacing``; 0 elsewhere and on the
        ``fixed`` points (the stabilisation's references).

        Returns
        -------
        support : (K,) int64, the points with ``w > 0``, ascending; weight : (K,) float64. Both read-only, and
        the same arrays for the same components (a live plan's weights are made once per set of participants).
        """
        key = tuple(components)
        got = self._memo.get(key)
        if got is None:
            if len(self._memo) >= MEMO_SIZE:
                self._memo.clear()
            got = self._memo[key] = self._weights(components)
        return got

    def _weights(self, components: list[int]) -> tuple[np.ndarray, np.ndarray]:
        w = np.zeros(self.label.shape[0])
        mine = np.zeros(self.label.shape[0], dtype=bool)
        for c in components:  # a few components: a comparison each is cheaper than numpy.isin's sort
            mine |= self.label == c
        w[mine] = 1.0
        if self.r > 0 and components:
            d = self.distance[components].min(axis=0)
            near = self.analysed & ~mine & (d <= 3.0 * self.r)
            w[near] = np.exp(-((d[near] / self.r) ** 2))
        w[self.fixed] = 0.0
        support = np.flatnonzero(w > 0.0)
        weight = w[support]
        support.flags.writeable = weight.flags.writeable = False
        return support, weight


def point_spacing(x0: np.ndarray, analysed: np.ndarray) -> float:
    """The median distance in ``X0`` from an analysed point to its nearest other one (R5's unit)."""
    pts = x0[analysed]
    if pts.shape[0] < 2:
        return 0.0
    d, _ = cKDTree(pts).query(pts, k=2)
    return float(np.median(d[:, 1]))
