"""Who is alive and whom to follow: a pure roster fed by liveliness events.

Each agent holds a liveliness token ``convoy/<fleet>/alive/<rank>/<robot>``. The roster is the set of
(rank, robot) pairs currently alive; a robot follows the alive robot with the highest rank below
its own, so a chain forms by itself and re-forms whenever the roster changes. Ties on rank (a
misconfigured fleet) are broken by robot id so that every agent makes the same choice.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, order=True)
class Member:
    rank: int
    robot: str


class Roster:
    """The alive members of one fleet, changed only by :meth:`join` and :meth:`leave`."""

    def __init__(self) -> None:
        self._members: set[Member] = set()

    def join(self, rank: int, robot: str) -> bool:
        """Add a member; True if the roster changed."""
        m = Member(rank, robot)
        if m in self._members:
            return False
        self._members.add(m)
        return True

    def leave(self, rank: int, robot: str) -> bool:
        """Remove a member; True if the roster changed."""
        m = Member(rank, robot)
        if m not in self._members:
            return False
        self._members.discard(m)
        return True

    def members(self) -> list[Member]:
        return sorted(self._members)

    def __contains__(self, robot: str) -> bool:
        return any(m.robot == robot for m in self._members)

    def __len__(self) -> int:
        return len(self._members)

    def predecessor(self, rank: int, robot: str) -> Member | None:
        """The member to follow: the alive member of highest rank strictly below ``rank`` (among
        equal ranks, the largest id, so every agent makes the same choice); None at the head."""
        ahead = [m for m in self._members if m.rank < rank and m.robot != robot]
        return max(ahead) if ahead else None
