"""B1-B2: blendshape takes through both methods, offline and in the stream (offline/regions.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import offline
from offline.blendshapes import ARKIT_NAMES, REGIONS
from offline.errors import TakeError
from offline.gaps import hold_missing
from offline.model import Model
from offline.regions import channel_bounds, project_on_axis
from offline.take import Take
from stream.processor import Processor

FPS = 60.0
BROWS = list(REGIONS["brows"])  # browDownLeft, browDownRight, browInnerUp, browOuterUpLeft, browOuterUpRight
JAW = list(REGIONS["jaw"])  # jawForward, jawLeft, jawRight, jawOpen
V_BROWS = np.array([-1.0, -1.0, 2.0, 1.0, 1.0]) / math.sqrt(8.0)  # largest coordinate positive
V_JAW = np.array([0.0, 0.0, 0.0, 1.0])


def weight_take(w: np.ndarray, names: list[str]) -> Take:
    pos = np.zeros(w.shape + (3,))
    pos[:, :, 0] = w
    pos[~np.isfinite(w)] = np.nan
    return Take(pos, FPS, names, units="weight", meta={"kind": "weights"})


def bump(frames: int, start: float, length: float, amp: float) -> np.ndarray:
    t = np.arange(frames, dtype=np.float64)
    x = np.clip((t - start) / length, 0.0, 1.0)
    return amp * np.sin(np.pi * x) ** 2


def brows_and_jaw(frames: int = 900) -> tuple[np.ndarray, list[str]]:
    """Brows raised and lowered along V_BROWS (both signs), the jaw opening a little; gaze wandering."""
    s = (
        bump(frames, 100, 60, 0.4)
        - bump(frames, 260, 50, 0.3)
        + bump(frames, 420, 70, 0.5)
        - bump(frames, 600, 60, 0.35)
        + bump(frames, 760, 60, 0.45)
    )
    j = bump(frames, 180, 40, 0.2) + bump(frames, 500, 40, 0.15) + bump(frames, 680, 50, 0.2)
    names = BROWS + JAW + ["eyeLookUpLeft"]
    w = np.zeros((frames, len(names)))
    w[:, :5] = 0.5 + s[:, None] * V_BROWS
    w[:, 5:9] = 0.1 + j[:, None] * V_JAW
    w[:, 9] = 0.3 + 0.2 * np.sin(np.arange(frames) / 17.0)
    return w, names


def test_each_region_is_one_component_along_its_principal_axis():
    w, names = brows_and_jaw()
    res = offline.anticipate(weight_take(w, names))
    m = res.model
    assert m.components == 2
    brows, jaw = np.arange(5), np.arange(5, 9)
    # Components in decreasing m: the brows move more than the jaw.
    assert (m.label[brows] == 0).all() and (m.label[jaw] == 1).all() and m.label[9] == -1
    np.testing.assert_allclose(m.axis[brows, 0] / 5, V_BROWS, atol=1e-9)
    np.testing.assert_allclose(m.axis[jaw, 0] / 4, V_JAW, atol=1e-9)
    assert (m.axis[:, 1:] == 0).all()
    # G = u . D_r, computed here from the filtered take.
    x_f = res.analysis.x_f[:, :, 0]
    np.testing.assert_allclose(res.analysis.graphs[:, 0], (x_f[:, brows] - m.x0[brows, 0]) @ V_BROWS, atol=1e-12)
    np.testing.assert_allclose(res.analysis.graphs[:, 1], (x_f[:, jaw] - m.x0[jaw, 0]) @ V_JAW, atol=1e-12)


def test_the_axis_sign_makes_the_largest_coordinate_positive():
    w, names = brows_and_jaw()
    w[:, :5] = 1.0 - w[:, :5]  # the same motion along -V_BROWS, whose largest-magnitude coordinate is negative
    m = offline.learn(weight_take(w, names))
    np.testing.assert_allclose(m.axis[:5, 0] / 5, V_BROWS, atol=1e-9)


def test_refined_output_opposes_stays_in_bounds_and_leaves_other_regions_alone():
    w, names = brows_and_jaw()
    res = offline.anticipate(weight_take(w, names))
    m, y, x_f = res.model, res.positions[:, :, 0], res.analysis.x_f[:, :, 0]
    assert len(res.plans) >= 3
    for p in res.plans:
        c = p.trigger.expression.component
        idx = np.flatnonzero(m.label == c)
        u = m.axis[idx, 0] / idx.size
        o, a = p.window.onset, p.window.anticipation_end

        def g(frame: float, idx=idx, u=u) -> float:
            return float((y[round(frame), idx] - m.x0[idx, 0]) @ u)

        rise = p.rise_amplitude
        assert math.copysign(1.0, g(a) - g(o)) == -math.copysign(1.0, rise)
        # R5 without falloff: exactly the participating regions' channels move.
        assert set(np.flatnonzero(m.label >= 0)[np.isin(m.label[m.label >= 0], p.participants)]) == set(p.support)
        assert (p.weight == 1.0).all()
        other = np.setdiff1d(np.arange(len(names)), p.support)
        f = p.window.frames(len(y))
        np.testing.assert_array_equal(y[np.ix_(f, other)], x_f[np.ix_(f, other)])
    assert np.nanmin(y) >= 0.0 and (y <= np.maximum(1.0, np.nanmax(w, axis=0))).all()
    np.testing.assert_array_equal(y[:, 9], x_f[:, 9])  # gaze: never analysed, never moved


def test_clipping_holds_weights_inside_zero_and_the_calibration_maximum():
    w, names = brows_and_jaw()
    w[:, :5] = np.clip(0.02 + (w[:, :5] - 0.5) * 2.2, 0.0, None)  # near 0 at rest: a wind-up would go below 0
    for method in ("refined", "paper"):
        res = offline.anticipate(weight_take(w, names), method=method)
        y = res.positions[:, :, 0]
        upper = np.maximum(1.0, np.nanmax(w, axis=0))
        assert y.min() >= 0.0, method
        assert (y <= upper + 1e-15).all(), method
        np.testing.assert_array_equal(res.model.upper, upper)


def test_paper_method_keeps_channels_in_no_component_at_their_filtered_input():
    w, names = brows_and_jaw()
    res = offline.anticipate(weight_take(w, names), method="paper")
    assert res.plans
    np.testing.assert_array_equal(res.positions[:, 9, 0], res.analysis.x_f[:, 9, 0])


@pytest.mark.parametrize("method", ["refined", "paper"])
@pytest.mark.parametrize("lookahead", [6, 18, 60])
def test_stream_equals_offline_on_weights(method, lookahead):
    w, names = brows_and_jaw()
    w[[40, 41, 300, 301, 302], 2] = np.nan  # dropped samples: the live rule (hold) at a finite horizon
    take = weight_take(w, names)
    model = offline.learn(take, method=method)
    off = offline.anticipate(take, model, horizon=lookahead)
    proc = Processor(model, lookahead)
    out = np.concatenate([proc.push(take.positions), proc.close()])
    np.testing.assert_allclose(out, off.positions, rtol=0, atol=1e-12)


def test_counter_pose_projects_onto_the_region_axis():
    u = np.array([0.6, 0.8])
    axis = np.zeros((3, 3))
    axis[[0, 1], 0] = 2 * u  # the members' axes are d_r u
    delta = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    project_on_axis(delta, axis, np.array([0, 1]))
    np.testing.assert_allclose(delta[:, 0], [0.36, 0.48, 5.0])  # (u . (1, 0)) u; channel 2 is not a member


def test_channel_bounds_are_at_least_one():
    w = np.array([[0.2, 1.3, np.nan], [0.9, 0.1, np.nan]])
    np.testing.assert_array_equal(channel_bounds(w), [1.0, 1.3, 1.0])


def test_hold_missing_is_the_live_rule():
    w = np.array([[np.nan, 1.0], [2.0, np.nan], [np.nan, np.nan], [4.0, 5.0]])
    take = weight_take(np.zeros((4, 2)), ["jawOpen", "mouthClose"])
    model = offline.learn(
        weight_take(np.column_stack([bump(300, 50, 60, 0.6), bump(300, 150, 60, 0.4)]), ["jawOpen", "mouthClose"])
    )
    pos = take.positions.copy()
    pos[:, :, 0] = w
    pos[~np.isfinite(w)] = np.nan
    held = hold_missing(pos, model)[:, :, 0]
    np.testing.assert_array_equal(held, [[model.x0[0, 0], 1.0], [2.0, 1.0], [2.0, 1.0], [4.0, 5.0]])


def test_model_round_trip_keeps_units_and_bounds(tmp_path):
    w, names = brows_and_jaw()
    model = offline.learn(weight_take(w, names))
    model.save(tmp_path / "m.npz")
    back = Model.load(tmp_path / "m.npz")
    assert back.units == "weight"
    np.testing.assert_array_equal(back.upper, model.upper)


def test_points_and_weights_do_not_mix():
    w, names = brows_and_jaw()
    wmodel = offline.learn(weight_take(w, names))
    points = Take(np.random.default_rng(1).normal(size=(50, len(names), 3)), FPS, names, units="mm")
    with pytest.raises(TakeError, match="blendshape weights"):
        offline.anticipate(points, wmodel)
    with pytest.raises(TakeError, match="does not apply"):
        offline.learn(weight_take(w, names), stabilize=("browInnerUp", "jawOpen", "jawLeft"))


def _real(shared_data, name):
    take = offline.read_take(shared_data / "arkit" / name)
    if take.units != "weight":
        pytest.skip("Live Link Face CSVs are not read as weight takes yet")
    return take


@pytest.mark.slow
@pytest.mark.parametrize("name", ["MySlate_15_Vislabs_iPhone.csv", "SampleTest01.csv", "alex_rom_3.csv"])
def test_real_weight_takes_both_methods_stream_equals_offline(shared_data, name):
    take = _real(shared_data, name)
    assert set(take.names) >= set(ARKIT_NAMES)
    for method in ("refined", "paper"):
        model = offline.learn(take, method=method)
        whole = offline.anticipate(take, model)
        y = whole.positions[:, :, 0]
        upper = np.maximum(1.0, np.nanmax(take.positions[:, :, 0], axis=0))
        assert np.nanmin(y) >= 0.0 and (np.nan_to_num(y) <= upper).all()
        if method == "refined":
            assert whole.plans
            x_f = whole.analysis.x_f[:, :, 0]
            for p in whole.plans:  # the clipped wind-up still moves the trigger's region against its rise
                idx = np.flatnonzero(model.label == p.trigger.expression.component)
                u = model.axis[idx, 0] / idx.size
                fo, fa = math.ceil(p.window.onset), math.ceil(p.window.anticipation_end)
                dip = (y[fo : fa + 1, idx] - x_f[fo, idx]) @ u * math.copysign(1.0, p.rise_amplitude)
                assert dip.min() < -0.1 * abs(p.rise_amplitude), (name, p.window)
        lookahead = 18
        off = offline.anticipate(take, model, horizon=lookahead)
        proc = Processor(model, lookahead)
        out = np.concatenate([proc.push(take.positions), proc.close()])
        motion = np.ptp(off.analysis.x_f, axis=0).max()
        np.testing.assert_allclose(out, off.positions, rtol=0, atol=1e-9 * motion)


def test_a_rise_from_zero_borrows_its_antagonist_and_a_region_without_room_is_skipped():
    frames = 1400
    smile = bump(frames, 100, 60, 0.8) + bump(frames, 500, 60, 0.7) + bump(frames, 900, 60, 0.8)
    # The pucker rests at 0.3, gives way to each smile and rises on its own: the two are antagonists.
    pucker = 0.3 - 0.375 * smile + bump(frames, 300, 60, 0.6) + bump(frames, 700, 60, 0.5) + bump(frames, 1100, 60, 0.6)
    tongue = bump(frames, 200, 50, 0.9) + bump(frames, 600, 50, 0.8) + bump(frames, 1000, 50, 0.9)
    blink = bump(frames, 1300, 8, 1.0)  # one fast motion: R6's acceleration bound leaves the gain free
    names = ["mouthSmileLeft", "mouthPucker", "tongueOut", "eyeBlinkLeft"]
    res = offline.anticipate(weight_take(np.column_stack([smile, pucker, tongue, blink]), names))
    m, y = res.model, res.positions[:, :, 0]
    mouth, tongue_c = int(m.label[0]), int(m.label[2])
    assert m.label[1] == mouth
    smiles = [p for p in res.plans if p.trigger.expression.component == mouth and p.rise_amplitude * m.axis[0, 0] > 0]
    assert len(smiles) >= 2
    for p in smiles:
        # Nothing below 0 for the smile to dip into: the wind-up is the pucker rising (a pucker from the pool).
        assert p.source is not None and p.source.component == mouth
        fo, fa = math.ceil(p.window.onset), round(p.window.anticipation_end)
        assert y[fa, 1] > y[fo, 1] + 0.05
        assert y[fo : fa + 1, 0].min() >= 0.0
    # A single channel rising from 0 has no opposite inside [0, 1]: skipped, never a bare delay.
    assert not any(p.trigger.expression.component == tongue_c for p in res.plans)
    assert any(s["reason"] == "no_room" and s["trigger"]["component"] == tongue_c for s in res.report["skipped"])
    np.testing.assert_array_equal(y[:, 2], res.analysis.x_f[:, 2, 0])


def test_a_blink_is_not_anticipated_live_where_slow_eye_closings_are():
    frames = 1500
    slow = bump(frames, 100, 80, 0.8) + bump(frames, 500, 80, 0.7) + bump(frames, 900, 80, 0.8)
    blinks = [300, 700, 1100, 1300]
    eye = slow + sum(bump(frames, b, 8, 0.9) for b in blinks)  # a blink closes and opens in 8 frames
    brows = 0.5 + (bump(frames, 200, 60, 0.4) - bump(frames, 600, 60, 0.3))[:, None] * V_BROWS
    wide = 0.6 * (1.0 - np.clip(eye, 0.0, 1.0))  # the eye's antagonist, wide open at rest
    names = ["eyeBlinkLeft", "eyeWideLeft"] + BROWS
    take = weight_take(np.column_stack([eye, wide, brows]), names)
    model = offline.learn(take)
    eye_c = int(model.label[0])
    for lookahead in (12, 18, 30):
        res = offline.anticipate(take, model, horizon=lookahead)
        eyes = [p for p in res.plans if p.trigger.expression.component == eye_c]
        if lookahead == 18:  # the default lookahead at 60 fps
            assert eyes, "the slow closings are anticipated"
        assert not any(b - 10 <= p.window.onset <= b + 8 for p in eyes for b in blinks), lookahead
        blinked = [s for s in res.report["skipped"] if any(abs(s["trigger"]["start"] - b) < 2 for b in blinks)]
        assert len(blinked) == len(blinks) and all(s["reason"] == "ineligible" for s in blinked), lookahead


def test_stream_holds_a_channel_missing_at_the_start_and_later_as_offline_does():
    w, names = brows_and_jaw()
    w[0:2] = np.nan  # the whole first frames missing: nothing seen yet
    w[450:453, 2] = np.nan  # later, one channel dropped mid-raise: it holds its last value, not the neutral pose
    take = weight_take(w, names)
    model = offline.learn(weight_take(brows_and_jaw()[0], names))
    off = offline.anticipate(take, model, horizon=9)
    proc = Processor(model, 9)
    out = np.concatenate([proc.push(take.positions), proc.close()])
    np.testing.assert_allclose(out, off.positions, rtol=0, atol=1e-12)
    assert abs(w[449, 2] - model.x0[2, 0]) > 0.1  # so holding and the neutral pose differ there


def test_two_regions_acting_at_once_are_each_anticipated_and_keep_to_their_channels():
    # The brows rise while the jaw opens (R3 reserves a target's own channels): both are planned, their windows
    # run at once, and each region's output is what the same model gives it on the take where only it moves.
    w, names = brows_and_jaw()
    both = w.copy()
    both[:, 5:9] = 0.1 + (bump(len(w), 118, 40, 0.2) + bump(len(w), 500, 40, 0.15))[:, None] * V_JAW
    model = offline.learn(weight_take(both, names))
    res = offline.anticipate(weight_take(both, names), model)
    plans = {p.trigger.expression.component: p for p in res.plans if p.window.onset < 160}
    assert set(plans) == {0, 1}, res.report["skipped"]
    brows, jaw = plans[0].window, plans[1].window
    assert brows.onset <= jaw.peak and jaw.onset <= brows.peak  # at once
    y = res.positions[:, :, 0]
    for c, idx, other in ((0, slice(0, 5), slice(5, 9)), (1, slice(5, 9), slice(0, 5))):
        alone = both.copy()
        alone[:200, other] = both[0, other]  # the other region at rest through both windows
        single = offline.anticipate(weight_take(alone, names), model).positions[:, :, 0]
        f = plans[c].window.frames(len(y))
        np.testing.assert_allclose(y[f, idx], single[f, idx], rtol=0, atol=1e-12)
        assert np.abs(y[f, idx] - res.analysis.x_f[f, idx, 0]).max() > 1e-3  # it moved
    for lookahead in (6, 60):  # the stream blends windows that run at once as offline does
        off = offline.anticipate(weight_take(both, names), model, horizon=lookahead)
        proc = Processor(model, lookahead)
        out = np.concatenate([proc.push(weight_take(both, names).positions), proc.close()])
        np.testing.assert_allclose(out, off.positions, rtol=0, atol=1e-12)
        if lookahead == 60:
            assert len({p.trigger.expression.component for p in off.plans if p.window.onset < 160}) == 2


def test_a_region_gain_scales_its_weights_before_everything_live_too(tmp_path):
    # --gain brows=1.5: the brows' weights times 1.5 (never past 1 unless they were), computed here from the
    # take; the jaw's as they were; kept in the model; the stream applies it as offline does, held samples too.
    from offline.filtering import FilterSpec
    from offline.regions import parse_region_gains

    w, names = brows_and_jaw()
    w[:, 2] = np.where(np.arange(len(w)) % 97 == 0, 0.99, w[:, 2])  # a few near 1: the gain stops them at 1
    w[[40, 41, 300], 2] = np.nan
    take = weight_take(w, names)
    gains = parse_region_gains(["brows=1.5"])
    model = offline.learn(take, filter=FilterSpec("none"), region_gains=gains)
    res = offline.anticipate(take, model)
    want = w.copy()
    want[:, :5] = np.minimum(1.5 * w[:, :5], np.maximum(w[:, :5], 1.0))
    ok = np.isfinite(w).all(axis=1)
    np.testing.assert_allclose(res.analysis.x_f[ok, :, 0], want[ok], rtol=0, atol=1e-12)
    assert np.nanmax(res.analysis.x_f[:, :5, 0]) <= 1.0 + 1e-12
    np.testing.assert_array_equal(take.positions[:, :, 0][ok], w[ok])  # the take itself untouched
    model.save(tmp_path / "m.npz")
    again = Model.load(tmp_path / "m.npz")
    assert again.settings.region_gains == (("brows", 1.5),)
    for lookahead in (6, 60):
        off = offline.anticipate(take, again, horizon=lookahead)
        proc = Processor(again, lookahead)
        out = np.concatenate([proc.push(take.positions), proc.close()])
        np.testing.assert_allclose(out, off.positions, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    ("texts", "problem"),
    [
        (["mouth"], "the gain must be a number"),
        (["nose=2"], "'nose' is no region"),
        (["mouth=0"], "the gain must be a number in (0, 10]"),
        (["mouth=nan"], "the gain must be a number"),
        (["mouth=1.2", "mouth=1.3"], "given twice"),
    ],
)
def test_a_gain_that_is_no_region_and_number_is_one_line(texts, problem):
    from offline.regions import parse_region_gains

    with pytest.raises(ValueError, match=None) as err:
        parse_region_gains(texts)
    assert problem in str(err.value) and str(err.value).startswith("--gain ")


def test_a_gain_on_a_marker_take_is_refused_naming_it():
    from offline.regions import parse_region_gains

    x = np.zeros((50, 4, 3))
    x[:, :, 0] = np.arange(4)[None]
    x[:, 0, 1] = np.sin(np.arange(50) / 5.0)
    with pytest.raises(TakeError, match="applies to a take of blendshape weights"):
        offline.learn(Take(x, FPS, source="markers.npz"), region_gains=parse_region_gains(["all=1.2"]))


def test_a_gain_with_a_model_is_refused_the_model_keeps_its_own(tmp_path, capsys):
    from offline.cli import main as offline_main

    w, names = brows_and_jaw()
    path = tmp_path / "take.npz"
    from offline.formats import write_take

    write_take(path, weight_take(w, names))
    model = tmp_path / "m.npz"
    assert offline_main(["-q", str(path), "--gain", "brows=1.2", "--save-model", str(model)]) == 0
    assert Model.load(model).settings.region_gains == (("brows", 1.2),)
    assert offline_main(["-q", str(path), "--model", str(model), "--gain", "mouth=1.5"]) == 2
    assert "--gain is learned into a model" in capsys.readouterr().err
