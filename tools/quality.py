"""Benchmark: does the anticipation read as anticipation? Both methods, side by side, measured from arrays.

Each take runs through ``offline.anticipate(take, stabilize=refs, method=...)`` twice, ``"paper"`` (SPEC 9-12
as written) and ``"refined"`` (SPEC R1-R11). Every figure is computed here from the arrays, in the stabilised
space, on the analysed points only; from the report only where each target is (onset ``o``, anticipation end
``a``, key-pose time ``p``, the trigger's start and its peak ``t^``), which component ``c`` triggered it, which
components take part (``participants``), its ``source`` and the triggers ``skipped`` are taken. ``X_f`` is
the filtered stabilised input, ``Y`` the output stabilised again, ``G`` the input's component graphs and ``H``
the output's (``offline.graph.projection.animation_graphs`` of ``Y``). Per target, with
``fo = ceil(o)``, ``sigma = sign(G_c~(t^) - G_c[fo])`` and the rise ``R = |G_c~(t^) - G_c[fo]|``
(``G_c~`` the cubic Hermite interpolant with ``numpy.gradient`` tangents, SPEC 6):

- opposite: ``min_u sigma (H_c[u] - G_c[fo]) < -0.02 R`` over the integer ``u`` in ``[fo, ceil(a)]``: the
  output moves against the expression before it rises (share of the targets);
- reach: ``-min_u sigma (H_c[u] - G_c[fo]) / R``, the wind-up's depth as a share of the rise (median);
- peak kept: the first integer ``u >= fo`` with ``sigma (G_c[u] - G_c[fo]) >= 0.95 R`` (the input's arrival)
  and the same with ``H`` (the output's, against the same level) exist and differ by at most 2 frames;
- half-rise delay: the first integer ``u >= fo`` with ``sigma (G_c[u] - G_c[fo]) >= R / 2`` (the input's
  arrival) and the same with ``H`` (the output's, against the same level); the output's minus the input's, in
  seconds: the median and the largest over the targets where both arrive (``half_rise_delay_median_s``,
  ``half_rise_delay_max_s``), and how many are late (``half_rise_late``: over ``max(2 frames, 0.2 s)``, or the
  output never arrives);
- acceleration: ``max ||Y[t+1] - 2 Y[t] + Y[t-1]||`` over frames and points, over the same of ``X_f``;
- steps: ``max ||Y[t+1] - Y[t]||`` over the same of ``X_f``;
- re-timed: the share of frames where some point's output differs from ``X_f`` by more than 1e-9 of the
  motion range (the largest peak-to-peak over frames of any coordinate of ``X_f``);
- targets: how many;
- main action: among the expressions with ``|G(t^)| >= trigger_ratio * A_c`` (``s`` the start, ``sigma`` the
  sign) that are not blinks, the one with the largest ``rise * |points(c)|``, the rise measured from the lowest
  ``sigma G_c`` in the half second before ``s`` (from after an opposite expression beyond the neutral band). A
  blink closes and opens again within 0.3 s: ``sigma G_c[u] <= sigma G_c(t^) - rise / 2`` at some integer ``u``
  in ``[ceil(t^), floor(s + 0.3 fps)]``; any component blinks on a point take, only the eyes' regions
  (``left_eye``, ``right_eye``) on a blendshape take (``blinks_excluded``: how many were passed over).
  Anticipated by its own target (``via`` "own target"), a target of its component starting at ``s`` (within
  1e-6 frames), with that target's reach; or through a participant (``via`` "participant of cN's target"), a
  target of another component ``N`` whose window ``[o, p]`` holds ``s``, whose participants include ``c``, and
  whose output moves ``c`` against the action before it starts: ``-min_u sigma (H_c[u] - G_c[fo]) / rise``
  over the integer ``u`` in ``[fo, ceil(s)]`` (``fo = ceil(o)`` of that target) is at least 0.2, its reach. An
  own target reaching 0.2 comes first, then the participant reaching furthest, then an own target reaching
  less. Printed with that target's ``source`` (``pool``, ``mirror``, or what the report says; none for the
  paper's);
- fast actions: the expressions with ``|G(t^)| >= trigger_ratio * A_c`` whose rise lasts under 0.25 s, from
  its start (the last frame, among the main action's half second before ``s``, where ``sigma G_c`` is within a
  tenth of the rise of its lowest there) to ``t^``; how many (``fast_actions``) and the share anticipated
  (``fast_anticipated``: a target of its component starts at ``s``, within 1e-6 frames; blinks count, and
  ``fast_blinks`` says how many are), each in ``per_fast_action``;
- no_room: the report's triggers skipped ``no_room`` over every trigger considered (targets and skipped).

The project's goals (refined method, every real take): opposite 100%, median reach 0.2-0.45, peak kept 100%,
the half rise late on no target and its median delay at most 0.1 s, acceleration <= 3x, steps <= 2.5x,
re-timed <= 40%, at least 3 targets on a take of 8 s or more (``T / fps``; on a shorter take the goal is n/a,
listed in ``not_applicable``, and passes), the main action anticipated (own target or participant) with reach
>= 0.2. A goal with nothing to measure (no targets) fails. Fast actions and no_room are figures, no goals. The
paper method's verdicts are printed beside, for comparison, and never gate.

Blendshape takes (a Live Link Face CSV, a weights ``.npz``: SPEC B1-B2) are measured in weight space, with no
stabilisation. ``X_f`` and ``Y`` are the weights ``W`` (T, C), filtered input and output; the graphs are
``G[t, c] = sum_{n in c} u_n (W[t, n] - W0_n)``, ``u_n = axis[n, 0] / |c|`` (the model's per-region axis and
labels, computed here with numpy). Opposite, reach and peak kept are the figures above on these graphs; two more:

- in range: the number of (frame, channel) samples of ``Y`` outside ``[0, max(1, the channel's largest raw input
  weight)]`` (B2), and the worst excess;
- others still: per target, every analysed channel outside the regions of the components the report lists as
  taking part equals ``X_f`` (within 1e-9 of the motion range) at every integer frame of the window (the share
  of the targets; the regions that moved, measured, are in ``per_target``).

Acceleration and steps run over the channels of B1's regions (``|.|`` per channel; gaze excluded, as in R6), the
re-timed share over every analysed channel. Each target's antagonists: the trigger region's channels that rise
most in the expression (``X_f[p] - X_f[fo]``) and those that moved the other way most in the wind-up (``Y[u*] -
X_f[fo]``, ``u*`` the frame of the reach, among the channels whose own expression change is opposite or under a
tenth of the largest), summarised per take. Weight goals: the points' goals plus ``in range`` (none outside) and
``others still`` (100%). Two figures no goal covers are printed beside (`window_shape`, `participant_lead`):
windows that hold two expressions (the input falls back a quarter of the rise inside ``[o, t_p]``) and wind-ups
that move a participating region along its own expression.

With no TAKE it runs on the real takes in ``../shared/data`` (README there; the three Live Link Face CSVs of
``arkit`` among them), or on the bundled sample when they are absent. Default references: AnimFace on its
forehead and nose markers; the MediaPipe take on nose bridge 6, 168, eye corners 33, 263, 133, 362 and forehead
10, 151 (the fit leaves a median 2.4 px, at most 6.8 px, on a face 250 px tall that moves 50 px); the OpenFace
take on the 68-point scheme's nose bridge 27-30 and eye corners 36, 39, 42, 45 (0.4 mm median; unstabilised,
its one component is the head's motion).

Run from the repository root (as a module: it imports ``tools.common``)::

    python -m tools.quality                                     # the default real takes
    python -m tools.quality TAKE... --stabilize A,B,C --json q.json --markdown --check

Exit status: 0, or 1 with ``--check`` when a refined goal fails, or 2 when a take cannot be read or run.
"""

from __future__ import annotations

import math
import os
import sys
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from offline import read_take
from offline.blendshapes import is_weights, region_of
from offline.errors import TakeError
from offline.filtering import KINDS, FilterSpec
from offline.graph.projection import animation_graphs
from offline.options import SAMPLE_REFS, sample_path
from offline.pipeline import Result, anticipate
from offline.regions import parse_region_gains
from offline.stabilize import stabilise
from offline.take import Take
from tools.common import SHARED_DATA, add_common_arguments, parse_refs, run_meta, tool_parser, write_json

METHODS = ("paper", "refined")
GATED = "refined"
ANIMFACE_REFS = ("ForeHead_M", "ForeHead_L", "ForeHead_R", "NoseTop")
MEDIAPIPE_REFS = ("6", "168", "33", "263", "133", "362", "10", "151")
OPENFACE_REFS = ("27", "28", "29", "30", "36", "39", "42", "45")
# (path under SHARED_DATA, references, fps override)
DEFAULT_TAKES: tuple[tuple[str, tuple[str, ...], float | None], ...] = (
    ("animface/AnimFace_Cheeks.npz", ANIMFACE_REFS, None),
    ("animface/AnimFace_Eyebrows.npz", ANIMFACE_REFS, None),
    ("mediapipe468/wolfgang_mediapipe468.npz", MEDIAPIPE_REFS, None),
    ("openface/OpenFace_Test.csv", OPENFACE_REFS, 30.0),  # its timestamps are fake 1 ms steps
    # Blendshape takes (Live Link Face CSVs): weights, never stabilised.
    ("arkit/MySlate_15_Vislabs_iPhone.csv", (), None),
    ("arkit/SampleTest01.csv", (), None),
    ("arkit/alex_rom_3.csv", (), None),
)

ABORTED_MAX = 0.1  # S5: at most this share of a live run's plans aborted
NO_LIVE = "no live decision on a rise's first frames"  # why the aborted goal does not apply (a whole take)
OPPOSITE_TOL = 0.02  # a dip counts when deeper than this share of the rise
ARRIVAL = 0.95  # the key pose has arrived at this share of the rise
KEPT_FRAMES = 2  # the output's arrival may differ from the input's by this many frames
RETIMED_TOL = 1e-9  # of the motion range
START_TOL = 1e-6  # frames: a target's trigger starts at an expression's start
PRE_RISE_S = 0.5  # the main action's rise is measured from the lowest point this long before its start
HALF_RISE = 0.5  # the arrival measured for the delay: this share of the rise
HALF_DELAY_FRAMES = 2  # a target's half rise may arrive this many frames late ...
HALF_DELAY_S = 0.2  # ... or this long, whichever is more
HALF_MEDIAN_S = 0.1  # the take's median delay of the half rise, at most
MAIN_REACH = 0.2  # the main action's wind-up, at least (own target or participant)
FAST_S = 0.25  # an action rising in less than this is fast
REST_TOL = 0.1  # a fast action's rise starts at the last frame within this share of the rise of its rest
BLINK_S = 0.3  # an expression back within half its rise this soon after its start is a blink
BLINK_REGIONS = ("left_eye", "right_eye")  # a blendshape take's blinks are on these regions only
LONG_TAKE_S = 8.0  # the targets goal gates takes at least this long


@dataclass(frozen=True)
class Target:
    """Where one target is, as read off the report (times in frames)."""

    component: int
    onset: float  # o (the window's start in paper mode)
    anticipation_end: float  # a
    peak: float  # p, the key pose: t_p in refined mode, t^ in paper mode
    trigger_peak: float  # t^, step 7's extremum
    trigger_start: float  # s
    source: str | None = None  # the report's source ("pool", "mirror", ...; None for the paper's)
    participants: tuple[int, ...] = ()  # the components the report says take part


@dataclass(frozen=True)
class TargetFigures:
    """One target measured: ``sigma``, the rise ``R``, the reach, the arrivals at 95% of the rise and at half of
    it (frames; None: never) and the half rise's delay (output's arrival minus input's, frames)."""

    component: int
    onset: float
    sigma: int
    rise: float
    reach: float
    opposite: bool
    arrival_in: int | None
    arrival_out: int | None
    kept: bool
    half_in: int | None = None
    half_out: int | None = None
    half_delay: int | None = None


GOALS: tuple[tuple[str, str], ...] = (
    ("targets", ">= 3"),
    ("opposite", "100%"),
    ("reach", "0.2-0.45"),
    ("peak_kept", "100%"),
    ("half_rise", "median <= 0.1 s, each <= max(2 fr, 0.2 s)"),
    ("acceleration", "<= 3x"),
    ("steps", "<= 2.5x"),
    ("retimed", "<= 40%"),
    ("main_action", "reach >= 0.2"),
    ("aborted", "<= 10% of plans"),
)


# --- metrics (pure) --------------------------------------------------------------------------------


def targets_from_report(report: dict, method: str) -> list[Target]:
    """The targets of a SPEC 13 report: ``o = onset`` (else the window's start), ``a = anticipation_end``, ``p``
    the refined ``peak`` (t_p; else the trigger's) or, for the paper, the trigger's peak ``t^``; the report's
    ``source`` (None when it has none) and ``participants`` (else the trigger's component alone). A wind-up
    aborted live (its rise stopped short: there is no expression to anticipate) is no target; the ``aborted``
    figure counts it."""
    # A live decision (a finite horizon) may estimate its trigger's peak; the take's own expression (same
    # component and start) gives the real one.
    whole = {
        (int(x["component"]), round(float(x["start"]), 6)): float(x["peak"]) for x in report.get("expressions", [])
    }
    out = []
    for t in report["targets"]:
        if t.get("aborted") is not None:
            continue
        trig = t["trigger"]
        real = whole.get((int(trig["component"]), round(float(trig["start"]), 6)), float(trig["peak"]))
        trig = {**trig, "peak": real}
        peak = t.get("peak", trig["peak"]) if method == "refined" else trig["peak"]
        source = t.get("source")
        out.append(
            Target(
                component=int(trig["component"]),
                onset=float(t.get("onset", t["window"][0])),
                anticipation_end=float(t["anticipation_end"]),
                peak=float(peak),
                trigger_peak=float(trig["peak"]),
                trigger_start=float(trig["start"]),
                source=None if source is None else str(source),
                participants=tuple(int(q) for q in t.get("participants", [trig["component"]])),
            )
        )
    return out


def hermite_at(g: np.ndarray, t: float) -> float:
    """``g~(t)``: the cubic Hermite interpolant of samples ``g`` (T,) with ``numpy.gradient`` tangents (SPEC 6)."""
    if g.size == 1:
        return float(g[0])
    m = np.gradient(g)
    i = min(max(math.floor(t), 0), g.size - 2)
    s = t - i
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    return float(h00 * g[i] + h10 * m[i] + h01 * g[i + 1] + h11 * m[i + 1])


def _arrival(d: np.ndarray, first: int, level: float) -> int | None:
    """First frame ``u >= first`` with ``d[u] >= level``."""
    hit = np.flatnonzero(d[first:] >= level)
    return int(first + hit[0]) if hit.size else None


def target_figures(g: np.ndarray, h: np.ndarray, target: Target) -> TargetFigures:
    """Opposite, reach, peak kept and the half rise's delay of one target.

    Parameters
    ----------
    g, h : (T, C) float
        Input and output component graphs at the frames.
    target : Target
    """
    frames = g.shape[0]
    c = target.component
    fo = min(math.ceil(target.onset), frames - 1)
    last = min(math.ceil(target.anticipation_end), frames - 1)
    g_o = float(g[fo, c])
    # The expression's direction is its extreme's: a live key pose, estimated, may lie past where it turned back.
    top = hermite_at(g[:, c], target.trigger_peak) - g_o
    sigma = int(np.sign(top))
    rise = abs(top)
    dip = float(np.min(sigma * (h[fo : last + 1, c] - g_o))) if last >= fo else 0.0
    reach = -dip / rise if rise > 0 and sigma != 0 else float("nan")
    opposite = sigma != 0 and rise > 0 and dip < -OPPOSITE_TOL * rise
    arrival_in = _arrival(sigma * (g[:, c] - g_o), fo, ARRIVAL * rise) if sigma != 0 else None
    arrival_out = _arrival(sigma * (h[:, c] - g_o), fo, ARRIVAL * rise) if sigma != 0 else None
    kept = arrival_in is not None and arrival_out is not None and abs(arrival_out - arrival_in) <= KEPT_FRAMES
    half_in = _arrival(sigma * (g[:, c] - g_o), fo, HALF_RISE * rise) if sigma != 0 else None
    half_out = _arrival(sigma * (h[:, c] - g_o), fo, HALF_RISE * rise) if sigma != 0 else None
    half_delay = None if half_in is None or half_out is None else half_out - half_in
    return TargetFigures(
        c, target.onset, sigma, rise, reach, bool(opposite), arrival_in, arrival_out, kept,
        half_in, half_out, half_delay,
    )  # fmt: skip


def _ratio(a: float, b: float) -> float:
    if b > 0:
        return a / b
    return 1.0 if a == 0 else math.inf


def largest_step(x: np.ndarray) -> float:
    """``max_{t, n} ||x[t+1, n] - x[t, n]||`` of ``x`` (T, N, 3)."""
    return float(np.linalg.norm(np.diff(x, axis=0), axis=2).max()) if x.shape[0] > 1 else 0.0


def largest_acceleration(x: np.ndarray) -> float:
    """``max_{t, n} ||x[t+1, n] - 2 x[t, n] + x[t-1, n]||`` over ``t`` in ``1 .. T-2``, ``x`` (T, N, 3)."""
    return float(np.linalg.norm(np.diff(x, n=2, axis=0), axis=2).max()) if x.shape[0] > 2 else 0.0


def acceleration_ratio(x_f: np.ndarray, y: np.ndarray) -> float:
    """The output's largest second difference over the input's (inf when only the output accelerates)."""
    return _ratio(largest_acceleration(y), largest_acceleration(x_f))


def step_ratio(x_f: np.ndarray, y: np.ndarray) -> float:
    """The output's largest frame-to-frame step over the input's."""
    return _ratio(largest_step(y), largest_step(x_f))


def motion_range(x_f: np.ndarray) -> float:
    """The largest peak-to-peak over frames of any coordinate of ``x_f`` (T, N, 3)."""
    return float(np.ptp(x_f, axis=0).max()) if x_f.size else 0.0


def retimed_share(x_f: np.ndarray, y: np.ndarray) -> float:
    """The share of frames where some point of ``y`` differs from ``x_f`` by more than 1e-9 of the motion range."""
    moved = np.linalg.norm(y - x_f, axis=2).max(axis=1) > RETIMED_TOL * motion_range(x_f)
    return float(moved.mean())


def _rest_frames(g_c: np.ndarray, sign: int, start: float, fps: float, band: float) -> tuple[int, int]:
    """The frames ``lo .. hi`` :func:`action_rise` looks for the rest in."""
    hi = min(math.floor(start), g_c.size - 1)
    lo = min(max(math.floor(start - PRE_RISE_S * fps), 0), hi)
    opposite = np.flatnonzero(sign * g_c[lo : hi + 1] < -band)
    if opposite.size:
        lo = min(lo + int(opposite[-1]) + 1, hi)
    return lo, hi


def action_rise(g_c: np.ndarray, sign: int, start: float, value: float, fps: float, band: float = math.inf) -> float:
    """``sign value - min sign G_c[f]`` over the integer ``f`` in ``[floor(start - 0.5 fps), floor(start)]``
    (clipped at 0) after the last frame there of the opposite expression (``sign G_c < -band``): the rise from
    the rest the expression leaves. A swing out of the opposite expression (a smile out of a pucker) counts from
    the neutral band: the opposite expression before it already is its anticipation."""
    lo, hi = _rest_frames(g_c, sign, start, fps, band)
    return float(sign * value - np.min(sign * g_c[lo : hi + 1]))


def rise_start(g_c: np.ndarray, sign: int, start: float, value: float, fps: float, band: float = math.inf) -> int:
    """Where an action's rise starts: the last frame of :func:`action_rise`'s frames at which ``sign G_c`` is
    within ``REST_TOL`` of the rise above its lowest there (the last frame at the rest it leaves; the lowest
    frame itself would wander over a still, noisy rest)."""
    lo, hi = _rest_frames(g_c, sign, start, fps, band)
    seg = sign * g_c[lo : hi + 1]
    low = float(np.min(seg))
    at_rest = np.flatnonzero(seg <= low + REST_TOL * max(sign * value - low, 0.0))
    return lo + int(at_rest[-1])


def is_blink(g_c: np.ndarray, sign: int, start: float, peak: float, value: float, rise: float, fps: float) -> bool:
    """An expression that closes and opens again within ``BLINK_S``: at some integer frame ``u`` in
    ``[ceil(peak), floor(start + BLINK_S fps)]``, ``sign G_c[u] <= sign value - rise / 2`` (back within half its
    rise of its rest)."""
    first = math.ceil(peak)
    last = min(math.floor(start + BLINK_S * fps), g_c.size - 1)
    if last < first or not rise > 0:
        return False
    return bool(np.any(sign * g_c[first : last + 1] <= sign * value - 0.5 * rise))


def participant_reach(g_c: np.ndarray, h_c: np.ndarray, sign: int, start: float, rise: float, target: Target) -> float:
    """How far ``target``'s output winds up another expression of a participating component, before it starts:
    ``-min_u sign (h_c[u] - g_c[fo]) / rise`` over the integer ``u`` in ``[fo, ceil(start)]``, ``fo = ceil(o)``
    (NaN without a rise).

    Parameters
    ----------
    g_c, h_c : (T,) float
        The participant's graph in and out.
    sign, start, rise : the expression's direction, start (frames) and rise (:func:`action_rise`).
    target : the target it takes part in.
    """
    last = g_c.size - 1
    fo = min(math.ceil(target.onset), last)
    end = min(math.ceil(start), last)
    if not rise > 0 or end < fo:
        return math.nan
    return -float(np.min(sign * (h_c[fo : end + 1] - g_c[fo]))) / rise


def main_action(
    g: np.ndarray,
    expressions: list[dict],
    amplitude: np.ndarray,
    points: np.ndarray,
    trigger_ratio: float,
    fps: float,
    targets: list[Target],
    figures: list[TargetFigures],
    neutral_band: float = math.inf,
    h: np.ndarray | None = None,
    blinking: np.ndarray | None = None,
) -> dict | None:
    """The take's largest action that is not a blink, and whether a target anticipates it (``neutral_band``: its
    rise counts from the neutral band ``neutral_band * A_c`` when an opposite expression comes before it).

    A target anticipates it by its own component (the target's trigger starts at the action's start, within
    ``START_TOL``) or through a participant: the target's window ``[o, p]`` holds the action's start, the action's
    component is among its participants, and its :func:`participant_reach` on the action's graph is at least
    ``MAIN_REACH``. An own target with that reach comes first, then the participant with the largest reach, then
    an own target with less.

    Parameters
    ----------
    g : (T, C) float
    expressions : dicts with ``component, sign, start, peak, value`` (SPEC 13's ``expressions``)
    amplitude : (C,) float, ``A_c``
    points : (C,) int, the points of each component
    targets, figures : the targets and their figures, in the same order
    h : (T, C) float, the output's graphs, for the participants (None: own targets only)
    blinking : (C,) bool, the components whose quick expressions are blinks (:func:`is_blink`); None: every one

    Returns
    -------
    ``{component, sign, start, peak, value, rise, size, anticipated, reach, via, source, target,
    blinks_excluded}`` (``via``: ``"own target"`` or ``"participant of cN's target"``, None when missed;
    ``source``: that target's report source; ``target``: its index), or None when no expression passes
    ``trigger_ratio``.
    """
    best, best_size, blinks = None, -math.inf, 0
    for x in expressions:
        c = int(x["component"])
        if abs(x["value"]) < trigger_ratio * amplitude[c]:
            continue
        sign, start, value = int(x["sign"]), float(x["start"]), float(x["value"])
        rise = action_rise(g[:, c], sign, start, value, fps, neutral_band * amplitude[c])
        if (blinking is None or blinking[c]) and is_blink(g[:, c], sign, start, float(x["peak"]), value, rise, fps):
            blinks += 1
            continue
        size = rise * int(points[c])
        if size > best_size:
            best, best_size = {**x, "rise": rise}, size
    if best is None:
        return None
    c, sign, start = int(best["component"]), int(best["sign"]), float(best["start"])
    own = [
        (i, f.reach if math.isfinite(f.reach) else 0.0)
        for i, (t, f) in enumerate(zip(targets, figures, strict=True))
        if t.component == c and abs(t.trigger_start - start) <= START_TOL
    ]
    through = []
    if h is not None:
        for i, t in enumerate(targets):
            if any(i == j for j, _ in own) or c not in t.participants or not t.onset <= start <= t.peak:
                continue
            reach = participant_reach(g[:, c], h[:, c], sign, start, best["rise"], t)
            if reach >= MAIN_REACH:
                through.append((i, reach))
    good = [hit for hit in own if hit[1] >= MAIN_REACH]
    if good:
        (i, reach), via = good[0], "own target"
    elif through:
        i, reach = max(through, key=lambda hit: hit[1])
        via = f"participant of c{targets[i].component}'s target"
    elif own:
        (i, reach), via = own[0], "own target"
    else:
        i, reach, via = -1, 0.0, None
    return {
        "component": c,
        "sign": sign,
        "start": start,
        "peak": float(best["peak"]),
        "value": float(best["value"]),
        "rise": best["rise"],
        "size": best_size,
        "anticipated": via is not None,
        "reach": reach,
        "via": via,
        "source": targets[i].source if via is not None else None,
        "target": i if via is not None else None,
        "blinks_excluded": blinks,
    }


def fast_actions(
    g: np.ndarray,
    expressions: list[dict],
    amplitude: np.ndarray,
    trigger_ratio: float,
    fps: float,
    targets: list[Target],
    neutral_band: float = math.inf,
    blinking: np.ndarray | None = None,
) -> list[dict]:
    """The actions at trigger level (``|value| >= trigger_ratio * A_c``) that rise from :func:`rise_start` to
    their key pose in under ``FAST_S``, each ``{component, start, peak, rise_s, anticipated, blink}``
    (anticipated: a target of its component starts at its start, within ``START_TOL``; blink: :func:`is_blink`,
    on the components ``blinking`` marks, every one when None)."""
    out = []
    for x in expressions:
        c = int(x["component"])
        if abs(x["value"]) < trigger_ratio * amplitude[c]:
            continue
        sign, start, peak = int(x["sign"]), float(x["start"]), float(x["peak"])
        rise_s = (peak - rise_start(g[:, c], sign, start, float(x["value"]), fps, neutral_band * amplitude[c])) / fps
        if rise_s >= FAST_S:
            continue
        hit = any(t.component == c and abs(t.trigger_start - start) <= START_TOL for t in targets)
        rise = action_rise(g[:, c], sign, start, float(x["value"]), fps, neutral_band * amplitude[c])
        blink = (blinking is None or bool(blinking[c])) and is_blink(g[:, c], sign, start, peak, x["value"], rise, fps)
        out.append({"component": c, "start": start, "peak": peak, "rise_s": rise_s, "anticipated": hit, "blink": blink})
    return out


def half_rise_figures(figures: list[TargetFigures], fps: float) -> dict:
    """The half rise's delays in seconds: ``half_rise_delay_median_s`` and ``half_rise_delay_max_s`` over the
    targets where both arrive (None when none does), and ``half_rise_late``, the targets whose delay is over
    ``max(HALF_DELAY_FRAMES, HALF_DELAY_S fps)`` frames or whose half rise never arrives."""
    bound = max(HALF_DELAY_FRAMES, HALF_DELAY_S * fps)
    delays = [f.half_delay for f in figures if f.half_delay is not None]
    return {
        "half_rise_delay_median_s": float(np.median(delays)) / fps if delays else None,
        "half_rise_delay_max_s": max(delays) / fps if delays else None,
        "half_rise_late": sum(f.half_delay is None or f.half_delay > bound for f in figures),
    }


def no_room_share(targets: int, skipped: list[dict]) -> float | None:
    """The triggers skipped ``no_room`` over every trigger considered (``targets`` and the report's ``skipped``);
    None when there is none."""
    total = targets + len(skipped)
    return sum(k["reason"] == "no_room" for k in skipped) / total if total else None


def metrics(
    x_f: np.ndarray,
    y: np.ndarray,
    g: np.ndarray,
    h: np.ndarray,
    targets: list[Target],
    expressions: list[dict],
    amplitude: np.ndarray,
    points: np.ndarray,
    trigger_ratio: float,
    fps: float,
    neutral_band: float = math.inf,
    blinking: np.ndarray | None = None,
) -> dict:
    """Every figure of one run.

    Parameters
    ----------
    x_f, y : (T, N, 3) float
        The filtered input and the output, both stabilised, on the analysed points only.
    g, h : (T, C) float
        Their component graphs.
    targets : the run's targets
    expressions, amplitude, points, trigger_ratio, fps, neutral_band, blinking : for the main action (see
        :func:`main_action`) and the fast actions (:func:`fast_actions`)

    Returns
    -------
    dict with ``duration_s`` (``T / fps``), ``targets`` (count), ``opposite``, ``peak_kept`` (shares, None without
    targets), ``reach`` (median, None without targets), the half rise's delays (:func:`half_rise_figures`),
    ``acceleration``, ``steps`` (ratios), ``retimed`` (share), ``main_action``, ``fast_actions`` (count),
    ``fast_anticipated`` (their share anticipated, None without any), ``fast_blinks`` (how many of them are
    blinks, as the main action's), and the per-target and per-fast-action
    figures ``per_target`` and ``per_fast_action``.
    """
    if x_f.shape != y.shape:
        raise ValueError(f"x_f and y must have one shape, got {x_f.shape} and {y.shape}")
    if g.shape != h.shape or g.shape[0] != x_f.shape[0]:
        raise ValueError(f"g and h must be (T, C) with T = {x_f.shape[0]}, got {g.shape} and {h.shape}")
    figs = [target_figures(g, h, t) for t in targets]
    reaches = [f.reach for f in figs if math.isfinite(f.reach)]
    fast = fast_actions(g, expressions, amplitude, trigger_ratio, fps, targets, neutral_band, blinking)
    main = main_action(
        g, expressions, amplitude, points, trigger_ratio, fps, targets, figs, neutral_band, h=h, blinking=blinking
    )
    return {
        "duration_s": x_f.shape[0] / fps,
        "targets": len(figs),
        "opposite": float(np.mean([f.opposite for f in figs])) if figs else None,
        "reach": float(np.median(reaches)) if reaches else None,
        "peak_kept": float(np.mean([f.kept for f in figs])) if figs else None,
        **half_rise_figures(figs, fps),
        "acceleration": acceleration_ratio(x_f, y),
        "steps": step_ratio(x_f, y),
        "retimed": retimed_share(x_f, y),
        "main_action": main,
        "fast_actions": len(fast),
        "fast_anticipated": float(np.mean([x["anticipated"] for x in fast])) if fast else None,
        "fast_blinks": sum(x["blink"] for x in fast),
        "per_target": [{**asdict(t), **asdict(f)} for t, f in zip(targets, figs, strict=True)],
        "per_fast_action": fast,
    }


def not_applicable(m: dict) -> dict[str, str]:
    """The goals that do not gate one run's :func:`metrics`, and why: the targets' on a take under
    ``LONG_TAKE_S``, and the aborted wind-ups' where no rise was decided on its first frames (a whole take)."""
    out = {"targets": f"take under {LONG_TAKE_S:g} s"} if m["duration_s"] < LONG_TAKE_S else {}
    if "aborted_share" in m and m["aborted_share"] is None:  # measured (`_finish`), and nothing could be aborted
        out["aborted"] = NO_LIVE
    return out


def goals(m: dict) -> dict[str, bool]:
    """PASS (True) or FAIL per project goal of one run's :func:`metrics`; nothing to measure fails, a goal that
    does not apply (:func:`not_applicable`) passes."""
    main = m["main_action"]
    median = m["half_rise_delay_median_s"]
    verdict = {
        "targets": m["targets"] >= 3,
        "opposite": m["opposite"] is not None and m["opposite"] >= 1.0,
        "reach": m["reach"] is not None and 0.2 <= m["reach"] <= 0.45,
        "peak_kept": m["peak_kept"] is not None and m["peak_kept"] >= 1.0,
        "half_rise": m["targets"] > 0 and m["half_rise_late"] == 0 and median is not None and median <= HALF_MEDIAN_S,
        "acceleration": m["acceleration"] <= 3.0,
        "steps": m["steps"] <= 2.5,
        "retimed": m["retimed"] <= 0.4,
        "main_action": main is not None and main["anticipated"] and main["reach"] >= MAIN_REACH,
        "aborted": m.get("aborted_share") is None or m["aborted_share"] <= ABORTED_MAX,
    }
    return {k: ok or k in not_applicable(m) for k, ok in verdict.items()}


# --- blendshape takes (SPEC B1-B2), measured in weight space ----------------------------------------

WEIGHT_GOALS: tuple[tuple[str, str], ...] = (
    ("targets", ">= 3"),
    ("opposite", "100%"),
    ("reach", "0.2-0.45"),
    ("peak_kept", "100%"),
    ("half_rise", "median <= 0.1 s, each <= max(2 fr, 0.2 s)"),
    ("in_range", "none outside"),
    ("still", "100%"),
    ("acceleration", "<= 3x"),
    ("steps", "<= 2.5x"),
    ("retimed", "<= 40%"),
    ("main_action", "reach >= 0.2"),
    ("aborted", "<= 10% of plans"),
)
SMALL_CHANGE = 0.1  # a channel whose expression change is under this share of the largest counts as still
SHOWN = 0.5  # channels within this share of the largest change are named
SHOWN_MAX = 3


def weight_graphs(w: np.ndarray, w0: np.ndarray, axis: np.ndarray, label: np.ndarray, components: int) -> np.ndarray:
    """``G[t, c] = sum_{n in c} u_n (w[t, n] - w0[n])`` with ``u_n = axis[n] / |c|`` (B1's per-region graph).

    Parameters
    ----------
    w : (T, C) float
        Weights.
    w0 : (C,) float
        Neutral weights.
    axis : (C,) float
        The model's axes' first coordinate (``d_r u_n`` on a member of a region of ``d_r`` channels).
    label : (C,) int
        Each channel's component, -1 for none.
    components : int

    Returns
    -------
    (T, components) float64
    """
    coef = np.zeros((w.shape[1], components))
    for c in range(components):
        mine = np.flatnonzero(label == c)
        coef[mine, c] = axis[mine] / max(1, mine.size)
    d = np.where(label >= 0, w - w0, 0.0)  # channels in no component never enter (they may be missing)
    return d @ coef


def out_of_range(raw: np.ndarray, y: np.ndarray) -> tuple[int, float]:
    """B2 measured: how many samples of ``y`` (T, C) lie outside ``[0, max(1, nanmax of raw over frames)]`` per
    channel, and the worst distance outside (0 when none)."""
    upper = np.maximum(1.0, np.nanmax(np.where(np.isfinite(raw), raw, -np.inf), axis=0))
    excess = np.maximum(y - upper, -y)
    outside = excess > 0
    return int(outside.sum()), float(excess[outside].max()) if outside.any() else 0.0


def window_frames(window: tuple[float, float], frames: int) -> np.ndarray:
    """The integer frames of a report's window ``[w0, w1]`` that exist in a take of ``frames`` frames."""
    return np.arange(max(0, math.ceil(window[0])), min(frames - 1, math.floor(window[1])) + 1)


def moved_channels(x_f: np.ndarray, y: np.ndarray, frames: np.ndarray, tol: float) -> np.ndarray:
    """(C,) bool: the channels of ``y`` that differ from ``x_f`` (T, C) by more than ``tol`` at some of ``frames``."""
    if frames.size == 0:
        return np.zeros(x_f.shape[1], dtype=bool)
    return (np.abs(y[frames] - x_f[frames]) > tol).any(axis=0)


def short_names(names: list[str]) -> str:
    """``["browDownLeft", "browDownRight", "browInnerUp"]`` -> ``"browDownLeft/Right, browInnerUp"``: a Left and
    Right pair of one channel written once."""
    out: list[str] = []
    for n in names:
        for a, b in (("Left", "Right"), ("Right", "Left")):
            if n.endswith(a) and n[: -len(a)] + b in names:
                pair = n[: -len(a)] + "Left/Right"
                if pair not in out:
                    out.append(pair)
                break
        else:
            out.append(n)
    return ", ".join(out)


def _named(changes: dict[str, float]) -> list[tuple[str, float]]:
    """The channels with the largest ``|change|`` (within `SHOWN` of the largest, at most `SHOWN_MAX`)."""
    ranked = sorted(changes.items(), key=lambda kv: (-abs(kv[1]), kv[0]))
    top = abs(ranked[0][1]) if ranked else 0.0
    return [(n, v) for n, v in ranked[:SHOWN_MAX] if top > 0 and abs(v) >= SHOWN * top]


def moves(named: list[tuple[str, float]]) -> list[str]:
    """``[("browDownLeft", 0.2), ("browDownRight", 0.2), ("browInnerUp", -0.1)]`` -> ``["browDownLeft/Right up",
    "browInnerUp down"]``: each channel (a Left and Right pair once) with its direction."""
    out = []
    for word, keep in (("up", lambda v: v > 0), ("down", lambda v: v < 0)):
        names = [n for n, v in named if keep(v)]
        out += [f"{n} {word}" for n in short_names(names).split(", ")] if names else []
    return out


def direction(named: list[tuple[str, float]]) -> str:
    """``[("browInnerUp", 0.6), ("browDownLeft", -0.1)]`` -> ``"browInnerUp up, browDownLeft down"``: the names
    of one direction grouped."""
    parts = []
    for word, keep in (("up", lambda v: v > 0), ("down", lambda v: v < 0)):
        names = [n for n, v in named if keep(v)]
        if names:
            parts.append(f"{short_names(names)} {word}")
    return ", ".join(parts) or "none"


def antagonists(
    x_f: np.ndarray, y: np.ndarray, names: list[str], region: np.ndarray, fo: int, peak: int, dip: int
) -> dict:
    """Which channels an anticipation played against which.

    Parameters
    ----------
    x_f, y : (T, C) float
        Filtered input and output weights.
    names : channel names
    region : (K,) int
        The trigger region's channels.
    fo, peak, dip : int
        The onset frame, the key pose's frame and the wind-up's deepest frame (the reach's).

    Returns
    -------
    ``{expression, windup}``: each a list of ``[name, change]`` (the expression's ``x_f[peak] - x_f[fo]``, the
    wind-up's ``y[dip] - x_f[fo]`` among the channels whose expression change is opposite or small), and
    ``text``, e.g. ``"browInnerUp up; wind-up browDownLeft/Right up"``.
    """
    rise = {names[n]: float(x_f[peak, n] - x_f[fo, n]) for n in region}
    windup_all = {names[n]: float(y[dip, n] - x_f[fo, n]) for n in region}
    biggest = max((abs(v) for v in rise.values()), default=0.0)
    against = {
        n: v for n, v in windup_all.items() if v != 0.0 and (v * rise[n] < 0 or abs(rise[n]) < SMALL_CHANGE * biggest)
    }
    expression, windup = _named(rise), _named(against)
    return {
        "expression": [[n, v] for n, v in expression],
        "windup": [[n, v] for n, v in windup],
        "expression_moves": moves(expression),
        "windup_moves": moves(windup),
        "text": f"{direction(expression)}; wind-up {direction(windup)}",
    }


def paired(move: str) -> str:
    """``"mouthSmileRight up"`` -> ``"mouthSmileLeft/Right up"``: a one-sided move counted with its pair (of the
    same B1 region)."""
    name, word = move.rsplit(" ", 1)
    for side in ("Left/Right", "Left", "Right"):
        stem = name[: -len(side)]
        # Only a pair of one region (the brows' two browDown): the eyes' Left and Right are regions of their own.
        if name.endswith(side) and region_of(stem + "Left") == region_of(stem + "Right"):
            return f"{stem}Left/Right {word}"
    return move


def summarise_antagonists(per_target: list[dict]) -> dict[str, dict]:
    """Per trigger region (most targets first): ``{targets, expression: {move: count}, windup: {move: count}}``,
    each move (``"browDownLeft/Right up"``, either side counting for the pair) counted over the region's
    targets, most often first."""
    out: dict[str, dict] = {}
    for f in per_target:
        entry = out.setdefault(f["region"], {"targets": 0, "expression": {}, "windup": {}})
        entry["targets"] += 1
        for key, found in (
            ("expression", f["antagonists"]["expression_moves"]),
            ("windup", f["antagonists"]["windup_moves"]),
        ):
            for move in dict.fromkeys(paired(m) for m in found):
                entry[key][move] = entry[key].get(move, 0) + 1
    for entry in out.values():
        for key in ("expression", "windup"):
            entry[key] = dict(sorted(entry[key].items(), key=lambda kv: (-kv[1], kv[0])))
    return dict(sorted(out.items(), key=lambda kv: (-kv[1]["targets"], kv[0])))


def antagonist_text(region: str, entry: dict, most: int = 3) -> str:
    """``"brows (3 targets): browInnerUp up 3, ...; wind-up browDownLeft/Right up 3"``: the `most` frequent."""

    def listed(counts: dict[str, int]) -> str:
        return ", ".join(f"{m} {n}" for m, n in list(counts.items())[:most]) or "none"

    n = entry["targets"]
    return (
        f"{region} ({n} target{'s' if n != 1 else ''}): {listed(entry['expression'])}; "
        f"wind-up {listed(entry['windup'])}"
    )


def weight_metrics(
    x_f: np.ndarray,
    y: np.ndarray,
    raw: np.ndarray,
    g: np.ndarray,
    h: np.ndarray,
    targets: list[Target],
    windows: list[tuple[float, float]],
    participants: list[list[int]],
    members: list[np.ndarray],
    regions: list[str],
    names: list[str],
    in_regions: np.ndarray,
    expressions: list[dict],
    amplitude: np.ndarray,
    trigger_ratio: float,
    fps: float,
    neutral_band: float = math.inf,
    beside: list[tuple[tuple[float, float], list[int]]] | None = None,
) -> dict:
    """Every figure of one run on a blendshape take (the point figures in weight space, B2's range, the others
    still, the antagonists).

    Parameters
    ----------
    x_f, y : (T, C) float
        Filtered input and output weights on the analysed channels.
    raw : (T, C) float
        The input weights as read (for B2's upper bounds).
    g, h : (T, K) float
        Input and output graphs (`weight_graphs`).
    targets : the run's targets; ``windows`` their report windows; ``participants`` the components the report
        says take part in each.
    members : per component, its channels (indices into the C channels); ``regions`` its region's name.
    names : the C channel names; ``in_regions`` (C,) bool, the channels of B1's regions (not gaze).
    expressions, amplitude, trigger_ratio, fps, neutral_band : for the main action (`main_action`: only the eyes'
        regions, `BLINK_REGIONS`, blink) and the fast actions.
    beside : the windows and participants of the run's other windows, no targets (wind-ups aborted live): their
        channels move beside a target's as another target's do.

    Returns
    -------
    The keys of :func:`metrics` plus ``in_range`` (samples outside), ``worst_outside``, ``still`` (share, None
    without targets), ``antagonists`` (`summarise_antagonists`), and two figures that are no goals:
    ``two_expressions`` (targets whose window holds two expressions, `window_shape`) and ``participants_along``
    (targets with a participant's wind-up pre-playing its expression, `participant_lead`); ``per_target`` adds
    ``region``, ``regions_moved``, ``still``, ``antagonists``, ``inner_fall`` and ``participants_lead`` (per
    region).
    """
    if x_f.shape != y.shape or raw.shape != y.shape:
        raise ValueError(f"x_f, y and raw must have one shape, got {x_f.shape}, {y.shape} and {raw.shape}")
    frames = x_f.shape[0]
    pos = np.zeros((*x_f.shape, 3))
    pos[:, :, 0] = x_f
    out = np.zeros_like(pos)
    out[:, :, 0] = y
    m = metrics(
        pos[:, in_regions],
        out[:, in_regions],
        g,
        h,
        targets,
        expressions,
        amplitude,
        np.array([len(x) for x in members], dtype=np.int64),
        trigger_ratio,
        fps,
        neutral_band,
        np.array([r in BLINK_REGIONS for r in regions], dtype=bool),
    )
    m["retimed"] = retimed_share(pos, out)  # gaze and every analysed channel count here
    tol = RETIMED_TOL * motion_range(pos)
    region_at = np.full(x_f.shape[1], "", dtype=object)
    for c, idx in enumerate(members):
        region_at[idx] = regions[c]
    still = []
    for i, (t, fig, window, parts) in enumerate(zip(targets, m["per_target"], windows, participants, strict=True)):
        allowed = np.zeros(x_f.shape[1], dtype=bool)
        # Its own participants' channels, and those of the targets whose windows run beside it (over other regions).
        others = list(zip(windows, participants, strict=True)) + list(beside or [])
        for j, (other, theirs) in enumerate(others):
            if j == i or (other[0] <= window[1] and window[0] <= other[1]):
                for q in theirs:
                    allowed[members[q]] = True
        moved = moved_channels(x_f, y, window_frames(window, frames), tol)
        fig["regions_moved"] = sorted({str(r) or "none" for r in region_at[moved]})
        fig["still"] = bool(not (moved & ~allowed).any())
        fig["region"] = regions[t.component]
        still.append(fig["still"])
        fo = min(math.ceil(t.onset), frames - 1)
        last = min(math.ceil(t.anticipation_end), frames - 1)
        sigma = fig["sigma"] or 1
        dip = fo + int(np.argmin(sigma * h[fo : last + 1, t.component])) if last >= fo else fo
        peak = min(round(t.peak), frames - 1)
        fig["antagonists"] = antagonists(x_f, y, names, members[t.component], fo, peak, dip)
        fig.update(window_shape(g[:, t.component], fo, peak, fig["sigma"], fig["rise"]))
        fig["participants_lead"] = {
            regions[q]: participant_lead(g[:, q], h[:, q], fo, last, peak) for q in parts if q != t.component
        }
    count, worst = out_of_range(raw, y)
    per = m["per_target"]
    m.update(
        in_range=count,
        worst_outside=worst,
        still=float(np.mean(still)) if still else None,
        antagonists=summarise_antagonists(per),
        # Not goals: what the goals above do not see (the README's findings).
        two_expressions=sum(f["inner_fall"] > TWO_EXPRESSIONS for f in per),
        participants_along=sum(any(ahead(v) for v in f["participants_lead"].values()) for f in per),
    )
    return m


TWO_EXPRESSIONS = 0.25  # a window whose input falls back this share of the rise holds two expressions
ALONG = 0.5  # a participant reaching this share of its own rise in the wind-up ...
AHEAD = 0.25  # ... and this much further than the input by then pre-plays its expression


def window_shape(g_c: np.ndarray, fo: int, peak: int, sigma: int, rise: float) -> dict:
    """Whether a window holds more than its expression's rise.

    Parameters
    ----------
    g_c : (T,) float
        The trigger's input graph.
    fo, peak : int
        The onset's frame and the key pose's.
    sigma, rise : the expression's direction and rise (`TargetFigures`).

    Returns
    -------
    ``inner_fall``: the largest fall of ``sigma (g_c - g_c[fo])`` from its running maximum on ``[fo, peak]``, over
    the rise (0 for a monotone rise; about 0.5 when the input rises, falls back half-way and rises again: the
    window then holds two expressions). (The half rise's delay is every target's: `TargetFigures`.)
    """
    if sigma == 0 or not rise > 0:
        return {"inner_fall": 0.0}
    d = sigma * (g_c[fo : peak + 1] - g_c[fo])
    return {"inner_fall": float((np.maximum.accumulate(d) - d).max()) / rise if d.size else 0.0}


def participant_lead(g_q: np.ndarray, h_q: np.ndarray, fo: int, last: int, peak: int) -> dict:
    """How far a participant's wind-up goes along its own expression.

    Its expression is the input's largest ``|g_q - g_q[fo]|`` on ``[fo, peak]``, of sign ``s`` and size ``r``;
    over ``[fo, last]`` (the wind-up), ``output`` is the largest ``s (h_q - g_q[fo]) / r`` and ``input`` the same
    of ``g_q``: an output far beyond the input pre-plays the participant's expression (a jaw opening in the
    wind-up of a mouth opening) instead of winding it up.
    """
    seg = g_q[fo : peak + 1] - g_q[fo]
    k = int(np.argmax(np.abs(seg))) if seg.size else 0
    r = abs(float(seg[k])) if seg.size else 0.0
    if r == 0.0 or last < fo:
        return {"output": 0.0, "input": 0.0}
    s = np.sign(seg[k])
    return {
        "output": float(np.max(s * (h_q[fo : last + 1] - g_q[fo]))) / r,
        "input": float(np.max(s * (g_q[fo : last + 1] - g_q[fo]))) / r,
    }


def ahead(lead: dict) -> bool:
    """A participant's wind-up pre-plays its expression (`participant_lead`)."""
    return lead["output"] >= ALONG and lead["output"] - lead["input"] >= AHEAD


def weight_goals(m: dict) -> dict[str, bool]:
    """PASS (True) or FAIL per goal of a weight run's :func:`weight_metrics`: the points' goals, B2's range and
    the others still."""
    return {
        **goals(m),
        "in_range": m["in_range"] == 0,
        "still": m["still"] is not None and m["still"] >= 1.0,
    }


# --- running a take --------------------------------------------------------------------------------


def run(
    take: Take,
    refs: tuple[str, ...],
    method: str,
    horizon: int | None = None,
    filt: FilterSpec | None = None,
    gains: tuple = (),
) -> tuple[dict, Result]:
    """Anticipate ``take`` with ``method`` (as the live processor with lookahead ``horizon`` decides, when
    given; learned with the filter ``filt``, else the default) and measure it; the figures (with ``seconds``,
    ``components``, ``skipped``) and the result; ``gains`` the ``--gain`` of a blendshape take."""
    if is_weights(take):
        return run_weights(take, method, horizon, filt, gains)
    if gains:
        raise TakeError(take.source, "a gain per region (--gain) applies to a take of blendshape weights")
    t0 = time.perf_counter()
    res = anticipate(take, stabilize=refs, method=method, horizon=horizon, filter=filt or FilterSpec())
    seconds = time.perf_counter() - t0
    a, m = res.analysis, res.model
    y = stabilise(res.positions, a.motion) if a.motion is not None else res.positions
    keep = a.analysed
    # Left-out points come out as they came (maybe missing): give H the input's zeros there.
    y_graph = a.x_f.copy()
    y_graph[:, keep] = y[:, keep]
    h = animation_graphs(y_graph, m.x0, m.axis, m.label, m.components)
    del y_graph
    points = np.bincount(m.label[m.label >= 0], minlength=m.components)
    out = metrics(
        a.x_f[:, keep],
        y[:, keep],
        a.graphs,
        h,
        targets_from_report(res.report, method),
        res.report["expressions"],
        m.amplitude,
        points,
        m.settings.thresholds.trigger_ratio,
        take.fps,
        m.settings.thresholds.neutral_band,
    )
    _finish(out, res, seconds, goals)
    return out, res


def _finish(out: dict, res: Result, seconds: float, verdict) -> None:
    plans = res.report["targets"]
    aborted = sum(t.get("aborted") is not None for t in plans)
    predicted = any(t.get("predicted") for t in plans)  # else nothing could be aborted: a whole take, or none yet
    out.update(aborted=aborted, aborted_share=aborted / len(plans) if predicted else None)
    reasons: dict[str, int] = {}
    for k in res.report["skipped"]:
        reasons[k["reason"]] = reasons.get(k["reason"], 0) + 1
    out.update(
        seconds=seconds,
        components=res.model.components,
        expressions=len(res.report["expressions"]),
        skipped=reasons,
        no_room=no_room_share(out["targets"], res.report["skipped"]),
        goals=verdict(out),
        not_applicable=not_applicable(out),
    )


def run_weights(
    take: Take, method: str, horizon: int | None = None, filt: FilterSpec | None = None, gains: tuple = ()
) -> tuple[dict, Result]:
    """:func:`run` for a blendshape take: measured in weight space (`weight_metrics`), no stabilisation."""
    t0 = time.perf_counter()
    res = anticipate(take, method=method, horizon=horizon, filter=filt or FilterSpec(), region_gains=gains)
    seconds = time.perf_counter() - t0
    a, m, rep = res.analysis, res.model, res.report
    keep = a.analysed
    names = [str(n) for n in np.asarray(take.names)[keep]]
    index = np.cumsum(keep) - 1  # a channel's column among the analysed ones
    x_f = a.x_f[:, keep, 0]
    y = res.positions[:, keep, 0]
    label = m.label[keep]
    g = weight_graphs(x_f, m.x0[keep, 0], m.axis[keep, 0], label, m.components)
    h = weight_graphs(y, m.x0[keep, 0], m.axis[keep, 0], label, m.components)
    members = [index[np.asarray(c["points"], dtype=np.int64)] for c in rep["components"]]
    regions = [str(region_of(names[int(idx[0])])) if len(idx) else "none" for idx in members]
    inside = np.array([region_of(n) not in (None, "gaze") for n in names], dtype=bool)
    targets = targets_from_report(rep, method)
    kept = [t for t in rep["targets"] if t.get("aborted") is None]  # the targets' own report entries
    out = weight_metrics(
        x_f, y, take.positions[:, keep, 0], g, h, targets,
        [tuple(t["window"]) for t in kept],
        [list(t.get("participants", [t["trigger"]["component"]])) for t in kept],
        members, regions, names, inside, rep["expressions"], m.amplitude,
        m.settings.thresholds.trigger_ratio, take.fps, m.settings.thresholds.neutral_band,
        [
            (tuple(t["window"]), list(t.get("participants", [t["trigger"]["component"]])))
            for t in rep["targets"] if t.get("aborted") is not None
        ],
    )  # fmt: skip
    _finish(out, res, seconds, weight_goals)
    return out, res


def measure_take(
    path: Path,
    refs: tuple[str, ...],
    fps: float | None,
    horizon: int | None = None,
    filt: FilterSpec | None = None,
    gains: tuple = (),
) -> dict:
    """Both methods on one take: ``{take, kind, frames, points, fps, stabilize, methods: {method: figures}}``
    (``kind``: "points", or "weights" for a blendshape take, measured by :func:`run_weights`)."""
    take = read_take(path, fps=fps)
    kind = "weights" if is_weights(take) else "points"
    row = {
        "take": str(path),
        "name": path.name,
        "kind": kind,
        "frames": take.frames,
        "points": take.points,
        "fps": take.fps,
        "units": take.units,
        "stabilize": list(refs),
        "horizon": horizon,
        "filter": (filt or FilterSpec()).kind,
        "methods": {},
    }
    for method in METHODS:
        try:
            row["methods"][method], _ = run(take, refs, method, horizon, filt, gains)
        except (TakeError, OSError):
            raise
        except Exception as exc:  # a method that breaks on a take is a finding, not a crash of the benchmark
            where = traceback.extract_tb(exc.__traceback__)[-1]
            row["methods"][method] = failed_run(
                f"{type(exc).__name__}: {exc} ({Path(where.filename).name}:{where.lineno})", kind
            )
    return row


def goals_of(kind: str) -> tuple[tuple[str, str], ...]:
    """The goals of a take of ``kind`` ("points" or "weights")."""
    return WEIGHT_GOALS if kind == "weights" else GOALS


def failed_run(error: str, kind: str = "points") -> dict:
    """The figures of a run that raised: every goal fails."""
    return {"error": error, "goals": dict.fromkeys((k for k, _ in goals_of(kind)), False)}


# --- output ----------------------------------------------------------------------------------------


def _share(v: float | None, total: int) -> str:
    return "n/a" if v is None else f"{100 * v:.0f}% ({round(v * total)}/{total})"


def _x(v: float) -> str:
    return f"{v:.2f}x" if math.isfinite(v) else "inf"


def _main(main: dict | None) -> str:
    if main is None:
        return "none"
    where = f"c{main['component']} @{main['start']:.1f}"
    if not main["anticipated"]:
        return f"{where}: missed"
    return f"{where}: {main['reach']:.2f} ({main['source'] or 'no source'}, {main['via']})"


def _seconds(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.2f} s"


def _half_rise(m: dict) -> str:
    if m["half_rise_delay_median_s"] is None:
        return "n/a"
    return f"{_seconds(m['half_rise_delay_median_s'])}, max {_seconds(m['half_rise_delay_max_s'])}"


def _outside(m: dict) -> str:
    return "none" if m["in_range"] == 0 else f"{m['in_range']} (by {m['worst_outside']:.3g})"


def cells(m: dict, kind: str = "points") -> list[str]:
    """One run's figures in the order of its goals (:data:`GOALS`, or :data:`WEIGHT_GOALS` for weights)."""
    if "error" in m:
        return ["error", *([""] * (len(goals_of(kind)) - 1))]
    n = m["targets"]
    by_goal = {
        "targets": str(n),
        "opposite": _share(m["opposite"], n),
        "reach": "n/a" if m["reach"] is None else f"{m['reach']:.3f}",
        "peak_kept": _share(m["peak_kept"], n),
        "half_rise": _half_rise(m),
        "acceleration": _x(m["acceleration"]),
        "steps": _x(m["steps"]),
        "retimed": f"{100 * m['retimed']:.0f}%",
        "main_action": _main(m["main_action"]),
        "aborted": "n/a" if m.get("aborted_share") is None else f"{m['aborted']} ({100 * m['aborted_share']:.0f}%)",
    }
    if kind == "weights":
        by_goal.update(in_range=_outside(m), still=_share(m["still"], n))
    return [by_goal[k] for k, _ in goals_of(kind)]


TITLES = {
    "targets": "targets",
    "opposite": "opposite",
    "reach": "median reach",
    "peak_kept": "peak kept",
    "half_rise": "half-rise delay",
    "acceleration": "accel",
    "steps": "steps",
    "retimed": "re-timed",
    "main_action": "main action (reach)",
    "aborted": "aborted",
    "in_range": "outside [0, max]",
    "still": "others still",
}
HEAD = [TITLES[k] for k, _ in GOALS]


def head_of(kind: str) -> list[str]:
    return [TITLES[k] for k, _ in goals_of(kind)]


def format_take(row: dict) -> str:
    """A take's table: one row per method, then the goals and each method's verdicts (and, for a blendshape
    take, the antagonists each method's anticipations used)."""
    kind = row.get("kind", "points")
    wanted = goals_of(kind)
    body = [[method, *cells(row["methods"][method], kind)] for method in METHODS]
    body.append([f"goal ({GATED})", *(g for _, g in wanted)])
    for method in METHODS:
        verdict, na = row["methods"][method]["goals"], row["methods"][method].get("not_applicable", {})
        body.append([method, *(f"n/a ({na[k]})" if k in na else "PASS" if verdict[k] else "FAIL" for k, _ in wanted)])
    table = [["", *head_of(kind)], *body]
    widths = [max(len(line[i]) for line in table) for i in range(len(table[0]))]
    lines = [
        "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(line, widths, strict=True)))
        for line in table
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.insert(len(METHODS) + 2, "")
    runs = row["methods"]
    ok = [runs[m] for m in METHODS if "error" not in runs[m]]
    failed = [k for k, passed in runs[GATED]["goals"].items() if not passed]
    na = runs[GATED].get("not_applicable", {})
    what = "channels" if kind == "weights" else "points"
    title = f"{row['name']}: {row['frames']} frames x {row['points']} {what} at {row['fps']:g} fps, "
    title += "blendshape weights" if kind == "weights" else "stabilised on " + (",".join(row["stabilize"]) or "none")
    if ok:
        title += f"; {ok[0]['components']} components, {ok[0]['expressions']} expressions"
    notes = []
    for method in METHODS:
        if "error" in runs[method]:
            notes.append(f"{method} failed: {runs[method]['error']}")
        else:
            reasons = ", ".join(f"{n} {r}" for r, n in sorted(runs[method]["skipped"].items()))
            notes.append(f"{method} skipped {reasons or 'none'}")
    skipped = "; ".join(notes)
    verdict = (
        f"{GATED}: {len(wanted) - len(failed)}/{len(wanted)} goals"
        + (f" ({len(na)} n/a: {', '.join(na)})" if na else "")
        + (f" (fails: {', '.join(failed)})" if failed else "")
    )
    return "\n".join([title, *lines, skipped, verdict, *figure_lines(row), *finding_lines(row), *antagonist_lines(row)])


def figure_lines(row: dict) -> list[str]:
    """Per method, the figures beside the table: the half rise's delays, the fast actions anticipated, the
    ``no_room`` share and how the main action was anticipated."""
    lines = []
    for method in METHODS:
        m = row["methods"][method]
        if "error" in m:
            continue
        main = m["main_action"]
        how = "none" if main is None else "missed"
        if main is not None and main["anticipated"]:
            how = f"by {main['via']}, source {main['source'] or 'none'}"
        lines.append(
            f"{method}: half rise delayed median {_seconds(m['half_rise_delay_median_s'])}, at most "
            f"{_seconds(m['half_rise_delay_max_s'])} ({m['half_rise_late']}/{m['targets']} late); fast actions "
            f"anticipated {_share(m['fast_anticipated'], m['fast_actions'])} ({m['fast_blinks']} blinks); no_room "
            f"{_share(m['no_room'], m['targets'] + sum(m['skipped'].values()))}; main action {how}"
        )
    return lines


def finding_lines(row: dict) -> list[str]:
    """Per method of a blendshape take, the figures that are no goals (`weight_metrics`)."""
    lines = []
    for method in METHODS:
        m = row["methods"][method]
        if "two_expressions" not in m:
            continue
        lines.append(
            f"{method}: {m['two_expressions']}/{m['targets']} windows hold two expressions, "
            f"{m['participants_along']} wind-ups pre-play a participant"
        )
    return lines


def antagonist_lines(row: dict, bullet: str = "  ") -> list[str]:
    """Per method, the antagonists its anticipations used: ``region: expression; wind-up ... (count)``."""
    lines = []
    for method in METHODS:
        found = row["methods"][method].get("antagonists")
        if found is None:
            continue
        lines.append(f"{method} antagonists:" + ("" if found else " none (no targets)"))
        lines += [bullet + antagonist_text(region, entry) for region, entry in found.items()]
    return lines


EXTRA_HEAD = ["fast actions anticipated", "no_room"]


def extra_cells(m: dict) -> list[str]:
    """One run's figures that are no goals, under :data:`EXTRA_HEAD`."""
    if "error" in m:
        return [""] * len(EXTRA_HEAD)
    considered = m["targets"] + sum(m["skipped"].values())
    return [_share(m["fast_anticipated"], m["fast_actions"]), _share(m["no_room"], considered)]


def format_markdown(rows: list[dict]) -> str:
    """Markdown tables over every take and method, for the README: one per kind of take (points, weights),
    then the antagonists of the blendshape takes."""
    out = []
    for kind in ("points", "weights"):
        mine = [r for r in rows if r.get("kind", "points") == kind]
        if not mine:
            continue
        wanted = goals_of(kind)
        head = ["take", "method", *head_of(kind), *EXTRA_HEAD, "goals met"]
        lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---", "---"] + ["---:"] * (len(head) - 2)) + "|"]
        for row in mine:
            for method in METHODS:
                m = row["methods"][method]
                failed = [k for k, ok in m["goals"].items() if not ok]
                met = f"{len(wanted) - len(failed)}/{len(wanted)}" + (f" (not: {', '.join(failed)})" if failed else "")
                na = m.get("not_applicable", {})
                met += f" (n/a: {', '.join(na)})" if na else ""
                lines.append("| " + " | ".join([row["name"], method, *cells(m, kind), *extra_cells(m), met]) + " |")
        goal_row = ["goal", GATED, *(g for _, g in wanted), *([""] * len(EXTRA_HEAD)), ""]
        lines.append("| " + " | ".join(goal_row) + " |")
        out.append("\n".join(lines))
    for row in rows:
        if row.get("kind") == "weights":
            out.append("\n".join([f"{row['name']}:", *antagonist_lines(row, "- ")]))
    return "\n\n".join(out)


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None  # inf ratios (a still input) and NaN reaches: JSON has no such numbers
    return v


def save_json(path: str, meta: dict, rows: list[dict]) -> None:
    write_json(path, _jsonable({"meta": meta, "rows": rows}))


def main(argv: list[str] | None = None) -> int:
    p = tool_parser(__doc__)
    p.add_argument(
        "takes",
        nargs="*",
        metavar="TAKE",
        help=f"takes to measure (.npz, .csv, .c3d; default: the real takes in {SHARED_DATA}, else the sample)",
    )
    p.add_argument("--markdown", action="store_true", help="also print a markdown table for the README")
    p.add_argument(
        "--horizon",
        type=int,
        default=None,
        metavar="L",
        help="measure the output the live processor with lookahead L frames emits (the stream equals "
        "offline at that horizon; default: the whole take known)",
    )
    p.add_argument(
        "--filter",
        choices=list(KINDS),
        default=FilterSpec().kind,
        help="the filter the model is learned with (oneeuro: the causal one a live show runs; default: %(default)s)",
    )
    p.add_argument(
        "--gain",
        dest="region_gains",
        action="append",
        metavar="REGION=K",
        default=None,
        help="blendshape takes: a region's weights times K first, as python -m offline --gain (repeat for more)",
    )
    add_common_arguments(
        p,
        stabilize={"help": "reference points of the takes given, comma-separated names or indices (default: none)"},
        fps={"help": "frame rate of the takes given; overrides the file's"},
        json={"metavar": "OUT.json", "help": "also save every figure as JSON"},
        check={"help": f"exit 1 when a {GATED} goal fails"},
    )
    args = p.parse_args(argv)
    try:
        gains = parse_region_gains(args.region_gains)
    except ValueError as exc:
        p.error(str(exc))
    if args.takes:
        refs = parse_refs(args.stabilize)
        jobs = [(Path(t), refs, args.fps) for t in args.takes]
    elif args.stabilize is not None or args.fps is not None:
        p.error("--stabilize and --fps apply to the takes given; the default takes have their own")
    elif SHARED_DATA.is_dir():
        jobs = [(SHARED_DATA / rel, refs, fps) for rel, refs, fps in DEFAULT_TAKES]
    else:
        print(f"no real takes at {SHARED_DATA}: measuring the bundled sample", file=sys.stderr)
        jobs = [(sample_path(), tuple(SAMPLE_REFS.split(",")), None)]
    meta = run_meta(
        "quality.py", argv, methods=list(METHODS), gated=GATED, goals=dict(GOALS), weight_goals=dict(WEIGHT_GOALS)
    )
    rows, errors = [], 0
    for path, refs, fps in jobs:
        try:
            rows.append(measure_take(path, refs, fps, args.horizon, FilterSpec(kind=args.filter), gains))
        except (TakeError, ValueError, OSError) as exc:
            text = str(exc)
            print(f"error: {text}" if str(path) in text else f"error: {path}: {text}", file=sys.stderr)
            errors += 1
            continue
        print(format_take(rows[-1]) + "\n", flush=True)
    if args.markdown and rows:
        print(format_markdown(rows))
    if args.json:
        save_json(args.json, {**meta, "loadavg_after": os.getloadavg()}, rows)
    if errors:
        return 2
    failed = any(not all(r["methods"][GATED]["goals"].values()) for r in rows)
    return 1 if args.check and failed else 0


if __name__ == "__main__":
    sys.exit(main())
