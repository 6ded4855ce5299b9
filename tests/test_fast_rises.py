"""Fast rises, swings and antagonists: the refined method where short takes from rest need it.

Expectations are derived by hand here (the release's curve written out, graphs built sample by sample, a region's
axis from its definition), never from what the code printed before.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import offline
from offline.blend.release import Release
from offline.filtering import FilterSpec
from offline.graph.segments import Expression
from offline.regions import CLEAR_SHARE, with_antagonists
from offline.rise import ArrayView, holds, onset
from offline.settings import Refinements

FPS = 60.0
RF = Refinements()


def expression(start: float, peak: float, value: float, end: float, c: int = 0) -> Expression:
    return Expression(c, int(math.copysign(1, value)), start, end, peak, value, end - start, True)


# --- the release without re-timing ----------------------------------------------------------------------------


def test_a_lead_window_keeps_time_and_is_c1_at_its_joints():
    w = Release(10.0, 19.0, 31.0, 0.5, retimed=False)
    for u in (8.0, 10.0, 12.5, 19.0, 25.0, 31.0, 40.0):
        assert w.at(u)[0] == u  # never re-timed
    # e: sin^2 on the lead, the smoothstep's complement on the rise, written out here.
    for u in np.linspace(10.0, 31.0, 43):
        x = (u - 10.0) / 9.0
        p = (u - 19.0) / 12.0
        want = math.sin(0.5 * math.pi * x) ** 2 if u <= 19.0 else 1.0 - (3 * p**2 - 2 * p**3)
        assert w.at(float(u))[1] == pytest.approx(want, abs=1e-12)
    h = 1e-6
    e = lambda u: w.at(u)[1]  # noqa: E731
    assert e(10.0) == e(31.0) == 0.0 and e(19.0) == 1.0
    for joint in (10.0, 19.0, 31.0):  # e' on both sides of each joint
        assert abs(e(joint + h) - e(joint)) / h < 1e-4 and abs(e(joint) - e(joint - h)) / h < 1e-4
    # max |e''|: pi^2 / (2 * 9^2) on the lead, 6 / 12^2 on the release.
    assert w.curvature() == pytest.approx(max(math.pi**2 / 162.0, 6.0 / 144.0))
    assert Release(10.0, 19.0, 31.0, 0.5).curvature() == pytest.approx(math.pi**2 / 162.0)


# --- which fast rises are eligible ----------------------------------------------------------------------------


def step_graph(rise_frames: int, hold_frames: int, frames: int = 200, start: int = 60) -> np.ndarray:
    """Rest, a linear rise of ``rise_frames`` to 1, held ``hold_frames``, then back to rest at once."""
    g = np.zeros(frames)
    g[start : start + rise_frames + 1] = np.linspace(0.0, 1.0, rise_frames + 1)
    g[start + rise_frames : start + rise_frames + hold_frames] = 1.0
    return g


def four_points(g: np.ndarray) -> tuple[np.ndarray, offline.Result]:
    """Four points along x moving together by ``g`` (T,) (scaled 1, 0.8, 0.6, 0.4), unfiltered, and the refined
    method's result on them."""
    base = np.stack([np.arange(4.0), np.zeros(4), np.zeros(4)], axis=1)
    x = np.repeat(base[None], g.size, axis=0)
    x[:, :, 0] += g[:, None] * np.array([1.0, 0.8, 0.6, 0.4])
    return x, offline.anticipate(offline.Take(x, FPS), method="refined", filter=FilterSpec(kind="none"))


def test_a_fast_rise_holds_when_it_stays_above_half_its_rise_for_the_hold():
    hold = math.floor(RF.fast_hold_s * FPS)  # 9 frames at 60 fps
    for held, want in ((hold + 1, True), (hold - 2, False)):
        g = step_graph(6, held)[:, None]
        end = 60 + 6 + held + 0.5
        x = expression(60.5, 66.0, 1.0, end)
        assert holds(ArrayView(g), x, 66.0, 1.0, 0.0, FPS, RF) is want, held


def test_a_six_frame_rise_that_holds_is_a_target_and_a_blink_is_not():
    # Four points along x moving together: a 0.1 s rise held 0.5 s (and a dip before, for the bank), then a
    # blink-like rise of the same speed that falls straight back.
    frames = 400
    g = step_graph(6, 30, frames, 100) + step_graph(6, 2, frames, 260) - 0.6 * step_graph(20, 30, frames, 10)
    x, res = four_points(g)
    plans = [p for p in res.plans if 99 <= p.trigger.expression.start <= 106]
    assert len(plans) == 1, (res.report["targets"], res.report["skipped"])
    assert not any(255 <= p.trigger.expression.start <= 270 for p in res.plans)
    w, rise = plans[0].window, plans[0].rise
    assert rise.fast and not w.retimed
    assert w.anticipation_end == rise.onset and w.onset <= rise.onset - 2  # the wind-up comes before the onset
    # The action keeps its time: the output equals the input from the key pose on, and before the window.
    y = res.positions
    after = np.arange(math.ceil(w.peak), 250)
    np.testing.assert_array_equal(y[after], x[after])
    before = np.arange(60, math.floor(w.onset) + 1)
    np.testing.assert_array_equal(y[before], x[before])


def creep_then_snap(frames: int = 420) -> np.ndarray:
    """Rest to 60, a slow creep to 0.3 by 120 (0.005 a frame), still at 0.3 to 150, a 10-frame smoothstep snap to 1.0,
    held to 220, a slow return to rest by 280, and a dip to -0.6 later (an opposite expression for the bank)."""
    t = np.arange(frames, dtype=np.float64)
    g = np.interp(t, [0, 60, 120, 150], [0.0, 0.0, 0.3, 0.3])
    y = np.clip((t - 150) / 10.0, 0, 1)
    g = np.where(t >= 150, 0.3 + 0.7 * y**2 * (3 - 2 * y), g)
    g = np.where(t >= 220, np.interp(t, [220, 280], [1.0, 0.0]), g)
    return g - 0.6 * step_graph(20, 30, frames, 320)


def test_a_rise_that_creeps_to_a_plateau_and_snaps_is_wound_up_before_the_snap():
    # S2: the wind-up comes before the action the eye sees, the snap at 150, not before the creep that leaves the
    # band at about 65; the creep plays as it is. Derived by hand: the snap's fastest speed is 0.7 * 1.5 / 10 =
    # 0.105 a frame; numpy.gradient at 150 is 0.7 * smoothstep(0.1) / 2 = 0.0098, under onset_speed (0.1) of it,
    # and at 151 it is 0.7 * smoothstep(0.2) / 2 = 0.036: the snap starts at 150. The plateau before it is still,
    # so the lead is the whole of --lead (0.15 s, 9 frames): [141, 150].
    frames = 420
    g = creep_then_snap(frames)
    x, res = four_points(g)
    plans = [p for p in res.plans if 60 <= p.trigger.expression.start <= 150]
    assert len(plans) == 1, (res.report["targets"], res.report["skipped"])
    w = plans[0].window
    assert not w.retimed
    assert (w.onset, w.anticipation_end) == (141.0, 150.0)
    y = res.positions
    np.testing.assert_array_equal(y[:141], x[:141])  # the creep and the plateau's start are the input's
    assert np.all(y[143:150, 0, 0] < x[143:150, 0, 0])  # the wind-up goes against the rise
    after = np.arange(math.ceil(w.peak), 300)
    np.testing.assert_array_equal(y[after], x[after])  # and the key pose on is the input's


def test_a_lead_is_released_by_the_half_rise_or_one_and_a_half_leads_not_at_a_far_key_pose():
    # A fast start (0 to 0.5 in 6 frames from 100) that goes on at 0.3 of that speed to 1.0 (20 frames more): the
    # key pose is late (no knee: the speed never falls under a quarter of the fastest before the top), the half
    # rise early. By hand: numpy.gradient at 100 is 0.042 (over onset_speed of 0.083) and 0 at 99, so o = 99; the
    # rest before it gives the whole lead of 9 frames (0.15 s); the half rise comes at 106, before 99 + 1.5 * 9, so
    # the release ends at 112.5 and the rest of the rise plays as it is.
    frames = 400
    t = np.arange(frames, dtype=np.float64)
    g = np.interp(t, [0, 100, 106, 126, 200, 260], [0.0, 0.0, 0.5, 1.0, 1.0, 0.0])
    g = g - 0.6 * step_graph(20, 30, frames, 300)
    x, res = four_points(g)
    plans = [p for p in res.plans if 95 <= p.trigger.expression.start <= 106]
    assert len(plans) == 1, (res.report["targets"], res.report["skipped"])
    w, rise = plans[0].window, plans[0].rise
    assert not w.retimed and (w.onset, w.anticipation_end) == (90.0, 99.0)
    assert rise.peak > 120 and w.peak == 112.5
    y = res.positions
    np.testing.assert_array_equal(y[113:200], x[113:200])  # caught up by 112.5: the rest of the rise is the input's
    assert np.all(y[92:99, 0, 0] < x[92:99, 0, 0])  # the wind-up goes against the rise


def test_a_re_timed_rise_already_moving_at_its_onset_is_skipped_as_moving():
    # A take that opens in motion: a ramp from frame 0 to 1.0 at frame 40 has no sample at rest before it, so R2's
    # onset is a sample moving at the ramp's full speed; the re-timing's hold would stop the face there. The same
    # ramp after 20 frames at rest starts at rest and is planned from there.
    from types import SimpleNamespace

    from offline.refined import onset_of

    delta = 0.05
    planner = SimpleNamespace(rf=RF, reserved=[], forgotten=-math.inf, delta=np.array([delta]), fps=FPS)
    for rest, want_moving in ((0, True), (20, False)):
        t = np.arange(120, dtype=np.float64)
        g = np.interp(t, [rest, rest + 40], [0.0, 1.0])
        view = ArrayView(g[:, None])
        s = float(np.flatnonzero(g > delta)[0]) - 0.5
        peak = float(rest + 38)
        trig = SimpleNamespace(
            component=0, expression=expression(s, peak, 1.0, 100.0), peak=peak, value=1.0, fast=False, known=True
        )
        got = onset_of(planner, trig, SimpleNamespace(k=0, view=view))
        if want_moving:
            assert got == "moving"
        else:
            # numpy.gradient at the ramp's first frame is half its speed (over onset_speed of it), one before it 0.
            assert got == (rest - 1, 0.0, 0.0)


def test_a_component_that_blinks_inside_a_re_timed_window_takes_no_part_in_it():
    # R3's participants with the trigger levels (a re-timed window): an ineligible expression reaching its level
    # that starts and is keyed inside (o, t_p] keeps its component out (the warp would compress the blink); one
    # under the level, or one that began before o, does not; a lead window (no levels) keeps every component.
    from types import SimpleNamespace

    from offline.refined import participants

    def rise(c, start, peak, value, eligible):
        return SimpleNamespace(
            component=c,
            expression=expression(start, peak, value, peak + 5.0, c),
            peak=peak,
            value=value,
            eligible=eligible,
        )

    trig = rise(0, 20.0, 100.0, 1.0, True)
    o = 10
    others = [
        [trig],
        [rise(1, 40.0, 90.0, 0.5, True)],  # takes part, no blink
        [rise(2, 30.0, 95.0, 0.5, True), rise(2, 60.0, 63.0, -0.4, False)],  # blinks inside the window
        [rise(3, 30.0, 95.0, 0.5, True), rise(3, 60.0, 63.0, -0.05, False)],  # a twitch under its level
        [rise(4, 30.0, 95.0, 0.5, True), rise(4, 5.0, 8.0, -0.4, False)],  # blinked before o
    ]
    level = np.full(5, 0.1)
    assert sorted(participants(trig, o, others, level)) == [0, 1, 3, 4]
    assert sorted(participants(trig, o, others)) == [0, 1, 2, 3, 4]


# --- a swing's onset ------------------------------------------------------------------------------------------


def test_a_swing_starts_at_its_turning_point_on_the_other_side():
    # The graph rests at -0.7 (an opposite expression), turns at frame 50, and swings up through 0 to 1.
    t = np.arange(120, dtype=np.float64)
    y = np.clip((t - 50) / 12.0, 0, 1)
    g = -0.7 + 1.7 * y**2 * (3 - 2 * y)  # a smoothstep from the turning point
    view = ArrayView(g[:, None])
    delta = 0.05
    s = float(np.flatnonzero(g > delta)[0]) - 0.5  # the crossing out of the band, between samples
    o = onset(view, 0, s, 62.0, delta, FPS, RF)
    # The latest sample at most onset_speed of the fastest, back on the other side: computed here.
    v = np.abs(np.gradient(g))
    v_max = v[math.ceil(s) : 63].max()
    slow = [f for f in range(max(0, math.ceil(s - RF.onset_max_s * FPS)), math.floor(s) + 1) if v[f] <= 0.1 * v_max]
    assert o == slow[-1] and 49 <= o <= 52


def test_a_swing_decided_in_the_band_is_late_only_past_a_quarter_of_its_rise_from_the_far_edge():
    # The same swing decided late (R8: the window starts at k): its rise counts from the band's far edge, -delta,
    # to G(t_p) = 1, as its size does; leaving -0.7 is not the action. Planner and context as the rule reads them.
    from types import SimpleNamespace

    from offline.refined import onset_of

    t = np.arange(120, dtype=np.float64)
    y = np.clip((t - 50) / 12.0, 0, 1)
    g = -0.7 + 1.7 * y**2 * (3 - 2 * y)
    view = ArrayView(g[:, None])
    delta = 0.05
    s = float(np.flatnonzero(g > delta)[0]) - 0.5
    planner = SimpleNamespace(rf=RF, reserved=[], forgotten=-math.inf, delta=np.array([delta]), fps=FPS)
    trig = SimpleNamespace(
        component=0, expression=expression(s, 62.0, 1.0, 90.0), peak=62.0, value=1.0, fast=False, known=False
    )
    o = onset(view, 0, s, 62.0, delta, FPS, RF)
    for k in range(o + 1, 62):
        covered = (g[k] + delta) / (1.0 + delta)  # from the far edge
        got = onset_of(planner, trig, SimpleNamespace(k=k, view=view))
        if covered > RF.late_fraction:
            assert got == "late", k
        else:
            assert got == (k, g[k], 0.0), k
    # Measured from the turning point (-0.7), frames inside the band would all be late: the first one in is not.
    k_in = math.ceil(s) - 1  # the last sample before the crossing, inside the band
    assert (g[k_in] + 0.7) / 1.7 > RF.late_fraction
    assert onset_of(planner, trig, SimpleNamespace(k=k_in, view=view)) != "late"


# --- antagonists on a region's axis ---------------------------------------------------------------------------


def test_antagonists_the_take_left_at_zero_get_the_table_sign_and_the_typical_size():
    names = ["mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthPucker", "mouthLeft"]
    u = np.array([0.7, 0.7, 0.0, 0.01, 0.14])
    u = u / np.linalg.norm(u)
    out = with_antagonists(u, names, "mouth")
    clear = np.abs(u) >= CLEAR_SHARE * np.abs(u).max()  # smiles and mouthLeft
    typical = np.median(np.abs(u[clear]))
    want = u.copy()
    want[2] = want[3] = -typical  # the frown and the pucker against the smiles
    want /= np.linalg.norm(want)
    np.testing.assert_allclose(out, want, rtol=0, atol=1e-15)
    assert out[4] == pytest.approx(u[4] / np.linalg.norm(np.r_[u[:2], -typical, -typical, u[4]]))  # sideways: kept
    # A coefficient the take gave clearly stands, whatever its sign.
    u2 = np.array([0.6, 0.6, 0.3, 0.0, 0.1])
    out2 = with_antagonists(u2 / np.linalg.norm(u2), names, "mouth")
    assert out2[2] > 0 and out2[3] < 0
    # A region out of the table is left as it is.
    np.testing.assert_array_equal(with_antagonists(u, names, "tongue"), u)


def test_an_antagonist_file_replaces_a_regions_entry_or_takes_it_out():
    from offline.regions import ANTAGONISTS, antagonist_table, parse_antagonists

    names = ["mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthPucker", "mouthLeft"]
    u = np.array([0.7, 0.7, 0.0, 0.01, 0.14])
    u = u / np.linalg.norm(u)
    # The pucker only against the smiles: the frown, left at 0 and out of the file's table, stays at 0.
    own = antagonist_table(parse_antagonists({"mouth": [["mouthSmile"], ["mouthPucker"]]}, "f.json"))
    out = with_antagonists(u, names, "mouth", own)
    typical = np.median(np.abs(u[np.abs(u) >= CLEAR_SHARE * np.abs(u).max()]))
    want = u.copy()
    want[3] = -typical
    np.testing.assert_allclose(out, want / np.linalg.norm(want), rtol=0, atol=1e-15)
    gone = antagonist_table(parse_antagonists({"mouth": None, "brows": [[], []]}, "f.json"))
    assert "mouth" not in gone and "brows" not in gone and gone["left_eye"] == ANTAGONISTS["left_eye"]
    np.testing.assert_array_equal(with_antagonists(u, names, "mouth", gone), u)
    assert antagonist_table(None) == ANTAGONISTS


@pytest.mark.parametrize(
    "data, message",
    [
        ([["mouthSmile"], ["mouthFrown"]], "a JSON object of regions"),
        ({"mouht": None}, "'mouht' is no region"),
        ({"jaw": [["jawOpen"], ["mouthClose"]]}, "'jaw' is no region"),
        ({"mouth": [["mouthSmile"]]}, "two lists of channel name prefixes"),
        ({"mouth": [["mouthSmile"], [3]]}, "two lists of channel name prefixes"),
        ({"mouth": [["mouthSmile", "mouthFrown"], ["mouthFrown"]]}, "'mouthFrown' on both sides"),
    ],
)
def test_a_wrong_antagonist_table_is_one_line_naming_the_file(data, message):
    from offline.regions import parse_antagonists

    with pytest.raises(ValueError, match=message) as err:
        parse_antagonists(data, "take_table.json")
    assert str(err.value).startswith("take_table.json: ") and "\n" not in str(err.value)


def test_a_model_learned_with_an_antagonist_file_keeps_it_and_its_mouth_axis_is_the_takes_own(tmp_path):
    import json

    from offline import read_take
    from offline.model import Model
    from offline.regions import read_antagonists
    from stream.cli import main
    from stream.weight_demo import weight_sample_path

    table = tmp_path / "table.json"
    table.write_text(json.dumps({"mouth": None}))
    model_path = tmp_path / "m.npz"
    assert main(["calibrate", str(weight_sample_path()), "-o", str(model_path), "--filter", "mrf", "-q"]) == 0
    default = Model.load(model_path)
    assert (
        main(
            [
                "calibrate",
                str(weight_sample_path()),
                "-o",
                str(model_path),
                "--filter",
                "mrf",
                "--antagonists",
                str(table),
                "-q",
            ]
        )
        == 0
    )
    model = Model.load(model_path)
    assert model.settings.antagonists == read_antagonists(str(table)) == (("mouth", (), ()),)
    # A second path: the default table with the mouth taken out by hand gives the same axes.
    import offline.regions as regions

    take = read_take(weight_sample_path())
    saved = regions.ANTAGONISTS.pop("mouth")
    try:
        by_hand = offline.learn(take)
    finally:
        regions.ANTAGONISTS["mouth"] = saved
    np.testing.assert_allclose(model.axis, by_hand.axis, rtol=0, atol=1e-12)
    assert not np.allclose(model.axis, default.axis)  # the table moved the mouth's axis on this take


def test_an_estimated_rise_reads_its_extreme_from_the_window_onset_on():
    from dataclasses import replace

    from offline.rise import Rise

    x = expression(10.5, 30.0, 1.0, 60.0)
    known = Rise(x, 25.0, 0.95, 8, 0.0, 1.0, True, True, 25.0)
    assert known.extreme_from(40.0) == 25.0  # a known key pose is read where it is
    estimated = replace(known, known=False, mirror_time=18.0)
    assert estimated.extreme_from(12.0) == 18.0
    assert estimated.extreme_from(21.0) == 21.0  # never before the window's onset


def test_an_antagonist_file_that_is_no_table_or_for_a_marker_take_is_one_line(tmp_path):
    from offline.options import sample_path
    from offline.regions import read_antagonists
    from stream.cli import main

    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000)
    with pytest.raises(ValueError, match="deep.json: JSON nested 100000 levels deep"):
        read_antagonists(str(deep))
    with pytest.raises(ValueError, match="no such antagonist file"):
        read_antagonists(str(tmp_path / "missing.json"))
    table = tmp_path / "t.json"
    table.write_text('{"jaw": [[], []], "mouth": null}')
    assert read_antagonists(str(table)) == (("jaw", (), ()), ("mouth", (), ()))
    model = tmp_path / "m.npz"
    assert main(["calibrate", str(sample_path()), "-o", str(model), "--antagonists", str(table), "-q"]) == 2
    assert not model.exists()


def test_a_fast_rises_lead_may_be_the_performers_own_counter_motion_beyond_the_band():
    """Before a fast rise from frame 20 to 0.66 the graph falls from 0.07 to 0.02 over frames 14-20 (beyond the
    band of 0.03 on the rise's side, against the expression, under a tenth of the rise above G(o)): the lead may lie
    there. Held at 0.07 instead (beyond the band, not moving against it), it may not."""
    from types import SimpleNamespace

    from offline.refined import LEAD_ABOVE, MIN_LEAD, lead_of
    from offline.rise import Rise

    def lead(before: np.ndarray) -> object:
        g = np.zeros(60)
        g[12:21] = before
        g[21:27] = np.linspace(0.15, 0.66, 6)
        g[27:] = 0.66
        view = ArrayView(g[:, None])
        x = expression(20.5, 27.0, 0.66, 50.0)
        trig = Rise(x, 27.0, 0.66, 20, float(g[20]), 1.0, True, True, 27.0, True)
        planner = SimpleNamespace(rf=RF, fps=FPS, delta=np.array([0.03]))
        return lead_of(planner, trig, SimpleNamespace(view=view, k=0), 20, float(g[20]), -math.inf)

    falling = np.array([0.07, 0.07, 0.07, 0.065, 0.055, 0.045, 0.035, 0.025, 0.02])  # frames 12..20
    assert 0.07 - 0.02 < LEAD_ABOVE * (0.66 - 0.02)
    got = lead(falling)
    # frames 14..20 qualify (from 14 the steps fall); the lead is at most lead_s long
    assert got == (20, 0.02, min(6.0, math.floor(RF.lead_s * FPS)))
    held = np.array([0.07] * 8 + [0.02])
    assert lead(held) == "inside_window" and 1 < MIN_LEAD  # only [19, 20]: one frame
    # Falling from 0.3, the counter-motion counts only from where it is under a tenth of the rise above G(o):
    # 0.02 + 0.064; frames 18 (0.08) to 20.
    high = np.array([0.3, 0.28, 0.25, 0.2, 0.16, 0.12, 0.08, 0.05, 0.02])
    assert high[5] - 0.02 > LEAD_ABOVE * (0.66 - 0.02) >= high[6] - 0.02
    assert lead(high) == (20, 0.02, 2.0)


def swing(steps: list[float]) -> tuple[ArrayView, float, np.ndarray]:
    """A swing from -1.3 (the opposite expression) taking ``steps`` from frame 20, held after them: its graph, where
    it crosses the band's edge at +0.1, and its speeds."""
    g = np.full(60, -1.3)
    g[20 : 20 + len(steps)] = -1.3 + np.cumsum(steps)
    g[20 + len(steps) :] = g[19 + len(steps)]
    f = int(np.flatnonzero(g > 0.1)[0])
    return ArrayView(g[:, None]), f - 1 + (0.1 - g[f - 1]) / (g[f] - g[f - 1]), np.abs(np.gradient(g))


def test_a_swing_that_leaves_the_other_side_slowly_starts_at_the_slowest_frame_of_r2s_search():
    """A swing that leaves the other side speeding up and crosses the band's edge at 28.4: at 10 fps R2 searches
    back 0.5 s, to frame 24, where it already moves at 0.11 a frame, over a tenth of its fastest (0.7) but under
    R10's moving share (a quarter): its onset is that slowest frame. A swing that moves at 0.37 of its fastest
    there has none (R10 would read it as moving)."""
    view, crossing, speeds = swing([0.02, 0.04, 0.06, 0.08, 0.1, 0.12, 0.14, 0.2, 0.3, 0.9, 0.5, 0.05])
    search = speeds[24 : math.floor(crossing) + 1]
    assert RF.onset_speed * speeds.max() < search.min() <= RF.moving_ratio * speeds.max() and search.argmin() == 0
    assert onset(view, 0, crossing, 32.0, 0.1, 10.0, RF) == 24
    view, crossing, speeds = swing([0.02, 0.04, 0.08, 0.12, 0.16, 0.2, 0.24, 0.28, 0.32, 0.44, 0.25, 0.05])
    lo = math.ceil(crossing - 5.0)
    assert speeds[lo : math.floor(crossing) + 1].min() > RF.moving_ratio * speeds.max()
    assert onset(view, 0, crossing, 32.0, 0.1, 10.0, RF) is None


def test_a_fast_rise_keyed_at_its_knee_is_re_timed_from_the_end_of_a_counter_motion_but_not_when_moving_on():
    """At 30 fps a rise from frame 26 arrives at 0.64 by frame 31 (its knee, 5 frames: under R1's shortest rise of
    7.5) and goes on slowly to 0.95 at 36 (its whole rise, 10 frames, lasts it). Before it the face falls from 0.2
    to 0.03 (its own counter-motion, too high for a lead): numpy.gradient at 26 is (0.05 - 0.10) / 2 < 0, against
    the expression, so holding 26 stops nothing and the rise is re-timed. Rising into 26 instead (0.0, 0.03, 0.05:
    +0.025 a frame, over a tenth of its fastest, 0.17) it is already moving there and is not."""
    from types import SimpleNamespace

    from offline.refined import knee_retimed
    from offline.rise import Rise

    def retimed(before: list[float]) -> bool:
        g = np.zeros(60)
        g[20:26] = before
        g[26:37] = [0.03, 0.05, 0.2, 0.37, 0.52, 0.6, 0.64, 0.73, 0.82, 0.9, 0.95]
        g[37:] = 0.95
        view = ArrayView(g[:, None])
        x = expression(26.5, 36.0, 0.95, 59.0)
        trig = Rise(x, 31.0, 0.64, 26, 0.03, 0.61, True, True, 31.0, True)
        return knee_retimed(SimpleNamespace(rf=RF, fps=30.0), trig, view, 26)

    assert 36 - 26 >= RF.min_rise_s * 30.0 > 31 - 26
    assert retimed([0.2, 0.18, 0.16, 0.14, 0.12, 0.1])
    assert not retimed([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
