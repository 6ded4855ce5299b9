"""before_after.gif (offline/figures/animation.py): decoded here, its frames are the ones its rule names, each on
screen as long as it says, and the two faces differ exactly where the anticipation moved the take."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image, ImageSequence

import offline
from offline.figures import animation
from offline.figures.animation import plan_windows, write_before_after_gif
from offline.filtering import FilterSpec
from tests.test_regions import brows_and_jaw, weight_take


def expected_frames(frames: int, fps: float, windows) -> list[int]:
    """The rule as the module says it, written again: every frame within 0.25 s of a window (thinned evenly to
    half of MAX_FRAMES when there are more), else one every 0.1 s, that step doubled until MAX_FRAMES hold all."""
    near = set()
    for start, _, end in windows:
        near.update(range(max(0, math.floor(start - 0.25 * fps)), min(frames - 1, math.ceil(end + 0.25 * fps)) + 1))
    inside = sorted(near)
    half = animation.MAX_FRAMES // 2
    if len(inside) > half:
        inside = [inside[i] for i in sorted({round(k * (len(inside) - 1) / (half - 1)) for k in range(half)})]
    step = max(1, round(0.1 * fps))
    while len([f for f in range(0, frames, step) if f not in near]) + len(inside) > animation.MAX_FRAMES:
        step *= 2
    return sorted(set(inside) | {f for f in range(0, frames, step) if f not in near})


def decoded(path) -> tuple[list[np.ndarray], list[int]]:
    with Image.open(path) as im:
        frames = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)]
        durations = []
        for k in range(im.n_frames):
            im.seek(k)
            durations.append(im.info["duration"])
    return frames, durations


def halves(pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two faces of a frame, below the caption and the labels."""
    h, w = pixels.shape[:2]
    body = pixels[int(0.25 * h) :]
    return body[:, : w // 2], body[:, w - w // 2 :]


@pytest.mark.parametrize("kind", ["weights", "points"])
def test_the_gif_shows_the_frames_its_rule_names_and_the_faces_differ_in_the_wind_ups(kind, tmp_path):
    if kind == "weights":
        w, names = brows_and_jaw()
        take = weight_take(w, names)
        res = offline.anticipate(take)
        before, after = res.analysis.filtered(), res.positions
    else:
        from tests.test_stabilize import face_take

        x, names = face_take()
        res = offline.anticipate(offline.Take(x, 30.0, names), filter=FilterSpec(kind="none"))
        before, after = res.analysis.filtered(), res.positions
    windows = plan_windows(res.plans)
    assert windows, "the take must plan an anticipation"
    path = write_before_after_gif(tmp_path / "before_after.gif", res.model, before, after, windows)
    frames, durations = decoded(path)
    shown = expected_frames(before.shape[0], res.model.fps, windows)
    assert len(frames) == len(shown)
    fps = res.model.fps
    moved: list[bool] = []  # for each frame the output moved visibly: whether the faces differ
    motion = float(np.ptp(np.nan_to_num(before), axis=0).max())  # the take's largest motion of a coordinate
    for k, f in enumerate(shown):
        slow = any(math.floor(s - 0.25 * fps) <= f <= math.ceil(e + 0.25 * fps) for s, _, e in windows)
        nxt = shown[k + 1] if k + 1 < len(shown) else f + 1
        want = 1000.0 * (nxt - f) / fps * (animation.SLOW if slow else 1.0)
        assert abs(durations[k] - max(20, want)) <= 10, (f, durations[k], want)  # GIF keeps 10 ms steps
        left, right = halves(frames[k])
        # Moved by a twentieth of the take's motion: a pixel or more of the drawing (which has no sub-pixel
        # shading, so the least of these may round to the same pixels).
        if np.abs(after[f] - before[f]).max() > 0.05 * motion:
            moved.append(bool((left != right).any()))
        elif not any(s - 1 <= f <= e + 1 for s, _, e in windows):
            assert (left == right).all(), f"frame {f}: nothing moved, the faces differ"
    assert moved and sum(moved) >= 0.8 * len(moved), f"{sum(moved)} of {len(moved)} moved frames differ"
    winding = [k for k, f in enumerate(shown) if any(s <= f <= a for s, a, _ in windows)]
    assert winding and any((halves(frames[k])[0] != halves(frames[k])[1]).any() for k in winding)
