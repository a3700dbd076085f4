from __future__ import annotations

import pytest

from convoy.membership import Member, Roster


@pytest.mark.parametrize(
    "alive, me, expected",
    [
        ([(0, "a0"), (1, "a1"), (2, "a2")], (2, "a2"), Member(1, "a1")),
        ([(0, "a0"), (2, "a2")], (2, "a2"), Member(0, "a0")),
        ([(1, "a1"), (2, "a2")], (1, "a1"), None),
        ([(0, "a0"), (3, "a3"), (4, "a4")], (4, "a4"), Member(3, "a3")),
        ([(5, "a5")], (2, "a2"), None),
        ([], (0, "a0"), None),
    ],
)
def test_follow_the_highest_alive_rank_below_mine(alive, me, expected) -> None:
    r = Roster()
    for rank, robot in alive:
        r.join(rank, robot)
    assert r.predecessor(*me) == expected


def test_join_and_leave_report_changes() -> None:
    r = Roster()
    assert r.join(0, "a0") and not r.join(0, "a0")
    assert r.leave(0, "a0") and not r.leave(0, "a0")
    assert len(r) == 0


def test_one_tokens_departure_cannot_remove_another_tokens_member() -> None:
    r = Roster()
    r.join(1, "aqua-1", key="convoy/f/alive/1/aqua-1")
    r.join(1, "aqua-1", key="convoy/f/alive/1/aqua-1#impostor")  # any other key naming the same member
    assert not r.leave(1, "aqua-1", key="convoy/f/alive/1/aqua-1#impostor")
    assert "aqua-1" in r and r.predecessor(2, "aqua-2") == Member(1, "aqua-1")
    assert r.leave(1, "aqua-1", key="convoy/f/alive/1/aqua-1")
    assert "aqua-1" not in r


def test_a_member_leaves_only_after_its_token_is_gone_for_the_debounce() -> None:
    r = Roster(debounce_s=0.5)
    r.join(0, "a0", now=0.0)
    assert not r.leave(0, "a0", now=1.0)  # still a member
    assert "a0" in r and r.next_expiry() == 1.5
    assert not r.expire(1.4)
    assert not r.join(0, "a0", now=1.45)  # back within the debounce: nothing changed
    assert r.next_expiry() is None and not r.expire(10.0)
    r.leave(0, "a0", now=2.0)
    assert r.expire(2.5) and "a0" not in r and len(r) == 0


def test_debounce_must_not_be_negative() -> None:
    with pytest.raises(ValueError, match="debounce_s must be ≥ 0, got -1"):
        Roster(debounce_s=-1)
