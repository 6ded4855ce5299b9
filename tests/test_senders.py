"""Which sender a take follows (stream.senders): candidates until one agrees, the others counted unread while it is
heard, candidates again once it has been silent; the table of candidates is bounded."""

from __future__ import annotations

from dataclasses import dataclass

from stream.senders import CANDIDATE, FOLLOWED, OTHER, TABLE, Senders, describe

A, B = ("127.0.0.1", 5000), ("127.0.0.1", 5001)


@dataclass
class Held:
    agreed: int


def test_a_sender_followed_makes_the_others_other_until_it_is_silent():
    s: Senders[Held] = Senders(silence_s=1.0)
    assert s.role(A, 0.0) == CANDIDATE and s.role(B, 0.0) == CANDIDATE
    s.put(A, Held(2), 0.0)
    s.put(B, Held(1), 0.0)
    mine, others = s.follow(A, 0.1)
    assert mine == Held(2) and others == [Held(1)] and not s.candidates
    assert s.role(A, 0.2) == FOLLOWED and s.role(B, 0.2) == OTHER
    s.heard = 0.5
    assert s.role(B, 1.49) == OTHER and s.role(B, 1.5) == CANDIDATE  # silent for a second
    assert s.role(A, 9.0) == FOLLOWED


def test_the_table_keeps_the_most_agreed_candidates():
    s: Senders[Held] = Senders()
    s.put("real", Held(2), 0.0)
    pushed = [c for k in range(3 * TABLE) for c in s.put(("10.0.0.1", k), Held(1), float(k))]
    assert len(s.candidates) == TABLE and "real" in s.candidates
    assert len(pushed) == 2 * TABLE + 1 and all(c.agreed == 1 for c in pushed)
    assert s.best() == "real"
    s.touch("real", 99.0)
    assert s.candidates["real"][1] == 99.0 and s.drop("real") == Held(2) and s.drop("real") is None
    assert Senders().best() is None


def test_describe():
    assert describe(("127.0.0.1", 9000)) == "127.0.0.1:9000" and describe("x") == "x"
