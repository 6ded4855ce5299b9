"""The ring buffer against a plain list of everything written."""

from __future__ import annotations

import numpy as np
import pytest

from stream.processor.ring import Ring


@pytest.mark.parametrize("capacity,mirror", [(5, 0), (8, 4), (16, 4), (6, 6)])
def test_views_and_copies_hold_the_items_written(capacity, mirror):
    ring = Ring(capacity, (2, 3), mirror=mirror)
    written = []
    for t in range(40):
        item = np.full((2, 3), float(t)) + np.arange(6).reshape(2, 3) / 10
        ring.put(t, item)
        written.append(item)
        assert np.array_equal(ring[t], item)
        for n in range(1, min(capacity, t + 1) + 1):
            lo = t + 1 - n
            want = np.array(written[lo : t + 1])
            block = ring.block(lo, t + 1)
            assert np.array_equal(block, want)
            if n <= mirror + 1:
                assert np.shares_memory(block, ring.data), (t, n)  # a view, never a gather
    assert ring.oldest == 40 - capacity
    with pytest.raises(IndexError):
        ring.block(40 - capacity - 1, 40)


def test_a_mirror_larger_than_the_ring_is_refused():
    with pytest.raises(ValueError, match="mirrors"):
        Ring(4, (3,), mirror=5)


def test_slots_are_written_in_place_in_order():
    ring = Ring(3, (2,))
    for t in range(7):
        ring.slot(t)[:] = [t, -t]
        assert ring.count == t + 1 and np.array_equal(ring[t], [t, -t])
    assert np.array_equal(ring.block(4, 7), [[4, -4], [5, -5], [6, -6]])
    with pytest.raises(ValueError, match="next item"):
        ring.slot(9)
    with pytest.raises(ValueError, match="without a mirror"):
        Ring(4, (2,), mirror=2).slot(0)
