"""``before_after.gif``: the face before and after the anticipation side by side, slowed around each one.

A take of points is drawn as its face (the front view of its stabilised points, each coloured by its component);
a take of blendshape weights on a simple two-dimensional face its ARKit channels drive (brows, lids, eyes, cheeks,
nose, jaw and lips), so a take without a rig can be watched. The GIF plays the take at its own pace, a frame every
`BASE_STEP_S`, and every frame, `SLOW` times slower, from `AROUND_S` before each window to `AROUND_S` after it
(`frame_plan`); each frame says whether a wind-up is playing. Pillow (matplotlib's own dependency) writes it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Ellipse, Polygon

from offline.figures.common import colour

BASE_STEP_S = 0.1  # the take outside the windows: a frame every 0.1 s, at its own pace
AROUND_S = 0.25  # every frame from this long before a window to this long after it ...
SLOW = 4.0  # ... shown this many times slower
MAX_FRAMES = 400  # a longer take is shown coarser outside its windows, then inside them
SIZE = (6.4, 3.4)  # inches, at `DPI`
DPI = 60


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


class _Panels:
    """The figure: two faces side by side and a caption; `draw(f)` updates both and returns the frame's pixels."""

    def __init__(self, title: str):
        self.fig = Figure(figsize=SIZE, dpi=DPI)
        self.canvas = FigureCanvasAgg(self.fig)
        self.axes = [self.fig.add_axes((0.01 + 0.5 * i, 0.02, 0.48, 0.84)) for i in range(2)]
        for ax, label in zip(self.axes, ("before (input)", "after (anticipated)"), strict=True):
            ax.set_axis_off()
            ax.set_title(label, fontsize=11)
        self.caption = self.fig.text(0.5, 0.955, title, ha="center", va="center", fontsize=10)

    def pixels(self) -> np.ndarray:
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[:, :, :3].copy()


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
    pad = 0.05 * float((hi - lo).max())
    panels = _Panels("")
    colours = [colour(int(c)) if c >= 0 else "0.7" for c in label]
    dots = []
    for ax in panels.axes:
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal")
        dots.append(ax.scatter(before[0, :, u], before[0, :, v], s=14, c=colours, linewidths=0))
    images = []
    for f in shown:
        dots[0].set_offsets(np.nan_to_num(before[f][:, [u, v]], nan=-1e9))
        dots[1].set_offsets(np.nan_to_num(after[f][:, [u, v]], nan=-1e9))
        panels.caption.set_text(_caption(f, fps, windows))
        panels.caption.set_color("tab:orange" if winding_up(f, windows) else "0.2")
        images.append(panels.pixels())
    return _save(path, images, ms)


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
    `Face` (``names`` the channels, ARKit's); ``windows`` as `write_points_gif`'s."""
    path = Path(path)
    shown, ms = frame_plan(before.shape[0], fps, [(s, e) for s, _, e in windows])
    panels = _Panels("")
    faces = [Face(ax) for ax in panels.axes]
    index = {n: i for i, n in enumerate(names)}
    images = []
    for f in shown:
        for face, w in zip(faces, (before[f], after[f]), strict=True):
            face.pose({n: float(np.nan_to_num(w[i])) for n, i in index.items()})
        panels.caption.set_text(_caption(f, fps, windows))
        panels.caption.set_color("tab:orange" if winding_up(f, windows) else "0.2")
        images.append(panels.pixels())
    return _save(path, images, ms)


class Face:
    """A two-dimensional face on an axis, posed from ARKit weights (missing channels 0): the subject's Left is
    the viewer's right, as a camera sees it."""

    def __init__(self, ax):
        self.ax = ax
        ax.set_xlim(-1.3, 1.3)
        ax.set_ylim(-1.6, 1.4)
        ax.set_aspect("equal")
        ax.add_patch(Ellipse((0, -0.05), 2.1, 2.75, fc="#f3d9c4", ec="0.3", lw=1.5))
        self.eyes = {}
        self.pupils = {}
        self.brows = {}
        self.cheeks = {}
        for side, x in (("Left", 0.42), ("Right", -0.42)):
            self.cheeks[side] = ax.add_patch(Circle((1.3 * x, -0.3), 0.14, fc="#e8a090", ec="none", alpha=0.35))
            self.eyes[side] = ax.add_patch(Ellipse((x, 0.25), 0.38, 0.2, fc="white", ec="0.2", lw=1.2))
            self.pupils[side] = ax.add_patch(Circle((x, 0.25), 0.06, fc="0.15", ec="none"))
            (self.brows[side],) = ax.plot([x - 0.18, x + 0.18], [0.55, 0.55], color="0.25", lw=3.0)
        (self.nose,) = ax.plot([-0.1, 0.0, 0.1], [-0.2, -0.25, -0.2], color="0.35", lw=1.5)
        self.mouth = ax.add_patch(Polygon(np.zeros((8, 2)), closed=True, fc="#8b2f3a", ec="#5a1a22", lw=1.5))

    def pose(self, w: dict[str, float]) -> None:
        g = lambda name: min(max(w.get(name, 0.0), 0.0), 1.5)  # noqa: E731  # a missing channel is at rest
        for side, sign in (("Left", 1.0), ("Right", -1.0)):
            x = 0.42 * sign
            blink, wide, squint = g(f"eyeBlink{side}"), g(f"eyeWide{side}"), g(f"eyeSquint{side}")
            height = 0.2 * max(0.03, 1.0 - blink) * (1.0 + 0.7 * wide) * (1.0 - 0.4 * squint)
            self.eyes[side].set_height(height)
            look_x = sign * (g(f"eyeLookOut{side}") - g(f"eyeLookIn{side}")) * 0.09
            look_y = (g(f"eyeLookUp{side}") - g(f"eyeLookDown{side}")) * 0.05
            self.pupils[side].center = (x + look_x, 0.25 + look_y)
            self.pupils[side].set_radius(0.06 * min(1.0, height / 0.2 + 0.1))
            down = g(f"browDown{side}")
            inner = 0.55 + 0.18 * g("browInnerUp") - 0.12 * down
            outer = 0.55 + 0.16 * g(f"browOuterUp{side}") - 0.06 * down
            self.brows[side].set_data([x - 0.18 * sign, x + 0.18 * sign], [inner, outer])
            self.cheeks[side].set_radius(0.14 + 0.08 * g("cheekPuff") + 0.03 * g(f"cheekSquint{side}"))
            self.cheeks[side].set_alpha(0.25 + 0.4 * g(f"cheekSquint{side}"))
        sneer = 0.5 * (g("noseSneerLeft") + g("noseSneerRight"))
        self.nose.set_data([-0.1, 0.0, 0.1], [-0.2 + 0.06 * sneer, -0.25, -0.2 + 0.06 * sneer])
        opening = (
            max(0.0, g("jawOpen") - 0.8 * g("mouthClose"))
            + 0.5 * (g("mouthLowerDownLeft") + g("mouthLowerDownRight")) * 0.3
        )
        smile = 0.5 * (g("mouthSmileLeft") + g("mouthSmileRight"))
        frown = 0.5 * (g("mouthFrownLeft") + g("mouthFrownRight"))
        stretch = 0.5 * (g("mouthStretchLeft") + g("mouthStretchRight"))
        width = 0.34 * (1.0 + 0.35 * stretch + 0.25 * smile - 0.45 * g("mouthPucker") - 0.25 * g("mouthFunnel"))
        corner = -0.72 + 0.14 * smile - 0.12 * frown
        upper = -0.66 + 0.08 * 0.5 * (g("mouthUpperUpLeft") + g("mouthUpperUpRight")) - 0.02 * g("mouthRollUpper")
        lower = -0.74 - 0.45 * opening - 0.06 * g("mouthFunnel") + 0.02 * g("mouthRollLower")
        shift = 0.08 * (g("mouthLeft") - g("mouthRight") + 0.5 * (g("jawLeft") - g("jawRight")))
        xs = np.array([-1.0, -0.5, 0.0, 0.5, 1.0, 0.5, 0.0, -0.5]) * width + shift
        ys = [corner, upper + 0.01, upper, upper + 0.01, corner, lower + 0.02, lower, lower + 0.02]
        self.mouth.set_xy(np.column_stack([xs, ys]))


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
    (T, N, 3); a blendshape model's (``model.upper`` set) on `Face`, else its points' front view. ``windows``:
    each plan's ``(start, anticipation_end, end)`` in frames."""
    if model.upper is not None:
        names = model.names or [f"c{n}" for n in range(before.shape[1])]
        return write_weights_gif(path, before[:, :, 0], after[:, :, 0], names, model.fps, windows)
    return write_points_gif(path, before, after, model.label, model.fps, windows)


def plan_windows(plans) -> list[tuple[float, float, float]]:
    """``(start, anticipation_end, end)`` of each plan's window (the paper's or the refined method's)."""
    return [(float(p.window.start), float(p.window.anticipation_end), float(p.window.end)) for p in plans]
