"""``tools.predict_rule``: its scores on hand-made crossings, and its copy of the rule against the product's."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from offline.graph.segments import Segment
from offline.rise import PREDICT_FLOOR, PREDICT_SHARE, ArrayView, predicted_top
from tools import predict_rule as pr


def crossing(real: bool, now: float, before: float, delay: float | None = 10.0, target: bool = False) -> pr.Crossing:
    return pr.Crossing(real, target, delay, [(1.0, now, before), (2.0, now, before), (3.0, now, before)])


def test_precision_and_recall_count_firings_and_real_rises():
    rows = [
        crossing(True, 0.5, 0.3, target=True),  # fires: 0.5 + 0.3 * 0.2 * 9 = 1.04 >= 1
        crossing(False, 0.5, 0.3),  # fires on a twitch
        crossing(True, 0.2, 0.19),  # misses: 0.2 + 0.3 * 0.01 * 9 = 0.227
        crossing(True, 0.9, 0.5, delay=None),  # no bank: never fires
    ]
    got = pr.score(rows, pr.project_rule(0.3, 1.0))
    assert got == {"fired": 2, "precision": 0.5, "recall": 1 / 3, "targets_caught": 1, "targets": 1}


def test_nothing_fires_on_a_falling_rise_or_past_the_delay():
    rule = pr.project_rule(0.3, 1.0)
    assert not rule(crossing(True, 2.0, 2.5), 1.0, 2.0, 2.5)
    assert not rule(crossing(True, 2.0, 1.0, delay=1.0), 1.0, 2.0, 1.0)


@pytest.mark.parametrize("speed,margin", [(0.05, 1.25), (0.08, 1.25), (0.12, 1.0), (0.2, 2.0)])
def test_the_tools_rule_is_the_products(speed, margin):
    """The tool writes the rule out in ``|G| / level``; the product's ``predicted_top`` in graph units."""
    level, delay = 0.4, 12.0
    t = np.arange(40, dtype=np.float64)
    g = np.clip(speed * (t - 5.0), 0.0, None)
    seg = Segment(1, 5.0, math.inf, True, False)
    planner = SimpleNamespace(
        predicting=True,
        pool=SimpleNamespace(delays=lambda: {(0, 1): delay}),
        st=SimpleNamespace(thresholds=SimpleNamespace(trigger_ratio=level)),
        model=SimpleNamespace(amplitude=np.array([1.0])),
    )
    for d in (1, 2, 3):
        e = math.ceil(5.0 + d)
        product = predicted_top(planner, seg, 0, float(e), ArrayView(g[:, None]).at(float(e))) >= margin * level
        x = pr.Crossing(True, False, delay, [])
        tool = pr.project_rule(PREDICT_SHARE, margin, PREDICT_FLOOR)(x, e - 5.0, g[e] / level, g[e - 1] / level)
        assert product == tool
