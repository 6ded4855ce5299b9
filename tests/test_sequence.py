"""The followed sender's frames in order (stream.sequence): the window re-sequences, duplicates are stale, a gap is
given up when the frame a window after it comes, and a jump or restart is followed only after agreeing frames while
the sequence is quiet, or after silence. Fed directly, with the arrival times given: deterministic."""

from __future__ import annotations

import pytest

from stream.sequence import AGREE, MAX_HELD, QUIET_S, SILENCE_S, WINDOW, Run, Window

DT = 1 / 60  # a frame period


class One:
    """A frame of one part (a packet): a second part of it is a duplicate."""

    def __init__(self) -> None:
        self.item: str | None = None

    @property
    def complete(self) -> bool:
        return self.item is not None

    def add(self, item: str) -> str | None:
        if self.item is not None:
            return "duplicate"
        self.item = item
        return None


class Feed:
    """A window and its drops; `send` gives the indices (and takes) handed on, a lost frame as ``(k, None)``."""

    def __init__(self, **options) -> None:
        self.dropped: dict[str, int] = {}
        self.window: Window[One, str] = Window(lambda i, item: One(), self.drop, "stale", "far", **options)
        self.t = 0.0

    def drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    def send(self, *indices: int, dt: float = DT) -> list[tuple[int, str | None]]:
        out = []
        for i in indices:
            self.t += dt
            out += self.window.add(i, f"frame {i}", self.t)
        return [(r.index, None if r.slot is None else r.slot.item) for r in out]


def indices(released) -> list[int]:
    return [r[0] if isinstance(r, tuple) else r.index for r in released]


def test_frames_in_order_go_on_at_once_and_reordering_is_re_sequenced():
    f = Feed()
    assert f.send(0) == [(0, "frame 0")]
    assert indices(f.send(1, 2)) == [1, 2]
    assert f.send(4) == [] and f.send(5) == []  # 3 may still come
    assert f.send(3) == [(3, "frame 3"), (4, "frame 4"), (5, "frame 5")]
    assert indices(f.send(8, 6, 7)) == [6, 7, 8]
    assert f.dropped == {} and f.window.take == 0


def test_duplicates_are_stale_never_a_restart():
    f = Feed()
    f.send(*range(10))
    assert f.send(7, 8, 9, 7, 8, 9) == [] and f.dropped == {"stale": 6}
    assert f.send(12) == [] and f.send(12) == [] and f.dropped["duplicate"] == 1  # one held already
    assert indices(f.send(10, 11)) == [10, 11, 12]
    assert f.window.take == 0


def test_a_gap_is_given_up_when_the_frame_a_window_after_it_comes():
    f = Feed()
    f.send(0, 1)
    assert f.send(*range(4, 2 + WINDOW)) == []  # 2 and 3 missing: the frames after them wait
    assert f.send(2 + WINDOW) == [(2, None)]  # a window after 2: it is lost
    assert indices(f.send(3 + WINDOW)) == [3, *range(4, 4 + WINDOW)]  # and 3: the rest goes on, in order
    assert f.dropped == {}


def test_one_frame_far_ahead_is_dropped_and_shifts_nothing():
    f = Feed()
    f.send(0, 1, 2)
    for far in (20, 30, 10**6, 2**31 - 1):
        assert f.send(far) == []  # held: it could be a jump
        assert indices(f.send(f.window.next)) == [f.window.next - 1]  # the sequence goes on: it was not
    assert f.dropped == {"far": 4} and f.window.take == 0


def test_a_jump_is_followed_once_agreeing_frames_come_while_the_sequence_is_quiet():
    f = Feed()
    f.send(0, 1, 2)
    # The sender skipped 17 frames (lost on the way): quiet since 2, three agreeing frames, then it goes on.
    assert f.send(20, 21, dt=QUIET_S + 0.01) == []
    got = f.send(22)
    assert indices(got) == list(range(3, 23)) and all(item is None for _, item in got[:17])
    assert indices(f.send(23)) == [23] and f.dropped == {} and f.window.take == 0
    # Past MAX_LOST, nothing is filled: the index goes on from the jump.
    assert indices(f.send(1000, 1001, 1002, dt=QUIET_S + 0.01)) == [1000, 1001, 1002]


def test_agreeing_frames_in_a_burst_beside_a_running_sequence_are_not_a_jump():
    f = Feed()
    f.send(0, 1, 2)
    for k in range(3, 30):
        assert f.send(5000 + 3 * k, 5001 + 3 * k, 5002 + 3 * k, dt=0.0001) == []  # quiet for 0.3 ms: no jump
        assert indices(f.send(k)) == [k]  # the real sender goes on
    assert f.dropped == {"far": 81} and f.window.take == 0


def test_a_restart_far_back_is_a_new_take_after_agreement_or_at_once_after_silence():
    f = Feed()
    f.send(*range(200))
    got = f.send(0, 1, 2, dt=QUIET_S + 0.01)  # the sender counts from 0 again
    assert indices(got) == [0, 1, 2] and f.window.take == 1
    f.send(3)
    # Silent for a second: the next frame is followed wherever it goes, a restart at once.
    assert indices(f.send(0, dt=SILENCE_S + 0.01)) == [0] and f.window.take == 2
    assert f.dropped == {}


def test_after_silence_what_the_window_holds_goes_on():
    f = Feed()
    f.send(0, 1, 3, 4)
    assert f.window.tick(f.t + SILENCE_S / 2) == []
    got = f.window.tick(f.t + SILENCE_S)
    assert [(r.index, r.slot is None) for r in got] == [(2, True), (3, False), (4, False)]


def test_an_agreed_run_waits_for_the_quiet_then_the_tick_follows_it():
    f = Feed()
    f.send(0, 1, 2)
    assert f.send(100, 101, 102, dt=0.001) == []  # not quiet yet
    got = f.window.tick(f.t + QUIET_S)
    assert indices(got) == [100, 101, 102]


def test_finish_hands_on_what_is_held_and_drops_a_run():
    f = Feed()
    f.send(0, 2, 500)
    got = f.window.finish()
    assert [(r.index, r.slot is None) for r in got] == [(1, True), (2, False)] and f.dropped == {"far": 1}


def test_a_run_holds_at_most_max_held_parts():
    run: Run[str] = Run(0)
    for k in range(MAX_HELD + 5):
        old = run.add(k % 3, "x", 0.0)
        assert (old is None) == (k < MAX_HELD)
    assert len(run.items) == MAX_HELD and run.agreed == 3
    assert run.extends(3 + WINDOW - 1, WINDOW) and not run.extends(3 + WINDOW, WINDOW)


def test_settings_are_checked():
    with pytest.raises(ValueError, match="at least 1 frame"):
        Window(lambda i, item: One(), print, "stale", "far", size=0)
    assert AGREE >= 2 and WINDOW >= AGREE
