"""The ring buffer against a plain list of everything written."""

from __future__ import annotations

import numpy as np
import pytest

from stream.ring import Ring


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
            assert np.array_equal(ring.span(lo, t + 1), want)
            block = ring.block(lo, t + 1)
            assert np.array_equal(block, want)
            if n <= mirror + 1:
                assert np.shares_memory(block, ring.data), (t, n)  # a view, never a gather
    assert ring.oldest == 40 - capacity
    with pytest.raises(IndexError):
        ring.span(40 - capacity - 1, 40)


def test_a_mirror_larger_than_the_ring_is_refused():
    with pytest.raises(ValueError, match="mirrors"):
        Ring(4, (3,), mirror=5)
