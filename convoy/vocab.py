"""The words every layer shares: agent modes, robot roles and the rule for fleet and robot names.

One place, so the config loader, the wire codec, the key builder, the simulator and the agent can
never disagree on what a mode or a valid name is. Stdlib only.
"""

from __future__ import annotations

import re

from convoy.summary import summarize

MODES = ("leading", "following", "following-by-sight", "searching", "stopped", "orphaned")
"""Agent modes (DESIGN §5): leading runs the mission (a leader at the head of the roster); following
steers by the box with the robot ahead named by membership; following-by-sight steers by the box with
no robot ahead in the roster (link down, or alone on a video); searching is the bounded recovery
after a loss; stopped has had no box for ``servo.stop_after_s`` (every command zero); orphaned is the
same with no robot ahead in the roster either."""

WIRE_MODES = (*MODES, "starting")
"""Modes a robot may report on the wire: ``starting`` before its pipeline has run."""

ROLES = ("leader", "follower")
"""A robot's role in the convoy: the leader runs a mission when no robot is ahead of it."""

NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}\Z"  # \Z: "$" would accept a trailing newline
"""Fleet and robot names: one Zenoh key chunk that can never hold a wildcard or a ``/``."""

NAME_RE = re.compile(NAME_PATTERN)


def check_name(kind: str, name: str) -> str:
    """Return ``name`` if it is a valid fleet or robot name, else raise ValueError saying why."""
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise ValueError(
            f"{kind} name must be 1–64 letters, digits, '-' or '_' (starting with a letter or digit), got {summarize(name)}"
        )
    return name
