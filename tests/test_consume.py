"""``anticipate(..., consume=True)``: the take's own memory, the same output bit for bit.

Every check compares against ``consume=False`` (the default, whose output tests/test_refined.py pins by hash).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest

from offline import anticipate, learn, read_take
from offline.blend.consume import blend_paper_in_place, blend_refined_in_place, consumable
from offline.blend.paper import Window, blend_window
from offline.blend.release import Release, blend_refined
from offline.errors import TakeError
from offline.options import sample_path
from offline.take import Take

REFS = ("ForeHead_M", "ForeHead_L", "ForeHead_R", "NoseTop")


@pytest.fixture(scope="module")
def take():
    return read_take(sample_path())


@pytest.fixture(scope="module")
def model(take):
    return learn(take, stabilize=REFS)


def own(take: Take) -> Take:
    return replace(take, positions=take.positions.copy())


def both(take: Take, model=None, **kw):
    """The default result, the consumed one and the take it consumed."""
    given = own(take)
    return anticipate(own(take), model, **kw), anticipate(given, model, consume=True, **kw), given


def with_gaps(take: Take) -> Take:
    x = take.positions.copy()
    x[200:205, 7] = np.nan  # filled
    x[:, 30] = np.nan  # left out, passed through
    return replace(take, positions=x)


@pytest.mark.parametrize(
    "kw",
    [
        {"stabilize": REFS},
        {"stabilize": REFS, "method": "paper"},
        {},
        {"stabilize": REFS, "frames": [200.0, 500.0], "method": "paper"},
    ],
    ids=["refined", "paper", "unstabilised", "paper-frames"],
)
def test_consuming_gives_the_same_output_and_report(take, kw):
    default, consumed, given = both(take, **kw)
    assert consumed.positions.tobytes() == default.positions.tobytes()
    assert consumed.report == default.report
    assert consumed.positions is given.positions  # the take's memory holds the output
    assert consumed.analysis.x_f is None and default.analysis.x_f is not None
    with pytest.raises(ValueError, match="consume=True"):
        consumed.before[0]
    assert len(default.plans) > 0


@pytest.mark.parametrize(("method", "horizon", "live"), [("refined", 12, 0), ("refined", 30, 3), ("paper", 12, 3)])
def test_consuming_at_a_horizon_with_a_model_gives_the_same_output(take, model, method, horizon, live):
    fitted = replace(model, settings=replace(model.settings, method=method))
    default, consumed, _ = both(take, fitted, horizon=horizon, live=live)
    assert consumed.positions.tobytes() == default.positions.tobytes()
    assert consumed.report == default.report


@pytest.mark.parametrize("kw", [{"stabilize": REFS}, {"stabilize": REFS, "method": "paper"}], ids=["refined", "paper"])
def test_a_take_with_gaps_keeps_its_samples_and_gives_the_same_output(take, kw):
    gappy = with_gaps(take)
    default, consumed, given = both(gappy, **kw)
    assert consumed.positions.tobytes() == default.positions.tobytes()
    assert given.positions.tobytes() == gappy.positions.tobytes()  # filled in a copy: the take is as it came


def test_a_take_too_large_to_analyse_is_not_consumed_and_fails_with_the_same_message(take):
    x = take.positions.copy()
    x[100, 0, 0] = 1e300  # a reference point
    huge = Take(x, 60.0, take.names, "cm", source="huge.npz")
    assert not consumable(huge)
    messages = []
    for consume in (False, True):
        given = own(huge)
        with pytest.raises(TakeError) as err:
            anticipate(given, stabilize=REFS, consume=consume)
        messages.append(str(err.value))
        assert given.positions.tobytes() == huge.positions.tobytes()
    assert messages[0] == messages[1] and "1e+300" in messages[0]


def test_takes_of_weights_are_not_consumed(take):
    assert consumable(take)
    assert not consumable(replace(take, units="weight"))


@dataclass
class _Plan:
    window: object
    displacement: np.ndarray
    support: np.ndarray | None = None
    weight: np.ndarray | None = None


def test_windows_that_touch_read_the_frames_before_their_neighbours_wrote_them():
    """Each window reads two frames beyond its own: windows back to back read frames the one before wrote."""
    rng = np.random.default_rng(3)
    x_f = np.cumsum(rng.normal(size=(60, 5, 3)), axis=0)
    delta = rng.normal(size=(5, 3))
    windows = [
        Window(4.5, 10.0, 1 / 3, 0.8),
        Window(14.5, 6.0, 1 / 3, 0.5),
        Window(20.5, 1.2, 1 / 3, 0.3),
        Window(22.0, 30.0, 1 / 3, 1.0),
    ]
    paper = [_Plan(w, delta) for w in windows]
    expected = x_f.copy()
    for p in paper:
        f, frames_y = blend_window(x_f, p.window, p.displacement)
        expected[f] = frames_y
    got = x_f.copy()
    blend_paper_in_place(got, paper, None)
    assert got.tobytes() == expected.tobytes()

    support, weight = np.array([0, 2, 3]), np.array([1.0, 0.5, 0.25])
    releases = [Release(3.2, 6.0, 12.6, 0.7), Release(13.0, 14.5, 19.0, 0.4), Release(19.5, 21.0, 30.2, 1.1)]
    refined = [_Plan(r, delta, support, weight) for r in releases]
    expected = x_f.copy()
    blend_refined(x_f, refined, expected)  # type: ignore[arg-type]
    got = x_f.copy()
    blend_refined_in_place(got, refined, None)
    assert got.tobytes() == expected.tobytes()
    assert not np.array_equal(got, x_f)
