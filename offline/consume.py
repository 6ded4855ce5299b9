"""``anticipate(consume=True)``: every plan blended into ``X_f`` itself (SPEC step 12; R5, R7, R10 for the refined
method), one copy of the take instead of three, with the output of blending into a copy, bit for bit."""

from __future__ import annotations

import math

import numpy as np

from offline.blend import blend_frames, hermite_into
from offline.regions import WeightBounds, is_weight_units
from offline.release import release_frame
from offline.take import Take

CONSUME_BELOW = 1e100  # anticipate(consume=True) works in the take's memory only when every sample is smaller


def consumable(take: Take) -> bool:
    """Whether ``anticipate(consume=True)`` may work in the take's own memory: a take of points (learning reads
    a take of weights again once it is filtered) whose samples are all below `CONSUME_BELOW` in magnitude (a
    take too large to analyse fails with a message naming its own samples, which must still be there)."""
    if is_weight_units(take.units):
        return False
    x = take.positions
    step = max(1, (1 << 22) // max(1, x[0].size))
    return not any((np.abs(x[lo : lo + step]) >= CONSUME_BELOW).any() for lo in range(0, x.shape[0], step))


WINDOW_MARGIN = 2  # frames a window's blend reads beyond its own on each side (a cubic Hermite's i-1 .. i+2)


def blend_in_place(x_f: np.ndarray, plans: list, method: str, bounds: WeightBounds | None) -> None:
    """Blend every plan into ``x_f`` itself: what `blend_refined` (or the paper's windows) write into a copy.

    A window reads ``X_f`` at its own frames and up to `WINDOW_MARGIN` frames either side: each reads a copy
    of those frames made before it writes, with the frames earlier windows wrote taken from their copies
    (kept while a later window may read them), so every window reads exactly what it reads in ``X_f``.
    Windows are blended in the plans' order, as `anticipate` does without ``consume``.
    """
    total = x_f.shape[0]
    if method == "refined" and total < 2:
        return
    reads = [
        (max(0, math.floor(p.window.start) - WINDOW_MARGIN), min(total - 1, math.ceil(p.window.end) + WINDOW_MARGIN))
        for p in plans
    ]
    needed = [min((lo for lo, _ in reads[i:]), default=total) for i in range(len(reads))]  # lowest read from i
    before: dict[int, np.ndarray] = {}  # frame -> X_f there, for the frames already written
    scratch = np.empty(x_f.shape[1:])
    for p, (lo, hi), keep_from in zip(plans, reads, needed, strict=True):
        for u in [u for u in before if u < keep_from]:
            del before[u]
        local = x_f[lo : hi + 1].copy()
        for u, frame in before.items():
            if lo <= u <= hi:
                local[u - lo] = frame
        sample = _window_sampler(local, lo, total - 1)
        frames = p.window.frames(total)
        if method == "refined":
            for u in frames.tolist():
                release_frame(
                    sample, local[u - lo], p.window, p.displacement, p.support, p.weight, u, x_f[u], scratch, bounds
                )
        elif frames.size:
            frames_y = blend_frames(sample, p.window, p.displacement, frames)
            if bounds is not None:
                for u, row in zip(frames.tolist(), frames_y, strict=True):
                    bounds.finish_whole(row, local[u - lo])
            x_f[frames] = frames_y
        before.update((u, local[u - lo]) for u in frames.tolist())


def _window_sampler(local: np.ndarray, first: int, last: int):
    """`offline.blend.take_sampler` of a take of ``last + 1`` frames, reading only frames ``first ..`` held in
    ``local``; a read outside them raises."""
    end = first + local.shape[0]

    def frames(lo: int, hi: int) -> np.ndarray:
        if lo < first or hi > end:
            raise IndexError(f"a window read frames {lo}..{hi - 1}, outside its copy of {first}..{end - 1}")
        return local[lo - first : hi - first]

    def sample(t: float, out: np.ndarray) -> None:
        hermite_into(frames, t, 0, last, out)

    return sample
