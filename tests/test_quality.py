"""Tests of tools.quality: its metrics on hand-built arrays whose answers are worked out by hand, and one
run on the bundled sample."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from offline.options import SAMPLE_REFS, sample_path
from tools import quality

T = 60
ONSET, A_END, PEAK = 10, 16, 35


def rise_graph(sign: int = 1, base: float = 0.0) -> np.ndarray:
    """(T, 1): ``base`` until frame 10, then a straight rise of ``sign * 1`` reached at frame 35, held."""
    u = np.arange(T, dtype=float)
    return (base + sign * np.clip((u - ONSET) / (PEAK - ONSET), 0.0, 1.0))[:, None]


def target(**kw) -> quality.Target:
    at = {
        "component": 0,
        "onset": float(ONSET),
        "anticipation_end": float(A_END),
        "peak": float(PEAK),
        "trigger_peak": float(PEAK),
        "trigger_start": float(ONSET),
    }
    return quality.Target(**{**at, **kw})


@pytest.mark.parametrize("sign, base", [(1, 0.0), (-1, 0.3)])
def test_a_dip_of_a_tenth_before_a_rise_of_one_reaches_a_tenth_the_opposite_way(sign, base):
    g = rise_graph(sign, base)
    h = g.copy()
    h[12:15, 0] = base - sign * 0.1  # the wind-up: 0.1 below the onset's level, against the rise
    f = quality.target_figures(g, h, target())
    assert f.sigma == sign
    assert f.rise == pytest.approx(1.0, abs=1e-12)
    assert f.reach == pytest.approx(0.1, abs=1e-12)
    assert f.opposite
    # G = (u - 10) / 25 first reaches 0.95 at u = 33.75, so frame 34, in and out alike.
    assert (f.arrival_in, f.arrival_out, f.kept) == (34, 34, True)


def test_the_expressions_direction_is_its_extremes_not_that_of_a_late_estimated_key_pose():
    """A live plan's key pose is estimated: here at frame 40, where the input, up to 1 at frame 35, has turned back
    to -0.5. The expression is the rise to its extreme at 35, so the wind-up is measured against +1."""
    g = rise_graph()
    g[35:, 0] = 1.0 - 1.5 * np.clip((np.arange(35, T) - 35) / 5.0, 0.0, 1.0)
    assert g[40, 0] == pytest.approx(-0.5)
    h = g.copy()
    h[12:15, 0] = -0.1
    f = quality.target_figures(g, h, target(peak=40.0))
    assert f.sigma == 1 and f.opposite
    assert f.reach == pytest.approx(0.1, abs=1e-12)


def test_a_dip_shallower_than_two_percent_of_the_rise_is_not_opposite():
    g = rise_graph()
    h = g.copy()
    h[12, 0] = -0.01
    f = quality.target_figures(g, h, target())
    assert f.reach == pytest.approx(0.01, abs=1e-12)
    assert not f.opposite


def test_an_output_moving_with_the_expression_has_a_negative_reach():
    g = rise_graph()
    h = g + 0.05  # ahead of the input everywhere: never below the onset's level
    f = quality.target_figures(g, h, target())
    assert f.reach == pytest.approx(-0.05, abs=1e-12)
    assert not f.opposite


def test_only_frames_up_to_the_anticipation_end_count_for_the_dip():
    g = rise_graph()
    h = g.copy()
    h[A_END + 1, 0] = -0.5  # one frame after ceil(a): not the wind-up
    f = quality.target_figures(g, h, target())
    assert f.reach == pytest.approx(0.0, abs=1e-12) and not f.opposite
    # A sub-frame end rounds up: a = 16.2 takes frame 17 in.
    f = quality.target_figures(g, h, target(anticipation_end=A_END + 0.2))
    assert f.reach == pytest.approx(0.5, abs=1e-12) and f.opposite


@pytest.mark.parametrize("delay, kept", [(0, True), (2, True), (3, False)])
def test_the_peak_is_kept_when_the_output_arrives_within_two_frames(delay, kept):
    g = rise_graph()
    h = np.zeros_like(g)
    h[delay:] = g[: T - delay]
    f = quality.target_figures(g, h, target())
    assert (f.arrival_in, f.arrival_out, f.kept) == (34, 34 + delay, kept)
    # G = (u - 10) / 25 first reaches half the rise, 0.5, at u = 22.5: frame 23 in, 23 + delay out.
    assert (f.half_in, f.half_out, f.half_delay) == (23, 23 + delay, delay)


def test_a_half_rise_three_frames_late_is_late_at_10_fps_and_on_time_at_30():
    g = rise_graph()
    h = np.zeros_like(g)
    h[3:] = g[: T - 3]
    f = quality.target_figures(g, h, target())
    assert (f.half_in, f.half_out, f.half_delay) == (23, 26, 3)
    # At 10 fps the bound is max(2 frames, 0.2 s = 2 frames): 3 frames (0.3 s) are late.
    assert quality.half_rise_figures([f, f], 10.0) == {
        "half_rise_delay_median_s": pytest.approx(0.3),
        "half_rise_delay_max_s": pytest.approx(0.3),
        "half_rise_late": 2,
    }
    # At 30 fps the bound is 0.2 s = 6 frames; 3 frames are 0.1 s, the median's limit.
    on_time = quality.target_figures(g, g, target())  # no delay
    figures = quality.half_rise_figures([f, on_time, f], 30.0)
    assert figures["half_rise_late"] == 0
    assert figures["half_rise_delay_median_s"] == pytest.approx(0.1)
    assert figures["half_rise_delay_max_s"] == pytest.approx(0.1)
    # An output whose half rise never arrives is late; the delays are of the targets where both arrive.
    never = quality.target_figures(g, np.minimum(g, 0.4), target())
    assert never.half_delay is None
    figures = quality.half_rise_figures([never, on_time], 30.0)
    assert figures["half_rise_late"] == 1 and figures["half_rise_delay_max_s"] == 0.0
    assert quality.half_rise_figures([], 30.0)["half_rise_delay_median_s"] is None
    # The goal, on a run of three such targets: failed at 10 fps, met at 30 (the median at its limit), failed at
    # 30 fps with 4 frames (0.133 s median, each within 6 frames).
    x_f = np.repeat(g[:, :, None], 3, axis=2)
    exprs = [{"component": 0, "sign": 1, "start": 10.0, "peak": 35.0, "value": 1.0}]
    for shift, fps, met in ((3, 10.0, False), (3, 30.0, True), (4, 30.0, False)):
        h = np.zeros_like(g)
        h[shift:] = g[: T - shift]
        y = np.repeat(h[:, :, None], 3, axis=2)
        m = quality.metrics(x_f, y, g, h, [target()] * 3, exprs, np.array([1.0]), np.array([1]), 0.3, fps)
        assert m["half_rise_delay_max_s"] == pytest.approx(shift / fps)
        assert quality.goals(m)["half_rise"] is met


def test_an_output_that_never_arrives_does_not_keep_the_peak():
    g = rise_graph()
    h = np.minimum(g, 0.9)
    f = quality.target_figures(g, h, target())
    assert f.arrival_in == 34 and f.arrival_out is None and not f.kept


def test_the_rise_is_measured_from_the_first_frame_at_or_after_a_sub_frame_onset():
    g = rise_graph()
    f = quality.target_figures(g, g, target(onset=ONSET + 2.5))  # fo = 13, G[13] = 0.12
    assert f.rise == pytest.approx(0.88, abs=1e-12)
    assert f.reach == pytest.approx(0.0, abs=1e-12)
    # The level is G[13] + 0.95 * 0.88 = 0.956: G[33] = 0.92, G[34] = 0.96.
    assert f.arrival_in == 34


def test_hermite_reproduces_a_parabola_where_its_tangents_are_exact():
    g = np.arange(8, dtype=float) ** 2  # numpy.gradient of t^2 is exactly 2t at interior samples
    assert quality.hermite_at(g, 2.5) == pytest.approx(6.25, abs=1e-12)
    assert quality.hermite_at(g, 3.0) == 9.0
    assert quality.hermite_at(g, 7.0) == 49.0


def test_acceleration_ratio_of_a_one_frame_bump_on_a_parabola():
    t = np.arange(20, dtype=float)
    x_f = np.zeros((20, 2, 3))
    x_f[:, 0, 0] = t**2 / 2  # second difference 1 at every frame; point 1 stands still
    y = x_f.copy()
    y[10, 0, 1] += 3.0  # second differences (1, 3) at 9 and 11, (1, -6) at 10
    assert quality.largest_acceleration(x_f) == pytest.approx(1.0)
    assert quality.acceleration_ratio(x_f, y) == pytest.approx(math.sqrt(37.0))
    # Its steps, (9.5, 3) and (10.5, -3), stay under the parabola's last, 18.5.
    assert quality.step_ratio(x_f, y) == pytest.approx(1.0)


def test_step_ratio_of_a_jump_on_a_ramp():
    x_f = np.zeros((12, 2, 3))
    x_f[:, 0, 2] = np.arange(12)  # steps of 1
    y = x_f.copy()
    y[5:, 0, 2] += 2.0  # one step of 3
    assert quality.step_ratio(x_f, y) == pytest.approx(3.0)
    assert quality.acceleration_ratio(x_f, x_f) == 1.0  # a still second difference against itself
    assert quality.acceleration_ratio(x_f, y) == math.inf


def test_retimed_share_counts_frames_changed_beyond_a_billionth_of_the_motion_range():
    rng = np.random.default_rng(3)
    x_f = rng.uniform(0.0, 0.1, (50, 4, 3))
    x_f[:, 2, 1] = np.linspace(0.0, 2.0, 50)  # the motion range: 2
    assert quality.motion_range(x_f) == pytest.approx(2.0)
    y = x_f.copy()
    y[10:20, 3, 0] += 1e-6
    y[30, 1, 2] += 1e-10  # under 1e-9 * 2
    assert quality.retimed_share(x_f, y) == pytest.approx(10 / 50)


def _two_component_take() -> tuple[np.ndarray, list[dict], np.ndarray, np.ndarray]:
    """(60, 2) graphs at 10 fps: component 0 (1 point) rises by 1 from a dip of -0.2 at frame 17 (start 20);
    component 1 (5 points) falls by 0.5 from rest (start 40), then has a small fall (start 50) below
    trigger_ratio after a large bump that would make it the largest."""
    g = np.zeros((60, 2))
    g[17, 0] = -0.2
    g[45:51, 1] = 5.0
    exprs = [
        {"component": 0, "sign": 1, "start": 20.0, "peak": 25.0, "value": 1.0},
        {"component": 1, "sign": -1, "start": 40.0, "peak": 44.0, "value": -0.5},
        {"component": 1, "sign": -1, "start": 50.5, "peak": 52.0, "value": -0.1},  # |0.1| < 0.3 * 0.5
    ]
    return g, exprs, np.array([1.0, 0.5]), np.array([1, 5])


def test_the_rise_of_an_action_starts_at_the_lowest_point_of_the_half_second_before_it():
    g, exprs, _, _ = _two_component_take()
    assert quality.action_rise(g[:, 0], 1, 20.0, 1.0, 10.0) == pytest.approx(1.2)  # 1 - (-0.2), frames 15..20
    assert quality.action_rise(g[:, 0], 1, 16.9, 1.0, 10.0) == pytest.approx(1.0)  # frames 11..16 miss the dip
    assert quality.action_rise(g[:, 0], 1, 2.0, 1.0, 10.0) == pytest.approx(1.0)  # clipped at frame 0


def test_a_swing_out_of_the_opposite_expression_rises_from_the_neutral_band():
    g, _, _, _ = _two_component_take()
    # The dip to -0.2 is an opposite expression beyond a band of 0.1: the rise counts from after it.
    assert quality.action_rise(g[:, 0], 1, 20.0, 1.0, 10.0, band=0.1) == pytest.approx(1.0)
    # Inside a band of 0.3 the dip is rest: the rise counts from its lowest point.
    assert quality.action_rise(g[:, 0], 1, 20.0, 1.0, 10.0, band=0.3) == pytest.approx(1.2)


def test_the_main_action_is_the_largest_rise_times_points_among_triggers():
    g, exprs, amplitude, points = _two_component_take()
    hit = quality.Target(1, 39.0, 41.0, 44.0, 44.0, 40.0)
    fig = quality.TargetFigures(1, 39.0, -1, 0.5, 0.3, True, 44, 44, True)
    other = quality.Target(0, 19.0, 21.0, 25.0, 25.0, 20.0)
    fig0 = quality.TargetFigures(0, 19.0, 1, 1.0, 0.1, True, 25, 25, True)
    main = quality.main_action(g, exprs, amplitude, points, 0.3, 10.0, [other, hit], [fig0, fig])
    # Component 1: 0.5 * 5 = 2.5 beats component 0's 1.2 * 1; the third is below trigger_ratio.
    assert (main["component"], main["start"], main["anticipated"]) == (1, 40.0, True)
    assert main["rise"] == pytest.approx(0.5) and main["size"] == pytest.approx(2.5)
    assert main["reach"] == 0.3
    late = quality.Target(1, 39.0, 41.0, 44.0, 44.0, 40.001)  # starts elsewhere: does not anticipate it
    main = quality.main_action(g, exprs, amplitude, points, 0.3, 10.0, [late], [fig])
    assert (main["anticipated"], main["reach"]) == (False, 0.0)
    assert quality.main_action(g, exprs, amplitude * 10, points, 0.3, 10.0, [], []) is None


def test_the_main_action_names_the_source_of_its_target():
    g, exprs, amplitude, points = _two_component_take()
    hit = quality.Target(1, 39.0, 41.0, 44.0, 44.0, 40.0, "antagonists", (1,))
    fig = quality.TargetFigures(1, 39.0, -1, 0.5, 0.3, True, 44, 44, True)
    main = quality.main_action(g, exprs, amplitude, points, 0.3, 10.0, [hit], [fig])
    assert (main["via"], main["source"], main["target"]) == ("own target", "antagonists", 0)
    missed = quality.main_action(g, exprs, amplitude, points, 0.3, 10.0, [], [])
    assert (missed["anticipated"], missed["via"], missed["source"]) == (False, None, None)


def _blink_take(back: int) -> tuple[np.ndarray, list[dict], np.ndarray, np.ndarray]:
    """(40, 2) graphs at 20 fps: component 0 (10 points) closes from rest to 1 over frames 10..12 and is back at 0
    at frame ``back``; component 1 (1 point) rises by 1 over frames 20..30 and holds."""
    g = np.zeros((40, 2))
    g[10:13, 0] = [0.0, 0.5, 1.0]
    g[13:back, 0] = 1.0
    g[20:31, 1] = np.linspace(0.0, 1.0, 11)
    g[31:, 1] = 1.0
    exprs = [
        {"component": 0, "sign": 1, "start": 10.0, "peak": 12.0, "value": 1.0},
        {"component": 1, "sign": 1, "start": 20.0, "peak": 30.0, "value": 1.0},
    ]
    return g, exprs, np.array([1.0, 1.0]), np.array([10, 1])


def test_a_blink_is_not_the_main_action():
    # Back at 0 at frame 14: within half its rise by 10 + 0.3 s * 20 fps = frame 16, a blink.
    g, exprs, amplitude, points = _blink_take(back=14)
    assert quality.is_blink(g[:, 0], 1, 10.0, 12.0, 1.0, 1.0, 20.0)
    for blinking in (None, np.array([True, False])):  # a point take's every component; a weight take's eyes
        main = quality.main_action(g, exprs, amplitude, points, 0.3, 20.0, [], [], blinking=blinking)
        assert (main["component"], main["blinks_excluded"]) == (1, 1)  # 1 x 1 point, not 1 x 10
    # A weight take's component outside the eyes' regions is never a blink.
    main = quality.main_action(g, exprs, amplitude, points, 0.3, 20.0, [], [], blinking=np.array([False, False]))
    assert (main["component"], main["size"], main["blinks_excluded"]) == (0, pytest.approx(10.0), 0)
    # Still closed at frame 16 (back at 17): no blink, the main action.
    g, exprs, amplitude, points = _blink_take(back=17)
    assert not quality.is_blink(g[:, 0], 1, 10.0, 12.0, 1.0, 1.0, 20.0)
    assert quality.main_action(g, exprs, amplitude, points, 0.3, 20.0, [], [])["component"] == 0


def _participant_take(dip: float, at: int = 28) -> tuple[np.ndarray, np.ndarray, list[dict]]:
    """(60, 2) graphs at 10 fps: component 1 rises by 1 over frames 30..40 (the main action, 5 points);
    component 0 (1 point) has a small rise from 28. The output dips component 1 by ``dip`` at frame ``at``."""
    g = np.zeros((60, 2))
    g[30:41, 1] = np.linspace(0.0, 1.0, 11)
    g[41:, 1] = 1.0
    g[28:34, 0] = np.linspace(0.0, 0.5, 6)
    g[34:, 0] = 0.5
    h = g.copy()
    h[at, 1] = -dip
    exprs = [
        {"component": 0, "sign": 1, "start": 28.0, "peak": 33.0, "value": 0.5},
        {"component": 1, "sign": 1, "start": 30.0, "peak": 40.0, "value": 1.0},
    ]
    return g, h, exprs


def test_the_main_action_is_anticipated_through_a_participant_of_another_target():
    amplitude, points = np.array([0.5, 1.0]), np.array([1, 5])
    # c0's target: window [25, 45] holds c1's start, 30; c1 takes part.
    t0 = quality.Target(0, 25.0, 32.0, 45.0, 33.0, 28.0, "mirror", (0, 1))
    f0 = quality.TargetFigures(0, 25.0, 1, 0.5, 0.3, True, 33, 33, True)
    g, h, exprs = _participant_take(dip=0.25)
    # On c1: fo = 25, G_1[25] = 0; the lowest of H_1 - 0 on 25..30 is -0.25 at 28, over a rise of 1.
    assert quality.participant_reach(g[:, 1], h[:, 1], 1, 30.0, 1.0, t0) == pytest.approx(0.25)
    main = quality.main_action(g, exprs, amplitude, points, 0.3, 10.0, [t0], [f0], h=h)
    assert (main["component"], main["anticipated"]) == (1, True)
    assert (main["via"], main["source"], main["target"]) == ("participant of c0's target", "mirror", 0)
    assert main["reach"] == pytest.approx(0.25)
    # Without the output's graphs, or not among the participants, or a window that ends before the start: missed.
    assert not quality.main_action(g, exprs, amplitude, points, 0.3, 10.0, [t0], [f0])["anticipated"]
    alone = quality.Target(0, 25.0, 32.0, 45.0, 33.0, 28.0, "mirror", (0,))
    assert not quality.main_action(g, exprs, amplitude, points, 0.3, 10.0, [alone], [f0], h=h)["anticipated"]
    short = quality.Target(0, 25.0, 27.0, 29.0, 33.0, 28.0, "mirror", (0, 1))
    assert not quality.main_action(g, exprs, amplitude, points, 0.3, 10.0, [short], [f0], h=h)["anticipated"]
    # A wind-up of 0.15 is under 0.2; one at frame 31, after ceil(30), comes too late.
    for dip, at in ((0.15, 28), (0.5, 31)):
        g, h, exprs = _participant_take(dip, at)
        assert not quality.main_action(g, exprs, amplitude, points, 0.3, 10.0, [t0], [f0], h=h)["anticipated"]
    # An own target with a reach under 0.2 gives way to a participant that winds it up enough ...
    g, h, exprs = _participant_take(dip=0.25)
    own = quality.Target(1, 29.0, 31.0, 40.0, 40.0, 30.0, "pool", (1,))
    weak = quality.TargetFigures(1, 29.0, 1, 1.0, 0.1, True, 40, 40, True)
    main = quality.main_action(g, exprs, amplitude, points, 0.3, 10.0, [own, t0], [weak, f0], h=h)
    assert (main["via"], main["reach"]) == ("participant of c0's target", pytest.approx(0.25))
    # ... and comes first when it reaches 0.2.
    strong = quality.TargetFigures(1, 29.0, 1, 1.0, 0.3, True, 40, 40, True)
    main = quality.main_action(g, exprs, amplitude, points, 0.3, 10.0, [own, t0], [strong, f0], h=h)
    assert (main["via"], main["source"], main["reach"]) == ("own target", "pool", 0.3)


def test_fast_actions_rise_from_the_last_frame_at_rest_in_under_a_quarter_second():
    # 20 fps: 0.25 s is 5 frames.
    g = np.zeros((60, 1))
    g[5, 0] = -0.05  # the rest's lowest point, far before the start: the rise starts at frame 10 all the same
    g[10:15, 0] = [0.0, 0.25, 0.5, 0.75, 1.0]  # 10 -> 14: 0.2 s
    g[15:30, 0] = 0.0
    g[30:41, 0] = np.linspace(0.0, 1.0, 11)  # 30 -> 40: 0.5 s
    g[41:50, 0] = 0.0
    g[50:54, 0] = [0.0, 0.4, 0.8, 1.0]  # 50 -> 53: 0.15 s
    exprs = [
        {"component": 0, "sign": 1, "start": 10.0, "peak": 14.0, "value": 1.0},
        {"component": 0, "sign": 1, "start": 30.0, "peak": 40.0, "value": 1.0},
        {"component": 0, "sign": 1, "start": 50.0, "peak": 53.0, "value": 1.0},
        {"component": 0, "sign": 1, "start": 56.0, "peak": 57.0, "value": 0.1},  # under 0.3 * A
    ]
    # Frames 0..10 are all within 0.1 x 1.05 of the lowest, -0.05: the last of them is 10.
    assert quality.rise_start(g[:, 0], 1, 10.0, 1.0, 20.0) == 10
    at_10 = quality.Target(0, 9.0, 11.0, 14.0, 14.0, 10.0)
    fast = quality.fast_actions(g, exprs, np.array([1.0]), 0.3, 20.0, [at_10])
    # Both are back at rest within 0.3 s (6 frames) of their start: at 15 in [14, 16], at 54 in [53, 56]. Blinks
    # where every component may blink (a point take), none where it may not.
    assert fast == [
        {"component": 0, "start": 10.0, "peak": 14.0, "rise_s": pytest.approx(0.2), "anticipated": True, "blink": True},
        {
            "component": 0,
            "start": 50.0,
            "peak": 53.0,
            "rise_s": pytest.approx(0.15),
            "anticipated": False,
            "blink": True,
        },
    ]
    no_blinks = quality.fast_actions(g, exprs, np.array([1.0]), 0.3, 20.0, [at_10], blinking=np.array([False]))
    assert [x["blink"] for x in no_blinks] == [False, False]
    x_f = np.repeat(g[:, :, None], 3, axis=2)
    m = quality.metrics(x_f, x_f, g, g, [at_10], exprs, np.array([1.0]), np.array([1]), 0.3, 20.0)
    assert (m["fast_actions"], m["fast_anticipated"], m["fast_blinks"]) == (2, 0.5, 2)


def test_the_no_room_share_is_over_targets_and_skipped_triggers():
    skipped = [{"reason": r} for r in ("no_room", "inside_window", "no_room", "ineligible")]
    assert quality.no_room_share(3, skipped) == pytest.approx(2 / 7)
    assert quality.no_room_share(2, []) == 0.0
    assert quality.no_room_share(0, []) is None


def test_metrics_and_goals_of_a_run_that_meets_every_goal():
    g = rise_graph()
    h = g.copy()
    h[12:15, 0] = -0.3
    x_f = np.repeat(g[:, :, None], 3, axis=2)  # one point whose three coordinates follow G
    y = np.repeat(h[:, :, None], 3, axis=2)
    exprs = [{"component": 0, "sign": 1, "start": 10.0, "peak": 35.0, "value": 1.0}]
    targets = [target()] * 3
    m = quality.metrics(x_f, y, g, h, targets, exprs, np.array([1.0]), np.array([1]), 0.3, 10.0)
    assert m["targets"] == 3 and m["opposite"] == 1.0 and m["peak_kept"] == 1.0
    assert m["reach"] == pytest.approx(0.3)
    assert m["retimed"] == pytest.approx(3 / T)
    assert m["main_action"]["anticipated"] and m["main_action"]["reach"] == pytest.approx(0.3)
    # The largest step is the dip's way back, -0.3 at 14 to G[15] = 0.2, against the rise's 0.04 a frame.
    assert m["steps"] == pytest.approx(0.5 / 0.04)
    assert (m["half_rise_delay_median_s"], m["half_rise_delay_max_s"], m["half_rise_late"]) == (0.0, 0.0, 0)
    # The one expression rises over 25 frames (2.5 s): no fast action.
    assert (m["fast_actions"], m["fast_anticipated"], m["per_fast_action"]) == (0, None, [])
    verdict = quality.goals(m)
    assert not verdict["steps"] and not verdict["acceleration"]
    assert all(ok for k, ok in verdict.items() if k not in ("steps", "acceleration"))
    empty = quality.metrics(x_f, x_f, g, g, [], exprs, np.array([1.0]), np.array([1]), 0.3, 10.0)
    assert (empty["opposite"], empty["reach"], empty["peak_kept"]) == (None, None, None)
    verdict = quality.goals(empty)
    assert not any(verdict[k] for k in ("opposite", "reach", "peak_kept", "half_rise", "main_action"))
    assert all(verdict[k] for k in ("acceleration", "steps", "retimed"))
    # 60 frames at 10 fps are 6 s: the targets' goal does not apply.
    assert empty["duration_s"] == 6.0 and quality.not_applicable(empty) == {"targets": "take under 8 s"}
    assert verdict["targets"]


def test_the_targets_goal_gates_takes_of_eight_seconds_or_more():
    g = rise_graph()
    x_f = np.repeat(g[:, :, None], 3, axis=2)
    exprs = [{"component": 0, "sign": 1, "start": 10.0, "peak": 35.0, "value": 1.0}]
    one = np.array([1.0]), np.array([1]), 0.3
    for fps, gated in ((7.5, True), (7.6, False)):  # 60 frames: 8 s, then 7.9 s
        m = quality.metrics(x_f, x_f, g, g, [target()] * 2, exprs, *one, fps)
        assert m["duration_s"] == pytest.approx(60 / fps)
        assert quality.goals(m)["targets"] is not gated  # 2 targets fail where the goal applies
        assert ("targets" in quality.not_applicable(m)) is not gated
        m = quality.metrics(x_f, x_f, g, g, [target()] * 3, exprs, *one, fps)
        assert quality.goals(m)["targets"]


def test_targets_are_read_off_the_report_by_method():
    report = {
        "targets": [
            {"trigger": {"component": 2, "start": 5.5, "peak": 30.0}, "window": [5.5, 40.0], "anticipation_end": 12.0},
            {
                "trigger": {"component": 1, "start": 50.0, "peak": 80.0},
                "window": [47.0, 76.0],
                "onset": 47.0,
                "peak": 76.0,
                "anticipation_end": 55.0,
                "source": "antagonists",
                "participants": [1, 3],
            },
        ]
    }
    paper = quality.targets_from_report(report, "paper")
    refined = quality.targets_from_report(report, "refined")
    # Without a source or participants: none, and the trigger's component alone.
    assert paper[0] == quality.Target(2, 5.5, 12.0, 30.0, 30.0, 5.5, None, (2,)) == refined[0]
    assert paper[1].peak == 80.0 and refined[1].peak == 76.0
    assert refined[1].onset == 47.0 and refined[1].trigger_start == 50.0
    assert (refined[1].source, refined[1].participants) == ("antagonists", (1, 3))


def test_a_live_targets_peak_is_the_takes_own_expression():
    # A live decision reported an estimated peak (60); the take's expression with that start peaks at 80.
    report = {
        "targets": [
            {
                "trigger": {"component": 1, "start": 50.0, "peak": 60.0},
                "window": [47.0, 76.0],
                "onset": 47.0,
                "peak": 76.0,
                "anticipation_end": 55.0,
            }
        ],
        "expressions": [{"component": 1, "start": 50.0, "peak": 80.0}, {"component": 0, "start": 50.0, "peak": 99.0}],
    }
    assert quality.targets_from_report(report, "refined")[0].trigger_peak == 80.0


def test_an_aborted_wind_up_is_no_target_and_too_many_fail_the_aborted_goal():
    kept = {"trigger": {"component": 1, "start": 50.0, "peak": 80.0}, "window": [47.0, 76.0], "anticipation_end": 55.0}
    report = {"targets": [kept, {**kept, "aborted": 52}, {**kept, "aborted": None}]}
    assert len(quality.targets_from_report(report, "refined")) == 2
    assert quality.ABORTED_MAX == 0.1
    base = {k: None for k in ("opposite", "reach", "peak_kept", "half_rise_delay_median_s", "main_action")}
    base.update(targets=0, half_rise_late=0, acceleration=1.0, steps=1.0, retimed=0.0, duration_s=1.0)
    for aborted, plans, ok in ((1, 10, True), (2, 10, False), (0, 0, True)):
        m = {**base, "aborted": aborted, "aborted_share": aborted / plans if plans else None}
        assert quality.goals(m)["aborted"] is ok


NEW_KEYS = {
    "duration_s",
    "half_rise_delay_median_s",
    "half_rise_delay_max_s",
    "half_rise_late",
    "fast_actions",
    "fast_anticipated",
    "fast_blinks",
    "per_fast_action",
    "no_room",
    "not_applicable",
}
MAIN_KEYS = {"via", "source", "target", "blinks_excluded"}


def test_main_runs_both_methods_on_the_sample(tmp_path, capsys):
    out = tmp_path / "q.json"
    assert quality.main([str(sample_path()), "--stabilize", SAMPLE_REFS, "--json", str(out), "--markdown"]) == 0
    text = capsys.readouterr().out
    assert "failed" not in text
    lines = text.splitlines()
    assert any(line.startswith("paper ") for line in lines) and any(line.startswith("refined ") for line in lines)
    assert "| take | method |" in text
    rows = json.loads(out.read_text())["rows"]
    assert len(rows) == 1
    for method in ("paper", "refined"):
        m = rows[0]["methods"][method]
        assert "error" not in m
        assert m["targets"] == len(m["per_target"]) > 0
        assert set(m["goals"]) == {k for k, _ in quality.GOALS}
        assert NEW_KEYS <= set(m) and MAIN_KEYS <= set(m["main_action"])
        assert m["duration_s"] == 12.0 and m["not_applicable"] == {"aborted": quality.NO_LIVE}  # a whole take
    assert "half-rise delay" in text and "fast actions anticipated" in text and "| no_room |" in text
    assert "refined: half rise delayed median" in text
    # --check fails on a refined goal that fails (whichever it is on the sample).
    refined = rows[0]["methods"]["refined"]
    code = quality.main([str(sample_path()), "--stabilize", SAMPLE_REFS, "--check"])
    assert code == (0 if all(refined["goals"].values()) else 1)


# --- blendshape takes: measured in weight space ---------------------------------------------------------------

BROWS = ["browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight"]


def test_weight_graphs_are_the_axis_times_the_displacement_summed_over_a_region():
    # Two regions: channels 0-1 (axis 2 * (0.6, 0.8)) and 2 (axis 1 * 1); channel 3 in none (may be missing).
    w = np.array([[0.1, 0.2, 0.5, np.nan], [0.6, 0.2, 0.0, 0.3]])
    w0 = np.array([0.1, 0.2, 0.5, 0.0])
    axis = np.array([1.2, 1.6, 1.0, 0.0])
    label = np.array([0, 0, 1, -1])
    g = quality.weight_graphs(w, w0, axis, label, 2)
    # Frame 1: 0.6 * 0.5 + 0.8 * 0 = 0.3 on region 0, 1 * -0.5 on region 1.
    np.testing.assert_allclose(g, [[0.0, 0.0], [0.3, -0.5]], atol=1e-15)


def test_outside_the_range_counts_samples_below_zero_or_above_the_larger_of_one_and_the_input_max():
    raw = np.array([[0.2, 1.1], [0.4, np.nan], [1.0, 0.9]])
    y = np.array([[-0.05, 1.1], [0.4, 1.15], [1.0, 0.0]])  # -0.05 below 0; 1.15 above 1.1 (channel 1's max)
    assert quality.out_of_range(raw, y) == (2, pytest.approx(0.05))
    assert quality.out_of_range(raw, np.clip(y, 0.0, 1.0)) == (0, 0.0)


def test_short_names_and_pairs():
    assert quality.short_names(["browDownLeft", "browDownRight", "browInnerUp"]) == "browDownLeft/Right, browInnerUp"
    assert quality.paired("mouthSmileRight up") == "mouthSmileLeft/Right up"
    assert quality.paired("eyeBlinkRight up") == "eyeBlinkRight up"  # each eye is a region of its own
    assert quality.paired("jawOpen down") == "jawOpen down"


def brows_take(frames: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """(T, 6): brows and one gaze channel at 10 fps. browInnerUp and browOuterUp* rise by 0.6 from 0.1 over
    frames 10..30 (held), browDown* stay at 0.2; gaze waves. The output holds frame 10's pose on frames 10..16
    and winds up on it: browDown* up by 0.25 at frame 13, browInnerUp and browOuterUp* down by 0.05 there."""
    u = np.arange(frames, dtype=float)
    ramp = np.clip((u - 10) / 20, 0.0, 1.0)
    x_f = np.zeros((frames, 6))
    x_f[:, 0:2] = 0.2
    x_f[:, 2:5] = 0.1 + 0.6 * ramp[:, None]
    x_f[:, 5] = 0.3 + 0.1 * np.sin(u / 3)
    y = x_f.copy()
    bump = np.array([0.0, 0.5, 0.8, 1.0, 0.8, 0.5, 0.0])  # frames 10..16, on the pose held at 10
    y[10:17, :5] = x_f[10, :5]  # gaze takes no part
    y[10:17, 0:2] += 0.25 * bump[:, None]
    y[10:17, 2:5] -= 0.05 * bump[:, None]
    return x_f, y


def test_a_brow_raise_wound_up_with_brows_down_is_measured_from_the_channels():
    x_f, y = brows_take()
    names = [*BROWS, "eyeLookUpLeft"]
    # The region's axis: browInnerUp and browOuterUp* against browDown*, u = (-1, -1, 1, 1, 1) / sqrt(5).
    axis = 5 * np.array([-1, -1, 1, 1, 1, 0]) / math.sqrt(5)
    label = np.array([0, 0, 0, 0, 0, -1])
    w0 = x_f[0]
    g = quality.weight_graphs(x_f, w0, axis, label, 1)
    h = quality.weight_graphs(y, w0, axis, label, 1)
    t = quality.Target(0, 10.0, 16.0, 30.0, 30.0, 10.0)
    inside = np.array([True] * 5 + [False])
    exprs = [{"component": 0, "sign": 1, "start": 10.0, "peak": 30.0, "value": float(g[30, 0])}]
    m = quality.weight_metrics(
        x_f,
        y,
        x_f,
        g,
        h,
        [t] * 3,
        [(10.0, 30.0)] * 3,
        [[0]] * 3,
        [np.arange(5)],
        ["brows"],
        names,
        inside,
        exprs,
        np.abs(g).max(axis=0),
        0.3,
        10.0,
    )
    # G rises by 3 * 0.6 / sqrt(5); at frame 13 the wind-up is -(2 * 0.25 + 3 * 0.05) / sqrt(5) from rest.
    assert m["reach"] == pytest.approx(0.65 / 1.8)
    assert (m["opposite"], m["peak_kept"], m["still"], m["in_range"], m["targets"]) == (1.0, 1.0, 1.0, 0, 3)
    assert m["retimed"] == pytest.approx(6 / 60)  # frames 11..16 (16 holds frame 10's pose)
    fig = m["per_target"][0]
    assert fig["regions_moved"] == ["brows"] and fig["region"] == "brows"
    assert fig["antagonists"]["text"] == "browInnerUp, browOuterUpLeft/Right up; wind-up browDownLeft/Right up"
    assert fig["inner_fall"] == 0.0 and fig["half_delay"] == 0
    assert m["antagonists"] == {
        "brows": {
            "targets": 3,
            "expression": {"browInnerUp up": 3, "browOuterUpLeft/Right up": 3},
            "windup": {"browDownLeft/Right up": 3},
        }
    }
    verdict = quality.weight_goals(m)
    assert set(verdict) == {k for k, _ in quality.WEIGHT_GOALS}
    assert verdict["in_range"] and verdict["still"] and verdict["opposite"] and verdict["reach"]


def test_a_region_that_takes_no_part_and_moves_is_not_still_and_a_weight_below_zero_is_out_of_range():
    x_f, y = brows_take()
    names = [*BROWS, "eyeLookUpLeft"]
    axis = 5 * np.array([-1, -1, 1, 1, 1, 0]) / math.sqrt(5)
    label = np.array([0, 0, 0, 0, 0, -1])
    y[20, 5] += 0.01  # gaze moves inside the window [10, 30]: it takes no part
    y[40, 5] += 0.01  # outside every window: re-timed, but not a locality fault of this target
    y[12, 2] = -0.02  # browInnerUp below 0
    g = quality.weight_graphs(x_f, x_f[0], axis, label, 1)
    h = quality.weight_graphs(y, x_f[0], axis, label, 1)
    t = quality.Target(0, 10.0, 16.0, 30.0, 30.0, 10.0)
    m = quality.weight_metrics(
        x_f,
        y,
        x_f,
        g,
        h,
        [t],
        [(10.0, 30.0)],
        [[0]],
        [np.arange(5)],
        ["brows"],
        names,
        np.array([True] * 5 + [False]),
        [],
        np.ones(1),
        0.3,
        10.0,
    )
    assert m["still"] == 0.0 and m["per_target"][0]["regions_moved"] == ["brows", "none"]
    assert (m["in_range"], m["worst_outside"]) == (1, pytest.approx(0.02))
    verdict = quality.weight_goals(m)
    assert not verdict["still"] and not verdict["in_range"]
    assert verdict["targets"] and quality.not_applicable(m) == {"targets": "take under 8 s"}  # 6 s, one target


def test_a_window_over_two_expressions_and_a_participant_that_pre_plays_its_expression():
    # g rises to 1 at frame 10, falls back to 0.4 at 20, rises to 1.2 at 30: the fall is 0.6 of a rise of 1.2.
    u = np.arange(40, dtype=float)
    g = np.interp(u, [0, 10, 20, 30, 39], [0.0, 1.0, 0.4, 1.2, 1.2])
    h = np.interp(u, [0, 5, 25, 30, 39], [0.0, -0.2, 0.6, 1.2, 1.2])  # reaches 0.6 at 25, the input at 6
    assert quality.window_shape(g, 0, 30, 1, 1.2) == {"inner_fall": pytest.approx(0.5)}
    f = quality.target_figures(g[:, None], h[:, None], quality.Target(0, 0.0, 5.0, 30.0, 30.0, 0.0))
    assert (f.rise, f.half_delay) == (pytest.approx(1.2), 25 - 6)  # the half rise, 0.6: frame 6 in, 25 out
    # A participant rising by 0.5 by frame 30 reaches 0.4 in the output's wind-up [0, 5] while its input has 0.1.
    g_q = np.interp(u, [0, 5, 30, 39], [0.0, 0.1, 0.5, 0.5])
    h_q = np.interp(u, [0, 5, 30, 39], [0.0, 0.4, 0.5, 0.5])
    lead = quality.participant_lead(g_q, h_q, 0, 5, 30)
    assert lead == {"output": pytest.approx(0.8), "input": pytest.approx(0.2)}
    assert quality.ahead(lead) and not quality.ahead({"output": 0.8, "input": 0.7})


def synthetic_weight_take(path: Path) -> None:
    """A weights .npz at 30 fps: brows up and down, a smile and a pucker, a blink, each a few times. As in real
    capture, an expression relaxes its antagonists (browDown* rest at 0.2 and fall to 0 while the brows rise), so
    each region's axis contrasts them and both signs of expression exist."""
    from tests.test_regions import bump

    frames = 900
    names = [*BROWS, "eyeBlinkLeft", "mouthSmileLeft", "mouthSmileRight", "mouthPucker", "eyeLookUpLeft"]
    w = np.zeros((frames, len(names)))
    up = bump(frames, 60, 40, 1.0) + bump(frames, 420, 45, 0.9) + bump(frames, 720, 40, 0.8)
    down = bump(frames, 250, 40, 1.0) + bump(frames, 560, 40, 0.9)
    w[:, 0] = w[:, 1] = 0.2 + 0.6 * down - 0.2 * up
    w[:, 2] = 0.2 + 0.6 * up - 0.2 * down
    w[:, 3] = w[:, 4] = 0.2 + 0.5 * up - 0.2 * down
    w[:, 5] = bump(frames, 150, 6, 0.9) + bump(frames, 500, 6, 0.9)
    smile = bump(frames, 120, 50, 1.0) + bump(frames, 480, 50, 0.9) + bump(frames, 800, 40, 0.8)
    pucker = bump(frames, 320, 45, 1.0) + bump(frames, 640, 45, 0.9)
    w[:, 6] = w[:, 7] = 0.2 + 0.6 * smile - 0.2 * pucker
    w[:, 8] = 0.2 + 0.6 * pucker - 0.2 * smile
    w[:, 9] = 0.3 + 0.1 * np.sin(np.arange(frames) / 11.0)
    np.savez(path, weights=w, names=np.array(names), fps=30.0)


def test_main_measures_a_weight_take_in_weight_space(tmp_path, capsys):
    take = tmp_path / "weights.npz"
    synthetic_weight_take(take)
    out = tmp_path / "q.json"
    assert quality.main([str(take), "--json", str(out), "--markdown"]) == 0
    text = capsys.readouterr().out
    assert "blendshape weights" in text and "refined antagonists:" in text and "others still" in text
    row = json.loads(out.read_text())["rows"][0]
    assert row["kind"] == "weights" and row["stabilize"] == []
    for method in ("paper", "refined"):
        m = row["methods"][method]
        assert "error" not in m, m.get("error")
        assert set(m["goals"]) == {k for k, _ in quality.WEIGHT_GOALS}
        assert m["targets"] == len(m["per_target"]) > 0
        assert NEW_KEYS <= set(m) and m["not_applicable"] == {"aborted": quality.NO_LIVE}  # 30 s, a whole take
        assert {"half_in", "half_out", "half_delay", "source", "participants"} <= set(m["per_target"][0])
    refined = row["methods"]["refined"]
    assert refined["goals"]["opposite"] and refined["goals"]["in_range"] and refined["goals"]["still"]
    assert set(refined["antagonists"]) <= {"brows", "mouth", "left_eye"}


def test_the_default_takes_include_the_three_live_link_face_csvs_unstabilised():
    arkit = [(rel, refs) for rel, refs, _ in quality.DEFAULT_TAKES if rel.startswith("arkit/")]
    assert [rel for rel, _ in arkit] == [
        "arkit/MySlate_15_Vislabs_iPhone.csv",
        "arkit/SampleTest01.csv",
        "arkit/alex_rom_3.csv",
    ]
    assert all(refs == () for _, refs in arkit)


def test_a_weight_take_with_aborted_wind_ups_is_measured_on_the_others():
    # The bundled weight take through a One Euro model at 2 frames (67 ms at 30 fps) aborts a wind-up; it is
    # no targets, and each figure is of the others (the weight figures once zipped every window with the targets).
    from offline import read_take
    from offline.filtering import FilterSpec
    from stream.weight_demo import weight_sample_path
    from tools.quality import run_weights

    out, res = run_weights(read_take(weight_sample_path()), "refined", 2, FilterSpec("oneeuro"))
    aborted = [p for p in res.plans if p.aborted is not None]
    assert aborted and out["aborted"] == len(aborted)
    assert out["targets"] == len(res.plans) - len(aborted) == len(out["per_target"])
    assert out["aborted_share"] == pytest.approx(len(aborted) / len(res.plans))
