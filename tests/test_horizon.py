"""Decisions at a horizon (SPEC 16-17): infinite is the paper's algorithm, and nothing past it is read."""

from __future__ import annotations

import numpy as np
import pytest

from offline import Take, anticipate, learn
from offline.horizon import Knowledge, knowledge, trigger_frame


def bump(t: np.ndarray, c: float, w: float) -> np.ndarray:
    return np.where(np.abs(t - c) < w, 0.5 * (1 + np.cos(np.pi * (t - c) / w)), 0.0)


def synthetic(frames: int = 900, seed: int = 5) -> Take:
    """Three groups of points along x, y, z with bumps of both signs and varied lengths."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames, dtype=np.float64)
    base = rng.normal(size=(12, 3)) * 4.0
    x = np.repeat(base[None], frames, axis=0)
    for g in range(3):
        centres = rng.uniform(40, frames - 40, size=8)
        signal = sum(rng.choice([-1.0, 1.0]) * rng.uniform(0.4, 1.0) * bump(t, c, rng.uniform(8, 30)) for c in centres)
        x[:, 4 * g : 4 * g + 4, g] += signal[:, None]
    x += rng.normal(scale=1e-3, size=x.shape)
    return Take(x, 60.0)


def test_knowledge_rule():
    # Frame k leaves when input k + L arrives: X_f known up to k + L - r_f, interpolants one frame less.
    assert knowledge(10, 12, 2, 100) == Knowledge(20, 19.0, False)
    # Input k + L = T - 1 is the last one to arrive before close: not yet ended.
    assert knowledge(87, 12, 2, 100) == Knowledge(97, 96.0, False)
    # Frames flushed at close know everything.
    assert knowledge(88, 12, 2, 100) == Knowledge(99, 99.0, True)
    assert knowledge(0, None, 2, 100) == Knowledge(99, 99.0, True)
    assert trigger_frame(4.0) == 4 and trigger_frame(4.0001) == 5 and trigger_frame(3.9999) == 4


def test_infinite_horizon_is_the_whole_take_algorithm():
    take = synthetic()
    model = learn(take)
    whole = anticipate(take, model)
    assert whole.plans
    for horizon in (take.frames + 1, 10 * take.frames):
        late = anticipate(take, model, horizon=horizon)
        assert late.report["targets"] == whole.report["targets"]
        np.testing.assert_array_equal(late.positions, whole.positions)


@pytest.mark.parametrize("method", ["paper", "refined"])
@pytest.mark.parametrize("lookahead", [6, 12, 30, 60])
def test_decisions_never_read_past_the_horizon(lookahead, method):
    """Replace the take after frame J: every decision made before input J arrives must stay the same."""
    take = synthetic()
    model = learn(take, method=method)
    cut = 500
    other = take.positions.copy()
    rng = np.random.default_rng(9)
    other[cut:] += rng.normal(scale=0.5, size=other[cut:].shape)
    changed = Take(other, take.fps)
    a = anticipate(take, model, horizon=lookahead)
    b = anticipate(changed, model, horizon=lookahead)

    def decided_before_cut(result):
        # Decided for frame k = ceil(s) when input k + L arrived.
        return [
            t for t in result.report["targets"] if t.get("decided_at", trigger_frame(t["window"][0])) + lookahead < cut
        ]

    early_a, early_b = decided_before_cut(a), decided_before_cut(b)
    # (The refined method decides once a trigger is known, and at 6 frames of lookahead every one is late.)
    assert early_a or (method == "refined" and lookahead < 12), "the test needs decisions before the cut"
    assert early_a == early_b
    # And the frames that left before input `cut` arrived are the same.
    np.testing.assert_array_equal(a.positions[: cut - lookahead], b.positions[: cut - lookahead])


def test_short_lookahead_plans_fewer_or_equal_and_estimates_ends():
    take = synthetic()
    model = learn(take, method="paper")
    whole = anticipate(take, model)
    short = anticipate(take, model, horizon=6)
    assert len(short.report["targets"]) >= 1
    # With a short lookahead some windows rest on estimated ends: an estimate is the pool's median
    # duration of that component and sign, or at least what has been seen (h - s), never beyond the cap.
    cap = model.settings.thresholds.max_expression_s * model.fps
    for target in short.report["targets"]:
        s, e = target["window"]
        assert 0 < e - s <= cap + 1e-9
    assert whole.report["targets"] != short.report["targets"]


def test_lookahead_below_reach_plus_two_is_refused():
    take = synthetic(300)
    model = learn(take)
    with pytest.raises(ValueError, match="at least r_f \\+ 2 = 4"):
        anticipate(take, model, horizon=3)


def test_live_additions_only_add_candidates_confirmed_in_time():
    take = synthetic()
    calibration = Take(take.positions[:300], take.fps)
    model = learn(calibration)
    off = anticipate(take, model, horizon=30)
    on = anticipate(take, model, horizon=30, live=4)
    bank_peaks = set(np.round(model.bank.peak, 9))
    # A counter-pose (source "mirror") has no source frame: the rule is about the pool's sources.
    assert any(t["source_frame"] is not None for t in off.report["targets"])
    for target in off.report["targets"]:
        if target["source_frame"] is None:
            continue
        assert round(target["source_frame"], 9) in bank_peaks
    # With live additions, a source is either in the calibration bank or an expression of the take that
    # was complete before the decision: its peak lies before the decision's horizon.
    for target in on.report["targets"]:
        if target["source_frame"] is not None and round(target["source_frame"], 9) not in bank_peaks:
            k = trigger_frame(target["window"][0])
            assert target["source_frame"] <= k + 30 - model.settings.filter.reach - 1
