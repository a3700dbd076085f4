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
