"""``anticipate(consume=True)``: every plan blended into ``X_f`` itself (SPEC step 12; R5, R7, R10 for the refined
method), one copy of the take instead of three, with the output of blending into a copy, bit for bit.

Each window's frames are blended by the kernels offline's copy and the stream use (``paper.blend_frame``,
``release.release_frame``), reading a copy of the frames the window reads (``window_copies``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING, Protocol

import numpy as np

from offline.blend.paper import WindowPlan, blend_frames
from offline.blend.release import ReleasePlan, release_frame, support_rows
from offline.blend.sampling import Sampler, hermite_into
from offline.regions import is_weight_units
from offline.take import Take

if TYPE_CHECKING:
    from offline.regions import WeightBounds

CONSUME_BELOW = 1e100  # anticipate(consume=True) works in the take's memory only when every sample is smaller
WINDOW_MARGIN = 2  # frames a window's blend reads beyond its own on each side (a cubic Hermite's i-1 .. i+2)


def consumable(take: Take) -> bool:
    """Whether ``anticipate(consume=True)`` may work in the take's own memory: a take of points (learning reads
    a take of weights again once it is filtered) whose samples are all below `CONSUME_BELOW` in magnitude (a
    take too large to analyse fails with a message naming its own samples, which must still be there)."""
    if is_weight_units(take.units):
        return False
    x = take.positions
    step = max(1, (1 << 22) // max(1, x[0].size))
    return not any((np.abs(x[lo : lo + step]) >= CONSUME_BELOW).any() for lo in range(0, x.shape[0], step))


def blend_paper_in_place(x_f: np.ndarray, plans: Sequence[WindowPlan], bounds: WeightBounds | None) -> None:
    """Blend every paper plan into ``x_f`` (T, N, 3) itself: what ``paper.blend_paper`` writes into a copy."""
    for p, (lo, local, sample, frames) in zip(plans, window_copies(x_f, [p.window for p in plans]), strict=True):
        if frames.size:
            x_f[frames] = blend_frames(sample, p.window, p.displacement, frames, local, lo, bounds)


def blend_refined_in_place(x_f: np.ndarray, plans: Sequence[ReleasePlan], bounds: WeightBounds | None) -> None:
    """Blend every refined plan into ``x_f`` (T, N, 3) itself: what ``release.blend_refined`` writes into a
    copy."""
    if x_f.shape[0] < 2:
        return
    scratch = np.empty(x_f.shape[1:])
    for p, (lo, local, sample, frames) in zip(plans, window_copies(x_f, [p.window for p in plans]), strict=True):
        rows = support_rows(p.support, p.weight, p.displacement)
        for u in frames.tolist():
            release_frame(
                sample, local[u - lo], p.window, p.displacement, p.support, p.weight, u, x_f[u], scratch, bounds, rows
            )


class Span(Protocol):
    """A window as the copies see it: ``[start, end)`` and its integer frames (``Window``, ``Release``)."""

    @property
    def start(self) -> float: ...

    @property
    def end(self) -> float: ...

    def frames(self, total: int) -> np.ndarray: ...


def window_copies(x_f: np.ndarray, windows: Sequence[Span]) -> Iterator[tuple[int, np.ndarray, Sampler, np.ndarray]]:
    """For each window in turn, ``(lo, local, sample, frames)``: the copy ``local`` of ``X_f``'s frames ``lo ..``
    the window reads, ``sample(t, out)`` reading ``X_f~`` from it, and the window's frames, which the caller
    then writes into ``x_f``.

    A window reads ``X_f`` at its own frames and up to `WINDOW_MARGIN` frames either side: each reads a copy
    of those frames made before it writes, with the frames earlier windows wrote taken from their copies
    (kept while a later window may read them), so every window reads exactly what it reads in ``X_f``.
    Windows are taken in the plans' order, as `anticipate` blends them without ``consume``.
    """
    total = x_f.shape[0]
    reads = [
        (max(0, math.floor(w.start) - WINDOW_MARGIN), min(total - 1, math.ceil(w.end) + WINDOW_MARGIN)) for w in windows
    ]
    needed = [min((lo for lo, _ in reads[i:]), default=total) for i in range(len(reads))]  # lowest read from i
    before: dict[int, np.ndarray] = {}  # frame -> X_f there, for the frames already written
    for w, (lo, hi), keep_from in zip(windows, reads, needed, strict=True):
        for u in [u for u in before if u < keep_from]:
            del before[u]
        local = x_f[lo : hi + 1].copy()
        for u, frame in before.items():
            if lo <= u <= hi:
                local[u - lo] = frame
        frames = w.frames(total)
        yield lo, local, _window_sampler(local, lo, total - 1), frames
        before.update((u, local[u - lo]) for u in frames.tolist())


def _window_sampler(local: np.ndarray, first: int, last: int) -> Sampler:
    """``sampling.take_sampler`` of a take of ``last + 1`` frames, reading only frames ``first ..`` held in
    ``local``; a read outside them raises."""
    end = first + local.shape[0]

    def frames(lo: int, hi: int) -> np.ndarray:
        if lo < first or hi > end:
            raise IndexError(f"a window read frames {lo}..{hi - 1}, outside its copy of {first}..{end - 1}")
        return local[lo - first : hi - first]

    def sample(t: float, out: np.ndarray) -> None:
        hermite_into(frames, t, 0, last, out)

    return sample
