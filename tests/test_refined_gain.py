"""R5's still references and R6's gain on hand-made facts: the whole rise, the performer's own wind-up, the bound
named."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from offline.falloff import Falloff
from offline.refined_source import Facts, gain
from offline.rise import point_counts

RHO = 1.0 / 3.0


def facts(rise_c: float, whole_c: float, natural: float, participants: dict | None = None, g_rise=None) -> Facts:
    """A fast rise of component 0 from frame 10 (lead 4) to its key pose at 20, one point, weight 1."""
    rise = SimpleNamespace(component=0, peak=20.0)
    return Facts(
        rise=rise,  # type: ignore[arg-type]
        onset=10,
        anticipation_end=10.0,
        rise_c=rise_c,
        participants=participants or {0: rise},
        g_rise=g_rise or {0: rise_c},
        support=np.array([0]),
        weight=np.array([1.0]),
        held=None,
        rise_size=0.0,
        lead=4.0,
        whole_c=whole_c,
        natural=natural,
    )


PARTS = SimpleNamespace(st=SimpleNamespace(max_gain=2.0, ratio=RHO), model=SimpleNamespace(a_max=1e9), bounds=None)
DELTA = np.array([[-0.1, 0.0, 0.0], [0.0, 0.0, 0.0]])  # a small source: no other bound comes near


def test_the_depth_is_rho_of_the_whole_rise_less_the_performers_own() -> None:
    f = facts(rise_c=0.6, whole_c=0.9, natural=0.1)
    assert f.depth(RHO) == pytest.approx(0.9 / 3 - 0.1, rel=1e-15)
    assert facts(0.6, math.nan, 0.0).depth(RHO) == pytest.approx(0.2, rel=1e-15)  # no whole rise: the rise itself
    assert facts(0.6, 0.9, 0.5).depth(RHO) == 0.0  # the performer winds up further than rho: nothing to add
    # Sized by the whole rise: the gain that makes G_c(alpha Delta) reach the depth, G_c(Delta) = -0.5 here.
    alpha, bound = gain(PARTS, facts(0.6, 0.9, 0.1), DELTA, np.array([-0.5, 0.0]), False)  # type: ignore[arg-type]
    assert bound == "rho" and alpha == pytest.approx((0.3 - 0.1) / 0.5, rel=1e-12)


def test_a_zero_gain_is_performed_only_when_the_performer_set_it() -> None:
    g_delta = np.array([-0.5, -0.2])
    alpha, bound = gain(PARTS, facts(0.6, 0.9, 0.5), DELTA, g_delta, False)  # type: ignore[arg-type]
    assert (alpha, bound) == (0.0, "performed")
    # A participant that does not rise at all bounds the gain to 0 as well: that is its bound, not the performer's.
    other = facts(0.6, 0.9, 0.1, participants={0: None, 1: None}, g_rise={0: 0.6, 1: 0.0})
    alpha, bound = gain(PARTS, other, DELTA, g_delta, False)  # type: ignore[arg-type]
    assert (alpha, bound) == (0.0, "1")


def test_the_references_keep_weight_zero_and_count_no_point() -> None:
    x0 = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [10.0, 0, 0]])
    label = np.array([0, 0, 0, 1])
    analysed = np.ones(4, dtype=bool)
    plain = Falloff(x0, analysed, label, 2, 1.0, 1.0)
    still = Falloff(x0, analysed, label, 2, 1.0, 1.0, fixed=np.array([1]))
    assert plain.weights([0])[0].tolist() == [0, 1, 2]
    support, weight = still.weights([0])
    assert support.tolist() == [0, 2] and weight.tolist() == [1.0, 1.0]
    model = SimpleNamespace(upper=None, label=label, reference_index=np.array([1, 3]), components=2)
    assert point_counts(model).tolist() == [2, 0]  # component 1 is its reference alone: it never triggers


def test_the_weights_of_a_set_of_participants_are_made_once_and_read_only() -> None:
    rng = np.random.default_rng(3)
    x0 = rng.normal(size=(40, 3))
    label = rng.integers(-1, 4, size=40)
    falloff = Falloff(x0, label >= 0, label, 4, 0.5, 2.0)
    support, weight = falloff.weights([0, 2])
    assert falloff.weights([0, 2])[0] is support and falloff.weights([0, 2])[1] is weight
    assert not support.flags.writeable and not weight.flags.writeable
    # The same values a new Falloff (nothing kept yet) gives, and another set's are its own.
    again = Falloff(x0, label >= 0, label, 4, 0.5, 2.0).weights([0, 2])
    assert np.array_equal(again[0], support) and again[1].tobytes() == weight.tobytes()
    assert falloff.weights([1])[1].tobytes() != weight.tobytes()
