"""Who is alive and whom to follow: a pure roster fed by liveliness events.

Each agent holds a liveliness token ``convoy/<fleet>/alive/<rank>/<robot>``. The roster is the set of
(rank, robot) pairs currently alive; a robot follows the alive robot with the highest rank below
its own, so a chain forms by itself and re-forms whenever the roster changes. Ties on rank (a
misconfigured fleet) are broken by robot id so that every agent makes the same choice.

Members are kept per token key, so the departure of one token (an impostor's alias, a second
holder at another rank) never removes another token's member. With a ``debounce_s`` a member stays
in the roster until its token has been gone that long: a token that flaps on a lossy link (lease
expired, reconnected a moment later) changes nothing. Time is passed in (``now``), never read here.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, order=True)
class Member:
    rank: int
    robot: str


class Roster:
    """The alive members of one fleet, changed only by :meth:`join`, :meth:`leave` and :meth:`expire`.

    ``key`` is the liveliness token's key (default: one key per (rank, robot)); ``now`` is the
    caller's clock, used only for the debounce.
    """

    def __init__(self, debounce_s: float = 0.0) -> None:
        if not debounce_s >= 0:
            raise ValueError(f"debounce_s must be ≥ 0, got {debounce_s!r}")
        self.debounce_s = float(debounce_s)
        self._tokens: dict[str, Member] = {}  # token key -> member, tokens alive now
        self._gone: dict[str, tuple[Member, float]] = {}  # token key -> (member, when its token left)
        self._members: set[Member] = set()  # what the roster shows: alive or gone < debounce_s

    def _refresh(self) -> bool:
        members = set(self._tokens.values()) | {m for m, _ in self._gone.values()}
        changed = members != self._members
        self._members = members
        return changed

    def join(self, rank: int, robot: str, key: str | None = None, now: float = 0.0) -> bool:
        """A token appeared (or came back within the debounce); True if the roster changed."""
        key = f"{rank}/{robot}" if key is None else key
        self._gone.pop(key, None)
        self._tokens[key] = Member(rank, robot)
        return self._refresh()

    def leave(self, rank: int, robot: str, key: str | None = None, now: float = 0.0) -> bool:
        """A token went; its member leaves now (no debounce) or at :meth:`expire` ``debounce_s``
        later unless the token comes back. True if the roster changed."""
        key = f"{rank}/{robot}" if key is None else key
        m = self._tokens.pop(key, None)
        if m is None:
            return False
        if self.debounce_s > 0:
            self._gone[key] = (m, now)
        return self._refresh()

    def expire(self, now: float) -> bool:
        """Drop the members whose token has been gone for ``debounce_s``; True if the roster changed."""
        if not self._gone:
            return False
        for key in [k for k, (_, since) in self._gone.items() if now - since >= self.debounce_s]:
            del self._gone[key]
        return self._refresh()

    def next_expiry(self) -> float | None:
        """When :meth:`expire` will next drop a member (the caller's clock), None if none is pending."""
        return min((since + self.debounce_s for _, since in self._gone.values()), default=None)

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
