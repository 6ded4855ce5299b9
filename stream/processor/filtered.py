"""The processor's filter stage (SPEC 2, 6): ``X_f(t)`` from the raw ring, its graph values, and both read back.

``FilterStage`` keeps rings of the filtered frames and of the component graphs, and reads them as offline reads
the whole take: ``X_f~(t)`` and ``G~(t)`` by the same Hermite weights, the graphs' cubic pieces for peaks and
crossings, ``numpy.gradient`` speeds for the refined method (``RingView``). ``state`` and ``restore`` take and give
back the rings and counts as a `FilterState`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from offline.blend.release import SupportRows
from offline.blend.sampling import gradient_at, hermite_into
from offline.filtering import OneEuro, impulse_response
from offline.graph.pieces import Pieces, gradient, hermite_coefficients, local_pieces, piece_roots
from offline.model import Model
from stream.processor.ring import Ring, RingState


@dataclass(frozen=True, eq=False)
class FilterState:
    """What the filter stage holds (copies): the rings of ``X_f`` (N, 3) and ``G`` (C,), frames filtered so far,
    the take's length once it has ended (None before), and a causal filter's low-passed speed (N * 3,) (None for
    a symmetric filter, and before its first frame)."""

    xf: RingState
    g: RingState
    filtered: int
    frames: int | None
    speed: np.ndarray | None = None


def reflect(n: np.ndarray, frames: int | None) -> np.ndarray:
    """Half-sample symmetric indices (``d c b a | a b c d``); the right edge only once ``frames`` is known."""
    n = np.asarray(n)
    if frames is None:
        return np.where(n < 0, -n - 1, n)
    period = 2 * frames
    m = np.mod(n, period)
    return np.where(m >= frames, period - 1 - m, m)


class FilterStage:
    """Filtered frames and graph values, one sample at a time, in rings of fixed size.

    Parameters
    ----------
    reads_back : int
        Filtered frames held (the furthest any later read goes back from the newest).
    history : int
        Graph samples held.

    Attributes
    ----------
    xf, g : Ring
        ``X_f`` (N, 3) and ``G`` (C,) per frame.
    filtered : int
        Frames filtered so far.
    frames : int | None
        The take's length once it has ended (then its right edge reflects and tangents are one-sided there).
    """

    def __init__(self, model: Model, reads_back: int, history: int, products: int = 0):
        self.reach = model.settings.filter.reach
        self.taps = impulse_response(model.settings.filter)
        self.euro = OneEuro(model.settings.filter, model.fps) if model.settings.filter.causal else None
        self.xf = Ring(reads_back + 4, (model.points, 3))
        self.g = Ring(history, (model.components,))
        self.project = model.projection
        self.filtered = 0
        self.frames: int | None = None
        # The graphs' cubic pieces and their horizontal-tangent times (`piece_roots`), per component, the piece on
        # [i, i + 1] at i % history: a piece never changes once sample i + 2 is known (its tangents are central,
        # or first-order at frame 0), so it is built once, when a decision first reads it. Pieces below `_built`
        # are built (those still held).
        c = model.components
        self._coefs = np.empty((c, 4, history))
        self._roots = np.empty((c, 2, history))
        self._built = 0
        # A model projected point by point (not by one dense product) keeps the last `products` frames' per-point
        # terms, so a blended frame's graph values project again only the points a window wrote (`project_blend`).
        sparse = products > 0 and self.project.dense is None
        self._products = np.empty((products, model.points)) if sparse else None
        self._product_of = np.full(products, -1)  # the frame whose terms each row holds
        self._terms = np.empty(model.points)

    def state(self) -> FilterState:
        """The stage's state as a value (copies)."""
        speed = None if self.euro is None or self.euro.speed is None else self.euro.speed.copy()
        return FilterState(self.xf.state(), self.g.state(), self.filtered, self.frames, speed)

    def restore(self, state: FilterState) -> None:
        """Take over ``state`` (copied); ValueError when it was made for rings of other sizes."""
        self.xf.restore(state.xf, "the filtered ring")
        self.g.restore(state.g, "the graph ring")
        if not state.xf.count == state.g.count == state.filtered:
            raise ValueError(
                f"the rings hold {state.xf.count} filtered frames and {state.g.count} graph samples, "
                f"expected {state.filtered} of each"
            )
        if (state.speed is not None) != (self.euro is not None and state.filtered > 0):
            raise ValueError("the state was made with another filter (causal or not)")
        if state.speed is not None and state.speed.shape != (self.xf.data[0].size,):
            raise ValueError(f"the filter's speed has shape {state.speed.shape}, expected ({self.xf.data[0].size},)")
        self.filtered = state.filtered
        self.frames = state.frames
        self._built = 0  # the pieces are built again from the restored ring as decisions read them
        self._product_of[:] = -1  # and the frames' graph values are projected whole until new terms are kept
        if self.euro is not None:
            self.euro.speed = None if state.speed is None else np.array(state.speed, dtype=np.float64)

    def run(self, t: int, raw: Ring) -> np.ndarray:
        """``X_f(t)`` from the raw frames around it, and its graph values (a view into the graph ring)."""
        r = self.reach
        xf = self.xf
        slot = xf.slot(t)
        if self.euro is not None:  # causal: frame t and the state, as offline.filtering filters the take
            # Flat rows of the rings (frame t was just taken in, frame t - 1 filtered last).
            previous = xf.flat[(t - 1) % xf.capacity] if t > 0 else None
            self.euro.step(raw.flat[t % raw.capacity], previous, xf.flat[t % xf.capacity])
        else:
            if t - r >= 0 and (self.frames is None or t + r <= self.frames - 1):
                window = raw.block(t - r, t + r + 1)  # a view: no copy
            else:
                window = raw.data[reflect(np.arange(t - r, t + r + 1), self.frames) % raw.capacity]
            np.dot(self.taps, window.reshape(2 * r + 1, -1), out=slot.reshape(-1))
        g = self.g.slot(t)
        if self._products is None:
            self.project(slot, out=g)
        else:
            row = t % self._products.shape[0]
            self.project.summed(self.project.products(slot, out=self._products[row]), out=g)
            self._product_of[row] = t
        self.filtered = t + 1
        return g

    def project_blend(self, out: np.ndarray, k: int, supports: list[SupportRows]) -> np.ndarray:
        """``G`` (C,) of output frame ``out`` (N, 3), which is ``X_f(k)`` but on the points of ``supports``: the
        projection of ``out`` (a new array), from frame ``k``'s kept per-point terms where it has them, projecting
        only those points again."""
        if self._products is None or self._product_of[k % self._products.shape[0]] != k:
            return self.project(out)
        terms = self._terms
        np.copyto(terms, self._products[k % self._products.shape[0]])
        for rows in supports:
            terms[rows.points] = self.project.products_at(out, rows.flat)
        return self.project.summed(terms)

    def last_known(self) -> int:
        """The last frame for tangents: the take's once ended; else ``filtered`` (not an end: the newest frame's
        one-sided tangent is never needed, as phi(u) <= u and u + 2 <= h (SPEC 15), and peaks lie before the
        known end)."""
        return self.frames - 1 if self.frames is not None else self.filtered

    def sample(self, t: float, out: np.ndarray) -> None:
        """``X_f~(t)`` into ``out`` (N, 3) from the ring, as ``offline.blend.sampling.sample_take`` reads the take."""
        hermite_into(self.xf.block, t, 0, self.last_known(), out)

    def graphs_at(self, t: float, out: np.ndarray) -> None:
        """``G~(t)`` into ``out`` (C,)."""
        hermite_into(self.g.block, t, 0, self.last_known(), out)

    def tangent(self, t: int, last: int) -> np.ndarray:
        """``numpy.gradient`` of the graphs at sample ``t`` when samples ``0 .. last`` exist."""
        data, cap = self.g.data, self.g.capacity
        if 0 < t < last:  # central, as numpy.gradient inside: (G[t + 1] - G[t - 1]) / 2
            return (data[(t + 1) % cap] - data[(t - 1) % cap]) / 2.0
        return gradient_at(lambda f: data[f % cap], np.array([t]), 0, last)[0]

    def pieces(self, c: int, lo: float, hi: float, known_end: float) -> Pieces:
        """Component ``c``'s interpolant on ``[lo, hi]`` from the ring, as its cubic pieces."""
        last_sample = self.filtered - 1
        first = max(0, int(math.floor(lo)) - 1, self.g.oldest + 1 if self.g.oldest > 0 else 0)
        end = min(int(known_end), int(math.ceil(hi)) + 1)
        end = max(end, first + 1)
        if end + 1 <= last_sample:  # every piece on [first, end] has its final tangents: read the built ones
            return self._built_pieces(c, first, end)
        ext_lo, ext_hi = max(first - 1, 0), min(end + 1, last_sample)
        g_ext = self.g.block(ext_lo, ext_hi + 1)[:, c]
        # numpy.gradient over the known samples around the knots: central inside, first-order only at the
        # take's own ends (frame 0, and the last frame once closed); a horizon's newest sample is no knot.
        m = gradient(g_ext)
        return local_pieces(g_ext[first - ext_lo : end - ext_lo + 1], m[first - ext_lo : end - ext_lo + 1], first)

    def _built_pieces(self, c: int, first: int, end: int) -> Pieces:
        """Component ``c``'s pieces on ``[first, end]`` (sample ``end + 1`` known), built first where they are not
        (then every piece whose tangents are final, of every component: a decision often reads several)."""
        g, cap = self.g, self.g.capacity
        lo = max(self._built, g.oldest + 1 if g.oldest > 0 else 0)
        if lo < end:
            end_read, end = end, self.filtered - 2
            # numpy.gradient's tangents at knots lo .. end, from samples lo - 1 .. end + 1 (first-order at frame 0),
            # then the pieces on [lo, end] of every component at once.
            ext = g.block(max(lo - 1, 0), end + 2)
            m = np.empty((end + 1 - lo, ext.shape[1]))
            if lo == 0:
                m[0] = ext[1] - ext[0]
                np.subtract(ext[2:], ext[:-2], out=m[1:])
                m[1:] /= 2.0
                y = ext[: end + 1]
            else:
                np.subtract(ext[2:], ext[:-2], out=m)
                m /= 2.0
                y = ext[1:-1]
            coefs = hermite_coefficients(y[:-1], y[1:], m[:-1], m[1:])
            roots = piece_roots(coefs, np.arange(lo, end, dtype=np.float64)[:, None])
            a = lo % cap
            slots = slice(a, a + end - lo) if a + end - lo <= cap else np.arange(lo, end) % cap
            self._coefs[:, :, slots] = coefs.transpose(2, 0, 1)
            self._roots[:, :, slots] = roots.transpose(2, 0, 1)
            self._built = end
            end = end_read
        a, b = first % cap, first % cap + end - first
        if b <= cap:
            return Pieces(self._coefs[c, :, a:b], first, self._roots[c, :, a:b])
        slots = np.arange(first, end) % cap
        return Pieces(self._coefs[c][:, slots], first, self._roots[c][:, slots])


class RingView:
    """The graphs as the ring holds them, as a ``rise.GraphView``: samples up to the newest, speeds
    (``numpy.gradient``, first-order only at the take's own ends) up to ``known_end``."""

    def __init__(self, stage: FilterStage, known_end: float):
        self.stage = stage
        self.known_end = float(known_end)

    def samples(self, c: int, lo: int, hi: int) -> np.ndarray:
        g = self.stage.g
        a = lo % g.capacity
        if a + hi - lo < g.capacity and g.count - g.capacity <= lo <= hi < g.count:  # held and not wrapped: a view
            return g.data[a : a + hi + 1 - lo, c]
        return g.block(lo, hi + 1)[:, c]

    def value(self, c: int, f: int) -> float:
        g = self.stage.g
        if not g.count - g.capacity <= f < g.count:
            raise IndexError(f"item {f} is not held (have {g.count - g.capacity}..{g.count - 1})")
        return float(g.data[f % g.capacity, c])

    def speeds(self, c: int, lo: int, hi: int) -> np.ndarray:
        s = self.stage
        last = s.frames - 1 if s.frames is not None else s.filtered - 1
        if 0 < lo <= hi < last:  # central at every sample, as numpy.gradient inside: |G[f + 1] - G[f - 1]| / 2
            g = self.samples(c, lo - 1, hi + 1)
            out = np.subtract(g[2:], g[:-2])
            out /= 2.0
            return np.abs(out, out=out)
        data, cap = s.g.data, s.g.capacity
        return np.abs(gradient_at(lambda f: data[f % cap, c], np.arange(lo, hi + 1), 0, last))
