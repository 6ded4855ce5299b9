"""Live decisions on a rise's first frames (S5): the prediction, the abort and its fade, stream == offline.

Expectations are derived by hand (the fade's smoothstep written out, a linear graph's prediction computed from
the formula's terms), or checked against a property the rule promises (continuity, speed), never against what the
code printed before.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from offline import learn, read_take
from offline.blend.release import Release
from offline.filtering import FilterSpec
from offline.graph.segments import Expression, Segment
from offline.pipeline import anticipate
from offline.refined import half_time
from offline.rise import PREDICT_FLOOR, PREDICT_SHARE, ArrayView, Rise, Waiting, estimated_rise, predicted_top
from offline.settings import Refinements, Settings
from stream.processor.state_file import _build
from tests.test_stream import FACE_REFS, assert_same

# --- the fade ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("retimed", [True, False])
@pytest.mark.parametrize("at", [13.0, 19.0, 30.0])
def test_an_aborted_window_goes_on_from_where_it_is_and_fades_by_a_smoothstep(retimed, at):
    w = Release(10.0, 16.0, 40.0, 0.7, retimed=retimed)
    cut = w.aborted(at, 8.0)
    for u in np.linspace(0.0, at, 77):
        assert cut.at(u) == w.at(u)
    # Where it is at the abort, and its speeds there (central differences here), held within the bounds.
    h = 1e-4
    phi0, e0 = w.at(at)
    lag = phi0 - at
    fade = max(8.0, 4.0 * abs(lag))
    lag_speed = (w.at(at + h)[0] - w.at(at - h)[0]) / (2 * h) - 1.0
    e_speed = (w.at(at + h)[1] - w.at(at - h)[1]) / (2 * h)
    lag_speed = min(max(lag_speed, -abs(lag) / fade), abs(lag) / fade)
    e_speed = min(max(e_speed, -e0 / fade), (1.0 - e0) / fade)
    assert cut.fade == pytest.approx(fade)
    for u in np.linspace(at, at + fade, 33):
        q = (u - at) / fade
        keep = 1.0 - 3.0 * q**2 + 2.0 * q**3
        got_phi, got_e = cut.at(u)
        assert got_e == pytest.approx((e0 + e_speed * (u - at)) * keep, abs=1e-6)
        assert got_phi == pytest.approx(u + (lag + lag_speed * (u - at)) * keep, abs=1e-6)
        assert 0.0 <= got_e <= 1.0 and got_phi <= u + 1e-12  # never ahead of the input
    for u in (at + fade, at + fade + 3.0, 60.0):
        assert cut.at(u) == (u, 0.0)  # the input again
    assert cut.last == at + fade  # the input from there on, however far its key pose was expected
    assert w.aborted(at, 8.0, until=at + 5.0).fade == pytest.approx(5.0)  # by the end of its reservation


@pytest.mark.parametrize("at", [11.0, 13.5, 16.0, 22.0, 30.0])
def test_a_fade_twice_the_wind_up_long_never_moves_e_faster_than_the_wind_up(at):
    w = Release(10.0, 16.0, 40.0, 0.7)
    cut = w.aborted(at, 2.0 * (16.0 - 10.0))  # the fade `follow` gives it
    u = np.linspace(0.0, 50.0, 5001)
    e_w = np.array([w.at(x)[1] for x in u])
    e_c = np.array([cut.at(x)[1] for x in u])
    step = u[1] - u[0]
    wind_up = math.pi / (2.0 * (16.0 - 10.0))  # the largest speed of sin^2 over [o, a]
    assert np.abs(np.diff(e_w)).max() / step <= wind_up * (1 + 1e-3)
    assert np.abs(np.diff(e_c)).max() / step <= wind_up * (1 + 1e-3)
    assert np.abs(np.diff(e_c)).max() <= 0.01  # and continuous: no step at the abort


# --- the prediction ---------------------------------------------------------------------------------------------


def planner_stub(delay: float | None, predict: bool = True, level: float = 0.3):
    """What `predicted_top` reads of a planner: prediction on, the pool's delays, a trigger level of ``level``."""
    delays = {} if delay is None else {(0, 1): delay}
    return SimpleNamespace(
        predicting=predict,
        pool=SimpleNamespace(delays=lambda: delays),
        st=SimpleNamespace(thresholds=SimpleNamespace(trigger_ratio=level)),
        model=SimpleNamespace(amplitude=np.array([1.0])),
    )


def linear_view(speed: float, start: float, frames: int = 60) -> ArrayView:
    t = np.arange(frames, dtype=np.float64)
    g = np.clip(speed * (t - start), 0.0, None)[:, None]
    return ArrayView(g)


def test_a_steady_rise_is_predicted_from_its_speed_and_the_banks_delay():
    seg = Segment(1, 10.0, math.inf, True, False)
    view = linear_view(0.1, 10.0).at(12.0)
    # G(12) = 0.2, speed 0.1 a frame, 10 - 2 frames left to the bank's key-pose delay.
    want = 0.2 + PREDICT_SHARE * 0.1 * (10.0 - 2.0)
    assert predicted_top(planner_stub(10.0), seg, 0, 12.0, view) == pytest.approx(want, abs=1e-12)
    w = Waiting(10.0, 0)
    w.update(view)
    assert predicted_top(planner_stub(10.0), seg, 0, 12.0, w) == pytest.approx(want, abs=1e-12)


def test_no_prediction_when_falling_past_the_delay_without_a_bank_or_when_off():
    seg = Segment(1, 10.0, math.inf, True, False)
    falling = ArrayView(np.linspace(1.0, 0.0, 60)[:, None]).at(12.0)
    assert predicted_top(planner_stub(10.0), seg, 0, 12.0, falling) == 0.0
    view = linear_view(0.1, 10.0).at(25.0)
    assert predicted_top(planner_stub(10.0), seg, 0, 25.0, view) == 0.0  # 15 frames in: past the delay
    assert predicted_top(planner_stub(None), seg, 0, 12.0, linear_view(0.1, 10.0).at(12.0)) == 0.0
    assert predicted_top(planner_stub(10.0, predict=False), seg, 0, 12.0, linear_view(0.1, 10.0).at(12.0)) == 0.0
    # G(12) = 0.2 is under PREDICT_FLOOR of a level of 0.5 (0.25): a rise this small is not predicted yet.
    assert PREDICT_FLOOR * 0.5 > 0.2
    assert predicted_top(planner_stub(10.0, level=0.5), seg, 0, 12.0, linear_view(0.1, 10.0).at(12.0)) == 0.0
    assert predicted_top(planner_stub(10.0, level=0.5), seg, 0, 13.0, linear_view(0.1, 10.0).at(13.0)) > 0.0


def test_a_state_saved_before_the_prediction_loads_with_its_defaults():
    w = _build(Waiting, {"start": 3.5, "component": 2, "seen": 0.4, "upto": 7})
    assert (w.start, w.component, w.seen, w.upto, w.last, w.before) == (3.5, 2, 0.4, 7, 0.0, 0.0)
    with pytest.raises(ValueError, match="fields"):
        _build(Waiting, {"start": 3.5, "component": 2})  # seen and upto have no default


# --- on real takes ----------------------------------------------------------------------------------------------


ABORTING = 8  # a lookahead (133 ms) at which a wind-up of the Eyebrows take is aborted: the abort's path is tested
MARGIN = 0.8  # the prediction's margin that makes it abort there (at the default 1.5 none is)


@pytest.fixture(scope="module")
def eyebrows(shared_data):
    # A live model, as `stream calibrate` makes it (the One Euro filter), predicting at a margin of `MARGIN`: one
    # of its wind-ups is aborted at `ABORTING` (at the default margin it is not predicted).
    take = read_take(shared_data / "animface" / "AnimFace_Eyebrows.npz")
    return take, learn(
        take, stabilize=FACE_REFS, filter=FilterSpec("oneeuro"), refined=Refinements(predict_margin=MARGIN)
    )


def test_predicted_plans_come_sooner_and_the_stream_equals_offline_with_their_aborts(eyebrows):
    take, model = eyebrows
    off = learn(
        take,
        settings=Settings(
            stabilize=FACE_REFS,
            filter=FilterSpec("oneeuro"),
            refined=Refinements(predict_rises=False, predict_margin=MARGIN),
        ),
    )
    aborted = 0
    for lookahead in (5, ABORTING):
        res = anticipate(take, model, horizon=lookahead)
        aborted += sum(p.aborted is not None for p in res.plans)
        predicted = [p for p in res.plans if p.rise.predicted]
        assert predicted, "no rise decided on its first frames"
        for p in predicted:
            # Decided once its horizon knows the crossing, before the trigger level was seen.
            assert p.decided_at + lookahead - model.settings.filter.reach - 1 >= p.rise.expression.start - 1e-9
        for p in res.plans:
            if p.aborted is not None:
                assert p.window.abort == p.aborted and p.window.fade >= 2 * (p.window.anticipation_end - p.window.onset)
        report = {t["trigger"]["start"]: t for t in res.report["targets"]}
        assert sum(t["aborted"] is not None for t in report.values()) == sum(p.aborted is not None for p in res.plans)
        assert_same(model, take, lookahead)
        assert_same(off, take, lookahead)
        without = anticipate(take, off, horizon=lookahead)
        assert not any(p.rise.predicted or p.aborted is not None for p in without.plans)
    assert aborted, "no wind-up aborted: the abort's path went untested"


def test_a_plan_event_keeps_the_window_as_decided_whatever_the_batches(eyebrows):
    """An abort changes the plan's window later; what the event says (the OSC plan message) must not depend on
    how many frames one push brought (a fast sender's batch holds the decision and the abort)."""
    from stream.processor import Processor

    take, model = eyebrows
    runs = []
    for batch in (1, 40):
        proc = Processor(model, ABORTING)
        events = []
        for lo in range(0, take.frames, batch):
            proc.push(take.positions[lo : lo + batch])
            events += proc.events
        proc.close()
        events += proc.events
        runs.append([(e.frame, e.window) for e in events])
        aborted = [e for e in events if e.plan.aborted is not None]
        assert aborted and all(e.window.abort == math.inf for e in aborted)  # as decided: not yet aborted
    assert runs[0] == runs[1]


def test_the_half_rise_is_the_first_frame_past_half_the_rise_from_the_onset():
    from offline.figures.graphs import half_rise

    t = np.arange(40, dtype=np.float64)
    g = np.clip(0.25 + (t - 10.0) / 16.0, 0.25, 1.25)  # 1/16 a frame from frame 10 to 26: exact in binary
    assert half_rise(g, 10.0, 26.0, 1.25) == 18.0  # 0.25 + 0.5 * 1.0 = 0.75, reached at 10 + 8
    assert half_rise(g, 10.0, 26.0, 0.25) is None  # no rise
    assert half_rise(-g, 10.0, 26.0, -1.25) == 18.0  # a falling graph the same


def test_an_aborted_targets_window_covers_its_fade(eyebrows):
    take, model = eyebrows
    res = anticipate(take, model, horizon=ABORTING)
    aborted = [p for p in res.plans if p.aborted is not None]
    for p in aborted:
        entry = next(t for t in res.report["targets"] if t["aborted"] == p.aborted)
        # To the fade's end, before or after the expected key pose: from there on the output is the input.
        assert entry["window"] == [p.window.onset, p.window.abort + p.window.fade]
    assert aborted


def test_a_live_shows_report_says_which_wind_ups_were_aborted(eyebrows):
    """A show keeps each plan's summary as it is made; one aborted later says so, as offline's report does."""
    from stream.driver import Driver
    from stream.report import plan_json

    take, model = eyebrows
    driver = Driver(model, ABORTING, [], summarise=lambda e: plan_json(e.frame, e.plan, model))
    for i, frame in enumerate(take.positions):
        driver.push(i, i / take.fps, frame)
    driver.close()
    live = sorted((s["trigger"]["start"], s["aborted"], s["window"]) for s in driver.plans)
    offline = anticipate(take, model, horizon=ABORTING).report["targets"]
    want = sorted((t["trigger"]["start"], t["aborted"], t["window"]) for t in offline)
    assert any(a is not None for _, a, _ in want)
    assert [a for _, a, _ in live] == [a for _, a, _ in want]
    for (s_got, _, got), (s_want, _, w) in zip(live, want, strict=True):  # the stream's times within 1e-9
        assert s_got == pytest.approx(s_want, abs=1e-9) and got == pytest.approx(w, abs=1e-9)
    assert driver.aborted == sum(a is not None for _, a, _ in want)


def test_where_a_live_decision_predicts_r3_holds_live_hold_and_an_aborted_fade_settles_its_reservation(eyebrows):
    from offline.pool import Pool
    from offline.refined import Planner

    take, model = eyebrows
    rf, fps = model.settings.refined, model.fps
    pool = Pool(model)
    live, whole = Planner(model, pool, 6), Planner(model, pool, None)
    assert live.predicting and not whole.predicting
    assert live.hold_end(100.0) == pytest.approx(100.0 + rf.live_hold_s * fps)
    assert whole.hold_end(100.0) == pytest.approx(100.0 + rf.hold_s * fps)
    # An aborted window's fade may pass its reservation up to a frame before the next onset, and its
    # reservation then ends with the fade, shorter or longer than it was: no frame is blended twice, and the
    # time after the fade is free.
    every = tuple(range(model.components))
    key = SimpleNamespace(peak=100.0)  # the rise's key pose
    plan = SimpleNamespace(
        rise=key, window=SimpleNamespace(onset=90.0, peak=100.0, last=140.0), participants=list(every)
    )
    live.reserved = [(90.0, live.hold_end(100.0), every), (150.0, 180.0, every)]
    assert live.fade_room(plan) == 149.0
    live.settle(plan)
    assert live.reserved == [(90.0, 140.0, every), (150.0, 180.0, every)]
    short = SimpleNamespace(
        rise=key, window=SimpleNamespace(onset=90.0, peak=100.0, last=97.0), participants=list(every)
    )
    live.settle(short)
    assert live.reserved == [(90.0, 97.0, every), (150.0, 180.0, every)]
    live.reserved = [(90.0, live.hold_end(100.0), every), (110.0, 130.0, every)]  # the next onset inside the hold
    assert live.fade_room(plan) == live.hold_end(100.0)
    for lookahead in (5, ABORTING):  # on the take, every reservation apart from the others
        res = anticipate(take, model, horizon=lookahead)
        for i, p in enumerate(res.plans):  # two windows whose channels meet never run at once
            for q in res.plans[i + 1 :]:
                channels = [set(np.flatnonzero(np.isin(model.label, r.participants)).tolist()) for r in (p, q)]
                if channels[0] & channels[1]:
                    a, b = sorted([p, q], key=lambda r: r.window.onset)
                    assert max(a.window.last, a.window.peak) < b.window.onset


def test_a_predicted_rise_that_reaches_three_quarters_of_the_level_is_kept_and_a_twitch_is_aborted():
    # The bundled weight take through a One Euro model at 3 frames: read from the take's own graphs, every live
    # plan decided on its first frames is aborted exactly when its rise never reaches confirm_share of the level.
    from stream.weight_demo import weight_sample_path

    take = read_take(weight_sample_path())
    model = learn(take, filter=FilterSpec("oneeuro"))
    res = anticipate(take, model, horizon=3)
    rf, th = model.settings.refined, model.settings.thresholds
    g = res.analysis.graphs
    kept = aborted = 0
    for p in res.plans:
        if not p.rise.predicted:
            continue
        c, sign, start = p.rise.component, p.rise.expression.sign, p.rise.expression.start
        level = th.trigger_ratio * float(model.amplitude[c])
        # The rise's largest |G| from its start to the first frame it falls back by hump_drop (or its key pose).
        lo, top = int(math.ceil(start)), 0.0
        for f in range(lo, min(len(g), lo + int(th.max_expression_s * model.fps))):
            v = sign * g[f, c]
            if v < (1.0 - rf.hump_drop) * top:
                break
            top = max(top, v)
        reached = top >= rf.confirm_share * level
        if p.aborted is None:
            kept += rf.confirm_share * level <= top < level  # a visible action short of the level, kept
        else:
            aborted += 1
            assert not reached, f"c{c} at {start:.1f} reached {top:.3f} of a level {level:.3f} and was aborted"
    assert kept and aborted  # both paths seen on this take


def test_a_rise_that_lasts_the_wait_at_three_quarters_of_the_level_is_decided_then():
    # S5: at a lookahead too short for R1's shortest rise, a rise that has lasted the wait and reached
    # confirm_share of the trigger level is a visible action, decided then. Against the same model deciding only at
    # the level (confirm_share 1), no rise is decided later, and some are decided sooner (or only so), before their
    # graph (read here from the take's own graphs) reaches the level.
    from dataclasses import replace

    from stream.weight_demo import weight_sample_path

    take = read_take(weight_sample_path())
    model = learn(take, filter=FilterSpec("oneeuro"))
    at_level = learn(take, filter=FilterSpec("oneeuro"), refined=replace(Refinements(), confirm_share=1.0))
    lookahead = 3
    runs = [anticipate(take, m, horizon=lookahead) for m in (model, at_level)]
    decided = [{(p.rise.component, round(p.rise.expression.start, 6)): p.decided_at for p in r.plans} for r in runs]
    th, g = model.settings.thresholds, runs[0].analysis.graphs
    sooner = 0
    for key, k in decided[0].items():
        assert k <= decided[1].get(key, math.inf), key
        if k < decided[1].get(key, math.inf):  # sooner, or planned only so (the level came too late for it)
            c, start = key
            level = th.trigger_ratio * float(model.amplitude[c])
            known_end = k + lookahead - model.settings.filter.reach - 1
            assert np.abs(g[math.ceil(start) : math.floor(known_end) + 1, c]).max() < level, key
            sooner += 1
    assert sooner


# --- an estimated rise's arrival, and the hold that ends by the half rise -------------------------------------------


def stand_in(start: float) -> Expression:
    return Expression(0, 1, start, math.inf, math.nan, math.nan, math.nan, False)


@pytest.mark.parametrize(
    ("speed", "known_end", "delay", "want"),
    [
        (0.1, 14.0, 40.0, 14.0 + (0.95 * 2.0 - 0.4) / 0.1),  # G(14) = 0.4; 1.5 left at 0.1 a frame: frame 29
        (0.1, 14.0, 10.0, 20.0),  # the bank's delay comes sooner: s + max(delay, h - s) = 10 + 10
        (0.5, 12.0, 40.0, 12.0 + (0.95 * 2.0 - 1.0) / 0.5),  # a fast rise: 0.9 left at 0.5 a frame
    ],
)
def test_an_estimated_rise_arrives_where_its_last_speed_covers_the_rest_of_its_size(speed, known_end, delay, want):
    rf = Refinements()
    r = estimated_rise(
        view=linear_view(speed, 10.0).at(known_end),
        seg=Segment(1, 10.0, math.inf, True, False),
        x=stand_in(10.0),
        horizon=14,
        delays={(0, 1): delay},
        peaks={(0, 1): 2.0},
        cap=120.0,
        delta=0.05,
        points=10,
        fps=60.0,
        rf=rf,
    )
    assert r.peak == pytest.approx(want, abs=1e-9)
    assert r.value == pytest.approx(0.95 * 2.0, abs=1e-12)  # sized by the bank's rises of its kind
    # R1 judged it by the bank's delay (a rise of 0.25 s or more from its onset at 10), not by the arrival.
    assert r.eligible == (10.0 + max(delay, 4.0) - 10.0 >= rf.min_rise_s * 60.0)


def test_the_half_rise_is_read_where_known_and_estimated_from_the_last_speed_where_not():
    view = ArrayView(np.clip(0.1 * (np.arange(60.0) - 10.0), 0.0, 1.0)[:, None])
    x = Expression(0, 1, 10.0, 40.0, 20.0, 1.0, 30.0, True)
    known = Rise(x, 20.0, 1.0, 10, 0.0, 1.0, True)
    assert half_time(view, known, 10) == 15.0  # G(15) = 0.5, the first sample at half of the rise from G(10) = 0
    estimated = Rise(x, 30.0, 1.0, 10, 0.0, 1.0, True, known=False)
    assert half_time(view.at(13.0), estimated, 10) == pytest.approx(13.0 + (0.5 - 0.3) / 0.1, abs=1e-12)
    assert half_time(ArrayView(np.zeros((60, 1))).at(13.0), estimated, 10) == math.inf  # not rising


def test_no_retimed_hold_outlasts_the_inputs_half_rise():
    from offline.options import sample_path
    from stream.weight_demo import weight_sample_path

    checked = cut = 0
    weights, points = read_take(weight_sample_path()), read_take(sample_path())
    runs = [(weights, anticipate(weights)), (points, anticipate(points)), (weights, anticipate(weights, horizon=4))]
    for take, res in runs:
        g = res.analysis.graphs
        for p in res.plans:
            w, c = p.window, p.rise.component
            if not w.retimed or w.anticipation_end <= w.onset + 1.0:
                continue
            o = math.ceil(w.onset)
            rise = p.rise.value - g[o, c]
            moved = math.copysign(1.0, rise) * (g[o : math.ceil(w.anticipation_end), c] - g[o, c])
            if p.rise.known:  # (a live decision's half rise is estimated from its speed)
                assert (moved < 0.5 * abs(rise)).all(), (c, w)  # the input is not half-way up before the hold ends
            rho, longest = res.model.settings.ratio, res.model.settings.refined.max_anticipation_s * take.fps
            r3 = w.onset + min(rho * (p.rise.peak - w.onset), longest)
            if abs(w.anticipation_end - (w.onset + rho * (p.rise.peak - w.onset))) > 1e-9:  # not rho of the rise
                released = w.onset + (w.anticipation_end - w.onset) / rho  # over (a - o) / rho
                assert w.peak == pytest.approx(released)
                assert w.anticipation_end <= r3 + 1e-9 or w.anticipation_end <= w.onset + 2.0 + 1e-9
                cut += 1
            else:
                assert w.peak == p.rise.peak
            checked += 1
    assert checked >= 2 and cut >= 1


def test_an_estimated_trigger_is_sized_at_least_by_the_trigger_level():
    view = linear_view(0.1, 10.0).at(14.0)  # G(14) = 0.4
    seg = Segment(1, 10.0, math.inf, True, False)
    small_bank = {(0, 1): 0.2}  # the bank's rises of its kind are small: 0.95 of their median is 0.19
    known = {"view": view, "seg": seg, "x": stand_in(10.0), "horizon": 14, "delays": {(0, 1): 40.0}}
    known |= {"peaks": small_bank, "cap": 120.0, "delta": 0.05, "points": 10, "fps": 60.0, "rf": Refinements()}
    assert estimated_rise(**known).value == pytest.approx(0.4, abs=1e-12)  # the largest seen, without a level
    assert estimated_rise(**known, level=0.9).value == pytest.approx(0.9, abs=1e-12)  # a trigger reaches its level


def test_live_at_100_ms_the_bundled_takes_wind_ups_oppose_and_arrive_within_the_bound():
    """S6's live goals on the two bundled samples, measured by ``tools.quality`` from the arrays (the output's own
    graphs against the filtered input's), at 0.1 s with the One Euro filter ``stream calibrate`` uses."""
    from offline.options import sample_path
    from stream.weight_demo import weight_sample_path
    from tools.quality import run

    for path, lookahead in ((weight_sample_path(), 3), (sample_path(), 6)):
        take = read_take(path)
        m, _ = run(take, (), "refined", horizon=lookahead, filt=FilterSpec("oneeuro"))
        bound = max(2.0 / take.fps, 0.2)
        assert m["targets"] >= 3 and m["opposite"] == 1.0
        assert m["half_rise_delay_max_s"] <= bound + 1e-9 and m["half_rise_delay_median_s"] <= 0.1 + 1e-9
        assert m["aborted_share"] is None or m["aborted_share"] <= 0.1


@pytest.mark.parametrize("lookahead", [3, 6])
def test_the_waiting_pre_check_never_holds_back_a_decision(monkeypatch, lookahead):
    """``Waiting.may_decide`` only saves work: with it always True (every waiting segment handed to ``watch``),
    the live plans on the bundled samples are the same."""
    from offline.options import sample_path
    from offline.rise import Waiting
    from stream.weight_demo import weight_sample_path

    for path in (weight_sample_path(), sample_path()):
        take = read_take(path)
        model = learn(take, filter=FilterSpec("oneeuro"))
        checked = anticipate(take, model, horizon=lookahead).plans
        with monkeypatch.context() as m:
            m.setattr(Waiting, "may_decide", lambda self, planner, seg, known: True)
            every = anticipate(take, model, horizon=lookahead).plans
        assert [(p.rise.component, p.window) for p in checked] == [(p.rise.component, p.window) for p in every]
        assert checked


# --- fast rises of a kind that holds (the calibration's evidence) -------------------------------------------------


def test_the_bank_keeps_whether_an_expression_holds_after_its_key_pose():
    """At 30 fps R1's hold is 4.5 frames: a mouth that rises from frame 10 to 1.0 at 14 and stays there holds; a
    blink that is back at rest by frame 16 does not."""
    from offline.analysis import held_of

    rf = Refinements()
    t = np.arange(40, dtype=np.float64)
    rise = np.interp(t, [0, 10, 14, 40], [0, 0, 1, 1])
    blink = np.interp(t, [0, 10, 13, 16, 40], [0, 0, 1, 0, 0])
    for g, end, want in ((rise, 39.0, True), (blink, 15.9, False)):
        x = Expression(0, 1, 10.2, end, 14.0 if want else 13.0, 1.0, end - 10.2, True)
        assert held_of(ArrayView(g[:, None]), x, 0.05, 30.0, rf) is want


def test_a_kind_of_fast_rise_holds_when_two_thirds_of_the_calibrations_reaching_the_level_hold():
    from offline.bank import Bank
    from offline.refined import HOLDING_SHARE, holding_kinds
    from offline.settings import Settings

    st = Settings()
    fps, fast, slow = 60.0, 5.0, st.refined.min_rise_s * 60.0 + 1.0
    level = st.thresholds.trigger_ratio  # amplitude 1
    rows = [  # component, delay from start to key pose, |value|, held
        (0, fast, 1.0, True), (0, fast, 1.0, True), (0, fast, 1.0, False),  # 2 of 3: holds
        (0, fast, 0.5 * level, False),  # under the level: not counted
        (1, fast, 1.0, True), (1, fast, 1.0, False), (1, fast, 1.0, False),  # 1 of 3: a blink
        (2, slow, 1.0, False),  # no fast rise: no evidence
    ]  # fmt: skip
    n = len(rows)
    start = np.full(n, 10.0)
    bank = Bank(
        component=np.array([r[0] for r in rows]),
        sign=np.ones(n, dtype=np.int64),
        start=start,
        end=start + 40.0,
        peak=start + np.array([r[1] for r in rows]),
        value=np.array([r[2] for r in rows]),
        duration=np.full(n, 40.0),
        displacement=np.zeros((n, 1, 3)),
        rise_peak=start + np.array([r[1] for r in rows]),
        held=np.array([r[3] for r in rows]),
    )
    model = SimpleNamespace(bank=bank, settings=st, amplitude=np.ones(3), fps=fps)
    assert HOLDING_SHARE == pytest.approx(2 / 3)
    assert holding_kinds(model) == {(0, 1)}


def test_an_estimated_fast_rise_is_eligible_only_where_its_kind_holds():
    """The bank's rises of its kind reach their key pose 6 frames after the start at 60 fps: under R1's shortest
    rise (15 frames), over its fast rise (3.6). Seen on its first frames, the rise cannot show that it holds."""
    rf = Refinements()
    known = {"view": linear_view(0.1, 10.0).at(14.0), "seg": Segment(1, 10.0, math.inf, True, False)}
    known |= {"x": stand_in(10.0), "horizon": 14, "delays": {(0, 1): 6.0}, "peaks": {(0, 1): 1.0}, "cap": 120.0}
    known |= {"delta": 0.05, "points": 10, "fps": 60.0, "rf": rf}
    r = estimated_rise(**known)
    assert rf.fast_rise_s * 60.0 <= 6.0 < rf.min_rise_s * 60.0 and not r.eligible
    assert estimated_rise(**known, holding=frozenset({(0, 1)})).eligible
    assert not estimated_rise(**known, holding=frozenset({(0, -1), (1, 1)})).eligible
