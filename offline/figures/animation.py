"""``before_after.gif``: the face before and after the anticipation side by side, slowed around each one.

A take of points is drawn as its face (the front view of its stabilised points, each coloured by its component);
a take of blendshape weights on a simple two-dimensional face its ARKit channels drive (brows, lids, eyes, cheeks,
nose, jaw and lips), so a take without a rig can be watched. The GIF plays the take at its own pace, a frame every
`BASE_STEP_S`, and every frame, `SLOW` times slower, from `AROUND_S` before each window to `AROUND_S` after it
(`frame_plan`); each frame says whether a wind-up is playing. Pillow (matplotlib's own dependency) draws and
writes it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from offline.figures.common import colour

BASE_STEP_S = 0.1  # the take outside the windows: a frame every 0.1 s, at its own pace
AROUND_S = 0.25  # every frame from this long before a window to this long after it ...
SLOW = 4.0  # ... shown this many times slower
MAX_FRAMES = 400  # a longer take is shown coarser outside its windows, then inside them


def frame_plan(frames: int, fps: float, windows: Sequence[tuple[float, float]]) -> tuple[list[int], list[int]]:
    """The take's frames the GIF shows and how long each is on screen (ms): every frame whose time lies within
    `AROUND_S` of a window ``(start, end)`` (frames), `SLOW` times its own length; the others every
    `BASE_STEP_S` (in whole frames), each for the time to the next one shown. At most `MAX_FRAMES`: the step
    outside grows first, then the windows' frames are thinned evenly."""
    near = np.zeros(frames, dtype=bool)
    for start, end in windows:
        lo, hi = max(0, math.floor(start - AROUND_S * fps)), min(frames - 1, math.ceil(end + AROUND_S * fps))
        near[lo : hi + 1] = True
    inside = np.flatnonzero(near)
    if inside.size > MAX_FRAMES // 2:
        inside = inside[np.unique(np.linspace(0, inside.size - 1, MAX_FRAMES // 2).round().astype(np.int64))]
    step = max(1, round(BASE_STEP_S * fps))
    while True:
        outside = [f for f in range(0, frames, step) if not near[f]]
        if len(outside) + inside.size <= MAX_FRAMES:
            break
        step *= 2
    shown = sorted(set(outside) | set(inside.tolist()))
    if not shown:
        shown = [0]
    ms = []
    for i, f in enumerate(shown):
        nxt = shown[i + 1] if i + 1 < len(shown) else f + 1
        frames_on = max(1, nxt - f)
        ms.append(round(1000.0 * frames_on / fps * (SLOW if near[f] else 1.0)))
    return shown, [max(20, m) for m in ms]  # GIF players floor shorter frames


def winding_up(f: int, windows: Sequence[tuple[float, float, float]]) -> bool:
    """Whether frame `f` lies in a wind-up ``[start, anticipation_end]`` of ``(start, anticipation_end, end)``."""
    return any(s <= f <= a for s, a, _ in windows)


W, H = 480, 250  # pixels of a frame: two panels side by side under a caption
TOP = 44  # the caption and the panels' labels above the faces


def _rgb(c) -> tuple[int, int, int]:
    from matplotlib.colors import to_rgb

    r, g, b = to_rgb(c)
    return round(255 * r), round(255 * g), round(255 * b)


class _Panels:
    """A frame: a caption, two labelled panels; `panel(i)` maps a panel's own coordinates (``lo``..``hi`` on each
    axis, y up) to pixels, the same in both, so equal drawings are equal pixels."""

    def __init__(self, lo: tuple[float, float], hi: tuple[float, float]):
        from PIL import Image, ImageDraw

        self.lo, self.hi = lo, hi
        self.image = Image.new("RGB", (W, H), (255, 255, 255))
        self.draw = ImageDraw.Draw(self.image)
        for i, label in enumerate(("before (input)", "after (anticipated)")):  # the panels' labels, drawn once
            self.draw.text((W / 4 + i * W / 2, 30), label, fill=(20, 20, 20), anchor="mm")
        self.base = self.image.copy()
        span = max(hi[0] - lo[0], hi[1] - lo[1]) or 1.0
        self.scale = min((W / 2 - 16) / (hi[0] - lo[0] or 1.0), (H - TOP - 8) / (hi[1] - lo[1] or 1.0), 1e9 / span)

    def clear(self, caption: str, hot: bool) -> None:
        self.image.paste(self.base)
        self.draw.text((W / 2, 10), caption, fill=(230, 120, 20) if hot else (50, 50, 50), anchor="mm")

    def xy(self, i: int, x, y):
        """Pixels of panel ``i``'s points ``(x, y)`` (arrays or numbers)."""
        cx = i * W / 2 + W / 4 + (np.asarray(x) - 0.5 * (self.lo[0] + self.hi[0])) * self.scale
        cy = TOP + (H - TOP) / 2 - (np.asarray(y) - 0.5 * (self.lo[1] + self.hi[1])) * self.scale
        return cx, cy

    def pixels(self) -> np.ndarray:
        return np.asarray(self.image).copy()


def _face_view(x0: np.ndarray) -> tuple[int, int]:
    """The two axes of a point take's front view: those of the neutral pose's largest extents, in axis order."""
    extent = np.ptp(x0, axis=0)
    a, b = sorted(np.argsort(extent)[-2:].tolist())
    return int(a), int(b)


def write_points_gif(
    path: str | Path,
    before: np.ndarray,
    after: np.ndarray,
    label: np.ndarray,
    fps: float,
    windows: Sequence[tuple[float, float, float]],
) -> Path:
    """The GIF of a take of points: ``before`` and ``after`` (T, N, 3), stabilised, their front view; ``label``
    (N,) each point's component (-1: none, grey); ``windows`` each plan's ``(start, anticipation_end, end)``."""
    path = Path(path)
    shown, ms = frame_plan(before.shape[0], fps, [(s, e) for s, _, e in windows])
    u, v = _face_view(np.nanmedian(before, axis=0))
    both = np.concatenate([before[shown][:, :, [u, v]], after[shown][:, :, [u, v]]])
    lo, hi = np.nanmin(both, axis=(0, 1)), np.nanmax(both, axis=(0, 1))
    panels = _Panels((float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1])))
    colours = np.array([_rgb(colour(int(c))) if c >= 0 else (180, 180, 180) for c in label], dtype=np.uint8)
    images = []
    for f in shown:
        panels.clear(_caption(f, fps, windows), winding_up(f, windows))
        frame = panels.pixels()
        for i, x in enumerate((before[f], after[f])):
            px, py = panels.xy(i, x[:, u], x[:, v])
            ok = np.isfinite(px) & np.isfinite(py)
            cx, cy = np.round(px[ok]).astype(np.int64), np.round(py[ok]).astype(np.int64)
            for dx, dy in DOT:  # a dot a point, stamped at once for all of them
                x_, y_ = cx + dx, cy + dy
                inside = (x_ >= 0) & (x_ < W) & (y_ >= 0) & (y_ < H)
                frame[y_[inside], x_[inside]] = colours[ok][inside]
        images.append(frame)
    return _save(path, images, ms)


DOT = [(dx, dy) for dx in range(-2, 3) for dy in range(-2, 3) if dx * dx + dy * dy <= 5]  # a disc of 21 pixels


def _caption(f: int, fps: float, windows: Sequence[tuple[float, float, float]]) -> str:
    if winding_up(f, windows):
        state = "winding up (slowed)"
    elif any(s - AROUND_S * fps <= f <= e + AROUND_S * fps for s, _, e in windows):
        state = "anticipation (slowed)"
    else:
        state = ""
    return f"frame {f}  {f / fps:5.2f} s  {state}"


def write_weights_gif(
    path: str | Path,
    before: np.ndarray,
    after: np.ndarray,
    names: Sequence[str],
    fps: float,
    windows: Sequence[tuple[float, float, float]],
) -> Path:
    """The GIF of a take of blendshape weights: ``before`` and ``after`` (T, C) on the two-dimensional face
    `draw_face` (``names`` the channels, ARKit's); ``windows`` as `write_points_gif`'s."""
    path = Path(path)
    shown, ms = frame_plan(before.shape[0], fps, [(s, e) for s, _, e in windows])
    panels = _Panels((-1.15, -1.5), (1.15, 1.35))
    sides = [np.nan_to_num(np.asarray(x, dtype=np.float64)[shown]) for x in (before, after)]
    images = []
    for j, f in enumerate(shown):
        panels.clear(_caption(f, fps, windows), winding_up(f, windows))
        for i, w in enumerate(sides):
            draw_face(panels, i, dict(zip(names, w[j].tolist(), strict=True)))
        images.append(panels.pixels())
    return _save(path, images, ms)


def draw_face(panels: _Panels, i: int, w: dict[str, float]) -> None:
    """A two-dimensional face in panel ``i``, posed from ARKit weights (missing channels 0): the subject's Left is
    the viewer's right, as a camera sees it."""
    d = panels.draw

    def g(name: str) -> float:
        return min(max(w.get(name, 0.0), 0.0), 1.5)  # a missing channel is at rest

    def box(x: float, y: float, rx: float, ry: float) -> tuple[float, float, float, float]:
        (cx, cy), r = panels.xy(i, x, y), panels.scale
        return (float(cx) - rx * r, float(cy) - ry * r, float(cx) + rx * r, float(cy) + ry * r)

    def points(xs, ys) -> list[tuple[float, float]]:
        px, py = panels.xy(i, np.asarray(xs, dtype=float), np.asarray(ys, dtype=float))
        return list(zip(px.tolist(), py.tolist(), strict=True))

    d.ellipse(box(0.0, -0.05, 1.05, 1.37), fill=(243, 217, 196), outline=(80, 80, 80), width=2)
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        x = 0.42 * sign
        cheek = 0.14 + 0.08 * g("cheekPuff") + 0.03 * g(f"cheekSquint{side}")
        d.ellipse(box(1.3 * x, -0.3, cheek, cheek), fill=(236, 176, 160))
        blink, wide, squint = g(f"eyeBlink{side}"), g(f"eyeWide{side}"), g(f"eyeSquint{side}")
        height = 0.1 * max(0.03, 1.0 - blink) * (1.0 + 0.7 * wide) * (1.0 - 0.4 * squint)
        d.ellipse(box(x, 0.25, 0.19, height), fill=(255, 255, 255), outline=(50, 50, 50), width=1)
        look_x = sign * (g(f"eyeLookOut{side}") - g(f"eyeLookIn{side}")) * 0.09
        look_y = (g(f"eyeLookUp{side}") - g(f"eyeLookDown{side}")) * 0.05
        pupil = 0.06 * min(1.0, height / 0.1 + 0.1)
        d.ellipse(box(x + look_x, 0.25 + look_y, pupil, min(pupil, height)), fill=(40, 40, 40))
        down = g(f"browDown{side}")
        inner = 0.55 + 0.3 * g("browInnerUp") - 0.2 * down
        outer = 0.55 + 0.25 * g(f"browOuterUp{side}") - 0.1 * down
        d.line(points([x - 0.18 * sign, x + 0.18 * sign], [inner, outer]), fill=(60, 60, 60), width=4)
    sneer = 0.5 * (g("noseSneerLeft") + g("noseSneerRight"))
    d.line(points([-0.1, 0.0, 0.1], [-0.2 + 0.06 * sneer, -0.25, -0.2 + 0.06 * sneer]), fill=(90, 90, 90), width=2)
    opening = max(0.0, g("jawOpen") - 0.8 * g("mouthClose")) + 0.15 * (
        g("mouthLowerDownLeft") + g("mouthLowerDownRight")
    )
    smile = 0.5 * (g("mouthSmileLeft") + g("mouthSmileRight"))
    frown = 0.5 * (g("mouthFrownLeft") + g("mouthFrownRight"))
    stretch = 0.5 * (g("mouthStretchLeft") + g("mouthStretchRight"))
    width = 0.34 * (1.0 + 0.35 * stretch + 0.25 * smile - 0.45 * g("mouthPucker") - 0.25 * g("mouthFunnel"))
    corner = -0.72 + 0.14 * smile - 0.12 * frown
    upper = -0.66 + 0.04 * (g("mouthUpperUpLeft") + g("mouthUpperUpRight")) - 0.02 * g("mouthRollUpper")
    lower = -0.74 - 0.45 * opening - 0.06 * g("mouthFunnel") + 0.02 * g("mouthRollLower")
    shift = 0.08 * (g("mouthLeft") - g("mouthRight") + 0.5 * (g("jawLeft") - g("jawRight")))
    xs = np.array([-1.0, -0.5, 0.0, 0.5, 1.0, 0.5, 0.0, -0.5]) * width + shift
    ys = [corner, upper + 0.01, upper, upper + 0.01, corner, lower + 0.02, lower, lower + 0.02]
    d.polygon(points(xs, ys), fill=(139, 47, 58), outline=(90, 26, 34))


def _save(path: Path, images: list[np.ndarray], ms: list[int]) -> Path:
    """The frames as an animated GIF (one palette for all, so frames that are the same stay the same), written
    through a temporary name and renamed."""
    from PIL import Image

    from offline.formats.common import atomic_output

    pictures = [Image.fromarray(a) for a in images]
    # One palette from a few frames stacked (the caption's orange, both faces' colours).
    some = [pictures[i] for i in np.unique(np.linspace(0, len(pictures) - 1, 8).round().astype(int))]
    sheet = Image.new("RGB", (some[0].width, some[0].height * len(some)))
    for i, p in enumerate(some):
        sheet.paste(p, (0, i * p.height))
    palette = sheet.quantize(colors=128)
    frames = [p.quantize(palette=palette, dither=Image.Dither.NONE) for p in pictures]
    with atomic_output(path) as tmp:
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:], duration=ms, loop=0, optimize=False)
    return path


def write_before_after_gif(
    path: str | Path,
    model,
    before: np.ndarray,
    after: np.ndarray,
    windows: Sequence[tuple[float, float, float]],
) -> Path:
    """``before_after.gif`` of a run: ``before`` the filtered input and ``after`` the output, both stabilised
    (T, N, 3); a blendshape model's (``model.upper`` set) on `draw_face`, else its points' front view. ``windows``:
    each plan's ``(start, anticipation_end, end)`` in frames."""
    if model.upper is not None:
        names = model.names or [f"c{n}" for n in range(before.shape[1])]
        return write_weights_gif(path, before[:, :, 0], after[:, :, 0], names, model.fps, windows)
    return write_points_gif(path, before, after, model.label, model.fps, windows)


def plan_windows(plans) -> list[tuple[float, float, float]]:
    """``(start, anticipation_end, end)`` of each plan's window (the paper's or the refined method's)."""
    return [(float(p.window.start), float(p.window.anticipation_end), float(p.window.end)) for p in plans]
